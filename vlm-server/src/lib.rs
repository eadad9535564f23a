//! `vlm-server`: the visual localization module. It finds the ArUco markers on the
//! robots' heads and on the obstacles in overhead camera frames (OpenCV 4.6 through
//! `socioform-vision`), turns them into floor poses through the calibrated camera,
//! tracks each marker with a constant-velocity filter, and publishes
//! `<ns>/vlm/robot/<id>/pose` and `<ns>/vlm/obstacle/<id>/pose`.
//!
//! - [`Pipeline`]: one frame → the poses to publish, with every drop counted; pure
//!   apart from OpenCV, tested without a network.
//! - [`Gate`]: the frames dropped by their header alone, before their image is
//!   copied: stamped ahead of the followed clock, or far larger than the camera
//!   model's image.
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

use socioform_core::camera::Camera;
use socioform_core::scenario::CameraSpec;
use socioform_vision::calibrate::calibrate;
use socioform_vision::detect::{check, Outcome};
use socioform_vision::layout::{Layout, Role};
use socioform_vision::roi::{Finder, FinderParams, Scan};
use socioform_vision::track::{Track, TrackParams};
use socioform_vision::CvError;
use socioform_wire::{FrameHeader, ObstaclePose, RobotPose, SCHEMA};

/// How far ahead of the followed clock (s) a frame's stamp may be before the frame
/// is dropped: the clocks of different machines, and a simulation clock heard a
/// little late (as the agent judges its inputs).
pub const FUTURE_TOLERANCE: f64 = 1.0;

/// How many times its camera model's pixels a frame may carry. The model's
/// intrinsics are scaled to each frame's size (the same field of view), so the
/// same camera read at up to twice its width and height is followed; a larger
/// frame is not the camera the model describes, and its copy and whole-frame
/// search (about 13 ms at 1280×720, growing with the pixels) would only cost
/// memory and the frames after it.
pub const MAX_PIXELS_OVER_MODEL: u64 = 4;

/// Why a frame was dropped before it was looked at: the counter's cause and the
/// detail logged.
#[derive(Debug, Clone, PartialEq)]
pub struct Refused {
    pub cause: &'static str,
    pub detail: String,
}

/// What a frame's header alone refuses: a stamp ahead of the followed clock by
/// more than [`FUTURE_TOLERANCE`] (it would be published as poses from the
/// future), and an image of more than [`MAX_PIXELS_OVER_MODEL`] times the camera
/// model's pixels. A stamp behind the clock passes: a simulation started again
/// stamps from 0 before its clock is followed again.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gate {
    /// The most bytes (one per pixel, with the rows' padding) a frame's image may
    /// have.
    pub max_pixels: u64,
}

impl Gate {
    /// The gate of frames from the camera model `c`.
    pub fn for_camera(c: &Camera) -> Gate {
        Gate {
            max_pixels: MAX_PIXELS_OVER_MODEL * u64::from(c.width) * u64::from(c.height),
        }
    }

    /// The gate of frames from a camera read here (`v4l2:`, `file:`, `images:`):
    /// stamps only. Their image is already in memory, and a camera or video
    /// sharper than the model is still followed, its intrinsics scaled.
    pub fn stamps_only() -> Gate {
        Gate {
            max_pixels: u64::MAX,
        }
    }

