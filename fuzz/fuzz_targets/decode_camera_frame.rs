#![no_main]
//! Any bytes through the decoder of `decode_camera_frame`: no panic, and what is accepted is valid
//! and round-trips (socioform_wire::fuzz::check_target).

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    socioform_wire::fuzz::check_target("decode_camera_frame", data);
});
