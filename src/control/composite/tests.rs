//! Controller-level tests: invalid input, config, step order, and a closed loop on the paper's
//! position model (42) with the Table 1 disturbance (a small inline plant, not `adp-sim`).
use super::*;
use crate::control::reference::{PaperTrajectory, Reference};

fn all_kinds() -> Vec<ControllerConfig> {
    let mut v = vec![
        ControllerConfig::paper_dr(),
        ControllerConfig::paper_adp1(),
        ControllerConfig::paper_adp2(),
        ControllerConfig::dr_with_adp1_gains(),
    ];
    for b in [BasisKind::QuadraticPerAxis, BasisKind::QuadraticAll] {
        for mut c in [
            ControllerConfig::paper_adp1(),
            ControllerConfig::paper_adp2(),
        ] {
            c.critic.basis = b;
            v.push(c);
        }
    }
    v
}

fn x0() -> MeasuredState {
    MeasuredState {
        p: Vec3::new(-5.0, 3.0, 2.0),
        v: Vec3::zeros(),
    }
}

/// Runs a few good steps so that every internal state is non-trivial.
fn warmed(cfg: &ControllerConfig) -> (Controller, MeasuredState, RefSample) {
    let mut c = Controller::new(cfg).unwrap();
    c.reset(&x0());
    let r = PaperTrajectory::default();
    let mut x = x0();
    for k in 0..50 {
        let t = k as f64 * 0.001;
        let out = c.step(&x, &r.sample(t), 0.001);
        assert!(out.status.is_ok());
        x.v += out.u * 0.001;
        x.p += x.v * 0.001;
    }
    (c, x, r.sample(0.05))
}

fn snapshot(c: &Controller) -> (Vec<f64>, Option<Vec<f64>>, Vec6, Vec6, Vec3, Output) {
    (
        c.weights().to_vec(),
        c.actor_weights().map(|w| w.to_vec()),
        c.eso().x_hat(),
        c.eso().delta_hat(),
        c.applied(),
        *c.last_output(),
    )
}

/// Must-show 4: NaN/±inf in every field of the state and the reference, and every bad dt:
/// no panic, finite held u, the right flag, and no internal state changed (a later good step
/// gives bit-identical output to a controller that never saw the bad input).
#[test]
fn non_finite_inputs_hold_and_do_not_corrupt_state() {
    for cfg in all_kinds() {
        let (mut c, x, r) = warmed(&cfg);
        let reference = c.clone();
        let before = snapshot(&c);
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            for i in 0..6 {
                let mut xb = x;
                if i < 3 {
                    xb.p[i] = bad;
                } else {
                    xb.v[i - 3] = bad;
                }
                let o = c.step(&xb, &r, 0.001);
                assert_eq!(
                    o.status,
                    StepStatus::HeldNonFiniteInput,
                    "{:?} x[{i}]",
                    cfg.kind
                );
                assert!(o.u.iter().all(|v| v.is_finite()));
                assert_eq!(o.u, before.5.u);
            }
            for i in 0..10 {
                let mut rb = r;
                match i {
                    0..=2 => rb.p[i] = bad,
                    3..=5 => rb.v[i - 3] = bad,
                    6..=8 => rb.a[i - 6] = bad,
                    _ => rb.yaw = bad,
                }
                let o = c.step(&x, &rb, 0.001);
                assert_eq!(o.status, StepStatus::HeldNonFiniteInput, "ref field {i}");
                assert_eq!(o.u, before.5.u);
            }
        }
        for dt in [
            0.0,
            -0.001,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            cfg.dt_max * 1.01,
        ] {
            let o = c.step(&x, &r, dt);
            assert_eq!(o.status, StepStatus::HeldBadDt, "dt = {dt}");
            assert!(o.u.iter().all(|v| v.is_finite()));
        }
        // Overflowing (finite) input: held as non-finite output.
        let mut huge = x;
        huge.p = Vec3::repeat(1e308);
        let o = c.step(&huge, &r, 0.001);
        assert_eq!(o.status, StepStatus::HeldNonFiniteOutput, "{:?}", cfg.kind);
        assert!(o.u.iter().all(|v| v.is_finite()));
        assert!(!c.record_applied(&Vec3::new(f64::NAN, 0.0, 0.0)));
        assert_eq!(
            snapshot(&c),
            before,
            "{:?}/{:?}: state changed",
            cfg.kind,
            cfg.critic.basis
        );
        let mut reference = reference;
        let a = c.step(&x, &r, 0.001);
        let b = reference.step(&x, &r, 0.001);
        assert_eq!(a, b);
        assert!(a.status.is_ok());
    }
}

