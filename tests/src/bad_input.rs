//! Bad input for a live lab: payloads that are malformed, of the wrong types,
//! not finite, huge, of unknown ids, of another schema version, stamped far in
//! the future or the past, or oversized, on every key of SPEC §4, and a flooder
//! that publishes them at a high rate from a test's own Zenoh session.
//!
//! The flooder remembers every payload it sent, so a listener on the same keys
//! can tell the lab's own messages from the test's garbage.

use std::collections::HashSet;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::{json, Value};
use zenoh::qos::CongestionControl;

/// A payload's fingerprint (FNV-1a over its bytes), to recognise one sent by the test.
pub fn fingerprint(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h ^ (bytes.len() as u64).rotate_left(32)
}

/// A well-formed message of the kind a key carries, as JSON, with a stamp and id.
fn template(kind: &str, id: u32, stamp: f64) -> Value {
    match kind {
        "robot-pose" => json!({"schema": 1, "stamp": stamp, "id": id, "x": 50.0, "y": -50.0,
            "theta": 0.0, "vx": 0.0, "vy": 0.0, "quality": 1.0}),
        "obstacle-pose" => {
            json!({"schema": 1, "stamp": stamp, "id": id, "x": 1.0, "y": 0.6, "radius": 5.0})
        }
        "vc-state" => json!({"schema": 1, "stamp": stamp, "group": "formation", "x": 40.0,
            "y": 40.0, "heading": 0.0, "vx": 0.0, "vy": 0.0, "yaw_rate": 0.0, "finished": false}),
        "reference" => json!({"schema": 1, "stamp": stamp, "group": "formation", "id": id,
            "x": 40.0, "y": 40.0, "vx": 0.0, "vy": 0.0}),
        "robot-state" => json!({"schema": 1, "stamp": stamp, "id": id, "x": 40.0, "y": 40.0,
            "theta": 0.0, "ex": 9.0, "ey": 9.0, "vx": 0.0, "vy": 0.0, "ix": 0.0, "iy": 0.0,
            "mode": "tracking", "neighbours_heard": [], "dropped": 0}),
        "step-cmd" => json!({"schema": 1, "stamp": stamp, "id": id, "step_x": 5.0,
            "step_y": -5.0, "step_theta": 3.0, "period": 0.5, "answers": stamp}),
        "truth" => json!({"schema": 1, "stamp": stamp, "id": id, "x": 40.0, "y": 40.0,
            "theta": 0.0, "vx": 0.0, "vy": 0.0}),
        "clock" => json!({"schema": 1, "stamp": stamp, "time_scale": 4.0, "running": true}),
        // The batches carry entries of the id given (an unknown one, see `keys`).
        "pose-batch" => json!({"schema": 1, "stamp": stamp,
            "robots": [template("robot-pose", id, stamp)],
            "obstacles": [template("obstacle-pose", id, stamp)]}),
        "cmd-batch" => json!({"schema": 1, "stamp": stamp,
            "cmds": [template("step-cmd", id, stamp)]}),
        _ => json!({"schema": 1, "stamp": stamp, "frame": "garbage"}),
    }
}

/// The number fields of a kind that the mutations replace.
fn number_field(kind: &str) -> &'static str {
    match kind {
        "step-cmd" => "step_x",
        "clock" => "time_scale",
        "obstacle-pose" => "radius",
        "pose-batch" | "cmd-batch" => "stamp",
        _ => "x",
    }
}

fn with(mut v: Value, field: &str, x: Value) -> Value {
    v[field] = x;
    v
}

/// Replaces the JSON text of one field's value by `raw` (for what JSON cannot say).
fn raw_field(v: &Value, field: &str, raw: &str) -> Vec<u8> {
    let marker = "\"__raw__\"";
    let text = with(v.clone(), field, json!("__raw__")).to_string();
    text.replacen(marker, raw, 1).into_bytes()
}

