//! Scenarios: robots, groups with their virtual centers and formations, obstacles,
//! walls, the communication topology and the parameters, read from TOML text and
//! checked. Reading the file is the caller's business; this module parses text.
//!
//! Every error names the origin (the file), the key and what is allowed.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::camera::{Camera, Intrinsics};
use crate::error::{plain_types, shown, ConfigError};
use crate::geometry::{rotate, segments_distance, Pose, Vec2};
use crate::params::{Params, PRESETS};
use crate::social_force::Obstacle;
use crate::virtual_structure::{CenterPath, Reference};

/// The file as written.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    pub name: String,
    #[serde(default)]
    pub description: String,
    /// Longest simulated time (s).
    pub duration: f64,
    /// Simulation and control period (s). Default 0.1 s (10 Hz, the agent's rate).
    #[serde(default = "default_dt")]
    pub dt: f64,
    /// Trajectory sample period (s). Default 0.1 s.
    #[serde(default = "default_sample_period")]
    pub sample_period: f64,
    /// A robot has reached its goal within this distance (m). Default 0.1 m.
    #[serde(default = "default_goal_tolerance")]
    pub goal_tolerance: f64,
    /// End the run once every center has finished and every robot has stood
    /// within its goal tolerance for this long (s). Default 5 s; 0 runs to `duration`.
    #[serde(default = "default_settle_time")]
    pub settle_time: f64,
    /// Parameter preset: "paper" (default) or "helbing1995".
    #[serde(default = "default_preset")]
    pub preset: String,
    /// Overrides of single parameters over the preset.
    #[serde(default)]
    pub params: toml::Table,
    pub robots: Vec<RobotEntry>,
    #[serde(default)]
    pub obstacles: Vec<CircleEntry>,
    #[serde(default)]
    pub walls: Vec<WallEntry>,
    pub groups: Vec<GroupEntry>,
    #[serde(default)]
    pub topology: Option<TopologyEntry>,
    /// The overhead camera (sim-world renders it, vlm-server calibrates from it);
    /// default: [`CameraEntry::default`], which covers the paper's area.
    #[serde(default)]
    pub camera: Option<CameraEntry>,
}

fn default_dt() -> f64 {
    0.1
}
fn default_sample_period() -> f64 {
    0.1
}
fn default_goal_tolerance() -> f64 {
    0.1
}
fn default_settle_time() -> f64 {
    5.0
}
fn default_preset() -> String {
    "paper".to_string()
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct RobotEntry {
    pub id: u32,
    /// Start position [x, y] (m).
    pub start: [f64; 2],
    /// Start heading (degrees); default: the heading of its group's virtual center.
    #[serde(default)]
    pub heading_deg: Option<f64>,
    /// The ArUco marker (DICT_4X4_50 id, 0–49) on its head; default: the robot's id
    /// when it is at most 49, else none.
    #[serde(default)]
    pub marker: Option<u32>,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CircleEntry {
    pub id: u32,
    pub center: [f64; 2],
    pub radius: f64,
    /// The ArUco marker (DICT_4X4_50 id, 0–49) on top of it; default: 49 for the
    /// first circle, 48 for the second, and so on.
    #[serde(default)]
    pub marker: Option<u32>,
}

/// The `[camera]` section: the overhead camera. Every key has a default; the
/// defaults cover the paper's area (about 8 m × 2.5 m, x from −0.9 to 7.9 m and y
/// from −1.7 to 3.3 m at head height) from 5 m up.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraEntry {
    /// Image size (pixels). Default 1280 × 720.
    pub width: u32,
    pub height: u32,
    /// Frames per second (simulated). Default 10 (one frame per control step).
    pub fps: f64,
    /// Horizontal field of view (degrees), used when `fx` is not given. Default 90°.
    pub hfov_deg: f64,
    /// Focal lengths and principal point (pixels); default: from `hfov_deg`, square
    /// pixels, the image's centre.
    pub fx: Option<f64>,
    pub fy: Option<f64>,
    pub cx: Option<f64>,
    pub cy: Option<f64>,
    /// Radial distortion (OpenCV's k1, k2). Default −0.05, 0 (a mild barrel).
    pub k1: f64,
    pub k2: f64,
    /// The floor point under the camera (m). Default [3.5, 0.8].
    pub position: [f64; 2],
    /// The camera's height above the floor (m). Default 5.
    pub height_m: f64,
    /// The world direction of the image's right (degrees). Default 0 (x right, y up).
    pub yaw_deg: f64,
    /// The markers' side, black border included (m). Default 0.16.
    pub marker_size_m: f64,
    /// Height of the markers above the floor (m): a NAO's head. Default 0.56.
    pub marker_height_m: f64,
    /// Standard deviation of the sensor noise (grey levels of 255). Default 3.
    pub noise: f64,
    /// Exposure (s): the motion blur of a moving marker. Default 0.02.
    pub exposure_s: f64,
}

impl Default for CameraEntry {
    fn default() -> Self {
        CameraEntry {
            width: 1280,
            height: 720,
            fps: 10.0,
            hfov_deg: 90.0,
            fx: None,
            fy: None,
            cx: None,
            cy: None,
            k1: -0.05,
            k2: 0.0,
            position: [3.5, 0.8],
            height_m: 5.0,
            yaw_deg: 0.0,
            marker_size_m: 0.16,
            marker_height_m: 0.56,
            noise: 3.0,
            exposure_s: 0.02,
        }
    }
}

/// The checked camera of a scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraSpec {
    pub camera: Camera,
    pub fps: f64,
    pub marker_size: f64,
    pub marker_height: f64,
    pub noise: f64,
    pub exposure: f64,
}

