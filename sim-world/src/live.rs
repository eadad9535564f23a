//! The live lab: `sim-world run --live`. The simulator stands in for the robots of
//! a networked lab: it integrates the walking commands the `agent` processes send,
//! publishes ground truth and (with `localization = truth`) the poses the vision
//! module would, and drives the simulation clock on `<ns>/sim/clock` that every
//! process follows.
//!
//! Each step of `dt` simulated seconds takes `dt / time_scale` wall seconds. At the
//! start of step k the simulator publishes the clock, the poses (or the camera
//! frame) and then the truth of instant t_k, through publishers declared once;
//! the agents answer with commands stamped `answers = t_k`; the simulator waits
//! for those answers within the step's wall time, and past it up to
//! `answer_wait` for the robots that answer in time (a lab too slow
//! for the time scale slows the clock rather than act on older commands), then
//! walks every robot for dt with its newest command. A robot whose newest command
//! is older than `cmd_timeout` stands, as its own safety layer would.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Context;
use socioform_core::scenario::Scenario;
use socioform_core::social_force::Obstacle;
use socioform_core::walking::StepCommand;
use socioform_net::Bus;
use socioform_wire::{
    Clock, CmdBatch, Keys, ObstaclePose, PoseBatch, RobotPose, RobotState, StepCmd, SCHEMA,
};
use tokio::sync::Notify;

use crate::bench::SplitMix;
use crate::metrics::{Recorder, Report};
use crate::plot;
use crate::run::{trajectory_plot, write_json_atomic, TrajectoryWriter};
use crate::world::World;

/// Options of a live run.
pub struct LiveOptions {
    pub out: std::path::PathBuf,
    /// Simulated seconds per wall second.
    pub time_scale: f64,
    /// Standard deviation of the position noise on published poses (m).
    pub pose_noise_m: f64,
    /// Standard deviation of the heading noise on published poses (degrees).
    pub pose_noise_deg: f64,
    /// How long to wait for every agent to be ready before starting anyway (wall s).
    pub wait_for_lab: f64,
    /// A robot with no command newer than this stands (simulated s).
    pub cmd_timeout: f64,
    /// How long a step waits past its pace for the commands of the robots whose
    /// answer is due and came in time the last time it was (wall s): a lab that
    /// cannot answer within the pace of a high time scale slows the clock instead
    /// of walking its robots on the older commands, which would put a delay in the
    /// control loop that a run at real time does not have. A robot that did not
    /// answer its due instant in time (its agent gone, paused, cut off, its answers
    /// slower than this) is not waited for, so a robot lost costs one such wait
    /// each time. 0 keeps the pace whatever comes.
    pub answer_wait: f64,
    /// "truth" (poses from ground truth) or "vision" (poses come from vlm-server).
    pub localization: String,
    pub plot: bool,
    pub seed: u64,
    /// Windows (start, length; simulated s) in which no pose is published: the
    /// localization source falls silent, for fault tests and rehearsals.
    pub pose_outages: Vec<(f64, f64)>,
    /// The scenario's text, kept in the recording so `sim-world score` can re-score it.
    pub source: Option<crate::record::ScenarioSource>,
    /// Also serve the recorded channels to Foxglove (the live view).
    pub tee: Option<Box<dyn socioform_record::Tee>>,
}

#[derive(Default)]
struct Inbox {
    cmds: HashMap<u32, StepCmd>,
    modes: HashMap<u32, String>,
    /// Per robot, the newest pose stamp answered by a command that came in a
    /// command batch: the per-robot copy of that command, or of an older one,
    /// which the agent puts after its batch, brings nothing new.
    batched: HashMap<u32, f64>,
    /// Per robot, the interval between the instants its last two commands answer:
    /// its agent's rhythm (every instant, or every few when it decides at a lower
    /// rate than the simulation steps).
    gaps: HashMap<u32, f64>,
}

impl Inbox {
    /// Whether robot `id`'s newest command answers instant `t`.
    fn answered(&self, id: u32, t: f64) -> bool {
        self.cmds.get(&id).is_some_and(|c| c.answers >= t - 1e-9)
    }

    /// Whether robot `id`'s answer to instant `t` is due by its rhythm ([`due`]).
    fn due(&self, id: u32, t: f64, dt: f64) -> bool {
        self.cmds
            .get(&id)
            .is_some_and(|c| due(c.answers, self.gaps.get(&id).copied(), t, dt))
    }
}

