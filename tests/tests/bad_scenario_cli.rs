//! The real `sim-world` binary refuses bad scenario files: exit code 2, one line on
//! standard error naming the file and the key, no panic, and nothing written to the
//! output directory.

use std::path::PathBuf;
use std::process::{Command, Output};

/// The `sim-world` binary, built once per test process.
fn sim_world() -> PathBuf {
    socioform_tests::binary("sim-world")
}

/// A fresh directory under the system's temporary directory.
fn scratch(tag: &str) -> PathBuf {
    socioform_tests::scratch(&format!("bad-scenario-cli-{tag}"))
}

const BASE: &str = r#"name = "base"
duration = 30.0
dt = 0.1
preset = "paper"

[params]
alpha = 0.5

[[robots]]
id = 1
start = [0.73, 1.19]

[[robots]]
id = 2
start = [0.0, 1.22]

[[robots]]
id = 3
start = [0.0, 0.43]

[[obstacles]]
id = 1
center = [2.0, 0.6]
radius = 0.15

[[groups]]
name = "formation"
members = [1, 2, 3]
speed = 0.1
travel = [[1.0, 0.0]]

[topology]
ids = [1, 2, 3]
adjacency = [
  [0, 1, 1],
  [1, 0, 1],
  [1, 1, 0],
]
"#;

fn with(from: &str, to: &str) -> String {
    assert_eq!(
        BASE.matches(from).count(),
        1,
        "the test's own edit: `{from}` must occur once in the base"
    );
    BASE.replacen(from, to, 1)
}

/// Runs `sim-world run --scenario <file> --out <dir>` on `text` and checks the
/// refusal; returns the one line of standard error.
fn refuse(tag: &str, text: &str, key: &str) -> String {
    let dir = scratch(tag);
    let file = dir.join(format!("{tag}.toml"));
    std::fs::write(&file, text).expect("write the scenario");
    let out_dir = dir.join("out");
    let out: Output = Command::new(sim_world())
        .args(["run", "--no-plot", "--scenario"])
        .arg(&file)
        .arg("--out")
        .arg(&out_dir)
        .env_remove("RUST_LOG")
        .env("RUST_BACKTRACE", "1")
        .output()
        .expect("run sim-world");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let written: Vec<PathBuf> = match std::fs::read_dir(&out_dir) {
        Ok(entries) => entries.filter_map(|e| e.ok().map(|e| e.path())).collect(),
        Err(_) => Vec::new(),
    };
    let _ = std::fs::remove_dir_all(&dir);

    assert!(
        !stderr.contains("panicked") && !stdout.contains("panicked"),
        "sim-world panicked:\n{stderr}"
    );
    assert_eq!(
        out.status.code(),
        Some(2),
        "exit code; stderr:\n{stderr}\nstdout:\n{stdout}"
    );
    assert!(written.is_empty(), "outputs were written: {written:?}");
    let line = stderr.strip_suffix('\n').unwrap_or(&stderr);
    assert!(
        !line.is_empty() && !line.contains('\n'),
        "standard error should be one line: {stderr:?}"
    );
    let shown = file.display().to_string();
    assert!(
        line.contains(&shown),
        "the line should name the file {shown}: {line:?}"
    );
    assert!(
        line.contains(key),
        "the line should name the key {key}: {line:?}"
    );
    line.to_string()
}

#[test]
fn the_base_scenario_is_accepted_by_the_library() {
    // The bad files below differ from it by one edit each.
    socioform_core::scenario::Scenario::from_toml_str(BASE, "base.toml")
        .expect("the base scenario is valid");
}

#[test]
fn a_negative_gain_is_refused_with_exit_code_2_and_one_line() {
    let line = refuse(
        "negative-alpha",
        &with("alpha = 0.5", "alpha = -1.0"),
        "params.alpha",
    );
    assert!(line.contains("expected a number in"), "{line:?}");
}

