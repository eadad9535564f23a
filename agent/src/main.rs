//! `agent`: one robot's control process (or several robots' in one process).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use socioform_net::ZenohArgs;

#[derive(Parser)]
#[command(
    name = "agent",
    version,
    about = "socioform agent: consensus tracking, social-force avoidance and NAO step limits for one robot"
)]
struct Cli {
    /// Scenario file (TOML): parameters, adjacency, walls
    #[arg(long)]
    scenario: PathBuf,
    /// The robot this process controls
    #[arg(long, conflicts_with = "ids", required_unless_present = "ids")]
    id: Option<u32>,
    /// Several robots in one process, e.g. 1-100 or 1,3,5-8
    #[arg(long)]
    ids: Option<String>,
    /// Most control steps per second per robot
    #[arg(long, default_value_t = 10.0)]
    rate: f64,
    /// A neighbour's state older than this (s) leaves the consensus sum
    #[arg(long, default_value_t = 1.0)]
    neighbour_timeout: f64,
    /// The robot's own pose older than this (s) stops it
    #[arg(long, default_value_t = 0.5)]
    pose_timeout: f64,
    /// A reference older than this (s) is held still
    #[arg(long, default_value_t = 1.0)]
    reference_timeout: f64,
    /// Another robot's pose older than this (s) is avoided at its last position,
    /// inflated by how far it could have walked since
    #[arg(long, default_value_t = 0.5)]
    other_pose_timeout: f64,
    /// Another robot's pose older than this (s) is forgotten
    #[arg(long, default_value_t = 3.0)]
    other_pose_forget: f64,
    /// How much of each pose heard the robot's own pose estimate takes, in (0, 1]:
    /// the rest is where its last command carried the last estimate (1: every
    /// pose as heard; README, The control law)
    #[arg(long, default_value_t = socioform_core::estimate::DEFAULT_GAIN, value_parser = pose_gain)]
    pose_gain: f64,
    /// At its start, how long (s, wall time) to wait for another live agent
    /// hosting one of this agent's robots to go before refusing to start (a hung
    /// agent's token lasts until its link's lease ends, 1 s)
    #[arg(long, default_value_t = 3.0, value_parser = seconds)]
    host_wait: f64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

fn seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(t) if (0.0..=3600.0).contains(&t) => Ok(t),
        _ => Err(format!("`{s}` is not a time in seconds from 0 to 3600")),
    }
}

fn pose_gain(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(g) if g > 0.0 && g <= 1.0 => Ok(g),
        _ => Err(format!("`{s}` is not a gain in (0, 1]")),
    }
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    socioform_net::cli::init_logging();
    let stop = socioform_net::shutdown::listen();
    let cli = Cli::parse();
    let ids = match (&cli.id, &cli.ids) {
        (Some(id), _) => vec![*id],
        (None, Some(s)) => match agent::parse_ids(s) {
            Ok(v) => v,
            Err(e) => {
                eprintln!("error: --ids {e}");
                return ExitCode::from(2);
            }
        },
        (None, None) => {
            eprintln!("error: give --id N or --ids LIST");
            return ExitCode::from(2);
        }
    };
    let scenario = match socioform_net::cli::load_scenario(&cli.scenario) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let timeouts = agent::Timeouts {
        neighbour: cli.neighbour_timeout,
        own_pose: cli.pose_timeout,
        other_pose: cli.other_pose_timeout,
        other_pose_forget: cli.other_pose_forget,
        reference: cli.reference_timeout,
    };
    if let Err(e) = timeouts.check() {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let opts = agent::Options {
        ids,
        rate_hz: cli.rate,
        timeouts,
        pose_gain: cli.pose_gain,
        host_wait: std::time::Duration::from_secs_f64(cli.host_wait),
    };
    let result = socioform_net::cli::with_session(&cli.zenoh, &stop, |bus, keys, stopped| {
        agent::run(bus, keys, scenario, opts, stopped)
    })
    .await;
    socioform_net::cli::exit(result)
}
