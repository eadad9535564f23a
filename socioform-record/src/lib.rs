//! `socioform-record`: socioform's recordings, the MCAP files Foxglove and the
//! `mcap` tools open.
//!
//! - [`writer`]: [`RecordingWriter`] writes `recording.mcap`: one channel per key,
//!   topic = the Zenoh key, JSON payloads exactly as on the wire with a JSON Schema
//!   per message type ([`schema`], Foxglove's `jsonschema` encoding), a
//!   `foxglove.SceneUpdate` channel ([`scene`]) and camera frames as Foxglove
//!   images ([`image`]). Chunks close at least every second of wall time, so a file
//!   cut by a crash reads up to its last chunk; `finish` (or drop) writes the summary.
//! - [`reader`]: reads a recording back by a linear scan, finished or cut short.
//! - [`topic`]: which SPEC §4 key group a key belongs to.
//!
//! No Zenoh here: the binaries hand payloads in.

pub mod image;
pub mod reader;
pub mod scene;
pub mod schema;
pub mod topic;
pub mod writer;

pub use reader::{read, RecordedMessage, Recording};
pub use topic::Group;
pub use writer::{RecordingWriter, Tee};

/// The file name of a run's recording in its output directory.
pub const FILE_NAME: &str = "recording.mcap";

/// The topic of the scene channel (recorded and served, never on Zenoh).
pub fn scene_topic(namespace: &str) -> String {
    format!("{namespace}/scene")
}

/// Nanoseconds of a stamp in seconds; negative or non-finite stamps give 0.
pub fn stamp_ns(stamp: f64) -> u64 {
    if stamp.is_finite() && stamp > 0.0 {
        (stamp * 1e9).round().min(u64::MAX as f64) as u64
    } else {
        0
    }
}

/// Why a recording could not be written or read.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    // The causes are in the messages, not sources: `{:#}` would say them twice.
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    #[error("{0}: {1}")]
    Mcap(String, mcap::McapError),
    #[error("{0}: not an MCAP recording (it does not begin with MCAP's magic bytes)")]
    NotMcap(String),
    #[error("the recording is already finished")]
    Finished,
    #[error("a {width}×{height} mono8 image needs {} bytes, got {len}", u64::from(*width) * u64::from(*height))]
    BadImage { width: u32, height: u32, len: usize },
}
