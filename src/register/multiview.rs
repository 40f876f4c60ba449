//! Eye-in-hand refinement: views of a static scene from a camera on a robot link, made to agree
//! with each other through the one unknown X = T_link_camera (issue 14; DESIGN.md "Eye-in-hand").
//! View k's points land in the base frame as Θ_k o with Θ_k = T_base_link(θ_k) X. Each
//! iteration matches each view's points to the nearest point of the *other* views (mapped with
//! the current X) and takes one robust Gauss-Newton step on X. A match of o (view k) with m
//! (view j, normal n) has the core's point-to-plane residual b = n·(Θ_j m - Θ_k o)
//! (`residual(Θ_k, o, Θ_j m, n)`), and since both ends move with X (perturbed on the right,
//! Θ exp(δ) = T_base_link X exp(δ)), its row is the difference of the core's two rows,
//! a = `jacobian_row(R(Θ_k), o, n)` - `jacobian_row(R(Θ_j), m, n)` (eqs. 8-10; holding the
//! other views fixed instead converges to a wrong X). Huber weights from the MAD scale
//! (eqs. 12-13).
//!
//! Where a view sees the robot itself (its flange, a gripper, the arm below), those points are
//! matched to the robot's model posed at that view's joint values (`RobotView`): the core's
//! residual b = n·(m - Θ_k o) and row a = `jacobian_row(R(Θ_k), o, n)` with only X moving, as
//! a fixed camera's registration but through T_base_link. They have their own MAD scale (model
//! against data is another population than view against view) and enter in the scene's units
//! (rows scaled by σ_scene / σ_robot), so one σ² (JᵀWJ)⁻¹ holds for both.

use nalgebra::{Isometry3, Matrix6, Point3, Vector3, Vector6};

use rayon::prelude::*;

use crate::register::configuration::Configuration;
use crate::register::covariance::{block_rotate, psd_max};
use crate::register::kdtree::KdTree;
use crate::register::objective::{jacobian_row, residual, NormalEquations};
use crate::register::robust::{huber_weight, mad_sigma, HUBER_K};
use crate::register::se3::exp_se3;
use crate::voxel::{centroid, Grid};

/// Points with their unit normals.
pub type Surface = (Vec<Point3<f64>>, Vec<Vector3<f64>>);

/// `points` averaged over the cubes of edge `size` they fall in, each with its points' mean
/// normal (cubes whose normals cancel are left out).
pub fn voxel_surface(points: &[Point3<f64>], normals: &[Vector3<f64>], size: f64) -> Surface {
    let grid = Grid {
        size,
        phase: Vector3::zeros(),
    };
    grid.cells(points, &[])
        .iter()
        .filter_map(|c| {
            let n: Vector3<f64> = c.iter().filter_map(|&i| normals.get(i)).sum();
            (n.norm() > 1e-9).then(|| (centroid(points, c), n.normalize()))
        })
        .unzip()
}

/// One view: where the link was (forward kinematics) and what the camera saw.
#[derive(Clone, Debug)]
pub struct View {
    /// T_base_link at the view.
    pub link: Isometry3<f64>,
    /// Points and their unit normals, camera frame.
    pub points: Vec<Point3<f64>>,
    pub normals: Vec<Vector3<f64>>,
}

/// The robot's own points of one view and its model there: `seen.observed` in the camera frame
/// (the points of the view that are the robot's), `seen`'s model in the base frame at the
/// view's joint values.
pub struct RobotView {
    /// Index of the view in the views refined.
    pub view: usize,
    pub seen: Configuration,
}

#[derive(Clone, Copy, Debug)]
pub struct MultiViewParams {
    /// Matches farther apart are not the same surface (m).
    pub max_distance: f64,
    pub max_iterations: usize,
    /// Stop when the step is below this (rad and m, the twist's norm).
    pub tolerance: f64,
    /// The MAD scale never goes below this (m): the sensor's noise floor.
    pub sigma_floor: f64,
    /// Each view, as the others' target, is averaged over cubes of this edge (m): matching raw
    /// noisy points to the nearest raw point of another view picks partners whose noise hides
    /// the misalignment (the error grew with the noise, 1 mm of error per mm of noise).
    pub target_voxel: f64,
    /// Each view is matched against the views it overlaps most at the start, this many
    /// (0 = all others).
    pub partners: usize,
    /// A view's robot points may be off as a whole by a pose error of this stddev (m, deg;
    /// each axis): the depth noise's bias on the robot's surface, the model, the joint
    /// readings. That error is marginalised per view, so one view of the robot never counts for
    /// more than this (a single view's registration to the robot lies ~1 mm from the truth
    /// where the views of the scene agree to 0.1 mm) but pins what the scene leaves free.
    pub robot_floor_m: f64,
    pub robot_floor_deg: f64,
}

