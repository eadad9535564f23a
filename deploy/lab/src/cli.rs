//! The command line.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

#[derive(Debug, Parser)]
#[command(
    name = "lab",
    version,
    about = "socioform's launcher: the whole lab on one machine, one process per robot",
    long_about = "socioform's launcher: the whole lab on one machine, one process per robot.\n\n\
        `lab up` starts sim-world, virtual-center, one agent per robot and, last, vlm-server \
        (unless --localization truth) as child processes. They are Zenoh peers on loopback: sim-world \
        listens on tcp/127.0.0.1:PORT; every other process listens on a port of its own and \
        connects to sim-world and to every process started before it, so that Zenoh remakes any \
        link that is lost; multicast scouting is off and no Zenoh router is needed. Their output \
        is shown prefixed with their names and kept in OUT/lab.log. The run ends when sim-world ends the scenario; then the others are stopped \
        and the report is summarised."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Start the whole lab for a scenario, wait for the run to end, print its report
    ///
    /// Exit status: 0 if sim-world ended the run normally and wrote all its outputs and no
    /// other process failed; 1 if a process failed or an output is missing; 2 for a bad
    /// command line or scenario; 130 after Ctrl-C (SIGINT), 143 after SIGTERM.
    ///
    /// Ctrl-C stops sim-world first (it writes its outputs), waits up to 10 s for it, then
    /// stops the others (SIGTERM, SIGKILL after 5 s). A second Ctrl-C kills everything at once.
    Up(UpArgs),
    /// Judge a finished run from its output directory (the paper acceptance, and a
    /// fault's effect on the faulty robots); exit 0 if it passed, 1 if not
    Check(crate::check::CheckArgs),
    /// Drop and delay the packets iptables queues to it (`-j NFQUEUE`), as `tc netem loss P
    /// delay D` would; for kernels without `sch_netem`. Runs until SIGTERM or SIGINT, then lets
    /// every held packet through. Needs CAP_NET_ADMIN in the network namespace it serves.
    Netem(crate::netem::NetemArgs),
}

/// How the robots are localized.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Localization {
    /// sim-world publishes the robots' and obstacles' true poses (plus --pose-noise-m)
    Truth,
    /// vlm-server finds the markers in sim-world's rendered camera frames
    Vision,
}

impl Localization {
    pub fn as_str(self) -> &'static str {
        match self {
            Localization::Truth => "truth",
            Localization::Vision => "vision",
        }
    }
}

#[derive(Debug, Clone, Args)]
pub struct UpArgs {
    /// Scenario file (TOML), e.g. deploy/scenarios/paper-fig10.toml
    #[arg(long, value_name = "FILE")]
    pub scenario: PathBuf,

    /// Output directory (created if missing): sim-world's report.json, trajectories.csv,
    /// trajectories.png, and lab.log with every process's output
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,

    /// Simulated seconds per wall-clock second (2 runs twice as fast as real time)
    #[arg(long, value_name = "K", default_value_t = 1.0, value_parser = time_scale)]
    pub time_scale: f64,

    /// Where the robots' poses come from: vlm-server's ArUco detection in the
    /// overhead camera's frames (vision), or sim-world's ground truth with noise
    /// (truth)
    #[arg(long, value_enum, default_value_t = Localization::Vision)]
    pub localization: Localization,

    /// Directory holding sim-world, virtual-center, agent and vlm-server
    /// [default: the directory lab itself is in]
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,

    /// Zenoh key namespace: every key is under NS/
    #[arg(long, value_name = "NS", default_value = "socioform", value_parser = namespace)]
    pub namespace: String,

    /// TCP port on 127.0.0.1 that sim-world listens on and the others connect to
    /// (each of them listens on a free port of its own) [default: a free port]
    #[arg(long, value_name = "P", value_parser = clap::value_parser!(u16).range(1..))]
    pub port: Option<u16>,

    /// Standard deviation of the noise sim-world adds to the published poses, in metres
    /// [default: sim-world's]
    #[arg(long, value_name = "S", value_parser = pose_noise_m)]
    pub pose_noise_m: Option<f64>,

