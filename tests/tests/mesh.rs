//! The loopback mesh of `lab up` and the tests' labs (`lab::port::mesh_endpoints`):
//! each process listens on a port of its own and connects to those of the
//! processes started before it. Zenoh peers do not forward for each other, so
//! every pair needs its own link, and one that is lost must be made again.

use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use clap::Parser;
use lab::port::mesh_endpoints;
use socioform_net::ZenohArgs;

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    zenoh: ZenohArgs,
}

/// A session as a lab process opens it: the product's Zenoh settings (1 s
/// lease), multicast scouting off, the mesh's endpoints for the `i`-th process.
async fn open(ports: &[u16], i: usize) -> zenoh::Session {
    let mut argv = vec!["mesh".to_string(), "--no-multicast-scouting".into()];
    argv.extend(mesh_endpoints(ports, i));
    Cli::try_parse_from(argv)
        .expect("arguments parse")
        .zenoh
        .open()
        .await
        .expect("open session")
}

fn ports(n: usize) -> Vec<u16> {
    (0..n).map(|_| socioform_tests::free_port()).collect()
}

/// Waits until every session has a link to every other; the sessions lacking
/// one when `limit` passes.
async fn missing_links(sessions: &[zenoh::Session], limit: Duration) -> Vec<String> {
    let start = Instant::now();
    loop {
        let mut missing = Vec::new();
        for (k, s) in sessions.iter().enumerate() {
            let linked = s.info().peers_zid().await.count();
            if linked < sessions.len() - 1 {
                missing.push(format!(
                    "process {k}: {linked} of {} links",
                    sessions.len() - 1
                ));
            }
        }
        if missing.is_empty() || start.elapsed() > limit {
            return missing;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// For each session, the indices of the sessions it holds a link to.
async fn links_of(sessions: &[zenoh::Session]) -> Vec<Vec<usize>> {
    let zids: Vec<_> = sessions.iter().map(|s| s.zid()).collect();
    let mut links = Vec::new();
    for s in sessions {
        let peers: Vec<_> = s.info().peers_zid().await.collect();
        links.push(
            (0..zids.len())
                .filter(|&k| peers.contains(&zids[k]))
                .collect(),
        );
    }
    links
}

async fn close(sessions: Vec<zenoh::Session>) {
    for s in sessions {
        let _ = tokio::time::timeout(Duration::from_secs(2), s.close()).await;
    }
}

/// The six processes of a paper lab open together, and a seventh (a tool
/// listening in) once they run: every one links to every other within 5 s, in
/// each of 10 tries.
#[tokio::test(flavor = "multi_thread")]
async fn every_process_of_a_loopback_lab_links_to_every_other() {
    let mut failures = Vec::new();
    for attempt in 0..10 {
        let ports = ports(7);
        let opening: Vec<_> = (0..6)
            .map(|i| {
                let ports = ports.clone();
                tokio::spawn(async move { open(&ports, i).await })
            })
            .collect();
        let mut sessions = Vec::new();
        for o in opening {
            sessions.push(o.await.expect("join"));
        }
        sessions.push(open(&ports, 6).await);
        let missing = missing_links(&sessions, Duration::from_secs(5)).await;
        if !missing.is_empty() {
            failures.push(format!("try {attempt}: {missing:?}"));
        }
        close(sessions).await;
    }
    assert!(
        failures.is_empty(),
        "the mesh stayed incomplete: {failures:#?}"
    );
}

/// Kills every TCP connection on `port` (either end), as a switch that resets
/// them or a lease that runs out would close them; the connections killed, each
/// as its (listener port, other port) pair.
fn kill_connections(port: u16) -> HashSet<(u16, u16)> {
    let mut killed = HashSet::new();
    for side in ["sport", "dport"] {
        let out = std::process::Command::new("ss")
            .args(["-K", "-t", "-n", side, "=", &format!(":{port}")])
            .output()
            .expect("run ss");
        assert!(
            out.status.success(),
            "ss -K failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        // A header line, then one per socket killed: state, two queues, the
        // local address and the peer's. Both ends of a loopback connection are
        // sockets here, so a connection may show up once or twice.
        for line in String::from_utf8_lossy(&out.stdout).lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            let port_of = |a: &str| -> u16 {
                a.rsplit(':')
                    .next()
                    .and_then(|p| p.parse().ok())
                    .unwrap_or_else(|| panic!("no port in ss line {line:?}"))
            };
            assert!(f.len() >= 5, "unexpected ss line {line:?}");
            let (local, peer) = (port_of(f[3]), port_of(f[4]));
            killed.insert(if local == port {
                (local, peer)
            } else {
                (peer, local)
            });
        }
    }
    killed
}

/// Links lost between processes of a lab come back: for each process in turn,
/// every TCP connection on its listener is killed, and within 10 s every
/// process hears every other again (a message put by each reaches each). Each
/// round kills every link once. Three rounds.
#[tokio::test(flavor = "multi_thread")]
#[ignore = "kills TCP connections with `ss -K`, which needs root (CAP_NET_ADMIN) and a kernel \
            with INET_DIAG_DESTROY; scripts/test.sh runs it when it runs as root"]
async fn a_link_lost_between_two_processes_is_made_again() {
    // Zenoh's own warnings (a refused handshake, a transport closed while a link
    // joined it) go to the captured stderr that a failure shows.
    zenoh::init_log_from_env_or("warn");
    let n = 5;
    let ports = ports(n);
    let mut sessions = Vec::new();
    for i in 0..n {
        sessions.push(open(&ports, i).await);
    }
    let missing = missing_links(&sessions, Duration::from_secs(10)).await;
    assert!(missing.is_empty(), "the mesh did not form: {missing:?}");
    // Every (from, to) pair heard since the last check.
    let heard: Arc<Mutex<HashSet<(usize, usize)>>> = Arc::default();
    let mut subs = Vec::new();
    for (to, s) in sessions.iter().enumerate() {
        let heard = heard.clone();
        subs.push(
            s.declare_subscriber(format!("meshtest/{to}"))
                .callback(move |sample| {
                    let from: usize = String::from_utf8_lossy(&sample.payload().to_bytes())
                        .parse()
                        .expect("sender index");
                    heard
                        .lock()
                        .unwrap_or_else(|e| e.into_inner())
                        .insert((from, to));
                })
                .await
                .expect("subscribe"),
        );
    }
    let all: HashSet<(usize, usize)> = (0..n)
        .flat_map(|a| (0..n).filter(move |&b| b != a).map(move |b| (a, b)))
        .collect();
    // Puts from everyone to everyone until every pair was heard, or `limit` passes.
    let everyone_hears_everyone = |limit: Duration| {
        let (sessions, heard, all) = (sessions.clone(), heard.clone(), all.clone());
        async move {
            let start = Instant::now();
            heard.lock().unwrap_or_else(|e| e.into_inner()).clear();
            loop {
                for (from, s) in sessions.iter().enumerate() {
                    for to in (0..sessions.len()).filter(|&to| to != from) {
                        s.put(format!("meshtest/{to}"), from.to_string())
                            .await
                            .expect("put");
                    }
                }
                tokio::time::sleep(Duration::from_millis(50)).await;
                let got = heard.lock().unwrap_or_else(|e| e.into_inner()).clone();
                let mut unheard: Vec<_> = all.difference(&got).copied().collect();
                if unheard.is_empty() {
                    return Ok(start.elapsed());
                }
                if start.elapsed() > limit {
                    unheard.sort_unstable();
                    return Err(unheard);
                }
                heard.lock().unwrap_or_else(|e| e.into_inner()).clear();
            }
        }
    };
    everyone_hears_everyone(Duration::from_secs(10))
        .await
        .expect("everyone hears everyone before any link is lost");
    // Each link lies on one process's listener: that of the process that
    // opened it (its configured connection, or one Zenoh's gossip opened).
    let pairs = n * (n - 1) / 2;
    for round in 0..3 {
        let mut killed_in_round = 0;
        for (victim, &port) in ports.iter().enumerate() {
            let killed = kill_connections(port).len();
            if killed == 0 {
                println!("round {round}, process {victim}: no connection on its listener");
                continue;
            }
            killed_in_round += killed;
            match everyone_hears_everyone(Duration::from_secs(10)).await {
                Ok(after) => println!(
                    "round {round}, process {victim}: {killed} connections on its listener \
                     killed; everyone heard everyone again after {:.2} s",
                    after.as_secs_f64()
                ),
                Err(unheard) => {
                    // What the next reader needs: who holds a link to whom, and
                    // whether the deafness ends at all.
                    let links = links_of(&sessions).await;
                    let later = everyone_hears_everyone(Duration::from_secs(30)).await;
                    panic!(
                        "round {round}: after killing {killed} connections on the listener of \
                         process {victim}, these (from, to) pairs were still unheard 10 s \
                         later: {unheard:?}; links then: {links:?}; {}",
                        match later {
                            Ok(t) => format!(
                                "everyone heard everyone {:.1} s after that",
                                t.as_secs_f64()
                            ),
                            Err(u) => format!("still unheard 30 s after that: {u:?}"),
                        }
                    )
                }
            }
        }
        // Every pair's link was on one of the listeners when its turn came.
        assert!(
            killed_in_round >= pairs,
            "round {round} killed {killed_in_round} connections, fewer than the {pairs} links"
        );
    }
    drop(subs);
    close(sessions).await;
}
