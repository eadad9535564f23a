//! The lab as separate processes over real Zenoh sessions on loopback.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use socioform_tests::{
    assert_paper_acceptance, binary, read_trajectories, run, scenario, scratch, watch_token,
    workspace, LiveLab,
};
use socioform_wire::{
    decode, Clock, CmdBatch, Message, ObstaclePose, PoseBatch, Reference, RobotPose, RobotState,
    StepCmd, Truth, VcState,
};

fn check<M: Message>(bytes: &[u8]) -> Result<u32, String> {
    decode::<M>(bytes)
        .map(|m| m.schema())
        .map_err(|e| e.to_string())
}

/// Every key of SPEC §4 that exists so far carries payloads that decode, with the
/// schema version, and every process holds its liveliness token.
#[tokio::test(flavor = "multi_thread")]
async fn every_key_carries_payloads_that_decode_during_a_live_run() {
    let lab = LiveLab::start("paper-fig10", 4.0, &[1, 2, 3, 4], "keys");
    let ns = lab.namespace.clone();
    let session = lab.session().await;
    let seen: Arc<Mutex<BTreeMap<String, usize>>> = Arc::default();
    let bad: Arc<Mutex<Vec<String>>> = Arc::default();
    let (s2, b2, ns2) = (seen.clone(), bad.clone(), ns.clone());
    let _sub = session
        .declare_subscriber(format!("{ns}/**"))
        .callback(move |sample| {
            let key = sample.key_expr().as_str().to_string();
            let rest = key
                .strip_prefix(&format!("{ns2}/"))
                .unwrap_or("")
                .to_string();
            let parts: Vec<&str> = rest.split('/').collect();
            let bytes = sample.payload().to_bytes();
            let (group, result) = match parts.as_slice() {
                ["vlm", "robot", _, "pose"] => ("vlm/robot/*/pose", check::<RobotPose>(&bytes)),
                ["vlm", "poses"] => ("vlm/poses", check::<PoseBatch>(&bytes)),
                // Only an agent hosting several robots puts these; this lab has
                // one robot per agent (checked below).
                ["agent", _, "cmds"] => ("agent/*/cmds", check::<CmdBatch>(&bytes)),
                ["vlm", "obstacle", _, "pose"] => {
                    ("vlm/obstacle/*/pose", check::<ObstaclePose>(&bytes))
                }
                ["vc", _, "state"] => ("vc/*/state", check::<VcState>(&bytes)),
                ["vc", _, "ref", _] => ("vc/*/ref/*", check::<Reference>(&bytes)),
                ["robot", _, "state"] => ("robot/*/state", check::<RobotState>(&bytes)),
                ["robot", _, "cmd"] => ("robot/*/cmd", check::<StepCmd>(&bytes)),
                ["sim", "robot", _, "truth"] => ("sim/robot/*/truth", check::<Truth>(&bytes)),
                ["sim", "clock"] => ("sim/clock", check::<Clock>(&bytes)),
                _ => ("other", Err(format!("unexpected key {key}"))),
            };
            let encoding = sample.encoding().to_string();
            match result {
                Ok(1) if encoding.starts_with("application/json") => {
                    *s2.lock()
                        .expect("lock")
                        .entry(group.to_string())
                        .or_default() += 1;
                }
                Ok(v) => b2
                    .lock()
                    .expect("lock")
                    .push(format!("{key}: schema {v}, encoding {encoding}")),
                Err(e) => b2.lock().expect("lock").push(format!("{key}: {e}")),
            }
        })
        .await
        .expect("subscribe");
    let alive: Arc<Mutex<BTreeSet<String>>> = Arc::default();
    let a2 = alive.clone();
    let _tokens = session
        .liveliness()
        .declare_subscriber(format!("{ns}/alive/**"))
        .history(true)
        .callback(move |s| {
            if s.kind() == zenoh::sample::SampleKind::Put {
                a2.lock()
                    .expect("lock")
                    .insert(s.key_expr().as_str().to_string());
            }
        })
        .await
        .expect("liveliness");
    let groups = [
        "vlm/robot/*/pose",
        "vlm/poses",
        "vlm/obstacle/*/pose",
        "vc/*/state",
        "vc/*/ref/*",
        "robot/*/state",
        "robot/*/cmd",
        "sim/robot/*/truth",
        "sim/clock",
    ];
    let tokens: Vec<String> = [
        "sim-world/0",
        "virtual-center/0",
        "agent/1",
        "agent/2",
        "agent/3",
        "agent/4",
    ]
    .iter()
    .map(|t| format!("{ns}/alive/{t}"))
    .collect();
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let done = {
            let s = seen.lock().expect("lock");
            let a = alive.lock().expect("lock");
            groups.iter().all(|g| s.get(*g).copied().unwrap_or(0) >= 5)
                && tokens.iter().all(|t| a.contains(t))
        };
        if done {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "not every key seen within 60 s: {:?}, tokens {:?}, bad {:?}",
            seen.lock().expect("lock"),
            alive.lock().expect("lock"),
            bad.lock().expect("lock")
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let bad = bad.lock().expect("lock").clone();
    assert!(bad.is_empty(), "payloads that did not decode: {bad:?}");
    assert_eq!(
        seen.lock().expect("lock").get("agent/*/cmds"),
        None,
        "an agent hosting one robot puts no command batch"
    );
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
}

/// An agent killed with SIGKILL loses its token within 1 s; restarted, it rejoins
/// and the run still meets the paper acceptance.
#[tokio::test(flavor = "multi_thread")]
async fn a_killed_agent_disappears_within_a_second_and_rejoins_when_restarted() {
    let mut lab = LiveLab::start("paper-fig10", 2.0, &[1, 2, 3, 4], "liveliness");
    let ns = lab.namespace.clone();
    let session = lab.session().await;
    let clock = Arc::new(Mutex::new(0.0f64));
    let c2 = clock.clone();
    let _clock = session
        .declare_subscriber(format!("{ns}/sim/clock"))
        .callback(move |s| {
            if let Ok(c) = decode::<Clock>(&s.payload().to_bytes()) {
                *c2.lock().expect("lock") = c.stamp;
            }
        })
        .await
        .expect("clock");
    let events: Arc<Mutex<Vec<(bool, Instant)>>> = Arc::default();
    let e2 = events.clone();
    let key = format!("{ns}/alive/agent/3");
    let _tokens = session
        .liveliness()
        .declare_subscriber(&key)
        .history(true)
        .callback(move |s| {
            e2.lock()
                .expect("lock")
                .push((s.kind() == zenoh::sample::SampleKind::Put, Instant::now()));
        })
        .await
        .expect("liveliness");
    let wait_for = |what: &str, limit: Duration, f: &dyn Fn() -> bool| {
        let start = Instant::now();
        while !f() {
            assert!(start.elapsed() < limit, "{what} not within {limit:?}");
            std::thread::sleep(Duration::from_millis(10));
        }
    };
    wait_for("the clock at 12 s", Duration::from_secs(60), &|| {
        *clock.lock().expect("lock") >= 12.0
    });
    wait_for("agent 3's token", Duration::from_secs(5), &|| {
        events.lock().expect("lock").iter().any(|e| e.0)
    });

    let killed = Instant::now();
    lab.child("agent-3").kill().expect("SIGKILL agent 3");
    let _ = lab.child("agent-3").wait();
    wait_for("the token's deletion", Duration::from_secs(5), &|| {
        events
            .lock()
            .expect("lock")
            .iter()
            .any(|e| !e.0 && e.1 >= killed)
    });
    let gone = events
        .lock()
        .expect("lock")
        .iter()
        .find(|e| !e.0 && e.1 >= killed)
        .map(|e| e.1 - killed);
    let gone = gone.expect("deletion seen");
    println!(
        "agent 3's token disappeared {:.0} ms after SIGKILL",
        gone.as_secs_f64() * 1e3
    );
    assert!(gone <= Duration::from_secs(1), "token gone after {gone:?}");

    std::thread::sleep(Duration::from_secs(2));
    let restarted = Instant::now();
    let child = lab.spawn_agent(3);
    *lab.child("agent-3") = child;
    wait_for("the token's return", Duration::from_secs(10), &|| {
        events
            .lock()
            .expect("lock")
            .iter()
            .any(|e| e.0 && e.1 >= restarted)
    });
    let report = lab.wait_report(Duration::from_secs(180));
    assert_paper_acceptance(&report);
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
}

/// One robot, one agent: a second agent for a robot that a live agent hosts
/// refuses to start, having put nothing, and leaves the first one running; a put
/// of another process's on the robot's command key is warned of by the agent, and
/// all of them are counted when it stops.
#[tokio::test(flavor = "multi_thread")]
async fn a_second_agent_for_a_hosted_robot_refuses_to_start() {
    let mut lab = LiveLab::start("paper-fig10", 2.0, &[1, 2, 3, 4], "one-host");
    let ns = lab.namespace.clone();
    let session = lab.session().await;
    let (_token, live) = watch_token(&session, format!("{ns}/alive/agent/3")).await;
    lab.wait_while_running("agent 3's token", Duration::from_secs(30), || {
        *live.lock().expect("lock")
    });
    // The first agent is deciding (its commands reach sim-world) before the
    // second one starts.
    let cmds = Arc::new(Mutex::new(0usize));
    let c2 = cmds.clone();
    let _cmds = session
        .declare_subscriber(format!("{ns}/robot/3/cmd"))
        .callback(move |s| {
            if decode::<StepCmd>(&s.payload().to_bytes()).is_ok() {
                *c2.lock().expect("lock") += 1;
            }
        })
        .await
        .expect("subscribe");
    lab.wait_while_running("agent 3's commands", Duration::from_secs(60), || {
        *cmds.lock().expect("lock") > 0
    });

    let second = lab.spawn_second_agent(3);
    // Among the lab's children, so that it is killed with them if this fails.
    lab.others.push(("agent-3-second".into(), second));
    let start = Instant::now();
    let status = loop {
        let second = lab.child("agent-3-second");
        if let Some(s) = second.try_wait().expect("wait the second agent") {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "the second agent for robot 3 still runs after 30 s; its log ends with\n{}",
            lab.log_tail("agent-3-second.err", 10)
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let said = lab.log_tail("agent-3-second.err", 20);
    println!(
        "the second agent exited with {status} after {:.1} s:\n{said}",
        start.elapsed().as_secs_f64()
    );
    assert_eq!(status.code(), Some(1), "the second agent's exit: {said}");
    assert!(
        said.contains(&format!(
            "error: robot 3 already hosted by another live agent (token {ns}/alive/agent/3)"
        )),
        "the second agent does not say why it refused: {said}"
    );
    assert!(
        lab.child("agent-3").try_wait().expect("wait").is_none(),
        "the first agent for robot 3 stopped"
    );
    let warning = "another process puts on robot 3's command key";
    assert!(
        !lab.log_tail("agent-3.err", 10_000).contains(warning),
        "the first agent heard another process's command: the refused agent put one"
    );

    // Only what the agent logs after this put counts.
    let first_log = lab.out.join("agent-3.err.log");
    let log_len = || std::fs::metadata(&first_log).map_or(0, |m| m.len() as usize);
    // What agent 3 logged from byte `from` on ("" while it cannot be read).
    let logged_since = |from: usize| {
        std::fs::read_to_string(&first_log)
            .ok()
            .and_then(|t| t.get(from..).map(str::to_owned))
            .unwrap_or_default()
    };
    let before = log_len();
    let cmd_key = format!("{ns}/robot/3/cmd");
    session.put(&cmd_key, "not a command").await.expect("put");
    lab.wait_while_running("the first agent's warning", Duration::from_secs(10), || {
        logged_since(before).contains(warning)
    });
    assert!(
        lab.child("agent-3").try_wait().expect("wait").is_none(),
        "the first agent for robot 3 stopped on another process's put"
    );
    // A put within 5 s of that warning is not said then, but counted: the next
    // warning, for a put after the 5 s, says both, and the agent's last word
    // counts all three. (The wait is the agent's own 5 s between warnings, which
    // began before the test saw the first one; the puts of one session on one key
    // arrive in order, so the third one's warning comes after the second put was
    // heard.)
    session
        .put(&cmd_key, "not a command either")
        .await
        .expect("put");
    tokio::time::sleep(Duration::from_millis(5100)).await;
    let before_third = log_len();
    session.put(&cmd_key, "nor this").await.expect("put");
    lab.wait_while_running(
        "the warning of the third put",
        Duration::from_secs(10),
        || logged_since(before_third).contains(warning),
    );
    assert!(
        logged_since(before_third).contains("puts_since_last_said=2"),
        "the warning after 5 s does not count the put made within them: {}",
        lab.log_tail("agent-3.err", 5)
    );
    socioform_tests::signal(lab.child("agent-3").id(), "TERM");
    let status = socioform_tests::wait_exit(
        lab.child("agent-3"),
        "agent 3 (SIGTERM)",
        Duration::from_secs(20),
    );
    assert!(status.success(), "agent 3 exited with {status}");
    let last_word =
        "another process put on robot 3's command key while this agent hosted it: 3 puts in all";
    assert!(
        logged_since(before).contains(last_word),
        "agent 3 stopped without counting the three foreign puts: {}",
        lab.log_tail("agent-3.err", 10)
    );
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
}

/// Runs `lab up` on the paper scenario at time scale 4 with `extra` flags; its
/// output directory, once the run has succeeded and met the paper acceptance.
fn lab_up_paper(tag: &str, extra: &[&str]) -> std::path::PathBuf {
    let out = lab_up_paper_at(tag, "4", extra);
    let report = read_report(&out);
    assert_paper_acceptance(&report);
    // Every agent answered the gathering instant before sim-world's wait ran out:
    // a lab that starts only because the wait ended (its robots still waiting or
    // blind) can meet the acceptance all the same, a minute late.
    let log = std::fs::read_to_string(out.join("lab.log")).expect("lab.log");
    assert!(
        log.lines()
            .any(|l| l.starts_with("sim-world ")
                && l.contains("every agent is ready; the clock starts")),
        "sim-world started without every agent ready: see {}",
        out.join("lab.log").display()
    );
    out
}

fn read_report(out: &std::path::Path) -> serde_json::Value {
    let text = std::fs::read_to_string(out.join("report.json")).expect("report");
    let report: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert_eq!(report["mode"], "live");
    report
}

/// Runs `lab up` on the paper scenario at time scale `k` with `extra` flags; its
/// output directory, once lab has succeeded.
fn lab_up_paper_at(tag: &str, k: &str, extra: &[&str]) -> std::path::PathBuf {
    let out = scratch(tag);
    let status = std::process::Command::new(binary("lab"))
        .args(["up", "--time-scale", k])
        .args(extra)
        .arg("--scenario")
        .arg(workspace().join("deploy/scenarios/paper-fig10.toml"))
        .arg("--out")
        .arg(&out)
        .stdout(socioform_tests::log(&out, "lab-stdout"))
        .status()
        .expect("run lab");
    assert!(
        status.success(),
        "lab up failed: {status}; see {}",
        out.display()
    );
    out
}

/// The report's `pace`: (steps, steps that waited past their pace, robot-steps
/// walked on a late command).
fn pace(report: &serde_json::Value) -> (u64, u64, u64) {
    let p = &report["pace"];
    let n = |k: &str| p[k].as_u64().unwrap_or_else(|| panic!("no pace.{k}: {p}"));
    (n("steps"), n("steps_waited_past_pace"), n("late_commands"))
}

/// A lab asked for a time scale it cannot keep (1000×: a step's pace, 0.1 ms, is
/// shorter than any answer over Zenoh takes) slows the clock to wait for the
/// answers, as a run at real time gets them, instead of walking its robots on
/// older commands: (nearly) no robot-step walks a late command, and the run meets
/// the paper acceptance. With `--answer-wait 0` the same lab keeps the pace and
/// most robot-steps walk a late command (or none): what the wait is there for.
#[test]
fn a_lab_too_slow_for_its_time_scale_slows_the_clock_instead_of_acting_late() {
    let out = lab_up_paper_at("lab-up-1000x", "1000", &["--localization", "truth"]);
    let report = read_report(&out);
    assert_paper_acceptance(&report);
    let (steps, waited, late_waiting) = pace(&report);
    println!("waiting: {}", report["pace"]);
    let robot_steps = 4 * steps;
    assert!(steps >= 700, "{steps} steps");
    assert!(waited > 0, "no step waited: {}", report["pace"]);
    // A command answers its instant unless it took longer than one real-time step
    // (0.1 s wall): a pause of the machine, not the lab. One in a hundred allowed.
    assert!(
        late_waiting * 100 <= robot_steps,
        "{late_waiting} of {robot_steps} robot-steps on a late command: {}",
        report["pace"]
    );

    let out = lab_up_paper_at(
        "lab-up-1000x-no-wait",
        "1000",
        &["--localization", "truth", "--answer-wait", "0"],
    );
    let report = read_report(&out);
    let (steps, waited, late) = pace(&report);
    println!("not waiting: {}", report["pace"]);
    assert_eq!(waited, 0, "{}", report["pace"]);
    // Measured here: 2768 of 3020. A quarter, and ten times as many as with the
    // wait, is what says the wait did it.
    assert!(
        late * 4 >= 4 * steps && late > 10 * late_waiting,
        "only {late} of {} robot-steps on a late command at 1000× without the wait \
         ({late_waiting} with it): {}",
        4 * steps,
        report["pace"]
    );
}

/// `lab up --robots-per-agent 2` hosts the four robots in two agent processes
/// (`agent --ids 1-2` and `3-4`), and the run still meets the paper acceptance.
#[test]
fn lab_up_with_two_robots_per_agent_process_meets_the_paper_acceptance() {
    let out = lab_up_paper(
        "lab-up-grouped",
        &["--robots-per-agent", "2", "--localization", "truth"],
    );
    // lab's own lines (on its standard error) are in lab.log, beside everyone's.
    let log = std::fs::read_to_string(out.join("lab.log")).expect("lab.log");
    assert!(
        log.lines()
            .any(|l| l.starts_with("lab ") && l.contains("starting 4 processes")),
        "lab did not say it starts 4 processes: see {}",
        out.join("lab.log").display()
    );
    for name in ["agent-1-2", "agent-3-4"] {
        assert!(
            log.lines().any(|l| l.starts_with(&format!("{name} "))),
            "no output of {name} in {}",
            out.join("lab.log").display()
        );
    }
    assert!(
        !log.lines().any(|l| l.starts_with("agent-1 ")),
        "a process of its own for robot 1"
    );
    // Every output lab names is there, the recording and the time series too.
    let outputs = log
        .lines()
        .find(|l| l.starts_with("lab ") && l.contains("outputs in"))
        .unwrap_or_else(|| panic!("no outputs line in {}", out.join("lab.log").display()));
    assert!(
        outputs.ends_with("timeseries.png, recording.mcap, lab.log"),
        "{outputs}"
    );
    for f in ["timeseries.png", "recording.mcap"] {
        assert!(out.join(f).is_file(), "no {f} in {}", out.display());
    }
}

/// `lab up` runs the paper scenario as separate processes at time scale 4: it meets
/// the paper acceptance, and its trajectories stay within 0.15 m of the in-process
/// run's at every sample.
#[test]
fn lab_up_paper_meets_the_acceptance_and_follows_the_in_process_run() {
    let out = lab_up_paper("lab-up", &[]);

    let live = read_trajectories(&out.join("trajectories.csv"));
    let reference = run(scenario("paper-fig10"));
    let mut compared = 0;
    let mut worst: (f64, i64, u32) = (0.0, 0, 0);
    for (k, samples) in reference.samples.iter().enumerate() {
        let id = reference.world.robots[k].id;
        for (t, pose) in samples {
            let key = ((t * 1e4).round() as i64, id);
            let Some(&(x, y)) = live.get(&key) else {
                continue;
            };
            let d = ((x - pose.x).powi(2) + (y - pose.y).powi(2)).sqrt();
            compared += 1;
            if d > worst.0 {
                worst = (d, key.0, id);
            }
        }
    }
    let expected: usize = reference.samples.iter().map(Vec::len).sum();
    println!(
        "compared {compared} samples of {expected}; largest gap {:.4} m (R{} at t = {:.1} s)",
        worst.0,
        worst.2,
        worst.1 as f64 / 1e4
    );
    assert!(
        compared as f64 >= 0.95 * expected as f64,
        "only {compared} of {expected} samples in common"
    );
    assert!(
        worst.0 <= 0.15,
        "live run {:.3} m off the in-process run (R{} at t = {:.1} s)",
        worst.0,
        worst.2,
        worst.1 as f64 / 1e4
    );
}