/// Every kind of bad payload for one key, given the kind of message it carries and
/// the id its key names. `big` adds the payloads of megabytes.
pub fn bad_payloads(kind: &str, id: u32, big: bool) -> Vec<Vec<u8>> {
    let f = number_field(kind);
    let now_ish = 10.0;
    let t = template(kind, id, now_ish);
    let mut out: Vec<Vec<u8>> = vec![
        // Malformed.
        b"".to_vec(),
        b"{".to_vec(),
        b"{\"schema\": 1, \"stamp\": ".to_vec(),
        b"null".to_vec(),
        b"[]".to_vec(),
        b"\xff\xfe\x00garbage".to_vec(),
        b"{\"schema\":1,\"stamp\":1}".to_vec(),
        // Wrong types.
        with(t.clone(), f, json!("1.0")).to_string().into_bytes(),
        with(t.clone(), "stamp", json!(true))
            .to_string()
            .into_bytes(),
        with(t.clone(), f, json!({"x": 1})).to_string().into_bytes(),
        with(t.clone(), "schema", json!("1"))
            .to_string()
            .into_bytes(),
        // Not finite: as strings, and as numbers JSON cannot hold.
        with(t.clone(), f, json!("NaN")).to_string().into_bytes(),
        with(t.clone(), f, json!("inf")).to_string().into_bytes(),
        with(t.clone(), f, json!("-Infinity"))
            .to_string()
            .into_bytes(),
        with(t.clone(), f, Value::Null).to_string().into_bytes(),
        raw_field(&t, f, "NaN"),
        raw_field(&t, f, "1e999"),
        raw_field(&t, f, "-1e999"),
        raw_field(&t, "stamp", "1e999"),
        // Huge numbers.
        with(t.clone(), f, json!(1e300)).to_string().into_bytes(),
        with(t.clone(), f, json!(-1.7e308)).to_string().into_bytes(),
        with(t.clone(), "stamp", json!(1e300))
            .to_string()
            .into_bytes(),
        raw_field(&t, "schema", "18446744073709551616"),
        // Wrong schema versions.
        with(t.clone(), "schema", json!(0)).to_string().into_bytes(),
        with(t.clone(), "schema", json!(2)).to_string().into_bytes(),
        with(t.clone(), "schema", json!(99_999_999_999u64))
            .to_string()
            .into_bytes(),
        with(t.clone(), "schema", json!(-1))
            .to_string()
            .into_bytes(),
        // Stamps far in the future and the past, otherwise well formed.
        template(kind, id, 1e7).to_string().into_bytes(),
        template(kind, id, -1e6).to_string().into_bytes(),
        template(kind, id, 0.0).to_string().into_bytes(),
        // An id that is not the key's.
        template(kind, id.wrapping_add(1), now_ish)
            .to_string()
            .into_bytes(),
        raw_field(&t, "id", "4294967296"),
        raw_field(&t, "id", "-1"),
        // Oversized: just over the limit.
        with(t.clone(), "pad", json!("x".repeat(64 * 1024)))
            .to_string()
            .into_bytes(),
    ];
    if kind == "step-cmd" {
        out.push(
            with(t.clone(), "period", json!(0.0))
                .to_string()
                .into_bytes(),
        );
        out.push(
            with(t.clone(), "period", json!(-1.0))
                .to_string()
                .into_bytes(),
        );
    }
    if big {
        out.push(vec![b'{'; 2 * 1024 * 1024]);
        let mut v = with(t, "pad", json!("y".repeat(3 * 1024 * 1024)));
        v["x"] = json!(0.0);
        out.push(v.to_string().into_bytes());
    }
    out
}

