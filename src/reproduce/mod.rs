//! `adp-bridge reproduce`: the paper's Section IV, measured, beside the paper's numbers.
//!
//! IV.A (Table 1 disturbance): DR, ADP1, ADP2 and the ablation "DR with ADP1's gains".
//! IV.B (Section IV.B disturbance, Table 2): DR (w0 = 10), DR (w0 = 20), ADP1, ADP2, ablation.
//! p(0) = [−5, 3, 2] m, v(0) = 0, dt = 1 ms, horizon T a parameter (the paper does not state
//! it). Deterministic: no randomness anywhere in the loop.
//!
//! Output: a printed report (Table 2, the value-function claims, the LQR bound, a verdict per
//! claim), `--json` (one object per run), and per-run CSVs plus PNG figures in the spirit of
//! Figures 3–12 in `--out`.

pub mod closed_loop;
mod figures;
mod verdicts;

pub use closed_loop::{Hold, Metrics, RunResult, RunSpec, Trace, simulate};
pub use verdicts::{Claim, Verdict, claims};

use crate::control::ControllerConfig;
use adp_sim::disturbance::Disturbance;
use anyhow::{Context, Result};
use std::fmt::Write as _;
use std::path::PathBuf;

/// `adp-bridge reproduce` arguments.
#[derive(Clone, Debug, clap::Args)]
pub struct ReproduceArgs {
    /// Directory for CSVs and PNG figures.
    #[arg(long, default_value = "out/reproduce")]
    pub out: PathBuf,
    /// Also write every run's metrics as one JSON object (keyed by run) to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Simulation horizon T, s (the paper does not state it).
    #[arg(long, default_value_t = 20.0, allow_negative_numbers = true)]
    pub horizon: f64,
    /// Control and integration step, s (the paper's 1 ms by default).
    #[arg(long, default_value_t = 1e-3, allow_negative_numbers = true)]
    pub dt: f64,
    /// How the sampled controller's output is held over a step: `midpoint` (the half-step
    /// prediction u_k + (u_k − u_{k−1})/2, second order in dt: the paper's continuous-time
    /// loop) or `zoh` (the plain sample, as a flight controller holds it; O(dt)).
    #[arg(long, value_enum, default_value_t = Hold::Midpoint)]
    pub hold: Hold,
    /// Skip the PNG figures and CSVs (numbers only).
    #[arg(long)]
    pub no_figures: bool,
}

/// The runs of Section IV, in report order.
pub fn scenarios(horizon: f64, dt: f64, hold: Hold) -> Vec<RunSpec> {
    let ablation = ControllerConfig::dr_with_adp1_gains;
    let mut dr_w20 = ControllerConfig::paper_dr();
    dr_w20.w0 = 20.0;
    let a = Disturbance::Table1;
    let b = Disturbance::Section4b;
    let spec = |key, label, controller, disturbance: &Disturbance| RunSpec {
        key,
        label,
        controller,
        disturbance: disturbance.clone(),
        horizon,
        dt,
        hold,
        critic_in: None,
    };
    vec![
        spec("iva_dr", "DR", ControllerConfig::paper_dr(), &a),
        spec("iva_adp1", "ADP1", ControllerConfig::paper_adp1(), &a),
        spec("iva_adp2", "ADP2", ControllerConfig::paper_adp2(), &a),
        spec("iva_dr_adp1_gains", "DR, ADP1's K", ablation(), &a),
        spec("ivb_dr_w10", "DR (w0=10)", ControllerConfig::paper_dr(), &b),
        spec("ivb_dr_w20", "DR (w0=20)", dr_w20, &b),
        spec("ivb_adp1", "ADP1", ControllerConfig::paper_adp1(), &b),
        spec("ivb_adp2", "ADP2", ControllerConfig::paper_adp2(), &b),
        spec("ivb_dr_adp1_gains", "DR, ADP1's K", ablation(), &b),
        // Issue 19: the user's cost Q = 10·I, R = I; the IRL critic beside the paper's.
        spec("iva_irl_q10", "IRL, Q=10I", irl_q10(), &a),
        spec(
            "iva_adp1_q10",
            "ADP1, Q=10I",
            q10(ControllerConfig::paper_adp1()),
            &a,
        ),
        spec("iva_dr_q10", "DR, K1, Q=10I", q10(ablation()), &a),
    ]
}

/// `c` with the cost Q = 10·I, R = I (issue 19's must-show).
fn q10(mut c: ControllerConfig) -> ControllerConfig {
    c.critic.q = crate::control::Vec6::repeat(10.0);
    c
}

