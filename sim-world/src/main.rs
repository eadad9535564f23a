//! `sim-world`: runs scenarios in one process, and benchmarks the simulator.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use sim_world::{bench, run};
use socioform_core::scenario::Scenario;

#[derive(Parser)]
#[command(
    name = "sim-world",
    version,
    about = "socioform's stand-in for the robots: simulate, score, benchmark"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario headless in one process and write trajectories.csv, report.json and trajectories.png
    Run {
        /// Scenario file (TOML), e.g. deploy/scenarios/paper-fig10.toml
        #[arg(long)]
        scenario: PathBuf,
        /// Output directory (created if missing)
        #[arg(long)]
        out: PathBuf,
        /// Do not draw trajectories.png
        #[arg(long)]
        no_plot: bool,
    },
    /// The hall benchmark: one JSON line per size on standard output
    Bench {
        /// Robot counts, comma separated
        #[arg(long, value_delimiter = ',', default_value = "25,100,1000")]
        agents: Vec<usize>,
        /// Steps per run
        #[arg(long, default_value_t = 400)]
        steps: usize,
        /// Timed runs per size (the median is reported)
        #[arg(long, default_value_t = 3)]
        runs: usize,
        /// Seed of the robots' positions
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// Loads a scenario file; a bad file is reported and exits with code 2.
fn load(path: &PathBuf) -> Result<Scenario, ExitCode> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: cannot read scenario {}: {e}", path.display());
            return Err(ExitCode::from(2));
        }
    };
    Scenario::from_toml_str(&text, &path.display().to_string()).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            scenario,
            out,
            no_plot,
        } => {
            let s = match load(&scenario) {
                Ok(s) => s,
                Err(code) => return code,
            };
            let opts = run::RunOptions {
                out: out.clone(),
                progress: std::io::stderr().is_terminal(),
                plot: !no_plot,
            };
            run::run(s, &opts).map(|report| {
                print!("{}", run::summary(&report));
                println!("  outputs: {}", out.display());
            })
        }
        Command::Bench {
            agents,
            steps,
            runs,
            seed,
        } => (|| {
            for n in agents {
                let line = bench::bench_hall(n, steps, runs, seed)
                    .with_context(|| format!("bench {n} agents"))?;
                println!("{}", serde_json::to_string(&line)?);
            }
            Ok(())
        })(),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
