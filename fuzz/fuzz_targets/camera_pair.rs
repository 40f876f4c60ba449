//! Two or four arbitrary depth images and camera poses (finite; any size and orientation)
//! through the check of a further camera against the first (`pipeline::camera_pair`) and its
//! gate: views 0 and 1 are the two cameras at one configuration (their poses the results),
//! views 2 and 3 (where the bytes hold them) the two cameras at a second configuration. A
//! check with finite shares and a verdict, or none, never a panic. The input's layout is the
//! eye_in_hand target's, so its seeds serve here too.
#![no_main]

#[path = "views.rs"]
mod views;

use hydra::pipeline::camera_pair::check;
use hydra::pipeline::DecodedFrame;
use hydra::session::gates::Gates;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((k, parsed)) = views::views(data, |_| 4).or_else(|| views::views(data, |_| 2)) else {
        return;
    };
    let frames: Vec<(DecodedFrame, nalgebra::Isometry3<f64>)> = parsed
        .into_iter()
        .map(|(depth, pose)| {
            (
                DecodedFrame {
                    depth,
                    intrinsics: k.clone(),
                    mask: None,
                },
                pose,
            )
        })
        .collect();
    let pairs: Vec<(&DecodedFrame, &DecodedFrame)> =
        frames.chunks_exact(2).map(|v| (&v[0].0, &v[1].0)).collect();
    if let Some(p) = check(&pairs, &frames[0].1, &frames[1].1) {
        assert!(p.configurations >= 1 && p.configurations <= pairs.len());
        assert!((0.0..=1.0).contains(&p.overlap), "overlap {}", p.overlap);
        assert!(p.sigma_mm.is_finite() && p.conditioning.is_finite());
        let _ = Gates::default().check_pair(&p);
        let _ = p.summary();
    }
});
