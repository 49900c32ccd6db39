//! CSVs and PNG figures of the reproduction, in the spirit of the paper's Figures 3–12.
//!
//! The figures are drawn here (with plotters) rather than through `crate::offline::plot`,
//! because they need what a glance needs: the legend beside the plot, never over a curve; a look
//! (colour, width, dash) chosen per curve, so an ablation drawn over the run it ablates stays
//! visible; weights as small multiples, one panel each; tick labels that never read "-0.0".

use super::closed_loop::RunResult;
use super::find;
// The embedded font and the axis padding are `crate::offline::plot`'s (one copy of the font).
use crate::offline::plot::{FONT, range, register_font};
use anyhow::{Context, Result, anyhow};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use std::path::Path;

const AXES: [&str; 3] = ["x", "y", "z"];

/// Writes one run's trace as CSV (header + one row per trace sample, `{:.6e}` numbers), with
/// the `csv` crate.
pub fn write_csv(r: &RunResult, path: &Path) -> Result<()> {
    let tr = &r.trace;
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("creating {}", path.display()))?;
    let mut header = vec!["time_s".to_string()];
    for a in AXES {
        header.push(a.to_string());
    }
    for a in AXES {
        header.push(format!("ref_{a}"));
    }
    for n in ["e_px", "e_py", "e_pz", "e_vx", "e_vy", "e_vz"] {
        header.push(n.to_string());
    }
    for g in ["u", "u_d", "u_e", "delta_hat_v", "delta_v"] {
        for a in AXES {
            header.push(format!("{g}_{a}"));
        }
    }
    header.extend(["J_u".to_string(), "J_e".to_string(), "sigma".to_string()]);
    let nw = tr.w.first().map_or(0, Vec::len);
    let na = tr.w_actor.first().map_or(0, Vec::len);
    header.extend((0..nw).map(|i| format!("w{i}")));
    header.extend((0..na).map(|i| format!("wa{i}")));
    w.write_record(&header)?;
    for i in 0..tr.t.len() {
        let mut row: Vec<f64> = vec![tr.t[i]];
        row.extend(tr.p[i].iter());
        row.extend(tr.p_d[i].iter());
        row.extend(tr.e[i].iter());
        for v in [
            &tr.u[i],
            &tr.u_d[i],
            &tr.u_e[i],
            &tr.delta_hat_v[i],
            &tr.delta_v[i],
        ] {
            row.extend(v.iter());
        }
        row.extend([tr.j_u[i], tr.j_e[i], tr.sigma[i]]);
        row.extend(tr.w[i].iter());
        row.extend(tr.w_actor[i].iter());
        w.write_record(row.iter().map(|x| format!("{x:.6e}")))?;
    }
    w.flush()
        .with_context(|| format!("writing {}", path.display()))
}

// ---------------------------------------------------------------------------------- drawing

/// Longest curve drawn point by point; longer ones are decimated.
const MAX_POINTS: usize = 4000;
/// Figure width, pixels, of which the legend column takes [`LEGEND_W`].
const WIDTH: u32 = 1200;
const LEGEND_W: u32 = 190;

/// Colours by role: the proposed controller (ADP1) stands out; the rest are distinct.
mod color {
    use plotters::style::RGBColor;
    pub const DR: RGBColor = RGBColor(31, 119, 180);
    pub const ADP1: RGBColor = RGBColor(214, 39, 40);
    pub const ADP2: RGBColor = RGBColor(44, 160, 44);
    pub const ABLATION: RGBColor = RGBColor(90, 90, 90);
    pub const DR_W20: RGBColor = RGBColor(255, 127, 14);
    pub const REFERENCE: RGBColor = RGBColor(0, 0, 0);
    pub const TRUE: RGBColor = RGBColor(31, 119, 180);
    pub const ESTIMATE: RGBColor = RGBColor(214, 39, 40);
    pub const WEIGHT: RGBColor = RGBColor(148, 103, 189);
}

/// How a curve is drawn.
#[derive(Clone, Copy, Debug)]
struct Look {
    color: RGBColor,
    width: u32,
    dashed: bool,
}

impl Look {
    fn solid(color: RGBColor) -> Self {
        Look {
            color,
            width: 2,
            dashed: false,
        }
    }

