//! `sim-world`: runs scenarios in one process, and benchmarks the simulator.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};
use sim_world::{bench, live, run};
use socioform_core::scenario::Scenario;
use socioform_net::cli::print_out;

#[derive(Parser)]
#[command(
    name = "sim-world",
    version,
    about = "socioform's stand-in for the robots: simulate, score, benchmark"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once at start-up
enum Command {
    /// Run a scenario headless in one process (or, with --live, as the lab's stand-in for
    /// the robots) and write trajectories.csv, report.json, trajectories.png,
    /// timeseries.png and recording.mcap
    Run {
        /// Scenario file (TOML), e.g. deploy/scenarios/paper-fig10.toml
        #[arg(long)]
        scenario: PathBuf,
        /// Output directory (created if missing)
        #[arg(long)]
        out: PathBuf,
        /// Do not draw the plots (trajectories.png, timeseries.png)
        #[arg(long)]
        no_plot: bool,
        /// Run live: integrate the commands of agent processes over Zenoh instead of
        /// running the control law in this process
        #[arg(long)]
        live: bool,
        /// Live: simulated seconds per wall second; the simulation clock is
        /// published on <ns>/sim/clock and every process follows it
        #[arg(
            long,
            allow_negative_numbers = true,
            requires = "live",
            default_value_t = 1.0
        )]
        time_scale: f64,
        /// Live: where poses come from: truth (published here, from ground truth
        /// with --pose-noise-m) or vision (published by vlm-server)
        #[arg(long, requires = "live", default_value = "truth", value_parser = ["truth", "vision"])]
        localization: String,
        /// Live: standard deviation of the position noise of published poses (m)
        #[arg(
            long,
            allow_negative_numbers = true,
            requires = "live",
            default_value_t = 0.0
        )]
        pose_noise_m: f64,
        /// Live: standard deviation of the heading noise of published poses (degrees)
        #[arg(
            long,
            allow_negative_numbers = true,
            requires = "live",
            default_value_t = 0.0
        )]
        pose_noise_deg: f64,
        /// Live: wall seconds to wait for every agent to be ready before starting anyway
        #[arg(long, allow_negative_numbers = true, requires = "live", default_value_t = socioform_core::run_limits::WAIT_FOR_LAB_S)]
        wait_for_lab: f64,
        /// Live: a robot with no command newer than this (simulated s) stands
        #[arg(
            long,
            allow_negative_numbers = true,
            requires = "live",
            default_value_t = 0.5
        )]
        cmd_timeout: f64,
        /// Live: wall seconds a step waits past its pace for the commands of the robots
        /// that answer in time [default: one step at real time, the scenario's dt], so
        /// that a lab too slow for the time scale slows the clock instead of walking its
        /// robots on older commands; 0 keeps the pace whatever comes
        #[arg(long, allow_negative_numbers = true, requires = "live")]
        answer_wait: Option<f64>,
        /// Live: seed of the pose noise
        #[arg(long, requires = "live", default_value_t = 1)]
        seed: u64,
        /// Live, vision: run a scenario the camera cannot follow (a robot or round
        /// obstacle without a marker, or out of the image at some instant) instead of
        /// refusing it; the refusal is logged as a warning and the report's
        /// vision.out_of_view names what the camera lost
        #[arg(long, requires = "live")]
        allow_unseen: bool,
        /// Live: publish no pose from START for LEN simulated seconds (the
        /// localization source falls silent), e.g. 20+3; repeatable
        #[arg(long, requires = "live", value_name = "START+LEN", value_parser = parse_outage)]
        pose_outage: Vec<(f64, f64)>,
        /// Live: serve the recorded channels to Foxglove over its WebSocket protocol
        /// at ADDR (default 127.0.0.1:8765)
        #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
        foxglove: Option<String>,
        #[command(flatten)]
        zenoh: socioform_net::ZenohArgs,
    },
    /// Recompute report.json, trajectories.png and timeseries.png from a recording
    Score {
        /// A run's recording.mcap
        recording: PathBuf,
        /// Output directory (created if missing)
        #[arg(long)]
        out: PathBuf,
        /// Do not draw the plots
        #[arg(long)]
        no_plot: bool,
    },
    /// Republish a recording's messages on Zenoh at their recorded pace
    Replay {
        /// A run's recording.mcap
        recording: PathBuf,
        /// Recorded seconds per wall second
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Wait up to this many seconds for a subscriber of the first key before
        /// starting (0: start at once)
        #[arg(long, default_value_t = 0.0)]
        wait_for_subscriber: f64,
        #[command(flatten)]
        zenoh: socioform_net::ZenohArgs,
    },
    /// End-to-end latency over Zenoh on loopback: pose published → answering command
    /// received, beside a raw Zenoh round trip; one JSON line per robot count
    BenchLatency {
        /// Robot counts, comma separated
        #[arg(long, value_delimiter = ',', default_value = "4,100")]
        robots: Vec<usize>,
        /// Robots each agent process hosts [default: all of them, in one process];
        /// 1 is one process per robot, as `lab up` starts a few robots
        #[arg(long, value_name = "K", value_parser = clap::value_parser!(u32).range(1..=1000))]
        robots_per_agent: Option<u32>,
        /// Robots to a formation: 1, each robot alone with no neighbours; more,
        /// formations laid out as hall-100's (two across, 0.8 m apart), each fully
        /// connected, so that every decision takes its mates' states into eq. 8
        #[arg(long, value_name = "K", default_value_t = 1,
              value_parser = clap::value_parser!(u32).range(1..=1000))]
        formation: u32,
        /// Poses per second per robot
        #[arg(long, default_value_t = 10.0)]
        rate: f64,
        /// Seconds measured per count
        #[arg(long, default_value_t = 20.0)]
        seconds: f64,
        /// The agent binary (default: beside this one)
        #[arg(long)]
        agent: Option<PathBuf>,
        /// A Zenoh setting as KEY:VALUE (VALUE is JSON5) for every session of the
        /// run and of its baselines alike, e.g. transport/unicast/lowlatency:true (repeatable)
        #[arg(long, value_name = "KEY:VALUE")]
        cfg: Vec<String>,
    },
    /// The echo side of bench-latency's raw baseline (started by it)
    #[command(hide = true)]
    BenchPong {
        /// The benchmark's loopback port to connect to
        #[arg(long)]
        port: u16,
        /// A Zenoh setting as KEY:VALUE, as bench-latency's (repeatable)
        #[arg(long, value_name = "KEY:VALUE")]
        cfg: Vec<String>,
    },
    /// The hall benchmark: one JSON line per size on standard output
    Bench {
        /// Robot counts, comma separated
        #[arg(long, value_delimiter = ',', default_value = "25,100,1000")]
        agents: Vec<usize>,
        /// Steps per run
        #[arg(long, default_value_t = 400)]
        steps: usize,
        /// Timed runs per size (the median is reported)
        #[arg(long, default_value_t = 3)]
        runs: usize,
        /// Seed of the robots' positions
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
}