impl Default for MultiViewParams {
    fn default() -> Self {
        Self {
            max_distance: 0.05,
            max_iterations: 60,
            tolerance: 1e-6,
            sigma_floor: 2e-4,
            target_voxel: 0.01,
            partners: 4,
            robot_floor_m: 1e-3,
            robot_floor_deg: 0.05,
        }
    }
}

#[derive(Clone, Debug)]
pub struct MultiViewFit {
    /// T_link_camera.
    pub x: Isometry3<f64>,
    pub iterations: usize,
    /// Robust scale of the last iteration's residuals (m).
    pub sigma: f64,
    /// Matched points in the last iteration (scene matches, then robot points matched to the
    /// model).
    pub matches: usize,
    pub robot_matches: usize,
    /// Robust scale of the robot points' residuals against the model (m; none without them).
    pub robot_sigma: Option<f64>,
    /// Smallest over largest eigenvalue of the last normal equations: near 0 when the views
    /// leave a direction of X free (motions about one axis).
    pub conditioning: f64,
    /// Covariance of X (rotation rad², translation m²; the link's frame): in every direction
    /// the larger of (JᵀWJ)⁻¹σ² and a sandwich estimate clustered by pair of views (the
    /// points of one view against another share that view's depth and pose errors).
    pub covariance: Matrix6<f64>,
}

/// Why the views do not determine X.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum MultiViewError {
    #[error("eye-in-hand refinement needs at least 2 views with points, got {0}")]
    TooFewViews(usize),
    #[error("view {view}: {points} points but {normals} normals")]
    Mismatched {
        view: usize,
        points: usize,
        normals: usize,
    },
    #[error(
        "the views overlap nowhere within {max_distance} m at the current estimate: no matches"
    )]
    NoOverlap { max_distance: f64 },
    #[error("the normal equations are singular: the views leave X undetermined")]
    Singular,
    #[error("robot points of view {view}: there are only {views} views")]
    NoSuchView { view: usize, views: usize },
}

/// X refined from `x0` so that the views agree on one scene.
pub fn refine_eye_in_hand(
    views: &[View],
    x0: &Isometry3<f64>,
    p: &MultiViewParams,
) -> Result<MultiViewFit, MultiViewError> {
    refine_with_robot(views, &[], x0, p)
}

