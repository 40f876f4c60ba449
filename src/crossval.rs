//! `hydra crossval`: Monte Carlo cross-validation on a recording (paper Sec. III-A, without
//! ground truth): calibrate on random subsets of the configurations and compare each result
//! with the all-configuration estimate, and the spread with the reported standard deviations.

use std::path::Path;
use std::time::Instant;

use nalgebra::Isometry3;
use serde::Serialize;

use crate::config::input::RobotConfig;
use crate::error::HydraError;
use crate::pipeline::{
    load_robot, masked_configurations, read_recording, select, InputError, Settings,
};
use crate::register::{register_with, Configuration, Priors, Registration};
use crate::rng::{stream, Rng};

#[derive(Clone, Debug, Serialize)]
pub struct SubsetResult {
    pub configurations: Vec<usize>,
    /// Translation minus the full-set translation, base frame (mm).
    pub translation_error_mm: [f64; 3],
    /// Rotation relative to the full-set rotation, as a rotation vector in the base frame (deg).
    pub rotation_error_deg: [f64; 3],
    pub translation_error_norm_mm: f64,
    pub rotation_error_norm_deg: f64,
    pub stddev_mm: [f64; 3],
    pub stddev_deg: [f64; 3],
    pub solve_seconds: f64,
    pub converged: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct CrossvalReport {
    pub full_translation_m: [f64; 3],
    pub subsets: Vec<SubsetResult>,
    /// RMS over subsets of the error per axis (mm, deg) ...
    pub observed_rms_mm: [f64; 3],
    pub observed_rms_deg: [f64; 3],
    /// ... and the RMS of the reported standard deviations per axis.
    pub reported_rms_mm: [f64; 3],
    pub reported_rms_deg: [f64; 3],
}

fn errors(full: &Isometry3<f64>, sub: &Isometry3<f64>) -> ([f64; 3], [f64; 3]) {
    let dt = (sub.translation.vector - full.translation.vector) * 1e3;
    let dr = (sub.rotation * full.rotation.inverse()).scaled_axis();
    (
        [dt.x, dt.y, dt.z],
        [dr.x.to_degrees(), dr.y.to_degrees(), dr.z.to_degrees()],
    )
}

fn std3(reg: &Registration) -> ([f64; 3], [f64; 3]) {
    let s = |i: usize| reg.covariance[(i, i)].max(0.0).sqrt();
    (
        [s(3) * 1e3, s(4) * 1e3, s(5) * 1e3],
        [s(0).to_degrees(), s(1).to_degrees(), s(2).to_degrees()],
    )
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0), |(s, n), x| (s + x * x, n + 1));
    (s / n.max(1) as f64).sqrt()
}

/// The priors of a calibration that loads what `learnt` determined: its joint offsets and
/// depth scale fixed at their estimates, nothing estimated but the pose.
fn stored(priors: &Priors, learnt: &Registration) -> Priors {
    let mean = learnt
        .extension
        .as_ref()
        .map_or_else(|| priors.mean.clone(), |f| f.values.clone());
    Priors {
        joints: vec![0.0; priors.joints.len()],
        depth_scale: 0.0,
        mean,
    }
}

/// Every subset of `size` out of `0..n`, in lexicographic order.
fn combinations(n: usize, size: usize) -> Vec<Vec<usize>> {
    let mut out = Vec::new();
    let mut c: Vec<usize> = (0..size).collect();
    if size > n {
        return out;
    }
    loop {
        out.push(c.clone());
        let Some(i) = (0..size).rev().find(|&i| c[i] < n - size + i) else {
            return out;
        };
        c[i] += 1;
        for j in i + 1..size {
            c[j] = c[j - 1] + 1;
        }
    }
}

/// Distinct random subsets of `size` out of `n` (all of them if fewer exist than asked).
fn random_subsets(n: usize, size: usize, count: usize, rng: &mut Rng) -> Vec<Vec<usize>> {
    let mut out: Vec<Vec<usize>> = Vec::new();
    let mut tries = 0;
    while out.len() < count && tries < count * 1000 {
        tries += 1;
        let s = rng.subset(n, size);
        if !out.contains(&s) {
            out.push(s);
        }
    }
    out
}

/// Which subsets calibrate, and how.
#[derive(Clone, Copy, Debug)]
pub enum Protocol {
    /// `subsets` random subsets of `size` configurations, each calibrated with `[model]`.
    Random { subsets: usize, size: usize },
    /// Every split into `size` test configurations and the rest: the rest calibrate with
    /// `[model]` and the joint offsets (and depth scale) they determine are stored; the test
    /// configurations then calibrate with those fixed, estimating only the pose.
    Learn { size: usize },
}

