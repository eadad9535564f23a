//! The walking model (paper III.C, SPEC §2): a desired world-frame velocity becomes
//! NAO foot steps in the robot's own frame, within the step limits; a robot walks
//! like a pedestrian, turning toward where it wants to go and stepping mostly
//! forward.

use serde::{Deserialize, Serialize};

use crate::geometry::{rotate, wrap_angle, Pose, Vec2};
use crate::params::Params;

/// One walking command: the step to take, in the robot's frame (x forward, y to
/// the left), and the step's period.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StepCommand {
    /// Forward step (m), in [−max_step_backward, max_step_forward].
    pub step_x: f64,
    /// Sideways step to the left (m), in [−max_step_side, max_step_side].
    pub step_y: f64,
    /// Turn per step (rad), in [−max_step_turn, max_step_turn].
    pub step_theta: f64,
    /// Time of one step (s).
    pub period: f64,
}

impl StepCommand {
    /// Standing still.
    pub fn stand(period: f64) -> Self {
        StepCommand {
            step_x: 0.0,
            step_y: 0.0,
            step_theta: 0.0,
            period,
        }
    }

    pub fn is_stand(&self) -> bool {
        self.step_x == 0.0 && self.step_y == 0.0 && self.step_theta == 0.0
    }

    /// True if the command is finite and within the walking limits.
    pub fn within_limits(&self, p: &Params) -> bool {
        let tol = 1e-12;
        self.step_x.is_finite()
            && self.step_y.is_finite()
            && self.step_theta.is_finite()
            && self.period.is_finite()
            && self.period > 0.0
            && self.step_x <= p.max_step_forward + tol
            && self.step_x >= -p.max_step_backward - tol
            && self.step_y.abs() <= p.max_step_side + tol
            && self.step_theta.abs() <= p.max_step_turn + tol
    }

    /// The command brought within the limits: anything not finite becomes a stand,
    /// the translation is scaled down (keeping its direction) into the step box,
    /// the turn is clamped. This is what a robot bridge applies to whatever arrives.
    pub fn saturated(&self, p: &Params) -> StepCommand {
        let period = if self.period.is_finite() && self.period > 0.0 {
            self.period.clamp(0.05, 5.0)
        } else {
            p.step_period
        };
        if !(self.step_x.is_finite() && self.step_y.is_finite() && self.step_theta.is_finite()) {
            return StepCommand::stand(period);
        }
        let (x, y) = scale_into_box(self.step_x, self.step_y, p);
        StepCommand {
            step_x: x,
            step_y: y,
            step_theta: self.step_theta.clamp(-p.max_step_turn, p.max_step_turn),
            period,
        }
    }

    /// Walking speed in the robot's frame (m/s) and turn rate (rad/s).
    pub fn body_velocity(&self) -> (Vec2, f64) {
        (
            Vec2::new(self.step_x, self.step_y) / self.period,
            self.step_theta / self.period,
        )
    }
}

/// Scales (x, y) toward zero, keeping its direction, until it fits the step box.
fn scale_into_box(x: f64, y: f64, p: &Params) -> (f64, f64) {
    let mut k: f64 = 1.0;
    if x > p.max_step_forward {
        k = k.min(p.max_step_forward / x);
    }
    if x < -p.max_step_backward {
        k = k.min(p.max_step_backward / -x);
    }
    if y.abs() > p.max_step_side {
        k = k.min(p.max_step_side / y.abs());
    }
    let k = k.max(0.0);
    let (sx, sy) = (x * k, y * k);
    // Rounding must not leave the box.
    (
        sx.clamp(-p.max_step_backward, p.max_step_forward),
        sy.clamp(-p.max_step_side, p.max_step_side),
    )
}

/// Turns a desired world-frame velocity `u` into the next step for a robot at
/// `pose`. The robot turns toward the direction of `u` by at most one step's turn,
/// and steps the displacement `u · period` seen in its own frame, scaled into the
/// step box when it is too long (it then walks at its top speed in that direction).
/// Below the turn dead-band speed it does not turn.
pub fn plan_step(p: &Params, pose: &Pose, u: Vec2) -> StepCommand {
    let period = p.step_period;
    if !(pose.is_finite() && u.x.is_finite() && u.y.is_finite()) {
        return StepCommand::stand(period);
    }
    let speed = u.norm();
    let step_theta = if speed > p.turn_deadband_speed {
        let desired = u.y.atan2(u.x);
        wrap_angle(desired - pose.theta).clamp(-p.max_step_turn, p.max_step_turn)
    } else {
        0.0
    };
    let body = rotate(u * period, -pose.theta);
    let (step_x, step_y) = scale_into_box(body.x, body.y, p);
    StepCommand {
        step_x,
        step_y,
        step_theta,
        period,
    }
    .saturated(p)
}

/// Moves a robot by a command for `dt` seconds (a single-integrator walker): the
/// step is taken at the current heading, and the heading turns by the step's turn
/// at the same rate. Returns the new pose and the world velocity walked.
pub fn integrate(pose: &Pose, cmd: &StepCommand, dt: f64) -> (Pose, Vec2) {
    let (v_body, omega) = cmd.body_velocity();
    let v_world = rotate(v_body, pose.theta);
    let new = Pose {
        x: pose.x + v_world.x * dt,
        y: pose.y + v_world.y * dt,
        theta: wrap_angle(pose.theta + omega * dt),
    };
    (new, v_world)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_command_saturates_at_top_speed_in_its_direction() {
        let p = Params::paper();
        let c = plan_step(&p, &Pose::new(0.0, 0.0, 0.0), Vec2::new(1.0, 0.0));
        assert!((c.step_x - p.max_step_forward).abs() < 1e-12 && c.step_y == 0.0);
        let d = plan_step(&p, &Pose::new(0.0, 0.0, 0.0), Vec2::new(1.0, 1.0));
        assert!((d.step_x - d.step_y).abs() < 1e-12 && d.step_y <= p.max_step_side);
        assert!(d.step_theta > 0.0 && d.step_theta <= p.max_step_turn);
    }

    #[test]
    fn a_robot_turns_toward_where_it_walks_and_then_steps_forward() {
        let p = Params::paper();
        let mut pose = Pose::new(0.0, 0.0, 0.0);
        let u = Vec2::new(0.0, 0.1);
        for _ in 0..200 {
            let c = plan_step(&p, &pose, u);
            pose = integrate(&pose, &c, 0.1).0;
        }
        assert!(
            (pose.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-3,
            "{}",
            pose.theta
        );
        let c = plan_step(&p, &pose, u);
        assert!(c.step_y.abs() < 1e-6 && c.step_x > 0.0);
    }

    #[test]
    fn non_finite_commands_become_a_stand() {
        let p = Params::paper();
        let c = StepCommand {
            step_x: f64::NAN,
            step_y: 0.0,
            step_theta: 0.0,
            period: 0.5,
        };
        assert!(c.saturated(&p).is_stand());
        let c = plan_step(&p, &Pose::new(0.0, f64::INFINITY, 0.0), Vec2::new(0.1, 0.0));
        assert!(c.is_stand());
        let big = StepCommand {
            step_x: 1e300,
            step_y: -1e300,
            step_theta: 9.0,
            period: -1.0,
        };
        assert!(big.saturated(&p).within_limits(&p));
    }
}
