//! `adp-bridge report flight.csv --out DIR`: the paper-style figures of a flight log, drawn
//! with [`super::plot`] (embedded font): trajectory XY and altitude, tracking errors, control
//! inputs, disturbance estimate, critic weights and value function. (Labels avoid combining
//! accents, which the embedded font cannot place.)

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use super::flightlog::{self, LogData};
use super::plot::{self, Panel, Series};

/// Write every figure of `log` into `out`; returns the files written.
pub fn run(log: &Path, out: &Path) -> Result<Vec<PathBuf>> {
    let d = flightlog::read(log)?;
    if d.is_empty() {
        anyhow::bail!("{} has no rows", log.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    figures(&d, out)
}

/// The rows of the `track` phase (the bridge flying the trajectory).
fn track_rows(d: &LogData) -> Vec<usize> {
    (0..d.len()).filter(|&i| d.phase[i] == "track").collect()
}

/// A column if the log has it (older logs lack the newer ones), else NaN per row.
fn col_or_nan(d: &LogData, name: &str) -> Vec<f64> {
    d.col(name)
        .map(|c| c.to_vec())
        .unwrap_or_else(|_| vec![f64::NAN; d.len()])
}

/// The horizontal command per row: the commanded acceleration after the inner-loop lead
/// (`uc_*`) when the log has it, else the law's `u_*`.
fn command_xy(d: &LogData) -> Result<(Vec<f64>, Vec<f64>, &'static str)> {
    let ucx = col_or_nan(d, "uc_x");
    if ucx.iter().any(|v| v.is_finite()) {
        Ok((ucx, col_or_nan(d, "uc_y"), "uc"))
    } else {
        Ok((d.col("u_x")?.to_vec(), d.col("u_y")?.to_vec(), "u"))
    }
}

/// The oscillation diagnosis of the `track` phase ([`super::diagnose`]).
pub fn diagnosis(d: &LogData) -> Result<Diagnosis> {
    let rows = track_rows(d);
    let t = d.col("time_s")?;
    let (ux, uy, which) = command_xy(d)?;
    let lim = d.col("tilt_limited")?;
    let q_cmd = [d.col("q_w")?, d.col("q_x")?, d.col("q_y")?, d.col("q_z")?];
    let q_meas = [
        col_or_nan(d, "qm_w"),
        col_or_nan(d, "qm_x"),
        col_or_nan(d, "qm_y"),
        col_or_nan(d, "qm_z"),
    ];
    let tilt = |q: [f64; 4]| super::diagnose::tilt_of_q(&q);
    let ts: Vec<f64> = rows.iter().map(|&i| t[i]).collect();
    let u: Vec<[f64; 2]> = rows.iter().map(|&i| [ux[i], uy[i]]).collect();
    let l: Vec<bool> = rows.iter().map(|&i| lim[i] > 0.5).collect();
    let tc: Vec<f64> = rows
        .iter()
        .map(|&i| tilt([q_cmd[0][i], q_cmd[1][i], q_cmd[2][i], q_cmd[3][i]]))
        .collect();
    let tm: Vec<f64> = rows
        .iter()
        .map(|&i| tilt([q_meas[0][i], q_meas[1][i], q_meas[2][i], q_meas[3][i]]))
        .collect();
    Ok(Diagnosis {
        osc: super::diagnose::oscillation(&ts, &u, &l, &tc, &tm),
        command: which,
    })
}

/// [`diagnosis`]'s result and which command column it used.
#[derive(Clone, Copy, Debug)]
pub struct Diagnosis {
    /// The numbers.
    pub osc: super::diagnose::Oscillation,
    /// `uc` (commanded after the lead) or `u` (the law's output, older logs).
    pub command: &'static str,
}

impl std::fmt::Display for Diagnosis {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let o = &self.osc;
        writeln!(f, "oscillation (track phase, {} steps):", o.steps)?;
        writeln!(
            f,
            "  horizontal {} about its 1 s average: {:.3} m/s² RMS",
            self.command, o.fluctuation
        )?;
        writeln!(
            f,
            "  dominant frequency {:.2} Hz, amplitude {:.2} m/s² ({:.0} % of the fluctuation's power)",
            o.dominant_hz,
            o.amplitude,
            100.0 * o.tone_share
        )?;
        writeln!(f, "  tilt-limited steps: {:.1} %", 100.0 * o.tilt_limited)?;
        if o.tilt_meas_deg.is_finite() {
            writeln!(
                f,
                "  tilt commanded {:.1}° RMS, achieved {:.1}° RMS, difference {:.1}° RMS",
                o.tilt_cmd_deg, o.tilt_meas_deg, o.tilt_err_deg
            )?;
        } else {
            writeln!(
                f,
                "  tilt commanded {:.1}° RMS (no measured attitude in this log)",
                o.tilt_cmd_deg
            )?;
        }
        if o.limit_cycle {
            write!(
                f,
                "  WARNING: limit cycle at {:.2} Hz: the horizontal command swings by {:.1} m/s² \
                 ({:.0} % of steps at the tilt limit) instead of following the trajectory",
                o.dominant_hz,
                o.amplitude,
                100.0 * o.tilt_limited
            )
        } else if o.saturated {
            write!(
                f,
                "  no limit cycle; WARNING: {:.0} % of steps at the tilt limit (the trajectory \
                 asks for more tilt than allowed)",
                100.0 * o.tilt_limited
            )
        } else {
            write!(f, "  no limit cycle")
        }
    }
}

/// δ̂ against a known linear drag `−k v` over the `track` phase: the RMS of `δ̂ − (−k v)` over
/// the RMS of `−k v`, horizontal axes together.
pub fn drag_mismatch(d: &LogData, k: f64) -> Result<f64> {
    let rows = track_rows(d);
    let (dx, dy, vx, vy) = (
        d.col("dhat_x")?,
        d.col("dhat_y")?,
        d.col("vx")?,
        d.col("vy")?,
    );
    let (mut num, mut den) = (0.0, 0.0);
    for &i in &rows {
        let (ex, ey) = (dx[i] + k * vx[i], dy[i] + k * vy[i]);
        num += ex * ex + ey * ey;
        den += k * k * (vx[i] * vx[i] + vy[i] * vy[i]);
    }
    Ok((num / den).sqrt())
}

/// The column `col` against time, labelled `label`.
fn s(d: &LogData, label: &str, col: &str) -> Result<Series> {
    Ok(Series::new(
        label,
        d.col("time_s")?.to_vec(),
        d.col(col)?.to_vec(),
    ))
}

/// The x axis of every time plot.
const TIME_AXIS: &str = "time (s)";

/// Draw the figures of `d` into `out`; returns the files written, in drawing order.
pub fn figures(d: &LogData, out: &Path) -> Result<Vec<PathBuf>> {
    let mut files = vec![
        trajectory_figure(d, out)?,
        altitude_figure(d, out)?,
        errors_figure(d, out)?,
        inputs_figure(d, out)?,
        disturbance_figure(d, out)?,
    ];
    files.extend(weights_figure(d, out)?);
    files.push(value_figure(d, out)?);
    files.push(setpoint_figure(d, out)?);
    files.push(oscillation_figure(d, out)?);
    Ok(files)
}

/// The horizontal trajectory, flown against the reference, x and y to one scale.
fn trajectory_figure(d: &LogData, out: &Path) -> Result<PathBuf> {
    let p = out.join("trajectory_xy.png");
    let xy = |a: &str, b: &str, label: &str| -> Result<Series> {
        Ok(Series::new(label, d.col(a)?.to_vec(), d.col(b)?.to_vec()))
    };
    plot::xy(
        &p,
        "Trajectory (ENU)",
        "x east (m)",
        "y north (m)",
        &[xy("ref_x", "ref_y", "reference")?, xy("x", "y", "flown")?],
        true,
    )?;
    Ok(p)
}

/// The altitude flown against the reference.
fn altitude_figure(d: &LogData, out: &Path) -> Result<PathBuf> {
    let p = out.join("altitude.png");
    plot::panels(
        &p,
        "Altitude",
        TIME_AXIS,
        &[Panel::new(
            "z up (m)",
            vec![s(d, "reference", "ref_z")?, s(d, "flown", "z")?],
        )],
    )?;
    Ok(p)
}

/// The position and velocity tracking errors, per axis.
fn errors_figure(d: &LogData, out: &Path) -> Result<PathBuf> {
    let p = out.join("tracking_errors.png");
    plot::panels(
        &p,
        "Tracking errors e = X − X_d",
        TIME_AXIS,
        &[
            Panel::new(
                "position error (m)",
                vec![
                    s(d, "e_x", "e_x")?,
                    s(d, "e_y", "e_y")?,
                    s(d, "e_z", "e_z")?,
                ],
            ),
            Panel::new(
                "velocity error (m/s)",
                vec![
                    s(d, "e_vx", "e_vx")?,
                    s(d, "e_vy", "e_vy")?,
                    s(d, "e_vz", "e_vz")?,
                ],
            ),
        ],
    )?;
    Ok(p)
}

/// The control inputs u = u_d + u_e and their two parts, one panel per axis.
fn inputs_figure(d: &LogData, out: &Path) -> Result<PathBuf> {
    let p = out.join("control_inputs.png");
    let axis = |k: &str| -> Result<Panel> {
        Ok(Panel::new(
            format!("u_{k} (m/s²)"),
            vec![
                s(d, "u", &format!("u_{k}"))?,
                s(d, "u_d", &format!("ud_{k}"))?,
                s(d, "u_e", &format!("ue_{k}"))?,
            ],
        ))
    };
    plot::panels(
        &p,
        "Control inputs u = u_d + u_e",
        TIME_AXIS,
        &[axis("x")?, axis("y")?, axis("z")?],
    )?;
    Ok(p)
}

/// The ESO's estimate of the lumped disturbance δ, per axis.
fn disturbance_figure(d: &LogData, out: &Path) -> Result<PathBuf> {
    let p = out.join("disturbance_estimate.png");
    plot::panels(
        &p,
        "ESO estimate of the lumped disturbance δ",
        TIME_AXIS,
        &[Panel::new(
            "δ estimate (m/s²)",
            vec![
                s(d, "x", "dhat_x")?,
                s(d, "y", "dhat_y")?,
                s(d, "z", "dhat_z")?,
            ],
        )],
    )?;
    Ok(p)
}

/// The critic weights Ŵ, if the log has any (a DR flight has none).
fn weights_figure(d: &LogData, out: &Path) -> Result<Option<PathBuf>> {
    let names = d.weight_names();
    if names.is_empty() {
        return Ok(None);
    }
    let p = out.join("critic_weights.png");
    let series: Result<Vec<Series>> = names.iter().map(|n| s(d, n, n)).collect();
    plot::panels(
        &p,
        "Critic weights Ŵ",
        TIME_AXIS,
        &[Panel::new("Ŵ", series?)],
    )?;
    Ok(Some(p))
}

/// The critic's value V(e) and the cost rate it learns from.
fn value_figure(d: &LogData, out: &Path) -> Result<PathBuf> {
    let p = out.join("value_function.png");
    plot::panels(
        &p,
        "Value function and cost",
        TIME_AXIS,
        &[
            Panel::new("V(e) = Ŵᵀφ(e)", vec![s(d, "critic value", "value")?]),
            Panel::new("cost", vec![s(d, "eᵀQe + u_eᵀRu_e", "cost_e")?]),
        ],
    )?;
    Ok(p)
}

/// The setpoint sent to the flight controller: attitude quaternion and thrust.
fn setpoint_figure(d: &LogData, out: &Path) -> Result<PathBuf> {
    let p = out.join("setpoint.png");
    plot::panels(
        &p,
        "Setpoint sent",
        TIME_AXIS,
        &[
            Panel::new(
                "q (NED/FRD)",
                vec![
                    s(d, "q_w", "q_w")?,
                    s(d, "q_x", "q_x")?,
                    s(d, "q_y", "q_y")?,
                    s(d, "q_z", "q_z")?,
                ],
            ),
            Panel::new("thrust (0..1)", vec![s(d, "thrust", "thrust")?]),
        ],
    )?;
    Ok(p)
}

/// Oscillation: the horizontal command with its 1 s average, and the tilt commanded vs
/// achieved, over the whole log (what [`diagnosis`] summarises for the track phase).
fn oscillation_figure(d: &LogData, out: &Path) -> Result<PathBuf> {
    let (ux, uy, which) = command_xy(d)?;
    let tt = d.col("time_s")?.to_vec();
    let p = out.join("oscillation.png");
    plot::panels(
        &p,
        "Oscillation: horizontal command and tilt",
        TIME_AXIS,
        &[
            Panel::new(
                format!("{which}_x (m/s²)"),
                vec![
                    Series::new(which, tt.clone(), ux.clone()),
                    Series::new("1 s average", tt.clone(), one_second_average(&tt, &ux)),
                ],
            ),
            Panel::new(
                format!("{which}_y (m/s²)"),
                vec![
                    Series::new(which, tt.clone(), uy.clone()),
                    Series::new("1 s average", tt.clone(), one_second_average(&tt, &uy)),
                ],
            ),
            Panel::new(
                "tilt (deg)",
                vec![
                    Series::new("commanded", tt.clone(), tilt_deg(d, "q")),
                    Series::new("achieved", tt.clone(), tilt_deg(d, "qm")),
                ],
            ),
        ],
    )?;
    Ok(p)
}

/// The 1 s moving average of `x` over the times `t`, NaN where `x` is (the average skips the
/// missing rows rather than spreading them).
fn one_second_average(t: &[f64], x: &[f64]) -> Vec<f64> {
    let ok: Vec<usize> = (0..x.len()).filter(|&i| x[i].is_finite()).collect();
    let ts: Vec<f64> = ok.iter().map(|&i| t[i]).collect();
    let v: Vec<f64> = ok.iter().map(|&i| x[i]).collect();
    let m = super::diagnose::moving_average(&ts, &v, 1.0);
    let mut out = vec![f64::NAN; x.len()];
    for (k, &i) in ok.iter().enumerate() {
        out[i] = m[k];
    }
    out
}

/// The tilt (deg) per row of the quaternion columns `{prefix}_w..z` (`q` commanded, `qm`
/// measured; NaN where the log lacks them).
fn tilt_deg(d: &LogData, prefix: &str) -> Vec<f64> {
    let c: Vec<Vec<f64>> = ["w", "x", "y", "z"]
        .iter()
        .map(|k| col_or_nan(d, &format!("{prefix}_{k}")))
        .collect();
    (0..d.len())
        .map(|i| super::diagnose::tilt_of_q(&[c[0][i], c[1][i], c[2][i], c[3][i]]).to_degrees())
        .collect()
}

/// δ̂ against `−k v` (the known linear drag of a simulator, e.g. PX4 SIH's SIH_KDV/SIH_MASS).
pub fn drag_figure(d: &LogData, k: f64, out: &Path) -> Result<PathBuf> {
    let rows = track_rows(d);
    let t = d.col("time_s")?;
    let pick = |c: &[f64]| -> Vec<f64> { rows.iter().map(|&i| c[i]).collect() };
    let tt = pick(t);
    let neg = |c: &[f64]| -> Vec<f64> { rows.iter().map(|&i| -k * c[i]).collect() };
    let p = out.join("disturbance_vs_drag.png");
    plot::panels(
        &p,
        &format!("ESO estimate vs the drag -{k} v (track phase)"),
        "time (s)",
        &[
            Panel::new(
                "x east (m/s²)",
                vec![
                    Series::new("δ estimate", tt.clone(), pick(d.col("dhat_x")?)),
                    Series::new("-k v", tt.clone(), neg(d.col("vx")?)),
                ],
            ),
            Panel::new(
                "y north (m/s²)",
                vec![
                    Series::new("δ estimate", tt.clone(), pick(d.col("dhat_y")?)),
                    Series::new("-k v", tt.clone(), neg(d.col("vy")?)),
                ],
            ),
        ],
    )?;
    Ok(p)
}

/// `adp-bridge report`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReportArgs {
    /// Flight log CSV written by `fly` / `demo`.
    pub log: PathBuf,
    /// Output directory for the PNGs.
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// A known linear drag (1/s, e.g. PX4 SIH's SIH_KDV / SIH_MASS = 1): plot δ̂ against −k v
    /// and print their RMS mismatch.
    #[arg(long)]
    pub drag_per_s: Option<f64>,
    /// Also write the track phase's numbers as JSON (tracking RMS/max, the oscillation
    /// diagnosis, the drag mismatch) to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Tracking over the `track` phase: RMS and max of ‖e_p‖ (m) against the vehicle's estimate.
pub fn tracking(d: &LogData) -> Result<(f64, f64)> {
    let rows = track_rows(d);
    let (ex, ey, ez) = (d.col("e_x")?, d.col("e_y")?, d.col("e_z")?);
    let (mut ss, mut mx, mut n) = (0.0, 0.0f64, 0usize);
    for &i in &rows {
        let e2 = ex[i] * ex[i] + ey[i] * ey[i] + ez[i] * ez[i];
        if e2.is_finite() {
            ss += e2;
            mx = mx.max(e2.sqrt());
            n += 1;
        }
    }
    if n == 0 {
        anyhow::bail!("the log has no tracked rows");
    }
    Ok(((ss / n as f64).sqrt(), mx))
}

/// An estimator reset read back from a log: where the `resets` count steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoggedReset {
    /// Mission time of the first row after it (s).
    pub time_s: f64,
    /// The re-anchoring offset's jump (m, ENU).
    pub delta: [f64; 3],
}

