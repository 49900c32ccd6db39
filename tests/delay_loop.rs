//! Delay compensation in-process: adp-sim's `px4` attitude model (PX4 SITL's identified inner
//! loop) flown by the flight law at 100 Hz along the paper's trajectory under its Table 1
//! disturbance, with the measurement delayed `D/2` on its way to the controller and the command
//! `D/2` on its way back (a pure round trip `D`, no loss, no jitter). Without compensation
//! the tracking error grows with `D`; `FlightLaw::step_delayed` (the state predicted `D` ahead
//! through the commands in flight, `control::delay`) must take most of that growth back.
//! Deterministic: no sockets, no clock.

use std::collections::VecDeque;

use adp_bridge::control::{FlightLaw, FlightLawConfig, MeasuredState, PaperTrajectory, Reference};
use adp_sim::disturbance::Disturbance;
use adp_sim::quadrotor::{AttitudeCommand, AttitudeModelKind, InitialState, QuadConfig, Quadrotor};
use nalgebra::UnitQuaternion;

/// RMS position error (m) over [8, 20] s of the paper's trajectory with a round trip of
/// `round_trip_steps` × 10 ms, compensated or not.
fn fly(round_trip_steps: usize, compensate: bool) -> f64 {
    fly_with(
        round_trip_steps,
        compensate,
        FlightLawConfig::daemon_defaults(),
    )
}

fn fly_with(round_trip_steps: usize, compensate: bool, law_cfg: FlightLawConfig) -> f64 {
    fly_model(
        round_trip_steps,
        compensate,
        law_cfg,
        AttitudeModelKind::Px4,
    )
}

fn fly_model(
    round_trip_steps: usize,
    compensate: bool,
    law_cfg: FlightLawConfig,
    model: AttitudeModelKind,
) -> f64 {
    let cfg = QuadConfig {
        attitude: model,
        ..QuadConfig::default()
    };
    let (m, g) = (cfg.params.mass, cfg.params.gravity);
    let reference = PaperTrajectory { altitude: 9.0 };
    let r0 = reference.sample(0.0);
    let yaw = std::f64::consts::FRAC_PI_2;
    let mut quad = Quadrotor::new(
        cfg.clone(),
        &Disturbance::Table1,
        &InitialState {
            position: [r0.p.x, r0.p.y, r0.p.z],
            velocity: [r0.v.x, r0.v.y, r0.v.z],
            yaw,
        },
    )
    .unwrap();
    let limits = crate::util::sim_limits(&cfg);
    let mut law = FlightLaw::new(&law_cfg).unwrap();
    let dt = 0.01;
    let down = round_trip_steps / 2;
    let up = round_trip_steps - down;
    let d = round_trip_steps as f64 * dt;
    // Measurements on their way down: (taken at, x, q); commands on their way up.
    let mut down_q: VecDeque<(f64, MeasuredState, UnitQuaternion<f64>)> = VecDeque::new();
    let mut up_q: VecDeque<AttitudeCommand> = VecDeque::new();
    let hover = AttitudeCommand {
        q: adp_sim::frames::level_with_yaw(yaw),
        thrust: cfg.newtons_to_thrust(m * g),
        body_rates: None,
    };
    for _ in 0..up {
        up_q.push_back(hover);
    }
    let (mut sum_sq, mut n) = (0.0, 0usize);
    let mut started = false;
    for k in 0..2000 {
        let t = k as f64 * dt;
        let s = quad.state();
        let x = MeasuredState { p: s.p, v: s.v };
        if t >= 8.0 {
            let e = x.p - reference.sample(t).p;
            sum_sq += e.norm_squared();
            n += 1;
        }
        down_q.push_back((t, x, s.q));
        let cmd = if down_q.len() > down {
            let (t_m, xm, qm) = down_q.pop_front().unwrap();
            if !started {
                law.reset(&xm);
                started = true;
            }
            let (horizon, delay) = if compensate { (t_m + d, d) } else { (t_m, 0.0) };
            let r = reference.sample(horizon);
            let eps = 1e-3;
            let j = (reference.sample(horizon + eps).a - reference.sample(horizon - eps).a)
                / (2.0 * eps);
            let st = law.step_delayed(&xm, Some(&qm), &r, &j, yaw, &limits, dt, delay);
            AttitudeCommand {
                q: st.att.q_enu_flu,
                thrust: cfg.newtons_to_thrust(st.att.thrust_n),
                body_rates: None,
            }
        } else {
            hover
        };
        up_q.push_back(cmd);
        quad.set_command(up_q.pop_front().unwrap());
        quad.run_until(t + dt);
    }
    (sum_sq / n as f64).sqrt()
}

