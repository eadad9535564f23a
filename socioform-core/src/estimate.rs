//! A robot's estimate of its own pose from the poses it hears: each pose blended
//! with where the robot's last command has carried the last estimate since (the
//! walking model of [`integrate`]), `gain` of the way toward the pose heard.
//!
//! The control step turns the robot fully toward its desired direction at every
//! decision, and that direction follows the robot's own position through the
//! consensus term (the error r_i − r_i^d, weighted by 1 + Σ a_ij): pose noise of
//! a millimetre or two, as the overhead camera's, then swings the commanded turn
//! left and right at the control rate. With the poses heard as they come, the
//! paper scenario run in one process with ±1.2 mm of uniform noise on each
//! robot's own position turned back and forth 13 times, with ±3.4 mm 485 times
//! (0 without noise); with this estimate at gain 0.2, 0 and 6 times. Where the
//! robot walks what it was commanded (the simulator, and a walker whose odometry
//! holds), the prediction is exact and the estimate is the pose heard; where it
//! walks otherwise (slips, a command not walked), the poses pull the estimate
//! back, `gain` of the difference at each pose heard.
//!
//! The estimate starts again from the pose heard when it is the first, when it
//! comes more than [`GAP_S`] after the last (the robot may have been stopped,
//! moved, or its agent paused; so an agent deciding at under 2 Hz takes every
//! pose as heard), when its stamp goes back, and when it is farther from the
//! prediction than [`JUMP_M`] or [`JUMP_RAD`] (a robot carried away, a
//! localization that jumped): a filter that held on to its prediction there would
//! steer by a place the robot has left. The gates lie beyond the lag of a robot
//! that does not walk at all while commanded at its top speed and turn, whose
//! estimate runs ahead by (1 − gain) / gain of one pose's predicted walk (at gain
//! 0.2 and 10 Hz, 0.064 m and 0.28 rad) and settles there, rather than running
//! ahead and snapping back again and again.

use crate::geometry::{wrap_angle, Pose};
use crate::walking::{integrate, StepCommand};
use crate::Params;

/// Longest time between two poses over which the estimate is carried (s).
pub const GAP_S: f64 = 0.5;
/// Farthest a pose heard may lie from the prediction and still be blended (m).
pub const JUMP_M: f64 = 0.15;
/// Largest heading difference from the prediction that is still blended (rad).
pub const JUMP_RAD: f64 = 0.5;
/// The gain a robot's agent uses unless told otherwise.
pub const DEFAULT_GAIN: f64 = 0.2;

/// The estimate of one robot's pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseFilter {
    gain: f64,
    /// The last estimate and its stamp.
    last: Option<(f64, Pose)>,
    /// The command decided since the last estimate.
    command: Option<StepCommand>,
}

impl PoseFilter {
    /// A filter blending `gain` (clamped to [0.01, 1]; 1 takes every pose as
    /// heard, and a non-finite gain counts as 1) of each pose into the prediction.
    pub fn new(gain: f64) -> PoseFilter {
        let gain = if gain.is_finite() {
            gain.clamp(0.01, 1.0)
        } else {
            1.0
        };
        PoseFilter {
            gain,
            last: None,
            command: None,
        }
    }

    pub fn gain(&self) -> f64 {
        self.gain
    }

    /// The estimate at `stamp` given the pose `heard` then.
    pub fn update(&mut self, heard: Pose, stamp: f64) -> Pose {
        if !(heard.is_finite() && stamp.is_finite()) {
            // The control step stands on such a pose; start again after it.
            self.last = None;
            return heard;
        }
        let estimate = match (self.last, self.command) {
            (Some((t0, e)), _) if stamp == t0 => e,
            (Some((t0, e)), Some(cmd)) if self.gain < 1.0 && stamp > t0 && stamp - t0 <= GAP_S => {
                let (predicted, _) = integrate(&e, &cmd, stamp - t0);
                let (dx, dy) = (heard.x - predicted.x, heard.y - predicted.y);
                let dtheta = wrap_angle(heard.theta - predicted.theta);
                if dx.hypot(dy) > JUMP_M || dtheta.abs() > JUMP_RAD {
                    heard
                } else {
                    Pose::new(
                        predicted.x + self.gain * dx,
                        predicted.y + self.gain * dy,
                        wrap_angle(predicted.theta + self.gain * dtheta),
                    )
                }
            }
            _ => heard,
        };
        if self.last.is_none_or(|(t0, _)| stamp != t0) {
            self.command = None;
        }
        self.last = Some((stamp, estimate));
        estimate
    }

