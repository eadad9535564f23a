//! The lab of the fault suite (`tests/tests/faults.rs`): the real binaries as
//! separate processes in client/router mode, one `socioform-router` in the middle,
//! and optionally one agent whose only link to the router goes through a
//! [`FaultProxy`]. Clients connect only to the endpoints they are given (no
//! listening, no scouting), so cutting the proxy cuts that agent off: the suite
//! checks it by watching the robot stop.
//!
//! A test-owned Zenoh session ([`Observer`]) records the simulation clock, the
//! ground truth and every agent's published state, so faults are started on the
//! simulation clock and reactions are measured in simulated time.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use socioform_wire::{decode, Clock, RobotState, Truth};

use crate::fault_proxy::FaultProxy;
use crate::{binary, free_port, scratch, workspace};

/// The timeouts the suite configures explicitly on every process (simulated s),
/// and against which it checks each reaction.
#[derive(Debug, Clone, Copy)]
pub struct Configured {
    /// sim-world: a robot with no command newer than this stands.
    pub cmd_timeout: f64,
    /// agent: a neighbour's state older than this leaves the consensus sum.
    pub neighbour: f64,
    /// agent: the robot's own pose older than this stops it.
    pub own_pose: f64,
    /// agent: a reference older than this is held still.
    pub reference: f64,
}

/// The suite's timeouts (the shipped defaults, given explicitly).
pub const CONFIGURED: Configured = Configured {
    cmd_timeout: 0.5,
    neighbour: 1.0,
    own_pose: 0.5,
    reference: 1.0,
};

/// One process of the lab: started, killed, stopped, resumed, restarted.
pub struct Proc {
    pub name: String,
    program: PathBuf,
    args: Vec<OsString>,
    out: PathBuf,
    starts: usize,
    child: Option<Child>,
}

impl Proc {
    fn new(name: &str, program: &str, args: Vec<OsString>, out: &std::path::Path) -> Proc {
        let mut p = Proc {
            name: name.into(),
            program: binary(program),
            args,
            out: out.to_path_buf(),
            starts: 0,
            child: None,
        };
        p.start();
        p
    }

    fn start(&mut self) {
        let log = |suffix: &str| {
            let name = format!("{}-{}{suffix}.log", self.name, self.starts);
            std::fs::File::create(self.out.join(name))
                .map(Stdio::from)
                .unwrap_or_else(|_| Stdio::null())
        };
        let child = Command::new(&self.program)
            .args(&self.args)
            .env(
                "RUST_LOG",
                std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into()),
            )
            .stdout(log(""))
            .stderr(log(".err"))
            .spawn()
            .unwrap_or_else(|e| panic!("start {}: {e}", self.name));
        self.starts += 1;
        self.child = Some(child);
    }

    /// The process id of the running child.
    pub fn pid(&self) -> u32 {
        self.child
            .as_ref()
            .map(Child::id)
            .unwrap_or_else(|| panic!("{} is not running", self.name))
    }

    fn signal(&self, sig: &str) {
        let status = Command::new("kill")
            .arg(format!("-{sig}"))
            .arg(self.pid().to_string())
            .status()
            .unwrap_or_else(|e| panic!("kill -{sig} {}: {e}", self.name));
        assert!(status.success(), "kill -{sig} {} failed", self.name);
    }

    /// SIGKILL, and reaps the process.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// SIGSTOP: the process hangs, its sockets stay open.
    pub fn stop(&self) {
        self.signal("STOP");
    }

    /// SIGCONT.
    pub fn resume(&self) {
        self.signal("CONT");
    }

    /// Starts the process again with the same arguments (after [`Proc::kill`]).
    pub fn restart(&mut self) {
        self.kill();
        self.start();
    }

    /// The exit status if the process has ended.
    pub fn try_wait(&mut self) -> Option<std::process::ExitStatus> {
        self.child
            .as_mut()
            .and_then(|c| c.try_wait().ok().flatten())
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        if let Some(c) = &self.child {
            // A stopped process must be resumed to die of SIGKILL cleanly.
            let _ = Command::new("kill")
                .arg("-CONT")
                .arg(c.id().to_string())
                .stderr(Stdio::null())
                .status();
        }
        self.kill();
    }
}

