//! The Zenoh arguments every socioform binary takes.

use std::path::PathBuf;

use anyhow::{anyhow, Context};
use clap::{Args, ValueEnum};
use socioform_wire::keys::DEFAULT_NAMESPACE;
use socioform_wire::Keys;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    Peer,
    Client,
    Router,
}

/// Zenoh settings (flattened into each binary's CLI).
#[derive(Debug, Clone, Args)]
pub struct ZenohArgs {
    /// A Zenoh configuration file (JSON5); the flags below override it
    #[arg(long, value_name = "FILE.json5")]
    pub config: Option<PathBuf>,
    /// Zenoh mode: peer (the default), client (through a router), or router
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// Endpoints to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)
    #[arg(long, value_name = "ENDPOINT")]
    pub connect: Vec<String>,
    /// Endpoints to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)
    #[arg(long, value_name = "ENDPOINT")]
    pub listen: Vec<String>,
    /// Turn off UDP multicast scouting (needed in containers and on loopback labs)
    #[arg(long)]
    pub no_multicast_scouting: bool,
    /// Any other Zenoh setting as KEY:VALUE (VALUE is JSON5), e.g. transport/link/tx/lease:1000 (repeatable)
    #[arg(long, value_name = "KEY:VALUE")]
    pub cfg: Vec<String>,
    /// Namespace of every key expression
    #[arg(long, default_value = DEFAULT_NAMESPACE)]
    pub namespace: String,
}

/// Link lease (ms): a silent link is noticed within this. Zenoh's default is 10 s;
/// a lab wants to know within a second that a robot's link is gone.
pub const LEASE_MS: u64 = 1000;

/// How long a link's opening handshake may take (ms). Zenoh's default is 10 s: a
/// handshake sent into a link that had gone silent (a hung switch, a Wi-Fi dead
/// spot) is lost, and the session tries again only after this long. On a lab's
/// network a handshake takes milliseconds.
pub const OPEN_TIMEOUT_MS: u64 = 2000;

impl ZenohArgs {
    /// The keys under the chosen namespace.
    pub fn keys(&self) -> anyhow::Result<Keys> {
        Keys::new(&self.namespace).map_err(|e| anyhow!(e))
    }

    /// The Zenoh configuration these arguments describe.
    pub fn config(&self) -> anyhow::Result<zenoh::Config> {
        let mut c = match &self.config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow!("{e}"))
                .with_context(|| format!("read Zenoh config {}", path.display()))?,
            None => {
                let mut c = zenoh::Config::default();
                set(&mut c, "transport/link/tx/lease", &LEASE_MS.to_string())?;
                set(&mut c, "transport/link/tx/keep_alive", "4")?;
                set(
                    &mut c,
                    "transport/unicast/open_timeout",
                    &OPEN_TIMEOUT_MS.to_string(),
                )?;
                c
            }
        };
        if let Some(mode) = self.mode {
            let m = match mode {
                Mode::Peer => "\"peer\"",
                Mode::Client => "\"client\"",
                Mode::Router => "\"router\"",
            };
            set(&mut c, "mode", m)?;
        }
        if !self.connect.is_empty() {
            set(&mut c, "connect/endpoints", &json_list(&self.connect))?;
        }
        if !self.listen.is_empty() {
            set(&mut c, "listen/endpoints", &json_list(&self.listen))?;
        }
        if self.no_multicast_scouting {
            set(&mut c, "scouting/multicast/enabled", "false")?;
        }
        for kv in &self.cfg {
            apply_setting(&mut c, kv)?;
        }
        Ok(c)
    }

    /// Opens the Zenoh session alone, without a link watch: for a tool's short
    /// question (`socioform-probe`). A process of the lab opens a
    /// [`crate::Bus`] ([`Self::open_bus`]).
    pub async fn open(&self) -> anyhow::Result<zenoh::Session> {
        Ok(self.open_session().await?.0)
    }

    /// Opens the Zenoh session as a [`crate::Bus`] that knows how many links the
    /// session is to make at its start ([`links_to_make`]), its link watch
    /// started ([`crate::link_watch`], with a grace of 2 s or twice the link
    /// lease if that is longer); the watch ends with the bus and its clones.
    pub async fn open_bus(&self) -> anyhow::Result<crate::Bus> {
        let (session, links, grace) = self.open_session().await?;
        let watch = crate::link_watch::start(&session, &self.keys()?, grace).await?;
        Ok(crate::Bus::new(session).making_links(links).watching(watch))
    }

    /// Opens the Zenoh session; with it, how many links it is to make at its
    /// start and the grace of its link watch.
    async fn open_session(&self) -> anyhow::Result<(zenoh::Session, usize, std::time::Duration)> {
        let config = self.config()?;
        let links = links_to_make(&config);
        // Zenoh's own default lease when the configuration leaves it out.
        let lease = config
            .get_json("transport/link/tx/lease")
            .ok()
            .and_then(|v| v.parse::<u64>().ok())
            .unwrap_or(10_000);
        let grace = crate::link_watch::grace_for(std::time::Duration::from_millis(lease));
        // A client waits here for its router (the compose lab's `timeout_ms: -1`):
        // the line says what the process is waiting for.
        let connect = config.get_json("connect/endpoints").unwrap_or_default();
        tracing::info!(
            // Unset, the mode is Zenoh's default.
            mode = match mode_of(&config).as_str() {
                "" | "null" => "peer",
                m => m,
            },
            connect = %connect,
            "opening the Zenoh session"
        );
        // Zenoh's open holds the thread that awaits it until the session is open
        // (it blocks in place), so it runs on a thread of its own: a stop asked
        // for meanwhile can end the wait (`cli::with_session`).
        let (tx, rx) = tokio::sync::oneshot::channel();
        std::thread::Builder::new()
            .name("zenoh-open".into())
            .spawn(move || {
                let _ = tx.send(zenoh::Wait::wait(zenoh::open(config)));
            })
            .context("start the thread that opens the Zenoh session")?;
        let session = rx
            .await
            .map_err(|_| anyhow!("the thread opening the Zenoh session ended"))?
            .map_err(|e| anyhow!("open Zenoh session: {e}"))?;
        Ok((session, links, grace))
    }
}

