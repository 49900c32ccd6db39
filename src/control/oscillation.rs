//! The pure pieces of the oscillation diagnosis, shared by the offline report
//! (`crate::offline::diagnose`) and the in-flight guard ([`super::guard`]): a centred moving
//! average, the amplitude of a tone in unevenly sampled data (a direct Fourier sum over the
//! samples' own times), the spectral scan for the dominant tone of a horizontal command, and the
//! tilt of an attitude quaternion. No allocation but what the caller hands in.

/// Fluctuation (m/s² RMS) above which a dominant tone is called a limit cycle: about a tenth
/// of g, ≈ 6° of tilt swinging about the manoeuvre's (issue 18's bound for a nominal PX4 SITL
/// hover is 0.5).
pub const LIMIT_CYCLE_FLUCT: f64 = 1.0;

/// Centred moving average over `window` s (the samples within ±window/2 of each); `t`
/// increasing.
pub fn moving_average(t: &[f64], x: &[f64], window: f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(t.len());
    moving_average_into(t, x, window, &mut out);
    out
}

/// [`moving_average`] into `out` (cleared first; no allocation once it has the capacity).
pub fn moving_average_into(t: &[f64], x: &[f64], window: f64, out: &mut Vec<f64>) {
    let n = t.len().min(x.len());
    out.clear();
    let (mut lo, mut hi, mut sum) = (0usize, 0usize, 0.0);
    for i in 0..n {
        while hi < n && t[hi] <= t[i] + window / 2.0 {
            sum += x[hi];
            hi += 1;
        }
        while t[lo] < t[i] - window / 2.0 {
            sum -= x[lo];
            lo += 1;
        }
        out.push(sum / (hi - lo) as f64);
    }
}

/// RMS of the finite values of `x` (NaN if none).
pub fn rms(x: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for v in x {
        if v.is_finite() {
            s += v * v;
            n += 1;
        }
    }
    if n == 0 {
        f64::NAN
    } else {
        (s / n as f64).sqrt()
    }
}

/// Peak amplitude of the sinusoid at `f` Hz in `x(t)` (direct sum with the samples' own
/// spacing: a tone `A cos(2πft)` gives `A`). At least two samples.
pub fn amplitude_at(t: &[f64], x: &[f64], f: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI * f;
    let (mut re, mut im, mut span) = (0.0, 0.0, 0.0);
    let n = t.len().min(x.len());
    if n < 2 {
        return f64::NAN;
    }
    for k in 0..n {
        let dt = if k + 1 < n {
            t[k + 1] - t[k]
        } else {
            t[k] - t[k - 1]
        };
        let (s, c) = (w * t[k]).sin_cos();
        re += x[k] * c * dt;
        im -= x[k] * s * dt;
        span += dt;
    }
    // amplitude of a sinusoid A cos(wt): |X| = A T / 2
    2.0 * (re * re + im * im).sqrt() / span
}

/// Scan `f_lo..=f_hi` Hz in steps of `df` for the tone of the horizontal signal `(fx, fy)`
/// (both axes in quadrature: `√(A_x² + A_y²)`); `each(f, a)` sees every point of the
/// spectrum. Returns the peak `(f, a)` (`(NaN, 0)` for an empty scan).
pub fn dominant_tone(
    t: &[f64],
    fx: &[f64],
    fy: &[f64],
    (f_lo, f_hi, df): (f64, f64, f64),
    mut each: impl FnMut(f64, f64),
) -> (f64, f64) {
    let mut best = (f64::NAN, 0.0);
    let steps = ((f_hi - f_lo) / df + 1e-9).floor().max(0.0) as usize;
    for i in 0..=steps {
        let f = f_lo + i as f64 * df;
        let (ax, ay) = (amplitude_at(t, fx, f), amplitude_at(t, fy, f));
        let a = (ax * ax + ay * ay).sqrt();
        if !a.is_finite() {
            continue;
        }
        each(f, a);
        if a > best.1 {
            best = (f, a);
        }
    }
    best
}

/// The share of a tone at `f` Hz that survives subtracting a centred `window`-s moving
/// average (the boxcar passes `sinc(f·window)` of it): divide a fluctuation's amplitude by it
/// to get the tone's amplitude in the signal itself (floored at 10⁻³).
pub fn detrend_kept(f: f64, window: f64) -> f64 {
    let x = std::f64::consts::PI * f * window;
    if x == 0.0 {
        return 1e-3;
    }
    (1.0 - x.sin() / x).abs().max(1e-3)
}

/// Tilt (rad) of a body-FRD → NED quaternion `[w, x, y, z]`: the angle between body z and
/// the vertical. NaN for a non-finite quaternion.
pub fn tilt_of_q(q: &[f64; 4]) -> f64 {
    let [w, x, y, z] = *q;
    let n2 = w * w + x * x + y * y + z * z;
    if !(n2.is_finite() && n2 > 0.0) {
        return f64::NAN;
    }
    // R₃₃ = 1 − 2(x² + y²) of the normalised quaternion
    let c = 1.0 - 2.0 * (x * x + y * y) / n2;
    c.clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tone_is_measured_at_its_amplitude_on_uneven_samples() {
        let t: Vec<f64> = (0..400)
            .map(|k| k as f64 * 0.01 + if k % 3 == 0 { 0.003 } else { 0.0 })
            .collect();
        let x: Vec<f64> = t
            .iter()
            .map(|t| 2.0 * (2.0 * std::f64::consts::PI * 1.5 * t).cos())
            .collect();
        let a = amplitude_at(&t, &x, 1.5);
        assert!((a - 2.0).abs() < 0.1, "{a}");
        let zero = vec![0.0; t.len()];
        let (f, a) = dominant_tone(&t, &x, &zero, (0.2, 5.0, 0.05), |_, _| {});
        assert!((f - 1.5).abs() < 0.06 && (a - 2.0).abs() < 0.1, "{f} {a}");
        assert!(amplitude_at(&[0.0], &[1.0], 1.0).is_nan());
        // the moving average of a constant is the constant
        let m = moving_average(&t, &vec![3.0; t.len()], 1.0);
        assert!(m.iter().all(|v| (v - 3.0).abs() < 1e-12));
        assert!(detrend_kept(0.0, 1.0) > 0.0 && (detrend_kept(1.0, 1.0) - 1.0).abs() < 1e-9);
    }
}
