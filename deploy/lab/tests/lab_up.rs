//! `lab up` end to end, with stand-in shell scripts for sim-world, virtual-center,
//! agent and vlm-server (in a `--bin-dir`), so the launcher is tested without the real
//! programs: flags, prefixed output and lab.log, the report, exit statuses,
//! Ctrl-C and SIGTERM.
//!
//! The stand-ins read `LAB_FAKE_DIR` (where they record their arguments),
//! `FAKE_SIM` (how sim-world behaves) and `FAKE_FAIL_ID` (an agent that crashes).

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::sync::OnceLock;
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncReadExt, BufReader};
use tokio::process::{Child, Command};
use tokio::time::timeout;

const PATIENCE: Duration = Duration::from_secs(30);

const SIM_WORLD: &str = r#"#!/bin/sh
out=""; prev=""
for a in "$@"; do [ "$prev" = "--out" ] && out="$a"; prev="$a"; done
printf '%s\n' "$@" > "$LAB_FAKE_DIR/sim-world.args"
write_outputs() {
  cp "$LAB_FAKE_DIR/report.json" "$out/report.json"
  : > "$out/trajectories.csv"; : > "$out/trajectories.png"
  : > "$out/timeseries.png"; : > "$out/recording.mcap"
}
echo "fake sim-world starting"
echo "a line on stderr" >&2
case "${FAKE_SIM:-finish}" in
finish)
  # Like the real one: wait for the agents, then run the scenario to its end.
  names="virtual-center agent-1 agent-2 agent-3 agent-4"
  case " $* " in *" vision "*) names="$names vlm-server" ;; esac
  for name in $names; do
    while [ ! -e "$LAB_FAKE_DIR/$name.args" ]; do sleep 0.01; done
  done
  write_outputs; echo "scenario done"; exit 0 ;;
until-signal)
  trap 'write_outputs; echo "got TERM, wrote outputs"; exit 0' TERM
  touch "$LAB_FAKE_DIR/sim-ready"; echo ready
  while :; do sleep 0.01; done ;;
fail)
  echo "boom" >&2; exit 4 ;;
partial)
  # Ends well, but without its plots and its recording.
  cp "$LAB_FAKE_DIR/report.json" "$out/report.json"; : > "$out/trajectories.csv"
  exit 0 ;;
wait-log)
  # Ends once lab has noticed agent-2's crash.
  while ! grep -q "agent-2 exited with code 3" "$out/lab.log" 2>/dev/null; do sleep 0.01; done
  write_outputs; exit 0 ;;
esac
"#;

const VIRTUAL_CENTER: &str = r#"#!/bin/sh
# Say "up" before leaving the marker the tests and the fake sim-world wait on, so
# the line is in lab's pipe by the time anyone acts on the marker.
echo "virtual center up"
printf '%s\n' "$@" > "$LAB_FAKE_DIR/virtual-center.tmp"
mv "$LAB_FAKE_DIR/virtual-center.tmp" "$LAB_FAKE_DIR/virtual-center.args"
exec sleep 60
"#;

const AGENT: &str = r#"#!/bin/sh
id=""; prev=""
for a in "$@"; do [ "$prev" = "--id" ] && id="$a"; prev="$a"; done
echo "agent $id up"
printf '%s\n' "$@" > "$LAB_FAKE_DIR/agent-$id.tmp"
mv "$LAB_FAKE_DIR/agent-$id.tmp" "$LAB_FAKE_DIR/agent-$id.args"
if [ "$id" = "${FAKE_FAIL_ID:-none}" ]; then
  [ "$FAKE_SIM" = until-signal ] && while [ ! -e "$LAB_FAKE_DIR/sim-ready" ]; do sleep 0.01; done
  echo "agent $id crashing" >&2
  exit 3
fi
exec sleep 60
"#;

const VLM_SERVER: &str = r#"#!/bin/sh
echo "vlm-server up"
printf '%s\n' "$@" > "$LAB_FAKE_DIR/vlm-server.tmp"
mv "$LAB_FAKE_DIR/vlm-server.tmp" "$LAB_FAKE_DIR/vlm-server.args"
exec sleep 60
"#;