/// X refined from `x0` so that the views agree on one scene and the robot points `robot` lie
/// on the robot's model.
pub fn refine_with_robot(
    views: &[View],
    robot: &[RobotView],
    x0: &Isometry3<f64>,
    p: &MultiViewParams,
) -> Result<MultiViewFit, MultiViewError> {
    if let Some(r) = robot.iter().find(|r| r.view >= views.len()) {
        return Err(MultiViewError::NoSuchView {
            view: r.view,
            views: views.len(),
        });
    }
    let used: Vec<usize> = (0..views.len())
        .filter(|&k| !views[k].points.is_empty())
        .collect();
    if used.len() < 2 {
        return Err(MultiViewError::TooFewViews(used.len()));
    }
    for (k, v) in views.iter().enumerate() {
        if v.points.len() != v.normals.len() {
            return Err(MultiViewError::Mismatched {
                view: k,
                points: v.points.len(),
                normals: v.normals.len(),
            });
        }
    }
    // Targets: each view averaged per cube (camera frame, so once for all iterations).
    let targets: Vec<Surface> = views
        .par_iter()
        .map(|v| voxel_surface(&v.points, &v.normals, p.target_voxel))
        .collect();
    let partners = partners(views, &used, &targets, x0, p);
    let mut x = *x0;
    let mut last = None;
    // At least one step, whatever `max_iterations` says.
    // Outer rounds re-match; inner Gauss-Newton steps on fixed matches (both ends moving).
    let mut iterations = 0;
    for _round in 0..p.max_iterations.max(1) {
        // Each view's camera pose at the current X, and its targets in the base frame.
        let thetas: Vec<Isometry3<f64>> = views.iter().map(|v| v.link * x).collect();
        let trees: Vec<KdTree> = thetas
            .par_iter()
            .zip(&targets)
            .map(|(t, (pts, _))| {
                let world: Vec<Point3<f64>> = pts.iter().map(|q| t * q).collect();
                KdTree::new(&world)
            })
            .collect();
        // Matches (view k, point, view j, target): each point of view k to the nearest point
        // of its partner views.
        let matches: Vec<(usize, Point3<f64>, usize, usize)> = used
            .par_iter()
            .zip(&partners)
            .flat_map_iter(|(&k, others)| {
                let theta = thetas[k];
                let trees = &trees;
                let r2 = p.max_distance * p.max_distance;
                views[k].points.iter().filter_map(move |o| {
                    let w = theta * o;
                    // The nearest over the partners, the first of equals: each tree searched
                    // only within the best distance found so far.
                    let mut best: Option<(f64, usize, usize)> = None;
                    for &j in others {
                        let bound = best.map_or(r2, |b| b.0);
                        if let Some((i, d2)) = trees[j].nearest_within_squared(&w, bound, None) {
                            if best.is_none_or(|b| d2 < b.0) {
                                best = Some((d2, j, i));
                            }
                        }
                    }
                    best.map(|(_, j, i)| (k, *o, j, i))
                })
            })
            .collect();
        if matches.is_empty() {
            return Err(MultiViewError::NoOverlap {
                max_distance: p.max_distance,
            });
        }
        // Robot points to the model posed at their view (entry, point, model point).
        let robot_matches: Vec<(usize, Point3<f64>, usize)> = robot
            .par_iter()
            .enumerate()
            .flat_map_iter(|(e, r)| {
                let theta = thetas[r.view];
                r.seen.observed.iter().filter_map(move |o| {
                    r.seen
                        .tree
                        .nearest_within(&(theta * o), p.max_distance)
                        .map(|(i, _)| (e, *o, i))
                })
            })
            .collect();
        let mut first = None;
        for inner in 0..INNER_STEPS {
            iterations += 1;
            let thetas: Vec<Isometry3<f64>> = views.iter().map(|v| v.link * x).collect();
            let step = gauss_newton_step(
                &Matched {
                    scene: &matches,
                    robot: &robot_matches,
                },
                &thetas,
                &targets,
                robot,
                p,
            );
            let (delta, ne, per_view, clusters, sigma, robot_sigma) =
                step.ok_or(MultiViewError::Singular)?;
            let at = x;
            x *= exp_se3(&delta);
            last = Some((
                iterations,
                sigma,
                (matches.len(), robot_matches.len(), robot_sigma),
                ne,
                per_view,
                clusters,
                at,
            ));
            if inner == 0 {
                first = Some(delta.norm());
            }
            if delta.norm() < p.tolerance {
                break;
            }
        }
        // Re-matching moved X by less than the tolerance: converged.
        if first.is_some_and(|d| d < p.tolerance) {
            break;
        }
    }
    let (iterations, sigma, (matches, robot_matches, robot_sigma), ne, per_view, clusters, at) =
        last.expect("at least one iteration ran");
    let covariance = covariance(&ne, &per_view, &clusters, sigma, &at);
    Ok(MultiViewFit {
        x,
        iterations,
        sigma,
        matches,
        robot_matches,
        robot_sigma,
        // The conditioning of the last step's normal equations, once.
        conditioning: ne.conditioning(),
        covariance,
    })
}

/// Gauss-Newton steps on one set of matches before re-matching.
const INNER_STEPS: usize = 4;

/// Matches per chunk of a step's sums.
const STEP_CHUNK: usize = 4096;

/// A step, its normal equations (all matches, and per source view), the per-pair gradient
/// sums and the MAD scales (scene, robot).
type Step = (
    Vector6<f64>,
    NormalEquations,
    Vec<NormalEquations>,
    std::collections::BTreeMap<usize, Vector6<f64>>,
    f64,
    Option<f64>,
);

/// One iteration's matches: of the scene (view k, point o, view j, target i) and of robot
/// points (entry of the robot views, point o, model point i).
struct Matched<'a> {
    scene: &'a [(usize, Point3<f64>, usize, usize)],
    robot: &'a [(usize, Point3<f64>, usize)],
}

