//! Masks for captures that have none: motion masks from all of the recording's frames, a
//! first calibration from them, then rounds of model-guided masks and re-registration.

use drivers::msg::{Header, Image};
use drivers::{Capture, ImageData, Recording};
use nalgebra::Isometry3;

use crate::config::Config;
use crate::model::RobotModel;
use crate::observe::{depth_from_image, DepthMap, Intrinsics, Mask};
use crate::offline::{build_configs, STREAM_REGISTER};
use crate::register::{register, ConfigData};
use crate::rng::Rng;
use crate::segment::model::{link_ids, model_mask};
use crate::segment::motion::{keep_within_reach, motion_masks};
use crate::segment::sam2::prompts::{from_mask, from_projection, AutoPrompt};
use crate::segment::sam2::{Rgb, Sam2};
use crate::HydraError;

fn mask_image(m: &Mask, header: &Header) -> ImageData {
    ImageData::Raw(Image {
        header: header.clone(),
        height: m.height as u32,
        width: m.width as u32,
        encoding: "mono8".into(),
        is_bigendian: false,
        step: m.width as u32,
        data: m.data.iter().map(|&b| if b { 255 } else { 0 }).collect(),
    })
}

pub fn with_masks(caps: &[&Capture], masks: &[Mask]) -> Vec<Capture> {
    caps.iter()
        .zip(masks)
        .map(|(c, m)| {
            let mut c = (*c).clone();
            c.mask = Some(mask_image(m, &c.depth.header));
            c
        })
        .collect()
}

/// The farthest the robot's surface gets from its root over the configurations (m).
fn reach(model: &RobotModel, caps: &[&Capture]) -> Result<f64, HydraError> {
    let mut r: f64 = 0.0;
    for c in caps {
        let q = model
            .robot
            .joint_values(&c.joints.name, &c.joints.position, "joint states")?;
        let (pts, _) = model.posed(&q);
        r = pts.iter().map(|p| p.coords.norm()).fold(r, f64::max);
    }
    Ok(r)
}

/// Links whose surface moves by more than `min_motion` (m) across the configurations: motion
/// masks see only those, so the first estimate matches against only those.
pub fn moving_links(
    model: &RobotModel,
    caps: &[&Capture],
    min_motion: f64,
) -> Result<Vec<bool>, HydraError> {
    let nl = model.robot.links.len();
    let mut centroids: Vec<Vec<nalgebra::Point3<f64>>> = vec![Vec::new(); nl];
    for c in caps {
        let q = model
            .robot
            .joint_values(&c.joints.name, &c.joints.position, "joint states")?;
        let (pts, _) = model.posed(&q);
        let mut sum = vec![(nalgebra::Vector3::zeros(), 0usize); nl];
        for (p, &l) in pts.iter().zip(&model.samples.link) {
            sum[l as usize].0 += p.coords;
            sum[l as usize].1 += 1;
        }
        for (l, (s, n)) in sum.into_iter().enumerate() {
            if n > 0 {
                centroids[l].push(nalgebra::Point3::from(s / n as f64));
            }
        }
    }
    Ok(centroids
        .iter()
        .map(|cs| {
            let n = cs.len().max(1) as f64;
            let mean = cs
                .iter()
                .fold(nalgebra::Vector3::zeros(), |s, p| s + p.coords)
                / n;
            cs.iter().any(|p| (p.coords - mean).norm() > min_motion)
        })
        .collect())
}

pub fn estimate(
    cfg: &Config,
    model: &RobotModel,
    caps: &[Capture],
    source: &str,
    seed: u64,
    only: Option<&[bool]>,
) -> Result<Isometry3<f64>, HydraError> {
    let refs: Vec<&Capture> = caps.iter().collect();
    let mut configs = build_configs(cfg, model, &refs, source, seed)?;
    if let Some(keep) = only {
        configs = configs
            .into_iter()
            .map(|c| {
                let idx: Vec<usize> = (0..c.model_points.len())
                    .filter(|&i| keep[c.model_link[i] as usize])
                    .collect();
                ConfigData::new(
                    c.observed,
                    idx.iter().map(|&i| c.model_points[i]).collect(),
                    idx.iter().map(|&i| c.model_normals[i]).collect(),
                    idx.iter().map(|&i| c.model_link[i]).collect(),
                )
            })
            .collect();
    }
    let data: Vec<&ConfigData> = configs.iter().collect();
    Ok(register(
        &data,
        &cfg.registration,
        &mut Rng::stream(seed, STREAM_REGISTER),
    )?
    .transform)
}

