//! Running a scenario in one process to its end, and writing its outputs:
//! `trajectories.csv`, `report.json` and `trajectories.png`.

use std::fs::{self, File};
use std::io::Write;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use anyhow::Context;
use socioform_core::coverage::RobotFrames;
use socioform_core::scenario::Scenario;

use crate::metrics::{Recorder, Report};
use crate::plot::{self, Track, TrajectoryPlot};
use crate::world::World;

/// Header of `trajectories.csv`.
pub const CSV_HEADER: &str = "t,id,x,y,theta";

/// Streams trajectory samples to a CSV file, flushed once per simulated second so a
/// crash loses at most the last second.
pub struct TrajectoryWriter {
    out: File,
    /// Lines since the last flush: written whole, once per simulated second, so
    /// a crash leaves whole lines up to the last second.
    pending: Vec<u8>,
    last_flush_t: f64,
    /// The instant last sampled: a run that ends on a sample instant (or is
    /// stopped before its first step) samples its last instant once, not twice.
    last_t: Option<f64>,
}

impl TrajectoryWriter {
    pub fn create(path: &Path) -> anyhow::Result<Self> {
        let mut out = File::create(path).with_context(|| format!("create {}", path.display()))?;
        writeln!(out, "{CSV_HEADER}")?;
        Ok(TrajectoryWriter {
            out,
            pending: Vec::with_capacity(64 * 1024),
            last_flush_t: 0.0,
            last_t: None,
        })
    }

    /// Writes every robot's row at the world's instant, once per instant.
    pub fn sample(&mut self, world: &World) -> anyhow::Result<()> {
        if self.last_t == Some(world.t) {
            return Ok(());
        }
        self.last_t = Some(world.t);
        for r in &world.robots {
            writeln!(
                self.pending,
                "{:.3},{},{:.5},{:.5},{:.5}",
                world.t, r.id, r.pose.x, r.pose.y, r.pose.theta
            )?;
        }
        if world.t - self.last_flush_t >= 1.0 {
            self.flush()?;
            self.last_flush_t = world.t;
        }
        Ok(())
    }

    /// Writes the rows held. They are let go of first: rows a failed write cut
    /// short are never written again (by [`Drop`]) after the part that went out.
    fn flush(&mut self) -> anyhow::Result<()> {
        let mut rows = std::mem::take(&mut self.pending);
        self.out.write_all(&rows)?;
        rows.clear();
        self.pending = rows;
        Ok(())
    }

    pub fn finish(mut self) -> anyhow::Result<()> {
        self.flush()?;
        self.out.sync_all()?;
        Ok(())
    }
}

/// A run that ends on an error or a panic before [`TrajectoryWriter::finish`]
/// still writes the rows it holds.
impl Drop for TrajectoryWriter {
    fn drop(&mut self) {
        if !self.pending.is_empty() {
            let _ = self.flush();
        }
    }
}

/// Writes `value` as pretty JSON to `path` through a temporary file and a rename,
/// so a reader never sees half a file.
pub fn write_json_atomic<T: serde::Serialize>(path: &Path, value: &T) -> anyhow::Result<()> {
    let tmp = json_tmp(path);
    let text = serde_json::to_string_pretty(value)?;
    fs::write(&tmp, text + "\n").with_context(|| format!("write {}", tmp.display()))?;
    replace_durably(&tmp, path)
}

/// The temporary file [`write_json_atomic`] writes `path` through.
fn json_tmp(path: &Path) -> PathBuf {
    path.with_extension("json.tmp")
}

