//! `socioform-acl`: writes the access control of a lab in client/router mode (see
//! `socioform_net::acl`): the router's configuration with its `access_control`
//! rules, the user/password dictionary, and one client configuration per process.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

#[derive(Parser)]
#[command(
    name = "socioform-acl",
    version,
    about = "socioform-acl: user/password identities and the router's access control for a lab"
)]
struct Cli {
    /// Scenario file (TOML): one agent identity per robot id
    #[arg(long)]
    scenario: PathBuf,
    /// Zenoh key namespace of the lab
    #[arg(long, default_value = socioform_wire::keys::DEFAULT_NAMESPACE)]
    namespace: String,
    /// Where the poses come from: truth (sim-world may put on <ns>/vlm/**) or vision
    /// (only vlm-server may)
    #[arg(long, default_value = "truth", value_parser = ["truth", "vision"])]
    localization: String,
    /// Output directory: router.json5, users.txt, clients/<user>.json5
    #[arg(long)]
    out: PathBuf,
}

fn main() -> ExitCode {
    socioform_net::cli::init_logging();
    let cli = Cli::parse();
    let s = match socioform_net::cli::load_scenario(&cli.scenario) {
        Ok(s) => s,
        Err(code) => return code,
    };
    if let Err(e) = socioform_wire::Keys::new(&cli.namespace) {
        eprintln!("error: --namespace: {e}");
        return ExitCode::from(2);
    }
    let ids: Vec<u32> = s.robots.iter().map(|r| r.id).collect();
    let result = socioform_net::acl::LabAcl::new(&cli.namespace, &ids, cli.localization == "truth")
        .and_then(|acl| acl.write(&cli.namespace, &cli.out));
    match result {
        Ok(()) => {
            println!("access control written to {}", cli.out.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
