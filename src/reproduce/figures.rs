//! CSVs and PNG figures of the reproduction, in the spirit of the paper's Figures 3–12.

use super::closed_loop::RunResult;
use super::find;
use crate::plot::{Panel, Series, panels, xy};
use anyhow::{Context, Result};
use std::io::Write as _;
use std::path::Path;

const AXES: [&str; 3] = ["x", "y", "z"];

/// Writes one run's trace as CSV (header + one row per trace sample).
pub fn write_csv(r: &RunResult, path: &Path) -> Result<()> {
    let tr = &r.trace;
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut w = std::io::BufWriter::new(file);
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
    writeln!(w, "{}", header.join(","))?;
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
        let text: Vec<String> = row.iter().map(|x| format!("{x:.6e}")).collect();
        writeln!(w, "{}", text.join(","))?;
    }
    w.flush()
        .with_context(|| format!("writing {}", path.display()))
}

fn series_of(r: &RunResult, f: impl Fn(usize) -> f64) -> Series {
    let ys = (0..r.trace.t.len()).map(f).collect();
    Series::new(r.spec.label, r.trace.t.clone(), ys)
}

/// One panel per axis comparing `keys` on the quantity `f(run, sample, axis)`.
fn per_axis(
    runs: &[RunResult],
    keys: &[&str],
    y: &str,
    f: impl Fn(&RunResult, usize, usize) -> f64,
) -> Vec<Panel> {
    (0..3)
        .map(|a| {
            let series = keys
                .iter()
                .map(|k| {
                    let r = find(runs, k);
                    series_of(r, |i| f(r, i, a))
                })
                .collect();
            Panel::new(format!("{y} {}", AXES[a]), series)
        })
        .collect()
}

fn weights_panel(r: &RunResult, actor: bool, label: &str) -> Panel {
    let w = if actor { &r.trace.w_actor } else { &r.trace.w };
    let n = w.first().map_or(0, Vec::len);
    let series = (0..n)
        .map(|j| {
            Series::new(
                format!("W{}", j + 1),
                r.trace.t.clone(),
                w.iter().map(|v| v[j]).collect(),
            )
        })
        .collect();
    Panel::new(label, series)
}

/// Writes every figure; returns how many.
pub fn write_all(runs: &[RunResult], out: &Path) -> Result<usize> {
    let a = ["iva_dr", "iva_adp1", "iva_adp2"];
    let b = ["ivb_dr_w10", "ivb_dr_w20", "ivb_adp1"];
    let t = "t (s)";
    let mut n = 0;
    let mut fig = |name: &str, title: &str, p: Vec<Panel>| -> Result<()> {
        panels(&out.join(name), title, t, &p)?;
        n += 1;
        Ok(())
    };
    fig(
        "fig03_errors_iva.png",
        "Fig. 3 — position tracking errors, IV.A (Table 1 disturbance)",
        per_axis(runs, &a, "e_p (m)", |r, i, k| r.trace.e[i][k]),
    )?;
    fig(
        "fig04_disturbance_iva.png",
        "Fig. 4 — lumped disturbance δ_v and its ESO estimate (ADP1, IV.A)",
        (0..3)
            .map(|k| {
                let r = find(runs, "iva_adp1");
                Panel::new(
                    format!("δ_v{} (m/s²)", AXES[k]),
                    vec![
                        Series::new(
                            "true δ_v",
                            r.trace.t.clone(),
                            r.trace.delta_v.iter().map(|v| v[k]).collect(),
                        ),
                        Series::new(
                            "ESO δ̂_v",
                            r.trace.t.clone(),
                            r.trace.delta_hat_v.iter().map(|v| v[k]).collect(),
                        ),
                    ],
                )
            })
            .collect(),
    )?;
    fig(
        "fig05_inputs_iva.png",
        "Fig. 5 — control inputs u (virtual acceleration net of gravity), IV.A",
        per_axis(runs, &a, "u (m/s²)", |r, i, k| r.trace.u[i][k]),
    )?;
    fig(
        "fig06_critic_adp1.png",
        "Fig. 6 — critic weights Ŵ, ADP1 (IV.A)",
        vec![weights_panel(find(runs, "iva_adp1"), false, "Ŵ")],
    )?;
    fig(
        "fig07_actor_adp2.png",
        "Fig. 7 — actor weights, ADP2 (IV.A)",
        vec![weights_panel(find(runs, "iva_adp2"), true, "Ŵ_a")],
    )?;
    fig(
        "fig08_critic_adp2.png",
        "Fig. 8 — critic weights, ADP2 (IV.A)",
        vec![weights_panel(find(runs, "iva_adp2"), false, "Ŵ_c")],
    )?;
    let value = |keys: &[&str]| {
        vec![Panel::new(
            "∫ eᵀe + uᵀu dt",
            keys.iter()
                .map(|k| {
                    let r = find(runs, k);
                    series_of(r, |i| r.trace.j_u[i])
                })
                .collect(),
        )]
    };
    fig(
        "fig09_value_iva.png",
        "Fig. 9 — value function along the run, IV.A (with the no-learning ablation)",
        value(&["iva_dr", "iva_adp1", "iva_adp2", "iva_dr_adp1_gains"]),
    )?;
    fig(
        "fig10_errors_ivb.png",
        "Fig. 10 — position tracking errors, IV.B, DR with two bandwidths and ADP1",
        per_axis(runs, &b, "e_p (m)", |r, i, k| r.trace.e[i][k]),
    )?;
    fig(
        "fig11_disturbance_error_ivb.png",
        "Fig. 11 — disturbance estimation error δ_v − δ̂_v, IV.B",
        per_axis(
            runs,
            &["ivb_dr_w10", "ivb_dr_w20"],
            "δ̃_v (m/s²)",
            |r, i, k| r.trace.delta_v[i][k] - r.trace.delta_hat_v[i][k],
        ),
    )?;
    fig(
        "fig12_value_ivb.png",
        "Fig. 12 — value function, IV.B: ADP1 vs DR with two bandwidths (and the ablation)",
        value(&["ivb_dr_w10", "ivb_dr_w20", "ivb_adp1", "ivb_dr_adp1_gains"]),
    )?;
    fig(
        "sigma_pe_monitor.png",
        "PE monitor σ = λ_min(N), ADP1 (IV.A and IV.B)",
        vec![Panel::new(
            "σ",
            ["iva_adp1", "ivb_adp1"]
                .iter()
                .map(|k| {
                    let r = find(runs, k);
                    let mut s = series_of(r, |i| r.trace.sigma[i]);
                    s.label = (*k).to_string();
                    s
                })
                .collect(),
        )],
    )?;
    let traj: Vec<Series> = std::iter::once({
        let r = find(runs, "iva_dr");
        Series::new(
            "reference p_d",
            r.trace.p_d.iter().map(|p| p.x).collect(),
            r.trace.p_d.iter().map(|p| p.y).collect(),
        )
    })
    .chain(a.iter().map(|k| {
        let r = find(runs, k);
        Series::new(
            r.spec.label,
            r.trace.p.iter().map(|p| p.x).collect(),
            r.trace.p.iter().map(|p| p.y).collect(),
        )
    }))
    .collect();
    xy(
        &out.join("trajectory_xy_iva.png"),
        "Horizontal trajectory, IV.A (ENU: x east, y north)",
        "x (m)",
        "y (m)",
        &traj,
        true,
    )?;
    Ok(n + 1)
}