/// The selected captures `caps` of `rec`, with masks.
pub fn segment(
    cfg: &Config,
    model: &RobotModel,
    rec: &Recording,
    caps: &[&Capture],
    seed: u64,
) -> Result<Vec<Capture>, HydraError> {
    let s = &cfg.segment;
    // The background comes from every frame of the session, not only the selected ones.
    let all: Vec<DepthMap> = rec
        .captures
        .iter()
        .map(|c| {
            depth_from_image(
                &c.depth,
                &format!("{} configuration {}: depth", rec.source, c.index),
            )
        })
        .collect::<Result<_, _>>()?;
    if all.len() < 3 {
        return Err(HydraError::Input(format!(
            "motion segmentation needs at least 3 frames, {} has {}",
            rec.source,
            all.len()
        )));
    }
    let refs: Vec<&DepthMap> = all.iter().collect();
    let mut motion = motion_masks(&refs, &s.motion_params(cfg.observe.z_max));
    let intrinsics: Vec<Intrinsics> = rec
        .captures
        .iter()
        .map(|c| {
            Intrinsics::from_camera_info(
                &c.camera_info,
                &format!("{} configuration {}", rec.source, c.index),
            )
        })
        .collect::<Result<_, _>>()?;
    keep_within_reach(&mut motion, &refs, &intrinsics, reach(model, caps)?);
    // Where each selected capture sits among all of them: its depth, intrinsics, motion mask.
    let pos: Vec<usize> = caps
        .iter()
        .map(|c| {
            rec.captures
                .iter()
                .position(|r| r.index == c.index)
                .unwrap_or(0)
        })
        .collect();
    let mut masks: Vec<Mask> = pos.iter().map(|&p| motion[p].clone()).collect();
    for (c, m) in caps.iter().zip(&masks) {
        if m.count() == 0 {
            return Err(HydraError::Input(format!(
                "{} configuration {}: nothing moved in front of the background",
                rec.source, c.index
            )));
        }
    }
    let joints: Vec<Vec<f64>> = caps
        .iter()
        .map(|c| {
            let what = format!("{} configuration {}", rec.source, c.index);
            model
                .robot
                .joint_values(&c.joints.name, &c.joints.position, &what)
        })
        .collect::<Result<_, _>>()?;
    if let Some(sam) = sam2_segmenter(cfg)? {
        return sam2_masks(
            sam,
            cfg,
            model,
            rec,
            caps,
            &masks,
            &joints,
            &intrinsics,
            &pos,
            seed,
        );
    }
    let moving = moving_links(model, caps, 0.03)?;
    let mut theta = estimate(
        cfg,
        model,
        &with_masks(caps, &masks),
        &rec.source,
        seed,
        Some(&moving),
    )?;
    for round in 0..s.model_rounds {
        if round > 0 {
            theta = estimate(
                cfg,
                model,
                &with_masks(caps, &masks),
                &rec.source,
                seed,
                None,
            )?;
        }
        masks = pos
            .iter()
            .zip(&joints)
            .map(|(&p, q)| {
                model_mask(
                    &model.robot,
                    &model.meshes,
                    q,
                    &theta,
                    &intrinsics[p],
                    &all[p],
                    s.model_tolerance,
                )
            })
            .collect();
    }
    Ok(with_masks(caps, &masks))
}

