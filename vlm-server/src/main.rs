//! `vlm-server`: the visual localization module: ArUco markers in overhead camera frames to floor poses.
//!
//! The networked process arrives with socioform's Zenoh runtime. Until then the
//! same logic runs in one process: `sim-world run --scenario FILE --out DIR`.

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "vlm-server",
    version,
    about = "socioform vlm-server: the visual localization module: ArUco markers in overhead camera frames to floor poses"
)]
struct Cli {}

fn main() -> std::process::ExitCode {
    let _ = Cli::parse();
    eprintln!(
        "vlm-server: the networked process is not part of this build yet; run the lab in one process with `sim-world run --scenario FILE --out DIR`"
    );
    std::process::ExitCode::from(2)
}
