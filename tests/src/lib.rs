//! Helpers shared by socioform's integration and scenario tests: find the
//! workspace, load its scenarios, run a scenario in memory and keep its samples.

use std::path::PathBuf;

use sim_world::metrics::Report;
use sim_world::run::simulate;
use sim_world::world::World;
use socioform_core::scenario::Scenario;
use socioform_core::Pose;

/// The workspace root.
pub fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// A shipped scenario by name, e.g. "paper-fig10".
pub fn scenario(name: &str) -> Scenario {
    let path = workspace()
        .join("deploy/scenarios")
        .join(format!("{name}.toml"));
    let text =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    Scenario::from_toml_str(&text, &path.display().to_string()).unwrap_or_else(|e| panic!("{e}"))
}

/// A scenario from text.
pub fn scenario_text(text: &str) -> Scenario {
    Scenario::from_toml_str(text, "inline.toml").unwrap_or_else(|e| panic!("{e}"))
}

/// A finished in-memory run: the report and every robot's samples (t, pose) by index.
pub struct Run {
    pub world: World,
    pub report: Report,
    pub samples: Vec<Vec<(f64, Pose)>>,
}

impl Run {
    /// Samples of the robot with this id.
    pub fn track(&self, id: u32) -> &[(f64, Pose)] {
        let k = self
            .world
            .robots
            .iter()
            .position(|r| r.id == id)
            .unwrap_or_else(|| panic!("no robot {id}"));
        &self.samples[k]
    }
}

/// Runs a scenario to its end in memory.
pub fn run(s: Scenario) -> Run {
    let mut samples: Vec<Vec<(f64, Pose)>> = vec![Vec::new(); s.robots.len()];
    let (world, recorder) = simulate(
        s,
        |w| {
            for (k, r) in w.robots.iter().enumerate() {
                samples[k].push((w.t, r.pose));
            }
            Ok(())
        },
        |_, _| {},
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let report = recorder.report(&world, "in-process", "exact");
    Run {
        world,
        report,
        samples,
    }
}