const REPORT: &str = r#"{
  "schema": "socioform.report/1",
  "scenario": "paper-fig10",
  "robots_count": 4,
  "simulated_s": 75.9,
  "min_robot_distance": { "value_m": 0.4359, "t_s": 37.5, "pair": [3, 4] },
  "min_obstacle_clearance": { "value_m": 0.031, "centre_distance_m": 0.381429, "t_s": 19.9, "robot": 3, "obstacle": 1 },
  "body_overlaps": { "robot_robot": 0, "robot_obstacle": 0, "total": 0 },
  "reached": 4,
  "groups": [ { "name": "formation", "members": [1, 2, 3], "formation_rms_final_m": 0.0 } ]
}"#;

fn unique_dir(tag: &str) -> PathBuf {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let dir = std::env::temp_dir().join(format!("lab-up-{tag}-{}-{nanos}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

/// The stand-in binaries, written once before any test starts a process (so no
/// forked child holds a script open for writing when it is run).
fn fake_bin_dir() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        use std::os::unix::fs::PermissionsExt;
        let dir = unique_dir("bin");
        for (name, text) in [
            ("sim-world", SIM_WORLD),
            ("virtual-center", VIRTUAL_CENTER),
            ("agent", AGENT),
            ("vlm-server", VLM_SERVER),
        ] {
            let path = dir.join(name);
            std::fs::write(&path, text).expect("write script");
            std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755)).expect("chmod");
        }
        dir
    })
}

fn scenario() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-fig10.toml")
}

/// One `lab up` run: its scratch directory (stand-in records) and output directory.
struct Run {
    fake: PathBuf,
    out: PathBuf,
}

impl Run {
    fn new(tag: &str) -> Run {
        let fake = unique_dir(tag);
        std::fs::write(fake.join("report.json"), REPORT).expect("report");
        let out = fake.join("out");
        Run { fake, out }
    }

    fn command(&self, sim: &str, extra: &[&str]) -> Command {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_lab"));
        cmd.arg("up")
            .arg("--scenario")
            .arg(scenario())
            .arg("--out")
            .arg(&self.out)
            .arg("--bin-dir")
            .arg(fake_bin_dir())
            // A truth run (a vision run: `vision_up`).
            .args(["--localization", "truth"])
            .args(extra)
            .env("LAB_FAKE_DIR", &self.fake)
            .env("FAKE_SIM", sim)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .kill_on_drop(true);
        cmd
    }

    fn args_of(&self, name: &str) -> Vec<String> {
        std::fs::read_to_string(self.fake.join(format!("{name}.args")))
            .unwrap_or_else(|e| panic!("{name} did not record its arguments: {e}"))
            .lines()
            .map(str::to_string)
            .collect()
    }

    fn log(&self) -> String {
        std::fs::read_to_string(self.out.join("lab.log")).expect("lab.log")
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.fake);
    }
}

struct Ended {
    code: Option<i32>,
    stdout: String,
    stderr: String,
}

/// Waits for `child` to end, reading what is left of its output.
async fn finish(mut child: Child, mut stdout_head: String) -> Ended {
    let mut out = child.stdout.take().expect("stdout");
    let mut err = child.stderr.take().expect("stderr");
    let ended = timeout(PATIENCE, async {
        let mut rest = String::new();
        let mut stderr = String::new();
        let (a, b) = tokio::join!(
            out.read_to_string(&mut rest),
            err.read_to_string(&mut stderr)
        );
        a.expect("read stdout");
        b.expect("read stderr");
        let status = child.wait().await.expect("wait");
        stdout_head.push_str(&rest);
        Ended {
            code: status.code(),
            stdout: stdout_head,
            stderr,
        }
    })
    .await;
    ended.expect("lab did not end in time")
}

async fn run_to_end(mut cmd: Command) -> Ended {
    finish(cmd.spawn().expect("start lab"), String::new()).await
}

/// The value after `flag` in `args`.
fn flag<'a>(args: &'a [String], flag: &str) -> &'a str {
    let i = args
        .iter()
        .position(|a| a == flag)
        .unwrap_or_else(|| panic!("no {flag} in {args:?}"));
    &args[i + 1]
}

