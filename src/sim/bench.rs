//! `hydra bench`: the paper's Monte Carlo cross-validation (Sec. III-A) on simulated cells,
//! where the truth is known. Per robot, camera model and camera pose: a session of random
//! configurations; calibrations on random subsets of N of them; errors against the truth, the
//! quasi task-space error of the flange point re-projected into the held-out views, success
//! (within 10 mm and 1 degree), and whether the reported stddev covers the error.

use std::time::Instant;

use nalgebra::{Isometry3, Matrix6, Point3};
use serde::Serialize;

use crate::error::HydraError;
use crate::pipeline::{masked_configurations, Settings};
use crate::register::{register_with, Configuration, Registration};
use crate::rng::{stream, Rng};
use crate::robot::{link_meshes, Robot, RobotModel};
use crate::segment::{SegmentConfig, SegmentMethod};
use crate::sim::cell::{Cell, SimConfig};
use crate::sim::protocol::{BenchConfig, BenchRobot};
use crate::sim::sensor::{CameraModel, Sensor};

/// Success as in the paper's protocol, stated in the output.
pub const SUCCESS_MM: f64 = 10.0;
pub const SUCCESS_DEG: f64 = 1.0;

#[derive(Clone, Debug, Serialize)]
pub struct Run {
    pub robot: String,
    pub camera: CameraModel,
    pub pose: usize,
    pub n: usize,
    pub configurations: Vec<usize>,
    pub translation_error_mm: f64,
    pub rotation_error_deg: f64,
    /// Mean over held-out views of the flange point's re-projection error (px) ...
    pub task_error_px: f64,
    /// ... and of the same at the flange's depth (mm).
    pub task_error_mm: f64,
    pub success: bool,
    /// Every axis of the error within 3 reported stddev.
    pub covered: bool,
    /// With `[model]` estimating joint offsets: every estimated offset within 3 posterior
    /// stddev of the truth (the negated simulated encoder offset).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub offsets_covered: Option<bool>,
    /// Largest error of an estimated joint offset (deg).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub offset_error_deg: Option<f64>,
    /// With `[model]` estimating the depth scale: estimate minus truth (relative).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub depth_scale_error: Option<f64>,
    /// When joints at the root were considered (kept at their prior mean, not estimated): the
    /// error (mm) against the camera pose the data determine, the truth moved as those joints'
    /// true offsets move the links (`determinable_truth`). What is left is the model's error;
    /// the rest of `translation_error_mm` is the prior's.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub determinable_error_mm: Option<f64>,
    pub solve_seconds: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub robot: String,
    pub camera: CameraModel,
    pub n: usize,
    pub runs: usize,
    pub success_rate: f64,
    pub median_translation_mm: f64,
    pub median_rotation_deg: f64,
    pub median_task_mm: f64,
    pub median_task_px: f64,
    pub covered_rate: f64,
    /// Share of runs whose estimated joint offsets all lie within 3 posterior stddev of the
    /// truth (when offsets are estimated).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub offsets_covered_rate: Option<f64>,
    /// Median of `Run::determinable_error_mm` over the runs that have it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub median_determinable_mm: Option<f64>,
    pub median_solve_ms: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    pub success_criterion: String,
    pub runs: Vec<Run>,
    pub summary: Vec<Summary>,
    pub render_ms_per_frame: f64,
    pub total_seconds: f64,
}

/// How the extended parameters of one run compare with the cell's truth.
struct ModelErrors {
    offsets_covered: Option<bool>,
    offset_error_deg: Option<f64>,
    depth_scale_error: Option<f64>,
}

