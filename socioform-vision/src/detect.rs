//! Markers in a frame → floor poses: OpenCV's `aruco::detect_markers` (4.6), then
//! socioform's checks and the camera model.
//!
//! Each detection is checked before it becomes a pose, and what fails is dropped
//! with its cause: `unknown` (a marker id this lab does not use), `duplicate` (the
//! same id more than once in a frame: every copy is dropped, since which one is
//! real cannot be told), `at-border` (a corner within [`BORDER_PX`] of the image's
//! edge: the marker may be cut), `wrong-size` (its side on the marker plane is more
//! than 20 % off the known size: not a marker of this lab, or not at the height
//! its role says), `off-plane` (a corner's ray does not meet the plane).
//!
//! The pose: the four corners are undistorted and carried along their rays to the
//! plane of the marker (head height for robots and obstacles, the floor for
//! reference markers); the position is their mean, the heading the direction from
//! the middle of the marker image's left side to the middle of its right side.

use opencv::aruco;
use opencv::core::{Mat, Point2f, Ptr, Vector};
use opencv::prelude::*;

use socioform_core::camera::Camera;
use socioform_core::Vec2;

use crate::dictionary::opencv_dictionary;
use crate::layout::Layout;
use crate::CvError;

/// A corner this close to the image's edge (pixels) may belong to a cut marker.
pub const BORDER_PX: f64 = 3.0;
/// Largest relative error of a marker's measured side.
pub const SIZE_TOLERANCE: f64 = 0.2;
/// The shortest contour (pixels) a whole-frame search takes for a candidate, in
/// every image size: a marker about 9 pixels across turned 45° (OpenCV counts a
/// contour's pixels, about 2.8 per pixel of side on a diagonal and 4 along the
/// axes). OpenCV's own floor is a rate of the image's larger side, so the same
/// marker is found in a 640-pixel-wide image and skipped in a wider one; this is
/// 0.04 of 650 pixels.
pub const MIN_PERIMETER_PX: f64 = 26.0;
/// The longest contour a whole-frame search takes, as a rate of the image's
/// larger side (OpenCV's `maxMarkerPerimeterRate`).
pub const MAX_PERIMETER_RATE: f64 = 0.6;

/// A marker as OpenCV reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Raw {
    pub marker: i32,
    /// Top-left, top-right, bottom-right, bottom-left of the marker image (pixels).
    pub corners: [(f64, f64); 4],
}

/// A marker that passed every check, with its floor pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    pub marker: u32,
    pub corners: [(f64, f64); 4],
    pub position: Vec2,
    pub heading: f64,
    /// Its side measured on its plane (m).
    pub side: f64,
    /// 0 to 1: how square and how true to size it is.
    pub quality: f64,
}

/// A marker that was dropped, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dropped {
    pub marker: i32,
    pub corners: [(f64, f64); 4],
    pub cause: &'static str,
}

/// What one frame gave.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Outcome {
    pub detections: Vec<Detection>,
    pub dropped: Vec<Dropped>,
}

/// The detector parameters: OpenCV's defaults, or socioform's, tuned for markers of
/// 10–60 pixels seen straight from above (one adaptive-threshold window instead of
/// three, candidates under [`MIN_PERIMETER_PX`] skipped early, sub-pixel corners).
/// The smallest candidate's rate is set for each image ([`Detector`]).
fn parameters(tuned: bool) -> Result<Ptr<aruco::DetectorParameters>, CvError> {
    let mut p = aruco::DetectorParameters::create()?;
    if tuned {
        p.set_adaptive_thresh_win_size_min(9);
        p.set_adaptive_thresh_win_size_max(9);
        p.set_adaptive_thresh_win_size_step(10);
        p.set_max_marker_perimeter_rate(MAX_PERIMETER_RATE);
        p.set_corner_refinement_method(aruco::CORNER_REFINE_SUBPIX);
        p.set_corner_refinement_win_size(2);
        p.set_corner_refinement_max_iterations(30);
        p.set_corner_refinement_min_accuracy(0.01);
    }
    Ok(p)
}

/// Finds markers in mono8 images.
pub struct Detector {
    dict: Ptr<aruco::Dictionary>,
    params: Ptr<aruco::DetectorParameters>,
    /// Tuned and with no perimeter rates set: the rates follow each image's size
    /// ([`MIN_PERIMETER_PX`]).
    rates_per_image: bool,
}

impl Detector {
    /// socioform's pipeline (`tuned`) or OpenCV's defaults (the baseline).
    pub fn new(tuned: bool) -> Result<Detector, CvError> {
        Ok(Detector {
            dict: opencv_dictionary()?,
            params: parameters(tuned)?,
            rates_per_image: tuned,
        })
    }

    /// Sets the smallest and largest candidate perimeters, as rates of the image's
    /// larger side (OpenCV's `minMarkerPerimeterRate`, `maxMarkerPerimeterRate`),
    /// for every image from now on.
    pub fn set_perimeter_rates(&mut self, min: f64, max: f64) {
        self.rates_per_image = false;
        self.params.set_min_marker_perimeter_rate(min);
        self.params.set_max_marker_perimeter_rate(max);
    }

    /// Sets the adaptive threshold's window sizes: from `min` to `max` pixels by
    /// `step` (OpenCV's `adaptiveThreshWinSize*`).
    pub fn set_threshold_windows(&mut self, min: i32, max: i32, step: i32) {
        self.params.set_adaptive_thresh_win_size_min(min);
        self.params.set_adaptive_thresh_win_size_max(max);
        self.params.set_adaptive_thresh_win_size_step(step);
    }

