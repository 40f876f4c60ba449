//! `hydra offline`: calibrate a recorded session (ROS 2 bag or roboreg folder).

use std::path::{Path, PathBuf};
use std::time::Instant;

use drivers::bag::Bag;
use drivers::{Capture, Recording, RecordingTopics};
use rayon::prelude::*;

use crate::config::Config;
use crate::model::RobotModel;
use crate::observe::{depth_from_image, mask_from_image, observe, Intrinsics};
use crate::register::{register, ConfigData};
use crate::report::CalibrationResult;
use crate::rng::Rng;
use crate::robot::Robot;
use crate::HydraError;

const STREAM_MESH: u64 = 1;
/// The random stream of the registration's hypotheses (shared by every caller of `register`
/// on a recording, so they agree with `hydra offline`).
pub const STREAM_REGISTER: u64 = 2;
const STREAM_OBSERVE: u64 = 1000;

#[derive(Clone, Debug, Default)]
pub struct OfflineOptions {
    pub recording: Option<PathBuf>,
    pub configurations: Option<Vec<usize>>,
    pub seed: Option<u64>,
}

pub fn load_robot(cfg: &Config, seed: u64) -> Result<RobotModel, HydraError> {
    let urdf = cfg.resolve(&cfg.robot.urdf);
    let robot = Robot::from_urdf_file(&urdf, cfg.robot.root_link.as_deref(), &cfg.packages())?;
    Ok(RobotModel::load(
        robot,
        cfg.robot.mesh_points,
        &mut Rng::stream(seed, STREAM_MESH),
    )?)
}

pub fn recording_path(cfg: &Config, opt: Option<&Path>) -> Result<PathBuf, HydraError> {
    match (opt, &cfg.recording.path) {
        (Some(p), _) => Ok(p.to_path_buf()),
        (None, Some(p)) => Ok(cfg.resolve(p)),
        (None, None) => Err(HydraError::Input(
            "no recording: pass --recording or set [recording] path in the config".into(),
        )),
    }
}

/// Reads captures from a bag (`.mcap`) or a roboreg folder.
pub fn read_recording(cfg: &Config, path: &Path, robot: &Robot) -> Result<Recording, HydraError> {
    let c = &cfg.camera;
    let method = cfg.segment.method.as_str();
    if path.is_dir() {
        let masks = method == "topic" || method == "auto";
        return Ok(drivers::folder::read_folder(
            path,
            &c.folder.patterns(),
            &robot.actuated_joints(),
            masks,
        )?);
    }
    let bag = Bag::open(path)?;
    let mask = match method {
        "topic" => {
            if c.mask.is_none() {
                return Err(HydraError::Input(
                    "camera.mask is not set: segment.method `topic` needs a mask topic (or use `motion`)".into(),
                ));
            }
            c.mask.clone()
        }
        "auto" => c.mask.clone().filter(|t| bag.topics.contains_key(t)),
        _ => None,
    };
    // Colour only where SAM 2 may segment: reading it otherwise costs time for nothing.
    let sam2 =
        method == "sam2" || (method == "auto" && mask.is_none() && cfg.segment.sam2.configured());
    let topics = RecordingTopics {
        joint_states: c.joint_states.clone(),
        depth: c.depth.clone(),
        camera_info: c.camera_info.clone(),
        color: if sam2 { c.color.clone() } else { None },
        mask,
    };
    Ok(Recording::from_bag(&bag, &topics, &cfg.dwell.params())?)
}

/// Picks configurations by index (0-based, time order); all when `sel` is `None`.
pub fn select<'a>(
    rec: &'a Recording,
    sel: Option<&[usize]>,
) -> Result<Vec<&'a Capture>, HydraError> {
    let n = rec.captures.len();
    let picked: Vec<&Capture> = match sel {
        None => rec.captures.iter().collect(),
        Some(s) => {
            let mut seen = std::collections::BTreeSet::new();
            s.iter()
                .map(|&i| {
                    if !seen.insert(i) {
                        return Err(HydraError::Input(format!(
                            "configuration {i} is listed twice"
                        )));
                    }
                    rec.captures.get(i).ok_or_else(|| {
                        HydraError::Input(format!(
                            "configuration {i} does not exist: {} has {n} (0..{})",
                            rec.source,
                            n.saturating_sub(1)
                        ))
                    })
                })
                .collect::<Result<_, _>>()?
        }
    };
    if picked.len() < 3 {
        let why = if rec.skipped.is_empty() {
            String::new()
        } else {
            format!("; skipped: {}", rec.skipped.join("; "))
        };
        return Err(HydraError::Input(format!(
            "fewer than 3 usable configurations: {} selected of {n} in {}{why}",
            picked.len(),
            rec.source
        )));
    }
    Ok(picked)
}

