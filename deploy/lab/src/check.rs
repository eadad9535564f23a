//! `lab check`: judges one finished run from its output directory (sim-world's
//! `report.json` and `trajectories.csv`), with or without a fault in it.
//!
//! Every run must meet the paper acceptance: no two robot centres under
//! `--min-separation` (0.40 m: bodies of radius 0.2 m touch there), no body
//! overlap, every goal reached, every formation's final RMS within
//! `--max-final-rms` (0.05 m).
//!
//! A run with a fault names the faulty robots and the fault's window in simulated
//! time (`--fault-start`, `--fault-end`, read from the simulation clock by whoever
//! injected it) and what SPEC §5 says the robots do:
//!
//! - `--expect stop`: the robot gets no command (its agent is cut off, hung, dead,
//!   or the router is gone), so sim-world stands it once its newest command is older
//!   than `--cmd-timeout`. Checked: it was walking when the fault began; it stood
//!   within `cmd-timeout + allowance` of the start, and kept standing until the
//!   fault's end (less the allowance); it walked again afterwards.
//! - `--expect degrade`: the robot's link is lossy and slow. Checked: it stood for
//!   longer in the fault's window than in the same window of a fault-free
//!   `--baseline` run (its late commands are not walked), and still walked.
//!
//! In both cases the robots that are not faulty keep walking through the window,
//! and, with `--baseline`, the recovery time is measured: from the fault's end until
//! the faulty robot is back within `--recovery-tolerance` of where the fault-free
//! run has it at the same instant, and stays there to the end.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Args, ValueEnum};
use serde_json::Value;

/// A sample displacement below this (m) is standing still: sim-world stands a
/// robot with a zero step, so a standing robot does not move at all.
const STILL_M: f64 = 1e-4;
/// Walking before the fault: at least this mean speed (m/s) over the second before it.
const WALKING_MPS: f64 = 0.02;
/// Keeping going: a robot that is not faulty walks at least this far (m) during
/// the fault's window.
const KEEPS_GOING_M: f64 = 0.05;
/// The stop that answers a fault lasts at least this long (simulated s): a robot
/// also stands for a sample now and then when a command comes late.
const MIN_STOP_S: f64 = 1.0;
/// Degrading: the faulty robot stands for at least this much more of the window
/// (a fraction) than in the fault-free run.
const MORE_STANDING: f64 = 0.05;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Expect {
    /// The robot gets no command: sim-world stands it
    Stop,
    /// The robot's link is lossy and slow: it walks only while its commands are fresh
    Degrade,
}

#[derive(Debug, Clone, Args)]
pub struct CheckArgs {
    /// The run's output directory (report.json, trajectories.csv)
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// A fault-free run of the same scenario, for the recovery time (and `--expect degrade`)
    #[arg(long, value_name = "DIR")]
    pub baseline: Option<PathBuf>,
    /// The faulty robots' ids (comma separated), or `all`
    #[arg(long, value_name = "IDS", requires_all = ["fault_start", "fault_end", "expect"])]
    pub faulty: Option<String>,
    /// Simulated time (s) the fault began
    #[arg(long, value_name = "S", requires = "faulty")]
    pub fault_start: Option<f64>,
    /// Simulated time (s) the fault was lifted
    #[arg(long, value_name = "S", requires = "faulty")]
    pub fault_end: Option<f64>,
    /// What SPEC §5 says the faulty robots do
    #[arg(long, value_enum, requires = "faulty")]
    pub expect: Option<Expect>,
    /// sim-world's --cmd-timeout (simulated s)
    #[arg(long, value_name = "S", default_value_t = 0.5)]
    pub cmd_timeout: f64,
    /// Slack (simulated s) for the time it takes to apply or lift a fault and to read the clock
    #[arg(long, value_name = "S", default_value_t = 1.0)]
    pub allowance: f64,
    /// Closest allowed robot centres (m)
    #[arg(long, value_name = "M", default_value_t = 0.40)]
    pub min_separation: f64,
    /// Largest allowed final formation RMS (m)
    #[arg(long, value_name = "M", default_value_t = 0.05)]
    pub max_final_rms: f64,
    /// Back on the fault-free trajectory: within this distance of it (m)
    #[arg(long, value_name = "M", default_value_t = 0.1)]
    pub recovery_tolerance: f64,
}

/// One robot's samples: (t, x, y), in time order.
pub type Track = Vec<(f64, f64, f64)>;

