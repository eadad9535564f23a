//! A stop asked for while the Zenoh session is still opening (SPEC §5): a client
//! waiting for a router that is not there yet, as the docker-compose lab's
//! processes wait at start-up (`connect/timeout_ms: -1`), stops at SIGINT or
//! SIGTERM with exit code 0 and says so, instead of dying by the signal (or, as a
//! container's first process, ignoring it until Docker's kill).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use socioform_tests::{binary, free_port, scratch, signal, workspace};

/// Starts `program` with `args` as a Zenoh client of a router that never answers,
/// waits until it says it is opening its session, sends `sig`, and checks that it
/// exits 0 and reports the stop.
fn stops_while_opening(program: &str, args: &[String], sig: &str) {
    let port = free_port();
    let mut child = Command::new(binary(program))
        .args(args)
        .args([
            "--mode",
            "client",
            "--connect",
            &format!("tcp/127.0.0.1:{port}"),
            "--no-multicast-scouting",
            "--cfg",
            "connect/timeout_ms:-1",
            "--cfg",
            "connect/exit_on_failure:false",
        ])
        .env("RUST_LOG", "info")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("start {program}: {e}"));
    let stderr = child.stderr.take().expect("stderr");
    let (tx, rx) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut seen = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while !seen
        .iter()
        .any(|l: &String| l.contains("opening the Zenoh session"))
    {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => seen.push(line),
            Err(_) => {
                let _ = child.kill();
                panic!(
                    "{program} never said it was opening its session:\n{}",
                    seen.join("\n")
                );
            }
        }
    }
    signal(child.id(), sig);
    let deadline = Instant::now() + Duration::from_secs(10);
    let status = loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            break s;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            panic!("{program} did not stop within 10 s of SIG{sig}");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    // The reader sees the pipe close once the process is gone.
    seen.extend(rx.iter());
    let log = seen.join("\n");
    assert_eq!(
        status.code(),
        Some(0),
        "{program} after SIG{sig} while opening: {status}\n{log}"
    );
    assert!(
        log.contains("before the Zenoh session opened"),
        "{program} did not report the stop:\n{log}"
    );
}

fn paper() -> String {
    workspace()
        .join("deploy/scenarios/paper-fig10.toml")
        .display()
        .to_string()
}

#[test]
fn an_agent_waiting_for_its_router_stops_at_sigterm() {
    stops_while_opening(
        "agent",
        &["--scenario".into(), paper(), "--id".into(), "1".into()],
        "TERM",
    );
}

#[test]
fn an_agent_waiting_for_its_router_stops_at_sigint() {
    stops_while_opening(
        "agent",
        &["--scenario".into(), paper(), "--id".into(), "2".into()],
        "INT",
    );
}

#[test]
fn virtual_center_waiting_for_its_router_stops_at_sigterm() {
    stops_while_opening("virtual-center", &["--scenario".into(), paper()], "TERM");
}

#[test]
fn sim_world_waiting_for_its_router_stops_at_sigterm() {
    let out = scratch("stop-before-open");
    stops_while_opening(
        "sim-world",
        &[
            "run".into(),
            "--scenario".into(),
            paper(),
            "--out".into(),
            out.display().to_string(),
            "--live".into(),
        ],
        "TERM",
    );
}

#[test]
fn vlm_server_waiting_for_its_router_stops_at_sigterm() {
    stops_while_opening("vlm-server", &["--scenario".into(), paper()], "TERM");
}