/// Observed points and posed model per configuration.
pub fn build_configs(
    cfg: &Config,
    model: &RobotModel,
    caps: &[&Capture],
    source: &str,
    seed: u64,
) -> Result<Vec<ConfigData>, HydraError> {
    let params = cfg.observe.params();
    let joint_topic = &cfg.camera.joint_states;
    caps.par_iter()
        .map(|c| {
            let what = format!("{source} configuration {}", c.index);
            let q = model.robot.joint_values(&c.joints.name, &c.joints.position, &format!("`{joint_topic}` ({what})"))?;
            let depth = depth_from_image(&c.depth, &format!("{what}: depth"))?;
            let mask_img = c.mask.as_ref().ok_or_else(|| HydraError::Input(format!("{what}: no mask")))?.decode(&format!("{what}: mask"))?;
            let mask = mask_from_image(&mask_img, &format!("{what}: mask"))?;
            let k = Intrinsics::from_camera_info(&c.camera_info, &what)?;
            let mut rng = Rng::stream(seed, STREAM_OBSERVE + c.index as u64);
            let obs = observe(&depth, &mask, &k, &params, &mut rng, &what)?;
            if obs.points.is_empty() {
                return Err(HydraError::Input(format!(
                    "{what}: no valid depth inside the mask band ({} band pixels, z range {}..{} m)",
                    obs.band_pixels, params.z_min, params.z_max
                )));
            }
            let (pts, nrm) = model.posed(&q);
            Ok(ConfigData::new(obs.points, pts, nrm, model.samples.link.clone()))
        })
        .collect()
}

/// Times stages of a job.
pub struct Stages {
    start: Instant,
    last: Instant,
    pub laps: Vec<(String, f64)>,
}

impl Default for Stages {
    fn default() -> Self {
        Self::new()
    }
}

impl Stages {
    pub fn new() -> Self {
        let now = Instant::now();
        Self {
            start: now,
            last: now,
            laps: Vec::new(),
        }
    }
    pub fn lap(&mut self, name: &str) -> f64 {
        let now = Instant::now();
        let dt = (now - self.last).as_secs_f64();
        self.laps.push((name.to_string(), dt));
        self.last = now;
        dt
    }
    pub fn total(&self) -> f64 {
        self.start.elapsed().as_secs_f64()
    }
}

/// The whole offline job, timed by stage.
pub fn run(cfg: &Config, opts: &OfflineOptions) -> Result<CalibrationResult, HydraError> {
    let mut stages = Stages::new();
    let seed = opts.seed.unwrap_or(cfg.seed);
    let model = load_robot(cfg, seed)?;
    stages.lap("robot");
    let path = recording_path(cfg, opts.recording.as_deref())?;
    let rec = read_recording(cfg, &path, &model.robot)?;
    stages.lap("recording");
    calibrate(
        cfg,
        &model,
        &rec,
        opts.configurations.as_deref(),
        seed,
        stages,
    )
}

/// Calibrates from captures already read: observe, register, report.
pub fn calibrate(
    cfg: &Config,
    model: &RobotModel,
    rec: &Recording,
    selection: Option<&[usize]>,
    seed: u64,
    mut stages: Stages,
) -> Result<CalibrationResult, HydraError> {
    let caps = select(rec, selection)?;
    let segmented;
    let caps = if caps.iter().all(|c| c.mask.is_some()) {
        caps
    } else {
        segmented = crate::segment::pipeline::segment(cfg, model, rec, &caps, seed)?;
        stages.lap("segment");
        segmented.iter().collect()
    };
    let configs = build_configs(cfg, model, &caps, &rec.source, seed)?;
    stages.lap("observe");
    let refs: Vec<&ConfigData> = configs.iter().collect();
    let reg = register(
        &refs,
        &cfg.registration,
        &mut Rng::stream(seed, STREAM_REGISTER),
    )?;
    let solve = stages.lap("solve");
    let parent = model.robot.links[model.robot.root].name.clone();
    let child = caps[0].depth.header.frame_id.clone();
    let child = if child.is_empty() {
        caps[0].camera_info.header.frame_id.clone()
    } else {
        child
    };
    let stamps: Vec<f64> = caps.iter().map(|c| c.stamp.nanos() as f64 * 1e-9).collect();
    let total = stages.total();
    Ok(CalibrationResult::new(
        &reg,
        parent,
        child,
        caps.iter().map(|c| c.index).collect(),
        &stamps,
        solve,
        total,
        stages.laps,
        rec.source.clone(),
        seed,
    ))
}