    /// Dashed, drawn over the curve it is compared with: the one below shows between dashes.
    fn dashed(color: RGBColor) -> Self {
        Look {
            color,
            width: 2,
            dashed: true,
        }
    }
}

/// The look of a run in every figure, by run key.
fn look_of(key: &str) -> Look {
    match key {
        "iva_dr" | "ivb_dr_w10" => Look::solid(color::DR),
        "ivb_dr_w20" => Look::solid(color::DR_W20),
        "iva_adp1" | "ivb_adp1" => Look {
            width: 3,
            ..Look::solid(color::ADP1)
        },
        "iva_adp2" => Look::solid(color::ADP2),
        k if k.ends_with("adp1_gains") => Look::dashed(color::ABLATION),
        _ => Look::solid(color::REFERENCE),
    }
}

/// One labelled curve.
#[derive(Clone, Debug)]
struct Curve {
    label: String,
    points: Vec<(f64, f64)>,
    look: Look,
}

impl Curve {
    fn new(label: impl Into<String>, xs: &[f64], ys: &[f64], look: Look) -> Self {
        let step = xs.len().div_ceil(MAX_POINTS).max(1);
        let points = xs
            .iter()
            .zip(ys)
            .step_by(step)
            .filter(|(x, y)| x.is_finite() && y.is_finite())
            .map(|(x, y)| (*x, *y))
            .collect();
        Curve {
            label: label.into(),
            points,
            look,
        }
    }
}

/// One plot of a figure.
#[derive(Clone, Debug)]
struct Plot {
    /// Small title above the plot (small multiples), if any.
    title: Option<String>,
    y_label: String,
    curves: Vec<Curve>,
}

impl Plot {
    fn new(y_label: impl Into<String>, curves: Vec<Curve>) -> Self {
        Plot {
            title: None,
            y_label: y_label.into(),
            curves,
        }
    }
}

/// A figure: plots in a grid of `cols` columns, one legend (the curves' labels, first seen
/// first) in a column of its own to the right.
struct Figure<'a> {
    title: &'a str,
    x_label: &'a str,
    plots: Vec<Plot>,
    cols: usize,
    plot_height: u32,
    /// Same scale on both axes (x–y trajectories).
    equal_aspect: bool,
}

/// A tick label for `v` on an axis spanning `span`: as many decimals as the tick spacing
/// needs, and never "-0" (a value that rounds to zero is "0").
fn tick(v: f64, span: f64) -> String {
    let step = (span / 5.0).abs().max(1e-12);
    let decimals = (-step.log10().floor()).clamp(0.0, 6.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        "0".to_string()
    } else {
        s
    }
}

type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

fn draw_curves(chart: &mut Chart<'_, '_>, curves: &[Curve]) -> Result<()> {
    for c in curves {
        let style = c.look.color.stroke_width(c.look.width);
        if c.look.dashed {
            chart
                .draw_series(DashedLineSeries::new(
                    c.points.iter().copied(),
                    10,
                    7,
                    style,
                ))
                .map_err(|e| anyhow!("{e}"))?;
        } else {
            chart
                .draw_series(LineSeries::new(c.points.iter().copied(), style))
                .map_err(|e| anyhow!("{e}"))?;
        }
    }
    Ok(())
}

/// A drawing area of a figure (the whole image, the plots' part, the legend's column, one plot).
type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;