/// How to start a fault lab.
#[derive(Debug, Clone)]
pub struct Options {
    pub tag: String,
    pub scenario: String,
    pub time_scale: f64,
    /// The agent whose link goes through the fault proxy.
    pub proxied: Option<u32>,
    /// Extra arguments of sim-world (e.g. `--pose-outage`).
    pub sim_args: Vec<String>,
}

impl Options {
    /// The paper scenario at time scale 2.
    pub fn paper(tag: &str) -> Options {
        Options {
            tag: tag.into(),
            scenario: "paper-fig10".into(),
            time_scale: 2.0,
            proxied: None,
            sim_args: Vec::new(),
        }
    }
}

/// A running fault lab. Every process is killed on drop.
pub struct FaultLab {
    pub namespace: String,
    pub out: PathBuf,
    pub router_port: u16,
    pub proxy: Option<FaultProxy>,
    pub agents: BTreeMap<u32, Proc>,
    pub vc: Proc,
    pub sim: Proc,
    pub router: Proc,
}

impl FaultLab {
    /// Starts the router, sim-world, virtual-center and one agent per robot of the
    /// scenario, all as clients of the router.
    pub fn start(o: &Options) -> FaultLab {
        let scenario = workspace()
            .join("deploy/scenarios")
            .join(format!("{}.toml", o.scenario));
        let ids: Vec<u32> = crate::scenario(&o.scenario)
            .robots
            .iter()
            .map(|r| r.id)
            .collect();
        let out = scratch(&o.tag);
        let router_port = free_port();
        let namespace = format!("fault-{}-{}", o.tag, std::process::id());
        let router_ep = format!("tcp/127.0.0.1:{router_port}");
        let zenoh = |connect: &str| -> Vec<OsString> {
            [
                "--mode",
                "client",
                "--connect",
                connect,
                "--no-multicast-scouting",
                "--namespace",
                &namespace,
            ]
            .iter()
            .map(OsString::from)
            .collect()
        };
        let router = Proc::new(
            "router",
            "socioform-router",
            [
                "--listen",
                &router_ep,
                "--no-multicast-scouting",
                "--cfg",
                "scouting/gossip/enabled:false",
                "--namespace",
                &namespace,
            ]
            .iter()
            .map(OsString::from)
            .collect(),
            &out,
        );
        // A client gives up if its router is not there when it starts.
        wait_listening(router_port, Duration::from_secs(60));
        let mut sim_args: Vec<OsString> = [
            "run",
            "--live",
            "--no-plot",
            "--time-scale",
            &o.time_scale.to_string(),
            "--cmd-timeout",
            &CONFIGURED.cmd_timeout.to_string(),
        ]
        .iter()
        .map(OsString::from)
        .collect();
        sim_args.extend(["--scenario".into(), scenario.clone().into_os_string()]);
        sim_args.extend(["--out".into(), out.clone().into_os_string()]);
        sim_args.extend(o.sim_args.iter().map(OsString::from));
        sim_args.extend(zenoh(&router_ep));
        let sim = Proc::new("sim-world", "sim-world", sim_args, &out);
        let mut vc_args: Vec<OsString> = vec!["--scenario".into(), scenario.clone().into()];
        vc_args.extend(zenoh(&router_ep));
        let vc = Proc::new("virtual-center", "virtual-center", vc_args, &out);
        let proxy = o.proxied.map(|_| {
            FaultProxy::start(
                format!("127.0.0.1:{router_port}")
                    .parse()
                    .unwrap_or_else(|e| panic!("router address: {e}")),
            )
        });
        let mut agents = BTreeMap::new();
        for id in ids {
            let connect = match (&proxy, o.proxied) {
                (Some(p), Some(k)) if k == id => p.endpoint(),
                _ => router_ep.clone(),
            };
            let mut args: Vec<OsString> = vec!["--scenario".into(), scenario.clone().into()];
            for (flag, v) in [
                ("--id", id.to_string()),
                ("--neighbour-timeout", CONFIGURED.neighbour.to_string()),
                ("--pose-timeout", CONFIGURED.own_pose.to_string()),
                ("--reference-timeout", CONFIGURED.reference.to_string()),
            ] {
                args.extend([flag.into(), v.into()]);
            }
            args.extend(zenoh(&connect));
            agents.insert(id, Proc::new(&format!("agent-{id}"), "agent", args, &out));
        }
        FaultLab {
            namespace,
            out,
            router_port,
            proxy,
            agents,
            vc,
            sim,
            router,
        }
    }

