//! IRL unit tests on ideal per-axis LTI error loops (no observer), integrated with RK4.
use super::*;
use crate::control::lqr;

/// `ė_p = e_v`, `ė_v = a21 e_p + a22 e_v + u + d(t)` per axis (`d` a disturbance in the B
/// channel that the learner does not see). Returns the learner after `seconds`.
fn fly(
    cfg: &IrlConfig,
    q: f64,
    a: (f64, f64),
    e0: Vec6,
    seconds: f64,
    d: impl Fn(f64) -> Vec3,
) -> IrlCritic {
    let mut c = IrlCritic::new(cfg, &Vec6::repeat(q), &Vec3::repeat(1.0)).unwrap();
    let dt = 1e-3;
    let mut e = e0;
    let f = |e: &Vec6, u: &Vec3, t: f64| {
        let dd = d(t);
        Vec6::from_fn(|i, _| {
            if i < 3 {
                e[i + 3]
            } else {
                let k = i - 3;
                a.0 * e[k] + a.1 * e[i] + u[k] + dd[k]
            }
        })
    };
    for n in 0..(seconds / dt).round() as usize {
        let t = n as f64 * dt;
        let (u, _) = c.commit(&e, dt);
        let k1 = f(&e, &u, t);
        let k2 = f(&(e + k1 * (dt / 2.0)), &u, t + dt / 2.0);
        let k3 = f(&(e + k2 * (dt / 2.0)), &u, t + dt / 2.0);
        let k4 = f(&(e + k3 * dt), &u, t + dt);
        e += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
    }
    c
}

fn riccati(a: (f64, f64), q: f64) -> Matrix2<f64> {
    lqr::care_2x2(
        &Matrix2::new(0.0, 1.0, a.0, a.1),
        &Matrix2::new(q, 0.0, 0.0, q),
        1.0,
    )
    .unwrap()
}

fn rel_err(c: &IrlCritic, want: &Matrix2<f64>) -> [f64; 3] {
    let p = c.p();
    std::array::from_fn(|k| (p[k] - want).norm() / want.norm())
}

fn fast() -> IrlConfig {
    IrlConfig {
        interval_s: 0.02,
        update_s: 0.05,
        ue_max: 50.0,
        ..IrlConfig::default()
    }
}

/// Exact data (no disturbance): from a transient and the probe, the off-policy Kleinman
/// iteration from K = 0 reaches the Riccati P of Q = 10·I within 1 % and stops (converged),
/// σ > 0, without any model of A — for two different loops. (The initial errors are off A's
/// eigenvectors: along one, the transient alone is rank 1, see the next tests.)
#[test]
fn learns_the_riccati_p_of_an_unknown_loop() {
    let e0 = Vec6::new(-5.0, 3.0, -7.0, 0.0, 0.0, 0.0);
    for a in [(-2.0, -3.0), (-0.5, -1.5)] {
        let c = fly(&fast(), 10.0, a, e0, 10.0, |_| Vec3::zeros());
        let err = rel_err(&c, &riccati(a, 10.0));
        assert!(err.iter().all(|&x| x < 0.01), "{a:?}: {err:?}");
        assert!(c.converged(), "{a:?}: {:?}", c.stats());
        assert!(
            c.sigma_accepted()
                .iter()
                .all(|&(s, r)| s > 0.0 && r >= 1e-3)
        );
        let want_k = riccati(a, 10.0);
        for k in c.gains() {
            assert!((k[0] - want_k[(0, 1)]).abs() < 0.02 * want_k[(0, 1)].abs() + 1e-3);
        }
        // The weights are P in QuadraticPerAxis's layout.
        assert_eq!(c.weights()[1], 2.0 * c.p()[0][(0, 1)]);
    }
}

/// The probe alone (zero initial error) excites enough: three tones give rank 3.
#[test]
fn the_probe_alone_is_persistently_exciting() {
    let c = fly(&fast(), 10.0, (-2.0, -3.0), Vec6::zeros(), 20.0, |_| {
        Vec3::zeros()
    });
    let err = rel_err(&c, &riccati((-2.0, -3.0), 10.0));
    assert!(err.iter().all(|&x| x < 0.01), "{err:?} {:?}", c.stats());
    assert!(c.converged());
    assert!(
        c.sigma_accepted()
            .iter()
            .all(|&(s, r)| s > 0.0 && r >= 1e-3)
    );
}

