//! The ranges in which sim-world's live run takes its numeric flags, shared with
//! the launcher (`lab up`), which passes them on, so that a value sim-world would
//! refuse is refused before anything starts.

/// A flag's accepted values: finite, from `lo` to `hi` inclusive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limit {
    pub flag: &'static str,
    pub lo: f64,
    pub hi: f64,
}

impl Limit {
    /// `v` when it is in range (with -0 read as 0, which passed on as `-0` would
    /// read as a flag), else why not, without the flag's name.
    pub fn check(&self, v: f64) -> Result<f64, String> {
        if v.is_finite() && v >= self.lo && v <= self.hi {
            Ok(v + 0.0)
        } else {
            Err(format!(
                "{}: expected a number in [{}, {}]",
                crate::error::shown(v),
                self.lo,
                self.hi
            ))
        }
    }
}

/// Simulated seconds per wall second.
pub const TIME_SCALE: Limit = Limit {
    flag: "--time-scale",
    lo: 0.01,
    hi: 1000.0,
};
/// The standard deviation of the position noise of poses from ground truth (m).
pub const POSE_NOISE_M: Limit = Limit {
    flag: "--pose-noise-m",
    lo: 0.0,
    hi: 10.0,
};
/// The standard deviation of their heading noise (degrees).
pub const POSE_NOISE_DEG: Limit = Limit {
    flag: "--pose-noise-deg",
    lo: 0.0,
    hi: 180.0,
};
/// Wall seconds to wait for every agent to report ready.
pub const WAIT_FOR_LAB: Limit = Limit {
    flag: "--wait-for-lab",
    lo: 0.0,
    hi: 3600.0,
};
/// Simulated seconds after which a robot with no newer command stands.
pub const CMD_TIMEOUT: Limit = Limit {
    flag: "--cmd-timeout",
    lo: 0.01,
    hi: 60.0,
};

/// Wall seconds a live step waits past its pace for the answers of robots that
/// answer in time.
pub const ANSWER_WAIT: Limit = Limit {
    flag: "--answer-wait",
    lo: 0.0,
    hi: 60.0,
};

/// How long sim-world's live run waits by default for every agent to report ready
/// (a reference and a pose of its own) before it starts the clock anyway (wall
/// seconds; its `--wait-for-lab`).
pub const WAIT_FOR_LAB_S: f64 = 60.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_limit_takes_its_ends_and_refuses_what_is_outside_or_not_finite() {
        assert_eq!(TIME_SCALE.check(0.01), Ok(0.01));
        assert_eq!(TIME_SCALE.check(1000.0), Ok(1000.0));
        for bad in [0.0, 1000.5, -1.0, f64::NAN, f64::INFINITY] {
            let e = TIME_SCALE.check(bad).expect_err("refused");
            assert_eq!(e, format!("{bad}: expected a number in [0.01, 1000]"));
        }
        let zero = WAIT_FOR_LAB.check(-0.0).expect("-0 is 0");
        assert!(zero == 0.0 && zero.is_sign_positive());
        assert!(
            WAIT_FOR_LAB.check(WAIT_FOR_LAB_S).is_ok(),
            "the default is in range"
        );
    }
}
