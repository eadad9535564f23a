//! One process of the mesh test (`tests/tests/mesh.rs`): a Zenoh session opened
//! as a lab process opens it (the product's Zenoh settings and
//! `lab::port::mesh_endpoints`), which puts its index on every other process's
//! key every 50 ms, each message stamped with the wall clock it was put at, and
//! says on stdout, a line each, what it hears: `ready <zid>` once the session is
//! open, `heard <index> <wall clock, seconds since the epoch>` for each message, and
//! `links <zid>,<zid>,…` whenever the set of peers it holds a link to changes.
//! Its log (Zenoh's warnings among it, and a first line naming its index and
//! Zenoh id, to read Zenoh's own debug lines by) goes to stderr. It ends when its
//! stdin closes.

use std::time::Duration;

use clap::Parser;
use lab::port::mesh_endpoints;
use socioform_net::ZenohArgs;

#[derive(Parser)]
struct Cli {
    /// This process's place in the mesh (it connects to the ports before it)
    #[arg(long)]
    index: usize,
    /// Every process's listening port, in start order, comma separated
    #[arg(long, value_delimiter = ',', required = true)]
    ports: Vec<u16>,
}

#[derive(Parser)]
struct Zenoh {
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> anyhow::Result<()> {
    socioform_net::cli::init_logging();
    let cli = Cli::parse();
    // The test holds this process's stdin: when the test ends, however it ends,
    // so does this process.
    std::thread::spawn(|| {
        let _ = std::io::copy(&mut std::io::stdin(), &mut std::io::sink());
        std::process::exit(0);
    });
    anyhow::ensure!(cli.index < cli.ports.len(), "--index past --ports");
    let mut argv = vec!["mesh-peer".to_string(), "--no-multicast-scouting".into()];
    argv.extend(mesh_endpoints(&cli.ports, cli.index));
    // A bus, as a lab process opens it: with its link watch, which lives as long
    // as the bus.
    let bus = Zenoh::try_parse_from(argv)?.zenoh.open_bus().await?;
    let session = bus.session.clone();
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
    let _sub = session
        .declare_subscriber(format!("meshtest/{}", cli.index))
        .callback(move |sample| {
            let _ = tx.send(String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned());
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribe: {e}"))?;
    println!("ready {}", session.zid());
    eprintln!("mesh-peer {} is {}", cli.index, session.zid());
    let mut tick = tokio::time::interval(Duration::from_millis(50));
    let mut links = None;
    loop {
        tokio::select! {
            Some(from) = rx.recv() => println!("heard {from}"),
            _ = tick.tick() => {
                let sent = socioform_net::clock::wall_now();
                for to in (0..cli.ports.len()).filter(|&to| to != cli.index) {
                    // A put that fails is said and tried again at the next tick.
                    if let Err(e) = session
                        .put(format!("meshtest/{to}"), format!("{} {sent}", cli.index))
                        .await
                    {
                        eprintln!("mesh-peer {}: put to {to}: {e}", cli.index);
                    }
                }
                let mut now: Vec<String> =
                    session.info().peers_zid().await.map(|z| z.to_string()).collect();
                now.sort();
                if links.as_ref() != Some(&now) {
                    println!("links {}", now.join(","));
                    links = Some(now);
                }
            }
        }
    }
}
