//! `agent`: one robot's control process (stage 3). It hears its reference, every
//! robot's and obstacle's pose, and its neighbours' states (only those of the
//! adjacency; a neighbour hosted in the same process is not heard back but kept
//! as it is put), runs `socioform_core::control::step` on each fresh pose of its
//! robot, and publishes the robot's state and walking command. One process can host
//! several robots (`--ids`), each with its own state, over one session.
//!
//! No control math lives here: this module turns messages into the core's inputs
//! and its output into messages. [`Robot::decide`] is that translation, pure and
//! tested without a network.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::sync::{Arc, Mutex};
use std::time::Instant;

use socioform_core::consensus::{self, NeighbourError};
use socioform_core::control::{self, Inputs, OtherRobot};
use socioform_core::estimate::PoseFilter;
use socioform_core::scenario::Scenario;
use socioform_core::social_force::Obstacle;
use socioform_core::virtual_structure::Reference as CoreReference;
use socioform_core::walking::StepCommand;
use socioform_core::{Params, Pose, Vec2};
use socioform_net::Bus;
use socioform_wire::{
    Adjacency, Clock, CmdBatch, Keys, Message, ObstaclePose, PoseBatch, Reference, RobotPose,
    RobotState, StepCmd, MAX_BATCH, SCHEMA,
};
use tokio::sync::mpsc;

/// How old an input may be before it counts as stale (s, in the followed clock).
/// Each is set by a flag of `agent` (README, "Behaviour under faults").
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timeouts {
    /// A neighbour's state older than this leaves the consensus sum.
    pub neighbour: f64,
    /// The robot's own pose older than this stops it.
    pub own_pose: f64,
    /// Another robot's pose older than this is avoided at its last position,
    /// inflated by how far it could have walked since…
    pub other_pose: f64,
    /// …for at most this long; then it is forgotten.
    pub other_pose_forget: f64,
    /// A reference older than this is held still (ṙ^d = 0).
    pub reference: f64,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            neighbour: 1.0,
            own_pose: 0.5,
            other_pose: 0.5,
            other_pose_forget: 3.0,
            reference: 1.0,
        }
    }
}

/// What the agent knows of the lab, shared by the robots it hosts.
#[derive(Debug, Default)]
pub struct World {
    pub poses: HashMap<u32, RobotPose>,
    pub obstacles: HashMap<u32, Obstacle>,
    pub states: HashMap<u32, RobotState>,
    /// Walls and other static obstacles from the scenario.
    pub walls: Vec<Obstacle>,
}

/// The robots of a [`World`] as each robot's scan of the others reads them: one
/// array sorted by id, every pose with the plan of its robot's last state, laid
/// out once for all the decisions of one batch. A robot's scan then reads it in
/// order instead of walking the pose map and looking each state up: at 100
/// robots in one agent, 100 × 100 entries per batch, which the map's walk made
/// the largest part of the batch's decisions. The obstacles, walls and round
/// ones, are gathered once with them.
#[derive(Debug, Default)]
pub struct Crowd {
    members: Vec<Member>,
    obstacles: Vec<Obstacle>,
}

#[derive(Debug, Clone, Copy)]
struct Member {
    id: u32,
    stamp: f64,
    position: Vec2,
    velocity: Vec2,
    /// The plan (ṙ^d) its robot's last state published, and that state's stamp.
    plan: Option<(Vec2, f64)>,
}

impl Crowd {
    /// The robots `world` holds a pose of, as they are now.
    pub fn of(world: &World) -> Crowd {
        let mut members: Vec<Member> = world
            .poses
            .iter()
            .map(|(&id, q)| Member {
                id,
                stamp: q.stamp,
                position: Vec2::new(q.x, q.y),
                velocity: Vec2::new(q.vx, q.vy),
                plan: world
                    .states
                    .get(&id)
                    .map(|s| (Vec2::new(s.ix, s.iy), s.stamp)),
            })
            .collect();
        members.sort_unstable_by_key(|m| m.id);
        let obstacles = world
            .walls
            .iter()
            .chain(world.obstacles.values())
            .copied()
            .collect();
        Crowd { members, obstacles }
    }
}

/// One hosted robot.
#[derive(Debug, Clone)]
pub struct Robot {
    pub id: u32,
    /// a_ij of its neighbours, by id.
    pub neighbours: Vec<(u32, f64)>,
    pub reference: Option<Reference>,
    pub last_answered: f64,
    pub mode: String,
    /// The estimate of its own pose from the poses heard
    /// (`socioform_core::estimate`, `--pose-gain`).
    pub filter: PoseFilter,
}

/// The decision of one control step, as messages.
#[derive(Debug, Clone, PartialEq)]
pub struct Decision {
    pub state: RobotState,
    pub cmd: StepCmd,
}

impl Timeouts {
    /// Every timeout finite and in (0, 60] s, and a stale pose forgotten only after
    /// it went stale.
    pub fn check(&self) -> Result<(), String> {
        for (flag, v) in [
            ("--neighbour-timeout", self.neighbour),
            ("--pose-timeout", self.own_pose),
            ("--other-pose-timeout", self.other_pose),
            ("--other-pose-forget", self.other_pose_forget),
            ("--reference-timeout", self.reference),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 60.0) {
                return Err(format!("{flag} {v}: expected seconds in (0, 60]"));
            }
        }
        if self.other_pose_forget < self.other_pose {
            return Err(format!(
                "--other-pose-forget {} is shorter than --other-pose-timeout {}",
                self.other_pose_forget, self.other_pose
            ));
        }
        Ok(())
    }
}

impl Robot {
    /// Takes this robot's row of a run-time adjacency (`<ns>/config/adjacency`).
    /// Returns false (and changes nothing) if the graph does not name the robot.
    pub fn set_neighbours(&mut self, graph: &Adjacency) -> bool {
        match graph.neighbours_of(self.id) {
            Some(n) => {
                self.neighbours = n;
                true
            }
            None => false,
        }
    }

    /// The other robots this one avoids at instant `stamp`: each at its last heard
    /// position; a pose older than `t.other_pose` inflated by how far the robot could
    /// have walked since (age × top speed); one older than `t.other_pose_forget`
    /// left out (SPEC §5: "for a bounded time"). The inflation is therefore at most
    /// `t.other_pose_forget × top speed`. Robots farther from `own` than the
    /// interaction radius (beyond their inflation) are left out, as the control
    /// step would ignore them and as the simulator's grid does.
    pub fn avoided(
        &self,
        p: &Params,
        crowd: &Crowd,
        own: Vec2,
        stamp: f64,
        t: &Timeouts,
    ) -> Vec<OtherRobot> {
        let speed = p.max_speed();
        let range = p.interaction_radius();
        let mut others = Vec::new();
        for m in &crowd.members {
            if m.id == self.id {
                continue;
            }
            let age = (stamp - m.stamp).max(0.0);
            if age > t.other_pose_forget {
                continue;
            }
            let inflation = if age > t.other_pose { age * speed } else { 0.0 };
            let offset = m.position - own;
            // Most robots are far: left out on the squared distance, with a
            // margin far above its rounding, before the exact test below.
            let reach = range + inflation;
            if offset.norm_squared() > reach * reach * (1.0 + 1e-9) {
                continue;
            }
            if offset.norm() - inflation > range {
                continue;
            }
            let intent = match m.plan {
                Some((plan, state_stamp))
                    if self.neighbours.iter().any(|&(k, _)| k == m.id)
                        && (stamp - state_stamp).abs() <= t.neighbour =>
                {
                    plan
                }
                _ => m.velocity,
            };
            others.push(OtherRobot {
                position: m.position,
                velocity: m.velocity,
                intent,
                inflation,
            });
        }
        others
    }

    /// The control step for this robot's pose `own` at time `now`, from what `world`
    /// holds. Pure: no clock, no network.
    pub fn decide(
        &mut self,
        p: &Params,
        world: &World,
        own: &RobotPose,
        now: f64,
        t: &Timeouts,
        dropped: u64,
    ) -> Decision {
        self.decide_among(p, world, &Crowd::of(world), own, now, t, dropped)
    }

    /// [`Robot::decide`] with the world's robots and obstacles already laid out
    /// in `crowd` ([`Crowd::of`] the same `world`), as for every robot of one batch.
    #[allow(clippy::too_many_arguments)]
    pub fn decide_among(
        &mut self,
        p: &Params,
        world: &World,
        crowd: &Crowd,
        own: &RobotPose,
        now: f64,
        t: &Timeouts,
        dropped: u64,
    ) -> Decision {
        let stamp = own.stamp;
        let pose = self
            .filter
            .update(Pose::new(own.x, own.y, own.theta), stamp);
        let mut mode = "tracking";
        let reference = match &self.reference {
            None => None,
            Some(r) => {
                let age = stamp - r.stamp;
                if age > t.reference {
                    mode = "holding";
                    Some(CoreReference {
                        position: Vec2::new(r.x, r.y),
                        velocity: Vec2::zeros(),
                    })
                } else {
                    let dt = age.clamp(0.0, t.reference);
                    Some(CoreReference {
                        position: Vec2::new(r.x + r.vx * dt, r.y + r.vy * dt),
                        velocity: Vec2::new(r.vx, r.vy),
                    })
                }
            }
        };
        let fresh_own = now - stamp <= t.own_pose;
        let mut heard = Vec::new();
        let mut neighbours = Vec::new();
        for &(j, a) in &self.neighbours {
            if let Some(s) = world.states.get(&j) {
                if (stamp - s.stamp).abs() <= t.neighbour {
                    neighbours.push(NeighbourError {
                        weight: a,
                        error: neighbour_error(
                            s,
                            world.poses.get(&j),
                            stamp,
                            self.filter.gain(),
                            t,
                        ),
                    });
                    heard.push(j);
                }
            }
        }
        if heard.len() < self.neighbours.len() && mode == "tracking" {
            mode = "degraded";
        }
        let others = self.avoided(p, crowd, pose.position(), stamp, t);
        let (out, mode) = match reference {
            Some(reference) if fresh_own => {
                let out = control::step(
                    p,
                    &Inputs {
                        pose,
                        reference,
                        neighbours: &neighbours,
                        others: &others,
                        obstacles: &crowd.obstacles,
                    },
                );
                (Some(out), mode)
            }
            Some(_) => (None, "blind"),
            None => (None, "waiting"),
        };
        let command = out
            .map_or(StepCommand::stand(p.step_period), |o| o.command)
            .saturated(p);
        self.filter.commanded(p, command);
        if self.mode != mode {
            self.mode = mode.to_string();
        }
        self.last_answered = stamp;
        let zero = Vec2::zeros();
        let state = RobotState {
            schema: SCHEMA,
            stamp,
            id: self.id,
            x: pose.x,
            y: pose.y,
            theta: pose.theta,
            ex: out.map_or(0.0, |o| o.error.x),
            ey: out.map_or(0.0, |o| o.error.y),
            vx: out.map_or(zero, |o| o.desired).x,
            vy: out.map_or(zero, |o| o.desired).y,
            ix: reference.map_or(zero, |r| r.velocity).x,
            iy: reference.map_or(zero, |r| r.velocity).y,
            mode: mode.to_string(),
            neighbours_heard: heard,
            dropped,
        };
        let cmd = StepCmd::of(self.id, now, stamp, &command);
        Decision { state, cmd }
    }
}