fn model_errors(reg: &Registration, cell: &Cell) -> ModelErrors {
    let none = ModelErrors {
        offsets_covered: None,
        offset_error_deg: None,
        depth_scale_error: None,
    };
    let Some(fit) = &reg.extension else {
        return none;
    };
    let mut covered = None;
    let mut worst: Option<f64> = None;
    for (slot, value) in fit.values.joint_offsets.iter().enumerate() {
        let Some(k) = fit.layout.joint(slot as u32) else {
            continue;
        };
        let truth = -cell.joint_offsets.get(slot).copied().unwrap_or(0.0);
        let e = (value - truth).abs();
        covered = Some(covered.unwrap_or(true) && e <= 3.0 * fit.stddev[k - 6]);
        worst = Some(worst.unwrap_or(0.0).max(e.to_degrees()));
    }
    let depth_scale_error = fit.layout.depth_index().map(|_| {
        let e = match &cell.sensor {
            Sensor::D435(p) => p.depth_scale,
            Sensor::Zed(p) => p.depth_scale,
            Sensor::Ideal => 0.0,
        };
        fit.values.depth_scale - (1.0 / (1.0 + e) - 1.0)
    });
    ModelErrors {
        offsets_covered: covered,
        offset_error_deg: worst,
        depth_scale_error,
    }
}

/// The camera pose the data determine when the joints `considered` (actuated slots) stay at
/// their prior mean of zero: a joint whose parent is the root turns all of its subtree, and
/// its encoder offset e (the reported value minus the true one) moves those links by
/// M = O exp(e) O⁻¹ (O the joint's origin) as a move of the camera by M would; the registration
/// of links that are all in that subtree finds M T_true. `None` when a considered joint is not
/// at the root (its offset is no camera motion) or there is none.
pub(crate) fn determinable_truth(
    robot: &Robot,
    considered: &[u32],
    encoder_offsets: &[f64],
    truth: &Isometry3<f64>,
) -> Option<Isometry3<f64>> {
    if considered.is_empty() {
        return None;
    }
    let actuated: Vec<usize> = (0..robot.joints.len())
        .filter(|&i| robot.joints[i].is_actuated())
        .collect();
    let zero = vec![0.0; robot.joints.len()];
    let before = robot.link_poses(&zero);
    let mut moved = zero.clone();
    let mut children = Vec::new();
    for &slot in considered {
        let &i = actuated.get(slot as usize)?;
        let j = &robot.joints[i];
        if j.parent != robot.root || j.mimic.is_some() {
            return None;
        }
        moved[i] = encoder_offsets.get(slot as usize).copied().unwrap_or(0.0);
        children.push(j.child);
    }
    // One root joint: its motion. Several: they would have to move the camera alike.
    let after = robot.link_poses(&moved);
    let m = after[children[0]] * before[children[0]].inverse();
    children
        .iter()
        .all(|&c| {
            let mc = after[c] * before[c].inverse();
            (mc.translation.vector - m.translation.vector).norm() < 1e-12
                && mc.rotation.angle_to(&m.rotation) < 1e-12
        })
        .then_some(m * truth)
}

/// The slots of the joints a registration considered (kept at their prior mean).
fn considered_slots(reg: &Registration) -> Vec<u32> {
    let Some(fit) = &reg.extension else {
        return Vec::new();
    };
    (0..fit.layout.joint_index.len() as u32)
        .filter(|&s| fit.layout.joint(s).is_some_and(|k| fit.considered[k - 6]))
        .collect()
}

pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// The `p` quantile (0..1) of `v`, interpolated linearly between order statistics (numpy's
/// default); NaN for no values.
pub fn percentile(v: &[f64], p: f64) -> f64 {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| !x.is_nan()).collect();
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let at = p.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (i, f) = (at.floor() as usize, at.fract());
    match v.get(i + 1) {
        Some(next) => v[i] + f * (next - v[i]),
        None => v[i],
    }
}

