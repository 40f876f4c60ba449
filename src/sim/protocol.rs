//! `[bench]`: the benchmark's protocol: which robots and cameras, how many camera poses and
//! configurations, which subset sizes.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Deserialize;

use crate::bounds;
use crate::sim::cell::MAX_SIM_CONFIGURATIONS;
use crate::sim::sensor::CameraModel;

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BenchRobot {
    pub name: String,
    pub urdf: PathBuf,
    #[serde(default)]
    pub root_link: Option<String>,
    /// The link whose origin is the task-space point (the paper's AprilTag on the flange).
    pub flange_link: String,
    #[serde(default)]
    pub packages: BTreeMap<String, PathBuf>,
}

/// `[bench]`: what the benchmark covers (defaults: the paper's protocol).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BenchConfig {
    pub robots: Vec<BenchRobot>,
    pub cameras: Vec<CameraModel>,
    pub poses: usize,
    pub configurations: usize,
    pub sizes: Vec<usize>,
    pub subsets: usize,
}

impl Default for BenchConfig {
    fn default() -> Self {
        Self {
            robots: Vec::new(),
            cameras: vec![CameraModel::D435, CameraModel::Zed],
            poses: 3,
            configurations: 15,
            sizes: vec![3, 6, 9, 12],
            subsets: 10,
        }
    }
}

/// The most `[bench]` camera poses per robot and camera model, subsets per size, sizes,
/// robots and camera models: each pose renders a session and each subset is a solve, so a larger value draws
/// for hours (`configurations` is bounded as `sim.configurations` is: each is a frame kept).
pub const MAX_BENCH_POSES: usize = 100;
pub const MAX_BENCH_SUBSETS: usize = 1000;
pub const MAX_BENCH_SIZES: usize = 32;
pub const MAX_BENCH_ROBOTS: usize = 32;
pub const MAX_BENCH_CAMERAS: usize = 8;

impl BenchConfig {
    /// Each count within its bound, every size a subset of the configurations: an error
    /// naming the key (`bench.sizes`) otherwise.
    pub fn validate(&self) -> Result<(), String> {
        let count = |k: &str, v, lo, hi| bounds::count(&format!("bench.{k}"), v, lo, hi);
        count("poses", self.poses, 1, MAX_BENCH_POSES)?;
        count(
            "configurations",
            self.configurations,
            1,
            MAX_SIM_CONFIGURATIONS,
        )?;
        count("subsets", self.subsets, 1, MAX_BENCH_SUBSETS)?;
        count("sizes", self.sizes.len(), 1, MAX_BENCH_SIZES)?;
        count("robots", self.robots.len(), 0, MAX_BENCH_ROBOTS)?;
        count("cameras", self.cameras.len(), 1, MAX_BENCH_CAMERAS)?;
        for &n in &self.sizes {
            if n == 0 || n > self.configurations {
                return Err(format!(
                    "`bench.sizes` holds {n}: each size must be within [1, {}] (`bench.configurations`)",
                    self.configurations
                ));
            }
        }
        Ok(())
    }

    /// A quick version for tests: one robot, one camera model, one pose, small images.
    pub fn small(&self) -> Self {
        Self {
            robots: self.robots.iter().take(1).cloned().collect(),
            cameras: vec![CameraModel::D435],
            poses: 1,
            configurations: 6,
            sizes: vec![3],
            subsets: 3,
        }
    }
}