    /// Serve the lab to Foxglove over its WebSocket protocol at ADDR (sim-world's
    /// live view) [default when given without ADDR: 127.0.0.1:8765]
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = "127.0.0.1:8765")]
    pub foxglove: Option<String>,

    /// A Zenoh setting as KEY:VALUE (VALUE is JSON5) for every process of the lab,
    /// passed on as each one's --cfg, e.g. transport/link/tx/lease:2000 (repeatable)
    #[arg(long, value_name = "KEY:VALUE", value_parser = zenoh_setting)]
    pub cfg: Vec<String>,

    /// Robots hosted by each agent process, in the scenario's order (`agent --ids`).
    /// 1 is one process per robot. [default: 1 while that is at most 12 agent
    /// processes per core; beyond, the fewest robots per process that keeps within
    /// it, e.g. 5 for hall-100.toml on 2 cores]. Given, it is what lab starts, with
    /// a warning beyond 12 agent processes per core
    #[arg(long, value_name = "K", value_parser = clap::value_parser!(u32).range(1..))]
    pub robots_per_agent: Option<u32>,

    /// A process other than sim-world that dies mid-run is reported but does not stop
    /// the run nor fail it (for fault experiments)
    #[arg(long)]
    pub keep_going: bool,

    /// With --localization vision: run a scenario the camera cannot follow (a robot
    /// or round obstacle without a marker, or out of the image at some instant)
    /// instead of refusing it, to watch what goes wrong; the refusal is printed as
    /// a warning
    #[arg(long)]
    pub allow_unseen: bool,

    /// Wall seconds sim-world waits for every agent to report ready (a reference and
    /// a pose of its own) before it starts the clock anyway; a robot unseen at its
    /// start (--allow-unseen) never reports ready [default: sim-world's, 60]
    #[arg(long, value_name = "S", value_parser = wait_seconds)]
    pub wait_for_lab: Option<f64>,

    /// Wall seconds a step of sim-world waits past its pace for the commands of the
    /// robots that answer in time, so that a lab too slow for the time scale slows
    /// the clock instead of walking its robots on older commands; 0 keeps the pace
    /// whatever comes [default: sim-world's, one step at real time]
    #[arg(long, value_name = "S", value_parser = answer_wait_seconds)]
    pub answer_wait: Option<f64>,
}

/// `KEY:VALUE` with a key of plain characters; the value is for Zenoh to judge.
fn zenoh_setting(s: &str) -> Result<String, String> {
    match s.split_once(':') {
        Some((k, v)) if !k.is_empty() && !v.is_empty() && !k.contains(char::is_whitespace) => {
            Ok(s.to_string())
        }
        _ => Err(format!(
            "`{s}`: expected KEY:VALUE, e.g. transport/link/tx/lease:2000"
        )),
    }
}

fn number(s: &str) -> Result<f64, String> {
    let x: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!("`{s}` is not a finite number"))
    }
}

/// Values sim-world takes, in the ranges it takes them (`socioform_core::run_limits`).
fn ranged(s: &str, limit: socioform_core::run_limits::Limit) -> Result<f64, String> {
    limit.check(number(s)?)
}

fn time_scale(s: &str) -> Result<f64, String> {
    ranged(s, socioform_core::run_limits::TIME_SCALE)
}

fn pose_noise_m(s: &str) -> Result<f64, String> {
    ranged(s, socioform_core::run_limits::POSE_NOISE_M)
}

fn wait_seconds(s: &str) -> Result<f64, String> {
    ranged(s, socioform_core::run_limits::WAIT_FOR_LAB)
}

fn answer_wait_seconds(s: &str) -> Result<f64, String> {
    ranged(s, socioform_core::run_limits::ANSWER_WAIT)
}

