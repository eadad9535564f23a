//! A constant-velocity tracking filter per marker: a Kalman filter on each floor
//! axis (position and velocity, white-noise acceleration), the heading taken as
//! measured (a marker's corners give it to a fraction of a degree; smoothing it
//! would only lag a turning robot), and a quality figure.
//!
//! The velocity published is the perceived one the control law expects of the
//! others (`socioform_core::social_force::PERCEPTION_TAU`): the walked velocity
//! (the measured displacement over each frame interval) smoothed to first order
//! with that time constant, as the simulator perceives its robots. The Kalman
//! filter's own velocity reacts faster and carries more of a NAO's step-to-step
//! sway; it is kept for the prediction only.

use socioform_core::geometry::wrap_angle;
use socioform_core::Vec2;

/// The filter's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackParams {
    /// Standard deviation of the acceleration (m/s²): how quickly a robot may
    /// change its velocity. Default 1 (a NAO starts and stops within a step).
    pub accel_sigma: f64,
    /// Standard deviation of a measured position (m). Default 0.003.
    pub measure_sigma: f64,
    /// A marker unseen for longer than this (s) starts a new track. Default 1.
    pub max_gap: f64,
    /// A measurement farther than this from the prediction (m) starts a new track.
    /// Default 0.5.
    pub max_jump: f64,
    /// A measurement older than the track's is ignored (a frame that came late,
    /// a stray one); [`BEHIND_IN_A_ROW`] in a row older by more than this (s) mean
    /// time went back (a simulation started again, or the track was stamped ahead
    /// of its clock), and the track starts again. Default 0.1.
    pub max_back: f64,
    /// Time constant (s) of the published velocity's smoothing. Default
    /// `PERCEPTION_TAU` (0.5).
    pub velocity_tau: f64,
}

impl Default for TrackParams {
    fn default() -> Self {
        TrackParams {
            accel_sigma: 1.0,
            measure_sigma: 0.003,
            max_gap: 1.0,
            max_jump: 0.5,
            max_back: 0.1,
            velocity_tau: socioform_core::social_force::PERCEPTION_TAU,
        }
    }
}

/// What the filter says of a marker after a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    pub position: Vec2,
    pub velocity: Vec2,
    pub heading: f64,
    /// 0 (useless) to 1: the detection's quality, lowered while the track is young.
    pub quality: f64,
}

#[derive(Debug, Clone, Copy)]
struct Axis {
    p: f64,
    v: f64,
    c: [[f64; 2]; 2],
}

impl Axis {
    fn new(p: f64, sigma: f64) -> Axis {
        Axis {
            p,
            v: 0.0,
            c: [[sigma * sigma, 0.0], [0.0, 0.25]],
        }
    }

    fn predict(&mut self, dt: f64, q: f64) {
        self.p += self.v * dt;
        let [[a, b], [_, d]] = self.c;
        let (dt2, dt3, dt4) = (dt * dt, dt * dt * dt, dt * dt * dt * dt);
        let a2 = a + 2.0 * b * dt + d * dt2 + q * dt4 / 4.0;
        let b2 = b + d * dt + q * dt3 / 2.0;
        let d2 = d + q * dt2;
        self.c = [[a2, b2], [b2, d2]];
    }

    fn update(&mut self, z: f64, r: f64) {
        let [[a, b], [_, d]] = self.c;
        let s = a + r;
        let (k0, k1) = (a / s, b / s);
        let y = z - self.p;
        self.p += k0 * y;
        self.v += k1 * y;
        self.c = [
            [(1.0 - k0) * a, (1.0 - k0) * b],
            [(1.0 - k0) * b, d - k1 * b],
        ];
    }
}

/// How many measurements in a row older than the track's by more than
/// [`TrackParams::max_back`] start it again: one or two are frames that came late
/// or a stray publisher's, and are ignored.
pub const BEHIND_IN_A_ROW: u32 = 3;

/// One marker's track.
#[derive(Debug, Clone, Copy)]
pub struct Track {
    t: f64,
    /// The measurements in a row older than `t` by more than `max_back`.
    behind: u32,
    x: Axis,
    y: Axis,
    heading: f64,
    updates: u32,
    /// The last measured position, and the smoothed walked velocity.
    measured: Vec2,
    perceived: Vec2,
}

