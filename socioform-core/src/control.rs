//! One robot's control step: eq. 9 (consensus tracking plus social-force avoidance)
//! with this project's answers to the bare model's failures, the safety layer, and
//! the walking model. This is the one function both the `agent` process and the
//! in-process simulator run.
//!
//! The answers to the known failures of the bare model (SPEC §2):
//! - **Head-on lock.** Two robots walking straight at each other feel pushes that
//!   are exactly opposite to their motion, so they slow down face to face and stop.
//!   Each robot turns part of the push it feels from a robot it walks toward into a
//!   sideways step (the *sidestep*), to the side the encounter already leans to, or
//!   to its right when it leans to neither, as pedestrians do. Both walkers move to
//!   their own right, so they pass each other.
//! - **An obstacle dead ahead.** When the attraction points into an obstacle the
//!   radial push balances it on the line through the centre (a local minimum). Part
//!   of the push is turned along the obstacle's surface (the *detour*), to the side
//!   the attraction already leans to, or to the right.
//! - **Oscillation near walls.** The pushes fade smoothly to zero at the edge of the
//!   safety region (no jump in the command), and the robot turns at a bounded rate,
//!   so a robot walking along a wall settles at a distance instead of bouncing.
//! - **Pushed through a thin wall.** The safety layer (`safety`) limits every step
//!   to the half-plane in front of each nearby obstacle, so no step, however long,
//!   crosses a wall, and bodies never come within the safety margin.
//!
//! - **Turns that chatter.** A robot turns toward what the law commands, so a term
//!   that jumps or swings steeply with the robot's own heading feeds back: the
//!   command swings, the robot turns, the command swings back, in full turns left
//!   and right at the control rate. Eq. 6's field of view is such a jump for a
//!   source at its edge; its weight goes smoothly from 1 to c across the edge
//!   instead (`fov_edge_deg`). The sidestep's and the detour's side and their
//!   right-hand bias follow the approach, never the heading. And both fade out with
//!   the approach's speed below `detour_fade_speed`: an approach that slow has a
//!   direction that turns with every step, and a side chosen by it flips. The
//!   consensus term swings too, with the neighbours' errors: the sidestep from a
//!   robot with another plan takes its approach from this robot's plan and the
//!   other's intent.
//!
//! - **Formations that meet and jam.** Pushes act only at short range, so two
//!   formations walking into each other meet body to body and lock in a crowd.
//!   A robot whose course would bring it within `anticipation_clearance` of another
//!   robot in front of it within `anticipation_horizon` steps aside early, away from
//!   where the two would pass closest (to its right when they would meet dead on),
//!   the more the sooner and closer the meeting (*anticipation*). Robots walking
//!   together have no closing speed and do not anticipate each other.
//!
//! The sidestep and the detour are turned pushes, not gradients: each is
//! perpendicular to its radial force and proportional to it, so it vanishes where the
//! force does and never pushes a robot toward what it avoids.

use crate::consensus::{consensus_term, NeighbourError};
use crate::geometry::{clamp_norm, perp_left, perp_right, Pose, Vec2};
use crate::params::Params;
use crate::safety::{self, Constraint};
use crate::social_force::{fov_weight, obstacle_force, robot_force, FovBand, Obstacle};
use crate::virtual_structure::Reference;
use crate::walking::{plan_step, StepCommand};

/// Another robot as this one sees it, for avoidance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OtherRobot {
    pub position: Vec2,
    pub velocity: Vec2,
    /// Where it means to go (m/s): its plan, the velocity of its reference ṙ^d (as a
    /// neighbour publishes it), or its perceived velocity when that is not known.
    /// Anticipation predicts from plans — this robot's own ṙ^d and the other's
    /// intent: a prediction from velocities, or from a term that feeds back the
    /// robot's own position, sees each step aside, answers it, and chatters.
    pub intent: Vec2,
    /// How much larger than a body to treat it (m): how far it may have walked
    /// since its pose was seen, for a pose that is not fresh. 0 when fresh.
    pub inflation: f64,
}

/// Everything one control step needs.
#[derive(Debug, Clone, Copy)]
pub struct Inputs<'a> {
    pub pose: Pose,
    pub reference: Reference,
    /// The neighbours of the communication graph that are heard.
    pub neighbours: &'a [NeighbourError],
    /// Other robots near enough to matter (any order).
    pub others: &'a [OtherRobot],
    pub obstacles: &'a [Obstacle],
}

/// What one control step decided, with its parts for logs and tools.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Output {
    pub command: StepCommand,
    /// r_i − r_i^d, the robot's information state.
    pub error: Vec2,
    /// u_i^ca (eq. 8).
    pub consensus: Vec2,
    /// Σ_o F_io with the detours.
    pub obstacle_push: Vec2,
    /// Σ_j F_ij with the sidesteps.
    pub robot_push: Vec2,
    /// u_i (eq. 9) after the safety layer, the velocity the step follows.
    pub desired: Vec2,
    /// True if the safety layer changed the step.
    pub safety_active: bool,
}

