//! The clock a process follows: wall time by default (real robots); once a
//! simulation clock has been heard on `<ns>/sim/clock`, simulated time, as ROS nodes
//! follow `/clock`.

use std::sync::{Arc, Mutex};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

#[derive(Debug, Clone, Copy)]
struct Tick {
    sim: f64,
    at: Instant,
    scale: f64,
    running: bool,
}

/// Shared among a process's tasks; cheap to clone.
#[derive(Debug, Clone, Default)]
pub struct FollowedClock {
    last: Arc<Mutex<Option<Tick>>>,
}

/// Wall time, seconds since the Unix epoch.
pub fn wall_now() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

impl FollowedClock {
    /// Notes a simulation clock message.
    pub fn tick(&self, sim: f64, scale: f64, running: bool) {
        if let Ok(mut g) = self.last.lock() {
            *g = Some(Tick {
                sim,
                at: Instant::now(),
                scale,
                running,
            });
        }
    }

    /// True once a simulation clock has been heard.
    pub fn simulated(&self) -> bool {
        self.last.lock().map(|g| g.is_some()).unwrap_or(false)
    }

    /// True while the simulation clock says it runs (false before any tick).
    pub fn running(&self) -> bool {
        self.last
            .lock()
            .ok()
            .and_then(|g| g.map(|t| t.running))
            .unwrap_or(false)
    }

    /// Now, in the followed clock: the last simulated tick advanced by the wall
    /// time since, scaled, but by at most one second of simulated time (a clock
    /// that stops is not run ahead); or wall time.
    pub fn now(&self) -> f64 {
        match self.last.lock().ok().and_then(|g| *g) {
            Some(t) if t.running => t.sim + (t.at.elapsed().as_secs_f64() * t.scale).min(1.0),
            Some(t) => t.sim,
            None => wall_now(),
        }
    }

    /// The newest simulated instant heard, not advanced (wall time before any):
    /// what a staleness check compares with, so that a simulator that stalls for
    /// a moment (its world frozen with it) does not make every input look stale.
    pub fn heard(&self) -> f64 {
        match self.last.lock().ok().and_then(|g| *g) {
            Some(t) => t.sim,
            None => wall_now(),
        }
    }

    /// Simulated seconds per wall second (1 for wall time).
    pub fn scale(&self) -> f64 {
        self.last
            .lock()
            .ok()
            .and_then(|g| g.map(|t| t.scale))
            .unwrap_or(1.0)
    }
}
