//! What a scenario's overhead camera can localize (`--localization vision`): every
//! robot and round obstacle needs a marker, in the image where the run needs it.
//!
//! A robot that leaves the image goes blind and stops (SPEC §5); the others avoid
//! its last position only for a bounded time and then walk into it. So a scenario
//! the camera cannot follow is refused before the run, with what is missing.

use std::fmt;

use crate::error::ConfigError;
use crate::geometry::Vec2;
use crate::scenario::{CameraEntry, CameraSpec, Scenario, MARKER_IDS};
use crate::social_force::Obstacle;

/// How far in from the image's edges a marker must lie (pixels): vlm-server drops
/// a marker with a corner within 3 px of an edge (`at-border`), and one more pixel
/// leaves room for blur and noise.
pub const EDGE_PX: f64 = 4.0;

/// Time between the samples of a formation's reference path (s), at most…
const PATH_STEP: f64 = 0.25;
/// …and short enough that its virtual center moves at most this far (m)…
const PATH_MOVE: f64 = 0.05;
/// …but with at most this many samples of a path (a longer one sampled sparser).
const MAX_SAMPLES: f64 = 20_000.0;

/// A suggested camera shows a marker at least this many pixels across at the
/// image's centre: vlm-server finds the default markers at 11 px (640×480) in
/// 98 % of frames and all of them at 23 px (1280×720).
pub const SUGGEST_MARKER_PX: f64 = 16.0;
/// …and at least this many at the edges of the floor the run walks, where the
/// lens's barrel shrinks it.
pub const SUGGEST_EDGE_MARKER_PX: f64 = 12.0;
/// The most pixels a suggested camera has: 3840 × 2160's, 8.3 megapixels.
pub const SUGGEST_MAX_PIXELS: f64 = 3840.0 * 2160.0;
/// The floor a suggested camera sees beyond the run's extent (m), besides the
/// marker itself: the robots step off their references to avoid each other.
pub const SUGGEST_MARGIN_M: f64 = 0.5;
/// The widest image suggested: 3 pixels across to 1 down.
const MAX_ASPECT: f64 = 3.0;

/// Robots and round obstacles the camera cannot localize where the run needs
/// them; all empty when it can. Ids in the scenario's order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct VisionGaps {
    /// Robots that wear no marker (DICT_4X4_50 has 50; none given by `marker`).
    pub robots_unmarked: Vec<u32>,
    /// Robots whose marker is not wholly in the image at their start.
    pub starts_unseen: Vec<u32>,
    /// Robots that start in the image but whose reference leaves it, with the
    /// first such time (s).
    pub paths_unseen: Vec<(u32, f64)>,
    /// Round obstacles that wear no marker.
    pub obstacles_unmarked: Vec<u32>,
    /// Round obstacles whose marker is not wholly in the image.
    pub obstacles_unseen: Vec<u32>,
    /// The floor the image covers at the markers' height: (x min, x max, y min,
    /// y max) of its corners, for the message.
    pub view: Option<(f64, f64, f64, f64)>,
    /// The robots and round obstacles of the scenario: more than DICT_4X4_50's 50
    /// cannot all be marked.
    pub to_mark: usize,
}

impl VisionGaps {
    /// The robots no pose is found for at their start, in a vision run: no marker,
    /// or out of the image. Their agents never report ready. Ids ascending.
    pub fn never_ready(&self) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .robots_unmarked
            .iter()
            .chain(&self.starts_unseen)
            .copied()
            .collect();
        v.sort_unstable();
        v
    }

    /// For a vision run made anyway (`--allow-unseen`) with robots that never
    /// report ready: how long sim-world will wait for them before its clock starts,
    /// `wait_s` when given (`--wait-for-lab`), else its default. `None` when every
    /// robot is seen at its start.
    pub fn gather_line(&self, wait_s: Option<f64>) -> Option<String> {
        let late = self.never_ready();
        if late.is_empty() {
            return None;
        }
        let (who, plural) = named("robot", &late);
        let (is, its, it) = if plural {
            ("are", "their", "them")
        } else {
            ("is", "its", "it")
        };
        let agents = if plural { "agents" } else { "agent" };
        let never = if plural {
            "never report"
        } else {
            "never reports"
        };
        let wait = match wait_s {
            Some(s) => format!("{s} s (--wait-for-lab)"),
            None => format!(
                "{} s (--wait-for-lab's default; --wait-for-lab S shortens it)",
                crate::run_limits::WAIT_FOR_LAB_S
            ),
        };
        Some(format!(
            "{who} {is} not seen at {its} start (no marker, or out of the image), so {its} \
             {agents} {never} ready: sim-world waits {wait} before it starts the clock \
             without {it}"
        ))
    }

    /// True when the camera can localize everything, everywhere the run needs it.
    pub fn is_empty(&self) -> bool {
        self.robots_unmarked.is_empty()
            && self.starts_unseen.is_empty()
            && self.paths_unseen.is_empty()
            && self.obstacles_unmarked.is_empty()
            && self.obstacles_unseen.is_empty()
    }
}

