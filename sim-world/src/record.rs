//! The run's recording, `recording.mcap` (see `socioform-record`): what sim-world
//! writes into it, in both worlds.
//!
//! - In process ([`RunRecording::instant`] and [`RunRecording::decisions`]): the
//!   messages the live lab would carry, synthesized from the simulation at every
//!   step: truth, poses, references, virtual centers, the clock, obstacles (once a
//!   simulated second), and every robot's state and command.
//! - Live ([`RunRecording::truth`] and [`record_bus`]): the truth sim-world
//!   publishes, once per simulated instant, and every payload heard on `<ns>/**`
//!   on its key's channel (its own truth excepted, which would repeat the first).
//!
//! Both also write the scene channel for Foxglove's 3D panel. The truth channel
//! holds the world at every step the metrics observe, so `sim-world score`
//! recomputes the same report from it.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::{Arc, Mutex};

use anyhow::Context;
use socioform_core::social_force::Obstacle;
use socioform_record::scene::{Scene, SceneCenter, SceneObstacle, SceneRobot};
use socioform_record::{Group, RecordingWriter};
use socioform_wire::{
    Clock, Keys, ObstaclePose, Reference, RobotPose, RobotState, StepCmd, VcState, SCHEMA,
};

use crate::world::World;

/// Metadata keys of the `socioform.run` record.
pub mod meta {
    /// The scenario's TOML text, whole.
    pub const SCENARIO_TOML: &str = "scenario_toml";
    /// Where the scenario came from (a file name).
    pub const SCENARIO_ORIGIN: &str = "scenario_origin";
    /// "in-process" or "live".
    pub const MODE: &str = "mode";
    /// "exact", "truth" or "vision".
    pub const LOCALIZATION: &str = "localization";
    /// The key namespace.
    pub const NAMESPACE: &str = "namespace";
}

/// The scenario a run was made from, as text, so a recording can be re-scored.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ScenarioSource {
    pub toml: String,
    pub origin: String,
}

impl ScenarioSource {
    /// Reads a scenario file's text.
    pub fn read(path: &Path) -> anyhow::Result<ScenarioSource> {
        Ok(ScenarioSource {
            toml: std::fs::read_to_string(path)
                .with_context(|| format!("read {}", path.display()))?,
            origin: path.display().to_string(),
        })
    }
}

/// One robot's safety circle in the scene: half the gap at which the robot–robot
/// term starts, so two circles touch when two robots begin to push each other.
pub fn safety_radius(world: &World) -> f64 {
    let p = &world.scenario.params;
    p.body_radius + 0.5 * p.robot_safe_gap
}

/// Simulated seconds between two camera frames kept in a live recording.
pub const CAMERA_EVERY_S: f64 = 1.0;

/// How far (simulated s) a camera frame heard may be stamped ahead of the
/// world's newest instant recorded and still be kept: one put while the world
/// steps on (the frame of the instant just stepped to).
pub const CAMERA_AHEAD_S: f64 = 1.0;

/// The recording of one run.
pub struct RunRecording {
    writer: RecordingWriter,
    keys: Keys,
    next_obstacles_t: f64,
    next_camera_t: f64,
    /// The world's newest instant recorded: a camera frame stamped ahead of it is
    /// no frame of this run's (sim-world renders the instant it is at).
    world_t: f64,
    scene_every: u64,
    instants: u64,
}

impl RunRecording {
    /// Creates `<out>/recording.mcap`.
    pub fn create(
        out: &Path,
        keys: &Keys,
        source: Option<&ScenarioSource>,
        mode: &str,
        localization: &str,
        robots: usize,
    ) -> anyhow::Result<RunRecording> {
        let mut m = BTreeMap::new();
        if let Some(s) = source {
            m.insert(meta::SCENARIO_TOML.to_string(), s.toml.clone());
            m.insert(meta::SCENARIO_ORIGIN.to_string(), s.origin.clone());
        }
        m.insert(meta::MODE.to_string(), mode.to_string());
        m.insert(meta::LOCALIZATION.to_string(), localization.to_string());
        m.insert(meta::NAMESPACE.to_string(), keys.namespace().to_string());
        let path = out.join(socioform_record::FILE_NAME);
        let writer = RecordingWriter::create(&path, keys.namespace(), &m)
            .with_context(|| format!("create {}", path.display()))?;
        Ok(RunRecording {
            writer,
            keys: keys.clone(),
            next_obstacles_t: 0.0,
            next_camera_t: f64::NEG_INFINITY,
            world_t: 0.0,
            // A scene update carries every robot: above 25 robots, fewer updates.
            scene_every: (robots as u64).div_ceil(25).max(1),
            instants: 0,
        })
    }