/// One robust Gauss-Newton step of X on fixed matches at the camera poses `thetas`: the
/// step, its normal equations, the per-pair gradient sums (for the covariance; a view's robot
/// points are the pair of the view with itself) and the MAD scales.
fn gauss_newton_step(
    matched: &Matched,
    thetas: &[Isometry3<f64>],
    targets: &[Surface],
    robot: &[RobotView],
    p: &MultiViewParams,
) -> Option<Step> {
    let sigma_floor = p.sigma_floor;
    let matches = matched.scene;
    let n_views = thetas.len();
    let ends = |(k, o, j, i): &(usize, Point3<f64>, usize, usize)| {
        let (tk, tj) = (&thetas[*k], &thetas[*j]);
        let (mj, nj) = (targets[*j].0[*i], targets[*j].1[*i]);
        (tk, *o, tj, mj, tj.rotation * nj)
    };
    let b: Vec<f64> = matches
        .par_iter()
        .map(|m| {
            let (tk, o, tj, mj, n) = ends(m);
            residual(tk, &o, &(tj * mj), &n)
        })
        .collect();
    let sigma = mad_sigma(&b, sigma_floor);
    let kappa = HUBER_K * sigma;
    // Sums over fixed chunks in parallel, added in chunk order: the same result on any number
    // of threads.
    type Sums = (
        Vec<NormalEquations>,
        std::collections::BTreeMap<usize, Vector6<f64>>,
    );
    let partial: Vec<Sums> = matches
        .par_chunks(STEP_CHUNK)
        .zip(b.par_chunks(STEP_CHUNK))
        .map(|(ms, bs)| {
            let mut per_view = vec![NormalEquations::default(); n_views];
            let mut clusters = std::collections::BTreeMap::new();
            for (m, &bi) in ms.iter().zip(bs) {
                let (tk, o, tj, mj, n) = ends(m);
                let a = jacobian_row(&tk.rotation, &o, &n) - jacobian_row(&tj.rotation, &mj, &n);
                let w = huber_weight(bi, kappa);
                per_view[m.0].add(&a, bi, w);
                *clusters
                    .entry(m.0 * n_views + m.2)
                    .or_insert_with(Vector6::zeros) += a * (w * bi);
            }
            (per_view, clusters)
        })
        .collect();
    let mut per_view = vec![NormalEquations::default(); n_views];
    let mut clusters: std::collections::BTreeMap<usize, Vector6<f64>> = Default::default();
    for (pv, cl) in partial {
        for (sum, part) in per_view.iter_mut().zip(pv) {
            *sum = *sum + part;
        }
        for (key, g) in cl {
            *clusters.entry(key).or_insert_with(Vector6::zeros) += g;
        }
    }
    let robot_sigma =
        robot_rows(matched.robot, thetas, robot, sigma, sigma_floor).map(|(rows, robot_sigma)| {
            let floor = robot_floor(p, sigma);
            for (view, ne) in rows {
                let ne = marginalised(&ne, &floor);
                per_view[view] = per_view[view] + ne;
                *clusters
                    .entry(view * n_views + view)
                    .or_insert_with(Vector6::zeros) += ne.g;
            }
            robot_sigma
        });
    let ne = per_view
        .iter()
        .fold(NormalEquations::default(), |acc, v| acc + *v);
    let delta = ne.solve()?;
    Some((delta, ne, per_view, clusters, sigma, robot_sigma))
}

/// The robot views' pose error (`robot_floor_*`) as variances in the units of the normal
/// equations (rows in the scene's units: divided by the scene's σ²).
fn robot_floor(p: &MultiViewParams, scene_sigma: f64) -> Vector6<f64> {
    let (r, t) = (p.robot_floor_deg.to_radians(), p.robot_floor_m);
    Vector6::new(r * r, r * r, r * r, t * t, t * t, t * t) / (scene_sigma * scene_sigma)
}

/// One view's robot normal equations (H, g) with a pose error of variances `floor` (in H's
/// units) marginalised: the view measures δ with information (H⁻¹ + Σ)⁻¹ = (I + HΣ)⁻¹ H and
/// gradient (I + HΣ)⁻¹ g (the Woodbury form, defined where H is singular: a view that sees
/// only part of the robot determines only some directions).
fn marginalised(ne: &NormalEquations, floor: &Vector6<f64>) -> NormalEquations {
    let sigma = Matrix6::from_diagonal(floor);
    let Some(m) = (Matrix6::identity() + ne.h * sigma).try_inverse() else {
        return *ne;
    };
    let h = m * ne.h;
    NormalEquations {
        h: (h + h.transpose()) * 0.5,
        g: m * ne.g,
    }
}

