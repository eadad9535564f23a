//! `agent`: one robot's control process: consensus tracking, social-force avoidance and NAO step limits.
//!
//! The networked process arrives with socioform's Zenoh runtime. Until then the
//! same logic runs in one process: `sim-world run --scenario FILE --out DIR`.

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "agent",
    version,
    about = "socioform agent: one robot's control process: consensus tracking, social-force avoidance and NAO step limits"
)]
struct Cli {}

fn main() -> std::process::ExitCode {
    let _ = Cli::parse();
    eprintln!(
        "agent: the networked process is not part of this build yet; run the lab in one process with `sim-world run --scenario FILE --out DIR`"
    );
    std::process::ExitCode::from(2)
}
