//! Properties of the pure control law over random inputs (proptest).
//!
//! - every command `control::step` returns is finite and within the walking limits,
//!   for any finite input and for inputs with NaN, ±inf and 1e300 mixed in (these
//!   with any field of view, edge and detour fade the parameters allow);
//! - each force is minus the gradient of its potential (central differences);
//! - the order of neighbours, other robots and obstacles does not change the step;
//! - a robot exactly at its reference with everyone else there too stands still,
//!   and a common offset of all members cancels out of the neighbour sum;
//! - the safety filter's output satisfies every constraint, in any order of them;
//! - `StepCommand::saturated` is within limits and idempotent.

use proptest::prelude::*;
use proptest::test_runner::{Config as ProptestConfig, FileFailurePersistence};

use socioform_core::consensus::{consensus_term, NeighbourError};
use socioform_core::control::{step, Inputs, OtherRobot, Output};
use socioform_core::geometry::{Pose, Vec2};
use socioform_core::params::Params;
use socioform_core::safety::{filter, Constraint};
use socioform_core::social_force::{
    ellipse_b, obstacle_force, obstacle_potential, robot_force, robot_potential, Obstacle,
};
use socioform_core::virtual_structure::Reference;
use socioform_core::walking::StepCommand;

const CASES: u32 = 256;

// ---------------------------------------------------------------- strategies

fn preset() -> impl Strategy<Value = Params> {
    prop_oneof![Just(Params::paper()), Just(Params::helbing1995())]
}

/// A preset with its field of view and its detours' shaping anywhere in their
/// allowed ranges (`Params::validate`), the ends included.
fn shaped_preset() -> impl Strategy<Value = Params> {
    let fov = prop_oneof![Just(0.0), Just(180.0), 0.0f64..=180.0];
    let edge = prop_oneof![Just(0.0), Just(45.0), 0.0f64..=45.0];
    let fade = prop_oneof![Just(0.0), Just(1.0), 0.0f64..=1.0];
    (preset(), fov, edge, fade).prop_map(|(p, fov, edge, fade)| {
        let p = Params {
            fov_half_angle_deg: fov,
            fov_edge_deg: edge,
            detour_fade_speed: fade,
            ..p
        };
        p.validate().expect("within the allowed ranges");
        p
    })
}

fn vec2(range: f64) -> impl Strategy<Value = Vec2> {
    (-range..=range, -range..=range).prop_map(|(x, y)| Vec2::new(x, y))
}

/// A number that is sometimes NaN, ±inf, ±1e300, f64::MAX or 0, else within ±range.
fn hostile(range: f64) -> impl Strategy<Value = f64> {
    prop_oneof![
        6 => -range..=range,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(f64::MAX),
        1 => Just(0.0),
    ]
}

fn hostile_vec2(range: f64) -> impl Strategy<Value = Vec2> {
    (hostile(range), hostile(range)).prop_map(|(x, y)| Vec2::new(x, y))
}

/// A pose within ±50 m and any heading, including many turns.
fn pose() -> impl Strategy<Value = Pose> {
    (vec2(50.0), -1e4f64..1e4).prop_map(|(p, t)| Pose::new(p.x, p.y, t))
}

fn neighbour() -> impl Strategy<Value = NeighbourError> {
    (0.0f64..=3.0, vec2(5.0)).prop_map(|(weight, error)| NeighbourError { weight, error })
}

/// Another robot somewhere relative to `me`: near it (overlapping, at the same
/// point) or anywhere in the hall.
fn other_near(me: Vec2) -> impl Strategy<Value = OtherRobot> {
    let place = prop_oneof![
        1 => Just(me),
        3 => vec2(1.0).prop_map(move |d| me + d),
        1 => vec2(50.0),
    ];
    (place, vec2(2.0), 0.0f64..=1.0).prop_map(|(position, velocity, inflation)| OtherRobot {
        position,
        velocity,
        intent: velocity,
        inflation,
    })
}

