//! Sans-IO control core: the composite controller of Gao & Liu (ESO (7) + disturbance rejection
//! law (13) + critic-only ADP (24)–(31)), the ADP2 actor–critic baseline, thrust/attitude
//! allocation, reference trajectories and the LQR optimality bound.
//!
//! Conventions used throughout this module:
//! - World frame **ENU** (x East, y North, z Up), metres, seconds, m/s, m/s².
//! - Body frame **FLU** (x forward, y left, z up); attitudes are body FLU → world ENU.
//! - The control input `u` is the paper's virtual acceleration (m/s², ENU, net of gravity:
//!   `p̈ = u + δ`), the error `e = [p − p_d; v − v_d] ∈ R⁶` (m, m/s), ordered
//!   `[e_px, e_py, e_pz, e_vx, e_vy, e_vz]`.
//! - Nothing here touches a clock, a socket, a thread or the heap in the per-step path: every
//!   type is a plain struct stepped with `dt` (s).

// Index loops over fixed small sizes are the clearest form for this numeric code.
#![allow(clippy::needless_range_loop)]

pub mod actor_critic;
pub mod allocation;
pub mod basis;
pub mod composite;
pub mod critic;
pub mod delay;
pub mod dr;
pub mod eso;
pub mod flight;
pub mod guard;
pub mod inner_loop;
pub mod irl;
pub mod lqr;
pub mod oscillation;
pub mod reference;
pub mod reset;

/// What the unit tests of several modules share.
#[cfg(test)]
pub(crate) mod testutil {
    /// A deterministic pseudo-random number in [−1, 1) from `seed` (advanced; Knuth's MMIX LCG).
    pub(crate) fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

pub use actor_critic::{ActorCritic, ActorCriticConfig, ActorLaw};
pub use allocation::{AllocationLimits, AttitudeThrust, acceleration_from, allocate};
pub use basis::{Basis, BasisKind, Gaussian15, QuadraticAll, QuadraticPerAxis};
pub use composite::{Controller, ControllerConfig, ControllerKind, Output, StepStatus};
pub use critic::{Critic, CriticConfig, CriticLaw, ErrorModel, Gamma, PhiNormalization};
pub use dr::{DrReading, dr_law};
pub use eso::Eso;
pub use flight::{FlightLaw, FlightLawConfig, FlightStep, ObserverInput};
pub use inner_loop::{AppliedAcceleration, LeadCompensation, max_observer_bandwidth};
pub use irl::{IrlConfig, IrlCritic, IrlSnapshot, IrlStats, ProbeConfig};
pub use reference::{
    Circle, Climb, Figure8, Hover, MinJerk, PaperTrajectory, Reference, Sequence, Waypoints,
};
pub use reset::{Reset, ResetConfig, ResetDetector, ResetSource};

/// A 3-vector (ENU components, unit given by context).
pub type Vec3 = nalgebra::Vector3<f64>;
/// A 6-vector, e.g. the state `X = [p; v]` or the error `e = [e_p; e_v]`.
pub type Vec6 = nalgebra::Vector6<f64>;

/// Measured translational state of the vehicle: position `p` (m) and velocity `v` (m/s), ENU.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct MeasuredState {
    /// Position, ENU, m.
    pub p: Vec3,
    /// Velocity, ENU, m/s.
    pub v: Vec3,
}

impl MeasuredState {
    /// `X = [p; v]` of the paper's (43).
    #[inline]
    pub fn x(&self) -> Vec6 {
        stack(&self.p, &self.v)
    }
    /// True if every component is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        zero_if_finite(&self.p) + zero_if_finite(&self.v) == 0.0
    }
}

/// One sample of a reference trajectory: desired position `p` (m), velocity `v` (m/s),
/// acceleration `a` (m/s²), all ENU, and the desired heading `yaw` (rad, from East,
/// counter-clockwise about Up).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RefSample {
    /// Desired position, ENU, m.
    pub p: Vec3,
    /// Desired velocity, ENU, m/s.
    pub v: Vec3,
    /// Desired acceleration (feed-forward `a_d = v̇_d`), ENU, m/s².
    pub a: Vec3,
    /// Desired heading, rad from East, CCW (ENU yaw).
    pub yaw: f64,
}

impl RefSample {
    /// True if every component (including `yaw`) is finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        zero_if_finite(&self.p) + zero_if_finite(&self.v) + zero_if_finite(&self.a) + self.yaw * 0.0
            == 0.0
    }
}

