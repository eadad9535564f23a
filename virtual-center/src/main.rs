//! `virtual-center`: the virtual structure: moves each group's virtual center and publishes each robot's reference.
//!
//! The networked process arrives with socioform's Zenoh runtime. Until then the
//! same logic runs in one process: `sim-world run --scenario FILE --out DIR`.

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "virtual-center",
    version,
    about = "socioform virtual-center: the virtual structure: moves each group's virtual center and publishes each robot's reference"
)]
struct Cli {}

fn main() -> std::process::ExitCode {
    let _ = Cli::parse();
    eprintln!(
        "virtual-center: the networked process is not part of this build yet; run the lab in one process with `sim-world run --scenario FILE --out DIR`"
    );
    std::process::ExitCode::from(2)
}
