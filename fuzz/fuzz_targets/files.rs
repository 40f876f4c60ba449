//! Arbitrary bytes as the files of a roboreg sample folder: a camera file (YAML of any
//! producer) and a `.npy` array, each a value or an error, never a panic or an allocation
//! beyond what the bytes can hold.
#![no_main]

use drivers::npy::Npy;
use drivers::yaml::camera_info_from_yaml;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = camera_info_from_yaml(text);
    }
    let _ = Npy::parse(data);
});