impl Figure<'_> {
    /// Draw the figure into the PNG `path`: title, legend column, then each plot of the grid.
    fn draw(&self, path: &Path) -> Result<()> {
        register_font()?;
        if self.plots.is_empty() {
            return Err(anyhow!("no plots to draw in {}", path.display()));
        }
        let rows = self.plots.len().div_ceil(self.cols);
        let height = self.plot_height * rows as u32 + 44;
        let root = BitMapBackend::new(path, (WIDTH, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
        let root = root
            .titled(self.title, (FONT, 22))
            .map_err(|e| anyhow!("drawing title: {e}"))?;
        let legend = self.legend();
        let (main, side) = if legend.is_empty() {
            (root.clone(), None)
        } else {
            let (w, _) = root.dim_in_pixel();
            let (m, s) = root.split_horizontally(w - LEGEND_W);
            (m, Some(s))
        };
        if let Some(side) = side {
            draw_legend(&side, &legend)?;
        }
        let areas = main.split_evenly((rows, self.cols));
        let all_x = self
            .plots
            .iter()
            .flat_map(|p| &p.curves)
            .flat_map(|c| &c.points);
        let x_range = range(all_x.map(|p| p.0));
        for (k, (plot, area)) in self.plots.iter().zip(areas).enumerate() {
            let (xs, ys) = self.ranges(plot, &area, x_range);
            let bottom = k / self.cols == rows - 1;
            self.draw_plot(plot, &area, bottom, xs, ys)?;
        }
        root.present()
            .with_context(|| format!("writing {}", path.display()))?;
        Ok(())
    }

    /// The legend: every distinct label with its look, first seen first (one legend per
    /// figure, in a column that no plot reaches, so it never hides a curve).
    fn legend(&self) -> Vec<(&str, Look)> {
        let mut legend: Vec<(&str, Look)> = Vec::new();
        for c in self.plots.iter().flat_map(|p| &p.curves) {
            if !c.label.is_empty() && !legend.iter().any(|(l, _)| *l == c.label) {
                legend.push((c.label.as_str(), c.look));
            }
        }
        legend
    }

    /// The x and y ranges of `plot` in `area`: the figure's common `x_range` and the plot's own
    /// y range or, for an equal-aspect figure, the plot's ranges widened about their centre to
    /// one scale (metres per pixel) on both axes.
    fn ranges(
        &self,
        plot: &Plot,
        area: &Area<'_>,
        x_range: (f64, f64),
    ) -> ((f64, f64), (f64, f64)) {
        let (mut px0, mut px1) = x_range;
        let (mut y0, mut y1) = range(plot.curves.iter().flat_map(|c| &c.points).map(|p| p.1));
        if self.equal_aspect {
            let (px, py) = plot.curves.iter().flat_map(|c| &c.points).fold(
                (Vec::new(), Vec::new()),
                |(mut a, mut b), p| {
                    a.push(p.0);
                    b.push(p.1);
                    (a, b)
                },
            );
            (px0, px1) = range(px.into_iter());
            (y0, y1) = range(py.into_iter());
            let (w, h) = area.dim_in_pixel();
            let (pw, ph) = (
                f64::from(w.saturating_sub(90)),
                f64::from(h.saturating_sub(90)),
            );
            let scale = ((px1 - px0) / pw).max((y1 - y0) / ph);
            let (cx, cy) = (0.5 * (px0 + px1), 0.5 * (y0 + y1));
            (px0, px1) = (cx - 0.5 * scale * pw, cx + 0.5 * scale * pw);
            (y0, y1) = (cy - 0.5 * scale * ph, cy + 0.5 * scale * ph);
        }
        ((px0, px1), (y0, y1))
    }

    /// Draw one plot in `area` over the ranges given: its caption, mesh and curves. Only the
    /// `bottom` row (or an equal-aspect plot) names the x axis, and it alone gets room for it.
    fn draw_plot(
        &self,
        plot: &Plot,
        area: &Area<'_>,
        bottom: bool,
        (px0, px1): (f64, f64),
        (y0, y1): (f64, f64),
    ) -> Result<()> {
        let mut builder = ChartBuilder::on(area);
        builder
            .margin(8)
            .x_label_area_size(if bottom { 34 } else { 18 })
            .y_label_area_size(72);
        if let Some(t) = &plot.title {
            builder.caption(t, (FONT, 15));
        }
        let mut chart = builder
            .build_cartesian_2d(px0..px1, y0..y1)
            .map_err(|e| anyhow!("{e}"))?;
        let (xspan, yspan) = (px1 - px0, y1 - y0);
        let xf = move |v: &f64| tick(*v, xspan);
        let yf = move |v: &f64| tick(*v, yspan);
        let mut mesh = chart.configure_mesh();
        mesh.y_desc(plot.y_label.as_str())
            .x_label_formatter(&xf)
            .y_label_formatter(&yf)
            .label_style((FONT, 13))
            .axis_desc_style((FONT, 14))
            .light_line_style(RGBColor(235, 235, 235));
        if bottom || self.equal_aspect {
            mesh.x_desc(self.x_label);
        }
        mesh.draw().map_err(|e| anyhow!("{e}"))?;
        draw_curves(&mut chart, &plot.curves)
    }
}

/// Draw the legend down the `side` column: per entry a line sample in the curve's look (a
/// dashed one as two strokes) and its label.
fn draw_legend(side: &Area<'_>, legend: &[(&str, Look)]) -> Result<()> {
    for (i, (label, look)) in legend.iter().enumerate() {
        let y = 40 + 26 * i as i32;
        let style = look.color.stroke_width(look.width);
        let line = if look.dashed {
            vec![(10, y), (22, y), (30, y), (42, y)]
        } else {
            vec![(10, y), (42, y)]
        };
        if look.dashed {
            side.draw(&PathElement::new(vec![line[0], line[1]], style))
                .and_then(|_| side.draw(&PathElement::new(vec![line[2], line[3]], style)))
                .map_err(|e| anyhow!("{e}"))?;
        } else {
            side.draw(&PathElement::new(line, style))
                .map_err(|e| anyhow!("{e}"))?;
        }
        side.draw(&Text::new(label.to_string(), (50, y - 8), (FONT, 15)))
            .map_err(|e| anyhow!("{e}"))?;
    }
    Ok(())
}

// --------------------------------------------------------------------------------- figures

/// A run's curve of `f(sample)` against time.
fn curve_of(r: &RunResult, f: impl Fn(usize) -> f64) -> Curve {
    let ys: Vec<f64> = (0..r.trace.t.len()).map(f).collect();
    Curve::new(r.spec.label, &r.trace.t, &ys, look_of(r.spec.key))
}

/// One plot per axis comparing `keys` on the quantity `f(run, sample, axis)`. The runs are
/// drawn in the order given (the last on top).
fn per_axis(
    runs: &[RunResult],
    keys: &[&str],
    y: &str,
    f: impl Fn(&RunResult, usize, usize) -> f64,
) -> Vec<Plot> {
    (0..3)
        .map(|a| {
            let curves = keys
                .iter()
                .map(|k| {
                    let r = find(runs, k);
                    curve_of(r, |i| f(r, i, a))
                })
                .collect();
            Plot::new(format!("{y} {}", AXES[a]), curves)
        })
        .collect()
}

/// Weights as small multiples: one plot per weight, its final value in the title.
fn weights(r: &RunResult, actor: bool, symbol: &str) -> Vec<Plot> {
    let w = if actor { &r.trace.w_actor } else { &r.trace.w };
    let n = w.first().map_or(0, Vec::len);
    (0..n)
        .map(|j| {
            let ys: Vec<f64> = w.iter().map(|v| v[j]).collect();
            let last = ys.last().copied().unwrap_or(f64::NAN);
            Plot {
                title: Some(format!(
                    "{symbol}{} → {}",
                    j + 1,
                    tick(last, last.abs().max(1e-3))
                )),
                y_label: String::new(),
                curves: vec![Curve::new("", &r.trace.t, &ys, Look::solid(color::WEIGHT))],
            }
        })
        .collect()
}

fn stacked<'a>(title: &'a str, plots: Vec<Plot>) -> Figure<'a> {
    Figure {
        title,
        x_label: "t (s)",
        plots,
        cols: 1,
        plot_height: 300,
        equal_aspect: false,
    }
}

