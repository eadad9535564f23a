//! `sim-world score`: a run's report and plots again, from its recording.
//!
//! The truth channel holds the world at every step the run's metrics observed
//! (see [`crate::record`]); scoring puts a fresh world of the recorded scenario
//! at each of those instants and hands it to the same [`Recorder`], so the report
//! is the run's own. The time-series plot (`timeseries.png`) is drawn from the
//! recording too: formation error per group and the smallest robot–robot distance
//! at every truth instant, and every robot's commanded speed from its commands.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use anyhow::{bail, Context};
use socioform_core::scenario::Scenario;
use socioform_core::{Pose, Vec2};
use socioform_record::Recording;
use socioform_wire::{decode, StepCmd, Truth};

use crate::metrics::{formation_rms, Recorder, Report};
use crate::plot;
use crate::record::meta;
use crate::run::{trajectory_plot, write_json_atomic};
use crate::world::World;

/// What a recording's truth gives when run through the metrics.
pub struct Rescored {
    pub world: World,
    pub recorder: Recorder,
    /// (t, x, y, theta) per robot at the sample instants.
    pub samples: Vec<Vec<(f64, f64, f64, f64)>>,
    pub series: TimeSeries,
}

/// The time series of `timeseries.png`.
#[derive(Debug, Clone, Default)]
pub struct TimeSeries {
    /// Truth instants (s).
    pub t: Vec<f64>,
    /// Formation (shape) RMS error per group of more than one robot, at each instant.
    pub formation: Vec<(String, Vec<f64>)>,
    /// Smallest robot–robot centre distance at each instant (m).
    pub min_separation: Vec<f64>,
    /// Commanded speed per robot: label, (stamp, |step| / period).
    pub commanded_speed: Vec<(String, Vec<(f64, f64)>)>,
    /// Two body radii: bodies touch below this centre distance (m).
    pub collision_distance: f64,
}

/// The truth instants of a recording in order: (t, pose per robot index).
fn truth_instants(s: &Scenario, rec: &Recording) -> Vec<(f64, Vec<Option<Pose>>)> {
    let index: HashMap<u32, usize> = s
        .robots
        .iter()
        .enumerate()
        .map(|(i, r)| (r.id, i))
        .collect();
    let mut out: Vec<(f64, Vec<Option<Pose>>)> = Vec::new();
    for m in rec.of_schema("socioform.Truth") {
        let Ok(tr) = decode::<Truth>(&m.data) else {
            continue;
        };
        let Some(&i) = index.get(&tr.id) else {
            continue;
        };
        if out.last().is_none_or(|(t, _)| *t != tr.stamp) {
            out.push((tr.stamp, vec![None; s.robots.len()]));
        }
        if let Some((_, poses)) = out.last_mut() {
            poses[i] = Some(Pose {
                x: tr.x,
                y: tr.y,
                theta: tr.theta,
            });
        }
    }
    out
}

/// Runs the recording's truth through the metrics of `scenario`.
pub fn rescore(scenario: Scenario, rec: &Recording) -> anyhow::Result<Rescored> {
    let instants = truth_instants(&scenario, rec);
    if instants.is_empty() {
        bail!("the recording has no truth messages");
    }
    let n = scenario.robots.len();
    let dt = scenario.dt;
    let sample_every = ((scenario.sample_period / dt).round() as u64).max(1);
    let mut world = World::new(scenario);
    let (t0, poses0) = &instants[0];
    world.set_state(*t0, poses0);
    let mut recorder = Recorder::new(&world);
    let mut samples = vec![Vec::new(); n];
    let mut series = TimeSeries {
        collision_distance: 2.0 * world.scenario.params.body_radius,
        formation: world
            .scenario
            .groups
            .iter()
            .filter(|g| g.members.len() > 1)
            .map(|g| (g.name.clone(), Vec::new()))
            .collect(),
        ..TimeSeries::default()
    };
    let keep = |world: &World, samples: &mut Vec<Vec<(f64, f64, f64, f64)>>| {
        for (k, r) in world.robots.iter().enumerate() {
            samples[k].push((world.t, r.pose.x, r.pose.y, r.pose.theta));
        }
    };
    keep(&world, &mut samples);
    observe_series(&world, &mut series);
    for (k, (t, poses)) in instants.iter().enumerate().skip(1) {
        world.set_state(*t, poses);
        let sample = k as u64 % sample_every == 0;
        recorder.observe(&world, sample);
        if sample {
            keep(&world, &mut samples);
        }
        observe_series(&world, &mut series);
    }
    if samples
        .first()
        .and_then(|s| s.last())
        .is_some_and(|l| l.0 != world.t)
    {
        keep(&world, &mut samples);
    }
    let labels: HashMap<u32, String> = world
        .robots
        .iter()
        .map(|r| (r.id, format!("R{}", r.id)))
        .collect();
    let mut speed: BTreeMap<u32, Vec<(f64, f64)>> = BTreeMap::new();
    for m in rec.of_schema("socioform.StepCmd") {
        if let Ok(c) = decode::<StepCmd>(&m.data) {
            if labels.contains_key(&c.id) {
                let v = c.step_x.hypot(c.step_y) / c.period;
                speed.entry(c.id).or_default().push((c.stamp, v));
            }
        }
    }
    series.commanded_speed = speed
        .into_iter()
        .map(|(id, mut v)| {
            v.sort_by(|a, b| a.0.total_cmp(&b.0));
            (labels[&id].clone(), v)
        })
        .collect();
    Ok(Rescored {
        world,
        recorder,
        samples,
        series,
    })
}

