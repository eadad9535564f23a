//! Camera frames as Foxglove images: `foxglove.CompressedImage` (png or jpeg bytes)
//! and `foxglove.RawImage` (mono8), JSON with the bytes in base64 as Foxglove's
//! JSON encoding expects.

use serde_json::{json, Value};

/// Standard base64 (RFC 4648, with padding).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        out.push(A[(n >> 18) as usize & 63] as char);
        out.push(A[(n >> 12) as usize & 63] as char);
        out.push(if c.len() > 1 {
            A[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        out.push(if c.len() > 2 {
            A[n as usize & 63] as char
        } else {
            '='
        });
    }
    out
}

/// The compressed image formats Foxglove reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    Png,
    Jpeg,
}

impl ImageFormat {
    pub fn name(self) -> &'static str {
        match self {
            ImageFormat::Png => "png",
            ImageFormat::Jpeg => "jpeg",
        }
    }
}

/// A `foxglove.CompressedImage` message.
pub fn compressed_image(stamp: f64, frame_id: &str, format: ImageFormat, data: &[u8]) -> Value {
    json!({
        "timestamp": crate::scene::time(stamp),
        "frame_id": frame_id,
        "data": base64(data),
        "format": format.name(),
    })
}

/// A `foxglove.RawImage` message of 8-bit grey pixels, row after row, `width` per row.
pub fn raw_image_mono8(
    stamp: f64,
    frame_id: &str,
    width: u32,
    height: u32,
    pixels: &[u8],
) -> Value {
    json!({
        "timestamp": crate::scene::time(stamp),
        "frame_id": frame_id,
        "width": width,
        "height": height,
        "encoding": "mono8",
        "step": width,
        "data": base64(pixels),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_follows_rfc4648() {
        // RFC 4648 §10 test vectors.
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(i.as_bytes()), o);
        }
        assert_eq!(base64(&[0xff, 0xfe, 0xfd]), "//79");
    }
}
