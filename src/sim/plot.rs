//! The benchmark's plot: success rate and median translation error against N, one line per
//! robot and camera, drawn into a PNG with a tiny built-in pixel font (no font files needed).

use std::path::Path;

use drivers::msg::Image;

use crate::error::HydraError;
use crate::sim::bench::BenchReport;

const W: usize = 1000;
const H: usize = 420;
const COLORS: [[u8; 3]; 6] = [
    [31, 119, 180],
    [255, 127, 14],
    [44, 160, 44],
    [214, 39, 40],
    [148, 103, 189],
    [140, 86, 75],
];

fn glyph(c: char) -> [&'static str; 5] {
    match c.to_ascii_uppercase() {
        '0' | 'O' => ["111", "101", "101", "101", "111"],
        '1' => ["010", "110", "010", "010", "111"],
        '2' => ["111", "001", "111", "100", "111"],
        '3' => ["111", "001", "111", "001", "111"],
        '4' => ["101", "101", "111", "001", "001"],
        '5' | 'S' => ["111", "100", "111", "001", "111"],
        '6' => ["111", "100", "111", "101", "111"],
        '7' => ["111", "001", "001", "001", "001"],
        '8' => ["111", "101", "111", "101", "111"],
        '9' => ["111", "101", "111", "001", "111"],
        'A' => ["010", "101", "111", "101", "101"],
        'C' => ["111", "100", "100", "100", "111"],
        'D' => ["110", "101", "101", "101", "110"],
        'E' => ["111", "100", "111", "100", "111"],
        'G' => ["111", "100", "101", "101", "111"],
        'H' => ["101", "101", "111", "101", "101"],
        'I' => ["111", "010", "010", "010", "111"],
        'K' => ["101", "101", "110", "101", "101"],
        'L' => ["100", "100", "100", "100", "111"],
        'M' => ["101", "111", "101", "101", "101"],
        'N' => ["101", "111", "111", "111", "101"],
        'P' => ["111", "101", "111", "100", "100"],
        'R' => ["110", "101", "110", "101", "101"],
        'T' => ["111", "010", "010", "010", "010"],
        'U' => ["101", "101", "101", "101", "111"],
        'X' => ["101", "101", "010", "101", "101"],
        'Z' => ["111", "001", "010", "100", "111"],
        '%' => ["101", "001", "010", "100", "101"],
        '.' => ["000", "000", "000", "000", "010"],
        '-' => ["000", "000", "111", "000", "000"],
        '=' => ["000", "111", "000", "111", "000"],
        _ => ["000", "000", "000", "000", "000"],
    }
}

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = (y as usize * W + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    fn rect(&mut self, x0: i64, y0: i64, x1: i64, y1: i64, c: [u8; 3]) {
        for y in y0..=y1 {
            for x in x0..=x1 {
                self.set(x, y, c);
            }
        }
    }
    fn line(&mut self, (x0, y0): (f64, f64), (x1, y1): (f64, f64), c: [u8; 3], thick: i64) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()) as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = ((x0 + t * (x1 - x0)) as i64, (y0 + t * (y1 - y0)) as i64);
            self.rect(
                x - thick / 2,
                y - thick / 2,
                x + thick / 2,
                y + thick / 2,
                c,
            );
        }
    }
    fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, c: [u8; 3]) {
        for (k, ch) in s.chars().enumerate() {
            for (r, row) in glyph(ch).iter().enumerate() {
                for (col, b) in row.chars().enumerate() {
                    if b == '1' {
                        let (gx, gy) = (
                            x + (k as i64 * 4 + col as i64) * scale,
                            y + r as i64 * scale,
                        );
                        self.rect(gx, gy, gx + scale - 1, gy + scale - 1, c);
                    }
                }
            }
        }
    }
}

