//! Camera calibration files as a `sensor_msgs/CameraInfo`, parsed as YAML 1.2 by saphyr (a
//! maintained YAML 1.2 parser that passes the YAML test suite). The producers read, each in
//! the layout its own code defines:
//! - a CameraInfo dumped field by field: `ros2 topic echo --once` of realsense-ros' or
//!   zed-ros2's camera_info (rosidl's YAML of sensor_msgs/msg/CameraInfo: `header`, `height`,
//!   `width`, `distortion_model`, `d`, `k`, `r`, `p`, `binning_x`, `binning_y`, `roi`),
//!   ROS 1's `rostopic echo` (`D`, `K`, `R`, `P`), roboreg's `camera_info.yaml`;
//! - camera_calibration_parsers (image_pipeline's `parse_yml.cpp`, what `camera_calibration`
//!   writes as ost.yaml): `image_width`, `image_height`, `camera_name`, and `camera_matrix`,
//!   `distortion_coefficients`, `rectification_matrix`, `projection_matrix` as
//!   `{rows, cols, data}`;
//! - OpenCV's FileStorage YAML (`%YAML:1.0`, matrices tagged `!!opencv-matrix` with `rows`,
//!   `cols`, `dt`, `data`), with the keys of OpenCV's camera calibration sample
//!   (samples/cpp/tutorial_code/calib3d/camera_calibration/camera_calibration.cpp:
//!   `image_width`, `image_height`, `camera_matrix`, `distortion_coefficients`);
//! - Kalibr's camchain (the "YAML formats" page of Kalibr's wiki): `cam0: {camera_model:
//!   pinhole, intrinsics: [fu, fv, pu, pv], distortion_model: radtan | equidistant | none,
//!   distortion_coeffs, resolution: [w, h]}`.
//!
//! Anchors, aliases and YAML 1.1 merge keys (`<<: *base`) of hand edits are resolved.

use std::path::Path;

use saphyr::{LoadableYamlNode, Scalar, Yaml};

use crate::msg::{CameraInfo, Header, RegionOfInterest};
use crate::Error;

/// Camera files are small: anything larger is not one.
const MAX_FILE: u64 = 1 << 20;
/// Merge keys followed at most this deep (a merge of a merge ...).
const MAX_MERGE_DEPTH: usize = 16;

const IDENTITY: [f64; 9] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];

/// A YAML node with the path that led to it (for errors: "field `camera_matrix.data`").
struct Node<'a, 'y> {
    y: &'a Yaml<'y>,
    path: String,
}

/// The node without its tags (`!!opencv-matrix`, `!!float`, ...).
fn untagged<'a, 'y>(mut y: &'a Yaml<'y>) -> &'a Yaml<'y> {
    while let Yaml::Tagged(_, inner) = y {
        y = inner;
    }
    y
}

/// `key` in the mapping `y`, looked up in its merge keys (`<<`) too.
fn lookup<'a, 'y>(y: &'a Yaml<'y>, key: &str, depth: usize) -> Option<&'a Yaml<'y>> {
    let y = untagged(y);
    if let Some(v) = y.as_mapping_get(key) {
        return Some(v);
    }
    if depth >= MAX_MERGE_DEPTH {
        return None;
    }
    match untagged(y.as_mapping_get("<<")?) {
        Yaml::Sequence(bases) => bases.iter().find_map(|b| lookup(b, key, depth + 1)),
        base => lookup(base, key, depth + 1),
    }
}

