//! The calibration report's pictures: each configuration's residual and inlier share, and the
//! robot's poses with the camera seen from above, so that a user sees at a glance whether a
//! session was well spread and which configuration disagrees.

use std::path::Path;

use nalgebra::{Isometry3, Vector3};
use plotters::prelude::*;

use super::{color, err, legend, padded, write_png, FONT};
use crate::error::HydraError;
use crate::report::CalibrationResult;
use crate::robot::urdf::Robot;

pub const RESIDUALS_SIZE: (u32, u32) = (1200, 460);
pub const TOP_VIEW_SIZE: (u32, u32) = (1000, 820);

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// Bars per configuration (in the order used) of `value`, with reference lines.
fn bars(
    area: &Area,
    (title, y_desc): (&str, &str),
    labels: &[String],
    values: &[f64],
    lines: &[(String, f64, RGBColor)],
    fixed: Option<f64>,
) -> Result<(), String> {
    let n = values.len().max(1);
    let highest = values
        .iter()
        .chain(lines.iter().map(|l| &l.1))
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max);
    // Head room above the bars for the legend.
    let top = fixed.unwrap_or(if highest > 0.0 { highest * 1.45 } else { 1.0 });
    let mut chart = ChartBuilder::on(area)
        .caption(title, (FONT, 22))
        .margin(12)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(-0.5..n as f64 - 0.5, 0.0..top)
        .map_err(err)?;
    let label = |v: &f64| {
        let i = v.round();
        if (v - i).abs() < 1e-6 && i >= 0.0 {
            labels.get(i as usize).cloned().unwrap_or_default()
        } else {
            String::new()
        }
    };
    chart
        .configure_mesh()
        .disable_x_mesh()
        .light_line_style(RGBColor(238, 238, 238))
        .x_labels(n + 1)
        .x_label_formatter(&label)
        .x_desc("configuration (index in the recording)")
        .y_desc(y_desc)
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(err)?;
    chart
        .draw_series(values.iter().enumerate().map(|(i, v)| {
            let x = i as f64;
            Rectangle::new([(x - 0.35, 0.0), (x + 0.35, *v)], color(0).filled())
        }))
        .map_err(err)?;
    for (name, v, c) in lines {
        chart
            .draw_series(LineSeries::new(
                [(-0.5, *v), (n as f64 - 0.5, *v)],
                c.stroke_width(2),
            ))
            .map_err(err)?
            .label(name.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    // A fixed scale (a share) has no room above its bars: its title names the lines.
    if !lines.is_empty() && fixed.is_none() {
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font((FONT, 15))
            .draw()
            .map_err(err)?;
    }
    Ok(())
}

/// Writes each configuration's residual rms and inlier share of `r` to `path` (PNG).
pub fn residuals(path: &Path, r: &CalibrationResult) -> Result<(), HydraError> {
    let per = &r.per_configuration;
    let labels: Vec<String> = per.iter().map(|c| c.index.to_string()).collect();
    let rms: Vec<f64> = per.iter().map(|c| c.residual_rms_m * 1e3).collect();
    let inliers: Vec<f64> = per.iter().map(|c| c.inlier_fraction * 100.0).collect();
    write_png(path, RESIDUALS_SIZE, |root| {
        let root = root
            .titled(
                &format!(
                    "Residuals per configuration ({} configurations, {} points)",
                    per.len(),
                    r.metrics.points
                ),
                (FONT, 24),
            )
            .map_err(err)?;
        let panels = root.split_evenly((1, 2));
        bars(
            &panels[0],
            ("Point-to-plane residual", "rms (mm)"),
            &labels,
            &rms,
            &[
                (
                    format!("all: {:.2} mm", r.metrics.residual_rms_m * 1e3),
                    r.metrics.residual_rms_m * 1e3,
                    RGBColor(214, 39, 40),
                ),
                (
                    format!("robust scale: {:.2} mm", r.sigma_m * 1e3),
                    r.sigma_m * 1e3,
                    RGBColor(44, 160, 44),
                ),
            ],
            None,
        )?;
        bars(
            &panels[1],
            (
                &format!(
                    "Inliers (red: all, {:.0} %)",
                    r.metrics.inlier_fraction * 100.0
                ),
                "points within the robust weights (%)",
            ),
            &labels,
            &inliers,
            &[(
                format!("all: {:.0} %", r.metrics.inlier_fraction * 100.0),
                r.metrics.inlier_fraction * 100.0,
                RGBColor(214, 39, 40),
            )],
            Some(100.0),
        )
    })
}

/// One configuration of the top view: its index and the robot's joint values.
pub struct Pose {
    pub index: usize,
    pub q: Vec<f64>,
}

/// The link origins' segments (parent to child origin) of `robot` at `q`, in the base frame.
fn skeleton(robot: &Robot, q: &[f64]) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let poses = robot.link_poses(q);
    robot
        .joints
        .iter()
        .map(|j| {
            (
                poses[j.parent].translation.vector,
                poses[j.child].translation.vector,
            )
        })
        .collect()
}

