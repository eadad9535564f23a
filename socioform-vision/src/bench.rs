//! `vlm-server bench`: the pipeline on rendered frames of a known scene.
//!
//! Six robots walk across the paper's area at the NAO's top speed (0.16 m/s),
//! turning slowly and turning back at the area's edges, past one obstacle; frames
//! come at 10 Hz. Every frame is rendered (timed apart, beside the same frame
//! rendered with the lens undistorted exactly at every sample), then timed twice on the same
//! pixels: socioform's pipeline (the [`Finder`]'s search — the whole frame once a
//! second, windows around the predicted markers in between — checks, floor poses,
//! tracking) and the bare `aruco::detect_markers` on the whole frame with OpenCV's
//! default parameters, the baseline. The pipeline's time is also given apart for
//! the frames searched whole and for those searched in windows.

use std::collections::BTreeMap;
use std::time::Instant;

use serde::Serialize;
use socioform_core::geometry::wrap_angle;
use socioform_core::scenario::CameraSpec;
use socioform_core::Vec2;

use crate::detect::{check, Detector};
use crate::layout::{Layout, Role};
use crate::render::{marker_visible, Kind, Renderer, Thing};
use crate::roi::{Finder, FinderParams, Scan};
use crate::track::{Track, TrackParams};
use crate::CvError;

/// One line of the benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct BenchLine {
    pub resolution: String,
    pub frames: usize,
    pub markers_visible: usize,
    /// RMS of the published position's error against the truth (m).
    pub position_rms_m: f64,
    pub position_max_m: f64,
    pub heading_rms_deg: f64,
    pub heading_max_deg: f64,
    /// Visible markers of the scene that were published, over those visible.
    pub detection_rate: f64,
    /// Poses published for a marker not in the frame, or farther than 0.1 m from it.
    pub false_positives: usize,
    /// Detections dropped by the checks, by cause.
    pub dropped: BTreeMap<String, usize>,
    /// socioform's pipeline: detection, checks, poses, tracking (ms per frame).
    pub ms_per_frame_median: f64,
    pub ms_per_frame_p99: f64,
    /// The bare `aruco::detect_markers` with OpenCV's default parameters on the
    /// same frames (ms per frame): the baseline.
    pub baseline_detect_markers_ms_median: f64,
    pub baseline_detect_markers_ms_p99: f64,
    /// Visible markers the baseline found, over those visible.
    pub baseline_detection_rate: f64,
    /// The same two timings in CPU time of the measuring thread (OpenCV runs on
    /// one thread here), which a machine loaded by other work inflates far less
    /// than wall time (ms per frame, median).
    pub cpu_ms_per_frame_median: f64,
    pub baseline_cpu_ms_median: f64,
    /// The pipeline's stamp time between whole-frame searches (s).
    pub full_scan_every_s: f64,
    /// Frames searched whole, and the pipeline's CPU time on them (ms, median).
    pub full_scan_frames: usize,
    pub full_scan_cpu_ms_median: f64,
    /// Frames searched in windows only, and the pipeline's CPU time on them.
    pub window_frames: usize,
    pub window_cpu_ms_median: f64,
    /// Markers a window did not find again (each sends the next frame to a
    /// whole-frame search).
    pub lost_in_windows: u64,
    /// Markers found only by trying rejected candidates again, enlarged.
    pub recovered_from_rejected: u64,
    /// Rendering the frames, as sim-world's camera does (CPU ms per frame, median),
    /// and the same frames rendered with the lens undistorted by Newton's method at
    /// every sample instead of by the renderer's table: the baseline, and its ratio.
    pub render_cpu_ms_median: f64,
    pub render_exact_cpu_ms_median: f64,
    pub render_ratio_to_exact: f64,
    /// The machine's 1-minute load average when the run ended.
    pub load_average: f64,
}

/// CPU time of the calling thread (ms).
fn thread_cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec, which `ts` is.
    unsafe {
        libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts);
    }
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 / 1e6
}

fn load_average() -> f64 {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse().ok())
        .unwrap_or(f64::NAN)
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    v[k]
}