fn observe_series(world: &World, series: &mut TimeSeries) {
    series.t.push(world.t);
    let mut g = 0;
    for group in &world.scenario.groups {
        if group.members.len() <= 1 {
            continue;
        }
        let errs: Vec<Vec2> = group
            .members
            .iter()
            .map(|&i| world.robots[i].pose.position() - world.references()[i].position)
            .collect();
        series.formation[g].1.push(formation_rms(&errs).0);
        g += 1;
    }
    let pos: Vec<Vec2> = world.robots.iter().map(|r| r.pose.position()).collect();
    let mut best = f64::INFINITY;
    if pos.len() <= 300 {
        for i in 0..pos.len() {
            for j in i + 1..pos.len() {
                best = best.min((pos[j] - pos[i]).norm());
            }
        }
    } else {
        // Many robots: pairs within a grid cell only (the closest pair is among them
        // whenever it is near enough to matter).
        for (i, p) in pos.iter().enumerate() {
            world.grid().for_each_near(*p, |j| {
                if j > i {
                    best = best.min((pos[j] - p).norm());
                }
            });
        }
    }
    // NaN (not drawn) when there is no pair.
    series
        .min_separation
        .push(if best.is_finite() { best } else { f64::NAN });
}

/// The scenario and run description kept in a recording.
pub fn recorded_scenario(rec: &Recording) -> anyhow::Result<(Scenario, String, String)> {
    let m = rec
        .run()
        .context("the recording has no socioform.run metadata")?;
    let toml = m
        .get(meta::SCENARIO_TOML)
        .context("the recording does not hold its scenario")?;
    let origin = m.get(meta::SCENARIO_ORIGIN).cloned().unwrap_or_default();
    let s = Scenario::from_toml_str(toml, &format!("{origin} (in the recording)"))?;
    let mode = m
        .get(meta::MODE)
        .cloned()
        .unwrap_or_else(|| "unknown".into());
    let loc = m
        .get(meta::LOCALIZATION)
        .cloned()
        .unwrap_or_else(|| "unknown".into());
    Ok((s, mode, loc))
}

/// `sim-world score FILE --out DIR`: report.json, trajectories.png and
/// timeseries.png from the recording at `path`.
pub fn score(path: &Path, out: &Path, draw: bool) -> anyhow::Result<Report> {
    let rec = socioform_record::read(path)?;
    if let Some(cut) = &rec.cut {
        tracing::warn!("the recording is cut short ({cut}); scoring what it holds");
    }
    let (scenario, mode, loc) = recorded_scenario(&rec)?;
    let r = rescore(scenario, &rec)?;
    crate::run::prepare_out(out)?;
    let report = r.recorder.report(&r.world, &mode, &loc);
    write_json_atomic(&out.join("report.json"), &report)?;
    if draw {
        let p = trajectory_plot(&r.world, &r.samples);
        plot::trajectories_png(&p, &out.join("trajectories.png"))
            .context("draw trajectories.png")?;
        timeseries_png(
            &r.series,
            &r.world.scenario.name,
            &out.join("timeseries.png"),
        )?;
    }
    Ok(report)
}

/// Draws `<out>/timeseries.png` from `<out>/recording.mcap` of a run of `scenario`.
pub fn timeseries_of_recording(scenario: &Scenario, out: &Path) -> anyhow::Result<()> {
    let rec = socioform_record::read(&out.join(socioform_record::FILE_NAME))?;
    let r = rescore(scenario.clone(), &rec)?;
    timeseries_png(&r.series, &scenario.name, &out.join("timeseries.png"))
}

/// Draws the time series: formation error per group, smallest separation with the
/// collision line, commanded speed.
pub fn timeseries_png(s: &TimeSeries, title: &str, path: &Path) -> anyhow::Result<()> {
    crate::plot::png_atomic(path, |partial| crate::timeseries::draw(s, title, partial))
        .with_context(|| format!("draw {}", path.display()))
}
