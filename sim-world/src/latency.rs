//! The end-to-end latency benchmark over Zenoh on loopback (`sim-world
//! bench-latency`): this process publishes, at a rate, the poses of N robots as
//! the lab's localizer does (the instant in one `<ns>/vlm/poses` message, then each
//! pose on its own key) and a reference for each; one `agent --ids 1-N` process
//! (or one per K robots, `--robots-per-agent K`, as `lab up` groups them;
//! the robots alone, or in formations of `--formation K` that hear each other's
//! states as the lab's do)
//! answers each pose with a command (its batch on `<ns>/agent/<host>/cmds`, then
//! each on `<ns>/robot/<id>/cmd` 2 ms later; an agent of one robot puts only the
//! latter); the latency is the time from publishing a pose until the
//! first command that answers it arrives here, split by the agent's decision (the
//! command's stamp; on loopback both processes read the same wall clock) into the
//! way out and the way back. The baselines, measured in the same
//! run and in turns with it, are raw Zenoh round trips between this process and a
//! `bench-pong` process over loopback TCP with a payload of one pose's size,
//! echoed in the subscriber's callback as Zenoh's `z_pong` does, both ways express
//! (sent at once, not held for batching) as Zenoh's ping-pong examples put, and as
//! the lab puts the pose batch and the commands that answer it: the classic
//! ping-pong (one message in flight, 2 ms apart), the ping-pong of one message per
//! tick at the run's rate, and N messages put back to back every tick, each echoed
//! as it arrives (the per-robot keys' pattern), each plus the control steps' own
//! time.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{anyhow, Context};
use serde::Serialize;
use socioform_core::consensus::NeighbourError;
use socioform_core::control::{self, Inputs, OtherRobot};
use socioform_core::scenario::Scenario;
use socioform_core::virtual_structure::Reference as CoreReference;
use socioform_core::{Pose, Vec2};
use socioform_net::clock::wall_now;
use socioform_net::Bus;
use socioform_wire::{
    encode, CmdBatch, Keys, PoseBatch, Reference, RobotPose, RobotState, StepCmd, SCHEMA,
};
use zenoh::Wait;

use crate::metrics::quantile;

/// How long one turn of the run, and of each baseline, lasts.
const SEGMENT_SECONDS: f64 = 2.0;
/// The classic ping-pong: this many pings over the run, this far apart.
const CLASSIC_PINGS: usize = 2000;
const CLASSIC_PERIOD: Duration = Duration::from_millis(2);

#[derive(Debug, Clone, Serialize)]
pub struct LatencyLine {
    pub bench: &'static str,
    pub robots: usize,
    /// The agent processes that host the robots (`--robots-per-agent`; one by
    /// default).
    pub agent_processes: usize,
    /// Robots to a formation (`--formation`): 1, each robot alone with no
    /// neighbours; more, formations laid out as the lab's hall-100, each robot
    /// hearing its mates' states and carrying their errors into eq. 8.
    pub formation: usize,
    pub rate_hz: f64,
    /// The turns the run and each baseline took (see `SEGMENT_SECONDS`).
    pub segments: usize,
    pub samples: usize,
    /// Of `samples`, those whose command came first in an agent's batch
    /// (`<ns>/agent/<host>/cmds`) rather than on its own key.
    pub answered_by_batch: usize,
    pub lost: usize,
    pub p50_ms: f64,
    pub p99_ms: f64,
    /// The way out, from a pose's stamp (this machine's wall clock, read as the
    /// tick is built) until the agent decided its robot (the command's `stamp`,
    /// the agent's wall clock, which on loopback is the same clock): the tick's
    /// encoding and put, the crossing, the agent's decoding and the decisions
    /// before this robot's in its batch.
    pub to_decision_p50_ms: f64,
    pub to_decision_p99_ms: f64,
    /// The way back, from that decision until the command arrived here: the
    /// agent's encoding and put of its batch (or of the copy), the crossing and
    /// this process's decoding.
    pub from_decision_p50_ms: f64,
    pub from_decision_p99_ms: f64,
    pub raw_rtt_p50_ms: f64,
    pub raw_rtt_p99_ms: f64,
    /// The raw round trip of one message per tick at the run's rate.
    pub raw_rate_rtt_p50_ms: f64,
    pub raw_rate_rtt_p99_ms: f64,
    /// The raw round trip of `robots` messages put back to back every tick (the
    /// per-robot keys' pattern).
    pub raw_burst_rtt_p50_ms: f64,
    pub raw_burst_rtt_p99_ms: f64,
    pub control_step_us: f64,
    /// The size of one tick's `<ns>/vlm/poses` message (bytes; the largest, if the
    /// tick takes several).
    pub pose_batch_bytes: usize,
    /// How long publishing one tick's poses took, the batch and then each pose's
    /// key (ms, median): the last pose of a tick leaves this long after the first.
    pub publish_tick_ms_p50: f64,
    /// p99 over (2 × the classic ping-pong's p99 + one control step): ≤ 1 meets
    /// the target.
    pub ratio_to_target: f64,
    /// p99 over (2 × the one-message-per-tick ping-pong's p99 + one control
    /// step): the same target with the baseline's threads as idle between ticks as
    /// the run's.
    pub ratio_to_rate_target: f64,
    /// p99 over (2 × the per-robot-pattern ping-pong's p99 + `robots` control steps,
    /// as if one agent process answered the whole tick): ≤ 1 meets the target
    /// against a baseline under the same load.
    pub ratio_to_burst_target: f64,
    /// The resident memory of the largest agent process (MiB).
    pub agent_rss_mib: f64,
    /// Of all the agent processes together (MiB).
    pub agent_rss_mib_total: f64,
    /// The agent processes' CPU time (user and system, all of them) over the run's
    /// turns, per tick (ms): what answering one tick of `robots` poses costs them.
    pub agent_cpu_ms_per_tick: f64,
    /// The robot states heard from the agent over the whole count: this process
    /// subscribes to them as sim-world does, so the agent's states travel as in
    /// the lab.
    pub states_heard: u64,
    /// Of `states_heard`, those that name a neighbour heard (`neighbours_heard`):
    /// with formations, the agents decided on their mates' states.
    pub states_with_neighbours: u64,
    /// Of `samples`, those whose command also came on the robot's own key
    /// (`<ns>/robot/<id>/cmd`), which the agent puts after its batch.
    pub copied_to_own_key: usize,
    /// The Zenoh settings given with `--cfg`, on every session of the run and the
    /// baselines.
    pub zenoh_cfg: Vec<String>,
}