/// Writes the robot's poses and the camera `t_base_camera` (optical frame: z looks ahead),
/// seen from above in the base frame, to `path` (PNG).
pub fn top_view(
    path: &Path,
    robot: &Robot,
    poses: &[Pose],
    t_base_camera: &Isometry3<f64>,
) -> Result<(), HydraError> {
    let skeletons: Vec<_> = poses.iter().map(|p| skeleton(robot, &p.q)).collect();
    let cam = t_base_camera.translation.vector;
    let look = t_base_camera.rotation * Vector3::z();
    let ahead = 0.35;
    let mut xs = vec![cam.x, cam.x + ahead * look.x, 0.0];
    let mut ys = vec![cam.y, cam.y + ahead * look.y, 0.0];
    for s in &skeletons {
        for (a, b) in s {
            xs.extend([a.x, b.x]);
            ys.extend([a.y, b.y]);
        }
    }
    let (w, h) = TOP_VIEW_SIZE;
    let legend_width = 220;
    let (plot_w, plot_h) = ((w - legend_width) as f64 - 100.0, h as f64 - 130.0);
    let min = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
    let max = |v: &[f64]| v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (mut xr, mut yr) = (
        padded(min(&xs), max(&xs), 0.08),
        padded(min(&ys), max(&ys), 0.08),
    );
    // One metre is as long across as up: widen the narrower range.
    let scale = ((xr.end - xr.start) / plot_w).max((yr.end - yr.start) / plot_h);
    let grow = |r: &mut std::ops::Range<f64>, px: f64| {
        let c = 0.5 * (r.start + r.end);
        *r = c - 0.5 * scale * px..c + 0.5 * scale * px;
    };
    grow(&mut xr, plot_w);
    grow(&mut yr, plot_h);
    write_png(path, TOP_VIEW_SIZE, |root| {
        let root = root
            .titled(
                "Robot poses and camera seen from above (base frame)",
                (FONT, 24),
            )
            .map_err(err)?;
        let (plot, side) = root.split_horizontally(w - legend_width);
        let mut chart = ChartBuilder::on(&plot)
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(64)
            .build_cartesian_2d(xr.clone(), yr.clone())
            .map_err(err)?;
        chart
            .configure_mesh()
            .light_line_style(RGBColor(238, 238, 238))
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style((FONT, 15))
            .axis_desc_style((FONT, 16))
            .draw()
            .map_err(err)?;
        // The base.
        chart
            .draw_series([Circle::new((0.0, 0.0), 8, BLACK.stroke_width(2))])
            .map_err(err)?;
        for (i, (p, s)) in poses.iter().zip(&skeletons).enumerate() {
            let c = color(i);
            chart
                .draw_series(
                    s.iter().map(|(a, b)| {
                        PathElement::new([(a.x, a.y), (b.x, b.y)], c.stroke_width(3))
                    }),
                )
                .map_err(err)?;
            if let Some((_, tip)) = s.last() {
                chart
                    .draw_series([Circle::new((tip.x, tip.y), 5, c.filled())])
                    .map_err(err)?;
                chart
                    .draw_series([Text::new(
                        p.index.to_string(),
                        (tip.x, tip.y),
                        (FONT, 16).into_font().color(&c),
                    )])
                    .map_err(err)?;
            }
        }
        // The camera: where it is, where it looks (its optical axis, seen from above).
        let cam_color = BLACK;
        chart
            .draw_series([PathElement::new(
                [
                    (cam.x, cam.y),
                    (cam.x + ahead * look.x, cam.y + ahead * look.y),
                ],
                cam_color.stroke_width(3),
            )])
            .map_err(err)?;
        chart
            .draw_series([TriangleMarker::new((cam.x, cam.y), 9, cam_color.filled())])
            .map_err(err)?;
        chart
            .draw_series([Text::new(
                "  camera".to_string(),
                (cam.x, cam.y),
                (FONT, 16).into_font().color(&cam_color),
            )])
            .map_err(err)?;
        let entries: Vec<(String, RGBColor)> = poses
            .iter()
            .enumerate()
            .map(|(i, p)| (format!("configuration {}", p.index), color(i)))
            .chain([
                ("camera, its view axis".to_string(), cam_color),
                ("robot base (circle)".to_string(), BLACK),
            ])
            .collect();
        legend(&side, "poses", &entries)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Forty configurations (more than the legend holds) and an empty report: pictures, no
    /// error.
    #[test]
    fn many_poses_and_no_configurations_still_draw() {
        let xml = r#"<robot name="r"><link name="a"/><link name="b"/>
            <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
            <origin xyz="0.3 0 0.2"/><axis xyz="0 0 1"/>
            <limit lower="-3" upper="3" effort="1" velocity="1"/></joint></robot>"#;
        let robot = Robot::from_urdf_str(
            xml,
            Path::new("/t.urdf"),
            None,
            &std::collections::HashMap::new(),
        )
        .unwrap();
        let poses: Vec<Pose> = (0..40)
            .map(|i| Pose {
                index: i,
                q: robot
                    .joint_values(&["j".into()], &[i as f64 * 0.1], "t")
                    .unwrap(),
            })
            .collect();
        let dir = std::env::temp_dir().join(format!("hydra-session-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let cam = Isometry3::translation(1.0, 0.5, 0.8);
        top_view(&dir.join("top.png"), &robot, &poses, &cam).unwrap();
        let img = image::open(dir.join("top.png")).unwrap();
        assert_eq!((img.width(), img.height()), TOP_VIEW_SIZE);
        top_view(&dir.join("none.png"), &robot, &[], &cam).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
