//! Process supervision: start a list of programs, relay their output line by
//! line, wait for the main one, and stop the others in order.
//!
//! [`run`] knows nothing about socioform. It takes the programs, the options, a
//! channel of stop requests (the signals `lab` receives, or whatever a test
//! sends) and a channel for the output lines; it returns an [`Outcome`] saying
//! how every process ended and what went wrong.
//!
//! The rules:
//!
//! - Every child runs in its own process group, so a Ctrl-C in the terminal
//!   reaches `lab` only, and `lab` decides who is stopped when. Signals go to the
//!   whole group, so a shell's subprocesses go with it.
//! - When the main child exits, the others get SIGTERM, then SIGKILL after
//!   [`Options::grace`].
//! - A stop request (or another child failing, unless `keep_going`) first sends
//!   SIGTERM to the main child and waits up to [`Options::main_grace`] for it (so
//!   it can write its outputs), then stops the rest the same way.
//! - A second stop request kills everyone at once.
//! - Nothing outlives [`run`]: if its future is dropped half way, a guard kills
//!   every process group that has not been reaped; on Linux the children also get
//!   SIGTERM if `lab` itself dies (`PR_SET_PDEATHSIG`).

use std::ffi::OsString;
use std::fmt;
use std::io;
use std::os::unix::process::ExitStatusExt;
use std::path::PathBuf;
use std::process::{ExitStatus, Stdio};
use std::time::Duration;

use tokio::io::{AsyncBufReadExt, AsyncRead, BufReader};
use tokio::process::Command;
use tokio::sync::mpsc;
use tokio::task::JoinSet;
use tokio::time::{sleep_until, timeout_at, Instant};

/// How long the other children get between SIGTERM and SIGKILL.
pub const STOP_GRACE: Duration = Duration::from_secs(5);
/// How long the main child gets between SIGTERM and SIGKILL when `lab` is
/// stopped before the main child ends by itself.
pub const MAIN_STOP_GRACE: Duration = Duration::from_secs(10);
/// How long to wait for processes to disappear after SIGKILL.
const KILL_WAIT: Duration = Duration::from_secs(5);
/// How long to wait for the output pipes to close once every child is reaped.
const DRAIN_WAIT: Duration = Duration::from_secs(1);
/// Longer output lines are split.
pub const MAX_LINE: usize = 64 * 1024;

/// A program to start.
#[derive(Debug, Clone, PartialEq)]
pub struct ProcSpec {
    /// The name its output lines are prefixed with, e.g. `agent-1`.
    pub name: String,
    pub program: PathBuf,
    pub args: Vec<OsString>,
    /// Set in its environment, on top of `lab`'s own.
    pub env: Vec<(OsString, OsString)>,
}

impl ProcSpec {
    pub fn new<I, S>(name: &str, program: impl Into<PathBuf>, args: I) -> ProcSpec
    where
        I: IntoIterator<Item = S>,
        S: Into<OsString>,
    {
        ProcSpec {
            name: name.to_string(),
            program: program.into(),
            args: args.into_iter().map(Into::into).collect(),
            env: Vec::new(),
        }
    }
}

/// How [`run`] behaves.
#[derive(Debug, Clone)]
pub struct Options {
    /// Index of the main child in the list: the run ends when it exits.
    pub main: usize,
    /// SIGTERM → SIGKILL delay for the other children.
    pub grace: Duration,
    /// SIGTERM → SIGKILL delay for the main child when it is stopped early.
    pub main_grace: Duration,
    /// A child other than the main one that fails on its own is reported but
    /// does not stop the run nor fail it.
    pub keep_going: bool,
}

impl Default for Options {
    fn default() -> Options {
        Options {
            main: 0,
            grace: STOP_GRACE,
            main_grace: MAIN_STOP_GRACE,
            keep_going: false,
        }
    }
}

/// A request to stop everything: the signal `lab` received.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stop {
    Interrupt,
    Terminate,
}

impl Stop {
    pub fn signal_name(self) -> &'static str {
        match self {
            Stop::Interrupt => "SIGINT",
            Stop::Terminate => "SIGTERM",
        }
    }

    /// The shell convention: 128 + the signal number.
    pub fn exit_code(self) -> u8 {
        match self {
            Stop::Interrupt => 130,
            Stop::Terminate => 143,
        }
    }
}

/// Which of a child's output streams a line came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stream {
    Stdout,
    Stderr,
}

/// One whole line of output, without its line ending.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Line {
    /// From child `index` of the list given to [`run`].
    Child {
        index: usize,
        stream: Stream,
        text: String,
    },
    /// From the supervisor itself: what it did and why.
    Lab(String),
}

/// How a process ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Exit {
    Code(i32),
    Signal(i32),
}

impl Exit {
    pub fn from_status(status: ExitStatus) -> Exit {
        match (status.code(), status.signal()) {
            (Some(c), _) => Exit::Code(c),
            (None, Some(s)) => Exit::Signal(s),
            // Neither a code nor a signal cannot happen for a reaped child.
            (None, None) => Exit::Code(-1),
        }
    }

