//! Gains and limits of the control law, the shipped presets, and their validation.
//!
//! Every default names its source. The paper (Sadiyoko et al. 2015) gives the body
//! radius, the step limits and the field of view only; every other number of the
//! `paper` preset was chosen here, for the reason given beside it, and checked on
//! the paper's scenario (`deploy/scenarios/paper-fig10.toml`).

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;

/// All parameters of one robot's control law and walking model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Params {
    /// Robot body radius R (m). Paper III.D, assumption 1: 0.2 m.
    pub body_radius: f64,

    /// Tracking gain α_i of eq. 8 (1/s). Chosen here: 0.5 brings a robot back to
    /// its reference with a 2 s time constant, slower than a step period (0.5 s) so
    /// the walking layer can follow it.
    pub alpha: f64,

    /// Obstacle strength C_s of eq. 5 (m/s at zero clearance). Chosen here: 1.0,
    /// so that at 0.1 m of clearance the push (≈0.6 m/s) exceeds any attraction the
    /// walking layer can follow (top speed 0.16 m/s).
    pub obstacle_strength: f64,
    /// Obstacle range B of eq. 5 (m). Chosen here: 0.2 m, Helbing & Molnár's R.
    pub obstacle_range: f64,
    /// R_safe (m): the obstacle term acts only while the surface distance from the
    /// robot's centre to the obstacle is below it (paper eq. 13, IV.A). Chosen here:
    /// 0.6 m, three body radii, so a robot walking at 0.1 m/s has 4 s to go around.
    pub obstacle_safe_distance: f64,

    /// Robot–robot strength C_d of eq. 4 (m²/s). Chosen here: 0.6.
    pub robot_strength: f64,
    /// Robot–robot range σ of eq. 4 (m). Chosen here: 0.2 m.
    pub robot_range: f64,
    /// The robot–robot term acts only while the gap between bodies (b − 2R) is below
    /// this (m). Chosen here: 0.3 m, smaller than the gap inside the paper's triangle
    /// formation (0.34 m), so that a formation is not pushed apart by its own members
    /// (SPEC §2).
    pub robot_safe_gap: f64,

    /// Half-angle φ of the field of view (degrees), eq. 6. Paper IV: 60°.
    pub fov_half_angle_deg: f64,
    /// Weight c of what lies outside the field of view, eq. 6. Helbing & Molnár 1995: 0.5.
    pub fov_outside_weight: f64,
    /// Half-width of the field of view's edge (degrees): within φ ± this the weight
    /// of eq. 6 goes smoothly from 1 to c instead of jumping (0 = eq. 6's step, as
    /// the paper writes it). Chosen here: 15°. With the step, a source at the edge
    /// flips its force between full and c at every turn of 4° a control period
    /// makes, and the robot answers with full turns left and right at the control
    /// rate (with the step and the detours' old side, the paper run had 59 turn
    /// reversals; a trial build with a like edge alone, 29; with the edge and the
    /// detours' side and fade below, 0). Anticipation's field of view has the same edge.
    pub fov_edge_deg: f64,

    /// Detour gain: share of an obstacle's push turned into a sideways push around it
    /// when the robot walks straight at it (the answer to the local minimum of an
    /// obstacle dead ahead). Chosen here: 1.0.
    pub obstacle_detour_gain: f64,
    /// Sidestep gain: share of another robot's push turned into a step to the right
    /// when the two walk head-on (the answer to symmetric head-on lock, after the
    /// pedestrians' side preference). Chosen here: 1.0.
    pub robot_sidestep_gain: f64,
    /// How strongly a robot prefers the right of its approach when a detour or a
    /// sidestep has no side of its own (0 = no preference). Chosen here: 0.3.
    pub side_bias: f64,
    /// Approach speed (m/s) below which a detour or a sidestep fades out with it: an
    /// approach that slow has no direction worth going around by, and the little
    /// it has turns with every step. A sidestep's approach is this robot's plan
    /// less the other's intent from this speed of it up (0.01 m/s when this is 0),
    /// and blends into the consensus term less the other's velocity below it.
    /// Chosen here: 0.05 m/s, half the formation pace.
    pub detour_fade_speed: f64,

    /// Anticipation horizon (s): a robot on a course that would bring it within
    /// `anticipation_clearance` of another robot within this time starts to step
    /// aside, before any push is felt (the answer to formations that meet and jam).
    /// Chosen here: 15 s: at the robots' walking pace (0.1 m/s each) two robots
    /// walking at each other then start to part 3 m apart. 0 turns it off.
    pub anticipation_horizon: f64,
    /// Farthest another robot is anticipated (m, centre to centre). Chosen here:
    /// 2.5 m, about six body widths, which bounds the neighbour search.
    pub anticipation_range: f64,
    /// Miss distance between centres (m) below which a robot anticipates: 2R plus a
    /// gap. Chosen here: 0.8 m, the robot–robot cut-off with a margin.
    pub anticipation_clearance: f64,
    /// Largest sideways speed of anticipation, as a share of the top speed. Chosen here: 1.0, so that a lone robot parts by more than a body width against its own tracking gain.
    pub anticipation_gain: f64,

    /// Time of one walking step (s). Chosen here: 0.5 s, so the NAO's 0.08 m step
    /// gives a top speed of 0.16 m/s, above the paper's 0.1 m/s formation speed.
    pub step_period: f64,
    /// Largest forward step (m). Paper III.C: 0.08 m.
    pub max_step_forward: f64,
    /// Largest backward step (m). Chosen here: 0.04 m, half the forward step: a
    /// walker steps back only a little.
    pub max_step_backward: f64,
    /// Largest sideways step (m). Paper III.C: 0.06 m.
    pub max_step_side: f64,
    /// Largest turn per step (rad). Chosen here: 0.35 rad (20°), below the NAO's
    /// own limit, so a robot turns toward its direction over a few steps.
    pub max_step_turn: f64,
    /// Below this commanded speed (m/s) the robot does not turn: it stands, or
    /// steps without turning, so that a robot at rest does not spin on noise.
    /// Chosen here: 0.02 m/s.
    pub turn_deadband_speed: f64,

    /// Clearance (m) the safety layer keeps between bodies, and between a body and
    /// an obstacle, whatever the forces say. Chosen here: 0.03 m.
    pub safety_margin: f64,
}

