//! The benchmark's figure: success rate, translation and rotation error against the number of
//! configurations N, one colour per robot and camera; errors as the median with a band up to
//! the 90th percentile of the runs, on a log axis when they span a decade or more.

use std::ops::Range;
use std::path::Path;

use plotters::coord::combinators::BindKeyPoints;
use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

use super::{color, err, legend, write_png, FONT};
use crate::error::HydraError;
use crate::sim::bench::{percentile, BenchReport};

pub const SIZE: (u32, u32) = (1500, 520);
const LEGEND_WIDTH: u32 = 250;

/// One robot and camera: per N, its statistics.
struct Series {
    name: String,
    points: Vec<(i32, Stats)>,
}

/// The x axis: N from `lo` to `hi` (one either side), labelled at the benchmark's N only.
#[derive(Clone)]
struct Ns {
    lo: i32,
    hi: i32,
    values: Vec<i32>,
}

impl Ns {
    fn range(&self) -> Range<i32> {
        self.lo - 1..self.hi + 1
    }
    fn label(&self, v: &i32) -> String {
        if self.values.contains(v) {
            v.to_string()
        } else {
            String::new()
        }
    }
}

#[derive(Clone, Copy)]
struct Stats {
    success: f64,
    translation: (f64, f64),
    rotation: (f64, f64),
}

fn series(report: &BenchReport) -> Vec<Series> {
    let mut out: Vec<Series> = Vec::new();
    for s in &report.summary {
        let name = format!("{} {}", s.robot, s.camera);
        let runs: Vec<_> = report
            .runs
            .iter()
            .filter(|r| r.robot == s.robot && r.camera == s.camera && r.n == s.n)
            .collect();
        let t: Vec<f64> = runs.iter().map(|r| r.translation_error_mm).collect();
        let r: Vec<f64> = runs.iter().map(|r| r.rotation_error_deg).collect();
        let stats = Stats {
            success: s.success_rate * 100.0,
            translation: (s.median_translation_mm, percentile(&t, 0.9)),
            rotation: (s.median_rotation_deg, percentile(&r, 0.9)),
        };
        let point = (s.n as i32, stats);
        match out.iter_mut().find(|x| x.name == name) {
            Some(x) => x.points.push(point),
            None => out.push(Series {
                name,
                points: vec![point],
            }),
        }
    }
    for s in &mut out {
        s.points.sort_by_key(|p| p.0);
    }
    out
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn success_panel(area: &Area, xs: &Ns, all: &[Series]) -> Result<(), String> {
    let mut chart = ChartBuilder::on(area)
        .caption("Success rate", (FONT, 22))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(60)
        .build_cartesian_2d(xs.range(), 0.0..105.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(235, 235, 235))
        .x_labels((xs.hi - xs.lo + 3) as usize)
        .x_desc("configurations N")
        .y_desc("runs within the criterion (%)")
        .y_label_formatter(&|v| format!("{v:.0}"))
        .x_label_formatter(&|v| xs.label(v))
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    for (i, s) in all.iter().enumerate() {
        let c = color(i);
        let pts: Vec<(i32, f64)> = s.points.iter().map(|(n, p)| (*n, p.success)).collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(3)))
            .map_err(err)?;
        // Earlier series' markers larger: where rates coincide (all at 100 %) each shows.
        let r = 4 + 3 * (all.len() - 1 - i) as i32;
        chart
            .draw_series(pts.iter().map(|p| Circle::new(*p, r, c.filled())))
            .map_err(err)?;
    }
    Ok(())
}

/// A tick label of a log axis: 1, 2 and 5 times a power of ten, with as many decimals as it
/// needs; the other ticks (grid lines of the decade) unlabelled.
fn log_label(v: f64) -> String {
    if v.is_nan() || v <= 0.0 {
        return String::new();
    }
    let e = v.log10().floor();
    let m = v / 10f64.powf(e);
    if [1.0, 2.0, 5.0, 10.0].iter().any(|k| (m - k).abs() < 1e-6) {
        format!("{v:.*}", (-e).max(0.0) as usize)
    } else {
        String::new()
    }
}