/// True if a marker centred at `p` lies wholly in the image, `margin` pixels in,
/// whatever its heading: the circle through its corners, at the markers' height,
/// seen where it is ([`crate::camera::Camera::seen_at`]).
pub fn marker_in_view(spec: &CameraSpec, p: Vec2, margin: f64) -> bool {
    let r = spec.marker_size / std::f64::consts::SQRT_2;
    (0..16).all(|k| {
        let a = f64::from(k) * std::f64::consts::TAU / 16.0;
        let q = p + Vec2::new(a.cos(), a.sin()) * r;
        spec.camera.seen_at(q, spec.marker_height, margin).is_some()
    })
}

impl Scenario {
    /// The refusal of a vision run of this scenario (`lab up`, `sim-world run
    /// --live`), or `None` when its camera can follow it: a robot out of the
    /// camera's image goes blind and stops, and the others walk into it once its
    /// last pose is forgotten.
    pub fn vision_refusal(&self) -> Option<String> {
        let gaps = self.vision_gaps();
        if gaps.is_empty() {
            return None;
        }
        let advice = self.vision_advice(&gaps);
        Some(format!(
            "--localization vision cannot follow {}: {gaps}. {advice} (README, Vision; \
             --allow-unseen runs it anyway)",
            self.name
        ))
    }

    /// What to do about the gaps, for the user: `--localization truth`, or mark
    /// every robot and round obstacle and set the camera that sees them all
    /// ([`Scenario::suggested_camera`]), or bigger markers when no one camera can.
    pub fn vision_advice(&self, gaps: &VisionGaps) -> String {
        if gaps.to_mark > MARKER_IDS as usize {
            return format!(
                "Run it with --localization truth: DICT_4X4_50's {MARKER_IDS} markers \
                 cannot mark its {} robots and round obstacles",
                gaps.to_mark
            );
        }
        let unmarked = !(gaps.robots_unmarked.is_empty() && gaps.obstacles_unmarked.is_empty());
        let mut todo = Vec::new();
        if unmarked {
            todo.push("give every robot and round obstacle a marker (`marker`)".to_string());
        }
        // Marked, would they all be seen? With none unmarked, these gaps say.
        let unseen = if unmarked {
            !self.all_marked().vision_gaps().is_empty()
        } else {
            !gaps.is_empty()
        };
        if unseen {
            todo.push(match self.suggested_camera() {
                Ok(c) => format!("set these keys of its [camera], which then sees it whole: {c}"),
                Err(NoCamera::TooBig { floor_m: (fx, fy) }) => format!(
                    "give it larger markers (camera.marker_size_m): no one overhead camera (at \
                     most 8.3 megapixels, 100 m up) shows its {fx:.0} m × {fy:.0} m with \
                     markers of {} m at {SUGGEST_MARKER_PX} pixels across",
                    self.camera.marker_size
                ),
                Err(NoCamera::Lens) => "give it a camera that sees it whole (its lens's \
                     distortion, camera.k1 and k2, folds over an image shaped to the run's \
                     floor)"
                    .to_string(),
            });
        }
        format!(
            "Run it with --localization truth, or {}",
            todo.join(", and ")
        )
    }

    /// The floor the run walks (m): the box around every robot's start and
    /// reference path and every round obstacle's centre: (x min, x max, y min,
    /// y max).
    pub fn extent(&self) -> (f64, f64, f64, f64) {
        let spans = self.path_spans();
        let walked = self.robots.iter().enumerate().flat_map(|(i, r)| {
            let (t0, t1, step) = spans[r.group];
            std::iter::once(r.start.position())
                .chain(samples(t0, t1, step).map(move |t| self.reference(i, t).position))
        });
        let centres = self.obstacles.iter().filter_map(|o| match o.shape {
            Obstacle::Circle { center, .. } => Some(center),
            _ => None,
        });
        bounds(walked.chain(centres))
    }

    /// The scenario with a marker (id 0) on every robot and round obstacle that
    /// wears none: what a camera must see once they are given theirs.
    fn all_marked(&self) -> Scenario {
        let mut all = self.clone();
        for r in all.robots.iter_mut().filter(|r| r.marker.is_none()) {
            r.marker = Some(0);
        }
        for o in all.obstacles.iter_mut().filter(|o| o.marker.is_none()) {
            o.marker = Some(0);
        }
        all
    }

