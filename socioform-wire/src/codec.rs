//! The one codec: JSON (Zenoh encoding `application/json`).

use thiserror::Error;

use crate::msg::Message;
use crate::SCHEMA;

/// Largest JSON payload accepted (bytes).
pub const MAX_JSON_BYTES: usize = 64 * 1024;

/// Why a payload was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum WireError {
    #[error("payload of {len} bytes is over the {max}-byte limit")]
    TooLarge { len: usize, max: usize },
    #[error("malformed {kind}: {message}")]
    Malformed { kind: &'static str, message: String },
    #[error("schema version {found}, expected {expected}")]
    WrongSchema { found: u32, expected: u32 },
    #[error("field `{field}` is not finite")]
    NonFinite { field: &'static str },
    #[error("field `{field}` = {} is out of range", socioform_core::error::shown(*.value))]
    OutOfRange { field: &'static str, value: f64 },
}

impl WireError {
    /// A short name of the cause, for counters.
    pub fn cause(&self) -> &'static str {
        match self {
            WireError::TooLarge { .. } => "too-large",
            WireError::Malformed { .. } => "malformed",
            WireError::WrongSchema { .. } => "wrong-schema",
            WireError::NonFinite { .. } => "non-finite",
            WireError::OutOfRange { .. } => "out-of-range",
        }
    }
}

/// `Ok` if `v` is finite.
pub fn finite(field: &'static str, v: f64) -> Result<(), WireError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(WireError::NonFinite { field })
    }
}

/// Largest magnitude of a stamp (s): wall time since the Unix epoch is about 2e9.
pub const MAX_ABS_STAMP: f64 = 1e12;

/// Largest magnitude of any other number of a message (metres, m/s, radians): a
/// lab is tens of metres across, so anything past this is garbage, not a place.
pub const MAX_ABS_VALUE: f64 = 1e6;

/// `Ok` if `v` is finite and `|v| <= max`.
pub fn bounded(field: &'static str, v: f64, max: f64) -> Result<(), WireError> {
    finite(field, v)?;
    if v.abs() <= max {
        Ok(())
    } else {
        Err(WireError::OutOfRange { field, value: v })
    }
}

/// Encodes a message as JSON.
pub fn encode<M: Message>(m: &M) -> Vec<u8> {
    // Serialising plain structs of numbers and strings cannot fail; a non-finite
    // number becomes `null`, which decode refuses.
    serde_json::to_vec(m).unwrap_or_default()
}

/// A payload's own top-level `schema`, where it has one: another version than
/// [`SCHEMA`] is [`WireError::WrongSchema`], a schema that is not a number is
/// malformed.
fn schema_of(bytes: &[u8], kind: &'static str) -> Result<(), WireError> {
    #[derive(serde::Deserialize)]
    struct Version {
        schema: Option<serde_json::Value>,
    }
    let Ok(Version { schema: Some(v) }) = serde_json::from_slice::<Version>(bytes) else {
        return Ok(());
    };
    match v.as_u64() {
        Some(s) if s == u64::from(SCHEMA) => Ok(()),
        Some(s) => Err(WireError::WrongSchema {
            found: s.min(u64::from(u32::MAX)) as u32,
            expected: SCHEMA,
        }),
        None => Err(WireError::Malformed {
            kind,
            message: format!("schema is {v}, not a number"),
        }),
    }
}