    pub fn success(self) -> bool {
        self == Exit::Code(0)
    }
}

/// The usual name of a signal number.
pub fn signal_name(sig: i32) -> Option<&'static str> {
    Some(match sig {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGALRM => "SIGALRM",
        libc::SIGTERM => "SIGTERM",
        _ => return None,
    })
}

impl fmt::Display for Exit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Exit::Code(c) => write!(f, "exited with code {c}"),
            Exit::Signal(s) => match signal_name(s) {
                Some(name) => write!(f, "was killed by signal {s} ({name})"),
                None => write!(f, "was killed by signal {s}"),
            },
        }
    }
}

/// How one child ended.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ProcOutcome {
    pub name: String,
    /// Whether it was started at all.
    pub started: bool,
    /// `None` if it could not be reaped (or was never started).
    pub exit: Option<Exit>,
    /// It ended before `lab` began to stop it.
    pub on_its_own: bool,
    /// `lab` sent it SIGKILL.
    pub killed: bool,
}

/// What [`run`] saw.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outcome {
    /// One per program, in the order given.
    pub procs: Vec<ProcOutcome>,
    /// The first stop request received, if any.
    pub stopped_by: Option<Stop>,
    /// What went wrong, one sentence each, naming the process; empty if all is well.
    pub failures: Vec<String>,
    /// Failures that `keep_going` let pass.
    pub tolerated: Vec<String>,
}

impl Outcome {
    /// The main child exited 0 and nothing else failed. A stop request is not
    /// a failure by itself; the caller decides what it means.
    pub fn success(&self) -> bool {
        self.failures.is_empty()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    /// Everyone runs; waiting for the main child.
    Running,
    /// SIGTERM sent to the main child; waiting for it.
    StoppingMain,
    /// The main child is gone; SIGTERM sent to the others.
    StoppingRest,
    /// SIGKILL sent to everyone left.
    Killing,
}

struct Proc {
    name: String,
    /// Process id, which is also its process group id.
    pid: Option<i32>,
    reaped: bool,
    exit: Option<Exit>,
    on_its_own: bool,
    killed: bool,
    /// Output pipes not yet at end of file.
    open_streams: u8,
}

impl Proc {
    fn live(&self) -> bool {
        self.pid.is_some() && !self.reaped
    }
}

/// An exit that a process asked to stop may well have: 0, or death by the
/// signal sent (some programs exit 128 + the signal number instead).
fn stopped_as_asked(exit: Exit) -> bool {
    matches!(
        exit,
        Exit::Code(0) | Exit::Code(143) | Exit::Signal(libc::SIGTERM) | Exit::Signal(libc::SIGKILL)
    )
}

/// Sends `sig` to the process group `pgid`. A group that is already gone is fine.
fn signal_group(pgid: i32, sig: i32) {
    if pgid <= 1 {
        return;
    }
    // SAFETY: killpg has no memory-safety preconditions.
    unsafe {
        libc::killpg(pgid, sig);
    }
}

/// The supervisor's state. Dropping it kills every process group not yet reaped.
struct Supervisor {
    procs: Vec<Proc>,
    opts: Options,
    lines: mpsc::Sender<Line>,
    phase: Phase,
    deadline: Option<Instant>,
    stopped_by: Option<Stop>,
    failures: Vec<String>,
    tolerated: Vec<String>,
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        for p in &self.procs {
            if let (Some(pid), false) = (p.pid, p.reaped) {
                signal_group(pid, libc::SIGKILL);
            }
        }
    }
}

fn secs(d: Duration) -> String {
    format!("{} s", d.as_secs_f64())
}

impl Supervisor {
    async fn say(&self, text: String) {
        // A closed channel means nobody listens; the messages are only lost.
        let _ = self.lines.send(Line::Lab(text)).await;
    }

    fn main_name(&self) -> &str {
        &self.procs[self.opts.main].name
    }

    fn live_names(&self) -> Vec<&str> {
        self.procs
            .iter()
            .filter(|p| p.live())
            .map(|p| p.name.as_str())
            .collect()
    }

    /// SIGTERM to the main child, then wait for it (or go straight on).
    async fn stop_main(&mut self) {
        let main = &self.procs[self.opts.main];
        match (main.pid, main.live()) {
            (Some(pid), true) => {
                signal_group(pid, libc::SIGTERM);
                self.phase = Phase::StoppingMain;
                self.deadline = Some(Instant::now() + self.opts.main_grace);
                let text = format!(
                    "sent SIGTERM to {}; waiting up to {} for it before stopping the others",
                    self.main_name(),
                    secs(self.opts.main_grace)
                );
                self.say(text).await;
            }
            _ => self.stop_rest().await,
        }
    }

    /// SIGTERM to every child left.
    async fn stop_rest(&mut self) {
        self.phase = Phase::StoppingRest;
        self.deadline = Some(Instant::now() + self.opts.grace);
        for p in self.procs.iter().filter(|p| p.live()) {
            if let Some(pid) = p.pid {
                signal_group(pid, libc::SIGTERM);
            }
        }
        let names = self.live_names();
        if !names.is_empty() {
            let text = format!(
                "stopping {} (SIGTERM, SIGKILL after {})",
                names.join(", "),
                secs(self.opts.grace)
            );
            self.say(text).await;
        }
    }

