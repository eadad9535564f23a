//! Drop accounting in `report.json`: what the live simulator refused, by the key
//! group it came on and the cause, so a run under bad input says what it threw away.

use std::collections::BTreeMap;

/// The SPEC §4 key group of a message kind (as [`socioform_wire::Message::KIND`]
/// names it); kinds that are not a message (an agent's event queue) keep their name.
pub fn key_group(kind: &str) -> &str {
    match kind {
        "robot-pose" => "vlm/robot/*/pose",
        "obstacle-pose" => "vlm/obstacle/*/pose",
        "vc-state" => "vc/*/state",
        "reference" => "vc/*/ref/*",
        "robot-state" => "robot/*/state",
        "step-cmd" => "robot/*/cmd",
        "truth" => "sim/robot/*/truth",
        "clock" => "sim/clock",
        "pose-batch" => "vlm/poses",
        "cmd-batch" => "agent/*/cmds",
        other => other,
    }
}

/// Groups the counters of [`socioform_net::Drops::snapshot`] (`kind/cause` → n)
/// as `{"total": n, "by_key": {"<key group>": {"<cause>": n}}}`.
pub fn dropped_section(snapshot: &BTreeMap<String, u64>) -> serde_json::Value {
    let mut by_key: BTreeMap<String, BTreeMap<String, u64>> = BTreeMap::new();
    let mut total = 0;
    for (name, &n) in snapshot {
        let (kind, cause) = name.split_once('/').unwrap_or((name.as_str(), "unknown"));
        *by_key
            .entry(key_group(kind).to_string())
            .or_default()
            .entry(cause.to_string())
            .or_default() += n;
        total += n;
    }
    serde_json::json!({ "total": total, "by_key": by_key })
}

/// The report as JSON with a `dropped` section.
pub fn with_dropped<T: serde::Serialize>(
    report: &T,
    snapshot: &BTreeMap<String, u64>,
) -> anyhow::Result<serde_json::Value> {
    let mut v = serde_json::to_value(report)?;
    if let Some(o) = v.as_object_mut() {
        o.insert("dropped".into(), dropped_section(snapshot));
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drops_are_grouped_by_key_and_cause() {
        let mut s = BTreeMap::new();
        s.insert("step-cmd/malformed".to_string(), 3);
        s.insert("step-cmd/unknown-id".to_string(), 2);
        s.insert("clock/too-large".to_string(), 1);
        let v = dropped_section(&s);
        assert_eq!(v["total"], 6);
        assert_eq!(v["by_key"]["robot/*/cmd"]["malformed"], 3);
        assert_eq!(v["by_key"]["robot/*/cmd"]["unknown-id"], 2);
        assert_eq!(v["by_key"]["sim/clock"]["too-large"], 1);
    }
}