/// Parses `trajectories.csv` (`t,id,x,y,theta`) into one track per robot.
pub fn parse_trajectories(text: &str) -> Result<BTreeMap<u32, Track>, String> {
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim().starts_with("t,id,x,y") => {}
        other => {
            return Err(format!(
                "line 1: expected the header t,id,x,y,theta, found {:?}",
                other.map(|(_, h)| h).unwrap_or("")
            ))
        }
    }
    let mut tracks: BTreeMap<u32, Track> = BTreeMap::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let bad = || format!("line {}: expected t,id,x,y,theta, found {line:?}", n + 1);
        if f.len() < 4 {
            return Err(bad());
        }
        let t: f64 = f[0].trim().parse().map_err(|_| bad())?;
        let id: u32 = f[1].trim().parse().map_err(|_| bad())?;
        let x: f64 = f[2].trim().parse().map_err(|_| bad())?;
        let y: f64 = f[3].trim().parse().map_err(|_| bad())?;
        if !(t.is_finite() && x.is_finite() && y.is_finite()) {
            return Err(bad());
        }
        let track = tracks.entry(id).or_default();
        // sim-world writes the last instant once more at the end; keep one copy.
        if track.last().is_some_and(|&(t0, _, _)| t <= t0) {
            continue;
        }
        track.push((t, x, y));
    }
    if tracks.is_empty() {
        return Err("no samples".into());
    }
    Ok(tracks)
}

/// The closest pair of centres at the instants both were sampled: (distance, t, a, b).
pub fn min_separation(tracks: &BTreeMap<u32, Track>) -> Option<(f64, f64, u32, u32)> {
    let ids: Vec<u32> = tracks.keys().copied().collect();
    let mut best: Option<(f64, f64, u32, u32)> = None;
    for (i, a) in ids.iter().enumerate() {
        for b in &ids[i + 1..] {
            let (ta, tb) = (&tracks[a], &tracks[b]);
            let (mut j, mut k) = (0, 0);
            while j < ta.len() && k < tb.len() {
                let (t1, x1, y1) = ta[j];
                let (t2, x2, y2) = tb[k];
                if (t1 - t2).abs() < 1e-6 {
                    let d = (x1 - x2).hypot(y1 - y2);
                    if best.is_none_or(|(bd, ..)| d < bd) {
                        best = Some((d, t1, *a, *b));
                    }
                    j += 1;
                    k += 1;
                } else if t1 < t2 {
                    j += 1;
                } else {
                    k += 1;
                }
            }
        }
    }
    best
}

/// Mean speed (m/s) over the samples within [from, to].
pub fn mean_speed(track: &Track, from: f64, to: f64) -> Option<f64> {
    let inside: Vec<&(f64, f64, f64)> = track
        .iter()
        .filter(|s| s.0 >= from - 1e-9 && s.0 <= to + 1e-9)
        .collect();
    let (first, last) = (inside.first()?, inside.last()?);
    if last.0 - first.0 <= 0.0 {
        return None;
    }
    let path: f64 = inside
        .windows(2)
        .map(|w| (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2))
        .sum();
    Some(path / (last.0 - first.0))
}

/// Intervals (start, end) in which the robot stood still, from the sample intervals
/// whose displacement is under `STILL_M`.
pub fn standing_intervals(track: &Track) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    for w in track.windows(2) {
        let ((t0, x0, y0), (t1, x1, y1)) = (w[0], w[1]);
        if (x1 - x0).hypot(y1 - y0) < STILL_M {
            match out.last_mut() {
                Some(last) if (last.1 - t0).abs() < 1e-9 => last.1 = t1,
                _ => out.push((t0, t1)),
            }
        }
    }
    out
}

/// The fraction of [from, to] in which the robot stood still.
pub fn standing_fraction(track: &Track, from: f64, to: f64) -> f64 {
    if to <= from {
        return 0.0;
    }
    let stood: f64 = standing_intervals(track)
        .iter()
        .map(|&(a, b)| (b.min(to) - a.max(from)).max(0.0))
        .sum();
    // An empty sum is -0.0: printed as "-0%" otherwise.
    (stood + 0.0) / (to - from)
}

/// How far the robot walked within [from, to] (m).
pub fn walked(track: &Track, from: f64, to: f64) -> f64 {
    track
        .windows(2)
        .filter(|w| w[0].0 >= from - 1e-9 && w[1].0 <= to + 1e-9)
        .map(|w| (w[1].1 - w[0].1).hypot(w[1].2 - w[0].2))
        .sum()
}