    /// `aruco::detect_markers` on a `width × height` mono8 image.
    pub fn raw(&mut self, pixels: &[u8], width: u32, height: u32) -> Result<Vec<Raw>, CvError> {
        Ok(self.raw_and_rejected(pixels, width, height)?.0)
    }

    /// `aruco::detect_markers` on a `width × height` mono8 image: the markers, and
    /// the candidates it rejected (quadrilaterals whose bits did not decode).
    #[allow(clippy::type_complexity)]
    pub fn raw_and_rejected(
        &mut self,
        pixels: &[u8],
        width: u32,
        height: u32,
    ) -> Result<(Vec<Raw>, Vec<[(f64, f64); 4]>), CvError> {
        if pixels.len() != width as usize * height as usize || width == 0 || height == 0 {
            return Err(CvError(format!(
                "{} bytes for a {width}×{height} mono8 image",
                pixels.len()
            )));
        }
        if self.rates_per_image {
            // OpenCV truncates rate × larger side to whole pixels: half a pixel
            // over keeps it at MIN_PERIMETER_PX. (Under 44 pixels wide and high,
            // this is above MAX_PERIMETER_RATE and nothing is found; windows set
            // their own rates.)
            let larger = f64::from(width.max(height));
            self.params
                .set_min_marker_perimeter_rate((MIN_PERIMETER_PX + 0.5) / larger);
        }
        let img = Mat::new_rows_cols_with_data(height as i32, width as i32, pixels)?;
        let mut corners: Vector<Vector<Point2f>> = Vector::new();
        let mut ids: Vector<i32> = Vector::new();
        let mut rejected: Vector<Vector<Point2f>> = Vector::new();
        aruco::detect_markers(
            &img,
            &self.dict,
            &mut corners,
            &mut ids,
            &self.params,
            &mut rejected,
        )?;
        let quad = |c: &Vector<Point2f>| -> Option<[(f64, f64); 4]> {
            if c.len() != 4 {
                return None;
            }
            let mut pts = [(0.0, 0.0); 4];
            for (j, p) in c.iter().enumerate() {
                pts[j] = (f64::from(p.x), f64::from(p.y));
            }
            Some(pts)
        };
        let mut out = Vec::with_capacity(ids.len());
        for (k, id) in ids.iter().enumerate() {
            if let Some(pts) = quad(&corners.get(k)?) {
                out.push(Raw {
                    marker: id,
                    corners: pts,
                });
            }
        }
        let rejected = rejected.iter().filter_map(|c| quad(&c)).collect();
        Ok((out, rejected))
    }
}

/// The floor pose of a marker's corners on the plane at height `h`: (position,
/// heading, mean side, the four points), or `None` if a ray misses the plane.
pub fn pose_on_plane(
    cam: &Camera,
    corners: &[(f64, f64); 4],
    h: f64,
) -> Option<(Vec2, f64, [Vec2; 4])> {
    let mut p = [Vec2::zeros(); 4];
    for (k, &(u, v)) in corners.iter().enumerate() {
        p[k] = cam.unproject_to_plane(u, v, h)?;
    }
    let position = (p[0] + p[1] + p[2] + p[3]) / 4.0;
    let forward = (p[1] + p[2]) / 2.0 - (p[0] + p[3]) / 2.0;
    Some((position, forward.y.atan2(forward.x), p))
}

/// Checks the raw markers of one frame and turns the good ones into poses.
pub fn check(
    cam: &Camera,
    layout: &Layout,
    marker_size: f64,
    head_height: f64,
    raws: &[Raw],
) -> Outcome {
    let mut out = Outcome::default();
    let count = |id: i32| raws.iter().filter(|r| r.marker == id).count();
    for r in raws {
        let drop = |cause| Dropped {
            marker: r.marker,
            corners: r.corners,
            cause,
        };
        let Some(marker) = u32::try_from(r.marker)
            .ok()
            .filter(|&m| layout.role(m).is_some())
        else {
            out.dropped.push(drop("unknown"));
            continue;
        };
        if count(r.marker) > 1 {
            out.dropped.push(drop("duplicate"));
            continue;
        }
        if r.corners
            .iter()
            .any(|&(u, v)| !u.is_finite() || !v.is_finite() || !cam.inside(u, v, BORDER_PX))
        {
            out.dropped.push(drop("at-border"));
            continue;
        }
        let h = layout.height(marker, head_height);
        let Some((position, heading, p)) = pose_on_plane(cam, &r.corners, h) else {
            out.dropped.push(drop("off-plane"));
            continue;
        };
        let sides = [
            (p[1] - p[0]).norm(),
            (p[2] - p[1]).norm(),
            (p[3] - p[2]).norm(),
            (p[0] - p[3]).norm(),
        ];
        let side = sides.iter().sum::<f64>() / 4.0;
        let size_error = (side / marker_size - 1.0).abs();
        if size_error > SIZE_TOLERANCE {
            out.dropped.push(drop("wrong-size"));
            continue;
        }
        let (d1, d2) = ((p[2] - p[0]).norm(), (p[3] - p[1]).norm());
        let skew = (d1 - d2).abs() / d1.max(d2).max(1e-9);
        let uneven = sides
            .iter()
            .map(|s| (s / side - 1.0).abs())
            .fold(0.0, f64::max);
        let quality = (1.0 - 2.0 * size_error - 2.0 * skew - uneven).clamp(0.0, 1.0);
        out.detections.push(Detection {
            marker,
            corners: r.corners,
            position,
            heading,
            side,
            quality,
        });
    }
    out
}