/// A loopback peer's configuration, with `extra` Zenoh settings (`KEY:VALUE`, the
/// value JSON5, as the binaries' `--cfg`) on top.
fn zenoh_config(
    listen: Option<u16>,
    connect: Option<u16>,
    extra: &[String],
) -> anyhow::Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let mut set = |k: &str, v: String| c.insert_json5(k, &v).map_err(|e| anyhow!("{k}: {e}"));
    set("mode", "\"peer\"".into())?;
    set("scouting/multicast/enabled", "false".into())?;
    if let Some(p) = listen {
        set("listen/endpoints", format!("[\"tcp/127.0.0.1:{p}\"]"))?;
    }
    if let Some(p) = connect {
        set("connect/endpoints", format!("[\"tcp/127.0.0.1:{p}\"]"))?;
        set("listen/endpoints", "[\"tcp/127.0.0.1:0\"]".into())?;
    }
    for kv in extra {
        socioform_net::args::apply_setting(&mut c, kv)?;
    }
    Ok(c)
}

fn free_port() -> anyhow::Result<u16> {
    Ok(std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port())
}

/// The echo side of the raw baseline, run as its own process (`sim-world
/// bench-pong`), as Zenoh's `z_pong` is: a peer that connects to `port` on
/// loopback and puts every `bench/ping` it hears back on `bench/pong` from the
/// subscriber's callback. It stops when its standard input closes (the benchmark
/// ended or died).
pub async fn pong(port: u16, extra: &[String]) -> anyhow::Result<()> {
    let b = zenoh::open(zenoh_config(None, Some(port), extra)?)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let pong_pub = b
        .declare_publisher("bench/pong")
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let _pong = b
        .declare_subscriber("bench/ping")
        .callback(move |s| {
            let _ = pong_pub.put(s.payload().clone()).wait();
        })
        .await
        .map_err(|e| anyhow!("{e}"))?;
    tokio::task::spawn_blocking(|| {
        let mut sink = Vec::new();
        let _ = std::io::Read::read_to_end(&mut std::io::stdin(), &mut sink);
    })
    .await?;
    let _ = tokio::time::timeout(Duration::from_secs(2), b.close()).await;
    Ok(())
}

/// The ping side of the raw baseline: a session in this process and a `bench-pong`
/// process, two Zenoh peers over loopback TCP, kept open for the whole run so
/// that its segments interleave with the lab's.
struct RawPing {
    session: zenoh::Session,
    ping_pub: zenoh::pubsub::Publisher<'static>,
    _sub: zenoh::pubsub::Subscriber<()>,
    rx: tokio::sync::mpsc::UnboundedReceiver<(u64, Instant)>,
    payload: usize,
    next_tag: u64,
    pong: std::process::Child,
}

