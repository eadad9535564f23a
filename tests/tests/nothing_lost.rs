//! Nothing lost (SPEC §5): SIGINT or SIGTERM to `lab` or to `sim-world` mid-run
//! (live, or `sim-world run` in one process) leaves a complete output directory;
//! SIGKILL of sim-world leaves a trajectories.csv of whole rows up to the last
//! simulated second before the kill.

use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use socioform_tests::signals::whole_rows;
use socioform_tests::{binary, scenario, scratch, signal, workspace, LiveLab};
use socioform_wire::{decode, Truth};

/// The newest truth stamp heard, for knowing where the run is.
async fn follow_truth(
    lab: &LiveLab,
) -> (
    zenoh::Session,
    Arc<Mutex<f64>>,
    zenoh::pubsub::Subscriber<()>,
) {
    let session = lab.session().await;
    let now = Arc::new(Mutex::new(0.0f64));
    let n2 = now.clone();
    let sub = session
        .declare_subscriber(format!("{}/sim/robot/*/truth", lab.namespace))
        .callback(move |s| {
            if let Ok(t) = decode::<Truth>(&s.payload().to_bytes()) {
                let mut g = n2.lock().unwrap_or_else(|e| e.into_inner());
                *g = g.max(t.stamp);
            }
        })
        .await
        .expect("subscribe truth");
    (session, now, sub)
}

/// A complete output directory of a paper run made in `mode` ("live",
/// "in-process") to last `duration` s and stopped at `reached` s: whole rows up to
/// at least `reached` (minus one sample period) and short of `duration`, each
/// instant once for every robot, a report that parses and covers the run, the
/// recording finished (its footer written), and both plots whole.
fn assert_complete(out: &Path, reached: f64, duration: f64, mode: &str) {
    let s = scenario("paper-fig10");
    let rows = whole_rows(&out.join("trajectories.csv"));
    let mut per_t: std::collections::BTreeMap<i64, usize> = Default::default();
    for r in &rows {
        *per_t.entry((r.0 * 1e3).round() as i64).or_default() += 1;
    }
    let uneven: Vec<(&i64, &usize)> = per_t.iter().filter(|(_, &n)| n != s.robots.len()).collect();
    assert!(
        uneven.is_empty(),
        "instants (ms) without exactly one row per robot: {uneven:?}"
    );
    let last = rows.iter().map(|r| r.0).fold(0.0, f64::max);
    println!(
        "{}: {} rows up to t = {last:.2} s (stopped at {reached:.2} s)",
        out.display(),
        rows.len()
    );
    assert!(
        last + s.sample_period + s.dt >= reached,
        "trajectories end at {last} s, the run reached {reached} s"
    );
    assert!(
        last < duration,
        "the run was not stopped mid-way: trajectories reach {last} s of {duration} s"
    );
    let text = std::fs::read_to_string(out.join("report.json")).expect("report.json");
    let report: serde_json::Value = serde_json::from_str(&text).expect("report.json is JSON");
    assert_eq!(report["mode"], mode);
    assert_eq!(
        report["robots"].as_array().map(Vec::len),
        Some(s.robots.len()),
        "report: {report}"
    );
    // A live run counts what it dropped; a run in one process hears nothing.
    assert!(
        mode != "live" || report["dropped"]["total"].is_u64(),
        "report has no dropped section"
    );
    for name in ["trajectories.png", "timeseries.png"] {
        let png = std::fs::read(out.join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert!(
            png.starts_with(b"\x89PNG\r\n\x1a\n") && png.ends_with(b"IEND\xaeB`\x82"),
            "{name} is not a whole PNG ({} bytes)",
            png.len()
        );
    }
    // An MCAP file ends with its magic after the footer once finished; one cut
    // short by a crash does not.
    let mcap = std::fs::read(out.join("recording.mcap")).expect("recording.mcap");
    assert!(
        mcap.ends_with(b"\x89MCAP0\r\n") && mcap.len() > 100,
        "recording.mcap was not finished ({} bytes)",
        mcap.len()
    );
    let partial: Vec<String> = std::fs::read_dir(out)
        .expect("read the output directory")
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.contains(".partial.") || n.ends_with(".tmp"))
        .collect();
    assert!(partial.is_empty(), "files left half-written: {partial:?}");
}