    /// The agent of robot `id`.
    pub fn agent(&mut self, id: u32) -> &mut Proc {
        self.agents
            .get_mut(&id)
            .unwrap_or_else(|| panic!("no agent {id}"))
    }

    /// The fault proxy (the lab must have been started with `proxied`).
    pub fn proxy(&self) -> &FaultProxy {
        self.proxy
            .as_ref()
            .unwrap_or_else(|| panic!("this lab has no fault proxy"))
    }

    /// A Zenoh client session of this lab's.
    pub async fn session(&self) -> zenoh::Session {
        let c = crate::zenoh_config(
            "client",
            &[
                (
                    "connect/endpoints",
                    format!("[\"tcp/127.0.0.1:{}\"]", self.router_port),
                ),
                ("transport/link/tx/lease", "1000".into()),
                ("transport/link/tx/keep_alive", "4".into()),
            ],
        );
        zenoh::open(c)
            .await
            .unwrap_or_else(|e| panic!("open session: {e}"))
    }

    /// Waits for sim-world to end the run (with a wall deadline) and reads its report.
    pub async fn wait_report(&mut self, deadline: Duration) -> serde_json::Value {
        let start = Instant::now();
        loop {
            if let Some(status) = self.sim.try_wait() {
                assert!(
                    status.success(),
                    "sim-world failed: {status}; see {}",
                    self.out.display()
                );
                break;
            }
            assert!(
                start.elapsed() < deadline,
                "the run did not end within {deadline:?}; see {}",
                self.out.display()
            );
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let text = std::fs::read_to_string(self.out.join("report.json"))
            .unwrap_or_else(|e| panic!("report in {}: {e}", self.out.display()));
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("report: {e}"))
    }
}