/// No probe and a transient along an eigenvector of A (z(t) = e^{−t}[1, −1]): φ(z) stays on one
/// line, N has rank 1, σ_rel ≈ 0 and no update is accepted (the PE guard refuses).
#[test]
fn an_eigenvector_transient_without_probe_is_not_pe() {
    let cfg = IrlConfig {
        probe: ProbeConfig {
            amp: 0.0,
            ..ProbeConfig::default()
        },
        ..fast()
    };
    let e0 = Vec6::new(1.0, 2.0, -1.0, -1.0, -2.0, 1.0);
    let c = fly(&cfg, 10.0, (-2.0, -3.0), e0, 3.0, |_| Vec3::zeros());
    assert_eq!(c.stats().updates, 0, "{:?}", c.stats());
    assert!(c.stats().not_pe > 0);
    assert!(c.sigma_rel() < 1e-6, "σ_rel = {}", c.sigma_rel());
    assert_eq!(c.gains(), [[0.0; 2]; 3], "the DR law keeps flying");
}

/// An unseen disturbance in the B channel biases the identity: the learner still converges,
/// the error is reported, and u_e respects its bound.
#[test]
fn an_unseen_disturbance_biases_but_bounds_hold() {
    let cfg = IrlConfig {
        ue_max: 2.0,
        ..fast()
    };
    let e0 = Vec6::new(-5.0, 3.0, -7.0, 0.0, -std::f64::consts::PI, 0.0);
    let c = fly(&cfg, 10.0, (-2.0, -3.0), e0, 10.0, |t| {
        Vec3::repeat(0.3 * (1.0 * t).sin())
    });
    assert!(
        c.stats().ue_clips > 0,
        "the large transient clips at 2 m/s²"
    );
    for p in c.p() {
        assert!(positive_definite(&p) || p == Matrix2::zeros());
    }
}

#[test]
fn validation_names_the_field() {
    let bad = |f: fn(&mut IrlConfig), name: &str| {
        let mut c = IrlConfig::default();
        f(&mut c);
        let e = c.validate().unwrap_err();
        assert!(e.to_string().contains(name), "{name}: {e}");
    };
    bad(|c| c.interval_s = 0.0, "critic.irl.interval_s");
    bad(|c| c.update_s = 0.01, "critic.irl.update_s");
    bad(|c| c.forget = -1.0, "critic.irl.forget");
    bad(|c| c.ue_max = f64::NAN, "critic.irl.ue_max");
    bad(|c| c.sigma_min = 1.0, "critic.irl.sigma_min");
    bad(|c| c.min_intervals = 2, "critic.irl.min_intervals");
    bad(|c| c.probe.amp = 2.0, "critic.irl.probe.amp");
    bad(
        |c| c.probe.rad_s = [1.0, 1.0, 2.0],
        "critic.irl.probe.rad_s",
    );
    IrlConfig::default().validate().unwrap();
}

/// The probe ramps in, is bounded by amp·√2·(ramp) per axis, and is off after max_s.
#[test]
fn the_probe_is_bounded_and_switches_off() {
    let cfg = IrlConfig {
        probe: ProbeConfig {
            max_s: 2.0,
            ..ProbeConfig::default()
        },
        ..fast()
    };
    let c = IrlCritic::new(&cfg, &Vec6::repeat(1.0), &Vec3::repeat(1.0)).unwrap();
    assert_eq!(c.probe(0.0), Vec3::zeros());
    let bound = 0.2 * (2.0f64 / 3.0).sqrt() * 3.0;
    let mut peak: f64 = 0.0;
    for n in 0..4000 {
        let v = c.probe(n as f64 * 1e-3);
        peak = peak.max(v.amax());
        assert!(v.amax() <= bound + 1e-12);
    }
    assert!(peak > 0.1, "it probes: {peak}");
    assert_eq!(c.probe(3.0 + 1e-9), Vec3::zeros());
}

