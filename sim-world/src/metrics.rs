//! Scoring a run: separations, clearances, overlaps, path lengths, goals and
//! formation error, observed after every step.

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};
use socioform_core::geometry::wrap_angle;
use socioform_core::social_force::Obstacle;
use socioform_core::{Params, Vec2};

use crate::world::World;

/// A robot's turning reverses when its turn rate changes sign between two
/// observed steps by more than this (rad/s): a seventh of the 1.4 rad/s between a
/// full turn to the left and one to the right of the `paper` walk (±0.35 rad a
/// 0.5 s step), or a turn command that changes by 0.1 rad a step.
pub const TURN_REVERSAL_RATE: f64 = 0.2;

/// Brute-force pair checks run at sample instants up to this many robots, on top of
/// the grid's per-step checks (which see pairs within the interaction radius only).
const BRUTE_FORCE_MAX: usize = 300;

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MinDistance {
    /// Smallest robot–robot centre distance (m).
    pub value_m: f64,
    pub t_s: f64,
    pub pair: [u32; 2],
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct MinClearance {
    /// Smallest body clearance to an obstacle: surface distance minus the body radius (m).
    pub value_m: f64,
    /// The same instant's centre distance to the obstacle's centre (circles) or to the wall (m).
    pub centre_distance_m: f64,
    pub t_s: f64,
    pub robot: u32,
    pub obstacle: u32,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Overlaps {
    /// Times two bodies started to overlap.
    pub robot_robot: u32,
    /// Times a body started to overlap an obstacle.
    pub robot_obstacle: u32,
    pub total: u32,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RobotReport {
    pub id: u32,
    pub group: String,
    pub path_length_m: f64,
    /// Straight distance from start to goal over the path length walked (1 = straight).
    pub path_length_ratio: f64,
    /// When the robot came within the goal tolerance for the last time and stayed (s).
    pub time_to_goal_s: Option<f64>,
    pub reached: bool,
    pub final_goal_distance_m: f64,
    pub start: [f64; 2],
    pub goal: [f64; 2],
    pub end: [f64; 2],
    /// Times the robot's turning reversed (turn rate changing sign between two
    /// steps by more than [`TURN_REVERSAL_RATE`]): how steadily it walked. A robot
    /// whose commands chatter left and right at the control rate counts one per step.
    #[serde(default)]
    pub turn_reversals: u32,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct GroupReport {
    pub name: String,
    pub members: Vec<u32>,
    /// Formation (shape) RMS error at the end (m): RMS over members of their
    /// reference error minus the group's mean reference error.
    pub formation_rms_final_m: f64,
    pub formation_rms_max_m: f64,
    /// Tracking RMS error at the end (m): RMS over members of ‖r_i − r_i^d‖.
    pub tracking_rms_final_m: f64,
    /// (t, formation RMS) once per second.
    pub formation_rms_series: Vec<[f64; 2]>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Report {
    pub schema: String,
    pub scenario: String,
    pub preset: String,
    /// How the run was made: "in-process" or "live".
    pub mode: String,
    /// Where poses came from: "exact" (in-process), "truth", or "vision".
    pub localization: String,
    pub robots_count: usize,
    pub simulated_s: f64,
    pub dt_s: f64,
    pub min_robot_distance: Option<MinDistance>,
    pub min_obstacle_clearance: Option<MinClearance>,
    pub body_overlaps: Overlaps,
    /// Every robot's `turn_reversals`, summed.
    #[serde(default)]
    pub turn_reversals: u32,
    pub reached: usize,
    pub reached_fraction: f64,
    pub robots: Vec<RobotReport>,
    pub groups: Vec<GroupReport>,
    /// The parameters the run used (the preset with the scenario's overrides).
    pub params: Params,
    /// With vision localization: vlm-server's error against the ground truth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub vision: Option<crate::vision::VisionScore>,
    /// In a live run: the time scale asked for and kept, and how the lab's answers
    /// held it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pace: Option<Pace>,
}

/// A live run's pace (sim-world's `--time-scale` and `--answer-wait`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Pace {
    /// The time scale asked for (simulated seconds per wall second).
    pub requested_time_scale: f64,
    /// The time scale the run kept, from the clock's start to the run's end.
    pub kept_time_scale: f64,
    /// How long a step could wait past its pace for the answers of the robots
    /// that answer in time (wall s).
    pub answer_wait_s: f64,
    /// Steps run.
    pub steps: u64,
    /// Steps that waited past their pace for those answers.
    pub steps_waited_past_pace: u64,
    /// Robot-steps walked on a command that does not answer the instant walked
    /// (an older one, or none): a delay in the control loop, which a lab that keeps
    /// up has not.
    pub late_commands: u64,
    /// Where a step's wall time went (ms, median and 99th percentile): publishing
    /// its instant (the clock and the poses, or with vision the camera frame,
    /// rendered and encoded), over every step; and from then until the last
    /// robot's answer came, over the steps every robot answered
    /// (`answered_steps`). Absent when no step was. A step's pace is
    /// `1000 · dt / requested_time_scale` ms.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub publish_ms_median: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub publish_ms_p99: Option<f64>,
    #[serde(default)]
    pub answered_steps: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub answers_ms_median: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub answers_ms_p99: Option<f64>,
}

/// Collects the metrics of one run.
#[derive(Debug, Clone)]
pub struct Recorder {
    radius: f64,
    tolerance: f64,
    min_pair: Option<MinDistance>,
    min_clear: Option<MinClearance>,
    overlapping_pairs: BTreeSet<(u32, u32)>,
    overlapping_obstacles: BTreeSet<(u32, u32)>,
    overlaps: Overlaps,
    path_length: Vec<f64>,
    last_pos: Vec<Vec2>,
    inside_since: Vec<Option<f64>>,
    goals: Vec<Vec2>,
    starts: Vec<Vec2>,
    series: Vec<Vec<[f64; 2]>>,
    max_rms: Vec<f64>,
    next_series_t: f64,
    last_t: f64,
    last_theta: Vec<f64>,
    last_rate: Vec<Option<f64>>,
    turn_reversals: Vec<u32>,
}

/// Formation (shape) RMS and tracking RMS of a group from its members' errors.
pub fn formation_rms(errors: &[Vec2]) -> (f64, f64) {
    if errors.is_empty() {
        return (0.0, 0.0);
    }
    let n = errors.len() as f64;
    let mean = errors.iter().fold(Vec2::zeros(), |a, e| a + e) / n;
    let shape = (errors
        .iter()
        .map(|e| (e - mean).norm_squared())
        .sum::<f64>()
        / n)
        .sqrt();
    let track = (errors.iter().map(|e| e.norm_squared()).sum::<f64>() / n).sqrt();
    (shape, track)
}

impl Recorder {
    pub fn new(world: &World) -> Recorder {
        let s = &world.scenario;
        let n = world.robots.len();
        let mut r = Recorder {
            radius: s.params.body_radius,
            tolerance: s.goal_tolerance,
            min_pair: None,
            min_clear: None,
            overlapping_pairs: BTreeSet::new(),
            overlapping_obstacles: BTreeSet::new(),
            overlaps: Overlaps {
                robot_robot: 0,
                robot_obstacle: 0,
                total: 0,
            },
            path_length: vec![0.0; n],
            last_pos: world.robots.iter().map(|r| r.pose.position()).collect(),
            inside_since: vec![None; n],
            goals: (0..n).map(|i| s.goal(i)).collect(),
            starts: world.robots.iter().map(|r| r.pose.position()).collect(),
            series: vec![Vec::new(); s.groups.len()],
            max_rms: vec![0.0; s.groups.len()],
            next_series_t: 0.0,
            last_t: world.t,
            last_theta: world.robots.iter().map(|r| r.pose.theta).collect(),
            last_rate: vec![None; n],
            turn_reversals: vec![0; n],
        };
        r.observe(world, true);
        r
    }

    fn note_pair(&mut self, world: &World, i: usize, j: usize, d: f64) {
        let (a, b) = (world.robots[i].id, world.robots[j].id);
        if self.min_pair.as_ref().is_none_or(|m| d < m.value_m) {
            self.min_pair = Some(MinDistance {
                value_m: d,
                t_s: world.t,
                pair: [a.min(b), a.max(b)],
            });
        }
    }

    /// Observes the world after a step; `sample` marks a sample instant.
    pub fn observe(&mut self, world: &World, sample: bool) {
        let n = world.robots.len();
        let t = world.t;
        let pos: Vec<Vec2> = world.robots.iter().map(|r| r.pose.position()).collect();
        let touch = 2.0 * self.radius;
        let mut now_overlapping = BTreeSet::new();
        let range = world.grid().cell_width();
        for i in 0..n {
            let pi = pos[i];
            world.grid().for_each_near(pi, |j| {
                if j > i {
                    let d = (pos[j] - pi).norm();
                    if d <= range {
                        if self.min_pair.as_ref().is_none_or(|m| d < m.value_m) {
                            let (a, b) = (world.robots[i].id, world.robots[j].id);
                            self.min_pair = Some(MinDistance {
                                value_m: d,
                                t_s: t,
                                pair: [a.min(b), a.max(b)],
                            });
                        }
                        if d < touch {
                            let (a, b) = (world.robots[i].id, world.robots[j].id);
                            now_overlapping.insert((a.min(b), a.max(b)));
                        }
                    }
                }
            });
        }
        if sample && n <= BRUTE_FORCE_MAX {
            for i in 0..n {
                for j in i + 1..n {
                    let d = (pos[j] - pos[i]).norm();
                    self.note_pair(world, i, j, d);
                }
            }
        }
        for p in &now_overlapping {
            if !self.overlapping_pairs.contains(p) {
                self.overlaps.robot_robot += 1;
            }
        }
        self.overlapping_pairs = now_overlapping;

        let mut now_obstacles = BTreeSet::new();
        for (i, p) in pos.iter().enumerate() {
            for (o, spec) in world.shapes().iter().zip(&world.scenario.obstacles) {
                let (surface, centre) = match *o {
                    Obstacle::Circle { center, radius } => {
                        let c = (p - center).norm();
                        (c - radius, c)
                    }
                    Obstacle::Wall { .. } => {
                        let d = o.distance_and_normal(*p).map_or(0.0, |(d, _)| d);
                        (d, d)
                    }
                };
                let clearance = surface - self.radius;
                if self
                    .min_clear
                    .as_ref()
                    .is_none_or(|m| clearance < m.value_m)
                {
                    self.min_clear = Some(MinClearance {
                        value_m: clearance,
                        centre_distance_m: centre,
                        t_s: t,
                        robot: world.robots[i].id,
                        obstacle: spec.id,
                    });
                }
                if clearance < 0.0 {
                    now_obstacles.insert((world.robots[i].id, spec.id));
                }
            }
        }
        for p in &now_obstacles {
            if !self.overlapping_obstacles.contains(p) {
                self.overlaps.robot_obstacle += 1;
            }
        }
        self.overlapping_obstacles = now_obstacles;
        self.overlaps.total = self.overlaps.robot_robot + self.overlaps.robot_obstacle;

        let dt = t - self.last_t;
        if dt > 1e-9 {
            for (i, r) in world.robots.iter().enumerate() {
                let rate = wrap_angle(r.pose.theta - self.last_theta[i]) / dt;
                if self.last_rate[i].is_some_and(|prev| {
                    prev * rate < 0.0 && (rate - prev).abs() > TURN_REVERSAL_RATE
                }) {
                    self.turn_reversals[i] += 1;
                }
                self.last_rate[i] = Some(rate);
                self.last_theta[i] = r.pose.theta;
            }
            self.last_t = t;
        }
        for (i, p) in pos.iter().enumerate() {
            self.path_length[i] += (p - self.last_pos[i]).norm();
            self.last_pos[i] = *p;
            let inside = (p - self.goals[i]).norm() <= self.tolerance;
            match (inside, self.inside_since[i]) {
                (true, None) => self.inside_since[i] = Some(t),
                (false, Some(_)) => self.inside_since[i] = None,
                _ => {}
            }
        }

        if t + 1e-9 >= self.next_series_t {
            self.next_series_t += 1.0;
            for (g, group) in world.scenario.groups.iter().enumerate() {
                let errs: Vec<Vec2> = group
                    .members
                    .iter()
                    .map(|&i| pos[i] - world.references()[i].position)
                    .collect();
                let (shape, _) = formation_rms(&errs);
                self.series[g].push([round6(t), round6(shape)]);
            }
        }
        for (g, group) in world.scenario.groups.iter().enumerate() {
            let errs: Vec<Vec2> = group
                .members
                .iter()
                .map(|&i| pos[i] - world.references()[i].position)
                .collect();
            let (shape, _) = formation_rms(&errs);
            self.max_rms[g] = self.max_rms[g].max(shape);
        }
    }

    /// True when every robot has been within its goal tolerance for `settle` seconds.
    pub fn all_settled(&self, t: f64, settle: f64) -> bool {
        self.inside_since
            .iter()
            .all(|s| s.is_some_and(|s0| t - s0 >= settle - 1e-9))
    }

    /// The report of the run so far.
    pub fn report(&self, world: &World, mode: &str, localization: &str) -> Report {
        let s = &world.scenario;
        let robots: Vec<RobotReport> = world
            .robots
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let end = r.pose.position();
                let straight = (self.goals[i] - self.starts[i]).norm();
                let len = self.path_length[i];
                let final_d = (end - self.goals[i]).norm();
                RobotReport {
                    id: r.id,
                    group: s.groups[s.robots[i].group].name.clone(),
                    path_length_m: round6(len),
                    path_length_ratio: if len > 1e-9 {
                        round6((straight / len).min(1.0))
                    } else {
                        1.0
                    },
                    time_to_goal_s: self.inside_since[i].map(round6),
                    reached: final_d <= self.tolerance,
                    final_goal_distance_m: round6(final_d),
                    start: [round6(self.starts[i].x), round6(self.starts[i].y)],
                    goal: [round6(self.goals[i].x), round6(self.goals[i].y)],
                    end: [round6(end.x), round6(end.y)],
                    turn_reversals: self.turn_reversals[i],
                }
            })
            .collect();
        let groups = s
            .groups
            .iter()
            .enumerate()
            .map(|(g, group)| {
                let errs: Vec<Vec2> = group
                    .members
                    .iter()
                    .map(|&i| world.robots[i].pose.position() - world.references()[i].position)
                    .collect();
                let (shape, track) = formation_rms(&errs);
                GroupReport {
                    name: group.name.clone(),
                    members: group.members.iter().map(|&i| world.robots[i].id).collect(),
                    formation_rms_final_m: round6(shape),
                    formation_rms_max_m: round6(self.max_rms[g]),
                    tracking_rms_final_m: round6(track),
                    formation_rms_series: self.series[g].clone(),
                }
            })
            .collect();
        let reached = robots.iter().filter(|r| r.reached).count();
        Report {
            schema: "socioform.report/1".into(),
            scenario: s.name.clone(),
            preset: s.preset.clone(),
            mode: mode.into(),
            localization: localization.into(),
            robots_count: robots.len(),
            simulated_s: round6(world.t),
            dt_s: s.dt,
            min_robot_distance: self.min_pair.clone().map(|mut m| {
                m.value_m = round6(m.value_m);
                m.t_s = round6(m.t_s);
                m
            }),
            min_obstacle_clearance: self.min_clear.clone().map(|mut m| {
                m.value_m = round6(m.value_m);
                m.centre_distance_m = round6(m.centre_distance_m);
                m.t_s = round6(m.t_s);
                m
            }),
            body_overlaps: self.overlaps.clone(),
            turn_reversals: self.turn_reversals.iter().sum(),
            reached,
            reached_fraction: if robots.is_empty() {
                1.0
            } else {
                reached as f64 / robots.len() as f64
            },
            robots,
            groups,
            params: s.params.clone(),
            vision: None,
            pace: None,
        }
    }
}

/// The `q` quantile of `v` by nearest rank (sorting `v`); NaN if it is empty.
pub fn quantile(v: &mut [f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    v[k]
}

/// Rounds to 6 decimals (micrometres) for stable, readable JSON.
pub fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}
