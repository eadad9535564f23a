//! The command does not swing with the robot's own heading: a robot turns toward
//! what the law commands, so anything in the law that jumps or swings steeply with
//! the heading feeds back into full turns left and right at the control rate.
//!
//! - the field of view's edge is smooth: sweeping the heading across it moves the
//!   command by little per step (and eq. 6's bare step, which the edge replaces,
//!   jumps there);
//! - a detour's side does not depend on the heading;
//! - a detour fades out with the approach's speed;
//! - a sidestep from a robot whose plan differs from this one's takes its side from
//!   the two plans, not from the consensus term, which swings with the
//!   neighbours' errors (and with this robot's own, weighted by every neighbour).

use socioform_core::consensus::NeighbourError;
use socioform_core::control::{step, Inputs, OtherRobot, Output};
use socioform_core::geometry::{Pose, Vec2};
use socioform_core::params::Params;
use socioform_core::social_force::Obstacle;
use socioform_core::virtual_structure::Reference;

/// A robot at the origin heading `theta`, its reference on it walking at
/// `approach` (so the consensus term is exactly `approach`), and one obstacle.
fn decide(p: &Params, theta: f64, approach: Vec2, obstacle: Obstacle) -> Output {
    step(
        p,
        &Inputs {
            pose: Pose::new(0.0, 0.0, theta),
            reference: Reference {
                position: Vec2::zeros(),
                velocity: approach,
            },
            neighbours: &[],
            others: &[],
            obstacles: &[obstacle],
        },
    )
}

fn circle_at(deg: f64, centre_distance: f64) -> Obstacle {
    let a = deg.to_radians();
    Obstacle::Circle {
        center: Vec2::new(a.cos(), a.sin()) * centre_distance,
        radius: 0.15,
    }
}

/// The largest change of the obstacle's push between two headings 0.001 rad
/// apart, over headings that take the obstacle across the field of view's edge.
fn largest_jump_across_the_edge(p: &Params) -> f64 {
    // The obstacle at 70° to the left, 0.45 m away (0.30 m from its surface,
    // inside R_safe); the heading sweeps from 30° to the left of the x axis to
    // 56° to its right, so the obstacle goes from 40° to 126° off the heading,
    // across the `paper` edge (60° ± 15°) and the `helbing1995` one (100° ± 15°).
    let obstacle = circle_at(70.0, 0.45);
    let approach = Vec2::new(0.0, 0.1);
    let mut last: Option<Vec2> = None;
    let mut largest: f64 = 0.0;
    for k in 0..=1500 {
        let theta = (30.0f64).to_radians() - f64::from(k) * 0.001;
        let push = decide(p, theta, approach, obstacle).obstacle_push;
        if let Some(l) = last {
            largest = largest.max((push - l).norm());
        }
        last = Some(push);
    }
    largest
}

#[test]
fn the_push_does_not_jump_as_the_heading_crosses_the_field_of_views_edge() {
    for (name, p) in [
        ("paper", Params::paper()),
        ("helbing1995", Params::helbing1995()),
    ] {
        let smooth = largest_jump_across_the_edge(&p);
        let bare = largest_jump_across_the_edge(&Params {
            fov_edge_deg: 0.0,
            ..p.clone()
        });
        // eq. 6's step drops the push by half at once at the edge.
        assert!(
            bare > 0.02,
            "{name}: the bare step should jump here: {bare} m/s"
        );
        // With the edge, 0.001 rad of turn moves the push by a small fraction of that.
        assert!(
            smooth < bare / 20.0,
            "{name}: the push moved {smooth} m/s in 0.001 rad of turn (bare step {bare})"
        );
    }
}