/// Decodes and checks a message: size, JSON shape, schema version, finite numbers.
pub fn decode<M: Message>(bytes: &[u8]) -> Result<M, WireError> {
    if bytes.len() > MAX_JSON_BYTES {
        return Err(WireError::TooLarge {
            len: bytes.len(),
            max: MAX_JSON_BYTES,
        });
    }
    // One parse when the message is well formed (the common case: a batch of a
    // hundred poses costs its parse once, not twice); only a payload that does not
    // parse is read again for its version, so that another version is named as
    // such, not as a shape error.
    let m: M = match serde_json::from_slice(bytes) {
        Ok(m) => m,
        Err(e) => {
            schema_of(bytes, M::KIND)?;
            return Err(WireError::Malformed {
                kind: M::KIND,
                message: e.to_string(),
            });
        }
    };
    if m.schema() != SCHEMA {
        return Err(WireError::WrongSchema {
            found: m.schema(),
            expected: SCHEMA,
        });
    }
    m.check()?;
    Ok(m)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::*;

    fn pose() -> RobotPose {
        RobotPose {
            schema: SCHEMA,
            stamp: 1.5,
            id: 3,
            x: 1.0,
            y: 2.0,
            theta: 0.1,
            vx: 0.1,
            vy: 0.0,
            quality: 1.0,
        }
    }

    #[test]
    fn a_pose_round_trips() {
        let p = pose();
        let back: RobotPose = decode(&encode(&p)).expect("decodes");
        assert_eq!(back, p);
    }

    #[test]
    fn bad_payloads_are_refused_with_their_cause() {
        assert_eq!(decode::<RobotPose>(b"{").unwrap_err().cause(), "malformed");
        assert_eq!(
            decode::<RobotPose>(br#"{"schema": 1, "stamp": "x"}"#)
                .unwrap_err()
                .cause(),
            "malformed"
        );
        let mut v = serde_json::to_value(pose()).expect("json");
        v["schema"] = 2.into();
        assert_eq!(
            decode::<RobotPose>(v.to_string().as_bytes())
                .unwrap_err()
                .cause(),
            "wrong-schema"
        );
        let nan = encode(&RobotPose {
            x: f64::NAN,
            ..pose()
        });
        assert!(decode::<RobotPose>(&nan).is_err());
        let huge =
            br#"{"schema":1,"stamp":1,"id":1,"x":1e999,"y":0,"theta":0,"vx":0,"vy":0,"quality":1}"#;
        assert!(decode::<RobotPose>(huge).is_err());
        let q = encode(&RobotPose {
            quality: 2.0,
            ..pose()
        });
        assert_eq!(decode::<RobotPose>(&q).unwrap_err().cause(), "out-of-range");
        let far = encode(&RobotPose { x: 1e300, ..pose() });
        let e = decode::<RobotPose>(&far).unwrap_err();
        assert_eq!(e.cause(), "out-of-range");
        // The drop's log line shows the number short, not in its 301 digits.
        assert_eq!(e.to_string(), "field `x` = 1e300 is out of range");
        // Wall-time stamps (real robots) are in range; a command's `answers` too.
        let wall = StepCmd {
            schema: SCHEMA,
            stamp: 1.8e9,
            id: 1,
            step_x: 0.05,
            step_y: 0.0,
            step_theta: 0.0,
            period: 0.5,
            answers: 1.8e9,
        };
        assert_eq!(decode::<StepCmd>(&encode(&wall)), Ok(wall));
        let big = vec![b' '; MAX_JSON_BYTES + 1];
        assert_eq!(decode::<RobotPose>(&big).unwrap_err().cause(), "too-large");
        assert_eq!(
            decode::<RobotPose>(br#"{"schema": "1"}"#)
                .unwrap_err()
                .cause(),
            "malformed"
        );
    }

    #[test]
    fn another_version_is_named_as_such_whatever_its_shape() {
        // Parses as this version's shape: the one parse finds the version.
        let mut v = serde_json::to_value(pose()).expect("json");
        v["schema"] = 7.into();
        let e = decode::<RobotPose>(v.to_string().as_bytes()).unwrap_err();
        assert_eq!(
            e,
            WireError::WrongSchema {
                found: 7,
                expected: SCHEMA
            }
        );
        // A shape of its own (a field renamed, a version too large for u32): read
        // again for its version only.
        for (payload, found) in [
            (r#"{"schema": 2, "stamp": 1.0, "where": [1, 2]}"#, 2),
            (r#"{"schema": 99999999999, "stamp": 1.0}"#, u32::MAX),
        ] {
            assert_eq!(
                decode::<RobotPose>(payload.as_bytes()).unwrap_err(),
                WireError::WrongSchema {
                    found,
                    expected: SCHEMA
                },
                "{payload}"
            );
        }
        // This version with a bad shape stays malformed.
        assert_eq!(
            decode::<RobotPose>(br#"{"schema": 1, "where": [1, 2]}"#)
                .unwrap_err()
                .cause(),
            "malformed"
        );
    }
}
