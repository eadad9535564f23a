#![no_main]
//! Any text through the scenario parser: a scenario or a ConfigError, never a panic.

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = socioform_core::scenario::Scenario::from_toml_str(text, "fuzz.toml");
    }
});