/// How far `est` is from `truth` (mm, deg: the norms of the translation's difference and of
/// the rotation est·truth⁻¹ as a rotation vector), and whether 3 stddev of `covariance`
/// (rotation rad², then translation m²) cover the error on all six axes.
pub(crate) fn scored(
    est: &Isometry3<f64>,
    truth: &Isometry3<f64>,
    covariance: &Matrix6<f64>,
) -> (f64, f64, bool) {
    let dt = (est.translation.vector - truth.translation.vector) * 1e3;
    let dr = (est.rotation * truth.rotation.inverse()).scaled_axis();
    let sd = |i: usize| covariance[(i, i)].max(0.0).sqrt();
    let covered =
        (0..3).all(|a| dt[a].abs() <= 3.0 * sd(3 + a) * 1e3 && dr[a].abs() <= 3.0 * sd(a));
    (dt.norm(), dr.norm().to_degrees(), covered)
}

/// What the protocol's table says of cells the simulator could make no session of
/// (robot, camera, the cell's index, why); `cell` names the index (a camera pose, a mount).
pub(crate) fn skipped_lines(
    skipped: &[(String, CameraModel, usize, String)],
    cell: &str,
) -> String {
    skipped
        .iter()
        .map(|(robot, camera, k, why)| {
            format!(
                "{robot} {} {cell} {k}: no session ({why}); not in the rows\n",
                camera.name()
            )
        })
        .collect()
}

/// A `[bench]` robot's URDF tree.
pub(crate) fn bench_robot(br: &BenchRobot) -> Result<Robot, HydraError> {
    let packages = br
        .packages
        .iter()
        .map(|(k, v)| (k.clone(), v.clone()))
        .collect();
    Ok(Robot::from_urdf_file(
        &br.urdf,
        br.root_link.as_deref(),
        &packages,
    )?)
}

/// The stream one bench cell (robot, camera, camera pose) and its session are drawn from.
pub(crate) fn cell_rng(seed: u64, robot: &str, camera: CameraModel, pose: usize) -> Rng {
    Rng::stream(
        seed,
        tag(robot) ^ tag(camera.name()).rotate_left(17) ^ pose as u64,
    )
}

/// The runs of each (robot, camera, N) of the protocol, in its order; groups without runs
/// are left out.
pub(crate) fn groups<'r, R>(
    bench: &BenchConfig,
    runs: &'r [R],
    key: impl Fn(&R) -> (&str, CameraModel, usize),
) -> Vec<(String, CameraModel, usize, Vec<&'r R>)> {
    let mut out = Vec::new();
    for br in &bench.robots {
        for &camera in &bench.cameras {
            for &n in &bench.sizes {
                let rs: Vec<&R> = runs
                    .iter()
                    .filter(|r| key(r) == (br.name.as_str(), camera, n))
                    .collect();
                if !rs.is_empty() {
                    out.push((br.name.clone(), camera, n, rs));
                }
            }
        }
    }
    out
}

fn tag(s: &str) -> u64 {
    s.bytes().fold(1469598103934665603u64, |h, b| {
        (h ^ b as u64).wrapping_mul(1099511628211)
    })
}

fn project(
    cam: &Isometry3<f64>,
    p: &Point3<f64>,
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
) -> (f64, f64, f64) {
    let q = cam.inverse() * p;
    (fx * q.x / q.z + cx, fy * q.y / q.z + cy, q.z)
}

/// What the benchmark's cells are made of besides its robots: the sensor models of `[sim]`,
/// the robots' surface samples, and how captures become a calibration.
#[derive(Clone, Copy)]
pub struct BenchSections<'a> {
    pub sim: &'a SimConfig,
    pub mesh_points: usize,
    pub pipeline: Settings<'a>,
}

/// One cell of the protocol, drawn as `hydra bench` draws it, with the stream it was drawn
/// from (what a bench draws next, sessions, subsets, comes from there).
pub(crate) struct BenchCell<'a> {
    pub robot: &'a str,
    /// The `[bench]` robot's flange link (where an eye-in-hand camera goes).
    pub flange_link: &'a str,
    pub model: &'a RobotModel,
    pub camera: CameraModel,
    pub pose: usize,
    pub cell: Cell,
    pub rng: Rng,
}