/// The number of markers of the DICT_4X4_50 dictionary.
pub const MARKER_IDS: u32 = 50;

impl CameraEntry {
    /// Checks the section; keys are named `camera.<key>`.
    pub fn check(&self) -> Result<CameraSpec, ConfigError> {
        let key = |k: &str| format!("camera.{k}");
        for (k, v) in [("width", self.width), ("height", self.height)] {
            if !(16..=8192).contains(&v) {
                return Err(ConfigError::OutOfRange {
                    key: key(k),
                    value: v.to_string(),
                    allowed: "a size in [16, 8192] pixels".into(),
                });
            }
        }
        check_range(
            key("fps"),
            self.fps,
            0.1,
            1000.0,
            "a rate in [0.1, 1000] Hz",
        )?;
        check_range(
            key("hfov_deg"),
            self.hfov_deg,
            1.0,
            150.0,
            "an angle in [1, 150] degrees",
        )?;
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let f0 = w / 2.0 / (self.hfov_deg.to_radians() / 2.0).tan();
        let pick = |k: &str, v: Option<f64>, default: f64, hi: f64| {
            let v = v.unwrap_or(default);
            check_range(key(k), v, 0.0, hi, &format!("a value in [0, {hi}] pixels")).map(|_| v)
        };
        let fx = pick("fx", self.fx, f0, 1e6)?;
        let fy = pick("fy", self.fy, self.fx.unwrap_or(f0), 1e6)?;
        let cx = pick("cx", self.cx, w / 2.0, w)?;
        let cy = pick("cy", self.cy, h / 2.0, h)?;
        for (k, v) in [("fx", fx), ("fy", fy)] {
            if v < 1.0 {
                return Err(ConfigError::OutOfRange {
                    key: key(k),
                    value: shown(v),
                    allowed: "a focal length of at least 1 pixel".into(),
                });
            }
        }
        check_range(key("k1"), self.k1, -1.0, 1.0, "a coefficient in [-1, 1]")?;
        check_range(key("k2"), self.k2, -1.0, 1.0, "a coefficient in [-1, 1]")?;
        let intrinsics = Intrinsics {
            fx,
            fy,
            cx,
            cy,
            k1: self.k1,
            k2: self.k2,
        };
        // The distortion must stay monotonic over the image, or pixels do not map
        // back to single rays.
        let corner = ((cx.max(w - cx) / fx).powi(2) + (cy.max(h - cy) / fy).powi(2)).sqrt();
        let r2 = corner * corner;
        if 1.0 + 3.0 * self.k1 * r2 + 5.0 * self.k2 * r2 * r2 <= 0.05 {
            return Err(ConfigError::Invalid {
                key: key("k1"),
                message: format!(
                    "the distortion (k1 = {}, k2 = {}) folds the image over within its corners; \
                     expected a milder one",
                    self.k1, self.k2
                ),
            });
        }
        let position = check_point(key("position"), self.position)?;
        check_range(
            key("height_m"),
            self.height_m,
            0.5,
            100.0,
            "a height in [0.5, 100] m",
        )?;
        check_range(
            key("yaw_deg"),
            self.yaw_deg,
            -360.0,
            360.0,
            "an angle in [-360, 360] degrees",
        )?;
        check_range(
            key("marker_size_m"),
            self.marker_size_m,
            0.01,
            2.0,
            "a size in [0.01, 2] m",
        )?;
        check_range(
            key("marker_height_m"),
            self.marker_height_m,
            0.0,
            self.height_m - 0.1,
            "a height in [0, camera.height_m − 0.1] m",
        )?;
        check_range(key("noise"), self.noise, 0.0, 100.0, "a level in [0, 100]")?;
        check_range(
            key("exposure_s"),
            self.exposure_s,
            0.0,
            1.0,
            "a time in [0, 1] s",
        )?;
        Ok(CameraSpec {
            camera: Camera::overhead(
                self.width,
                self.height,
                intrinsics,
                position,
                self.height_m,
                self.yaw_deg.to_radians(),
            ),
            fps: self.fps,
            marker_size: self.marker_size_m,
            marker_height: self.marker_height_m,
            noise: self.noise,
            exposure: self.exposure_s,
        })
    }
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct WallEntry {
    #[serde(default)]
    pub id: Option<u32>,
    pub from: [f64; 2],
    pub to: [f64; 2],
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct GroupEntry {
    pub name: String,
    pub members: Vec<u32>,
    /// Speed of the virtual center along its path (m/s).
    pub speed: f64,
    /// Where the virtual center starts; default: the centroid of its members' starts.
    #[serde(default)]
    pub start: Option<[f64; 2]>,
    /// Absolute waypoints after the start.
    #[serde(default)]
    pub waypoints: Vec<[f64; 2]>,
    /// Waypoints as displacements, each from the previous one (used when
    /// `waypoints` is empty).
    #[serde(default)]
    pub travel: Vec<[f64; 2]>,
    /// Formation offsets in the formation's frame, one per member; default: the
    /// members' starts relative to the center, in the center's initial frame.
    #[serde(default)]
    pub offsets: Option<Vec<[f64; 2]>>,
    /// Seconds to wait before the center starts walking. Default 0.
    #[serde(default)]
    pub start_time: f64,
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TopologyEntry {
    /// The robots the rows and columns of `adjacency` stand for, in order;
    /// default: every robot in the order of `robots`.
    #[serde(default)]
    pub ids: Option<Vec<u32>>,
    /// The adjacency matrix A_n of the communication graph: entry (i, j) is a_ij,
    /// how much robot i weighs robot j's state. Default: each group fully connected.
    #[serde(default)]
    pub adjacency: Option<Vec<Vec<f64>>>,
    /// Instead of a matrix: undirected edges [i, j] of weight 1.
    #[serde(default)]
    pub edges: Option<Vec<[u32; 2]>>,
}

/// One robot of a checked scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSpec {
    pub id: u32,
    pub start: Pose,
    /// Index into `Scenario::groups`.
    pub group: usize,
    /// Offset in the formation frame.
    pub offset: Vec2,
    /// The ArUco marker on its head, if any.
    pub marker: Option<u32>,
}

/// One group of a checked scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct GroupSpec {
    pub name: String,
    /// Indices into `Scenario::robots`.
    pub members: Vec<usize>,
    pub path: CenterPath,
    pub start_time: f64,
}

impl GroupSpec {
    /// Where a member at `offset` ends: its reference once the center has
    /// finished.
    pub fn goal(&self, offset: Vec2) -> Vec2 {
        self.path.state(f64::MAX / 4.0).reference(offset).position
    }
}

/// A named obstacle of a checked scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleSpec {
    pub id: u32,
    pub shape: Obstacle,
    /// The ArUco marker on top of it (circles only).
    pub marker: Option<u32>,
}

