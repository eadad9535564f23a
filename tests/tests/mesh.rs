//! The loopback mesh of `lab up` and the tests' labs (`lab::port::mesh_endpoints`):
//! each process listens on a port of its own and connects to those of the
//! processes started before it. Zenoh peers do not forward for each other, so
//! every pair needs its own link, and one that is lost must be made again.

use std::collections::{HashMap, HashSet};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use socioform_tests::mesh_peer::Line;

fn ports(n: usize) -> Vec<u16> {
    (0..n).map(|_| socioform_tests::free_port()).collect()
}

/// The six processes of a paper lab start together, and a seventh (a tool
/// listening in) once they run, each a process of its own (`mesh-peer`): every
/// one links to every other within 5 s, in each of 10 tries.
#[test]
fn every_process_of_a_loopback_lab_links_to_every_other() {
    let mut failures = Vec::new();
    for attempt in 0..10 {
        let mut peers = Peers::start(&ports(7), 6);
        let missing = peers.missing_links(Duration::from_secs(5));
        if !missing.is_empty() {
            failures.push(format!("try {attempt}: {missing:?}"));
        }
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

/// The processes of the mesh (`mesh-peer`), and what each said on stdout, kept
/// as it comes.
struct Peers {
    children: Vec<std::process::Child>,
    said: Arc<Mutex<Said>>,
}

#[derive(Default)]
struct Said {
    /// Each process's Zenoh id, once its session is open.
    zids: Vec<Option<String>>,
    /// For each (from, to) pair, when the last two messages heard were put (the
    /// sender's wall clock, `socioform_net::clock::wall_now`); the first message
    /// heard has no earlier one.
    heard: HashMap<(usize, usize), (Option<f64>, f64)>,
    /// For each process, the Zenoh ids of the peers it last said it links to.
    links: Vec<Vec<String>>,
    /// Lines on stdout that said nothing this test knows.
    unreadable: usize,
}

/// An instant on both clocks: the test's own, and the wall clock that stamps
/// the messages (the same clock for every process on this machine).
#[derive(Clone, Copy)]
struct Since {
    at: Instant,
    wall: f64,
}

impl Since {
    fn now() -> Since {
        Since {
            at: Instant::now(),
            wall: socioform_net::clock::wall_now(),
        }
    }
}

/// Keeps what process `i` says on `out`, a line at a time, until it closes.
fn read_said(i: usize, out: std::process::ChildStdout, said: &Mutex<Said>) {
    use std::io::BufRead;
    for line in std::io::BufReader::new(out).lines() {
        let Ok(line) = line else { break };
        let mut s = socioform_tests::lock(said);
        match Line::parse(&line) {
            Some(Line::Ready(zid)) => s.zids[i] = Some(zid),
            Some(Line::Heard { from, sent }) => {
                let last = s.heard.get(&(from, i)).map(|&(_, last)| last);
                s.heard.insert((from, i), (last, sent));
            }
            Some(Line::Links(zids)) => s.links[i] = zids,
            None => s.unreadable += 1,
        }
    }
}

impl Peers {
    /// Starts the `n` processes: the first `together` at once (as `lab up`
    /// starts a lab's), then each of the others once the one before has opened
    /// its session.
    fn start(ports: &[u16], together: usize) -> Peers {
        let n = ports.len();
        assert!(
            (1..=n).contains(&together),
            "{together} processes to start together, of {n}"
        );
        let said = Arc::new(Mutex::new(Said {
            zids: vec![None; n],
            links: vec![Vec::new(); n],
            ..Said::default()
        }));
        let list = ports
            .iter()
            .map(u16::to_string)
            .collect::<Vec<_>>()
            .join(",");
        let mut peers = Peers {
            children: Vec::new(),
            said: said.clone(),
        };
        for i in 0..n {
            let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_mesh-peer"))
                .args(["--index", &i.to_string(), "--ports", &list])
                // `MESH_PEER_LOG` (e.g. `warn,zenoh_transport=debug`) to see the
                // links come and go; each process says which Zenoh id it is.
                .env(
                    "RUST_LOG",
                    std::env::var("MESH_PEER_LOG").unwrap_or_else(|_| "warn".into()),
                )
                .stdin(std::process::Stdio::piped())
                .stdout(std::process::Stdio::piped())
                .spawn()
                .expect("start mesh-peer");
            let out = child.stdout.take().expect("stdout");
            peers.children.push(child);
            let said = said.clone();
            std::thread::spawn(move || read_said(i, out, &said));
            if i + 1 >= together {
                peers.wait_ready(0..=i);
            }
        }
        peers
    }

    /// Waits until each of `which` has opened its session (30 s at most).
    fn wait_ready(&mut self, which: std::ops::RangeInclusive<usize>) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while let Some(i) = which.clone().find(|&i| self.lock().zids[i].is_none()) {
            self.none_ended();
            assert!(
                Instant::now() < deadline,
                "mesh-peer {i} did not open its session within 30 s"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// Waits until every process says it links to every other; the processes
    /// lacking a link when `limit` passes.
    fn missing_links(&mut self, limit: Duration) -> Vec<String> {
        let start = Instant::now();
        loop {
            self.none_ended();
            let n = self.children.len();
            let missing: Vec<String> = self
                .links()
                .iter()
                .enumerate()
                .filter(|(_, linked)| linked.len() < n - 1)
                .map(|(k, linked)| format!("process {k}: links to {linked:?}"))
                .collect();
            if missing.is_empty() || start.elapsed() > limit {
                return missing;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Said> {
        socioform_tests::lock(&self.said)
    }

    /// Fails the test at once if a process has ended.
    fn none_ended(&mut self) {
        for (k, c) in self.children.iter_mut().enumerate() {
            if let Ok(Some(status)) = c.try_wait() {
                panic!("mesh-peer {k} ended ({status}); its stderr is above");
            }
        }
    }

    /// Waits until every process has heard two messages from every other put
    /// after `since` (one put just before a link was killed counts for nothing);
    /// the time that took, or the pairs still unheard when `limit` passes.
    fn everyone_hears_everyone(
        &mut self,
        since: Since,
        limit: Duration,
    ) -> Result<Duration, Vec<(usize, usize)>> {
        let n = self.children.len();
        loop {
            self.none_ended();
            let mut unheard: Vec<(usize, usize)> = {
                let s = self.lock();
                (0..n)
                    .flat_map(|a| (0..n).filter(move |&b| b != a).map(move |b| (a, b)))
                    .filter(|pair| {
                        s.heard.get(pair).is_none_or(|&(before_last, _)| {
                            before_last.is_none_or(|t| t <= since.wall)
                        })
                    })
                    .collect()
            };
            if unheard.is_empty() {
                return Ok(since.at.elapsed());
            }
            if since.at.elapsed() > limit {
                unheard.sort_unstable();
                return Err(unheard);
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// For each process, the indices of the processes it links to.
    fn links(&self) -> Vec<Vec<usize>> {
        let s = self.lock();
        s.links
            .iter()
            .map(|zids| {
                (0..s.zids.len())
                    .filter(|&k| s.zids[k].as_ref().is_some_and(|z| zids.contains(z)))
                    .collect()
            })
            .collect()
    }
}

impl Drop for Peers {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Links lost between processes of a lab come back: five processes of a
/// loopback mesh (`mesh-peer`, each a process of its own with its own Zenoh
/// session, as in `lab up`); for each in turn, every TCP connection on its
/// listener is killed, and within 10 s every process hears every other again
/// (messages put by each after the kill reach each). Each round kills every
/// link once. Three rounds.
#[test]
#[ignore = "kills TCP connections with `ss -K`, which needs root (CAP_NET_ADMIN) and a kernel \
            with INET_DIAG_DESTROY; scripts/test.sh runs it when it runs as root"]
fn a_link_lost_between_two_processes_is_made_again() {
    let n = 5;
    let ports = ports(n);
    let mut peers = Peers::start(&ports, 1);
    if let Err(unheard) = peers.everyone_hears_everyone(Since::now(), Duration::from_secs(10)) {
        panic!(
            "the mesh did not form: {unheard:?} unheard; links {:?}",
            peers.links()
        )
    }
    // Each link lies on one process's listener: that of the process that
    // opened it (its configured connection).
    let pairs = n * (n - 1) / 2;
    for round in 0..3 {
        let mut killed_in_round = 0;
        for (victim, &port) in ports.iter().enumerate() {
            let since = Since::now();
            let killed = kill_connections(port).len();
            if killed == 0 {
                println!("round {round}, process {victim}: no connection on its listener");
                continue;
            }
            killed_in_round += killed;
            match peers.everyone_hears_everyone(since, Duration::from_secs(10)) {
                Ok(after) => println!(
                    "round {round}, process {victim}: {killed} connections on its listener \
                     killed; everyone heard everyone again after {:.2} s",
                    after.as_secs_f64()
                ),
                Err(unheard) => {
                    // What the next reader needs: who holds a link to whom, and
                    // whether the deafness ends at all.
                    let (links, unreadable) = (peers.links(), peers.lock().unreadable);
                    let later =
                        peers.everyone_hears_everyone(Since::now(), Duration::from_secs(30));
                    panic!(
                        "round {round}: after killing {killed} connections on the listener of \
                         process {victim}, these (from, to) pairs were still unheard 10 s \
                         later: {unheard:?}; links then: {links:?}; lines no one could read: \
                         {unreadable}; {}",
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
        // Every pair's link was on one of the listeners when its turn came (a
        // peer that reconnects between `ss`'s two passes is counted twice).
        assert!(
            killed_in_round >= pairs,
            "round {round} killed {killed_in_round} connections, fewer than the {pairs} links"
        );
    }
}