/// Whether a robot's answer to instant `t` is due: its newest command answers
/// the instant one of its own intervals (`gap`, the last seen between two of its
/// answers; one step `dt` when not known yet) before `t`. A robot that missed that
/// instant, or whose agent answers only every few instants and not this one, is
/// not due.
fn due(newest: f64, gap: Option<f64>, t: f64, dt: f64) -> bool {
    let gap = gap.unwrap_or(dt).max(dt);
    (t - (newest + gap)).abs() <= 0.5 * dt
}

/// Where a command was heard: on its robot's own key or in an agent's batch.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum CmdSource {
    OwnKey,
    Batch,
}

/// Takes the commands heard into the inbox: one of a known robot, answering an
/// instant already published, and not older than the one held. The copy on a
/// robot's own key of a command already taken from a batch is let go without a
/// drop: an agent hosting several robots puts its copies `COPY_DEFER` after the
/// batch, so when it decides faster than that (a high time-scale) the copies of
/// one decision arrive after the next decision's batch, and are no fault.
struct CmdTaker {
    inbox: Arc<Mutex<Inbox>>,
    arrived: Arc<Notify>,
    drops: socioform_net::Drops,
    known: std::collections::HashSet<u32>,
    /// The current simulated time.
    now_bits: Arc<std::sync::atomic::AtomicU64>,
}

impl CmdTaker {
    /// A command on `<ns>/robot/<key_id>/cmd`: one whose id is not the key's is
    /// an `id-mismatch` drop, as the agents count a pose on another robot's key.
    fn take_own_key(&self, key_id: Option<u32>, key: &str, m: StepCmd) {
        if key_id != Some(m.id) {
            self.drops.drop_one("step-cmd", "id-mismatch", key);
            return;
        }
        self.take(CmdSource::OwnKey, key, m);
    }

    fn take(&self, source: CmdSource, key: &str, m: StepCmd) {
        let kind = match source {
            CmdSource::OwnKey => "step-cmd",
            CmdSource::Batch => "cmd-batch",
        };
        if !self.known.contains(&m.id) {
            self.drops.drop_one(kind, "unknown-id", key);
            return;
        }
        let now = f64::from_bits(self.now_bits.load(std::sync::atomic::Ordering::Relaxed));
        if m.answers > now + 1e-6 {
            self.drops.drop_one(kind, "future-stamp", key);
            return;
        }
        if let Ok(mut g) = self.inbox.lock() {
            if source == CmdSource::OwnKey && g.batched.get(&m.id).is_some_and(|&b| m.answers <= b)
            {
                return;
            }
            if g.cmds.get(&m.id).is_none_or(|old| m.answers >= old.answers) {
                if source == CmdSource::Batch {
                    g.batched.insert(m.id, m.answers);
                }
                if let Some(old) = g.cmds.get(&m.id) {
                    if m.answers > old.answers + 1e-9 {
                        let gap = m.answers - old.answers;
                        g.gaps.insert(m.id, gap);
                    }
                }
                g.cmds.insert(m.id, m);
            } else {
                self.drops.drop_one(kind, "stale", key);
            }
        }
        self.arrived.notify_one();
    }
}

