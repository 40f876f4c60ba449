//! NumPy `.npy` arrays through npyz: format versions 1-3, f4 / f8 / u2 of either byte order,
//! C or Fortran order, bounded before npyz allocates.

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

/// The largest header a `.npy` may declare (numpy writes a few hundred bytes).
const MAX_HEADER: usize = 1 << 16;

impl Npy {
    pub fn read(path: &Path) -> Result<Self, Error> {
        let bytes = crate::read_file(path)?;
        Self::parse(&bytes).map_err(|m| Error::file(path, format!("bad .npy: {m}")))
    }

    /// Reads a `.npy` (format versions 1-3; little- or big-endian f4, f8, u2; C or Fortran
    /// order, returned in C order) through npyz, after checking what npyz would trust: the
    /// header's declared length against the file, the shape's element count against overflow
    /// and the data's length against the shape (before anything of that size is allocated).
    pub fn parse(b: &[u8]) -> Result<Self, String> {
        let (header, data_start) = header_text(b)?;
        check_brackets(header)?;
        check_tuples(header)?;
        let file = npyz::NpyFile::new(b).map_err(|e| e.to_string())?;
        let shape: Vec<usize> = file
            .shape()
            .iter()
            .map(|&d| usize::try_from(d).map_err(|_| "shape overflows".to_string()))
            .collect::<Result<_, _>>()?;
        let count = shape
            .iter()
            .try_fold(1usize, |a, &d| a.checked_mul(d))
            .ok_or("shape overflows")?;
        let npyz::DType::Plain(ty) = file.dtype() else {
            return Err(format!(
                "unsupported dtype {} (supported: f4, f8, u2)",
                file.dtype().descr()
            ));
        };
        let size = match (ty.type_char(), ty.size_field()) {
            (npyz::TypeChar::Float, 4 | 8) | (npyz::TypeChar::Uint, 2) => ty.size_field() as usize,
            _ => return Err(format!("unsupported dtype {ty} (supported: f4, f8, u2)")),
        };
        let need = count.checked_mul(size).ok_or("shape overflows")?;
        let body = b.len() - data_start;
        if need > body {
            return Err(format!(
                "data has {body} bytes, shape {shape:?} of {ty} needs {need}"
            ));
        }
        let fortran = file.order() == npyz::Order::Fortran;
        let read = |e: std::io::Error| format!("data: {e}");
        let data = match (ty.type_char(), size) {
            (npyz::TypeChar::Float, 4) => {
                NpyData::F32(c_order(file.into_vec().map_err(read)?, &shape, fortran))
            }
            (npyz::TypeChar::Float, 8) => {
                NpyData::F64(c_order(file.into_vec().map_err(read)?, &shape, fortran))
            }
            (npyz::TypeChar::Uint, 2) => {
                NpyData::U16(c_order(file.into_vec().map_err(read)?, &shape, fortran))
            }
            _ => return Err(format!("unsupported dtype {ty} (supported: f4, f8, u2)")),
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

    /// Serialises as a C-order little-endian `.npy` through npyz (for tests and tools).
    pub fn to_bytes(&self) -> Vec<u8> {
        fn write<T: npyz::AutoSerialize>(shape: &[usize], v: &[T]) -> Vec<u8> {
            let shape: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
            let mut out = Vec::new();
            use npyz::WriterBuilder;
            let mut w = npyz::WriteOptions::new()
                .default_dtype()
                .shape(&shape)
                .writer(&mut out)
                .begin_nd()
                .expect("writing to memory");
            w.extend(v).expect("writing to memory");
            w.finish().expect("writing to memory");
            out
        }
        match &self.data {
            NpyData::F32(v) => write(&self.shape, v),
            NpyData::F64(v) => write(&self.shape, v),
            NpyData::U16(v) => write(&self.shape, v),
        }
    }
}

/// The header text and where the data start, the header's declared length checked against the
/// file (npyz allocates it first).
fn header_text(b: &[u8]) -> Result<(&str, usize), String> {
    if b.len() < 10 || &b[..6] != b"\x93NUMPY" {
        return Err("missing the \\x93NUMPY magic".into());
    }
    let (len, start) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        2 | 3 => return Err("truncated header".into()),
        v => return Err(format!("unsupported format version {v}")),
    };
    if len > MAX_HEADER {
        return Err(format!("header of {len} bytes (at most {MAX_HEADER})"));
    }
    let h = b.get(start..start + len).ok_or("truncated header")?;
    let text = std::str::from_utf8(h).map_err(|_| "header is not text")?;
    Ok((text, start + len))
}

/// A header Hydra reads has at most this many brackets: the dict and the shape's tuple have
/// two (structured dtypes, which Hydra does not read, have a list of tuples).
const MAX_BRACKETS: usize = 8;

/// Refuses a header with more than `MAX_BRACKETS` opening brackets, counted everywhere, in
/// strings too: npyz's parser for it (py_literal's pest grammar) backtracks exponentially on
/// nested brackets (`[1,[1,...` 100 deep ran for minutes under the fuzzer), and a scan that
/// skipped strings was led astray by an escaped quote (`'a\'b'`) into taking a hundred nested
/// braces for a string's text (over 2 minutes in npyz). The count bounds the depth whatever the
/// quotes say.
fn check_brackets(header: &str) -> Result<(), String> {
    let n = header.matches(['(', '[', '{']).count();
    if n > MAX_BRACKETS {
        return Err(format!(
            "header has {n} opening brackets (at most {MAX_BRACKETS}; a plain array's has 2)"
        ));
    }
    Ok(())
}

/// Every tuple of the header (the shape, and any inside a string or a dtype that might hide
/// it from a simple scan) must have an element count that fits: npyz multiplies the shape
/// unchecked (a panic with overflow checks, a wrong count without).
fn check_tuples(header: &str) -> Result<(), String> {
    for (i, _) in header.match_indices('(') {
        let Some(end) = header[i..].find(')') else {
            continue;
        };
        let tuple = &header[i + 1..i + end];
        tuple
            .split(',')
            .map(str::trim)
            .filter_map(|d| d.trim_end_matches('L').parse::<u64>().ok())
            .try_fold(1u64, |a, d| a.checked_mul(d))
            .ok_or_else(|| format!("shape ({tuple}) overflows"))?;
    }
    Ok(())
}

/// `v` (stored in `shape`, Fortran order when `fortran`) in C order.
fn c_order<T: Copy>(v: Vec<T>, shape: &[usize], fortran: bool) -> Vec<T> {
    if !fortran || shape.len() < 2 {
        return v;
    }
    // Fortran strides: the first axis is contiguous.
    let mut strides = vec![1usize; shape.len()];
    for k in 1..shape.len() {
        strides[k] = strides[k - 1] * shape[k - 1];
    }
    let mut index = vec![0usize; shape.len()];
    let mut out = Vec::with_capacity(v.len());
    for _ in 0..v.len() {
        out.push(
            v[index
                .iter()
                .zip(&strides)
                .map(|(i, s)| i * s)
                .sum::<usize>()],
        );
        // The next C-order index: the last axis runs fastest.
        for k in (0..shape.len()).rev() {
            index[k] += 1;
            if index[k] < shape[k] {
                break;
            }
            index[k] = 0;
        }
    }
    out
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
        let u = Npy {
            shape: vec![2, 2],
            data: NpyData::U16(vec![1, 2, 3, 65535]),
        };
        assert_eq!(Npy::parse(&u.to_bytes()).unwrap(), u);
    }

