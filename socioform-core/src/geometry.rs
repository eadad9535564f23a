//! Plane geometry on the floor: vectors, poses, angles and the closest point of a segment.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// A point or a vector in the floor plane (metres, world frame, x right, y up).
pub type Vec2 = Vector2<f64>;

/// A robot's pose on the floor: position and heading (radians, counter-clockwise from +x).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl Pose {
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Pose { x, y, theta }
    }

    pub fn position(&self) -> Vec2 {
        Vec2::new(self.x, self.y)
    }

    /// Unit vector of the heading.
    pub fn heading(&self) -> Vec2 {
        unit_from_angle(self.theta)
    }

    pub fn is_finite(&self) -> bool {
        self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()
    }
}

/// Wraps an angle to (-π, π].
pub fn wrap_angle(a: f64) -> f64 {
    if !a.is_finite() {
        return 0.0;
    }
    let two_pi = std::f64::consts::TAU;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

pub fn unit_from_angle(a: f64) -> Vec2 {
    Vec2::new(a.cos(), a.sin())
}

/// Rotates a vector by `a` radians counter-clockwise.
pub fn rotate(v: Vec2, a: f64) -> Vec2 {
    let (s, c) = a.sin_cos();
    Vec2::new(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// The vector turned 90° to the left.
pub fn perp_left(v: Vec2) -> Vec2 {
    Vec2::new(-v.y, v.x)
}

/// The vector turned 90° to the right.
pub fn perp_right(v: Vec2) -> Vec2 {
    Vec2::new(v.y, -v.x)
}

/// z component of the cross product a × b.
pub fn cross(a: Vec2, b: Vec2) -> f64 {
    a.x * b.y - a.y * b.x
}

/// The point of segment [a, b] closest to p.
pub fn closest_point_on_segment(p: Vec2, a: Vec2, b: Vec2) -> Vec2 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 <= f64::EPSILON {
        return a;
    }
    let t = ((p - a).dot(&ab) / len2).clamp(0.0, 1.0);
    a + ab * t
}

/// The shortest distance between segments [p0, p1] and [q0, q1] (0 if they
/// cross).
pub fn segments_distance(p0: Vec2, p1: Vec2, q0: Vec2, q1: Vec2) -> f64 {
    let side = |o: Vec2, a: Vec2, b: Vec2| cross(a - o, b - o);
    let (d1, d2) = (side(q0, q1, p0), side(q0, q1, p1));
    let (d3, d4) = (side(p0, p1, q0), side(p0, p1, q1));
    if d1 * d2 < 0.0 && d3 * d4 < 0.0 {
        return 0.0;
    }
    [
        (p0 - closest_point_on_segment(p0, q0, q1)).norm(),
        (p1 - closest_point_on_segment(p1, q0, q1)).norm(),
        (q0 - closest_point_on_segment(q0, p0, p1)).norm(),
        (q1 - closest_point_on_segment(q1, p0, p1)).norm(),
    ]
    .into_iter()
    .fold(f64::INFINITY, f64::min)
}

/// `v` scaled to length at most `max`.
pub fn clamp_norm(v: Vec2, max: f64) -> Vec2 {
    let n = v.norm();
    if n > max && n > 0.0 {
        v * (max / n)
    } else {
        v
    }
}

pub fn is_finite_vec(v: &Vec2) -> bool {
    v.x.is_finite() && v.y.is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segments_distance_is_zero_where_they_cross_and_the_gap_elsewhere() {
        let v = Vec2::new;
        // Crossing, and touching at an end.
        assert_eq!(
            segments_distance(v(0.0, -1.0), v(0.0, 1.0), v(-1.0, 0.0), v(1.0, 0.0)),
            0.0
        );
        assert_eq!(
            segments_distance(v(0.0, 0.0), v(0.0, 1.0), v(-1.0, 0.0), v(1.0, 0.0)),
            0.0
        );
        // Parallel, 0.5 apart; and end to end along one line, 1 apart.
        let d = segments_distance(v(0.0, 0.5), v(2.0, 0.5), v(-1.0, 0.0), v(1.0, 0.0));
        assert!((d - 0.5).abs() < 1e-12, "{d}");
        let d = segments_distance(v(2.0, 0.0), v(3.0, 0.0), v(-1.0, 0.0), v(1.0, 0.0));
        assert!((d - 1.0).abs() < 1e-12, "{d}");
        // A segment of one point is a point.
        let d = segments_distance(v(0.0, 2.0), v(0.0, 2.0), v(-1.0, 0.0), v(1.0, 0.0));
        assert!((d - 2.0).abs() < 1e-12, "{d}");
    }

    #[test]
    fn wrap_angle_stays_in_half_open_interval() {
        for k in -20..20 {
            let a = k as f64 * 0.7;
            let w = wrap_angle(a);
            assert!(w > -std::f64::consts::PI - 1e-12 && w <= std::f64::consts::PI + 1e-12);
            assert!(
                ((a - w) / std::f64::consts::TAU).fract().abs() < 1e-9
                    || ((a - w) / std::f64::consts::TAU).fract().abs() > 1.0 - 1e-9
            );
        }
        assert_eq!(wrap_angle(f64::NAN), 0.0);
    }

    #[test]
    fn closest_point_clamps_to_the_ends() {
        let a = Vec2::new(0.0, 0.0);
        let b = Vec2::new(2.0, 0.0);
        assert_eq!(
            closest_point_on_segment(Vec2::new(1.0, 1.0), a, b),
            Vec2::new(1.0, 0.0)
        );
        assert_eq!(closest_point_on_segment(Vec2::new(-1.0, 1.0), a, b), a);
        assert_eq!(closest_point_on_segment(Vec2::new(3.0, -1.0), a, b), b);
        assert_eq!(closest_point_on_segment(Vec2::new(3.0, -1.0), a, a), a);
    }

    #[test]
    fn perpendiculars_turn_the_right_way() {
        let e = Vec2::new(1.0, 0.0);
        assert_eq!(perp_left(e), Vec2::new(0.0, 1.0));
        assert_eq!(perp_right(e), Vec2::new(0.0, -1.0));
        assert!(cross(e, perp_left(e)) > 0.0);
    }
}