/// A checked scenario, ready to run.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    pub duration: f64,
    pub dt: f64,
    pub sample_period: f64,
    pub goal_tolerance: f64,
    pub settle_time: f64,
    pub preset: String,
    pub params: Params,
    pub robots: Vec<RobotSpec>,
    pub groups: Vec<GroupSpec>,
    /// Circles first, then walls.
    pub obstacles: Vec<ObstacleSpec>,
    /// For each robot (by index), its neighbours in the communication graph:
    /// (robot index, a_ij), a_ij > 0.
    pub neighbours: Vec<Vec<(usize, f64)>>,
    /// The overhead camera.
    pub camera: CameraSpec,
}

fn parse_err(origin: &str, message: impl Into<String>) -> ConfigError {
    ConfigError::Parse {
        origin: origin.to_string(),
        message: message.into(),
    }
}

/// Where bodies placed at `points` (one per robot) would overlap: two of them, or
/// one and an obstacle (touching is allowed). The first found, in the robots'
/// order.
enum Overlap {
    /// Robots `k` and `j` (< k), `d` apart centre to centre.
    Robots { k: usize, j: usize, d: f64 },
    /// Robot `k`, `gap` from the surface of obstacle `id`, a `what`.
    Obstacle {
        k: usize,
        what: &'static str,
        id: u32,
        gap: f64,
    },
}

fn first_overlap(points: &[Vec2], r: f64, obstacles: &[ObstacleSpec]) -> Option<Overlap> {
    const TOUCH: f64 = 1e-9;
    for (k, &at) in points.iter().enumerate() {
        for (j, &other) in points[..k].iter().enumerate() {
            let d = (at - other).norm();
            if d < 2.0 * r - TOUCH {
                return Some(Overlap::Robots { k, j, d });
            }
        }
        for o in obstacles {
            // At a circle's centre or on a wall's line the distance has no normal:
            // it is then −radius, or 0.
            let (what, at_core) = match o.shape {
                Obstacle::Circle { radius, .. } => ("obstacle", -radius),
                Obstacle::Wall { .. } => ("wall", 0.0),
            };
            let gap = o.shape.distance_and_normal(at).map_or(at_core, |(d, _)| d);
            if gap < r - TOUCH {
                return Some(Overlap::Obstacle {
                    k,
                    what,
                    id: o.id,
                    gap,
                });
            }
        }
    }
    None
}

