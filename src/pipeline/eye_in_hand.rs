//! Eye-in-hand calibration of a recording (`[camera] mount = "link:<name>"`): each
//! configuration's depth image becomes a view of the static scene (points with normals), the
//! link's pose comes from forward kinematics, and `register::eye_in_hand` finds T_link_camera
//! without a prior. The robot's own surface, seen through that estimate, is then left out of
//! every view (it moves with the joints, not with the scene) and enters instead as points on
//! the robot's model posed at the view's joint values; X refined again from both.

use drivers::{Capture, Recording};
use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use crate::error::HydraError;
use crate::observe::normals::points_with_normals;
use crate::pipeline::calibrate::decode_all;
use crate::pipeline::configurations::joint_values;
use crate::pipeline::decode::DecodedFrame;
use crate::pipeline::error::InputError;
use crate::pipeline::prepare::select;
use crate::pipeline::settings::Settings;
use crate::pipeline::stages::Stages;
use crate::register::eye_in_hand::{solve, EyeInHandFit, EyeInHandParams};
use crate::register::kdtree::KdTree;
use crate::register::multiview::{RobotView, View};
use crate::register::Configuration;
use crate::report::eye_in_hand::EyeInHandResult;
use crate::robot::RobotModel;

/// About this many pixels per view become points (every k-th row and column).
const POINTS_PER_VIEW: usize = 80_000;
/// A pixel whose neighbour's depth differs by more than this fraction has no normal.
const MAX_JUMP: f64 = 0.02;
/// Points this close to the robot's surface, posed at the estimate, are the robot's (m).
const ROBOT_MARGIN: f64 = 0.02;
/// At most about this many of a view's robot points are matched to the model (every k-th).
const ROBOT_POINTS: usize = 2000;

/// A frame's points with normals in the camera frame, about `POINTS_PER_VIEW` of them (every
/// k-th row and column), none across a depth jump of more than `MAX_JUMP`.
pub fn view_points(f: &DecodedFrame) -> (Vec<Point3<f64>>, Vec<Vector3<f64>>) {
    let (w, h) = (f.depth.width, f.depth.height);
    let step = (((w * h) as f64 / POINTS_PER_VIEW as f64).sqrt().floor() as usize).max(1);
    points_with_normals(&f.depth, &f.intrinsics, step, MAX_JUMP)
}

/// Each frame's view: points with normals in the camera frame within the depth range, at the
/// link's pose.
pub fn views(frames: &[DecodedFrame], links: &[Isometry3<f64>], z_range: (f64, f64)) -> Vec<View> {
    frames
        .par_iter()
        .zip(links)
        .map(|(f, link)| {
            let (pts, nrm) = view_points(f);
            let (points, normals) = pts
                .into_iter()
                .zip(nrm)
                .filter(|(p, _)| p.z >= z_range.0 && p.z <= z_range.1)
                .unzip();
            View {
                link: *link,
                points,
                normals,
            }
        })
        .collect()
}

/// What of the views is the robot's own surface.
struct Split {
    /// The views without it.
    views: Vec<View>,
    /// Where a view saw the robot: those points (every k-th, about `ROBOT_POINTS`) with the
    /// model posed at the view's joint values.
    robot: Vec<RobotView>,
    /// How many points were the robot's in all.
    removed: usize,
}

/// Each view without the points within `ROBOT_MARGIN` of the robot's model at joint values
/// `joints`, seen through X; those points with the posed model; and how many they were.
fn without_robot(
    model: &RobotModel,
    views: &[View],
    joints: &[Vec<f64>],
    x: &Isometry3<f64>,
) -> Split {
    let out: Vec<(View, Option<RobotView>, usize)> = views
        .par_iter()
        .zip(joints)
        .enumerate()
        .map(|(k, (v, q))| {
            let to_camera = (v.link * x).inverse();
            let (posed, posed_normals) = model.posed(q);
            let robot: Vec<Point3<f64>> = posed.iter().map(|p| to_camera * p).collect();
            let tree = KdTree::new(&robot);
            // Points outside the robot's box (grown by the margin) are not near it: only those
            // inside are looked up.
            let (lo, hi) = robot.iter().fold(
                (
                    Vector3::repeat(f64::INFINITY),
                    Vector3::repeat(f64::NEG_INFINITY),
                ),
                |(lo, hi), p| (lo.inf(&p.coords), hi.sup(&p.coords)),
            );
            let (lo, hi) = (lo.add_scalar(-ROBOT_MARGIN), hi.add_scalar(ROBOT_MARGIN));
            let keep: Vec<bool> = v
                .points
                .iter()
                .map(|p| {
                    let inside = (0..3).all(|a| p[a] >= lo[a] && p[a] <= hi[a]);
                    !inside || tree.nearest_within(p, ROBOT_MARGIN).is_none()
                })
                .collect();
            let removed = keep.iter().filter(|&&k| !k).count();
            let theirs: Vec<Point3<f64>> = (0..v.points.len())
                .filter(|&i| !keep[i])
                .map(|i| v.points[i])
                .collect();
            let step = theirs.len().div_ceil(ROBOT_POINTS).max(1);
            let seen = (!theirs.is_empty()).then(|| RobotView {
                view: k,
                seen: Configuration::new(
                    theirs.into_iter().step_by(step).collect(),
                    posed,
                    posed_normals,
                    model.samples.link.clone(),
                ),
            });
            let pick = |i: usize| keep[i];
            let points = (0..v.points.len())
                .filter(|&i| pick(i))
                .map(|i| v.points[i])
                .collect();
            let normals = (0..v.normals.len())
                .filter(|&i| pick(i))
                .map(|i| v.normals[i])
                .collect();
            (
                View {
                    link: v.link,
                    points,
                    normals,
                },
                seen,
                removed,
            )
        })
        .collect();
    let removed = out.iter().map(|(_, _, r)| r).sum();
    let mut split = Split {
        views: Vec::with_capacity(out.len()),
        robot: Vec::new(),
        removed,
    };
    for (v, seen, _) in out {
        split.views.push(v);
        split.robot.extend(seen);
    }
    split
}

