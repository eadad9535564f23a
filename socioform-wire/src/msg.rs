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
    /// r_i − r_i^d.
    pub ex: f64,
    pub ey: f64,
    /// The velocity the step follows (u_i after the safety layer).
    pub vx: f64,
    pub vy: f64,
    /// The robot's plan: the velocity of its reference, ṙ_i^d.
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