impl<'a, 'y> Node<'a, 'y> {
    /// The path of `key` below this node.
    fn child_path(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    /// The first of `keys` that `self` holds.
    fn get(&self, keys: &[&str]) -> Option<Node<'a, 'y>> {
        keys.iter().find_map(|k| {
            lookup(self.y, k, 0).map(|y| Node {
                y,
                path: self.child_path(k),
            })
        })
    }

    /// The first of `keys`, or an error naming the first.
    fn need(&self, keys: &[&str]) -> Result<Node<'a, 'y>, String> {
        self.get(keys)
            .ok_or_else(|| format!("missing field `{}`", self.child_path(keys[0])))
    }

    /// `f` of the first of `keys`, None when none is there.
    fn opt<T>(
        &self,
        keys: &[&str],
        f: impl Fn(&Node) -> Result<T, String>,
    ) -> Result<Option<T>, String> {
        self.get(keys).map(|n| f(&n)).transpose()
    }

    fn num(&self) -> Result<f64, String> {
        match untagged(self.y) {
            Yaml::Value(Scalar::Integer(i)) => Ok(*i as f64),
            Yaml::Value(Scalar::FloatingPoint(f)) => Ok(f.into_inner()),
            // A quoted number ("500.0") is still the number a hand edit meant.
            Yaml::Value(Scalar::String(s)) => s
                .trim()
                .parse()
                .map_err(|_| format!("field `{}`: `{s}` is not a number", self.path)),
            _ => Err(format!("field `{}` is not a number", self.path)),
        }
    }

    fn uint(&self) -> Result<u32, String> {
        let bad = |v: &dyn std::fmt::Display| {
            format!(
                "field `{}`: {v} is not a whole number from 0 to {}",
                self.path,
                u32::MAX
            )
        };
        match untagged(self.y) {
            Yaml::Value(Scalar::Integer(i)) => u32::try_from(*i).map_err(|_| bad(i)),
            Yaml::Value(Scalar::String(s)) => s.trim().parse().map_err(|_| bad(s)),
            _ => Err(format!("field `{}` is not a whole number", self.path)),
        }
    }

    fn text(&self) -> Result<String, String> {
        match untagged(self.y) {
            Yaml::Value(Scalar::String(s)) => Ok(s.to_string()),
            Yaml::Value(Scalar::Integer(i)) => Ok(i.to_string()),
            Yaml::Value(Scalar::Null) => Ok(String::new()),
            _ => Err(format!("field `{}` is not text", self.path)),
        }
    }

    fn boolean(&self) -> Result<bool, String> {
        match untagged(self.y) {
            Yaml::Value(Scalar::Boolean(b)) => Ok(*b),
            Yaml::Value(Scalar::Integer(i @ (0 | 1))) => Ok(*i == 1),
            _ => Err(format!("field `{}` is not true or false", self.path)),
        }
    }

    /// A list of numbers: `[..]`, `- ..`, or a matrix `{rows, cols, data: [..]}` (camera
    /// calibration parsers, OpenCV's `!!opencv-matrix`) whose size is checked against its data.
    fn nums(&self) -> Result<Vec<f64>, String> {
        let Some(data) = self.get(&["data"]) else {
            if untagged(self.y).is_mapping() {
                return Err(format!("field `{}` is a mapping without `data`", self.path));
            }
            return self.list();
        };
        let v = data.list()?;
        if let (Some(r), Some(c)) = (self.get(&["rows"]), self.get(&["cols"])) {
            let (r, c) = (r.uint()?, c.uint()?);
            if u64::from(r) * u64::from(c) != v.len() as u64 {
                return Err(format!(
                    "field `{}`: a {r} x {c} matrix with {} values",
                    self.path,
                    v.len()
                ));
            }
        }
        Ok(v)
    }

    fn list(&self) -> Result<Vec<f64>, String> {
        match untagged(self.y) {
            Yaml::Sequence(v) => v
                .iter()
                .enumerate()
                .map(|(i, y)| {
                    Node {
                        y,
                        path: format!("{}[{i}]", self.path),
                    }
                    .num()
                })
                .collect(),
            _ => Err(format!("field `{}` is not a list of numbers", self.path)),
        }
    }

    fn fixed<const N: usize>(&self) -> Result<[f64; N], String> {
        let v = self.nums()?;
        v.try_into().map_err(|v: Vec<f64>| {
            format!("field `{}` has {} values, expected {N}", self.path, v.len())
        })
    }
}

/// The first non-empty document (`ros2 topic echo` ends each message with `---`).
fn root<'a, 'y>(docs: &'a [Yaml<'y>]) -> Result<Node<'a, 'y>, String> {
    let y = docs
        .iter()
        .find(|d| !matches!(untagged(d), Yaml::Value(Scalar::Null)))
        .ok_or("the file holds no YAML document")?;
    if !untagged(y).is_mapping() {
        return Err("the document is not a mapping of fields".into());
    }
    Ok(Node {
        y,
        path: String::new(),
    })
}

