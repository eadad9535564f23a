//! What a scenario's overhead camera can localize (`--localization vision`): every
//! robot and round obstacle needs a marker, in the image where the run needs it.
//!
//! A robot that leaves the image goes blind and stops (SPEC §5); the others avoid
//! its last position only for a bounded time and then walk into it. So a scenario
//! the camera cannot follow is refused before the run, with what is missing.

use std::fmt;

use crate::geometry::Vec2;
use crate::scenario::{CameraSpec, Scenario, MARKER_IDS};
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
    /// What to do about the gaps, for the user.
    fn advice(&self) -> String {
        if self.to_mark > MARKER_IDS as usize {
            format!(
                "Run it with --localization truth: DICT_4X4_50's {MARKER_IDS} markers \
                 cannot mark its {} robots and round obstacles",
                self.to_mark
            )
        } else {
            "Run it with --localization truth, or give every robot and round obstacle \
             a marker and the scenario a [camera] that sees each along its path"
                .to_string()
        }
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
        (!gaps.is_empty()).then(|| {
            format!(
                "--localization vision cannot follow {}: {gaps}. {} (README, Vision)",
                self.name,
                gaps.advice()
            )
        })
    }

    /// What the scenario's camera cannot localize: markers missing, robots that
    /// start out of the image or whose reference leaves it, round obstacles out
    /// of it. A group's path is sampled from its start until it ends or the run
    /// does, every 0.25 s or every 5 cm of its virtual center's walk if shorter,
    /// but at most 20 000 times.
    pub fn vision_gaps(&self) -> VisionGaps {
        let spec = &self.camera;
        let seen = |p: Vec2| marker_in_view(spec, p, EDGE_PX);
        let mut g = VisionGaps::default();
        // Each group's span of the run (s) and its sampling step.
        let spans: Vec<(f64, f64, f64)> = self
            .groups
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
            .collect();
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
            let samples = ((t1 - t0) / step).ceil() as usize;
            let first_out = (0..=samples)
                .map(|k| (t0 + k as f64 * step).min(t1))
                .find(|&t| !seen(self.reference(i, t).position));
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
        g.view = corners.map(|c| {
            c.iter().fold(
                (
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                ),
                |(a, b, c, d), p| (a.min(p.x), b.max(p.x), c.min(p.y), d.max(p.y)),
            )
        });
        g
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
                "--localization vision cannot follow hall-100: {g}. {} (README, Vision)",
                g.advice()
            )
        );
        assert!(g
            .advice()
            .contains("cannot mark its 104 robots and round obstacles"));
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
        assert!(g
            .advice()
            .contains("give every robot and round obstacle a marker"));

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
        let o = s.obstacles.iter_mut().find(|o| o.id == id).expect("it");
        o.marker = None;
        assert_eq!(s.vision_gaps().obstacles_unmarked, [id]);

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

    #[test]
    fn ids_are_listed_with_ranges() {
        assert_eq!(ids([4, 5, 6, 10, 12, 13, 1]), "1, 4–6, 10, 12–13");
        assert_eq!(ids([]), "");
    }
}