    /// SIGKILL to every child left.
    fn kill_all(&mut self) {
        self.phase = Phase::Killing;
        self.deadline = Some(Instant::now() + KILL_WAIT);
        for p in self.procs.iter_mut().filter(|p| p.live()) {
            if let Some(pid) = p.pid {
                signal_group(pid, libc::SIGKILL);
                p.killed = true;
            }
        }
    }

    async fn on_exit(&mut self, index: usize, status: io::Result<ExitStatus>) {
        self.procs[index].reaped = true;
        let name = self.procs[index].name.clone();
        let exit = match status {
            Ok(s) => Exit::from_status(s),
            Err(e) => {
                self.failures
                    .push(format!("{name}: cannot wait for it: {e}"));
                self.say(format!("{name}: cannot wait for it: {e}")).await;
                if index == self.opts.main && self.phase == Phase::Running {
                    self.stop_rest().await;
                }
                return;
            }
        };
        let p = &mut self.procs[index];
        p.exit = Some(exit);
        p.on_its_own = self.phase == Phase::Running;
        let is_main = index == self.opts.main;
        match self.phase {
            Phase::Running if is_main => {
                self.say(format!("{name} {exit}")).await;
                self.stop_rest().await;
            }
            Phase::Running => {
                if exit.success() {
                    self.say(format!("{name} {exit} on its own")).await;
                } else if self.opts.keep_going {
                    self.tolerated.push(format!("{name} {exit} mid-run"));
                    self.say(format!("{name} {exit} mid-run (--keep-going: carrying on)"))
                        .await;
                } else {
                    self.failures.push(format!("{name} {exit} mid-run"));
                    self.say(format!("{name} {exit} mid-run; stopping the lab"))
                        .await;
                    self.stop_main().await;
                }
            }
            Phase::StoppingMain if is_main => {
                self.say(format!("{name} {exit}")).await;
                self.stop_rest().await;
            }
            Phase::StoppingMain => {
                self.say(format!(
                    "{name} {exit} while {} was stopping",
                    self.main_name()
                ))
                .await;
            }
            // What a stopped process is expected to do goes without saying.
            Phase::StoppingRest | Phase::Killing if stopped_as_asked(exit) => {}
            Phase::StoppingRest | Phase::Killing => {
                self.say(format!("{name} {exit} when stopped")).await;
            }
        }
    }

    async fn on_stop(&mut self, stop: Stop) {
        let sig = stop.signal_name();
        let again = self.stopped_by.is_some();
        self.stopped_by.get_or_insert(stop);
        if again || self.phase == Phase::Killing {
            self.say(format!("got {sig} again: killing everyone now"))
                .await;
            self.kill_all();
            return;
        }
        match self.phase {
            Phase::Running => {
                let text = format!(
                    "got {sig}: stopping {} first, then the others (press Ctrl-C again to kill everyone at once)",
                    self.main_name()
                );
                self.say(text).await;
                self.stop_main().await;
            }
            _ => {
                self.say(format!(
                    "got {sig}: already stopping (press Ctrl-C again to kill everyone at once)"
                ))
                .await;
            }
        }
    }

    async fn on_deadline(&mut self) {
        match self.phase {
            Phase::Running => self.deadline = None,
            Phase::StoppingMain => {
                let main = &mut self.procs[self.opts.main];
                if let Some(pid) = main.pid {
                    signal_group(pid, libc::SIGKILL);
                    main.killed = true;
                }
                let name = main.name.clone();
                self.failures.push(format!(
                    "{name} did not stop within {} of SIGTERM and was killed",
                    secs(self.opts.main_grace)
                ));
                self.say(format!(
                    "{name} did not stop within {} of SIGTERM; sent SIGKILL",
                    secs(self.opts.main_grace)
                ))
                .await;
                self.stop_rest().await;
            }
            Phase::StoppingRest => {
                let names = self.live_names().join(", ");
                self.say(format!(
                    "{names} did not stop within {} of SIGTERM; sending SIGKILL",
                    secs(self.opts.grace)
                ))
                .await;
                self.kill_all();
            }
            Phase::Killing => {
                // Handled by the caller: give up on the rest.
                self.deadline = None;
            }
        }
    }

    fn outcome(&self) -> Outcome {
        let mut failures = self.failures.clone();
        let main = &self.procs[self.opts.main];
        match (main.pid, main.exit) {
            (None, _) => {}
            (Some(_), Some(e)) if !e.success() && !main.killed => {
                failures.push(format!("{} {e}", main.name));
            }
            (Some(_), None) if !main.reaped => {
                failures.push(format!("{} could not be stopped", main.name));
            }
            _ => {}
        }
        for (i, p) in self.procs.iter().enumerate() {
            if i != self.opts.main && p.live() {
                failures.push(format!("{} could not be stopped", p.name));
            }
        }
        Outcome {
            procs: self
                .procs
                .iter()
                .map(|p| ProcOutcome {
                    name: p.name.clone(),
                    started: p.pid.is_some(),
                    exit: p.exit,
                    on_its_own: p.on_its_own,
                    killed: p.killed,
                })
                .collect(),
            stopped_by: self.stopped_by,
            failures,
            tolerated: self.tolerated.clone(),
        }
    }
}