fn grid<'a>(title: &'a str, plots: Vec<Plot>) -> Figure<'a> {
    Figure {
        title,
        x_label: "t (s)",
        plots,
        cols: 3,
        plot_height: 190,
        equal_aspect: false,
    }
}

/// The runs compared in IV.A's figures, drawn in this order (ADP1, the proposed, on top).
const IVA_RUNS: [&str; 3] = ["iva_dr", "iva_adp2", "iva_adp1"];
/// The runs compared in IV.B's figures (Table 2's rows), ADP1 on top.
const IVB_RUNS: [&str; 3] = ["ivb_dr_w10", "ivb_dr_w20", "ivb_adp1"];

/// A figure and the name of its PNG.
type Named = (&'static str, Figure<'static>);

/// Writes every figure; returns how many.
pub fn write_all(runs: &[RunResult], out: &Path) -> Result<usize> {
    let mut figures = iva_figures(runs);
    figures.extend(ivb_figures(runs));
    figures.push(("sigma_pe_monitor.png", sigma_figure(runs)));
    figures.push(("trajectory_xy_iva.png", trajectory_figure(runs)));
    for (name, fig) in &figures {
        fig.draw(&out.join(name))?;
    }
    Ok(figures.len())
}

/// Figures 3–9 (IV.A, the Table 1 disturbance): errors, disturbance, inputs, weights, value.
fn iva_figures(runs: &[RunResult]) -> Vec<Named> {
    let adp1 = find(runs, "iva_adp1");
    let adp2 = find(runs, "iva_adp2");
    // The ablation (DR with ADP1's gains, no learning) is listed before ADP1, so ADP1 is drawn
    // on top and the dashed ablation shows where the two differ.
    let value_keys = ["iva_dr", "iva_adp2", "iva_adp1", "iva_dr_adp1_gains"];
    vec![
        (
            "fig03_errors_iva.png",
            stacked(
                "Fig. 3 — position tracking errors, IV.A (Table 1 disturbance)",
                per_axis(runs, &IVA_RUNS, "e_p (m)", |r, i, k| r.trace.e[i][k]),
            ),
        ),
        (
            "fig04_disturbance_iva.png",
            stacked(
                "Fig. 4 — lumped disturbance δ_v and its ESO estimate (ADP1, IV.A)",
                disturbance_and_estimate(adp1),
            ),
        ),
        (
            "fig05_inputs_iva.png",
            stacked(
                "Fig. 5 — control inputs u (virtual acceleration net of gravity), IV.A",
                per_axis(runs, &IVA_RUNS, "u (m/s²)", |r, i, k| r.trace.u[i][k]),
            ),
        ),
        (
            "fig06_critic_adp1.png",
            grid(
                "Fig. 6 — critic weights Ŵ, ADP1 (IV.A), final values in the titles",
                weights(adp1, false, "Ŵ"),
            ),
        ),
        (
            "fig07_actor_adp2.png",
            grid(
                "Fig. 7 — actor weights, ADP2 (IV.A)",
                weights(adp2, true, "Ŵa"),
            ),
        ),
        (
            "fig08_critic_adp2.png",
            grid(
                "Fig. 8 — critic weights, ADP2 (IV.A)",
                weights(adp2, false, "Ŵc"),
            ),
        ),
        (
            "fig09_value_iva.png",
            stacked(
                "Fig. 9 — value function along the run, IV.A (with the no-learning ablation)",
                value(runs, &value_keys),
            ),
        ),
    ]
}