    /// The writer, e.g. for camera frames or a live view.
    pub fn writer(&mut self) -> &mut RecordingWriter {
        &mut self.writer
    }

    /// Records the truth of every robot at the world's instant, and the scene.
    pub fn truth(&mut self, world: &World) -> anyhow::Result<()> {
        let t = world.t;
        self.world_t = self.world_t.max(t);
        for r in &world.robots {
            let m = r.truth(t);
            self.writer.write_message(&self.keys.sim_truth(r.id), &m)?;
        }
        if self.instants % self.scene_every == 0 {
            self.writer.write_scene(&scene(world))?;
        }
        self.instants += 1;
        Ok(())
    }

    /// In process: every message the live lab carries for the world's instant
    /// (truth, poses, references, virtual centers, clock, obstacles, scene).
    pub fn instant(&mut self, world: &World) -> anyhow::Result<()> {
        let t = world.t;
        self.world_t = self.world_t.max(t);
        let s = &world.scenario;
        self.writer.write_message(
            &self.keys.sim_clock(),
            &Clock {
                schema: SCHEMA,
                stamp: t,
                time_scale: 1.0,
                running: true,
            },
        )?;
        self.truth(world)?;
        for r in &world.robots {
            let m = RobotPose {
                schema: SCHEMA,
                stamp: t,
                id: r.id,
                x: r.pose.x,
                y: r.pose.y,
                theta: r.pose.theta,
                vx: r.perceived_velocity.x,
                vy: r.perceived_velocity.y,
                quality: 1.0,
            };
            self.writer.write_message(&self.keys.robot_pose(r.id), &m)?;
        }
        for g in &s.groups {
            let c = g.path.state(t - g.start_time);
            let m = VcState {
                schema: SCHEMA,
                stamp: t,
                group: g.name.clone(),
                x: c.position.x,
                y: c.position.y,
                heading: c.heading,
                vx: c.velocity.x,
                vy: c.velocity.y,
                yaw_rate: c.yaw_rate,
                finished: c.finished,
            };
            self.writer
                .write_message(&self.keys.vc_state(&g.name), &m)?;
        }
        for (i, r) in world.robots.iter().enumerate() {
            let g = &s.groups[s.robots[i].group].name;
            let rf = world.references()[i];
            let m = Reference {
                schema: SCHEMA,
                stamp: t,
                group: g.clone(),
                id: r.id,
                x: rf.position.x,
                y: rf.position.y,
                vx: rf.velocity.x,
                vy: rf.velocity.y,
            };
            self.writer.write_message(&self.keys.vc_ref(g, r.id), &m)?;
        }
        if t + 1e-9 >= self.next_obstacles_t {
            self.next_obstacles_t += 1.0;
            for (o, spec) in world.shapes().iter().zip(&s.obstacles) {
                if let Obstacle::Circle { center, radius } = *o {
                    let m = ObstaclePose {
                        schema: SCHEMA,
                        stamp: t,
                        id: spec.id,
                        x: center.x,
                        y: center.y,
                        radius,
                    };
                    self.writer
                        .write_message(&self.keys.obstacle_pose(spec.id), &m)?;
                }
            }
        }
        Ok(())
    }

    /// In process, after a step of `dt`: every robot's state and command, stamped
    /// with the instant they were decided at (the step's start), as agents publish them.
    pub fn decisions(&mut self, world: &World, dt: f64) -> anyhow::Result<()> {
        let t0 = world.t - dt;
        let s = &world.scenario;
        for (i, r) in world.robots.iter().enumerate() {
            let Some(out) = &r.last else { continue };
            let heard: Vec<u32> = s.neighbours[i]
                .iter()
                .map(|&(j, _)| world.robots[j].id)
                .collect();
            let plan = s.reference(i, t0).velocity;
            let state = RobotState {
                schema: SCHEMA,
                stamp: t0,
                id: r.id,
                x: r.pose.x,
                y: r.pose.y,
                theta: r.pose.theta,
                ex: out.error.x,
                ey: out.error.y,
                vx: out.desired.x,
                vy: out.desired.y,
                ix: plan.x,
                iy: plan.y,
                mode: "tracking".into(),
                neighbours_heard: heard,
                dropped: 0,
            };
            self.writer
                .write_message(&self.keys.robot_state(r.id), &state)?;
            let cmd = StepCmd::of(r.id, t0, t0, &r.command);
            self.writer
                .write_message(&self.keys.robot_cmd(r.id), &cmd)?;
        }
        Ok(())
    }

