//! Which marker is which: robots, round obstacles and floor reference markers.

use std::collections::BTreeMap;

use socioform_core::scenario::{Scenario, MARKER_IDS};
use socioform_core::social_force::Obstacle;
use socioform_core::Vec2;

/// A floor marker at a known place, for calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reference {
    pub marker: u32,
    pub position: Vec2,
    /// Its forward direction (rad), as for every marker: the marker image's columns.
    pub heading: f64,
}

/// What a marker stands for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Role {
    Robot(u32),
    Obstacle { id: u32, radius: f64 },
    Reference(Reference),
}

/// The markers of a lab.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Layout {
    pub roles: BTreeMap<u32, Role>,
}

impl Layout {
    /// The markers of a scenario's robots and round obstacles.
    pub fn from_scenario(s: &Scenario) -> Layout {
        let mut roles = BTreeMap::new();
        for r in &s.robots {
            if let Some(m) = r.marker {
                roles.insert(m, Role::Robot(r.id));
            }
        }
        for o in &s.obstacles {
            if let (Some(m), Obstacle::Circle { radius, .. }) = (o.marker, o.shape) {
                roles.insert(m, Role::Obstacle { id: o.id, radius });
            }
        }
        Layout { roles }
    }

    /// Without a scenario: every marker is the robot of the same id.
    pub fn every_marker_a_robot() -> Layout {
        Layout {
            roles: (0..MARKER_IDS).map(|m| (m, Role::Robot(m))).collect(),
        }
    }

    /// Adds floor reference markers (they replace any other role of their ids).
    pub fn with_references(mut self, refs: &[Reference]) -> Layout {
        for r in refs {
            self.roles.insert(r.marker, Role::Reference(*r));
        }
        self
    }

    pub fn role(&self, marker: u32) -> Option<Role> {
        self.roles.get(&marker).copied()
    }

    pub fn references(&self) -> Vec<Reference> {
        self.roles
            .values()
            .filter_map(|r| match r {
                Role::Reference(r) => Some(*r),
                _ => None,
            })
            .collect()
    }

    /// The height of a marker's plane: 0 for reference markers, else `head`.
    pub fn height(&self, marker: u32, head: f64) -> f64 {
        match self.role(marker) {
            Some(Role::Reference(_)) => 0.0,
            _ => head,
        }
    }
}