/// A Zenoh key prefix: non-empty chunks of plain characters separated by `/`.
fn namespace(s: &str) -> Result<String, String> {
    let bad = |c: char| c.is_whitespace() || c.is_control() || "*$?#".contains(c);
    if s.is_empty() {
        Err("the namespace is empty".into())
    } else if s.split('/').any(str::is_empty) {
        Err(format!(
            "`{s}`: no empty chunks (no leading, trailing or double `/`)"
        ))
    } else if let Some(c) = s.chars().find(|&c| bad(c)) {
        Err(format!(
            "`{s}`: `{}` is not allowed in a key (no spaces, `*`, `$`, `?`, `#`)",
            c.escape_default()
        ))
    } else {
        Ok(s.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn the_cli_is_well_formed() {
        Cli::command().debug_assert();
    }

    #[test]
    fn defaults() {
        let cli = Cli::try_parse_from(["lab", "up", "--scenario", "s.toml", "--out", "o"])
            .expect("parses");
        let Command::Up(up) = cli.command else {
            panic!("not up")
        };
        assert_eq!(up.time_scale, 1.0);
        assert_eq!(up.localization, Localization::Vision);
        assert_eq!(up.namespace, "socioform");
        assert_eq!(up.port, None);
        assert_eq!(up.pose_noise_m, None);
        assert!(!up.keep_going);
        assert!(!up.allow_unseen);
        assert_eq!(up.wait_for_lab, None);
    }

    /// The help of --wait-for-lab gives sim-world's default as sim-world has it.
    #[test]
    fn wait_for_lab_help_gives_sim_worlds_default() {
        let mut cli = Cli::command();
        let up = cli.find_subcommand_mut("up").expect("up");
        let arg = up
            .get_arguments()
            .find(|a| a.get_id() == "wait_for_lab")
            .expect("--wait-for-lab");
        let help = arg
            .get_long_help()
            .or(arg.get_help())
            .expect("help")
            .to_string();
        let default = format!(
            "[default: sim-world's, {}]",
            socioform_core::run_limits::WAIT_FOR_LAB_S
        );
        assert!(help.contains(&default), "{help:?} lacks {default:?}");
    }

    #[test]
    fn minus_zero_reads_as_zero() {
        for flag in ["--wait-for-lab=-0", "--pose-noise-m=-0.0"] {
            let cli = Cli::try_parse_from(["lab", "up", "--scenario", "s", "--out", "o", flag])
                .expect("parses");
            let Command::Up(up) = cli.command else {
                panic!("not up")
            };
            let x = up.wait_for_lab.or(up.pose_noise_m).expect("given");
            assert!(x == 0.0 && x.is_sign_positive(), "{flag}: {x}");
        }
    }

    /// lab takes the ends of sim-world's ranges and refuses what sim-world would,
    /// naming the range.
    #[test]
    fn sim_worlds_ranges_are_lab_s() {
        use socioform_core::run_limits::{ANSWER_WAIT, POSE_NOISE_M, TIME_SCALE, WAIT_FOR_LAB};
        for (limit, flag) in [
            (TIME_SCALE, "--time-scale"),
            (POSE_NOISE_M, "--pose-noise-m"),
            (WAIT_FOR_LAB, "--wait-for-lab"),
            (ANSWER_WAIT, "--answer-wait"),
        ] {
            assert_eq!(limit.flag, flag);
            for end in [limit.lo, limit.hi] {
                let arg = format!("{flag}={end}");
                let parsed =
                    Cli::try_parse_from(["lab", "up", "--scenario", "s", "--out", "o", &arg]);
                assert!(parsed.is_ok(), "{arg} refused");
            }
            let arg = format!("{flag}={}", limit.hi * 2.0);
            let e = Cli::try_parse_from(["lab", "up", "--scenario", "s", "--out", "o", &arg])
                .err()
                .unwrap_or_else(|| panic!("{arg} accepted"))
                .to_string();
            assert!(
                e.contains(&format!(
                    "expected a number in [{}, {}]",
                    limit.lo, limit.hi
                )),
                "{e}"
            );
        }
    }

    #[test]
    fn bad_values_are_refused() {
        for bad in [
            &["--time-scale", "0"][..],
            &["--time-scale", "nan"],
            &["--pose-noise-m=-0.1"],
            &["--port", "0"],
            &["--namespace", "a b"],
            &["--cfg", "transport/link/tx/lease"],
            &["--cfg", ":1000"],
            &["--namespace", "a/*"],
            &["--namespace", "/a"],
            &["--localization", "gps"],
            &["--wait-for-lab=-1"],
            &["--wait-for-lab", "3601"],
            &["--wait-for-lab", "inf"],
            &["--time-scale", "5000"],
            &["--time-scale", "0.005"],
            &["--pose-noise-m", "11"],
        ] {
            let mut args = vec!["lab", "up", "--scenario", "s.toml", "--out", "o"];
            args.extend_from_slice(bad);
            assert!(Cli::try_parse_from(&args).is_err(), "{bad:?} accepted");
        }
    }
}
