//! `virtual-center`: moves each group's virtual center and publishes each robot's reference.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use socioform_net::ZenohArgs;

#[derive(Parser)]
#[command(
    name = "virtual-center",
    version,
    about = "socioform virtual-center: moves each group's virtual center and publishes each robot's reference"
)]
struct Cli {
    /// Scenario file (TOML)
    #[arg(long)]
    scenario: PathBuf,
    /// Publications per second when no simulation clock runs
    #[arg(long, default_value_t = 20.0)]
    rate: f64,
    /// Wall seconds to listen for a simulation clock before publishing in wall time
    #[arg(long, default_value_t = 1.0)]
    wall_start_delay: f64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    socioform_net::cli::init_logging();
    let stop = socioform_net::shutdown::listen();
    let cli = Cli::parse();
    let scenario = match socioform_net::cli::load_scenario(&cli.scenario) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let opts = virtual_center::Options {
        rate_hz: cli.rate,
        wall_start_delay: cli.wall_start_delay,
    };
    let result = socioform_net::cli::with_session(&cli.zenoh, &stop, |bus, keys, stopped| {
        virtual_center::run(bus, keys, scenario, opts, stopped)
    })
    .await;
    socioform_net::cli::exit(result)
}