    /// An overhead camera that sees the whole run, every robot and round
    /// obstacle as if each wore a marker: looking straight down on the middle of
    /// the floor it walks ([`Scenario::extent`], with each marker's reach and
    /// [`SUGGEST_MARGIN_M`] around it), the image's width along that floor's
    /// longer side and no wider than 3:1, at least as many pixels as the
    /// scenario's camera has (up to [`SUGGEST_MAX_PIXELS`]), with its field of
    /// view, lens, markers and sensor; raised until the whole run is in view, and
    /// given more pixels until a marker is [`SUGGEST_MARKER_PX`] across at the
    /// centre and [`SUGGEST_EDGE_MARKER_PX`] at the walked floor's edges.
    pub fn suggested_camera(&self) -> Result<SuggestedCamera, NoCamera> {
        let all = self.all_marked();
        let spec = &self.camera;
        let cam = &spec.camera;
        let ms = spec.marker_size;
        let (x0, x1, y0, y1) = self.extent();
        let m = ms / std::f64::consts::SQRT_2 + SUGGEST_MARGIN_M;
        let (ex, ey) = (x1 - x0 + 2.0 * m, y1 - y0 + 2.0 * m);
        let too_big = NoCamera::TooBig { floor_m: (ex, ey) };
        let centre = Vec2::new((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        // Where a marker is smallest: the walked floor's corners and sides' middles.
        let rim: Vec<Vec2> = [(x0, y0), (x1, y0), (x0, y1), (x1, y1)]
            .into_iter()
            .chain([
                (centre.x, y0),
                (centre.x, y1),
                (x0, centre.y),
                (x1, centre.y),
            ])
            .map(|(x, y)| Vec2::new(x, y))
            .collect();
        // The image's width along the longer side (yaw 90°: along y), and no
        // wider than 3:1, as cameras are made.
        let (long, short, yaw) = if ey > ex {
            (ey, ex, 90.0)
        } else {
            (ex, ey, 0.0)
        };
        let short = short.max(long / MAX_ASPECT);
        let have = (f64::from(cam.width) * f64::from(cam.height)).min(SUGGEST_MAX_PIXELS);
        let ppm0 = (SUGGEST_MARKER_PX / ms).max((have / (long * short)).sqrt());
        let i = &cam.intrinsics;
        let hfov_deg = (2.0 * (f64::from(cam.width) / 2.0 / i.fx).atan())
            .to_degrees()
            .min(150.0);
        let half_fov = (hfov_deg / 2.0).to_radians();
        // The distance that fits the floor's width in the image's, on the markers'
        // plane; raised by 5 % while anything is out of view (and kept as the
        // pixels grow: the view's footprint hardly depends on them).
        let mut d = (long / 2.0) / half_fov.tan();
        let lowest = (spec.marker_height + 0.1).max(0.5);
        for grow in 0..16 {
            let ppm = ppm0 * 1.1f64.powi(grow);
            let side = |e: f64| ((e * ppm / 16.0).ceil() * 16.0).max(16.0);
            let (w, h) = (side(long), side(short));
            if w * h > SUGGEST_MAX_PIXELS || w > 8192.0 || h > 8192.0 {
                return Err(too_big);
            }
            let mut entry = CameraEntry {
                width: w as u32,
                height: h as u32,
                fps: spec.fps,
                hfov_deg,
                k1: i.k1,
                k2: i.k2,
                position: [round2(centre.x), round2(centre.y)],
                height_m: 0.0,
                yaw_deg: yaw,
                marker_size_m: ms,
                marker_height_m: spec.marker_height,
                noise: spec.noise,
                exposure_s: spec.exposure,
                ..CameraEntry::default()
            };
            let mut under = None;
            for _ in 0..40 {
                entry.height_m = round2(d + spec.marker_height).max(lowest);
                let u = entry.check().map_err(|e| match e {
                    ConfigError::Invalid { .. } => NoCamera::Lens,
                    _ => too_big,
                })?;
                if all.gaps_under(&u).is_empty() {
                    under = Some(u);
                    break;
                }
                d *= 1.05;
            }
            let under = under.ok_or(too_big)?;
            // The rim's points the image shows whole (a corner of the box may lie
            // beyond a lens's pincushion where no robot walks).
            let at_centre = marker_px_at(&under, centre).unwrap_or(0.0);
            let smallest = rim
                .iter()
                .filter_map(|&p| marker_px_at(&under, p))
                .fold(at_centre, f64::min);
            if smallest >= SUGGEST_EDGE_MARKER_PX && at_centre >= SUGGEST_MARKER_PX {
                return Ok(SuggestedCamera {
                    entry,
                    marker_px: (smallest, at_centre),
                });
            }
        }
        Err(too_big)
    }

    /// Each group's span of the run (s) and the step its path is sampled at.
    fn path_spans(&self) -> Vec<(f64, f64, f64)> {
        self.groups
            .iter()
            .map(|grp| {
                let t0 = grp.start_time.clamp(0.0, self.duration);
                let t1 = (grp.start_time + grp.path.duration()).clamp(t0, self.duration);
                let (len, dur) = (grp.path.length(), grp.path.duration());
                let by_move = if len > 0.0 && dur > 0.0 {
                    PATH_MOVE * dur / len
                } else {
                    PATH_STEP
                };
                let step = PATH_STEP.min(by_move).max((t1 - t0) / MAX_SAMPLES);
                (t0, t1, step)
            })
            .collect()
    }

    /// What the scenario's camera cannot localize: markers missing, robots that
    /// start out of the image or whose reference leaves it, round obstacles out
    /// of it. A group's path is sampled from its start until it ends or the run
    /// does, every 0.25 s or every 5 cm of its virtual center's walk if shorter,
    /// but at most 20 000 times.
    pub fn vision_gaps(&self) -> VisionGaps {
        self.gaps_under(&self.camera)
    }

    /// [`Scenario::vision_gaps`] under another camera.
    pub fn gaps_under(&self, spec: &CameraSpec) -> VisionGaps {
        let seen = |p: Vec2| marker_in_view(spec, p, EDGE_PX);
        let mut g = VisionGaps::default();
        let spans = self.path_spans();
        for (i, r) in self.robots.iter().enumerate() {
            if r.marker.is_none() {
                g.robots_unmarked.push(r.id);
                continue;
            }
            if !seen(r.start.position()) {
                g.starts_unseen.push(r.id);
                continue; // named once
            }
            let (t0, t1, step) = spans[r.group];
            let first_out = samples(t0, t1, step).find(|&t| !seen(self.reference(i, t).position));
            if let Some(t) = first_out {
                g.paths_unseen.push((r.id, t));
            }
        }
        g.to_mark = self.robots.len();
        for o in &self.obstacles {
            let Obstacle::Circle { center, .. } = o.shape else {
                continue; // walls are known from the scenario, not seen
            };
            g.to_mark += 1;
            if o.marker.is_none() {
                g.obstacles_unmarked.push(o.id);
            } else if !seen(center) {
                g.obstacles_unseen.push(o.id);
            }
        }
        let cam = &spec.camera;
        let (w, h) = (f64::from(cam.width), f64::from(cam.height));
        let corners: Option<Vec<Vec2>> = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
            .iter()
            .map(|&(u, v)| cam.unproject_to_plane(u, v, spec.marker_height))
            .collect();
        g.view = corners.map(bounds);
        g
    }
}

/// One robot's frames of one kind in a vision run, scored by sim-world and printed
/// by it and by lab: those where its marker was out of the camera's view (the
/// report's `vision.out_of_view`), or in view and not found (`vision.missed`).
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct RobotFrames {
    pub id: u32,
    pub frames: u64,
    /// The instants of the first and the last of those frames (s).
    pub first_s: f64,
    pub last_s: f64,
}

impl RobotFrames {
    /// What the summaries of a vision run call the robots of `vision.out_of_view`.
    pub const OUT_OF_VIEW: &'static str = "out of the camera's view, and so stopped once \
        unseen for the agents' --pose-timeout (0.5 s by default)";
    /// What the summaries of a vision run call the robots of `vision.missed`.
    pub const MISSED: &'static str = "in view and not found (in frames vlm-server answered)";

    /// The summary line of one list (`OUT_OF_VIEW` or `MISSED` as `heading`), its
    /// entries as worded by `Display` (or as a caller shows an entry it could not
    /// read): `vision: HEADING: R4 in 12 frames …; R2 in 1 frame, …`; none when the
    /// list is empty.
    pub fn summary_line(heading: &str, entries: &[String]) -> Option<String> {
        (!entries.is_empty()).then(|| format!("vision: {heading}: {}", entries.join("; ")))
    }
}

impl fmt::Display for RobotFrames {
    /// `R4 in 12 frames between t = 80.0 and 81.1 s`, `R2 in 1 frame, at t = 5.0 s`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.frames == 1 {
            write!(f, "R{} in 1 frame, at t = {:.1} s", self.id, self.first_s)
        } else {
            write!(
                f,
                "R{} in {} frames between t = {:.1} and {:.1} s",
                self.id, self.frames, self.first_s, self.last_s
            )
        }
    }
}