/// A neighbour's information state r_j − r_j^d for a decision on the poses of
/// instant `stamp`: the error its state reports, carried to the instant of a newer
/// pose heard of it, up to `stamp` (`consensus::error_carried`, at the position
/// `consensus::neighbour_position` makes of its state's and that pose's, taking
/// `gain` of the pose, the robot's own `--pose-gain`; within `t.neighbour` of the
/// state). A neighbour decides on the same instant's poses as this robot and its
/// state usually comes after, so without this its term in eq. 8 would lag a
/// control period behind the robot's own. A pose of a later instant than the
/// decision's (per-robot pose keys heard in a burst) is not carried to, and a state
/// that reports no decision ("waiting", "blind": error 0) is taken as it is.
pub fn neighbour_error(
    s: &RobotState,
    pose: Option<&RobotPose>,
    stamp: f64,
    gain: f64,
    t: &Timeouts,
) -> Vec2 {
    let reported = Vec2::new(s.ex, s.ey);
    let decided = matches!(s.mode.as_str(), "tracking" | "degraded" | "holding");
    match pose {
        Some(q)
            if decided
                && q.stamp > s.stamp
                && q.stamp <= stamp
                && q.stamp - s.stamp <= t.neighbour =>
        {
            let elapsed = q.stamp - s.stamp;
            let position = consensus::neighbour_position(
                Vec2::new(s.x, s.y),
                Vec2::new(q.vx, q.vy),
                elapsed,
                Vec2::new(q.x, q.y),
                gain,
            );
            let e = consensus::error_carried(
                Vec2::new(s.x - s.ex, s.y - s.ey),
                Vec2::new(s.ix, s.iy),
                elapsed,
                position,
            );
            if e.x.is_finite() && e.y.is_finite() {
                e
            } else {
                reported
            }
        }
        _ => reported,
    }
}

/// How far ahead of the followed clock (s) a stamp may be before it is dropped:
/// clocks of different machines, and a simulation clock heard a little late.
pub const FUTURE_TOLERANCE: f64 = 1.0;

/// Longest a decided state waits for the inputs queued behind it to be answered
/// first (their commands go out before it).
pub const STATE_DEFER: std::time::Duration = std::time::Duration::from_millis(5);

/// How long after its command batch an agent hosting several robots puts the
/// same commands on the per-robot keys, and the robots' states: these copies, for
/// tools, recordings and neighbours, wait until the batch has crossed to whoever
/// waits for it, so that a hundred of them do not take the cores its way back
/// needs (measured at 100 robots on 2 cores: 0.35–0.45 ms of its latency when they
/// followed it at once).
pub const COPY_DEFER: std::time::Duration = std::time::Duration::from_millis(2);

/// How long (wall time) `<ns>/vlm/poses` may stay silent before the agent hears
/// the per-robot pose keys again; while batches come, it does not, so that a
/// hundred robots' poses reach it once per instant, not twice.
pub const BATCH_SILENCE: std::time::Duration = std::time::Duration::from_millis(500);

/// Options of a run.
#[derive(Debug, Clone)]
pub struct Options {
    pub ids: Vec<u32>,
    /// Most control steps per second per robot (in the followed clock).
    pub rate_hz: f64,
    pub timeouts: Timeouts,
    /// How much of each pose heard the robot's own pose estimate takes
    /// (`--pose-gain`, `socioform_core::estimate`; 1 takes every pose as heard).
    pub pose_gain: f64,
    /// How long the agent waits at its start for another live agent hosting one
    /// of its robots to go before it refuses to start (`--host-wait`).
    pub host_wait: std::time::Duration,
}

/// How long an agent asks the lab for the live agents' tokens at its start.
const HOSTS_QUERY: std::time::Duration = std::time::Duration::from_millis(500);

/// How long an agent waits at its start for the links its session was told to
/// make, before it asks who hosts its robots.
const LINKS_WAIT: std::time::Duration = std::time::Duration::from_secs(2);

/// The robots among `ids` that another live agent hosts: those whose token
/// `<ns>/alive/agent/<id>` the lab holds (the session's own tokens are among
/// the answers: this process must declare its own only after asking), and
/// whether every process asked answered.
async fn hosted_elsewhere(bus: &Bus, keys: &Keys, ids: &[u32]) -> anyhow::Result<(Vec<u32>, bool)> {
    let ours: HashSet<u32> = ids.iter().copied().collect();
    let (live, complete) = bus
        .live_tokens(&keys.alive("agent", "*"), HOSTS_QUERY)
        .await?;
    Ok((taken_ids(keys, &ours, &live), complete))
}

/// The ids of `ours` that the token keys `live` name, sorted, once each.
fn taken_ids(keys: &Keys, ours: &HashSet<u32>, live: &[String]) -> Vec<u32> {
    let mut taken: Vec<u32> = live
        .iter()
        .filter(|k| keys.chunk_at(k, 0) == Some("alive") && keys.chunk_at(k, 1) == Some("agent"))
        .filter_map(|k| keys.id_at(k, 2))
        .filter(|id| ours.contains(id))
        .collect();
    taken.sort_unstable();
    taken.dedup();
    taken
}

/// One robot, one agent: waits, up to `wait`, for every other live agent
/// hosting one of `ids` to go (a hung agent, or one whose host or link was
/// lost, holds its token until its link's lease, 1 s, ends; a killed one's goes
/// at once), and fails if one is still there, before this agent has declared
/// or put anything. Asks once the session's links are made (up to
/// [`LINKS_WAIT`]): a peer answers only for itself. Returns false if
/// `shutdown` came first.
async fn wait_for_hosts_to_go(
    bus: &Bus,
    keys: &Keys,
    ids: &[u32],
    wait: std::time::Duration,
    shutdown: &mut (impl std::future::Future<Output = ()> + Unpin),
) -> anyhow::Result<bool> {
    tokio::select! {
        biased;
        _ = &mut *shutdown => return Ok(false),
        linked = bus.wait_for_links(LINKS_WAIT) => if !linked {
            tracing::warn!(
                "not linked to every endpoint configured within {LINKS_WAIT:?}: only the agents linked are asked whether they host {}",
                robots_named(ids)
            );
        }
    }
    let deadline = Instant::now() + wait;
    let (mut warned, mut said_incomplete) = (false, false);
    loop {
        let (taken, complete) = tokio::select! {
            biased;
            _ = &mut *shutdown => return Ok(false),
            answer = hosted_elsewhere(bus, keys, ids) => answer?,
        };
        if !complete && !said_incomplete {
            tracing::warn!(
                "not every process answered within {HOSTS_QUERY:?} whether it hosts {}",
                robots_named(ids)
            );
            said_incomplete = true;
        }
        if taken.is_empty() {
            if warned {
                tracing::info!("the other agent has gone; starting");
            }
            return Ok(true);
        }
        if Instant::now() >= deadline {
            anyhow::bail!(
                "{} already hosted by another live agent (token {}): two agents would command one robot; stop that agent first (waited {:.1} s for it to go, --host-wait)",
                robots_named(&taken),
                keys.alive("agent", &taken[0].to_string()),
                wait.as_secs_f64()
            );
        }
        if !warned {
            tracing::warn!(
                "{} already hosted by another live agent; waiting up to {:.1} s for it to go",
                robots_named(&taken),
                wait.as_secs_f64()
            );
            warned = true;
        }
        tokio::select! {
            biased;
            _ = &mut *shutdown => return Ok(false),
            _ = tokio::time::sleep(std::time::Duration::from_millis(100)) => {}
        }
    }
}

/// What robot `id`'s command key heard of other processes' puts: when it last
/// said so, the puts since, and all of them.
#[derive(Default)]
struct ForeignPuts {
    said_at: Option<Instant>,
    since_said: u64,
    total: u64,
}

/// A subscription to robot `id`'s command key that hears only other processes'
/// puts, each of which it warns of (at most once every 5 s, with the count), and
/// the count it keeps for the agent's last word ([`ForeignPutsAtStop`]).
async fn foreign_commands(
    bus: &Bus,
    keys: &Keys,
    id: u32,
) -> anyhow::Result<(zenoh::pubsub::Subscriber<()>, Arc<Mutex<ForeignPuts>>)> {
    let key = keys.robot_cmd(id);
    let heard: Arc<Mutex<ForeignPuts>> = Arc::default();
    let count = heard.clone();
    let sub = bus
        .session
        .declare_subscriber(key.clone())
        .allowed_origin(zenoh::sample::Locality::Remote)
        .callback(move |sample| {
            let Ok(mut h) = heard.lock() else { return };
            h.since_said += 1;
            h.total += 1;
            if h
                .said_at
                .is_none_or(|t| t.elapsed() >= std::time::Duration::from_secs(5))
            {
                tracing::warn!(
                    robot = id,
                    puts_since_last_said = h.since_said,
                    "another process puts on robot {id}'s command key {}: is a second agent hosting robot {id}?",
                    sample.key_expr()
                );
                h.said_at = Some(Instant::now());
                h.since_said = 0;
            }
        })
        .await
        .map_err(|e| anyhow::anyhow!("subscribe {key}: {e}"))?;
    Ok((sub, count))
}

/// The agent's last word on other processes' puts on its robots' command keys,
/// said when it is dropped, however `run` ends (a clean stop, an error, a panic):
/// the puts heard since the last warning (puts that stopped within 5 s of it were
/// not said yet) and all of them, for each robot that heard any.
struct ForeignPutsAtStop(Vec<(u32, Arc<Mutex<ForeignPuts>>)>);

impl Drop for ForeignPutsAtStop {
    fn drop(&mut self) {
        for (id, c) in &self.0 {
            let Ok(c) = c.lock() else { continue };
            if c.total > 0 {
                tracing::warn!(
                    robot = id,
                    puts_since_last_said = c.since_said,
                    puts_in_all = c.total,
                    "another process put on robot {id}'s command key while this agent hosted it: {} puts in all",
                    c.total
                );
            }
        }
    }
}

/// "robot 3", "robots 3, 5".
fn robots_named(ids: &[u32]) -> String {
    let list: Vec<String> = ids.iter().map(|i| i.to_string()).collect();
    match ids.len() {
        1 => format!("robot {}", list[0]),
        _ => format!("robots {}", list.join(", ")),
    }
}

