//! roboreg's sample-folder layout: `img_N.png` / `left_image_N.png`, `depth_N.npy` (float32
//! metres), `mask_*N.png`, `joint_state(s)_N.npy` (positions in URDF chain order),
//! `camera_info.yaml`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::capture::{Capture, Recording};
use crate::image_data::{read_image_file, ImageData};
use crate::msg::{CompressedImage, Header, Image, JointState, Time};
use crate::npy::{Npy, NpyData};
use crate::yaml::read_camera_info;
use crate::Error;

/// File-name patterns: `{}` stands for the sample number, `*` for any text (`[camera.folder]`
/// of the config).
#[derive(Clone, Debug, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FolderPatterns {
    pub color: Vec<String>,
    pub depth: Vec<String>,
    pub mask: Vec<String>,
    pub joints: Vec<String>,
    pub camera_info: String,
}

impl Default for FolderPatterns {
    fn default() -> Self {
        let v = |s: &[&str]| s.iter().map(|x| x.to_string()).collect();
        Self {
            color: v(&["img_{}.png", "left_image_{}.png"]),
            depth: v(&["depth_{}.npy"]),
            mask: v(&["mask_*{}.png"]),
            joints: v(&["joint_state_{}.npy", "joint_states_{}.npy"]),
            camera_info: "camera_info.yaml".into(),
        }
    }
}

/// The sample number if `name` matches `pattern` (`prefix{}suffix`, `*` wildcards in the prefix).
pub fn match_pattern(pattern: &str, name: &str) -> Option<usize> {
    let (pre, suf) = pattern.split_once("{}")?;
    let stem = name.strip_suffix(suf)?;
    let digits = stem.len() - stem.trim_end_matches(|c: char| c.is_ascii_digit()).len();
    if digits == 0 {
        return None;
    }
    let (head, num) = stem.split_at(stem.len() - digits);
    glob(pre, head).then(|| num.parse().ok()).flatten()
}

fn glob(p: &str, s: &str) -> bool {
    match p.split_once('*') {
        None => p == s,
        Some((a, rest)) => {
            let Some(s) = s.strip_prefix(a) else {
                return false;
            };
            (0..=s.len())
                .filter(|&i| s.is_char_boundary(i))
                .any(|i| glob(rest, &s[i..]))
        }
    }
}

fn index_files(dir: &Path, patterns: &[String]) -> Result<BTreeMap<usize, PathBuf>, Error> {
    let mut out = BTreeMap::new();
    let rd = std::fs::read_dir(dir).map_err(|e| Error::file(dir, e))?;
    let mut names: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter_map(|e| e.file_name().into_string().ok())
        .collect();
    names.sort();
    for p in patterns {
        for n in &names {
            if let Some(i) = match_pattern(p, n) {
                out.entry(i).or_insert_with(|| dir.join(n));
            }
        }
    }
    Ok(out)
}

/// Reads a roboreg sample folder. `joint_names` name the positions of `joint_state_N.npy`
/// (roboreg stores them in the URDF's chain order). Samples are taken in number order.
pub fn read_folder(
    dir: &Path,
    pat: &FolderPatterns,
    joint_names: &[String],
    use_mask: bool,
) -> Result<Recording, Error> {
    let info_path = dir.join(&pat.camera_info);
    let info = read_camera_info(&info_path)?;
    let depths = index_files(dir, &pat.depth)?;
    if depths.is_empty() {
        return Err(Error::file(
            dir,
            format!("no depth files matching {:?}", pat.depth),
        ));
    }
    let joints = index_files(dir, &pat.joints)?;
    let masks = index_files(dir, &pat.mask)?;
    let colors = index_files(dir, &pat.color)?;
    let mut captures = Vec::new();
    let mut skipped = Vec::new();
    for (&n, depth_path) in &depths {
        let Some(jp) = joints.get(&n) else {
            skipped.push(format!(
                "sample {n}: no joint-state file matching {:?}",
                pat.joints
            ));
            continue;
        };
        let mask = match (use_mask, masks.get(&n)) {
            (true, Some(p)) => Some(ImageData::Raw(read_image_file(p)?)),
            (true, None) => {
                skipped.push(format!("sample {n}: no mask file matching {:?}", pat.mask));
                continue;
            }
            (false, _) => None,
        };
        let q = Npy::read(jp)?.to_f64();
        if q.len() != joint_names.len() {
            return Err(Error::file(
                jp,
                format!(
                    "holds {} joint positions, the robot has {} joints",
                    q.len(),
                    joint_names.len()
                ),
            ));
        }
        let d = Npy::read(depth_path)?;
        let NpyData::F32(values) = &d.data else {
            return Err(Error::file(depth_path, "depth must be float32 metres"));
        };
        if d.shape.len() != 2 {
            return Err(Error::file(
                depth_path,
                format!("depth must be 2-D, has shape {:?}", d.shape),
            ));
        }
        let stamp = Time {
            sec: n as i32,
            nanosec: 0,
        };
        let header = Header {
            stamp,
            frame_id: info.header.frame_id.clone(),
        };
        let (h, w) = (d.shape[0] as u32, d.shape[1] as u32);
        let depth = Image {
            header: header.clone(),
            height: h,
            width: w,
            encoding: "32FC1".into(),
            is_bigendian: false,
            step: w * 4,
            data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        };
        let color = match colors.get(&n) {
            Some(p) => Some(ImageData::Compressed(CompressedImage {
                header: header.clone(),
                format: "png".into(),
                data: crate::read_file(p)?,
            })),
            None => None,
        };
        let mut camera_info = info.clone();
        camera_info.header = header.clone();
        captures.push(Capture {
            index: captures.len(),
            stamp,
            joints: JointState {
                header,
                name: joint_names.to_vec(),
                position: q,
                ..Default::default()
            },
            depth,
            camera_info,
            color,
            mask: mask.map(|m| match m {
                ImageData::Raw(mut i) => {
                    i.header.stamp = stamp;
                    ImageData::Raw(i)
                }
                other => other,
            }),
        });
    }
    Ok(Recording {
        source: dir.display().to_string(),
        captures,
        skipped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns() {
        assert_eq!(
            match_pattern("mask_*{}.png", "mask_sam2_img_10.png"),
            Some(10)
        );
        assert_eq!(match_pattern("img_{}.png", "img_3.png"), Some(3));
        assert_eq!(match_pattern("img_{}.png", "left_img_3.png"), None);
        assert_eq!(
            match_pattern("joint_state_{}.npy", "joint_states_3.npy"),
            None
        );
        assert_eq!(match_pattern("depth_{}.npy", "depth_.npy"), None);
    }
}
