//! Arbitrary bytes as the files of a roboreg sample folder: a camera file (YAML of any
//! producer) and a `.npy` array, and as a stored `result.json` of either kind; each a value or
//! an error, never a panic or an allocation beyond what the bytes can hold.
#![no_main]

use drivers::npy::Npy;
use drivers::yaml::camera_info_from_yaml;
use hydra::report::eye_in_hand::EyeInHandResult;
use hydra::report::stored::parse;
use hydra::report::CalibrationResult;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = camera_info_from_yaml(text);
    }
    let _ = Npy::parse(data);
    if let Ok(r) = parse::<CalibrationResult>(data, "result.json") {
        let t = r.transform();
        assert!(t.translation.vector.iter().all(|v| v.is_finite()));
        assert!(t.rotation.coords.iter().all(|v| v.is_finite()));
    }
    if let Ok(r) = parse::<EyeInHandResult>(data, "result.json") {
        assert!(r.transform().rotation.coords.iter().all(|v| v.is_finite()));
    }
});