/// Creates the output directory `dir` and removes from it what a run stopped
/// while it wrote (killed mid-draw) left of its outputs' temporary files: the
/// hidden partial plots and report.json's temporary file. Nothing else in `dir`
/// is touched.
pub fn prepare_out(dir: &Path) -> anyhow::Result<()> {
    fs::create_dir_all(dir).with_context(|| format!("create {}", dir.display()))?;
    let leftovers = [
        Some(json_tmp(&dir.join("report.json"))),
        plot::partial_path(&dir.join("trajectories.png")),
        plot::partial_path(&dir.join("timeseries.png")),
    ];
    for f in leftovers.into_iter().flatten() {
        match fs::remove_file(&f) {
            Ok(()) => {
                tracing::info!(file = %f.display(), "removed what an earlier run left half written")
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(e).with_context(|| format!("remove {}", f.display())),
        }
    }
    Ok(())
}

/// Renames the finished file `tmp` to `path`, its bytes on the disk first and the
/// rename after, so that a machine losing power keeps either the old file or the
/// whole new one, never an empty or half one.
pub fn replace_durably(tmp: &Path, path: &Path) -> anyhow::Result<()> {
    fs::File::open(tmp)
        .and_then(|f| f.sync_all())
        .with_context(|| format!("sync {}", tmp.display()))?;
    fs::rename(tmp, path)
        .with_context(|| format!("rename {} to {}", tmp.display(), path.display()))?;
    // The directory's entry too. A file system that cannot sync a directory
    // (EINVAL, ENOTSUP) has nothing more to make durable. Any other error is said,
    // not returned: the file is whole and in place, only its entry may not be on
    // the disk yet (a directory the process may write but not read, say).
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    match fs::File::open(dir).and_then(|d| d.sync_all()) {
        Ok(()) => {}
        Err(e)
            if matches!(
                e.kind(),
                std::io::ErrorKind::InvalidInput | std::io::ErrorKind::Unsupported
            ) => {}
        Err(e) => tracing::warn!(
            dir = %dir.display(),
            "{} is in place, but its directory could not be synced: {e}",
            path.display()
        ),
    }
    Ok(())
}

/// Options of one in-process run.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub out: PathBuf,
    /// Show a progress bar (on a terminal).
    pub progress: bool,
    /// Draw the plot.
    pub plot: bool,
    /// The scenario's text, kept in the recording so `sim-world score` can re-score it.
    pub source: Option<crate::record::ScenarioSource>,
    /// Set when a stop is asked for (SIGINT, SIGTERM: `socioform_net::shutdown::flag`):
    /// the run ends at the step it is at and writes what was run.
    pub stop: Option<Arc<AtomicBool>>,
}

/// The samples kept in memory for the plot: (t, x, y, theta) per robot.
type Samples = Vec<Vec<(f64, f64, f64, f64)>>;

/// Runs `scenario` to its end in memory, calling `on_sample` at every sample
/// instant (the first at t = 0) and `on_step` after every step with the step number
/// and the total. Returns the finished world and its metrics.
pub fn simulate(
    scenario: Scenario,
    on_sample: impl FnMut(&World) -> anyhow::Result<()>,
    mut on_step: impl FnMut(u64, u64),
) -> anyhow::Result<(World, Recorder)> {
    simulate_observed(scenario, on_sample, |_, k, n| {
        if k > 0 {
            on_step(k, n);
        }
        Ok(ControlFlow::Continue(()))
    })
}

/// [`simulate`] with the world handed to `on_step`, at step 0 (the start) and after
/// every step; `on_step` may end the run there (`ControlFlow::Break`), its last
/// instant then sampled too.
pub fn simulate_observed(
    scenario: Scenario,
    mut on_sample: impl FnMut(&World) -> anyhow::Result<()>,
    mut on_step: impl FnMut(&World, u64, u64) -> anyhow::Result<ControlFlow<()>>,
) -> anyhow::Result<(World, Recorder)> {
    let mut world = World::new(scenario);
    let mut recorder = Recorder::new(&world);
    let dt = world.scenario.dt;
    let steps = (world.scenario.duration / dt).ceil() as u64;
    let sample_every = ((world.scenario.sample_period / dt).round() as u64).max(1);
    let paths_end = world.scenario.paths_end();
    let settle = world.scenario.settle_time;
    on_sample(&world)?;
    if on_step(&world, 0, steps)?.is_break() {
        return Ok((world, recorder));
    }
    for k in 1..=steps {
        world.step(dt);
        let sample = k % sample_every == 0;
        recorder.observe(&world, sample);
        if sample {
            on_sample(&world)?;
        }
        if on_step(&world, k, steps)?.is_break() {
            if !sample {
                on_sample(&world)?;
            }
            break;
        }
        if settle > 0.0 && world.t + 1e-9 >= paths_end && recorder.all_settled(world.t, settle) {
            if !sample {
                on_sample(&world)?;
            }
            break;
        }
    }
    Ok((world, recorder))
}

