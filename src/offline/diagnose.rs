//! Oscillation diagnostics of a flight (pure functions, no IO): what `adp-bridge report`
//! prints and plots so that a limit cycle is named without a spectrum analyser.
//!
//! Inputs are per control step: time (s), the horizontal commanded acceleration (m/s², ENU),
//! whether the allocation hit the tilt limit, and the commanded and measured tilt (rad).
//! - **fluctuation**: RMS of the horizontal command about its centred 1 s moving average
//!   (both axes together): the part of `u` that is not the manoeuvre;
//! - **dominant frequency and amplitude**: the peak of the fluctuation's amplitude spectrum
//!   between 0.1 and 5 Hz (a direct Fourier sum over the actual sample times, so uneven
//!   steps are fine), amplitude as the sinusoid's peak (m/s²);
//! - **tilt-limited share**: steps at the tilt limit / all steps;
//! - **commanded vs achieved tilt**: RMS of each, and of their difference.
//!
//! A **limit cycle** is reported when the fluctuation exceeds [`LIMIT_CYCLE_FLUCT`] and at least
//! half of its power sits within ±25 % of the dominant frequency (one tone, not broadband
//! noise). Steps at the tilt limit are reported on their own ([`Oscillation::saturated`]): a
//! trajectory that needs more tilt than allowed saturates without cycling.
//!
//! The pure pieces (moving average, tone amplitude, spectral scan, tilt) live in
//! [`crate::control::oscillation`]: the in-flight guard ([`crate::control::guard`]) runs the same
//! measurement over a sliding window.

pub use crate::control::oscillation::LIMIT_CYCLE_FLUCT;

/// The diagnosis of one flight segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Oscillation {
    /// Steps analysed.
    pub steps: usize,
    /// RMS of the horizontal command about its 1 s moving average (m/s²).
    pub fluctuation: f64,
    /// Frequency of the spectrum's peak (Hz), NaN with too few samples.
    pub dominant_hz: f64,
    /// Peak amplitude of that tone in the command (m/s², both axes in quadrature; corrected
    /// for what the 1 s average takes of it).
    pub amplitude: f64,
    /// Share of the fluctuation's power within ±25 % of the dominant frequency.
    pub tone_share: f64,
    /// Share of steps at the tilt limit (0..1).
    pub tilt_limited: f64,
    /// RMS commanded tilt (deg), NaN if unknown.
    pub tilt_cmd_deg: f64,
    /// RMS measured tilt (deg), NaN if unknown.
    pub tilt_meas_deg: f64,
    /// RMS of commanded − measured tilt (deg), NaN if unknown.
    pub tilt_err_deg: f64,
    /// The verdict (see the module docs).
    pub limit_cycle: bool,
    /// More than 10 % of the steps at the tilt limit.
    pub saturated: bool,
}

use crate::control::oscillation::{detrend_kept, dominant_tone, rms};
pub use crate::control::oscillation::{moving_average, tilt_of_q};