/// Waits (wall deadline `limit`) until something listens on loopback `port`.
pub fn wait_listening(port: u16, limit: Duration) {
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < limit,
            "nothing listens on port {port} after {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// One ground-truth sample.
#[derive(Debug, Clone, Copy)]
pub struct TruthSample {
    pub t: f64,
    pub id: u32,
    pub x: f64,
    pub y: f64,
    pub speed: f64,
}

/// One published agent state.
#[derive(Debug, Clone)]
pub struct StateSample {
    /// The state's stamp (the stamp of the pose the agent used: a blind robot's
    /// state carries its last pose's).
    pub t: f64,
    /// The simulation clock the observer had heard when the state arrived.
    pub at: f64,
    pub id: u32,
    pub mode: String,
    pub heard: Vec<u32>,
    /// ‖r_i − r_i^d‖.
    pub error: f64,
}

/// What the observer has heard.
#[derive(Debug, Default)]
pub struct Record {
    pub clock: f64,
    pub running: bool,
    pub truth: Vec<TruthSample>,
    pub states: Vec<StateSample>,
}

/// A test-owned session that records the clock, the truth and the agents' states.
pub struct Observer {
    pub session: zenoh::Session,
    pub record: Arc<Mutex<Record>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Observer {
    pub async fn start(lab: &FaultLab) -> Observer {
        let session = lab.session().await;
        let ns = &lab.namespace;
        let record: Arc<Mutex<Record>> = Arc::default();
        let mut subs = Vec::new();
        let r = record.clone();
        subs.push(
            session
                .declare_subscriber(format!("{ns}/sim/clock"))
                .callback(move |s| {
                    if let Ok(c) = decode::<Clock>(&s.payload().to_bytes()) {
                        let mut g = r.lock().expect("record");
                        g.clock = g.clock.max(c.stamp);
                        g.running = c.running;
                    }
                })
                .await
                .expect("subscribe clock"),
        );
        let r = record.clone();
        subs.push(
            session
                .declare_subscriber(format!("{ns}/sim/robot/*/truth"))
                .callback(move |s| {
                    if let Ok(m) = decode::<Truth>(&s.payload().to_bytes()) {
                        r.lock().expect("record").truth.push(TruthSample {
                            t: m.stamp,
                            id: m.id,
                            x: m.x,
                            y: m.y,
                            speed: m.vx.hypot(m.vy),
                        });
                    }
                })
                .await
                .expect("subscribe truth"),
        );
        let r = record.clone();
        subs.push(
            session
                .declare_subscriber(format!("{ns}/robot/*/state"))
                .callback(move |s| {
                    if let Ok(m) = decode::<RobotState>(&s.payload().to_bytes()) {
                        let mut g = r.lock().expect("record");
                        let at = g.clock;
                        g.states.push(StateSample {
                            t: m.stamp,
                            at,
                            id: m.id,
                            mode: m.mode,
                            heard: m.neighbours_heard,
                            error: m.ex.hypot(m.ey),
                        });
                    }
                })
                .await
                .expect("subscribe states"),
        );
        Observer {
            session,
            record,
            _subs: subs,
        }
    }

    /// The newest simulation clock heard.
    pub fn clock(&self) -> f64 {
        self.record.lock().expect("record").clock
    }

    /// Waits until the simulation clock reaches `t` (wall deadline `limit`) and
    /// returns the clock then.
    pub async fn until_clock(&self, t: f64, limit: Duration) -> f64 {
        let start = Instant::now();
        loop {
            let now = self.clock();
            if now >= t {
                return now;
            }
            assert!(
                start.elapsed() < limit,
                "the simulation clock did not reach {t} s within {limit:?} (at {now} s)"
            );
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }

    /// Waits (wall deadline `limit`) until `f` holds of the record.
    pub async fn until(&self, what: &str, limit: Duration, f: impl Fn(&Record) -> bool) {
        let start = Instant::now();
        while !f(&self.record.lock().expect("record")) {
            assert!(start.elapsed() < limit, "{what}: not within {limit:?}");
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    /// The first truth instant ≥ `from` at which robot `id` stands (speed 0).
    pub fn stopped_at(&self, id: u32, from: f64) -> Option<f64> {
        let g = self.record.lock().expect("record");
        g.truth
            .iter()
            .filter(|s| s.id == id && s.t >= from && s.speed < 1e-9)
            .map(|s| s.t)
            .reduce(f64::min)
    }

    /// The simulation clock (as the observer heard it) when the first state of
    /// robot `id` for which `f` holds arrived at or after `from`.
    pub fn state_at(&self, id: u32, from: f64, f: impl Fn(&StateSample) -> bool) -> Option<f64> {
        let g = self.record.lock().expect("record");
        g.states
            .iter()
            .filter(|s| s.id == id && s.at >= from && f(s))
            .map(|s| s.at)
            .reduce(f64::min)
    }

    /// How far robot `id` walked (straight line) between truth instants `a` and `b`.
    pub fn moved(&self, id: u32, a: f64, b: f64) -> f64 {
        let g = self.record.lock().expect("record");
        let at = |t: f64| {
            g.truth
                .iter()
                .filter(|s| s.id == id)
                .min_by(|p, q| (p.t - t).abs().total_cmp(&(q.t - t).abs()))
                .map(|s| (s.x, s.y))
        };
        match (at(a), at(b)) {
            (Some(p), Some(q)) => (q.0 - p.0).hypot(q.1 - p.1),
            _ => 0.0,
        }
    }

    /// Closes the session, bounded (a close can hang on a dead link).
    pub async fn close(self) {
        let _ = tokio::time::timeout(Duration::from_secs(2), self.session.close()).await;
    }
}
