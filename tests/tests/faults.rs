//! The fault suite (issue 5, SPEC §5): each test is a live run of the real
//! binaries (client/router mode, `socioform-router` in the middle) with one fault
//! injected on the simulation clock, and asserts on what was measured:
//!
//! - no two robot centres ever under 0.40 m (sim-world's ground truth);
//! - the faulty robot stops or degrades as SPEC §5 says, within the configured
//!   timeout (plus [`SLACK`]);
//! - the other robots keep going while it does;
//! - after the fault ends, the final formation RMS is ≤ 0.05 m and every goal is
//!   reached.
//!
//! Each prints one line `FAULT <name>: min_separation_m=… reaction_s=… recovery_s=…`
//! (`cargo nextest run -p socioform-tests --test faults --no-capture | grep FAULT`).
//! Reaction: simulated seconds from the fault's start to the reaction named in the
//! line. Recovery: simulated seconds from the fault's end until the faulty robots
//! are back in mode "tracking" and the formation RMS is ≤ 0.05 m again.

use std::collections::BTreeMap;
use std::time::Duration;

use socioform_tests::fault_lab::{FaultLab, Observer, Options, CONFIGURED};
use socioform_tests::read_trajectories;
use socioform_wire::{encode, Adjacency, SCHEMA};

/// What a reaction may take beyond its configured timeout (simulated s): one
/// control period (0.1 s), one agent watchdog tick (0.1 wall s = 0.2 s at time
/// scale 2), and the observer's view of the clock lagging the simulator's by a
/// step or two on a loaded machine.
const SLACK: f64 = 0.5;

/// When each fault starts (simulated s): R1 is past the obstacle, R4 not yet met.
const FAULT_AT: f64 = 15.0;

/// Wall deadline of a run.
const RUN_LIMIT: Duration = Duration::from_secs(420);

/// Wall deadline to reach an instant of the simulation clock.
const CLOCK_LIMIT: Duration = Duration::from_secs(240);

/// Ground truth of the run from `trajectories.csv`: by robot, (t, x, y) in order.
fn tracks(lab: &FaultLab) -> BTreeMap<u32, Vec<(f64, f64, f64)>> {
    let mut out: BTreeMap<u32, Vec<(f64, f64, f64)>> = BTreeMap::new();
    for ((t, id), (x, y)) in read_trajectories(&lab.out.join("trajectories.csv")) {
        out.entry(id).or_default().push((t as f64 / 1e4, x, y));
    }
    out
}

/// The first sample time ≥ `from` at which robot `id` did not move since the
/// sample before.
fn stopped_at(tr: &BTreeMap<u32, Vec<(f64, f64, f64)>>, id: u32, from: f64) -> Option<f64> {
    tr.get(&id)?
        .windows(2)
        .find(|w| w[1].0 >= from && (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2) < 1e-9)
        .map(|w| w[0].0)
}

/// How far robot `id` walked (path length) between `a` and `b`.
fn walked(tr: &BTreeMap<u32, Vec<(f64, f64, f64)>>, id: u32, a: f64, b: f64) -> f64 {
    tr.get(&id).map_or(0.0, |v| {
        v.windows(2)
            .filter(|w| w[0].0 >= a && w[1].0 <= b)
            .map(|w| (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2))
            .sum()
    })
}

/// The report's checks after the fault: separation, final formation RMS, goals.
/// Returns (minimum separation, formation RMS series).
fn check_report(report: &serde_json::Value, name: &str) -> (f64, Vec<(f64, f64)>) {
    let min = report
        .pointer("/min_robot_distance/value_m")
        .and_then(|v| v.as_f64())
        .unwrap_or_else(|| panic!("{name}: report has no minimum distance"));
    assert!(min >= 0.40, "{name}: robot centres came {min:.3} m apart");
    let overlaps = report
        .pointer("/body_overlaps/total")
        .and_then(|v| v.as_f64());
    assert_eq!(overlaps, Some(0.0), "{name}: body overlaps");
    let group = report["groups"]
        .as_array()
        .and_then(|g| g.iter().find(|g| g["name"] == "formation"))
        .unwrap_or_else(|| panic!("{name}: no formation group"));
    let rms = group["formation_rms_final_m"].as_f64().unwrap_or(f64::MAX);
    assert!(rms <= 0.05, "{name}: final formation RMS {rms:.3} m");
    let robots = report["robots"]
        .as_array()
        .unwrap_or_else(|| panic!("{name}: no robots"));
    for r in robots {
        assert_eq!(
            r["reached"], true,
            "{name}: robot {} did not reach its goal ({} m off)",
            r["id"], r["final_goal_distance_m"]
        );
    }
    let series = group["formation_rms_series"]
        .as_array()
        .map(|s| {
            s.iter()
                .filter_map(|p| Some((p[0].as_f64()?, p[1].as_f64()?)))
                .collect()
        })
        .unwrap_or_default();
    (min, series)
}