/// The box around `points`: (x min, x max, y min, y max).
fn bounds(points: impl IntoIterator<Item = Vec2>) -> (f64, f64, f64, f64) {
    points.into_iter().fold(
        (
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ),
        |(a, b, c, d), p| (a.min(p.x), b.max(p.x), c.min(p.y), d.max(p.y)),
    )
}

/// The instants from `t0` to `t1` (both in), `step` apart.
fn samples(t0: f64, t1: f64, step: f64) -> impl Iterator<Item = f64> {
    let n = ((t1 - t0) / step).ceil() as usize;
    (0..=n).map(move |k| (t0 + k as f64 * step).min(t1))
}

/// `x` to 0.01, never -0.
fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0 + 0.0
}

/// Why [`Scenario::suggested_camera`] found none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NoCamera {
    /// No image within the limits shows the markers big enough over this floor
    /// (m, with the margins).
    TooBig { floor_m: (f64, f64) },
    /// The scenario's lens folds over an image of the shape the floor needs.
    Lens,
}

/// A camera [`Scenario::suggested_camera`] found, and a marker's size under it
/// (pixels across): the smallest at the edge of the run's floor, and at its centre.
#[derive(Debug, Clone)]
pub struct SuggestedCamera {
    pub entry: CameraEntry,
    pub marker_px: (f64, f64),
}

/// A marker's size (pixels across, the shorter of its two sides laid along x and
/// y) at `p` under `spec`, if the image shows all of it.
fn marker_px_at(spec: &CameraSpec, p: Vec2) -> Option<f64> {
    let half = spec.marker_size / 2.0;
    let px = |q: Vec2| spec.camera.seen_at(q, spec.marker_height, 0.0);
    let span = |a: Vec2, b: Vec2| -> Option<f64> {
        let ((u0, v0), (u1, v1)) = (px(p - a)?, px(p + b)?);
        Some(((u1 - u0).powi(2) + (v1 - v0).powi(2)).sqrt())
    };
    let (dx, dy) = (Vec2::new(half, 0.0), Vec2::new(0.0, half));
    Some(span(dx, dx)?.min(span(dy, dy)?))
}