/// No two robots' bodies, and no robot's body and an obstacle, overlap where the
/// robots start: such a run would count a collision at t = 0, before any robot
/// moved (touching is allowed).
fn check_starts_apart(
    f: &ScenarioFile,
    params: &Params,
    obstacles: &[ObstacleSpec],
) -> Result<(), ConfigError> {
    let r = params.body_radius;
    let starts: Vec<Vec2> = f
        .robots
        .iter()
        .map(|robot| Vec2::new(robot.start[0], robot.start[1]))
        .collect();
    let id = |k: usize| f.robots[k].id;
    let (k, message) = match first_overlap(&starts, r, obstacles) {
        None => return Ok(()),
        Some(Overlap::Robots { k, j, d }) => (
            k,
            format!(
                "robot {} starts {d:.3} m from robot {} (centres), closer than two \
                 bodies ({:.2} m): they would collide at t = 0",
                id(k),
                id(j),
                2.0 * r
            ),
        ),
        Some(Overlap::Obstacle {
            k,
            what,
            id: o,
            gap,
        }) => (
            k,
            format!(
                "robot {} starts {gap:.3} m from {what} {o}'s surface, closer than its \
                 body's radius ({r:.2} m): it would collide at t = 0",
                id(k)
            ),
        ),
    };
    Err(ConfigError::Invalid {
        key: format!("robots[{k}].start"),
        message,
    })
}

/// No two robots' goals, and no robot's goal and an obstacle, are closer than
/// the bodies allow: such a robot could never reach its goal, and the run would
/// report it as missed however well the law walked (touching is allowed).
fn check_goals_apart(
    robots: &[RobotSpec],
    groups: &[GroupSpec],
    params: &Params,
    obstacles: &[ObstacleSpec],
) -> Result<(), ConfigError> {
    let r = params.body_radius;
    let goals: Vec<Vec2> = robots
        .iter()
        .map(|robot| groups[robot.group].goal(robot.offset))
        .collect();
    let (k, message) = match first_overlap(&goals, r, obstacles) {
        None => return Ok(()),
        Some(Overlap::Robots { k, j, d }) => (
            k,
            format!(
                "robot {}'s goal ({:.2}, {:.2}) is {d:.3} m from robot {}'s goal \
                 (centres), closer than two bodies ({:.2} m): they cannot both reach \
                 them",
                robots[k].id,
                goals[k].x,
                goals[k].y,
                robots[j].id,
                2.0 * r
            ),
        ),
        Some(Overlap::Obstacle { k, what, id, gap }) => (
            k,
            format!(
                "robot {}'s goal ({:.2}, {:.2}) is {gap:.3} m from {what} {id}'s \
                 surface, closer than its body's radius ({r:.2} m): it cannot reach it",
                robots[k].id, goals[k].x, goals[k].y
            ),
        ),
    };
    Err(ConfigError::Invalid {
        key: format!("groups[{}]", robots[k].group),
        message,
    })
}

/// A group whose robots' references come within a body's radius of a wall: those
/// robots cannot be where their references are, since no step crosses a wall
/// (`Scenario::walls_in_the_way`).
#[derive(Debug, Clone, PartialEq)]
pub struct WallInTheWay {
    pub group: String,
    pub wall: u32,
    /// The robots' ids, in the order of the scenario.
    pub robots: Vec<u32>,
    /// When the first of them comes that close (s).
    pub first_s: f64,
}

impl std::fmt::Display for WallInTheWay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let ids: Vec<String> = self.robots.iter().map(|id| format!("R{id}")).collect();
        write!(
            f,
            "group \"{}\": the references of {} come within a body's radius of wall {} \
             (first at t = {:.1} s), so they cannot follow them there: no step crosses a \
             wall; move the path or the wall",
            self.group,
            ids.join(", "),
            self.wall,
            self.first_s
        )
    }
}

fn check_finite(key: String, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            key,
            value: shown(v),
            allowed: "a finite number".into(),
        })
    }
}

fn check_range(key: String, v: f64, lo: f64, hi: f64, what: &str) -> Result<(), ConfigError> {
    check_finite(key.clone(), v)?;
    if v < lo || v > hi {
        return Err(ConfigError::OutOfRange {
            key,
            value: shown(v),
            allowed: what.to_string(),
        });
    }
    Ok(())
}

fn check_point(key: String, p: [f64; 2]) -> Result<Vec2, ConfigError> {
    check_finite(format!("{key}[0]"), p[0])?;
    check_finite(format!("{key}[1]"), p[1])?;
    if p[0].abs() > 1e6 || p[1].abs() > 1e6 {
        return Err(ConfigError::OutOfRange {
            key,
            value: format!("[{}, {}]", shown(p[0]), shown(p[1])),
            allowed: "coordinates within ±1e6 m".into(),
        });
    }
    Ok(Vec2::new(p[0], p[1]))
}

