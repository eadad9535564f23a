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

/// serde's message for a value of the wrong type, with Rust's type names said in
/// words: `expected f64` becomes `expected a number`, `expected u32` says which
/// whole numbers are allowed. A user writing a scenario has no reason to know what
/// a `u32` is.
pub fn plain_types(message: &str) -> String {
    const WORDS: [(&str, &str); 12] = [
        ("f64", "a number"),
        ("f32", "a number"),
        ("u8", "a whole number from 0 to 255"),
        ("u16", "a whole number from 0 to 65535"),
        ("u32", "a whole number from 0 to 4294967295"),
        ("u64", "a whole number from 0 to 18446744073709551615"),
        ("usize", "a whole number from 0 to 18446744073709551615"),
        ("i32", "a whole number from -2147483648 to 2147483647"),
        ("i64", "a whole number"),
        ("a sequence", "a list [...]"),
        ("a map", "a table"),
        ("struct", "a table"),
    ];
    let word_end = |s: &str| {
        s.find(|c: char| !(c.is_alphanumeric() || c == '_'))
            .unwrap_or(s.len())
    };
    let mut out = String::with_capacity(message.len());
    let mut rest = message;
    while let Some(at) = rest.find("expected ") {
        let (head, tail) = rest.split_at(at + "expected ".len());
        out.push_str(head);
        rest = tail;
        for (rust, words) in WORDS {
            let ends_word = rest
                .strip_prefix(rust)
                .is_some_and(|after| word_end(after) == 0);
            if ends_word {
                out.push_str(words);
                rest = &rest[rust.len()..];
                // serde names a struct by its Rust name: `struct GroupEntry`.
                if rust == "struct" {
                    if let Some(name) = rest.strip_prefix(' ') {
                        rest = &name[word_end(name)..];
                    }
                }
                break;
            }
        }
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::{plain_types, shown};

    #[test]
    fn rust_type_names_in_a_refusal_are_said_in_words() {
        assert_eq!(
            plain_types("invalid type: string \"fast\", expected f64"),
            "invalid type: string \"fast\", expected a number"
        );
        assert_eq!(
            plain_types("invalid value: integer `-1`, expected u32"),
            "invalid value: integer `-1`, expected a whole number from 0 to 4294967295"
        );
        assert_eq!(
            plain_types("invalid type: integer `3`, expected a sequence"),
            "invalid type: integer `3`, expected a list [...]"
        );
        // Only a whole word after "expected" is a type name.
        assert_eq!(
            plain_types("expected u32s or f64_x, expected one of `a`, `b`"),
            "expected u32s or f64_x, expected one of `a`, `b`"
        );
        assert_eq!(
            plain_types("invalid type: integer `3`, expected struct GroupEntry"),
            "invalid type: integer `3`, expected a table"
        );
        assert_eq!(
            plain_types("missing field `speed`"),
            "missing field `speed`"
        );
    }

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
