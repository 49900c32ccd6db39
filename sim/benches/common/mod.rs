//! What the benches share (`mod common;` in each: Cargo does not take a subfolder's `mod.rs`
//! for a bench of its own).

use adp_sim::disturbance::Disturbance;
use adp_sim::quadrotor::{AttitudeCommand, AttitudeModelKind, InitialState, QuadConfig, Quadrotor};
use nalgebra::UnitQuaternion;

/// A quadrotor with attitude model `kind` under `d`, started at `(-5, 3, altitude)` m (ENU)
/// and commanded to attitude `q` at thrust 0.5 (about hover).
pub fn quad_under_command(
    kind: AttitudeModelKind,
    d: &Disturbance,
    altitude: f64,
    q: UnitQuaternion<f64>,
) -> Quadrotor {
    let cfg = QuadConfig {
        attitude: kind,
        ..QuadConfig::default()
    };
    let mut quad = Quadrotor::new(
        cfg,
        d,
        &InitialState {
            position: [-5.0, 3.0, altitude],
            ..InitialState::default()
        },
    )
    .unwrap();
    quad.set_command(AttitudeCommand {
        q,
        thrust: 0.5,
        body_rates: None,
    });
    quad
}
