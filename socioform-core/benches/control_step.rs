//! One robot's control step with 3 neighbours and 1 obstacle, beside the same step
//! with nothing near (the baseline measured in the same run).

use criterion::{criterion_group, criterion_main, Criterion};
use socioform_core::consensus::NeighbourError;
use socioform_core::control::{step, Inputs, OtherRobot};
use socioform_core::social_force::Obstacle;
use socioform_core::virtual_structure::Reference;
use socioform_core::{Params, Pose, Vec2};

fn bench(c: &mut Criterion) {
    let p = Params::paper();
    let neighbours = [
        NeighbourError {
            weight: 1.0,
            error: Vec2::new(0.05, -0.02),
        },
        NeighbourError {
            weight: 1.0,
            error: Vec2::new(-0.03, 0.04),
        },
        NeighbourError {
            weight: 1.0,
            error: Vec2::new(0.01, 0.01),
        },
    ];
    let others = [
        OtherRobot {
            position: Vec2::new(0.6, 0.3),
            velocity: Vec2::new(0.1, 0.0),
            intent: Vec2::new(0.1, 0.0),
            inflation: 0.0,
        },
        OtherRobot {
            position: Vec2::new(-0.1, 0.75),
            velocity: Vec2::new(0.1, 0.0),
            intent: Vec2::new(0.1, 0.0),
            inflation: 0.0,
        },
        OtherRobot {
            position: Vec2::new(1.5, -0.2),
            velocity: Vec2::new(-0.1, 0.0),
            intent: Vec2::new(-0.1, 0.0),
            inflation: 0.0,
        },
    ];
    let obstacles = [Obstacle::Circle {
        center: Vec2::new(0.8, -0.4),
        radius: 0.15,
    }];
    let inputs = Inputs {
        pose: Pose::new(0.0, 0.0, 0.1),
        reference: Reference {
            position: Vec2::new(0.05, 0.02),
            velocity: Vec2::new(0.1, 0.0),
        },
        neighbours: &neighbours,
        others: &others,
        obstacles: &obstacles,
    };
    let alone = Inputs {
        neighbours: &[],
        others: &[],
        obstacles: &[],
        ..inputs
    };
    let mut g = c.benchmark_group("control_step");
    g.bench_function("3_neighbours_1_obstacle", |b| {
        b.iter(|| step(std::hint::black_box(&p), std::hint::black_box(&inputs)))
    });
    g.bench_function("alone_baseline", |b| {
        b.iter(|| step(std::hint::black_box(&p), std::hint::black_box(&alone)))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