/// Calls `f` on every (robot, camera, pose) cell of `bench` in the protocol's order.
pub(crate) fn for_each_cell(
    c: &BenchSections,
    bench: &BenchConfig,
    seed: u64,
    mut f: impl FnMut(BenchCell) -> Result<(), HydraError>,
) -> Result<(), HydraError> {
    if bench.robots.is_empty() {
        return Err(HydraError::Sim("[bench] lists no robots".into()));
    }
    for br in &bench.robots {
        let robot = bench_robot(br)?;
        let meshes = link_meshes(&robot)?;
        let model = RobotModel::load(robot.clone(), c.mesh_points)?;
        for &camera in &bench.cameras {
            for pose in 0..bench.poses {
                let mut rng = cell_rng(seed, &br.name, camera, pose);
                let cell = Cell::new(robot.clone(), meshes.clone(), c.sim, camera, &mut rng)
                    .map_err(HydraError::Sim)?;
                f(BenchCell {
                    robot: &br.name,
                    flange_link: &br.flange_link,
                    model: &model,
                    camera,
                    pose,
                    cell,
                    rng,
                })?;
            }
        }
    }
    Ok(())
}

/// The pipeline's segment settings with motion masks instead (the gate and motion benches).
pub(crate) fn motion_segment(c: &BenchSections) -> SegmentConfig {
    SegmentConfig {
        method: SegmentMethod::Motion,
        ..c.pipeline.segment.clone()
    }
}