/// Ticks of a log axis over `r`: 1, 2 and 5 times the powers of ten (labelled), and the other
/// multiples (grid lines only).
fn log_ticks(r: &Range<f64>) -> (Vec<f64>, Vec<f64>) {
    let (mut bold, mut light) = (Vec::new(), Vec::new());
    let first = r.start.log10().floor() as i32;
    let last = r.end.log10().ceil() as i32;
    for e in first..=last {
        for m in 1..10 {
            let v = f64::from(m) * 10f64.powi(e);
            if r.contains(&v) {
                if matches!(m, 1 | 2 | 5) {
                    bold.push(v);
                } else {
                    light.push(v);
                }
            }
        }
    }
    (bold, light)
}

/// An error panel: the median per N as a line, the band up to the 90th percentile shaded.
fn error_panel<Y>(
    area: &Area,
    (title, unit): (&str, &str),
    xs: &Ns,
    ys: Y,
    log: bool,
    all: &[Series],
    pick: fn(&Stats) -> (f64, f64),
) -> Result<(), String>
where
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 22))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(70)
        .build_cartesian_2d(xs.range(), ys)
        .map_err(err)?;
    chart
        .configure_mesh()
        .light_line_style(RGBColor(235, 235, 235))
        .x_labels((xs.hi - xs.lo + 3) as usize)
        .x_desc("configurations N")
        .y_desc(format!("error ({unit}): median, band to 90th pct."))
        .x_label_formatter(&|v| xs.label(v))
        .y_label_formatter(&|v| {
            if log {
                log_label(*v)
            } else {
                // Ticks as printed by a person: 0.3, not 0.30000000000000004.
                let t = format!("{v:.4}");
                t.trim_end_matches('0').trim_end_matches('.').to_string()
            }
        })
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    for (i, s) in all.iter().enumerate() {
        let c = color(i);
        let med: Vec<(i32, f64)> = s.points.iter().map(|(n, p)| (*n, pick(p).0)).collect();
        let p90: Vec<(i32, f64)> = s.points.iter().map(|(n, p)| (*n, pick(p).1)).collect();
        if med.iter().chain(&p90).any(|p| !p.1.is_finite()) {
            continue;
        }
        let band: Vec<(i32, f64)> = med.iter().chain(p90.iter().rev()).copied().collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(p90.clone(), c.mix(0.6).stroke_width(1)))
            .map_err(err)?;
        // Whiskers from the median to the 90th percentile (seen where there is one N).
        chart
            .draw_series(
                med.iter()
                    .zip(&p90)
                    .map(|(a, b)| PathElement::new([*a, *b], c.stroke_width(2))),
            )
            .map_err(err)?;
        chart
            .draw_series(p90.iter().map(|p| Cross::new(*p, 5, c.stroke_width(2))))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(med.clone(), c.stroke_width(3)))
            .map_err(err)?;
        chart
            .draw_series(med.iter().map(|p| Circle::new(*p, 5, c.filled())))
            .map_err(err)?;
    }
    Ok(())
}

/// The values' range for an axis: log when they span a decade or more (all positive).
fn draw_errors(
    area: &Area,
    labels: (&str, &str),
    xs: &Ns,
    all: &[Series],
    pick: fn(&Stats) -> (f64, f64),
) -> Result<(), String> {
    let v: Vec<f64> = all
        .iter()
        .flat_map(|s| s.points.iter().flat_map(|(_, p)| [pick(p).0, pick(p).1]))
        .filter(|v| v.is_finite())
        .collect();
    let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = v.iter().copied().fold(0.0, f64::max);
    if lo > 0.0 && hi / lo >= 10.0 {
        let r = (lo / 1.5)..(hi * 1.5);
        // The ticks set here: plotters' own log ticks leave out the lowest decade.
        let (bold, light) = log_ticks(&r);
        let ys = r.log_scale().with_key_points(bold).with_light_points(light);
        error_panel(area, labels, xs, ys, true, all, pick)
    } else {
        error_panel(
            area,
            labels,
            xs,
            0.0..(hi * 1.15).max(1e-3),
            false,
            all,
            pick,
        )
    }
}