#[test]
fn predicting_the_state_over_the_round_trip_holds_near_clean_and_beats_no_prediction() {
    let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
    let clean = fly(0, false);
    println!("round trip 0 ms: RMS {clean:.3} m");
    // Measured with the inner loop's lags identified in flight (which helps the uncompensated
    // law too): 100 ms 0.170 → 0.139 m (1.35× clean: 46 % of the delay's cost taken back),
    // 200 ms 0.592 → 0.181 m (1.76×: 84 %). The bounds on clean were set before either run.
    let mut bad = Vec::new();
    for (steps, vs_clean) in [(10usize, 1.5), (20, 2.2)] {
        let plain = fly(steps, false);
        let comp = fly(steps, true);
        println!(
            "round trip {} ms: RMS {plain:.3} m uncompensated ({:.2}× clean), {comp:.3} m compensated ({:.2}×)",
            steps * 10,
            plain / clean,
            comp / clean
        );
        if !(comp <= vs_clean * clean && comp < plain) {
            bad.push(format!(
                "{} ms: compensated {comp:.3} m vs clean {clean:.3} m, uncompensated {plain:.3} m",
                steps * 10
            ));
        }
    }
    assert!(bad.is_empty(), "{bad:?}");
    // No delay: step_delayed(…, 0) is step, exactly.
    assert_eq!(fly(0, true).to_bits(), clean.to_bits());
}

fn fly_dt(
    round_trip_s: f64,
    compensate: bool,
    law_cfg: FlightLawConfig,
    model: AttitudeModelKind,
    dt: f64,
) -> (f64, f64, usize, f64) {
    let cfg = QuadConfig {
        attitude: model,
        ..QuadConfig::default()
    };
    let (m, g) = (cfg.params.mass, cfg.params.gravity);
    let reference = PaperTrajectory { altitude: 9.0 };
    let r0 = reference.sample(0.0);
    let yaw = std::f64::consts::FRAC_PI_2;
    let mut quad = Quadrotor::new(
        cfg.clone(),
        &Disturbance::Table1,
        &InitialState {
            position: [r0.p.x, r0.p.y, r0.p.z],
            velocity: [r0.v.x, r0.v.y, r0.v.z],
            yaw,
        },
    )
    .unwrap();
    let limits = crate::util::sim_limits(&cfg);
    let mut law = FlightLaw::new(&law_cfg).unwrap();
    let round_trip_steps = (round_trip_s / dt).round() as usize;
    let down = round_trip_steps / 2;
    let up = round_trip_steps - down;
    let d = round_trip_steps as f64 * dt;
    let mut down_q: VecDeque<(f64, MeasuredState, UnitQuaternion<f64>)> = VecDeque::new();
    let mut up_q: VecDeque<AttitudeCommand> = VecDeque::new();
    let hover = AttitudeCommand {
        q: adp_sim::frames::level_with_yaw(yaw),
        thrust: cfg.newtons_to_thrust(m * g),
        body_rates: None,
    };
    for _ in 0..up {
        up_q.push_back(hover);
    }
    let (mut sum_sq, mut n) = (0.0, 0usize);
    let mut started = false;
    let mut tilt = 0;
    let steps = (20.0 / dt) as usize;
    for k in 0..steps {
        let t = k as f64 * dt;
        let s = quad.state();
        let x = MeasuredState { p: s.p, v: s.v };
        if t >= 8.0 {
            let e = x.p - reference.sample(t).p;
            sum_sq += e.norm_squared();
            n += 1;
        }
        down_q.push_back((t, x, s.q));
        let cmd = if down_q.len() > down {
            let (t_m, xm, qm) = down_q.pop_front().unwrap();
            if !started {
                law.reset(&xm);
                started = true;
            }
            let (horizon, delay) = if compensate { (t_m + d, d) } else { (t_m, 0.0) };
            let r = reference.sample(horizon);
            let eps = 1e-3;
            let j = (reference.sample(horizon + eps).a - reference.sample(horizon - eps).a)
                / (2.0 * eps);
            let st = law.step_delayed(&xm, Some(&qm), &r, &j, yaw, &limits, dt, delay);
            tilt += st.att.tilt_limited as usize;
            AttitudeCommand {
                q: st.att.q_enu_flu,
                thrust: cfg.newtons_to_thrust(st.att.thrust_n),
                body_rates: None,
            }
        } else {
            hover
        };
        up_q.push_back(cmd);
        quad.set_command(up_q.pop_front().unwrap());
        quad.run_until(t + dt);
    }
    (
        (sum_sq / n as f64).sqrt(),
        law.lag_s(),
        tilt,
        law.motor_lag_s(),
    )
}