/// ADP1's gains and reading with the IRL critic (`critic.law = "irl"`) at Q = 10·I, R = I.
/// Intervals of 20 ms and an update every 50 ms (the 1 kHz loop's transient lasts ~2 s; the
/// flight defaults, 50/250 ms, are for a 50 Hz loop); ue_max 50 m/s²: the paper's plant has no
/// actuator limit, and the bound must not bite here (the run reports max |u_e|).
fn irl_q10() -> ControllerConfig {
    use crate::control::{BasisKind, CriticLaw, IrlConfig};
    let mut c = q10(ControllerConfig::paper_adp1());
    c.critic.law = CriticLaw::Irl;
    c.critic.basis = BasisKind::QuadraticPerAxis;
    c.critic.irl = IrlConfig {
        interval_s: 0.02,
        update_s: 0.05,
        ue_max: 50.0,
        ..IrlConfig::default()
    };
    c
}

/// Runs every scenario (each on its own thread: they are independent and deterministic),
/// then the second episodes (`iva_irl_q10_warm`), which start from a first run's learning.
pub fn run_all(horizon: f64, dt: f64, hold: Hold, trace_period: f64) -> Result<Vec<RunResult>> {
    let mut runs = run_specs(&scenarios(horizon, dt, hold), trace_period)?;
    let second: Vec<RunSpec> = runs.iter().filter_map(second_episode).collect();
    runs.extend(run_specs(&second, trace_period)?);
    Ok(runs)
}

/// `iva_irl_q10_warm`: the IRL run again from the same e(0), its critic loaded with what the
/// first episode learnt (what `--critic-in` is for: a second flight starts where the first
/// ended).
fn second_episode(first: &RunResult) -> Option<RunSpec> {
    (first.spec.key == "iva_irl_q10").then(|| RunSpec {
        key: "iva_irl_q10_warm",
        label: "IRL, 2nd ep.",
        critic_in: first.metrics.irl.as_ref().map(|i| i.snapshot.clone()),
        ..first.spec.clone()
    })
}

fn run_specs(specs: &[RunSpec], trace_period: f64) -> Result<Vec<RunResult>> {
    std::thread::scope(|s| {
        let handles: Vec<_> = specs
            .iter()
            .map(|spec| s.spawn(move || simulate(spec, trace_period)))
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a run panicked")))
            })
            .collect()
    })
}

/// Looks a run up by key.
pub fn find<'a>(runs: &'a [RunResult], key: &str) -> &'a RunResult {
    runs.iter()
        .find(|r| r.spec.key == key)
        .unwrap_or_else(|| panic!("no run {key}: scenarios() and the report disagree"))
}

/// Longest accepted horizon (s): each run keeps a trace sample every 10 ms.
pub const MAX_HORIZON_S: f64 = 1000.0;

