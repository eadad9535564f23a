//! The overhead camera of the live lab (`--localization vision`): sim-world renders
//! the frame of each camera instant and publishes it on `<ns>/sim/camera`;
//! vlm-server publishes the poses it finds; sim-world scores them against the truth
//! of the frame's instant (the report's `vision` section).

use std::collections::BTreeMap;
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
pub use socioform_core::coverage::RobotFrames;
use socioform_core::geometry::wrap_angle;
use socioform_core::social_force::Obstacle;
use socioform_net::Bus;
use socioform_vision::render::{marker_visible, Kind, Renderer, Thing};
use socioform_wire::camera::{encode_frame, Frame, FRAME_ENCODING};
use socioform_wire::{Keys, RobotPose};

use crate::world::World;

/// A pose farther than this from the truth of its instant counts as a false
/// positive (m).
pub const FALSE_POSITIVE_M: f64 = 0.1;

/// The things the camera sees in the world: robots with their bodies, round
/// obstacles.
pub fn things(world: &World) -> Vec<Thing> {
    let s = &world.scenario;
    let mut out: Vec<Thing> = world
        .robots
        .iter()
        .zip(&s.robots)
        .map(|(r, spec)| Thing {
            marker: spec.marker,
            position: r.pose.position(),
            heading: r.pose.theta,
            velocity: r.velocity,
            kind: Kind::Robot {
                body_radius: s.params.body_radius,
            },
        })
        .collect();
    for o in &s.obstacles {
        if let Obstacle::Circle { center, radius } = o.shape {
            out.push(Thing {
                marker: o.marker,
                position: center,
                heading: 0.0,
                velocity: socioform_core::Vec2::zeros(),
                kind: Kind::Obstacle { radius },
            });
        }
    }
    out
}

/// A robot's truth at a frame's instant: id, x, y, θ, whether its marker is wholly
/// in view.
pub type FrameTruth = (u32, f64, f64, f64, bool);

/// A robot in a scored frame: x, y, θ, visible, answered.
type Entry = (f64, f64, f64, bool, bool);

/// sim-world's camera.
pub struct SimCamera {
    renderer: Renderer,
    seq: u64,
    /// Control steps per frame.
    every: u64,
}

impl SimCamera {
    pub fn new(world: &World, seed: u64) -> anyhow::Result<SimCamera> {
        let spec = world.scenario.camera;
        let every = (1.0 / (spec.fps * world.scenario.dt)).round().max(1.0) as u64;
        Ok(SimCamera {
            renderer: Renderer::new(spec, seed)?,
            seq: 0,
            every,
        })
    }

    /// True if step `k` (t = k·dt) is a camera instant.
    pub fn due(&self, k: u64) -> bool {
        k % self.every == 0
    }

    /// Renders the world's current instant: the encoded frame, and the truth of
    /// each robot (id, x, y, θ, whether its marker is wholly in view).
    pub fn frame(&mut self, world: &World) -> (Vec<u8>, Vec<FrameTruth>) {
        let things = things(world);
        let pixels = self.renderer.render(&things);
        let cam = self.renderer.spec.camera;
        let frame = Frame::mono8(world.t, self.seq, "overhead", cam.width, cam.height, pixels);
        self.seq += 1;
        let truth = world
            .robots
            .iter()
            .zip(&things)
            .map(|(r, th)| {
                (
                    r.id,
                    r.pose.x,
                    r.pose.y,
                    r.pose.theta,
                    marker_visible(&self.renderer.spec, th, 3.0),
                )
            })
            .collect();
        (encode_frame(&frame), truth)
    }

    /// Publishes an encoded frame.
    pub async fn publish(
        session: &zenoh::Session,
        key: &str,
        bytes: Vec<u8>,
    ) -> anyhow::Result<()> {
        session
            .put(key, bytes)
            .encoding(zenoh::bytes::Encoding::from(FRAME_ENCODING))
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .await
            .map_err(|e| anyhow::anyhow!("put {key}: {e}"))
    }
}

/// The camera of a live run and the scoring of vlm-server's poses.
pub struct LiveVision {
    camera: SimCamera,
    pub scorer: Arc<Mutex<Scorer>>,
    key: String,
    _poses: zenoh::pubsub::Subscriber<()>,
}

impl LiveVision {
    /// Subscribes to vlm-server's robot poses (to score them) and makes the camera.
    pub async fn start(bus: &Bus, keys: &Keys, world: &World, seed: u64) -> anyhow::Result<Self> {
        let camera = SimCamera::new(world, seed)?;
        let scorer = Arc::new(Mutex::new(Scorer::default()));
        let s2 = scorer.clone();
        let poses = bus
            .subscribe::<RobotPose, _>(&keys.robot_pose_all(), move |_, p| {
                if let Ok(mut g) = s2.lock() {
                    g.note_pose(&p);
                }
            })
            .await?;
        tracing::info!(
            width = world.scenario.camera.camera.width,
            height = world.scenario.camera.camera.height,
            fps = world.scenario.camera.fps,
            "rendering the overhead camera on {}",
            keys.sim_camera()
        );
        Ok(LiveVision {
            camera,
            scorer,
            key: keys.sim_camera(),
            _poses: poses,
        })
    }

