//! Pictures for people: the benchmark's figure and the calibration report's plots, drawn with
//! plotters into a pixel buffer and written as PNG. Text uses the bundled DejaVu Sans subset
//! (`font/`), registered once: nothing depends on the fonts of the machine.

pub mod bench;
pub mod session;

use std::path::Path;
use std::sync::OnceLock;

use drivers::msg::Image;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::error::HydraError;

/// The family name the plots ask for; bound to the bundled font.
pub const FONT: &str = "sans-serif";

static FONT_BYTES: &[u8] = include_bytes!("font/DejaVuSans-subset.ttf");

/// Series colours (matplotlib's first ten, distinguishable and colour-blind aware).
pub const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

pub fn color(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

fn register_font() -> Result<(), HydraError> {
    static LOADED: OnceLock<bool> = OnceLock::new();
    let ok = *LOADED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(HydraError::Plot("the bundled font does not load".into()))
    }
}

/// Draws with `draw` on a white `width` x `height` canvas and writes it to `path` (PNG).
pub fn write_png(
    path: &Path,
    (width, height): (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend, plotters::coord::Shift>) -> Result<(), String>,
) -> Result<(), HydraError> {
    crate::report::output_allowed(path, crate::report::Output::Png)?;
    register_font()?;
    let mut px = vec![255u8; width as usize * height as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut px, (width, height)).into_drawing_area();
        draw(&root).map_err(|e| HydraError::Plot(format!("{}: {e}", path.display())))?;
        root.present()
            .map_err(|e| HydraError::Plot(format!("{}: {e}", path.display())))?;
    }
    let img = Image {
        width,
        height,
        encoding: "rgb8".into(),
        step: 3 * width,
        data: px,
        ..Default::default()
    };
    Ok(drivers::image_data::write_png(path, &img)?)
}

/// A plotters error as text.
pub fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// A range around `lo..hi` with a margin, never empty.
pub fn padded(lo: f64, hi: f64, margin: f64) -> std::ops::Range<f64> {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() && hi > lo {
        (lo, hi)
    } else if lo.is_finite() {
        (lo - 0.5, lo + 0.5)
    } else {
        (0.0, 1.0)
    };
    let m = (hi - lo) * margin;
    lo - m..hi + m
}

/// A legend in its own area (outside the plots): a colour swatch and a name per entry.
pub fn legend(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    entries: &[(String, RGBColor)],
) -> Result<(), String> {
    let text = (FONT, 16).into_font();
    area.draw(&Text::new(
        title.to_string(),
        (10, 30),
        (FONT, 18).into_font(),
    ))
    .map_err(err)?;
    // As many entries as fit; the rest counted.
    let fit = ((area.dim_in_pixel().1 as i32 - 90) / 26).max(1) as usize;
    if entries.len() > fit {
        let more = format!("... and {} more", entries.len() + 1 - fit);
        area.draw(&Text::new(
            more,
            (10, 60 + 26 * (fit as i32 - 1)),
            text.clone(),
        ))
        .map_err(err)?;
    }
    let shown = if entries.len() > fit { fit - 1 } else { fit };
    for (i, (name, c)) in entries.iter().take(shown).enumerate() {
        let y = 60 + 26 * i as i32;
        area.draw(&Rectangle::new([(10, y), (34, y + 14)], c.filled()))
            .map_err(err)?;
        area.draw(&Text::new(name.clone(), (42, y - 1), text.clone()))
            .map_err(err)?;
    }
    Ok(())
}