#[test]
fn first_step_before_any_good_output_holds_zero() {
    let mut c = Controller::new(&ControllerConfig::paper_adp1()).unwrap();
    let o = c.step(
        &x0(),
        &RefSample {
            yaw: f64::NAN,
            ..Default::default()
        },
        0.001,
    );
    assert_eq!(o.status, StepStatus::HeldNonFiniteInput);
    assert_eq!(o.u, Vec3::zeros());
}

#[test]
fn paper_configs_are_valid_and_as_printed() {
    let dr = ControllerConfig::paper_dr();
    assert_eq!(
        (dr.kp, dr.kv, dr.w0, dr.kind),
        (
            Vec3::repeat(1.0),
            Vec3::repeat(4.0),
            10.0,
            ControllerKind::Dr
        )
    );
    let a1 = ControllerConfig::paper_adp1();
    assert_eq!(
        (a1.kp, a1.kv, a1.critic.c, a1.critic.basis),
        (
            Vec3::repeat(1.0),
            Vec3::repeat(2.0),
            1.0,
            BasisKind::Gaussian15
        )
    );
    assert_eq!(a1.critic.gamma, Gamma::Scalar(1.0));
    let a2 = ControllerConfig::paper_adp2();
    assert_eq!(
        (a2.kv, a2.adp2.gamma_a, a2.adp2.gamma_c),
        (Vec3::repeat(2.0), 1.0, 1.0)
    );
    let ab = ControllerConfig::dr_with_adp1_gains();
    assert_eq!((ab.kind, ab.kv), (ControllerKind::Dr, Vec3::repeat(2.0)));
    for c in all_kinds() {
        c.validate().unwrap();
        let ctl = Controller::new(&c).unwrap();
        assert_eq!(ctl.kind(), c.kind);
        assert_eq!(ctl.config(), &c);
    }
    assert_eq!(ControllerConfig::default(), ControllerConfig::flight());
    assert_eq!(
        ControllerConfig {
            reading: DrReading::Backstepping,
            dt_max: 0.05,
            ..ControllerConfig::flight()
        },
        ControllerConfig::paper_adp1()
    );
}

#[test]
fn validation_names_the_field() {
    type Edit = Box<dyn Fn(&mut ControllerConfig)>;
    let cases: Vec<(Edit, &str)> = vec![
        (Box::new(|c| c.kp.y = 0.0), "kp"),
        (Box::new(|c| c.kv.z = -1.0), "kv"),
        (Box::new(|c| c.w0 = 0.0), "w0"),
        (Box::new(|c| c.dt_max = f64::NAN), "dt_max"),
        (Box::new(|c| c.w0 = 100.0), "w0"),
        (Box::new(|c| c.critic.c = 0.0), "critic.c"),
        (Box::new(|c| c.critic.eps = 0.0), "critic.eps"),
        (
            Box::new(|c| c.critic.gamma = Gamma::Diag(vec![1.0; 3])),
            "critic.gamma",
        ),
        (Box::new(|c| c.adp2.gamma_a = 0.0), "adp2.gamma_a"),
    ];
    for (f, name) in cases {
        let mut c = ControllerConfig::paper_adp1();
        f(&mut c);
        let err = Controller::new(&c).unwrap_err();
        let got = match &err {
            ControlError::NonPositive { name, .. }
            | ControlError::OutOfRange { name, .. }
            | ControlError::BadLength { name, .. }
            | ControlError::Invalid { name, .. } => *name,
        };
        assert_eq!(got, name, "{err}");
        assert!(err.to_string().contains(name));
    }
}

