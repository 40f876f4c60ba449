//! Arbitrary text as a URDF, and arbitrary bytes as an STL, OBJ or COLLADA mesh: loading
//! returns a robot or an error naming the problem, never panics.
#![no_main]

use std::collections::HashMap;
use std::path::Path;

use hydra::robot::mesh::parse_mesh;
use hydra::robot::Robot;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        if let Ok(r) = Robot::from_urdf_str(text, Path::new("/fuzz/r.urdf"), None, &HashMap::new())
        {
            let q = vec![0.1; r.joints.len()];
            let _ = r.link_poses(&q);
        }
    }
    let Some((&pick, rest)) = data.split_first() else {
        return;
    };
    let name = ["/fuzz/m.stl", "/fuzz/m.obj", "/fuzz/m.dae"][pick as usize % 3];
    let _ = parse_mesh(rest, Path::new(name));
});
