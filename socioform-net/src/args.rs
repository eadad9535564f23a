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
            let (k, v) = kv
                .split_once(':')
                .ok_or_else(|| anyhow!("--cfg {kv}: expected KEY:VALUE"))?;
            set(&mut c, k, v).with_context(|| format!("--cfg {kv}"))?;
        }
        Ok(c)
    }

    /// Opens the Zenoh session.
    pub async fn open(&self) -> anyhow::Result<zenoh::Session> {
        let config = self.config()?;
        zenoh::open(config)
            .await
            .map_err(|e| anyhow!("open Zenoh session: {e}"))
    }
}

fn set(c: &mut zenoh::Config, key: &str, value: &str) -> anyhow::Result<()> {
    c.insert_json5(key, value)
        .map_err(|e| anyhow!("Zenoh setting {key} = {value}: {e}"))
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}
