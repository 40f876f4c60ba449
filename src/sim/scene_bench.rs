//! Planning around what the camera sees, measured: random simulated cells, their own clutter
//! (boxes beside the reach, a second robot) and boxes inside the reach, none of which the
//! planner is told of; the session's pose choice run on them
//! (within `near` of the start before an estimate, D-optimal around the seen room after it),
//! and every path it would send checked against the true clutter.

use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use parry3d::math::{Pose, Vector};
use parry3d::query::intersection_test;
use parry3d::shape::TriMesh;
use serde::Serialize;

use crate::error::HydraError;
use crate::pipeline::{calibrate_recording, decode_all, Settings, Stages};
use crate::plan::collision::{pose, CollisionModel, EnvBox};
use crate::plan::view::View;
use crate::plan::{Aim, PlanConfig, Planner, Stats, Way};
use crate::rng::Rng;
use crate::robot::RobotModel;
use crate::sim::cell::{random_configuration, Cell, SimConfig, T0};
use crate::sim::scene::{add_box, CLUTTER, OTHER_ROBOT};
use crate::sim::sensor::CameraModel;

/// What happened in one cell.
#[derive(Clone, Debug, Serialize)]
pub struct SceneRun {
    pub cell: usize,
    /// Clutter boxes inside the reach (besides the cell's own).
    pub boxes: usize,
    /// Paths planned and sent before and after the first estimate.
    pub sent_before: usize,
    pub sent_after: usize,
    /// ... of which touched the true clutter.
    pub touched_before: usize,
    pub touched_after: usize,
    /// Candidates the planner refused for coming close to what the camera saw.
    pub refused_by_scene: usize,
    /// The straight way back to the start was refused: the moves made were retraced.
    pub retraced: bool,
    /// Occupied voxels at the last estimate.
    pub voxels: usize,
    /// Of 300 random poses clear of the floor and of themselves, judged by the last seen room:
    /// those touching the true clutter, those the room refuses, and those it lets through
    /// although they touch (misses) or refuses although they do not (false refusals).
    pub probe_touching: usize,
    pub probe_refused: usize,
    pub probe_missed: usize,
    pub probe_false: usize,
}