/// Per robot view (in order): its view and the normal equations of its robot points'
/// matches, rows in the scene's units (scaled by `scene_sigma` / the robot points' MAD
/// scale); and that scale. `None` without robot matches.
fn robot_rows(
    matches: &[(usize, Point3<f64>, usize)],
    thetas: &[Isometry3<f64>],
    robot: &[RobotView],
    scene_sigma: f64,
    sigma_floor: f64,
) -> Option<(Vec<(usize, NormalEquations)>, f64)> {
    if matches.is_empty() {
        return None;
    }
    let ends = |(e, o, i): &(usize, Point3<f64>, usize)| {
        let r = &robot[*e];
        let (m, n) = (r.seen.model_points[*i], r.seen.model_normals[*i]);
        (&thetas[r.view], *o, m, n)
    };
    let b: Vec<f64> = matches
        .par_iter()
        .map(|m| {
            let (t, o, mp, n) = ends(m);
            residual(t, &o, &mp, &n)
        })
        .collect();
    let sigma = mad_sigma(&b, sigma_floor);
    let (kappa, scale) = (HUBER_K * sigma, scene_sigma / sigma);
    let mut rows: Vec<(usize, NormalEquations)> = robot
        .iter()
        .map(|r| (r.view, NormalEquations::default()))
        .collect();
    // Serial, in match order: a few thousand points, the same sums on any number of threads.
    for (m, &bi) in matches.iter().zip(&b) {
        let (t, o, _, n) = ends(m);
        let a = jacobian_row(&t.rotation, &o, &n) * scale;
        let w = huber_weight(bi, kappa);
        rows[m.0].1.add(&a, bi * scale, w);
    }
    Some((rows, sigma))
}

/// For each used view, the other views it shares most of the scene with at `x0`: how many of
/// its targets lie within `max_distance` of each other view's, the best `p.partners`.
fn partners(
    views: &[View],
    used: &[usize],
    targets: &[Surface],
    x0: &Isometry3<f64>,
    p: &MultiViewParams,
) -> Vec<Vec<usize>> {
    if p.partners == 0 || p.partners + 1 >= used.len() {
        return used
            .iter()
            .map(|&k| used.iter().copied().filter(|&j| j != k).collect())
            .collect();
    }
    let world: Vec<Vec<Point3<f64>>> = views
        .iter()
        .zip(targets)
        .map(|(v, t)| t.0.iter().map(|q| v.link * x0 * q).collect())
        .collect();
    let trees: Vec<KdTree> = world.iter().map(|w| KdTree::new(w)).collect();
    used.par_iter()
        .map(|&k| {
            let mut shared: Vec<(usize, usize)> = used
                .iter()
                .filter(|&&j| j != k)
                .map(|&j| {
                    let n = world[k]
                        .iter()
                        .filter(|q| trees[j].nearest_within(q, p.max_distance).is_some())
                        .count();
                    (n, j)
                })
                .collect();
            // Most shared first; ties by index.
            shared.sort_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
            shared
                .into_iter()
                .take(p.partners)
                .map(|(_, j)| j)
                .collect()
        })
        .collect()
}

