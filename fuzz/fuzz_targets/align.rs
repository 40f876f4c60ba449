//! Arbitrary intrinsics, extrinsics and depth (NaN, infinities, zero or huge focal lengths,
//! sizes that do not match) through the pixel-centre alignment of RealSense depth onto colour:
//! a colour-sized image or an error, never a panic or an index out of bounds.
#![no_main]

use drivers::realsense::convert::{align_depth_centres, Pinhole};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    const FLOATS: usize = 20;
    if data.len() < 5 + 4 * FLOATS {
        return;
    }
    let f = |i: usize| f32::from_le_bytes(data[5 + 4 * i..9 + 4 * i].try_into().unwrap());
    let pinhole = |size: (u8, u8), at: usize| Pinhole {
        width: size.0 as usize % 48,
        height: size.1 as usize % 48,
        fx: f(at) as f64,
        fy: f(at + 1) as f64,
        ppx: f(at + 2) as f64,
        ppy: f(at + 3) as f64,
    };
    let depth = pinhole((data[0], data[1]), 0);
    let color = pinhole((data[2], data[3]), 4);
    let rotation: [f32; 9] = std::array::from_fn(|i| f(8 + i));
    let translation = [f(17), f(18), f(19)];
    let rest = &data[5 + 4 * FLOATS..];
    let mut z: Vec<u16> = rest
        .chunks_exact(2)
        .map(|b| u16::from_le_bytes([b[0], b[1]]))
        .collect();
    // Half the inputs with exactly the depth image's size, the others as they come.
    if data[4] & 1 == 1 {
        z.resize(depth.width * depth.height, 1000);
    }
    if let Ok(out) = align_depth_centres(&z, &depth, rotation, translation, &color) {
        assert_eq!(out.len(), color.width * color.height);
    }
});