/// Copies `reader` to `lines` one whole line at a time. Returns `index` at end of file.
async fn relay<R: AsyncRead + Unpin>(
    index: usize,
    stream: Stream,
    reader: R,
    lines: mpsc::Sender<Line>,
) -> usize {
    let mut reader = BufReader::new(reader);
    let mut buf: Vec<u8> = Vec::new();
    let mut listening = true;
    loop {
        let chunk = match reader.fill_buf().await {
            Ok(c) => c,
            Err(_) => &[],
        };
        let at_end = chunk.is_empty();
        let emit = if at_end {
            !buf.is_empty()
        } else {
            let room = MAX_LINE - buf.len();
            let window = &chunk[..chunk.len().min(room)];
            match window.iter().position(|&b| b == b'\n') {
                Some(pos) => {
                    buf.extend_from_slice(&window[..pos]);
                    reader.consume(pos + 1);
                    true
                }
                None => {
                    let n = window.len();
                    buf.extend_from_slice(window);
                    reader.consume(n);
                    buf.len() >= MAX_LINE
                }
            }
        };
        if emit {
            if buf.last() == Some(&b'\r') {
                buf.pop();
            }
            let text = String::from_utf8_lossy(&buf).into_owned();
            buf.clear();
            // Keep reading even when nobody listens, so the child never blocks on a full pipe.
            if listening
                && lines
                    .send(Line::Child {
                        index,
                        stream,
                        text,
                    })
                    .await
                    .is_err()
            {
                listening = false;
            }
        }
        if at_end {
            return index;
        }
    }
}

fn command(spec: &ProcSpec) -> Command {
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args)
        .envs(spec.env.iter().map(|(k, v)| (k, v)))
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .kill_on_drop(true)
        .process_group(0);
    #[cfg(target_os = "linux")]
    {
        let parent = std::process::id();
        // SAFETY: the closure runs between fork and exec and only makes the
        // async-signal-safe calls prctl and getppid, without allocating.
        unsafe {
            cmd.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(io::Error::last_os_error());
                }
                // lab died before prctl took effect: do not run unsupervised.
                if libc::getppid() as u32 != parent {
                    return Err(io::Error::from_raw_os_error(libc::ESRCH));
                }
                Ok(())
            });
        }
    }
    cmd
}