#[test]
fn config_toml_round_trip_and_unknown_keys() {
    let c = ControllerConfig::paper_dr();
    let s = toml::to_string(&c).unwrap();
    let back: ControllerConfig = toml::from_str(&s).unwrap();
    assert_eq!(back, c);
    let partial: ControllerConfig = toml::from_str(
        "kind = \"dr\"\nkv = [4.0, 4.0, 4.0]\n[critic]\nbasis = \"quadratic_all\"\ngamma = [1.0, 2.0]\n",
    )
    .unwrap();
    assert_eq!(partial.kind, ControllerKind::Dr);
    assert_eq!(partial.critic.basis, BasisKind::QuadraticAll);
    assert_eq!(partial.critic.gamma, Gamma::Diag(vec![1.0, 2.0]));
    assert!(partial.validate().is_err(), "Γ length 2 ≠ L = 21");
    assert!(toml::from_str::<ControllerConfig>("kp_typo = [1.0, 1.0, 1.0]").is_err());
    assert!(toml::from_str::<ControllerConfig>("[critic]\nfoo = 1").is_err());
}

/// Step order: the ESO is updated with the previously applied input; `record_applied`
/// overrides it, and the velocity-row δ̂ moves by exactly the effect of that change.
#[test]
fn eso_uses_previous_applied_input() {
    let cfg = ControllerConfig::paper_dr();
    let (mut a, x, r) = warmed(&cfg);
    let mut b = a.clone();
    let applied = a.applied();
    assert_eq!(applied, a.last_output().u);
    assert!(b.record_applied(&(applied + Vec3::new(1.0, 0.0, 0.0))));
    let oa = a.step(&x, &r, 0.001);
    let ob = b.step(&x, &r, 0.001);
    // δ̂ responds to the assumed input: with more assumed input, less disturbance is inferred.
    assert!(ob.delta_hat[3] < oa.delta_hat[3]);
    assert_eq!(oa.delta_hat[4], ob.delta_hat[4]);
    assert_eq!(oa.u, oa.u_d + oa.u_e);
    let q = cfg.critic.q;
    let eqe = oa.e.component_mul(&q).dot(&oa.e);
    assert!((oa.cost_u - (eqe + oa.u.norm_squared())).abs() < 1e-12);
    assert!((oa.cost_e - eqe).abs() < 1e-12, "DR: u_e = 0");
}

/// Paper's position model (42) per axis: m p̈ = −Π ṗ + m u + d(t), Table 1 values, RK2 at 1 ms.
fn closed_loop(cfg: &ControllerConfig, t_end: f64) -> (f64, Controller) {
    let (m, pi) = (2.0, 0.01);
    let d = |t: f64| {
        Vec3::new(
            2.0 * (t.sin() + (0.5 * t).sin() - (0.8 * t).cos()),
            2.0 * (t.cos() + (0.5 * t).sin() - (0.8 * t).cos()),
            2.0 * (0.5 * t).sin(),
        )
    };
    let r = PaperTrajectory::default();
    let mut c = Controller::new(cfg).unwrap();
    let mut x = x0();
    c.reset(&x);
    let dt = 0.001;
    let mut max_late: f64 = 0.0;
    let n = (t_end / dt).round() as usize;
    for k in 0..n {
        let t = k as f64 * dt;
        let out = c.step(&x, &r.sample(t), dt);
        assert!(out.status.is_ok());
        let acc = |v: Vec3, t: f64| out.u - v * (pi / m) + d(t) / m;
        let a1 = acc(x.v, t);
        let vm = x.v + a1 * dt;
        let a2 = acc(vm, t + dt);
        x.p += (x.v + vm) * (dt / 2.0);
        x.v += (a1 + a2) * (dt / 2.0);
        if t + dt >= 10.0 {
            max_late = max_late.max((x.p - r.sample(t + dt).p).norm());
        }
    }
    (max_late, c)
}

