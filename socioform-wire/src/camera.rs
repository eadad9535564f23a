//! `<ns>/sim/camera`: one overhead camera frame, a small header and the image.
//!
//! Layout (Zenoh encoding `application/x-socioform-frame`):
//!
//! | bytes | what |
//! |---|---|
//! | 0–3 | the magic `SFCF` |
//! | 4–7 | N, the header's length in bytes, u32 little-endian, at most [`MAX_HEADER_BYTES`] |
//! | 8 … 8+N | the header, JSON: `schema`, `stamp`, `seq`, `frame_id`, `width`, `height`, `encoding`, `step` |
//! | 8+N … | the image: `height` rows of `step` bytes, top row first; exactly `step × height` bytes |
//!
//! `encoding` is `mono8` (one byte per pixel, 0 black, 255 white), the only one so
//! far; `step` ≥ `width` is the length of a row. The header's names are those of
//! Foxglove's `RawImage` so a recorder can copy them across.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::SCHEMA;

/// The first four bytes of every frame.
pub const MAGIC: &[u8; 4] = b"SFCF";
/// The longest header accepted (bytes).
pub const MAX_HEADER_BYTES: usize = 1024;
/// The largest image side accepted (pixels); a receiver bounds a frame's size
/// further by what it expects (vlm-server by its camera model's, `Gate`).
pub const MAX_SIDE: u32 = 8192;
/// The Zenoh encoding of a frame.
pub const FRAME_ENCODING: &str = "application/x-socioform-frame";
/// The one pixel format so far.
pub const MONO8: &str = "mono8";

/// The header of a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameHeader {
    pub schema: u32,
    /// When the frame was exposed (s, the followed clock).
    pub stamp: f64,
    /// Frame counter of the source, +1 per frame.
    pub seq: u64,
    /// The camera's name.
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    pub encoding: String,
    /// Bytes per row.
    pub step: u32,
}

/// A decoded frame; `data` is `step × height` bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub header: FrameHeader,
    pub data: Vec<u8>,
}

/// Why a frame was refused.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum FrameError {
    #[error("frame of {len} bytes is shorter than its {need}-byte start")]
    TooShort { len: usize, need: usize },
    #[error("frame does not start with the magic SFCF")]
    BadMagic,
    #[error("frame header of {len} bytes is over the {max}-byte limit")]
    HeaderTooLarge { len: usize, max: usize },
    #[error("malformed frame header: {0}")]
    Header(String),
    #[error("frame schema version {found}, expected {expected}")]
    WrongSchema { found: u32, expected: u32 },
    #[error("frame field `{field}` = {value} is out of range")]
    OutOfRange { field: &'static str, value: String },
    #[error("frame encoding `{0}` is not supported (expected mono8)")]
    Encoding(String),
    #[error("frame image of {found} bytes, its header says {expected}")]
    Length { expected: usize, found: usize },
}

impl FrameError {
    /// A short name of the cause, for counters.
    pub fn cause(&self) -> &'static str {
        match self {
            FrameError::TooShort { .. } => "too-short",
            FrameError::BadMagic => "bad-magic",
            FrameError::HeaderTooLarge { .. } => "header-too-large",
            FrameError::Header(_) => "malformed-header",
            FrameError::WrongSchema { .. } => "wrong-schema",
            FrameError::OutOfRange { .. } => "out-of-range",
            FrameError::Encoding(_) => "encoding",
            FrameError::Length { .. } => "length",
        }
    }
}

impl Frame {
    /// A mono8 frame of `width × height` pixels (rows packed, `step = width`).
    pub fn mono8(
        stamp: f64,
        seq: u64,
        frame_id: &str,
        width: u32,
        height: u32,
        data: Vec<u8>,
    ) -> Frame {
        Frame {
            header: FrameHeader {
                schema: SCHEMA,
                stamp,
                seq,
                frame_id: frame_id.to_string(),
                width,
                height,
                encoding: MONO8.to_string(),
                step: width,
            },
            data,
        }
    }

    /// The pixel at (x, y) (mono8).
    pub fn pixel(&self, x: u32, y: u32) -> u8 {
        self.data[(y * self.header.step + x) as usize]
    }
}

/// Encodes a frame.
pub fn encode_frame(f: &Frame) -> Vec<u8> {
    // A struct of numbers and strings always serialises.
    let header = serde_json::to_vec(&f.header).unwrap_or_default();
    let mut out = Vec::with_capacity(8 + header.len() + f.data.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&(header.len() as u32).to_le_bytes());
    out.extend_from_slice(&header);
    out.extend_from_slice(&f.data);
    out
}

/// Decodes and checks a frame: magic, header length, header shape, schema, finite
/// stamp, sizes, encoding, and an image of exactly `step × height` bytes.
pub fn decode_frame(bytes: &[u8]) -> Result<Frame, FrameError> {
    let (header, image) = decode_frame_header(bytes)?;
    Ok(Frame {
        header,
        data: bytes[image..].to_vec(),
    })
}