    /// What npyz's header parser (py_literal, a pest grammar) takes exponential time on:
    /// nested lists; and long flat headers, which it takes in linear time.
    #[test]
    fn nested_headers_are_refused_before_the_literal_parser() {
        for (unit, n) in [("[1,", 100usize), ("(", 50), ("{1:", 50)] {
            let dict = format!(
                "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}1,), }}",
                unit.repeat(n)
            );
            let t = std::time::Instant::now();
            let e = Npy::parse(&with_header(&dict, &[0; 4])).unwrap_err();
            assert!(e.contains("opening brackets"), "{unit}: {e}");
            assert!(t.elapsed() < std::time::Duration::from_secs(1), "{unit}");
        }
        // Nested braces that a scan skipping strings took for a string's text: the escaped
        // quote (`\'`) does not end the string it is in (the fuzzer's input, reduced).
        let hidden = format!(
            "{{'descr': 'de\\'sor', 'x': '', {}1{}, 'shape': (1,), }}",
            "{".repeat(100),
            "}".repeat(100)
        );
        let t = std::time::Instant::now();
        let e = Npy::parse(&with_header(&hidden, &[0; 4])).unwrap_err();
        assert!(e.contains("102 opening brackets"), "{e}");
        assert!(t.elapsed() < std::time::Duration::from_secs(1));
        // At the allowed count: the parser's answer, quickly.
        for unit in ["[1,", "(", "{1:"] {
            let dict = format!(
                "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}1,), }}",
                unit.repeat(MAX_BRACKETS - 2)
            );
            let t = std::time::Instant::now();
            let _ = Npy::parse(&with_header(&dict, &[0; 4]));
            assert!(t.elapsed() < std::time::Duration::from_secs(1), "{unit}");
        }
        // Wide: a value or an error, quickly.
        let wide = format!(
            "{{'descr': '<f4', 'fortran_order': False, 'shape': (1,), 'x': [{}], }}",
            "[1, [2]], ".repeat(300)
        );
        let t = std::time::Instant::now();
        let _ = Npy::parse(&with_header(&wide, &[0; 4]));
        assert!(t.elapsed() < std::time::Duration::from_secs(1));
    }

