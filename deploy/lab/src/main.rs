//! `lab`, socioform's launcher: the whole lab on one machine, one process per robot.
//!
//! `lab up` checks the scenario, finds the other binaries next to itself, picks a
//! free port and starts sim-world, virtual-center, one agent per robot (and
//! vlm-server for vision) as Zenoh peers on loopback. It relays their output,
//! waits for sim-world to end the run, stops the rest and summarises the report.
//!
//! Modules:
//!
//! - [`cli`]: the command line (clap).
//! - [`plan`]: which binaries, in which order, with which flags.
//! - `lab::port` (the library, shared with the tests): the free port.
//! - [`supervisor`]: generic process supervision (start, relay output, stop in
//!   order, SIGTERM then SIGKILL, signals); knows nothing about socioform and is
//!   tested with `/bin/sh` children.
//! - [`output`]: docker-compose style prefixes, colour, the log file, one writer thread.
//! - [`report`]: the summary of sim-world's `report.json`.
//! - [`up`]: `lab up` wired together, and its exit status.
//! - [`check`]: `lab check`, the judgement of a finished run (with or without a fault).
//! - [`netem`]: `lab netem`, packet loss and delay from user space where the kernel
//!   lacks `sch_netem` (the compose lab's lossy-link fault), over [`nfqueue`].

mod check;
mod cli;
mod netem;
mod nfqueue;
mod output;
mod plan;
mod report;
mod supervisor;
mod up;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = cli::Cli::parse();
    match cli.command {
        cli::Command::Up(args) => up::up(args),
        cli::Command::Check(args) => check::check(args),
        cli::Command::Netem(args) => netem::run(args),
    }
}
