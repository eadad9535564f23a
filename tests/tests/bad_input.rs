//! Bad input during a live run: a session of the test's own floods every key of
//! SPEC §4 with garbage while the real binaries run the paper scenario.

use std::collections::{BTreeMap, HashSet};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use socioform_tests::bad_input::{fingerprint, flood, keys, Flooded};
use socioform_tests::{assert_paper_acceptance, lock, scenario, LiveLab};
use socioform_wire::{decode, RobotState, StepCmd, Truth};

#[derive(Default)]
struct Seen {
    cmds: u64,
    bad_cmds: Vec<String>,
    truths: u64,
    last_truth: BTreeMap<u32, (f64, f64, f64)>,
    fastest: f64,
    bad_truths: Vec<String>,
    agent_dropped: BTreeMap<u32, u64>,
    undecodable_from_lab: Vec<String>,
}

/// Garbage on every key never crashes a process, never reaches a robot (every
/// command an agent sends is finite and within the walking limits; the robots'
/// truth never jumps or goes non-finite), every process counts what it dropped,
/// and the run still meets the paper acceptance.
#[tokio::test(flavor = "multi_thread")]
async fn garbage_on_every_key_crashes_nothing_and_reaches_no_robot() {
    let params = scenario("paper-fig10").params;
    let obstacles: Vec<u32> = scenario("paper-fig10")
        .obstacles
        .iter()
        .map(|o| o.id)
        .collect();
    let mut lab = LiveLab::start("paper-fig10", 2.0, &[1, 2, 3, 4], "bad-input");
    let ns = lab.namespace.clone();
    let session = lab.session().await;
    let sent: Arc<Mutex<HashSet<u64>>> = Arc::default();
    let seen: Arc<Mutex<Seen>> = Arc::default();

    // The fastest a robot can walk: the largest step over the shortest period the
    // walking guard lets through.
    let max_step = params
        .max_step_forward
        .max(params.max_step_backward)
        .hypot(params.max_step_side);
    let max_speed = max_step / 0.05;
    let within = move |c: &StepCmd| {
        let ok = |v: f64, lo: f64, hi: f64| v.is_finite() && v >= lo - 1e-9 && v <= hi + 1e-9;
        ok(c.step_x, -params.max_step_backward, params.max_step_forward)
            && ok(c.step_y, -params.max_step_side, params.max_step_side)
            && ok(c.step_theta, -params.max_step_turn, params.max_step_turn)
            && ok(c.period, 0.05, 5.0)
    };

    let (s2, seen2) = (sent.clone(), seen.clone());
    let _cmds = session
        .declare_subscriber(format!("{ns}/robot/*/cmd"))
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            if lock(&s2).contains(&fingerprint(&bytes)) {
                return;
            }
            let mut g = lock(&seen2);
            match decode::<StepCmd>(&bytes) {
                Ok(c) if within(&c) => g.cmds += 1,
                Ok(c) => g.bad_cmds.push(format!("{}: {c:?}", sample.key_expr())),
                Err(e) => g
                    .undecodable_from_lab
                    .push(format!("{}: {e}", sample.key_expr())),
            }
        })
        .await
        .expect("subscribe cmds");
    let (s2, seen2) = (sent.clone(), seen.clone());
    let _truth = session
        .declare_subscriber(format!("{ns}/sim/robot/*/truth"))
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            if lock(&s2).contains(&fingerprint(&bytes)) {
                return;
            }
            let mut g = lock(&seen2);
            match decode::<Truth>(&bytes) {
                Ok(m) => {
                    g.truths += 1;
                    if let Some(&(t0, x0, y0)) = g.last_truth.get(&m.id) {
                        let dt = m.stamp - t0;
                        let d = (m.x - x0).hypot(m.y - y0);
                        if dt > 0.0 {
                            g.fastest = g.fastest.max(d / dt);
                        }
                        if d > max_speed * dt.max(0.0) + 1e-6 {
                            g.bad_truths.push(format!(
                                "R{} moved {d:.3} m in {dt:.3} s at t = {}",
                                m.id, m.stamp
                            ));
                        }
                    }
                    g.last_truth.insert(m.id, (m.stamp, m.x, m.y));
                }
                Err(e) => g
                    .undecodable_from_lab
                    .push(format!("{}: {e}", sample.key_expr())),
            }
        })
        .await
        .expect("subscribe truth");
    let (s2, seen2) = (sent.clone(), seen.clone());
    let _states = session
        .declare_subscriber(format!("{ns}/robot/*/state"))
        .callback(move |sample| {
            let bytes = sample.payload().to_bytes();
            if lock(&s2).contains(&fingerprint(&bytes)) {
                return;
            }
            let mut g = lock(&seen2);
            match decode::<RobotState>(&bytes) {
                Ok(m) => {
                    let e = g.agent_dropped.entry(m.id).or_default();
                    *e = (*e).max(m.dropped);
                }
                Err(e) => g
                    .undecodable_from_lab
                    .push(format!("{}: {e}", sample.key_expr())),
            }
        })
        .await
        .expect("subscribe states");

    // Start the flood once the robots walk.
    let deadline = Instant::now() + Duration::from_secs(120);
    while lock(&seen).last_truth.values().all(|t| t.0 < 2.0) {
        assert!(
            Instant::now() < deadline,
            "the run did not start; see {}",
            lab.out.display()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let stop = Arc::new(AtomicBool::new(false));
    let stats = Arc::new(Flooded::default());
    let flooder = tokio::spawn(flood(
        session.clone(),
        keys(&ns, &[1, 2, 3, 4], &obstacles),
        sent.clone(),
        stop.clone(),
        stats.clone(),
        Duration::from_millis(300),
    ));
    let started = Instant::now();

    let mut lab = tokio::task::spawn_blocking(move || {
        let report = lab.wait_report(Duration::from_secs(600));
        (lab, report)
    })
    .await
    .expect("wait for the run");
    let report = lab.1.clone();
    stop.store(true, Ordering::Relaxed);
    let _ = flooder.await;
    let flood_s = started.elapsed().as_secs_f64();
    println!(
        "flooded {} payloads ({:.1} MB) in {flood_s:.0} s",
        stats.messages.load(Ordering::Relaxed),
        stats.bytes.load(Ordering::Relaxed) as f64 / 1e6
    );

    // Every other process is still alive, and stops cleanly when asked.
    let lab = &mut lab.0;
    for (name, child) in &mut lab.others {
        assert!(
            child.try_wait().expect("try_wait").is_none(),
            "{name} died under bad input; see {}",
            lab.out.display()
        );
        socioform_tests::signal(child.id(), "TERM");
    }
    for (name, child) in &mut lab.others {
        let status = socioform_tests::wait_exit(
            child,
            &format!("{name} (SIGTERM)"),
            Duration::from_secs(20),
        );
        assert!(status.success(), "{name} exited with {status}");
    }

    {
        let g = lock(&seen);
        println!(
            "{} agent commands checked, {} truth samples; fastest robot {:.3} m/s (bound {max_speed:.2})",
            g.cmds, g.truths, g.fastest
        );
        println!("agents' dropped counts: {:?}", g.agent_dropped);
        println!("sim-world dropped: {}", report["dropped"]);
        assert!(
            g.undecodable_from_lab.is_empty(),
            "the lab published payloads that do not decode: {:?}",
            &g.undecodable_from_lab[..g.undecodable_from_lab.len().min(5)]
        );
        assert!(
            g.bad_cmds.is_empty(),
            "commands out of the walking limits: {:?}",
            &g.bad_cmds[..g.bad_cmds.len().min(5)]
        );
        assert!(
            g.bad_truths.is_empty(),
            "truth jumped: {:?}",
            &g.bad_truths[..g.bad_truths.len().min(5)]
        );
        assert!(g.cmds > 100, "only {} agent commands seen", g.cmds);
        for id in 1..=4 {
            assert!(
                g.agent_dropped.get(&id).copied().unwrap_or(0) > 0,
                "agent {id} reports no drops: {:?}",
                g.agent_dropped
            );
        }

        // sim-world's report names what it dropped, by key group and cause. (JSON has
        // no NaN: `NaN`, `1e999` and `null` where a number belongs are `malformed`.)
        let cmd = &report["dropped"]["by_key"]["robot/*/cmd"];
        for cause in [
            "malformed",
            "wrong-schema",
            "out-of-range",
            "too-large",
            "unknown-id",
            "future-stamp",
            "stale",
        ] {
            assert!(
                cmd[cause].as_u64().unwrap_or(0) > 0,
                "sim-world counted no {cause} command: {}",
                report["dropped"]
            );
        }
        assert!(report["dropped"]["by_key"]["robot/*/state"].is_object());
        // The command batches: refused whole, or their entries of unknown robots.
        let batch = &report["dropped"]["by_key"]["agent/*/cmds"];
        for cause in ["malformed", "wrong-schema", "too-large", "unknown-id"] {
            assert!(
                batch[cause].as_u64().unwrap_or(0) > 0,
                "sim-world counted no {cause} command batch: {}",
                report["dropped"]
            );
        }
        // The agents and virtual-center log their summaries on exit.
        for name in ["agent-1", "agent-2", "agent-3", "agent-4", "virtual-center"] {
            let log = std::fs::read_to_string(lab.out.join(format!("{name}.err.log")))
                .unwrap_or_else(|e| panic!("{name}'s log: {e}"));
            let summary = log
                .lines()
                .find(|l| l.contains("stopping") && l.contains("dropped"))
                .unwrap_or_else(|| panic!("{name} logged no drop summary"));
            assert!(
                summary.contains("/malformed") || summary.contains("/out-of-sequence"),
                "{name}'s summary names no cause: {summary}"
            );
            if name.starts_with("agent") {
                assert!(
                    summary.contains("pose-batch/unknown-id")
                        && summary.contains("pose-batch/malformed"),
                    "{name} counted no bad pose batch: {summary}"
                );
            }
        }
        assert_paper_acceptance(&report);
    }
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
}
