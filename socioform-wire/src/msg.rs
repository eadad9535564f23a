//! The message types. Every message carries `schema` (the version, [`crate::SCHEMA`])
//! and `stamp` (seconds: simulated time when a simulation clock runs, else wall
//! time since the Unix epoch). Positions are metres in the world frame, angles
//! radians, velocities m/s.

use serde::{Deserialize, Serialize};

use crate::codec::{bounded, finite, WireError};

/// What every message can tell of itself for the codec.
pub trait Message: Serialize + for<'de> Deserialize<'de> {
    /// A name for logs and counters.
    const KIND: &'static str;
    fn schema(&self) -> u32;
    fn stamp(&self) -> f64;
    /// Every number finite and within its range.
    fn check(&self) -> Result<(), WireError>;
}

macro_rules! message {
    ($t:ident, $kind:literal, [$($f:ident),*]) => {
        impl Message for $t {
            const KIND: &'static str = $kind;
            fn schema(&self) -> u32 {
                self.schema
            }
            fn stamp(&self) -> f64 {
                self.stamp
            }
            fn check(&self) -> Result<(), WireError> {
                bounded("stamp", self.stamp, crate::codec::MAX_ABS_STAMP)?;
                $(bounded(stringify!($f), self.$f, crate::codec::MAX_ABS_VALUE)?;)*
                self.extra_check()
            }
        }
    };
}

/// `<ns>/vlm/robot/<id>/pose`: where the localization module sees a robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotPose {
    pub schema: u32,
    pub stamp: f64,
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub vx: f64,
    pub vy: f64,
    /// 0 (useless) to 1 (certain).
    pub quality: f64,
}
message!(RobotPose, "robot-pose", [x, y, theta, vx, vy, quality]);
impl RobotPose {
    fn extra_check(&self) -> Result<(), WireError> {
        if !(0.0..=1.0).contains(&self.quality) {
            return Err(WireError::OutOfRange {
                field: "quality",
                value: self.quality,
            });
        }
        Ok(())
    }
}

/// `<ns>/vlm/obstacle/<id>/pose`: a round obstacle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObstaclePose {
    pub schema: u32,
    pub stamp: f64,
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub radius: f64,
}
message!(ObstaclePose, "obstacle-pose", [x, y, radius]);
impl ObstaclePose {
    fn extra_check(&self) -> Result<(), WireError> {
        if !(self.radius > 0.0 && self.radius <= 100.0) {
            return Err(WireError::OutOfRange {
                field: "radius",
                value: self.radius,
            });
        }
        Ok(())
    }
}

/// `<ns>/vc/<group>/state`: a group's virtual center.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VcState {
    pub schema: u32,
    pub stamp: f64,
    pub group: String,
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    pub vx: f64,
    pub vy: f64,
    pub yaw_rate: f64,
    pub finished: bool,
}
message!(VcState, "vc-state", [x, y, heading, vx, vy, yaw_rate]);
impl VcState {
    fn extra_check(&self) -> Result<(), WireError> {
        Ok(())
    }
}

/// `<ns>/vc/<group>/ref/<id>`: a robot's reference r_i^d and ṙ_i^d.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    pub schema: u32,
    pub stamp: f64,
    pub group: String,
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub vx: f64,
    pub vy: f64,
}
message!(Reference, "reference", [x, y, vx, vy]);
impl Reference {
    fn extra_check(&self) -> Result<(), WireError> {
        Ok(())
    }
}