/// Resolves a preset and overrides into checked parameters.
pub fn resolve_params(preset: &str, overrides: &toml::Table) -> Result<Params, ConfigError> {
    let base = Params::preset(preset).ok_or_else(|| ConfigError::Invalid {
        key: "preset".into(),
        message: format!(
            "unknown preset \"{preset}\"; expected one of {}",
            PRESETS.join(", ")
        ),
    })?;
    let mut table = toml::Table::try_from(&base).map_err(|e| ConfigError::Invalid {
        key: "params".into(),
        message: e.to_string(),
    })?;
    for (k, v) in overrides {
        if !table.contains_key(k) {
            let known: Vec<&String> = table.keys().collect();
            return Err(ConfigError::Invalid {
                key: format!("params.{k}"),
                message: format!(
                    "unknown parameter; expected one of {}",
                    known
                        .iter()
                        .map(|s| s.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            });
        }
        let v = match v {
            toml::Value::Integer(i) => toml::Value::Float(*i as f64),
            other => other.clone(),
        };
        table.insert(k.clone(), v);
    }
    let params: Params =
        serde_path_to_error::deserialize(toml::Value::Table(table)).map_err(|e| {
            ConfigError::Invalid {
                key: format!("params.{}", e.path()),
                message: plain_types(e.inner().message().trim()),
            }
        })?;
    params.validate()?;
    Ok(params)
}

impl Scenario {
    /// Parses and checks scenario text; `origin` (the file name) is named in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Scenario, ConfigError> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            let line = e
                .span()
                .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1);
            let message = e.message().trim().to_string();
            match line {
                Some(l) => parse_err(origin, format!("line {l}: {message}")),
                None => parse_err(origin, message),
            }
        })?;
        let file: ScenarioFile = serde_path_to_error::deserialize(toml::Value::Table(table))
            .map_err(|e| {
                let path = e.path().to_string();
                let inner = plain_types(e.inner().message().trim());
                if path == "." || path.is_empty() {
                    parse_err(origin, inner)
                } else {
                    parse_err(origin, format!("key `{path}`: {inner}"))
                }
            })?;
        Scenario::from_file(file).map_err(|e| e.in_file(origin))
    }

    /// Checks a parsed file.
    pub fn from_file(f: ScenarioFile) -> Result<Scenario, ConfigError> {
        check_range(
            "duration".into(),
            f.duration,
            0.001,
            1e6,
            "a duration in [0.001, 1e6] s",
        )?;
        check_range("dt".into(), f.dt, 0.001, 1.0, "a period in [0.001, 1] s")?;
        check_range(
            "sample_period".into(),
            f.sample_period,
            f.dt,
            1.0,
            "a period in [dt, 1] s (at least one sample per second)",
        )?;
        check_range(
            "goal_tolerance".into(),
            f.goal_tolerance,
            0.001,
            10.0,
            "a distance in [0.001, 10] m",
        )?;
        check_range(
            "settle_time".into(),
            f.settle_time,
            0.0,
            1e6,
            "a time ≥ 0 s",
        )?;
        let params = resolve_params(&f.preset, &f.params)?;

        if f.robots.is_empty() {
            return Err(ConfigError::Invalid {
                key: "robots".into(),
                message: "at least one robot is needed".into(),
            });
        }
        let mut index_of: BTreeMap<u32, usize> = BTreeMap::new();
        for (k, r) in f.robots.iter().enumerate() {
            if index_of.insert(r.id, k).is_some() {
                return Err(ConfigError::Invalid {
                    key: format!("robots[{k}].id"),
                    message: format!("robot id {} appears twice; ids must be unique", r.id),
                });
            }
            check_point(format!("robots[{k}].start"), r.start)?;
            if let Some(h) = r.heading_deg {
                check_range(
                    format!("robots[{k}].heading_deg"),
                    h,
                    -360.0,
                    360.0,
                    "an angle in [-360, 360] degrees",
                )?;
            }
        }

        let mut obstacles = Vec::new();
        let mut obstacle_ids = BTreeSet::new();
        for (k, o) in f.obstacles.iter().enumerate() {
            let c = check_point(format!("obstacles[{k}].center"), o.center)?;
            check_range(
                format!("obstacles[{k}].radius"),
                o.radius,
                0.001,
                1000.0,
                "a radius in [0.001, 1000] m",
            )?;
            if !obstacle_ids.insert(o.id) {
                return Err(ConfigError::Invalid {
                    key: format!("obstacles[{k}].id"),
                    message: format!("obstacle id {} appears twice", o.id),
                });
            }
            obstacles.push(ObstacleSpec {
                id: o.id,
                shape: Obstacle::Circle {
                    center: c,
                    radius: o.radius,
                },
                marker: None,
            });
        }
        let mut next_wall_id = obstacle_ids
            .iter()
            .next_back()
            .map_or(1, |m| m + 1)
            .max(1000);
        for (k, w) in f.walls.iter().enumerate() {
            let a = check_point(format!("walls[{k}].from"), w.from)?;
            let b = check_point(format!("walls[{k}].to"), w.to)?;
            if (a - b).norm() < 1e-6 {
                return Err(ConfigError::Invalid {
                    key: format!("walls[{k}]"),
                    message: "a wall needs two distinct ends".into(),
                });
            }
            let id = match w.id {
                Some(id) => id,
                None => {
                    next_wall_id += 1;
                    next_wall_id
                }
            };
            if !obstacle_ids.insert(id) {
                return Err(ConfigError::Invalid {
                    key: format!("walls[{k}].id"),
                    message: format!("obstacle id {id} appears twice"),
                });
            }
            obstacles.push(ObstacleSpec {
                id,
                shape: Obstacle::Wall { a, b },
                marker: None,
            });
        }

        check_starts_apart(&f, &params, &obstacles)?;

        let mut group_of: Vec<Option<usize>> = vec![None; f.robots.len()];
        let mut offsets: Vec<Vec2> = vec![Vec2::zeros(); f.robots.len()];
        let mut groups = Vec::new();
        let mut names = BTreeSet::new();
        if f.groups.is_empty() {
            return Err(ConfigError::Invalid {
                key: "groups".into(),
                message: "at least one group is needed (a lone robot is a group of one)".into(),
            });
        }
        for (g, entry) in f.groups.iter().enumerate() {
            let key = format!("groups[{g}]");
            if !names.insert(entry.name.clone()) {
                return Err(ConfigError::Invalid {
                    key: format!("{key}.name"),
                    message: format!("group name \"{}\" appears twice", entry.name),
                });
            }
            if entry.members.is_empty() {
                return Err(ConfigError::Invalid {
                    key: format!("{key}.members"),
                    message: "a group needs at least one member".into(),
                });
            }
            check_range(
                format!("{key}.speed"),
                entry.speed,
                0.0,
                10.0,
                "a speed in [0, 10] m/s",
            )?;
            check_range(
                format!("{key}.start_time"),
                entry.start_time,
                0.0,
                1e6,
                "a time ≥ 0 s",
            )?;
            let mut members = Vec::new();
            for (m, id) in entry.members.iter().enumerate() {
                let Some(&idx) = index_of.get(id) else {
                    return Err(ConfigError::Invalid {
                        key: format!("{key}.members[{m}]"),
                        message: format!(
                            "unknown robot id {id}; known ids: {}",
                            known_ids(&index_of)
                        ),
                    });
                };
                if let Some(other) = group_of[idx] {
                    return Err(ConfigError::Invalid {
                        key: format!("{key}.members[{m}]"),
                        message: format!(
                            "robot {id} is already a member of group \"{}\"",
                            f.groups[other].name
                        ),
                    });
                }
                group_of[idx] = Some(g);
                members.push(idx);
            }
            let starts: Vec<Vec2> = members
                .iter()
                .map(|&i| Vec2::new(f.robots[i].start[0], f.robots[i].start[1]))
                .collect();
            let centroid = starts.iter().fold(Vec2::zeros(), |a, b| a + b) / starts.len() as f64;
            let start = match entry.start {
                Some(s) => check_point(format!("{key}.start"), s)?,
                None => centroid,
            };
            let mut waypoints = vec![start];
            if !entry.waypoints.is_empty() {
                if !entry.travel.is_empty() {
                    return Err(ConfigError::Invalid {
                        key: format!("{key}.travel"),
                        message: "give either `waypoints` or `travel`, not both".into(),
                    });
                }
                for (w, p) in entry.waypoints.iter().enumerate() {
                    waypoints.push(check_point(format!("{key}.waypoints[{w}]"), *p)?);
                }
            } else {
                for (w, d) in entry.travel.iter().enumerate() {
                    let d = check_point(format!("{key}.travel[{w}]"), *d)?;
                    let last = *waypoints.last().unwrap_or(&start);
                    waypoints.push(last + d);
                }
            }
            let rest_heading = f.robots[members[0]]
                .heading_deg
                .map_or(0.0, f64::to_radians);
            let path = CenterPath::new(waypoints, entry.speed, rest_heading);
            let heading0 = path.state(0.0).heading;
            match &entry.offsets {
                Some(list) => {
                    if list.len() != members.len() {
                        return Err(ConfigError::Invalid {
                            key: format!("{key}.offsets"),
                            message: format!(
                                "{} offsets for {} members; give one per member",
                                list.len(),
                                members.len()
                            ),
                        });
                    }
                    for (m, o) in list.iter().enumerate() {
                        offsets[members[m]] = check_point(format!("{key}.offsets[{m}]"), *o)?;
                    }
                }
                None => {
                    for (m, &idx) in members.iter().enumerate() {
                        offsets[idx] = rotate(starts[m] - start, -heading0);
                    }
                }
            }
            groups.push(GroupSpec {
                name: entry.name.clone(),
                members,
                path,
                start_time: entry.start_time,
            });
        }
        for (k, r) in f.robots.iter().enumerate() {
            if group_of[k].is_none() {
                return Err(ConfigError::Invalid {
                    key: format!("robots[{k}]"),
                    message: format!(
                        "robot {} belongs to no group; a lone robot is a group of one",
                        r.id
                    ),
                });
            }
        }

        let robots: Vec<RobotSpec> = f
            .robots
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let g = group_of[k].unwrap_or(0);
                let theta = r
                    .heading_deg
                    .map_or_else(|| groups[g].path.state(0.0).heading, f64::to_radians);
                RobotSpec {
                    id: r.id,
                    start: Pose::new(r.start[0], r.start[1], theta),
                    group: g,
                    offset: offsets[k],
                    marker: None,
                }
            })
            .collect();
        let mut robots = robots;
        check_goals_apart(&robots, &groups, &params, &obstacles)?;
        assign_markers(&f, &mut robots, &mut obstacles)?;
        let camera = f.camera.clone().unwrap_or_default().check()?;

        let neighbours = resolve_topology(f.topology.as_ref(), &index_of, &groups, robots.len())?;

        Ok(Scenario {
            name: f.name,
            description: f.description,
            duration: f.duration,
            dt: f.dt,
            sample_period: f.sample_period,
            goal_tolerance: f.goal_tolerance,
            settle_time: f.settle_time,
            preset: f.preset,
            params,
            robots,
            groups,
            obstacles,
            neighbours,
            camera,
        })
    }

    /// The reference of robot `index` at time t.
    pub fn reference(&self, index: usize, t: f64) -> Reference {
        let r = &self.robots[index];
        let g = &self.groups[r.group];
        g.path.state(t - g.start_time).reference(r.offset)
    }

    /// The goal of robot `index`: its reference once its center has finished.
    pub fn goal(&self, index: usize) -> Vec2 {
        let r = &self.robots[index];
        self.groups[r.group].goal(r.offset)
    }

    /// When every virtual center has finished its path (s).
    pub fn paths_end(&self) -> f64 {
        self.groups
            .iter()
            .map(|g| g.start_time + g.path.duration())
            .fold(0.0, f64::max)
    }

    /// Where the robots' references pass within a body's radius of a wall, from
    /// the start until every center has finished or the run's `duration` is up,
    /// whichever comes first. Each reference is followed as a chain of straight
    /// pieces between instants `dt` apart (at most 20000 of them; a longer walk
    /// takes longer pieces), and a piece is measured whole against each wall, so
    /// a reference that crosses a wall between two instants is caught however
    /// fast it walks. A reference through a round obstacle is what the avoidance
    /// is for and is not named. One entry per group and wall, with the robots it
    /// concerns.
    pub fn walls_in_the_way(&self) -> Vec<WallInTheWay> {
        const PIECES: f64 = 20000.0;
        const TOUCH: f64 = 1e-9;
        let r = self.params.body_radius;
        let walls: Vec<(u32, Vec2, Vec2)> = self
            .obstacles
            .iter()
            .filter_map(|o| match o.shape {
                Obstacle::Wall { a, b } => Some((o.id, a, b)),
                Obstacle::Circle { .. } => None,
            })
            .collect();
        let mut found: Vec<WallInTheWay> = Vec::new();
        let end = self.paths_end().min(self.duration);
        if walls.is_empty() || !(end.is_finite() && end >= 0.0) {
            return found;
        }
        let pieces = (end / self.dt).ceil().clamp(1.0, PIECES);
        let step = end / pieces;
        for (k, robot) in self.robots.iter().enumerate() {
            // When the reference first comes that close to each wall.
            let mut first: Vec<Option<f64>> = vec![None; walls.len()];
            let mut from = self.reference(k, 0.0).position;
            for i in 0..=(pieces as usize) {
                let t = i as f64 * step;
                let to = self.reference(k, t).position;
                for (w, &(_, a, b)) in walls.iter().enumerate() {
                    if first[w].is_none() && segments_distance(from, to, a, b) < r - TOUCH {
                        first[w] = Some(t);
                    }
                }
                from = to;
            }
            for (w, t) in first.into_iter().enumerate() {
                let Some(t) = t else { continue };
                let wall = walls[w].0;
                let group = &self.groups[robot.group].name;
                match found
                    .iter_mut()
                    .find(|w| w.group == *group && w.wall == wall)
                {
                    Some(w) => {
                        w.robots.push(robot.id);
                        w.first_s = w.first_s.min(t);
                    }
                    None => found.push(WallInTheWay {
                        group: group.clone(),
                        wall,
                        robots: vec![robot.id],
                        first_s: t,
                    }),
                }
            }
        }
        found
    }

    /// The obstacles' shapes.
    pub fn shapes(&self) -> Vec<Obstacle> {
        self.obstacles.iter().map(|o| o.shape).collect()
    }
}