/// P from K when a file has no projection matrix.
fn projection_of(k: &[f64; 9]) -> [f64; 12] {
    [
        k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
    ]
}

/// The ROS distortion model of an OpenCV coefficient vector (by its length).
fn opencv_model(d: &[f64], path: &str) -> Result<String, String> {
    match d.len() {
        0 | 4 | 5 => Ok("plumb_bob".into()),
        8 => Ok("rational_polynomial".into()),
        n => Err(format!(
            "field `{path}`: {n} coefficients (OpenCV's thin-prism or tilted model) have no ROS \
             distortion model; give 4, 5 or 8"
        )),
    }
}

/// camera_calibration_parsers' and OpenCV FileStorage's layout.
fn calibration_parser(n: &Node) -> Result<CameraInfo, String> {
    let k: [f64; 9] = n.need(&["camera_matrix"])?.fixed()?;
    let d = n
        .opt(&["distortion_coefficients"], |v| v.nums())?
        .unwrap_or_default();
    // OpenCV's calibration sample says `fisheye_model: 1` for its 4-coefficient fisheye.
    let fisheye = n.opt(&["fisheye_model"], |v| v.uint())? == Some(1);
    let model = match n.opt(&["distortion_model"], |v| v.text())? {
        Some(m) => m,
        None if fisheye && d.len() == 4 => "equidistant".into(),
        None => opencv_model(&d, "distortion_coefficients")?,
    };
    Ok(CameraInfo {
        header: Header {
            frame_id: n.opt(&["camera_name"], |v| v.text())?.unwrap_or_default(),
            ..Default::default()
        },
        width: n.need(&["image_width"])?.uint()?,
        height: n.need(&["image_height"])?.uint()?,
        distortion_model: model,
        d,
        k,
        r: n.opt(&["rectification_matrix"], |v| v.fixed())?
            .unwrap_or(IDENTITY),
        p: n.opt(&["projection_matrix"], |v| v.fixed())?
            .unwrap_or(projection_of(&k)),
        ..Default::default()
    })
}

/// A CameraInfo dumped field by field (ROS 2 lower-case, ROS 1 upper-case matrices).
fn camera_info_dump(n: &Node) -> Result<CameraInfo, String> {
    let k: [f64; 9] = n.need(&["k", "K"])?.fixed()?;
    let frame_id = match n.get(&["header"]) {
        Some(h) => h.opt(&["frame_id"], |v| v.text())?,
        None => None,
    };
    let frame_id = match frame_id {
        Some(f) => f,
        None => n.opt(&["frame_id"], |v| v.text())?.unwrap_or_default(),
    };
    let roi = match n.get(&["roi"]) {
        Some(r) => {
            let u = |key: &str| r.opt(&[key], |v| v.uint()).map(|v| v.unwrap_or(0));
            RegionOfInterest {
                x_offset: u("x_offset")?,
                y_offset: u("y_offset")?,
                height: u("height")?,
                width: u("width")?,
                do_rectify: r.opt(&["do_rectify"], |v| v.boolean())?.unwrap_or(false),
            }
        }
        None => RegionOfInterest::default(),
    };
    Ok(CameraInfo {
        header: Header {
            frame_id,
            ..Default::default()
        },
        height: n.need(&["height"])?.uint()?,
        width: n.need(&["width"])?.uint()?,
        distortion_model: n
            .opt(&["distortion_model"], |v| v.text())?
            .unwrap_or_else(|| "plumb_bob".into()),
        d: n.opt(&["d", "D"], |v| v.nums())?.unwrap_or_default(),
        k,
        r: n.opt(&["r", "R"], |v| v.fixed())?.unwrap_or(IDENTITY),
        p: n.opt(&["p", "P"], |v| v.fixed())?
            .unwrap_or(projection_of(&k)),
        binning_x: n.opt(&["binning_x"], |v| v.uint())?.unwrap_or(0),
        binning_y: n.opt(&["binning_y"], |v| v.uint())?.unwrap_or(0),
        roi,
    })
}