/// A circle or a wall near `me` (the robot may be inside the circle, at its
/// centre, on the wall or at one of its ends) or anywhere in the hall.
fn obstacle_near(me: Vec2) -> impl Strategy<Value = Obstacle> {
    let centre = prop_oneof![
        1 => Just(me),
        3 => vec2(1.5).prop_map(move |d| me + d),
        1 => vec2(50.0),
    ];
    let circle =
        (centre, 0.01f64..=2.0).prop_map(|(center, radius)| Obstacle::Circle { center, radius });
    let end = prop_oneof![
        1 => Just(me),
        3 => vec2(2.0).prop_map(move |d| me + d),
        1 => vec2(50.0),
    ];
    let wall = (end, vec2(3.0), -0.5f64..=1.5, any::<bool>()).prop_map(|(a, ab, t, through_me)| {
        // Sometimes the robot's centre lies exactly on the wall line.
        if through_me {
            let a2 = a - ab * t;
            Obstacle::Wall { a: a2, b: a2 + ab }
        } else {
            Obstacle::Wall { a, b: a + ab }
        }
    });
    prop_oneof![circle, wall]
}

/// Finite inputs of one control step: params, pose, reference, neighbours,
/// others, obstacles.
type World = (
    Params,
    Pose,
    Reference,
    Vec<NeighbourError>,
    Vec<OtherRobot>,
    Vec<Obstacle>,
);

fn world() -> impl Strategy<Value = World> {
    (preset(), pose()).prop_flat_map(|(params, pose)| {
        let me = pose.position();
        let reference = prop_oneof![
            1 => (Just(me), vec2(5.0)).boxed(),
            3 => (vec2(1.0).prop_map(move |d| me + d), vec2(5.0)).boxed(),
            1 => (vec2(50.0), vec2(5.0)).boxed(),
        ]
        .prop_map(|(position, velocity)| Reference { position, velocity });
        (
            Just(params),
            Just(pose),
            reference,
            proptest::collection::vec(neighbour(), 0..=6),
            proptest::collection::vec(other_near(me), 0..=8),
            proptest::collection::vec(obstacle_near(me), 0..=4),
        )
    })
}

fn hostile_world() -> impl Strategy<Value = World> {
    let pose =
        (hostile(50.0), hostile(50.0), hostile(1e4)).prop_map(|(x, y, t)| Pose::new(x, y, t));
    let reference = (hostile_vec2(50.0), hostile_vec2(5.0))
        .prop_map(|(position, velocity)| Reference { position, velocity });
    let neighbour = (hostile(3.0), hostile_vec2(5.0))
        .prop_map(|(weight, error)| NeighbourError { weight, error });
    let other = (hostile_vec2(50.0), hostile_vec2(2.0), hostile(1.0)).prop_map(
        |(position, velocity, inflation)| OtherRobot {
            position,
            velocity,
            intent: velocity,
            inflation,
        },
    );
    let obstacle = prop_oneof![
        (hostile_vec2(50.0), hostile(2.0))
            .prop_map(|(center, radius)| Obstacle::Circle { center, radius }),
        (hostile_vec2(50.0), hostile_vec2(50.0)).prop_map(|(a, b)| Obstacle::Wall { a, b }),
    ];
    (
        shaped_preset(),
        pose,
        reference,
        proptest::collection::vec(neighbour, 0..=6),
        proptest::collection::vec(other, 0..=8),
        proptest::collection::vec(obstacle, 0..=4),
    )
}

fn run(w: &World) -> Output {
    let (params, pose, reference, neighbours, others, obstacles) = w;
    step(
        params,
        &Inputs {
            pose: *pose,
            reference: *reference,
            neighbours,
            others,
            obstacles,
        },
    )
}

fn finite(v: Vec2) -> bool {
    v.x.is_finite() && v.y.is_finite()
}

/// Which fields of an output are not finite (empty when all are).
fn non_finite_fields(o: &Output) -> Vec<&'static str> {
    let c = &o.command;
    let mut bad = Vec::new();
    for (name, ok) in [
        ("command.step_x", c.step_x.is_finite()),
        ("command.step_y", c.step_y.is_finite()),
        ("command.step_theta", c.step_theta.is_finite()),
        ("command.period", c.period.is_finite()),
        ("error", finite(o.error)),
        ("consensus", finite(o.consensus)),
        ("obstacle_push", finite(o.obstacle_push)),
        ("robot_push", finite(o.robot_push)),
        ("desired", finite(o.desired)),
    ] {
        if !ok {
            bad.push(name);
        }
    }
    bad
}

/// A displacement with NaN, ±inf or ±1e300 mixed in.
fn displacement_with_hostile_values() -> impl Strategy<Value = Vec2> {
    let v = prop_oneof![
        3 => -1.0f64..=1.0,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(1e300),
        1 => Just(-1e300),
    ];
    (v.clone(), v).prop_map(|(x, y)| Vec2::new(x, y))
}

/// A permutation of 0..n from random keys (ties broken by index).
fn permutation(n: usize, keys: &[u64]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by_key(|&i| (keys[i % keys.len()], i));
    idx
}

