//! Arbitrary text as a config file: a config or an error naming the key, never a panic.
#![no_main]

use std::path::Path;

use hydra::config::Config;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = Config::from_str(text, Path::new("/fuzz/c.toml"));
    }
});
