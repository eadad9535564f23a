//! `vlm-server`: the visual localization module. It finds the ArUco markers on the
//! robots' heads and on the obstacles in overhead camera frames (OpenCV 4.6 through
//! `socioform-vision`), turns them into floor poses through the calibrated camera,
//! tracks each marker with a constant-velocity filter, and publishes
//! `<ns>/vlm/robot/<id>/pose` and `<ns>/vlm/obstacle/<id>/pose`.
//!
//! - [`Pipeline`]: one frame → the poses to publish, with every drop counted; pure
//!   apart from OpenCV, tested without a network.
//! - [`source`]: where frames come from (`zenoh`, `v4l2:`, `file:`, `images:`); every
//!   source writes into one latest-frame slot, so the server always works on the
//!   newest frame and never builds a queue.
//! - [`run`]: the process: the slot, the pipeline, publishing, the debug frames, a
//!   status line every few seconds and a summary at the end.
//! - [`calibration`]: the calibration file (`[camera]` and `[[reference]]` markers).

pub mod calibration;
pub mod debug;
pub mod run;
pub mod source;

use std::collections::BTreeMap;

use socioform_core::scenario::CameraSpec;
use socioform_vision::calibrate::calibrate;
use socioform_vision::detect::{check, Outcome};
use socioform_vision::layout::{Layout, Role};
use socioform_vision::roi::{Finder, FinderParams, Scan};
use socioform_vision::track::{Track, TrackParams};
use socioform_vision::CvError;
use socioform_wire::{ObstaclePose, RobotPose, SCHEMA};

/// What one frame gives to publish.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Poses {
    pub robots: Vec<RobotPose>,
    pub obstacles: Vec<ObstaclePose>,
}

/// Frames → poses.
pub struct Pipeline {
    finder: Finder,
    pub spec: CameraSpec,
    pub layout: Layout,
    tracks: BTreeMap<u32, Track>,
    pub track_params: TrackParams,
    /// The camera's pose still has to come from the reference markers.
    pub calibrating: bool,
    pub reference_size: f64,
    /// Counts: frames, poses, detections dropped by cause.
    pub counts: BTreeMap<String, u64>,
    resized_from: Option<(u32, u32)>,
}

impl Pipeline {
    /// A pipeline for `spec`'s camera and the markers of `layout`. With
    /// `calibrate_from_references`, the camera's pose is found from the layout's
    /// reference markers on the first frame that shows four of them.
    pub fn new(
        spec: CameraSpec,
        layout: Layout,
        calibrate_from_references: bool,
        reference_size: f64,
    ) -> Result<Pipeline, CvError> {
        Ok(Pipeline {
            finder: Finder::new(FinderParams::default())?,
            spec,
            layout,
            tracks: BTreeMap::new(),
            track_params: TrackParams::default(),
            calibrating: calibrate_from_references,
            reference_size,
            counts: BTreeMap::new(),
            resized_from: None,
        })
    }

    /// How markers are searched for (the whole frame, or windows in between).
    pub fn set_search(&mut self, params: FinderParams) {
        self.finder.params = params;
        self.finder.reset();
    }

    fn count(&mut self, key: &str, n: u64) {
        *self.counts.entry(key.to_string()).or_default() += n;
    }

    /// Processes one mono8 frame taken at `stamp`.
    pub fn process(
        &mut self,
        stamp: f64,
        pixels: &[u8],
        width: u32,
        height: u32,
    ) -> Result<(Poses, Outcome), CvError> {
        self.count("frames", 1);
        let cam = self.spec.camera;
        if (cam.width, cam.height) != (width, height) {
            // The intrinsics were for another size: scale them (same field of view).
            if self.resized_from.is_none() {
                tracing::warn!(
                    "frames are {width}×{height}, the camera model {}×{}: scaling its intrinsics",
                    cam.width,
                    cam.height
                );
            }
            self.resized_from = Some((cam.width, cam.height));
            self.spec.camera = cam.resized(width, height);
        }
        if self.calibrating {
            // The reference markers are looked for in the whole frame.
            self.finder.reset();
        }
        let layout = &self.layout;
        let followed = |m: i32| {
            u32::try_from(m).is_ok_and(|m| {
                matches!(layout.role(m), Some(Role::Robot(_) | Role::Obstacle { .. }))
            })
        };
        let (raws, scan) = self.finder.find(stamp, pixels, width, height, followed)?;
        match scan {
            Scan::Full => self.count("search/whole-frame", 1),
            Scan::Windows(n) => {
                self.count("search/windows-only", 1);
                self.count("search/windows", n as u64);
            }
        }
        if self.calibrating {
            let refs = self.layout.references();
            match calibrate(
                width,
                height,
                self.spec.camera.intrinsics,
                self.reference_size,
                &refs,
                &raws,
            ) {
                Ok(c) => {
                    tracing::info!(
                        centre = ?(c.camera.centre.x, c.camera.centre.y, c.camera.centre.z),
                        reprojection_rms_px = c.reprojection_rms_px,
                        markers = c.markers_used,
                        "calibrated from the reference markers"
                    );
                    self.spec.camera = c.camera;
                    self.calibrating = false;
                }
                Err(e) => {
                    self.count("frames-waiting-for-calibration", 1);
                    tracing::debug!("not calibrated yet: {e}");
                    return Ok((Poses::default(), Outcome::default()));
                }
            }
        }
        let outcome = check(
            &self.spec.camera,
            &self.layout,
            self.spec.marker_size,
            self.spec.marker_height,
            &raws,
        );
        for d in &outcome.dropped {
            self.count(&format!("dropped/{}", d.cause), 1);
        }
        let mut poses = Poses::default();
        let tp = self.track_params;
        for d in &outcome.detections {
            let track = self
                .tracks
                .entry(d.marker)
                .or_insert_with(|| Track::new(stamp, d.position, d.heading, &tp));
            let e = track.update(stamp, d.position, d.heading, d.quality, &tp);
            match self.layout.role(d.marker) {
                Some(Role::Robot(id)) => poses.robots.push(RobotPose {
                    schema: SCHEMA,
                    stamp,
                    id,
                    x: e.position.x,
                    y: e.position.y,
                    theta: e.heading,
                    vx: e.velocity.x,
                    vy: e.velocity.y,
                    quality: e.quality,
                }),
                Some(Role::Obstacle { id, radius }) => poses.obstacles.push(ObstaclePose {
                    schema: SCHEMA,
                    stamp,
                    id,
                    x: e.position.x,
                    y: e.position.y,
                    radius,
                }),
                Some(Role::Reference(_)) | None => {}
            }
        }
        self.count("poses", (poses.robots.len() + poses.obstacles.len()) as u64);
        Ok((poses, outcome))
    }
}