    #[test]
    fn a_broken_file_is_an_error_naming_it() {
        let dir = std::env::temp_dir().join(format!("hydra-npy-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("depth_3.npy");
        let a = Npy {
            shape: vec![4, 4],
            data: NpyData::F32(vec![1.0; 16]),
        };
        let b = a.to_bytes();
        std::fs::write(&p, &b[..b.len() - 5]).unwrap();
        let e = Npy::read(&p).unwrap_err().to_string();
        assert!(e.contains("depth_3.npy") && e.contains("needs 64"), "{e}");
        std::fs::write(&p, b"not numpy at all").unwrap();
        let e = Npy::read(&p).unwrap_err().to_string();
        assert!(e.contains("depth_3.npy") && e.contains("magic"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A version-1 `.npy` with this header dict and data.
    fn with_header(dict: &str, data: &[u8]) -> Vec<u8> {
        let mut h = dict.to_string();
        while (10 + h.len() + 1) % 64 != 0 {
            h.push(' ');
        }
        h.push('\n');
        let mut out = b"\x93NUMPY\x01\x00".to_vec();
        out.extend_from_slice(&(h.len() as u16).to_le_bytes());
        out.extend_from_slice(h.as_bytes());
        out.extend_from_slice(data);
        out
    }

    #[test]
    fn byte_order_and_fortran_order() {
        // 2 x 3, big-endian f8, Fortran order: stored column by column.
        let stored = [0.0f64, 3.0, 1.0, 4.0, 2.0, 5.0];
        let data: Vec<u8> = stored.iter().flat_map(|x| x.to_be_bytes()).collect();
        let b = with_header(
            "{'descr': '>f8', 'fortran_order': True, 'shape': (2, 3), }",
            &data,
        );
        let n = Npy::parse(&b).unwrap();
        assert_eq!(n.shape, vec![2, 3]);
        assert_eq!(n.data, NpyData::F64(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]));
        // 2 x 2 x 2 Fortran: element (i, j, k) at i + 2 j + 4 k.
        let stored: Vec<u16> = (0..8).collect();
        let data: Vec<u8> = stored.iter().flat_map(|x| x.to_le_bytes()).collect();
        let b = with_header(
            "{'descr': '<u2', 'fortran_order': True, 'shape': (2, 2, 2), }",
            &data,
        );
        let NpyData::U16(v) = Npy::parse(&b).unwrap().data else {
            panic!("u2")
        };
        assert_eq!(v, vec![0, 4, 2, 6, 1, 5, 3, 7]);
    }

    #[test]
    fn hostile_headers_are_errors_before_any_allocation() {
        let cases: &[(&str, usize, &str)] = &[
            // Shape whose element count overflows (npyz would multiply it unchecked).
            (
                "{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296), }",
                0,
                "overflows",
            ),
            // Size vs payload: a 1e9-element array in 16 bytes.
            (
                "{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000,), }",
                16,
                "needs 4000000000",
            ),
            (
                "{'descr': '<f4', 'fortran_order': False, 'shape': (3, -1), }",
                0,
                "",
            ),
            // The shape behind a decoy in a string (what a scan for the first 'shape' sees).
            (
                "{'descr': '<f4', 'x': \"'shape': (1,)\", 'fortran_order': False, 'shape': (4294967296, 4294967296), }",
                0,
                "overflows",
            ),
            (
                "{'descr': '|O', 'fortran_order': False, 'shape': (1,), }",
                8,
                "dtype",
            ),
            (
                "{'descr': '<i4', 'fortran_order': False, 'shape': (1,), }",
                4,
                "dtype",
            ),
            ("{'descr': '<f4', 'shape': (1,), }", 4, "fortran_order"),
            (
                "{'descr': '<f4', 'fortran_order': False, 'shape': (1,",
                4,
                "",
            ),
        ];
        for (dict, n, want) in cases {
            let e = Npy::parse(&with_header(dict, &vec![0; *n])).unwrap_err();
            assert!(e.contains(want), "{dict}: {e}");
        }
        // A header that claims 4 GiB (version 2: u32 length) in a 20-byte file.
        let mut b = b"\x93NUMPY\x02\x00".to_vec();
        b.extend_from_slice(&u32::MAX.to_le_bytes());
        b.extend_from_slice(b"{'descr'");
        let e = Npy::parse(&b).unwrap_err();
        assert!(e.contains("header of 4294967295 bytes"), "{e}");
        let e = Npy::parse(b"\x93NUMPY\x09\x00\x00\x00").unwrap_err();
        assert!(e.contains("version 9"), "{e}");
    }
}