impl fmt::Display for SuggestedCamera {
    /// Every key of the camera's placement and image, as `key = value` pairs (the
    /// lens, markers and sensor are the scenario's own).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let e = &self.entry;
        let (edge, centre) = self.marker_px;
        write!(
            f,
            "width = {}, height = {}, hfov_deg = {:.1}, position = [{:.2}, {:.2}], \
             height_m = {:.2}, yaw_deg = {:.0}, and no fx, fy, cx or cy (markers \
             {edge:.0}–{centre:.0} pixels across)",
            e.width, e.height, e.hfov_deg, e.position[0], e.position[1], e.height_m, e.yaw_deg
        )
    }
}

/// Ids as a short list, runs of consecutive ids as ranges: `1–4, 7, 9–10`.
fn ids(list: impl IntoIterator<Item = u32>) -> String {
    let mut v: Vec<u32> = list.into_iter().collect();
    v.sort_unstable();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < v.len() {
        let mut j = i;
        while j + 1 < v.len() && v[j + 1] == v[j].wrapping_add(1) {
            j += 1;
        }
        parts.push(if j == i {
            v[i].to_string()
        } else {
            format!("{}–{}", v[i], v[j])
        });
        i = j + 1;
    }
    parts.join(", ")
}

/// `robot 4` or `robots 1–3, 7`, and whether the verb is plural.
fn named(kind: &str, list: &[u32]) -> (String, bool) {
    let plural = list.len() > 1;
    let s = if plural { "s" } else { "" };
    (format!("{kind}{s} {}", ids(list.iter().copied())), plural)
}