    /// The command decided from the last estimate: what carries it to the next,
    /// as a robot walks it ([`StepCommand::saturated`]: within the limits, a stand
    /// if not finite).
    pub fn commanded(&mut self, p: &Params, cmd: StepCommand) {
        self.command = Some(cmd.saturated(p));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walk() -> StepCommand {
        StepCommand {
            step_x: 0.05,
            step_y: 0.01,
            step_theta: 0.1,
            period: 0.5,
        }
    }

    /// A robot walking `cmd` from the origin: its true poses every `dt`.
    fn truth(cmd: StepCommand, dt: f64, n: usize) -> Vec<Pose> {
        let mut p = Pose::new(0.0, 0.0, 0.3);
        let mut out = vec![p];
        for _ in 0..n {
            p = integrate(&p, &cmd, dt).0;
            out.push(p);
        }
        out
    }

    #[test]
    fn poses_of_a_robot_walking_its_commands_are_the_estimate() {
        let mut f = PoseFilter::new(0.2);
        for (k, p) in truth(walk(), 0.1, 50).into_iter().enumerate() {
            let e = f.update(p, k as f64 * 0.1);
            assert!(
                (e.x - p.x).abs() < 1e-12 && (e.y - p.y).abs() < 1e-12,
                "{e:?} {p:?}"
            );
            assert!(wrap_angle(e.theta - p.theta).abs() < 1e-12);
            f.commanded(&Params::paper(), walk());
        }
    }

    #[test]
    fn the_estimate_keeps_about_a_third_of_the_poses_noise() {
        let mut rng = crate::rng::SplitMix::new(7);
        let mut f = PoseFilter::new(DEFAULT_GAIN);
        let (mut heard, mut kept) = (0.0, 0.0);
        let poses = truth(walk(), 0.1, 400);
        for (k, p) in poses.iter().enumerate() {
            let mut u = || (rng.next_f64() * 2.0 - 1.0) * 0.0035;
            let noise = (u(), u());
            let h = Pose::new(p.x + noise.0, p.y + noise.1, p.theta);
            let e = f.update(h, k as f64 * 0.1);
            f.commanded(&Params::paper(), walk());
            if k >= 20 {
                heard += noise.0 * noise.0 + noise.1 * noise.1;
                kept += (e.x - p.x).powi(2) + (e.y - p.y).powi(2);
            }
        }
        // Gain g keeps sqrt(g / (2 − g)) of white noise: 1/3 at 0.2.
        let ratio = (kept / heard).sqrt();
        assert!(ratio > 0.2 && ratio < 0.45, "{ratio}");
    }

    /// Commanded to walk, it stands: the estimate runs ahead of it by (1 − g) / g
    /// of one pose's predicted walk and settles there, never starting again.
    fn lag_of_a_robot_that_stands(cmd: StepCommand) -> (f64, f64) {
        let mut f = PoseFilter::new(0.2);
        let still = Pose::new(1.0, 2.0, 0.0);
        let mut lags = Vec::new();
        for k in 0..200 {
            let e = f.update(still, f64::from(k) * 0.1);
            f.commanded(&Params::paper(), cmd);
            lags.push((e.x - still.x).hypot(e.y - still.y));
        }
        // Never started again: the lag only grows (it would fall to 0).
        assert!(lags.windows(2).all(|w| w[1] >= w[0] - 1e-12), "{lags:?}");
        let step = integrate(&still, &cmd, 0.1).0;
        (lags[199], (step.x - still.x).hypot(step.y - still.y))
    }

    #[test]
    fn a_robot_that_walks_otherwise_is_pulled_back_to_its_poses() {
        let (lag, step) = lag_of_a_robot_that_stands(walk());
        assert!((lag - 4.0 * step).abs() < 2e-3, "{lag} against {step}");
        // At its top speed, turning as fast as it may.
        let top = StepCommand {
            step_x: 0.08,
            step_y: 0.0,
            step_theta: 0.35,
            period: 0.5,
        };
        let (lag, step) = lag_of_a_robot_that_stands(top);
        assert!(
            lag < JUMP_M && lag < 4.0 * step + 1e-3,
            "{lag} against {step}"
        );
    }

    #[test]
    fn a_jump_a_gap_or_a_stamp_going_back_starts_the_estimate_again() {
        let mut f = PoseFilter::new(0.2);
        f.update(Pose::new(0.0, 0.0, 0.0), 0.0);
        f.commanded(&Params::paper(), StepCommand::stand(0.5));
        let e = f.update(Pose::new(0.01, 0.0, 0.0), 0.1);
        assert!((e.x - 0.002).abs() < 1e-12, "{e:?}");
        f.commanded(&Params::paper(), StepCommand::stand(0.5));
        // Carried 0.3 m: taken as heard.
        assert_eq!(f.update(Pose::new(0.3, 0.0, 0.0), 0.2).x, 0.3);
        f.commanded(&Params::paper(), StepCommand::stand(0.5));
        // Turned 0.6 rad at once: as heard.
        assert_eq!(f.update(Pose::new(0.3, 0.0, 0.6), 0.3).theta, 0.6);
        f.commanded(&Params::paper(), StepCommand::stand(0.5));
        // A second of silence: as heard.
        assert_eq!(f.update(Pose::new(0.31, 0.0, 0.6), 1.3).x, 0.31);
        f.commanded(&Params::paper(), StepCommand::stand(0.5));
        // Back in time: as heard.
        assert_eq!(f.update(Pose::new(0.32, 0.0, 0.6), 1.0).x, 0.32);
        // The same stamp again: the same estimate.
        assert_eq!(f.update(Pose::new(0.5, 0.0, 0.6), 1.0).x, 0.32);
        // Without a command since, as heard.
        assert_eq!(f.update(Pose::new(0.321, 0.0, 0.6), 1.1).x, 0.321);
        // Gain 1: every pose as heard.
        let mut f = PoseFilter::new(1.0);
        f.update(Pose::new(0.0, 0.0, 0.0), 0.0);
        f.commanded(&Params::paper(), StepCommand::stand(0.5));
        assert_eq!(f.update(Pose::new(0.01, 0.0, 0.0), 0.1).x, 0.01);
        // Non-finite poses and gains.
        let nan = Pose::new(f64::NAN, 0.0, 0.0);
        assert!(f.update(nan, 0.2).x.is_nan());
        assert_eq!(PoseFilter::new(f64::NAN).gain(), 1.0);
        assert_eq!(PoseFilter::new(0.0).gain(), 0.01);
    }
}
