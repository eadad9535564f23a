//! `socioform-router`: a Zenoh router for a lab whose processes run as clients
//! (docker-compose, robot computers on a network). It is Zenoh's own router mode,
//! started with socioform's settings: the 1 s link lease, the namespace's
//! liveliness token `<ns>/alive/router/<id>`, and a clean stop on SIGINT/SIGTERM.

use std::process::ExitCode;

use clap::Parser;
use socioform_net::{Mode, ZenohArgs};

#[derive(Parser)]
#[command(
    name = "socioform-router",
    version,
    about = "socioform-router: the Zenoh router of a lab whose processes connect as clients"
)]
struct Cli {
    /// Id in the router's liveliness token `<ns>/alive/router/<id>`
    #[arg(long, default_value = "0")]
    id: String,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    socioform_net::cli::init_logging();
    let stop = socioform_net::shutdown::listen();
    let mut cli = Cli::parse();
    cli.zenoh.mode = Some(Mode::Router);
    if cli.zenoh.listen.is_empty() && cli.zenoh.config.is_none() {
        cli.zenoh.listen.push("tcp/0.0.0.0:7447".into());
    }
    let id = cli.id.clone();
    let listen = cli.zenoh.listen.clone();
    let result =
        socioform_net::cli::with_session(&cli.zenoh, &stop, |bus, keys, stopped| async move {
            let _token = bus.alive(&keys.alive("router", &id)).await?;
            tracing::info!(?listen, "router up");
            stopped.await;
            tracing::info!("router stopping");
            Ok(())
        })
        .await;
    socioform_net::cli::exit(result)
}