impl fmt::Display for VisionGaps {
    /// One clause per kind of gap, then what the image covers.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let verb =
            |plural: bool, many: &str, one: &str| if plural { many } else { one }.to_string();
        let mut parts: Vec<String> = Vec::new();
        if !self.robots_unmarked.is_empty() {
            let (who, p) = named("robot", &self.robots_unmarked);
            parts.push(format!(
                "{who} {} no marker (DICT_4X4_50 has ids 0–{}; `marker` of [[robots]] \
                 gives one)",
                verb(p, "wear", "wears"),
                MARKER_IDS - 1
            ));
        }
        if !self.starts_unseen.is_empty() {
            let (who, p) = named("robot", &self.starts_unseen);
            parts.push(format!(
                "{who} {} out of the camera's image",
                verb(p, "start", "starts")
            ));
        }
        if !self.paths_unseen.is_empty() {
            let list: Vec<u32> = self.paths_unseen.iter().map(|&(id, _)| id).collect();
            let first = self
                .paths_unseen
                .iter()
                .map(|&(_, t)| t)
                .fold(f64::INFINITY, f64::min);
            let (who, p) = named("robot", &list);
            parts.push(format!(
                "the {} of {who} {} the camera's image (the first at t = {first:.2} s)",
                verb(p, "references", "reference"),
                verb(p, "leave", "leaves")
            ));
        }
        if !self.obstacles_unmarked.is_empty() {
            let (who, p) = named("obstacle", &self.obstacles_unmarked);
            parts.push(format!("{who} {} no marker", verb(p, "wear", "wears")));
        }
        if !self.obstacles_unseen.is_empty() {
            let (who, p) = named("obstacle", &self.obstacles_unseen);
            parts.push(format!(
                "{who} {} out of the camera's image",
                verb(p, "are", "is")
            ));
        }
        if parts.is_empty() {
            return write!(f, "the camera sees every robot and round obstacle");
        }
        write!(f, "{}", parts.join("; "))?;
        if let Some((x0, x1, y0, y1)) = self.view {
            write!(
                f,
                " (the image covers about x {x0:.1} to {x1:.1} m, y {y0:.1} to {y1:.1} m \
                 at the markers' height)"
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const PAPER: &str = include_str!("../../deploy/scenarios/paper-fig10.toml");
    const HALL: &str = include_str!("../../deploy/scenarios/hall-100.toml");
    const CROSSING: &str = include_str!("../../deploy/scenarios/crossing.toml");

    fn scenario(text: &str) -> Scenario {
        Scenario::from_toml_str(text, "test").expect("scenario")
    }

    #[test]
    fn the_paper_scenario_is_seen_whole() {
        let s = scenario(PAPER);
        let g = s.vision_gaps();
        assert!(g.is_empty(), "{g}");
        assert_eq!(s.vision_refusal(), None);
        let (x0, x1, y0, y1) = g.view.expect("a view");
        assert!(x0 < -0.5 && x1 > 7.5 && y0 < -1.0 && y1 > 2.5, "{g:?}");
    }

    #[test]
    fn the_crossing_is_seen_whole_by_its_own_camera() {
        let s = scenario(CROSSING);
        let g = s.vision_gaps();
        assert!(g.is_empty(), "{g}");
        let (x0, x1, y0, y1) = g.view.expect("a view");
        assert!(x0 < -0.5 && x1 > 10.5 && y0 < -0.5 && y1 > 10.5, "{g:?}");
        // Where it reaches least, at its sides' middles: more than half a metre
        // beyond both walks (from x, y = 0 to 9.8 m).
        let (cam, h) = (&s.camera.camera, s.camera.marker_height);
        let at = |u: f64, v: f64| cam.unproject_to_plane(u, v, h).expect("on the floor");
        let (left, right) = (at(0.0, 600.0), at(1200.0, 600.0));
        let (top, bottom) = (at(600.0, 0.0), at(600.0, 1200.0));
        assert!(left.x < -0.5 && right.x > 10.3, "{left:?} {right:?}");
        assert!(bottom.y < -0.5 && top.y > 10.3, "{top:?} {bottom:?}");
        // Without its `[camera]` the default one, over the paper's floor, loses
        // both formations.
        let mut plain = s.clone();
        plain.camera = scenario(PAPER).camera;
        assert!(!plain.vision_gaps().is_empty());
    }

    #[test]
    fn the_hall_is_too_big_for_the_default_camera_and_its_dictionary() {
        let s = scenario(HALL);
        let g = s.vision_gaps();
        assert!(!g.is_empty());
        // Robots 50–100 wear no marker: their ids are beyond DICT_4X4_50's (the
        // one id left, 0, went to the first pillar).
        let unmarked: Vec<u32> = (50..=100).collect();
        assert_eq!(g.robots_unmarked, unmarked);
        // Of the marked, those that start in the image walk out of it.
        for r in s.robots.iter().filter(|r| r.marker.is_some()) {
            let start_seen = !g.starts_unseen.contains(&r.id);
            let path_seen = !g.paths_unseen.iter().any(|&(id, _)| id == r.id);
            assert!(!(start_seen && path_seen), "robot {} seen throughout", r.id);
        }
        let text = g.to_string();
        assert!(text.starts_with("robots 50–100 wear no marker"), "{text}");
        assert!(text.contains("start out of the camera's image"), "{text}");
        assert!(
            text.contains("leave the camera's image (the first at t = "),
            "{text}"
        );
        assert!(text.contains("the image covers about x "), "{text}");
        assert_eq!(g.to_mark, 104);
        let refusal = s.vision_refusal().expect("refused");
        assert_eq!(
            refusal,
            format!(
                "--localization vision cannot follow hall-100: {g}. Run it with \
                 --localization truth: DICT_4X4_50's 50 markers cannot mark its 104 robots and \
                 round obstacles (README, Vision; --allow-unseen runs it anyway)"
            )
        );
    }

    #[test]
    fn a_robot_or_obstacle_out_of_the_image_or_unmarked_is_named() {
        let mut s = scenario(PAPER);
        let i = s.robots.iter().position(|r| r.id == 4).expect("R4");
        s.robots[i].start.x = 30.0;
        let g = s.vision_gaps();
        assert_eq!(g.starts_unseen, [4]);
        assert!(g.paths_unseen.is_empty(), "{g:?}");
        assert!(g.to_string().starts_with("robot 4 starts out of"), "{g}");
        let advice = s.vision_advice(&g);
        assert!(
            advice
                .starts_with("Run it with --localization truth, or set these keys of its [camera]"),
            "{advice}"
        );

        let mut s = scenario(PAPER);
        s.robots[0].marker = None;
        let o = s
            .obstacles
            .iter_mut()
            .find(|o| matches!(o.shape, Obstacle::Circle { .. }))
            .expect("the paper's round obstacle");
        o.shape = Obstacle::Circle {
            center: Vec2::new(-20.0, 0.0),
            radius: 0.15,
        };
        let id = o.id;
        let g = s.vision_gaps();
        assert_eq!(g.robots_unmarked, [1]);
        assert_eq!(g.obstacles_unseen, [id]);
        assert!(
            g.starts_unseen.is_empty() && g.paths_unseen.is_empty(),
            "{g:?}"
        );
        let advice = s.vision_advice(&g);
        assert!(
            advice.contains(
                "or give every robot and round obstacle a marker (`marker`), and set these keys"
            ),
            "{advice}"
        );
        let o = s.obstacles.iter_mut().find(|o| o.id == id).expect("it");
        o.marker = None;
        let g = s.vision_gaps();
        assert_eq!(g.obstacles_unmarked, [id]);
        // Marked where they are, all would be seen: only the markers are asked for.
        let o = s.obstacles.iter_mut().find(|o| o.id == id).expect("it");
        o.shape = Obstacle::Circle {
            center: Vec2::new(2.0, 0.6),
            radius: 0.15,
        };
        assert_eq!(
            s.vision_advice(&s.vision_gaps()),
            "Run it with --localization truth, or give every robot and round obstacle a \
             marker (`marker`)"
        );

        // A marker bigger than the image is nowhere wholly in it.
        let mut s = scenario(PAPER);
        s.camera.marker_size = 20.0;
        let g = s.vision_gaps();
        assert_eq!(g.starts_unseen, [1, 2, 3, 4]);
        assert!(g.paths_unseen.is_empty(), "named once: {g:?}");
        assert_eq!(g.obstacles_unseen.len(), 1);
    }

    #[test]
    fn a_point_the_distortion_folds_back_into_the_image_is_not_seen() {
        // 22 m east of the default camera's floor point, the barrel distortion's
        // radius has turned back: the point projects inside the image (u ≈ 990),
        // but the image shows a nearer point at that pixel.
        let s = scenario(PAPER);
        let (cam, h) = (&s.camera.camera, s.camera.marker_height);
        let far = Vec2::new(22.0, 0.8);
        let (u, v) = cam.project_at(far, h).expect("in front");
        assert!(cam.inside(u, v, 50.0), "({u}, {v})");
        assert!((cam.unproject_to_plane(u, v, h).expect("on the plane") - far).norm() > 1.0);
        assert!(!marker_in_view(&s.camera, far, EDGE_PX));
        let mut s = s;
        let i = s.robots.iter().position(|r| r.id == 4).expect("R4");
        s.robots[i].start.x = far.x;
        s.robots[i].start.y = far.y;
        assert_eq!(s.vision_gaps().starts_unseen, [4]);
        // Well inside, the way back lands where it started.
        assert!(marker_in_view(&s.camera, Vec2::new(3.5, 0.8), EDGE_PX));
    }

    #[test]
    fn a_reference_that_walks_out_of_the_image_is_caught_when_it_leaves() {
        // R4 walks on west at 0.1 m/s from x = 7.18 to x = -9: the image ends
        // about a metre west of x = 0, so its reference leaves it after 70–90 s.
        let text = PAPER.replace("waypoints = [[0.0, 0.6]]", "waypoints = [[-9.0, 0.6]]");
        assert_ne!(text, PAPER);
        let s = scenario(&text);
        let g = s.vision_gaps();
        assert!(g.starts_unseen.is_empty(), "{g:?}");
        assert_eq!(g.paths_unseen.len(), 1, "{g:?}");
        let (id, t) = g.paths_unseen[0];
        assert_eq!(id, 4);
        assert!((70.0..90.0).contains(&t), "left at t = {t}");
        // The first sample out: the one before is in.
        let i = s.robots.iter().position(|r| r.id == 4).expect("R4");
        let at = |t: f64| marker_in_view(&s.camera, s.reference(i, t).position, EDGE_PX);
        assert!(!at(t) && at(t - PATH_STEP), "t = {t}");
        assert!(
            g.to_string()
                .contains("the reference of robot 4 leaves the camera's image (the first at t = "),
            "{g}"
        );
    }

    /// The scenario under the suggested camera: all seen, markers big enough.
    fn seen_under_suggestion(s: &Scenario) -> SuggestedCamera {
        let c = s.suggested_camera().expect("a camera");
        let spec = c.entry.check().expect("a valid camera");
        let g = s.all_marked().gaps_under(&spec);
        assert!(g.is_empty(), "{g} under {c}");
        // At the centre a marker spans its side times the focal length over its
        // distance: the figure the message gives.
        let at_centre =
            spec.marker_size * spec.camera.intrinsics.fx / (c.entry.height_m - spec.marker_height);
        assert!(
            (at_centre - c.marker_px.1).abs() < 0.5,
            "{at_centre} px: {c}"
        );
        assert!(c.marker_px.1 >= SUGGEST_MARKER_PX, "{c}");
        for key in [
            "width = ",
            "height = ",
            "hfov_deg = ",
            "position = [",
            "height_m = ",
        ] {
            assert!(c.to_string().contains(key), "{key}: {c}");
        }
        assert!(c.to_string().contains("yaw_deg = "), "{c}");
        assert!(c.to_string().contains("and no fx, fy, cx or cy"), "{c}");
        c
    }

    #[test]
    fn a_camera_that_sees_the_run_whole_is_suggested() {
        // The crossing under the paper's camera: a square image over its middle.
        let mut s = scenario(CROSSING);
        s.camera = scenario(PAPER).camera;
        assert!(!s.vision_gaps().is_empty());
        let c = seen_under_suggestion(&s);
        assert!((c.entry.position[0] - 5.0).abs() < 0.1, "{c}");
        assert!((c.entry.position[1] - 5.0).abs() < 0.1, "{c}");
        assert_eq!(c.entry.width, c.entry.height, "{c}");
        let refusal = s.vision_refusal().expect("refused");
        assert!(
            refusal.ends_with(&format!(
                "Run it with --localization truth, or set these keys of its [camera], which \
                 then sees it whole: {c} (README, Vision; --allow-unseen runs it anyway)"
            )),
            "{refusal}"
        );
        // R4 walking on west out of the paper's image: a wider view, as wide as
        // its walk (x from -9 to 7.2 m) and no narrower than the paper's floor.
        let s = scenario(&PAPER.replace("waypoints = [[0.0, 0.6]]", "waypoints = [[-9.0, 0.6]]"));
        let c = seen_under_suggestion(&s);
        assert!(c.entry.width > c.entry.height, "{c}");
        assert!(c.entry.width <= 3 * c.entry.height + 16, "{c}");
        assert_eq!(c.entry.yaw_deg, 0.0);
        // A walk along y: the image's width laid along it.
        let s = scenario(&PAPER.replace("waypoints = [[0.0, 0.6]]", "waypoints = [[7.18, 12.0]]"));
        let c = seen_under_suggestion(&s);
        assert_eq!(c.entry.yaw_deg, 90.0, "{c}");
        assert!(c.to_string().contains("yaw_deg = 90"), "{c}");
    }

    #[test]
    fn the_suggestion_replaces_the_scenarios_placement_and_judges_the_unmarked_too() {
        // A camera of the user's own, turned 45° and with its own focal length:
        // the suggestion lays its image along the floor (yaw 0, the field of view
        // of the user's lens across its width) and says to drop fx, fy, cx, cy.
        let text = CROSSING.replace(
            "height_m = 6.0",
            "height_m = 3.0\nyaw_deg = 45.0\nfx = 700.0\nfy = 700.0\ncx = 600.0\ncy = 600.0",
        );
        let s = scenario(&text);
        assert!(!s.vision_gaps().is_empty());
        let c = seen_under_suggestion(&s);
        assert_eq!(c.entry.yaw_deg, 0.0);
        assert!(c.entry.fx.is_none() && c.entry.cx.is_none(), "{c:?}");
        let hfov = 2.0 * (600.0f64 / 700.0).atan().to_degrees();
        assert!((c.entry.hfov_deg - hfov).abs() < 1e-9, "{c}");
        // Robot 6 without a marker, and the paper's camera: the advice asks for
        // its marker and for a camera that also sees robot 6 once it has one.
        let mut s = scenario(CROSSING);
        s.camera = scenario(PAPER).camera;
        let i = s.robots.iter().position(|r| r.id == 6).expect("R6");
        s.robots[i].marker = None;
        let advice = s.vision_advice(&s.vision_gaps());
        assert!(
            advice.starts_with(
                "Run it with --localization truth, or give every robot and round obstacle a \
                 marker (`marker`), and set these keys of its [camera], which then sees it whole"
            ),
            "{advice}"
        );
        seen_under_suggestion(&s);
    }

    #[test]
    fn a_lens_that_folds_over_the_image_the_floor_needs_is_named() {
        // k1 = −0.2 is monotonic over a 16:9 image at 90° (1 + 3·k1·r² = 0.21)
        // but not over the square one the crossing needs.
        let text = CROSSING.replace(
            "[camera]\nwidth = 1200\nheight = 1200\nposition = [5.0, 5.0]\nheight_m = 6.0",
            "[camera]\nk1 = -0.2",
        );
        assert_ne!(text, CROSSING);
        let s = scenario(&text);
        assert_eq!(s.suggested_camera().err(), Some(NoCamera::Lens));
        let refusal = s.vision_refusal().expect("refused");
        assert!(
            refusal.contains("or give it a camera that sees it whole (its lens's distortion"),
            "{refusal}"
        );
    }

    #[test]
    fn no_camera_is_suggested_for_a_floor_too_big_for_its_markers() {
        // R4 walks 300 m (in a run long enough): at 16 pixels to a 0.16 m marker
        // that is 30 000 pixels.
        let text = PAPER
            .replace("waypoints = [[0.0, 0.6]]", "waypoints = [[-300.0, 0.6]]")
            .replace("duration = 150.0", "duration = 4000.0");
        let s = scenario(&text);
        assert!(
            matches!(s.suggested_camera(), Err(NoCamera::TooBig { .. })),
            "{:?}",
            s.suggested_camera()
        );
        let refusal = s.vision_refusal().expect("refused");
        assert!(
            refusal
                .contains("no one overhead camera (at most 8.3 megapixels, 100 m up) shows its 3"),
            "{refusal}"
        );
        assert!(refusal.contains("camera.marker_size_m"), "{refusal}");
        // A walk of 60 m: a 3:1 image of 6 800 × 2 300 pixels would be needed;
        // with markers of 0.5 m a third of that.
        let text = text.replace("waypoints = [[-300.0, 0.6]]", "waypoints = [[-60.0, 0.6]]");
        let mut s = scenario(&text);
        assert!(s.suggested_camera().is_err());
        s.camera.marker_size = 0.5;
        let c = seen_under_suggestion(&s);
        assert!(c.entry.width <= 3 * c.entry.height + 16, "{c}");
    }

    #[test]
    fn robots_unseen_at_their_start_are_the_ones_never_ready() {
        let g = VisionGaps {
            robots_unmarked: vec![9, 2],
            starts_unseen: vec![4],
            paths_unseen: vec![(7, 3.0)],
            ..VisionGaps::default()
        };
        assert_eq!(g.never_ready(), vec![2, 4, 9]);
        assert_eq!(
            g.gather_line(None).as_deref(),
            Some(
                "robots 2, 4, 9 are not seen at their start (no marker, or out of the \
                 image), so their agents never report ready: sim-world waits 60 s \
                 (--wait-for-lab's default; --wait-for-lab S shortens it) before it starts \
                 the clock without them"
            )
        );
        let one = VisionGaps {
            starts_unseen: vec![4],
            ..VisionGaps::default()
        };
        assert_eq!(
            one.gather_line(Some(2.5)).as_deref(),
            Some(
                "robot 4 is not seen at its start (no marker, or out of the image), so its \
                 agent never reports ready: sim-world waits 2.5 s (--wait-for-lab) before it \
                 starts the clock without it"
            )
        );
        let walks_out = VisionGaps {
            paths_unseen: vec![(7, 3.0)],
            obstacles_unseen: vec![1],
            ..VisionGaps::default()
        };
        assert!(walks_out.never_ready().is_empty());
        assert_eq!(walks_out.gather_line(None), None);
    }

    #[test]
    fn ids_are_listed_with_ranges() {
        assert_eq!(ids([4, 5, 6, 10, 12, 13, 1]), "1, 4–6, 10, 12–13");
        assert_eq!(ids([]), "");
    }
}