/// Opens the Zenoh session and runs the live lab on a multi-threaded runtime.
fn run_live(
    s: Scenario,
    mut opts: live::LiveOptions,
    foxglove: Option<String>,
    zenoh: socioform_net::ZenohArgs,
) -> anyhow::Result<sim_world::metrics::Report> {
    let rt = runtime()?;
    rt.block_on(async move {
        let stop = socioform_net::shutdown::listen();
        let _server = match foxglove {
            Some(addr) => {
                let (tee, server) = sim_world::foxglove::serve(&addr).await?;
                opts.tee = Some(tee);
                Some(server)
            }
            None => None,
        };
        socioform_net::cli::with_session(&zenoh, &stop, |bus, keys, stopped| {
            live::run_live(bus, keys, s, opts, stopped)
        })
        .await
    })
}

/// A scenario whose references run into a wall still runs (a robot stops at the
/// wall, since no step crosses one, and misses its goal if its reference ends
/// beyond it; the report says which goals were missed), but the user is told why
/// before it starts.
fn warn_walls_in_the_way(s: &socioform_core::scenario::Scenario, path: &std::path::Path) {
    for w in s.walls_in_the_way() {
        eprintln!("warning: {}: {w}", path.display());
    }
}

/// A run's summary and where its outputs are, on standard output.
fn print_summary(report: &sim_world::metrics::Report, out: &std::path::Path) {
    print_out(&format!(
        "{}  outputs: {}\n",
        run::summary(report),
        out.display()
    ));
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("start the async runtime")
}

