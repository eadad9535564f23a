//! The hall benchmark: N robots at seeded random positions in a 40 m × 20 m hall,
//! each walking to its mirror point (x → 40 − x), one obstacle 1 m across at the
//! centre, walls around, dt = 0.05 s, one thread. Throughput is agent-steps per
//! second of the stepping loop alone (one control step and one walking step per
//! robot per agent-step, neighbours through the grid).

use std::time::Instant;

use serde::Serialize;
use socioform_core::scenario::{
    CircleEntry, GroupEntry, RobotEntry, Scenario, ScenarioFile, WallEntry,
};

use crate::world::World;

pub const HALL_W: f64 = 40.0;
pub const HALL_H: f64 = 20.0;
pub const OBSTACLE_RADIUS: f64 = 0.5;
pub const DT: f64 = 0.05;

/// The seeded generator, so the hall is the same on every machine.
pub use socioform_core::rng::SplitMix;

/// The hall scenario with `n` robots from `seed`: centres at least 0.5 m apart and
/// 0.3 m clear of the obstacle's surface, uniform in [1, 39] × [1, 19].
pub fn hall(n: usize, seed: u64, speed: f64, duration: f64) -> anyhow::Result<Scenario> {
    let mut rng = SplitMix::new(seed);
    let centre = [HALL_W / 2.0, HALL_H / 2.0];
    let mut pts: Vec<[f64; 2]> = Vec::with_capacity(n);
    let mut tries = 0usize;
    while pts.len() < n {
        tries += 1;
        anyhow::ensure!(tries < 1_000_000, "cannot place {n} robots in the hall");
        let p = [1.0 + 38.0 * rng.next_f64(), 1.0 + 18.0 * rng.next_f64()];
        let dc = ((p[0] - centre[0]).powi(2) + (p[1] - centre[1]).powi(2)).sqrt();
        if dc < OBSTACLE_RADIUS + 0.3 + 0.2 {
            continue;
        }
        if pts
            .iter()
            .any(|q| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) < 0.25)
        {
            continue;
        }
        pts.push(p);
    }
    let robots = pts
        .iter()
        .enumerate()
        .map(|(k, p)| RobotEntry {
            id: k as u32 + 1,
            start: *p,
            heading_deg: None,
            marker: None,
        })
        .collect();
    let groups = pts
        .iter()
        .enumerate()
        .map(|(k, p)| GroupEntry {
            name: format!("r{}", k + 1),
            members: vec![k as u32 + 1],
            speed,
            start: None,
            waypoints: vec![[HALL_W - p[0], p[1]]],
            travel: vec![],
            offsets: None,
            start_time: 0.0,
        })
        .collect();
    let corners = [[0.0, 0.0], [HALL_W, 0.0], [HALL_W, HALL_H], [0.0, HALL_H]];
    let walls = (0..4)
        .map(|k| WallEntry {
            id: Some(100 + k as u32),
            from: corners[k],
            to: corners[(k + 1) % 4],
        })
        .collect();
    let file = ScenarioFile {
        name: format!("hall-{n}"),
        description: "benchmark hall".into(),
        duration,
        dt: DT,
        sample_period: 0.1,
        goal_tolerance: 0.1,
        settle_time: 0.0,
        preset: "paper".into(),
        params: toml::Table::new(),
        robots,
        obstacles: vec![CircleEntry {
            id: 1,
            center: centre,
            radius: OBSTACLE_RADIUS,
            marker: None,
        }],
        walls,
        groups,
        topology: None,
        camera: None,
    };
    Ok(Scenario::from_file(file)?)
}

/// One benchmark line.
#[derive(Debug, Clone, Serialize)]
pub struct BenchLine {
    pub bench: &'static str,
    pub agents: usize,
    pub steps: usize,
    pub dt: f64,
    pub threads: usize,
    pub runs: usize,
    /// Median over runs.
    pub agent_steps_per_s: f64,
    pub agent_steps_per_s_best: f64,
    pub ns_per_agent_step: f64,
    /// Robots within each robot's interaction radius, averaged over the run.
    pub mean_neighbours: f64,
}

/// Times `steps` steps of the hall with `n` robots, `runs` times (fresh world each).
pub fn bench_hall(n: usize, steps: usize, runs: usize, seed: u64) -> anyhow::Result<BenchLine> {
    let scenario = hall(n, seed, 0.1, steps as f64 * DT + 1.0)?;
    let mut rates = Vec::with_capacity(runs);
    let mut neighbours = 0.0;
    for _ in 0..runs.max(1) {
        let mut world = World::new(scenario.clone());
        let start = Instant::now();
        for _ in 0..steps {
            world.step(DT);
        }
        let secs = start.elapsed().as_secs_f64().max(1e-9);
        rates.push((n * steps) as f64 / secs);
        neighbours = mean_neighbours(&world);
    }
    rates.sort_by(f64::total_cmp);
    let median = rates[rates.len() / 2];
    Ok(BenchLine {
        bench: "hall",
        agents: n,
        steps,
        dt: DT,
        threads: 1,
        runs: rates.len(),
        agent_steps_per_s: median.round(),
        agent_steps_per_s_best: rates[rates.len() - 1].round(),
        ns_per_agent_step: (1e9 / median * 10.0).round() / 10.0,
        mean_neighbours: (neighbours * 100.0).round() / 100.0,
    })
}

fn mean_neighbours(world: &World) -> f64 {
    let r = world.scenario.params.interaction_radius();
    let pos: Vec<_> = world.robots.iter().map(|r| r.pose.position()).collect();
    let mut count = 0usize;
    for (i, p) in pos.iter().enumerate() {
        world.grid().for_each_near(*p, |j| {
            if j != i && (pos[j] - p).norm() <= r {
                count += 1;
            }
        });
    }
    count as f64 / pos.len().max(1) as f64
}