/// The scene at time t: robots 1–6 (markers 1–6) in lanes 0.4 m apart and an
/// obstacle (marker 49) beside the lanes.
pub fn scene(t: f64) -> Vec<Thing> {
    let mut things = Vec::new();
    for k in 0..6 {
        let kf = k as f64;
        // A walk that turns slowly: the heading swings ±0.6 rad around its mean.
        let base = if k % 2 == 0 {
            0.0
        } else {
            std::f64::consts::PI
        };
        let phase = kf * 1.3;
        let omega = 0.15 + 0.03 * kf;
        let heading = base + 0.6 * (omega * t + phase).sin();
        // Integrated exactly enough for a benchmark: x triangle-waves over 0.2–6.8 m.
        let speed = 0.16;
        let span = 6.6;
        let s = (kf * 1.1 + speed * t) % (2.0 * span);
        let x = 0.2 + if s < span { s } else { 2.0 * span - s };
        let y = 0.1 + 0.4 * kf + 0.08 * (omega * t + phase).cos();
        let dir = if s < span { 1.0 } else { -1.0 };
        let velocity = Vec2::new(dir * speed, -0.08 * omega * (omega * t + phase).sin());
        things.push(Thing {
            marker: Some(k as u32 + 1),
            position: Vec2::new(x, y),
            heading: wrap_angle(heading + if dir < 0.0 { std::f64::consts::PI } else { 0.0 }),
            velocity,
            kind: Kind::Robot { body_radius: 0.2 },
        });
    }
    things.push(Thing {
        marker: Some(49),
        position: Vec2::new(3.3, 2.6),
        heading: 0.0,
        velocity: Vec2::zeros(),
        kind: Kind::Obstacle { radius: 0.15 },
    });
    things
}

/// The layout of [`scene`].
pub fn layout() -> Layout {
    let mut l = Layout::default();
    for m in 1..=6 {
        l.roles.insert(m, Role::Robot(m));
    }
    l.roles.insert(
        49,
        Role::Obstacle {
            id: 1,
            radius: 0.15,
        },
    );
    l
}

/// Runs `frames` frames at the camera `spec` with the finder's default search.
pub fn bench(spec: CameraSpec, frames: usize, seed: u64) -> Result<BenchLine, CvError> {
    bench_with(spec, frames, seed, FinderParams::default())
}