/// `START+LEN` in simulated seconds.
fn parse_outage(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s
        .split_once('+')
        .ok_or_else(|| format!("`{s}`: expected START+LEN in seconds, e.g. 20+3"))?;
    let num = |v: &str| {
        v.trim()
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0)
    };
    match (num(a), num(b)) {
        (Some(start), Some(len)) if len > 0.0 && start + len <= 1e6 => Ok((start, len)),
        _ => Err(format!("`{s}`: START ≥ 0 and LEN > 0 seconds, e.g. 20+3")),
    }
}

fn main() -> ExitCode {
    socioform_net::cli::init_logging();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run {
            scenario,
            out,
            no_plot,
            live: true,
            time_scale,
            localization,
            pose_noise_m,
            pose_noise_deg,
            wait_for_lab,
            cmd_timeout,
            answer_wait,
            seed,
            allow_unseen,
            pose_outage,
            foxglove,
            zenoh,
        } => {
            let s = match socioform_net::cli::load_scenario(&scenario) {
                Ok(s) => s,
                Err(code) => return code,
            };
            use socioform_core::run_limits as lim;
            let checks = [
                (lim::TIME_SCALE, time_scale),
                (lim::POSE_NOISE_M, pose_noise_m),
                (lim::POSE_NOISE_DEG, pose_noise_deg),
                (lim::WAIT_FOR_LAB, wait_for_lab),
                (lim::CMD_TIMEOUT, cmd_timeout),
                (lim::ANSWER_WAIT, answer_wait.unwrap_or(0.0)),
            ];
            for (limit, v) in checks {
                if let Err(e) = limit.check(v) {
                    eprintln!("error: {} {e}", limit.flag);
                    return ExitCode::from(2);
                }
            }
            if localization == "vision" {
                if let Some(refusal) = s.vision_refusal() {
                    if !allow_unseen {
                        eprintln!("error: {refusal}");
                        return ExitCode::from(2);
                    }
                    tracing::warn!("running anyway (--allow-unseen): {refusal}");
                }
            }
            warn_walls_in_the_way(&s, &scenario);
            let source = match sim_world::record::ScenarioSource::read(&scenario) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e:#}");
                    return ExitCode::from(2);
                }
            };
            let opts = live::LiveOptions {
                out: out.clone(),
                time_scale,
                pose_noise_m,
                pose_noise_deg,
                wait_for_lab,
                cmd_timeout,
                answer_wait: answer_wait.unwrap_or(s.dt),
                localization,
                plot: !no_plot,
                seed,
                pose_outages: pose_outage,
                source: Some(source),
                tee: None,
            };
            run_live(s, opts, foxglove, zenoh).map(|report| {
                print_summary(&report, &out);
            })
        }
        Command::Run {
            scenario,
            out,
            no_plot,
            foxglove,
            ..
        } => {
            if foxglove.is_some() {
                eprintln!("error: --foxglove serves a live run: add --live");
                return ExitCode::from(2);
            }
            let s = match socioform_net::cli::load_scenario(&scenario) {
                Ok(s) => s,
                Err(code) => return code,
            };
            warn_walls_in_the_way(&s, &scenario);
            let source = match sim_world::record::ScenarioSource::read(&scenario) {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("error: {e:#}");
                    return ExitCode::from(2);
                }
            };
            // SIGINT or SIGTERM ends the run where it is, its outputs written whole.
            let stop = match socioform_net::shutdown::flag() {
                Ok(stop) => stop,
                Err(e) => {
                    eprintln!("error: listening for SIGINT and SIGTERM: {e}");
                    return ExitCode::FAILURE;
                }
            };
            let opts = run::RunOptions {
                out: out.clone(),
                progress: std::io::stderr().is_terminal(),
                plot: !no_plot,
                source: Some(source),
                stop: Some(stop),
            };
            run::run(s, &opts).map(|report| {
                print_summary(&report, &out);
            })
        }
        Command::Score {
            recording,
            out,
            no_plot,
        } => sim_world::score::score(&recording, &out, !no_plot).map(|report| {
            print_summary(&report, &out);
        }),
        Command::Replay {
            recording,
            speed,
            wait_for_subscriber,
            zenoh,
        } => {
            if !(speed.is_finite() && speed > 0.0 && speed <= 10_000.0) {
                eprintln!("error: --speed {speed}: expected a number in (0, 10000]");
                return ExitCode::from(2);
            }
            let wait_limit = socioform_core::run_limits::Limit {
                flag: "--wait-for-subscriber",
                lo: 0.0,
                hi: 3600.0,
            };
            if let Err(e) = wait_limit.check(wait_for_subscriber) {
                eprintln!("error: {} {e}", wait_limit.flag);
                return ExitCode::from(2);
            }
            let wait = (wait_for_subscriber > 0.0)
                .then(|| std::time::Duration::from_secs_f64(wait_for_subscriber));
            (|| {
                let rec = socioform_record::read(&recording)?;
                if let Some(cut) = &rec.cut {
                    tracing::warn!(
                        "the recording is cut short ({cut}); replaying the {} messages it holds",
                        rec.messages.len()
                    );
                }
                let stats = runtime()?.block_on(async {
                    let stop = socioform_net::shutdown::listen();
                    socioform_net::cli::with_session(
                        &zenoh,
                        &stop,
                        |bus, keys, stopped| async move {
                            sim_world::replay::replay(&bus, &keys, &rec, speed, wait, stopped).await
                        },
                    )
                    .await
                })?;
                print_out(&format!("{}\n", serde_json::to_string(&stats)?));
                Ok(())
            })()
        }
        Command::BenchLatency {
            robots,
            robots_per_agent,
            formation,
            rate,
            seconds,
            agent,
            cfg,
        } => (|| {
            let agent = match agent {
                Some(a) => a,
                None => std::env::current_exe()?.with_file_name("agent"),
            };
            // A stop (SIGINT, SIGTERM) drops the run, and with it its agent and
            // bench-pong processes, which are killed when dropped: without this a
            // SIGTERM ended sim-world alone and left its agents running.
            let lines = runtime()?.block_on(async {
                let stop = socioform_net::shutdown::listen();
                tokio::select! {
                    r = sim_world::latency::bench_latency(
                        &robots,
                        robots_per_agent.map(|k| k as usize),
                        formation as usize,
                        rate,
                        seconds,
                        &agent,
                        &cfg,
                    ) => r,
                    _ = stop.wait() => Err(anyhow::anyhow!(
                        "stopped by a signal before the benchmark ended; its agent \
                         processes are stopped"
                    )),
                }
            })?;
            for l in lines {
                print_out(&format!("{}\n", serde_json::to_string(&l)?));
            }
            Ok(())
        })(),
        Command::BenchPong { port, cfg } => {
            runtime().and_then(|rt| rt.block_on(sim_world::latency::pong(port, &cfg)))
        }
        Command::Bench {
            agents,
            steps,
            runs,
            seed,
        } => (|| {
            for n in agents {
                let line = bench::bench_hall(n, steps, runs, seed)
                    .with_context(|| format!("bench {n} agents"))?;
                print_out(&format!("{}\n", serde_json::to_string(&line)?));
            }
            Ok(())
        })(),
    };
    socioform_net::cli::exit(result)
}