/// Where a track has the robot at `t`: linear between samples, the last sample after its end.
pub fn position_at(track: &Track, t: f64) -> Option<(f64, f64)> {
    let (first, last) = (track.first()?, track.last()?);
    if t <= first.0 {
        return Some((first.1, first.2));
    }
    if t >= last.0 {
        return Some((last.1, last.2));
    }
    let k = track.partition_point(|s| s.0 <= t);
    let (a, b) = (track[k - 1], track[k]);
    let u = if b.0 > a.0 {
        (t - a.0) / (b.0 - a.0)
    } else {
        0.0
    };
    Some((a.1 + u * (b.1 - a.1), a.2 + u * (b.2 - a.2)))
}

/// The first instant at or after `from` after which the track stays within `tol` of
/// the baseline at every later sample; None if it never does.
pub fn recovered_at(track: &Track, baseline: &Track, from: f64, tol: f64) -> Option<f64> {
    let mut since: Option<f64> = None;
    for &(t, x, y) in track.iter().filter(|s| s.0 >= from - 1e-9) {
        let (bx, by) = position_at(baseline, t)?;
        if (x - bx).hypot(y - by) <= tol {
            since.get_or_insert(t);
        } else {
            since = None;
        }
    }
    since
}

/// What the faulty robot did in the fault's window.
#[derive(Debug, Clone, PartialEq)]
pub struct Reaction {
    pub id: u32,
    /// Mean speed over the second before the fault (m/s).
    pub speed_before: f64,
    /// The standing interval that answers the fault (`Stop`): it begins at or after
    /// the fault's start less the allowance.
    pub stood: Option<(f64, f64)>,
    /// Fraction of the window stood still, and the same in the baseline run.
    pub standing: f64,
    pub standing_baseline: Option<f64>,
    pub walked_in_window: f64,
    pub recovered_at: Option<f64>,
}

/// A fault to judge: faulty robots, window in simulated time, what they do.
#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    pub faulty: Vec<u32>,
    pub start: f64,
    pub end: f64,
    pub expect: Expect,
}

/// The judgement of one run: figures to print and failures (empty: passed).
#[derive(Debug, Clone, Default)]
pub struct Verdict {
    pub figures: String,
    pub failures: Vec<String>,
}

