//! The paper's translational model (42)–(43), in world ENU (x east, y north, z up):
//!
//! m p̈ = −Π ṗ + F − m g e_z + d(t),
//!
//! where F = R(q)·[0, 0, T] is the thrust force (N, ENU). With the paper's virtual input
//! u = F/m − g e_z (acceleration net of gravity), this is v̇ = −Π v/m + u + d/m, i.e. (43) with
//! the lumped disturbance δ_v = (−Π v + d)/m that the ESO estimates.
//!
//! [`PointMass`] integrates it with classic RK4, the thrust force held constant over a step
//! (zero-order hold, as a controller's output is) and d(t) evaluated at the RK4 sub-points.
//! No ground, no attitude: this is the plant of the paper's Section IV.

use crate::disturbance::DisturbanceModel;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Physical parameters (Table 1 by default).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Params {
    /// Mass m, kg.
    pub mass: f64,
    /// Gravity g, m/s².
    pub gravity: f64,
    /// Diagonal of the aerodynamic drag matrix Π, N·s/m (force per unit velocity).
    pub drag: [f64; 3],
}

impl Default for Params {
    /// Table 1: m = 2 kg, g = 9.8 m/s², Π = diag(0.01, 0.01, 0.01).
    fn default() -> Self {
        Params {
            mass: 2.0,
            gravity: 9.8,
            drag: [0.01; 3],
        }
    }
}

/// A physical parameter out of range ([`Params::validate`]); the message starts with the
/// field's name, so a caller can put the table's path in front.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ParamsError {
    /// The mass is not a positive number.
    #[error("mass must be > 0 kg, got {0}")]
    Mass(f64),
    /// Gravity is not a positive number.
    #[error("gravity must be > 0 m/s², got {0}")]
    Gravity(f64),
    /// A drag coefficient is negative or not a number.
    #[error("drag must be >= 0 on every axis, got {0:?}")]
    Drag([f64; 3]),
}

impl Params {
    /// Checks that every parameter is finite and physically meaningful.
    pub fn validate(&self) -> Result<(), ParamsError> {
        if !(self.mass.is_finite() && self.mass > 0.0) {
            return Err(ParamsError::Mass(self.mass));
        }
        if !(self.gravity.is_finite() && self.gravity > 0.0) {
            return Err(ParamsError::Gravity(self.gravity));
        }
        if self.drag.iter().any(|d| !(d.is_finite() && *d >= 0.0)) {
            return Err(ParamsError::Drag(self.drag));
        }
        Ok(())
    }

    /// Π v, N.
    pub fn drag_force(&self, v: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(self.drag[0] * v.x, self.drag[1] * v.y, self.drag[2] * v.z)
    }

    /// Translational acceleration p̈ of (42), m/s², for thrust force `f_thrust` (N, ENU) and
    /// disturbance force `d` (N, ENU).
    pub fn acceleration(
        &self,
        v: &Vector3<f64>,
        f_thrust: &Vector3<f64>,
        d: &Vector3<f64>,
    ) -> Vector3<f64> {
        (f_thrust - self.drag_force(v) + d) / self.mass - Vector3::new(0.0, 0.0, self.gravity)
    }

    /// The lumped disturbance on the velocity rows, δ_v = (−Π v + d)/m, m/s²: the quantity the
    /// ESO estimates (the position rows' "disturbance" is v itself).
    pub fn lumped_disturbance(&self, v: &Vector3<f64>, d: &Vector3<f64>) -> Vector3<f64> {
        (d - self.drag_force(v)) / self.mass
    }

    /// The thrust force (N, ENU) that realises a virtual acceleration `u` (m/s², net of
    /// gravity): F = m (u + g e_z).
    pub fn thrust_force_for(&self, u: &Vector3<f64>) -> Vector3<f64> {
        self.mass * (u + Vector3::new(0.0, 0.0, self.gravity))
    }
}

/// Position and velocity of the paper's point-mass plant, world ENU.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointMass {
    /// Position, m, ENU.
    pub p: Vector3<f64>,
    /// Velocity, m/s, ENU.
    pub v: Vector3<f64>,
}

impl PointMass {
    /// A plant at rest at `p`.
    pub fn at_rest(p: Vector3<f64>) -> Self {
        PointMass {
            p,
            v: Vector3::zeros(),
        }
    }

