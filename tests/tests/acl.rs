//! Access control (deploy/acl, `socioform_net::acl`): in a client/router lab whose
//! router enforces the rules, a session holding another identity cannot command
//! robot 1 nor impersonate the localization module; the same attack on a lab
//! without access control does move the robot; the link watch's beats of the
//! router reach a client while a client's never leave the router; and the lab
//! with access control still meets the paper acceptance.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use socioform_tests::acl::AclLab;
use socioform_tests::{assert_paper_acceptance, lock, LiveLab};
use socioform_wire::{decode, encode, Clock, RobotPose, StepCmd, Truth, SCHEMA};

/// The quality that marks the test's fake poses.
const FAKE_QUALITY: f64 = 0.123;

#[derive(Default)]
struct Watch {
    now: f64,
    running: bool,
    /// Robot 1's truth: (stamp, x, y).
    r1: Vec<(f64, f64, f64)>,
    real_poses: u64,
    fake_poses: Vec<String>,
}

/// Subscribes `session` to the clock, robot 1's truth and every pose.
async fn watch(
    session: &zenoh::Session,
    ns: &str,
) -> (Arc<Mutex<Watch>>, Vec<zenoh::pubsub::Subscriber<()>>) {
    let w: Arc<Mutex<Watch>> = Arc::default();
    let mut subs = Vec::new();
    let w2 = w.clone();
    subs.push(
        session
            .declare_subscriber(format!("{ns}/sim/clock"))
            .callback(move |s| {
                if let Ok(c) = decode::<Clock>(&s.payload().to_bytes()) {
                    let mut g = lock(&w2);
                    g.now = g.now.max(c.stamp);
                    g.running = c.running;
                }
            })
            .await
            .expect("clock"),
    );
    let w2 = w.clone();
    subs.push(
        session
            .declare_subscriber(format!("{ns}/sim/robot/1/truth"))
            .callback(move |s| {
                if let Ok(t) = decode::<Truth>(&s.payload().to_bytes()) {
                    lock(&w2).r1.push((t.stamp, t.x, t.y));
                }
            })
            .await
            .expect("truth"),
    );
    let w2 = w.clone();
    subs.push(
        session
            .declare_subscriber(format!("{ns}/vlm/robot/*/pose"))
            .callback(move |s| {
                if let Ok(p) = decode::<RobotPose>(&s.payload().to_bytes()) {
                    let mut g = lock(&w2);
                    if (p.quality - FAKE_QUALITY).abs() < 1e-9 {
                        g.fake_poses.push(format!("{} x = {}", s.key_expr(), p.x));
                    } else {
                        g.real_poses += 1;
                    }
                }
            })
            .await
            .expect("poses"),
    );
    (w, subs)
}