/// Runs `scenario` to its end and writes the outputs into `opts.out`.
pub fn run(scenario: Scenario, opts: &RunOptions) -> anyhow::Result<Report> {
    prepare_out(&opts.out)?;
    let mut csv = TrajectoryWriter::create(&opts.out.join("trajectories.csv"))?;
    let mut samples: Samples = vec![Vec::new(); scenario.robots.len()];
    let bar = opts.progress.then(|| {
        let b = indicatif::ProgressBar::new((scenario.duration / scenario.dt).ceil() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} {msg} [{bar:40}] {pos}/{len} steps ({eta})",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.set_message(scenario.name.clone());
        b
    });
    let keys = socioform_wire::Keys::new(socioform_wire::keys::DEFAULT_NAMESPACE)
        .map_err(anyhow::Error::msg)?;
    let mut rec = crate::record::RunRecording::create(
        &opts.out,
        &keys,
        opts.source.as_ref(),
        "in-process",
        "exact",
        scenario.robots.len(),
    )?;
    let dt = scenario.dt;
    let (world, recorder) = simulate_observed(
        scenario,
        |world| {
            csv.sample(world)?;
            for (k, r) in world.robots.iter().enumerate() {
                samples[k].push((world.t, r.pose.x, r.pose.y, r.pose.theta));
            }
            Ok(())
        },
        |world, k, _| {
            if k > 0 {
                rec.decisions(world, dt)?;
            }
            rec.instant(world)?;
            if let Some(b) = &bar {
                if k % 64 == 0 {
                    b.set_position(k);
                }
            }
            if opts.stop.as_ref().is_some_and(|s| s.load(Ordering::SeqCst)) {
                tracing::warn!(t = world.t, "stopped by a signal; writing what was run");
                return Ok(ControlFlow::Break(()));
            }
            Ok(ControlFlow::Continue(()))
        },
    )?;
    rec.finish()?;
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    csv.finish()?;
    let report = recorder.report(&world, "in-process", "exact");
    write_json_atomic(&opts.out.join("report.json"), &report)?;
    if opts.plot {
        let p = trajectory_plot(&world, &samples);
        plot::trajectories_png(&p, &opts.out.join("trajectories.png"))
            .context("draw trajectories.png")?;
        crate::score::timeseries_of_recording(&world.scenario, &opts.out)?;
    }
    Ok(report)
}

/// The trajectory plot of a finished world.
pub fn trajectory_plot(world: &World, samples: &[Vec<(f64, f64, f64, f64)>]) -> TrajectoryPlot {
    let s = &world.scenario;
    let tracks = world
        .robots
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let g = &s.groups[s.robots[i].group];
            let label = if g.members.len() > 1 {
                format!("R{} ({})", r.id, g.name)
            } else {
                format!("R{}", r.id)
            };
            let goal = s.goal(i);
            Track {
                id: r.id,
                label,
                samples: samples[i].clone(),
                goal: (goal.x, goal.y),
            }
        })
        .collect();
    let end = world.t;
    let snapshot_times = (0..5)
        .map(|k| (end * k as f64 / 4.0 * 0.999).max(0.0))
        .collect();
    TrajectoryPlot {
        title: format!("{} — {} preset", s.name, s.preset),
        tracks,
        obstacles: world.shapes().to_vec(),
        body_radius: s.params.body_radius,
        obstacle_safe_distance: s.params.obstacle_safe_distance,
        snapshot_times,
    }
}

