//! Stage 1 and 2 of the virtual structure: a group's virtual center walks a path of
//! waypoints at a speed, and each robot's reference is its formation offset rotated
//! with the center's heading.

use serde::{Deserialize, Serialize};

use crate::geometry::{perp_left, rotate, unit_from_angle, wrap_angle, Vec2};

/// The motion of one virtual center.
#[derive(Debug, Clone, PartialEq)]
pub struct CenterPath {
    waypoints: Vec<Vec2>,
    cumulative: Vec<f64>,
    speed: f64,
    rest_heading: f64,
    turn_window: f64,
}

/// Where a virtual center is at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CenterState {
    pub position: Vec2,
    pub velocity: Vec2,
    /// Heading of the formation (rad).
    pub heading: f64,
    /// Rate of turn of the formation (rad/s).
    pub yaw_rate: f64,
    /// True once the center has reached its last waypoint.
    pub finished: bool,
}

/// A robot's reference: r_i^d and ṙ_i^d.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    pub position: Vec2,
    pub velocity: Vec2,
}

impl CenterPath {
    /// A path through `waypoints` (the first is the start) at `speed` m/s. A path
    /// of one point stands still facing `rest_heading`. The formation turns at
    /// each inner waypoint over `turn_window` metres of path, so references
    /// never jump.
    pub fn new(waypoints: Vec<Vec2>, speed: f64, rest_heading: f64) -> Self {
        let mut cumulative = Vec::with_capacity(waypoints.len());
        let mut acc = 0.0;
        for (k, w) in waypoints.iter().enumerate() {
            if k > 0 {
                acc += (w - waypoints[k - 1]).norm();
            }
            cumulative.push(acc);
        }
        CenterPath {
            waypoints,
            cumulative,
            speed: speed.max(0.0),
            rest_heading,
            turn_window: 0.5,
        }
    }

    pub fn start(&self) -> Vec2 {
        self.waypoints.first().copied().unwrap_or_else(Vec2::zeros)
    }

    pub fn end(&self) -> Vec2 {
        self.waypoints.last().copied().unwrap_or_else(Vec2::zeros)
    }

    pub fn length(&self) -> f64 {
        self.cumulative.last().copied().unwrap_or(0.0)
    }

    /// Time the center needs to walk the whole path (s).
    pub fn duration(&self) -> f64 {
        if self.speed > 0.0 {
            self.length() / self.speed
        } else {
            0.0
        }
    }

    fn segment_heading(&self, k: usize) -> f64 {
        // Heading of the k-th non-degenerate segment, or of the nearest one.
        let n = self.waypoints.len();
        for j in (k..n.saturating_sub(1)).chain((0..k.min(n.saturating_sub(1))).rev()) {
            let d = self.waypoints[j + 1] - self.waypoints[j];
            if d.norm() > 1e-9 {
                return d.y.atan2(d.x);
            }
        }
        self.rest_heading
    }

    fn segment_at(&self, s: f64) -> usize {
        let n = self.waypoints.len();
        if n < 2 {
            return 0;
        }
        let mut k = 0;
        while k + 2 < n && self.cumulative[k + 1] <= s {
            k += 1;
        }
        k
    }

    /// Heading at arc length s, and its derivative in s: the heading of the
    /// current segment, blended linearly in angle across each inner waypoint.
    fn heading_at(&self, s: f64) -> (f64, f64) {
        let n = self.waypoints.len();
        if n < 2 || self.length() <= 0.0 {
            return (self.rest_heading, 0.0);
        }
        for k in 1..n - 1 {
            let c = self.cumulative[k];
            let before = c - self.cumulative[k - 1];
            let after = self.cumulative[k + 1] - c;
            let half = (0.5 * self.turn_window).min(0.5 * before).min(0.5 * after);
            if half > 1e-9 && (s - c).abs() < half {
                let h0 = self.segment_heading(k - 1);
                let dh = wrap_angle(self.segment_heading(k) - h0);
                let f = (s - (c - half)) / (2.0 * half);
                return (wrap_angle(h0 + dh * f), dh / (2.0 * half));
            }
        }
        (self.segment_heading(self.segment_at(s)), 0.0)
    }

    /// The center's state at time t (s) since the start of its walk.
    pub fn state(&self, t: f64) -> CenterState {
        let t = if t.is_finite() { t.max(0.0) } else { 0.0 };
        let total = self.length();
        let s = (self.speed * t).min(total);
        let finished = s >= total;
        let n = self.waypoints.len();
        let (position, direction) = if n < 2 || total <= 0.0 {
            (self.start(), Vec2::zeros())
        } else {
            let k = self.segment_at(s);
            let a = self.waypoints[k];
            let b = self.waypoints[k + 1];
            let len = (b - a).norm();
            if len <= 1e-12 {
                (a, Vec2::zeros())
            } else {
                let f = ((s - self.cumulative[k]) / len).clamp(0.0, 1.0);
                (a + (b - a) * f, (b - a) / len)
            }
        };
        let (heading, dheading) = self.heading_at(s);
        let (velocity, yaw_rate) = if finished {
            (Vec2::zeros(), 0.0)
        } else {
            (direction * self.speed, dheading * self.speed)
        };
        CenterState {
            position,
            velocity,
            heading,
            yaw_rate,
            finished,
        }
    }
}

impl CenterState {
    /// Stage 2: the reference of a robot at `offset` in the formation frame.
    pub fn reference(&self, offset: Vec2) -> Reference {
        let o = rotate(offset, self.heading);
        Reference {
            position: self.position + o,
            velocity: self.velocity + perp_left(o) * self.yaw_rate,
        }
    }

    /// Unit vector of the formation's heading.
    pub fn heading_vector(&self) -> Vec2 {
        unit_from_angle(self.heading)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_straight_path_moves_at_its_speed_and_stops_at_its_end() {
        let p = CenterPath::new(vec![Vec2::new(0.0, 0.0), Vec2::new(6.0, 0.0)], 0.1, 0.0);
        assert!((p.duration() - 60.0).abs() < 1e-9);
        let s = p.state(30.0);
        assert!((s.position - Vec2::new(3.0, 0.0)).norm() < 1e-9);
        assert!((s.velocity - Vec2::new(0.1, 0.0)).norm() < 1e-12);
        let e = p.state(100.0);
        assert!(e.finished && e.velocity == Vec2::zeros());
        assert!((e.position - Vec2::new(6.0, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn reference_velocity_is_the_time_derivative_of_the_reference() {
        let p = CenterPath::new(
            vec![
                Vec2::new(0.0, 0.0),
                Vec2::new(2.0, 0.0),
                Vec2::new(2.0, 2.0),
            ],
            0.2,
            0.0,
        );
        let offset = Vec2::new(-0.5, 0.3);
        for k in 0..200 {
            let t = k as f64 * 0.1 + 0.013;
            let h = 1e-6;
            let a = p.state(t - h).reference(offset).position;
            let b = p.state(t + h).reference(offset).position;
            let fd = (b - a) / (2.0 * h);
            let v = p.state(t).reference(offset).velocity;
            assert!((fd - v).norm() < 1e-4, "t={t} fd={fd} v={v}");
        }
    }

    #[test]
    fn a_single_point_stands_facing_its_rest_heading() {
        let p = CenterPath::new(vec![Vec2::new(1.0, 1.0)], 0.1, 1.0);
        let s = p.state(5.0);
        assert!(s.finished && s.heading == 1.0 && s.position == Vec2::new(1.0, 1.0));
    }
}