/// The estimator resets in `d` (none for logs without the `resets` column).
pub fn resets(d: &LogData) -> Vec<LoggedReset> {
    let (Ok(n), Ok(t)) = (d.col("resets"), d.col("time_s")) else {
        return Vec::new();
    };
    let o = [
        col_or_nan(d, "reset_dx"),
        col_or_nan(d, "reset_dy"),
        col_or_nan(d, "reset_dz"),
    ];
    (1..d.len())
        .filter(|&i| n[i] > n[i - 1])
        .map(|i| LoggedReset {
            time_s: t[i],
            delta: [0, 1, 2].map(|k| o[k][i] - o[k][i - 1]),
        })
        .collect()
}

/// The figure of the estimator resets: the offset and the horizontal command around them.
fn resets_figure(d: &LogData, out: &Path) -> Result<Option<PathBuf>> {
    if resets(d).is_empty() {
        return Ok(None);
    }
    let p = out.join("estimator_resets.png");
    let (ux, uy, which) = command_xy(d)?;
    let t = d.col("time_s")?.to_vec();
    plot::panels(
        &p,
        "Estimator resets: the estimate's jumps (re-anchored) and the command",
        "time (s)",
        &[
            Panel::new(
                "reset offset (m, ENU)",
                vec![
                    s(d, "x", "reset_dx")?,
                    s(d, "y", "reset_dy")?,
                    s(d, "z", "reset_dz")?,
                ],
            ),
            Panel::new(
                format!("horizontal {which} (m/s²)"),
                vec![
                    Series::new(format!("{which}_x"), t.clone(), ux),
                    Series::new(format!("{which}_y"), t, uy),
                ],
            ),
        ],
    )?;
    Ok(Some(p))
}