#[tokio::test(flavor = "multi_thread")]
async fn a_run_starts_everyone_prefixes_their_output_and_prints_the_report() {
    let run = Run::new("ok");
    let end = run_to_end(run.command("finish", &["--time-scale", "4"])).await;
    assert_eq!(end.code, Some(0), "stderr:\n{}", end.stderr);

    // Flags: sim-world listens; each other process listens on a port of its own and
    // connects to sim-world's and to that of every process started before it.
    let sim = run.args_of("sim-world");
    assert_eq!(sim[0], "run");
    assert!(sim.contains(&"--live".to_string()), "{sim:?}");
    assert_eq!(flag(&sim, "--time-scale"), "4");
    assert_eq!(flag(&sim, "--localization"), "truth");
    assert_eq!(flag(&sim, "--namespace"), "socioform");
    assert!(sim.contains(&"--no-multicast-scouting".to_string()));
    let listen = flag(&sim, "--listen").to_string();
    assert!(listen.starts_with("tcp/127.0.0.1:"), "{listen}");
    let mut before = vec![listen.clone()];
    for name in ["virtual-center", "agent-1", "agent-2", "agent-3", "agent-4"] {
        let a = run.args_of(name);
        let connects: Vec<&String> = a
            .windows(2)
            .filter(|w| w[0] == "--connect")
            .map(|w| &w[1])
            .collect();
        assert_eq!(connects, before.iter().collect::<Vec<_>>(), "{name}");
        let own = flag(&a, "--listen").to_string();
        assert!(
            own.starts_with("tcp/127.0.0.1:") && !before.contains(&own) && !own.ends_with(":0"),
            "{name} listens on {own}, after {before:?}"
        );
        assert!(
            a.windows(2)
                .any(|w| w[0] == "--cfg" && w[1] == lab::port::MESH_NO_AUTOCONNECT),
            "{name} keeps gossip autoconnect on: {a:?}"
        );
        assert!(
            a.windows(2)
                .any(|w| w[0] == "--cfg" && w[1] == lab::port::MESH_FAST_RETRY),
            "{name} retries a refused link only after Zenoh's 1 s: {a:?}"
        );
        before.push(own);
    }
    assert_eq!(flag(&run.args_of("agent-3"), "--id"), "3");

    // Output: prefixed, padded to "virtual-center", no colour on a pipe.
    assert!(!end.stdout.contains('\x1b'));
    for line in [
        "sim-world      | fake sim-world starting",
        "sim-world      | scenario done",
        "virtual-center | virtual center up",
        "agent-4        | agent 4 up",
        "lab | paper-fig10: 4 robots, 75.9 s simulated; closest robots 0.436 m (R3–R4); \
         closest obstacle centre 0.381 m; overlaps 0; goals 4/4; formation \"formation\" final RMS 0.000 m",
    ] {
        assert!(
            end.stdout.lines().any(|l| l == line),
            "missing {line:?} in\n{}",
            end.stdout
        );
    }
    assert!(
        end.stderr.contains("lab | done: exit status 0"),
        "{}",
        end.stderr
    );

    let log = run.log();
    for line in [
        "sim-world      | a line on stderr",
        "agent-1        | agent 1 up",
        "lab | sim-world exited with code 0",
        "lab | done: exit status 0",
    ] {
        assert!(log.lines().any(|l| l == line), "missing {line:?} in\n{log}");
    }
}

/// `lab up` of `scenario` with the stand-ins and lab's defaults otherwise (vision).
fn vision_up(run: &Run, scenario: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_lab"));
    c.args(["up", "--out"])
        .arg(&run.out)
        .arg("--scenario")
        .arg(scenario)
        .arg("--bin-dir")
        .arg(fake_bin_dir())
        .env("LAB_FAKE_DIR", &run.fake)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

#[tokio::test(flavor = "multi_thread")]
async fn a_bad_scenario_exits_2() {
    let run = Run::new("bad-scenario");
    let bad = run.fake.join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\nduration = \"long\"\n").expect("write");
    let end = run_to_end(vision_up(&run, &bad)).await;
    assert_eq!(end.code, Some(2));
    assert!(end.stderr.contains("bad.toml"), "{}", end.stderr);
    assert!(!run.fake.join("sim-world.args").exists());
}

/// hall-100.toml under the default camera: half its robots wear no marker and
/// the rest start or walk out of the image, so a vision run is refused before
/// anything starts, naming what is missing.
#[tokio::test(flavor = "multi_thread")]
async fn a_scenario_the_camera_cannot_follow_is_refused_with_vision() {
    let run = Run::new("unseen");
    let hall = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/hall-100.toml");
    let end = run_to_end(vision_up(&run, &hall)).await;
    assert_eq!(end.code, Some(2), "{}", end.stderr);
    for part in [
        "error: --localization vision cannot follow hall-100: robots 50–100 wear no marker",
        "start out of the camera's image",
        "--localization truth",
        "(README, Vision; --allow-unseen runs it anyway)",
    ] {
        assert!(end.stderr.contains(part), "no {part:?} in {}", end.stderr);
    }
    assert!(!run.fake.join("sim-world.args").exists());
}