/// Writes the figure of `report` to `path` (PNG, `SIZE`).
pub fn write(path: &Path, report: &BenchReport) -> Result<(), HydraError> {
    let all = series(report);
    let mut values: Vec<i32> = all
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .collect();
    values.sort_unstable();
    values.dedup();
    let xs = Ns {
        lo: values.first().copied().unwrap_or(3),
        hi: values.last().copied().unwrap_or(3),
        values,
    };
    write_png(path, SIZE, |root| {
        let root = root
            .titled(
                &format!("hydra bench: {}", report.success_criterion),
                (FONT, 24),
            )
            .map_err(err)?;
        let (plots, side) = root.split_horizontally(SIZE.0 - LEGEND_WIDTH);
        let panels = plots.split_evenly((1, 3));
        success_panel(&panels[0], &xs, &all)?;
        draw_errors(&panels[1], ("Translation error", "mm"), &xs, &all, |p| {
            p.translation
        })?;
        draw_errors(&panels[2], ("Rotation error", "deg"), &xs, &all, |p| {
            p.rotation
        })?;
        let entries: Vec<(String, RGBColor)> = all
            .iter()
            .enumerate()
            .map(|(i, s)| (s.name.clone(), color(i)))
            .collect();
        legend(&side, "robot, camera", &entries)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::bench::{Run, Summary};
    use crate::sim::sensor::CameraModel;

    /// Two cells over three N whose errors span two decades: a log axis, every series drawn.
    #[test]
    fn the_figure_of_a_synthetic_bench() {
        let mut runs = Vec::new();
        let mut summary = Vec::new();
        for (robot, camera, scale) in [
            ("xarm7", CameraModel::D435, 1.0),
            ("panda", CameraModel::Zed, 3.0),
        ] {
            for n in [3usize, 9, 15] {
                let errs: Vec<f64> = (0..10)
                    .map(|k| scale * 20.0 / (n * n) as f64 * (1.0 + 0.2 * k as f64))
                    .collect();
                for &e in &errs {
                    runs.push(Run {
                        robot: robot.into(),
                        camera,
                        pose: 0,
                        n,
                        configurations: vec![],
                        translation_error_mm: e,
                        rotation_error_deg: e / 20.0,
                        task_error_px: 0.0,
                        task_error_mm: 0.0,
                        success: e <= 10.0,
                        covered: true,
                        offsets_covered: None,
                        offset_error_deg: None,
                        depth_scale_error: None,
                        determinable_error_mm: None,
                        solve_seconds: 0.01,
                    });
                }
                summary.push(Summary {
                    robot: robot.into(),
                    camera,
                    n,
                    runs: errs.len(),
                    success_rate: errs.iter().filter(|e| **e <= 10.0).count() as f64 / 10.0,
                    median_translation_mm: percentile(&errs, 0.5),
                    median_rotation_deg: percentile(&errs, 0.5) / 20.0,
                    median_task_mm: 0.0,
                    median_task_px: 0.0,
                    covered_rate: 1.0,
                    offsets_covered_rate: None,
                    median_determinable_mm: None,
                    median_solve_ms: 10.0,
                });
            }
        }
        let report = BenchReport {
            success_criterion: "translation error <= 10 mm".into(),
            runs,
            summary,
            render_ms_per_frame: 1.0,
            total_seconds: 1.0,
        };
        let dir = std::env::temp_dir().join(format!("hydra-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bench.png");
        write(&p, &report).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), SIZE);
        std::fs::remove_dir_all(&dir).unwrap();
        for c in &crate::plot::PALETTE[..2] {
            let n = img.pixels().filter(|p| p.0 == [c.0, c.1, c.2]).count();
            assert!(n > 300, "{c:?}: {n} pixels");
        }
        assert_eq!(log_label(0.02), "0.02");
        assert_eq!(log_label(0.5), "0.5");
        assert_eq!(log_label(10.0), "10");
        assert_eq!(log_label(0.30000000000000004), "");
        assert_eq!(log_label(3.0), "");
        let (bold, light) = log_ticks(&(0.27..12.0));
        assert_eq!(bold, vec![0.5, 1.0, 2.0, 5.0, 10.0]);
        assert_eq!(light.len(), 12);
        let s = series(&report);
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].points.len(), 3);
        // p90 of 20/81 * (1, 1.2, ..., 2.8): between the 9th and 10th values.
        let want = 20.0 / 81.0 * (1.0 + 0.2 * 8.1);
        assert!((s[0].points[1].1.translation.1 - want).abs() < 1e-9);
    }
}
