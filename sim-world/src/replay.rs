//! `sim-world replay FILE.mcap`: republishes a recording's SPEC §4 messages on
//! Zenoh at their recorded pace (or `speed` times faster), so agents and tools can
//! be run against a recorded lab. Keys are the recorded ones, moved under the
//! replay's namespace if it differs from the recording's. Scene and camera
//! channels are not republished (they are no Zenoh keys).

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use serde::Serialize;
use socioform_net::Bus;
use socioform_record::{Group, Recording};
use socioform_wire::Keys;
use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;

/// What a replay published.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ReplayStats {
    pub published: u64,
    /// Messages per schema name.
    pub by_schema: BTreeMap<String, u64>,
    /// Recorded time span replayed (s).
    pub recorded_s: f64,
    pub wall_s: f64,
    /// True if stopped by a signal before the end.
    pub interrupted: bool,
}

/// The messages a replay publishes, in log-time order (stable), with their keys
/// under `keys`' namespace.
pub fn plan(rec: &Recording, keys: &Keys) -> Vec<(String, u64, usize)> {
    let recorded_ns = rec
        .run()
        .and_then(|m| m.get(crate::record::meta::NAMESPACE))
        .cloned()
        .unwrap_or_else(|| keys.namespace().to_string());
    let mut out: Vec<(String, u64, usize)> = rec
        .messages
        .iter()
        .enumerate()
        .filter(|(_, m)| Group::of(&recorded_ns, &m.topic).is_some())
        .filter_map(|(i, m)| {
            let rest = m.topic.strip_prefix(recorded_ns.as_str())?;
            Some((format!("{}{rest}", keys.namespace()), m.log_time, i))
        })
        .collect();
    out.sort_by_key(|(_, t, _)| *t);
    out
}

/// Republishes `rec` on `bus` until its end or `shutdown`. With `wait_for_subscriber`,
/// first waits (at most that long) until some subscriber matches the first key.
pub async fn replay(
    bus: &Bus,
    keys: &Keys,
    rec: &Recording,
    speed: f64,
    wait_for_subscriber: Option<Duration>,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<ReplayStats> {
    anyhow::ensure!(
        speed.is_finite() && speed > 0.0,
        "the replay speed must be a positive number"
    );
    let plan = plan(rec, keys);
    if let (Some(wait), Some((key, _, _))) = (wait_for_subscriber, plan.first()) {
        let p = bus.publisher(key).await?;
        let until = Instant::now() + wait;
        loop {
            let matching = p
                .matching_status()
                .await
                .map_err(|e| anyhow::anyhow!("matching status of {key}: {e}"))?
                .matching();
            if matching {
                break;
            }
            if Instant::now() >= until {
                tracing::warn!("no subscriber of {key} after {wait:?}; replaying anyway");
                break;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
    let first = plan.first().map_or(0, |p| p.1);
    let last = plan.last().map_or(0, |p| p.1);
    let started = Instant::now();
    let mut stats = ReplayStats {
        published: 0,
        by_schema: BTreeMap::new(),
        recorded_s: (last - first) as f64 * 1e-9,
        wall_s: 0.0,
        interrupted: false,
    };
    tokio::pin!(shutdown);
    for (key, t, i) in plan {
        let due = started + Duration::from_secs_f64((t - first) as f64 * 1e-9 / speed);
        let now = Instant::now();
        if due > now {
            tokio::select! {
                _ = tokio::time::sleep(due - now) => {}
                _ = &mut shutdown => { stats.interrupted = true; break; }
            }
        }
        let m = &rec.messages[i];
        bus.session
            .put(&key, m.data.clone())
            .encoding(Encoding::APPLICATION_JSON)
            .congestion_control(CongestionControl::Block)
            .await
            .map_err(|e| anyhow::anyhow!("put {key}: {e}"))?;
        stats.published += 1;
        *stats.by_schema.entry(m.schema_name.clone()).or_insert(0) += 1;
    }
    stats.wall_s = started.elapsed().as_secs_f64();
    Ok(stats)
}
