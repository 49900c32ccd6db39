//! `adp-bridge report flight.csv --out DIR`: the paper-style figures of a flight log, drawn
//! with [`crate::plot`] (embedded font): trajectory XY and altitude, tracking errors, control
//! inputs, disturbance estimate, critic weights and value function. (Labels avoid combining
//! accents, which the embedded font cannot place.)

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::flightlog::{self, LogData};
use crate::plot::{self, Panel, Series};

/// Write every figure of `log` into `out`; returns the files written.
pub fn run(log: &Path, out: &Path) -> Result<Vec<PathBuf>> {
    let d = flightlog::read(log)?;
    if d.is_empty() {
        anyhow::bail!("{} has no rows", log.display());
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    figures(&d, out)
}

fn s(d: &LogData, label: &str, col: &str) -> Result<Series> {
    Ok(Series::new(
        label,
        d.col("time_s")?.to_vec(),
        d.col(col)?.to_vec(),
    ))
}

/// Draw the figures of `d` into `out`.
pub fn figures(d: &LogData, out: &Path) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    let t = "time (s)";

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
    files.push(p);

    let p = out.join("altitude.png");
    plot::panels(
        &p,
        "Altitude",
        t,
        &[Panel::new(
            "z up (m)",
            vec![s(d, "reference", "ref_z")?, s(d, "flown", "z")?],
        )],
    )?;
    files.push(p);

    let p = out.join("tracking_errors.png");
    plot::panels(
        &p,
        "Tracking errors e = X − X_d",
        t,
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
    files.push(p);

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
        t,
        &[axis("x")?, axis("y")?, axis("z")?],
    )?;
    files.push(p);

    let p = out.join("disturbance_estimate.png");
    plot::panels(
        &p,
        "ESO estimate of the lumped disturbance δ",
        t,
        &[Panel::new(
            "δ estimate (m/s²)",
            vec![
                s(d, "x", "dhat_x")?,
                s(d, "y", "dhat_y")?,
                s(d, "z", "dhat_z")?,
            ],
        )],
    )?;
    files.push(p);

    let names = d.weight_names();
    if !names.is_empty() {
        let p = out.join("critic_weights.png");
        let series: Result<Vec<Series>> = names.iter().map(|n| s(d, n, n)).collect();
        plot::panels(&p, "Critic weights Ŵ", t, &[Panel::new("Ŵ", series?)])?;
        files.push(p);
    }

    let p = out.join("value_function.png");
    plot::panels(
        &p,
        "Value function and cost",
        t,
        &[
            Panel::new("V(e) = Ŵᵀφ(e)", vec![s(d, "critic value", "value")?]),
            Panel::new("cost", vec![s(d, "eᵀQe + u_eᵀRu_e", "cost")?]),
        ],
    )?;
    files.push(p);

    let p = out.join("setpoint.png");
    plot::panels(
        &p,
        "Setpoint sent",
        t,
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
    files.push(p);
    Ok(files)
}

/// `adp-bridge report`.
#[derive(clap::Args, Debug, Clone)]
pub struct ReportArgs {
    /// Flight log CSV written by `fly` / `demo`.
    pub log: PathBuf,
    /// Output directory for the PNGs.
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
}

/// Run `report` from the CLI.
pub fn run_cli(args: &ReportArgs) -> Result<()> {
    let files = run(&args.log, &args.out)?;
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}