impl RawPing {
    async fn open(payload: usize, extra: &[String]) -> anyhow::Result<Self> {
        let port = free_port()?;
        let session = zenoh::open(zenoh_config(Some(port), None, extra)?)
            .await
            .map_err(|e| anyhow!("{e}"))?;
        let pong = std::process::Command::new(std::env::current_exe()?)
            .args(["bench-pong", "--port", &port.to_string()])
            .args(extra.iter().flat_map(|kv| ["--cfg", kv.as_str()]))
            .env("RUST_LOG", "warn")
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::null())
            .spawn()
            .context("start the bench-pong process")?;
        let (tx, rx) = tokio::sync::mpsc::unbounded_channel::<(u64, Instant)>();
        let _sub = session
            .declare_subscriber("bench/pong")
            .callback(move |s| {
                let at = Instant::now();
                let bytes = s.payload().to_bytes();
                if let Some(tag) = bytes.get(..8).and_then(|b| b.try_into().ok()) {
                    let _ = tx.send((u64::from_le_bytes(tag), at));
                }
            })
            .await
            .map_err(|e| anyhow!("{e}"))?;
        let ping_pub = session
            .declare_publisher("bench/ping")
            .congestion_control(zenoh::qos::CongestionControl::Block)
            .express(true)
            .await
            .map_err(|e| anyhow!("{e}"))?;
        let mut raw = RawPing {
            session,
            ping_pub,
            _sub,
            rx,
            payload,
            next_tag: 0,
            pong,
        };
        // Wait until the pong process answers.
        let ready = Instant::now() + Duration::from_secs(10);
        loop {
            raw.put(u64::MAX).await?;
            if tokio::time::timeout(Duration::from_millis(100), raw.rx.recv())
                .await
                .is_ok()
            {
                break;
            }
            if let Some(status) = raw.pong.try_wait()? {
                anyhow::bail!("bench-pong exited ({status})");
            }
            anyhow::ensure!(
                Instant::now() < ready,
                "the ping-pong sessions did not connect within 10 s"
            );
        }
        Ok(raw)
    }

    async fn put(&self, tag: u64) -> anyhow::Result<()> {
        let mut v = vec![b'x'; self.payload.max(8)];
        v[..8].copy_from_slice(&tag.to_le_bytes());
        self.ping_pub.put(v).await.map_err(|e| anyhow!("{e}"))
    }

    /// One segment: every `period`, `burst` pings are put one after the other and
    /// each is echoed as it arrives (`burst = 1` is the classic ping-pong). The
    /// first `warm` ticks are not recorded. Returns every round trip (ms).
    async fn round_trips(
        &mut self,
        burst: usize,
        period: Duration,
        ticks: usize,
        warm: usize,
    ) -> anyhow::Result<Vec<f64>> {
        while self.rx.try_recv().is_ok() {}
        let mut sent: HashMap<u64, Instant> = HashMap::with_capacity(burst * 2);
        let mut rtts = Vec::with_capacity(burst * ticks);
        let mut next = Instant::now();
        for tick in 0..warm + ticks {
            for _ in 0..burst {
                let tag = self.next_tag;
                self.next_tag += 1;
                if tick >= warm {
                    sent.insert(tag, Instant::now());
                }
                self.put(tag).await?;
            }
            next += period;
            // Collect the answers that arrive until the next tick.
            while let Ok(Some((tag, at))) =
                tokio::time::timeout_at(next.into(), self.rx.recv()).await
            {
                if let Some(t0) = sent.remove(&tag) {
                    rtts.push((at - t0).as_secs_f64() * 1e3);
                }
            }
        }
        let last = Instant::now() + Duration::from_millis(500);
        while !sent.is_empty() {
            match tokio::time::timeout_at(last.into(), self.rx.recv()).await {
                Ok(Some((tag, at))) => {
                    if let Some(t0) = sent.remove(&tag) {
                        rtts.push((at - t0).as_secs_f64() * 1e3);
                    }
                }
                _ => break,
            }
        }
        Ok(rtts)
    }

    async fn close(mut self) {
        let _ = tokio::time::timeout(Duration::from_secs(2), self.session.close()).await;
        drop(self.pong.stdin.take());
        let deadline = Instant::now() + Duration::from_secs(3);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.pong.try_wait() {
                return;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        let _ = self.pong.kill();
        let _ = self.pong.wait();
    }
}