/// Steady-state bound on |e_p| for the DR loop under the Table 1 disturbance: the ESO leaves
/// `δ̃ = G(jω) δ` with `G = s(s + 2w0)/(s + w0)²`, and the backstepping loop maps it to
/// `e_p = δ̃/(s² + (Kp+Kv)s + KpKv)`; summed over the disturbance's components (amplitude
/// 2/m = 1 m/s² each; x, y: ω = 1, 0.5, 0.8; z: ω = 0.5).
fn dr_table1_bound(w0: f64, kp: f64, kv: f64) -> f64 {
    let h = |w: f64| {
        let g = crate::control::eso::sinusoid_error_gain(w0, w);
        g / ((kp * kv - w * w).powi(2) + ((kp + kv) * w).powi(2)).sqrt()
    };
    let xy = h(1.0) + h(0.5) + h(0.8);
    (2.0 * xy * xy + h(0.5).powi(2)).sqrt()
}

/// Tracking of the paper's scenario (Table 1 disturbance, p(0) = [−5, 3, 2]).
/// Measured here (1 ms): DR 0.077 m, ADP1 0.133 m, ADP2 0.146 m max |e_p| over 10–15 s: with
/// w0 = 10 the ESO lag (δ̃ ≈ 2δ̇/w0) keeps the error above 0.05 m; the DR error is within the
/// bound its bandwidth implies, and doubling w0 shrinks it.
#[test]
fn dr_and_adp1_track_the_paper_scenario() {
    let dr = ControllerConfig::paper_dr();
    let (err, _) = closed_loop(&dr, 15.0);
    let bound = dr_table1_bound(10.0, 1.0, 4.0);
    assert!(err <= bound, "DR: {err} > bound {bound}");
    let mut dr20 = dr.clone();
    dr20.w0 = 20.0;
    let (err20, _) = closed_loop(&dr20, 15.0);
    assert!(
        err20 <= dr_table1_bound(20.0, 1.0, 4.0) && err20 < 0.6 * err,
        "w0 = 20: {err20} vs {err}"
    );
    for cfg in [
        ControllerConfig::paper_adp1(),
        ControllerConfig::paper_adp2(),
    ] {
        let (e, mut c) = closed_loop(&cfg, 15.0);
        assert!(e < 0.2, "{:?}: position error after 10 s = {e}", cfg.kind);
        assert!(c.sigma().is_finite());
        assert!(c.weights().iter().all(|w| w.is_finite()));
    }
}

/// The literal reading of (13) has no position feedback: the position error does not converge
/// (why Backstepping is the default).
#[test]
fn literal_reading_does_not_converge_in_position() {
    let mut cfg = ControllerConfig::paper_dr();
    cfg.reading = DrReading::Literal;
    let (err, _) = closed_loop(&cfg, 15.0);
    assert!(err > 1.0, "literal reading unexpectedly converged: {err}");
}

#[test]
fn sigma_every_updates_last_sigma_and_adp2_has_actor_weights() {
    let mut cfg = ControllerConfig::paper_adp2();
    cfg.critic.sigma_every = 10;
    let (c, _, _) = warmed(&cfg);
    assert!(c.last_sigma() >= -1e-12 && c.last_sigma().is_finite());
    assert_eq!(c.actor_weights().map(|w| w.len()), Some(15));
    assert_eq!(c.weights().len(), 15);
    let (dr, _, _) = warmed(&ControllerConfig::paper_dr());
    assert!(dr.weights().is_empty() && dr.actor_weights().is_none());
    assert_eq!(dr.value(&Vec6::repeat(1.0)), 0.0);
}

/// Must-show 5 at controller level: with the paper's settings σ = λ_min(N) stays ≈ 0.
#[test]
fn paper_adp1_sigma_is_near_zero() {
    let (_, mut c) = closed_loop(&ControllerConfig::paper_adp1(), 5.0);
    let s = c.sigma();
    assert!(s.abs() < 1e-8, "σ = {s}");
}