/// The covariance of X from the last normal equations, in the link's frame (the step perturbs
/// X on the right, in the camera's frame): in every direction the largest of (JᵀWJ)⁻¹σ², the
/// sandwich clustered by pair of views, and the spread of the single views' own optima (one
/// Gauss-Newton step on each view's matches: depth bias and pose errors shared by a view's
/// points move it as a whole, as in the core's covariance).
fn covariance(
    ne: &NormalEquations,
    per_view: &[NormalEquations],
    clusters: &std::collections::BTreeMap<usize, Vector6<f64>>,
    sigma: f64,
    x: &Isometry3<f64>,
) -> Matrix6<f64> {
    let Some(h_inv) = ne.h.try_inverse() else {
        return Matrix6::from_diagonal_element(f64::INFINITY);
    };
    let g = clusters.len() as f64;
    let meat = clusters
        .values()
        .fold(Matrix6::zeros(), |acc, s| acc + s * s.transpose())
        * (g / (g - 1.0).max(1.0));
    let r = x.rotation.to_rotation_matrix().into_inner();
    let independent = block_rotate(&r, &(h_inv * sigma * sigma));
    let pairs = block_rotate(&r, &(h_inv * meat * h_inv));
    let used: Vec<&NormalEquations> = per_view.iter().filter(|v| v.h.trace() > 0.0).collect();
    let mut sys = Matrix6::zeros();
    for v in &used {
        if let Some(d) = v.solve_damped(1e-6 * v.h.trace() / 6.0) {
            sys += d * d.transpose();
        }
    }
    sys /= (used.len() as f64 - 1.0).max(1.0);
    let meat_sys = used
        .iter()
        .fold(Matrix6::zeros(), |acc, v| acc + v.h * sys * v.h);
    let views = block_rotate(&r, &(h_inv * meat_sys * h_inv));
    psd_max(&psd_max(&pairs, &independent), &views)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use nalgebra::{Translation3, UnitQuaternion, Vector6};

    /// A static scene with surfaces facing every way: floor, two walls, a box and a ball.
    fn scene(r: &mut Rng) -> Vec<(Point3<f64>, Vector3<f64>)> {
        let mut s = Vec::new();
        for _ in 0..6000 {
            let (u, v) = (r.uniform(), r.uniform());
            s.push((Point3::new(u * 1.2 - 0.2, v * 1.2 - 0.6, 0.0), Vector3::z()));
            s.push((Point3::new(1.0, u * 1.2 - 0.6, v * 0.8), -Vector3::x()));
            s.push((Point3::new(u * 1.2 - 0.2, 0.6, v * 0.8), -Vector3::y()));
        }
        let c = Point3::new(0.6, -0.1, 0.15);
        for _ in 0..3000 {
            let d = Vector3::new(r.normal(), r.normal(), r.normal()).normalize();
            s.push((c + d * 0.15, d));
            let (u, v) = (r.uniform() * 0.2, r.uniform() * 0.2);
            s.push((Point3::new(0.3 + u, 0.2 + v, 0.25), Vector3::z()));
            s.push((Point3::new(0.3, 0.2 + u, v * 1.25), -Vector3::x()));
        }
        s
    }

    /// What a camera at `cam` (T_base_camera) sees: points in front of it, facing it, within
    /// its field of view, with depth noise along the ray.
    fn view(
        s: &[(Point3<f64>, Vector3<f64>)],
        link: Isometry3<f64>,
        x: &Isometry3<f64>,
        noise: f64,
        r: &mut Rng,
    ) -> View {
        let cam = link * x;
        let inv = cam.inverse();
        let (mut points, mut normals) = (Vec::new(), Vec::new());
        for (p, n) in s {
            let q = inv * p;
            let nc = inv.rotation * n;
            if q.z < 0.2 || q.x.abs() > 0.6 * q.z || q.y.abs() > 0.45 * q.z {
                continue;
            }
            if nc.dot(&q.coords) >= 0.0 {
                continue; // facing away
            }
            let ray = q.coords.normalize();
            points.push(q + ray * r.normal() * noise);
            normals.push(nc);
        }
        View {
            link,
            points,
            normals,
        }
    }

    /// Link poses looking at the scene from around it, turning about several axes.
    fn links(r: &mut Rng, n: usize, one_axis: bool) -> Vec<Isometry3<f64>> {
        (0..n)
            .map(|k| {
                let a = -0.5 + k as f64 / n as f64;
                let tilt = if one_axis {
                    0.0
                } else {
                    0.25 * (r.uniform() - 0.5)
                };
                let rot = UnitQuaternion::from_euler_angles(std::f64::consts::PI + tilt, tilt, a)
                    * UnitQuaternion::from_euler_angles(0.0, -0.5, 0.0);
                let eye = Point3::new(0.4, 0.0, 1.1) + Vector3::new(-a.sin(), a.cos(), 0.0) * 0.1;
                Isometry3::from_parts(Translation3::from(eye.coords), rot)
            })
            .collect()
    }

    fn x_true() -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(0.05, -0.03, 0.08),
            UnitQuaternion::from_euler_angles(0.05, -0.08, 0.3),
        )
    }

    #[test]
    fn views_of_one_scene_pull_a_perturbed_x_back() {
        let mut r = Rng::new(5);
        let s = scene(&mut r);
        let x = x_true();
        let views: Vec<View> = links(&mut r, 9, false)
            .into_iter()
            .map(|l| view(&s, l, &x, 1e-3, &mut r))
            .collect();
        assert!(views.iter().all(|v| v.points.len() > 1000));
        // 8 mm and 1.5 deg off.
        let off = exp_se3(&Vector6::new(0.015, -0.02, 0.01, 0.006, -0.004, 0.003));
        let fit = refine_eye_in_hand(&views, &(x * off), &MultiViewParams::default()).unwrap();
        let dt = (fit.x.translation.vector - x.translation.vector).norm() * 1e3;
        let dr = fit.x.rotation.angle_to(&x.rotation).to_degrees();
        assert!(
            dt < 1.0 && dr < 0.1,
            "{dt} mm {dr} deg after {} iterations",
            fit.iterations
        );
        assert!(fit.sigma < 3e-3, "{}", fit.sigma);
        assert!(fit.conditioning > 1e-3, "{}", fit.conditioning);
    }

    /// The step's sums run over fixed chunks in parallel: one thread and two give the same
    /// bits.
    #[test]
    fn the_result_does_not_depend_on_the_thread_count() {
        let mut r = Rng::new(7);
        let s = scene(&mut r);
        let x = x_true();
        let views: Vec<View> = links(&mut r, 5, false)
            .into_iter()
            .map(|l| view(&s, l, &x, 1e-3, &mut r))
            .collect();
        let off = exp_se3(&Vector6::new(0.01, -0.01, 0.005, 0.004, -0.002, 0.002));
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| {
                    refine_eye_in_hand(&views, &(x * off), &MultiViewParams::default()).unwrap()
                })
        };
        let (one, two) = (run(1), run(2));
        assert_eq!(one.x, two.x);
        assert_eq!(one.covariance, two.covariance);
        assert_eq!(one.iterations, two.iterations);
    }

    /// Turning only about one axis leaves X's translation along it free: the views agree
    /// whatever it is, and the conditioning says so.
    #[test]
    fn motion_about_one_axis_shows_in_the_conditioning() {
        let mut r = Rng::new(6);
        let s = scene(&mut r);
        let x = x_true();
        let views: Vec<View> = links(&mut r, 6, true)
            .into_iter()
            .map(|l| view(&s, l, &x, 1e-3, &mut r))
            .collect();
        let p = MultiViewParams {
            max_iterations: 3,
            ..Default::default()
        };
        let fit = refine_eye_in_hand(&views, &x, &p).unwrap();
        assert!(fit.conditioning < 1e-5, "{}", fit.conditioning);
    }

    /// Six views (about several axes, or about one), the box of the scene (top at z = 0.25 over
    /// x 0.3-0.5, y 0.2-0.4, its face at x = 0.3) taken as "the robot": its points leave the
    /// views and are matched to an exact, dense box in the base frame (where each view's joint
    /// values put the robot's model).
    fn with_a_robot_box(one_axis: bool) -> (Vec<View>, Vec<RobotView>) {
        let mut r = Rng::new(6);
        let s = scene(&mut r);
        let x = x_true();
        let views: Vec<View> = links(&mut r, 6, one_axis)
            .into_iter()
            .map(|l| view(&s, l, &x, 1e-3, &mut r))
            .collect();
        let (mut model, mut normals) = (Vec::new(), Vec::new());
        for _ in 0..10000 {
            let (u, v) = (r.uniform() * 0.2, r.uniform() * 0.2);
            model.push(Point3::new(0.3 + u, 0.2 + v, 0.25));
            normals.push(Vector3::z());
            model.push(Point3::new(0.3, 0.2 + u, v * 1.25));
            normals.push(-Vector3::x());
        }
        let mut robot = Vec::new();
        let scene_only = views
            .iter()
            .enumerate()
            .map(|(k, v)| {
                let cam = v.link * x;
                let on_box = |p: &Point3<f64>| {
                    let w = cam * p;
                    (0.29..0.51).contains(&w.x) && (0.19..0.41).contains(&w.y) && w.z > 0.01
                };
                let (ours, theirs): (Vec<_>, Vec<_>) = v
                    .points
                    .iter()
                    .zip(&v.normals)
                    .partition(|(p, _)| !on_box(p));
                robot.push(RobotView {
                    view: k,
                    seen: Configuration::new(
                        theirs.iter().map(|(p, _)| **p).collect(),
                        model.clone(),
                        normals.clone(),
                        vec![0; model.len()],
                    ),
                });
                View {
                    link: v.link,
                    points: ours.iter().map(|(p, _)| **p).collect(),
                    normals: ours.iter().map(|(_, n)| **n).collect(),
                }
            })
            .collect();
        let seen: Vec<usize> = robot.iter().map(|r| r.seen.observed.len()).collect();
        assert!(seen.iter().filter(|&&n| n > 300).count() >= 5, "{seen:?}");
        (scene_only, robot)
    }

    /// mm and deg from the truth.
    fn error(f: &MultiViewFit) -> (f64, f64) {
        let x = x_true();
        (
            (f.x.translation.vector - x.translation.vector).norm() * 1e3,
            f.x.rotation.angle_to(&x.rotation).to_degrees(),
        )
    }

    /// The robot seen by the camera is an observation of X, each view's counting as far as its
    /// pose error (`robot_floor_*`) allows: with the scene's box as the robot (matched to an
    /// exact model), X lands closer to the truth than from the scene alone (0.36 mm), much
    /// closer when the model is trusted exactly (floor ~0: 0.09 mm), a little with the
    /// default 1 mm / 0.05 deg per view (0.32 mm); the robot points are reported.
    #[test]
    fn robot_points_sharpen_x_as_far_as_their_floor_allows() {
        let (views, robot) = with_a_robot_box(false);
        let off = exp_se3(&Vector6::new(0.005, -0.004, 0.003, 0.01, -0.01, 0.01));
        let p = MultiViewParams::default();
        let exact = MultiViewParams {
            robot_floor_m: 1e-9,
            robot_floor_deg: 1e-9,
            ..p
        };
        let start = x_true() * off;
        let without = refine_eye_in_hand(&views, &start, &p).unwrap();
        let with = refine_with_robot(&views, &robot, &start, &p).unwrap();
        let trusted = refine_with_robot(&views, &robot, &start, &exact).unwrap();
        let (e0, e1, e2) = (error(&without).0, error(&with).0, error(&trusted).0);
        assert!(
            e2 < 0.15 && error(&trusted).1 < 0.02,
            "{:?}",
            error(&trusted)
        );
        assert!(e2 < 0.5 * e0, "trusted {e2} mm, scene alone {e0} mm");
        assert!(e1 < e0 && e1 > e2, "default {e1} mm");
        assert!(with.robot_matches > 2000, "{}", with.robot_matches);
        let rs = with.robot_sigma.unwrap();
        assert!(rs > 5e-4 && rs < 2e-3, "{rs}");
        assert_eq!((without.robot_matches, without.robot_sigma), (0, None));
        // A robot view of a view that is not there is an error.
        let bad = [RobotView {
            view: 9,
            seen: Configuration::new(vec![], vec![], vec![], vec![]),
        }];
        let e = refine_with_robot(&views, &bad, &x_true(), &p).unwrap_err();
        assert_eq!(e, MultiViewError::NoSuchView { view: 9, views: 6 });
    }

    /// Motions about one axis leave the scene's X free (the refinement wanders off and the
    /// conditioning is near 0); the robot seen in the views pins it, within what its per-view
    /// pose error allows (1.1 mm / 0.5 deg here: the box's two faces leave its rotation the
    /// least determined).
    #[test]
    fn robot_points_fix_what_the_scene_leaves_free() {
        let (views, robot) = with_a_robot_box(true);
        let off = exp_se3(&Vector6::new(0.005, -0.004, 0.003, 0.01, -0.01, 0.01));
        let p = MultiViewParams::default();
        let without = refine_eye_in_hand(&views, &(x_true() * off), &p).unwrap();
        let with = refine_with_robot(&views, &robot, &(x_true() * off), &p).unwrap();
        assert!(without.conditioning < 1e-5, "{}", without.conditioning);
        assert!(error(&without).0 > 10.0, "without: {:?}", error(&without));
        let (dt, dr) = error(&with);
        assert!(dt < 2.0 && dr < 1.0, "with the robot: {dt} mm {dr} deg");
        assert!(with.conditioning > 1e-4, "{}", with.conditioning);
    }

    #[test]
    fn broken_inputs_are_errors() {
        let v = View {
            link: Isometry3::identity(),
            points: vec![Point3::origin()],
            normals: vec![],
        };
        let p = MultiViewParams::default();
        let e =
            refine_eye_in_hand(std::slice::from_ref(&v), &Isometry3::identity(), &p).unwrap_err();
        assert_eq!(e, MultiViewError::TooFewViews(1));
        let e = refine_eye_in_hand(&[v.clone(), v], &Isometry3::identity(), &p).unwrap_err();
        assert!(
            matches!(e, MultiViewError::Mismatched { view: 0, .. }),
            "{e}"
        );
        // Two views of points 1 m apart: nothing overlaps.
        let a = View {
            link: Isometry3::identity(),
            points: vec![Point3::new(0.0, 0.0, 1.0)],
            normals: vec![Vector3::z()],
        };
        let b = View {
            link: Isometry3::translation(1.0, 0.0, 0.0),
            ..a.clone()
        };
        let e = refine_eye_in_hand(&[a, b], &Isometry3::identity(), &p).unwrap_err();
        assert!(matches!(e, MultiViewError::NoOverlap { .. }), "{e}");
    }
}