pub fn run(
    c: &BenchSections,
    bench: &BenchConfig,
    seed: u64,
    mut progress: impl FnMut(&str),
) -> Result<BenchReport, HydraError> {
    let t0 = Instant::now();
    if bench.robots.is_empty() {
        return Err(HydraError::Sim("[bench] lists no robots".into()));
    }
    let params = c.pipeline.registration;
    let mut runs = Vec::new();
    let (mut render_s, mut frames) = (0.0, 0usize);
    for br in &bench.robots {
        let robot = bench_robot(br)?;
        let flange = robot.link_index(&br.flange_link).ok_or_else(|| {
            HydraError::Sim(format!(
                "bench robot `{}`: no link `{}`",
                br.name, br.flange_link
            ))
        })?;
        let meshes = link_meshes(&robot)?;
        let model = RobotModel::load(robot.clone(), c.mesh_points)?;
        let priors = c
            .pipeline
            .model
            .priors(&robot)
            .map_err(|e| HydraError::Sim(format!("bench robot `{}`: {e}", br.name)))?;
        for &camera in &bench.cameras {
            for pose in 0..bench.poses {
                let mut rng = cell_rng(seed, &br.name, camera, pose);
                let cell = Cell::new(robot.clone(), meshes.clone(), c.sim, camera, &mut rng)
                    .map_err(HydraError::Sim)?;
                let t = Instant::now();
                let (rec, qs) = cell
                    .session(bench.configurations, 1.7e9, &mut rng)
                    .map_err(HydraError::Sim)?;
                render_s += t.elapsed().as_secs_f64();
                frames += rec.captures.len();
                let caps: Vec<&drivers::Capture> = rec.captures.iter().collect();
                let configs = masked_configurations(
                    &model,
                    &caps,
                    c.pipeline.observe,
                    &c.pipeline.camera.joint_states,
                    "simulated cell",
                    seed,
                )?;
                let truth = cell.t_base_camera;
                let k = &cell.camera;
                for &n in &bench.sizes {
                    if n > configs.len() {
                        continue;
                    }
                    progress(&format!("{} {} pose {} N={}", br.name, camera, pose, n));
                    for s in 0..bench.subsets {
                        let subset = rng.subset(configs.len(), n);
                        let refs: Vec<&Configuration> =
                            subset.iter().map(|&i| &configs[i]).collect();
                        let ts = Instant::now();
                        let reg = register_with(
                            &refs,
                            params,
                            &priors,
                            &mut Rng::stream(seed, stream::REGISTER + s as u64),
                        )?;
                        let model = model_errors(&reg, &cell);
                        let solve_seconds = ts.elapsed().as_secs_f64();
                        let est = reg.transform;
                        let (te, re, covered) = scored(&est, &truth, &reg.covariance);
                        let determinable_error_mm = determinable_truth(
                            &robot,
                            &considered_slots(&reg),
                            &cell.joint_offsets,
                            &truth,
                        )
                        .map(|t| scored(&est, &t, &reg.covariance).0);
                        let (mut px, mut mm, mut held) = (0.0, 0.0, 0);
                        for (i, q) in qs.iter().enumerate() {
                            if subset.contains(&i) {
                                continue;
                            }
                            let p_true = robot.link_poses(q)[flange] * Point3::origin();
                            let reported = &rec.captures[i].joints;
                            let qr = robot.joint_values(
                                &reported.name,
                                &reported.position,
                                "simulation",
                            )?;
                            let p_model = robot.link_poses(&qr)[flange] * Point3::origin();
                            let (ut, vt, z) = project(&truth, &p_true, k.fx, k.fy, k.cx, k.cy);
                            let (ue, ve, _) = project(&est, &p_model, k.fx, k.fy, k.cx, k.cy);
                            let e = (ut - ue).hypot(vt - ve);
                            px += e;
                            mm += e * z / k.fx * 1e3;
                            held += 1;
                        }
                        let held = held.max(1) as f64;
                        runs.push(Run {
                            robot: br.name.clone(),
                            camera,
                            pose,
                            n,
                            configurations: subset,
                            translation_error_mm: te,
                            rotation_error_deg: re,
                            task_error_px: px / held,
                            task_error_mm: mm / held,
                            success: te <= SUCCESS_MM && re <= SUCCESS_DEG,
                            covered,
                            offsets_covered: model.offsets_covered,
                            offset_error_deg: model.offset_error_deg,
                            depth_scale_error: model.depth_scale_error,
                            determinable_error_mm,
                            solve_seconds,
                        });
                    }
                }
            }
        }
    }
    let summary = groups(bench, &runs, |r| (&r.robot, r.camera, r.n))
        .into_iter()
        .map(|(robot, camera, n, rs)| {
            let f = |g: &dyn Fn(&Run) -> f64| median(rs.iter().map(|r| g(r)).collect());
            let count = rs.len() as f64;
            Summary {
                robot,
                camera,
                n,
                runs: rs.len(),
                success_rate: rs.iter().filter(|r| r.success).count() as f64 / count,
                median_translation_mm: f(&|r| r.translation_error_mm),
                median_rotation_deg: f(&|r| r.rotation_error_deg),
                median_task_mm: f(&|r| r.task_error_mm),
                median_task_px: f(&|r| r.task_error_px),
                covered_rate: rs.iter().filter(|r| r.covered).count() as f64 / count,
                offsets_covered_rate: rs.iter().any(|r| r.offsets_covered.is_some()).then(|| {
                    rs.iter()
                        .filter(|r| r.offsets_covered == Some(true))
                        .count() as f64
                        / count
                }),
                median_determinable_mm: {
                    let v: Vec<f64> = rs.iter().filter_map(|r| r.determinable_error_mm).collect();
                    (!v.is_empty()).then(|| median(v))
                },
                median_solve_ms: f(&|r| r.solve_seconds * 1e3),
            }
        })
        .collect();
    Ok(BenchReport {
        success_criterion: format!(
            "translation error <= {SUCCESS_MM} mm and rotation error <= {SUCCESS_DEG} deg"
        ),
        runs,
        summary,
        render_ms_per_frame: render_s * 1e3 / frames.max(1) as f64,
        total_seconds: t0.elapsed().as_secs_f64(),
    })
}