    /// One RK4 step of length `dt` from time `t`, thrust force `f_thrust` (N, ENU) held.
    pub fn step_rk4(
        &mut self,
        params: &Params,
        dist: &DisturbanceModel,
        f_thrust: &Vector3<f64>,
        t: f64,
        dt: f64,
    ) {
        let d = [dist.force(t), dist.force(t + 0.5 * dt), dist.force(t + dt)];
        self.step_rk4_sampled(params, &d, f_thrust, dt);
    }

    /// The same RK4 step with the disturbance already sampled at the step's start, middle and
    /// end, `d = [d(t), d(t + dt/2), d(t + dt)]` (N, ENU): RK4 only ever evaluates d at these
    /// three times, so a caller stepping a time grid can reuse d(t + dt) as the next d(t).
    /// Bit-identical to [`PointMass::step_rk4`] given the same samples.
    pub fn step_rk4_sampled(
        &mut self,
        params: &Params,
        d: &[Vector3<f64>; 3],
        f_thrust: &Vector3<f64>,
        dt: f64,
    ) {
        // a(v) = (F + d)/m − g e_z − (Π/m) v: the constant part is formed once per distinct d
        // sample (3, not 4 evaluations) and the drag as one multiply, with 1/m precomputed.
        let inv_m = 1.0 / params.mass;
        let k = Vector3::from(params.drag) * inv_m;
        let g = Vector3::new(0.0, 0.0, params.gravity);
        let c = [
            (f_thrust + d[0]) * inv_m - g,
            (f_thrust + d[1]) * inv_m - g,
            (f_thrust + d[2]) * inv_m - g,
        ];
        let acc = |v: &Vector3<f64>, c: &Vector3<f64>| c - k.component_mul(v);
        let (p0, v0) = (self.p, self.v);
        let k1v = acc(&v0, &c[0]);
        let k1p = v0;
        let v1 = v0 + 0.5 * dt * k1v;
        let k2v = acc(&v1, &c[1]);
        let k2p = v1;
        let v2 = v0 + 0.5 * dt * k2v;
        let k3v = acc(&v2, &c[1]);
        let k3p = v2;
        let v3 = v0 + dt * k3v;
        let k4v = acc(&v3, &c[2]);
        let k4p = v3;
        self.p = p0 + dt / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p);
        self.v = v0 + dt / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::disturbance::Disturbance;

    #[test]
    fn hover_force_keeps_the_plant_still() {
        let params = Params::default();
        let dist = Disturbance::None.model();
        let mut pm = PointMass::at_rest(Vector3::new(1.0, 2.0, 3.0));
        let f = params.thrust_force_for(&Vector3::zeros());
        for k in 0..10_000 {
            pm.step_rk4(&params, &dist, &f, k as f64 * 1e-3, 1e-3);
        }
        assert!((pm.p - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
        assert!(pm.v.norm() < 1e-12);
    }

    #[test]
    fn constant_acceleration_matches_the_closed_form() {
        // No drag: p(t) = p0 + ½ a t² exactly (RK4 is exact for polynomials of degree ≤ 4).
        let params = Params {
            drag: [0.0; 3],
            ..Params::default()
        };
        let dist = Disturbance::Constant {
            force: [2.0, -4.0, 0.0],
        }
        .model();
        let mut pm = PointMass::at_rest(Vector3::zeros());
        let f = params.thrust_force_for(&Vector3::new(0.0, 0.0, 1.0));
        let (dt, n) = (0.01, 300);
        for k in 0..n {
            pm.step_rk4(&params, &dist, &f, k as f64 * dt, dt);
        }
        let t = dt * n as f64;
        let a: Vector3<f64> = Vector3::new(1.0, -2.0, 1.0);
        assert!((pm.p - 0.5 * a * t * t).norm() < 1e-9, "{:?}", pm.p);
    }

    #[test]
    fn lumped_disturbance_is_what_moves_the_plant_beyond_u() {
        let params = Params::default();
        let v = Vector3::new(3.0, -1.0, 0.5);
        let d = Vector3::new(0.2, 0.4, -0.6);
        let u = Vector3::new(0.1, 0.0, -0.3);
        let a = params.acceleration(&v, &params.thrust_force_for(&u), &d);
        assert!((a - (u + params.lumped_disturbance(&v, &d))).norm() < 1e-12);
    }
}
