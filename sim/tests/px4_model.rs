//! adp-sim's `px4` attitude model against the inner loop identified on real PX4 SITL
//! (`configs/px4-sih-identified.json`, written by `scripts/px4_identify.py fit`): the step
//! responses' dead time, 10–90 % rise time and overshoot must match within 15 % (overshoot, a
//! few per cent on PX4, in absolute terms: within 0.05 of the step).

use adp_sim::disturbance::Disturbance;
use adp_sim::frames::level_with_yaw;
use adp_sim::quadrotor::{AttitudeCommand, AttitudeModelKind, InitialState, QuadConfig, Quadrotor};
use nalgebra::UnitQuaternion;

fn identified() -> serde_json::Value {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../configs/px4-sih-identified.json"
    );
    let text = std::fs::read_to_string(path).expect("configs/px4-sih-identified.json");
    serde_json::from_str(&text).expect("valid JSON")
}

/// Step metrics of a normalised response sampled at `dt`: time to 5 % (dead time), 10–90 %
/// rise time, overshoot — the definitions of `scripts/px4_identify.py`'s `metrics`.
fn metrics(y: &[f64], dt: f64) -> (f64, f64, f64) {
    let cross = |level: f64| {
        let i = y
            .iter()
            .position(|&v| v >= level)
            .expect("reaches the level");
        if i == 0 {
            return 0.0;
        }
        let (a, b) = (y[i - 1], y[i]);
        ((i - 1) as f64 + (level - a) / (b - a)) * dt
    };
    let over = y.iter().cloned().fold(f64::MIN, f64::max) - 1.0;
    (cross(0.05), cross(0.9) - cross(0.1), over.max(0.0))
}

/// The `px4` model hovering level at 50 m for 1 s, facing north.
fn hovering_px4() -> (QuadConfig, Quadrotor, UnitQuaternion<f64>) {
    let cfg = QuadConfig {
        attitude: AttitudeModelKind::Px4,
        ..QuadConfig::default()
    };
    let mut q = Quadrotor::new(
        cfg.clone(),
        &Disturbance::None,
        &InitialState {
            position: [0.0, 0.0, 50.0],
            ..Default::default()
        },
    )
    .unwrap();
    let level = level_with_yaw(std::f64::consts::FRAC_PI_2);
    q.set_command(AttitudeCommand {
        q: level,
        thrust: cfg.hover_thrust,
        body_rates: None,
    });
    q.run_until(1.0);
    (cfg, q, level)
}

fn roll_step(amplitude: f64) -> Vec<f64> {
    let (cfg, mut q, level) = hovering_px4();
    let hover = cfg.hover_thrust;
    let t0 = q.state().t;
    q.set_command(AttitudeCommand {
        q: level * UnitQuaternion::from_euler_angles(amplitude, 0.0, 0.0),
        thrust: hover,
        body_rates: None,
    });
    let mut y = Vec::new();
    while q.state().t < t0 + 1.2 {
        let (roll, _, _) = (level.inverse() * q.state().q).euler_angles();
        y.push(roll / amplitude);
        q.step();
    }
    y
}

#[test]
fn px4_model_step_responses_match_the_identified_px4_within_15_percent() {
    let id = identified();
    let m = &id["attitude"]["model_metrics"];
    let (px_delay, px_rise, px_over) = (
        m["delay_s"].as_f64().unwrap(),
        m["rise_s"].as_f64().unwrap(),
        m["overshoot"].as_f64().unwrap(),
    );
    let measured_rise = id["attitude"]["measured_median"]["rise_s"]
        .as_f64()
        .unwrap();
    for amp in [4f64.to_radians(), 8f64.to_radians(), -8f64.to_radians()] {
        let y = roll_step(amp);
        let (delay, rise, over) = metrics(&y, 1e-3);
        println!(
            "step {:+.0}°: dead time {:.1} ms (PX4 {:.1}), rise {:.0} ms (PX4 fit {:.0}, measured {:.0}), overshoot {:.3} (PX4 {:.3})",
            amp.to_degrees(),
            delay * 1e3,
            px_delay * 1e3,
            rise * 1e3,
            px_rise * 1e3,
            measured_rise * 1e3,
            over,
            px_over
        );
        assert!((delay / px_delay - 1.0).abs() <= 0.15, "dead time {delay}");
        assert!((rise / px_rise - 1.0).abs() <= 0.15, "rise {rise}");
        assert!(
            (rise / measured_rise - 1.0).abs() <= 0.15,
            "rise vs measured {rise}"
        );
        assert!((over - px_over).abs() <= 0.05, "overshoot {over}");
    }
}

#[test]
fn px4_model_thrust_follows_a_first_order_lag() {
    let (cfg, mut q, level) = hovering_px4();
    let tau = cfg.px4.thrust_tau_s;
    let f0 = q.state().thrust_n;
    q.set_command(AttitudeCommand {
        q: level,
        thrust: cfg.hover_thrust + 0.1,
        body_rates: None,
    });
    let f1 = cfg.thrust_to_newtons(cfg.hover_thrust + 0.1);
    let t0 = q.state().t;
    q.run_until(t0 + tau);
    let frac = (q.state().thrust_n - f0) / (f1 - f0);
    assert!(
        (frac - (1.0 - (-1.0f64).exp())).abs() < 0.02,
        "after one τ: {frac}"
    );
}
