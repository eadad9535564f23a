//! The repulsive part of the social force model (paper eq. 4–6, SPEC §2).
//!
//! Each force is the exact negative gradient of a potential. Both potentials are
//! zero outside the safety region and faded at its edge by subtracting their tangent
//! there: for a potential P(d) and a cut-off d_s, the faded potential is
//! `P(d) − P(d_s) − P'(d_s)(d − d_s)` inside and 0 outside. It is C¹ across the
//! boundary, so the force is continuous (zero at the edge) and stays an exact
//! gradient. The field-of-view weight multiplies the force; it is constant where
//! the gradient is taken.

use serde::{Deserialize, Serialize};

use crate::geometry::{closest_point_on_segment, Vec2};
use crate::params::Params;

/// Time constant (s) of the velocity a robot is perceived to walk at by the others
/// (the velocity of [`crate::control::OtherRobot`]): what a localization module's
/// tracking filter reports, the walked velocity smoothed to first order. It also
/// keeps a robot's quick sidestep from being answered by the other's at the
/// control rate. The simulator's perception and vlm-server's published velocity
/// both use it, so both worlds give the control law the same kind of input.
pub const PERCEPTION_TAU: f64 = 0.5;

/// A static obstacle on the floor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Obstacle {
    /// A round body (a pillar, a box seen from above).
    Circle { center: Vec2, radius: f64 },
    /// A wall segment from `a` to `b`, of zero thickness.
    Wall { a: Vec2, b: Vec2 },
}

impl Obstacle {
    /// Surface distance from `p` to the obstacle and the unit normal pointing from
    /// the obstacle to `p`. The distance is negative inside a circle. `None` where
    /// the normal is undefined (p at the centre or on the wall line).
    pub fn distance_and_normal(&self, p: Vec2) -> Option<(f64, Vec2)> {
        match *self {
            Obstacle::Circle { center, radius } => {
                let d = p - center;
                let n = d.norm();
                (n > 1e-12).then(|| (n - radius, d / n))
            }
            Obstacle::Wall { a, b } => {
                let q = closest_point_on_segment(p, a, b);
                let d = p - q;
                let n = d.norm();
                (n > 1e-12).then(|| (n, d / n))
            }
        }
    }

    pub fn is_finite(&self) -> bool {
        match self {
            Obstacle::Circle { center, radius } => {
                center.x.is_finite() && center.y.is_finite() && radius.is_finite()
            }
            Obstacle::Wall { a, b } => {
                a.x.is_finite() && a.y.is_finite() && b.x.is_finite() && b.y.is_finite()
            }
        }
    }
}

/// The field of view's edge ([`crate::Params::fov_band`]): the cosines of the
/// angles from the walking direction where the weight starts to fall (`inner`) and
/// where it reaches `outside`, c (`outer`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FovBand {
    pub outer: f64,
    pub inner: f64,
    pub outside: f64,
}

/// Field-of-view weight w(e, f) of eq. 6 for a unit walking direction `e` and a
/// source direction `f` (from the robot toward the source): 1 within the band's
/// inner angle, c beyond its outer one, and between them a smooth step
/// (smoothstep of the cosine), so that the weight has no jump. A band of width 0
/// is eq. 6's step: 1 if `f` lies within φ of `e`, else c.
pub fn fov_weight(e: Vec2, f: Vec2, band: FovBand) -> f64 {
    let n = f.norm();
    let width = band.inner - band.outer;
    if width <= 0.0 {
        return if e.dot(&f) >= n * band.inner {
            1.0
        } else {
            band.outside
        };
    }
    if n < 1e-12 {
        // No direction: the source is where the robot is; count it as seen.
        return 1.0;
    }
    let s = (e.dot(&f) / n - band.outer) / width;
    if s.is_nan() {
        // As eq. 6's comparison reads a NaN: not seen.
        return band.outside;
    }
    let s = s.clamp(0.0, 1.0);
    band.outside + (1.0 - band.outside) * s * s * (3.0 - 2.0 * s)
}

