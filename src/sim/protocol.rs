//! `[bench]`: the benchmark's protocol: which robots and cameras, how many camera poses and
//! configurations, which subset sizes.

use std::collections::BTreeMap;
use std::path::PathBuf;

use serde::Deserialize;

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

impl BenchConfig {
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