/// Runs `frames` frames at the camera `spec` with the finder's `search`.
pub fn bench_with(
    spec: CameraSpec,
    frames: usize,
    seed: u64,
    search: FinderParams,
) -> Result<BenchLine, CvError> {
    let mut renderer = Renderer::new(spec, seed)?;
    let mut exact = Renderer::new(spec, seed)?;
    exact.exact = true;
    let (mut render_cpu, mut exact_cpu) = (Vec::new(), Vec::new());
    let mut finder = Finder::new(search)?;
    let mut baseline = Detector::new(false)?;
    let layout = layout();
    let cam = spec.camera;
    let tp = TrackParams::default();
    let mut tracks: BTreeMap<u32, Track> = BTreeMap::new();
    let (mut sq_pos, mut sq_head, mut n_err) = (0.0, 0.0, 0usize);
    let (mut max_pos, mut max_head) = (0.0f64, 0.0f64);
    let (mut visible, mut found, mut base_found, mut false_pos) = (0usize, 0usize, 0usize, 0usize);
    let mut dropped: BTreeMap<String, usize> = BTreeMap::new();
    let (mut ms, mut base_ms) = (Vec::new(), Vec::new());
    let (mut cpu, mut base_cpu) = (Vec::new(), Vec::new());
    let (mut full_cpu, mut window_cpu) = (Vec::new(), Vec::new());
    let known = |m: i32| u32::try_from(m).is_ok_and(|m| layout.role(m).is_some());
    // One thread: the time of the pipeline itself, not of how many cores are free.
    opencv::core::set_num_threads(1)?;
    for f in 0..frames {
        let t = f as f64 * 0.1;
        let things = scene(t);
        let c0 = thread_cpu_ms();
        let img = renderer.render(&things);
        render_cpu.push(thread_cpu_ms() - c0);
        let c0 = thread_cpu_ms();
        std::hint::black_box(exact.render(&things));
        exact_cpu.push(thread_cpu_ms() - c0);
        let truth: BTreeMap<u32, &Thing> = things
            .iter()
            .filter(|th| marker_visible(&spec, th, 0.0))
            .filter_map(|th| th.marker.map(|m| (m, th)))
            .collect();
        visible += truth.len();

        let start = Instant::now();
        let c0 = thread_cpu_ms();
        let (raws, scan) = finder.find(t, &img, cam.width, cam.height, known)?;
        let outcome = check(&cam, &layout, spec.marker_size, spec.marker_height, &raws);
        let mut estimates = Vec::new();
        for d in &outcome.detections {
            let e = match tracks.get_mut(&d.marker) {
                Some(tr) => tr.update(t, d.position, d.heading, d.quality, &tp),
                None => {
                    let tr = Track::new(t, d.position, d.heading, &tp);
                    tracks.insert(d.marker, tr);
                    tracks
                        .get_mut(&d.marker)
                        .map(|tr| tr.update(t, d.position, d.heading, d.quality, &tp))
                        .unwrap_or_else(|| unreachable!())
                }
            };
            estimates.push((d.marker, e));
        }
        ms.push(start.elapsed().as_secs_f64() * 1e3);
        let spent = thread_cpu_ms() - c0;
        cpu.push(spent);
        match scan {
            Scan::Full => full_cpu.push(spent),
            Scan::Windows(_) => window_cpu.push(spent),
        }

        let start = Instant::now();
        let c0 = thread_cpu_ms();
        let base = baseline.raw(&img, cam.width, cam.height)?;
        base_ms.push(start.elapsed().as_secs_f64() * 1e3);
        base_cpu.push(thread_cpu_ms() - c0);
        base_found += truth
            .keys()
            .filter(|m| base.iter().any(|r| r.marker == **m as i32))
            .count();

        if std::env::var_os("SOCIOFORM_BENCH_MISSES").is_some() {
            for (m, th) in &truth {
                if !outcome.detections.iter().any(|d| d.marker == *m) {
                    eprintln!(
                        "frame {f}: missed marker {m} at {:?} heading {:.2}",
                        th.position, th.heading
                    );
                }
            }
        }
        for d in &outcome.dropped {
            *dropped.entry(d.cause.to_string()).or_default() += 1;
        }
        for (m, e) in estimates {
            let Some(th) = truth.get(&m) else {
                false_pos += 1;
                continue;
            };
            let err = (e.position - th.position).norm();
            if err > 0.1 {
                false_pos += 1;
                continue;
            }
            found += 1;
            let herr = wrap_angle(e.heading - th.heading).to_degrees().abs();
            sq_pos += err * err;
            sq_head += herr * herr;
            n_err += 1;
            max_pos = max_pos.max(err);
            max_head = max_head.max(herr);
        }
    }
    let n = n_err.max(1) as f64;
    let (render_median, exact_median) = (
        quantile(&mut render_cpu, 0.5),
        quantile(&mut exact_cpu, 0.5),
    );
    let r6 = |x: f64| (x * 1e6).round() / 1e6;
    let r3 = |x: f64| (x * 1e3).round() / 1e3;
    Ok(BenchLine {
        resolution: format!("{}x{}", cam.width, cam.height),
        frames,
        markers_visible: visible,
        position_rms_m: r6((sq_pos / n).sqrt()),
        position_max_m: r6(max_pos),
        heading_rms_deg: r3((sq_head / n).sqrt()),
        heading_max_deg: r3(max_head),
        detection_rate: r6(found as f64 / visible.max(1) as f64),
        false_positives: false_pos,
        dropped,
        ms_per_frame_median: r3(quantile(&mut ms.clone(), 0.5)),
        ms_per_frame_p99: r3(quantile(&mut ms, 0.99)),
        baseline_detect_markers_ms_median: r3(quantile(&mut base_ms.clone(), 0.5)),
        baseline_detect_markers_ms_p99: r3(quantile(&mut base_ms, 0.99)),
        baseline_detection_rate: r6(base_found as f64 / visible.max(1) as f64),
        cpu_ms_per_frame_median: r3(quantile(&mut cpu, 0.5)),
        baseline_cpu_ms_median: r3(quantile(&mut base_cpu, 0.5)),
        full_scan_every_s: search.full_scan_every_s,
        full_scan_frames: full_cpu.len(),
        full_scan_cpu_ms_median: r3(quantile(&mut full_cpu, 0.5)),
        window_frames: window_cpu.len(),
        window_cpu_ms_median: r3(quantile(&mut window_cpu, 0.5)),
        lost_in_windows: finder.counts.lost,
        recovered_from_rejected: finder.counts.recovered,
        render_cpu_ms_median: r3(render_median),
        render_exact_cpu_ms_median: r3(exact_median),
        render_ratio_to_exact: r3(render_median / exact_median.max(1e-9)),
        load_average: load_average(),
    })
}
