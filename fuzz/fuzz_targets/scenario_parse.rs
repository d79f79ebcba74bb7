//! Fuzz target: arbitrary bytes, as UTF-8 when valid, through the scenario loader
//! (`Scenario::from_toml`, no observation reader, so no file is read). Any input
//! must give `Ok` or `Err`, never a panic.
#![no_main]

use cito_model::{LoadOptions, Scenario};
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = Scenario::from_toml(
            text,
            Path::new("/nonexistent/fuzz.toml"),
            &LoadOptions::default(),
        );
    }
});
