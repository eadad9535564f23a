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

/// How far (simulated s) a clock tick may run ahead of the last one's prediction.
pub const CLOCK_SLACK: f64 = 1.0;

/// After this many wall seconds without an accepted tick, any tick is accepted.
pub const CLOCK_SILENCE: f64 = 2.0;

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
    /// Notes a simulation clock message, unless it does not follow from the last
    /// one: a clock that runs backward, or ahead of the last tick by more than the
    /// wall time since allows (scaled, plus [`CLOCK_SLACK`]), is refused and `false`
    /// returned. A clock silent for [`CLOCK_SILENCE`] wall seconds accepts any tick,
    /// so a restarted simulator, or a process that was stopped, follows again.
    pub fn tick(&self, sim: f64, scale: f64, running: bool) -> bool {
        self.tick_at(sim, scale, running, Instant::now())
    }

    /// [`Self::tick`], heard at wall instant `at`.
    fn tick_at(&self, sim: f64, scale: f64, running: bool, at: Instant) -> bool {
        let Ok(mut g) = self.last.lock() else {
            return false;
        };
        if let Some(last) = *g {
            let waited = at.saturating_duration_since(last.at).as_secs_f64();
            let behind = sim < last.sim - 1e-6;
            let ahead = sim > last.sim + waited * last.scale + CLOCK_SLACK;
            if waited < CLOCK_SILENCE && (behind || ahead) {
                return false;
            }
        }
        *g = Some(Tick {
            sim,
            at,
            scale,
            running,
        });
        true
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
        self.now_at(Instant::now())
    }

    /// [`Self::now`] at wall instant `at`.
    fn now_at(&self, at: Instant) -> f64 {
        match self.last.lock().ok().and_then(|g| *g) {
            Some(t) if t.running => {
                t.sim + (at.saturating_duration_since(t.at).as_secs_f64() * t.scale).min(1.0)
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Wall instants given, not read: nothing here depends on how fast the test
    /// runs (a stall past [`CLOCK_SILENCE`] would otherwise accept any tick).
    #[test]
    fn a_clock_that_jumps_is_refused_and_one_that_follows_is_taken() {
        let t0 = Instant::now();
        let at = |ms: u64| t0 + std::time::Duration::from_millis(ms);
        let c = FollowedClock::default();
        assert!(c.tick_at(10.0, 4.0, true, at(0)));
        assert!(c.tick_at(10.05, 4.0, true, at(50)));
        assert!(!c.tick_at(1e9, 4.0, true, at(60)), "far future");
        assert!(!c.tick_at(-5.0, 4.0, true, at(60)), "far past");
        assert!(!c.tick_at(0.0, 4.0, true, at(60)), "back to the start");
        // The refused ticks left the clock where the last taken one put it.
        assert_eq!(c.heard(), 10.05);
        assert_eq!(c.now_at(at(50)), 10.05);
        assert!(c.tick_at(10.1, 4.0, true, at(100)));
        assert_eq!(c.heard(), 10.1);
        assert_eq!(c.now_at(at(100)), 10.1);
        // Running, it runs ahead at its scale, by at most a second.
        assert!(
            (c.now_at(at(150)) - 10.3).abs() < 1e-9,
            "{}",
            c.now_at(at(150))
        );
        assert!(
            (c.now_at(at(10_000)) - 11.1).abs() < 1e-9,
            "{}",
            c.now_at(at(10_000))
        );
        // Stopped, it stays where it stopped.
        assert!(c.tick_at(10.2, 4.0, false, at(200)));
        assert!(!c.running());
        assert_eq!(c.now_at(at(10_000)), 10.2);
    }
}