/// Figures 10–12 (IV.B, the Section IV.B disturbance): errors, estimation error, value.
fn ivb_figures(runs: &[RunResult]) -> Vec<Named> {
    vec![
        (
            "fig10_errors_ivb.png",
            stacked(
                "Fig. 10 — position tracking errors, IV.B, DR with two bandwidths and ADP1",
                per_axis(runs, &IVB_RUNS, "e_p (m)", |r, i, k| r.trace.e[i][k]),
            ),
        ),
        (
            "fig11_disturbance_error_ivb.png",
            stacked(
                "Fig. 11 — disturbance estimation error δ_v − δ̂_v, IV.B",
                per_axis(
                    runs,
                    &["ivb_dr_w10", "ivb_dr_w20"],
                    "δ̃_v (m/s²)",
                    |r, i, k| r.trace.delta_v[i][k] - r.trace.delta_hat_v[i][k],
                ),
            ),
        ),
        (
            "fig12_value_ivb.png",
            stacked(
                "Fig. 12 — value function, IV.B: ADP1 vs DR with two bandwidths (and the ablation)",
                value(
                    runs,
                    &["ivb_dr_w10", "ivb_dr_w20", "ivb_adp1", "ivb_dr_adp1_gains"],
                ),
            ),
        ),
    ]
}

/// Per axis, the true lumped disturbance δ_v of run `r` and its ESO estimate dashed over it
/// (Figure 4).
fn disturbance_and_estimate(r: &RunResult) -> Vec<Plot> {
    (0..3)
        .map(|k| {
            let t = &r.trace.t;
            let truth: Vec<f64> = r.trace.delta_v.iter().map(|v| v[k]).collect();
            let est: Vec<f64> = r.trace.delta_hat_v.iter().map(|v| v[k]).collect();
            Plot::new(
                format!("δ_v{} (m/s²)", AXES[k]),
                vec![
                    Curve::new("true δ_v", t, &truth, Look::solid(color::TRUE)),
                    Curve::new("ESO δ̂_v", t, &est, Look::dashed(color::ESTIMATE)),
                ],
            )
        })
        .collect()
}