/// Recovery time after `end`: the faulty robots back in "tracking" and the
/// formation RMS ≤ 0.05 m.
fn recovery(obs: &Observer, series: &[(f64, f64)], faulty: &[u32], end: f64, name: &str) -> f64 {
    let mut back = end;
    for &id in faulty {
        let t = obs
            .state_at(id, end, |s| s.mode == "tracking")
            .unwrap_or_else(|| panic!("{name}: robot {id} never tracked again after {end:.1} s"));
        back = back.max(t);
    }
    let t = series
        .iter()
        .find(|(t, rms)| *t >= back && *rms <= 0.05)
        .map(|p| p.0)
        .unwrap_or_else(|| panic!("{name}: the formation never came back within 0.05 m"));
    t - end
}

fn line(name: &str, min: f64, reaction: Option<f64>, what: &str, recovery: Option<f64>) {
    let r = reaction.map_or("none".into(), |r| format!("{r:.2}"));
    let rec = recovery.map_or("none".into(), |r| format!("{r:.2}"));
    println!("FAULT {name}: min_separation_m={min:.3} reaction_s={r} recovery_s={rec} ({what})");
}

/// Asserts that `id` stopped within `limit` of `t0` and stayed still until `t1`;
/// returns the reaction time.
fn assert_stopped(
    tr: &BTreeMap<u32, Vec<(f64, f64, f64)>>,
    id: u32,
    t0: f64,
    t1: f64,
    limit: f64,
    name: &str,
) -> f64 {
    let at = stopped_at(tr, id, t0)
        .unwrap_or_else(|| panic!("{name}: robot {id} never stopped after {t0:.1} s"));
    let reaction = at - t0;
    assert!(
        reaction <= limit,
        "{name}: robot {id} stopped {reaction:.2} s after the fault (limit {limit:.2} s)"
    );
    let drift = walked(tr, id, at, t1 - 0.2);
    assert!(
        drift < 0.01,
        "{name}: robot {id} walked {drift:.3} m while cut off"
    );
    reaction
}

/// Asserts that `ids` kept walking between `a` and `b`.
fn assert_keep_going(
    tr: &BTreeMap<u32, Vec<(f64, f64, f64)>>,
    ids: &[u32],
    a: f64,
    b: f64,
    name: &str,
) {
    for &id in ids {
        let d = walked(tr, id, a, b);
        // Their references walk at 0.1 m/s; a fifth of that is "kept going".
        assert!(
            d >= 0.02 * (b - a),
            "{name}: robot {id} walked only {d:.3} m in {:.1} s",
            b - a
        );
    }
}

/// Asserts that robots 1 and 3 dropped robot 2 from their consensus sum (mode
/// "degraded") within the neighbour timeout; returns the later reaction.
fn assert_neighbours_degrade(obs: &Observer, t0: f64, name: &str) -> f64 {
    let mut worst: f64 = 0.0;
    for id in [1, 3] {
        let at = obs
            .state_at(id, t0, |s| s.mode == "degraded" && !s.heard.contains(&2))
            .unwrap_or_else(|| panic!("{name}: robot {id} never dropped robot 2 from its sum"));
        let r = at - t0;
        assert!(
            r <= CONFIGURED.neighbour + SLACK,
            "{name}: robot {id} dropped robot 2 {r:.2} s after the fault (timeout {} s)",
            CONFIGURED.neighbour
        );
        worst = worst.max(r);
    }
    worst
}

/// Faults 1–3: robot 2 cut off from the lab for 5 s by `begin`, back by `end`.
async fn cut_off_robot_2(
    name: &str,
    proxied: bool,
    begin: impl FnOnce(&mut FaultLab),
    end: impl FnOnce(&mut FaultLab),
) {
    let mut o = Options::paper(name);
    o.proxied = proxied.then_some(2);
    let mut lab = FaultLab::start(&o);
    let obs = Observer::start(&lab).await;
    obs.until_clock(FAULT_AT, CLOCK_LIMIT).await;
    if proxied {
        assert!(lab.proxy().accepted() >= 1, "agent 2 never used the proxy");
    }
    let t0 = obs.clock();
    begin(&mut lab);
    let t1 = obs.until_clock(t0 + 5.0, CLOCK_LIMIT).await;
    end(&mut lab);
    let report = lab.wait_report(RUN_LIMIT).await;
    let tr = tracks(&lab);
    let (min, series) = check_report(&report, name);
    let stop = assert_stopped(&tr, 2, t0, t1, CONFIGURED.cmd_timeout + SLACK, name);
    let degrade = assert_neighbours_degrade(&obs, t0, name);
    assert_keep_going(&tr, &[1, 3, 4], t0 + 1.0, t1, name);
    let rec = recovery(&obs, &series, &[1, 2, 3], t1, name);
    line(
        name,
        min,
        Some(stop),
        &format!("robot 2 stood; robots 1 and 3 degraded after {degrade:.2} s"),
        Some(rec),
    );
    obs.close().await;
}

