//! `socioform-probe`: asks the lab one question over Zenoh and exits 0 (yes) or 1
//! (no answer before the deadline). It is the health check of the lab's containers
//! (their image holds no shell and no other tool) and the lab test's way to read
//! the simulation clock and to see the robots start moving.
//!
//! - `alive ROLE/ID`: does the liveliness token `<ns>/alive/ROLE/ID` exist?
//! - `clock`: prints the simulated time of the next clock message (`--running`:
//!   of the next one of a running clock; `--at-least S`: of the next one stamped
//!   S or later).
//! - `moving`: waits until a robot's ground truth has moved `--min-m` from where it
//!   was first heard, and prints the simulated time it was heard there.

use std::collections::HashMap;
use std::process::ExitCode;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{anyhow, bail};
use clap::{Parser, Subcommand};
use socioform_net::ZenohArgs;
use socioform_wire::{Clock, Truth};
use tokio::sync::mpsc;

#[derive(Parser)]
#[command(
    name = "socioform-probe",
    version,
    about = "socioform-probe: ask the lab one question over Zenoh; exit 0 for yes, 1 for no answer in time"
)]
struct Cli {
    #[command(subcommand)]
    question: Question,
    /// Seconds to wait for the answer (the session's opening included)
    #[arg(long, default_value_t = 3.0, global = true)]
    timeout: f64,
    #[command(flatten)]
    zenoh: ZenohArgs,
}

#[derive(Subcommand)]
enum Question {
    /// Exit 0 if the liveliness token <ns>/alive/ROLE/ID exists, e.g. `alive agent/3`
    Alive {
        /// ROLE/ID, e.g. agent/3, router/0, sim-world/0
        token: String,
    },
    /// Print the simulated time (s) of the next message on <ns>/sim/clock
    Clock {
        /// Wait for a message of a running clock (the run has started and not ended)
        #[arg(long)]
        running: bool,
        /// Wait for a message stamped at or after this simulated time (s)
        #[arg(long, value_name = "S")]
        at_least: Option<f64>,
    },
    /// Wait until a robot has moved; print the simulated time (s) it was seen moved
    Moving {
        /// Distance (m) from the first pose heard that counts as moving
        #[arg(long, default_value_t = 0.01)]
        min_m: f64,
    },
}

/// A token argument `ROLE/ID` as two key chunks.
fn split_token(token: &str) -> anyhow::Result<(&str, &str)> {
    match token.split_once('/') {
        Some((role, id))
            if socioform_wire::keys::is_chunk(role) && socioform_wire::keys::is_chunk(id) =>
        {
            Ok((role, id))
        }
        _ => bail!("alive {token:?}: expected ROLE/ID, e.g. agent/3"),
    }
}

async fn ask(
    bus: socioform_net::Bus,
    keys: socioform_wire::Keys,
    q: Question,
) -> anyhow::Result<()> {
    match q {
        Question::Alive { token } => {
            let (role, id) = split_token(&token)?;
            let key = keys.alive(role, id);
            let replies = bus
                .session
                .liveliness()
                .get(&key)
                .await
                .map_err(|e| anyhow!("liveliness query {key}: {e}"))?;
            while let Ok(reply) = replies.recv_async().await {
                if reply.result().is_ok() {
                    println!("{key}");
                    return Ok(());
                }
            }
            bail!("no liveliness token {key}")
        }
        Question::Clock { running, at_least } => {
            let at_least = at_least.unwrap_or(f64::NEG_INFINITY);
            if at_least.is_nan() {
                bail!("--at-least: expected a time in seconds");
            }
            let (tx, mut rx) = mpsc::unbounded_channel();
            let _sub = bus
                .subscribe::<Clock, _>(&keys.sim_clock(), move |_, c| {
                    if (c.running || !running) && c.stamp >= at_least {
                        let _ = tx.send(c.stamp);
                    }
                })
                .await?;
            let stamp = rx
                .recv()
                .await
                .ok_or_else(|| anyhow!("clock channel closed"))?;
            println!("{stamp:.3}");
            Ok(())
        }
        Question::Moving { min_m } => {
            if !(min_m.is_finite() && min_m > 0.0) {
                bail!("--min-m {min_m}: expected a positive distance");
            }
            let first: Arc<Mutex<HashMap<u32, (f64, f64)>>> = Arc::default();
            let (tx, mut rx) = mpsc::unbounded_channel();
            let _sub = bus
                .subscribe::<Truth, _>(&keys.sim_truth_all(), move |_, m| {
                    if let Ok(mut g) = first.lock() {
                        let (x0, y0) = *g.entry(m.id).or_insert((m.x, m.y));
                        if (m.x - x0).hypot(m.y - y0) >= min_m {
                            let _ = tx.send((m.id, m.stamp));
                        }
                    }
                })
                .await?;
            let (id, stamp) = rx
                .recv()
                .await
                .ok_or_else(|| anyhow!("truth channel closed"))?;
            println!("{stamp:.3} s (robot {id})");
            Ok(())
        }
    }
}

#[tokio::main(flavor = "multi_thread", worker_threads = 2)]
async fn main() -> ExitCode {
    socioform_net::cli::init_logging();
    let cli = Cli::parse();
    if !(cli.timeout.is_finite() && cli.timeout > 0.0 && cli.timeout <= 3600.0) {
        eprintln!(
            "error: --timeout {}: expected seconds in (0, 3600]",
            cli.timeout
        );
        return ExitCode::from(2);
    }
    let deadline = Duration::from_secs_f64(cli.timeout);
    let question = cli.question;
    let zenoh = cli.zenoh;
    let result = tokio::time::timeout(deadline, async {
        let keys = zenoh.keys()?;
        let session = zenoh.open().await?;
        ask(socioform_net::Bus::new(session), keys, question).await
    })
    .await
    .unwrap_or_else(|_| Err(anyhow!("no answer within {} s", cli.timeout)));
    // The answer is out as soon as it is known: the session is not closed (the router
    // sees the link end with the process), so a caller that times events by the
    // probe's return waits for no handshake.
    let _ = std::io::Write::flush(&mut std::io::stdout());
    match result {
        Ok(()) => std::process::exit(0),
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_token_is_a_role_and_an_id() {
        assert_eq!(split_token("agent/3").expect("valid"), ("agent", "3"));
        for bad in ["agent", "agent/", "/3", "agent/3/x", "a*/3", ""] {
            assert!(split_token(bad).is_err(), "{bad:?}");
        }
    }
}