    /// Renders and publishes the frame of the world's instant if it is a camera
    /// instant (always while the lab gathers); true if a frame went out.
    pub async fn publish(
        &mut self,
        bus: &Bus,
        world: &World,
        running: bool,
    ) -> anyhow::Result<bool> {
        let k = (world.t / world.scenario.dt).round() as u64;
        if running && !self.camera.due(k) {
            return Ok(false);
        }
        let (bytes, truth) = tokio::task::block_in_place(|| self.camera.frame(world));
        if let Ok(mut g) = self.scorer.lock() {
            g.note_frame(world.t, &truth);
        }
        SimCamera::publish(&bus.session, &self.key, bytes).await?;
        Ok(true)
    }

    pub fn score(&self) -> VisionScore {
        self.scorer.lock().map(|g| g.score()).unwrap_or_default()
    }
}

/// The vision error of a run against the ground truth.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct VisionScore {
    pub frames: u64,
    /// Robot poses received from vlm-server.
    pub poses: u64,
    /// Over poses matched to the truth of their frame's instant.
    pub position_rms_m: f64,
    pub position_max_m: f64,
    pub heading_rms_deg: f64,
    pub heading_max_deg: f64,
    /// Frames vlm-server answered with at least one robot pose. The others it did
    /// not process (it works on the newest frame and skips those that arrive while
    /// it is busy) or saw no robot in.
    pub frames_answered: u64,
    /// Over the answered frames: robots whose marker was wholly in view that got a
    /// pose, over all of them.
    pub detection_rate: f64,
    /// Poses for a robot not in view at their stamp, stamped at no frame's instant,
    /// or farther than 0.1 m from the truth.
    pub false_positives: u64,
    /// The robots whose marker was not wholly in the image in some frames (not
    /// seen there; an agent stops a robot it has not seen for its pose timeout), by
    /// id; empty when the camera saw everyone throughout. A robot without a marker
    /// counts here in every frame. The detection rate counts only the robots in
    /// view.
    #[serde(default)]
    pub out_of_view: Vec<RobotFrames>,
    /// Over the answered frames: the robots whose marker was wholly in view and
    /// got no pose within 0.1 m there (the misses of the detection rate), by id;
    /// empty when every robot in view was found.
    #[serde(default)]
    pub missed: Vec<RobotFrames>,
}

/// Scores vlm-server's poses against the truth of the frames' instants.
#[derive(Debug, Default)]
pub struct Scorer {
    /// Frame instant (0.1 ms) → robot id → (x, y, θ, visible, answered).
    frames: BTreeMap<i64, BTreeMap<u32, Entry>>,
    poses: u64,
    n: u64,
    sq_pos: f64,
    sq_head: f64,
    max_pos: f64,
    max_head: f64,
    false_positives: u64,
}

fn key(t: f64) -> i64 {
    (t * 1e4).round() as i64
}

impl Scorer {
    pub fn note_frame(&mut self, t: f64, truth: &[FrameTruth]) {
        self.frames.insert(
            key(t),
            truth
                .iter()
                .map(|&(id, x, y, th, vis)| (id, (x, y, th, vis, false)))
                .collect(),
        );
    }

    pub fn note_pose(&mut self, p: &RobotPose) {
        self.poses += 1;
        let Some(entry) = self
            .frames
            .get_mut(&key(p.stamp))
            .and_then(|f| f.get_mut(&p.id))
        else {
            self.false_positives += 1;
            return;
        };
        let (x, y, th, visible, answered) = *entry;
        let err = ((p.x - x).powi(2) + (p.y - y).powi(2)).sqrt();
        if !visible || err > FALSE_POSITIVE_M {
            self.false_positives += 1;
            return;
        }
        if answered {
            return;
        }
        entry.4 = true;
        let herr = wrap_angle(p.theta - th).to_degrees().abs();
        self.n += 1;
        self.sq_pos += err * err;
        self.sq_head += herr * herr;
        self.max_pos = self.max_pos.max(err);
        self.max_head = self.max_head.max(herr);
    }

    pub fn score(&self) -> VisionScore {
        let answered_frames = || self.frames.values().filter(|f| f.values().any(|e| e.4));
        let visible: u64 = answered_frames()
            .map(|f| f.values().filter(|e| e.3).count() as u64)
            .sum();
        let answered: u64 = answered_frames()
            .map(|f| f.values().filter(|e| e.3 && e.4).count() as u64)
            .sum();
        let n = self.n.max(1) as f64;
        let r6 = |x: f64| (x * 1e6).round() / 1e6;
        let out = self.robot_frames(|_, e| !e.3);
        let missed = self.robot_frames(|answered, e| answered && e.3 && !e.4);
        VisionScore {
            frames: self.frames.len() as u64,
            poses: self.poses,
            frames_answered: answered_frames().count() as u64,
            position_rms_m: r6((self.sq_pos / n).sqrt()),
            position_max_m: r6(self.max_pos),
            heading_rms_deg: r6((self.sq_head / n).sqrt()),
            heading_max_deg: r6(self.max_head),
            detection_rate: if visible == 0 {
                0.0
            } else {
                r6(answered as f64 / visible as f64)
            },
            false_positives: self.false_positives,
            out_of_view: out,
            missed,
        }
    }