/// `<ns>/robot/<id>/state`: an agent's information state, for its neighbours and tools.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RobotState {
    pub schema: u32,
    pub stamp: f64,
    pub id: u32,
    /// The pose the control step used.
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// r_i − r_i^d, so that `x − ex, y − ey` is the reference r_i^d the step
    /// tracked (a neighbour carries it forward at `ix, iy` to a newer pose of this
    /// robot); 0 when the state reports no decision ("waiting", "blind").
    pub ex: f64,
    pub ey: f64,
    /// The velocity the step follows (u_i after the safety layer).
    pub vx: f64,
    pub vy: f64,
    /// The robot's plan: the velocity of its reference, ṙ_i^d (0 while "holding").
    pub ix: f64,
    pub iy: f64,
    /// "tracking", "holding", "blind", "degraded", "waiting".
    pub mode: String,
    /// The neighbours whose states entered the consensus sum.
    pub neighbours_heard: Vec<u32>,
    /// Messages dropped so far by this agent (malformed, stale, unknown).
    pub dropped: u64,
}
message!(
    RobotState,
    "robot-state",
    [x, y, theta, ex, ey, vx, vy, ix, iy]
);
impl RobotState {
    fn extra_check(&self) -> Result<(), WireError> {
        Ok(())
    }
}

/// `<ns>/robot/<id>/cmd`: one walking command in the robot's frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepCmd {
    pub schema: u32,
    pub stamp: f64,
    pub id: u32,
    pub step_x: f64,
    pub step_y: f64,
    pub step_theta: f64,
    pub period: f64,
    /// The stamp of the pose this command answers.
    pub answers: f64,
}
message!(StepCmd, "step-cmd", [step_x, step_y, step_theta, period]);
impl StepCmd {
    /// Robot `id`'s command carrying `step`, stamped `stamp` and answering the
    /// pose of instant `answers`.
    pub fn of(
        id: u32,
        stamp: f64,
        answers: f64,
        step: &socioform_core::walking::StepCommand,
    ) -> StepCmd {
        StepCmd {
            schema: crate::SCHEMA,
            stamp,
            id,
            step_x: step.step_x,
            step_y: step.step_y,
            step_theta: step.step_theta,
            period: step.period,
            answers,
        }
    }

    /// The step it carries, as the core's walking model takes it (not yet
    /// saturated: a robot bridge applies [`StepCommand::saturated`]).
    ///
    /// [`StepCommand::saturated`]: socioform_core::walking::StepCommand::saturated
    pub fn step(&self) -> socioform_core::walking::StepCommand {
        socioform_core::walking::StepCommand {
            step_x: self.step_x,
            step_y: self.step_y,
            step_theta: self.step_theta,
            period: self.period,
        }
    }

    fn extra_check(&self) -> Result<(), WireError> {
        // A stamp, bounded as stamps are (wall time is about 2e9 s).
        bounded("answers", self.answers, crate::codec::MAX_ABS_STAMP)?;
        if self.period.is_nan() || self.period <= 0.0 {
            return Err(WireError::OutOfRange {
                field: "period",
                value: self.period,
            });
        }
        Ok(())
    }
}

/// `<ns>/sim/robot/<id>/truth`: the simulator's ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Truth {
    pub schema: u32,
    pub stamp: f64,
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub vx: f64,
    pub vy: f64,
}
message!(Truth, "truth", [x, y, theta, vx, vy]);
impl Truth {
    fn extra_check(&self) -> Result<(), WireError> {
        Ok(())
    }
}

/// `<ns>/sim/clock`: the simulation clock, which every process follows when it runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    pub schema: u32,
    /// Simulated time (s).
    pub stamp: f64,
    /// Simulated seconds per wall second.
    pub time_scale: f64,
    /// False while the simulator waits for the lab to gather, and once it has ended.
    pub running: bool,
}
message!(Clock, "clock", [time_scale]);
impl Clock {
    fn extra_check(&self) -> Result<(), WireError> {
        if !(self.time_scale > 0.0 && self.time_scale <= 1000.0) {
            return Err(WireError::OutOfRange {
                field: "time_scale",
                value: self.time_scale,
            });
        }
        Ok(())
    }
}

/// Most entries one batch ([`PoseBatch`], [`CmdBatch`]) may carry; a lab with
/// more robots sends several batches.
pub const MAX_BATCH: usize = 256;