async fn stop_sim_world_mid_run(sig: &str, time_scale: f64) -> String {
    let mut lab = LiveLab::start_with("paper-fig10", time_scale, &[1, 2, 3, 4], "stop-sim", &[]);
    let (session, now, _sub) = follow_truth(&lab).await;
    let now2 = now.clone();
    lab.wait_while_running("the run at 8 s", Duration::from_secs(120), move || {
        *now2.lock().unwrap_or_else(|e| e.into_inner()) >= 8.0
    });
    let reached = *now.lock().unwrap_or_else(|e| e.into_inner());
    signal(lab.sim.id(), sig);
    let status = socioform_tests::wait_exit(&mut lab.sim, "sim-world", Duration::from_secs(60));
    assert!(
        status.success(),
        "sim-world exited with {status} on SIG{sig}"
    );
    // The signal ended the run, not the run's own end (it may settle soon after).
    let log = std::fs::read_to_string(lab.out.join("sim-world.err.log")).unwrap_or_default();
    assert!(
        log.contains("stopped by a signal"),
        "sim-world did not say it was stopped by SIG{sig}; see {}",
        lab.out.display()
    );
    assert_complete(&lab.out, reached, scenario("paper-fig10").duration, "live");
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
    log
}

#[tokio::test(flavor = "multi_thread")]
async fn sigint_to_sim_world_mid_run_leaves_a_complete_output_directory() {
    stop_sim_world_mid_run("INT", 4.0).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn sigterm_to_sim_world_mid_run_leaves_a_complete_output_directory() {
    stop_sim_world_mid_run("TERM", 4.0).await;
}

/// At a time scale of 1000 a step has 50 µs of wall time, which no step keeps
/// to: sim-world is always behind its pace and never waits within a step, and
/// must still hear the signal at the next step (it once ran on to the end).
#[tokio::test(flavor = "multi_thread")]
async fn sigterm_to_sim_world_behind_its_pace_stops_it_mid_run() {
    let log = stop_sim_world_mid_run("TERM", 1000.0).await;
    // ... and says that it kept a slower pace than asked.
    assert!(
        log.contains("behind the requested 1000×"),
        "sim-world did not say it was behind its pace:\n{log}"
    );
}

/// The time of the last row of `csv` (0 before there is one).
fn last_row_t(csv: &Path) -> f64 {
    std::fs::read_to_string(csv)
        .ok()
        .and_then(|t| {
            t.lines()
                .rev()
                .find_map(|l| l.split(',').next()?.parse::<f64>().ok())
        })
        .unwrap_or(0.0)
}

/// Waits until `child` (`what`) has written rows of `csv` up to `t` s, and
/// returns the last row's time; fails if it ends first or after `limit`.
fn wait_for_rows(
    child: &mut std::process::Child,
    what: &str,
    csv: &Path,
    t: f64,
    limit: Duration,
) -> f64 {
    let start = Instant::now();
    while last_row_t(csv) < t {
        if let Some(s) = child.try_wait().expect("try_wait") {
            panic!("{what} exited with {s} before {t} s; see {}", csv.display());
        }
        assert!(
            start.elapsed() < limit,
            "{what} did not reach {t} s within {limit:?}; see {}",
            csv.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    last_row_t(csv)
}

/// `lab up` as a child, stopped by `sig` once trajectories.csv has reached 8 s.
fn stop_lab_mid_run(sig: &str, code: i32) {
    let out = scratch("stop-lab");
    let mut child = std::process::Command::new(binary("lab"))
        .args(["up", "--time-scale", "4"])
        .arg("--scenario")
        .arg(workspace().join("deploy/scenarios/paper-fig10.toml"))
        .arg("--out")
        .arg(&out)
        .stdout(socioform_tests::log(&out, "lab-stdout"))
        .stderr(socioform_tests::log(&out, "lab-stderr"))
        .spawn()
        .expect("start lab");
    let at = wait_for_rows(
        &mut child,
        "lab",
        &out.join("trajectories.csv"),
        8.0,
        Duration::from_secs(180),
    );
    signal(child.id(), sig);
    let status = socioform_tests::wait_exit(&mut child, "lab", Duration::from_secs(60));
    assert_eq!(
        status.code(),
        Some(code),
        "lab exited with {status} on SIG{sig}; see {}",
        out.display()
    );
    assert_complete(&out, at, scenario("paper-fig10").duration, "live");
}

#[test]
fn sigint_to_lab_mid_run_leaves_a_complete_output_directory() {
    stop_lab_mid_run("INT", 130);
}

#[test]
fn sigterm_to_lab_mid_run_leaves_a_complete_output_directory() {
    stop_lab_mid_run("TERM", 143);
}

/// The in-process run's duration (s): a day, which no run reaches before it is
/// stopped (the paper's 150 s it may pass, running far faster than real time).
const ENDLESS_S: f64 = 86400.0;

/// `sim-world run` (the whole run in one process, no Zenoh) on the paper scenario
/// made to run on for a day of simulated time, stopped by `sig` once
/// trajectories.csv has reached 20 s: it ends there and writes everything.
fn stop_in_process_run(sig: &str) {
    let out = scratch("stop-run");
    let text = std::fs::read_to_string(workspace().join("deploy/scenarios/paper-fig10.toml"))
        .expect("read paper-fig10.toml");
    let endless = text
        .replace("duration = 150.0", &format!("duration = {ENDLESS_S:.1}"))
        .replace("settle_time = 5.0", "settle_time = 0.0");
    assert_ne!(
        endless, text,
        "paper-fig10.toml's duration and settle_time lines changed"
    );
    let path = out.join("paper-endless.toml");
    std::fs::write(&path, endless).expect("write the scenario");
    let mut child = std::process::Command::new(binary("sim-world"))
        .arg("run")
        .arg("--scenario")
        .arg(&path)
        .arg("--out")
        .arg(out.join("run"))
        .stdout(std::process::Stdio::null())
        .stderr(socioform_tests::log(&out, "sim-world.err"))
        .spawn()
        .expect("start sim-world run");
    let at = wait_for_rows(
        &mut child,
        "sim-world run",
        &out.join("run/trajectories.csv"),
        20.0,
        Duration::from_secs(120),
    );
    signal(child.id(), sig);
    let status = socioform_tests::wait_exit(&mut child, "sim-world run", Duration::from_secs(60));
    let log = std::fs::read_to_string(out.join("sim-world.err.log")).unwrap_or_default();
    assert!(
        status.success(),
        "sim-world run exited with {status} on SIG{sig}:\n{log}"
    );
    assert!(
        log.contains("stopped by a signal"),
        "sim-world run did not say it was stopped by SIG{sig}:\n{log}"
    );
    assert_complete(&out.join("run"), at, ENDLESS_S, "in-process");
}

#[test]
fn sigint_to_an_in_process_run_leaves_a_complete_output_directory() {
    stop_in_process_run("INT");
}

#[test]
fn sigterm_to_an_in_process_run_leaves_a_complete_output_directory() {
    stop_in_process_run("TERM");
}

/// SIGKILL gives sim-world no chance to write: what is on disk must still be
/// whole rows, up to the last simulated second before the kill.
#[tokio::test(flavor = "multi_thread")]
async fn sigkill_of_sim_world_leaves_trajectories_readable_up_to_the_last_second() {
    let s = scenario("paper-fig10");
    let mut lab = LiveLab::start("paper-fig10", 4.0, &[1, 2, 3, 4], "kill-sim");
    let (session, now, _sub) = follow_truth(&lab).await;
    let now2 = now.clone();
    lab.wait_while_running("the run at 10.5 s", Duration::from_secs(120), move || {
        *now2.lock().unwrap_or_else(|e| e.into_inner()) >= 10.5
    });
    lab.sim.kill().expect("SIGKILL sim-world");
    let _ = lab.sim.wait();
    // The newest truth heard is at most what the simulator had reached.
    let reached = *now.lock().unwrap_or_else(|e| e.into_inner());
    let rows = whole_rows(&lab.out.join("trajectories.csv"));
    let last = rows.iter().map(|r| r.0).fold(0.0, f64::max);
    println!(
        "killed at t >= {reached:.2} s; trajectories.csv has {} whole rows up to {last:.2} s",
        rows.len()
    );
    assert!(
        last >= reached - 1.0 - s.sample_period - s.dt,
        "trajectories end at {last} s, more than a second before the kill at {reached} s"
    );
    // Every instant written is written for every robot.
    let mut per_t: std::collections::BTreeMap<i64, usize> = Default::default();
    for r in &rows {
        *per_t.entry((r.0 * 1e3).round() as i64).or_default() += 1;
    }
    assert!(
        per_t.values().all(|&n| n % s.robots.len() == 0),
        "an instant is missing robots"
    );
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
}
