//! The link watch (`socioform_net::link_watch`) in a real process: a session
//! linked to `mesh-peer` that declared its link token and never beats, or stops
//! beating, while the link stands (as a session that no longer sends to the other
//! side looks from it) has its link cut by `mesh-peer` after the grace, and the
//! link is made again; a beating session is not cut, nor is a session never
//! heard of (a Zenoh tool).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use socioform_net::link_watch::GRACE;
use socioform_tests::lock;
use socioform_tests::mesh_peer::Line;
use zenoh::sample::SampleKind;

/// What the test hears: the transport events of its own session, and the lines
/// `mesh-peer` writes.
#[derive(Default)]
struct Heard {
    /// (kind, peer Zenoh id, when) of each transport opened or closed.
    transports: Vec<(SampleKind, String, Instant)>,
    /// `mesh-peer`'s Zenoh id once it is ready.
    zid: Option<String>,
    /// The wall clock stamps of the messages `mesh-peer` heard from the test.
    heard: Vec<f64>,
    /// `mesh-peer`'s log lines (stderr).
    log: Vec<String>,
}

/// Waits until `done` holds of what the test heard, failing after `limit` or if
/// mesh-peer ends. It sleeps on the test's runtime (not the thread), so that the
/// test's beater and putter, tasks on that runtime, keep running meanwhile.
async fn wait_until(
    heard: &Mutex<Heard>,
    child: &mut std::process::Child,
    limit: Duration,
    what: &str,
    done: impl Fn(&Heard) -> bool,
) {
    let deadline = Instant::now() + limit;
    loop {
        {
            let h = lock(heard);
            if done(&h) {
                return;
            }
            if Instant::now() > deadline {
                panic!(
                    "{what}: not within {limit:?}; mesh-peer's log: {:#?}; transports: {:?}",
                    h.log,
                    h.transports
                        .iter()
                        .map(|(k, z, _)| format!("{k:?} {z}"))
                        .collect::<Vec<_>>()
                );
            }
        }
        if let Ok(Some(status)) = child.try_wait() {
            panic!("mesh-peer ended ({status}) while waiting for: {what}");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_link_whose_peer_is_silent_is_cut_and_made_again_and_a_beating_peer_or_a_tool_never_is() {
    let (port_a, port_b) = (socioform_tests::free_port(), socioform_tests::free_port());
    // The test's own session: a plain Zenoh session, no link watch of its own,
    // whose token and beat the test declares, starts and stops by hand.
    let session = zenoh::open(socioform_tests::zenoh_config(
        "peer",
        &[
            ("listen/endpoints", format!("[\"tcp/127.0.0.1:{port_a}\"]")),
            ("transport/link/tx/lease", "1000".into()),
        ],
    ))
    .await
    .expect("open the test's session");
    let heard = Arc::new(Mutex::new(Heard::default()));
    let _events = {
        let heard = heard.clone();
        session
            .info()
            .transport_events_listener()
            .history(true)
            .callback(move |e| {
                lock(&heard).transports.push((
                    e.kind(),
                    e.transport().zid().to_string(),
                    Instant::now(),
                ));
            })
            .await
            .expect("transport events listener")
    };
    // mesh-peer 1 connects to the test's port, as a lab process connects to
    // those started before it.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_mesh-peer"))
        .args(["--index", "1", "--ports", &format!("{port_a},{port_b}")])
        .env("RUST_LOG", "warn")
        .env("NO_COLOR", "1")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start mesh-peer");
    {
        use std::io::BufRead;
        let (out, err) = (child.stdout.take().unwrap(), child.stderr.take().unwrap());
        let h = heard.clone();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(out).lines().map_while(Result::ok) {
                let mut h = lock(&h);
                match Line::parse(&line) {
                    Some(Line::Ready(zid)) => h.zid = Some(zid),
                    Some(Line::Heard { from: 0, sent }) => h.heard.push(sent),
                    _ => {}
                }
            }
        });
        let h = heard.clone();
        std::thread::spawn(move || {
            for line in std::io::BufReader::new(err).lines().map_while(Result::ok) {
                lock(&h).log.push(line);
            }
        });
    }
    let linked = |h: &Heard, kind: SampleKind| {
        h.zid.as_ref().map_or(0, |z| {
            h.transports
                .iter()
                .filter(|(k, zid, _)| *k == kind && zid == z)
                .count()
        })
    };
    wait_until(
        &heard,
        &mut child,
        Duration::from_secs(30),
        "mesh-peer links to the test's session",
        |h| linked(h, SampleKind::Put) == 1,
    )
    .await;

    // The n-th close (from 1) of mesh-peer's transport, when the test heard it.
    let nth_close = |h: &Heard, n: usize| {
        h.transports
            .iter()
            .filter(|(k, z, _)| *k == SampleKind::Delete && Some(z) == h.zid.as_ref())
            .nth(n - 1)
            .map(|(_, _, at)| *at)
    };
    let no_cut_for = |what: &'static str, closes: usize| {
        let heard = heard.clone();
        async move {
            let until = Instant::now() + 3 * GRACE;
            while Instant::now() < until {
                {
                    let h = lock(&heard);
                    assert_eq!(
                        linked(&h, SampleKind::Delete),
                        closes,
                        "{what} was cut; mesh-peer's log: {:#?}",
                        h.log
                    );
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    };

    // 1. A session never heard of (no token, no beat) stands linked for three
    // graces and is not cut.
    no_cut_for("a session never heard of", 0).await;

    // 2. It declares the link token and never beats, as a lab process whose
    // link splits before its first beat looks: cut once the grace has passed
    // since the token came, and the link is made again.
    let zid = session.zid().to_string();
    let key = format!("socioform/@link/{zid}");
    let declared = Instant::now();
    let _token = session
        .liveliness()
        .declare_token(&key)
        .await
        .expect("declare the link token");
    wait_until(
        &heard,
        &mut child,
        GRACE + Duration::from_secs(10),
        "mesh-peer cuts the link of a session that declared itself and never beat",
        |h| linked(h, SampleKind::Delete) >= 1 && linked(h, SampleKind::Put) >= 2,
    )
    .await;
    {
        let h = lock(&heard);
        let cut = nth_close(&h, 1).expect("a close");
        assert!(
            cut.saturating_duration_since(declared) >= GRACE,
            "cut {:?} after the token was declared, before the grace ({GRACE:?})",
            cut.saturating_duration_since(declared)
        );
    }

    // 3. It beats as a lab process does; once mesh-peer hears that (a message
    // put after the first beat arrives after it, on the same link), the link
    // stands for three graces.
    session.put(&key, Vec::<u8>::new()).await.expect("beat");
    let beating = socioform_net::clock::wall_now();
    let last_beat = Arc::new(Mutex::new(Instant::now()));
    let beater = {
        let (session, last_beat, key) = (session.clone(), last_beat.clone(), key.clone());
        tokio::spawn(async move {
            loop {
                tokio::time::sleep(socioform_net::link_watch::BEAT).await;
                session.put(&key, Vec::<u8>::new()).await.expect("beat");
                *lock(&last_beat) = Instant::now();
            }
        })
    };
    let putter = {
        let session = session.clone();
        tokio::spawn(async move {
            loop {
                let now = socioform_net::clock::wall_now();
                let _ = session.put("meshtest/1", format!("0 {now}")).await;
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        })
    };
    wait_until(
        &heard,
        &mut child,
        Duration::from_secs(10),
        "mesh-peer hears a message put after the first beat",
        |h| h.heard.iter().any(|&t| t > beating),
    )
    .await;
    let closes = linked(&lock(&heard), SampleKind::Delete);
    no_cut_for("a beating session", closes).await;

    // 4. It stops beating, the link standing and still carrying its messages
    // and its token: cut once the grace has passed since the last beat, and the
    // link is made again.
    let opens = linked(&lock(&heard), SampleKind::Put);
    beater.abort();
    let _ = beater.await;
    let stopped = *lock(&last_beat);
    wait_until(
        &heard,
        &mut child,
        GRACE + Duration::from_secs(10),
        "mesh-peer cuts the link of a session that stopped beating and makes it again",
        |h| linked(h, SampleKind::Delete) > closes && linked(h, SampleKind::Put) > opens,
    )
    .await;
    putter.abort();
    {
        let h = lock(&heard);
        let cut = nth_close(&h, closes + 1).expect("a close");
        assert!(
            cut.saturating_duration_since(stopped) >= GRACE,
            "the link was cut {:?} after the last beat, before the grace ({GRACE:?})",
            cut.saturating_duration_since(stopped)
        );
        let said: Vec<&String> = h
            .log
            .iter()
            .filter(|l| l.contains("is one-sided") && l.contains(&zid))
            .collect();
        assert!(
            !said.is_empty() && said.iter().all(|l| l.contains("sockets=1")),
            "mesh-peer should say it shut the link's one socket down at each cut: {:#?}",
            h.log
        );
    }
    let _ = child.kill();
    let _ = child.wait();
    let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
}