/// The mode `config` sets, without its quotes ("" or "null" when unset).
fn mode_of(config: &zenoh::Config) -> String {
    let mode = config.get_json("mode").unwrap_or_default();
    mode.trim_matches('"').to_string()
}

/// How many links a session opened with `config` is to make at its start: one
/// per endpoint of `connect/endpoints` (as a list) for a peer or a router, at
/// most one for a client (it links to one router of those it is given). 0 when
/// the endpoints are given per mode.
fn links_to_make(config: &zenoh::Config) -> usize {
    let endpoints = config
        .get_json("connect/endpoints")
        .ok()
        .and_then(|j| serde_json::from_str::<serde_json::Value>(&j).ok())
        .and_then(|v| v.as_array().map(Vec::len))
        .unwrap_or(0);
    if mode_of(config) == "client" {
        endpoints.min(1)
    } else {
        endpoints
    }
}

/// Applies one `--cfg` setting, `KEY:VALUE` with a JSON5 value, to `c`.
pub fn apply_setting(c: &mut zenoh::Config, kv: &str) -> anyhow::Result<()> {
    let (k, v) = kv
        .split_once(':')
        .ok_or_else(|| anyhow!("--cfg {kv}: expected KEY:VALUE"))?;
    set(c, k, v).with_context(|| format!("--cfg {kv}"))
}

fn set(c: &mut zenoh::Config, key: &str, value: &str) -> anyhow::Result<()> {
    c.insert_json5(key, value)
        .map_err(|e| anyhow!("Zenoh setting {key} = {value}: {e}"))
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        zenoh: ZenohArgs,
    }

    fn config(args: &[&str]) -> zenoh::Config {
        let cli = Cli::try_parse_from(std::iter::once("test").chain(args.iter().copied()))
            .expect("arguments parse");
        cli.zenoh.config().expect("a valid Zenoh configuration")
    }

    fn get(c: &zenoh::Config, key: &str) -> String {
        c.get_json(key).unwrap_or_else(|e| panic!("{key}: {e}"))
    }

    #[test]
    fn the_default_config_notices_a_silent_link_and_retries_a_lost_handshake_quickly() {
        let c = config(&[]);
        assert_eq!(get(&c, "transport/link/tx/lease"), LEASE_MS.to_string());
        assert_eq!(
            get(&c, "transport/unicast/open_timeout"),
            OPEN_TIMEOUT_MS.to_string()
        );
        let c = config(&["--cfg", "transport/unicast/open_timeout:5000"]);
        assert_eq!(get(&c, "transport/unicast/open_timeout"), "5000");
    }

    #[test]
    fn a_peer_makes_a_link_per_endpoint_and_a_client_one() {
        let links = |args: &[&str]| {
            Cli::try_parse_from(std::iter::once("test").chain(args.iter().copied()))
                .expect("arguments parse")
                .zenoh
                .config()
                .map(|c| links_to_make(&c))
                .expect("config")
        };
        assert_eq!(links(&[]), 0);
        let two = [
            "--connect",
            "tcp/127.0.0.1:1",
            "--connect",
            "tcp/127.0.0.1:2",
        ];
        assert_eq!(links(&two), 2);
        assert_eq!(links(&[&two[..], &["--mode", "peer"]].concat()), 2);
        assert_eq!(links(&[&two[..], &["--mode", "client"]].concat()), 1);
    }

    #[test]
    fn a_cfg_without_a_colon_is_refused_with_its_text() {
        let cli = Cli::try_parse_from(["test", "--cfg", "transport/link/tx/lease"]).expect("parse");
        let e = cli.zenoh.config().expect_err("refused");
        assert!(e.to_string().contains("expected KEY:VALUE"), "{e}");
    }
}
