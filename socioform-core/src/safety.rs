//! The safety layer: whatever the forces say, a step never brings a body within the
//! safety margin of another body or of an obstacle, and never crosses a wall.
//!
//! Each nearby body gives a half-plane constraint on the step's displacement δ,
//! `δ · n ≥ −allowed`, with n the unit normal from the body toward the robot and
//! `allowed` how far the robot may still approach along n (for another robot, half
//! the free gap: both robots take their half). Obstacles are convex (circles,
//! segments), so the half-plane through the closest point holds the whole body:
//! a step that keeps to it cannot reach or cross the obstacle, however long it is.
//! The step kept is the displacement nearest to the wanted one that satisfies every
//! constraint, solved exactly (zero satisfies every constraint because
//! `allowed ≥ 0`, so there is always one).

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

/// The displacement closest to `delta` that satisfies every constraint: the exact
/// solution of this small 2-D problem, so it does not depend on the order of the
/// constraints. The nearest feasible point is `delta` itself, its projection on one
/// constraint's line, or the corner of two; zero is always feasible.
pub fn filter(delta: Vec2, constraints: &[Constraint]) -> Vec2 {
    if !(delta.x.is_finite() && delta.y.is_finite()) {
        return Vec2::zeros();
    }
    let feasible = |d: &Vec2| constraints.iter().all(|c| c.slack(*d) >= -1e-12);
    if feasible(&delta) {
        return delta;
    }
    let mut best = Vec2::zeros();
    let mut best_d2 = delta.norm_squared();
    let mut consider = |d: Vec2| {
        let d2 = (d - delta).norm_squared();
        if d2 < best_d2 && d.x.is_finite() && d.y.is_finite() && feasible(&d) {
            best = d;
            best_d2 = d2;
        }
    };
    for (k, a) in constraints.iter().enumerate() {
        let s = a.slack(delta);
        if s < 0.0 {
            consider(delta - a.normal * s);
        }
        for b in &constraints[k + 1..] {
            // Corner: a.n · d = −a.allowed and b.n · d = −b.allowed.
            let det = a.normal.x * b.normal.y - a.normal.y * b.normal.x;
            if det.abs() > 1e-12 {
                let (ra, rb) = (-a.allowed, -b.allowed);
                let x = (ra * b.normal.y - rb * a.normal.y) / det;
                let y = (a.normal.x * rb - b.normal.x * ra) / det;
                consider(Vec2::new(x, y));
            }
        }
    }
    best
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