#[test]
fn an_unknown_robot_in_the_topology_is_refused_with_exit_code_2_and_one_line() {
    let line = refuse(
        "unknown-id",
        &with("ids = [1, 2, 3]", "ids = [1, 2, 8]"),
        "topology.ids[2]",
    );
    assert!(line.contains("unknown robot id 8"), "{line:?}");
}

#[test]
fn a_speed_given_as_text_is_refused_with_exit_code_2_and_one_line() {
    let line = refuse(
        "text-speed",
        &with("speed = 0.1", "speed = \"fast\""),
        "groups[0].speed",
    );
    assert!(
        line.contains("expected a number") && !line.contains("f64"),
        "{line:?}"
    );
}

/// A live vision run of a scenario whose robot starts out of the camera's image is
/// refused before any Zenoh session opens: exit code 2, one line naming the robot,
/// nothing written. The base scenario itself is wholly seen.
#[test]
fn a_vision_run_the_camera_cannot_follow_is_refused_with_exit_code_2_and_one_line() {
    let base = socioform_core::scenario::Scenario::from_toml_str(BASE, "base.toml").expect("base");
    assert!(base.vision_gaps().is_empty(), "{}", base.vision_gaps());
    let dir = scratch("unseen");
    let file = dir.join("unseen.toml");
    std::fs::write(&file, with("start = [0.0, 0.43]", "start = [30.0, 0.43]")).expect("write");
    let out_dir = dir.join("out");
    let out: Output = Command::new(sim_world())
        .args([
            "run",
            "--live",
            "--localization",
            "vision",
            "--no-plot",
            "--scenario",
        ])
        .arg(&file)
        .arg("--out")
        .arg(&out_dir)
        .args(["--no-multicast-scouting", "--wait-for-lab", "1"])
        .env_remove("RUST_LOG")
        .output()
        .expect("run sim-world");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let written = std::fs::read_dir(&out_dir).map_or(0, |d| d.count());
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(out.status.code(), Some(2), "stderr:\n{stderr}");
    assert_eq!(written, 0, "outputs were written");
    let line = stderr.strip_suffix('\n').unwrap_or(&stderr);
    assert!(!line.contains('\n'), "one line: {stderr:?}");
    assert!(
        line.starts_with("error: --localization vision cannot follow base: robot 3 starts out of the camera's image"),
        "{line:?}"
    );
    assert!(line.contains("--localization truth"), "{line:?}");
    assert!(
        line.ends_with("(README, Vision; --allow-unseen runs it anyway)"),
        "{line:?}"
    );
}