fn permuted<T: Copy>(v: &[T], keys: &[u64]) -> Vec<T> {
    permutation(v.len(), keys)
        .into_iter()
        .map(|i| v[i])
        .collect()
}

/// Central-difference gradient of `f` at `r` with step `h`.
fn numeric_gradient(f: impl Fn(Vec2) -> f64, r: Vec2, h: f64) -> Vec2 {
    let dx = Vec2::new(h, 0.0);
    let dy = Vec2::new(0.0, h);
    Vec2::new(
        (f(r + dx) - f(r - dx)) / (2.0 * h),
        (f(r + dy) - f(r - dy)) / (2.0 * h),
    )
}

const H: f64 = 1e-6;

/// |F − (−∇P)| ≤ 1e-4 · max(|F|, 1e-3).
fn assert_is_minus_gradient(force: Vec2, grad: Vec2, what: &str) -> Result<(), TestCaseError> {
    let diff = (force + grad).norm();
    let tol = 1e-4 * force.norm().max(1e-3);
    prop_assert!(
        diff <= tol,
        "{what}: F = {:?}, -∇P = {:?}, |F + ∇P| = {diff:e} > {tol:e}",
        force,
        -grad
    );
    Ok(())
}

// ---------------------------------------------------------------- properties

proptest! {
    #![proptest_config(ProptestConfig {
        // Failures are kept beside this file (properties.proptest-regressions)
        // and replayed first.
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource("proptest-regressions"))),
        ..ProptestConfig::with_cases(CASES)
    })]

    #[test]
    fn the_command_for_any_finite_input_is_finite_and_within_the_walking_limits(w in world()) {
        let out = run(&w);
        prop_assert!(out.command.within_limits(&w.0), "{:?}", out.command);
        let bad = non_finite_fields(&out);
        prop_assert!(bad.is_empty(), "non-finite {:?} in {:?}", bad, out);
    }

    #[test]
    fn the_command_for_hostile_input_is_finite_and_within_the_walking_limits(w in hostile_world()) {
        let out = run(&w);
        prop_assert!(out.command.within_limits(&w.0), "{:?}", out.command);
        let bad = non_finite_fields(&out);
        prop_assert!(bad.is_empty(), "non-finite {:?} in {:?}", bad, out);
    }

    /// Outside the body of a circle (surface distance in [0, R_safe)).
    #[test]
    fn the_circle_force_is_minus_the_gradient_of_its_potential_outside_the_body(
        params in preset(),
        center in vec2(5.0),
        radius in 0.01f64..=2.0,
        angle in -4.0f64..4.0,
        d in 0.0f64..0.6,
    ) {
        let safe = params.obstacle_safe_distance;
        prop_assume!(d < safe - 1e-3);
        let o = Obstacle::Circle { center, radius };
        let r = center + Vec2::new(angle.cos(), angle.sin()) * (radius + d);
        let potential = |q: Vec2| {
            let (dq, _) = o.distance_and_normal(q).expect("not at the centre");
            obstacle_potential(&params, dq)
        };
        let f = obstacle_force(&params, &o, r);
        prop_assert!(d > safe - 0.1 || f.norm() > 0.0, "no push at d = {d}");
        assert_is_minus_gradient(f, numeric_gradient(potential, r, H), "circle")?;
    }

    /// Inside the body of a circle, from its surface to 1e-3 from its centre: the
    /// potential (and so its force) must stay consistent there too, however deep.
    #[test]
    fn the_circle_force_is_minus_the_gradient_of_its_potential_inside_the_body(
        params in preset(),
        center in vec2(5.0),
        radius in 0.01f64..=2.0,
        angle in -4.0f64..4.0,
        depth in 0.0f64..=1.0,
    ) {
        // From the surface (depth 0) to 1e-3 from the centre (depth 1).
        let from_centre = 1e-3 + (radius - 1e-3).max(0.0) * (1.0 - depth);
        prop_assume!(from_centre > 1e-3 && from_centre < radius);
        let o = Obstacle::Circle { center, radius };
        let r = center + Vec2::new(angle.cos(), angle.sin()) * from_centre;
        let potential = |q: Vec2| {
            let (dq, _) = o.distance_and_normal(q).expect("not at the centre");
            obstacle_potential(&params, dq)
        };
        let f = obstacle_force(&params, &o, r);
        assert_is_minus_gradient(f, numeric_gradient(potential, r, H), "circle (inside)")?;
    }

    /// Any point off the wall within the safety region, including points whose
    /// closest point is an end (the distance is differentiable there too).
    #[test]
    fn the_wall_force_is_minus_the_gradient_of_its_potential(
        params in preset(),
        a in vec2(5.0),
        ab in vec2(3.0),
        t in 0.0f64..=1.0,
        angle in -4.0f64..4.0,
        off in 3e-3f64..0.59,
    ) {
        prop_assume!(ab.norm() > 0.05);
        let o = Obstacle::Wall { a, b: a + ab };
        let r = a + ab * t + Vec2::new(angle.cos(), angle.sin()) * off;
        let Some((d, _)) = o.distance_and_normal(r) else {
            return Err(TestCaseError::reject("exactly on the wall"));
        };
        let safe = params.obstacle_safe_distance;
        prop_assume!(d > 2e-3 && d < safe - 1e-3);
        let potential = |q: Vec2| {
            let (dq, _) = o.distance_and_normal(q).expect("off the wall");
            obstacle_potential(&params, dq)
        };
        let f = obstacle_force(&params, &o, r);
        prop_assert!(f.norm() > 0.0);
        assert_is_minus_gradient(f, numeric_gradient(potential, r, H), "wall")?;
    }

    /// The elliptical robot–robot potential of SPEC §2, for centre distances
    /// from about two body radii to beyond the cut-off and steps up to 0.08 m.
    #[test]
    fn the_robot_force_is_minus_the_gradient_of_its_potential(
        params in preset(),
        dist in 0.35f64..0.8,
        angle in -4.0f64..4.0,
        y in vec2(0.08),
    ) {
        let y = if y.norm() > 0.08 { y * (0.08 / y.norm()) } else { y };
        let r = Vec2::new(angle.cos(), angle.sin()) * dist;
        let (b, _) = ellipse_b(r, y).expect("a proper ellipse");
        prop_assume!((b - params.robot_cutoff()).abs() > 1e-3);
        let f = robot_force(&params, r, y);
        if b < params.robot_cutoff() {
            prop_assert!(f.norm() > 0.0);
        }
        let potential = |q: Vec2| robot_potential(&params, q, y);
        assert_is_minus_gradient(f, numeric_gradient(potential, r, H), "robot")?;
    }

    #[test]
    fn the_order_of_neighbours_others_and_obstacles_does_not_change_the_step(
        w in world(),
        keys_n in proptest::collection::vec(any::<u64>(), 8),
        keys_o in proptest::collection::vec(any::<u64>(), 8),
        keys_b in proptest::collection::vec(any::<u64>(), 8),
    ) {
        let a = run(&w);
        let shuffled: World = (
            w.0.clone(),
            w.1,
            w.2,
            permuted(&w.3, &keys_n),
            permuted(&w.4, &keys_o),
            permuted(&w.5, &keys_b),
        );
        let b = run(&shuffled);
        let (ca, cb) = (a.command, b.command);
        let close = |x: f64, y: f64| (x - y).abs() <= 1e-9;
        prop_assert!(
            close(ca.step_x, cb.step_x)
                && close(ca.step_y, cb.step_y)
                && close(ca.step_theta, cb.step_theta)
                && ca.period == cb.period,
            "in the given order {:?}\nshuffled          {:?}\ndesired {:?} vs {:?}",
            ca, cb, a.desired, b.desired
        );
    }

    #[test]
    fn everyone_exactly_at_the_reference_with_a_still_reference_gives_zero_consensus_and_a_stand(
        params in preset(),
        pose in pose(),
        weights in proptest::collection::vec(0.0f64..=3.0, 0..=6),
    ) {
        let neighbours: Vec<NeighbourError> = weights
            .iter()
            .map(|&weight| NeighbourError { weight, error: Vec2::zeros() })
            .collect();
        let u = consensus_term(params.alpha, Vec2::zeros(), Vec2::zeros(), &neighbours);
        prop_assert_eq!(u, Vec2::zeros());
        let out = step(
            &params,
            &Inputs {
                pose,
                reference: Reference { position: pose.position(), velocity: Vec2::zeros() },
                neighbours: &neighbours,
                others: &[],
                obstacles: &[],
            },
        );
        prop_assert_eq!(out.consensus, Vec2::zeros());
        prop_assert!(out.command.is_stand(), "{:?}", out.command);
    }

    #[test]
    fn a_common_offset_of_all_members_cancels_out_of_the_neighbour_sum(
        alpha in 0.0f64..=5.0,
        velocity in vec2(5.0),
        e in vec2(5.0),
        weights in proptest::collection::vec(0.0f64..=3.0, 0..=6),
    ) {
        let neighbours: Vec<NeighbourError> = weights
            .iter()
            .map(|&weight| NeighbourError { weight, error: e })
            .collect();
        // Pure consensus (alpha = 0): only the reference velocity is left.
        prop_assert_eq!(consensus_term(0.0, velocity, e, &neighbours), velocity);
        // With tracking: exactly the term of a robot with no neighbours.
        prop_assert_eq!(
            consensus_term(alpha, velocity, e, &neighbours),
            consensus_term(alpha, velocity, e, &[])
        );
    }

    /// Displacements from small to 1e300 (whose projection stays representable),
    /// and NaN or ±inf, which must become a stand.
    #[test]
    fn the_safety_filter_output_satisfies_every_constraint(
        delta in prop_oneof![4 => vec2(1.0), 1 => displacement_with_hostile_values()],
        raw in proptest::collection::vec((-4.0f64..4.0, -0.2f64..=0.5), 0..=8),
    ) {
        let constraints: Vec<Constraint> = raw
            .iter()
            .map(|&(angle, allowed)| Constraint::new(Vec2::new(angle.cos(), angle.sin()), allowed))
            .collect();
        let out = filter(delta, &constraints);
        prop_assert!(finite(out), "{:?}", out);
        for c in &constraints {
            prop_assert!(
                out.dot(&c.normal) >= -c.allowed - 1e-9,
                "δ = {:?} breaks {:?} (δ·n = {})",
                out, c, out.dot(&c.normal)
            );
        }
        if finite(delta) && constraints.iter().all(|c| delta.dot(&c.normal) >= -c.allowed) {
            prop_assert_eq!(out, delta, "a step that breaks nothing is kept");
        }
    }

    /// The successive projection must give the same displacement whatever the
    /// order of the constraints (the bodies arrive in any order).
    #[test]
    fn the_safety_filter_does_not_depend_on_the_order_of_its_constraints(
        delta in vec2(0.1),
        raw in proptest::collection::vec((-4.0f64..4.0, -0.02f64..=0.1), 0..=8),
        keys in proptest::collection::vec(any::<u64>(), 8),
    ) {
        let constraints: Vec<Constraint> = raw
            .iter()
            .map(|&(angle, allowed)| Constraint::new(Vec2::new(angle.cos(), angle.sin()), allowed))
            .collect();
        let a = filter(delta, &constraints);
        let b = filter(delta, &permuted(&constraints, &keys));
        prop_assert!(
            (a - b).norm() <= 1e-9,
            "δ = {:?}: {:?} in the given order, {:?} in the order {:?}",
            delta, a, b, permutation(constraints.len(), &keys)
        );
    }

    #[test]
    fn saturated_is_within_limits_and_idempotent(
        params in preset(),
        step_x in hostile(1.0),
        step_y in hostile(1.0),
        step_theta in hostile(10.0),
        period in hostile(10.0),
    ) {
        let c = StepCommand { step_x, step_y, step_theta, period };
        let s = c.saturated(&params);
        prop_assert!(s.within_limits(&params), "{:?} -> {:?}", c, s);
        prop_assert_eq!(s.saturated(&params), s);
        if c.within_limits(&params) && (0.05..=5.0).contains(&period) {
            prop_assert_eq!(s, c, "a command within the limits is kept");
        }
    }
}

/// The smallest case of the order property above, worked by hand: the step (1, 0)
/// against x ≤ 0.5 and x + y ≤ 0. The closest step that keeps both is (0.5, −0.5);
/// projecting onto x ≤ 0.5 first and then onto x + y ≤ 0 gives (0.25, −0.25).
#[test]
fn the_safety_filter_gives_the_same_step_for_two_constraints_in_either_order() {
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let x_at_most_half = Constraint::new(Vec2::new(-1.0, 0.0), 0.5);
    let x_plus_y_at_most_zero = Constraint::new(Vec2::new(-s, -s), 0.0);
    let delta = Vec2::new(1.0, 0.0);
    let one = filter(delta, &[x_plus_y_at_most_zero, x_at_most_half]);
    let other = filter(delta, &[x_at_most_half, x_plus_y_at_most_zero]);
    assert!((one - Vec2::new(0.5, -0.5)).norm() < 1e-12, "{one:?}");
    assert!(
        (other - one).norm() < 1e-12,
        "{other:?} with the constraints in the other order, {one:?} before"
    );
}