/// Issue 18: the same in-process loop on every adp-sim attitude model, 100 and 50 Hz, a 260 ms
/// round trip (100 ± 50 ms FIFO each way has a mean of ≈ 124 ms), the law on the daemon's
/// defaults (PX4 SIH's lags as the starting point). The inner loop is identified in flight
/// (`control::delay::LagEstimator`); without it, a vehicle whose motors answer faster than PX4
/// SIH's 50 ms (every model but `px4`) cycles at the tilt limit.
#[test]
fn every_attitude_model_holds_a_260ms_round_trip_with_the_inner_loop_identified() {
    let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
    // (model, attitude-loop lag range, motor-lag range) the identification must land in (s).
    let models = [
        (AttitudeModelKind::Ideal, (0.0, 0.03), (0.0, 0.02)),
        (AttitudeModelKind::FirstOrder, (0.03, 0.08), (0.0, 0.02)),
        (AttitudeModelKind::RigidBody, (0.08, 0.25), (0.0, 0.02)),
        (AttitudeModelKind::Px4, (0.15, 0.26), (0.035, 0.075)),
        (AttitudeModelKind::FastPd, (0.03, 0.08), (0.015, 0.045)),
    ];
    let mut bad = Vec::new();
    for (model, att, mot) in models {
        for dt in [0.01, 0.02] {
            let mut c = FlightLawConfig::daemon_defaults();
            c.telemetry_period_s = dt;
            let clean = fly_dt(0.0, false, c.clone(), model, dt);
            let comp = fly_dt(0.26, true, c.clone(), model, dt);
            let mut off = c.clone();
            off.identify_lag = false;
            let fixed = fly_dt(0.26, true, off, model, dt);
            println!(
                "{model:?} at {:.0} Hz: clean {:.3} m; 260 ms {:.3} m ({:.2}×), identified \
                 attitude lag {:.3} s, motors {:.3} s, {} tilt-limited; not identified {:.3} m \
                 ({:.1}×)",
                1.0 / dt,
                clean.0,
                comp.0,
                comp.0 / clean.0,
                comp.1,
                comp.3,
                comp.2,
                fixed.0,
                fixed.0 / clean.0
            );
            let within = |x: f64, r: (f64, f64)| (r.0..=r.1).contains(&x);
            if !(comp.0 <= 3.0 * clean.0 && within(comp.1, att) && within(comp.3, mot)) {
                bad.push(format!("{model:?} {dt}: {comp:?} vs clean {:.3}", clean.0));
            }
        }
    }
    assert!(bad.is_empty(), "{bad:?}");
}