/// Cross-validates on the recording at `path`: every subset against the all-configuration
/// estimate (both with `[model]`).
pub fn crossval(
    robot: &RobotConfig,
    settings: &Settings,
    path: &Path,
    protocol: Protocol,
    seed: u64,
) -> Result<CrossvalReport, HydraError> {
    let size = match protocol {
        Protocol::Random { size, .. } | Protocol::Learn { size } => size,
    };
    let model = load_robot(robot)?;
    let rec = read_recording(settings, path, &model.robot)?;
    let caps = select(&rec, None)?;
    if size < 3 || size > caps.len() {
        return Err(InputError::SubsetSize {
            size,
            count: caps.len(),
        }
        .into());
    }
    let configs = masked_configurations(
        &model,
        &caps,
        settings.observe,
        &settings.camera.joint_states,
        &rec.source,
        seed,
    )?;
    let params = settings.registration;
    let priors = settings
        .model
        .priors(&model.robot)
        .map_err(InputError::Model)?;
    let all: Vec<&Configuration> = configs.iter().collect();
    let rng = || Rng::stream(seed, stream::REGISTER);
    let full = register_with(&all, params, &priors, &mut rng())?;
    let splits = match protocol {
        Protocol::Random { subsets, size } => random_subsets(
            caps.len(),
            size,
            subsets,
            &mut Rng::stream(seed, stream::SUBSETS),
        ),
        Protocol::Learn { size } => combinations(caps.len(), size),
    };
    let mut out = Vec::new();
    for s in splits {
        let refs: Vec<&Configuration> = s.iter().map(|&i| &configs[i]).collect();
        let t = Instant::now();
        let reg = match protocol {
            Protocol::Random { .. } => register_with(&refs, params, &priors, &mut rng())?,
            Protocol::Learn { .. } => {
                let rest: Vec<&Configuration> = (0..configs.len())
                    .filter(|i| !s.contains(i))
                    .map(|i| &configs[i])
                    .collect();
                let learnt = register_with(&rest, params, &priors, &mut rng())?;
                register_with(&refs, params, &stored(&priors, &learnt), &mut rng())?
            }
        };
        let solve_seconds = t.elapsed().as_secs_f64();
        let (te, re) = errors(&full.transform, &reg.transform);
        let (stddev_mm, stddev_deg) = std3(&reg);
        out.push(SubsetResult {
            configurations: s.iter().map(|&i| caps[i].index).collect(),
            translation_error_norm_mm: te.iter().map(|x| x * x).sum::<f64>().sqrt(),
            rotation_error_norm_deg: re.iter().map(|x| x * x).sum::<f64>().sqrt(),
            translation_error_mm: te,
            rotation_error_deg: re,
            stddev_mm,
            stddev_deg,
            solve_seconds,
            converged: reg.converged,
        });
    }
    let axis = |f: &dyn Fn(&SubsetResult) -> [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|k| rms(out.iter().map(|r| f(r)[k])))
    };
    Ok(CrossvalReport {
        full_translation_m: [
            full.transform.translation.x,
            full.transform.translation.y,
            full.transform.translation.z,
        ],
        observed_rms_mm: axis(&|r| r.translation_error_mm),
        observed_rms_deg: axis(&|r| r.rotation_error_deg),
        reported_rms_mm: axis(&|r| r.stddev_mm),
        reported_rms_deg: axis(&|r| r.stddev_deg),
        subsets: out,
    })
}

impl CrossvalReport {
    pub fn table(&self) -> String {
        let mut s = String::from("subset            |dt| mm  |dr| deg   stddev mm (x y z)      stddev deg (x y z)   solve ms\n");
        for r in &self.subsets {
            s += &format!(
                "{:<16} {:>8.2} {:>8.3}   {:>5.2} {:>5.2} {:>5.2}      {:>6.3} {:>6.3} {:>6.3}   {:>7.1}{}\n",
                format!("{:?}", r.configurations),
                r.translation_error_norm_mm,
                r.rotation_error_norm_deg,
                r.stddev_mm[0],
                r.stddev_mm[1],
                r.stddev_mm[2],
                r.stddev_deg[0],
                r.stddev_deg[1],
                r.stddev_deg[2],
                r.solve_seconds * 1e3,
                if r.converged { "" } else { "  (not converged)" }
            );
        }
        let n = self.subsets.len();
        let max_t = self
            .subsets
            .iter()
            .map(|r| r.translation_error_norm_mm)
            .fold(0.0, f64::max);
        let max_r = self
            .subsets
            .iter()
            .map(|r| r.rotation_error_norm_deg)
            .fold(0.0, f64::max);
        let within = self
            .subsets
            .iter()
            .filter(|r| r.translation_error_norm_mm <= 5.0 && r.rotation_error_norm_deg <= 0.3)
            .count();
        s += &format!("max |dt| {max_t:.2} mm, max |dr| {max_r:.3} deg; within 5 mm and 0.3 deg of the full set: {within}/{n}\n");
        let f3 = |v: [f64; 3]| format!("{:.2} {:.2} {:.2}", v[0], v[1], v[2]);
        let g3 = |v: [f64; 3]| format!("{:.3} {:.3} {:.3}", v[0], v[1], v[2]);
        s += &format!(
            "observed rms error per axis: {} mm, {} deg\n",
            f3(self.observed_rms_mm),
            g3(self.observed_rms_deg)
        );
        s += &format!(
            "reported rms stddev per axis: {} mm, {} deg\n",
            f3(self.reported_rms_mm),
            g3(self.reported_rms_deg)
        );
        s
    }
}
