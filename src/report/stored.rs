//! What a result read back from disk must hold before Hydra uses it (publishes it on
//! /tf_static, plans from it, gates a new result against it, takes corrections from it): the
//! file may have been edited by hand, copied from a refused result or damaged.

use crate::report::eye_in_hand::EyeInHandResult;
use crate::report::{isometry, matrix_rows, CalibrationResult};

/// Farthest a camera may be from its parent frame (m).
const MAX_RANGE_M: f64 = 100.0;
/// How far a quaternion's norm may be from 1 (it is normalised when used).
const UNIT_TOLERANCE: f64 = 1e-3;
/// How far `T_parent_child` may be from the translation and quaternion (m, and rotation
/// entries: 1 mm, about 0.06°): more than a value typed to four decimals, less than an edit.
const MATRIX_TOLERANCE: f64 = 1e-3;
/// Longest frame name.
const MAX_FRAME: usize = 256;

/// A stored result of either kind.
pub trait Stored {
    /// `Ok` when the result can be used, else what is wrong with it.
    fn check(&self) -> Result<(), String>;
}

/// The fields every stored result has, as they were read.
struct Fields<'a> {
    parent_frame: &'a str,
    child_frame: &'a str,
    matrix: &'a [[f64; 4]; 4],
    translation_m: &'a [f64; 3],
    quaternion_xyzw: &'a [f64; 4],
    stddev_mm: &'a [f64; 3],
    stddev_deg: &'a [f64; 3],
    refused: &'a [String],
}

fn frame(key: &str, name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > MAX_FRAME {
        return Err(format!(
            "`{key}` must be 1 to {MAX_FRAME} bytes, is {}",
            name.len()
        ));
    }
    if name.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(format!(
            "`{key}` {name:?} holds a space or a control character"
        ));
    }
    Ok(())
}

fn check(f: &Fields) -> Result<(), String> {
    if let Some(first) = f.refused.first() {
        return Err(format!(
            "it is a refused result ({} reasons, the first: {first})",
            f.refused.len()
        ));
    }
    frame("parent_frame", f.parent_frame)?;
    frame("child_frame", f.child_frame)?;
    let t = f.translation_m;
    if !t.iter().all(|v| v.is_finite()) || t.iter().map(|v| v * v).sum::<f64>().sqrt() > MAX_RANGE_M
    {
        return Err(format!(
            "`translation_m` {t:?} is not a finite point within {MAX_RANGE_M} m"
        ));
    }
    let q = f.quaternion_xyzw;
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(q.iter().all(|v| v.is_finite()) && (norm - 1.0).abs() <= UNIT_TOLERANCE) {
        return Err(format!(
            "`quaternion_xyzw` {q:?} is not a unit quaternion (norm {norm:?})"
        ));
    }
    let expected = matrix_rows(&isometry(t, q));
    let off = f
        .matrix
        .iter()
        .flatten()
        .zip(expected.iter().flatten())
        .map(|(a, b)| (a - b).abs())
        .fold(
            0.0,
            |m: f64, d| if d.is_nan() { f64::INFINITY } else { m.max(d) },
        );
    if off > MATRIX_TOLERANCE {
        return Err(format!(
            "`T_parent_child` disagrees with `translation_m` and `quaternion_xyzw` (by {off:?})"
        ));
    }
    for (key, s) in [("stddev_mm", f.stddev_mm), ("stddev_deg", f.stddev_deg)] {
        if !s.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(format!("`{key}` {s:?} are not stddevs (finite, 0 or more)"));
        }
    }
    Ok(())
}

impl Stored for CalibrationResult {
    fn check(&self) -> Result<(), String> {
        check(&Fields {
            parent_frame: &self.parent_frame,
            child_frame: &self.child_frame,
            matrix: &self.t_parent_child,
            translation_m: &self.translation_m,
            quaternion_xyzw: &self.quaternion_xyzw,
            stddev_mm: &self.stddev_mm,
            stddev_deg: &self.stddev_deg,
            refused: &self.refused,
        })
    }
}

impl Stored for EyeInHandResult {
    fn check(&self) -> Result<(), String> {
        check(&Fields {
            parent_frame: &self.parent_frame,
            child_frame: &self.child_frame,
            matrix: &self.t_parent_child,
            translation_m: &self.translation_m,
            quaternion_xyzw: &self.quaternion_xyzw,
            stddev_mm: &self.stddev_mm,
            stddev_deg: &self.stddev_deg,
            refused: &self.refused,
        })
    }
}

/// Largest result file read (a result with its per-configuration entries is a few kB).
const MAX_FILE: u64 = 16 << 20;

/// Why a stored result was not read.
#[derive(Debug)]
pub enum Unread {
    /// There is no file at the path.
    Absent,
    /// The file is there but cannot be used: what is wrong, naming the file.
    Unusable(String),
}

impl std::fmt::Display for Unread {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Unread::Absent => f.write_str("there is no result file"),
            Unread::Unusable(why) => f.write_str(why),
        }
    }
}

/// The result in the file at `path`, read (bounded) and checked.
pub fn read<T: serde::de::DeserializeOwned + Stored>(path: &std::path::Path) -> Result<T, Unread> {
    match drivers::read_bounded(path, MAX_FILE) {
        Ok(bytes) => parse(&bytes, &path.display().to_string()).map_err(Unread::Unusable),
        Err(_) if !path.exists() => Err(Unread::Absent),
        Err(e) => Err(Unread::Unusable(format!(
            "{}: {}",
            path.display(),
            e.reason()
        ))),
    }
}

/// A result read from `bytes` (the file at `what`) and checked.
pub fn parse<T: serde::de::DeserializeOwned + Stored>(
    bytes: &[u8],
    what: &str,
) -> Result<T, String> {
    let r: T = serde_json::from_slice(bytes)
        .map_err(|e| format!("{what} is not a Hydra result of this kind: {e}"))?;
    r.check().map_err(|e| format!("{what}: {e}"))?;
    Ok(r)
}