/// Kalibr's camchain: exactly one camera (`cam0`), pinhole.
fn kalibr(root: &Node) -> Result<CameraInfo, String> {
    let Yaml::Mapping(m) = untagged(root.y) else {
        return Err("the document is not a mapping of fields".into());
    };
    let cams: Vec<String> = m
        .keys()
        .filter_map(|k| match untagged(k) {
            Yaml::Value(Scalar::String(s))
                if s.strip_prefix("cam")
                    .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit())) =>
            {
                Some(s.to_string())
            }
            _ => None,
        })
        .collect();
    if cams.len() != 1 {
        return Err(format!(
            "a Kalibr camchain with {} cameras ({}): keep the one to calibrate in the file",
            cams.len(),
            cams.join(", ")
        ));
    }
    let name = &cams[0];
    let n = root.need(&[name.as_str()])?;
    if let Some(model) = n.opt(&["camera_model"], |v| v.text())? {
        if model != "pinhole" {
            return Err(format!(
                "field `{name}.camera_model`: `{model}` (only pinhole cameras have a CameraInfo)"
            ));
        }
    }
    let [fu, fv, pu, pv]: [f64; 4] = n.need(&["intrinsics"])?.fixed()?;
    let [w, h]: [f64; 2] = n.need(&["resolution"])?.fixed()?;
    let size = |v: f64, what: &str| {
        if v.fract() == 0.0 && (1.0..=f64::from(u32::MAX)).contains(&v) {
            Ok(v as u32)
        } else {
            Err(format!(
                "field `{name}.resolution`: {what} {v:?} is not a size"
            ))
        }
    };
    let coeffs = n
        .opt(&["distortion_coeffs"], |v| v.nums())?
        .unwrap_or_default();
    let model = n
        .opt(&["distortion_model"], |v| v.text())?
        .unwrap_or_else(|| "none".into());
    let (distortion_model, d) = match (model.as_str(), coeffs.len()) {
        ("radtan", 4) => (
            "plumb_bob",
            vec![coeffs[0], coeffs[1], coeffs[2], coeffs[3], 0.0],
        ),
        ("equidistant", 4) => ("equidistant", coeffs),
        ("none", 0) => ("plumb_bob", vec![0.0; 5]),
        (m, c) => {
            return Err(format!(
                "field `{name}.distortion_model`: `{m}` with {c} coefficients (read: radtan or \
                 equidistant with 4, none with 0)"
            ))
        }
    };
    let k = [fu, 0.0, pu, 0.0, fv, pv, 0.0, 0.0, 1.0];
    Ok(CameraInfo {
        header: Header {
            frame_id: name.clone(),
            ..Default::default()
        },
        width: size(w, "width")?,
        height: size(h, "height")?,
        distortion_model: distortion_model.into(),
        d,
        k,
        r: IDENTITY,
        p: projection_of(&k),
        ..Default::default()
    })
}

/// Reads a CameraInfo from any of the producers' layouts (see the module's documentation).
pub fn camera_info_from_yaml(src: &str) -> Result<CameraInfo, String> {
    let docs = Yaml::load_from_str(src).map_err(|e| {
        let m = e.marker();
        format!("line {} column {}: {}", m.line(), m.col() + 1, e.info())
    })?;
    let n = root(&docs)?;
    if n.get(&["camera_matrix"]).is_some() {
        calibration_parser(&n)
    } else if n.get(&["k", "K"]).is_some() {
        camera_info_dump(&n)
    } else if n.get(&["cam0"]).is_some() {
        kalibr(&n)
    } else {
        Err(
            "no camera matrix: neither `k` / `K` (a CameraInfo), `camera_matrix` (camera \
             calibration parsers, OpenCV) nor `cam0` (Kalibr)"
                .into(),
        )
    }
}