/// The index of link `link` in the robot, or an error naming the links it has.
pub fn mount_link(model: &RobotModel, link: &str) -> Result<usize, InputError> {
    model
        .robot
        .link_index(link)
        .ok_or_else(|| InputError::NoMountLink {
            link: link.to_string(),
            links: model.robot.links.iter().map(|l| l.name.clone()).collect(),
        })
}

/// The views of a recording's captures from a camera on link `link`, and each capture's
/// joint values (all joints).
pub fn prepare(
    s: &Settings,
    model: &RobotModel,
    caps: &[&Capture],
    source: &str,
    link: &str,
) -> Result<(Vec<View>, Vec<Vec<f64>>), HydraError> {
    prepare_decoded(s, model, caps, &decode_all(caps, source)?, source, link)
}

/// As `prepare`, with each capture's frame already decoded (`frames`, in the same order).
pub fn prepare_decoded(
    s: &Settings,
    model: &RobotModel,
    caps: &[&Capture],
    frames: &[DecodedFrame],
    source: &str,
    link: &str,
) -> Result<(Vec<View>, Vec<Vec<f64>>), HydraError> {
    let index = mount_link(model, link)?;
    let joints = joint_values(model, caps, &s.camera.joint_states, source)?;
    let links: Vec<Isometry3<f64>> = joints
        .iter()
        .map(|q| model.robot.link_poses(q)[index])
        .collect();
    Ok((
        views(frames, &links, (s.observe.z_min, s.observe.z_max)),
        joints,
    ))
}

/// X from `views` (at joint values `joints`): the prior-free solve, then the robot's own
/// surface seen through it left out and X refined again. The fit, the points per view that
/// stayed, and how many were the robot's.
pub fn solve_views(
    model: &RobotModel,
    views: &[View],
    joints: &[Vec<f64>],
) -> Result<(EyeInHandFit, Vec<usize>, usize), HydraError> {
    let p = EyeInHandParams::default();
    // What the refinement left out (for the report).
    let left_out = std::sync::Mutex::new((Vec::new(), 0));
    let fit = solve(views, &p, &|v, x| {
        let split = without_robot(model, v, joints, x);
        if let Ok(mut l) = left_out.lock() {
            *l = (
                split.views.iter().map(|v| v.points.len()).collect(),
                split.removed,
            );
        }
        (split.views, split.robot)
    })?;
    let (points, removed) = left_out.into_inner().unwrap_or_default();
    Ok((fit, points, removed))
}

/// Calibrates a camera on link `link` from the configurations `selection` of a recording.
pub fn calibrate_eye_in_hand(
    s: &Settings,
    model: &RobotModel,
    rec: &Recording,
    selection: Option<&[usize]>,
    link: &str,
    stages: Stages,
) -> Result<EyeInHandResult, HydraError> {
    let caps: Vec<&Capture> = select(rec, selection)?;
    let frames = decode_all(&caps, &rec.source)?;
    calibrate_decoded(s, model, &caps, &frames, &rec.source, link, stages)
}

/// As `calibrate_eye_in_hand`, from captures whose frames are already decoded (a live
/// session decodes each once).
pub fn calibrate_decoded(
    s: &Settings,
    model: &RobotModel,
    caps: &[&Capture],
    frames: &[DecodedFrame],
    source: &str,
    link: &str,
    mut stages: Stages,
) -> Result<EyeInHandResult, HydraError> {
    let (views, joints) = prepare_decoded(s, model, caps, frames, source, link)?;
    stages.lap("observe");
    let (fit, points, removed) = solve_views(model, &views, &joints)?;
    stages.lap("solve");
    let child = caps[0].depth.header.frame_id.clone();
    let child = if child.is_empty() {
        caps[0].camera_info.header.frame_id.clone()
    } else {
        child
    };
    Ok(EyeInHandResult::new(
        &fit,
        link,
        child,
        caps.iter().map(|c| c.index).collect(),
        points,
        removed,
        stages.laps,
        source.to_string(),
    ))
}