/// The binding constraints of one step, kept on the stack. Only bodies within one
/// step of contact give constraints, so a few slots suffice; if more arrive, the
/// tightest are kept.
struct Constraints {
    items: [Constraint; 24],
    len: usize,
}

impl Default for Constraints {
    fn default() -> Self {
        Constraints {
            items: [Constraint::new(Vec2::zeros(), 0.0); 24],
            len: 0,
        }
    }
}

impl Constraints {
    fn push(&mut self, c: Constraint) {
        if self.len < self.items.len() {
            self.items[self.len] = c;
            self.len += 1;
        } else if let Some(loosest) = self
            .items
            .iter_mut()
            .max_by(|a, b| a.allowed.total_cmp(&b.allowed))
            .filter(|l| l.allowed > c.allowed)
        {
            *loosest = c;
        }
    }

    fn as_slice(&self) -> &[Constraint] {
        &self.items[..self.len]
    }
}

/// Smooth sign with a linear zone of ±0.1, so that the chosen side never jumps.
fn soft_sign(s: f64) -> f64 {
    (s / 0.1).clamp(-1.0, 1.0)
}

/// A push perpendicular to `n` (unit, from the source toward the robot) for a
/// robot whose approach velocity is `approach`: magnitude `gain · |force| ·
/// head-on-ness`, on the side the approach leans to, biased to the right of the
/// approach, and faded out with the approach's speed below `fade_speed`.
///
/// Nothing here depends on the robot's heading, which the push itself turns: a
/// side chosen by the heading swings with every turn the push commands, and the
/// robot answers with full turns left and right at the control rate.
fn turned_push(force: Vec2, n: Vec2, approach: Vec2, p: &Params, gain: f64) -> Vec2 {
    let speed = approach.norm();
    if gain == 0.0 || speed < 1e-9 {
        return Vec2::zeros();
    }
    let a = approach / speed;
    let head_on = -a.dot(&n);
    if head_on <= 0.0 {
        return Vec2::zeros();
    }
    let t = perp_left(n);
    // perp_right(a) · t = −a · n: the bias leans the way a robot coming head on
    // would step to its right.
    let side = soft_sign(a.dot(&t) + p.side_bias * perp_right(a).dot(&t));
    let fade = if p.detour_fade_speed > 0.0 {
        (speed / p.detour_fade_speed).min(1.0)
    } else {
        1.0
    };
    t * (gain * force.norm() * head_on * side * fade)
}

/// Sideways velocity to step aside from a robot at relative position `p` (from me to
/// it) with closing velocity `w` (my intended velocity minus its velocity), seen
/// through the field of view `band` (the step's own, worked out once per step).
fn anticipation(p: &Params, rel: Vec2, w: Vec2, heading: Vec2, band: FovBand) -> Vec2 {
    let w2 = w.norm_squared();
    if p.anticipation_horizon <= 0.0 || w2 < 1e-6 {
        return Vec2::zeros();
    }
    let closing = w.dot(&rel);
    let dist = rel.norm();
    if closing <= 0.0 || dist >= p.anticipation_range || dist < 1e-9 {
        return Vec2::zeros();
    }
    // Every factor below is continuous, and zero wherever a gate above cuts, so the
    // step aside never jumps: a jump makes two robots that answer each other chatter
    // at the control rate. (With `fov_edge_deg = 0`, eq. 6's bare step, the field
    // of view jumps at its edge here too: a user who asks for the step gets it.)
    //
    // The field of view, with its smooth edge.
    let seen = fov_weight(heading, rel, band);
    // Faded in over the last half metre of the range.
    let near = ((p.anticipation_range - dist) / 0.5).clamp(0.0, 1.0);
    let tau = closing / w2;
    if tau >= p.anticipation_horizon {
        return Vec2::zeros();
    }
    let miss = rel - w * tau;
    let dmin = miss.norm();
    if dmin >= p.anticipation_clearance {
        return Vec2::zeros();
    }
    let wn = w / w2.sqrt();
    let right = perp_right(wn);
    // Away from the other's closest point (lateral to w, opposite to `miss`); when
    // the two would meet nearly dead on, blended toward the right, through zero
    // rather than by a flip.
    let lateral = -(miss - wn * wn.dot(&miss));
    let blend = 0.05 * p.anticipation_clearance;
    let l = lateral.norm();
    let side = lateral / l.max(blend) + right * (1.0 - l / blend).max(0.0);
    // Faded out in the last second before the closest approach, where the pushes
    // and the safety layer take over.
    let soon = tau.min(1.0);
    let urgency = seen
        * near
        * soon
        * (1.0 - tau / p.anticipation_horizon)
        * (1.0 - dmin / p.anticipation_clearance);
    side * (p.anticipation_gain * p.max_speed() * urgency)
}