enum Event {
    Pose(RobotPose),
    Obstacle(ObstaclePose),
    Reference(Reference),
    State(RobotState),
    Adjacency(Adjacency),
}

/// What the log said last of a robot's mode: a change is logged once, not every cycle.
fn log_mode(logged: &mut HashMap<u32, (String, Vec<u32>)>, d: &Decision) {
    // Unchanged (every cycle but a change): compared in place, nothing copied.
    if logged
        .get(&d.state.id)
        .is_some_and(|(m, h)| *m == d.state.mode && *h == d.state.neighbours_heard)
    {
        return;
    }
    let now = (d.state.mode.clone(), d.state.neighbours_heard.clone());
    let before = logged.insert(d.state.id, now.clone());
    // The first mode is no change for the worse: a robot starts degraded until it
    // has heard its neighbours' states.
    let first = before.is_none();
    let (mode, heard) = before.unwrap_or_else(|| ("none".into(), Vec::new()));
    match now.0.as_str() {
        "blind" | "holding" | "degraded" if !first => tracing::warn!(
            robot = d.state.id,
            heard = ?now.1,
            "mode {mode} -> {} (neighbours heard before {heard:?})",
            now.0
        ),
        _ => tracing::info!(
            robot = d.state.id,
            heard = ?now.1,
            "mode {mode} -> {}",
            now.0
        ),
    }
}

type Publisher = zenoh::pubsub::Publisher<'static>;

/// What the agent holds and decides on: its robots, what it knows of the lab, and
/// what waits to be put on the per-robot keys. The pose batch's subscriber decides
/// in Zenoh's receiving thread, at once, as Zenoh's `z_pong` answers; the agent's
/// loop takes every other input. Both hold the lock while they decide and put.
struct Core {
    params: Params,
    timeouts: Timeouts,
    /// The least time between two steps of a robot (in the followed clock).
    min_gap: f64,
    clock: socioform_net::FollowedClock,
    drops: socioform_net::Drops,
    robots: HashMap<u32, Robot>,
    world: World,
    logged: HashMap<u32, (String, Vec<u32>)>,
    adjacency_stamp: f64,
    obstacle_stamps: HashMap<u32, f64>,
    /// States decided but not yet published (the newest per robot), and since when.
    pending_states: BTreeMap<u32, RobotState>,
    states_waiting_since: Instant,
    /// An agent that puts command batches: the per-robot copies of the commands
    /// already batched, waiting with the states until `copies_due` (COPY_DEFER).
    pending_cmds: Vec<StepCmd>,
    copies_due: Option<Instant>,
    /// When a pose batch was last heard (the loop stops hearing the per-robot
    /// pose keys while batches come).
    batch_heard_at: Option<Instant>,
    /// The hosted robots whose states a hosted robot hears (a neighbour of one):
    /// their states go into `world` as they are put, not through this agent's own
    /// subscription ([`Core::put_waiting`]).
    own_heard: HashSet<u32>,
    /// The ids of the scenario's robots: a run-time adjacency names no others
    /// (the set the pose subscribers judge poses by).
    scenario_ids: Arc<HashSet<u32>>,
}

/// The agent's publishers: each hosted robot's command and state keys, and the
/// command batch of an agent hosting several robots.
struct Out {
    bus: Bus,
    robots: HashMap<u32, (Publisher, Publisher)>,
    cmd_batch: Option<Publisher>,
}

impl Out {
    /// Puts what waits on the per-robot keys: the copies of commands already
    /// batched (in the order decided), then the newest state of each robot.
    fn put_copies(
        &self,
        cmds: &mut Vec<StepCmd>,
        states: &mut BTreeMap<u32, RobotState>,
    ) -> anyhow::Result<()> {
        for m in cmds.drain(..) {
            if let Some((cmd, _)) = self.robots.get(&m.id) {
                self.bus.send_now(cmd, &m)?;
            }
        }
        for (id, m) in std::mem::take(states) {
            if let Some((_, state)) = self.robots.get(&id) {
                self.bus.send_now(state, &m)?;
            }
        }
        Ok(())
    }
}

/// What taking a batch of inputs brought.
struct Taken {
    decisions: Vec<Decision>,
    /// A run-time adjacency was taken: the neighbours not hosted here whose states
    /// are wanted now ([`split_neighbours`]).
    wanted: Option<Vec<u32>>,
}

impl Core {
    fn new(
        params: Params,
        opts: &Options,
        clock: socioform_net::FollowedClock,
        drops: socioform_net::Drops,
        robots: HashMap<u32, Robot>,
        world: World,
        scenario_ids: Arc<HashSet<u32>>,
    ) -> Core {
        Core {
            params,
            timeouts: opts.timeouts,
            min_gap: 1.0 / opts.rate_hz.clamp(0.1, 1000.0) * 0.999,
            clock,
            drops,
            world,
            logged: HashMap::new(),
            adjacency_stamp: f64::NEG_INFINITY,
            obstacle_stamps: HashMap::new(),
            pending_states: BTreeMap::new(),
            states_waiting_since: Instant::now(),
            pending_cmds: Vec::new(),
            copies_due: None,
            batch_heard_at: None,
            own_heard: split_neighbours(&robots).0.into_iter().collect(),
            robots,
            scenario_ids,
        }
    }

    /// Keeps a hosted robot's state in `world` as the agent's own subscription to
    /// its key would have, when a hosted robot hears it: the agent does not
    /// subscribe to its own robots' state keys, so it neither decodes what it has
    /// just encoded nor queues it for its loop (a hundred states a tick in a lab of
    /// formations of ten hosted together).
    fn keep_own_state(&mut self, m: &RobotState) {
        // As a state heard is kept: only one that decodes would (its numbers
        // finite and bounded) and is not ahead of the clock; the newest wins, and
        // a stored one the clock has since left behind gives way.
        let future = |stamp: f64| stamp > self.clock.now() + FUTURE_TOLERANCE;
        if self.own_heard.contains(&m.id)
            && m.check().is_ok()
            && !future(m.stamp)
            && self
                .world
                .states
                .get(&m.id)
                .is_none_or(|old| m.stamp >= old.stamp || future(old.stamp))
        {
            self.world.states.insert(m.id, m.clone());
        }
    }

    /// Puts the copies and states that wait ([`Out::put_copies`]), the states of
    /// hosted robots that a hosted robot hears kept in `world` first.
    fn put_waiting(&mut self, out: &Out) -> anyhow::Result<()> {
        let states = std::mem::take(&mut self.pending_states);
        for m in states.values() {
            self.keep_own_state(m);
        }
        self.pending_states = states;
        out.put_copies(&mut self.pending_cmds, &mut self.pending_states)
    }

    /// Takes the poses of one instant in one message (`<ns>/vlm/poses`, their ids
    /// known) as the messages it carries, obstacles first, and decides as
    /// [`Core::take`].
    fn take_batch(&mut self, robots: Vec<RobotPose>, obstacles: Vec<ObstaclePose>) -> Taken {
        self.batch_heard_at = Some(Instant::now());
        self.take(
            obstacles
                .into_iter()
                .map(Event::Obstacle)
                .chain(robots.into_iter().map(Event::Pose))
                .collect(),
        )
    }

    /// Takes a batch of inputs, in order, and decides every hosted robot whose
    /// fresh pose it brought.
    fn take(&mut self, batch: Vec<Event>) -> Taken {
        // A message stamped in the future of the followed clock is dropped (SPEC §4);
        // one stored earlier that the clock has since left behind (a wall-clock
        // stamp before the simulation clock was heard) gives way to any newer one.
        let now = self.clock.now();
        let future = |stamp: f64| stamp > now + FUTURE_TOLERANCE;
        // The hosted robots to decide, in the order their poses came, each once.
        let mut due: Vec<u32> = Vec::new();
        let mut is_due: HashSet<u32> = HashSet::new();
        let mut wanted = None;
        for event in batch {
            let stamp = match &event {
                Event::Obstacle(m) => m.stamp,
                Event::Reference(m) => m.stamp,
                Event::State(m) => m.stamp,
                Event::Pose(m) => m.stamp,
                Event::Adjacency(m) => m.stamp,
            };
            if future(stamp) {
                self.drops.drop_one(
                    "event",
                    "future-stamp",
                    &format!("stamp {stamp} is ahead of the clock ({now})"),
                );
                continue;
            }
            match event {
                Event::Adjacency(m) => {
                    // As for every other input, a graph in use that the clock has
                    // since left behind (stamped ahead of it) gives way.
                    if m.stamp < self.adjacency_stamp && !future(self.adjacency_stamp) {
                        self.drops.drop_one(
                            "adjacency",
                            "old",
                            "an older adjacency than the one in use",
                        );
                        continue;
                    }
                    // A graph is taken whole or not at all: one naming a robot the
                    // scenario does not hold would have the agent wait for (and
                    // subscribe to) a neighbour that never comes.
                    if let Some(j) = m.ids.iter().find(|j| !self.scenario_ids.contains(j)) {
                        self.drops.drop_one(
                            "adjacency",
                            "unknown-id",
                            &format!("the adjacency names robot {j}, not in the scenario"),
                        );
                        continue;
                    }
                    let mut taken = false;
                    for r in self.robots.values_mut() {
                        let before = r.neighbours.clone();
                        if r.set_neighbours(&m) {
                            taken = true;
                            if before != r.neighbours {
                                tracing::warn!(robot = r.id, neighbours = ?r.neighbours, "adjacency changed at run time (was {before:?})");
                            }
                        }
                    }
                    if !taken {
                        self.drops.drop_one(
                            "adjacency",
                            "unknown-id",
                            "the adjacency names none of this agent's robots",
                        );
                        continue;
                    }
                    self.adjacency_stamp = m.stamp;
                    // A mate once heard stays in `own_heard`, as the agent never
                    // lets go of a neighbour's state key once subscribed.
                    let (own, others) = split_neighbours(&self.robots);
                    self.own_heard.extend(own);
                    wanted = Some(others);
                }
                Event::Obstacle(m) => {
                    // The newest pose of an obstacle wins, as for robots: an
                    // older one never moves it back. It is let go without a drop,
                    // as an older robot pose is: it is no bad input but a late one
                    // (the per-obstacle copy of an instant comes after the next
                    // instant's batch, which is express).
                    if self
                        .obstacle_stamps
                        .get(&m.id)
                        .is_some_and(|&old| m.stamp < old && !future(old))
                    {
                        continue;
                    }
                    self.obstacle_stamps.insert(m.id, m.stamp);
                    self.world.obstacles.insert(
                        m.id,
                        Obstacle::Circle {
                            center: Vec2::new(m.x, m.y),
                            radius: m.radius,
                        },
                    );
                }
                Event::Reference(m) => {
                    if let Some(r) = self.robots.get_mut(&m.id) {
                        if r.reference
                            .as_ref()
                            .is_none_or(|old| m.stamp >= old.stamp || future(old.stamp))
                        {
                            r.reference = Some(m);
                        }
                    }
                }
                Event::State(m) => {
                    if self
                        .world
                        .states
                        .get(&m.id)
                        .is_none_or(|old| m.stamp >= old.stamp || future(old.stamp))
                    {
                        self.world.states.insert(m.id, m);
                    }
                }
                Event::Pose(m) => {
                    let id = m.id;
                    if self
                        .world
                        .poses
                        .get(&id)
                        .is_some_and(|old| m.stamp < old.stamp && !future(old.stamp))
                    {
                        continue;
                    }
                    self.world.poses.insert(id, m);
                    if self.robots.contains_key(&id) && is_due.insert(id) {
                        due.push(id);
                    }
                }
            }
        }
        if due.is_empty() {
            // A reference, a state, an obstacle: nothing to decide, no crowd.
            return Taken {
                decisions: Vec::new(),
                wanted,
            };
        }
        let mut decisions = Vec::with_capacity(due.len());
        let dropped = self.drops.total();
        let crowd = Crowd::of(&self.world);
        for id in due {
            let (Some(r), Some(m)) = (self.robots.get_mut(&id), self.world.poses.get(&id)) else {
                continue;
            };
            // A robot still waiting for its reference, or called blind (its pose
            // old against the clock, which may not have been heard yet), is
            // decided again on the next pose even of the same instant.
            // A robot last answered on a stamp the clock has since left behind (a
            // simulation clock started again, a pose stamped ahead within the
            // tolerance) is decided again, as a stored pose of such a stamp gives way.
            let ready = m.stamp - r.last_answered >= self.min_gap
                || future(r.last_answered)
                || ((r.mode == "waiting" || r.mode == "blind") && r.reference.is_some());
            if !ready {
                continue;
            }
            let now = if self.clock.simulated() {
                self.clock.heard().max(m.stamp)
            } else {
                socioform_net::clock::wall_now()
            };
            let d = r.decide_among(
                &self.params,
                &self.world,
                &crowd,
                m,
                now,
                &self.timeouts,
                dropped,
            );
            log_mode(&mut self.logged, &d);
            tracing::trace!(robot = id, stamp = m.stamp, cmd = ?(d.cmd.step_x, d.cmd.step_y, d.cmd.step_theta), error = ?(d.state.ex, d.state.ey), "decided");
            decisions.push(d);
        }
        Taken { decisions, wanted }
    }