/// IV.A's y axis starts at z0 = [3, −π], 1.3° from A's slow eigenvector [1, −1]: its
/// transient is nearly rank 1, and the 0.2 m/s² probe does not lift σ_rel to sigma_min within
/// 10 s (the transient's weight in G only fades at the forgetting rate): the PE guard keeps
/// the DR law on that axis, while x and z (off the eigenvectors) converge in < 1 s.
#[test]
fn a_near_eigenvector_axis_waits_for_pe() {
    let e0 = Vec6::new(-5.0, 3.0, -7.0, 0.0, -std::f64::consts::PI, 0.0);
    let c = fly(&fast(), 10.0, (-2.0, -3.0), e0, 10.0, |_| Vec3::zeros());
    let t = c.axis_converged_s();
    assert!(t[0] < 1.0 && t[2] < 1.0, "{t:?}");
    assert!(t[1].is_nan() && c.gains()[1] == [0.0, 0.0], "{t:?}");
    assert!(c.axes[1].sigma_rel < 1e-3);
}

/// [`fly`] with a loop `a(t)` that may change and a kick `e ← kick(t, e)` at chosen times.
fn fly_changing(
    cfg: &IrlConfig,
    a: impl Fn(f64) -> (f64, f64),
    kick: impl Fn(f64) -> Option<Vec6>,
    seconds: f64,
    d: impl Fn(f64) -> Vec3,
) -> IrlCritic {
    let c = IrlCritic::new(cfg, &Vec6::repeat(10.0), &Vec3::repeat(1.0)).unwrap();
    fly_critic(c, a, kick, seconds, d, |_, _| {})
}

/// [`fly_changing`] with the critic `c` as given (loaded from a snapshot, say), from e = 0;
/// `watch(t, c)` after every step.
fn fly_critic(
    mut c: IrlCritic,
    a: impl Fn(f64) -> (f64, f64),
    kick: impl Fn(f64) -> Option<Vec6>,
    seconds: f64,
    d: impl Fn(f64) -> Vec3,
    mut watch: impl FnMut(f64, &IrlCritic),
) -> IrlCritic {
    let dt = 1e-3;
    let mut e = Vec6::zeros();
    for n in 0..(seconds / dt).round() as usize {
        let t = n as f64 * dt;
        if let Some(k) = kick(t) {
            e = k;
            c.break_interval(); // the jump is no motion of the loop
        }
        let (u, _) = c.commit(&e, dt);
        watch(t, &c);
        let (a21, a22) = a(t);
        let dd = d(t);
        // Forward Euler is enough here: the guards, not P's accuracy, are under test.
        let f = Vec6::from_fn(|i, _| {
            if i < 3 {
                e[i + 3]
            } else {
                a21 * e[i - 3] + a22 * e[i] + u[i - 3] + dd[i - 3]
            }
        });
        e += f * dt;
    }
    c
}

fn kicks(t: f64) -> Option<Vec6> {
    // A transient at 0 and another at 4 s (both off A's eigenvectors).
    let at = |t0: f64| (t - t0).abs() < 0.5e-3;
    (at(0.0) || at(4.0)).then(|| Vec6::new(-5.0, 3.0, -7.0, 0.0, 0.0, 0.0))
}

/// The loop changes after the axes converged (−2, −3 → −0.2, −0.3 at 3.5 s): the learned value
/// no longer explains the data, the relative Bellman residual passes its floor and every axis
/// falls back to u_e = 0 (counted). The same flight without the change keeps its policy.
#[test]
fn a_changed_loop_falls_back_to_dr() {
    let cfg = fast();
    let change = |t: f64| if t < 3.5 { (-2.0, -3.0) } else { (-0.2, -0.3) };
    let c = fly_changing(&cfg, change, kicks, 8.0, |_| Vec3::zeros());
    assert!(c.converged());
    assert_eq!(
        c.stats().fallbacks,
        3,
        "{:?} {:?}",
        c.stats(),
        c.bellman_residual()
    );
    assert_eq!(c.gains(), [[0.0; 2]; 3]);
    assert!(c.axis_fallback_s().iter().all(|&t| t > 4.0 && t < 8.0));
    let same = fly_changing(&cfg, |_| (-2.0, -3.0), kicks, 8.0, |_| Vec3::zeros());
    assert_eq!(same.stats().fallbacks, 0, "{:?}", same.bellman_residual());
    assert!(same.gains()[0][0] > 1.0);
    // The snapshot says so: the axes that fell back are saved as nothing learnt (the next
    // flight starts them from K = 0, the DR law they fell back to, and learns them again).
    let snap = c.snapshot();
    assert_eq!(snap.converged, [false; 3]);
    assert_eq!(snap.p, [[0.0; 3]; 3]);
    assert_eq!(snap.residual, Some([0.0; 3]));
    let mut next = IrlCritic::new(&cfg, &Vec6::repeat(10.0), &Vec3::repeat(1.0)).unwrap();
    next.load(&snap).unwrap();
    assert_eq!(next.gains(), [[0.0; 2]; 3]);
    assert!(
        next.probe(0.5).amax() > 0.0,
        "learning again: the probe runs"
    );
    let kept = same.snapshot();
    assert_eq!(kept.converged, [true; 3]);
    assert_eq!(
        kept.p[0],
        [
            same.p()[0][(0, 0)],
            same.p()[0][(0, 1)],
            same.p()[0][(1, 1)]
        ]
    );
}