/// Checks the entries of a batch: each passes its own message's checks, carries
/// this crate's schema version, and no id repeats.
fn check_entries<M: Message>(
    kind: &'static str,
    entries: &[M],
    id: impl Fn(&M) -> u32,
) -> Result<(), WireError> {
    if entries.len() > MAX_BATCH {
        return Err(WireError::OutOfRange {
            field: "entries",
            value: entries.len() as f64,
        });
    }
    let mut seen = std::collections::HashSet::with_capacity(entries.len());
    for m in entries {
        if m.schema() != crate::SCHEMA {
            return Err(WireError::WrongSchema {
                found: m.schema(),
                expected: crate::SCHEMA,
            });
        }
        m.check()?;
        if !seen.insert(id(m)) {
            return Err(WireError::Malformed {
                kind,
                message: format!("id {} repeats", id(m)),
            });
        }
    }
    Ok(())
}

/// `<ns>/vlm/poses`: every pose of one localization instant in one message (a
/// camera frame's markers, or one simulated instant), published by the localizer
/// just before the same poses on their own keys. A consumer that hears every robot
/// (an agent) answers the whole instant from one message instead of one per
/// robot; the per-robot keys stay for tools and anyone who localizes by
/// themselves. At most [`MAX_BATCH`] robots and as many obstacles per message.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseBatch {
    pub schema: u32,
    pub stamp: f64,
    pub robots: Vec<RobotPose>,
    pub obstacles: Vec<ObstaclePose>,
}
message!(PoseBatch, "pose-batch", []);
impl PoseBatch {
    /// The poses of one instant as batches of at most [`MAX_BATCH`] robots and as
    /// many obstacles each; none if there are no poses.
    pub fn split(stamp: f64, robots: &[RobotPose], obstacles: &[ObstaclePose]) -> Vec<PoseBatch> {
        let n = robots.len().max(obstacles.len()).div_ceil(MAX_BATCH);
        (0..n)
            .map(|k| {
                let part = |len: usize| (k * MAX_BATCH).min(len)..((k + 1) * MAX_BATCH).min(len);
                PoseBatch {
                    schema: crate::SCHEMA,
                    stamp,
                    robots: robots[part(robots.len())].to_vec(),
                    obstacles: obstacles[part(obstacles.len())].to_vec(),
                }
            })
            .collect()
    }

    fn extra_check(&self) -> Result<(), WireError> {
        check_entries(Self::KIND, &self.robots, |m| m.id)?;
        check_entries(Self::KIND, &self.obstacles, |m| m.id)
    }
}

/// `<ns>/agent/<host>/cmds`: the commands of one decision of an agent process that
/// hosts several robots (`agent --ids`; `<host>` is its lowest id), published just
/// before the same commands on `<ns>/robot/<id>/cmd`, so that sim-world hears a
/// whole tick's answers in one message. At most [`MAX_BATCH`] commands.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CmdBatch {
    pub schema: u32,
    pub stamp: f64,
    pub cmds: Vec<StepCmd>,
}
message!(CmdBatch, "cmd-batch", []);
impl CmdBatch {
    fn extra_check(&self) -> Result<(), WireError> {
        check_entries(Self::KIND, &self.cmds, |m| m.id)
    }
}

/// Most robots an [`Adjacency`] may name.
pub const MAX_ADJACENCY_ROBOTS: usize = 1024;

/// `<ns>/config/adjacency`: the communication graph, changed at run time (an
/// operator, a test). `ids` names the rows and columns of `adjacency` in order;
/// entry (i, j) is a_ij ≥ 0, the weight with which robot `ids[i]` hears robot
/// `ids[j]` in its consensus sum (0: not a neighbour). Each agent takes its own
/// row; the diagonal is 0.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Adjacency {
    pub schema: u32,
    pub stamp: f64,
    pub ids: Vec<u32>,
    pub adjacency: Vec<Vec<f64>>,
}
message!(Adjacency, "adjacency", []);
impl Adjacency {
    fn extra_check(&self) -> Result<(), WireError> {
        let n = self.ids.len();
        if n == 0 || n > MAX_ADJACENCY_ROBOTS {
            return Err(WireError::OutOfRange {
                field: "ids",
                value: n as f64,
            });
        }
        let mut seen = std::collections::HashSet::new();
        if !self.ids.iter().all(|id| seen.insert(*id)) {
            return Err(WireError::Malformed {
                kind: "adjacency",
                message: "ids repeat".into(),
            });
        }
        if self.adjacency.len() != n || self.adjacency.iter().any(|row| row.len() != n) {
            return Err(WireError::Malformed {
                kind: "adjacency",
                message: format!("adjacency is not {n} × {n}, one row and column per id"),
            });
        }
        for (i, row) in self.adjacency.iter().enumerate() {
            for (j, &a) in row.iter().enumerate() {
                finite("adjacency", a)?;
                if !(0.0..=1000.0).contains(&a) || (i == j && a != 0.0) {
                    return Err(WireError::OutOfRange {
                        field: "adjacency",
                        value: a,
                    });
                }
            }
        }
        Ok(())
    }