fn gauss(rng: &mut SplitMix) -> f64 {
    let u1 = rng.next_f64().max(1e-12);
    let u2 = rng.next_f64();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Runs the scenario live until it ends or `shutdown` resolves, and writes the same
/// outputs as the in-process run.
pub async fn run_live(
    bus: Bus,
    keys: Keys,
    scenario: Scenario,
    mut opts: LiveOptions,
    shutdown: impl std::future::Future<Output = ()>,
) -> anyhow::Result<Report> {
    crate::run::prepare_out(&opts.out)?;
    let recording = crate::record::LiveRecording::start(
        &bus,
        &keys,
        &opts.out,
        opts.source.as_ref(),
        &opts.localization,
        scenario.robots.len(),
        opts.tee.take(),
    )
    .await?;
    let ids: Vec<u32> = scenario.robots.iter().map(|r| r.id).collect();
    let params = scenario.params.clone();
    let inbox = Arc::new(Mutex::new(Inbox::default()));
    let arrived = Arc::new(Notify::new());
    let _token = bus.alive(&keys.alive("sim-world", "0")).await?;
    let known: std::collections::HashSet<u32> = ids.iter().copied().collect();
    // The current simulated time, for the command subscriber: a command that
    // answers an instant not yet published is dropped.
    let now_bits = Arc::new(std::sync::atomic::AtomicU64::new(0f64.to_bits()));
    let taker = Arc::new(CmdTaker {
        inbox: inbox.clone(),
        arrived: arrived.clone(),
        drops: bus.drops.clone(),
        known: known.clone(),
        now_bits: now_bits.clone(),
    });
    let _cmd_sub = {
        let (taker, k) = (taker.clone(), keys.clone());
        bus.subscribe::<StepCmd, _>(&keys.robot_cmd_all(), move |key, m| {
            taker.take_own_key(k.id_at(key, 1), key, m);
        })
        .await?
    };
    // The commands of an agent hosting several robots, in one message each
    // decision; the same commands follow on the per-robot keys.
    let _cmd_batch_sub = {
        let taker = taker.clone();
        bus.subscribe::<CmdBatch, _>(&keys.cmd_batch_all(), move |key, m| {
            for c in m.cmds {
                taker.take(CmdSource::Batch, key, c);
            }
        })
        .await?
    };
    let _state_sub = {
        let (inbox, known) = (inbox.clone(), known.clone());
        bus.subscribe::<RobotState, _>(&keys.robot_state_all(), move |_, m| {
            if known.contains(&m.id) {
                if let Ok(mut g) = inbox.lock() {
                    g.modes.insert(m.id, m.mode);
                }
            }
        })
        .await?
    };
    // Every robot's command and state keys, declared so that Zenoh routes them
    // without matching each message against every subscription (`Bus::expect`).
    let _expected = bus
        .expect(
            ids.iter()
                .flat_map(|&id| [keys.robot_cmd(id), keys.robot_state(id)]),
            // (the batches' keys are one per agent process, not known in advance)
        )
        .await?;

    let mut world = World::new(scenario);
    let mut recorder = Recorder::new(&world);
    recording.truth(&world)?;
    let mut csv = TrajectoryWriter::create(&opts.out.join("trajectories.csv"))?;
    let mut samples: Vec<Vec<(f64, f64, f64, f64)>> = vec![Vec::new(); ids.len()];
    let mut rng = SplitMix::new(opts.seed);
    let publishers = InstantPublishers::declare(&bus, &keys, &world).await?;
    let mut vision = if opts.localization == "vision" {
        Some(crate::vision::LiveVision::start(&bus, &keys, &world, opts.seed).await?)
    } else {
        None
    };
    let dt = world.scenario.dt;
    let pace = Duration::from_secs_f64(dt / opts.time_scale);
    let answer_wait = pace.max(Duration::from_secs_f64(opts.answer_wait.max(0.0)));
    let steps = (world.scenario.duration / dt).ceil() as u64;
    let sample_every = ((world.scenario.sample_period / dt).round() as u64).max(1);
    let paths_end = world.scenario.paths_end();
    let settle = world.scenario.settle_time;
    tokio::pin!(shutdown);

    // Gather: publish the instant t = 0 until every agent has a reference and a pose.
    let gather_until = Instant::now() + Duration::from_secs_f64(opts.wait_for_lab.max(0.0));
    tracing::info!(
        robots = ids.len(),
        wait_s = opts.wait_for_lab,
        "waiting for the lab to gather"
    );
    let mut interrupted = false;
    loop {
        publish_instant(
            &bus,
            &publishers,
            &world,
            &opts,
            &mut rng,
            false,
            vision.as_mut(),
        )
        .await?;
        let ready = inbox
            .lock()
            .map(|g| {
                ids.iter().all(|id| {
                    g.modes
                        .get(id)
                        .is_some_and(|m| m != "waiting" && m != "blind")
                })
            })
            .unwrap_or(false);
        if ready {
            tracing::info!("every agent is ready; the clock starts");
            break;
        }
        if Instant::now() >= gather_until {
            let missing: Vec<u32> = inbox
                .lock()
                .map(|g| {
                    ids.iter()
                        .copied()
                        .filter(|id| {
                            g.modes
                                .get(id)
                                .is_none_or(|m| m == "waiting" || m == "blind")
                        })
                        .collect()
                })
                .unwrap_or_default();
            tracing::warn!(
                ?missing,
                waited_s = opts.wait_for_lab,
                "not every agent is ready; starting anyway"
            );
            break;
        }
        tokio::select! {
            _ = &mut shutdown => { interrupted = true; break; }
            _ = tokio::time::sleep(Duration::from_millis(100)) => {}
        }
    }

    keep(&world, &mut samples);
    csv.sample(&world)?;
    let mut pace_log = PaceLog::new(opts.time_scale, world.t);
    // Per robot (in `ids`' order): whether it answered its last due instant in
    // time; only such robots are waited for past the pace, so one whose answers
    // come later than `answer_wait` (a slow link, a stalled agent) is not waited
    // for at every step in vain.
    let mut on_time = vec![true; ids.len()];
    let mut step = 0u64;
    // When the current step may end: the previous step's end plus a pace, so that
    // the timer's overshoot of each sleep (up to a millisecond) does not add up
    // over the run; a step that starts more than a pace past its slot begins the
    // schedule again, so a slow step is not followed by a burst of short ones.
    // Only the sleep at the step's end keeps to it: the answers are waited for
    // a whole pace from the step's start, as ever.
    let mut slot = Instant::now();
    while !interrupted && step < steps {
        let started = Instant::now();
        if started.saturating_duration_since(slot) > pace {
            slot = started;
        }
        let deadline = started + pace;
        let scheduled = slot + pace;
        slot = scheduled;
        let t = world.t;
        now_bits.store(t.to_bits(), std::sync::atomic::Ordering::Relaxed);
        publish_instant(
            &bus,
            &publishers,
            &world,
            &opts,
            &mut rng,
            true,
            vision.as_mut(),
        )
        .await?;
        let published = Instant::now();
        pace_log.published(published.duration_since(started));
        // Wait for the answers to this instant, within the step's wall time, and
        // past it (up to `answer_wait`) while a robot whose answer is due, and who
        // answered its last due instant in time, has not answered.
        let late_deadline = started + answer_wait;
        let mut waited_past_pace = false;
        loop {
            let (all, expected) = inbox
                .lock()
                .map(|g| {
                    let awaited = |(k, &id): (usize, &u32)| {
                        on_time[k] && !g.answered(id, t) && g.due(id, t, dt)
                    };
                    (
                        ids.iter().all(|&id| g.answered(id, t)),
                        !ids.iter().enumerate().any(awaited),
                    )
                })
                .unwrap_or((false, true));
            if all {
                pace_log.answered(published.elapsed());
                break;
            }
            let now = Instant::now();
            let until = if expected { deadline } else { late_deadline };
            if now >= until {
                break;
            }
            tokio::select! {
                _ = arrived.notified() => {}
                _ = tokio::time::sleep(until - now) => {}
                _ = &mut shutdown => { interrupted = true; break; }
            }
            waited_past_pace |= until > deadline && Instant::now() > deadline;
        }
        if waited_past_pace {
            pace_log.waited();
        }
        if interrupted {
            break;
        }
        // The commands walked, and which robots answered in time, under one lock.
        let (commands, late): (Vec<StepCommand>, usize) = {
            let g = inbox
                .lock()
                .map_err(|_| anyhow::anyhow!("inbox poisoned"))?;
            let mut late = 0;
            let commands = ids
                .iter()
                .enumerate()
                .map(|(k, &id)| {
                    if g.answered(id, t) {
                        on_time[k] = true;
                    } else {
                        late += 1;
                        if g.due(id, t, dt) {
                            on_time[k] = false;
                        }
                    }
                    match g.cmds.get(&id) {
                        Some(c) if t - c.answers <= opts.cmd_timeout => c.step().saturated(&params),
                        _ => StepCommand::stand(params.step_period),
                    }
                })
                .collect();
            (commands, late)
        };
        pace_log.walked(late);
        world.step_commanded(dt, &commands);
        step += 1;
        let sample = step % sample_every == 0;
        recorder.observe(&world, sample);
        recording.truth(&world)?;
        if sample {
            keep(&world, &mut samples);
            csv.sample(&world)?;
        }
        pace_log.step(world.t);
        if settle > 0.0 && world.t + 1e-9 >= paths_end && recorder.all_settled(world.t, settle) {
            break;
        }
        let now = Instant::now();
        if now < scheduled {
            tokio::select! {
                _ = tokio::time::sleep(scheduled - now) => {}
                _ = &mut shutdown => { interrupted = true; }
            }
        } else {
            // Behind the pace (a slow machine, a large time scale): no wait is
            // left in this step, but a signal must still be heard at every step.
            tokio::select! {
                biased;
                _ = &mut shutdown => { interrupted = true; }
                _ = std::future::ready(()) => {}
            }
        }
    }
    if interrupted {
        tracing::warn!(t = world.t, "stopped by a signal; writing what was run");
    }
    // The pace once, for the log and the report alike.
    let pace = pace_log.pace(world.t, answer_wait);
    pace_log.finish(pace.kept_time_scale);
    let _ = bus
        .send(
            &publishers.clock,
            &Clock {
                schema: SCHEMA,
                stamp: world.t,
                time_scale: opts.time_scale,
                running: false,
            },
        )
        .await;
    csv.sample(&world)?;
    csv.finish()?;
    recording.finish().await?;
    let mut report = recorder.report(&world, "live", &opts.localization);
    report.vision = vision.as_ref().map(|v| v.score());
    report.pace = Some(pace);
    write_json_atomic(
        &opts.out.join("report.json"),
        &crate::drops::with_dropped(&report, &bus.drops.snapshot())?,
    )?;
    if opts.plot {
        let p = trajectory_plot(&world, &samples);
        plot::trajectories_png(&p, &opts.out.join("trajectories.png"))
            .context("draw trajectories.png")?;
        crate::score::timeseries_of_recording(&world.scenario, &opts.out)?;
    }
    tracing::info!(dropped = ?bus.drops.snapshot(), "run written to {}", opts.out.display());
    Ok(report)
}

/// Says in the log when the run keeps a slower pace than its time scale asks
/// (a slow machine, a debug build, the camera rendered): every step is run
/// whole, so the run falls behind instead of skipping steps.
struct PaceLog {
    requested: f64,
    start: (Instant, f64),
    window: (Instant, f64),
    /// Steps that waited past their pace for the lab's answers, in all and in
    /// the window.
    waits: (u64, u64),
    steps: u64,
    /// Robot-steps walked on a command that does not answer the instant walked.
    late: u64,
    /// Per step, the time its instant took to publish; per step every robot
    /// answered, from then until the last answer (ms).
    publish_ms: Vec<f64>,
    answers_ms: Vec<f64>,
}

impl PaceLog {
    /// How often, in wall seconds, a run that is behind says so.
    const EVERY: Duration = Duration::from_secs(5);
    /// Behind is slower than this share of the requested time scale.
    const SHARE: f64 = 0.9;

    fn new(requested: f64, t: f64) -> Self {
        let now = Instant::now();
        PaceLog {
            requested,
            start: (now, t),
            window: (now, t),
            waits: (0, 0),
            steps: 0,
            late: 0,
            publish_ms: Vec::new(),
            answers_ms: Vec::new(),
        }
    }

    /// A step whose instant took `publish` to publish.
    fn published(&mut self, publish: Duration) {
        self.publish_ms.push(publish.as_secs_f64() * 1e3);
    }

    /// A step whose answers all came `answers` after its instant was published.
    fn answered(&mut self, answers: Duration) {
        self.answers_ms.push(answers.as_secs_f64() * 1e3);
    }

    /// One step walked, `late` of its robots on a command older than its instant.
    fn walked(&mut self, late: usize) {
        self.steps += 1;
        self.late += late as u64;
    }

    fn pace(&self, t: f64, answer_wait: Duration) -> crate::metrics::Pace {
        let kept = Self::achieved(self.start, t);
        crate::metrics::Pace {
            requested_time_scale: self.requested,
            kept_time_scale: if kept.is_finite() { kept } else { 0.0 },
            answer_wait_s: answer_wait.as_secs_f64(),
            steps: self.steps,
            steps_waited_past_pace: self.waits.0,
            late_commands: self.late,
            publish_ms_median: quantile_ms(&self.publish_ms, 0.5),
            publish_ms_p99: quantile_ms(&self.publish_ms, 0.99),
            answered_steps: self.answers_ms.len() as u64,
            answers_ms_median: quantile_ms(&self.answers_ms, 0.5),
            answers_ms_p99: quantile_ms(&self.answers_ms, 0.99),
        }
    }

    fn waited(&mut self) {
        self.waits.0 += 1;
        self.waits.1 += 1;
    }

    /// Why a run fell behind, where the lab's answers held it.
    fn held(waits: u64) -> String {
        if waits == 0 {
            String::new()
        } else {
            format!("; {waits} steps waited past the pace for the lab's answers (--answer-wait)")
        }
    }

    /// Simulated seconds per wall second since `since`.
    fn achieved(since: (Instant, f64), t: f64) -> f64 {
        let wall = since.0.elapsed().as_secs_f64();
        if wall > 0.0 {
            (t - since.1) / wall
        } else {
            f64::INFINITY
        }
    }

    fn step(&mut self, t: f64) {
        if self.window.0.elapsed() < Self::EVERY {
            return;
        }
        let achieved = Self::achieved(self.window, t);
        if achieved < Self::SHARE * self.requested {
            tracing::warn!(
                "behind the pace: {achieved:.2}× real time over the last {:.0} s, against the requested {}×{}",
                Self::EVERY.as_secs_f64(),
                self.requested,
                Self::held(self.waits.1)
            );
        }
        self.window = (Instant::now(), t);
        self.waits.1 = 0;
    }

    /// Says the time scale the run kept (`achieved`, from the clock's start).
    fn finish(&self, achieved: f64) {
        if self.steps == 0 {
            return;
        }
        if achieved < Self::SHARE * self.requested {
            tracing::warn!(
                "the run kept {achieved:.2}× real time, behind the requested {}×{}",
                self.requested,
                Self::held(self.waits.0)
            );
        } else {
            tracing::info!("the run kept the requested {}× real time", self.requested);
        }
    }
}

/// The `q` quantile of durations in ms ([`crate::metrics::quantile`]), to µs;
/// none if there are none.
fn quantile_ms(v: &[f64], q: f64) -> Option<f64> {
    (!v.is_empty()).then(|| (crate::metrics::quantile(&mut v.to_vec(), q) * 1e3).round() / 1e3)
}

fn keep(world: &World, samples: &mut [Vec<(f64, f64, f64, f64)>]) {
    for (k, r) in world.robots.iter().enumerate() {
        samples[k].push((world.t, r.pose.x, r.pose.y, r.pose.theta));
    }
}

/// The publishers of the keys sim-world puts every instant, declared once: cheaper
/// per message than resolving each key at every put.
struct InstantPublishers {
    clock: zenoh::pubsub::Publisher<'static>,
    /// Per robot, in the world's order: its truth and its pose.
    robots: Vec<(
        zenoh::pubsub::Publisher<'static>,
        zenoh::pubsub::Publisher<'static>,
    )>,
    /// Per scenario obstacle, in the scenario's order; only the round ones are
    /// published (walls are known from the scenario).
    obstacles: Vec<Option<zenoh::pubsub::Publisher<'static>>>,
    /// Every pose of the instant in one message (`<ns>/vlm/poses`).
    poses: zenoh::pubsub::Publisher<'static>,
}

impl InstantPublishers {
    async fn declare(bus: &Bus, keys: &Keys, world: &World) -> anyhow::Result<Self> {
        let mut robots = Vec::with_capacity(world.robots.len());
        for r in &world.robots {
            robots.push((
                bus.publisher(&keys.sim_truth(r.id)).await?,
                bus.publisher(&keys.robot_pose(r.id)).await?,
            ));
        }
        let mut obstacles = Vec::with_capacity(world.scenario.obstacles.len());
        for spec in &world.scenario.obstacles {
            obstacles.push(match spec.shape {
                Obstacle::Circle { .. } => Some(bus.publisher(&keys.obstacle_pose(spec.id)).await?),
                Obstacle::Wall { .. } => None,
            });
        }
        Ok(InstantPublishers {
            clock: bus.publisher(&keys.sim_clock()).await?,
            poses: bus.express_publisher(&keys.pose_batch()).await?,
            robots,
            obstacles,
        })
    }
}

/// Publishes, for the world's current instant, the clock, then what the agents wait
/// for (with truth localization every robot's pose and the round obstacles; with
/// vision the camera frame), then every robot's truth.
async fn publish_instant(
    bus: &Bus,
    publishers: &InstantPublishers,
    world: &World,
    opts: &LiveOptions,
    rng: &mut SplitMix,
    running: bool,
    vision: Option<&mut crate::vision::LiveVision>,
) -> anyhow::Result<()> {
    let t = world.t;
    bus.send(
        &publishers.clock,
        &Clock {
            schema: SCHEMA,
            stamp: t,
            time_scale: opts.time_scale,
            running,
        },
    )
    .await?;
    let silent = opts
        .pose_outages
        .iter()
        .any(|&(start, len)| t + 1e-9 >= start && t < start + len - 1e-9);
    if let Some(v) = vision {
        // A localization outage silences the camera too: vlm-server then has
        // nothing to localize from.
        if !silent {
            v.publish(bus, world, running).await?;
        }
    }
    if opts.localization == "truth" && !silent {
        let robots: Vec<RobotPose> = world
            .robots
            .iter()
            .map(|r| {
                let (nx, ny, nt) = if opts.pose_noise_m > 0.0 || opts.pose_noise_deg > 0.0 {
                    (
                        gauss(rng) * opts.pose_noise_m,
                        gauss(rng) * opts.pose_noise_m,
                        gauss(rng) * opts.pose_noise_deg.to_radians(),
                    )
                } else {
                    (0.0, 0.0, 0.0)
                };
                RobotPose {
                    schema: SCHEMA,
                    stamp: t,
                    id: r.id,
                    x: r.pose.x + nx,
                    y: r.pose.y + ny,
                    theta: socioform_core::geometry::wrap_angle(r.pose.theta + nt),
                    vx: r.perceived_velocity.x,
                    vy: r.perceived_velocity.y,
                    quality: 1.0,
                }
            })
            .collect();
        let every = (1.0 / world.scenario.dt).round().max(1.0) as u64;
        let k = (t / world.scenario.dt).round() as u64;
        let mut obstacles = Vec::new();
        if k % every == 0 || !running {
            for ((o, spec), obstacle_pub) in world
                .shapes()
                .iter()
                .zip(&world.scenario.obstacles)
                .zip(&publishers.obstacles)
            {
                if let (Obstacle::Circle { center, radius }, Some(obstacle_pub)) =
                    (*o, obstacle_pub)
                {
                    let m = ObstaclePose {
                        schema: SCHEMA,
                        stamp: t,
                        id: spec.id,
                        x: center.x,
                        y: center.y,
                        radius,
                    };
                    obstacles.push((obstacle_pub, m));
                }
            }
        }
        // The whole instant first, in as few messages as fit, then each pose on
        // its own key.
        let obstacle_poses: Vec<ObstaclePose> = obstacles.iter().map(|(_, m)| m.clone()).collect();
        for batch in PoseBatch::split(t, &robots, &obstacle_poses) {
            bus.send(&publishers.poses, &batch).await?;
        }
        for (pose, (_, pose_pub)) in robots.iter().zip(&publishers.robots) {
            bus.send(pose_pub, pose).await?;
        }
        for (obstacle_pub, m) in &obstacles {
            bus.send(obstacle_pub, m).await?;
        }
    }
    for (r, (truth_pub, _)) in world.robots.iter().zip(&publishers.robots) {
        bus.send(truth_pub, &r.truth(t)).await?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An answer is due one of the robot's own intervals after its newest: at the
    /// next instant for an agent that answers every one, every other instant for
    /// one that decides at half the simulation's rate, and not at all once the
    /// robot has missed its due instant.
    #[test]
    fn an_answer_is_due_by_the_robots_own_rhythm() {
        let dt = 0.1;
        assert!(
            due(1.0, None, 1.1, dt),
            "every instant, rhythm not seen yet"
        );
        assert!(due(1.0, Some(0.1), 1.1, dt));
        assert!(!due(1.0, Some(0.1), 1.2, dt), "missed 1.1");
        assert!(!due(1.0, Some(0.2), 1.1, dt), "answers every other instant");
        assert!(due(1.0, Some(0.2), 1.2, dt));
        // A gap shorter than a step (two answers to one instant's neighbours) is
        // read as one step.
        assert!(due(1.0, Some(0.01), 1.1, dt));
        // The instants' rounding does not matter.
        assert!(due(0.30000000000000004, Some(0.1), 0.4, dt));
    }

    /// A newer command records the robot's rhythm; the same instant again does not.
    #[test]
    fn the_interval_between_answers_is_kept() {
        let t = taker();
        t.take(CmdSource::Batch, "k", cmd(1, 1.0));
        t.take(CmdSource::Batch, "k", cmd(1, 1.2));
        t.take(CmdSource::Batch, "k", cmd(1, 1.2));
        let g = t.inbox.lock().expect("inbox");
        assert!((g.gaps[&1] - 0.2).abs() < 1e-12, "{:?}", g.gaps);
    }

    fn cmd(id: u32, answers: f64) -> StepCmd {
        StepCmd {
            schema: SCHEMA,
            stamp: answers,
            id,
            step_x: 0.1,
            step_y: 0.0,
            step_theta: 0.0,
            period: 0.1,
            answers,
        }
    }

    fn taker() -> CmdTaker {
        CmdTaker {
            inbox: Arc::default(),
            arrived: Arc::default(),
            drops: socioform_net::Drops::default(),
            known: [1, 2].into_iter().collect(),
            now_bits: Arc::new(std::sync::atomic::AtomicU64::new(10f64.to_bits())),
        }
    }

    fn held(t: &CmdTaker, id: u32) -> Option<f64> {
        t.inbox.lock().unwrap().cmds.get(&id).map(|c| c.answers)
    }

    #[test]
    fn late_copies_of_batched_commands_are_no_drops_but_stale_commands_are() {
        let t = taker();
        // Two decisions' batches before the first decision's copy arrives.
        t.take(CmdSource::Batch, "b", cmd(1, 1.0));
        t.take(CmdSource::Batch, "b", cmd(1, 2.0));
        t.take(CmdSource::OwnKey, "k", cmd(1, 1.0));
        t.take(CmdSource::OwnKey, "k", cmd(1, 2.0));
        assert_eq!(held(&t, 1), Some(2.0));
        assert!(t.drops.snapshot().is_empty(), "{:?}", t.drops.snapshot());

        // A robot whose commands come on its own key only: an older one is stale.
        t.take(CmdSource::OwnKey, "k", cmd(2, 3.0));
        t.take(CmdSource::OwnKey, "k", cmd(2, 2.5));
        assert_eq!(held(&t, 2), Some(3.0));
        // A newer command on the own key is taken even after batches.
        t.take(CmdSource::OwnKey, "k", cmd(1, 4.0));
        assert_eq!(held(&t, 1), Some(4.0));
        // A batch's stale entry is a drop too, and answering the future is refused.
        t.take(CmdSource::Batch, "b", cmd(1, 3.5));
        t.take(CmdSource::Batch, "b", cmd(1, 11.0));
        t.take(CmdSource::OwnKey, "k", cmd(3, 1.0));
        assert_eq!(held(&t, 1), Some(4.0));
        let d = t.drops.snapshot();
        assert_eq!(d.get("step-cmd/stale"), Some(&1), "{d:?}");
        assert_eq!(d.get("cmd-batch/stale"), Some(&1), "{d:?}");
        assert_eq!(d.get("cmd-batch/future-stamp"), Some(&1), "{d:?}");
        assert_eq!(d.get("step-cmd/unknown-id"), Some(&1), "{d:?}");
    }

    #[test]
    fn a_command_on_another_robots_key_is_an_id_mismatch_and_not_taken() {
        let t = taker();
        t.take_own_key(Some(2), "socioform/robot/2/cmd", cmd(1, 1.0));
        t.take_own_key(None, "socioform/robot/x/cmd", cmd(1, 1.0));
        assert_eq!(held(&t, 1), None);
        let d = t.drops.snapshot();
        assert_eq!(d.get("step-cmd/id-mismatch"), Some(&2), "{d:?}");
        t.take_own_key(Some(1), "socioform/robot/1/cmd", cmd(1, 1.0));
        assert_eq!(held(&t, 1), Some(1.0));
    }

    #[test]
    fn the_pace_says_where_a_steps_time_went() {
        let mut log = PaceLog::new(4.0, 0.0);
        let none = log.pace(0.0, Duration::ZERO);
        assert_eq!(
            (none.publish_ms_median, none.answers_ms_median),
            (None, None)
        );
        for k in 1..=100u64 {
            log.walked(0);
            log.published(Duration::from_micros(100 * k));
            // Every other step answered whole.
            if k % 2 == 0 {
                log.answered(Duration::from_micros(1000 + 10 * k));
            }
        }
        let p = log.pace(10.0, Duration::from_millis(100));
        assert_eq!((p.steps, p.answered_steps), (100, 50));
        assert_eq!(
            (p.publish_ms_median, p.publish_ms_p99),
            (Some(5.1), Some(9.9))
        );
        assert_eq!(
            (p.answers_ms_median, p.answers_ms_p99),
            (Some(1.52), Some(2.0))
        );
    }
}