/// With `--allow-unseen` the same kind of scenario runs: the refusal becomes a
/// warning and sim-world is told to run it too.
#[tokio::test(flavor = "multi_thread")]
async fn allow_unseen_runs_a_scenario_the_camera_cannot_follow() {
    let run = Run::new("allow-unseen");
    let text = std::fs::read_to_string(scenario()).expect("scenario");
    let moved = text.replace("start = [7.1790, 0.4428]", "start = [30.0, 0.4428]");
    assert_ne!(moved, text, "R4's start is where this test expects it");
    let file = run.fake.join("r4-away.toml");
    std::fs::write(&file, moved).expect("write");
    let end = run_to_end(vision_up(&run, &file)).await;
    assert_eq!(end.code, Some(2), "{}", end.stderr);
    assert!(!run.fake.join("sim-world.args").exists());

    let mut cmd = vision_up(&run, &file);
    cmd.args(["--allow-unseen", "--wait-for-lab", "2"])
        .env("FAKE_SIM", "finish")
        .stdin(Stdio::null())
        .kill_on_drop(true);
    let end = run_to_end(cmd).await;
    assert_eq!(end.code, Some(0), "{}", end.stderr);
    assert!(
        end.stderr.contains(
            "warning: running anyway (--allow-unseen): --localization vision cannot follow \
             paper-fig10: robot 4 starts out of the camera's image"
        ),
        "{}",
        end.stderr
    );
    assert!(
        end.stderr.contains(
            "warning: robot 4 is not seen at its start (no marker, or out of the image), so \
             its agent never reports ready: sim-world waits 2 s (--wait-for-lab) before it \
             starts the clock without it"
        ),
        "{}",
        end.stderr
    );
    let sim = run.args_of("sim-world");
    assert_eq!(flag(&sim, "--localization"), "vision");
    assert!(sim.contains(&"--allow-unseen".to_string()), "{sim:?}");
    assert_eq!(flag(&sim, "--wait-for-lab"), "2");
    assert!(!run.args_of("vlm-server").is_empty());
}