/// The value function ∫ eᵀe + uᵀu dt of the runs `keys` along time, in one plot (Figures 9
/// and 12), drawn in the order given.
fn value(runs: &[RunResult], keys: &[&str]) -> Vec<Plot> {
    vec![Plot::new(
        "∫ eᵀe + uᵀu dt",
        keys.iter()
            .map(|k| {
                let r = find(runs, k);
                curve_of(r, |i| r.trace.j_u[i])
            })
            .collect(),
    )]
}

/// The PE monitor σ = λ_min(N) of ADP1 in IV.A and IV.B (not a figure of the paper: it shows
/// why the weights do not converge in finite time).
fn sigma_figure(runs: &[RunResult]) -> Figure<'static> {
    let sigma = ["iva_adp1", "ivb_adp1"]
        .iter()
        .zip([Look::solid(color::ADP1), Look::dashed(color::DR)])
        .map(|(k, look)| {
            let r = find(runs, k);
            let ys: Vec<f64> = r.trace.sigma.clone();
            Curve::new(
                format!("ADP1 {}", &k[..3].to_uppercase()),
                &r.trace.t,
                &ys,
                look,
            )
        })
        .collect();
    stacked(
        "PE monitor σ = λ_min(N), ADP1 (IV.A and IV.B)",
        vec![Plot::new("σ", sigma)],
    )
}

/// IV.A's horizontal trajectories with the reference dashed on top, x and y to one scale.
fn trajectory_figure(runs: &[RunResult]) -> Figure<'static> {
    let reference = {
        let r = find(runs, "iva_dr");
        let xs: Vec<f64> = r.trace.p_d.iter().map(|p| p.x).collect();
        let ys: Vec<f64> = r.trace.p_d.iter().map(|p| p.y).collect();
        Curve::new("reference p_d", &xs, &ys, Look::dashed(color::REFERENCE))
    };
    let traj: Vec<Curve> = IVA_RUNS
        .iter()
        .map(|k| {
            let r = find(runs, k);
            let xs: Vec<f64> = r.trace.p.iter().map(|p| p.x).collect();
            let ys: Vec<f64> = r.trace.p.iter().map(|p| p.y).collect();
            Curve::new(r.spec.label, &xs, &ys, look_of(k))
        })
        .chain(std::iter::once(reference))
        .collect();
    Figure {
        title: "Horizontal trajectory, IV.A (ENU: x east, y north)",
        x_label: "x (m)",
        plots: vec![Plot::new("y (m)", traj)],
        cols: 1,
        plot_height: 760,
        equal_aspect: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_never_read_minus_zero_and_follow_the_spacing() {
        assert_eq!(tick(-0.0, 1.0), "0");
        assert_eq!(tick(-0.00004, 1.0), "0");
        assert_eq!(tick(-1e-9, 0.02), "0");
        assert_eq!(tick(0.3, 1.0), "0.3");
        assert_eq!(tick(-0.5, 4.0), "-0.5");
        assert_eq!(tick(150.0, 800.0), "150");
        assert_eq!(tick(0.003, 0.02), "0.003");
    }

    #[test]
    fn a_figure_with_small_multiples_and_a_side_legend_renders() {
        let dir = std::env::temp_dir().join(format!("adp-figures-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let t: Vec<f64> = (0..2000).map(|i| i as f64 * 1e-2).collect();
        let plots = (0..6)
            .map(|j| Plot {
                title: Some(format!("W{j}")),
                y_label: String::new(),
                curves: vec![
                    Curve::new(
                        "a",
                        &t,
                        &t.iter().map(|x| (x + j as f64).sin()).collect::<Vec<_>>(),
                        look_of("iva_adp1"),
                    ),
                    Curve::new(
                        "b",
                        &t,
                        &t.iter().map(|x| x.cos()).collect::<Vec<_>>(),
                        look_of("iva_dr_adp1_gains"),
                    ),
                ],
            })
            .collect();
        let path = dir.join("grid.png");
        grid("test", plots).draw(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        assert!(bytes.len() > 10_000);
        assert!(stacked("empty", vec![]).draw(&dir.join("e.png")).is_err());
        std::fs::remove_dir_all(&dir).ok();
    }
}
