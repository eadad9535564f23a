//! Scenarios: robots, groups with their virtual centers and formations, obstacles,
//! walls, the communication topology and the parameters, read from TOML text and
//! checked. Reading the file is the caller's business; this module parses text.
//!
//! Every error names the origin (the file), the key and what is allowed.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
use crate::geometry::{rotate, Pose, Vec2};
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
}

#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CircleEntry {
    pub id: u32,
    pub center: [f64; 2],
    pub radius: f64,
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

/// A named obstacle of a checked scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct ObstacleSpec {
    pub id: u32,
    pub shape: Obstacle,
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
}

fn parse_err(origin: &str, message: impl Into<String>) -> ConfigError {
    ConfigError::Parse {
        origin: origin.to_string(),
        message: message.into(),
    }
}

fn check_finite(key: String, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            key,
            value: v.to_string(),
            allowed: "a finite number".into(),
        })
    }
}

fn check_range(key: String, v: f64, lo: f64, hi: f64, what: &str) -> Result<(), ConfigError> {
    check_finite(key.clone(), v)?;
    if v < lo || v > hi {
        return Err(ConfigError::OutOfRange {
            key,
            value: v.to_string(),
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
            value: format!("[{}, {}]", p[0], p[1]),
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
                message: e.inner().message().trim().to_string(),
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
                let inner = e.inner().message().trim().to_string();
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
            });
        }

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
                }
            })
            .collect();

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
        let g = &self.groups[r.group];
        g.path.state(f64::MAX / 4.0).reference(r.offset).position
    }

    /// When every virtual center has finished its path (s).
    pub fn paths_end(&self) -> f64 {
        self.groups
            .iter()
            .map(|g| g.start_time + g.path.duration())
            .fold(0.0, f64::max)
    }

    /// The obstacles' shapes.
    pub fn shapes(&self) -> Vec<Obstacle> {
        self.obstacles.iter().map(|o| o.shape).collect()
    }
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