/// One human-readable summary of a report, a few lines.
pub fn summary(r: &Report) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{}: {} robots, {:.1} s simulated ({}, {} preset)\n",
        r.scenario, r.robots_count, r.simulated_s, r.mode, r.preset
    ));
    if let Some(m) = &r.min_robot_distance {
        s.push_str(&format!(
            "  closest robots: R{}–R{} at {:.3} m (t = {:.1} s)\n",
            m.pair[0], m.pair[1], m.value_m, m.t_s
        ));
    }
    if let Some(c) = &r.min_obstacle_clearance {
        s.push_str(&format!(
            "  closest to an obstacle: R{} to #{}: body clearance {:.3} m, centre distance {:.3} m (t = {:.1} s)\n",
            c.robot, c.obstacle, c.value_m, c.centre_distance_m, c.t_s
        ));
    }
    s.push_str(&format!(
        "  body overlaps: {} (robot–robot {}, robot–obstacle {})\n",
        r.body_overlaps.total, r.body_overlaps.robot_robot, r.body_overlaps.robot_obstacle
    ));
    let unsteady = r
        .robots
        .iter()
        .filter(|x| x.turn_reversals > 0)
        .max_by_key(|x| (x.turn_reversals, std::cmp::Reverse(x.id)));
    match unsteady {
        Some(x) => s.push_str(&format!(
            "  turn reversals: {} (most: R{}, {})\n",
            r.turn_reversals, x.id, x.turn_reversals
        )),
        None => s.push_str("  turn reversals: 0\n"),
    }
    s.push_str(&format!(
        "  goals reached: {}/{}\n",
        r.reached, r.robots_count
    ));
    if let Some(v) = &r.vision {
        s.push_str(&format!(
            "  vision: position RMS {:.4} m (max {:.4}), heading RMS {:.2}° (max {:.2}), detection rate {:.3} over {}/{} frames answered, false positives {}\n",
            v.position_rms_m, v.position_max_m, v.heading_rms_deg, v.heading_max_deg, v.detection_rate, v.frames_answered, v.frames, v.false_positives
        ));
        for (heading, list) in [
            (RobotFrames::OUT_OF_VIEW, &v.out_of_view),
            (RobotFrames::MISSED, &v.missed),
        ] {
            let each: Vec<String> = list.iter().map(|o| o.to_string()).collect();
            if let Some(line) = RobotFrames::summary_line(heading, &each) {
                s.push_str(&format!("  {line}\n"));
            }
        }
    }
    for g in r.groups.iter().filter(|g| g.members.len() > 1) {
        s.push_str(&format!(
            "  formation {}: final RMS {:.3} m, largest {:.3} m\n",
            g.name, g.formation_rms_final_m, g.formation_rms_max_m
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vision::VisionScore;

    #[test]
    fn a_run_clears_what_a_killed_run_left_half_written_and_nothing_else() {
        let dir =
            std::env::temp_dir().join(format!("socioform-prepare-out-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        prepare_out(&dir).expect("a new directory");
        let left = [
            "report.json.tmp",
            ".trajectories.png.partial.png",
            ".timeseries.png.partial.png",
        ];
        let kept = [
            "report.json",
            "trajectories.png",
            "notes.txt",
            ".other.partial.png",
        ];
        for f in left.iter().chain(&kept) {
            fs::write(dir.join(f), "x").expect("write");
        }
        prepare_out(&dir).expect("again");
        for f in left {
            assert!(!dir.join(f).exists(), "{f} left");
        }
        for f in kept {
            assert!(dir.join(f).is_file(), "{f} removed");
        }
        // The names are those the writers use.
        assert_eq!(
            plot::partial_path(&dir.join("trajectories.png")),
            Some(dir.join(".trajectories.png.partial.png"))
        );
        let _ = fs::remove_dir_all(&dir);
    }

    /// The summary names the robots out of the camera's view and those in view
    /// that were not found, and says nothing of either when there were none.
    #[test]
    fn the_summary_names_the_robots_out_of_the_cameras_view_and_those_not_found() {
        let text = include_str!("../../deploy/scenarios/head-on.toml");
        let scenario = Scenario::from_toml_str(text, "head-on.toml").expect("scenario");
        let (world, recorder) = simulate(scenario, |_| Ok(()), |_, _| {}).expect("run");
        let mut report = recorder.report(&world, "live", "vision");
        report.vision = Some(VisionScore::default());
        assert!(!summary(&report).contains("out of the camera's view"));
        report.vision = Some(VisionScore {
            out_of_view: vec![
                RobotFrames {
                    id: 1,
                    frames: 14,
                    first_s: 12.3,
                    last_s: 13.6,
                },
                RobotFrames {
                    id: 2,
                    frames: 1,
                    first_s: 20.0,
                    last_s: 20.0,
                },
            ],
            ..VisionScore::default()
        });
        let s = summary(&report);
        assert!(
            s.contains(
                "  vision: out of the camera's view, and so stopped once unseen for the agents' \
                 --pose-timeout (0.5 s by default): R1 in 14 frames between t = 12.3 and 13.6 s; \
                 R2 in 1 frame, at t = 20.0 s\n"
            ),
            "{s}"
        );
        assert!(!s.contains("not found"), "{s}");
        report.vision = Some(VisionScore {
            missed: vec![RobotFrames {
                id: 3,
                frames: 2,
                first_s: 4.0,
                last_s: 9.5,
            }],
            ..VisionScore::default()
        });
        let s = summary(&report);
        assert!(
            s.contains(
                "vision: in view and not found (in frames vlm-server answered): R3 in 2 frames \
                 between t = 4.0 and 9.5 s\n"
            ),
            "{s}"
        );
        assert!(!s.contains("out of the camera's view"), "{s}");
    }
}