/// Reads the camera file at `path`; errors name the file, and the field or line.
pub fn read_camera_info(path: &Path) -> Result<CameraInfo, Error> {
    let bytes = crate::read_bounded(path, MAX_FILE)?;
    let src = String::from_utf8(bytes).map_err(|_| Error::file(path, "not UTF-8 text"))?;
    camera_info_from_yaml(&src).map_err(|m| Error::file(path, m))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixture(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/camera_files")
            .join(name)
    }

    /// Every producer's file of the same camera reads as the same CameraInfo (the frame name
    /// aside: each producer names the camera its own way).
    #[test]
    fn every_producer_reads_as_the_same_camera_info() {
        let files = [
            "realsense_ros2_echo.yaml",
            "ros1_rostopic_echo.yaml",
            "camera_calibration_ost.yaml",
            "opencv_calibration_sample.yml",
            "kalibr_camchain.yaml",
            "roboreg_camera_info.yaml",
            "hand_edited.yaml",
        ];
        let want = CameraInfo {
            width: 640,
            height: 480,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, -0.2, 0.001, 0.002, 0.0],
            k: [615.3, 0.0, 323.9, 0.0, 615.7, 238.6, 0.0, 0.0, 1.0],
            r: IDENTITY,
            p: [
                615.3, 0.0, 323.9, 0.0, 0.0, 615.7, 238.6, 0.0, 0.0, 0.0, 1.0, 0.0,
            ],
            ..Default::default()
        };
        for f in files {
            let mut got = read_camera_info(&fixture(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
            let frame = std::mem::take(&mut got.header.frame_id);
            assert_eq!(got, want, "{f}");
            let frame_want = match f {
                "camera_calibration_ost.yaml" => "narrow_stereo",
                "kalibr_camchain.yaml" => "cam0",
                "hand_edited.yaml" => "d435 # colour",
                "opencv_calibration_sample.yml" => "",
                _ => "camera_color_optical_frame",
            };
            assert_eq!(frame, frame_want, "{f}");
        }
    }

    #[test]
    fn opencv_models_follow_the_coefficients() {
        let src = |d: &str, extra: &str| {
            format!(
                "%YAML:1.0\n---\nimage_width: 8\nimage_height: 6\n{extra}camera_matrix: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 5., 0., 4., 0., 5., 3., 0., 0., 1. ]\ndistortion_coefficients: !!opencv-matrix\n   rows: 1\n   cols: {}\n   dt: d\n   data: [ {d} ]\n",
                d.split(',').count()
            )
        };
        let ci = camera_info_from_yaml(&src("1, 2, 3, 4, 5, 6, 7, 8", "")).unwrap();
        assert_eq!(ci.distortion_model, "rational_polynomial");
        assert_eq!(ci.d.len(), 8);
        let ci = camera_info_from_yaml(&src("1, 2, 3, 4", "fisheye_model: 1\n")).unwrap();
        assert_eq!(ci.distortion_model, "equidistant");
        let e = camera_info_from_yaml(&src("1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14", ""))
            .unwrap_err();
        assert!(
            e.contains("distortion_coefficients") && e.contains("14"),
            "{e}"
        );
    }

    #[test]
    fn kalibr_cameras_and_models() {
        let two = "cam0:\n  intrinsics: [1, 1, 1, 1]\n  resolution: [2, 2]\ncam1:\n  intrinsics: [1, 1, 1, 1]\n  resolution: [2, 2]\n";
        let e = camera_info_from_yaml(two).unwrap_err();
        assert!(e.contains("cam0, cam1"), "{e}");
        let fish = "cam0:\n  camera_model: pinhole\n  distortion_model: equidistant\n  distortion_coeffs: [0.1, 0.2, 0.3, 0.4]\n  intrinsics: [500, 501, 320, 240]\n  resolution: [640, 480]\n";
        let ci = camera_info_from_yaml(fish).unwrap();
        assert_eq!(ci.distortion_model, "equidistant");
        assert_eq!(ci.d, vec![0.1, 0.2, 0.3, 0.4]);
        let omni =
            "cam0:\n  camera_model: omni\n  intrinsics: [1, 1, 1, 1, 1]\n  resolution: [2, 2]\n";
        let e = camera_info_from_yaml(omni).unwrap_err();
        assert!(e.contains("cam0.camera_model") && e.contains("omni"), "{e}");
        let half = "cam0:\n  intrinsics: [1, 1, 1, 1]\n  resolution: [640.5, 480]\n";
        let e = camera_info_from_yaml(half).unwrap_err();
        assert!(e.contains("cam0.resolution"), "{e}");
    }

    #[test]
    fn errors_name_the_field_or_the_line() {
        let cases: &[(&str, &[&str])] = &[
            ("height: 720\nwidth: 1280\nk: [1, 2]\n", &["`k`", "expected 9"]),
            ("height: tall\nwidth: 2\nk: [1,2,3,4,5,6,7,8,9]\n", &["`height`", "tall"]),
            ("height: -1\nwidth: 2\nk: [1,2,3,4,5,6,7,8,9]\n", &["`height`", "-1"]),
            ("height: 1\nwidth: 2\nk: [1,2,x,4,5,6,7,8,9]\n", &["`k[2]`", "`x`"]),
            ("width: 2\nk: [1,2,3,4,5,6,7,8,9]\n", &["missing field `height`"]),
            (
                "image_width: 2\nimage_height: 2\ncamera_matrix: {rows: 3, cols: 3, data: [1, 2]}\n",
                &["`camera_matrix`", "3 x 3", "2 values"],
            ),
            (
                "image_width: 2\nimage_height: 2\ncamera_matrix: {rows: 3, cols: 3}\n",
                &["`camera_matrix`", "without `data`"],
            ),
            ("height: 1\nroi: {do_rectify: maybe}\nwidth: 1\nk: [1,2,3,4,5,6,7,8,9]\n", &["`roi.do_rectify`"]),
            ("k: [1, 2\nheight: 3\n", &["line 2"]),
            ("a: 1\na: 2\n", &["line"]),
            ("- 1\n- 2\n", &["not a mapping"]),
            ("", &["no YAML document"]),
            ("colour: red\n", &["no camera matrix"]),
        ];
        for (src, want) in cases {
            let e = camera_info_from_yaml(src).unwrap_err();
            for w in *want {
                assert!(e.contains(w), "{src:?}: {e} (wanted {w})");
            }
        }
    }

    /// Hostile files end in an error, not in a stack overflow or an exhausted memory.
    #[test]
    fn hostile_yaml_is_an_error() {
        let deep = "[".repeat(200_000);
        assert!(camera_info_from_yaml(&deep).is_err());
        let deep_map = "a:\n b:\n".to_string() + &"{c: ".repeat(100_000);
        assert!(camera_info_from_yaml(&deep_map).is_err());
        // A billion laughs: nine levels of ten aliases each.
        let mut laughs = String::from("a0: &a0 [lol]\n");
        for i in 1..10 {
            let prev = format!("*a{}", i - 1);
            laughs += &format!("a{i}: &a{i} [{}]\n", [prev.as_str(); 10].join(", "));
        }
        let e = camera_info_from_yaml(&laughs).unwrap_err();
        assert!(!e.is_empty());
        // Merge keys that refer back to themselves cannot be written (an alias needs its
        // anchor first); a long chain of merges is followed only so deep.
        let mut chain = String::from("m0: &m0 {x: 1}\n");
        for i in 1..40 {
            chain += &format!("m{i}: &m{i} {{<<: *m{}}}\n", i - 1);
        }
        chain += "<<: *m39\n";
        let e = camera_info_from_yaml(&chain).unwrap_err();
        assert!(e.contains("no camera matrix"), "{e}");
    }

    #[test]
    fn a_file_too_large_or_not_text_is_an_error_naming_it() {
        let dir = std::env::temp_dir().join(format!("hydra-yaml-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let big = dir.join("big.yaml");
        std::fs::write(&big, vec![b' '; (MAX_FILE + 1) as usize]).unwrap();
        let e = read_camera_info(&big).unwrap_err().to_string();
        assert!(e.contains("big.yaml"), "{e}");
        let bin = dir.join("binary.yaml");
        std::fs::write(&bin, [0xff, 0xfe, 0x00, 0x80]).unwrap();
        let e = read_camera_info(&bin).unwrap_err().to_string();
        assert!(e.contains("binary.yaml") && e.contains("UTF-8"), "{e}");
        let bad = dir.join("bad.yaml");
        std::fs::write(&bad, "height: 1\nwidth: 1\nk: [1]\n").unwrap();
        let e = read_camera_info(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.yaml") && e.contains("`k`"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