    /// Robot `id`'s neighbours and weights (its row, zeros left out), or `None` if
    /// the graph does not name it.
    pub fn neighbours_of(&self, id: u32) -> Option<Vec<(u32, f64)>> {
        let i = self.ids.iter().position(|&k| k == id)?;
        Some(
            self.adjacency[i]
                .iter()
                .zip(&self.ids)
                .filter(|(&a, _)| a > 0.0)
                .map(|(&a, &j)| (j, a))
                .collect(),
        )
    }
}

#[cfg(test)]
mod adjacency_tests {
    use super::*;
    use crate::{decode, encode, SCHEMA};

    fn graph(adjacency: Vec<Vec<f64>>) -> Adjacency {
        Adjacency {
            schema: SCHEMA,
            stamp: 1.0,
            ids: vec![1, 2, 3],
            adjacency,
        }
    }

    #[test]
    fn an_adjacency_round_trips_and_gives_each_robot_its_row() {
        let g = graph(vec![
            vec![0.0, 1.0, 0.0],
            vec![1.0, 0.0, 0.5],
            vec![0.0, 0.5, 0.0],
        ]);
        let back: Adjacency = decode(&encode(&g)).expect("decodes");
        assert_eq!(back, g);
        assert_eq!(g.neighbours_of(2), Some(vec![(1, 1.0), (3, 0.5)]));
        assert_eq!(g.neighbours_of(1), Some(vec![(2, 1.0)]));
        assert_eq!(g.neighbours_of(9), None);
    }

    #[test]
    fn a_bad_adjacency_is_refused() {
        let refused = |g: Adjacency| decode::<Adjacency>(&encode(&g)).is_err();
        assert!(refused(graph(vec![vec![0.0; 3]; 2])), "too few rows");
        assert!(refused(graph(vec![vec![0.0; 2]; 3])), "too few columns");
        let mut g = graph(vec![vec![0.0; 3]; 3]);
        g.adjacency[0][1] = -1.0;
        assert!(refused(g.clone()), "negative weight");
        g.adjacency[0][1] = f64::NAN;
        assert!(refused(g.clone()), "NaN");
        g.adjacency[0][1] = 0.0;
        g.adjacency[1][1] = 1.0;
        assert!(refused(g.clone()), "a robot its own neighbour");
        g.adjacency[1][1] = 0.0;
        g.ids = vec![1, 1, 2];
        assert!(refused(g.clone()), "repeated ids");
        g.ids = vec![];
        g.adjacency = vec![];
        assert!(refused(g), "empty");
    }
}

#[cfg(test)]
mod batch_tests {
    use super::*;
    use crate::{decode, encode, SCHEMA};

    fn pose(id: u32) -> RobotPose {
        RobotPose {
            schema: SCHEMA,
            stamp: 2.0,
            id,
            x: 1.0,
            y: 2.0,
            theta: 0.0,
            vx: 0.1,
            vy: 0.0,
            quality: 1.0,
        }
    }

    fn cmd(id: u32) -> StepCmd {
        StepCmd {
            schema: SCHEMA,
            stamp: 2.0,
            id,
            step_x: 0.05,
            step_y: 0.0,
            step_theta: 0.0,
            period: 0.5,
            answers: 2.0,
        }
    }