/// Learning from the probe alone with a small unseen input in the B channel (0.05 m/s²):
/// once the probe is off, that input is most of what moves the error, and the relative
/// residual of the unchanged loop climbs above its limit on y (a guard judging every window
/// fell back there at 14.7 s); but the quiet windows hold 18–34 % of the cost of the window
/// each reference was measured on: not judged, the policy flies on. (With 0.1 m/s², x's
/// quiet windows hold 2.3× the cost of the 0.8 s window it converged on — a reference window
/// shorter than `monitor_s` holds less than a full one — and x falls back at 6.0 s.)
#[test]
fn a_quiet_loop_after_the_probe_is_not_judged() {
    let hum = |t: f64| Vec3::new((1.3 * t).sin(), (0.7 * t + 1.0).sin(), (2.1 * t).cos()) * 0.05;
    let c = fly_changing(&fast(), |_| (-2.0, -3.0), |_| None, 15.0, hum);
    assert!(c.converged(), "{:?}", c.stats());
    let cfg = fast();
    let y = &c.axes[1];
    let limit = (cfg.fallback_ratio * y.rho_star).max(cfg.residual_floor);
    assert!(y.rho_b() > limit, "y: ρ_B {} ≤ {limit}", y.rho_b());
    for (k, a) in c.axes.iter().enumerate() {
        let held = a.excitation(cfg.monitor_s) / a.x_star;
        eprintln!(
            "axis {k}: ρ_B {:.3} (ρ* {:.3}), X/X* {held:.2}",
            a.rho_b(),
            a.rho_star
        );
        assert!(held < 1.0, "axis {k}: judged");
    }
    assert_eq!(c.stats().fallbacks, 0, "{:?}", c.axis_fallback_s());
}

/// The start of a flight as the demo flies one: the error is 0 while the observer settles (an
/// input in the B channel that the learner does not see, decaying at the observer's rate: what
/// the error model leaves out), then the climb starts (a kick at 0.5 s, off A's eigenvectors).
fn start_up(t: f64) -> Vec3 {
    Vec3::new(0.5, -0.4, 0.3) * (-t / 0.2).exp()
}

fn climb(t: f64) -> Option<Vec6> {
    ((t - 0.5).abs() < 0.5e-3).then(|| Vec6::new(-2.0, 1.5, -3.0, 0.5, 0.0, 0.0))
}

/// The gains agree to a JSON round trip's last digits (K = P/r is recomputed from P).
fn same_gains(a: [[f64; 2]; 3], b: [[f64; 2]; 3]) -> bool {
    (0..3).all(|k| (0..2).all(|i| (a[k][i] - b[k][i]).abs() <= 1e-12 * b[k][i].abs()))
}

fn new_q10() -> IrlCritic {
    IrlCritic::new(&fast(), &Vec6::repeat(10.0), &Vec3::repeat(1.0)).unwrap()
}

/// A first flight on the loop s² + 3s + 2 (8 s; converged by 1 s).
fn first_flight() -> IrlCritic {
    fly_critic(new_q10(), |_| (-2.0, -3.0), climb, 8.0, start_up, |_, _| {})
}