/// Judges a run from its report and trajectories.
pub fn judge(
    args: &CheckArgs,
    report: &Value,
    tracks: &BTreeMap<u32, Track>,
    baseline: Option<&BTreeMap<u32, Track>>,
    fault: Option<&Fault>,
) -> Verdict {
    let mut v = Verdict::default();
    let mut fig = String::new();

    // Separation: sim-world checks every step; the samples are checked here too.
    let rep_min = report
        .pointer("/min_robot_distance/value_m")
        .and_then(Value::as_f64);
    let rep_t = report
        .pointer("/min_robot_distance/t_s")
        .and_then(Value::as_f64);
    let sampled = min_separation(tracks);
    let min = match (rep_min, sampled) {
        (Some(r), Some((s, ..))) => Some(r.min(s)),
        (Some(r), None) => Some(r),
        (None, Some((s, ..))) => Some(s),
        (None, None) => None,
    };
    match min {
        Some(m) => {
            let _ = write!(fig, "min separation {m:.3} m");
            if let Some((_, t, a, b)) = sampled.filter(|s| s.0 <= m + 1e-12) {
                let _ = write!(fig, " (R{a}-R{b} at {t:.1} s)");
            } else if let Some(t) = rep_t {
                let _ = write!(fig, " (at {t:.1} s)");
            }
            if m < args.min_separation {
                v.failures.push(format!(
                    "robot centres {m:.3} m apart, under {:.2} m",
                    args.min_separation
                ));
            }
        }
        None if tracks.len() > 1 => v.failures.push("no separation measured".into()),
        None => {}
    }
    let overlaps = report
        .pointer("/body_overlaps/total")
        .and_then(Value::as_u64);
    if overlaps != Some(0) {
        v.failures
            .push(format!("body overlaps in report.json: {overlaps:?}"));
    }

    if let Some(f) = fault {
        let others: Vec<u32> = tracks
            .keys()
            .copied()
            .filter(|id| !f.faulty.contains(id))
            .collect();
        for id in &f.faulty {
            let Some(track) = tracks.get(id) else {
                v.failures
                    .push(format!("robot {id} is not in trajectories.csv"));
                continue;
            };
            let r = react(args, f, *id, track, baseline.and_then(|b| b.get(id)));
            let _ = write!(fig, "; R{id}: walking {:.3} m/s", r.speed_before);
            if r.speed_before < WALKING_MPS {
                v.failures.push(format!(
                    "R{id} was not walking when the fault began ({:.3} m/s): the case proves nothing",
                    r.speed_before
                ));
            }
            match f.expect {
                Expect::Stop => match r.stood {
                    Some((a, b)) => {
                        let _ = write!(
                            fig,
                            ", stopped {:.2} s after the fault began, stood {a:.1}-{b:.1} s",
                            a - f.start
                        );
                        if a - f.start > args.cmd_timeout + args.allowance {
                            v.failures.push(format!(
                                "R{id} stopped {:.2} s after the fault began, later than {:.2} s",
                                a - f.start,
                                args.cmd_timeout + args.allowance
                            ));
                        }
                        if b < f.end - args.allowance {
                            v.failures.push(format!(
                                "R{id} walked again at {b:.1} s, before the fault ended at {:.1} s",
                                f.end
                            ));
                        }
                        if walked(track, b, f64::INFINITY) < KEEPS_GOING_M {
                            v.failures
                                .push(format!("R{id} never walked again after the fault"));
                        }
                    }
                    None => v.failures.push(format!(
                        "R{id} never stood still after the fault began at {:.1} s",
                        f.start
                    )),
                },
                Expect::Degrade => {
                    let _ = write!(fig, ", stood {:.0}% of the fault", 100.0 * r.standing);
                    match r.standing_baseline {
                        Some(b) => {
                            let _ = write!(fig, " ({:.0}% without it)", 100.0 * b);
                            if r.standing < b + MORE_STANDING {
                                v.failures.push(format!(
                                    "R{id} stood {:.0}% of the fault's window, not more than the {:.0}% of the fault-free run",
                                    100.0 * r.standing,
                                    100.0 * b
                                ));
                            }
                        }
                        None => v.failures.push("--expect degrade needs --baseline".into()),
                    }
                    let _ = write!(fig, ", walked {:.2} m in it", r.walked_in_window);
                    if r.walked_in_window < KEEPS_GOING_M {
                        v.failures.push(format!(
                            "R{id} walked {:.2} m in the fault's window: it did not degrade, it stopped",
                            r.walked_in_window
                        ));
                    }
                }
            }
            if baseline.is_some() {
                match r.recovered_at {
                    Some(t) => {
                        let _ = write!(fig, ", recovered {:.1} s after the fault", t - f.end);
                    }
                    None => {
                        let _ = write!(fig, ", not back on the fault-free path by the end");
                    }
                }
            }
        }
        for id in &others {
            let w = walked(&tracks[id], f.start, f.end);
            if w < KEEPS_GOING_M {
                v.failures.push(format!(
                    "R{id} is not faulty but walked only {w:.3} m during the fault"
                ));
            }
        }
        if !others.is_empty() {
            let least = others
                .iter()
                .map(|id| walked(&tracks[id], f.start, f.end))
                .fold(f64::INFINITY, f64::min);
            let _ = write!(fig, "; the others walked >= {least:.2} m during it");
        }
    }

    // Recovery: goals and formations at the end.
    let robots = report
        .get("robots")
        .and_then(Value::as_array)
        .cloned()
        .unwrap_or_default();
    let reached = robots
        .iter()
        .filter(|r| r.get("reached").and_then(Value::as_bool) == Some(true))
        .count();
    let _ = write!(fig, "; goals {reached}/{}", robots.len());
    if robots.is_empty() || reached < robots.len() {
        let missed: Vec<String> = robots
            .iter()
            .filter(|r| r.get("reached").and_then(Value::as_bool) != Some(true))
            .map(|r| {
                format!(
                    "R{}",
                    r.get("id").and_then(Value::as_u64).unwrap_or_default()
                )
            })
            .collect();
        v.failures.push(if robots.is_empty() {
            "report.json lists no robots".into()
        } else {
            format!("goals not reached: {}", missed.join(", "))
        });
    }
    let groups = report
        .get("groups")
        .and_then(Value::as_array)
        .cloned()
        .unwrap_or_default();
    let mut worst: Option<f64> = None;
    for g in &groups {
        let members = g
            .get("members")
            .and_then(Value::as_array)
            .map_or(0, Vec::len);
        let rms = g.get("formation_rms_final_m").and_then(Value::as_f64);
        let name = g.get("name").and_then(Value::as_str).unwrap_or("?");
        match rms {
            Some(r) if r.is_finite() => {
                if members > 1 {
                    worst = Some(worst.map_or(r, |w: f64| w.max(r)));
                }
                if r > args.max_final_rms {
                    v.failures.push(format!(
                        "formation {name} ends {r:.3} m RMS off its shape, over {:.2} m",
                        args.max_final_rms
                    ));
                }
            }
            _ => v
                .failures
                .push(format!("formation {name}: no final RMS in report.json")),
        }
    }
    if let Some(w) = worst {
        let _ = write!(fig, "; final formation RMS {w:.3} m");
    }
    v.figures = fig;
    v
}