/// 1. One agent's link cut for 5 s mid-run, then restored.
#[tokio::test(flavor = "multi_thread")]
async fn fault_1_an_agents_link_cut_for_5_s_stops_its_robot_and_the_group_recovers() {
    cut_off_robot_2(
        "link-cut",
        true,
        |lab| lab.proxy().cut(),
        |lab| lab.proxy().restore(),
    )
    .await;
}

/// 1b. The same link blackholed for 5 s (open but silent, as a hung switch): Zenoh
/// notices only after its lease, the simulator's command timeout stops the robot
/// first.
#[tokio::test(flavor = "multi_thread")]
async fn fault_1b_an_agents_link_blackholed_for_5_s_stops_its_robot_and_the_group_recovers() {
    cut_off_robot_2(
        "link-blackhole",
        true,
        |lab| lab.proxy().blackhole(),
        |lab| lab.proxy().restore(),
    )
    .await;
}

/// 2. One agent killed with SIGKILL mid-run, restarted 5 s later.
#[tokio::test(flavor = "multi_thread")]
async fn fault_2_a_killed_agent_stops_its_robot_and_rejoins_when_restarted() {
    cut_off_robot_2(
        "sigkill",
        false,
        |lab| lab.agent(2).kill(),
        |lab| lab.agent(2).restart(),
    )
    .await;
}

/// 3. One agent stopped with SIGSTOP for 5 s (a hung process), then resumed.
#[tokio::test(flavor = "multi_thread")]
async fn fault_3_a_hung_agent_stops_its_robot_and_recovers_when_resumed() {
    cut_off_robot_2(
        "sigstop",
        false,
        |lab| lab.agent(2).stop(),
        |lab| lab.agent(2).resume(),
    )
    .await;
}

/// 4. The localization source silent for 3 s: every robot goes blind and stands.
#[tokio::test(flavor = "multi_thread")]
async fn fault_4_silent_localization_blinds_and_stops_every_robot_until_it_returns() {
    let name = "localization-silent";
    let mut o = Options::paper(name);
    o.sim_args = vec!["--pose-outage".into(), format!("{FAULT_AT}+3")];
    let mut lab = FaultLab::start(&o);
    let obs = Observer::start(&lab).await;
    let (t0, t1) = (FAULT_AT, FAULT_AT + 3.0);
    obs.until_clock(t1 + 1.0, CLOCK_LIMIT).await;
    let report = lab.wait_report(RUN_LIMIT).await;
    let tr = tracks(&lab);
    let (min, series) = check_report(&report, name);
    let mut blind: f64 = 0.0;
    let mut stop: f64 = 0.0;
    for id in 1..=4 {
        let at = obs
            .state_at(id, t0, |s| s.mode == "blind")
            .unwrap_or_else(|| panic!("{name}: robot {id} never went blind"));
        let r = at - t0;
        assert!(
            r <= CONFIGURED.own_pose + SLACK,
            "{name}: robot {id} went blind {r:.2} s after the poses stopped (timeout {} s)",
            CONFIGURED.own_pose
        );
        blind = blind.max(r);
        stop = stop.max(assert_stopped(
            &tr,
            id,
            t0,
            t1,
            CONFIGURED.own_pose + SLACK,
            name,
        ));
    }
    let rec = recovery(&obs, &series, &[1, 2, 3, 4], t1, name);
    line(
        name,
        min,
        Some(blind),
        &format!("every robot blind; all stood within {stop:.2} s"),
        Some(rec),
    );
    obs.close().await;
}