/// Issue 19, item 3: a second flight on the same loop, from the first one's snapshot, flies
/// the learned policy to the end. Its first intervals (the error 0, the unseen start-up input
/// alone) have a relative residual far above `residual_floor`: a loaded axis judged from its
/// first interval against the floor alone fell back there (the demo: x, y at 0.16 s, z at
/// 0.06 s). Here it is judged once its monitor's window is as excited as the one its
/// reference came from (0.2 s into the climb), against the reference it converged with,
/// carried in the snapshot, and passes; the snapshot it writes carries the same reference on.
#[test]
fn a_warm_start_on_the_same_loop_flies_its_policy() {
    let first = first_flight();
    assert!(first.converged(), "{:?}", first.stats());
    assert_eq!(first.stats().fallbacks, 0, "{:?}", first.bellman_residual());
    let snap = first.snapshot();
    assert_eq!(snap.converged, [true; 3]);
    let reference = first.bellman_residual().map(|(_, r)| r);
    assert_eq!(
        snap.residual,
        Some(reference),
        "the residual at convergence"
    );
    assert!(snap.excitation.unwrap().iter().all(|&x| x > 0.0));
    let mut warm = new_q10();
    warm.load(&serde_json::from_str(&serde_json::to_string(&snap).unwrap()).unwrap())
        .unwrap();
    let cfg = fast();
    let (mut early_peak, mut judged_from): (f64, f64) = (0.0, f64::NAN);
    let second = fly_critic(
        warm,
        |_| (-2.0, -3.0),
        climb,
        8.0,
        start_up,
        |t, c| {
            if t < 0.5 {
                early_peak = early_peak.max(c.bellman_residual()[0].0);
            }
            if judged_from.is_nan() && c.axes.iter().all(|a| a.judged(&cfg)) {
                judged_from = t;
            }
        },
    );
    assert!(early_peak > 1.0, "the start-up alone: ρ_B {early_peak}");
    // Not on the start-up alone: from once the climb's transient fills the window as the
    // reference's was filled.
    assert!(
        judged_from > 0.5 && judged_from < 1.0,
        "judged from {judged_from} s"
    );
    assert_eq!(
        second.stats().fallbacks,
        0,
        "{:?} {:?}",
        second.axis_fallback_s(),
        second.bellman_residual()
    );
    assert_eq!(second.stats().updates, 0, "held: nothing to learn");
    assert!(
        same_gains(second.gains(), first.gains()) && second.gains()[0][0] > 1.0,
        "the learned policy flies to the end: {:?}",
        second.gains()
    );
    let next = second.snapshot();
    assert_eq!(next.converged, [true; 3]);
    assert_eq!(
        (next.residual, next.excitation),
        (snap.residual, snap.excitation)
    );
}

/// The same loop flown quieter than the flight that learnt it — no climb, only the start-up
/// input and a small unseen disturbance, like the demo's second flight or a hover — has a
/// relative residual far above the reference's limit (the unmeasured input is most of what
/// moves the error), but its windows never hold the excitation the reference was measured
/// under, so they are not judged: the policy flies on.
#[test]
fn a_quiet_warm_start_is_not_judged() {
    let snap = first_flight().snapshot();
    let mut warm = new_q10();
    warm.load(&snap).unwrap();
    let hum =
        |t: f64| start_up(t) + Vec3::new(0.02 * (1.3 * t).sin(), 0.02 * (0.7 * t).cos(), 0.02);
    let c = fly_critic(warm, |_| (-2.0, -3.0), |_| None, 8.0, hum, |_, _| {});
    let cfg = fast();
    let limit = |k: usize| (cfg.fallback_ratio * snap.residual.unwrap()[k]).max(cfg.residual_floor);
    for k in 0..3 {
        let a = &c.axes[k];
        assert!(
            a.rho_b() > limit(k),
            "axis {k}: ρ_B {} ≤ {}",
            a.rho_b(),
            limit(k)
        );
        assert!(a.excitation(fast().monitor_s) < a.x_star, "axis {k}");
    }
    assert_eq!(c.stats().fallbacks, 0, "{:?}", c.axis_fallback_s());
    assert!(c.gains()[0][0] > 1.0, "the learned policy flies");
}