/// The names of the shipped presets.
pub const PRESETS: &[&str] = &["paper", "helbing1995"];

impl Default for Params {
    fn default() -> Self {
        Params::paper()
    }
}

impl Params {
    /// The paper's parameters (φ = 60°) with this project's choices for what it leaves open.
    pub fn paper() -> Self {
        Params {
            body_radius: 0.2,
            alpha: 0.5,
            obstacle_strength: 1.0,
            obstacle_range: 0.2,
            obstacle_safe_distance: 0.6,
            robot_strength: 0.6,
            robot_range: 0.2,
            robot_safe_gap: 0.3,
            fov_half_angle_deg: 60.0,
            fov_outside_weight: 0.5,
            fov_edge_deg: 15.0,
            obstacle_detour_gain: 1.0,
            robot_sidestep_gain: 1.0,
            side_bias: 0.3,
            detour_fade_speed: 0.05,
            anticipation_horizon: 15.0,
            anticipation_range: 2.5,
            anticipation_clearance: 0.8,
            anticipation_gain: 1.0,
            step_period: 0.5,
            max_step_forward: 0.08,
            max_step_backward: 0.04,
            max_step_side: 0.06,
            max_step_turn: 0.35,
            turn_deadband_speed: 0.02,
            safety_margin: 0.03,
        }
    }

    /// Helbing & Molnár 1995: V0 = 2.1 m²/s², σ = 0.3 m, U0 = 10 m²/s², R = 0.2 m,
    /// φ = 100°, c = 0.5, τ = 0.5 s. Their forces are accelerations; this law commands
    /// a velocity, so each is multiplied by the relaxation time τ: C_d = τ·V0 and
    /// C_s = τ·U0/R, B = R. The safety regions (cut-offs), which the 1995 model does
    /// not have, keep the `paper` values.
    pub fn helbing1995() -> Self {
        let tau = 0.5;
        let v0 = 2.1;
        let u0 = 10.0;
        let r_wall = 0.2;
        Params {
            robot_strength: tau * v0,
            robot_range: 0.3,
            obstacle_strength: tau * u0 / r_wall,
            obstacle_range: r_wall,
            fov_half_angle_deg: 100.0,
            fov_outside_weight: 0.5,
            ..Params::paper()
        }
    }

    /// A preset by name.
    pub fn preset(name: &str) -> Option<Self> {
        match name {
            "paper" => Some(Params::paper()),
            "helbing1995" => Some(Params::helbing1995()),
            _ => None,
        }
    }

    /// Top forward walking speed (m/s).
    pub fn max_speed(&self) -> f64 {
        self.max_step_forward / self.step_period
    }

    /// The field of view's edge as cosines of the angle from the walking
    /// direction: (outer, inner) = (cos(φ + edge), cos(φ − edge)). The edge is
    /// narrowed to fit between 0° and 180°, so that it stays centred on φ: a
    /// field of 180° sees all round, one of 0° only dead ahead. Equal when the
    /// edge is 0.
    pub fn fov_band(&self) -> crate::social_force::FovBand {
        let phi = self.fov_half_angle_deg;
        let edge = self.fov_edge_deg.min(phi).min(180.0 - phi).max(0.0);
        crate::social_force::FovBand {
            outer: (phi + edge).to_radians().cos(),
            inner: (phi - edge).to_radians().cos(),
            outside: self.fov_outside_weight,
        }
    }