/// 5. virtual-center killed for 5 s, restarted: every robot holds its last
/// reference still.
#[tokio::test(flavor = "multi_thread")]
async fn fault_5_a_killed_virtual_center_makes_every_robot_hold_until_it_returns() {
    let name = "virtual-center-killed";
    let mut lab = FaultLab::start(&Options::paper(name));
    let obs = Observer::start(&lab).await;
    obs.until_clock(FAULT_AT, CLOCK_LIMIT).await;
    let t0 = obs.clock();
    lab.vc.kill();
    let t1 = obs.until_clock(t0 + 5.0, CLOCK_LIMIT).await;
    lab.vc.restart();
    let report = lab.wait_report(RUN_LIMIT).await;
    let (min, series) = check_report(&report, name);
    let mut hold: f64 = 0.0;
    for id in 1..=4 {
        let at = obs
            .state_at(id, t0, |s| s.mode == "holding")
            .unwrap_or_else(|| panic!("{name}: robot {id} never held its reference"));
        let r = at - t0;
        assert!(
            r <= CONFIGURED.reference + SLACK,
            "{name}: robot {id} held {r:.2} s after virtual-center died (timeout {} s)",
            CONFIGURED.reference
        );
        hold = hold.max(r);
    }
    let rec = recovery(&obs, &series, &[1, 2, 3, 4], t1, name);
    line(name, min, Some(hold), "every robot holding", Some(rec));
    obs.close().await;
}

/// 6. 200 ms delay with ±50 ms jitter on one agent's link for the whole run, at
/// time scale 1 (the delay is wall time): under every timeout, so robot 2 keeps
/// tracking and its neighbours keep hearing it.
#[tokio::test(flavor = "multi_thread")]
async fn fault_6_a_delayed_jittery_link_keeps_the_robot_tracking() {
    let name = "delay-200ms-jitter";
    let mut o = Options::paper(name);
    o.proxied = Some(2);
    o.time_scale = 1.0;
    let mut lab = FaultLab::start(&o);
    lab.proxy()
        .delay(Duration::from_millis(200), Duration::from_millis(50));
    let obs = Observer::start(&lab).await;
    obs.until_clock(1.0, CLOCK_LIMIT).await;
    let report = lab.wait_report(RUN_LIMIT).await;
    assert!(lab.proxy().accepted() >= 1, "agent 2 never used the proxy");
    let tr = tracks(&lab);
    let (min, series) = check_report(&report, name);
    let end = report["simulated_s"].as_f64().unwrap_or(0.0);
    for id in 1..=3 {
        let bad = obs.state_at(id, 1.0, |s| s.mode != "tracking" && s.t < end - 1.0);
        assert!(
            bad.is_none(),
            "{name}: robot {id} left tracking at {bad:?} s under a delay below every timeout"
        );
    }
    assert_keep_going(&tr, &[1, 2, 3, 4], 5.0, 40.0, name);
    // The delay is really there: robot 2's state answers a pose that crossed the
    // proxy and crosses it again, so it reaches the observer about 0.4 s later
    // than robot 1's does (time scale 1: simulated s are wall s).
    let lag = |id: u32| {
        let g = obs.record.lock().expect("record");
        let v: Vec<f64> = g
            .states
            .iter()
            .filter(|s| s.id == id && s.t > 5.0 && s.t < end - 5.0)
            .map(|s| s.at - s.t)
            .collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    let (lag1, lag2) = (lag(1), lag(2));
    assert!(
        lag2 >= lag1 + 0.25,
        "{name}: robot 2's states arrive {lag2:.2} s late, robot 1's {lag1:.2} s: no delay applied?"
    );
    let formed = recovery(&obs, &series, &[2], 1.0, name);
    line(
        name,
        min,
        None,
        &format!(
            "none needed: the delay is under every timeout, robot 2 kept tracking; \
             its states {:.2} s late against robot 1's {:.2} s; \
             the fault lasts the run, formation within 0.05 m from {formed:.1} s",
            lag2, lag1
        ),
        None,
    );
    obs.close().await;
}

/// Publishes a run-time adjacency of the paper's robots.
async fn publish_adjacency(obs: &Observer, ns: &str, stamp: f64, a: [[f64; 4]; 4]) {
    let m = Adjacency {
        schema: SCHEMA,
        stamp,
        ids: vec![1, 2, 3, 4],
        adjacency: a.iter().map(|r| r.to_vec()).collect(),
    };
    obs.session
        .put(format!("{ns}/config/adjacency"), encode(&m))
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .await
        .unwrap_or_else(|e| panic!("put adjacency: {e}"));
}

/// 7. The link between robots 1 and 2 dropped by a run-time adjacency change (the
/// graph stays connected through robot 3), then robot 2 split off entirely, then
/// the paper's graph restored.
#[tokio::test(flavor = "multi_thread")]
async fn fault_7_a_run_time_adjacency_change_drops_then_splits_then_restores_the_graph() {
    let name = "adjacency-change";
    let mut lab = FaultLab::start(&Options::paper(name));
    let ns = lab.namespace.clone();
    let obs = Observer::start(&lab).await;
    obs.until_clock(FAULT_AT, CLOCK_LIMIT).await;
    let t0 = obs.clock();
    publish_adjacency(
        &obs,
        &ns,
        t0,
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0, 0.0],
            [0.0; 4],
        ],
    )
    .await;
    let ts = obs.until_clock(t0 + 5.0, CLOCK_LIMIT).await;
    publish_adjacency(
        &obs,
        &ns,
        ts,
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0; 4],
            [1.0, 0.0, 0.0, 0.0],
            [0.0; 4],
        ],
    )
    .await;
    let t1 = obs.until_clock(ts + 5.0, CLOCK_LIMIT).await;
    publish_adjacency(
        &obs,
        &ns,
        t1,
        [
            [0.0, 1.0, 1.0, 0.0],
            [1.0, 0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0, 0.0],
            [0.0; 4],
        ],
    )
    .await;
    let report = lab.wait_report(RUN_LIMIT).await;
    let tr = tracks(&lab);
    let (min, series) = check_report(&report, name);
    let took = |id: u32, from: f64, heard: &[u32], what: &str| {
        let at = obs
            .state_at(id, from, |s| s.heard == heard && s.mode == "tracking")
            .unwrap_or_else(|| panic!("{name}: robot {id} never heard exactly {heard:?} ({what})"));
        let r = at - from;
        assert!(
            r <= SLACK,
            "{name}: robot {id} took the new graph {r:.2} s after it was published ({what})"
        );
        r
    };
    let mut react: f64 = 0.0;
    react = react.max(took(1, t0, &[3], "1–2 dropped"));
    react = react.max(took(2, t0, &[3], "1–2 dropped"));
    react = react.max(took(2, ts, &[], "robot 2 split off"));
    react = react.max(took(3, ts, &[1], "robot 2 split off"));
    assert_keep_going(&tr, &[1, 2, 3, 4], t0, t1, name);
    let mut rec: f64 = 0.0;
    for id in [1, 2, 3] {
        let all: Vec<u32> = [1, 2, 3].into_iter().filter(|&k| k != id).collect();
        let at = obs
            .state_at(id, t1, |s| s.heard == all)
            .unwrap_or_else(|| panic!("{name}: robot {id} never heard its restored neighbours"));
        rec = rec.max(at - t1);
    }
    let rec = rec.max(recovery(&obs, &series, &[1, 2, 3], t1, name));
    line(
        name,
        min,
        Some(react),
        "each robot took the new graph (no robot degraded: the graph, not a link, changed)",
        Some(rec),
    );
    obs.close().await;
}