/// A loaded axis is judged by the limit of one that converged in flight, `max(fallback_ratio
/// · ρ*, residual_floor)`, with the ρ* its snapshot carries, not by the floor alone: the same
/// warm flight, with a strong unseen disturbance (4 m/s² in the B channel: ρ_B up to 0.71,
/// 0.97, 0.40 on x, y, z's judged windows), holds its policy with ρ* = 0.5 (limit 1.5) and
/// falls back with ρ* = 0.05 (limit: the floor, 0.25).
#[test]
fn a_loaded_axis_is_judged_against_the_reference_it_carries() {
    let snap = first_flight().snapshot();
    let gusty = |t: f64| {
        start_up(t) + Vec3::new((1.3 * t).sin(), (0.7 * t).cos(), (2.1 * t + 0.5).sin()) * 4.0
    };
    let fly_with = |rho_star: f64| {
        let mut c = new_q10();
        let residual = Some([rho_star; 3]);
        c.load(&IrlSnapshot {
            residual,
            ..snap.clone()
        })
        .unwrap();
        let mut peak = [0.0f64; 3];
        let c = fly_critic(
            c,
            |_| (-2.0, -3.0),
            climb,
            8.0,
            gusty,
            |_, c| {
                for (p, a) in peak.iter_mut().zip(&c.axes) {
                    if a.judged(&fast()) && a.fallback_at.is_nan() {
                        *p = p.max(a.rho_b());
                    }
                }
            },
        );
        (c, peak)
    };
    let (held, peak) = fly_with(0.5);
    assert_eq!(held.stats().fallbacks, 0, "{:?}", held.bellman_residual());
    assert!(
        peak.iter().all(|&p| p > 0.25 && p < 1.5),
        "judged ρ_B up to {peak:?}"
    );
    let (dropped, _) = fly_with(0.05);
    assert_eq!(
        dropped.stats().fallbacks,
        3,
        "{:?}",
        dropped.bellman_residual()
    );
}

/// A warm start on a loop that is not the one the snapshot was learnt on — the same stiffness
/// with its damping gone, s² + 2 — is judged on the climb's transient, and all three axes
/// fall back to u_e = 0 within a second of the climb.
/// The snapshot saves them as nothing learnt. (The 10× softer loop of
/// [`a_changed_loop_falls_back_to_dr`] is not caught when loaded: its residual, 0.09–0.17,
/// stays under `residual_floor`; in flight it passes the floor only just after the kick.)
#[test]
fn a_warm_start_on_a_changed_loop_falls_back_to_dr() {
    let mut warm = new_q10();
    warm.load(&first_flight().snapshot()).unwrap();
    let c = fly_critic(warm, |_| (-2.0, 0.0), climb, 8.0, start_up, |_, _| {});
    assert_eq!(c.stats().fallbacks, 3, "{:?}", c.bellman_residual());
    assert!(
        c.axis_fallback_s().iter().all(|&t| t > 0.5 && t < 1.5),
        "within a second of the climb: {:?}",
        c.axis_fallback_s()
    );
    assert_eq!(c.gains(), [[0.0; 2]; 3]);
    let snap = c.snapshot();
    assert_eq!((snap.converged, snap.p), ([false; 3], [[0.0; 3]; 3]));
}

/// `adp-bridge-irl/1` (no guard reference) still loads: its converged axes learn on from
/// their P (the probe runs) instead of being held without a reference. A `/2` snapshot without
/// a valid reference on a converged axis, a `/1` with one, or another format is refused.
#[test]
fn an_old_snapshot_learns_on_and_a_bad_one_is_refused() {
    let first = first_flight();
    let snap = first.snapshot();
    let text = serde_json::to_string(&snap).unwrap();
    assert!(text.contains("\"format\":\"adp-bridge-irl/2\""), "{text}");
    let mut v1: serde_json::Value = serde_json::from_str(&text).unwrap();
    v1["format"] = "adp-bridge-irl/1".into();
    v1.as_object_mut().unwrap().remove("residual");
    v1.as_object_mut().unwrap().remove("excitation");
    let v1: IrlSnapshot = serde_json::from_value(v1).unwrap();
    assert_eq!(
        (v1.converged, v1.residual, v1.excitation),
        ([true; 3], None, None)
    );
    let mut c = new_q10();
    c.load(&v1).unwrap();
    assert!(
        same_gains(c.gains(), first.gains()),
        "it starts from the learned policy"
    );
    assert!(c.axis_converged_s().iter().all(|t| t.is_nan()), "not held");
    assert!(c.probe(0.5).amax() > 0.0, "learning: the probe runs");
    let up = v1.upgrade().unwrap();
    assert_eq!(
        (up.format.as_str(), up.converged),
        (SNAPSHOT_FORMAT, [false; 3])
    );
    let refused = |s: IrlSnapshot, field: &str| {
        let e = new_q10().load(&s).unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
    };
    let with = |f: fn(&mut IrlSnapshot)| {
        let mut s = snap.clone();
        f(&mut s);
        s
    };
    refused(with(|s| s.residual = None), "critic snapshot residual");
    refused(with(|s| s.excitation = None), "critic snapshot excitation");
    refused(
        with(|s| s.residual = Some([0.1, -1.0, 0.1])),
        "critic snapshot residual",
    );
    refused(
        with(|s| s.excitation = Some([0.1, f64::NAN, 0.1])),
        "critic snapshot excitation",
    );
    refused(
        with(|s| s.format = "adp-bridge-irl/3".into()),
        "critic snapshot format",
    );
    refused(
        IrlSnapshot {
            residual: Some([0.0; 3]),
            ..v1.clone()
        },
        "critic snapshot residual",
    );
    // A not-converged axis needs no reference.
    new_q10()
        .load(&with(|s| {
            s.converged[1] = false;
            s.residual = Some([0.1, f64::NAN, 0.1]);
        }))
        .unwrap();
}