    /// Centre distance below which the robot–robot term is active (b_s = 2R + gap).
    pub fn robot_cutoff(&self) -> f64 {
        2.0 * self.body_radius + self.robot_safe_gap
    }

    /// How far another robot can matter to this one (m, centre to centre): the
    /// larger of the force's reach and the safety layer's look-ahead.
    pub fn interaction_radius(&self) -> f64 {
        let lookahead = 2.0 * self.max_step_forward + 2.0 * self.body_radius + self.safety_margin;
        // The elliptical potential reaches a little further than b when the other
        // robot walks away: b ≤ ‖r‖ + s/2.
        let anticipation = if self.anticipation_horizon > 0.0 {
            self.anticipation_range
        } else {
            0.0
        };
        (self.robot_cutoff() + self.max_step_forward)
            .max(lookahead)
            .max(anticipation)
    }

    /// Checks every value against its allowed range; the error names the key.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let checks: [(&str, f64, f64, f64, bool); 26] = [
            ("body_radius", self.body_radius, 0.01, 2.0, false),
            ("alpha", self.alpha, 0.0, 20.0, false),
            (
                "obstacle_strength",
                self.obstacle_strength,
                0.0,
                100.0,
                true,
            ),
            ("obstacle_range", self.obstacle_range, 0.01, 5.0, false),
            (
                "obstacle_safe_distance",
                self.obstacle_safe_distance,
                0.01,
                10.0,
                false,
            ),
            ("robot_strength", self.robot_strength, 0.0, 100.0, true),
            ("robot_range", self.robot_range, 0.01, 5.0, false),
            ("robot_safe_gap", self.robot_safe_gap, 0.01, 10.0, false),
            (
                "fov_half_angle_deg",
                self.fov_half_angle_deg,
                0.0,
                180.0,
                true,
            ),
            (
                "fov_outside_weight",
                self.fov_outside_weight,
                0.0,
                1.0,
                true,
            ),
            ("fov_edge_deg", self.fov_edge_deg, 0.0, 45.0, true),
            (
                "obstacle_detour_gain",
                self.obstacle_detour_gain,
                0.0,
                10.0,
                true,
            ),
            (
                "robot_sidestep_gain",
                self.robot_sidestep_gain,
                0.0,
                10.0,
                true,
            ),
            ("side_bias", self.side_bias, 0.0, 10.0, true),
            ("detour_fade_speed", self.detour_fade_speed, 0.0, 1.0, true),
            (
                "anticipation_horizon",
                self.anticipation_horizon,
                0.0,
                60.0,
                true,
            ),
            (
                "anticipation_range",
                self.anticipation_range,
                0.0,
                20.0,
                true,
            ),
            (
                "anticipation_clearance",
                self.anticipation_clearance,
                0.0,
                5.0,
                true,
            ),
            ("anticipation_gain", self.anticipation_gain, 0.0, 1.0, true),
            ("step_period", self.step_period, 0.05, 5.0, false),
            ("max_step_forward", self.max_step_forward, 0.001, 1.0, false),
            ("max_step_backward", self.max_step_backward, 0.0, 1.0, true),
            ("max_step_side", self.max_step_side, 0.0, 1.0, true),
            (
                "max_step_turn",
                self.max_step_turn,
                0.001,
                std::f64::consts::PI,
                false,
            ),
            (
                "turn_deadband_speed",
                self.turn_deadband_speed,
                0.0,
                1.0,
                true,
            ),
            ("safety_margin", self.safety_margin, 0.0, 1.0, true),
        ];
        for (key, value, lo, hi, lo_inclusive) in checks {
            let low_ok = if lo_inclusive {
                value >= lo
            } else {
                value > lo
            };
            if !value.is_finite() || !low_ok || value > hi {
                let open = if lo_inclusive { "[" } else { "(" };
                return Err(ConfigError::OutOfRange {
                    key: format!("params.{key}"),
                    value: crate::error::shown(value),
                    allowed: format!("a number in {open}{lo}, {hi}]"),
                });
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_are_valid() {
        for name in PRESETS {
            Params::preset(name)
                .expect("preset exists")
                .validate()
                .expect("preset valid");
        }
        assert!(Params::preset("nope").is_none());
    }

    #[test]
    fn helbing_preset_carries_the_published_numbers() {
        let p = Params::helbing1995();
        assert_eq!(p.robot_range, 0.3);
        assert_eq!(p.fov_half_angle_deg, 100.0);
        assert!((p.robot_strength - 1.05).abs() < 1e-12);
        assert!((p.obstacle_strength - 25.0).abs() < 1e-12);
    }

    #[test]
    fn a_negative_gain_names_its_key() {
        let p = Params {
            alpha: -1.0,
            ..Params::paper()
        };
        let e = p.validate().unwrap_err().to_string();
        assert!(e.contains("params.alpha"), "{e}");
    }
}