/// Runs the reproduction, prints the report, writes JSON, CSVs and figures. Every argument
/// and output path is checked before the runs start.
pub fn run(args: &ReproduceArgs) -> Result<()> {
    if !(args.horizon.is_finite()
        && args.horizon > closed_loop::T_STEADY
        && args.horizon <= MAX_HORIZON_S)
    {
        anyhow::bail!(
            "--horizon must be in ({}, {MAX_HORIZON_S}] s (after the start of the steady-state \
             window; a trace sample every 10 ms is kept), got {}",
            closed_loop::T_STEADY,
            args.horizon
        );
    }
    if !(args.dt.is_finite() && args.dt > 0.0 && args.dt <= 0.01) {
        anyhow::bail!("--dt must be in (0, 0.01] s, got {}", args.dt);
    }
    // Outputs first: a bad path fails now, not after the runs. The JSON's directory must exist
    // (it is not created); the figure directory is created (it defaults to out/reproduce).
    if let Some(path) = &args.json {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty())
            && !dir.is_dir()
        {
            anyhow::bail!("--json {}: no directory {}", path.display(), dir.display());
        }
        std::fs::File::create(path).with_context(|| format!("--json {}", path.display()))?;
    }
    if !args.no_figures {
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("--out: creating {}", args.out.display()))?;
    }
    let started = std::time::Instant::now();
    let runs = run_all(args.horizon, args.dt, args.hold, 0.01)?;
    let sim_time = started.elapsed();
    print!("{}", report(&runs));
    if let Some(path) = &args.json {
        write_json(&runs, path)?;
        println!("wrote {}", path.display());
    }
    if !args.no_figures {
        for r in &runs {
            figures::write_csv(r, &args.out.join(format!("{}.csv", r.spec.key)))?;
        }
        let written = figures::write_all(&runs, &args.out)?;
        println!(
            "wrote {} CSVs and {} figures to {}",
            runs.len(),
            written,
            args.out.display()
        );
    }
    println!(
        "simulated {} runs of {} s at dt = {} s ({} hold) in {:.2} s (total {:.2} s)",
        runs.len(),
        args.horizon,
        args.dt,
        args.hold,
        sim_time.as_secs_f64(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// One JSON object keyed by run, each with the metrics and the LQR bounds.
pub fn json(runs: &[RunResult]) -> serde_json::Value {
    let mut map = serde_json::Map::new();
    for r in runs {
        let mut v = serde_json::to_value(&r.metrics).unwrap_or_default();
        if let Some(obj) = v.as_object_mut() {
            obj.insert("label".into(), r.spec.label.into());
            let b = verdicts::lqr_bounds(r);
            obj.insert("J_e_lqr".into(), b.error_model.into());
            obj.insert("J_e_lqr_closed_loop".into(), b.closed_loop_model.into());
            obj.insert("J_u_lqr".into(), b.plant.into());
        }
        map.insert(r.spec.key.to_string(), v);
    }
    serde_json::Value::Object(map)
}

fn write_json(runs: &[RunResult], path: &std::path::Path) -> Result<()> {
    let text = serde_json::to_string_pretty(&json(runs))?;
    std::fs::write(path, text + "\n").with_context(|| format!("writing {}", path.display()))
}

/// The printed report: Table 2 beside the paper, the value functions, the bounds, the verdicts.
pub fn report(runs: &[RunResult]) -> String {
    let mut s = String::new();
    let t = runs.first().map_or(0.0, |r| r.spec.horizon);
    let dt = runs.first().map_or(0.0, |r| r.spec.dt);
    let hold = runs.first().map_or(Hold::default(), |r| r.metrics.hold);
    let _ = writeln!(
        s,
        "== Section IV reproduction (T = {t} s, dt = {dt} s, {hold} hold, T_i = 4 s, Q = R = I; issue 19's *_q10 runs: Q = 10·I)"
    );
    let _ = writeln!(s);
    let _ = writeln!(s, "Table 2 (IV.B disturbance): ours | paper");
    let _ = writeln!(
        s,
        "{:<14} {:>9} {:>9} {:>9} | {:>7} {:>7} {:>7} || {:>8} {:>8} {:>8} | {:>7} {:>7} {:>7}",
        "run", "E_x", "E_y", "E_z", "E_x", "E_y", "E_z", "U_x", "U_y", "U_z", "U_x", "U_y", "U_z"
    );
    for r in runs.iter().filter(|r| r.spec.key.starts_with("ivb")) {
        let m = &r.metrics;
        let paper = verdicts::paper_table2(r.spec.key);
        let pe = |i: usize| paper.map_or("—".to_string(), |p| format!("{:.4}", p.0[i]));
        let pu = |i: usize| paper.map_or("—".to_string(), |p| format!("{:.2}", p.1[i]));
        let _ = writeln!(
            s,
            "{:<14} {:>9.4} {:>9.4} {:>9.4} | {:>7} {:>7} {:>7} || {:>8.2} {:>8.2} {:>8.2} | {:>7} {:>7} {:>7}",
            r.spec.label,
            m.e_index[0],
            m.e_index[1],
            m.e_index[2],
            pe(0),
            pe(1),
            pe(2),
            m.u_index[0],
            m.u_index[1],
            m.u_index[2],
            pu(0),
            pu(1),
            pu(2)
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "Every run: J_u = ∫eᵀQe+uᵀRu, J_e = ∫eᵀQe+u_eᵀRu_e with the run's Q, R (Q = R = I but the *_q10 runs: Q = 10·I); LQR optima from the same e(0): J_u,LQR on the double integrator (feedback part only), J_e,LQR on the paper's error model ė = −Ke + g u_e (14), J_e,cl on the true closed-loop error dynamics of the DR reading"
    );
    let _ = writeln!(
        s,
        "{:<20} {:<14} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8} {:>9} {:>10} {:>9}",
        "key",
        "run",
        "J_u",
        "J_u,LQR",
        "J_e",
        "J_e,LQR",
        "J_e,cl",
        "w_set s",
        "t10 s",
        "max|u_e|",
        "σ_final",
        "rms e_p"
    );
    for r in runs {
        let m = &r.metrics;
        let b = verdicts::lqr_bounds(r);
        let _ = writeln!(
            s,
            "{:<20} {:<14} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>9.2} {:>8.2} {:>8.2} {:>9.3} {:>10.2e} {:>9.4}",
            r.spec.key,
            r.spec.label,
            m.j_u,
            b.plant,
            m.j_e,
            b.error_model,
            b.closed_loop_model,
            m.w_settle_s,
            m.t10_s,
            m.max_abs_ue,
            m.sigma_final,
            m.rms_pos_error_steady
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(s, "Claims (paper → measured → verdict)");
    for c in claims(runs) {
        let _ = writeln!(s, "- [{}] {}", c.verdict, c.claim);
        let _ = writeln!(s, "    measured: {}", c.measured);
        if !c.why.is_empty() {
            let _ = writeln!(s, "    why: {}", c.why);
        }
    }
    s
}