impl Track {
    pub fn new(t: f64, position: Vec2, heading: f64, p: &TrackParams) -> Track {
        Track {
            t,
            behind: 0,
            x: Axis::new(position.x, p.measure_sigma),
            y: Axis::new(position.y, p.measure_sigma),
            heading,
            updates: 1,
            measured: position,
            perceived: Vec2::zeros(),
        }
    }

    /// The time of the last measurement.
    pub fn last_seen(&self) -> f64 {
        self.t
    }

    /// Takes a measurement at time `t` and returns the estimate. A measurement
    /// older than the track's is ignored (the estimate stays); after a long gap, a
    /// jump, or time going back by more than `max_back` [`BEHIND_IN_A_ROW`] times
    /// in a row, the track starts again from the measurement, so that a track once
    /// stamped far ahead never holds its estimate against every later frame.
    pub fn update(
        &mut self,
        t: f64,
        position: Vec2,
        heading: f64,
        quality: f64,
        p: &TrackParams,
    ) -> Estimate {
        let dt = t - self.t;
        if dt < -p.max_back {
            self.behind = self.behind.saturating_add(1);
        } else {
            self.behind = 0;
        }
        if dt > 0.0 {
            let q = p.accel_sigma * p.accel_sigma;
            let (mut x, mut y) = (self.x, self.y);
            x.predict(dt, q);
            y.predict(dt, q);
            let jump = (Vec2::new(x.p, y.p) - position).norm();
            if dt > p.max_gap || jump > p.max_jump {
                *self = Track::new(t, position, heading, p);
            } else {
                let r = p.measure_sigma * p.measure_sigma;
                x.update(position.x, r);
                y.update(position.y, r);
                self.x = x;
                self.y = y;
                self.t = t;
                self.heading = wrap_angle(heading);
                self.updates = self.updates.saturating_add(1);
                let walked = (position - self.measured) / dt;
                let k = if p.velocity_tau > 0.0 {
                    (dt / p.velocity_tau).min(1.0)
                } else {
                    1.0
                };
                self.perceived += (walked - self.perceived) * k;
                self.measured = position;
            }
        } else if (dt == 0.0 && self.updates == 1) || self.behind >= BEHIND_IN_A_ROW {
            *self = Track::new(t, position, heading, p);
        }
        let young = (f64::from(self.updates) / 3.0).min(1.0);
        Estimate {
            position: Vec2::new(self.x.p, self.y.p),
            velocity: self.perceived,
            heading: self.heading,
            quality: (quality * young).clamp(0.0, 1.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_walk_is_followed_without_lag_and_its_velocity_found() {
        let p = TrackParams::default();
        let v = Vec2::new(0.16, -0.05);
        let mut tr = Track::new(0.0, Vec2::zeros(), 0.3, &p);
        let mut e = None;
        for k in 1..=50 {
            let t = k as f64 * 0.1;
            e = Some(tr.update(t, v * t, 0.3, 1.0, &p));
        }
        let e = e.expect("estimates");
        assert!((e.position - v * 5.0).norm() < 1e-6, "{:?}", e.position);
        // Smoothed as the simulator perceives: 1 − 0.8^50 of the way there.
        assert!((e.velocity - v).norm() < 1e-3, "{:?}", e.velocity);
        assert!((tr.x.v - v.x).abs() < 1e-3 && (tr.y.v - v.y).abs() < 1e-3);
        assert_eq!(e.quality, 1.0);
    }

    #[test]
    fn the_published_velocity_is_the_walked_one_smoothed_as_the_simulator_perceives() {
        let p = TrackParams::default();
        // Standing, then walking at v from t = 1 s.
        let v = Vec2::new(0.16, 0.0);
        let mut tr = Track::new(0.0, Vec2::zeros(), 0.0, &p);
        let mut perceived = Vec2::zeros();
        for k in 1..=30 {
            let t = k as f64 * 0.1;
            let at = v * (t - 1.0).max(0.0);
            let e = tr.update(t, at, 0.0, 1.0, &p);
            let walked = if t > 1.0 + 1e-9 { v } else { Vec2::zeros() };
            perceived += (walked - perceived) * (0.1 / p.velocity_tau);
            assert!(
                (e.velocity - perceived).norm() < 1e-9,
                "t = {t}: {:?} against {perceived:?}",
                e.velocity
            );
        }
    }

    #[test]
    fn a_jump_or_a_gap_starts_a_new_track() {
        let p = TrackParams::default();
        let mut tr = Track::new(0.0, Vec2::zeros(), 0.0, &p);
        tr.update(0.1, Vec2::new(0.01, 0.0), 0.0, 1.0, &p);
        let e = tr.update(0.2, Vec2::new(3.0, 0.0), 0.0, 1.0, &p);
        assert_eq!(e.position, Vec2::new(3.0, 0.0));
        assert_eq!(e.velocity, Vec2::zeros());
        assert!(e.quality < 1.0);
        let e = tr.update(5.0, Vec2::new(3.0, 1.0), 0.0, 1.0, &p);
        assert_eq!(e.position, Vec2::new(3.0, 1.0));
        // A measurement a little older (a frame that came late) changes nothing.
        let e2 = tr.update(4.95, Vec2::new(0.0, 0.0), 0.0, 1.0, &p);
        assert_eq!(e2.position, e.position);
    }

    #[test]
    fn time_going_back_starts_a_new_track() {
        let p = TrackParams::default();
        assert_eq!(BEHIND_IN_A_ROW, 3);
        for ahead in [1000.0, 1e300] {
            // Followed from t = 0, then one measurement stamped far ahead.
            let mut tr = Track::new(0.0, Vec2::zeros(), 0.0, &p);
            tr.update(0.1, Vec2::new(0.01, 0.0), 0.0, 1.0, &p);
            tr.update(ahead, Vec2::new(0.02, 0.0), 0.0, 1.0, &p);
            // The clock's next two frames are ignored, the third starts again:
            // their own positions, not the one held.
            for t in [0.2, 0.3] {
                let e = tr.update(t, Vec2::new(0.5, 0.3), 0.4, 1.0, &p);
                assert_eq!(e.position, Vec2::new(0.02, 0.0), "at {t} after {ahead}");
            }
            let e = tr.update(0.4, Vec2::new(0.5, 0.3), 0.4, 1.0, &p);
            assert_eq!(e.position, Vec2::new(0.5, 0.3), "after {ahead}");
            assert_eq!(e.heading, 0.4);
            assert_eq!(tr.last_seen(), 0.4);
            let e = tr.update(0.5, Vec2::new(0.516, 0.3), 0.4, 1.0, &p);
            assert!((e.position - Vec2::new(0.516, 0.3)).norm() < 0.01, "{e:?}");
            assert!(e.velocity.x > 0.0, "{e:?}");
        }
        // A simulation started again: its clock back at 0 from 500 s.
        let mut tr = Track::new(500.0, Vec2::new(2.0, 1.0), 0.0, &p);
        tr.update(0.0, Vec2::new(-1.0, 0.5), 1.0, 1.0, &p);
        tr.update(0.1, Vec2::new(-1.0, 0.5), 1.0, 1.0, &p);
        let e = tr.update(0.2, Vec2::new(-1.0, 0.5), 1.0, 1.0, &p);
        assert_eq!(e.position, Vec2::new(-1.0, 0.5));
        assert_eq!(e.velocity, Vec2::zeros());
    }

    /// One old frame, or two, between the track's own (a frame that came late, a
    /// stray publisher's) change nothing: the walk is followed on, its velocity
    /// kept.
    #[test]
    fn a_stray_old_frame_does_not_start_the_track_again() {
        let p = TrackParams::default();
        let v = Vec2::new(0.2, 0.0);
        let mut tr = Track::new(0.0, Vec2::zeros(), 0.0, &p);
        for k in 1..=30 {
            let t = k as f64 * 0.1;
            tr.update(t, v * t, 0.0, 1.0, &p);
            if k % 10 == 0 {
                for old in [0.5, 0.6] {
                    let e = tr.update(old, Vec2::new(-4.0, 2.0), 0.0, 1.0, &p);
                    assert!((e.position - v * t).norm() < 0.01, "{e:?}");
                }
            }
        }
        let e = tr.update(3.1, v * 3.1, 0.0, 1.0, &p);
        assert!((e.position - v * 3.1).norm() < 0.01, "{e:?}");
        assert!((e.velocity - v).norm() < 0.03, "{e:?}");
        assert_eq!(e.quality, 1.0);
    }
}