/// Median time of one control step with 3 neighbours and 1 obstacle (µs).
fn control_step_time() -> f64 {
    let p = socioform_core::Params::paper();
    let neighbours = [
        NeighbourError {
            weight: 1.0,
            error: Vec2::new(0.05, -0.02),
        },
        NeighbourError {
            weight: 1.0,
            error: Vec2::new(-0.03, 0.04),
        },
        NeighbourError {
            weight: 1.0,
            error: Vec2::new(0.01, 0.01),
        },
    ];
    let v = Vec2::new(0.1, 0.0);
    let others = [
        OtherRobot {
            position: Vec2::new(0.6, 0.3),
            velocity: v,
            intent: v,
            inflation: 0.0,
        },
        OtherRobot {
            position: Vec2::new(-0.1, 0.75),
            velocity: v,
            intent: v,
            inflation: 0.0,
        },
        OtherRobot {
            position: Vec2::new(1.5, -0.2),
            velocity: -v,
            intent: -v,
            inflation: 0.0,
        },
    ];
    let obstacles = [socioform_core::social_force::Obstacle::Circle {
        center: Vec2::new(0.8, -0.4),
        radius: 0.15,
    }];
    let inputs = Inputs {
        pose: Pose::new(0.0, 0.0, 0.1),
        reference: CoreReference {
            position: Vec2::new(0.05, 0.02),
            velocity: v,
        },
        neighbours: &neighbours,
        others: &others,
        obstacles: &obstacles,
    };
    let mut times = Vec::new();
    for _ in 0..21 {
        let start = Instant::now();
        for _ in 0..1000 {
            std::hint::black_box(control::step(
                std::hint::black_box(&p),
                std::hint::black_box(&inputs),
            ));
        }
        times.push(start.elapsed().as_secs_f64() * 1e6 / 1000.0);
    }
    quantile(&mut times, 0.5)
}

/// A process's CPU time so far, user and system (ms), from `/proc/<pid>/stat`.
fn cpu_ms(pid: u32) -> f64 {
    // The fields after the command's closing parenthesis: utime and stime are the
    // 12th and 13th, in clock ticks (100 per second on Linux).
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            let rest = s.rsplit_once(')')?.1;
            let f: Vec<&str> = rest.split_whitespace().collect();
            let utime = f.get(11)?.parse::<f64>().ok()?;
            let stime = f.get(12)?.parse::<f64>().ok()?;
            Some((utime + stime) * 10.0)
        })
        .unwrap_or(f64::NAN)
}