    /// Puts the commands of `decisions` at once, and what follows them: with a
    /// command batch, the per-robot copies and the states COPY_DEFER later (and
    /// STATE_DEFER at most after the oldest waiting), `copies_due`; without, the
    /// states right after the commands when no input is `queued` behind them (or
    /// after STATE_DEFER at most), so that a burst of poses is answered with every
    /// command before the states of any of them.
    fn answer(
        &mut self,
        out: &Out,
        decisions: Vec<Decision>,
        queued: bool,
        started: Instant,
    ) -> anyhow::Result<()> {
        let decided_at = started.elapsed();
        let decided = decisions.len();
        if let Some(batch_pub) = &out.cmd_batch {
            for chunk in decisions.chunks(MAX_BATCH) {
                let m = CmdBatch {
                    schema: SCHEMA,
                    stamp: chunk.iter().map(|d| d.cmd.stamp).fold(f64::MIN, f64::max),
                    cmds: chunk.iter().map(|d| d.cmd.clone()).collect(),
                };
                out.bus.send_now(batch_pub, &m)?;
            }
            if decided > 0 {
                let now = Instant::now();
                if self.pending_cmds.is_empty() && self.pending_states.is_empty() {
                    self.states_waiting_since = now;
                }
                self.copies_due =
                    Some((now + COPY_DEFER).min(self.states_waiting_since + STATE_DEFER));
            }
            for d in decisions {
                self.pending_cmds.push(d.cmd);
                self.pending_states.insert(d.state.id, d.state);
            }
        } else {
            for d in &decisions {
                if let Some((cmd, _)) = out.robots.get(&d.cmd.id) {
                    out.bus.send_now(cmd, &d.cmd)?;
                }
            }
            for d in decisions {
                if self.pending_states.is_empty() {
                    self.states_waiting_since = Instant::now();
                }
                self.pending_states.insert(d.state.id, d.state);
            }
            if !self.pending_states.is_empty()
                && (!queued || self.states_waiting_since.elapsed() >= STATE_DEFER)
            {
                self.put_waiting(out)?;
            }
        }
        if decided > 0 {
            tracing::debug!(
                decisions = decided,
                decided_us = decided_at.as_micros() as u64,
                total_us = started.elapsed().as_micros() as u64,
                "batch"
            );
        }
        // Inputs that keep coming must not hold the copies back past their time.
        self.put_copies_if_due(out, Instant::now())
    }

    /// Puts the copies and states that wait, if their time has come.
    fn put_copies_if_due(&mut self, out: &Out, now: Instant) -> anyhow::Result<()> {
        if self.copies_due.is_some_and(|t| t <= now) {
            self.copies_due = None;
            self.put_waiting(out)?;
        }
        Ok(())
    }

    /// A robot whose own pose has gone stale stops (SPEC §5): it is decided again
    /// on the pose it has, which the step answers with a stand. Under a simulation
    /// clock, stale means older than the newest instant heard.
    fn stop_the_stale(&mut self, out: &Out) -> anyhow::Result<()> {
        let now = if self.clock.simulated() {
            self.clock.heard()
        } else {
            self.clock.now()
        };
        let dropped = self.drops.total();
        let stale: Vec<u32> = self
            .robots
            .values()
            .filter(|r| {
                r.reference.is_some()
                    && self
                        .world
                        .poses
                        .get(&r.id)
                        .is_some_and(|q| now - q.stamp > self.timeouts.own_pose)
            })
            .map(|r| r.id)
            .collect();
        if stale.is_empty() {
            return Ok(());
        }
        // What waits goes first, so that nothing on a per-robot key is put after a
        // newer message of the same robot, and before the crowd is laid out, so
        // that the hosted mates' states it keeps are in the crowd as in the world.
        self.copies_due = None;
        self.put_waiting(out)?;
        // Deciding changes no pose or state: one crowd serves every stale robot.
        let crowd = Crowd::of(&self.world);
        let mut decided = Vec::with_capacity(stale.len());
        for id in stale {
            let (Some(r), Some(own)) = (self.robots.get_mut(&id), self.world.poses.get(&id)) else {
                continue;
            };
            let d = r.decide_among(
                &self.params,
                &self.world,
                &crowd,
                own,
                now,
                &self.timeouts,
                dropped,
            );
            log_mode(&mut self.logged, &d);
            if let Some((cmd, state)) = out.robots.get(&id) {
                out.bus.send_now(cmd, &d.cmd)?;
                out.bus.send_now(state, &d.state)?;
            }
            decided.push(d.state);
        }
        // Kept once every stale robot is decided, so that none is decided on
        // another's state of this same pass.
        for m in &decided {
            self.keep_own_state(m);
        }
        Ok(())
    }
}

/// The hosted robots' neighbours, sorted, split into those hosted here too, whose
/// states the agent keeps as it puts them ([`Core::keep_own_state`]), and the
/// others, whose state keys it subscribes to.
fn split_neighbours(robots: &HashMap<u32, Robot>) -> (Vec<u32>, Vec<u32>) {
    let mut all: Vec<u32> = robots
        .values()
        .flat_map(|r| r.neighbours.iter().map(|&(j, _)| j))
        .collect();
    all.sort_unstable();
    all.dedup();
    all.into_iter().partition(|j| robots.contains_key(j))
}