/// Writes the plot of `report` to `path` (PNG).
pub fn write(path: &Path, report: &BenchReport) -> Result<(), HydraError> {
    let mut cv = Canvas {
        px: vec![255; W * H * 3],
    };
    // Per robot and camera: (N, success %, median error mm).
    type Series = Vec<(String, Vec<(usize, f64, f64)>)>;
    let mut series: Series = Vec::new();
    for s in &report.summary {
        let name = format!("{} {}", s.robot, s.camera);
        match series.iter_mut().find(|(n, _)| *n == name) {
            Some((_, v)) => v.push((s.n, s.success_rate * 100.0, s.median_translation_mm)),
            None => series.push((
                name,
                vec![(s.n, s.success_rate * 100.0, s.median_translation_mm)],
            )),
        }
    }
    let ns: Vec<usize> = {
        let mut v: Vec<usize> = report.summary.iter().map(|s| s.n).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let (nmin, nmax) = (
        *ns.first().unwrap_or(&0) as f64,
        *ns.last().unwrap_or(&1) as f64,
    );
    // A y range whose quarter ticks print exactly with one decimal.
    let emax = report
        .summary
        .iter()
        .map(|s| s.median_translation_mm)
        .filter(|v| v.is_finite())
        .fold(0.4, f64::max);
    let emax = (emax / 0.4).ceil() * 0.4;
    let black = [0, 0, 0];
    let grey = [200, 200, 200];
    for (panel, (title, ymax)) in [("SUCCESS %", 100.0), ("MEDIAN ERROR MM", emax)]
        .iter()
        .enumerate()
    {
        let (x0, x1, y0, y1) = (
            70.0 + panel as f64 * 470.0,
            420.0 + panel as f64 * 470.0,
            50.0,
            360.0,
        );
        let xs = |n: f64| {
            if nmax > nmin {
                x0 + (n - nmin) / (nmax - nmin) * (x1 - x0)
            } else {
                (x0 + x1) / 2.0
            }
        };
        let ys = |v: f64| y1 - (v / ymax).clamp(0.0, 1.05) * (y1 - y0);
        cv.text(x0 as i64, 15, title, 3, black);
        for k in 0..=4 {
            let v = ymax * k as f64 / 4.0;
            cv.line((x0, ys(v)), (x1, ys(v)), grey, 1);
            let label = if *ymax >= 100.0 {
                format!("{v:.0}")
            } else {
                format!("{v:.1}")
            };
            cv.text(x0 as i64 - 62, ys(v) as i64 - 7, &label, 3, black);
        }
        for &n in &ns {
            cv.line((xs(n as f64), y1), (xs(n as f64), y1 + 6.0), black, 2);
            cv.text(
                xs(n as f64) as i64 - 6,
                y1 as i64 + 12,
                &n.to_string(),
                3,
                black,
            );
        }
        cv.text(((x0 + x1) / 2.0) as i64, y1 as i64 + 35, "N", 3, black);
        cv.line((x0, y0), (x0, y1), black, 2);
        cv.line((x0, y1), (x1, y1), black, 2);
        for (si, (_, pts)) in series.iter().enumerate() {
            let c = COLORS[si % COLORS.len()];
            let val = |p: &(usize, f64, f64)| if panel == 0 { p.1 } else { p.2 };
            for w in pts.windows(2) {
                cv.line(
                    (xs(w[0].0 as f64), ys(val(&w[0]))),
                    (xs(w[1].0 as f64), ys(val(&w[1]))),
                    c,
                    3,
                );
            }
            for p in pts {
                let (x, y) = (xs(p.0 as f64) as i64, ys(val(p)) as i64);
                cv.rect(x - 4, y - 4, x + 4, y + 4, c);
            }
        }
    }
    for (si, (name, _)) in series.iter().enumerate() {
        let c = COLORS[si % COLORS.len()];
        // Inside the success panel, below the lines (success rates are near the top).
        let y = 230 + si as i64 * 22;
        cv.rect(100, y, 112, y + 12, c);
        cv.text(120, y, name, 2, black);
    }
    let img = Image {
        width: W as u32,
        height: H as u32,
        encoding: "rgb8".into(),
        step: 3 * W as u32,
        data: cv.px,
        ..Default::default()
    };
    Ok(drivers::image_data::write_png(path, &img)?)
}