/// Gives every robot and round obstacle its marker: the one its entry names, else
/// the default (a robot: its id if at most 49; the k-th circle: 49 − k, if no robot
/// has it). Markers must be DICT_4X4_50 ids and unique.
fn assign_markers(
    f: &ScenarioFile,
    robots: &mut [RobotSpec],
    obstacles: &mut [ObstacleSpec],
) -> Result<(), ConfigError> {
    let mut taken: BTreeMap<u32, String> = BTreeMap::new();
    let mut take = |key: String, m: u32| -> Result<(), ConfigError> {
        if m >= MARKER_IDS {
            return Err(ConfigError::OutOfRange {
                key,
                value: m.to_string(),
                allowed: format!("a DICT_4X4_50 marker id in [0, {}]", MARKER_IDS - 1),
            });
        }
        if let Some(other) = taken.insert(m, key.clone()) {
            return Err(ConfigError::Invalid {
                key,
                message: format!("marker {m} is already worn by `{other}`; markers must be unique"),
            });
        }
        Ok(())
    };
    for (k, r) in f.robots.iter().enumerate() {
        if let Some(m) = r.marker {
            take(format!("robots[{k}].marker"), m)?;
            robots[k].marker = Some(m);
        }
    }
    let explicit_obstacles: BTreeSet<u32> = f.obstacles.iter().filter_map(|o| o.marker).collect();
    for (k, o) in f.obstacles.iter().enumerate() {
        if let Some(m) = o.marker {
            take(format!("obstacles[{k}].marker"), m)?;
            obstacles[k].marker = Some(m);
        }
    }
    for (k, r) in f.robots.iter().enumerate() {
        if r.marker.is_none() && r.id < MARKER_IDS && !explicit_obstacles.contains(&r.id) {
            take(format!("robots[{k}].id"), r.id)?;
            robots[k].marker = Some(r.id);
        }
    }
    let used: BTreeSet<u32> = robots
        .iter()
        .filter_map(|r| r.marker)
        .chain(obstacles.iter().filter_map(|o| o.marker))
        .collect();
    let mut free = (0..MARKER_IDS).rev().filter(|m| !used.contains(m));
    for (k, o) in f.obstacles.iter().enumerate() {
        if o.marker.is_none() {
            if let Some(m) = free.next() {
                obstacles[k].marker = Some(m);
            }
        }
    }
    Ok(())
}

