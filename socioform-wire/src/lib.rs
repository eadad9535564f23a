//! socioform's wire: the key expressions of SPEC §4, the JSON message types, and
//! the one codec. This crate is the only place that knows the wire; field names
//! are the public API. It has no Zenoh and no I/O, so every decoder is fuzzable
//! alone.
//!
//! - [`keys`]: key expressions under a namespace.
//! - [`msg`]: the message types, one per key group, each with `schema` and `stamp`.
//! - [`camera`]: the camera frame of `<ns>/sim/camera`: a small binary-framed JSON
//!   header and the image bytes, [`encode_frame`] and [`decode_frame`] (typed
//!   [`FrameError`]).
//! - [`codec`]: [`encode`] and [`decode`], which rejects what is malformed, of
//!   another schema version, or not finite, with a typed [`WireError`].

pub mod camera;
pub mod codec;
pub mod fuzz;
pub mod keys;
pub mod msg;

pub use camera::{decode_frame, encode_frame, Frame, FrameError, FrameHeader};
pub use codec::{decode, encode, WireError, MAX_JSON_BYTES};
pub use keys::Keys;
pub use msg::*;

/// The schema version of every message of this crate.
pub const SCHEMA: u32 = 1;