/// The control step of eq. 9 for one robot.
pub fn step(p: &Params, inputs: &Inputs<'_>) -> Output {
    let pose = inputs.pose;
    let stand = Output {
        command: StepCommand::stand(p.step_period),
        error: Vec2::zeros(),
        consensus: Vec2::zeros(),
        obstacle_push: Vec2::zeros(),
        robot_push: Vec2::zeros(),
        desired: Vec2::zeros(),
        safety_active: false,
    };
    let r = pose.position();
    let rd = inputs.reference;
    let finite = |v: Vec2| v.x.is_finite() && v.y.is_finite();
    if !pose.is_finite() || !finite(rd.position) || !finite(rd.velocity) {
        return stand;
    }
    let heading = pose.heading();
    let error = r - rd.position;
    let consensus = consensus_term(p.alpha, rd.velocity, error, inputs.neighbours);
    if !(finite(error) && finite(consensus)) {
        // Numbers too large to compute with: stand, and publish nothing non-finite.
        return stand;
    }
    let radius = p.body_radius;
    let band = p.fov_band();
    let lookahead = p.step_period;
    // The longest displacement one step can make; a constraint that allows more
    // than this cannot bind.
    let max_disp = p
        .max_step_forward
        .max(p.max_step_backward)
        .hypot(p.max_step_side);
    let mut constraints = Constraints::default();
    let mut obstacle_push = Vec2::zeros();
    for o in inputs.obstacles {
        if !o.is_finite() {
            continue;
        }
        let Some((d, n)) = o.distance_and_normal(r) else {
            continue;
        };
        if d < p.obstacle_safe_distance {
            let f = obstacle_force(p, o, r) * fov_weight(heading, -n, band);
            obstacle_push += f + turned_push(f, n, consensus, p, p.obstacle_detour_gain);
        }
        let allowed = d - radius - p.safety_margin;
        if allowed < max_disp {
            constraints.push(Constraint::new(n, allowed));
        }
    }

    let mut robot_push = Vec2::zeros();
    let range = p.interaction_radius();
    let robot_cutoff = p.robot_cutoff();
    for other in inputs.others {
        if !finite(other.position) || !finite(other.velocity) || !other.inflation.is_finite() {
            continue;
        }
        let rij = r - other.position;
        let dist = rij.norm();
        if dist < 1e-9 {
            // Same centre: nothing defines a direction; the safety layer below
            // cannot either, so stand rather than guess.
            return Output {
                error,
                consensus,
                ..stand
            };
        }
        let inflation = other.inflation.max(0.0);
        if dist - inflation > range {
            continue;
        }
        let n = rij / dist;
        let intent = if finite(other.intent) {
            other.intent
        } else {
            other.velocity
        };
        // b ≥ ‖r‖ − ‖y‖, so beyond the cut-off plus one step the force is zero.
        if dist - inflation < robot_cutoff + p.max_step_forward {
            let eff = rij * ((dist - inflation).max(1e-3) / dist);
            let y = clamp_norm(other.velocity * p.step_period, p.max_step_forward);
            let f = robot_force(p, eff, y) * fov_weight(heading, -rij, band);
            // The sidestep's approach: this robot's plan less the other's intent
            // (its plan when it is a neighbour, else its perceived velocity). The
            // consensus term swings with the neighbours' errors and with this
            // robot's own, weighted by every neighbour (nine in a formation of
            // ten), so a side taken from it flips as the sidestep itself moves the
            // robot, and the two answer each other at the control rate. Robots
            // walking one plan (formation mates) have no planned approach: theirs
            // stays the consensus term less the other's velocity, blended in below
            // `detour_fade_speed` (at least 0.01 m/s) of planned approach, so the
            // source of the side does not switch at once.
            let planned = rd.velocity - intent;
            let w = (planned.norm() / p.detour_fade_speed.max(0.01)).min(1.0);
            let approach = planned * w + (consensus - other.velocity) * (1.0 - w);
            robot_push += f + turned_push(f, n, approach, p, p.robot_sidestep_gain);
        }
        robot_push += anticipation(p, -rij, rd.velocity - intent, heading, band);
        let allowed = 0.5 * (dist - inflation - 2.0 * radius - p.safety_margin);
        if allowed < max_disp {
            constraints.push(Constraint::new(n, allowed));
        }
    }

    if !(finite(obstacle_push)
        && finite(robot_push)
        && finite(consensus + obstacle_push + robot_push))
    {
        // Pushes too large to compute with (from huge but finite inputs): stand.
        return Output {
            error,
            consensus,
            ..stand
        };
    }
    let u = consensus + obstacle_push + robot_push;
    let delta = clamp_norm(u * lookahead, max_disp);
    let safe = safety::filter(delta, constraints.as_slice());
    let safety_active = (safe - delta).norm() > 1e-12;
    let desired = safe / lookahead;
    let command = plan_step(p, &pose, desired);
    Output {
        command,
        error,
        consensus,
        obstacle_push,
        robot_push,
        desired,
        safety_active,
    }
}