/// Issue 19, item 1: `critic.learn = false` flies the very same controller with u_e held at 0,
/// which is the DR law with the same gains bit for bit (every learner, every basis, the IRL
/// law — whose probe is off too), and the
/// weights never move. The same run with learning on differs (so the test can fail).
#[test]
fn learn_false_is_the_dr_law_bit_for_bit() {
    let run = |cfg: &ControllerConfig| {
        let mut c = Controller::new(cfg).unwrap();
        c.reset(&x0());
        let r = PaperTrajectory::default();
        let mut x = x0();
        let mut us = Vec::new();
        for k in 0..3000 {
            let out = c.step(&x, &r.sample(k as f64 * 0.001), 0.001);
            us.push((out.u, out.u_e, out.cost_e));
            x.v += out.u * 0.001;
            x.p += x.v * 0.001;
        }
        (us, c.weights().to_vec())
    };
    let (dr, _) = run(&ControllerConfig::dr_with_adp1_gains());
    let mut irl = ControllerConfig::paper_adp1();
    irl.critic.law = crate::control::CriticLaw::Irl;
    irl.critic.basis = BasisKind::QuadraticPerAxis;
    let kinds = all_kinds().into_iter().chain([irl]);
    for mut cfg in kinds.filter(|c| c.kind != ControllerKind::Dr) {
        let (on, _) = run(&cfg);
        assert_ne!(
            on, dr,
            "{:?} {:?}: learning on differs",
            cfg.kind, cfg.critic.basis
        );
        cfg.critic.learn = false;
        let (off, w) = run(&cfg);
        assert_eq!(off, dr, "{:?} {:?}", cfg.kind, cfg.critic.basis);
        assert!(w.iter().all(|&x| x == 0.0), "weights held at 0");
    }
}

/// `q` and `r` take a scalar or one number per component, and are written as full vectors.
#[test]
fn critic_q_r_scalar_or_vector() {
    let c: CriticConfig = toml::from_str("q = 10\nr = 2.5").unwrap();
    assert_eq!((c.q, c.r), (Vec6::repeat(10.0), Vec3::repeat(2.5)));
    let c: CriticConfig = toml::from_str("q = [1, 2, 3, 4, 5, 6]\nr = [1.0, 2.0, 3.0]").unwrap();
    assert_eq!(c.q, Vec6::new(1.0, 2.0, 3.0, 4.0, 5.0, 6.0));
    assert_eq!(c.r, Vec3::new(1.0, 2.0, 3.0));
    let e = toml::from_str::<CriticConfig>("q = [1, 2, 3]").unwrap_err();
    assert!(e.to_string().contains("6 numbers"), "{e}");
    assert!(toml::from_str::<CriticConfig>("r = [1, 2]").is_err());
    // Serialised as full vectors: the round trip is exact.
    let back: CriticConfig = toml::from_str(&toml::to_string(&c).unwrap()).unwrap();
    assert_eq!(back, c);
    assert_eq!(
        c.cost_text(),
        "Q = diag(1, 2, 3, 4, 5, 6), R = diag(1, 2, 3); learning on"
    );
}

/// `critic.law = "irl"` needs the per-axis quadratic basis and a critic-only kind; the errors
/// name the field.
#[test]
fn irl_law_config_is_checked() {
    let mut c = ControllerConfig::paper_adp1();
    c.critic.law = crate::control::CriticLaw::Irl;
    let e = Controller::new(&c).unwrap_err().to_string();
    assert!(e.contains("critic.basis"), "{e}");
    c.critic.basis = BasisKind::QuadraticPerAxis;
    let ctl = Controller::new(&c).unwrap();
    assert_eq!(ctl.weights().len(), 9);
    assert!(ctl.irl().is_some());
    // A snapshot loads into the IRL law only.
    let mut ctl = ctl;
    let snap = ctl.irl().unwrap().snapshot();
    ctl.load_critic(&snap).unwrap();
    let mut paper = Controller::new(&ControllerConfig::paper_adp1()).unwrap();
    let e = paper.load_critic(&snap).unwrap_err().to_string();
    assert!(e.contains("critic.law"), "{e}");
    c.kind = ControllerKind::Adp2;
    let e = Controller::new(&c).unwrap_err().to_string();
    assert!(e.contains("critic.law"), "{e}");
    let from_toml: CriticConfig = toml::from_str(
        "law = \"irl\"\nbasis = \"quadratic_per_axis\"\nq = 10\n[irl]\ninterval_s = 0.02\n[irl.probe]\namp = 0.1",
    )
    .unwrap();
    assert_eq!(from_toml.irl.interval_s, 0.02);
    assert_eq!(from_toml.irl.probe.amp, 0.1);
    from_toml.validate().unwrap();
}