#[tokio::test(flavor = "multi_thread")]
async fn a_missing_binary_is_named_and_exits_1() {
    let run = Run::new("no-bin");
    let empty = run.fake.join("empty-bin");
    std::fs::create_dir_all(&empty).expect("dir");
    let _ = fake_bin_dir();
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_lab"));
    cmd.args(["up", "--scenario"])
        .arg(scenario())
        .arg("--out")
        .arg(&run.out)
        .arg("--bin-dir")
        .arg(&empty)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let end = run_to_end(cmd).await;
    assert_eq!(end.code, Some(1));
    assert!(
        end.stderr
            .contains(&empty.join("sim-world").display().to_string()),
        "{}",
        end.stderr
    );
    assert!(
        end.stderr.contains("cargo build --workspace"),
        "{}",
        end.stderr
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_failing_sim_world_fails_the_lab() {
    let run = Run::new("sim-fails");
    let end = run_to_end(run.command("fail", &[])).await;
    assert_eq!(end.code, Some(1));
    assert!(
        end.stdout.contains("sim-world      | boom"),
        "{}",
        end.stdout
    );
    assert!(
        end.stderr
            .contains("failed: sim-world exited with code 4; no usable report.json"),
        "{}",
        end.stderr
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_run_that_leaves_an_output_missing_fails_the_lab() {
    let run = Run::new("sim-partial");
    let end = run_to_end(run.command("partial", &[])).await;
    assert_eq!(end.code, Some(1), "{}", end.stderr);
    // The report is still printed.
    assert!(end.stdout.contains("lab | paper-fig10"), "{}", end.stdout);
    assert!(
        end.stderr.contains(
            "failed: outputs missing: trajectories.png, timeseries.png, recording.mcap; \
             exit status 1"
        ),
        "{}",
        end.stderr
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_crashing_agent_stops_and_fails_the_lab() {
    let run = Run::new("agent-fails");
    let mut cmd = run.command("until-signal", &[]);
    cmd.env("FAKE_FAIL_ID", "2");
    let end = run_to_end(cmd).await;
    assert_eq!(end.code, Some(1), "{}", end.stderr);
    assert!(
        end.stderr
            .contains("failed: agent-2 exited with code 3 mid-run"),
        "{}",
        end.stderr
    );
    // sim-world was stopped first and still wrote its outputs.
    assert!(end
        .stdout
        .contains("sim-world      | got TERM, wrote outputs"));
    assert!(end.stdout.contains("lab | paper-fig10: 4 robots"));
}

#[tokio::test(flavor = "multi_thread")]
async fn keep_going_tolerates_a_crashing_agent() {
    let run = Run::new("keep-going");
    let mut cmd = run.command("wait-log", &["--keep-going"]);
    cmd.env("FAKE_FAIL_ID", "2");
    let end = run_to_end(cmd).await;
    assert_eq!(end.code, Some(0), "{}", end.stderr);
    assert!(
        end.stderr
            .contains("tolerated (--keep-going): agent-2 exited with code 3 mid-run"),
        "{}",
        end.stderr
    );
}

/// Starts lab and waits until sim-world is ready.
async fn start_until_ready(run: &Run) -> (Child, String) {
    let mut child = run.command("until-signal", &[]).spawn().expect("start lab");
    let mut stdout = BufReader::new(child.stdout.take().expect("stdout"));
    let mut head = String::new();
    let ready = timeout(PATIENCE, async {
        loop {
            let mut line = String::new();
            if stdout.read_line(&mut line).await.expect("read") == 0 {
                return false;
            }
            head.push_str(&line);
            if line == "sim-world      | ready\n" {
                return true;
            }
        }
    })
    .await;
    assert_eq!(ready, Ok(true), "sim-world never got ready:\n{head}");
    child.stdout = Some(stdout.into_inner());
    (child, head)
}

/// Starts lab, waits until sim-world is ready, sends `sig` to lab.
async fn signalled(sig: i32, tag: &str) -> (Run, Ended) {
    let run = Run::new(tag);
    let (child, head) = start_until_ready(&run).await;
    let pid = child.id().expect("lab runs") as i32;
    // SAFETY: kill has no memory-safety preconditions.
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0);
    let end = finish(child, head).await;
    (run, end)
}

#[tokio::test(flavor = "multi_thread")]
async fn ctrl_c_stops_sim_world_first_and_exits_130() {
    let (run, end) = signalled(libc::SIGINT, "sigint").await;
    assert_eq!(end.code, Some(130), "{}", end.stderr);
    assert!(end.stderr.contains("lab | got SIGINT"), "{}", end.stderr);
    assert!(end
        .stdout
        .contains("sim-world      | got TERM, wrote outputs"));
    assert!(
        end.stdout.contains("lab | paper-fig10: 4 robots"),
        "{}",
        end.stdout
    );
    assert!(end.stderr.contains("stopped by SIGINT; exit status 130"));
    assert!(run.out.join("trajectories.csv").is_file());
    assert!(run
        .log()
        .contains("lab | stopped by SIGINT; exit status 130"));
}

#[tokio::test(flavor = "multi_thread")]
async fn sigterm_stops_the_lab_and_exits_143() {
    let (_run, end) = signalled(libc::SIGTERM, "sigterm").await;
    assert_eq!(end.code, Some(143), "{}", end.stderr);
    assert!(end.stderr.contains("lab | got SIGTERM"), "{}", end.stderr);
    assert!(
        end.stdout.contains("lab | paper-fig10: 4 robots"),
        "{}",
        end.stdout
    );
}

#[cfg(target_os = "linux")]
#[tokio::test(flavor = "multi_thread")]
async fn when_lab_itself_is_killed_its_children_get_sigterm() {
    let run = Run::new("sigkill");
    let (mut child, _) = start_until_ready(&run).await;
    child.start_kill().expect("SIGKILL lab");
    let status = timeout(PATIENCE, child.wait()).await.expect("lab ends");
    assert_eq!(
        std::os::unix::process::ExitStatusExt::signal(&status.expect("wait")),
        Some(libc::SIGKILL)
    );
    // The orphaned sim-world is told to stop (PR_SET_PDEATHSIG) and writes its outputs.
    let report = run.out.join("trajectories.csv");
    let written = timeout(PATIENCE, async {
        while !report.exists() {
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    })
    .await;
    assert!(written.is_ok(), "sim-world was not stopped when lab died");
}