/// Faded exponential potential `A·σ·exp(−x/σ)` cut off at `x_s` (see the module
/// text), and its derivative with respect to x. Below x = −σ (deep inside a body)
/// the potential goes on along its tangent there, so nothing overflows and the
/// force stays the potential's exact gradient.
fn faded_exponential(x: f64, strength: f64, range: f64, cutoff: f64) -> (f64, f64) {
    if x >= cutoff {
        return (0.0, 0.0);
    }
    let es = (-cutoff / range).exp();
    let at = |x: f64| {
        let e = (-x / range).exp();
        let p = strength * range * (e - es) + strength * es * (x - cutoff);
        let dp = -strength * (e - es);
        (p, dp)
    };
    if x < -range {
        let (p0, dp0) = at(-range);
        (p0 + dp0 * (x + range), dp0)
    } else {
        at(x)
    }
}

/// Obstacle potential (eq. 5, faded) at surface distance `d`: its gradient in d is
/// `−C_s (exp(−d/B) − exp(−R_safe/B))`.
pub fn obstacle_potential(params: &Params, d: f64) -> f64 {
    faded_exponential(
        d,
        params.obstacle_strength,
        params.obstacle_range,
        params.obstacle_safe_distance,
    )
    .0
}

/// Obstacle force on a robot at `p` (eq. 5 without the field-of-view weight):
/// `C_s (exp(−d/B) − exp(−R_safe/B)) n` while `d < R_safe`.
pub fn obstacle_force(params: &Params, obstacle: &Obstacle, p: Vec2) -> Vec2 {
    match obstacle.distance_and_normal(p) {
        Some((d, n)) => {
            let (_, dp) = faded_exponential(
                d,
                params.obstacle_strength,
                params.obstacle_range,
                params.obstacle_safe_distance,
            );
            n * (-dp)
        }
        None => Vec2::zeros(),
    }
}

/// Semi-minor axis b of Helbing & Molnár's elliptical potential for r_ij and the
/// other robot's step y_j, and its gradient with respect to r_ij.
pub fn ellipse_b(r: Vec2, y: Vec2) -> Option<(f64, Vec2)> {
    let nr = r.norm();
    let ry = r - y;
    let nry = ry.norm();
    if nr < 1e-9 || nry < 1e-9 {
        return None;
    }
    let s = nr + nry;
    let inner = s * s - y.norm_squared();
    if inner <= 1e-18 {
        return None;
    }
    let b = 0.5 * inner.sqrt();
    let grad = (r / nr + ry / nry) * (s / (4.0 * b));
    Some((b, grad))
}

/// Robot–robot potential V(b) = C_d exp(−b/σ), faded at b_s = 2R + gap.
pub fn robot_potential(params: &Params, r: Vec2, y: Vec2) -> f64 {
    match ellipse_b(r, y) {
        Some((b, _)) => {
            faded_exponential(
                b,
                params.robot_strength / params.robot_range,
                params.robot_range,
                params.robot_cutoff(),
            )
            .0
        }
        None => 0.0,
    }
}