    /// Whether the frame of header `h` is looked at, `now` the followed clock's time.
    pub fn check(&self, h: &FrameHeader, now: f64) -> Result<(), Refused> {
        if !h.stamp.is_finite() {
            return Err(Refused {
                cause: "non-finite-stamp",
                detail: format!("frame {} stamped {}", h.seq, h.stamp),
            });
        }
        if h.stamp > now + FUTURE_TOLERANCE {
            return Err(Refused {
                cause: "future-stamp",
                detail: format!(
                    "frame {} stamped {} is ahead of the clock ({now})",
                    h.seq, h.stamp
                ),
            });
        }
        let pixels = u64::from(h.step.max(h.width)) * u64::from(h.height);
        if pixels > self.max_pixels {
            return Err(Refused {
                cause: "too-large",
                detail: format!(
                    "frame {} of {}×{} pixels (rows of {} bytes) is over {MAX_PIXELS_OVER_MODEL} times the camera model's {} pixels",
                    h.seq,
                    h.width,
                    h.height,
                    h.step,
                    self.max_pixels / MAX_PIXELS_OVER_MODEL
                ),
            });
        }
        Ok(())
    }
}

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
    /// The frames refused by their header, judged by the camera model given.
    pub gate: Gate,
    /// The camera for its own image size (the one given, or the pose found from
    /// the reference markers): each frame's camera is scaled from it, never from
    /// the camera of another frame size, since scaling there and back is not the
    /// identity when the aspect changes (the focal length follows the smaller of
    /// the two scales).
    model: Camera,
    warned_size: bool,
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
            gate: Gate::for_camera(&spec.camera),
            model: spec.camera,
            spec,
            layout,
            tracks: BTreeMap::new(),
            track_params: TrackParams::default(),
            calibrating: calibrate_from_references,
            reference_size,
            counts: BTreeMap::new(),
            warned_size: false,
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
        let (cam, model) = (self.spec.camera, self.model);
        if (cam.width, cam.height) != (width, height) {
            if (model.width, model.height) == (width, height) {
                self.spec.camera = model;
            } else {
                // The intrinsics were for another size: scale the model's (same
                // field of view).
                if !self.warned_size {
                    tracing::warn!(
                        "frames are {width}×{height}, the camera model {}×{}: scaling its intrinsics",
                        model.width,
                        model.height
                    );
                    self.warned_size = true;
                }
                self.spec.camera = model.resized(width, height);
            }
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
                    self.model = c.camera;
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

#[cfg(test)]
mod tests {
    use super::*;
    use socioform_core::scenario::CameraEntry;
    use socioform_core::Vec2;
    use socioform_vision::render::{Kind, Renderer, Thing};

    fn spec() -> CameraSpec {
        CameraEntry::default().check().expect("the default camera")
    }

    fn pipeline() -> Pipeline {
        let layout = Layout::every_marker_a_robot();
        Pipeline::new(spec(), layout, false, 0.16).expect("pipeline")
    }

    fn header(stamp: f64, width: u32, height: u32) -> FrameHeader {
        socioform_wire::Frame::mono8(stamp, 3, "overhead", width, height, Vec::new()).header
    }

    #[test]
    fn frames_stamped_ahead_of_the_clock_are_dropped() {
        let gate = Gate::for_camera(&spec().camera);
        let cause = |stamp: f64, now: f64| gate.check(&header(stamp, 1280, 720), now).err();
        assert_eq!(cause(500.0, 500.0), None);
        assert_eq!(cause(500.9, 500.0), None, "within the tolerance");
        for ahead in [1500.0, 1e300] {
            let r = cause(ahead, 500.0).expect("refused");
            assert_eq!(r.cause, "future-stamp");
            assert!(
                r.detail.contains("ahead of the clock (500)"),
                "{}",
                r.detail
            );
        }
        // A simulation started again stamps from 0 before its clock is heard.
        assert_eq!(cause(0.0, 500.0), None);
        let r = cause(f64::NAN, 500.0).expect("refused");
        assert_eq!(r.cause, "non-finite-stamp");
    }

    #[test]
    fn frames_far_larger_than_the_camera_model_are_dropped() {
        // The default camera: 1280×720.
        let gate = Gate::for_camera(&spec().camera);
        let cause = |h: &FrameHeader| gate.check(h, 10.0).err().map(|r| r.cause);
        assert_eq!(cause(&header(1.0, 1280, 720)), None);
        assert_eq!(cause(&header(1.0, 640, 480)), None);
        assert_eq!(
            cause(&header(1.0, 2560, 1440)),
            None,
            "twice as wide and high"
        );
        assert_eq!(cause(&header(1.0, 2561, 1440)), Some("too-large"));
        assert_eq!(cause(&header(1.0, 8192, 8192)), Some("too-large"));
        // Rows padded far beyond the image's width carry as many bytes.
        let mut h = header(1.0, 1280, 720);
        h.step = 32768;
        assert_eq!(cause(&h), Some("too-large"));
    }

    #[test]
    fn frames_of_alternating_sizes_keep_the_models_focal_length() {
        let mut p = pipeline();
        let model = p.spec.camera;
        let blank = |w: u32, h: u32| vec![128u8; (w * h) as usize];
        let (short, full) = (blank(1280, 700), blank(1280, 720));
        for k in 0..10 {
            let t = f64::from(k) * 0.2;
            p.process(t, &short, 1280, 700).expect("processed");
            assert_eq!(p.spec.camera, model.resized(1280, 700), "frame {k}");
            p.process(t + 0.1, &full, 1280, 720).expect("processed");
            assert_eq!(p.spec.camera, model, "frame {k}");
        }
    }

    #[test]
    fn a_frame_stamped_far_ahead_does_not_freeze_the_poses() {
        let spec = spec();
        let mut r = Renderer::new(spec, 1).expect("renderer");
        let mut p = pipeline();
        let robot = |x: f64| Thing {
            marker: Some(1),
            position: Vec2::new(x, 0.8),
            heading: 0.0,
            velocity: Vec2::zeros(),
            kind: Kind::Robot { body_radius: 0.2 },
        };
        let (w, h) = (spec.camera.width, spec.camera.height);
        let mut x_at = |p: &mut Pipeline, t: f64, x: f64| {
            let px = r.render(&[robot(x)]);
            let (poses, _) = p.process(t, &px, w, h).expect("processed");
            poses.robots.first().map(|m| m.x).expect("robot 1 seen")
        };
        assert!((x_at(&mut p, 1.0, 3.0) - 3.0).abs() < 0.01);
        x_at(&mut p, 1e300, 3.0);
        // The clock's next two frames are taken for frames that came late; from
        // the third on, they give where the robot is now.
        assert!((x_at(&mut p, 1.1, 3.5) - 3.0).abs() < 0.01);
        assert!((x_at(&mut p, 1.2, 3.5) - 3.0).abs() < 0.01);
        assert!((x_at(&mut p, 1.3, 3.5) - 3.5).abs() < 0.01);
        assert!((x_at(&mut p, 1.4, 3.52) - 3.52).abs() < 0.01);
    }
}