impl SceneRun {
    /// A path sent, before or after the first estimate, and whether it touched.
    fn count(&mut self, after: bool, touched: bool) {
        let (sent, hit) = if after {
            (&mut self.sent_after, &mut self.touched_after)
        } else {
            (&mut self.sent_before, &mut self.touched_before)
        };
        *sent += 1;
        *hit += touched as usize;
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct SceneReport {
    pub runs: Vec<SceneRun>,
    pub seconds: f64,
}

impl SceneReport {
    pub fn table(&self) -> String {
        let sum = |f: &dyn Fn(&SceneRun) -> usize| self.runs.iter().map(f).sum::<usize>();
        format!(
            "{} cells with unmodelled clutter ({} boxes in reach besides each cell's own): paths sent {} before / {} after the first estimate (the way back included), touching the clutter {} / {}; way back retraced in {}; {} candidates refused by the seen room; of {} random poses {} touch the clutter, the seen room refuses {} ({} of them touching nothing) and lets {} touching ones through; {:.0} s\n",
            self.runs.len(),
            sum(&|r| r.boxes),
            sum(&|r| r.sent_before),
            sum(&|r| r.sent_after),
            sum(&|r| r.touched_before),
            sum(&|r| r.touched_after),
            sum(&|r| r.retraced as usize),
            sum(&|r| r.refused_by_scene),
            300 * self.runs.iter().filter(|r| r.voxels > 0).count(),
            sum(&|r| r.probe_touching),
            sum(&|r| r.probe_refused),
            sum(&|r| r.probe_false),
            sum(&|r| r.probe_missed),
            self.seconds
        )
    }
}

/// The clutter as it is: every triangle of the cell that is neither the floor nor the robot,
/// against the links' convex hulls (which contain their meshes).
struct Truth {
    clutter: Option<TriMesh>,
    hulls: CollisionModel,
}

impl Truth {
    fn new(model: &RobotModel, background: &crate::render::Scene) -> Result<Self, HydraError> {
        let mut vertices = Vec::new();
        let mut indices = Vec::new();
        for (tri, &o) in background.triangles.iter().zip(&background.object) {
            if o == CLUTTER || o == OTHER_ROBOT {
                let at = vertices.len() as u32;
                vertices.extend(
                    tri.iter()
                        .map(|p| Vector::new(p.x as f32, p.y as f32, p.z as f32)),
                );
                indices.push([at, at + 1, at + 2]);
            }
        }
        let clutter = if indices.is_empty() {
            None
        } else {
            Some(
                TriMesh::new(vertices, indices)
                    .map_err(|e| HydraError::Sim(format!("clutter mesh: {e:?}")))?,
            )
        };
        Ok(Self {
            clutter,
            hulls: CollisionModel::new(&model.robot, &model.meshes, 0.0, None, &[]),
        })
    }

    /// Whether a link at link poses `poses` meets the clutter.
    fn touches(&self, poses: &[Isometry3<f64>]) -> bool {
        let Some(m) = &self.clutter else { return false };
        (0..poses.len()).any(|l| {
            let Some(h) = self.hulls.hull(l).0 else {
                return false;
            };
            intersection_test(&pose(&poses[l]), h, &Pose::IDENTITY, m).is_ok_and(|i| i.intersecting)
        })
    }
}

/// `n` boxes on the floor within the reach, clear of the robot at `q0` (by 5 cm).
fn clutter(model: &RobotModel, q0: &[f64], n: usize, rng: &mut Rng) -> Vec<EnvBox> {
    let mut out = Vec::new();
    for _ in 0..200 {
        if out.len() >= n {
            break;
        }
        let a = rng.uniform() * std::f64::consts::TAU;
        let r = 0.3 + rng.uniform() * 0.45;
        let size = [
            0.08 + rng.uniform() * 0.22,
            0.08 + rng.uniform() * 0.22,
            0.1 + rng.uniform() * 0.5,
        ];
        let b = EnvBox {
            center: [r * a.cos(), r * a.sin(), size[2] / 2.0],
            size,
        };
        let start = CollisionModel::new(
            &model.robot,
            &model.meshes,
            0.05,
            None,
            std::slice::from_ref(&b),
        );
        if start.check(&model.robot.link_poses(q0)).is_none() {
            out.push(b);
        }
    }
    out
}

/// How many cells, how much clutter put inside the reach of each, from which seed.
#[derive(Clone, Copy, Debug)]
pub struct Protocol {
    /// Cells `first .. first + cells`.
    pub first: usize,
    pub cells: usize,
    pub in_reach: usize,
    pub seed: u64,
}

/// Runs `protocol.cells` random cells; `pipeline` calibrates from the captures.
pub fn run(
    model: &RobotModel,
    sim: &SimConfig,
    pipeline: &Settings,
    plan: &PlanConfig,
    protocol: Protocol,
    mut progress: impl FnMut(&str),
) -> Result<SceneReport, HydraError> {
    let Protocol {
        first,
        cells,
        in_reach,
        seed,
    } = protocol;
    let t0 = Instant::now();
    let mut runs = Vec::new();
    for i in first..first + cells {
        let mut rng = Rng::stream(seed, 0x5ce0 + i as u64);
        let mut cell = Cell::new(
            model.robot.clone(),
            model.meshes.clone(),
            sim,
            CameraModel::D435,
            &mut rng,
        )
        .map_err(HydraError::Sim)?;
        let planner = Planner::new(model, plan.clone())?;
        let names = planner.joint_names();
        // A start a real robot could rest in, then clutter around it that only the camera sees.
        let own = Truth::new(model, &cell.background)?;
        let q0 = (0..1000)
            .map(|_| random_configuration(&cell.robot, cell.joint_margin, &mut rng))
            .find(|q| {
                cell.above_floor(q)
                    && planner.check_pose(&model.robot.actuated_values(q)).is_ok()
                    && !own.touches(&model.robot.link_poses(q))
            })
            .ok_or_else(|| HydraError::Sim("no start configuration".into()))?;
        let boxes = clutter(model, &q0, in_reach, &mut rng);
        for b in &boxes {
            let pose = Isometry3::from_parts(
                Translation3::new(b.center[0], b.center[1], b.center[2]),
                UnitQuaternion::identity(),
            );
            add_box(&mut cell.background, &pose, &Vector3::from(b.size), CLUTTER);
        }
        let truth = Truth::new(model, &cell.background)?;
        let touches = |from: &[f64], to: &[f64]| {
            let steps = 100;
            (0..=steps).any(|s| {
                let t = s as f64 / steps as f64;
                let q: Vec<f64> = from.iter().zip(to).map(|(a, b)| a + (b - a) * t).collect();
                let all = model
                    .robot
                    .joint_values(&names, &q, "bench")
                    .expect("own names");
                truth.touches(&model.robot.link_poses(&all))
            })
        };
        let start = model.robot.actuated_values(&q0);
        let mut here = start.clone();
        let mut visited = vec![start.clone()];
        let mut rec = drivers::Recording {
            source: format!("scene cell {i}"),
            captures: Vec::new(),
            skipped: Vec::new(),
        };
        let mut stats = Stats::default();
        let mut run = SceneRun {
            cell: i,
            boxes: boxes.len(),
            sent_before: 0,
            sent_after: 0,
            touched_before: 0,
            touched_after: 0,
            refused_by_scene: 0,
            retraced: false,
            voxels: 0,
            probe_touching: 0,
            probe_refused: 0,
            probe_missed: 0,
            probe_false: 0,
        };
        let mut estimate: Option<(Isometry3<f64>, f64)> = None;
        let mut stamp = T0;
        let mut capture = |q_all: &[f64], rec: &mut drivers::Recording, rng: &mut Rng| {
            stamp += 6.0;
            let t = drivers::msg::Time::from_nanos((stamp * 1e9) as i64);
            let frame = cell.render(q_all);
            rec.captures
                .push(cell.measure(&frame, q_all, rec.captures.len(), t, rng));
        };
        capture(&q0, &mut rec, &mut rng);
        for _pose in 0..6 {
            let view = estimate.map(|(t, _)| View {
                t_base_camera: t,
                camera: cell.camera.clone(),
            });
            let info = view.as_ref().map_or(planner.no_information(), |v| {
                planner.information(&visited, v)
            });
            let aims: Vec<Aim> = view.iter().map(|view| Aim { view, info: &info }).collect();
            let Some(pick) = planner.next(&here, &start, &aims, &visited, &mut rng, &mut stats)
            else {
                break;
            };
            run.count(view.is_some(), touches(&here, &pick.q));
            here = pick.q.clone();
            visited.push(pick.q.clone());
            let all = model
                .robot
                .joint_values(&names, &pick.q, "bench")
                .expect("own names");
            capture(&all, &mut rec, &mut rng);
            if rec.captures.len() >= 3 {
                // Not yet enough of the robot in view: on near the start.
                let Ok(r) = calibrate_recording(pipeline, model, &rec, None, seed, Stages::new())
                else {
                    continue;
                };
                let t = r.transform();
                let uncertainty = r.placement_uncertainty();
                estimate = Some((t, uncertainty));
                let caps: Vec<&drivers::Capture> = rec.captures.iter().collect();
                let frames = decode_all(&caps, &rec.source)?;
                let joints: Vec<Vec<f64>> = caps
                    .iter()
                    .map(|c| {
                        model
                            .robot
                            .joint_values(&c.joints.name, &c.joints.position, "bench")
                    })
                    .collect::<Result<_, _>>()?;
                let seen: Vec<_> = frames
                    .iter()
                    .zip(&joints)
                    .map(|(f, q)| (&f.depth, &f.intrinsics, q.as_slice()))
                    .collect();
                run.voxels = planner.see(&seen, &t, uncertainty);
            }
        }
        // Back to the start as the session ends: straight if the seen room allows, else
        // retracing the moves made.
        if here != start {
            let way: Vec<(Vec<f64>, Vec<f64>)> =
                if planner.check_move(&here, &start, Way::Back).is_ok() {
                    vec![(here.clone(), start.clone())]
                } else {
                    run.retraced = true;
                    let back: Vec<_> = visited.iter().rev().cloned().collect();
                    back.windows(2)
                        .map(|w| (w[0].clone(), w[1].clone()))
                        .collect()
                };
            for (a, b) in way {
                if run.retraced && planner.check_move(&a, &b, Way::Retrace).is_err() {
                    return Err(HydraError::Sim("a retraced move was refused".into()));
                }
                run.count(estimate.is_some(), touches(&a, &b));
            }
        }
        if run.voxels > 0 {
            let bare = Planner::new(
                model,
                PlanConfig {
                    scene: false,
                    ..plan.clone()
                },
            )?;
            let mut n = 0;
            while n < 300 {
                let q = random_configuration(&model.robot, plan.joint_margin, &mut rng);
                let a = model.robot.actuated_values(&q);
                if bare.check_pose(&a).is_err() {
                    continue;
                }
                n += 1;
                let touching = truth.touches(&model.robot.link_poses(&q));
                let refused = planner.check_pose(&a).is_err();
                run.probe_touching += touching as usize;
                run.probe_refused += refused as usize;
                run.probe_missed += (touching && !refused) as usize;
                run.probe_false += (refused && !touching) as usize;
            }
        }
        run.refused_by_scene = ["scene", "scene (path)"]
            .iter()
            .map(|k| stats.rejected.get(*k).copied().unwrap_or(0))
            .sum();
        progress(&format!("{run:?}"));
        runs.push(run);
    }
    Ok(SceneReport {
        runs,
        seconds: t0.elapsed().as_secs_f64(),
    })
}
