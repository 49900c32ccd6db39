//! The limit cycle of issue 10 in-process: adp-sim's `px4` attitude model (PX4 SITL's inner
//! loop as identified from outside) flown by the flight law at 100 Hz, hovering at 9 m.
//!
//! - **Yesterday's controller** — the observer told the commanded acceleration as if the
//!   inner loop were instantaneous (`attitude_lag_s = 0`, so the paper's w0 = 10 stands), no
//!   feed-forward lead — must swing in a limit cycle (this is the test that would have caught
//!   it: the `first-order` model it was tested on before never showed it);
//! - **the flight law as shipped** (observer told the acceleration from the measured attitude,
//!   lead through the lag) must hover still;
//! - told the command but with the bandwidth rule (w0 capped by the attitude loop's lag), it
//!   must not cycle either.
//!
//! The diagnosis is `adp-bridge report`'s ([`adp_bridge::offline::diagnose`]).

use adp_bridge::control::{
    FlightLaw, FlightLawConfig, Hover, MeasuredState, ObserverInput, Reference, Vec3,
};
use adp_bridge::offline::diagnose::{self, Oscillation};
use adp_sim::disturbance::Disturbance;
use adp_sim::quadrotor::{AttitudeCommand, AttitudeModelKind, InitialState, QuadConfig, Quadrotor};

struct Flight {
    osc: Oscillation,
    rms: f64,
}

fn hover(law_cfg: &FlightLawConfig, attitude: AttitudeModelKind, seconds: f64) -> Flight {
    let cfg = QuadConfig {
        attitude,
        ..QuadConfig::default()
    };
    let yaw = std::f64::consts::FRAC_PI_2;
    let mut quad = Quadrotor::new(
        cfg.clone(),
        &Disturbance::None,
        &InitialState {
            // half a metre off the hover point: something to correct
            position: [0.5, -0.3, 9.0],
            velocity: [0.0; 3],
            yaw,
        },
    )
    .unwrap();
    let reference = Hover {
        p: Vec3::new(0.0, 0.0, 9.0),
        yaw,
    };
    let limits = crate::util::sim_limits(&cfg);
    let mut law = FlightLaw::new(law_cfg).unwrap();
    let state = |q: &Quadrotor| MeasuredState {
        p: q.state().p,
        v: q.state().v,
    };
    law.reset(&state(&quad));
    let dt = 0.01;
    let (mut t, mut u, mut lim, mut tc, mut tm) = (vec![], vec![], vec![], vec![], vec![]);
    let mut sum_sq = 0.0;
    let mut n = 0usize;
    let steps = (seconds / dt).round() as usize;
    for k in 0..steps {
        let time = k as f64 * dt;
        let x = state(&quad);
        let q_meas = quad.state().q;
        let r = reference.sample(time);
        let st = law.step(&x, Some(&q_meas), &r, &Vec3::zeros(), yaw, &limits, dt);
        quad.set_command(AttitudeCommand {
            q: st.att.q_enu_flu,
            thrust: cfg.newtons_to_thrust(st.att.thrust_n),
            body_rates: None,
        });
        quad.run_until(time + dt);
        if time >= 5.0 {
            t.push(time);
            u.push([st.u_cmd.x, st.u_cmd.y]);
            lim.push(st.att.tilt_limited);
            tc.push(
                st.att
                    .q_enu_flu
                    .angle_to(&adp_sim::frames::level_with_yaw(yaw)),
            );
            tm.push(q_meas.angle_to(&adp_sim::frames::level_with_yaw(yaw)));
            let e = x.p - r.p;
            sum_sq += e.norm_squared();
            n += 1;
        }
    }
    Flight {
        osc: diagnose::oscillation(&t, &u, &lim, &tc, &tm),
        rms: (sum_sq / n as f64).sqrt(),
    }
}

#[test]
fn yesterdays_controller_limit_cycles_on_the_px4_model_and_todays_does_not() {
    let _slot = crate::util::rig::cpu_slot_blocking(); // CPU-heavy: one share
    let old = FlightLawConfig {
        observer_input: ObserverInput::Command,
        attitude_lag_s: 0.0,
        lead_s: 0.0,
        ..FlightLawConfig::daemon_defaults()
    };
    assert_eq!(FlightLaw::new(&old).unwrap().bandwidth().flown(), 10.0);
    let f_old = hover(&old, AttitudeModelKind::Px4, 25.0);
    println!(
        "yesterday's controller, px4 model: {:?}, RMS {:.3} m",
        f_old.osc, f_old.rms
    );
    assert!(f_old.osc.limit_cycle, "{:?}", f_old.osc);
    assert!(f_old.osc.fluctuation > 1.5, "{:?}", f_old.osc);
    assert!(
        (0.5..1.5).contains(&f_old.osc.dominant_hz),
        "{:?}",
        f_old.osc
    );

    // … and on the first-order model it was tested on before, it never showed.
    let f_fo = hover(&old, AttitudeModelKind::FirstOrder, 25.0);
    println!(
        "yesterday's controller, first-order model: {:?}, RMS {:.3} m",
        f_fo.osc, f_fo.rms
    );
    assert!(!f_fo.osc.limit_cycle && f_fo.rms < 0.01);

    let f_new = hover(
        &FlightLawConfig::daemon_defaults(),
        AttitudeModelKind::Px4,
        25.0,
    );
    println!(
        "flight law as shipped, px4 model: {:?}, RMS {:.4} m",
        f_new.osc, f_new.rms
    );
    assert!(!f_new.osc.limit_cycle, "{:?}", f_new.osc);
    assert!(f_new.osc.fluctuation < 0.05 && f_new.osc.tilt_limited == 0.0);
    assert!(f_new.rms < 0.01, "{}", f_new.rms);

    let capped = FlightLawConfig {
        observer_input: ObserverInput::Command,
        lead_s: 0.0,
        ..FlightLawConfig::daemon_defaults()
    };
    let law = FlightLaw::new(&capped).unwrap();
    assert!(law.bandwidth().flown() < 5.0, "{:?}", law.bandwidth());
    let f_cap = hover(&capped, AttitudeModelKind::Px4, 25.0);
    println!(
        "told the command, w0 capped at {:.2}: {:?}, RMS {:.4} m",
        law.bandwidth().flown(),
        f_cap.osc,
        f_cap.rms
    );
    assert!(!f_cap.osc.limit_cycle && f_cap.osc.fluctuation < 0.05);
}
