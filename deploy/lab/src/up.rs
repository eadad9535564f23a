//! `lab up`: check the scenario, find the binaries, start the lab under the
//! supervisor, then summarise the report and choose the exit status.

use std::fs::OpenOptions;
use std::io::IsTerminal;
use std::process::ExitCode;
use std::time::SystemTime;

use socioform_core::scenario::Scenario;
use tokio::signal::unix::{signal, SignalKind};
use tokio::sync::mpsc;

use crate::cli::UpArgs;
use crate::output::{self, Formatter, Sink};
use crate::plan;
use crate::report;
use crate::supervisor::{self, Options, Stop};

/// A bad command line or scenario.
const EXIT_USAGE: u8 = 2;
/// Anything else that went wrong.
const EXIT_FAILURE: u8 = 1;

fn say(text: &str) {
    eprintln!("{}{text}", output::LAB_PREFIX);
}

/// Runs `lab up` and returns its exit status.
pub fn up(args: UpArgs) -> ExitCode {
    let text = match std::fs::read_to_string(&args.scenario) {
        Ok(t) => t,
        Err(e) => {
            say(&format!(
                "error: cannot read scenario {}: {e}",
                args.scenario.display()
            ));
            return ExitCode::from(EXIT_USAGE);
        }
    };
    let scenario = match Scenario::from_toml_str(&text, &args.scenario.display().to_string()) {
        Ok(s) => s,
        Err(e) => {
            say(&format!("error: {e}"));
            return ExitCode::from(EXIT_USAGE);
        }
    };
    if args.localization == crate::cli::Localization::Vision {
        if let Some(refusal) = scenario.vision_refusal() {
            if !args.allow_unseen {
                say(&format!("error: {refusal}"));
                return ExitCode::from(EXIT_USAGE);
            }
            say(&format!(
                "warning: running anyway (--allow-unseen): {refusal}"
            ));
            if let Some(line) = scenario.vision_gaps().gather_line(args.wait_for_lab) {
                say(&format!("warning: {line}"));
            }
        }
    }
    let ids: Vec<u32> = scenario.robots.iter().map(|r| r.id).collect();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let per_agent = plan::robots_per_agent(ids.len(), args.robots_per_agent, cores);
    if args.robots_per_agent.is_none() && per_agent > 1 {
        say(&format!(
            "{} robots on {}: up to {per_agent} robots in each agent process ({} \
             processes; one per robot would be more than {} per core in one mesh of \
             peers); --robots-per-agent 1 starts one per robot",
            ids.len(),
            plan::cores(cores),
            ids.len().div_ceil(per_agent as usize),
            plan::AGENTS_PER_CORE,
        ));
    }
    if let Some(w) = plan::crowded(ids.len(), per_agent, cores) {
        say(&format!("warning: {w}"));
    }

    let bin_dir = match args.bin_dir.clone().map_or_else(plan::default_bin_dir, Ok) {
        Ok(d) => d,
        Err(e) => {
            say(&format!("error: {e}"));
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    let bins = match plan::find_binaries(&bin_dir, args.localization) {
        Ok(b) => b,
        Err(e) => {
            say(&format!("error: {e}"));
            return ExitCode::from(EXIT_FAILURE);
        }
    };
    // sim-world's port (`--port`, or one lab chooses), then one for each other
    // process to listen on (lab::port::mesh_endpoints). The claims on the ports lab
    // chose are held until lab exits (lab::port::free_port).
    let count = plan::process_count(args.localization, ids.len(), per_agent);
    let mut ports = Vec::with_capacity(count);
    let mut _claims = Vec::with_capacity(count);
    for i in 0..count {
        let picked = match args.port {
            Some(p) if i == 0 => Ok((p, None)),
            _ => lab::port::free_port(),
        };
        match picked {
            Ok((p, claim)) => {
                ports.push(p);
                _claims.push(claim);
            }
            Err(e) => {
                say(&format!(
                    "error: cannot find a free TCP port on 127.0.0.1: {e}"
                ));
                return ExitCode::from(EXIT_FAILURE);
            }
        }
    }
    let port = ports[0];
    if let Err(e) = std::fs::create_dir_all(&args.out) {
        say(&format!(
            "error: cannot create the output directory {}: {e}",
            args.out.display()
        ));
        return ExitCode::from(EXIT_FAILURE);
    }
    let log_path = args.out.join("lab.log");
    let log = match OpenOptions::new().create(true).append(true).open(&log_path) {
        Ok(f) => f,
        Err(e) => {
            say(&format!("error: cannot open {}: {e}", log_path.display()));
            return ExitCode::from(EXIT_FAILURE);
        }
    };

    let colour = std::io::stdout().is_terminal();
    let mut specs = plan::processes(&args, &bins, &ids, per_agent, &ports);
    // Their output comes to lab through pipes: escape codes only when lab shows it on
    // a terminal (it strips them from lab.log).
    for s in &mut specs {
        s.env.push(if colour {
            ("CLICOLOR_FORCE".into(), "1".into())
        } else {
            ("NO_COLOR".into(), "1".into())
        });
    }
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            say(&format!("error: cannot start the async runtime: {e}"));
            return ExitCode::from(EXIT_FAILURE);
        }
    };

    let mut sink = Sink::new(Some(log));
    sink.lab(&format!(
        "{}: {} robots; starting {} processes from {}; Zenoh on tcp/127.0.0.1:{port} \
         (sim-world; the others in order on {}), namespace {}; localization {}; time scale {}; \
         output in {}",
        scenario.name,
        ids.len(),
        specs.len(),
        bin_dir.display(),
        ports[1..]
            .iter()
            .map(u16::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        args.namespace,
        args.localization.as_str(),
        args.time_scale,
        args.out.display()
    ));
    let started = SystemTime::now();
    let names: Vec<&str> = specs.iter().map(|s| s.name.as_str()).collect();
    let formatter = Formatter::new(&names, colour);
    let opts = Options {
        main: 0,
        keep_going: args.keep_going,
        ..Options::default()
    };

    let result = runtime.block_on(async move {
        // Signals first, so none is missed once the children run.
        let mut interrupt = signal(SignalKind::interrupt())?;
        let mut terminate = signal(SignalKind::terminate())?;
        let (stop_tx, stop_rx) = mpsc::channel(8);
        tokio::spawn(async move {
            loop {
                let stop = tokio::select! {
                    Some(()) = interrupt.recv() => Stop::Interrupt,
                    Some(()) = terminate.recv() => Stop::Terminate,
                    else => break,
                };
                if stop_tx.send(stop).await.is_err() {
                    break;
                }
            }
        });
        let (line_tx, line_rx) = mpsc::channel(1024);
        let writer = output::spawn_writer(formatter, sink, line_rx)?;
        let outcome = supervisor::run(specs, opts, stop_rx, line_tx).await;
        let sink = tokio::task::spawn_blocking(move || writer.join())
            .await
            .map_err(std::io::Error::other)?
            .map_err(|_| std::io::Error::other("the output thread panicked"))?;
        Ok::<_, std::io::Error>((outcome, sink))
    });
    // Keep the signal handlers installed, but do not wait for the forwarding task.
    runtime.shutdown_background();
    let (outcome, mut sink) = match result {
        Ok(r) => r,
        Err(e) => {
            say(&format!("error: {e}"));
            return ExitCode::from(EXIT_FAILURE);
        }
    };

    for t in &outcome.tolerated {
        sink.lab(&format!("tolerated (--keep-going): {t}"));
    }
    let report_ok = match report::read(&args.out, started).and_then(|v| report::summarize(&v)) {
        Ok(lines) => {
            for l in lines {
                sink.result(&l);
            }
            true
        }
        Err(e) => {
            sink.lab(&e);
            false
        }
    };
    let missing = report::missing(&args.out, started);
    sink.lab(&report::outputs_line(&args.out, &missing));

    let mut problems = if outcome.success() {
        Vec::new()
    } else {
        outcome.failures.clone()
    };
    if !report_ok {
        problems.push("no usable report.json".into());
    }
    if !missing.is_empty() {
        problems.push(format!("outputs missing: {}", missing.join(", ")));
    }
    let code = match outcome.stopped_by {
        Some(stop) => {
            let mut text = format!(
                "stopped by {}; exit status {}",
                stop.signal_name(),
                stop.exit_code()
            );
            if !problems.is_empty() {
                text.push_str(&format!(" (also: {})", problems.join("; ")));
            }
            sink.lab(&text);
            stop.exit_code()
        }
        None if problems.is_empty() => {
            sink.lab("done: exit status 0");
            0
        }
        None => {
            sink.lab(&format!(
                "failed: {}; exit status {EXIT_FAILURE}",
                problems.join("; ")
            ));
            EXIT_FAILURE
        }
    };
    ExitCode::from(code)
}
