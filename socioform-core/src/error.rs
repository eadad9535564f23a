//! Errors of loading and checking scenarios and parameters.

use thiserror::Error;

/// A scenario or parameter file that cannot be used. Each says where and what is allowed.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ConfigError {
    /// The text is not TOML, or a value has the wrong type, or a key is missing or unknown.
    #[error("{origin}: {message}")]
    Parse { origin: String, message: String },
    /// A value is outside its allowed range.
    #[error("key `{key}` = {value}: expected {allowed}")]
    OutOfRange {
        key: String,
        value: String,
        allowed: String,
    },
    /// A value is inconsistent with another part of the file.
    #[error("key `{key}`: {message}")]
    Invalid { key: String, message: String },
}

impl ConfigError {
    /// The same error, said of a file.
    pub fn in_file(self, origin: &str) -> ConfigError {
        match self {
            ConfigError::Parse { .. } => self,
            ConfigError::OutOfRange {
                key,
                value,
                allowed,
            } => ConfigError::Parse {
                origin: origin.to_string(),
                message: format!("key `{key}` = {value}: expected {allowed}"),
            },
            ConfigError::Invalid { key, message } => ConfigError::Parse {
                origin: origin.to_string(),
                message: format!("key `{key}`: {message}"),
            },
        }
    }
}

/// A number as a refusal shows it: as Rust writes it, but in exponent form when
/// that would take more than a dozen digits (1e300 is `1e300`, not 301 digits).
pub fn shown(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && a != 0.0 && !(1e-6..1e12).contains(&a) {
        format!("{v:e}")
    } else {
        v.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::shown;

    #[test]
    fn a_refused_number_is_shown_short() {
        assert_eq!(shown(1e300), "1e300");
        assert_eq!(shown(-2.5e-9), "-2.5e-9");
        assert_eq!(shown(f64::MAX), "1.7976931348623157e308");
        assert_eq!(shown(0.0), "0");
        assert_eq!(shown(-1.0), "-1");
        assert_eq!(shown(5000.0), "5000");
        assert_eq!(shown(0.25), "0.25");
        assert_eq!(shown(f64::NAN), "NaN");
        assert_eq!(shown(f64::NEG_INFINITY), "-inf");
    }
}