impl BenchReport {
    pub fn table(&self) -> String {
        let mut s = format!("success = {}\n", self.success_criterion);
        s += "robot      camera   N  runs  success   median dt mm  median dr deg  task mm  task px  within 3 sd  offsets 3 sd  solve ms\n";
        for r in &self.summary {
            let offsets = r
                .offsets_covered_rate
                .map_or("-".to_string(), |v| format!("{:.0} %", v * 100.0));
            s += &format!(
                "{:<10} {:<6} {:>3} {:>5}  {:>6.1} %  {:>12.2}  {:>13.3}  {:>7.2}  {:>7.2}  {:>9.0} %  {:>12}  {:>8.1}\n",
                r.robot,
                r.camera,
                r.n,
                r.runs,
                r.success_rate * 100.0,
                r.median_translation_mm,
                r.median_rotation_deg,
                r.median_task_mm,
                r.median_task_px,
                r.covered_rate * 100.0,
                offsets,
                r.median_solve_ms
            );
        }
        for r in &self.summary {
            if let Some(d) = r.median_determinable_mm {
                s += &format!(
                    "{} {} N={}: median {d:.2} mm from the camera pose the data determine \
                     (the truth moved by the true offsets of the joints kept at their prior)\n",
                    r.robot, r.camera, r.n
                );
            }
        }
        s += &format!(
            "render {:.1} ms per frame (session generation), total {:.1} s\n",
            self.render_ms_per_frame, self.total_seconds
        );
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    /// A base, a first joint off the base's origin about a tilted axis, and a second joint.
    const ARM: &str = r#"<robot name="arm">
      <link name="base"/><link name="one"/><link name="two"/>
      <joint name="j1" type="revolute">
        <parent link="base"/><child link="one"/>
        <origin xyz="0.1 -0.05 0.3" rpy="0.1 0.2 0.3"/><axis xyz="0 0.3 1"/>
        <limit lower="-3" upper="3" velocity="1" effort="1"/>
      </joint>
      <joint name="j2" type="revolute">
        <parent link="one"/><child link="two"/>
        <origin xyz="0 0.2 0.4" rpy="0 0 0"/><axis xyz="1 0 0"/>
        <limit lower="-3" upper="3" velocity="1" effort="1"/>
      </joint>
    </robot>"#;

    #[test]
    fn the_determinable_truth_sees_the_links_as_the_reported_joints_place_them() {
        let robot = Robot::from_urdf_str(
            ARM,
            std::path::Path::new("arm.urdf"),
            None,
            &Default::default(),
        )
        .unwrap();
        let truth = Isometry3::from_parts(
            Translation3::new(1.2, -0.3, 0.8),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.4, -1.9, 0.7)),
        );
        let offsets = [0.002, -0.003];
        let t = determinable_truth(&robot, &[0], &offsets, &truth).unwrap();
        // At any configuration, the links beyond the first joint at the reported values seen
        // from t are where the true values place them seen from the truth.
        for q in [[0.3, -0.4], [-1.1, 0.9]] {
            let truly = robot.link_poses(&q);
            let reported = robot.link_poses(&[q[0] + offsets[0], q[1]]);
            for link in [1, 2] {
                let a = t.inverse() * reported[link];
                let b = truth.inverse() * truly[link];
                assert!((a.translation.vector - b.translation.vector).norm() < 1e-12);
                assert!(a.rotation.angle_to(&b.rotation) < 1e-12);
            }
        }
        // The camera moved by about the offset times its distance from the axis.
        let moved = (t.translation.vector - truth.translation.vector).norm();
        assert!(moved > 1e-4 && moved < 0.003 * 2.0, "{moved}");
        // No joint considered, or one not at the root: no such pose.
        assert!(determinable_truth(&robot, &[], &offsets, &truth).is_none());
        assert!(determinable_truth(&robot, &[1], &offsets, &truth).is_none());
        assert!(determinable_truth(&robot, &[5], &offsets, &truth).is_none());
    }
}
