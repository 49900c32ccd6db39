//! PNG line plots for the reproduction and the flight report.
//!
//! Text is drawn with DejaVu Sans embedded in the binary (`assets/fonts`, Bitstream Vera
//! licence), registered with plotters' `ab_glyph` backend, so figures render the same on a
//! fresh machine with no fontconfig and no system fonts.

use anyhow::{Context, Result, anyhow};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

/// The font family name figures use (also the reproduction's, `reproduce::figures`).
pub(crate) const FONT: &str = "sans-serif";
static FONT_BYTES: &[u8] = include_bytes!("../../assets/fonts/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

/// Longest series drawn point by point; longer ones are decimated (every k-th point) to keep
/// PNG rendering fast without visibly changing a curve sampled at 1 kHz.
const MAX_POINTS: usize = 4000;

/// Figure size, pixels.
const WIDTH: u32 = 1100;
/// Height of one panel, pixels.
const PANEL_HEIGHT: u32 = 300;

const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(23, 190, 207),
];

/// One labelled curve.
#[derive(Clone, Debug, Default)]
pub struct Series {
    /// Legend text.
    pub label: String,
    /// Abscissae.
    pub xs: Vec<f64>,
    /// Ordinates (same length as `xs`).
    pub ys: Vec<f64>,
}

impl Series {
    /// A series from a label and two equally long columns.
    pub fn new(label: impl Into<String>, xs: Vec<f64>, ys: Vec<f64>) -> Self {
        Series {
            label: label.into(),
            xs,
            ys,
        }
    }
}

/// One subplot of a [`panels`] figure.
#[derive(Clone, Debug, Default)]
pub struct Panel {
    /// Y axis label (with units).
    pub y_label: String,
    /// Curves drawn in this panel.
    pub series: Vec<Series>,
}

impl Panel {
    /// A panel from a label and its curves.
    pub fn new(y_label: impl Into<String>, series: Vec<Series>) -> Self {
        Panel {
            y_label: y_label.into(),
            series,
        }
    }
}

/// Register the embedded font with plotters, once per process (every figure calls it first).
pub(crate) fn register_font() -> Result<()> {
    let mut result = Ok(());
    REGISTER.call_once(|| {
        result = plotters::style::register_font(FONT, FontStyle::Normal, FONT_BYTES)
            .map_err(|_| anyhow!("the embedded DejaVu Sans font could not be parsed"));
    });
    result
}

fn finite_points(s: &Series) -> Vec<(f64, f64)> {
    let step = s.xs.len().div_ceil(MAX_POINTS).max(1);
    s.xs.iter()
        .zip(&s.ys)
        .step_by(step)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| (*x, *y))
        .collect()
}

/// An axis range over `values` with 5 % padding; (−1, 1) without a finite value.
pub(crate) fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in values {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() || !hi.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo < 1e-9 {
        let pad = lo.abs().max(1.0) * 0.05;
        return (lo - pad, hi + pad);
    }
    let pad = 0.05 * (hi - lo);
    (lo - pad, hi + pad)
}

/// Vertically stacked panels sharing the x axis (e.g. one panel per axis x, y, z).
pub fn panels(path: &Path, title: &str, x_label: &str, panels: &[Panel]) -> Result<()> {
    register_font()?;
    if panels.is_empty() {
        return Err(anyhow!("no panels to draw in {}", path.display()));
    }
    let height = PANEL_HEIGHT * panels.len() as u32 + 40;
    let root = BitMapBackend::new(path, (WIDTH, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, (FONT, 22)).context("drawing title")?;
    let areas = root.split_evenly((panels.len(), 1));
    let points: Vec<Vec<Vec<(f64, f64)>>> = panels
        .iter()
        .map(|p| p.series.iter().map(finite_points).collect())
        .collect();
    let (x0, x1) = range(points.iter().flatten().flatten().map(|p| p.0));
    for ((panel, pts), area) in panels.iter().zip(&points).zip(areas) {
        let (y0, y1) = range(pts.iter().flatten().map(|p| p.1));
        let mut chart = ChartBuilder::on(&area)
            .margin(8)
            .x_label_area_size(32)
            .y_label_area_size(70)
            .build_cartesian_2d(x0..x1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc(panel.y_label.as_str())
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        draw_series(&mut chart, &panel.series, pts)?;
    }
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// One x–y chart (e.g. the horizontal trajectory). With `equal_aspect` the two axes share a
/// scale, so circles look round.
pub fn xy(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series],
    equal_aspect: bool,
) -> Result<()> {
    register_font()?;
    let pts: Vec<Vec<(f64, f64)>> = series.iter().map(finite_points).collect();
    let (mut x0, mut x1) = range(pts.iter().flatten().map(|p| p.0));
    let (mut y0, mut y1) = range(pts.iter().flatten().map(|p| p.1));
    let (w, h) = (900u32, 760u32);
    if equal_aspect {
        // Plot area is roughly (w − 90) × (h − 90) pixels; widen the shorter span to match.
        let (pw, ph) = (f64::from(w - 90), f64::from(h - 90));
        let scale = ((x1 - x0) / pw).max((y1 - y0) / ph);
        let (cx, cy) = (0.5 * (x0 + x1), 0.5 * (y0 + y1));
        (x0, x1) = (cx - 0.5 * scale * pw, cx + 0.5 * scale * pw);
        (y0, y1) = (cy - 0.5 * scale * ph, cy + 0.5 * scale * ph);
    }
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FONT, 22))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    draw_series(&mut chart, series, &pts)?;
    root.present()
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

fn draw_series<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    series: &[Series],
    pts: &[Vec<(f64, f64)>],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    for (i, (s, p)) in series.iter().zip(pts).enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(p.iter().copied(), color.stroke_width(2)))?
            .label(s.label.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    if series.iter().any(|s| !s.label.is_empty()) {
        chart
            .configure_series_labels()
            .label_font((FONT, 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panels_and_xy_write_png_files_with_the_embedded_font() {
        let dir = std::env::temp_dir().join(format!("adp-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let xs: Vec<f64> = (0..10_000).map(|i| i as f64 * 1e-3).collect();
        let ys: Vec<f64> = xs.iter().map(|t| (6.0 * t).sin()).collect();
        let mut with_nan = ys.clone();
        with_nan[10] = f64::NAN;
        let p = dir.join("panels.png");
        panels(
            &p,
            "test",
            "t (s)",
            &[
                Panel::new("a", vec![Series::new("sin", xs.clone(), ys.clone())]),
                Panel::new("b", vec![Series::new("nan", xs.clone(), with_nan)]),
            ],
        )
        .unwrap();
        let q = dir.join("xy.png");
        xy(
            &q,
            "xy",
            "x",
            "y",
            &[Series::new("c", ys.clone(), xs.clone())],
            true,
        )
        .unwrap();
        for f in [&p, &q] {
            let bytes = std::fs::read(f).unwrap();
            assert_eq!(&bytes[1..4], b"PNG", "{} is not a PNG", f.display());
            assert!(bytes.len() > 10_000, "{} suspiciously small", f.display());
        }
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn empty_figures_are_an_error_not_a_panic() {
        let p = std::env::temp_dir().join("adp-plot-empty.png");
        assert!(panels(&p, "t", "x", &[]).is_err());
    }
}
