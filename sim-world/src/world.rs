//! The deterministic in-process world: every robot runs the core's control step on
//! the same instant's state, then every robot walks its command for `dt`.

use socioform_core::consensus::NeighbourError;
use socioform_core::control::{self, Inputs, OtherRobot, Output};
use socioform_core::scenario::Scenario;
use socioform_core::social_force::Obstacle;
use socioform_core::virtual_structure::Reference;
use socioform_core::walking::{integrate, StepCommand};
use socioform_core::{Pose, Vec2};

use crate::grid::Grid;

pub use socioform_core::social_force::PERCEPTION_TAU;

/// One simulated robot.
#[derive(Debug, Clone)]
pub struct Robot {
    pub id: u32,
    pub pose: Pose,
    /// World velocity walked during the last step (m/s).
    pub velocity: Vec2,
    /// The velocity others perceive: the walked velocity smoothed with the time
    /// constant [`PERCEPTION_TAU`], as a localization module's tracking filter
    /// reports it. Others avoid this robot by it.
    pub perceived_velocity: Vec2,
    pub command: StepCommand,
    /// The last control step's output.
    pub last: Option<Output>,
}

impl Robot {
    /// The ground-truth message of this robot at `t` (`<ns>/sim/robot/<id>/truth`).
    pub fn truth(&self, t: f64) -> socioform_wire::Truth {
        socioform_wire::Truth {
            schema: socioform_wire::SCHEMA,
            stamp: t,
            id: self.id,
            x: self.pose.x,
            y: self.pose.y,
            theta: self.pose.theta,
            vx: self.velocity.x,
            vy: self.velocity.y,
        }
    }
}

/// The simulated lab.
#[derive(Debug, Clone)]
pub struct World {
    pub scenario: Scenario,
    /// Simulated time (s).
    pub t: f64,
    pub robots: Vec<Robot>,
    shapes: Vec<Obstacle>,
    grid: Grid,
    positions: Vec<Vec2>,
    references: Vec<Reference>,
    errors: Vec<Vec2>,
    neighbours: Vec<NeighbourError>,
    others: Vec<OtherRobot>,
    commands: Vec<StepCommand>,
}

impl World {
    pub fn new(scenario: Scenario) -> World {
        let robots = scenario
            .robots
            .iter()
            .map(|r| Robot {
                id: r.id,
                pose: r.start,
                velocity: Vec2::zeros(),
                perceived_velocity: Vec2::zeros(),
                command: StepCommand::stand(scenario.params.step_period),
                last: None,
            })
            .collect();
        let shapes = scenario.shapes();
        let mut w = World {
            scenario,
            t: 0.0,
            robots,
            shapes,
            grid: Grid::default(),
            positions: Vec::new(),
            references: Vec::new(),
            errors: Vec::new(),
            neighbours: Vec::new(),
            others: Vec::new(),
            commands: Vec::new(),
        };
        w.refresh();
        w
    }

    /// Recomputes references, errors and the grid for the current state.
    fn refresh(&mut self) {
        let n = self.robots.len();
        self.positions.clear();
        self.positions
            .extend(self.robots.iter().map(|r| r.pose.position()));
        let states: Vec<_> = self
            .scenario
            .groups
            .iter()
            .map(|g| g.path.state(self.t - g.start_time))
            .collect();
        self.references.clear();
        self.errors.clear();
        for i in 0..n {
            let spec = &self.scenario.robots[i];
            let r = states[spec.group].reference(spec.offset);
            self.errors.push(self.positions[i] - r.position);
            self.references.push(r);
        }
        self.grid
            .rebuild(&self.positions, self.scenario.params.interaction_radius());
    }

    /// The current reference of every robot (by index).
    pub fn references(&self) -> &[Reference] {
        &self.references
    }

    /// The spatial grid over the current positions (cells ≥ the interaction radius).
    pub fn grid(&self) -> &Grid {
        &self.grid
    }

    /// The obstacles' shapes.
    pub fn shapes(&self) -> &[Obstacle] {
        &self.shapes
    }

    /// One step: control for every robot from the state at `t`, then walking for `dt`.
    pub fn step(&mut self, dt: f64) {
        self.control_all();
        let commands = std::mem::take(&mut self.commands);
        self.walk(dt, &commands);
        self.commands = commands;
    }

    /// One step with commands decided elsewhere (the live lab's agents): every
    /// robot walks `commands[i]` for `dt`.
    pub fn step_commanded(&mut self, dt: f64, commands: &[StepCommand]) {
        self.walk(dt, commands);
    }

    /// Puts the world at instant `t` with these poses (by robot index; missing ones
    /// keep theirs), e.g. to replay a recording's truth through the metrics.
    pub fn set_state(&mut self, t: f64, poses: &[Option<Pose>]) {
        for (r, p) in self.robots.iter_mut().zip(poses) {
            if let Some(p) = p {
                r.pose = *p;
            }
        }
        self.t = t;
        self.refresh();
    }

    /// The control step of every robot from the current state, into `self.commands`.
    fn control_all(&mut self) {
        let p = &self.scenario.params;
        let range = p.interaction_radius();
        let n = self.robots.len();
        self.commands.clear();
        for i in 0..n {
            self.neighbours.clear();
            for &(j, a) in &self.scenario.neighbours[i] {
                self.neighbours.push(NeighbourError {
                    weight: a,
                    error: self.errors[j],
                });
            }
            self.others.clear();
            let pi = self.positions[i];
            let (positions, robots, references, others) = (
                &self.positions,
                &self.robots,
                &self.references,
                &mut self.others,
            );
            let adjacency = &self.scenario.neighbours[i];
            self.grid.for_each_near(pi, |j| {
                if j != i && (positions[j] - pi).norm_squared() <= range * range {
                    let v = robots[j].perceived_velocity;
                    // A neighbour of the communication graph publishes its
                    // consensus term; others are known by their perceived velocity.
                    let intent = if adjacency.iter().any(|&(k, _)| k == j) {
                        references[j].velocity
                    } else {
                        v
                    };
                    others.push(OtherRobot {
                        position: positions[j],
                        velocity: v,
                        intent,
                        inflation: 0.0,
                    });
                }
            });
            let out = control::step(
                p,
                &Inputs {
                    pose: self.robots[i].pose,
                    reference: self.references[i],
                    neighbours: &self.neighbours,
                    others: &self.others,
                    obstacles: &self.shapes,
                },
            );
            self.commands.push(out.command);
            self.robots[i].last = Some(out);
        }
    }

    /// Every robot walks its command for `dt`.
    fn walk(&mut self, dt: f64, commands: &[StepCommand]) {
        for (r, cmd) in self.robots.iter_mut().zip(commands) {
            let (pose, v) = integrate(&r.pose, cmd, dt);
            r.pose = pose;
            r.velocity = v;
            let k = (dt / PERCEPTION_TAU).min(1.0);
            r.perceived_velocity += (v - r.perceived_velocity) * k;
            r.command = *cmd;
        }
        self.t += dt;
        self.refresh();
    }
}
