//! Recordings (`recording.mcap`): the paper run's recording holds every SPEC §4
//! key group and re-scores to the run's own report; a live sim-world killed by
//! SIGKILL leaves a recording that reads up to within a few seconds of the kill.

use std::collections::BTreeSet;
use std::process::Command;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use socioform_record::Group;
use socioform_tests::{binary, scratch, workspace, LiveLab};

fn report(path: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn groups_of(rec: &socioform_record::Recording, ns: &str) -> BTreeSet<String> {
    rec.messages
        .iter()
        .filter_map(|m| Group::of(ns, &m.topic))
        .map(|g| format!("{g:?}"))
        .collect()
}

fn score(recording: &std::path::Path, out: &std::path::Path) {
    let st = Command::new(binary("sim-world"))
        .arg("score")
        .arg(recording)
        .arg("--out")
        .arg(out)
        .output()
        .expect("run sim-world score");
    assert!(
        st.status.success(),
        "sim-world score failed: {}",
        String::from_utf8_lossy(&st.stderr)
    );
}

/// The in-process paper run: its recording has a channel per key (state, cmd,
/// truth, pose, ref, vc state, obstacle, clock, scene), well over 100 messages, and
/// `sim-world score` on it writes the run's report.json exactly.
#[test]
fn the_paper_run_records_every_key_group_and_rescores_to_its_own_report() {
    let out = scratch("rec-paper");
    let st = Command::new(binary("sim-world"))
        .args(["run", "--scenario"])
        .arg(workspace().join("deploy/scenarios/paper-fig10.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run sim-world");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let rec = socioform_record::read(&out.join("recording.mcap")).expect("read recording");
    assert!(rec.complete, "the recording is not finished: {:?}", rec.cut);
    let groups = groups_of(&rec, "socioform");
    for g in [
        "RobotState",
        "StepCmd",
        "Truth",
        "RobotPose",
        "Reference",
        "VcState",
        "ObstaclePose",
        "Clock",
    ] {
        assert!(groups.contains(g), "no {g} channel; have {groups:?}");
    }
    let topics: BTreeSet<&str> = rec.messages.iter().map(|m| m.topic.as_str()).collect();
    for id in 1..=4 {
        for k in [
            "robot/{id}/state",
            "robot/{id}/cmd",
            "sim/robot/{id}/truth",
            "vlm/robot/{id}/pose",
        ] {
            let key = format!("socioform/{}", k.replace("{id}", &id.to_string()));
            assert!(topics.contains(key.as_str()), "no channel {key}");
        }
    }
    assert!(topics.contains("socioform/scene"));
    assert!(rec.messages.len() > 100, "{} messages", rec.messages.len());
    // Every payload on a key decodes as its message.
    for m in &rec.messages {
        if let Some(g) = Group::of("socioform", &m.topic) {
            assert!(g.check(&m.data).is_ok(), "{} does not decode", m.topic);
        }
    }
    println!(
        "recording: {} messages on {} channels",
        rec.messages.len(),
        topics.len()
    );
    assert!(out.join("timeseries.png").is_file());

    let again = out.join("scored");
    score(&out.join("recording.mcap"), &again);
    let (a, b) = (
        report(&out.join("report.json")),
        report(&again.join("report.json")),
    );
    assert_eq!(a, b, "sim-world score differs from the run");
    assert!(again.join("timeseries.png").is_file());
    assert!(again.join("trajectories.png").is_file());
}

/// A live sim-world killed by SIGKILL mid-run: the recording it leaves is read by
/// a linear scan (no summary, no footer) up to within three wall seconds of the
/// simulated instant last heard on the clock before the kill, and holds what
/// crossed Zenoh (commands, states, references) besides the truth.
#[tokio::test(flavor = "multi_thread")]
async fn a_recording_cut_by_sigkill_reads_up_to_seconds_before_the_kill() {
    let time_scale = 2.0;
    let mut lab = LiveLab::start("paper-fig10", time_scale, &[1, 2, 3, 4], "rec-kill");
    let session = lab.session().await;
    let clock = Arc::new(Mutex::new(0.0f64));
    let c = clock.clone();
    let _sub = session
        .declare_subscriber(format!("{}/sim/clock", lab.namespace))
        .callback(move |s| {
            if let Ok(m) = socioform_wire::decode::<socioform_wire::Clock>(&s.payload().to_bytes())
            {
                if m.running {
                    if let Ok(mut g) = c.lock() {
                        *g = g.max(m.stamp);
                    }
                }
            }
        })
        .await
        .expect("subscribe");
    let path = lab.out.join("recording.mcap");
    // Wait (with a deadline) until the run is 10 simulated seconds in.
    let deadline = Instant::now() + Duration::from_secs(240);
    loop {
        let t = *clock.lock().expect("clock");
        if t >= 10.0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the run did not reach 10 s; see {}",
            lab.out.display()
        );
        assert!(
            lab.sim.try_wait().expect("wait").is_none(),
            "sim-world ended early"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let at_kill = *clock.lock().expect("clock");
    lab.sim.kill().expect("SIGKILL sim-world");
    let status = lab.sim.wait().expect("wait sim-world");
    assert!(!status.success());
    let kept = lab.out.join("cut.mcap");
    std::fs::copy(&path, &kept).expect("keep the cut recording");
    let rec = socioform_record::read(&kept).expect("read the cut recording");
    assert!(
        !rec.complete,
        "a killed writer cannot have finished the file"
    );
    let last_truth = rec
        .of_schema("socioform.Truth")
        .filter_map(|m| socioform_wire::decode::<socioform_wire::Truth>(&m.data).ok())
        .map(|m| m.stamp)
        .fold(f64::NEG_INFINITY, f64::max);
    let behind_wall_s = (at_kill - last_truth) / time_scale;
    println!(
        "clock at kill {at_kill:.1} s, last recorded truth {last_truth:.1} s: {behind_wall_s:.2} wall s behind; {} messages; cut file {}",
        rec.messages.len(),
        kept.display()
    );
    assert!(
        behind_wall_s <= 3.0,
        "the cut recording ends {behind_wall_s:.2} wall s before the kill"
    );
    let groups = groups_of(&rec, &lab.namespace);
    for g in [
        "StepCmd",
        "RobotState",
        "Reference",
        "VcState",
        "RobotPose",
        "Truth",
        "Clock",
    ] {
        assert!(
            groups.contains(g),
            "no {g} in the cut recording; have {groups:?}"
        );
    }
}

/// A whole live run: `sim-world score` on its recording gives the run's report.
#[test]
fn a_live_run_rescores_to_its_own_report() {
    let mut lab = LiveLab::start("paper-fig10", 4.0, &[1, 2, 3, 4], "rec-live");
    let mut live = lab.wait_report(Duration::from_secs(400));
    assert_eq!(live["mode"], "live");
    // What sim-world dropped on the wire and the pace the run kept are its
    // accounting of the run, not metrics of the robots' motion, and a recording
    // holds only what decoded, by simulated time: every other field must come back
    // exactly.
    for field in ["dropped", "pace"] {
        assert!(
            live.as_object_mut().and_then(|o| o.remove(field)).is_some(),
            "a live report carries its {field}"
        );
    }
    let again = lab.out.join("scored");
    score(&lab.out.join("recording.mcap"), &again);
    let scored = report(&again.join("report.json"));
    assert_eq!(live, scored, "sim-world score differs from the live run");
}

/// `sim-world replay` republishes every key message of a recording, payloads
/// unchanged, on the recorded keys moved under the replay's namespace.
#[tokio::test(flavor = "multi_thread")]
async fn replay_republishes_every_recorded_message() {
    let out = scratch("rec-replay");
    let st = Command::new(binary("sim-world"))
        .args(["run", "--no-plot", "--scenario"])
        .arg(workspace().join("deploy/scenarios/head-on.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .expect("run sim-world");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let rec = socioform_record::read(&out.join("recording.mcap")).expect("read");
    let ns = format!("test-replay-{}", std::process::id());
    let mut want: Vec<(String, Vec<u8>)> = rec
        .messages
        .iter()
        .filter(|m| Group::of("socioform", &m.topic).is_some())
        .map(|m| (m.topic.replacen("socioform", &ns, 1), m.data.clone()))
        .collect();
    assert!(want.len() > 100);

    let port = socioform_tests::free_port();
    let c = socioform_tests::zenoh_config(
        "peer",
        &[("listen/endpoints", format!("[\"tcp/127.0.0.1:{port}\"]"))],
    );
    let session = zenoh::open(c).await.expect("open session");
    let got = Arc::new(Mutex::new(Vec::new()));
    let g = got.clone();
    let _sub = session
        .declare_subscriber(format!("{ns}/**"))
        .callback(move |s| {
            if let Ok(mut v) = g.lock() {
                v.push((
                    s.key_expr().as_str().to_string(),
                    s.payload().to_bytes().to_vec(),
                ));
            }
        })
        .await
        .expect("subscribe");
    let st = tokio::task::spawn_blocking(move || {
        Command::new(binary("sim-world"))
            .arg("replay")
            .arg(out.join("recording.mcap"))
            .args([
                "--speed",
                "20",
                "--wait-for-subscriber",
                "60",
                "--no-multicast-scouting",
            ])
            .args([
                "--connect",
                &format!("tcp/127.0.0.1:{port}"),
                "--namespace",
                &ns,
            ])
            .output()
            .expect("run sim-world replay")
    })
    .await
    .expect("join");
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let stats: serde_json::Value =
        serde_json::from_slice(&st.stdout).expect("replay prints one JSON line");
    assert_eq!(stats["published"], want.len());
    // Wait (with a deadline) for the last messages to arrive.
    let deadline = Instant::now() + Duration::from_secs(30);
    while got.lock().expect("got").len() < want.len() && Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let mut have = got.lock().expect("got").clone();
    have.sort();
    want.sort();
    assert_eq!(
        have.len(),
        want.len(),
        "received {} of {}",
        have.len(),
        want.len()
    );
    assert!(
        have == want,
        "the replayed payloads differ from the recorded ones"
    );
}