/// With `--allow-unseen` the same run goes ahead: a warning instead of the refusal,
/// and the report names the robot the camera never saw. Nothing else of the lab
/// runs (`--wait-for-lab 0`): the robots stand, and the run ends with the scenario.
#[test]
fn allow_unseen_runs_a_vision_run_the_camera_cannot_follow() {
    let dir = scratch("allow-unseen");
    let file = dir.join("unseen.toml");
    let text = with("start = [0.0, 0.43]", "start = [30.0, 0.43]")
        .replace("duration = 30.0", "duration = 2.0");
    std::fs::write(&file, text).expect("write");
    let out_dir = dir.join("out");
    let out: Output = Command::new(sim_world())
        .args(["run", "--live", "--localization", "vision", "--no-plot"])
        .args(["--allow-unseen", "--time-scale", "4", "--wait-for-lab", "0"])
        .arg("--scenario")
        .arg(&file)
        .arg("--out")
        .arg(&out_dir)
        .args(["--no-multicast-scouting", "--listen", "tcp/127.0.0.1:0"])
        .env_remove("RUST_LOG")
        .output()
        .expect("run sim-world");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let report = std::fs::read_to_string(out_dir.join("report.json"));
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(out.status.code(), Some(0), "stderr:\n{stderr}");
    assert!(
        stderr.contains(
            "running anyway (--allow-unseen): --localization vision cannot follow base: robot 3 \
             starts out of the camera's image"
        ),
        "{stderr}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&report.expect("report.json")).expect("report");
    let lost = &report["vision"]["out_of_view"];
    assert_eq!(lost[0]["id"], 3, "{lost}");
    assert_eq!(lost.as_array().map(Vec::len), Some(1), "{lost}");
}

/// Runs `sim-world run` on the base scenario with `extra` flags; returns the exit
/// code, standard error and whether anything was written.
fn run_flags(tag: &str, extra: &[&str]) -> (Option<i32>, String, bool) {
    let dir = scratch(tag);
    let file = dir.join("base.toml");
    std::fs::write(&file, BASE).expect("write the scenario");
    let out_dir = dir.join("out");
    let out = Command::new(sim_world())
        .args(["run", "--no-plot", "--scenario"])
        .arg(&file)
        .arg("--out")
        .arg(&out_dir)
        .args(extra)
        .env_remove("RUST_LOG")
        .output()
        .expect("run sim-world");
    let written = out_dir.exists();
    let _ = std::fs::remove_dir_all(&dir);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(
        !stderr.contains("panicked"),
        "sim-world panicked:\n{stderr}"
    );
    (out.status.code(), stderr, written)
}

/// A flag of the live run given without --live is refused, not ignored: the
/// in-process run would otherwise go ahead exact, with no time scale, noise or
/// vision, while the user believes it had them.
#[test]
fn a_live_flag_without_live_is_refused() {
    for flag in [
        &["--time-scale", "4"][..],
        &["--localization", "vision"],
        &["--pose-noise-m", "0.5"],
        &["--pose-noise-deg", "2"],
        &["--wait-for-lab", "5"],
        &["--cmd-timeout", "1"],
        &["--seed", "3"],
        &["--allow-unseen"],
        &["--pose-outage", "20+3"],
    ] {
        let (code, stderr, written) = run_flags("live-only", flag);
        assert_eq!(code, Some(2), "{flag:?}: {stderr}");
        assert!(
            stderr.contains("--live"),
            "{flag:?} should ask for --live: {stderr}"
        );
        assert!(!written, "{flag:?}: outputs were written");
    }
    let (code, stderr, written) = run_flags("in-process", &[]);
    assert_eq!(code, Some(0), "the same run without the flag: {stderr}");
    assert!(written);
}

/// A negative number reaches the range check (it is not read as a flag).
#[test]
fn a_negative_time_scale_is_refused_with_its_range() {
    let (code, stderr, written) = run_flags("negative", &["--live", "--time-scale", "-1"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("error: --time-scale -1: expected a number in [0.01, 1000]"),
        "{stderr}"
    );
    assert!(!written);
}

/// A reader that goes away early (`sim-world run … | head -1`) is not a crash:
/// the run ends as it would, its outputs written; and log lines written to a pipe
/// carry no colour escapes.
#[test]
fn a_closed_standard_output_is_not_a_crash_and_piped_logs_have_no_escapes() {
    let dir = scratch("closed-stdout");
    let file = dir.join("base.toml");
    std::fs::write(&file, BASE).expect("write the scenario");
    let out_dir = dir.join("out");
    let mut child = Command::new(sim_world())
        .args(["run", "--no-plot", "--scenario"])
        .arg(&file)
        .arg("--out")
        .arg(&out_dir)
        .env_remove("RUST_LOG")
        .env_remove("NO_COLOR")
        .env_remove("CLICOLOR_FORCE")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start sim-world");
    drop(child.stdout.take()); // the reader is gone before anything is printed
    let out = child.wait_with_output().expect("wait for sim-world");
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    let report = out_dir.join("report.json").exists();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(
        !stderr.contains("panicked"),
        "sim-world panicked:\n{stderr}"
    );
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(report, "the run's outputs are written");
    assert!(
        stderr.contains("recording written to"),
        "the run logs as usual: {stderr}"
    );
    assert!(
        !stderr.contains('\x1b'),
        "escape codes in piped logs: {stderr:?}"
    );
}