/// Run `report` from the CLI: the figures, the oscillation diagnosis (a warning when a limit
/// cycle is present) and, with `--drag-per-s`, δ̂ against the drag.
pub fn run_cli(args: &ReportArgs) -> Result<()> {
    let d = flightlog::read(&args.log)?;
    if d.is_empty() {
        anyhow::bail!("{} has no rows", args.log.display());
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut files = figures(&d, &args.out)?;
    let diag = diagnosis(&d)?;
    if diag.osc.limit_cycle {
        tracing::warn!(
            "limit cycle at {:.2} Hz in {}",
            diag.osc.dominant_hz,
            args.log.display()
        );
    }
    println!("{diag}");
    if let Some(k) = args.drag_per_s {
        files.push(drag_figure(&d, k, &args.out)?);
        println!(
            "δ estimate vs the drag -{k} v (track phase, horizontal): RMS mismatch {:.1} % of the drag",
            100.0 * drag_mismatch(&d, k)?
        );
    }
    let (rms, max) = tracking(&d)?;
    println!("tracking (track phase): RMS {rms:.3} m, max {max:.3} m");
    let jumps = resets(&d);
    println!(
        "estimator resets: {} (re-anchored: p and ref in the reported frame)",
        jumps.len()
    );
    for r in &jumps {
        let [x, y, z] = r.delta;
        println!(
            "  at {:.2} s: the estimate jumped by [{x:.2}, {y:.2}, {z:.2}] m ENU",
            r.time_s
        );
    }
    files.extend(resets_figure(&d, &args.out)?);
    if let Some(path) = &args.json {
        let o = &diag.osc;
        let drag = match args.drag_per_s {
            Some(k) => serde_json::json!({"per_s": k, "mismatch": drag_mismatch(&d, k)?}),
            None => serde_json::Value::Null,
        };
        let num = |x: f64| {
            if x.is_finite() {
                serde_json::json!(x)
            } else {
                serde_json::Value::Null
            }
        };
        let v = serde_json::json!({
            "log": args.log.display().to_string(),
            "track_steps": o.steps,
            "rms_m": num(rms),
            "max_m": num(max),
            "command": diag.command,
            "fluctuation_m_s2": num(o.fluctuation),
            "dominant_hz": num(o.dominant_hz),
            "amplitude_m_s2": num(o.amplitude),
            "tilt_limited_share": num(o.tilt_limited),
            "tilt_cmd_deg": num(o.tilt_cmd_deg),
            "tilt_meas_deg": num(o.tilt_meas_deg),
            "limit_cycle": o.limit_cycle,
            "saturated": o.saturated,
            "drag": drag,
            "estimator_resets": jumps
                .iter()
                .map(|r| serde_json::json!({"time_s": r.time_s, "delta_m": r.delta.map(num)}))
                .collect::<Vec<_>>(),
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The bridge's own log of a 20 s hover on PX4 SITL before the inner-loop fix (issue 10;
    /// track phase kept): the diagnosis names the limit cycle.
    #[test]
    fn the_old_px4_hover_log_is_diagnosed_as_a_limit_cycle() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/logs/px4_hover_limit_cycle.csv");
        let d = flightlog::read(&path).unwrap();
        let diag = diagnosis(&d).unwrap();
        let o = diag.osc;
        assert!(o.limit_cycle, "{o:?}");
        assert!((0.7..1.0).contains(&o.dominant_hz), "{o:?}");
        assert!(o.fluctuation > 5.0 && o.tilt_limited > 0.8, "{o:?}");
        let text = diag.to_string();
        assert!(
            text.contains("WARNING: limit cycle at 0.8")
                || text.contains("WARNING: limit cycle at 0.9"),
            "{text}"
        );
        let (rms, _) = tracking(&d).unwrap();
        assert!((rms - 0.611).abs() < 0.01, "{rms}");
    }
}