/// `J = ∫(eᵀQe + u_eᵀu_e)dt` over `[0, seconds]` of a flight of `c` on the ideal loop
/// (−2, −3) from `e0` (RK4 as in [`fly`]), and the learner after it.
fn cost_of(mut c: IrlCritic, e0: Vec6, seconds: f64) -> (f64, IrlCritic) {
    let dt = 1e-3;
    let mut e = e0;
    let mut j = 0.0;
    let f = |e: &Vec6, u: &Vec3| {
        Vec6::from_fn(|i, _| {
            if i < 3 {
                e[i + 3]
            } else {
                -2.0 * e[i - 3] - 3.0 * e[i] + u[i - 3]
            }
        })
    };
    for _ in 0..(seconds / dt).round() as usize {
        let (u, _) = c.commit(&e, dt);
        j += (10.0 * e.norm_squared() + u.norm_squared()) * dt;
        let k1 = f(&e, &u);
        let k2 = f(&(e + k1 * (dt / 2.0)), &u);
        let k3 = f(&(e + k2 * (dt / 2.0)), &u);
        let k4 = f(&(e + k3 * dt), &u);
        e += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
    }
    (j, c)
}

/// A second flight started from the first one's snapshot (through JSON) flies the learned
/// policy from its first step, does not probe, and its J over the first 10 s is lower; a
/// snapshot for another cost, or with a P that is not positive definite, is refused.
#[test]
fn a_second_flight_starts_where_the_first_ended() {
    let e0 = Vec6::new(-5.0, 3.0, -7.0, 0.0, 0.0, 0.0);
    let new = || IrlCritic::new(&fast(), &Vec6::repeat(10.0), &Vec3::repeat(1.0)).unwrap();
    let (j_cold, first) = cost_of(new(), e0, 10.0);
    assert!(first.converged());
    let text = serde_json::to_string(&first.snapshot()).unwrap();
    let snap: IrlSnapshot = serde_json::from_str(&text).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
    let want = first.snapshot();
    assert!((0..3).all(|k| (0..3).all(|i| close(snap.p[k][i], want.p[k][i]))));
    let mut warm = new();
    warm.load(&snap).unwrap();
    for (w, f) in warm.gains().iter().zip(first.gains()) {
        assert!(
            close(w[0], f[0]) && close(w[1], f[1]),
            "the learned policy flies at once"
        );
    }
    assert_eq!(
        warm.probe(0.5),
        Vec3::zeros(),
        "converged axes do not probe"
    );
    let (j_warm, second) = cost_of(warm, e0, 10.0);
    let bound = lqr::optimal_cost(&[riccati((-2.0, -3.0), 10.0); 3], &e0);
    eprintln!("J cold {j_cold:.3}, warm {j_warm:.3}, LQR bound {bound:.3}");
    assert!(j_warm < j_cold && (j_warm / bound - 1.0).abs() < 0.01);
    assert_eq!(second.stats().updates, 0, "held: nothing to learn");
    let mut other = IrlCritic::new(&fast(), &Vec6::repeat(1.0), &Vec3::repeat(1.0)).unwrap();
    let e = other.load(&snap).unwrap_err().to_string();
    assert!(e.contains("critic snapshot q"), "{e}");
    let mut not_pd = snap.clone();
    not_pd.p[1] = [1.0, 2.0, 1.0];
    assert!(
        new()
            .load(&not_pd)
            .unwrap_err()
            .to_string()
            .contains("critic snapshot p")
    );
}