/// Robot–robot force on i from j (eq. 4 without the field-of-view weight) for
/// r_ij = r_i − r_j and j's step y_j = s_j e_j: `−∇_{r_ij} V(b)`.
pub fn robot_force(params: &Params, r: Vec2, y: Vec2) -> Vec2 {
    match ellipse_b(r, y) {
        Some((b, grad)) => {
            let (_, dv) = faded_exponential(
                b,
                params.robot_strength / params.robot_range,
                params.robot_range,
                params.robot_cutoff(),
            );
            grad * (-dv)
        }
        None => {
            // Centres coincide (or the ellipse degenerates): push along −y_j, away
            // from where j steps, or along +x if j stands; finite either way.
            let dir = if y.norm() > 1e-9 {
                -y.normalize()
            } else {
                Vec2::new(1.0, 0.0)
            };
            dir * (params.robot_strength / params.robot_range)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> Params {
        Params::paper()
    }

    #[test]
    fn obstacle_force_is_zero_outside_the_safety_region_and_continuous_at_it() {
        let o = Obstacle::Circle {
            center: Vec2::zeros(),
            radius: 0.15,
        };
        let rs = p().obstacle_safe_distance;
        let out = obstacle_force(&p(), &o, Vec2::new(0.15 + rs + 1e-3, 0.0));
        assert_eq!(out, Vec2::zeros());
        let edge = obstacle_force(&p(), &o, Vec2::new(0.15 + rs - 1e-6, 0.0));
        assert!(edge.norm() < 1e-4, "{edge}");
        let close = obstacle_force(&p(), &o, Vec2::new(0.4, 0.0));
        assert!(close.x > 0.0 && close.y.abs() < 1e-12);
    }

    #[test]
    fn robot_force_reduces_to_a_radial_push_for_a_standing_robot() {
        let r = Vec2::new(0.5, 0.0);
        let f = robot_force(&p(), r, Vec2::zeros());
        let b = 0.5;
        let expect = p().robot_strength / p().robot_range
            * ((-b / p().robot_range).exp() - (-p().robot_cutoff() / p().robot_range).exp());
        assert!((f.x - expect).abs() < 1e-12 && f.y.abs() < 1e-12);
    }

    #[test]
    fn robot_force_is_zero_beyond_the_gap_cutoff() {
        let f = robot_force(
            &p(),
            Vec2::new(p().robot_cutoff() + 0.01, 0.0),
            Vec2::zeros(),
        );
        assert_eq!(f, Vec2::zeros());
    }

    #[test]
    fn a_robot_walking_toward_me_pushes_harder_than_one_walking_away() {
        let r = Vec2::new(0.55, 0.0);
        let toward = robot_force(&p(), r, Vec2::new(0.05, 0.0));
        let away = robot_force(&p(), r, Vec2::new(-0.05, 0.0));
        assert!(toward.norm() > away.norm());
    }

    fn at(deg: f64) -> Vec2 {
        let a = deg.to_radians();
        Vec2::new(a.cos(), a.sin()) * 2.0
    }

    #[test]
    fn fov_weight_follows_eq6_without_an_edge() {
        let e = Vec2::new(1.0, 0.0);
        let band = Params {
            fov_edge_deg: 0.0,
            ..Params::paper()
        }
        .fov_band();
        assert_eq!(fov_weight(e, Vec2::new(1.0, 0.5), band), 1.0);
        assert_eq!(fov_weight(e, Vec2::new(-1.0, 0.0), band), 0.5);
        assert_eq!(fov_weight(e, Vec2::new(0.0, 1.0), band), 0.5);
        assert_eq!(fov_weight(e, at(59.9), band), 1.0);
        assert_eq!(fov_weight(e, at(60.1), band), 0.5);
    }

    #[test]
    fn fov_weight_falls_smoothly_across_the_edge() {
        let e = Vec2::new(1.0, 0.0);
        let p = Params::paper();
        let band = p.fov_band();
        // Eq. 6 holds away from the edge, on both sides.
        assert_eq!(fov_weight(e, at(44.9), band), 1.0);
        assert_eq!(fov_weight(e, at(-44.9), band), 1.0);
        assert_eq!(fov_weight(e, at(75.1), band), 0.5);
        assert_eq!(fov_weight(e, at(180.0), band), 0.5);
        // Across the edge it falls without a jump: one tenth of a degree never
        // moves it by more than a hundredth.
        let mut last = fov_weight(e, at(40.0), band);
        for k in 1..=500 {
            let w = fov_weight(e, at(40.0 + 0.1 * f64::from(k)), band);
            assert!(w <= last + 1e-12, "not falling at {k}");
            assert!(last - w < 0.01, "jump of {} at {k}", last - w);
            last = w;
        }
        // The edge narrows to fit, centred on φ: a 170° field with a 15° edge
        // falls from 160° to 180°.
        let field = |deg: f64| {
            Params {
                fov_half_angle_deg: deg,
                ..Params::paper()
            }
            .fov_band()
        };
        let wide = field(170.0);
        assert_eq!(fov_weight(e, at(159.9), wide), 1.0);
        let between = |w: f64| w > 0.5 && w < 1.0;
        assert!(between(fov_weight(e, at(170.0), wide)));
        assert_eq!(fov_weight(e, at(180.0), wide), 0.5);
        // 180° sees all round, 0° only dead ahead; 5° has an edge of 5°.
        assert_eq!(fov_weight(e, at(180.0), field(180.0)), 1.0);
        assert_eq!(fov_weight(e, at(0.0), field(0.0)), 1.0);
        assert_eq!(fov_weight(e, at(1.0), field(0.0)), 0.5);
        assert!(between(fov_weight(e, at(5.0), field(5.0))));
        assert_eq!(fov_weight(e, at(10.1), field(5.0)), 0.5);
        // A direction that is not a number is not seen, as eq. 6 reads it.
        assert_eq!(fov_weight(e, Vec2::new(f64::NAN, 1.0), field(60.0)), 0.5);
    }
}
