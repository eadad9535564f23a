//! Helpers shared by socioform's integration and scenario tests: find the
//! workspace, load its scenarios, run a scenario in memory and keep its samples.

use std::path::PathBuf;

pub mod acl;
pub mod bad_input;
pub mod fault_lab;
pub mod fault_proxy;
pub mod mesh_peer;
pub mod signals;

pub use signals::{signal, wait_exit};

use sim_world::metrics::Report;
use sim_world::run::simulate;
use sim_world::world::World;
use socioform_core::scenario::Scenario;
use socioform_core::Pose;

/// Locks `m`, taking what a panicked holder left (a test's panic is reported
/// by the test itself; the data it guards stays readable for the report).
pub fn lock<T>(m: &std::sync::Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// The workspace root.
pub fn workspace() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// A shipped scenario by name, e.g. "paper-fig10".
pub fn scenario(name: &str) -> Scenario {
    let path = workspace()
        .join("deploy/scenarios")
        .join(format!("{name}.toml"));
    let text =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    Scenario::from_toml_str(&text, &path.display().to_string()).unwrap_or_else(|e| panic!("{e}"))
}

/// A scenario from text.
pub fn scenario_text(text: &str) -> Scenario {
    Scenario::from_toml_str(text, "inline.toml").unwrap_or_else(|e| panic!("{e}"))
}

/// A finished in-memory run: the report and every robot's samples (t, pose) by index.
pub struct Run {
    pub world: World,
    pub report: Report,
    pub samples: Vec<Vec<(f64, Pose)>>,
}

impl Run {
    /// Samples of the robot with this id.
    pub fn track(&self, id: u32) -> &[(f64, Pose)] {
        let k = self
            .world
            .robots
            .iter()
            .position(|r| r.id == id)
            .unwrap_or_else(|| panic!("no robot {id}"));
        &self.samples[k]
    }
}

/// Runs a scenario to its end in memory.
pub fn run(s: Scenario) -> Run {
    let mut samples: Vec<Vec<(f64, Pose)>> = vec![Vec::new(); s.robots.len()];
    let (world, recorder) = simulate(
        s,
        |w| {
            for (k, r) in w.robots.iter().enumerate() {
                samples[k].push((w.t, r.pose));
            }
            Ok(())
        },
        |_, _| {},
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let report = recorder.report(&world, "in-process", "exact");
    Run {
        world,
        report,
        samples,
    }
}

/// The target directory: `CARGO_TARGET_DIR` at run time (relative to the
/// workspace if relative), else `<workspace>/target`.
pub fn target_dir() -> PathBuf {
    match std::env::var_os("CARGO_TARGET_DIR") {
        Some(dir) if !dir.is_empty() => {
            let dir = PathBuf::from(dir);
            if dir.is_absolute() {
                dir
            } else {
                workspace().join(dir)
            }
        }
        _ => workspace().join("target"),
    }
}

/// The path of one of the workspace's binaries (`sim-world`, `agent`,
/// `virtual-center`, `lab`, `vlm-server`), built once per test process: cargo builds
/// `CARGO_BIN_EXE_*` only for the package under test.
pub fn binary(name: &str) -> PathBuf {
    static BUILT: std::sync::OnceLock<()> = std::sync::OnceLock::new();
    BUILT.get_or_init(|| {
        let cargo = std::env::var_os("CARGO")
            .map(PathBuf::from)
            .unwrap_or_else(|| PathBuf::from("cargo"));
        let out = std::process::Command::new(&cargo)
            .current_dir(workspace())
            .args([
                "build",
                "-p",
                "sim-world",
                "-p",
                "agent",
                "-p",
                "virtual-center",
                "-p",
                "lab",
                "-p",
                "socioform-net",
                "-p",
                "vlm-server",
            ])
            .output()
            .unwrap_or_else(|e| panic!("cannot run {}: {e}", cargo.display()));
        assert!(
            out.status.success(),
            "cargo build failed:\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
    });
    let bin = target_dir()
        .join("debug")
        .join(format!("{name}{}", std::env::consts::EXE_SUFFIX));
    assert!(bin.is_file(), "no binary at {}", bin.display());
    bin
}

/// A fresh empty directory under the system's temporary directory.
pub fn scratch(tag: &str) -> PathBuf {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static COUNT: AtomicUsize = AtomicUsize::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    let dir = std::env::temp_dir().join(format!(
        "socioform-{tag}-{}-{nanos}-{}",
        std::process::id(),
        COUNT.fetch_add(1, Ordering::Relaxed)
    ));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("create {}: {e}", dir.display()));
    dir
}

/// A TCP port on loopback for a process that a test starts to listen on, picked
/// as `lab up` picks sim-world's (`lab::port::free_port`): outside the kernel's
/// ephemeral range, so that no other socket is handed it before the process
/// listens, and claimed against the other test processes until this one exits.
pub fn free_port() -> u16 {
    use std::sync::Mutex;
    static HELD: Mutex<Vec<std::net::UdpSocket>> = Mutex::new(Vec::new());
    let (port, claim) = lab::port::free_port().unwrap_or_else(|e| panic!("no free port: {e}"));
    if let Some(claim) = claim {
        HELD.lock().unwrap_or_else(|e| e.into_inner()).push(claim);
    }
    port
}

/// A Zenoh configuration for a test's own session on loopback: `mode`, multicast
/// scouting off, and the given settings (JSON5 values) on top.
pub fn zenoh_config(mode: &str, settings: &[(&str, String)]) -> zenoh::Config {
    let mut c = zenoh::Config::default();
    let mode = format!("{mode:?}");
    let base = [
        ("mode", mode.as_str()),
        ("scouting/multicast/enabled", "false"),
    ];
    for (k, v) in base
        .into_iter()
        .chain(settings.iter().map(|(k, v)| (*k, v.as_str())))
    {
        c.insert_json5(k, v).unwrap_or_else(|e| panic!("{k}: {e}"));
    }
    c
}

/// The Zenoh flags every process of a `LiveLab` shares.
fn lab_session_args(namespace: &str) -> [String; 3] {
    [
        "--no-multicast-scouting".into(),
        "--namespace".into(),
        namespace.into(),
    ]
}

/// A live lab started process by process (as `lab up` does), for tests that need
/// to reach into it: kill an agent, restart it, listen in. Everything is killed on
/// drop.
pub struct LiveLab {
    pub scenario: PathBuf,
    pub out: PathBuf,
    pub namespace: String,
    pub sim: std::process::Child,
    pub others: Vec<(String, std::process::Child)>,
    /// The port each process (by name, "sim-world", "agent-3") listens on, in the
    /// order they started: a process started later connects to every one of them
    /// (`lab::port::mesh_endpoints`, as `lab up` does).
    listeners: std::sync::Mutex<Vec<(String, u16)>>,
}

impl LiveLab {
    /// Starts sim-world (listening), virtual-center and one agent per id.
    pub fn start(scenario: &str, time_scale: f64, ids: &[u32], tag: &str) -> LiveLab {
        LiveLab::start_with(scenario, time_scale, ids, tag, &["--no-plot"])
    }

    /// As [`LiveLab::start`], with sim-world's extra flags instead of `--no-plot`.
    pub fn start_with(
        scenario: &str,
        time_scale: f64,
        ids: &[u32],
        tag: &str,
        sim_flags: &[&str],
    ) -> LiveLab {
        let scenario = workspace()
            .join("deploy/scenarios")
            .join(format!("{scenario}.toml"));
        let out = scratch(tag);
        let port = free_port();
        let namespace = format!("test-{tag}-{}", std::process::id());
        let sim = std::process::Command::new(binary("sim-world"))
            .args(["run", "--live"])
            .args(sim_flags)
            .args(["--time-scale", &time_scale.to_string()])
            .arg("--scenario")
            .arg(&scenario)
            .arg("--out")
            .arg(&out)
            .args(lab::port::mesh_endpoints(&[port], 0))
            .args(lab_session_args(&namespace))
            .stdout(log(&out, "sim-world"))
            .stderr(log(&out, "sim-world.err"))
            .spawn()
            .unwrap_or_else(|e| panic!("start sim-world: {e}"));
        let mut lab = LiveLab {
            scenario,
            out,
            namespace,
            sim,
            others: Vec::new(),
            listeners: std::sync::Mutex::new(vec![("sim-world".into(), port)]),
        };
        let vc = lab.spawn("virtual-center", &[]);
        lab.others.push(("virtual-center".into(), vc));
        for &id in ids {
            let a = lab.spawn_agent(id);
            lab.others.push((format!("agent-{id}"), a));
        }
        lab
    }

    fn spawn(&self, program: &str, extra: &[String]) -> std::process::Child {
        let logical = format!(
            "{program}{}",
            extra.last().map(|id| format!("-{id}")).unwrap_or_default()
        );
        self.spawn_as(logical, program, extra)
    }

    /// Starts `program` as the process named `logical` (its log, and its listener
    /// among the lab's), replacing a process of that name in the mesh.
    fn spawn_as(&self, logical: String, program: &str, extra: &[String]) -> std::process::Child {
        let mut name = logical.clone();
        while self.out.join(format!("{name}.log")).exists() {
            name.push_str("-again");
        }
        // A restarted process listens on a new port; the others' links to it are
        // its to make, as it connects to every one of theirs.
        let zenoh = {
            let mut listeners = self.listeners.lock().unwrap_or_else(|e| e.into_inner());
            listeners.retain(|(n, _)| *n != logical);
            let mut ports: Vec<u16> = listeners.iter().map(|(_, p)| *p).collect();
            let own = free_port();
            ports.push(own);
            listeners.push((logical, own));
            let mut args = lab::port::mesh_endpoints(&ports, ports.len() - 1);
            args.extend(lab_session_args(&self.namespace));
            args
        };
        std::process::Command::new(binary(program))
            .arg("--scenario")
            .arg(&self.scenario)
            .args(extra)
            .args(zenoh)
            .stdout(log(&self.out, &name))
            .stderr(log(&self.out, &format!("{name}.err")))
            .spawn()
            .unwrap_or_else(|e| panic!("start {program}: {e}"))
    }

    /// The endpoints of every process of this lab (the listeners of those started).
    pub fn endpoints(&self) -> Vec<String> {
        self.listeners
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .iter()
            .map(|(_, p)| format!("tcp/127.0.0.1:{p}"))
            .collect()
    }

    /// Starts (or restarts) the agent of robot `id`.
    pub fn spawn_agent(&self, id: u32) -> std::process::Child {
        self.spawn("agent", &["--id".into(), id.to_string()])
    }

    /// Starts a second agent for robot `id` beside the one running (named
    /// `agent-<id>-second`), linked to every process of the lab, that one too.
    /// Its port stays among the lab's after it has gone: a process started
    /// later tries it in vain.
    pub fn spawn_second_agent(&self, id: u32) -> std::process::Child {
        self.spawn_as(
            format!("agent-{id}-second"),
            "agent",
            &["--id".into(), id.to_string()],
        )
    }

    /// The child named `name` (e.g. "agent-3").
    pub fn child(&mut self, name: &str) -> &mut std::process::Child {
        &mut self
            .others
            .iter_mut()
            .find(|(n, _)| n == name)
            .unwrap_or_else(|| panic!("no {name}"))
            .1
    }

    /// A Zenoh session of this lab's, for listening in: connected to every
    /// process, so that a link lost on the way is made again.
    pub async fn session(&self) -> zenoh::Session {
        let endpoints: Vec<String> = self.endpoints().iter().map(|e| format!("{e:?}")).collect();
        let c = zenoh_config(
            "peer",
            &[
                ("connect/endpoints", format!("[{}]", endpoints.join(","))),
                ("listen/endpoints", "[\"tcp/127.0.0.1:0\"]".into()),
            ],
        );
        zenoh::open(c)
            .await
            .unwrap_or_else(|e| panic!("open session: {e}"))
    }

    /// Waits, with a deadline, until `done` holds. Fails at once if sim-world
    /// exits meanwhile; either failure shows the end of sim-world's log.
    pub fn wait_while_running(
        &mut self,
        what: &str,
        limit: std::time::Duration,
        done: impl Fn() -> bool,
    ) {
        let start = std::time::Instant::now();
        while !done() {
            if let Some(status) = self
                .sim
                .try_wait()
                .unwrap_or_else(|e| panic!("wait sim-world: {e}"))
            {
                panic!(
                    "sim-world exited with {status} before {what}; its log ends with\n{}\nsee {}",
                    self.log_tail("sim-world.err", 20),
                    self.out.display()
                );
            }
            assert!(
                start.elapsed() < limit,
                "{what} not within {limit:?}; sim-world's log ends with\n{}\nsee {}",
                self.log_tail("sim-world.err", 20),
                self.out.display()
            );
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        println!("{what} after {:.1} s", start.elapsed().as_secs_f64());
    }

    /// The last `lines` lines of the log `name` (e.g. "sim-world.err").
    pub fn log_tail(&self, name: &str, lines: usize) -> String {
        let text =
            std::fs::read_to_string(self.out.join(format!("{name}.log"))).unwrap_or_default();
        let all: Vec<&str> = text.lines().collect();
        all[all.len().saturating_sub(lines)..].join("\n")
    }

    /// Waits for sim-world to end the run (with a deadline) and reads its report.
    pub fn wait_report(&mut self, deadline: std::time::Duration) -> serde_json::Value {
        let start = std::time::Instant::now();
        loop {
            if let Some(status) = self
                .sim
                .try_wait()
                .unwrap_or_else(|e| panic!("wait sim-world: {e}"))
            {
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
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        let text = std::fs::read_to_string(self.out.join("report.json"))
            .unwrap_or_else(|e| panic!("report: {e}"));
        serde_json::from_str(&text).unwrap_or_else(|e| panic!("report: {e}"))
    }
}

/// A child's output going to `<dir>/<name>.log`; a log that cannot be made fails
/// the test, as its lines are what a failure is read from.
pub fn log(dir: &std::path::Path, name: &str) -> std::process::Stdio {
    let path = dir.join(format!("{name}.log"));
    std::fs::File::create(&path)
        .map(std::process::Stdio::from)
        .unwrap_or_else(|e| panic!("create {}: {e}", path.display()))
}

impl Drop for LiveLab {
    fn drop(&mut self) {
        let _ = self.sim.kill();
        let _ = self.sim.wait();
        for (_, c) in &mut self.others {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Trajectory samples from a `trajectories.csv`: (t rounded to 0.1 ms, id) → (x, y).
pub fn read_trajectories(
    path: &std::path::Path,
) -> std::collections::BTreeMap<(i64, u32), (f64, f64)> {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    let mut out = std::collections::BTreeMap::new();
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() != 5 {
            continue;
        }
        let (Ok(t), Ok(id), Ok(x), Ok(y)) = (
            f[0].parse::<f64>(),
            f[1].parse::<u32>(),
            f[2].parse::<f64>(),
            f[3].parse::<f64>(),
        ) else {
            continue;
        };
        out.insert(((t * 1e4).round() as i64, id), (x, y));
    }
    out
}

/// The paper acceptance (issue: SPEC §3) on a report: no centre pair under 0.40 m,
/// obstacle centre distance ≥ 0.35 m, final formation RMS ≤ 0.05 m, R4 within
/// 0.10 m of (0, 0.6).
pub fn assert_paper_acceptance(report: &serde_json::Value) {
    let f = |p: &str| {
        report
            .pointer(p)
            .and_then(|v| v.as_f64())
            .unwrap_or_else(|| panic!("report has no {p}: {report}"))
    };
    let min = f("/min_robot_distance/value_m");
    assert!(min >= 0.40, "closest robot centres {min} m");
    let c = f("/min_obstacle_clearance/centre_distance_m");
    assert!(c >= 0.35, "closest to the obstacle's centre {c} m");
    let groups = report["groups"]
        .as_array()
        .unwrap_or_else(|| panic!("no groups"));
    let g = groups
        .iter()
        .find(|g| g["name"] == "formation")
        .unwrap_or_else(|| panic!("no formation group"));
    let rms = g["formation_rms_final_m"].as_f64().unwrap_or(f64::MAX);
    assert!(rms <= 0.05, "final formation RMS {rms} m");
    let robots = report["robots"]
        .as_array()
        .unwrap_or_else(|| panic!("no robots"));
    let r4 = robots
        .iter()
        .find(|r| r["id"] == 4)
        .unwrap_or_else(|| panic!("no R4"));
    let end = (
        r4["end"][0].as_f64().unwrap_or(f64::MAX),
        r4["end"][1].as_f64().unwrap_or(f64::MAX),
    );
    let d = ((end.0 - 0.0).powi(2) + (end.1 - 0.6).powi(2)).sqrt();
    assert!(d <= 0.10, "R4 ends {d} m from (0, 0.6)");
    assert_eq!(f("/body_overlaps/total"), 0.0, "body overlaps");
}

/// Whether the liveliness token `key` is there, as `session` hears it (with its
/// history: a token declared before counts), kept up to date as long as the
/// returned subscriber lives.
pub async fn watch_token(
    session: &zenoh::Session,
    key: String,
) -> (
    zenoh::pubsub::Subscriber<()>,
    std::sync::Arc<std::sync::Mutex<bool>>,
) {
    let alive = std::sync::Arc::new(std::sync::Mutex::new(false));
    let a2 = alive.clone();
    let sub = session
        .liveliness()
        .declare_subscriber(key)
        .history(true)
        .callback(move |s| {
            *a2.lock().expect("lock") = s.kind() == zenoh::sample::SampleKind::Put;
        })
        .await
        .expect("liveliness");
    (sub, alive)
}

#[cfg(test)]
mod port_tests {
    use super::*;

    #[test]
    fn free_ports_differ_lie_outside_the_ephemeral_range_and_stay_claimed() {
        let ports: Vec<u16> = (0..20).map(|_| free_port()).collect();
        let mut unique = ports.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(
            unique.len(),
            ports.len(),
            "a port was handed out twice: {ports:?}"
        );
        if let Some((low, high)) = lab::port::ports_outside_the_ephemeral_range() {
            assert!(ports.iter().all(|p| (low..=high).contains(p)), "{ports:?}");
        }
        for &p in &ports {
            // Free to listen on, and claimed against any other test process.
            std::net::TcpListener::bind(("127.0.0.1", p)).expect("the port can be listened on");
            assert!(
                std::net::UdpSocket::bind(("127.0.0.1", p)).is_err(),
                "port {p} is not claimed"
            );
        }
    }
}