/// Diagnose a segment. `u_xy`: horizontal commanded acceleration per step; `tilt_cmd`,
/// `tilt_meas`: rad per step (NaN where unknown). Slices must have the same length.
pub fn oscillation(
    t: &[f64],
    u_xy: &[[f64; 2]],
    tilt_limited: &[bool],
    tilt_cmd: &[f64],
    tilt_meas: &[f64],
) -> Oscillation {
    let n = t.len();
    let nan = f64::NAN;
    let mut d = Oscillation {
        steps: n,
        fluctuation: nan,
        dominant_hz: nan,
        amplitude: nan,
        tone_share: nan,
        tilt_limited: nan,
        tilt_cmd_deg: nan,
        tilt_meas_deg: nan,
        tilt_err_deg: nan,
        limit_cycle: false,
        saturated: false,
    };
    if n < 10 || t[n - 1] - t[0] < 2.0 {
        return d;
    }
    let ux: Vec<f64> = u_xy.iter().map(|u| u[0]).collect();
    let uy: Vec<f64> = u_xy.iter().map(|u| u[1]).collect();
    let (mx, my) = (moving_average(t, &ux, 1.0), moving_average(t, &uy, 1.0));
    let fx: Vec<f64> = ux.iter().zip(&mx).map(|(a, b)| a - b).collect();
    let fy: Vec<f64> = uy.iter().zip(&my).map(|(a, b)| a - b).collect();
    // Leave out the half-window at each end (the average is one-sided there).
    let keep: Vec<usize> = (0..n)
        .filter(|&i| t[i] - t[0] >= 0.5 && t[n - 1] - t[i] >= 0.5)
        .collect();
    let tk: Vec<f64> = keep.iter().map(|&i| t[i]).collect();
    let fxk: Vec<f64> = keep.iter().map(|&i| fx[i]).collect();
    let fyk: Vec<f64> = keep.iter().map(|&i| fy[i]).collect();
    d.fluctuation = rms(fxk.iter().zip(&fyk).map(|(a, b)| (a * a + b * b).sqrt()));
    // Spectrum 0.1–5 Hz in 0.01 Hz steps.
    let mut spectrum = Vec::new();
    let best = dominant_tone(&tk, &fxk, &fyk, (0.1, 5.0, 0.01), |f, a| {
        spectrum.push((f, a))
    });
    d.dominant_hz = best.0;
    // The tone's amplitude in the command itself: the centred 1 s boxcar passes
    // sinc(f·1 s) of it, the fluctuation keeps 1 − sinc.
    d.amplitude = best.1 / detrend_kept(best.0, 1.0);
    let total: f64 = spectrum.iter().map(|(_, a)| a * a).sum();
    let tone: f64 = spectrum
        .iter()
        .filter(|(f, _)| (f / best.0 - 1.0).abs() <= 0.25)
        .map(|(_, a)| a * a)
        .sum();
    d.tone_share = if total > 0.0 { tone / total } else { nan };
    d.tilt_limited = tilt_limited.iter().filter(|&&b| b).count() as f64 / n as f64;
    d.tilt_cmd_deg = rms(tilt_cmd.iter().map(|x| x.to_degrees()));
    d.tilt_meas_deg = rms(tilt_meas.iter().map(|x| x.to_degrees()));
    d.tilt_err_deg = rms(tilt_cmd
        .iter()
        .zip(tilt_meas)
        .map(|(c, m)| (c - m).to_degrees()));
    d.limit_cycle = d.fluctuation > LIMIT_CYCLE_FLUCT && d.tone_share >= 0.5;
    d.saturated = d.tilt_limited > 0.10;
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(f_hz: f64, amp: f64, noise: f64) -> (Vec<f64>, Vec<[f64; 2]>) {
        let mut t = Vec::new();
        let mut u = Vec::new();
        let mut seed = 1u64;
        for k in 0..3000 {
            let tt = k as f64 * 0.01 + if k % 3 == 0 { 0.002 } else { 0.0 }; // uneven
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let r = ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * noise;
            let w = 2.0 * std::f64::consts::PI * f_hz * tt;
            // a slow manoeuvre (0.05 Hz) plus the tone plus noise
            u.push([2.0 * (0.3 * tt).sin() + amp * w.sin() + r, amp * w.cos()]);
            t.push(tt);
        }
        (t, u)
    }

    #[test]
    fn a_tone_is_found_and_named() {
        let (t, u) = series(0.85, 5.0, 0.3);
        let n = t.len();
        let d = oscillation(&t, &u, &vec![false; n], &vec![0.1; n], &vec![0.1; n]);
        assert!((d.dominant_hz - 0.85).abs() < 0.03, "{d:?}");
        assert!(
            (d.amplitude - 5.0 * std::f64::consts::SQRT_2).abs() < 0.5,
            "{d:?}"
        );
        assert!(d.fluctuation > 3.0 && d.tone_share > 0.8, "{d:?}");
        assert!(d.limit_cycle);
        assert!(d.tilt_err_deg.abs() < 1e-9);
    }

    #[test]
    fn noise_and_manoeuvres_are_not_a_cycle() {
        let (t, u) = series(0.85, 0.0, 0.6);
        let n = t.len();
        let d = oscillation(
            &t,
            &u,
            &vec![false; n],
            &vec![f64::NAN; n],
            &vec![f64::NAN; n],
        );
        assert!(d.fluctuation < 0.5, "{d:?}");
        assert!(!d.limit_cycle, "{d:?}");
        assert!(d.tilt_cmd_deg.is_nan());
        // tilt-limited for a fifth of the flight is saturation, not a cycle
        let mut lim = vec![false; n];
        for l in lim.iter_mut().step_by(5) {
            *l = true;
        }
        let d = oscillation(&t, &u, &lim, &vec![0.0; n], &vec![0.0; n]);
        assert!(d.saturated && !d.limit_cycle && (d.tilt_limited - 0.2).abs() < 0.01);
    }

    #[test]
    fn too_short_is_not_diagnosed() {
        let d = oscillation(
            &[0.0, 0.1],
            &[[0.0; 2]; 2],
            &[false; 2],
            &[0.0; 2],
            &[0.0; 2],
        );
        assert!(d.fluctuation.is_nan() && !d.limit_cycle);
    }

    #[test]
    fn tilt_of_quaternions() {
        assert!(tilt_of_q(&[1.0, 0.0, 0.0, 0.0]).abs() < 1e-12);
        let a = 0.3f64;
        let q = [(a / 2.0).cos(), (a / 2.0).sin(), 0.0, 0.0]; // roll 0.3
        assert!((tilt_of_q(&q) - a).abs() < 1e-12);
        let yaw = [(1.0f64).cos(), 0.0, 0.0, (1.0f64).sin()]; // pure yaw: no tilt
        assert!(tilt_of_q(&yaw).abs() < 1e-9);
        assert!(tilt_of_q(&[f64::NAN, 0.0, 0.0, 0.0]).is_nan());
    }
}
