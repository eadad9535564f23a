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
    read_bytes(&bytes).map_err(|e| RecordError::Mcap(path.display().to_string(), e))
}

/// Reads a recording from its bytes.
pub fn read_bytes(bytes: &[u8]) -> Result<Recording, mcap::McapError> {
    use mcap::read::Options;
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
