//! `sim-world bench-latency` end to end: it starts an agent process and a
//! `bench-pong` process, measures every pose it registers (answered or lost) and
//! all three raw baselines, and stops its children. Only counts and the shape of
//! the line are checked here; the figures themselves are the benchmark's to
//! report (tests never judge wall-clock times).

use std::process::Command;

/// Runs `sim-world bench-latency --robots N --rate 10 --seconds S` with `extra`
/// arguments, which must succeed, and returns its one JSON line (one robot count).
fn bench(robots: u64, seconds: u32, extra: &[&str]) -> serde_json::Value {
    let out = Command::new(socioform_tests::binary("sim-world"))
        .args(["bench-latency", "--robots", &robots.to_string()])
        .args(["--rate", "10", "--seconds", &seconds.to_string()])
        .args(extra)
        .output()
        .expect("run sim-world bench-latency");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "bench-latency failed: {stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "one JSON line per robot count: {stdout}");
    serde_json::from_str(lines[0]).expect("a JSON line")
}

#[test]
fn bench_latency_accounts_for_every_pose_and_measures_its_baselines() {
    let robots = 3;
    let v = bench(robots, 3, &[]);
    let int = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"));
    let num = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
    assert_eq!(int("robots"), robots);
    assert_eq!(
        int("agent_processes"),
        1,
        "one agent process by default: {v}"
    );
    // 3 s at 10 Hz in turns of 2 s: two turns, 30 ticks of 3 poses each.
    assert_eq!(int("segments"), 2);
    let (samples, lost) = (int("samples"), int("lost"));
    assert_eq!(
        samples + lost,
        30 * robots,
        "every registered pose is answered or counted lost"
    );
    assert!(lost * 10 <= samples + lost, "most poses answered: {v}");
    // An agent hosting several robots answers in its batch, which leaves first.
    assert!(
        int("answered_by_batch") * 10 >= samples * 9,
        "most commands arrive first in the agent's batch: {v}"
    );
    assert!(int("pose_batch_bytes") > 0, "{v}");
    for k in [
        "p50_ms",
        "p99_ms",
        "raw_rtt_p50_ms",
        "raw_rtt_p99_ms",
        "raw_rate_rtt_p50_ms",
        "raw_rate_rtt_p99_ms",
        "raw_burst_rtt_p50_ms",
        "raw_burst_rtt_p99_ms",
        "ratio_to_target",
        "ratio_to_rate_target",
        "ratio_to_burst_target",
        "agent_rss_mib",
        "agent_rss_mib_total",
    ] {
        let x = num(k);
        assert!(x.is_finite() && x > 0.0, "{k} = {x} in {v}");
    }
    // CPU time is counted in 10 ms ticks of the kernel: a short run may read 0.
    let cpu = num("agent_cpu_ms_per_tick");
    assert!(
        cpu.is_finite() && cpu >= 0.0,
        "agent_cpu_ms_per_tick = {cpu} in {v}"
    );
    assert!(
        int("states_heard") > 0,
        "the bench hears the agent's states as sim-world does: {v}"
    );
    assert_eq!(int("formation"), 1, "robots alone by default: {v}");
    assert_eq!(
        int("states_with_neighbours"),
        0,
        "a robot alone hears no neighbour: {v}"
    );
    // The per-robot copies of the batched commands still come (COPY_DEFER later).
    assert_eq!(
        int("copied_to_own_key"),
        samples,
        "every answered pose's command also arrives on its robot's own key: {v}"
    );
    // The two legs, split at the agent's decision by the wall clock both processes
    // read (a step of that clock could make one negative, so only their being
    // measured is checked).
    for k in [
        "to_decision_p50_ms",
        "to_decision_p99_ms",
        "from_decision_p50_ms",
        "from_decision_p99_ms",
    ] {
        assert!(num(k).is_finite(), "{k} in {v}");
    }
    assert!(num("to_decision_p99_ms") >= num("to_decision_p50_ms"));
    assert!(num("from_decision_p99_ms") >= num("from_decision_p50_ms"));
    assert!(num("p99_ms") >= num("p50_ms"));
    assert!(num("raw_rtt_p99_ms") >= num("raw_rtt_p50_ms"));
}