    /// Records a payload heard on Zenoh, unless it is sim-world's own truth. Camera
    /// frames (`<ns>/sim/camera`, vision runs) are recorded as `foxglove.RawImage`,
    /// one every [`CAMERA_EVERY_S`] of the frames' clock: a 1280×720 frame is
    /// 0.9 MB, so every frame would make a paper run's recording 700 MB.
    pub fn heard(&mut self, key: &str, payload: &[u8]) -> anyhow::Result<bool> {
        // Truth is recorded from the world itself; a batch repeats what its entries'
        // own keys carry, which are recorded.
        if self.writer.is_finished()
            || Group::of(self.keys.namespace(), key) == Some(Group::Truth)
            || key == self.keys.pose_batch()
            || self.keys.chunk_at(key, 0) == Some("agent")
        {
            return Ok(false);
        }
        if key == self.keys.sim_camera() {
            let Ok(f) = socioform_wire::camera::decode_frame(payload) else {
                return Ok(false);
            };
            let h = &f.header;
            if h.encoding != socioform_wire::camera::MONO8
                || h.step != h.width
                || h.stamp < self.next_camera_t
                || h.stamp > self.world_t + CAMERA_AHEAD_S
            {
                return Ok(false);
            }
            self.next_camera_t = h.stamp + CAMERA_EVERY_S;
            self.writer.write_raw_image_mono8(
                key,
                h.stamp,
                &h.frame_id,
                h.width,
                h.height,
                &f.data,
            )?;
            return Ok(true);
        }
        Ok(self.writer.write_key(key, payload)?)
    }

