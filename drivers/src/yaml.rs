//! The subset of YAML that camera calibration files use: block maps, block and flow lists,
//! plain and quoted scalars, comments. Enough for roboreg's `camera_info.yaml` (a CameraInfo
//! dumped field by field) and for ROS `camera_calibration_parsers` files.

use std::path::Path;

use crate::msg::{CameraInfo, Header, RegionOfInterest};
use crate::Error;

#[derive(Clone, Debug, PartialEq)]
pub enum Yaml {
    Scalar(String),
    List(Vec<Yaml>),
    Map(Vec<(String, Yaml)>),
}

impl Yaml {
    pub fn get(&self, key: &str) -> Option<&Yaml> {
        match self {
            Yaml::Map(m) => m.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }
}

struct Line<'a> {
    no: usize,
    indent: usize,
    text: &'a str,
}

pub fn parse(src: &str) -> Result<Yaml, String> {
    let lines: Vec<Line> = src
        .lines()
        .enumerate()
        .filter_map(|(i, l)| {
            let l = strip_comment(l);
            let t = l.trim_end();
            if t.trim().is_empty() || t.trim() == "---" || t.starts_with('%') {
                return None;
            }
            let indent = t.len() - t.trim_start().len();
            Some(Line {
                no: i + 1,
                indent,
                text: t.trim_start(),
            })
        })
        .collect();
    let mut pos = 0;
    let v = block(&lines, &mut pos, 0)?;
    if pos < lines.len() {
        return Err(format!("line {}: unexpected indentation", lines[pos].no));
    }
    Ok(v)
}

fn strip_comment(l: &str) -> &str {
    let mut quote = None;
    for (i, c) in l.char_indices() {
        match (c, quote) {
            ('"' | '\'', None) => quote = Some(c),
            (q, Some(o)) if q == o => quote = None,
            ('#', None) if i == 0 || l[..i].ends_with(' ') => return &l[..i],
            _ => {}
        }
    }
    l
}

fn block(lines: &[Line], pos: &mut usize, min_indent: usize) -> Result<Yaml, String> {
    let Some(first) = lines.get(*pos) else {
        return Ok(Yaml::Scalar(String::new()));
    };
    if first.indent < min_indent {
        return Ok(Yaml::Scalar(String::new()));
    }
    let indent = first.indent;
    if first.text.starts_with("- ") || first.text == "-" {
        let mut items = Vec::new();
        while let Some(l) = lines.get(*pos) {
            if l.indent != indent || !(l.text.starts_with("- ") || l.text == "-") {
                break;
            }
            let rest = l.text[1..].trim();
            *pos += 1;
            if rest.is_empty() {
                items.push(block(lines, pos, indent + 1)?);
            } else {
                items.push(scalar_or_flow(rest, l.no)?);
            }
        }
        return Ok(Yaml::List(items));
    }
    let mut map = Vec::new();
    while let Some(l) = lines.get(*pos) {
        if l.indent < indent {
            break;
        }
        if l.indent > indent {
            return Err(format!("line {}: unexpected indentation", l.no));
        }
        let (k, v) = l
            .text
            .split_once(':')
            .ok_or_else(|| format!("line {}: expected `key: value`", l.no))?;
        let key = unquote(k.trim()).to_string();
        let v = v.trim();
        *pos += 1;
        let value = if v.is_empty() {
            // A nested block, or a list at the same indentation as the key (valid YAML).
            match lines.get(*pos) {
                Some(n) if n.indent > indent => block(lines, pos, indent + 1)?,
                Some(n) if n.indent == indent && n.text.starts_with('-') => {
                    block(lines, pos, indent)?
                }
                _ => Yaml::Scalar(String::new()),
            }
        } else {
            scalar_or_flow(v, l.no)?
        };
        map.push((key, value));
    }
    Ok(Yaml::Map(map))
}