/// With `--robots-per-agent 1` each robot has its own agent process, as `lab up`
/// starts a few robots: every command comes on its robot's own key (an agent of
/// one robot puts no batch), and the memory of all the processes is counted.
#[test]
fn bench_latency_runs_one_agent_process_per_robot() {
    let robots = 2;
    let v = bench(robots, 2, &["--robots-per-agent", "1"]);
    let int = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"));
    let num = |k: &str| v[k].as_f64().unwrap_or_else(|| panic!("{k} in {v}"));
    assert_eq!(int("agent_processes"), robots, "{v}");
    let (samples, lost) = (int("samples"), int("lost"));
    assert_eq!(samples + lost, 20 * robots, "every registered pose: {v}");
    assert!(lost * 10 <= samples + lost, "most poses answered: {v}");
    assert_eq!(int("answered_by_batch"), 0, "no agent puts a batch: {v}");
    assert_eq!(int("copied_to_own_key"), samples, "{v}");
    let (one, all) = (num("agent_rss_mib"), num("agent_rss_mib_total"));
    assert!(one > 0.0 && all > one, "two processes' memory: {v}");
    assert!(int("states_heard") > 0, "{v}");
}

/// With `--formation K` the robots walk in formations of K as the lab's do, and
/// each decision takes its mates' states: every robot's states come to name the
/// mate it heard.
#[test]
fn bench_latency_formations_decide_on_their_mates_states() {
    let robots = 4;
    let v = bench(robots, 2, &["--formation", "2"]);
    let int = |k: &str| v[k].as_u64().unwrap_or_else(|| panic!("{k} in {v}"));
    assert_eq!(int("formation"), 2, "{v}");
    let (samples, lost) = (int("samples"), int("lost"));
    assert_eq!(samples + lost, 20 * robots, "every registered pose: {v}");
    assert!(lost * 10 <= samples + lost, "most poses answered: {v}");
    // The first decisions may come before a mate's first state; every later one
    // hears it (the neighbour timeout outlasts the baselines' turns).
    let (states, with) = (int("states_heard"), int("states_with_neighbours"));
    assert!(
        with > 0 && with + 4 * robots >= states,
        "states that heard a mate, {with} of {states}: {v}"
    );
}

/// A group size of 0 is refused before anything starts.
#[test]
fn bench_latency_refuses_zero_robots_per_agent() {
    let out = Command::new(socioform_tests::binary("sim-world"))
        .args(["bench-latency", "--robots", "2", "--robots-per-agent", "0"])
        .output()
        .expect("run sim-world bench-latency");
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("--robots-per-agent"), "{stderr}");
}

/// The processes whose parent is `pid`, by their command line.
fn children_of(pid: u32) -> Vec<(u32, String)> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(child) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let stat = std::fs::read_to_string(format!("/proc/{child}/stat")).unwrap_or_default();
        // The parent's pid is the second field after the command's parenthesis.
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|s| s.parse::<u32>().ok());
        if ppid == Some(pid) {
            let cmd = std::fs::read_to_string(format!("/proc/{child}/cmdline"))
                .unwrap_or_default()
                .replace('\0', " ");
            found.push((child, cmd));
        }
    }
    found
}

/// A process that exists and is not a zombie.
fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            s.rsplit_once(')')
                .and_then(|(_, r)| r.split_whitespace().next().map(str::to_string))
        })
        .is_some_and(|state| state != "Z")
}

/// SIGTERM to sim-world mid-run stops its agent processes too (they used to be
/// left running, their parent gone).
#[test]
fn bench_latency_stopped_by_sigterm_leaves_no_agent_running() {
    use std::time::{Duration, Instant};
    let mut bench = Command::new(socioform_tests::binary("sim-world"))
        .args([
            "bench-latency",
            "--robots",
            "2",
            "--rate",
            "10",
            "--seconds",
            "60",
        ])
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start sim-world bench-latency");
    let pid = bench.id();
    let deadline = Instant::now() + Duration::from_secs(60);
    let agent = loop {
        if let Some((child, _)) = children_of(pid)
            .into_iter()
            .find(|(_, cmd)| cmd.contains("--ids"))
        {
            break child;
        }
        assert!(Instant::now() < deadline, "no agent process started");
        assert!(
            bench.try_wait().expect("poll").is_none(),
            "bench-latency ended early"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let killed = Command::new("kill")
        .args(["-TERM", &pid.to_string()])
        .status()
        .expect("kill");
    assert!(killed.success());
    let status = socioform_tests::wait_exit(
        &mut bench,
        "bench-latency (SIGTERM)",
        Duration::from_secs(20),
    );
    assert!(
        !status.success(),
        "a stopped benchmark is not a success: {status}"
    );
    let deadline = Instant::now() + Duration::from_secs(10);
    while alive(agent) {
        if Instant::now() > deadline {
            let _ = Command::new("kill")
                .args(["-KILL", &agent.to_string()])
                .status();
            panic!("agent process {agent} still running after bench-latency stopped");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}