/// 8. The router restarted mid-run (every process a client of it): every robot
/// stands while it is gone, and the lab resumes by itself when it is back.
#[tokio::test(flavor = "multi_thread")]
async fn fault_8_a_restarted_router_stops_every_robot_and_the_lab_resumes() {
    let name = "router-restart";
    let o = Options::paper(name);
    let mut lab = FaultLab::start(&o);
    let obs = Observer::start(&lab).await;
    obs.until_clock(FAULT_AT, CLOCK_LIMIT).await;
    let t0 = obs.clock();
    lab.router.kill();
    // No clock is heard while the router is gone: the outage is timed on the wall
    // clock, 5 simulated seconds at the lab's time scale.
    tokio::time::sleep(Duration::from_secs_f64(5.0 / o.time_scale)).await;
    lab.router.restart();
    obs.until("the clock heard again", CLOCK_LIMIT, |r| r.clock > t0 + 5.0)
        .await;
    let report = lab.wait_report(RUN_LIMIT).await;
    let tr = tracks(&lab);
    let (min, series) = check_report(&report, name);
    // The simulator ran on alone: when the router came back is when commands came
    // back, the first sample after t0 + 1 at which robot 1 walked again.
    let t1 = tr
        .get(&1)
        .and_then(|v| {
            v.windows(2)
                .find(|w| w[0].0 >= t0 + 1.0 && (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2) > 1e-9)
                .map(|w| w[0].0)
        })
        .unwrap_or_else(|| panic!("{name}: robot 1 never walked again"));
    let mut stop: f64 = 0.0;
    for id in 1..=4 {
        stop = stop.max(assert_stopped(
            &tr,
            id,
            t0,
            t1,
            CONFIGURED.cmd_timeout + SLACK,
            name,
        ));
    }
    let rec = recovery(&obs, &series, &[1, 2, 3, 4], t1, name);
    line(
        name,
        min,
        Some(stop),
        &format!(
            "every robot stood; the router was gone for {:.1} s",
            t1 - t0
        ),
        Some(rec),
    );
    obs.close().await;
}