fn rss_mib(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS:"))
                .map(|l| l.to_string())
        })
        .and_then(|l| {
            l.split_whitespace()
                .nth(1)
                .and_then(|kb| kb.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Where the benchmark's robot `id` stands (1-based) with `formation` robots to a
/// formation: lone robots (`formation` 1) in a row 2 m apart, beyond each other's
/// reach; formations as the lab's hall-100 lays them out, two across and 0.8 m
/// apart, one lane of 2.2 m each, so that each robot hears its mates' states and
/// sees them within its interaction radius, as in the lab.
fn layout(id: usize, formation: usize) -> (f64, f64) {
    if formation <= 1 {
        return (0.0, 2.0 * id as f64);
    }
    let (g, m) = ((id - 1) / formation, (id - 1) % formation);
    (-0.8 * (m / 2) as f64, 2.2 * g as f64 + 0.8 * (m % 2) as f64)
}

/// The group (virtual center) of robot `id`.
fn group_of(id: usize, formation: usize) -> String {
    format!("g{}", (id - 1) / formation.max(1) + 1)
}

/// The poses of [`bench_scenario`]'s robots at `stamp`: every robot stands at its
/// start, where [`bench_reference`] puts its reference too, both with the
/// formation's velocity.
fn bench_poses(n: usize, formation: usize, stamp: f64) -> Vec<RobotPose> {
    (1..=n)
        .map(|id| {
            let (x, y) = layout(id, formation);
            RobotPose {
                schema: SCHEMA,
                stamp,
                id: id as u32,
                x,
                y,
                theta: 0.0,
                vx: 0.1,
                vy: 0.0,
                quality: 1.0,
            }
        })
        .collect()
}

/// The reference the bench puts for robot `id` at `stamp`: its start, with the
/// velocity of a formation walking +x.
fn bench_reference(id: usize, formation: usize, stamp: f64) -> Reference {
    let (x, y) = layout(id, formation);
    Reference {
        schema: SCHEMA,
        stamp,
        group: group_of(id, formation),
        id: id as u32,
        x,
        y,
        vx: 0.1,
        vy: 0.0,
    }
}

/// A scenario of `n` robots walking +x in formations of `formation` (the last one
/// may be smaller), each fully connected (the scenario format's default), laid out
/// by [`layout`].
fn bench_scenario(n: usize, formation: usize) -> String {
    let mut s = String::from("name = \"latency\"\nduration = 1000.0\n");
    for i in 1..=n {
        let (x, y) = layout(i, formation);
        s.push_str(&format!("[[robots]]\nid = {i}\nstart = [{x:.2}, {y:.2}]\n"));
    }
    let k = formation.max(1);
    for first in (1..=n).step_by(k) {
        let members: Vec<String> = (first..=(first + k - 1).min(n))
            .map(|i| i.to_string())
            .collect();
        s.push_str(&format!(
            "[[groups]]\nname = \"{}\"\nmembers = [{}]\nspeed = 0.1\ntravel = [[100.0, 0.0]]\n",
            group_of(first, formation),
            members.join(", ")
        ));
    }
    s
}

/// One agent process of the run, hosting robots `ids.0..=ids.1`; killed when
/// dropped.
struct Agent(std::process::Child);

impl Agent {
    fn start(
        bin: &Path,
        scenario: &Path,
        ids: (u32, u32),
        port: u16,
        extra: &[String],
        dir: &Path,
    ) -> anyhow::Result<Agent> {
        let (a, b) = ids;
        let child = std::process::Command::new(bin)
            .env(
                "RUST_LOG",
                std::env::var("SOCIOFORM_BENCH_AGENT_LOG").unwrap_or_else(|_| "warn".into()),
            )
            .arg("--scenario")
            .arg(scenario)
            .args(["--ids", &format!("{a}-{b}"), "--rate", "1000"])
            // Idle through the baselines' turns without calling its robots blind.
            .args(["--pose-timeout", "30", "--other-pose-timeout", "30"])
            .args(["--other-pose-forget", "30", "--reference-timeout", "30"])
            .args(["--neighbour-timeout", "30"])
            .args([
                "--connect",
                &format!("tcp/127.0.0.1:{port}"),
                "--listen",
                "tcp/127.0.0.1:0",
            ])
            .args(["--no-multicast-scouting", "--namespace", "latency"])
            .args(extra.iter().flat_map(|kv| ["--cfg", kv.as_str()]))
            .stderr(
                std::fs::File::create(dir.join(format!("agent-{a}.log")))
                    .map(std::process::Stdio::from)
                    .unwrap_or_else(|_| std::process::Stdio::null()),
            )
            .spawn()
            .with_context(|| format!("start {}", bin.display()))?;
        Ok(Agent(child))
    }

    fn cpu_ms(&self) -> f64 {
        cpu_ms(self.0.id())
    }

    fn rss_mib(&self) -> f64 {
        rss_mib(self.0.id())
    }
}

impl Drop for Agent {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs the benchmark for each robot count, its robots hosted by one agent
/// process, or by one per `per_agent` robots, in formations of `formation` robots
/// (1: each robot alone, with no neighbours).
pub async fn bench_latency(
    counts: &[usize],
    per_agent: Option<usize>,
    formation: usize,
    rate_hz: f64,
    seconds: f64,
    agent_bin: &Path,
    extra: &[String],
) -> anyhow::Result<Vec<LatencyLine>> {
    let step_us = control_step_time();
    let mut lines = Vec::new();
    for &n in counts {
        // The agent processes' robots: ids 1..=n in runs of `per_agent`.
        let k = per_agent.unwrap_or(n).clamp(1, n.max(1));
        let hosts: Vec<(u32, u32)> = (0..n.div_ceil(k))
            .map(|g| ((g * k + 1) as u32, ((g + 1) * k).min(n) as u32))
            .collect();
        let dir: PathBuf =
            std::env::temp_dir().join(format!("socioform-latency-{}-{n}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let scenario_path = dir.join("latency.toml");
        let text = bench_scenario(n, formation);
        Scenario::from_toml_str(&text, "latency.toml").map_err(|e| anyhow!("{e}"))?;
        std::fs::write(&scenario_path, &text)?;
        let port = free_port()?;
        let session = zenoh::open(zenoh_config(Some(port), None, extra)?)
            .await
            .map_err(|e| anyhow!("{e}"))?;
        let bus = Bus::new(session.clone());
        let keys = Keys::new("latency").map_err(|e| anyhow!(e))?;
        let sent: Arc<Mutex<HashMap<(u32, u64), Instant>>> = Arc::default();
        // Per answered pose: its latency, and the way out and the way back by the
        // wall clock (ms).
        let latencies: Arc<Mutex<Vec<[f64; 3]>>> = Arc::default();
        // A command answers its pose when it first arrives, in the agent's batch
        // or on its own key, as sim-world takes it.
        let by_batch: Arc<std::sync::atomic::AtomicUsize> = Arc::default();
        // Per (robot, pose stamp): 1 once answered and recorded, 2 once its command
        // came on the robot's own key; both (3) is an answer whose copy came too.
        let seen: Arc<Mutex<HashMap<(u32, u64), u8>>> = Arc::default();
        let mark = {
            let seen = seen.clone();
            move |m: &StepCmd, bit: u8| {
                if let Ok(mut g) = seen.lock() {
                    *g.entry((m.id, m.answers.to_bits())).or_insert(0) |= bit;
                }
            }
        };
        let answered = {
            let (sent, latencies, by_batch, mark) = (
                sent.clone(),
                latencies.clone(),
                by_batch.clone(),
                mark.clone(),
            );
            move |at: Instant, wall: f64, m: &StepCmd, batch: bool| {
                if let Some(t0) = sent
                    .lock()
                    .ok()
                    .and_then(|mut g| g.remove(&(m.id, m.answers.to_bits())))
                {
                    if let Ok(mut l) = latencies.lock() {
                        l.push([
                            (at - t0).as_secs_f64() * 1e3,
                            (m.stamp - m.answers) * 1e3,
                            (wall - m.stamp) * 1e3,
                        ]);
                    }
                    mark(m, 1);
                    if batch {
                        by_batch.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                }
            }
        };
        let _sub = {
            let answered = answered.clone();
            bus.subscribe::<StepCmd, _>(&keys.robot_cmd_all(), move |_, m| {
                answered(Instant::now(), wall_now(), &m, false);
                mark(&m, 2);
            })
            .await?
        };
        let _batch_sub = bus
            .subscribe::<CmdBatch, _>(&keys.cmd_batch_all(), move |_, m| {
                let (at, wall) = (Instant::now(), wall_now());
                for c in &m.cmds {
                    answered(at, wall, c, true);
                }
            })
            .await?;
        // sim-world also hears every robot's state (it records their modes).
        let states = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let with_neighbours = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let _state_sub = {
            let (states, with_neighbours) = (states.clone(), with_neighbours.clone());
            bus.subscribe::<RobotState, _>(&keys.robot_state_all(), move |_, s| {
                states.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                if !s.neighbours_heard.is_empty() {
                    with_neighbours.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                }
            })
            .await?
        };
        // As sim-world does (`Bus::expect`), and the agents' batch keys.
        let _expected = bus
            .expect(
                (1..=n as u32)
                    .flat_map(|id| [keys.robot_cmd(id), keys.robot_state(id)])
                    .chain(
                        hosts
                            .iter()
                            .filter(|(a, b)| b > a)
                            .map(|&(a, _)| keys.cmd_batch(a)),
                    ),
            )
            .await?;
        let mut agents = Vec::with_capacity(hosts.len());
        for &(a, b) in &hosts {
            agents.push(Agent::start(
                agent_bin,
                &scenario_path,
                (a, b),
                port,
                extra,
                &dir,
            )?);
        }
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        // Publishers declared once per key, as sim-world and virtual-center do.
        let mut publishers = Vec::with_capacity(n);
        for id in 1..=n {
            let r = bus
                .publisher(&keys.vc_ref(&group_of(id, formation), id as u32))
                .await?;
            let p = bus.publisher(&keys.robot_pose(id as u32)).await?;
            publishers.push((r, p));
        }
        let publishers = Arc::new(publishers);
        let batch_pub = Arc::new(bus.express_publisher(&keys.pose_batch()).await?);
        // One tick as the lab's localizer puts it: the instant's poses in one
        // message, then each on its own key. A pose counts as sent when the first
        // message that carries it is put.
        let publish = |warm: bool| {
            let (bus, sent, publishers, batch_pub) = (
                bus.clone(),
                sent.clone(),
                publishers.clone(),
                batch_pub.clone(),
            );
            async move {
                let stamp = wall_now();
                let poses = bench_poses(publishers.len(), formation, stamp);
                for batch in PoseBatch::split(stamp, &poses, &[]) {
                    if !warm {
                        if let Ok(mut g) = sent.lock() {
                            let now = Instant::now();
                            for p in &batch.robots {
                                g.insert((p.id, stamp.to_bits()), now);
                            }
                        }
                    }
                    bus.send(&batch_pub, &batch).await?;
                }
                for (p, (_, pose_pub)) in poses.iter().zip(publishers.iter()) {
                    bus.send(pose_pub, p).await?;
                }
                anyhow::Ok(())
            }
        };
        let publish_references = || {
            let (bus, publishers) = (bus.clone(), publishers.clone());
            async move {
                let stamp = wall_now();
                for (k, (ref_pub, _)) in publishers.iter().enumerate() {
                    bus.send(ref_pub, &bench_reference(k + 1, formation, stamp))
                        .await?;
                }
                anyhow::Ok(())
            }
        };
        // Warm up until every robot has answered (not necessarily within one
        // tick: a hundred agent processes starting on two cores are not all
        // ready at once, and the run counts what is lost), within 30 s and a
        // second more for each agent process past the first.
        let wait = Duration::from_secs(30 + hosts.len() as u64 - 1);
        let ready = Instant::now() + wait;
        loop {
            latencies.lock().map_err(|_| anyhow!("lock"))?.clear();
            sent.lock().map_err(|_| anyhow!("lock"))?.clear();
            publish_references().await?;
            publish(false).await?;
            tokio::time::sleep(period).await;
            let heard: HashSet<u32> = seen
                .lock()
                .map_err(|_| anyhow!("lock"))?
                .keys()
                .map(|&(id, _)| id)
                .collect();
            if heard.len() >= n {
                break;
            }
            anyhow::ensure!(
                Instant::now() < ready,
                "{} of the {n} robots answered within {} s ({} agent processes; their logs \
                 in {})",
                heard.len(),
                wait.as_secs(),
                hosts.len(),
                dir.display()
            );
        }
        latencies.lock().map_err(|_| anyhow!("lock"))?.clear();
        sent.lock().map_err(|_| anyhow!("lock"))?.clear();
        by_batch.store(0, std::sync::atomic::Ordering::Relaxed);
        seen.lock().map_err(|_| anyhow!("lock"))?.clear();
        let poses = bench_poses(n, formation, wall_now());
        let pose_batch_bytes = PoseBatch::split(poses[0].stamp, &poses, &[])
            .iter()
            .map(|b| encode(b).len())
            .max()
            .unwrap_or(0);
        let mut raw = RawPing::open(encode(&poses[0]).len(), extra).await?;
        // The run and its baselines take turns, one segment of each at a time,
        // so that a change in the machine's load falls on all of them alike. The
        // agent sits idle (its pose timeout is longer than a turn) while the
        // baselines run, and the first tick of every segment is not recorded.
        let ticks = (seconds * rate_hz).round().max(1.0) as usize;
        let segment = ((SEGMENT_SECONDS * rate_hz).round() as usize).clamp(1, ticks);
        let segments = ticks.div_ceil(segment);
        let classic_per_segment = CLASSIC_PINGS.div_ceil(segments);
        let mut publish_ms = Vec::with_capacity(ticks);
        let (mut single, mut at_rate, mut burst) = (Vec::new(), Vec::new(), Vec::new());
        let mut lost = 0;
        let mut agent_cpu = 0.0;
        for k in 0..segments {
            let these = segment.min(ticks - k * segment);
            let cpu_before: f64 = agents.iter().map(Agent::cpu_ms).sum();
            let mut next = Instant::now();
            for tick in 0..=these {
                let t0 = Instant::now();
                publish(tick == 0).await?;
                if tick > 0 {
                    publish_ms.push(t0.elapsed().as_secs_f64() * 1e3);
                }
                // The references half a tick later: in the lab they come from
                // virtual-center's process, at its own rate and phase.
                tokio::time::sleep_until((next + period / 2).into()).await;
                publish_references().await?;
                next += period;
                tokio::time::sleep_until(next.into()).await;
            }
            // Let the segment's last answers arrive before the baselines start.
            let last = Instant::now() + Duration::from_millis(500);
            while Instant::now() < last && !sent.lock().map_err(|_| anyhow!("lock"))?.is_empty() {
                tokio::time::sleep(Duration::from_millis(5)).await;
            }
            {
                let mut g = sent.lock().map_err(|_| anyhow!("lock"))?;
                lost += g.len();
                g.clear();
            }
            agent_cpu += agents.iter().map(Agent::cpu_ms).sum::<f64>() - cpu_before;
            single.extend(
                raw.round_trips(1, CLASSIC_PERIOD, classic_per_segment, 1)
                    .await?,
            );
            at_rate.extend(raw.round_trips(1, period, these, 1).await?);
            burst.extend(raw.round_trips(n, period, these, 1).await?);
        }
        raw.close().await;
        let publish_p50 = quantile(&mut publish_ms, 0.5);
        let rss: Vec<f64> = agents.iter().map(Agent::rss_mib).collect();
        drop(agents);
        let answers = latencies.lock().map_err(|_| anyhow!("lock"))?.clone();
        let column = |k: usize| answers.iter().map(|a| a[k]).collect::<Vec<f64>>();
        let (mut l, mut out_ms, mut back_ms) = (column(0), column(1), column(2));
        let _ = tokio::time::timeout(Duration::from_secs(2), session.close()).await;
        let p50 = quantile(&mut l, 0.5);
        let p99 = quantile(&mut l, 0.99);
        let rtt99 = quantile(&mut single, 0.99);
        let rate99 = quantile(&mut at_rate, 0.99);
        let burst99 = quantile(&mut burst, 0.99);
        let r = |v: f64| (v * 1000.0).round() / 1000.0;
        lines.push(LatencyLine {
            bench: "latency",
            robots: n,
            agent_processes: hosts.len(),
            formation,
            rate_hz,
            segments,
            samples: l.len(),
            answered_by_batch: by_batch.load(std::sync::atomic::Ordering::Relaxed),
            lost,
            p50_ms: r(p50),
            p99_ms: r(p99),
            to_decision_p50_ms: r(quantile(&mut out_ms, 0.5)),
            to_decision_p99_ms: r(quantile(&mut out_ms, 0.99)),
            from_decision_p50_ms: r(quantile(&mut back_ms, 0.5)),
            from_decision_p99_ms: r(quantile(&mut back_ms, 0.99)),
            raw_rtt_p50_ms: r(quantile(&mut single, 0.5)),
            raw_rtt_p99_ms: r(rtt99),
            raw_rate_rtt_p50_ms: r(quantile(&mut at_rate, 0.5)),
            raw_rate_rtt_p99_ms: r(rate99),
            raw_burst_rtt_p50_ms: r(quantile(&mut burst, 0.5)),
            raw_burst_rtt_p99_ms: r(burst99),
            control_step_us: r(step_us),
            pose_batch_bytes,
            publish_tick_ms_p50: r(publish_p50),
            ratio_to_target: r(p99 / (2.0 * rtt99 + step_us / 1e3)),
            ratio_to_rate_target: r(p99 / (2.0 * rate99 + step_us / 1e3)),
            ratio_to_burst_target: r(p99 / (2.0 * burst99 + n as f64 * step_us / 1e3)),
            agent_rss_mib: r(rss.iter().copied().fold(0.0, f64::max)),
            agent_rss_mib_total: r(rss.iter().sum()),
            // Each turn publishes one tick more than it records.
            agent_cpu_ms_per_tick: r(agent_cpu / (ticks + segments) as f64),
            states_heard: states.load(std::sync::atomic::Ordering::Relaxed),
            states_with_neighbours: with_neighbours.load(std::sync::atomic::Ordering::Relaxed),
            copied_to_own_key: seen
                .lock()
                .map_err(|_| anyhow!("lock"))?
                .values()
                .filter(|&&b| b == 3)
                .count(),
            zenoh_cfg: extra.to_vec(),
        });
        tracing::debug!(log = %dir.display(), "agent log kept");
    }
    Ok(lines)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formations_are_laid_out_connected_and_apart() {
        // Five robots in formations of two: groups {1, 2}, {3, 4}, {5}.
        let s = Scenario::from_toml_str(&bench_scenario(5, 2), "latency.toml").expect("parses");
        let groups: Vec<(String, usize)> = s
            .groups
            .iter()
            .map(|g| (g.name.clone(), g.members.len()))
            .collect();
        assert_eq!(
            groups,
            [
                ("g1".to_string(), 2),
                ("g2".to_string(), 2),
                ("g3".to_string(), 1)
            ]
        );
        let degree: Vec<usize> = s.neighbours.iter().map(Vec::len).collect();
        assert_eq!(degree, [1, 1, 1, 1, 0], "each fully connected");
        for (k, r) in s.robots.iter().enumerate() {
            let id = k + 1;
            assert_eq!(r.id as usize, id);
            let (x, y) = layout(id, 2);
            assert!(
                (r.start.position() - Vec2::new(x, y)).norm() < 1e-9,
                "R{id} at its place"
            );
            let reference = bench_reference(id, 2, 0.0);
            assert_eq!(reference.group, group_of(id, 2), "R{id}'s group");
        }
        // Mates 0.8 m apart, within each other's reach; no two bodies closer.
        let places: Vec<(f64, f64)> = (1..=20).map(|id| layout(id, 10)).collect();
        let closest = places
            .iter()
            .enumerate()
            .flat_map(|(i, a)| {
                places[i + 1..]
                    .iter()
                    .map(move |b| (a.0 - b.0).hypot(a.1 - b.1))
            })
            .fold(f64::INFINITY, f64::min);
        assert!((closest - 0.8).abs() < 1e-9, "closest pair {closest} m");
        let p = &s.params;
        assert!(0.8 < p.interaction_radius(), "mates see each other");
        // Alone, 2 m apart with no neighbours, as before formations.
        let alone = Scenario::from_toml_str(&bench_scenario(3, 1), "latency.toml").expect("parses");
        assert!(alone.neighbours.iter().all(Vec::is_empty));
        assert_eq!(layout(3, 1), (0.0, 6.0));
    }
}