/// SAM 2, loaded once, when it segments: `sam2` (failing to load is an error), or `auto`
/// with models configured that load (else `auto` falls back to motion with a warning).
fn sam2_segmenter(cfg: &Config) -> Result<Option<Sam2>, HydraError> {
    let load = || Sam2::load(&cfg.segment.sam2, |p| cfg.resolve(p));
    match cfg.segment.method.as_str() {
        "sam2" => load()
            .map(Some)
            .map_err(|e| HydraError::Input(e.to_string())),
        "auto" if cfg.segment.sam2.configured() => match load() {
            Ok(s) => Ok(Some(s)),
            Err(e) => {
                tracing::warn!("segment.method auto: {e}; segmenting by motion instead");
                Ok(None)
            }
        },
        _ => Ok(None),
    }
}

/// Nearest-neighbour resampling of a mask to another size (colour and depth may differ).
fn resample(m: &Mask, width: usize, height: usize) -> Mask {
    if m.width == width && m.height == height {
        return m.clone();
    }
    let mut data = vec![false; width * height];
    for y in 0..height {
        let sy = ((y as f64 + 0.5) * m.height as f64 / height as f64) as usize;
        for x in 0..width {
            let sx = ((x as f64 + 0.5) * m.width as f64 / width as f64) as usize;
            data[y * width + x] = m.data[sy.min(m.height - 1) * m.width + sx.min(m.width - 1)];
        }
    }
    Mask {
        width,
        height,
        data,
    }
}

/// SAM 2 masks: prompted from the motion masks first, then `model_rounds` (at least one) of
/// prompts from the robot projected at the latest estimate, re-registering after each.
#[allow(clippy::too_many_arguments)]
fn sam2_masks(
    mut sam: Sam2,
    cfg: &Config,
    model: &RobotModel,
    rec: &Recording,
    caps: &[&Capture],
    motion: &[Mask],
    joints: &[Vec<f64>],
    intrinsics: &[Intrinsics],
    pos: &[usize],
    seed: u64,
) -> Result<Vec<Capture>, HydraError> {
    let auto = AutoPrompt::default();
    let mut embeddings = Vec::with_capacity(caps.len());
    for c in caps {
        let what = format!("{} configuration {}: colour", rec.source, c.index);
        let color = c.color.as_ref().ok_or_else(|| {
            HydraError::Input(format!(
                "{what}: segment.method sam2 needs colour images (camera.color)"
            ))
        })?;
        let rgb = Rgb::from_image(&color.decode(&what)?, &what)
            .map_err(|e| HydraError::Input(e.to_string()))?;
        embeddings.push(
            sam.embed(&rgb)
                .map_err(|e| HydraError::Input(e.to_string()))?,
        );
    }
    let run = |sam: &mut Sam2, prompts: Vec<Option<crate::segment::sam2::Prompt>>| {
        caps.iter()
            .zip(&embeddings)
            .zip(prompts)
            .map(|((c, e), p)| {
                let p = p.ok_or_else(|| {
                    HydraError::Input(format!(
                        "{} configuration {}: no robot to prompt SAM 2 with",
                        rec.source, c.index
                    ))
                })?;
                let m = sam
                    .segment(e, &p)
                    .map_err(|x| HydraError::Input(format!("configuration {}: {x}", c.index)))?;
                let m = Mask {
                    width: m.width,
                    height: m.height,
                    data: m.data,
                };
                Ok(resample(
                    &m,
                    c.depth.width as usize,
                    c.depth.height as usize,
                ))
            })
            .collect::<Result<Vec<Mask>, HydraError>>()
    };
    let prompts = motion
        .iter()
        .zip(&embeddings)
        .map(|(m, e)| from_mask(&resample(m, e.placement.width, e.placement.height), &auto))
        .collect();
    let mut masks = run(&mut sam, prompts)?;
    for _ in 0..cfg.segment.model_rounds.max(1) {
        let theta = estimate(
            cfg,
            model,
            &with_masks(caps, &masks),
            &rec.source,
            seed,
            None,
        )?;
        let prompts = embeddings
            .iter()
            .zip(joints)
            .zip(pos)
            .map(|((e, q), &p)| {
                let (w, h) = (e.placement.width, e.placement.height);
                let ids = link_ids(&model.robot, &model.meshes, q, &theta, &intrinsics[p], w, h);
                from_projection(w, h, &ids, &auto)
            })
            .collect();
        masks = run(&mut sam, prompts)?;
    }
    Ok(with_masks(caps, &masks))
}
