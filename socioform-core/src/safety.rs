//! The safety layer: whatever the forces say, a step never brings a body within the
//! safety margin of another body or of an obstacle, and never crosses a wall.
//!
//! Each nearby body gives a half-plane constraint on the step's displacement δ,
//! `δ · n ≥ −allowed`, with n the unit normal from the body toward the robot and
//! `allowed` how far the robot may still approach along n (for another robot, half
//! the free gap: both robots take their half). Obstacles are convex (circles,
//! segments), so the half-plane through the closest point holds the whole body:
//! a step that keeps to it cannot reach or cross the obstacle, however long it is.
//! The displacement is projected onto each violated half-plane in turn; if that
//! does not satisfy all of them it is scaled toward zero, which always does
//! (zero satisfies every constraint because `allowed ≥ 0`).

use crate::geometry::Vec2;

/// δ · normal ≥ −allowed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Constraint {
    pub normal: Vec2,
    pub allowed: f64,
}

impl Constraint {
    pub fn new(normal: Vec2, allowed: f64) -> Self {
        Constraint {
            normal,
            allowed: allowed.max(0.0),
        }
    }

    fn slack(&self, d: Vec2) -> f64 {
        d.dot(&self.normal) + self.allowed
    }
}

/// The displacement closest to `delta` (by successive projection) that satisfies
/// every constraint.
pub fn filter(delta: Vec2, constraints: &[Constraint]) -> Vec2 {
    if !(delta.x.is_finite() && delta.y.is_finite()) {
        return Vec2::zeros();
    }
    let mut d = delta;
    for _ in 0..3 {
        let mut changed = false;
        for c in constraints {
            let s = c.slack(d);
            if s < 0.0 {
                d -= c.normal * s;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    if constraints.iter().all(|c| c.slack(d) >= -1e-12) {
        return d;
    }
    // Fall back to scaling the original displacement.
    let mut k: f64 = 1.0;
    for c in constraints {
        let along = delta.dot(&c.normal);
        if along < 0.0 {
            k = k.min(c.allowed / -along);
        }
    }
    delta * k.clamp(0.0, 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_toward_a_body_is_cut_to_what_is_allowed_and_keeps_its_slide() {
        let c = [Constraint::new(Vec2::new(-1.0, 0.0), 0.01)];
        let d = filter(Vec2::new(0.05, 0.03), &c);
        assert!((d.x - 0.01).abs() < 1e-12 && (d.y - 0.03).abs() < 1e-12);
    }

    #[test]
    fn a_robot_boxed_in_from_both_sides_stops() {
        let c = [
            Constraint::new(Vec2::new(-1.0, 0.0), 0.0),
            Constraint::new(Vec2::new(1.0, 0.0), 0.0),
            Constraint::new(Vec2::new(0.0, -1.0), 0.0),
            Constraint::new(Vec2::new(0.0, 1.0), 0.0),
        ];
        let d = filter(Vec2::new(0.05, 0.03), &c);
        assert!(d.norm() < 1e-12);
    }

    #[test]
    fn non_finite_displacement_is_dropped() {
        assert_eq!(filter(Vec2::new(f64::NAN, 0.0), &[]), Vec2::zeros());
    }
}