    /// Per robot, the frames in which `pick(answered, entry)` holds for its entry,
    /// `answered` saying whether the frame got a matched pose.
    fn robot_frames(&self, pick: impl Fn(bool, &Entry) -> bool) -> Vec<RobotFrames> {
        let mut out: BTreeMap<u32, RobotFrames> = BTreeMap::new();
        for (&k, f) in &self.frames {
            let t = k as f64 / 1e4;
            let answered = f.values().any(|e| e.4);
            for (&id, _) in f.iter().filter(|(_, e)| pick(answered, e)) {
                let o = out.entry(id).or_insert(RobotFrames {
                    id,
                    frames: 0,
                    first_s: t,
                    last_s: t,
                });
                o.frames += 1;
                o.last_s = t;
            }
        }
        out.into_values().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socioform_wire::SCHEMA;

    fn pose(id: u32, stamp: f64, x: f64) -> RobotPose {
        RobotPose {
            schema: SCHEMA,
            stamp,
            id,
            x,
            y: 0.0,
            theta: 0.0,
            vx: 0.0,
            vy: 0.0,
            quality: 1.0,
        }
    }

    #[test]
    fn poses_are_scored_against_their_frame() {
        let mut s = Scorer::default();
        s.note_frame(
            0.1,
            &[
                (1, 1.0, 0.0, 0.0, true),
                (2, 5.0, 0.0, 0.0, true),
                (3, 9.0, 0.0, 0.0, false),
            ],
        );
        s.note_frame(0.2, &[(1, 1.0, 0.0, 0.0, true)]);
        s.note_pose(&pose(1, 0.1, 1.003));
        s.note_pose(&pose(2, 0.1, 5.5)); // too far: a false positive
        s.note_pose(&pose(3, 0.1, 9.0)); // not in view
        s.note_pose(&pose(1, 0.3, 1.0)); // no frame then
        let v = s.score();
        assert_eq!(v.frames, 2);
        assert_eq!(v.frames_answered, 1);
        assert_eq!(v.poses, 4);
        assert!((v.position_rms_m - 0.003).abs() < 1e-9);
        assert_eq!(v.false_positives, 3);
        assert!((v.detection_rate - 0.5).abs() < 1e-9);
        assert_eq!(
            v.out_of_view,
            vec![RobotFrames {
                id: 3,
                frames: 1,
                first_s: 0.1,
                last_s: 0.1
            }]
        );
        // R2 was in view at 0.1 s and its only pose was too far; the frame at
        // 0.2 s was not answered at all, so R1's miss there is not counted.
        assert_eq!(
            v.missed,
            vec![RobotFrames {
                id: 2,
                frames: 1,
                first_s: 0.1,
                last_s: 0.1
            }]
        );
    }

    #[test]
    fn the_robots_in_view_and_not_found_are_named_with_their_frames() {
        let mut s = Scorer::default();
        for t in [0.1, 0.2, 0.3, 0.4] {
            s.note_frame(t, &[(1, 0.0, 0.0, 0.0, true), (2, 5.0, 0.0, 0.0, true)]);
        }
        for t in [0.1, 0.2, 0.3, 0.4] {
            s.note_pose(&pose(1, t, 0.0));
        }
        s.note_pose(&pose(2, 0.3, 5.0));
        let v = s.score();
        assert!((v.detection_rate - 5.0 / 8.0).abs() < 1e-9, "{v:?}");
        assert_eq!(v.missed.len(), 1, "{v:?}");
        let m = &v.missed[0];
        assert_eq!((m.id, m.frames), (2, 3));
        assert!(
            (m.first_s - 0.1).abs() < 1e-9 && (m.last_s - 0.4).abs() < 1e-9,
            "{m:?}"
        );
        assert!(v.out_of_view.is_empty());
    }

    #[test]
    fn the_frames_a_robot_was_out_of_view_are_counted_from_the_first_to_the_last() {
        let mut s = Scorer::default();
        for (t, seen) in [
            (0.1, true),
            (0.2, false),
            (0.3, false),
            (0.4, true),
            (0.5, false),
        ] {
            s.note_frame(t, &[(1, 0.0, 0.0, 0.0, true), (2, 9.0, 0.0, 0.0, seen)]);
        }
        let v = s.score();
        assert_eq!(v.out_of_view.len(), 1, "{v:?}");
        let o = &v.out_of_view[0];
        assert_eq!((o.id, o.frames), (2, 3));
        assert!(
            (o.first_s - 0.2).abs() < 1e-9 && (o.last_s - 0.5).abs() < 1e-9,
            "{o:?}"
        );
        // Seen throughout: nothing to report.
        let mut s = Scorer::default();
        s.note_frame(0.1, &[(1, 0.0, 0.0, 0.0, true)]);
        assert!(s.score().out_of_view.is_empty());
    }
}