/// Decodes and checks a frame as [`decode_frame`] does, but copies nothing of its
/// image: the header and where the image starts in `bytes`. A receiver refuses a
/// frame by its header (its stamp, its size) before it copies the image.
pub fn decode_frame_header(bytes: &[u8]) -> Result<(FrameHeader, usize), FrameError> {
    if bytes.len() < 8 {
        return Err(FrameError::TooShort {
            len: bytes.len(),
            need: 8,
        });
    }
    if &bytes[..4] != MAGIC {
        return Err(FrameError::BadMagic);
    }
    let n = u32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]) as usize;
    if n > MAX_HEADER_BYTES {
        return Err(FrameError::HeaderTooLarge {
            len: n,
            max: MAX_HEADER_BYTES,
        });
    }
    if bytes.len() < 8 + n {
        return Err(FrameError::TooShort {
            len: bytes.len(),
            need: 8 + n,
        });
    }
    let header: FrameHeader =
        serde_json::from_slice(&bytes[8..8 + n]).map_err(|e| FrameError::Header(e.to_string()))?;
    if header.schema != SCHEMA {
        return Err(FrameError::WrongSchema {
            found: header.schema,
            expected: SCHEMA,
        });
    }
    if !header.stamp.is_finite() {
        return Err(FrameError::OutOfRange {
            field: "stamp",
            value: header.stamp.to_string(),
        });
    }
    for (field, v) in [("width", header.width), ("height", header.height)] {
        if v == 0 || v > MAX_SIDE {
            return Err(FrameError::OutOfRange {
                field,
                value: v.to_string(),
            });
        }
    }
    if header.encoding != MONO8 {
        return Err(FrameError::Encoding(header.encoding));
    }
    if header.step < header.width || header.step > 4 * MAX_SIDE {
        return Err(FrameError::OutOfRange {
            field: "step",
            value: header.step.to_string(),
        });
    }
    let expected = header.step as usize * header.height as usize;
    let data = &bytes[8 + n..];
    if data.len() != expected {
        return Err(FrameError::Length {
            expected,
            found: data.len(),
        });
    }
    Ok((header, 8 + n))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame() -> Frame {
        Frame::mono8(1.5, 7, "overhead", 4, 3, (0..12).collect())
    }

    #[test]
    fn a_frame_round_trips() {
        let f = frame();
        let back = decode_frame(&encode_frame(&f)).expect("decodes");
        assert_eq!(back, f);
        assert_eq!(back.pixel(1, 2), 9);
        let bytes = encode_frame(&f);
        let (header, image) = decode_frame_header(&bytes).expect("decodes");
        assert_eq!(header, f.header);
        assert_eq!(&bytes[image..], &f.data[..]);
    }

    #[test]
    fn every_truncation_is_refused() {
        let bytes = encode_frame(&frame());
        for len in 0..bytes.len() {
            assert!(decode_frame(&bytes[..len]).is_err(), "{len} bytes accepted");
        }
        let mut longer = bytes.clone();
        longer.push(0);
        assert_eq!(decode_frame(&longer).unwrap_err().cause(), "length");
    }

    #[test]
    fn bad_frames_are_refused_with_their_cause() {
        let cause = |f: &Frame| decode_frame(&encode_frame(f)).unwrap_err().cause();
        let mut f = frame();
        f.header.schema = 2;
        assert_eq!(cause(&f), "wrong-schema");
        let mut f = frame();
        f.header.stamp = f64::NAN;
        // NaN serialises as null, which is not a number.
        assert_eq!(cause(&f), "malformed-header");
        let mut f = frame();
        f.header.width = 0;
        assert_eq!(cause(&f), "out-of-range");
        let mut f = frame();
        f.header.encoding = "rgb8".into();
        assert_eq!(cause(&f), "encoding");
        let mut f = frame();
        f.header.step = 3;
        assert_eq!(cause(&f), "out-of-range");
        let mut f = frame();
        f.header.height = 4;
        assert_eq!(cause(&f), "length");
        let mut bytes = encode_frame(&frame());
        bytes[0] = b'X';
        assert_eq!(decode_frame(&bytes).unwrap_err().cause(), "bad-magic");
        let mut bytes = encode_frame(&frame());
        bytes[4..8].copy_from_slice(&100_000u32.to_le_bytes());
        assert_eq!(
            decode_frame(&bytes).unwrap_err().cause(),
            "header-too-large"
        );
        let mut bytes = encode_frame(&frame());
        bytes[10] = b'!';
        assert_eq!(
            decode_frame(&bytes).unwrap_err().cause(),
            "malformed-header"
        );
        let huge = br#"{"schema":1,"stamp":1e999,"seq":0,"frame_id":"a","width":1,"height":1,"encoding":"mono8","step":1}"#;
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&(huge.len() as u32).to_le_bytes());
        bytes.extend_from_slice(huge);
        bytes.push(0);
        assert!(decode_frame(&bytes).is_err());
    }
}