/// Configuration errors of the control core. Stepping never fails (see
/// [`StepStatus`]); only construction/validation returns these.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// A parameter that must be strictly positive and finite is not.
    #[error("`{name}` must be finite and > 0, got {value}")]
    NonPositive {
        /// Field name, e.g. `kp[1]` or `critic.c`.
        name: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A parameter is outside its admissible range.
    #[error("`{name}` = {value} is out of range: {reason}")]
    OutOfRange {
        /// Field name.
        name: &'static str,
        /// The offending value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A vector parameter has the wrong length.
    #[error("`{name}` has length {got}, expected {expected}")]
    BadLength {
        /// Field name.
        name: &'static str,
        /// Length given.
        got: usize,
        /// Length required.
        expected: usize,
    },
    /// Something else is inconsistent (e.g. an empty waypoint list).
    #[error("`{name}`: {reason}")]
    Invalid {
        /// Field name.
        name: &'static str,
        /// Why it is rejected.
        reason: &'static str,
    },
}

/// `Ok(())` if `value` is finite and `> 0`, else [`ControlError::NonPositive`].
pub(crate) fn positive(name: &'static str, value: f64) -> Result<(), ControlError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ControlError::NonPositive { name, value })
    }
}

/// `0` if every component is finite, NaN otherwise (`x·0` is NaN exactly for NaN and ±inf):
/// a branch-free finiteness test that vectorises.
#[inline]
pub(crate) fn zero_if_finite(v: &Vec3) -> f64 {
    v.x * 0.0 + v.y * 0.0 + v.z * 0.0
}

#[inline]
pub(crate) fn all_finite3(v: &Vec3) -> bool {
    zero_if_finite(v) == 0.0
}

/// True if every component is finite (branch-free, see [`zero_if_finite`]).
#[inline]
pub(crate) fn all_finite6(v: &Vec6) -> bool {
    let v = &v.data.0[0];
    ((v[0] * 0.0 + v[1] * 0.0) + (v[2] * 0.0 + v[3] * 0.0)) + (v[4] * 0.0 + v[5] * 0.0) == 0.0
}

/// `[a; b]`.
#[inline]
pub(crate) fn stack(a: &Vec3, b: &Vec3) -> Vec6 {
    Vec6::new(a.x, a.y, a.z, b.x, b.y, b.z)
}

/// Position rows `e[0..3]`.
#[inline]
pub(crate) fn top(e: &Vec6) -> Vec3 {
    Vec3::new(e[0], e[1], e[2])
}

/// Velocity rows `e[3..6]`.
#[inline]
pub(crate) fn bottom(e: &Vec6) -> Vec3 {
    Vec3::new(e[3], e[4], e[5])
}

/// `a·b + c`, fused (one rounding) when `F` (only instantiated with `F = true` inside functions
/// compiled with the `fma` target feature, where it is one instruction).
#[inline(always)]
pub(crate) fn fmadd<const F: bool>(a: f64, b: f64, c: f64) -> f64 {
    if F { a.mul_add(b, c) } else { a * b + c }
}

/// `Σ x_i y_i` with four interleaved partial sums (a short dependency chain that vectorises;
/// the same products, summed in a different order).
#[inline(always)]
pub(crate) fn dot_tree<const N: usize>(x: &[f64; N], y: &[f64; N]) -> f64 {
    let mut acc = [0.0; 4];
    for i in 0..N {
        acc[i % 4] += x[i] * y[i];
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3])
}

/// `Σ x_i` with four interleaved partial sums (see [`dot_tree`]).
#[inline(always)]
pub(crate) fn sum_tree<const N: usize>(x: &[f64; N]) -> f64 {
    let mut acc = [0.0; 4];
    for i in 0..N {
        acc[i % 4] += x[i];
    }
    (acc[0] + acc[2]) + (acc[1] + acc[3])
}

/// `eᵀ diag(q) e` for 6-vectors as a short tree.
#[inline(always)]
pub(crate) fn wdot6(e: &Vec6, q: &Vec6) -> f64 {
    let (e, q) = (&e.data.0[0], &q.data.0[0]);
    let t: [f64; 6] = std::array::from_fn(|i| e[i] * q[i] * e[i]);
    ((t[0] + t[1]) + (t[2] + t[3])) + (t[4] + t[5])
}