#[test]
fn a_detour_takes_the_same_side_whatever_the_heading() {
    let p = Params::paper();
    // The approach (+x) leans a little to one side of the obstacle (its centre
    // 14.5° to the right of it, 0.45 m away) and the right-hand bias a little to
    // the other: the side lies in the soft sign's linear zone, where a bias that
    // followed the heading would move it with every turn. Headings within 20° of
    // the approach keep the obstacle inside the field of view (full weight).
    let obstacle = circle_at(-14.5, 0.45);
    let approach = Vec2::new(0.1, 0.0);
    let straight = decide(&p, 0.0, approach, obstacle).obstacle_push;
    for deg in [-20.0, -10.0, 10.0, 20.0] {
        let turned = decide(&p, f64::to_radians(deg), approach, obstacle).obstacle_push;
        assert!(
            (turned - straight).norm() < 1e-12,
            "heading {deg}°: push {turned:?} against {straight:?} straight on"
        );
    }
}

#[test]
fn a_detour_fades_with_the_approach_speed() {
    let p = Params::paper();
    let obstacle = circle_at(10.0, 0.45);
    let sideways = |p: &Params, speed: f64| {
        let out = decide(p, 0.0, Vec2::new(speed, 0.0), obstacle);
        // The detour is the part of the push along the surface (perpendicular to
        // the normal from the obstacle's centre to the robot).
        let n = -Vec2::new(10f64.to_radians().cos(), 10f64.to_radians().sin());
        let t = Vec2::new(-n.y, n.x);
        out.obstacle_push.dot(&t).abs()
    };
    let unfaded = Params {
        detour_fade_speed: 0.0,
        ..p.clone()
    };
    for speed in [0.002, 0.01, 0.025] {
        let faded = sideways(&p, speed);
        let full = sideways(&unfaded, speed);
        assert!(full > 0.01, "the unfaded detour at {speed} m/s: {full}");
        let share = speed / p.detour_fade_speed;
        assert!(
            (faded - full * share).abs() < 1e-9,
            "at {speed} m/s the detour is {faded}, not {share} of {full}"
        );
    }
    // At and above the fade speed it is the whole detour.
    for speed in [p.detour_fade_speed, 0.08] {
        assert!((sideways(&p, speed) - sideways(&unfaded, speed)).abs() < 1e-12);
    }
}

#[test]
fn a_sidestep_between_robots_with_different_plans_does_not_follow_the_consensus_term() {
    let p = Params::paper();
    // Walking east at the formation pace toward a robot 0.45 m ahead, a little to
    // the left, walking west: the two plans meet almost head on, and the side lies
    // in the soft sign's linear zone.
    let other = OtherRobot {
        position: Vec2::new(0.45, 0.03),
        velocity: Vec2::new(-0.1, 0.0),
        intent: Vec2::new(-0.1, 0.0),
        inflation: 0.0,
    };
    let push = |neighbour_error: Vec2| {
        let neighbours = [NeighbourError {
            weight: 1.0,
            error: neighbour_error,
        }];
        step(
            &p,
            &Inputs {
                pose: Pose::new(0.0, 0.0, 0.0),
                reference: Reference {
                    position: Vec2::zeros(),
                    velocity: Vec2::new(0.1, 0.0),
                },
                neighbours: &neighbours,
                others: &[other],
                obstacles: &[],
            },
        )
    };
    // A neighbour's error of ±3 cm sideways moves the consensus term by ±3 cm/s
    // sideways (the approach it gave would turn by 8°, across the linear zone).
    let calm = push(Vec2::zeros());
    assert!(
        calm.robot_push.norm() > 0.01,
        "the other robot should push: {:?}",
        calm.robot_push
    );
    for e in [Vec2::new(0.0, 0.03), Vec2::new(0.0, -0.03)] {
        let swung = push(e);
        assert!(
            (swung.consensus - calm.consensus).norm() > 0.02,
            "the consensus term should move: {:?}",
            swung.consensus
        );
        assert!(
            (swung.robot_push - calm.robot_push).norm() < 1e-12,
            "neighbour error {e:?}: push {:?} against {:?}",
            swung.robot_push,
            calm.robot_push
        );
    }
}