fn react(
    args: &CheckArgs,
    f: &Fault,
    id: u32,
    track: &Track,
    baseline: Option<&Track>,
) -> Reaction {
    let speed_before = mean_speed(track, f.start - 1.0, f.start).unwrap_or(0.0);
    let stood = standing_intervals(track)
        .into_iter()
        .find(|&(a, b)| a >= f.start - args.allowance && b >= f.start && b - a >= MIN_STOP_S);
    Reaction {
        id,
        speed_before,
        stood,
        standing: standing_fraction(track, f.start, f.end),
        standing_baseline: baseline.map(|b| standing_fraction(b, f.start, f.end)),
        walked_in_window: walked(track, f.start, f.end),
        recovered_at: baseline.and_then(|b| recovered_at(track, b, f.end, args.recovery_tolerance)),
    }
}

fn read_run(dir: &Path) -> Result<(Value, BTreeMap<u32, Track>), String> {
    let rp = dir.join("report.json");
    let text =
        std::fs::read_to_string(&rp).map_err(|e| format!("cannot read {}: {e}", rp.display()))?;
    let report: Value =
        serde_json::from_str(&text).map_err(|e| format!("invalid {}: {e}", rp.display()))?;
    let tp = dir.join("trajectories.csv");
    let text =
        std::fs::read_to_string(&tp).map_err(|e| format!("cannot read {}: {e}", tp.display()))?;
    let tracks = parse_trajectories(&text).map_err(|e| format!("{}: {e}", tp.display()))?;
    Ok((report, tracks))
}

fn fault_of(args: &CheckArgs, tracks: &BTreeMap<u32, Track>) -> Result<Option<Fault>, String> {
    let Some(spec) = &args.faulty else {
        return Ok(None);
    };
    let (Some(start), Some(end), Some(expect)) = (args.fault_start, args.fault_end, args.expect)
    else {
        return Err("--faulty needs --fault-start, --fault-end and --expect".into());
    };
    if !(start.is_finite() && end.is_finite() && start >= 0.0 && end > start) {
        return Err(format!(
            "the fault's window {start}..{end} s: expected 0 <= start < end"
        ));
    }
    let faulty: Vec<u32> = if spec == "all" {
        tracks.keys().copied().collect()
    } else {
        spec.split(',')
            .map(|s| {
                s.trim()
                    .parse::<u32>()
                    .map_err(|_| format!("--faulty {spec}: expected ids like 1,3 or `all`"))
            })
            .collect::<Result<_, _>>()?
    };
    Ok(Some(Fault {
        faulty,
        start,
        end,
        expect,
    }))
}