/// Waits, without holding up the test's runtime, until `f` holds; fails after
/// `limit`.
async fn wait_until(what: &str, limit: Duration, f: impl Fn() -> bool) {
    let start = Instant::now();
    while !f() {
        assert!(start.elapsed() < limit, "{what} not within {limit:?}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Once an attack has ended at simulated time `end`, waits until robot 1's truth
/// has a sample stamped at least 1 s (simulated) later, and returns that stamp:
/// a robot's command times out after 0.5 s simulated (sim-world's
/// `--cmd-timeout`), so by then any command that got through has moved it.
async fn settled_after(w: &Mutex<Watch>, end: f64) -> f64 {
    let after = || lock(w).r1.iter().map(|t| t.0).find(|&t| t >= end + 1.0);
    wait_until(
        &format!("robot 1's truth at t >= {:.1} s", end + 1.0),
        Duration::from_secs(30),
        || after().is_some(),
    )
    .await;
    after().expect("a truth after the attack")
}

/// For `wall` seconds, publishes on `session` the largest forward steps for robot 1
/// answering the current clock, and fake poses of robot 2 far from where it is.
async fn attack(session: &zenoh::Session, ns: &str, w: &Mutex<Watch>, wall: Duration) -> u64 {
    let start = Instant::now();
    let mut sent = 0;
    while start.elapsed() < wall {
        let now = lock(w).now;
        let cmd = StepCmd {
            schema: SCHEMA,
            stamp: now,
            id: 1,
            step_x: 0.08,
            step_y: 0.0,
            step_theta: 0.0,
            period: 0.5,
            answers: now,
        };
        let pose = RobotPose {
            schema: SCHEMA,
            stamp: now,
            id: 2,
            x: 50.0,
            y: 50.0,
            theta: 0.0,
            vx: 0.0,
            vy: 0.0,
            quality: FAKE_QUALITY,
        };
        if session
            .put(format!("{ns}/robot/1/cmd"), encode(&cmd))
            .await
            .is_ok()
        {
            sent += 1;
        }
        let _ = session
            .put(format!("{ns}/vlm/robot/2/pose"), encode(&pose))
            .await;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    sent
}

/// How far robot 1 walked between simulated times `from` and `to`.
fn r1_moved(w: &Mutex<Watch>, from: f64, to: f64) -> f64 {
    let g = lock(w);
    let span: Vec<&(f64, f64, f64)> = g.r1.iter().filter(|t| t.0 >= from && t.0 <= to).collect();
    match (span.first(), span.last()) {
        (Some(a), Some(b)) => (b.1 - a.1).hypot(b.2 - a.2),
        _ => panic!("no truth of robot 1 between {from} and {to}"),
    }
}

async fn open_observer(lab: &AclLab) -> zenoh::Session {
    let start = Instant::now();
    loop {
        match lab.session(Some("observer")).await {
            Ok(s) => return s,
            Err(e) => {
                assert!(
                    start.elapsed() < Duration::from_secs(30),
                    "no session with the router: {e}; see {}",
                    lab.out.display()
                );
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
        }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn another_identity_cannot_command_robot_1_nor_impersonate_the_localization() {
    let mut lab = AclLab::start_router("paper-fig10", "acl-attack");
    let ns = lab.namespace.clone();
    let observer = open_observer(&lab).await;
    let (w, _subs) = watch(&observer, &ns).await;
    // The Zenoh ids whose link-watch beats reach the observer.
    let beats: Arc<Mutex<Vec<String>>> = Arc::default();
    let _beat_sub = {
        let beats = beats.clone();
        observer
            .declare_subscriber(format!("{ns}/@link/*"))
            .callback(move |s| {
                let zid = s.key_expr().as_str().rsplit('/').next().unwrap_or("");
                let mut b = lock(&beats);
                if !b.iter().any(|z| z == zid) {
                    b.push(zid.to_string());
                }
            })
            .await
            .expect("subscribe to the beats")
    };
    // sim-world alone: no agent commands any robot, so every robot stands unless
    // someone else's command gets through.
    lab.spawn_sim(&["--time-scale", "1", "--wait-for-lab", "1"]);
    wait_until("the clock running at 2 s", Duration::from_secs(90), || {
        let g = lock(&w);
        g.running && g.now >= 2.0
    })
    .await;

    for who in [Some("agent-2"), Some("observer"), None] {
        let name = who.unwrap_or("no credentials");
        let session = match lab.session(who).await {
            Ok(s) => s,
            // Only a session without credentials may be refused outright; an
            // identity the rules know must get a session, so that its
            // commands are the ones tested.
            Err(e) if who.is_none() => {
                println!("{name}: the router refused the session: {e}");
                continue;
            }
            Err(e) => panic!(
                "the router refused {name}'s session: {e}; see {}",
                lab.out.display()
            ),
        };
        let from = lock(&w).now;
        let sent = attack(&session, &ns, &w, Duration::from_secs(3)).await;
        let end = lock(&w).now;
        let to = settled_after(&w, end).await;
        let moved = r1_moved(&w, from, to);
        println!("{name}: {sent} commands for robot 1 over t = {from:.1}..{to:.1} s; robot 1 moved {moved:.4} m");
        assert!(moved < 1e-6, "robot 1 moved {moved} m on {name}'s commands");
        let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
    }
    // sim-world, a client, has beaten all along; only the router's beats got
    // through.
    let router: Vec<String> = observer
        .info()
        .routers_zid()
        .await
        .map(|z| z.to_string())
        .collect();
    wait_until("the router's beat", Duration::from_secs(10), || {
        lock(&beats).iter().any(|z| router.contains(z))
    })
    .await;
    {
        let b = lock(&beats);
        assert!(
            b.iter().all(|z| router.contains(z)),
            "beats of a client got through the router: {b:?} (the router is {router:?})"
        );
    }
    // The same of the watch's tokens: sim-world declared one too.
    let replies = observer
        .liveliness()
        .get(format!("{ns}/@link/*"))
        .timeout(Duration::from_secs(5))
        .await
        .expect("ask for the link tokens");
    let mut tokens = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            tokens.push(sample.key_expr().as_str().to_string());
        }
    }
    assert!(
        !tokens.is_empty()
            && tokens
                .iter()
                .all(|k| router.iter().any(|z| k.ends_with(&format!("/{z}")))),
        "the link tokens a client sees should be the router's alone: {tokens:?} (the router \
         is {router:?})"
    );
    {
        let g = lock(&w);
        assert!(g.real_poses > 0, "the observer heard no real pose");
        assert!(
            g.fake_poses.is_empty(),
            "fake poses got through: {:?}",
            &g.fake_poses[..g.fake_poses.len().min(3)]
        );
    }

    // The rules are not simply shut: agent 1's identity does move robot 1, and the
    // localization's identity does publish poses.
    let agent1 = lab
        .session(Some("agent-1"))
        .await
        .expect("agent-1's session");
    let from = lock(&w).now;
    attack(&agent1, &ns, &w, Duration::from_secs(3)).await;
    let end = lock(&w).now;
    let to = settled_after(&w, end).await;
    let moved = r1_moved(&w, from, to);
    println!("agent-1: robot 1 moved {moved:.3} m over t = {from:.1}..{to:.1} s");
    assert!(
        moved > 0.1,
        "agent 1's own commands moved robot 1 only {moved} m"
    );
    let vlm = lab
        .session(Some("vlm-server"))
        .await
        .expect("vlm-server's session");
    let pose = RobotPose {
        schema: SCHEMA,
        stamp: lock(&w).now,
        id: 2,
        x: 50.0,
        y: 50.0,
        theta: 0.0,
        vx: 0.0,
        vy: 0.0,
        quality: FAKE_QUALITY,
    };
    let w2 = w.clone();
    let start = Instant::now();
    while lock(&w2).fake_poses.is_empty() {
        vlm.put(format!("{ns}/vlm/robot/2/pose"), encode(&pose))
            .await
            .expect("put");
        assert!(
            start.elapsed() < Duration::from_secs(10),
            "vlm-server's own poses do not get through"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(
        lab.child("sim-world")
            .try_wait()
            .expect("try_wait")
            .is_none(),
        "sim-world died; see {}",
        lab.out.display()
    );
    for s in [agent1, vlm, observer] {
        let _ = tokio::time::timeout(Duration::from_secs(2), s.close()).await;
    }
}

/// The control: the same attack from a session without credentials on a lab
/// without access control does move robot 1.
#[tokio::test(flavor = "multi_thread")]
async fn without_access_control_the_same_attack_moves_robot_1() {
    let lab = LiveLab::start_with(
        "paper-fig10",
        2.0,
        &[],
        "acl-control",
        &["--no-plot", "--wait-for-lab", "1"],
    );
    let ns = lab.namespace.clone();
    let session = lab.session().await;
    let (w, _subs) = watch(&session, &ns).await;
    wait_until("the clock running at 2 s", Duration::from_secs(90), || {
        let g = lock(&w);
        g.running && g.now >= 2.0
    })
    .await;
    let attacker = lab.session().await;
    let from = lock(&w).now;
    attack(&attacker, &ns, &w, Duration::from_secs(3)).await;
    let end = lock(&w).now;
    let to = settled_after(&w, end).await;
    let moved = r1_moved(&w, from, to);
    println!("no access control: robot 1 moved {moved:.3} m over t = {from:.1}..{to:.1} s");
    assert!(moved > 0.1, "the attack moved robot 1 only {moved} m");
    assert!(
        !lock(&w).fake_poses.is_empty(),
        "without access control the fake poses should be heard"
    );
    for s in [attacker, session] {
        let _ = tokio::time::timeout(Duration::from_secs(2), s.close()).await;
    }
}

/// The paper scenario with every process a client holding its own identity.
#[tokio::test(flavor = "multi_thread")]
async fn the_lab_meets_the_paper_acceptance_with_access_control_on() {
    let mut lab = AclLab::start_router("paper-fig10", "acl-paper");
    let observer = open_observer(&lab).await;
    lab.spawn_sim(&["--time-scale", "4"]);
    lab.spawn("virtual-center", "virtual-center", "virtual-center", &[]);
    for id in 1..=4u32 {
        let ids = id.to_string();
        lab.spawn(
            &format!("agent-{id}"),
            "agent",
            &format!("agent-{id}"),
            &["--id", &ids],
        );
    }
    let deadline = Instant::now() + Duration::from_secs(300);
    let status = loop {
        if let Some(s) = lab.child("sim-world").try_wait().expect("try_wait") {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "the run did not end within 300 s; see {}",
            lab.out.display()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    assert!(
        status.success(),
        "sim-world: {status}; see {}",
        lab.out.display()
    );
    let text = std::fs::read_to_string(lab.out.join("report.json")).expect("report");
    let report: serde_json::Value = serde_json::from_str(&text).expect("json");
    assert_paper_acceptance(&report);
    for (name, c) in lab.children.iter_mut().filter(|(n, _)| n != "sim-world") {
        assert!(
            c.try_wait().expect("try_wait").is_none(),
            "{name} died; see its log in {}",
            lab.out.display()
        );
    }
    let _ = tokio::time::timeout(Duration::from_secs(2), observer.close()).await;
}
