//! The message types. Every message carries `schema` (the version, [`crate::SCHEMA`])
//! and `stamp` (seconds: simulated time when a simulation clock runs, else wall
//! time since the Unix epoch). Positions are metres in the world frame, angles
//! radians, velocities m/s.

use serde::{Deserialize, Serialize};

use crate::codec::{bounded, WireError};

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