fn scalar_or_flow(v: &str, no: usize) -> Result<Yaml, String> {
    if let Some(inner) = v.strip_prefix('[') {
        let inner = inner
            .strip_suffix(']')
            .ok_or_else(|| format!("line {no}: unterminated `[`"))?;
        return Ok(Yaml::List(
            inner
                .split(',')
                .map(str::trim)
                .filter(|s| !s.is_empty())
                .map(|s| Yaml::Scalar(unquote(s).into()))
                .collect(),
        ));
    }
    if v.starts_with('{') {
        return Err(format!("line {no}: flow maps are not supported"));
    }
    Ok(Yaml::Scalar(unquote(v).to_string()))
}

fn unquote(s: &str) -> &str {
    for q in ['"', '\''] {
        if s.len() >= 2 && s.starts_with(q) && s.ends_with(q) {
            return &s[1..s.len() - 1];
        }
    }
    s
}

fn field<'a>(y: &'a Yaml, key: &str) -> Result<&'a Yaml, String> {
    y.get(key).ok_or_else(|| format!("missing field `{key}`"))
}

fn num<T: std::str::FromStr>(y: &Yaml, key: &str) -> Result<T, String> {
    match y {
        Yaml::Scalar(s) => s
            .parse()
            .map_err(|_| format!("field `{key}`: `{s}` is not a number")),
        _ => Err(format!("field `{key}` is not a scalar")),
    }
}

fn nums(y: &Yaml, key: &str) -> Result<Vec<f64>, String> {
    // `key: [..]`, `key: - ..`, or calibration-parser style `key: {rows, cols, data: [..]}`.
    let y = y.get("data").unwrap_or(y);
    match y {
        Yaml::List(v) => v.iter().map(|e| num(e, key)).collect(),
        _ => Err(format!("field `{key}` is not a list of numbers")),
    }
}

fn fixed<const N: usize>(y: &Yaml, key: &str) -> Result<[f64; N], String> {
    let v = nums(y, key)?;
    v.try_into()
        .map_err(|v: Vec<f64>| format!("field `{key}` has {} values, expected {N}", v.len()))
}

fn text(y: &Yaml, key: &str) -> Result<String, String> {
    match y {
        Yaml::Scalar(s) => Ok(s.clone()),
        _ => Err(format!("field `{key}` is not text")),
    }
}

