//! The few lines `lab` prints about a run, read from sim-world's `report.json`.

use std::path::Path;
use std::time::{Duration, SystemTime};

use serde_json::Value;
use socioform_core::coverage::RobotFrames;

/// The files sim-world writes into the output directory (`sim-world run --live`
/// without `--no-plot`, as lab starts it).
pub const OUTPUTS: [&str; 5] = [
    "report.json",
    "trajectories.csv",
    "trajectories.png",
    "timeseries.png",
    // socioform_record::FILE_NAME (the live lab test checks the recording is there).
    "recording.mcap",
];

/// More formations than this are listed one per line.
const INLINE_GROUPS: usize = 3;

/// Reads `dir/report.json`, which must have been written at or after `not_before`.
pub fn read(dir: &Path, not_before: SystemTime) -> Result<Value, String> {
    let path = dir.join("report.json");
    let meta = std::fs::metadata(&path)
        .map_err(|e| format!("no report: cannot read {}: {e}", path.display()))?;
    if left_from_earlier(&meta, not_before) {
        return Err(format!(
            "no report: {} is older than this run (left from an earlier one)",
            path.display()
        ));
    }
    let text = std::fs::read_to_string(&path)
        .map_err(|e| format!("no report: cannot read {}: {e}", path.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("invalid report {}: {e}", path.display()))
}

/// Whether the file of `meta` was left by an earlier run: last written before
/// `not_before`, less a little slack for file systems with coarse timestamps.
fn left_from_earlier(meta: &std::fs::Metadata, not_before: SystemTime) -> bool {
    let not_before = not_before
        .checked_sub(Duration::from_secs(2))
        .unwrap_or(not_before);
    meta.modified().is_ok_and(|m| m < not_before)
}

fn num(v: &Value, pointer: &str) -> Option<f64> {
    v.pointer(pointer).and_then(Value::as_f64)
}

fn robot_pair(v: &Value) -> Option<String> {
    let pair = v.pointer("/min_robot_distance/pair")?.as_array()?;
    let ids: Vec<String> = pair
        .iter()
        .map(|id| id.as_u64().map(|i| format!("R{i}")))
        .collect::<Option<_>>()?;
    Some(ids.join("–"))
}

fn metres(x: Option<f64>) -> String {
    x.map_or_else(|| "n/a".to_string(), |m| format!("{m:.3} m"))
}

/// One formation: a group with more than one member.
struct Formation {
    name: String,
    members: Vec<String>,
    rms_final: Option<f64>,
}

fn formations(v: &Value) -> Vec<Formation> {
    let Some(groups) = v.get("groups").and_then(Value::as_array) else {
        return Vec::new();
    };
    groups
        .iter()
        .filter_map(|g| {
            let members: Vec<String> = g
                .get("members")?
                .as_array()?
                .iter()
                .map(|m| {
                    m.as_u64()
                        .map_or_else(|| m.to_string(), |i| format!("R{i}"))
                })
                .collect();
            (members.len() > 1).then(|| Formation {
                name: g
                    .get("name")
                    .and_then(Value::as_str)
                    .unwrap_or("?")
                    .to_string(),
                members,
                rms_final: num(g, "/formation_rms_final_m"),
            })
        })
        .collect()
}

/// The summary, a line or a few; an error if the required fields are missing.
pub fn summarize(v: &Value) -> Result<Vec<String>, String> {
    let scenario = v
        .get("scenario")
        .and_then(Value::as_str)
        .ok_or("invalid report: no `scenario`")?;
    let robots = v
        .get("robots_count")
        .and_then(Value::as_u64)
        .ok_or("invalid report: no `robots_count`")?;
    let simulated = num(v, "/simulated_s").ok_or("invalid report: no `simulated_s`")?;

    let mut head = format!("{scenario}: {robots} robots, {simulated:.1} s simulated");
    match (num(v, "/min_robot_distance/value_m"), robot_pair(v)) {
        (Some(d), Some(pair)) => head.push_str(&format!("; closest robots {d:.3} m ({pair})")),
        (Some(d), None) => head.push_str(&format!("; closest robots {d:.3} m")),
        (None, _) => head.push_str("; closest robots n/a"),
    }
    if v.get("min_obstacle_clearance").is_some_and(Value::is_null) {
        head.push_str("; no obstacles");
    } else {
        head.push_str(&format!(
            "; closest obstacle centre {}",
            metres(num(v, "/min_obstacle_clearance/centre_distance_m"))
        ));
    }
    match v.pointer("/body_overlaps/total").and_then(Value::as_u64) {
        Some(n) => head.push_str(&format!("; overlaps {n}")),
        None => head.push_str("; overlaps n/a"),
    }
    // Reports from before the count was kept have none: nothing is said then.
    if let Some(n) = v.get("turn_reversals").and_then(Value::as_u64) {
        head.push_str(&format!("; turn reversals {n}"));
    }
    match v.get("reached").and_then(Value::as_u64) {
        Some(n) => head.push_str(&format!("; goals {n}/{robots}")),
        None => head.push_str("; goals n/a"),
    }

    let forms = formations(v);
    let mut lines = Vec::new();
    if forms.len() <= INLINE_GROUPS {
        for f in &forms {
            head.push_str(&format!(
                "; formation \"{}\" final RMS {}",
                f.name,
                metres(f.rms_final)
            ));
        }
        lines.push(head);
    } else {
        let worst = forms
            .iter()
            .filter_map(|f| f.rms_final.map(|r| (r, f.name.as_str())))
            .max_by(|a, b| a.0.total_cmp(&b.0));
        match worst {
            Some((r, name)) => head.push_str(&format!(
                "; {} formations, worst final RMS {r:.3} m (\"{name}\")",
                forms.len()
            )),
            None => head.push_str(&format!("; {} formations", forms.len())),
        }
        lines.push(head);
        for f in &forms {
            lines.push(format!(
                "  formation \"{}\" ({}): final RMS {}",
                f.name,
                f.members.join(", "),
                metres(f.rms_final)
            ));
        }
    }
    lines.extend(pace_line(v));
    lines.extend(vision_lines(v));
    Ok(lines)
}

/// A live run's pace (the report's `pace`): the time scale kept against the one
/// asked for, the steps that waited for the lab's answers, and the robot-steps
/// walked on an older command than their instant's.
fn pace_line(v: &Value) -> Option<String> {
    let p = v.get("pace").filter(|x| x.is_object())?;
    let kept = num(p, "/kept_time_scale")?;
    let requested = num(p, "/requested_time_scale")?;
    let count = |k: &str| p.get(k).and_then(Value::as_u64).unwrap_or(0);
    let mut line = format!("pace: kept {kept:.2}× real time of the requested {requested}×");
    let waited = count("steps_waited_past_pace");
    if waited > 0 {
        line.push_str(&format!(
            "; {waited} of {} steps waited past the pace for the lab's answers",
            count("steps")
        ));
    }
    line.push_str(&format!(
        "; robot-steps on a late command {}",
        count("late_commands")
    ));
    if let Some(publish) = num(p, "/publish_ms_median") {
        line.push_str(&format!(
            "; a step (medians): its instant published in {publish:.1} ms"
        ));
        if let Some(answers) = num(p, "/answers_ms_median") {
            line.push_str(&format!(", the answers {answers:.1} ms after"));
        }
    }
    Some(line)
}

/// A vision run's score (the report's `vision`), the robots out of the camera's
/// view and those in view that it did not find.
fn vision_lines(v: &Value) -> Vec<String> {
    let Some(vis) = v.get("vision").filter(|x| x.is_object()) else {
        return Vec::new();
    };
    let f = |k: &str| num(vis, &format!("/{k}"));
    let show = |x: Option<f64>, scale: f64, digits: usize, unit: &str| {
        x.map_or_else(
            || "n/a".to_string(),
            |x| format!("{:.digits$}{unit}", x * scale),
        )
    };
    let mut lines = vec![format!(
        "vision: position RMS {}, heading RMS {}, detection rate {} over {}/{} frames \
         answered, false positives {}",
        show(f("position_rms_m"), 1e3, 1, " mm"),
        show(f("heading_rms_deg"), 1.0, 2, "°"),
        show(f("detection_rate"), 1.0, 3, ""),
        show(f("frames_answered"), 1.0, 0, ""),
        show(f("frames"), 1.0, 0, ""),
        show(f("false_positives"), 1.0, 0, ""),
    )];
    for (heading, key) in [
        (RobotFrames::OUT_OF_VIEW, "out_of_view"),
        (RobotFrames::MISSED, "missed"),
    ] {
        lines.extend(RobotFrames::summary_line(heading, &robot_frames(vis, key)));
    }
    lines
}

/// The entries of the list `key` of a report's `vision`, each worded as
/// `RobotFrames` words it, as sim-world wrote it (a key it lacks reads as 0); an
/// entry that does not read as one is shown as it is, with why.
fn robot_frames(vis: &Value, key: &str) -> Vec<String> {
    vis.get(key)
        .and_then(Value::as_array)
        .map(|a| {
            a.iter()
                .map(|o| {
                    serde_json::from_value::<RobotFrames>(o.clone())
                        .map_or_else(|e| format!("{o} ({e})"), |o| o.to_string())
                })
                .collect()
        })
        .unwrap_or_default()
}

/// Which of sim-world's outputs are in `dir`, as a line, `missing` those that are
/// not ([`missing`]).
pub fn outputs_line(dir: &Path, missing: &[&str]) -> String {
    let mut line = format!(
        "outputs in {}: {}, lab.log",
        dir.display(),
        OUTPUTS.join(", ")
    );
    if !missing.is_empty() {
        line.push_str(&format!(" (missing: {})", missing.join(", ")));
    }
    line
}

/// The [`OUTPUTS`] not in `dir`, or left there by an earlier run (last written
/// before `not_before`, as [`read`] judges report.json).
pub fn missing(dir: &Path, not_before: SystemTime) -> Vec<&'static str> {
    OUTPUTS
        .iter()
        .copied()
        .filter(|f| match std::fs::metadata(dir.join(f)) {
            Ok(m) => !m.is_file() || left_from_earlier(&m, not_before),
            Err(_) => true,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn fig10() -> Value {
        json!({
            "schema": "socioform.report/1",
            "scenario": "paper-fig10",
            "robots_count": 4,
            "simulated_s": 75.9,
            "min_robot_distance": { "value_m": 0.435_9, "t_s": 37.5, "pair": [3, 4] },
            "min_obstacle_clearance": { "value_m": 0.031, "centre_distance_m": 0.381_429, "robot": 3, "obstacle": 1 },
            "body_overlaps": { "robot_robot": 0, "robot_obstacle": 0, "total": 0 },
            "reached": 4,
            "groups": [
                { "name": "formation", "members": [1, 2, 3], "formation_rms_final_m": 0.0 },
                { "name": "r4", "members": [4], "formation_rms_final_m": 0.0 }
            ]
        })
    }

    #[test]
    fn the_paper_scenario_reads_as_one_line() {
        assert_eq!(
            summarize(&fig10()),
            Ok(vec![
                "paper-fig10: 4 robots, 75.9 s simulated; closest robots 0.436 m (R3–R4); \
                 closest obstacle centre 0.381 m; overlaps 0; goals 4/4; \
                 formation \"formation\" final RMS 0.000 m"
                    .to_string()
            ])
        );
    }

    #[test]
    fn the_turn_reversals_follow_the_overlaps_when_the_report_counts_them() {
        let mut v = fig10();
        v["turn_reversals"] = json!(3);
        assert_eq!(
            summarize(&v),
            Ok(vec![
                "paper-fig10: 4 robots, 75.9 s simulated; closest robots 0.436 m (R3–R4); \
                 closest obstacle centre 0.381 m; overlaps 0; turn reversals 3; goals 4/4; \
                 formation \"formation\" final RMS 0.000 m"
                    .to_string()
            ])
        );
    }

    #[test]
    fn a_live_run_says_the_pace_it_kept() {
        let mut v = fig10();
        v["pace"] = json!({
            "requested_time_scale": 4.0, "kept_time_scale": 3.316, "answer_wait_s": 0.1,
            "steps": 759, "steps_waited_past_pace": 650, "late_commands": 0
        });
        let lines = summarize(&v).expect("summary");
        assert_eq!(
            lines[1],
            "pace: kept 3.32× real time of the requested 4×; 650 of 759 steps waited past \
             the pace for the lab's answers; robot-steps on a late command 0"
        );
        v["pace"]["publish_ms_median"] = json!(21.43);
        v["pace"]["answers_ms_median"] = json!(6.2);
        let lines = summarize(&v).expect("summary");
        assert!(
            lines[1].ends_with(
                "command 0; a step (medians): its instant published in 21.4 ms, the \
                 answers 6.2 ms after"
            ),
            "{}",
            lines[1]
        );
        v["pace"]["answers_ms_median"] = json!(null);
        let lines = summarize(&v).expect("summary");
        assert!(
            lines[1].ends_with("command 0; a step (medians): its instant published in 21.4 ms"),
            "{}",
            lines[1]
        );
        v["pace"]["publish_ms_median"] = json!(null);
        v["pace"]["steps_waited_past_pace"] = json!(0);
        v["pace"]["late_commands"] = json!(12);
        let lines = summarize(&v).expect("summary");
        assert_eq!(
            lines[1],
            "pace: kept 3.32× real time of the requested 4×; robot-steps on a late command 12"
        );
    }

    #[test]
    fn a_vision_run_adds_its_score_and_the_robots_the_camera_lost_or_missed() {
        let mut v = fig10();
        v["vision"] = json!({
            "frames": 759, "frames_answered": 759, "poses": 3072, "detection_rate": 0.999_3,
            "false_positives": 0, "position_rms_m": 0.000_64, "position_max_m": 0.002,
            "heading_rms_deg": 0.443, "heading_max_deg": 1.4, "out_of_view": []
        });
        let lines = summarize(&v).expect("summary");
        assert_eq!(lines.len(), 2, "{lines:?}");
        assert_eq!(
            lines[1],
            "vision: position RMS 0.6 mm, heading RMS 0.44°, detection rate 0.999 over \
             759/759 frames answered, false positives 0"
        );
        v["vision"]["out_of_view"] = json!([
            { "id": 4, "frames": 12, "first_s": 80.0, "last_s": 81.1 },
            { "id": 2, "frames": 1, "first_s": 5.0, "last_s": 5.0 }
        ]);
        let lines = summarize(&v).expect("summary");
        assert_eq!(
            lines[2],
            "vision: out of the camera's view, and so stopped once unseen for the agents' \
             --pose-timeout (0.5 s by default): R4 in 12 frames between t = 80.0 and 81.1 s; \
             R2 in 1 frame, at t = 5.0 s"
        );
        // An entry that does not read as one is shown as it is, with why.
        v["vision"]["out_of_view"] = json!([{ "id": "four" }]);
        let lines = summarize(&v).expect("summary");
        assert!(
            lines[2].ends_with(
                "(0.5 s by default): {\"id\":\"four\"} (invalid type: string \"four\", expected u32)"
            ),
            "{}",
            lines[2]
        );
        // The robots in view and not found, after those out of view.
        v["vision"]["out_of_view"] = json!([]);
        v["vision"]["missed"] = json!([{ "id": 3, "frames": 2, "first_s": 4.0, "last_s": 9.5 }]);
        let lines = summarize(&v).expect("summary");
        assert_eq!(lines.len(), 3, "{lines:?}");
        assert_eq!(
            lines[2],
            "vision: in view and not found (in frames vlm-server answered): R3 in 2 frames \
             between t = 4.0 and 9.5 s"
        );
        // A truth run's report has no vision section (or a null one).
        v["vision"] = Value::Null;
        assert_eq!(summarize(&v).expect("summary").len(), 1);
    }

    #[test]
    fn missing_parts_say_so() {
        let v = json!({
            "scenario": "solo",
            "robots_count": 1,
            "simulated_s": 3.0,
            "min_robot_distance": null,
            "min_obstacle_clearance": null,
            "groups": []
        });
        assert_eq!(
            summarize(&v),
            Ok(vec![
                "solo: 1 robots, 3.0 s simulated; closest robots n/a; no obstacles; overlaps n/a; goals n/a"
                    .to_string()
            ])
        );
    }

    #[test]
    fn many_formations_are_listed_one_per_line() {
        let groups: Vec<Value> = (1..=4)
            .map(|g| json!({ "name": format!("g{g}"), "members": [2 * g, 2 * g + 1], "formation_rms_final_m": 0.01 * g as f64 }))
            .collect();
        let mut v = fig10();
        v["groups"] = Value::Array(groups);
        let lines = summarize(&v).expect("summary");
        assert_eq!(lines.len(), 5);
        assert!(
            lines[0].ends_with("; 4 formations, worst final RMS 0.040 m (\"g4\")"),
            "{}",
            lines[0]
        );
        assert_eq!(lines[1], "  formation \"g1\" (R2, R3): final RMS 0.010 m");
    }

    #[test]
    fn a_report_from_an_earlier_run_or_broken_json_is_refused() {
        let dir = std::env::temp_dir().join(format!("lab-report-{}", std::process::id()));
        // A directory left by a failed run of a process with the same pid.
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("report.json");
        let now = SystemTime::now();
        assert!(read(&dir, now)
            .expect_err("none yet")
            .starts_with("no report"));
        std::fs::write(&path, "{\"scenario\": ").expect("write");
        assert!(read(&dir, now)
            .expect_err("broken")
            .starts_with("invalid report"));
        std::fs::write(&path, fig10().to_string()).expect("write");
        assert_eq!(read(&dir, now), Ok(fig10()));
        let hour_ago = now - Duration::from_secs(3600);
        std::fs::File::options()
            .write(true)
            .open(&path)
            .and_then(|f| f.set_modified(hour_ago))
            .expect("set mtime");
        assert!(read(&dir, now)
            .expect_err("stale")
            .contains("older than this run"));
        // The stale report.json counts as missing too.
        assert!(outputs_line(&dir, &missing(&dir, now)).ends_with(
            "(missing: report.json, trajectories.csv, trajectories.png, timeseries.png, \
             recording.mcap)"
        ));
        assert_eq!(missing(&dir, hour_ago), OUTPUTS[1..].to_vec());
        for f in OUTPUTS {
            std::fs::write(dir.join(f), "x").expect("write");
        }
        assert!(missing(&dir, now).is_empty());
        assert_eq!(
            outputs_line(&dir, &missing(&dir, now)),
            format!(
                "outputs in {}: report.json, trajectories.csv, trajectories.png, \
                 timeseries.png, recording.mcap, lab.log",
                dir.display()
            )
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_report_without_the_basics_is_invalid() {
        assert_eq!(
            summarize(&json!({ "scenario": "x" })),
            Err("invalid report: no `robots_count`".to_string())
        );
        assert!(summarize(&json!([])).is_err());
    }
}
