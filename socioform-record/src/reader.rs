//! Reading a recording back, whole or cut short: a linear scan from the start
//! that needs no summary or footer and stops at the first record that does not
//! read (a chunk that was being written when the writer died).

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::path::Path;

use crate::RecordError;

/// One recorded message.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedMessage {
    pub topic: String,
    /// The channel's schema name, e.g. `socioform.Truth`.
    pub schema_name: String,
    /// Nanoseconds (the message's stamp).
    pub log_time: u64,
    pub data: Vec<u8>,
}

impl RecordedMessage {
    /// The log time in seconds.
    pub fn t(&self) -> f64 {
        self.log_time as f64 * 1e-9
    }
}

/// A recording as read.
#[derive(Debug, Clone, Default)]
pub struct Recording {
    /// Metadata records by name.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Every message that could be read, in file order.
    pub messages: Vec<RecordedMessage>,
    /// True if the file ends with its summary, footer and magic (it was finished).
    pub complete: bool,
    /// Why the scan stopped early, if it did.
    pub cut: Option<String>,
}

impl Recording {
    /// The `socioform.run` metadata.
    pub fn run(&self) -> Option<&BTreeMap<String, String>> {
        self.metadata.get(crate::writer::RUN_METADATA)
    }

    /// The messages on channels of one schema.
    pub fn of_schema<'a>(
        &'a self,
        name: &'a str,
    ) -> impl Iterator<Item = &'a RecordedMessage> + 'a {
        self.messages.iter().filter(move |m| m.schema_name == name)
    }
}

/// Reads the recording at `path`.
pub fn read(path: &Path) -> Result<Recording, RecordError> {
    let bytes = std::fs::read(path).map_err(|e| RecordError::Io(path.display().to_string(), e))?;
    read_bytes(&bytes).map_err(|e| match e {
        mcap::McapError::BadMagic => RecordError::NotMcap(path.display().to_string()),
        e => RecordError::Mcap(path.display().to_string(), e),
    })
}

/// Reads a recording from its bytes.
///
/// Bytes that do not begin as an MCAP file does (its magic, or as much of it as
/// there are bytes) are refused with `McapError::BadMagic`.
pub fn read_bytes(bytes: &[u8]) -> Result<Recording, mcap::McapError> {
    use mcap::read::Options;
    let head = bytes.len().min(mcap::MAGIC.len());
    if bytes[..head] != mcap::MAGIC[..head] {
        return Err(mcap::McapError::BadMagic);
    }
    let opts = enumset::EnumSet::only(Options::IgnoreEndMagic);
    let mut rec = Recording {
        complete: mcap::read::footer(bytes).is_ok(),
        ..Recording::default()
    };
    for r in mcap::read::LinearReader::new_with_options(bytes, opts)? {
        match r {
            Ok(mcap::records::Record::Metadata(m)) => {
                rec.metadata.insert(m.name, m.metadata);
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    for m in mcap::MessageStream::new_with_options(bytes, opts)? {
        match m {
            Ok(m) => rec.messages.push(RecordedMessage {
                topic: m.channel.topic.clone(),
                schema_name: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                log_time: m.log_time,
                data: match m.data {
                    Cow::Borrowed(b) => b.to_vec(),
                    Cow::Owned(b) => b,
                },
            }),
            Err(e) => {
                rec.cut = Some(e.to_string());
                break;
            }
        }
    }
    Ok(rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_that_is_no_mcap_is_refused_as_such() {
        assert!(matches!(
            read_bytes(br#"{"schema": 1}"#),
            Err(mcap::McapError::BadMagic)
        ));
        let dir = std::env::temp_dir().join(format!("socioform-reader-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("dir");
        let path = dir.join("report.json");
        std::fs::write(&path, "{\"min_robot_distance\": 0.43}\n").expect("write");
        let e = read(&path).expect_err("refused").to_string();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(
            e,
            format!(
                "{}: not an MCAP recording (it does not begin with MCAP's magic bytes)",
                path.display()
            )
        );
    }

    #[test]
    fn a_missing_file_is_named_with_its_cause_once() {
        let e = read(Path::new("/nonexistent/recording.mcap")).expect_err("refused");
        assert_eq!(
            e.to_string(),
            "/nonexistent/recording.mcap: No such file or directory (os error 2)"
        );
        // The cause is in the message; as a source too, a chain of causes (`{:#}`)
        // would say it twice.
        assert!(std::error::Error::source(&e).is_none());
    }
}