/// `lab check`: prints the run's figures on one line, then `PASS` or each failure,
/// and exits 0 when it passed, 1 when it did not, 2 when it could not judge.
pub fn check(args: CheckArgs) -> ExitCode {
    for (flag, x) in [
        ("--cmd-timeout", args.cmd_timeout),
        ("--allowance", args.allowance),
        ("--min-separation", args.min_separation),
        ("--max-final-rms", args.max_final_rms),
        ("--recovery-tolerance", args.recovery_tolerance),
    ] {
        if !(x.is_finite() && x >= 0.0) {
            eprintln!("error: {flag} {x}: expected a non-negative number");
            return ExitCode::from(2);
        }
    }
    let (report, tracks) = match read_run(&args.out) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let baseline = match args.baseline.as_deref().map(read_run).transpose() {
        Ok(b) => b.map(|(_, t)| t),
        Err(e) => {
            eprintln!("error: baseline: {e}");
            return ExitCode::from(2);
        }
    };
    let fault = match fault_of(&args, &tracks) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let v = judge(&args, &report, &tracks, baseline.as_ref(), fault.as_ref());
    let mut text = format!("{}\n", v.figures);
    if v.failures.is_empty() {
        text.push_str("PASS\n");
    } else {
        for f in &v.failures {
            text.push_str(&format!("FAIL: {f}\n"));
        }
    }
    // A reader gone early (`| head -1`) is not a crash, and the verdict stands.
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    if let Err(e) = out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        if e.kind() != std::io::ErrorKind::BrokenPipe {
            eprintln!("error: cannot write to standard output: {e}");
        }
    }
    if v.failures.is_empty() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cli::{Cli, Command};
    use clap::Parser;

    fn args(extra: &[&str]) -> CheckArgs {
        let mut a = vec!["lab", "check", "--out", "o"];
        a.extend_from_slice(extra);
        match Cli::try_parse_from(a).expect("parses").command {
            Command::Check(c) => c,
            other => panic!("not check: {other:?}"),
        }
    }

    /// A robot walking +x at `v` m/s from x0, sampled every 0.1 s over [0, t_end],
    /// standing still in [stand_from, stand_to).
    fn walker(x0: f64, y: f64, v: f64, t_end: f64, stand: Option<(f64, f64)>) -> Track {
        let mut out = Vec::new();
        let mut x = x0;
        let mut t = 0.0;
        let n = (t_end / 0.1).round() as usize;
        for k in 0..=n {
            if k > 0 {
                let standing = stand.is_some_and(|(a, b)| t > a + 1e-9 && t <= b + 1e-9);
                if !standing {
                    x += v * 0.1;
                }
            }
            out.push((t, x, y));
            t = (k + 1) as f64 * 0.1;
        }
        out
    }

    fn report(min: f64, reached: bool, rms: f64) -> Value {
        serde_json::json!({
            "min_robot_distance": {"value_m": min, "t_s": 3.0, "pair": [1, 2]},
            "body_overlaps": {"robot_robot": 0, "robot_obstacle": 0, "total": 0},
            "robots": [{"id": 1, "reached": true}, {"id": 2, "reached": reached}],
            "groups": [{"name": "g", "members": [1, 2], "formation_rms_final_m": rms}],
        })
    }

    fn tracks(a: Track, b: Track) -> BTreeMap<u32, Track> {
        BTreeMap::from([(1, a), (2, b)])
    }

    #[test]
    fn trajectories_parse_and_bad_lines_are_named() {
        let t = parse_trajectories(
            "t,id,x,y,theta\n0,1,0,0,0\n0,2,1,0,0\n0.1,1,0.01,0,0\n0.1,1,0.01,0,0\n",
        )
        .expect("parses");
        assert_eq!(t[&1], vec![(0.0, 0.0, 0.0), (0.1, 0.01, 0.0)]);
        assert_eq!(t[&2], vec![(0.0, 1.0, 0.0)]);
        let e = parse_trajectories("t,id,x,y,theta\n0,1,0,0,0\n0.1,x,0,0,0\n").expect_err("bad id");
        assert!(e.contains("line 3"), "{e}");
        assert!(parse_trajectories("x,y\n").is_err());
        assert!(parse_trajectories("t,id,x,y,theta\n0,1,NaN,0,0\n").is_err());
        assert!(parse_trajectories("t,id,x,y,theta\n").is_err());
    }

    #[test]
    fn the_closest_pair_is_found_at_shared_instants() {
        let t = tracks(
            walker(0.0, 0.0, 0.1, 2.0, None),
            walker(1.0, 0.0, -0.1, 2.0, None),
        );
        let (d, at, a, b) = min_separation(&t).expect("a pair");
        assert!((d - 0.6).abs() < 1e-9, "{d}");
        assert!((at - 2.0).abs() < 1e-9);
        assert_eq!((a, b), (1, 2));
    }

    #[test]
    fn standing_is_found_and_measured() {
        let w = walker(0.0, 0.0, 0.1, 10.0, Some((4.0, 6.0)));
        let s = standing_intervals(&w);
        assert_eq!(s.len(), 1);
        assert!(
            (s[0].0 - 4.0).abs() < 1e-9 && (s[0].1 - 6.0).abs() < 1e-9,
            "{s:?}"
        );
        assert!((standing_fraction(&w, 3.0, 7.0) - 0.5).abs() < 1e-9);
        assert!((mean_speed(&w, 2.0, 3.0).expect("speed") - 0.1).abs() < 1e-9);
        assert!((walked(&w, 4.0, 6.0)).abs() < 1e-12);
        let never = walker(0.0, 0.0, 0.1, 10.0, None);
        assert_eq!(
            format!("{:.0}", 100.0 * standing_fraction(&never, 3.0, 7.0)),
            "0"
        );
    }

    #[test]
    fn recovery_is_when_the_robot_is_back_on_the_fault_free_path_for_good() {
        let base = walker(0.0, 0.0, 0.1, 10.0, None);
        // Behind by 0.2 m after standing 2 s, then a faster walk catches up by t = 8.
        let mut run = walker(0.0, 0.0, 0.1, 10.0, Some((2.0, 4.0)));
        for s in run.iter_mut().filter(|s| s.0 > 4.0) {
            s.1 = (s.1 + 0.05 * (s.0 - 4.0)).min(0.1 * s.0);
        }
        let t = recovered_at(&run, &base, 4.0, 0.1).expect("recovers");
        assert!(t > 4.0 && t < 8.0, "{t}");
        let stuck = walker(0.0, 0.0, 0.1, 10.0, Some((2.0, 10.0)));
        assert_eq!(recovered_at(&stuck, &base, 4.0, 0.1), None);
        let (x, y) = position_at(&base, 100.0).expect("a position");
        assert!((x - 1.0).abs() < 1e-9 && y == 0.0, "{x} {y}");
    }

    #[test]
    fn a_clean_run_passes_and_each_acceptance_point_can_fail() {
        let t = tracks(
            walker(0.0, 0.0, 0.1, 5.0, None),
            walker(0.0, 1.0, 0.1, 5.0, None),
        );
        let a = args(&[]);
        let ok = judge(&a, &report(1.0, true, 0.01), &t, None, None);
        assert!(ok.failures.is_empty(), "{:?}", ok.failures);
        assert!(
            ok.figures.contains("min separation 1.000 m"),
            "{}",
            ok.figures
        );
        let close = judge(&a, &report(0.39, true, 0.01), &t, None, None);
        assert!(close.failures.iter().any(|f| f.contains("0.390 m apart")));
        let missed = judge(&a, &report(1.0, false, 0.01), &t, None, None);
        assert!(
            missed.failures.iter().any(|f| f.contains("R2")),
            "{:?}",
            missed.failures
        );
        let loose = judge(&a, &report(1.0, true, 0.06), &t, None, None);
        assert!(loose.failures.iter().any(|f| f.contains("RMS")));
    }

    fn stop_fault(start: f64, end: f64) -> Fault {
        Fault {
            faulty: vec![2],
            start,
            end,
            expect: Expect::Stop,
        }
    }

    #[test]
    fn a_robot_that_stands_through_the_fault_passes_and_one_that_walks_on_fails() {
        let a = args(&[]);
        let base = tracks(
            walker(0.0, 0.0, 0.1, 30.0, None),
            walker(0.0, 1.0, 0.1, 30.0, None),
        );
        let stood = tracks(
            walker(0.0, 0.0, 0.1, 30.0, None),
            walker(0.0, 1.0, 0.1, 30.0, Some((10.5, 16.0))),
        );
        let v = judge(
            &a,
            &report(1.0, true, 0.0),
            &stood,
            Some(&base),
            Some(&stop_fault(10.0, 15.0)),
        );
        assert!(v.failures.is_empty(), "{:?}", v.failures);
        assert!(v.figures.contains("stopped 0.50 s after"), "{}", v.figures);
        // Walking on through the fault (commands still executed): fails.
        let v = judge(
            &a,
            &report(1.0, true, 0.0),
            &base,
            Some(&base),
            Some(&stop_fault(10.0, 15.0)),
        );
        assert!(
            v.failures.iter().any(|f| f.contains("never stood")),
            "{:?}",
            v.failures
        );
        // A one-sample stand (a late command) before the stop is not the stop.
        let mut blip = walker(0.0, 1.0, 0.1, 30.0, Some((10.5, 16.0)));
        for s in blip
            .iter_mut()
            .filter(|s| s.0 > 10.0 - 1e-9 && s.0 < 10.5 - 1e-9)
        {
            s.1 -= 0.01;
        }
        let v = judge(
            &a,
            &report(1.0, true, 0.0),
            &tracks(walker(0.0, 0.0, 0.1, 30.0, None), blip),
            None,
            Some(&stop_fault(10.0, 15.0)),
        );
        assert!(v.figures.contains("stood 10.5-16.0 s"), "{}", v.figures);
        // Stopping too late: fails.
        let late = tracks(
            walker(0.0, 0.0, 0.1, 30.0, None),
            walker(0.0, 1.0, 0.1, 30.0, Some((12.0, 16.0))),
        );
        let v = judge(
            &a,
            &report(1.0, true, 0.0),
            &late,
            None,
            Some(&stop_fault(10.0, 15.0)),
        );
        assert!(
            v.failures.iter().any(|f| f.contains("later than")),
            "{:?}",
            v.failures
        );
        // Walking again in the middle of the fault: fails.
        let early = tracks(
            walker(0.0, 0.0, 0.1, 30.0, None),
            walker(0.0, 1.0, 0.1, 30.0, Some((10.5, 12.0))),
        );
        let v = judge(
            &a,
            &report(1.0, true, 0.0),
            &early,
            None,
            Some(&stop_fault(10.0, 15.0)),
        );
        assert!(
            v.failures.iter().any(|f| f.contains("walked again")),
            "{:?}",
            v.failures
        );
        // Not walking when the fault began: the case proves nothing.
        let idle = tracks(
            walker(0.0, 0.0, 0.1, 30.0, None),
            walker(0.0, 1.0, 0.0, 30.0, None),
        );
        let v = judge(
            &a,
            &report(1.0, true, 0.0),
            &idle,
            None,
            Some(&stop_fault(10.0, 15.0)),
        );
        assert!(
            v.failures.iter().any(|f| f.contains("not walking")),
            "{:?}",
            v.failures
        );
        // Another robot stopping too: fails.
        let both = tracks(
            walker(0.0, 0.0, 0.1, 30.0, Some((10.0, 16.0))),
            walker(0.0, 1.0, 0.1, 30.0, Some((10.5, 16.0))),
        );
        let v = judge(
            &a,
            &report(1.0, true, 0.0),
            &both,
            None,
            Some(&stop_fault(10.0, 15.0)),
        );
        assert!(
            v.failures.iter().any(|f| f.contains("R1 is not faulty")),
            "{:?}",
            v.failures
        );
    }

    #[test]
    fn a_degraded_robot_stands_more_than_without_the_fault() {
        let a = args(&[]);
        let base = tracks(
            walker(0.0, 0.0, 0.1, 30.0, None),
            walker(0.0, 1.0, 0.1, 30.0, None),
        );
        let mut stutter = walker(0.0, 1.0, 0.1, 30.0, None);
        // Stands every other second of [10, 20].
        let mut x = 0.0;
        for s in stutter.iter_mut().skip(1) {
            let standing = (10.0..20.0).contains(&s.0) && (s.0.floor() as i64) % 2 == 0;
            if !standing {
                x += 0.01;
            }
            s.1 = x;
        }
        let run = tracks(walker(0.0, 0.0, 0.1, 30.0, None), stutter);
        let f = Fault {
            faulty: vec![2],
            start: 10.0,
            end: 20.0,
            expect: Expect::Degrade,
        };
        let v = judge(&a, &report(1.0, true, 0.0), &run, Some(&base), Some(&f));
        assert!(v.failures.is_empty(), "{:?}", v.failures);
        let v = judge(&a, &report(1.0, true, 0.0), &base, Some(&base), Some(&f));
        assert!(
            v.failures.iter().any(|f| f.contains("not more than")),
            "{:?}",
            v.failures
        );
        let v = judge(&a, &report(1.0, true, 0.0), &run, None, Some(&f));
        assert!(
            v.failures.iter().any(|f| f.contains("needs --baseline")),
            "{:?}",
            v.failures
        );
    }

    #[test]
    fn fault_flags_go_together() {
        let cli = |extra: &[&str]| {
            let mut a = vec!["lab", "check", "--out", "o"];
            a.extend_from_slice(extra);
            Cli::try_parse_from(a)
        };
        assert!(cli(&["--faulty", "2"]).is_err());
        assert!(cli(&["--fault-start", "1"]).is_err());
        assert!(cli(&[
            "--faulty",
            "2",
            "--fault-start",
            "1",
            "--fault-end",
            "2",
            "--expect",
            "stop"
        ])
        .is_ok());
        let a = args(&[
            "--faulty",
            "x",
            "--fault-start",
            "1",
            "--fault-end",
            "2",
            "--expect",
            "stop",
        ]);
        let t = tracks(
            walker(0.0, 0.0, 0.1, 1.0, None),
            walker(0.0, 1.0, 0.1, 1.0, None),
        );
        assert!(fault_of(&a, &t).is_err());
        let a = args(&[
            "--faulty",
            "all",
            "--fault-start",
            "3",
            "--fault-end",
            "2",
            "--expect",
            "stop",
        ]);
        assert!(fault_of(&a, &t).is_err());
        let a = args(&[
            "--faulty",
            "all",
            "--fault-start",
            "1",
            "--fault-end",
            "2",
            "--expect",
            "stop",
        ]);
        assert_eq!(
            fault_of(&a, &t).expect("valid").expect("a fault").faulty,
            vec![1, 2]
        );
    }
}