/// Reads a CameraInfo from YAML: the field names of sensor_msgs/CameraInfo (`k`, `d`, ...), or
/// those of camera_calibration_parsers (`camera_matrix`, `distortion_coefficients`, ...).
pub fn camera_info_from_yaml(src: &str) -> Result<CameraInfo, String> {
    let y = parse(src)?;
    if y.get("camera_matrix").is_some() {
        let r = match y.get("rectification_matrix") {
            Some(v) => fixed(v, "rectification_matrix")?,
            None => [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        };
        let k: [f64; 9] = fixed(field(&y, "camera_matrix")?, "camera_matrix")?;
        let p = match y.get("projection_matrix") {
            Some(v) => fixed(v, "projection_matrix")?,
            None => [
                k[0], k[1], k[2], 0.0, k[3], k[4], k[5], 0.0, k[6], k[7], k[8], 0.0,
            ],
        };
        return Ok(CameraInfo {
            header: Header {
                frame_id: y
                    .get("camera_name")
                    .map(|v| text(v, "camera_name"))
                    .transpose()?
                    .unwrap_or_default(),
                ..Default::default()
            },
            width: num(field(&y, "image_width")?, "image_width")?,
            height: num(field(&y, "image_height")?, "image_height")?,
            distortion_model: y
                .get("distortion_model")
                .map(|v| text(v, "distortion_model"))
                .transpose()?
                .unwrap_or_else(|| "plumb_bob".into()),
            d: y.get("distortion_coefficients")
                .map(|v| nums(v, "distortion_coefficients"))
                .transpose()?
                .unwrap_or_default(),
            k,
            r,
            p,
            ..Default::default()
        });
    }
    let opt_u32 = |key: &str| -> Result<u32, String> {
        y.get(key)
            .map(|v| num(v, key))
            .transpose()
            .map(|v| v.unwrap_or(0))
    };
    let roi = match y.get("roi") {
        Some(r) => RegionOfInterest {
            x_offset: r
                .get("x_offset")
                .map(|v| num(v, "roi.x_offset"))
                .transpose()?
                .unwrap_or(0),
            y_offset: r
                .get("y_offset")
                .map(|v| num(v, "roi.y_offset"))
                .transpose()?
                .unwrap_or(0),
            height: r
                .get("height")
                .map(|v| num(v, "roi.height"))
                .transpose()?
                .unwrap_or(0),
            width: r
                .get("width")
                .map(|v| num(v, "roi.width"))
                .transpose()?
                .unwrap_or(0),
            do_rectify: r
                .get("do_rectify")
                .map(|v| text(v, "roi.do_rectify"))
                .transpose()?
                .is_some_and(|s| s == "true"),
        },
        None => RegionOfInterest::default(),
    };
    Ok(CameraInfo {
        header: Header {
            frame_id: y
                .get("frame_id")
                .map(|v| text(v, "frame_id"))
                .transpose()?
                .unwrap_or_default(),
            ..Default::default()
        },
        height: num(field(&y, "height")?, "height")?,
        width: num(field(&y, "width")?, "width")?,
        distortion_model: y
            .get("distortion_model")
            .map(|v| text(v, "distortion_model"))
            .transpose()?
            .unwrap_or_else(|| "plumb_bob".into()),
        d: y.get("d")
            .map(|v| nums(v, "d"))
            .transpose()?
            .unwrap_or_default(),
        k: fixed(field(&y, "k")?, "k")?,
        r: match y.get("r") {
            Some(v) => fixed(v, "r")?,
            None => [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        },
        p: match y.get("p") {
            Some(v) => fixed(v, "p")?,
            None => [0.0; 12],
        },
        binning_x: opt_u32("binning_x")?,
        binning_y: opt_u32("binning_y")?,
        roi,
    })
}

pub fn read_camera_info(path: &Path) -> Result<CameraInfo, Error> {
    let bytes = crate::read_file(path)?;
    let src = String::from_utf8(bytes).map_err(|_| Error::file(path, "not UTF-8 text"))?;
    camera_info_from_yaml(&src).map_err(|m| Error::file(path, m))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roboreg_layout() {
        let src = "binning_x: 0\nd:\n- 0.1\n- 0.0\ndistortion_model: plumb_bob\nframe_id: cam\nheight: 720\nk:\n- 900.0\n- 0.0\n- 640.0\n- 0.0\n- 901.0\n- 360.0\n- 0.0\n- 0.0\n- 1.0\nroi:\n  do_rectify: false\n  height: 0\nwidth: 1280\n";
        let ci = camera_info_from_yaml(src).unwrap();
        assert_eq!((ci.width, ci.height), (1280, 720));
        assert_eq!(ci.k[4], 901.0);
        assert_eq!(ci.d, vec![0.1, 0.0]);
        assert_eq!(ci.header.frame_id, "cam");
    }

    #[test]
    fn calibration_parser_layout() {
        let src = "image_width: 640\nimage_height: 480\ncamera_name: c # comment\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\ndistortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n";
        let ci = camera_info_from_yaml(src).unwrap();
        assert_eq!(ci.k[2], 320.0);
        assert_eq!(ci.p[6], 240.0);
    }

    #[test]
    fn errors_name_the_field() {
        let e = camera_info_from_yaml("height: 720\nwidth: 1280\nk: [1, 2]\n").unwrap_err();
        assert!(e.contains("`k`") && e.contains("expected 9"), "{e}");
        let e = camera_info_from_yaml("height: tall\n").unwrap_err();
        assert!(e.contains("height"), "{e}");
    }
}
