//! Correspondences (eq. 1's C): each (strided) observed point, moved by the estimate, to its
//! nearest model point of the same configuration within a radius, through the KD-tree.

use nalgebra::Isometry3;
use rayon::prelude::*;

use crate::register::configuration::Configuration;
use crate::register::kdtree::{keep_tracks, Track};
use crate::register::objective::Match;

/// Matches of every configuration. `hints` keeps each point's last match (`Track`: kept
/// without a search while the point stays near it, a warm start of the search otherwise; a
/// point without one starts from the match of the point before it, its neighbour in the
/// image); `stride[c]` takes every k-th observed point of configuration c; observed points
/// are scaled by `scale` (the extended model's depth scale, 1 otherwise) before `theta` moves
/// them.
pub fn correspondences(
    configs: &[&Configuration],
    theta: &Isometry3<f64>,
    scale: f64,
    dmax: f64,
    stride: &[usize],
    hints: &mut [Vec<Track>],
) -> Vec<Vec<Match>> {
    configs
        .par_iter()
        .zip(hints.par_iter_mut())
        .enumerate()
        .map(|(ci, (c, hint))| {
            keep_tracks(hint, c.observed.len());
            let mut out = Vec::with_capacity(c.observed.len() / stride[ci] + 1);
            let mut last = None;
            for (k, o) in c.observed.iter().enumerate().step_by(stride[ci]) {
                let q = theta * nalgebra::Point3::from(o.coords * scale);
                if let (false, Some(j)) = (hint[k].is_kept(), last) {
                    hint[k] = Track::guess(j);
                }
                let Some((j, _)) = c.tree.nearest_within_tracked(&q, dmax, &mut hint[k]) else {
                    continue;
                };
                last = Some(j);
                out.push(Match {
                    o: *o,
                    m: c.model_points[j],
                    n: c.model_normals[j],
                    cluster: (ci as u32) << 16 | c.model_link[j],
                });
            }
            out
        })
        .collect()
}

/// Strides that leave about `max_points` observed points per configuration (all: 1).
pub fn strides(configs: &[&Configuration], max_points: Option<usize>) -> Vec<usize> {
    configs
        .iter()
        .map(|c| max_points.map_or(1, |m| c.observed.len().div_ceil(m.max(1)).max(1)))
        .collect()
}
