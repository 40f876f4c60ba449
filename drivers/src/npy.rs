//! NumPy `.npy` arrays (format versions 1-3, C order, little-endian f4 / f8 / u2).

use std::path::Path;

use crate::Error;

#[derive(Clone, Debug, PartialEq)]
pub enum NpyData {
    F32(Vec<f32>),
    F64(Vec<f64>),
    U16(Vec<u16>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Npy {
    pub shape: Vec<usize>,
    pub data: NpyData,
}

impl Npy {
    pub fn read(path: &Path) -> Result<Self, Error> {
        let bytes = crate::read_file(path)?;
        Self::parse(&bytes).map_err(|m| Error::file(path, format!("bad .npy: {m}")))
    }

    pub fn parse(b: &[u8]) -> Result<Self, String> {
        if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
            return Err("missing the \\x93NUMPY magic".into());
        }
        let (hlen, start) = match b[6] {
            1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
            2 | 3 => {
                if b.len() < 12 {
                    return Err("truncated header".into());
                }
                (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12)
            }
            v => return Err(format!("unsupported format version {v}")),
        };
        let header = b.get(start..start + hlen).ok_or("truncated header")?;
        let header = std::str::from_utf8(header).map_err(|_| "header is not text")?;
        let descr = dict_value(header, "descr").ok_or("header has no 'descr'")?;
        let descr = descr.trim_matches(|c| c == '\'' || c == '"');
        let fortran = dict_value(header, "fortran_order").ok_or("header has no 'fortran_order'")?;
        if fortran.trim() != "False" {
            return Err("Fortran-order arrays are not supported".into());
        }
        let shape_s = dict_value(header, "shape").ok_or("header has no 'shape'")?;
        let shape: Vec<usize> = shape_s
            .trim_matches(|c| c == '(' || c == ')')
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse::<usize>()
                    .map_err(|_| format!("bad shape {shape_s}"))
            })
            .collect::<Result<_, _>>()?;
        let count = shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .ok_or("shape overflows")?;
        let body = &b[start + hlen..];
        let need = |size: usize| -> Result<&[u8], String> {
            let n = count.checked_mul(size).ok_or("shape overflows")?;
            body.get(..n).ok_or_else(|| {
                format!(
                    "data has {} bytes, shape {shape:?} of {descr} needs {n}",
                    body.len()
                )
            })
        };
        let data = match descr {
            "<f4" => NpyData::F32(
                need(4)?
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
            ),
            "<f8" => NpyData::F64(
                need(8)?
                    .chunks_exact(8)
                    .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
            ),
            "<u2" => NpyData::U16(
                need(2)?
                    .chunks_exact(2)
                    .map(|c| u16::from_le_bytes(c.try_into().unwrap()))
                    .collect(),
            ),
            other => {
                return Err(format!(
                    "unsupported dtype {other} (supported: <f4, <f8, <u2)"
                ))
            }
        };
        Ok(Self { shape, data })
    }

    pub fn to_f64(&self) -> Vec<f64> {
        match &self.data {
            NpyData::F32(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::F64(v) => v.clone(),
            NpyData::U16(v) => v.iter().map(|&x| x as f64).collect(),
        }
    }

    /// Serialises as a version-1 `.npy` (for tests and tools).
    pub fn to_bytes(&self) -> Vec<u8> {
        let (descr, body): (&str, Vec<u8>) = match &self.data {
            NpyData::F32(v) => ("<f4", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            NpyData::F64(v) => ("<f8", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
            NpyData::U16(v) => ("<u2", v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        };
        let shape = match self.shape.len() {
            1 => format!("({},)", self.shape[0]),
            _ => format!(
                "({})",
                self.shape
                    .iter()
                    .map(|d| d.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
        };
        let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
        while (10 + h.len() + 1) % 64 != 0 {
            h.push(' ');
        }
        h.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(h.len() as u16).to_le_bytes());
        out.extend_from_slice(h.as_bytes());
        out.extend_from_slice(&body);
        out
    }
}

/// The value text of `'key': value` in the header's Python dict literal.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = header
        .find(&format!("'{key}'"))
        .or_else(|| header.find(&format!("\"{key}\"")))?;
    let rest = header[at + key.len() + 2..]
        .trim_start()
        .strip_prefix(':')?
        .trim_start();
    let end = if rest.starts_with('(') {
        rest.find(')')? + 1
    } else {
        rest.find([',', '}'])?
    };
    Some(&rest[..end])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_errors() {
        let a = Npy {
            shape: vec![2, 3],
            data: NpyData::F32(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.5]),
        };
        let b = a.to_bytes();
        assert_eq!(Npy::parse(&b).unwrap(), a);
        let v = Npy {
            shape: vec![7],
            data: NpyData::F64((0..7).map(|i| i as f64).collect()),
        };
        assert_eq!(Npy::parse(&v.to_bytes()).unwrap(), v);
        assert!(Npy::parse(&b[..b.len() - 1]).unwrap_err().contains("needs"));
        assert!(Npy::parse(b"hello world").unwrap_err().contains("magic"));
        let bad = String::from_utf8_lossy(&b).replace("<f4", "<c8");
        assert!(Npy::parse(bad.as_bytes()).is_err());
    }
}
