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