fn known_ids(index_of: &BTreeMap<u32, usize>) -> String {
    index_of
        .keys()
        .map(|k| k.to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

fn resolve_topology(
    t: Option<&TopologyEntry>,
    index_of: &BTreeMap<u32, usize>,
    groups: &[GroupSpec],
    n: usize,
) -> Result<Vec<Vec<(usize, f64)>>, ConfigError> {
    let mut out: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    let lookup = |key: String, id: u32| -> Result<usize, ConfigError> {
        index_of
            .get(&id)
            .copied()
            .ok_or_else(|| ConfigError::Invalid {
                key,
                message: format!("unknown robot id {id}; known ids: {}", known_ids(index_of)),
            })
    };
    match t {
        Some(TopologyEntry {
            adjacency: Some(_),
            edges: Some(_),
            ..
        }) => Err(ConfigError::Invalid {
            key: "topology".into(),
            message: "give either `adjacency` or `edges`, not both".into(),
        }),
        Some(TopologyEntry {
            ids,
            adjacency: Some(matrix),
            ..
        }) => {
            let order: Vec<usize> = match ids {
                Some(ids) => {
                    let mut seen = BTreeSet::new();
                    let mut v = Vec::new();
                    for (k, id) in ids.iter().enumerate() {
                        if !seen.insert(*id) {
                            return Err(ConfigError::Invalid {
                                key: format!("topology.ids[{k}]"),
                                message: format!("robot id {id} appears twice"),
                            });
                        }
                        v.push(lookup(format!("topology.ids[{k}]"), *id)?);
                    }
                    v
                }
                None => (0..n).collect(),
            };
            let m = order.len();
            if matrix.len() != m {
                return Err(ConfigError::Invalid {
                    key: "topology.adjacency".into(),
                    message: format!("{} rows for {m} robots; expected a square {m}×{m} matrix over topology.ids", matrix.len()),
                });
            }
            for (i, row) in matrix.iter().enumerate() {
                if row.len() != m {
                    return Err(ConfigError::Invalid {
                        key: format!("topology.adjacency[{i}]"),
                        message: format!("{} entries; expected {m} (a square matrix)", row.len()),
                    });
                }
                for (j, &a) in row.iter().enumerate() {
                    check_range(
                        format!("topology.adjacency[{i}][{j}]"),
                        a,
                        0.0,
                        1e3,
                        "a weight in [0, 1000]",
                    )?;
                    if i != j && a > 0.0 {
                        out[order[i]].push((order[j], a));
                    }
                }
            }
            Ok(out)
        }
        Some(TopologyEntry {
            edges: Some(edges), ..
        }) => {
            for (k, [a, b]) in edges.iter().enumerate() {
                let ia = lookup(format!("topology.edges[{k}][0]"), *a)?;
                let ib = lookup(format!("topology.edges[{k}][1]"), *b)?;
                if ia != ib {
                    if !out[ia].iter().any(|(j, _)| *j == ib) {
                        out[ia].push((ib, 1.0));
                    }
                    if !out[ib].iter().any(|(j, _)| *j == ia) {
                        out[ib].push((ia, 1.0));
                    }
                }
            }
            Ok(out)
        }
        _ => {
            for g in groups {
                for &i in &g.members {
                    for &j in &g.members {
                        if i != j {
                            out[i].push((j, 1.0));
                        }
                    }
                }
            }
            Ok(out)
        }
    }
}