    #[test]
    fn a_command_carries_its_step() {
        let c = StepCmd {
            step_y: -0.02,
            step_theta: 0.1,
            ..cmd(3)
        };
        let s = c.step();
        assert_eq!(
            (s.step_x, s.step_y, s.step_theta, s.period),
            (0.05, -0.02, 0.1, 0.5)
        );
    }

    fn batch(robots: Vec<RobotPose>) -> PoseBatch {
        PoseBatch {
            schema: SCHEMA,
            stamp: 2.0,
            robots,
            obstacles: vec![ObstaclePose {
                schema: SCHEMA,
                stamp: 2.0,
                id: 1,
                x: 0.0,
                y: 0.0,
                radius: 0.15,
            }],
        }
    }

    #[test]
    fn batches_round_trip_and_a_full_one_fits_the_payload_limit() {
        let b = batch((1..=MAX_BATCH as u32).map(pose).collect());
        let bytes = encode(&b);
        assert!(bytes.len() < crate::MAX_JSON_BYTES, "{} bytes", bytes.len());
        assert_eq!(decode::<PoseBatch>(&bytes), Ok(b));
        let c = CmdBatch {
            schema: SCHEMA,
            stamp: 2.0,
            cmds: (1..=MAX_BATCH as u32).map(cmd).collect(),
        };
        let bytes = encode(&c);
        assert!(bytes.len() < crate::MAX_JSON_BYTES, "{} bytes", bytes.len());
        assert_eq!(decode::<CmdBatch>(&bytes), Ok(c));
    }

    #[test]
    fn an_instant_splits_into_batches_that_each_decode() {
        let robots: Vec<RobotPose> = (1..=2 * MAX_BATCH as u32 + 3).map(pose).collect();
        let obstacles = batch(vec![]).obstacles;
        let parts = PoseBatch::split(2.0, &robots, &obstacles);
        assert_eq!(parts.len(), 3);
        let back: Vec<RobotPose> = parts.iter().flat_map(|b| b.robots.clone()).collect();
        assert_eq!(back, robots);
        assert_eq!(parts.iter().map(|b| b.obstacles.len()).sum::<usize>(), 1);
        for b in &parts {
            assert!(decode::<PoseBatch>(&encode(b)).is_ok());
        }
        assert!(PoseBatch::split(2.0, &[], &[]).is_empty());
        assert_eq!(PoseBatch::split(2.0, &[], &obstacles).len(), 1);
    }

    #[test]
    fn a_batch_with_one_bad_entry_is_refused_whole() {
        let cause = |b: &PoseBatch| decode::<PoseBatch>(&encode(b)).map_err(|e| e.cause());
        let mut b = batch(vec![pose(1), pose(2)]);
        assert!(cause(&b).is_ok());
        b.robots[1].x = f64::NAN;
        assert_eq!(cause(&b), Err("malformed"), "NaN encodes as null");
        b.robots[1].x = 1e300;
        assert_eq!(cause(&b), Err("out-of-range"));
        b.robots[1].x = 0.0;
        b.robots[1].quality = 2.0;
        assert_eq!(cause(&b), Err("out-of-range"));
        b.robots[1].quality = 1.0;
        b.robots[1].schema = 2;
        assert_eq!(cause(&b), Err("wrong-schema"));
        b.robots[1].schema = SCHEMA;
        b.robots[1].id = 1;
        assert_eq!(cause(&b), Err("malformed"), "a repeated id");
        b.robots[1].id = 2;
        b.obstacles[0].radius = -1.0;
        assert_eq!(cause(&b), Err("out-of-range"));
        let big = batch((1..=MAX_BATCH as u32 + 1).map(pose).collect());
        assert!(
            decode::<PoseBatch>(&encode(&big)).is_err(),
            "too many entries"
        );
        let mut c = CmdBatch {
            schema: SCHEMA,
            stamp: 2.0,
            cmds: vec![cmd(1), cmd(2)],
        };
        c.cmds[0].period = 0.0;
        assert_eq!(
            decode::<CmdBatch>(&encode(&c)).map_err(|e| e.cause()),
            Err("out-of-range")
        );
    }
}