    /// Closes the open chunk if a second has passed since the last.
    pub fn flush_if_due(&mut self) -> anyhow::Result<()> {
        Ok(self.writer.flush_if_due()?)
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> anyhow::Result<()> {
        self.close()
    }

    /// [`RunRecording::finish`] in place; later writes are refused.
    pub fn close(&mut self) -> anyhow::Result<()> {
        if self.writer.is_finished() {
            return Ok(());
        }
        let path = self.writer.path().display().to_string();
        tracing::info!(
            messages = self.writer.written(),
            refused = self.writer.refused(),
            "recording written to {path}"
        );
        self.writer
            .close()
            .with_context(|| format!("finish {path}"))
    }
}

/// The scene of the world's instant: bodies, safety circles, obstacles, references
/// and virtual centers.
pub fn scene(world: &World) -> Scene {
    let s = &world.scenario;
    let t = world.t;
    Scene {
        stamp: t,
        body_radius: s.params.body_radius,
        safety_radius: safety_radius(world),
        obstacle_safe_distance: s.params.obstacle_safe_distance,
        robots: world
            .robots
            .iter()
            .map(|r| SceneRobot {
                id: r.id,
                x: r.pose.x,
                y: r.pose.y,
                theta: r.pose.theta,
            })
            .collect(),
        obstacles: world
            .shapes()
            .iter()
            .zip(&s.obstacles)
            .map(|(o, spec)| match *o {
                Obstacle::Circle { center, radius } => SceneObstacle::Circle {
                    id: spec.id,
                    x: center.x,
                    y: center.y,
                    radius,
                },
                Obstacle::Wall { a, b } => SceneObstacle::Wall {
                    id: spec.id,
                    a: (a.x, a.y),
                    b: (b.x, b.y),
                },
            })
            .collect(),
        references: world
            .robots
            .iter()
            .zip(world.references())
            .map(|(r, rf)| (r.id, rf.position.x, rf.position.y))
            .collect(),
        centers: s
            .groups
            .iter()
            .filter(|g| g.members.len() > 1)
            .map(|g| {
                let c = g.path.state(t - g.start_time);
                SceneCenter {
                    group: g.name.clone(),
                    x: c.position.x,
                    y: c.position.y,
                    heading: c.heading,
                }
            })
            .collect(),
    }
}

/// Live: records every payload put on `<ns>/**` into `rec` (see [`RunRecording::heard`]).
pub async fn record_bus(
    bus: &socioform_net::Bus,
    keys: &Keys,
    rec: Arc<Mutex<RunRecording>>,
) -> anyhow::Result<zenoh::pubsub::Subscriber<()>> {
    let key = format!("{}/**", keys.namespace());
    bus.session
        .declare_subscriber(&key)
        .callback(move |sample| {
            if sample.kind() != zenoh::sample::SampleKind::Put {
                return;
            }
            let bytes = sample.payload().to_bytes();
            if let Ok(mut r) = rec.lock() {
                if let Err(e) = r.heard(sample.key_expr().as_str(), &bytes) {
                    tracing::warn!("recording: {e:#}");
                }
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribe {key}: {e}"))
}

/// The recording of a live run: the file, and the subscription that feeds it.
pub struct LiveRecording {
    rec: Arc<Mutex<RunRecording>>,
    sub: Option<zenoh::pubsub::Subscriber<()>>,
}

impl LiveRecording {
    /// Creates `<out>/recording.mcap` and starts recording `<ns>/**`; with `tee`,
    /// everything recorded is also sent there (the live view).
    pub async fn start(
        bus: &socioform_net::Bus,
        keys: &Keys,
        out: &Path,
        source: Option<&ScenarioSource>,
        localization: &str,
        robots: usize,
        tee: Option<Box<dyn socioform_record::Tee>>,
    ) -> anyhow::Result<LiveRecording> {
        let mut r = RunRecording::create(out, keys, source, "live", localization, robots)?;
        if let Some(t) = tee {
            r.writer().set_tee(t);
        }
        let rec = Arc::new(Mutex::new(r));
        let sub = record_bus(bus, keys, rec.clone()).await?;
        Ok(LiveRecording {
            rec,
            sub: Some(sub),
        })
    }

    /// Records the world's truth (and scene) at its instant.
    pub fn truth(&self, world: &World) -> anyhow::Result<()> {
        let mut r = self
            .rec
            .lock()
            .map_err(|_| anyhow::anyhow!("recording poisoned"))?;
        r.truth(world)
    }

    /// Stops recording and finishes the file.
    pub async fn finish(mut self) -> anyhow::Result<()> {
        if let Some(s) = self.sub.take() {
            let _ = s.undeclare().await;
        }
        let mut r = self
            .rec
            .lock()
            .map_err(|_| anyhow::anyhow!("recording poisoned"))?;
        r.close()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use socioform_wire::camera::{encode_frame, Frame};

    /// A camera frame stamped far ahead of the run (a foreign put) is not
    /// recorded, nor does it keep the run's own frames out for the rest of it.
    #[test]
    fn a_camera_frame_stamped_ahead_of_the_run_is_left_out_and_keeps_no_frame_out() {
        let out = std::env::temp_dir().join(format!(
            "socioform-record-camera-{}-{:?}",
            std::process::id(),
            std::thread::current().id()
        ));
        std::fs::create_dir_all(&out).expect("scratch dir");
        let keys = Keys::new("test").expect("keys");
        let mut rec =
            RunRecording::create(&out, &keys, None, "live", "vision", 1).expect("recording");
        let frame = |stamp: f64| encode_frame(&Frame::mono8(stamp, 1, "camera", 8, 4, vec![0; 32]));
        let key = keys.sim_camera();
        assert!(!rec.heard(&key, &frame(1e300)).expect("heard"));
        assert!(
            !rec.heard(&key, &frame(5.0)).expect("heard"),
            "ahead of t = 0"
        );
        assert!(
            rec.heard(&key, &frame(0.0)).expect("heard"),
            "the run's own frame"
        );
        assert!(
            !rec.heard(&key, &frame(0.5)).expect("heard"),
            "one a second"
        );
        assert!(rec.heard(&key, &frame(1.0)).expect("heard"));
        rec.finish().expect("finish");
        let _ = std::fs::remove_dir_all(&out);
    }
}
