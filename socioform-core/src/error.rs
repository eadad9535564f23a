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
/// a `u32` is. Only the word `expected` outside quotes counts: what the user wrote
/// (serde quotes it, `"…"` or `` `…` ``) is left as it is.
pub fn plain_types(message: &str) -> String {
    const WORDS: [(&str, &str); 12] = [
        ("f64", "a number"),
        ("f32", "a number"),
        ("u8", "a whole number from 0 to 255"),
        ("u16", "a whole number from 0 to 65535"),
        ("u32", "a whole number from 0 to 4294967295"),
        ("u64", "a whole number, 0 or more"),
        ("usize", "a whole number, 0 or more"),
        ("i32", "a whole number from -2147483648 to 2147483647"),
        ("i64", "a whole number"),
        ("a sequence", "a list [...]"),
        ("a map", "a table"),
        ("struct", "a table"),
    ];
    const EXPECTED: &str = "expected ";
    let is_word = |c: char| c.is_alphanumeric() || c == '_';
    let word_end = |s: &str| s.find(|c: char| !is_word(c)).unwrap_or(s.len());
    let mut out = String::with_capacity(message.len());
    let mut quote: Option<char> = None;
    let mut before: Option<char> = None;
    let mut i = 0;
    while i < message.len() {
        let rest = &message[i..];
        let c = rest.chars().next().unwrap_or(' ');
        if let Some(q) = quote {
            if c == q {
                quote = None;
            }
        } else if c == '"' || c == '`' {
            quote = Some(c);
        } else if rest.starts_with(EXPECTED) && !before.is_some_and(is_word) {
            let after = &rest[EXPECTED.len()..];
            let found = WORDS.iter().find(|(rust, _)| {
                after
                    .strip_prefix(rust)
                    .is_some_and(|tail| word_end(tail) == 0)
            });
            if let Some((rust, words)) = found {
                out.push_str(EXPECTED);
                out.push_str(words);
                let mut tail = &after[rust.len()..];
                // serde names a struct by its Rust name: `struct GroupEntry`.
                if *rust == "struct" {
                    if let Some(name) = tail.strip_prefix(' ') {
                        tail = &name[word_end(name)..];
                    }
                }
                i = message.len() - tail.len();
                before = words.chars().last();
                continue;
            }
        }
        out.push(c);
        before = Some(c);
        i += c.len_utf8();
    }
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
        // Only a whole word after "expected" is a type name, only a whole word
        // "expected" counts, and nothing inside the user's own quoted text.
        assert_eq!(
            plain_types("expected u32s or f64_x, expected one of `a`, `b`"),
            "expected u32s or f64_x, expected one of `a`, `b`"
        );
        assert_eq!(plain_types("unexpected f64"), "unexpected f64");
        assert_eq!(
            plain_types("invalid type: string \"expected u8 é\", expected f64"),
            "invalid type: string \"expected u8 é\", expected a number"
        );
        assert_eq!(
            plain_types("unknown field `expected f64`, expected one of `a`"),
            "unknown field `expected f64`, expected one of `a`"
        );
        assert_eq!(
            plain_types("expected u64, expected usize"),
            "expected a whole number, 0 or more, expected a whole number, 0 or more"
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