/// Runs the hosted robots until `shutdown` resolves.
pub async fn run(
    bus: Bus,
    keys: Keys,
    scenario: Scenario,
    opts: Options,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<()> {
    let index_of: HashMap<u32, usize> = scenario
        .robots
        .iter()
        .enumerate()
        .map(|(k, r)| (r.id, k))
        .collect();
    let mut robots: HashMap<u32, Robot> = HashMap::new();
    for &id in &opts.ids {
        let Some(&k) = index_of.get(&id) else {
            anyhow::bail!("robot {id} is not in scenario {}", scenario.name);
        };
        let neighbours = scenario.neighbours[k]
            .iter()
            .map(|&(j, a)| (scenario.robots[j].id, a))
            .collect();
        robots.insert(
            id,
            Robot {
                id,
                neighbours,
                reference: None,
                last_answered: f64::NEG_INFINITY,
                mode: "waiting".into(),
                filter: PoseFilter::new(opts.pose_gain),
            },
        );
    }
    let mut world = World {
        walls: scenario
            .obstacles
            .iter()
            .filter(|o| matches!(o.shape, Obstacle::Wall { .. }))
            .map(|o| o.shape)
            .collect(),
        ..World::default()
    };
    for o in &scenario.obstacles {
        if let Obstacle::Circle { .. } = o.shape {
            world.obstacles.insert(o.id, o.shape);
        }
    }
    let round_obstacles: HashSet<u32> = world.obstacles.keys().copied().collect();
    let (_, wanted) = split_neighbours(&robots);

    tokio::pin!(shutdown);
    // Before the tokens: the query's answers include this session's own.
    if !wait_for_hosts_to_go(&bus, &keys, &opts.ids, opts.host_wait, &mut shutdown).await? {
        tracing::info!("stopped (SIGINT or SIGTERM) while waiting for another agent to go");
        return Ok(());
    }
    let clock = socioform_net::FollowedClock::default();
    let (tx, mut rx) = mpsc::channel::<Event>(4096);
    let mut subs = Vec::new();
    let mut tokens = Vec::new();
    for &id in &opts.ids {
        tokens.push(bus.alive(&keys.alive("agent", &id.to_string())).await?);
    }
    // Another process putting on a hosted robot's command key (a second agent
    // started with it at the same moment, or joined from a partition, or anything
    // else): the robot hears two controllers. Said, at most once every 5 s a
    // robot; this agent goes on, its own puts are not heard here.
    let mut foreign = ForeignPutsAtStop(Vec::with_capacity(opts.ids.len()));
    for &id in &opts.ids {
        let (sub, count) = foreign_commands(&bus, &keys, id).await?;
        subs.push(sub);
        foreign.0.push((id, count));
    }

    let mut publishers = HashMap::new();
    for &id in &opts.ids {
        // A robot's own command key is what it waits for when the agent hosts it
        // alone; with several robots the batch below is, and the per-robot keys
        // after it go out batched.
        let cmd = if opts.ids.len() == 1 {
            bus.express_publisher(&keys.robot_cmd(id)).await?
        } else {
            bus.publisher(&keys.robot_cmd(id)).await?
        };
        let state = bus.publisher(&keys.robot_state(id)).await?;
        publishers.insert(id, (cmd, state));
    }
    // An agent hosting several robots also puts each decision's commands in one
    // message (`<ns>/agent/<lowest id>/cmds`), before the per-robot keys.
    let cmd_batch = match opts.ids.iter().min() {
        Some(&host) if opts.ids.len() > 1 => {
            Some(bus.express_publisher(&keys.cmd_batch(host)).await?)
        }
        _ => None,
    };
    let out = Arc::new(Out {
        bus: bus.clone(),
        robots: publishers,
        cmd_batch,
    });
    let known_robots: Arc<HashSet<u32>> = Arc::new(scenario.robots.iter().map(|r| r.id).collect());
    let core = Arc::new(Mutex::new(Core::new(
        scenario.params.clone(),
        &opts,
        clock.clone(),
        bus.drops.clone(),
        robots,
        world,
        known_robots.clone(),
    )));
    // Wakes the loop when the pose batch's subscriber has answered and left it
    // something to do.
    let answered = Arc::new(tokio::sync::Notify::new());

    {
        let (c, drops) = (clock.clone(), bus.drops.clone());
        subs.push(
            bus.subscribe::<Clock, _>(&keys.sim_clock(), move |key, m| {
                if !c.tick(m.stamp, m.time_scale, m.running) {
                    drops.drop_one("clock", "out-of-sequence", key);
                }
            })
            .await?,
        );
    }
    let forward = |tx: &mpsc::Sender<Event>, drops: &socioform_net::Drops, e: Event| {
        if tx.try_send(e).is_err() {
            drops.drop_one("event", "queue-full", "agent is behind; dropping input");
        }
    };
    // The per-robot pose keys, heard until the localizer is heard putting whole
    // instants on `<ns>/vlm/poses`, and again once it has been silent there for
    // BATCH_SILENCE (a localizer of SPEC §4's keys only).
    let subscribe_pose_keys = || {
        let (tx, drops, k, bus) = (tx.clone(), bus.drops.clone(), keys.clone(), &bus);
        let known = known_robots.clone();
        async move {
            bus.subscribe::<RobotPose, _>(&k.robot_pose_all(), move |key, m| {
                if k.id_at(key, 2) != Some(m.id) {
                    drops.drop_one("robot-pose", "id-mismatch", key);
                    return;
                }
                if !known.contains(&m.id) {
                    drops.drop_one("robot-pose", "unknown-id", key);
                    return;
                }
                forward(&tx, &drops, Event::Pose(m));
            })
            .await
        }
    };
    let mut pose_keys = Some(subscribe_pose_keys().await?);
    {
        let (tx, drops, k) = (tx.clone(), bus.drops.clone(), keys.clone());
        // Only the round obstacles move or are localized: a wall's id on this key
        // is no obstacle this agent knows, as in the pose batch.
        let known = round_obstacles.clone();
        subs.push(
            bus.subscribe::<ObstaclePose, _>(&keys.obstacle_pose_all(), move |key, m| {
                if k.id_at(key, 2) != Some(m.id) {
                    drops.drop_one("obstacle-pose", "id-mismatch", key);
                    return;
                }
                if !known.contains(&m.id) {
                    drops.drop_one("obstacle-pose", "unknown-id", key);
                    return;
                }
                forward(&tx, &drops, Event::Obstacle(m));
            })
            .await?,
        );
    }
    {
        // The whole instant in one message, answered in this callback: the hosted
        // robots are decided and their commands put before the callback returns,
        // as Zenoh's `z_pong` answers, with no hand-over to the loop's thread
        // (which at 10 Hz has gone idle between ticks, and waking it was the
        // largest part of the agent's share of the latency at 4 robots). The same
        // poses arriving on their own keys later change nothing, as the step has
        // answered that instant already.
        let (drops, robots, obstacles) = (
            bus.drops.clone(),
            known_robots.clone(),
            round_obstacles.clone(),
        );
        let (core, out, answered, tx) = (core.clone(), out.clone(), answered.clone(), tx.clone());
        subs.push(
            bus.subscribe::<PoseBatch, _>(&keys.pose_batch(), move |key, mut m| {
                let started = Instant::now();
                let (n, k) = (m.robots.len(), m.obstacles.len());
                m.robots.retain(|p| robots.contains(&p.id));
                m.obstacles.retain(|o| obstacles.contains(&o.id));
                for _ in 0..(n - m.robots.len()) + (k - m.obstacles.len()) {
                    drops.drop_one("pose-batch", "unknown-id", key);
                }
                if m.robots.is_empty() && m.obstacles.is_empty() {
                    return;
                }
                let Ok(mut c) = core.lock() else {
                    return;
                };
                // The loop is woken only when it has something to do: to stop
                // hearing the per-robot pose keys, or to put the copies on time.
                let wake_before = (c.batch_heard_at.is_none(), c.copies_due.is_none());
                let taken = c.take_batch(m.robots, m.obstacles);
                // Inputs waiting in the loop's queue hold the states back, as there.
                let queued = tx.capacity() < tx.max_capacity();
                if let Err(e) = c.answer(&out, taken.decisions, queued, started) {
                    tracing::warn!("answering a pose batch: {e:#}");
                }
                let wake = wake_before.0 || (wake_before.1 && c.copies_due.is_some());
                drop(c);
                if wake {
                    answered.notify_one();
                }
            })
            .await?,
        );
    }
    // Each hosted robot's reference key, in its group.
    let ref_keys: Vec<(u32, String)> = opts
        .ids
        .iter()
        .map(|&id| {
            let group = &scenario.groups[scenario.robots[index_of[&id]].group].name;
            (id, keys.vc_ref(group, id))
        })
        .collect();
    for (id, ref_key) in &ref_keys {
        let id = *id;
        let (tx, drops) = (tx.clone(), bus.drops.clone());
        subs.push(
            bus.subscribe::<Reference, _>(ref_key, move |key, m| {
                if m.id != id {
                    drops.drop_one("reference", "id-mismatch", key);
                    return;
                }
                forward(&tx, &drops, Event::Reference(m));
            })
            .await?,
        );
    }
    let subscribe_state = |j: u32| {
        let (tx, drops, key, bus) = (tx.clone(), bus.drops.clone(), keys.robot_state(j), &bus);
        async move {
            bus.subscribe::<RobotState, _>(&key, move |key, m| {
                if m.id != j {
                    drops.drop_one("robot-state", "id-mismatch", key);
                    return;
                }
                forward(&tx, &drops, Event::State(m));
            })
            .await
        }
    };
    let mut state_subs = HashMap::new();
    for j in &wanted {
        state_subs.insert(*j, subscribe_state(*j).await?);
    }
    // The exact keys heard every control period, declared so that Zenoh routes
    // each message on them without matching it against every subscription
    // (`Bus::expect`): every robot's and round obstacle's pose, this agent's
    // references, its neighbours' states and the clock.
    let mut expected = bus
        .expect(
            scenario
                .robots
                .iter()
                .map(|r| keys.robot_pose(r.id))
                .chain(round_obstacles.iter().map(|&id| keys.obstacle_pose(id)))
                .chain([keys.pose_batch()])
                .chain(ref_keys.into_iter().map(|(_, key)| key))
                .chain(wanted.iter().map(|&j| keys.robot_state(j)))
                .chain([keys.sim_clock()]),
        )
        .await?;
    {
        let (tx, drops) = (tx.clone(), bus.drops.clone());
        subs.push(
            bus.subscribe::<Adjacency, _>(&keys.config_adjacency(), move |_, m| {
                forward(&tx, &drops, Event::Adjacency(m));
            })
            .await?,
        );
    }
    tracing::info!(robots = ?opts.ids, "agent running");

    let lock = || {
        core.lock()
            .map_err(|_| anyhow::anyhow!("the agent's state lock"))
    };
    let mut watchdog = tokio::time::interval(std::time::Duration::from_millis(100));
    watchdog.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    loop {
        let (copies_due, batch_heard_at) = {
            let c = lock()?;
            (c.copies_due, c.batch_heard_at)
        };
        if batch_heard_at.is_some() {
            if let Some(sub) = pose_keys.take() {
                tracing::info!("the localizer puts whole instants on {}; not hearing the per-robot pose keys while it does", keys.pose_batch());
                let _ = sub.undeclare().await;
            }
        }
        // Biased: queued inputs are taken before the watchdog looks, so a robot
        // whose pose is waiting in the queue (the process was descheduled for a
        // moment while the clock, updated on arrival, moved on) is not called blind.
        let event = tokio::select! {
            biased;
            _ = &mut shutdown => break,
            e = rx.recv() => match e { Some(e) => e, None => break },
            // The pose batch's callback left something to do: see the top of the loop.
            _ = answered.notified() => continue,
            _ = tokio::time::sleep_until(copies_due.unwrap_or_else(Instant::now).into()), if copies_due.is_some() => {
                lock()?.put_copies_if_due(&out, Instant::now())?;
                continue;
            }
            _ = watchdog.tick() => {
                if pose_keys.is_none()
                    && batch_heard_at.is_none_or(|t| t.elapsed() >= BATCH_SILENCE)
                {
                    tracing::info!("no pose batch heard for {BATCH_SILENCE:?}; hearing the per-robot pose keys again");
                    pose_keys = Some(subscribe_pose_keys().await?);
                    lock()?.batch_heard_at = None;
                }
                lock()?.stop_the_stale(&out)?;
                continue;
            }
        };
        // Take every event already queued with this one, so that a burst (the poses
        // of a hundred robots at one instant, on their own keys) is decided on
        // everything it brings and every command goes out before any state.
        let started = Instant::now();
        let mut batch = vec![event];
        while batch.len() < 8192 {
            match rx.try_recv() {
                Ok(e) => batch.push(e),
                Err(_) => break,
            }
        }
        let wanted = {
            let mut c = lock()?;
            let taken = c.take(batch);
            c.answer(&out, taken.decisions, !rx.is_empty(), started)?;
            taken.wanted
        };
        for j in wanted.into_iter().flatten() {
            if let std::collections::hash_map::Entry::Vacant(e) = state_subs.entry(j) {
                e.insert(subscribe_state(j).await?);
                expected.extend(bus.expect([keys.robot_state(j)]).await?);
            }
        }
    }
    // The pose batch's subscriber goes first, so that nothing is decided after
    // the last copies and states; what waits is then put before the agent leaves,
    // as far as the session still takes it.
    drop(subs);
    drop(pose_keys);
    {
        let mut c = lock()?;
        let c = &mut *c;
        if let Err(e) = c.put_waiting(&out) {
            tracing::warn!("the last copies and states: {e:#}");
        }
    }
    drop(state_subs);
    drop(expected);
    drop(tokens);
    drop(foreign);
    tracing::info!(dropped = ?bus.drops.snapshot(), "agent stopping");
    Ok(())
}

/// Parses `1-4,7,9-10` into ids.
pub fn parse_ids(s: &str) -> Result<Vec<u32>, String> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        match part.split_once('-') {
            Some((a, b)) => {
                let a: u32 = a
                    .trim()
                    .parse()
                    .map_err(|_| format!("`{part}`: expected a range like 1-4"))?;
                let b: u32 = b
                    .trim()
                    .parse()
                    .map_err(|_| format!("`{part}`: expected a range like 1-4"))?;
                if a > b || b - a > 100_000 {
                    return Err(format!(
                        "`{part}`: a range from low to high, at most 100000 ids"
                    ));
                }
                out.extend(a..=b);
            }
            None => out.push(
                part.parse()
                    .map_err(|_| format!("`{part}`: expected a robot id"))?,
            ),
        }
    }
    out.sort_unstable();
    out.dedup();
    if out.is_empty() {
        return Err("no robot ids given".into());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_lists_parse() {
        assert_eq!(parse_ids("1-4,7").expect("ids"), vec![1, 2, 3, 4, 7]);
        assert_eq!(parse_ids("3").expect("ids"), vec![3]);
        assert!(parse_ids("4-1").is_err());
        assert!(parse_ids("x").is_err());
        assert!(parse_ids("").is_err());
    }

    /// Only agents' tokens naming a robot of this agent's count as taken, once
    /// each, sorted; another role's token, another namespace's, or an id that is
    /// not a number do not.
    #[test]
    fn robots_taken_are_those_another_agents_token_names() {
        let keys = Keys::new("lab/a").expect("namespace");
        let ours: HashSet<u32> = [3, 5, 7].into_iter().collect();
        let live: Vec<String> = [
            "lab/a/alive/agent/5",
            "lab/a/alive/agent/3",
            "lab/a/alive/agent/5",
            "lab/a/alive/agent/4",
            "lab/a/alive/sim-world/7",
            "lab/b/alive/agent/7",
            "lab/a/alive/agent/x",
            "lab/a/robot/7/state",
        ]
        .into_iter()
        .map(String::from)
        .collect();
        assert_eq!(taken_ids(&keys, &ours, &live), vec![3, 5]);
        assert!(taken_ids(&keys, &ours, &[]).is_empty());
        assert_eq!(robots_named(&[3]), "robot 3");
        assert_eq!(robots_named(&[3, 5]), "robots 3, 5");
    }

    fn pose(id: u32, stamp: f64, x: f64, y: f64) -> RobotPose {
        RobotPose {
            schema: SCHEMA,
            stamp,
            id,
            x,
            y,
            theta: 0.0,
            vx: 0.0,
            vy: 0.0,
            quality: 1.0,
        }
    }

    /// The options of an agent hosting `ids` at 10 Hz, with no wait for its mates.
    fn test_options(ids: Vec<u32>) -> Options {
        Options {
            ids,
            rate_hz: 10.0,
            timeouts: Timeouts::default(),
            pose_gain: 1.0,
            host_wait: std::time::Duration::ZERO,
        }
    }

    /// The core of an agent hosting robot `r` (id 1) alone, with the paper's
    /// parameters, in a scenario of the robots `scenario_ids`.
    fn robot_1_core(
        clock: socioform_net::FollowedClock,
        drops: socioform_net::Drops,
        r: Robot,
        scenario_ids: HashSet<u32>,
    ) -> Core {
        Core::new(
            Params::paper(),
            &test_options(vec![1]),
            clock,
            drops,
            HashMap::from([(1, r)]),
            World::default(),
            Arc::new(scenario_ids),
        )
    }

    fn robot() -> Robot {
        Robot {
            id: 1,
            neighbours: vec![(2, 1.0)],
            reference: None,
            last_answered: 0.0,
            mode: "waiting".into(),
            filter: PoseFilter::new(1.0),
        }
    }

    #[test]
    fn without_a_reference_the_robot_waits_and_stands() {
        let mut r = robot();
        let d = r.decide(
            &Params::paper(),
            &World::default(),
            &pose(1, 1.0, 0.0, 0.0),
            1.0,
            &Timeouts::default(),
            0,
        );
        assert_eq!(d.state.mode, "waiting");
        assert!(d.cmd.step_x == 0.0 && d.cmd.step_y == 0.0 && d.cmd.step_theta == 0.0);
    }

    #[test]
    fn a_stale_own_pose_stops_the_robot() {
        let mut r = robot();
        r.reference = Some(Reference {
            schema: SCHEMA,
            stamp: 1.0,
            group: "g".into(),
            id: 1,
            x: 1.0,
            y: 0.0,
            vx: 0.1,
            vy: 0.0,
        });
        let d = r.decide(
            &Params::paper(),
            &World::default(),
            &pose(1, 1.0, 0.0, 0.0),
            2.0,
            &Timeouts::default(),
            0,
        );
        assert_eq!(d.state.mode, "blind");
        assert_eq!((d.cmd.step_x, d.cmd.step_y), (0.0, 0.0));
        let d = r.decide(
            &Params::paper(),
            &World::default(),
            &pose(1, 2.0, 0.0, 0.0),
            2.0,
            &Timeouts::default(),
            0,
        );
        assert_ne!(d.state.mode, "blind");
        assert!(d.cmd.step_x > 0.0);
    }

    #[test]
    fn a_missing_neighbour_degrades_and_leaves_the_sum() {
        let mut r = robot();
        r.reference = Some(Reference {
            schema: SCHEMA,
            stamp: 1.0,
            group: "g".into(),
            id: 1,
            x: 0.0,
            y: 0.0,
            vx: 0.0,
            vy: 0.0,
        });
        let d = r.decide(
            &Params::paper(),
            &World::default(),
            &pose(1, 1.0, 0.0, 0.0),
            1.0,
            &Timeouts::default(),
            0,
        );
        assert_eq!(d.state.mode, "degraded");
        assert!(d.state.neighbours_heard.is_empty());
    }

    /// The robot decides on its pose estimate, and its state publishes it: a pose
    /// 1 cm from where its last command carried it moves the estimate a fifth of
    /// that at the default gain; a pose 0.3 m off is taken as heard.
    #[test]
    fn the_robot_decides_on_its_pose_estimate_and_publishes_it() {
        let p = Params::paper();
        let t = Timeouts::default();
        let mut r = robot();
        r.filter = PoseFilter::new(socioform_core::estimate::DEFAULT_GAIN);
        r.reference = Some(reference(0.0));
        let first = r.decide(&p, &World::default(), &pose(1, 0.0, 0.0, 0.0), 0.0, &t, 0);
        assert_eq!((first.state.x, first.state.y), (0.0, 0.0));
        let walked = first.cmd.step();
        assert!(walked.step_x > 0.0, "{walked:?}");
        let (predicted, _) =
            socioform_core::walking::integrate(&Pose::new(0.0, 0.0, 0.0), &walked, 0.1);
        let heard = pose(1, 0.1, predicted.x + 0.01, predicted.y);
        let second = r.decide(&p, &World::default(), &heard, 0.1, &t, 0);
        assert!(
            (second.state.x - (predicted.x + 0.002)).abs() < 1e-12,
            "{} against {}",
            second.state.x,
            predicted.x
        );
        assert!((second.state.y - predicted.y).abs() < 1e-12);
        let far = pose(1, 0.2, 0.3, 0.0);
        let third = r.decide(&p, &World::default(), &far, 0.2, &t, 0);
        assert_eq!((third.state.x, third.state.y), (0.3, 0.0));
    }

    fn reference(stamp: f64) -> Reference {
        Reference {
            schema: SCHEMA,
            stamp,
            group: "g".into(),
            id: 1,
            x: 1.0,
            y: 0.0,
            vx: 0.1,
            vy: 0.0,
        }
    }

    /// A pose batch can reach the agent before the simulation clock's tick of
    /// the same instant (another link, or a subscription the simulator learnt of
    /// later): the robot is then called blind against the wall clock. While the
    /// simulator gathers the lab it puts the same instant again and again, and the
    /// robot must be decided again on it once the clock is heard, not stay blind
    /// until the instants move on (seen in a paper run: all four robots blind for
    /// the whole 60 s gather).
    #[test]
    fn a_robot_called_blind_before_the_clock_was_heard_is_decided_again_on_the_same_instant() {
        let clock = socioform_net::FollowedClock::default();
        let mut r = robot();
        r.reference = Some(reference(0.0));
        let mut core = robot_1_core(
            clock.clone(),
            socioform_net::Drops::default(),
            r,
            HashSet::from([1]),
        );
        let instant = |core: &mut Core| core.take_batch(vec![pose(1, 0.0, 0.0, 0.0)], Vec::new());
        let first = instant(&mut core);
        assert_eq!(first.decisions.len(), 1);
        assert_eq!(first.decisions[0].state.mode, "blind", "no clock heard yet");
        assert!(clock.tick(0.0, 4.0, false));
        let again = instant(&mut core);
        assert_eq!(
            again.decisions.len(),
            1,
            "the same instant is decided again"
        );
        assert_ne!(again.decisions[0].state.mode, "blind");
        // A robot that is not blind answers an instant once.
        assert!(instant(&mut core).decisions.is_empty());
    }

    /// An obstacle's pose older than the one in use (the localizer's per-obstacle
    /// copy of an instant, heard after the next instant's batch) does not move it
    /// back, and is no drop: a clean run counts none.
    #[test]
    fn an_older_obstacle_pose_is_let_go_without_a_drop() {
        let clock = socioform_net::FollowedClock::default();
        assert!(clock.tick(5.0, 1.0, false));
        let drops = socioform_net::Drops::default();
        let mut core = robot_1_core(clock, drops.clone(), robot(), HashSet::from([1]));
        let obstacle = |stamp: f64, x: f64| ObstaclePose {
            schema: SCHEMA,
            stamp,
            id: 7,
            x,
            y: 0.0,
            radius: 0.15,
        };
        core.take_batch(Vec::new(), vec![obstacle(2.0, 1.0)]);
        core.take(vec![Event::Obstacle(obstacle(1.9, 4.0))]);
        let at = |core: &Core| match core.world.obstacles.get(&7) {
            Some(Obstacle::Circle { center, .. }) => center.x,
            other => panic!("obstacle 7: {other:?}"),
        };
        assert_eq!(at(&core), 1.0, "the older pose does not move it back");
        assert_eq!(drops.total(), 0, "{:?}", drops.snapshot());
        core.take(vec![Event::Obstacle(obstacle(2.1, 2.0))]);
        assert_eq!(at(&core), 2.0, "a newer pose moves it");
    }

    fn state(id: u32, stamp: f64) -> RobotState {
        RobotState {
            schema: SCHEMA,
            stamp,
            id,
            x: 0.0,
            y: 0.0,
            theta: 0.0,
            ex: 0.3,
            ey: 0.0,
            vx: 0.0,
            vy: 0.0,
            ix: 0.0,
            iy: 0.0,
            mode: "tracking".into(),
            neighbours_heard: vec![1],
            dropped: 0,
        }
    }

    #[test]
    fn a_stale_reference_is_held_still() {
        let mut r = robot();
        r.neighbours.clear();
        r.reference = Some(reference(1.0));
        let t = Timeouts::default();
        let fresh = r.decide(
            &Params::paper(),
            &World::default(),
            &pose(1, 1.5, 0.0, 0.0),
            1.5,
            &t,
            0,
        );
        assert_eq!(fresh.state.mode, "tracking");
        assert!(
            (fresh.state.ix - 0.1).abs() < 1e-12,
            "ṙ^d followed while fresh"
        );
        let held = r.decide(
            &Params::paper(),
            &World::default(),
            &pose(1, 2.5, 0.0, 0.0),
            2.5,
            &t,
            0,
        );
        assert_eq!(held.state.mode, "holding");
        assert_eq!((held.state.ix, held.state.iy), (0.0, 0.0), "ṙ^d = 0");
        // Held at the last reference, not extrapolated: the error is r − r^d.
        assert!((held.state.ex + 1.0).abs() < 1e-12, "ex {}", held.state.ex);
        let back = r.decide(
            &Params::paper(),
            &World::default(),
            &pose(1, 2.5, 0.0, 0.0),
            2.5,
            &t,
            0,
        );
        assert_eq!(back.state.mode, "holding", "until a fresh reference comes");
        r.reference = Some(reference(2.5));
        let back = r.decide(
            &Params::paper(),
            &World::default(),
            &pose(1, 2.5, 0.0, 0.0),
            2.5,
            &t,
            0,
        );
        assert_eq!(back.state.mode, "tracking");
    }

    #[test]
    fn a_neighbours_error_is_carried_to_the_instant_of_its_newest_pose() {
        let t = Timeouts::default();
        // Its state of the instant before: at x = 20.0 with r^d at 19.7 (error 0.3),
        // walking east at 0.1 m/s; seen 0.1 s later at 20.05, where r^d is 19.71.
        let mut s = state(2, 4.9);
        s.x = 20.0;
        s.ix = 0.1;
        let near = |e: Vec2, x: f64| (e - Vec2::new(x, 0.0)).norm() < 1e-12;
        let e = neighbour_error(&s, Some(&pose(2, 5.0, 20.05, 0.0)), 5.0, 1.0, &t);
        assert!(near(e, 0.34), "{e}");
        assert!(
            near(neighbour_error(&s, None, 5.0, 1.0, &t), 0.3),
            "no pose: as reported"
        );
        for older in [4.8, 4.9] {
            let e = neighbour_error(&s, Some(&pose(2, older, 25.0, 0.0)), 5.0, 1.0, &t);
            assert!(near(e, 0.3), "a pose no newer than the state: {e}");
        }
        let far = pose(2, 4.9 + t.neighbour + 0.1, 25.0, 0.0);
        assert!(
            near(neighbour_error(&s, Some(&far), far.stamp, 1.0, &t), 0.3),
            "beyond the timeout"
        );
        for mode in ["waiting", "blind"] {
            let mut undecided = s.clone();
            undecided.mode = mode.into();
            let e = neighbour_error(&undecided, Some(&pose(2, 5.0, 20.05, 0.0)), 5.0, 1.0, &t);
            assert!(near(e, 0.3), "{mode}: as reported");
        }
        // At a gain below 1 the position is the state's carried at the velocity
        // heard, moved that much of the way to the pose: here the pose heard says
        // it walks at 0.3 m/s, so it is predicted at 20.03, and at gain 0.2 taken
        // at 20.034 (r^d 19.71: error 0.324).
        let mut walking = pose(2, 5.0, 20.05, 0.0);
        walking.vx = 0.3;
        let e = neighbour_error(&s, Some(&walking), 5.0, 0.2, &t);
        assert!(near(e, 0.324), "gain 0.2: {e}");
        // Of a later instant than the one decided on: not carried to.
        let ahead = neighbour_error(&s, Some(&pose(2, 5.1, 20.06, 0.0)), 5.0, 1.0, &t);
        assert!(near(ahead, 0.3), "a pose ahead of the decision's: {ahead}");
        // Degraded (a neighbour that misses one of its own) decided too.
        let mut degraded = s.clone();
        degraded.mode = "degraded".into();
        let e = neighbour_error(&degraded, Some(&pose(2, 5.0, 20.05, 0.0)), 5.0, 1.0, &t);
        assert!(near(e, 0.34), "degraded: {e}");
        // Holding its reference still (ṙ^d = 0, published as ix = 0): r^d stays.
        let mut holding = s.clone();
        holding.mode = "holding".into();
        holding.ix = 0.0;
        let e = neighbour_error(&holding, Some(&pose(2, 5.0, 20.05, 0.0)), 5.0, 1.0, &t);
        assert!(near(e, 0.35), "holding: {e}");
        let mut broken = s.clone();
        broken.ix = f64::MAX;
        let e = neighbour_error(&broken, Some(&pose(2, 5.0, -f64::MAX, 0.0)), 5.0, 1.0, &t);
        assert!(near(e, 0.3), "not finite: as reported, {e}");

        // A decision takes the carried error: the same as from a state of the
        // robot's own instant that reports it.
        let mut r = robot();
        r.reference = Some(reference(5.0));
        let mut lagging = World::default();
        lagging.states.insert(2, s.clone());
        lagging.poses.insert(2, pose(2, 5.0, 20.05, 0.0));
        let mut current = World::default();
        let mut now = s.clone();
        now.stamp = 5.0;
        now.x = 20.05;
        now.ex = 0.34;
        current.states.insert(2, now);
        current.poses.insert(2, pose(2, 5.0, 20.05, 0.0));
        // Off its reference sideways, so that the neighbour's error turns the
        // command, not only lengthens it past the top speed.
        let own = pose(1, 5.0, 1.0, 0.5);
        let a = r
            .clone()
            .decide(&Params::paper(), &lagging, &own, 5.0, &t, 0);
        let b = r
            .clone()
            .decide(&Params::paper(), &current, &own, 5.0, &t, 0);
        assert!(
            (a.state.vx - b.state.vx).abs() < 1e-12 && (a.state.vy - b.state.vy).abs() < 1e-12,
            "{:?} against {:?}",
            (a.state.vx, a.state.vy),
            (b.state.vx, b.state.vy)
        );
        lagging.poses.remove(&2);
        let c = r.decide(&Params::paper(), &lagging, &own, 5.0, &t, 0);
        assert!(
            (c.state.vx - a.state.vx).abs() > 1e-3,
            "the lagging error differs"
        );
    }

    #[test]
    fn a_stale_neighbour_leaves_the_sum_until_it_returns() {
        let mut r = robot();
        r.reference = Some(reference(5.0));
        let t = Timeouts::default();
        let mut world = World::default();
        world.states.insert(2, state(2, 5.0));
        let heard = r.decide(
            &Params::paper(),
            &world,
            &pose(1, 5.0, 1.0, 0.0),
            5.0,
            &t,
            0,
        );
        assert_eq!(heard.state.mode, "tracking");
        assert_eq!(heard.state.neighbours_heard, vec![2]);
        world.states.insert(2, state(2, 5.0 - t.neighbour - 0.1));
        r.reference = Some(reference(5.0));
        let stale = r.decide(
            &Params::paper(),
            &world,
            &pose(1, 5.0, 1.0, 0.0),
            5.0,
            &t,
            0,
        );
        assert_eq!(stale.state.mode, "degraded");
        assert!(stale.state.neighbours_heard.is_empty());
        // Out of the sum: the command is that of a robot without neighbours.
        let mut alone = robot();
        alone.neighbours.clear();
        alone.reference = Some(reference(5.0));
        let d = alone.decide(
            &Params::paper(),
            &World::default(),
            &pose(1, 5.0, 1.0, 0.0),
            5.0,
            &t,
            0,
        );
        assert_eq!(
            (stale.cmd.step_x, stale.cmd.step_y),
            (d.cmd.step_x, d.cmd.step_y)
        );
        assert_ne!(
            (heard.cmd.step_x, heard.cmd.step_y),
            (d.cmd.step_x, d.cmd.step_y)
        );
        world.states.insert(2, state(2, 5.0));
        let back = r.decide(
            &Params::paper(),
            &world,
            &pose(1, 5.0, 1.0, 0.0),
            5.0,
            &t,
            0,
        );
        assert_eq!(back.state.mode, "tracking");
    }

    #[test]
    fn a_stale_pose_of_another_robot_is_inflated_for_a_bounded_time() {
        let r = robot();
        let p = Params::paper();
        let t = Timeouts::default();
        let mut world = World::default();
        world.poses.insert(3, pose(3, 10.0, 2.0, 0.0));
        let near = Vec2::new(1.5, 0.0);
        let fresh = r.avoided(&p, &Crowd::of(&world), near, 10.0 + t.other_pose * 0.5, &t);
        assert_eq!(fresh.len(), 1);
        assert_eq!(fresh[0].inflation, 0.0);
        let age = t.other_pose + 1.0;
        let stale = r.avoided(&p, &Crowd::of(&world), near, 10.0 + age, &t);
        assert_eq!(stale.len(), 1);
        assert_eq!(
            stale[0].position,
            Vec2::new(2.0, 0.0),
            "at its last position"
        );
        assert!((stale[0].inflation - age * p.max_speed()).abs() < 1e-12);
        let mut worst: f64 = 0.0;
        for k in 0..200 {
            let a = k as f64 * 0.05;
            for o in r.avoided(&p, &Crowd::of(&world), near, 10.0 + a, &t) {
                worst = worst.max(o.inflation);
            }
        }
        assert!(
            worst <= t.other_pose_forget * p.max_speed() + 1e-12,
            "{worst}"
        );
        assert!(r
            .avoided(
                &p,
                &Crowd::of(&world),
                near,
                10.0 + t.other_pose_forget + 0.01,
                &t
            )
            .is_empty());
        // Beyond the interaction radius (and its inflation) it is left out.
        let far = Vec2::new(2.0 + p.interaction_radius() + 0.01, 0.0);
        assert!(r.avoided(&p, &Crowd::of(&world), far, 10.0, &t).is_empty());
    }

    /// The scan of the pose map that `Crowd` replaced, kept as the reference.
    fn avoided_by_the_pose_map(
        r: &Robot,
        p: &Params,
        world: &World,
        own: Vec2,
        stamp: f64,
        t: &Timeouts,
    ) -> Vec<OtherRobot> {
        let (speed, range) = (p.max_speed(), p.interaction_radius());
        let mut others = Vec::new();
        for (&j, q) in &world.poses {
            if j == r.id {
                continue;
            }
            let age = (stamp - q.stamp).max(0.0);
            if age > t.other_pose_forget {
                continue;
            }
            let inflation = if age > t.other_pose { age * speed } else { 0.0 };
            let position = Vec2::new(q.x, q.y);
            if (position - own).norm() - inflation > range {
                continue;
            }
            let v = Vec2::new(q.vx, q.vy);
            let intent = match world.states.get(&j) {
                Some(s)
                    if r.neighbours.iter().any(|&(k, _)| k == j)
                        && (stamp - s.stamp).abs() <= t.neighbour =>
                {
                    Vec2::new(s.ix, s.iy)
                }
                _ => v,
            };
            others.push(OtherRobot {
                position,
                velocity: v,
                intent,
                inflation,
            });
        }
        others
    }

    #[test]
    fn the_crowd_keeps_what_the_pose_map_kept() {
        use socioform_core::rng::SplitMix;
        let p = Params::paper();
        let t = Timeouts::default();
        let range = p.interaction_radius();
        let mut rng = SplitMix::new(7);
        let mut u = move |lo: f64, hi: f64| lo + (hi - lo) * rng.next_f64();
        let key = |o: &OtherRobot| (o.position.x, o.position.y);
        let mut kept_total = 0;
        for world_no in 0..300 {
            let mut r = robot();
            r.neighbours = (2..12).map(|j| (j, 1.0)).collect();
            let mut world = World::default();
            let own = Vec2::new(u(-5.0, 5.0), u(-5.0, 5.0));
            let stamp = 100.0;
            for id in 1..=120u32 {
                // Ages across fresh, stale (inflated) and forgotten; some
                // robots exactly at the edge of their reach.
                let age = match id % 4 {
                    0 => u(0.0, t.other_pose),
                    1 => u(t.other_pose, t.other_pose_forget),
                    2 => u(0.0, t.other_pose_forget * 1.2),
                    _ => 0.0,
                };
                let inflation = if age > t.other_pose {
                    age * p.max_speed()
                } else {
                    0.0
                };
                let at = if id % 10 == 0 {
                    let a = u(0.0, std::f64::consts::TAU);
                    own + Vec2::new(a.cos(), a.sin()) * (range + inflation)
                } else {
                    own + Vec2::new(u(-2.0 * range, 2.0 * range), u(-2.0 * range, 2.0 * range))
                };
                let mut q = pose(id, stamp - age, at.x, at.y);
                q.vx = u(-0.1, 0.1);
                q.vy = u(-0.1, 0.1);
                world.poses.insert(id, q);
                if id % 3 != 0 {
                    let mut s = state(id, stamp - u(0.0, 2.0 * t.neighbour));
                    s.ix = u(-0.1, 0.1);
                    s.iy = u(-0.1, 0.1);
                    world.states.insert(id, s);
                }
            }
            let mut want = avoided_by_the_pose_map(&r, &p, &world, own, stamp, &t);
            let mut got = r.avoided(&p, &Crowd::of(&world), own, stamp, &t);
            want.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap());
            got.sort_by(|a, b| key(a).partial_cmp(&key(b)).unwrap());
            assert_eq!(got, want, "world {world_no}");
            kept_total += got.len();
        }
        // The worlds put robots both in and out of reach.
        assert!(kept_total > 300 && kept_total < 300 * 100, "{kept_total}");
    }

    /// An agent hosting formation mates keeps in its world the state of each
    /// hosted robot that a hosted robot hears, as it puts it (it does not hear
    /// its own robots' state keys), the newest winning; not the states of hosted
    /// robots that no hosted robot hears, which a subscription would not have
    /// brought either; and a run-time adjacency adds the mates it names.
    #[test]
    fn hosted_mates_states_are_kept_as_they_are_put() {
        let opts = test_options(vec![1, 2, 4]);
        let with = |id: u32, neighbours: Vec<(u32, f64)>| Robot {
            id,
            neighbours,
            ..robot()
        };
        let mut core = Core::new(
            Params::paper(),
            &opts,
            socioform_net::FollowedClock::default(),
            socioform_net::Drops::default(),
            HashMap::from([
                (1, with(1, vec![(2, 1.0)])),
                (2, with(2, vec![(3, 1.0)])),
                (4, with(4, vec![])),
            ]),
            World::default(),
            Arc::new(HashSet::from([1, 2, 3, 4])),
        );
        assert_eq!(core.own_heard, HashSet::from([2]));
        for id in [1, 2, 4] {
            core.keep_own_state(&state(id, 5.0));
        }
        let kept: BTreeMap<u32, f64> = core
            .world
            .states
            .iter()
            .map(|(&id, s)| (id, s.stamp))
            .collect();
        assert_eq!(kept, BTreeMap::from([(2, 5.0)]));
        core.keep_own_state(&state(2, 4.0));
        assert_eq!(
            core.world.states[&2].stamp, 5.0,
            "an older state does not win"
        );
        core.keep_own_state(&state(2, 6.0));
        assert_eq!(core.world.states[&2].stamp, 6.0);
        // What a subscription would have refused is not kept either: a state that
        // would not decode, or one ahead of the clock.
        let mut bad = state(2, 7.0);
        bad.ex = f64::NAN;
        core.keep_own_state(&bad);
        core.keep_own_state(&state(2, 1e11));
        assert_eq!(core.world.states[&2].stamp, 6.0);

        // Robot 4 comes to hear robot 1.
        let mut g = vec![vec![0.0; 4]; 4];
        g[0][1] = 1.0;
        g[1][2] = 1.0;
        g[3][0] = 1.0;
        let taken = core.take(vec![Event::Adjacency(Adjacency {
            schema: SCHEMA,
            stamp: 1.0,
            ids: vec![1, 2, 3, 4],
            adjacency: g,
        })]);
        assert_eq!(
            taken.wanted,
            Some(vec![3]),
            "only the mates not hosted here"
        );
        assert_eq!(core.own_heard, HashSet::from([1, 2]));
        core.keep_own_state(&state(1, 7.0));
        assert_eq!(core.world.states[&1].stamp, 7.0);
    }

    /// A robot answered on a wall-clock stamp before the simulation clock was heard
    /// (or before a simulator started again from 0) is decided again on the
    /// clock's instants: the stamp it last answered is ahead of the clock now.
    #[test]
    fn a_robot_answered_ahead_of_the_clock_is_decided_again() {
        let clock = socioform_net::FollowedClock::default();
        let wall = socioform_net::clock::wall_now();
        let mut r = robot();
        r.reference = Some(reference(wall));
        let mut core = robot_1_core(
            clock.clone(),
            socioform_net::Drops::default(),
            r,
            HashSet::from([1]),
        );
        let first = core.take_batch(vec![pose(1, wall, 0.0, 0.0)], Vec::new());
        assert_eq!(first.decisions.len(), 1);
        assert_eq!(first.decisions[0].cmd.answers, wall);
        assert!(clock.tick(0.0, 4.0, true));
        for k in 1..=3 {
            let t = 0.1 * k as f64;
            let taken = core.take_batch(vec![pose(1, t, 0.0, 0.0)], Vec::new());
            assert_eq!(taken.decisions.len(), 1, "the instant {t} is decided");
            assert_eq!(taken.decisions[0].cmd.answers, t);
        }
    }

    fn graph(stamp: f64, ids: Vec<u32>) -> Adjacency {
        let n = ids.len();
        let mut adjacency = vec![vec![0.0; n]; n];
        adjacency[0][n - 1] = 1.0;
        Adjacency {
            schema: SCHEMA,
            stamp,
            ids,
            adjacency,
        }
    }

    /// A run-time adjacency naming a robot the scenario does not hold is dropped
    /// whole (no neighbour that never comes, no subscription for it); one stamped
    /// ahead of the clock (wall time, before a simulation clock was heard) gives
    /// way to a later graph on the clock's time.
    #[test]
    fn a_run_time_adjacency_names_only_the_scenarios_robots_and_gives_way_to_the_clock() {
        let clock = socioform_net::FollowedClock::default();
        let drops = socioform_net::Drops::default();
        let mut core = robot_1_core(
            clock.clone(),
            drops.clone(),
            robot(),
            HashSet::from([1, 2, 3]),
        );
        let taken = core.take(vec![Event::Adjacency(graph(1.0, vec![1, 2, 9]))]);
        assert_eq!(taken.wanted, None);
        assert_eq!(drops.total(), 1, "{:?}", drops.snapshot());
        assert_eq!(core.robots[&1].neighbours, robot().neighbours);

        let wall = socioform_net::clock::wall_now();
        let taken = core.take(vec![Event::Adjacency(graph(wall, vec![1, 2]))]);
        assert_eq!(taken.wanted, Some(vec![2]));
        assert_eq!(core.robots[&1].neighbours, vec![(2, 1.0)]);
        assert!(clock.tick(5.0, 1.0, true));
        let taken = core.take(vec![Event::Adjacency(graph(5.0, vec![1, 3]))]);
        assert_eq!(taken.wanted, Some(vec![3]), "the clock's graph is taken");
        assert_eq!(core.robots[&1].neighbours, vec![(3, 1.0)]);
        assert_eq!(drops.total(), 1, "{:?}", drops.snapshot());
    }

    #[test]
    fn a_run_time_adjacency_replaces_the_neighbours() {
        let mut r = robot();
        let g = Adjacency {
            schema: SCHEMA,
            stamp: 1.0,
            ids: vec![1, 2, 3],
            adjacency: vec![vec![0.0, 0.0, 2.0], vec![0.0; 3], vec![0.0; 3]],
        };
        assert!(r.set_neighbours(&g));
        assert_eq!(r.neighbours, vec![(3, 2.0)]);
        let other = Adjacency {
            ids: vec![5, 6],
            adjacency: vec![vec![0.0; 2]; 2],
            ..g
        };
        assert!(!r.set_neighbours(&other));
        assert_eq!(r.neighbours, vec![(3, 2.0)]);
    }

    #[test]
    fn timeouts_are_checked() {
        assert!(Timeouts::default().check().is_ok());
        let bad = Timeouts {
            own_pose: f64::NAN,
            ..Timeouts::default()
        };
        assert!(bad.check().is_err());
        let bad = Timeouts {
            other_pose: 5.0,
            other_pose_forget: 1.0,
            ..Timeouts::default()
        };
        assert!(bad.check().is_err());
    }
}