/// Starts `specs` in order and supervises them until all have ended (see the
/// module documentation for the rules). Output lines and the supervisor's own
/// messages go to `lines`; stop requests come from `stop`.
pub async fn run(
    specs: Vec<ProcSpec>,
    opts: Options,
    mut stop: mpsc::Receiver<Stop>,
    lines: mpsc::Sender<Line>,
) -> Outcome {
    assert!(
        opts.main < specs.len(),
        "the main child must be in the list"
    );
    let mut sup = Supervisor {
        procs: specs
            .iter()
            .map(|s| Proc {
                name: s.name.clone(),
                pid: None,
                reaped: false,
                exit: None,
                on_its_own: false,
                killed: false,
                open_streams: 0,
            })
            .collect(),
        opts,
        lines: lines.clone(),
        phase: Phase::Running,
        deadline: None,
        stopped_by: None,
        failures: Vec::new(),
        tolerated: Vec::new(),
    };
    let mut waits: JoinSet<(usize, io::Result<ExitStatus>)> = JoinSet::new();
    let mut readers: JoinSet<usize> = JoinSet::new();

    for (index, spec) in specs.iter().enumerate() {
        match command(spec).spawn() {
            Ok(mut child) => {
                let p = &mut sup.procs[index];
                // A child that has not been waited for always has an id.
                p.pid = child.id().and_then(|id| i32::try_from(id).ok());
                if let Some(out) = child.stdout.take() {
                    p.open_streams += 1;
                    readers.spawn(relay(index, Stream::Stdout, out, lines.clone()));
                }
                if let Some(err) = child.stderr.take() {
                    p.open_streams += 1;
                    readers.spawn(relay(index, Stream::Stderr, err, lines.clone()));
                }
                waits.spawn(async move { (index, child.wait().await) });
            }
            Err(e) => {
                let text = format!(
                    "cannot start {} ({}): {e}",
                    spec.name,
                    spec.program.display()
                );
                sup.failures.push(text.clone());
                sup.say(text).await;
                sup.stop_main().await;
                break;
            }
        }
    }
    drop(lines);

    let mut stop_open = true;
    loop {
        if !sup.procs.iter().any(Proc::live) {
            break;
        }
        let deadline = sup.deadline;
        tokio::select! {
            joined = waits.join_next() => match joined {
                Some(Ok((index, status))) => sup.on_exit(index, status).await,
                Some(Err(e)) => {
                    sup.failures.push(format!("lost track of a child: {e}"));
                    break;
                }
                None => break,
            },
            got = stop.recv(), if stop_open => match got {
                Some(s) => sup.on_stop(s).await,
                None => stop_open = false,
            },
            _ = sleep_until(deadline.unwrap_or_else(Instant::now)), if deadline.is_some() => {
                if sup.phase == Phase::Killing {
                    let names = sup.live_names().join(", ");
                    sup.say(format!(
                        "{names} still there {} after SIGKILL; giving up on them",
                        secs(KILL_WAIT)
                    ))
                    .await;
                    break;
                }
                sup.on_deadline().await;
            }
        }
    }

    if sup.phase != Phase::Running && !sup.procs.iter().any(Proc::live) {
        sup.say("all processes have ended".into()).await;
    }

    // Every child is reaped; wait for their output to end. A pipe still open
    // belongs to a leftover subprocess: kill its group.
    let mut killed_leftovers = false;
    let mut drain_deadline = Instant::now() + DRAIN_WAIT;
    while !readers.is_empty() {
        match timeout_at(drain_deadline, readers.join_next()).await {
            Ok(Some(Ok(index))) => sup.procs[index].open_streams -= 1,
            Ok(Some(Err(_))) | Ok(None) => {}
            Err(_) if !killed_leftovers => {
                killed_leftovers = true;
                for p in sup.procs.iter().filter(|p| p.open_streams > 0) {
                    if let Some(pid) = p.pid {
                        signal_group(pid, libc::SIGKILL);
                    }
                    let text = format!(
                        "{}: output still open after it ended (a leftover subprocess?); killed its process group",
                        p.name
                    );
                    sup.say(text).await;
                }
                drain_deadline = Instant::now() + DRAIN_WAIT;
            }
            Err(_) => {
                readers.abort_all();
                break;
            }
        }
    }
    sup.outcome()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;
    use tokio::task::JoinHandle;
    use tokio::time::timeout;

    /// Deadline for anything a test waits on.
    const PATIENCE: Duration = Duration::from_secs(20);

    fn sh(name: &str, script: &str) -> ProcSpec {
        ProcSpec::new(name, "/bin/sh", ["-c", script])
    }

    fn opts(main: usize) -> Options {
        Options {
            main,
            grace: Duration::from_millis(300),
            main_grace: Duration::from_secs(5),
            keep_going: false,
        }
    }

    /// The test's end of a supervised run.
    struct Harness {
        stop: mpsc::Sender<Stop>,
        lines: mpsc::Receiver<Line>,
        seen: Vec<Line>,
        task: JoinHandle<Outcome>,
    }

    fn start(specs: Vec<ProcSpec>, opts: Options) -> Harness {
        let (stop_tx, stop_rx) = mpsc::channel(4);
        let (line_tx, line_rx) = mpsc::channel(64);
        Harness {
            stop: stop_tx,
            lines: line_rx,
            seen: Vec::new(),
            task: tokio::spawn(run(specs, opts, stop_rx, line_tx)),
        }
    }

    impl Harness {
        /// Reads lines until one matches; panics at the deadline or if the run ends first.
        async fn wait_for(&mut self, what: impl Fn(&Line) -> bool) {
            if self.seen.iter().any(&what) {
                return;
            }
            let found = timeout(PATIENCE, async {
                while let Some(line) = self.lines.recv().await {
                    let hit = what(&line);
                    self.seen.push(line);
                    if hit {
                        return true;
                    }
                }
                false
            })
            .await;
            assert_eq!(found, Ok(true), "line not seen; got {:#?}", self.seen);
        }

        /// Waits until child `index` printed `text`.
        async fn wait_child(&mut self, index: usize, text: &str) {
            self.wait_for(
                |l| matches!(l, Line::Child { index: i, text: t, .. } if *i == index && t == text),
            )
            .await;
        }

        async fn wait_lab(&mut self, part: &str) {
            self.wait_for(|l| matches!(l, Line::Lab(t) if t.contains(part)))
                .await;
        }

        /// Reads the rest of the output and the outcome.
        async fn finish(mut self) -> (Outcome, Vec<Line>) {
            let rest = timeout(PATIENCE, async {
                while let Some(line) = self.lines.recv().await {
                    self.seen.push(line);
                }
            })
            .await;
            assert!(rest.is_ok(), "output did not end; got {:#?}", self.seen);
            let outcome = timeout(PATIENCE, self.task)
                .await
                .expect("run did not end")
                .expect("run panicked");
            (outcome, self.seen)
        }
    }

    fn child_lines(lines: &[Line], index: usize, stream: Stream) -> Vec<String> {
        lines
            .iter()
            .filter_map(|l| match l {
                Line::Child {
                    index: i,
                    stream: s,
                    text,
                } if *i == index && *s == stream => Some(text.clone()),
                _ => None,
            })
            .collect()
    }

    fn lab_lines(lines: &[Line]) -> Vec<&str> {
        lines
            .iter()
            .filter_map(|l| match l {
                Line::Lab(t) => Some(t.as_str()),
                _ => None,
            })
            .collect()
    }

    fn temp_dir(tag: &str) -> PathBuf {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        let dir = std::env::temp_dir().join(format!(
            "lab-supervisor-{tag}-{}-{nanos}",
            std::process::id()
        ));
        std::fs::create_dir_all(&dir).expect("temp dir");
        dir
    }

    /// Whether a process is gone (or a zombie nobody has reaped yet).
    fn gone(pid: i32) -> bool {
        match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
            Err(_) => true,
            Ok(stat) => stat
                .rsplit(')')
                .next()
                .is_some_and(|rest| rest.trim_start().starts_with('Z')),
        }
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn output_lines_arrive_whole_and_in_order_per_process() {
        let dir = temp_dir("order");
        let d = dir.display();
        let long = "x".repeat(20_000);
        let printer = |tag: &str| {
            format!(
                "echo $$ > {d}/{tag}.tmp; mv {d}/{tag}.tmp {d}/{tag}.pid; \
                 i=1; while [ $i -le 300 ]; do echo \"{tag} out $i\"; echo \"{tag} err $i\" >&2; i=$((i+1)); done; \
                 echo {long}; printf 'no newline at the end'"
            )
        };
        // The main child ends once both printers have ended and been reaped.
        let main = format!(
            "for t in a b; do \
               while [ ! -e {d}/$t.pid ]; do sleep 0.01; done; \
               while kill -0 $(cat {d}/$t.pid) 2>/dev/null; do sleep 0.01; done; \
             done; echo main done"
        );
        let specs = vec![
            sh("main", &main),
            sh("a", &printer("a")),
            sh("b", &printer("b")),
        ];
        let (outcome, lines) = start(specs, opts(0)).finish().await;
        assert!(outcome.success(), "{outcome:#?}");
        for (index, tag) in [(1, "a"), (2, "b")] {
            let mut want: Vec<String> = (1..=300).map(|i| format!("{tag} out {i}")).collect();
            want.push(long.clone());
            want.push("no newline at the end".into());
            assert_eq!(child_lines(&lines, index, Stream::Stdout), want);
            let want_err: Vec<String> = (1..=300).map(|i| format!("{tag} err {i}")).collect();
            assert_eq!(child_lines(&lines, index, Stream::Stderr), want_err);
            assert_eq!(outcome.procs[index].exit, Some(Exit::Code(0)));
        }
        assert_eq!(child_lines(&lines, 0, Stream::Stdout), vec!["main done"]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn an_overlong_line_is_split_not_lost() {
        let specs = vec![sh("main", &format!("printf '%0{}d\\n' 0", MAX_LINE + 10))];
        let (outcome, lines) = start(specs, opts(0)).finish().await;
        assert!(outcome.success());
        let got = child_lines(&lines, 0, Stream::Stdout);
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].len(), MAX_LINE);
        assert_eq!(got[1].len(), 10);
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn when_the_main_child_exits_the_others_are_stopped() {
        let dir = temp_dir("main-exits");
        let d = dir.display();
        let main = format!("while [ ! -e {d}/1 ] || [ ! -e {d}/2 ]; do sleep 0.01; done; echo bye");
        let specs = vec![
            sh("main", &main),
            sh("one", &format!("touch {d}/1; exec sleep 30")),
            sh(
                "two",
                &format!(
                    "trap 'echo two stops; exit 0' TERM; touch {d}/2; while :; do sleep 0.01; done"
                ),
            ),
        ];
        let started = Instant::now();
        let (outcome, lines) = start(specs, opts(0)).finish().await;
        assert!(outcome.success(), "{outcome:#?}");
        assert_eq!(outcome.stopped_by, None);
        assert_eq!(outcome.procs[0].exit, Some(Exit::Code(0)));
        assert_eq!(outcome.procs[1].exit, Some(Exit::Signal(libc::SIGTERM)));
        assert_eq!(outcome.procs[2].exit, Some(Exit::Code(0)));
        assert!(outcome.procs.iter().all(|p| !p.killed));
        assert!(!outcome.procs[1].on_its_own && !outcome.procs[2].on_its_own);
        assert_eq!(child_lines(&lines, 2, Stream::Stdout), vec!["two stops"]);
        assert!(started.elapsed() < Duration::from_secs(10));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_child_that_ignores_sigterm_is_killed_after_the_grace_period() {
        let dir = temp_dir("stubborn");
        let d = dir.display();
        // The stubborn shell leaves a subprocess behind too: SIGKILL goes to its group.
        let stubborn = format!("trap '' TERM; sleep 30 & echo $! > {d}/pid; touch {d}/ready; wait");
        let main = format!("while [ ! -e {d}/ready ]; do sleep 0.01; done");
        let specs = vec![sh("main", &main), sh("stubborn", &stubborn)];
        let o = opts(0);
        let grace = o.grace;
        let started = Instant::now();
        let (outcome, lines) = start(specs, o).finish().await;
        let took = started.elapsed();
        assert!(outcome.success(), "{outcome:#?}");
        assert_eq!(outcome.procs[1].exit, Some(Exit::Signal(libc::SIGKILL)));
        assert!(outcome.procs[1].killed);
        assert!(took >= grace, "killed before the grace period: {took:?}");
        assert!(took < Duration::from_secs(10), "took {took:?}");
        assert!(
            lab_lines(&lines)
                .iter()
                .any(|l| l.contains("stubborn did not stop") && l.contains("SIGKILL")),
            "{lines:#?}"
        );
        let pid: i32 = std::fs::read_to_string(dir.join("pid"))
            .expect("pid file")
            .trim()
            .parse()
            .expect("pid");
        let left = timeout(PATIENCE, async {
            while !gone(pid) {
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        })
        .await;
        assert!(
            left.is_ok(),
            "the stubborn child's subprocess {pid} survived"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_child_failing_mid_run_fails_the_run_and_is_named() {
        let dir = temp_dir("crash");
        let d = dir.display();
        let main = format!(
            "trap 'echo main stops; exit 0' TERM; touch {d}/ready; while :; do sleep 0.01; done"
        );
        let crasher =
            format!("while [ ! -e {d}/ready ]; do sleep 0.01; done; echo about to fail; exit 3");
        let specs = vec![
            sh("main", &main),
            sh("steady", "exec sleep 30"),
            sh("crasher", &crasher),
        ];
        let (outcome, lines) = start(specs, opts(0)).finish().await;
        assert!(!outcome.success());
        assert_eq!(outcome.stopped_by, None);
        assert_eq!(outcome.failures, vec!["crasher exited with code 3 mid-run"]);
        assert_eq!(outcome.procs[2].exit, Some(Exit::Code(3)));
        assert!(outcome.procs[2].on_its_own);
        // The main child is asked to stop first, then the rest.
        assert_eq!(outcome.procs[0].exit, Some(Exit::Code(0)));
        assert_eq!(child_lines(&lines, 0, Stream::Stdout), vec!["main stops"]);
        assert_eq!(outcome.procs[1].exit, Some(Exit::Signal(libc::SIGTERM)));
        let lab = lab_lines(&lines);
        let term_main = lab
            .iter()
            .position(|l| l.starts_with("sent SIGTERM to main"));
        let stop_rest = lab.iter().position(|l| l.starts_with("stopping steady"));
        assert!(
            matches!((term_main, stop_rest), (Some(a), Some(b)) if a < b),
            "{lab:#?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn keep_going_reports_a_failing_child_but_carries_on() {
        let dir = temp_dir("keep-going");
        let d = dir.display();
        let main = format!("while [ ! -e {d}/go ]; do sleep 0.01; done; echo main ends");
        let specs = vec![sh("main", &main), sh("crasher", "kill -9 $$")];
        let mut h = start(
            specs,
            Options {
                keep_going: true,
                ..opts(0)
            },
        );
        h.wait_lab("crasher was killed by signal 9 (SIGKILL) mid-run (--keep-going")
            .await;
        std::fs::write(dir.join("go"), "").expect("go file");
        let (outcome, lines) = h.finish().await;
        assert!(outcome.success(), "{outcome:#?}");
        assert_eq!(
            outcome.tolerated,
            vec!["crasher was killed by signal 9 (SIGKILL) mid-run"]
        );
        assert_eq!(child_lines(&lines, 0, Stream::Stdout), vec!["main ends"]);
        assert_eq!(outcome.procs[0].exit, Some(Exit::Code(0)));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_stop_request_stops_the_main_child_first() {
        let dir = temp_dir("stop");
        let d = dir.display();
        let main = format!(
            "trap 'touch {d}/main-stopped; exit 0' TERM; echo ready; while :; do sleep 0.01; done"
        );
        // Exits 7 if it is asked to stop before the main child has stopped.
        let other = format!(
            "trap '[ -e {d}/main-stopped ] && exit 0 || exit 7' TERM; echo ready; while :; do sleep 0.01; done"
        );
        let specs = vec![sh("main", &main), sh("other", &other)];
        let mut h = start(specs, opts(0));
        h.wait_child(0, "ready").await;
        h.wait_child(1, "ready").await;
        h.stop.send(Stop::Interrupt).await.expect("stop");
        let (outcome, lines) = h.finish().await;
        assert_eq!(outcome.stopped_by, Some(Stop::Interrupt));
        assert!(outcome.success(), "{outcome:#?}");
        assert_eq!(outcome.procs[0].exit, Some(Exit::Code(0)));
        assert_eq!(outcome.procs[1].exit, Some(Exit::Code(0)));
        assert!(
            lab_lines(&lines)
                .iter()
                .any(|l| l.starts_with("got SIGINT")),
            "{lines:#?}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_main_child_that_ignores_sigterm_is_killed_after_its_grace_period() {
        let specs = vec![
            sh(
                "main",
                "trap '' TERM; echo ready; while :; do sleep 0.01; done",
            ),
            sh("other", "exec sleep 30"),
        ];
        let o = Options {
            main_grace: Duration::from_millis(300),
            ..opts(0)
        };
        let mut h = start(specs, o);
        h.wait_child(0, "ready").await;
        h.stop.send(Stop::Terminate).await.expect("stop");
        let (outcome, _) = h.finish().await;
        assert_eq!(outcome.stopped_by, Some(Stop::Terminate));
        assert_eq!(outcome.procs[0].exit, Some(Exit::Signal(libc::SIGKILL)));
        assert!(outcome.procs[0].killed);
        assert_eq!(outcome.procs[1].exit, Some(Exit::Signal(libc::SIGTERM)));
        assert_eq!(
            outcome.failures,
            vec!["main did not stop within 0.3 s of SIGTERM and was killed"]
        );
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_second_stop_request_kills_everyone_at_once() {
        let specs = vec![
            sh(
                "main",
                "trap '' TERM; echo ready; while :; do sleep 0.01; done",
            ),
            sh(
                "other",
                "trap '' TERM; echo ready; while :; do sleep 0.01; done",
            ),
        ];
        let o = Options {
            main_grace: Duration::from_secs(60),
            grace: Duration::from_secs(60),
            ..opts(0)
        };
        let started = Instant::now();
        let mut h = start(specs, o);
        h.wait_child(0, "ready").await;
        h.wait_child(1, "ready").await;
        h.stop.send(Stop::Interrupt).await.expect("stop");
        h.wait_lab("sent SIGTERM to main").await;
        h.stop.send(Stop::Interrupt).await.expect("stop");
        let (outcome, lines) = h.finish().await;
        assert!(started.elapsed() < Duration::from_secs(15));
        assert_eq!(outcome.stopped_by, Some(Stop::Interrupt));
        for p in &outcome.procs {
            assert_eq!(p.exit, Some(Exit::Signal(libc::SIGKILL)), "{p:?}");
            assert!(p.killed);
        }
        assert!(
            lab_lines(&lines)
                .iter()
                .any(|l| l.starts_with("got SIGINT again")),
            "{lines:#?}"
        );
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_program_that_cannot_start_fails_the_run_and_stops_the_others() {
        let specs = vec![
            sh("main", "trap 'exit 0' TERM; while :; do sleep 0.01; done"),
            ProcSpec::new("ghost", Path::new("/nonexistent/ghost"), ["--flag"]),
            sh("never", "echo should not start"),
        ];
        let (outcome, lines) = start(specs, opts(0)).finish().await;
        assert!(!outcome.success());
        assert!(
            outcome.failures[0].starts_with("cannot start ghost (/nonexistent/ghost)"),
            "{outcome:#?}"
        );
        // It may or may not have set its trap yet; it is stopped either way.
        assert!(outcome.procs[0].exit.is_some());
        assert!(!outcome.procs[1].started && !outcome.procs[2].started);
        assert!(child_lines(&lines, 2, Stream::Stdout).is_empty());
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn a_failing_main_child_fails_the_run() {
        let specs = vec![
            sh("main", "echo oops >&2; exit 2"),
            sh("other", "exec sleep 30"),
        ];
        let (outcome, lines) = start(specs, opts(0)).finish().await;
        assert_eq!(outcome.failures, vec!["main exited with code 2"]);
        assert_eq!(child_lines(&lines, 0, Stream::Stderr), vec!["oops"]);
        assert_eq!(outcome.procs[1].exit, Some(Exit::Signal(libc::SIGTERM)));
    }

    #[tokio::test(flavor = "multi_thread")]
    async fn dropping_the_run_kills_the_children() {
        let dir = temp_dir("drop");
        let d = dir.display();
        let specs = vec![
            sh(
                "main",
                &format!("echo $$ > {d}/main.pid; echo ready; exec sleep 30"),
            ),
            sh(
                "other",
                &format!("echo $$ > {d}/other.pid; echo ready; exec sleep 30"),
            ),
        ];
        let mut h = start(specs, opts(0));
        h.wait_child(0, "ready").await;
        h.wait_child(1, "ready").await;
        h.task.abort();
        let _ = h.task.await;
        for name in ["main.pid", "other.pid"] {
            let pid: i32 = std::fs::read_to_string(dir.join(name))
                .expect("pid file")
                .trim()
                .parse()
                .expect("pid");
            let left = timeout(PATIENCE, async {
                while !gone(pid) {
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            })
            .await;
            assert!(left.is_ok(), "{name} {pid} survived");
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn exits_read_well() {
        assert_eq!(Exit::Code(3).to_string(), "exited with code 3");
        assert_eq!(
            Exit::Signal(9).to_string(),
            "was killed by signal 9 (SIGKILL)"
        );
        assert_eq!(Exit::Signal(64).to_string(), "was killed by signal 64");
        assert_eq!(Stop::Interrupt.exit_code(), 130);
        assert_eq!(Stop::Terminate.exit_code(), 143);
    }
}