/// Every key of SPEC §4 under `ns` with the kind of message it carries and the id
/// its key names: the known robots and obstacle, and an unknown one.
pub fn keys(ns: &str, robots: &[u32], obstacles: &[u32]) -> Vec<(String, &'static str, u32)> {
    let unknown = 99;
    let mut out = Vec::new();
    for &id in robots.iter().chain([unknown].iter()) {
        out.push((format!("{ns}/vlm/robot/{id}/pose"), "robot-pose", id));
        out.push((format!("{ns}/vc/formation/ref/{id}"), "reference", id));
        out.push((format!("{ns}/robot/{id}/state"), "robot-state", id));
        out.push((format!("{ns}/robot/{id}/cmd"), "step-cmd", id));
        out.push((format!("{ns}/sim/robot/{id}/truth"), "truth", id));
    }
    for &id in obstacles.iter().chain([unknown].iter()) {
        out.push((format!("{ns}/vlm/obstacle/{id}/pose"), "obstacle-pose", id));
    }
    // The batches: entries of the unknown id, so that even the well-formed ones
    // among the bad payloads name no robot of the lab.
    out.push((format!("{ns}/vlm/poses"), "pose-batch", unknown));
    out.push((format!("{ns}/agent/1/cmds"), "cmd-batch", unknown));
    out.push((format!("{ns}/vc/formation/state"), "vc-state", 0));
    out.push((format!("{ns}/vc/nogroup/state"), "vc-state", 0));
    out.push((format!("{ns}/sim/clock"), "clock", 0));
    out.push((format!("{ns}/sim/camera"), "camera", 0));
    out.push((format!("{ns}/alive/agent/1"), "alive", 1));
    out.push((format!("{ns}/alive/sim-world/0"), "alive", 0));
    out
}

/// What a flooder did.
#[derive(Debug, Default)]
pub struct Flooded {
    pub messages: AtomicU64,
    pub bytes: AtomicU64,
}

/// Publishes bad payloads on every key, round after round, until `stop` is set.
/// Every payload's fingerprint is in `sent` before it is published. The payloads
/// of megabytes go out once every `big_every` rounds.
pub async fn flood(
    session: zenoh::Session,
    keys: Vec<(String, &'static str, u32)>,
    sent: Arc<Mutex<HashSet<u64>>>,
    stop: Arc<AtomicBool>,
    stats: Arc<Flooded>,
    pause_per_round: Duration,
) {
    let small: Vec<(String, Vec<Vec<u8>>)> = keys
        .iter()
        .map(|(k, kind, id)| (k.clone(), bad_payloads(kind, *id, false)))
        .collect();
    let big: Vec<(String, Vec<Vec<u8>>)> = keys
        .iter()
        .map(|(k, kind, id)| {
            let all = bad_payloads(kind, *id, true);
            let n = bad_payloads(kind, *id, false).len();
            (k.clone(), all[n..].to_vec())
        })
        .collect();
    {
        let mut s = sent.lock().unwrap_or_else(|e| e.into_inner());
        for (_, ps) in small.iter().chain(&big) {
            s.extend(ps.iter().map(|p| fingerprint(p)));
        }
    }
    let mut round = 0u64;
    while !stop.load(Ordering::Relaxed) {
        // One key of megabytes per round, in turn.
        let (bk, bps) = &big[(round as usize) % big.len()];
        let mut batch: Vec<(&String, &Vec<u8>)> = bps.iter().map(|p| (bk, p)).collect();
        for (k, ps) in &small {
            batch.extend(ps.iter().map(|p| (k, p)));
        }
        for (k, p) in batch {
            if stop.load(Ordering::Relaxed) {
                break;
            }
            // Block, not Drop: under Drop, Zenoh may drop some fragments of a
            // multi-megabyte put, and once (in CI) the test's link to one agent then
            // delivered nothing more for the 30 s of the flood, so that agent was never
            // flooded. Block gets every payload to every process, at the pace of the
            // slowest one.
            let r = session
                .put(k.as_str(), p.clone())
                .congestion_control(CongestionControl::Block)
                .await;
            if r.is_ok() {
                stats.messages.fetch_add(1, Ordering::Relaxed);
                stats.bytes.fetch_add(p.len() as u64, Ordering::Relaxed);
            }
        }
        round += 1;
        tokio::time::sleep(pause_per_round).await;
    }
}
