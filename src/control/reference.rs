//! Reference trajectories `t (s) ↦ (p_d, v_d, a_d, yaw_d)`, ENU, m, m/s, m/s², rad.
//! All derivatives are analytic. Construction may allocate (waypoint lists, sequences);
//! sampling never does.

use super::{ControlError, RefSample, Vec3, positive};
use std::f64::consts::PI;

/// A reference trajectory.
pub trait Reference {
    /// The sample at time `t` (s, from the trajectory's start).
    fn sample(&self, t: f64) -> RefSample;
    /// Length of the trajectory (s) if it ends (it then holds its final sample), else `None`.
    fn duration(&self) -> Option<f64> {
        None
    }
}

/// The paper's Section IV reference: `p_d = [10(1 − cos(πt/10)), 5 sin(πt/5), altitude]`,
/// `v_d = [π sin(πt/10), π cos(πt/5), 0]` (as printed), `a_d = [π²/10 cos(πt/10),
/// −π²/5 sin(πt/5), 0]`, yaw 0 (East). The paper's altitude is 9 m (the [`Default`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PaperTrajectory {
    /// Constant `p_d,z` (m).
    pub altitude: f64,
}

impl Default for PaperTrajectory {
    fn default() -> Self {
        Self { altitude: 9.0 }
    }
}

impl Reference for PaperTrajectory {
    #[inline(always)]
    fn sample(&self, t: f64) -> RefSample {
        // One sin_cos: θ = πt/10, and πt/5 = 2θ via the double-angle identities.
        let (s, c) = sin_cos(PI / 10.0 * t);
        let s2 = 2.0 * s * c;
        let c2 = 1.0 - 2.0 * s * s;
        RefSample {
            p: Vec3::new(10.0 * (1.0 - c), 5.0 * s2, self.altitude),
            v: Vec3::new(PI * s, PI * c2, 0.0),
            a: Vec3::new(PI * PI / 10.0 * c, -PI * PI / 5.0 * s2, 0.0),
            yaw: 0.0,
        }
    }
}

/// `(sin x, cos x)` to ~1 ulp: Cody–Waite reduction by π/2 and the fdlibm kernel polynomials
/// on `[−π/4, π/4]`; falls back to the standard library for `|x| ≥ 1e5` or non-finite `x`.
/// About twice as fast as `f64::sin_cos` here (no general-purpose range reduction).
#[inline]
#[allow(clippy::excessive_precision)] // fdlibm's kernel constants, kept digit for digit
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.is_nan() || x.abs() >= 1e5 {
        return x.sin_cos();
    }
    const PIO2_1: f64 = 1.570_796_326_734_125_6; // first 33 bits of π/2
    const PIO2_1T: f64 = 6.077_100_506_506_192e-11; // π/2 − PIO2_1
    const S: [f64; 6] = [
        -1.666_666_666_666_663_2e-1,
        8.333_333_333_322_49e-3,
        -1.984_126_982_985_795e-4,
        2.755_731_370_707_007e-6,
        -2.505_076_025_340_686_3e-8,
        1.589_690_995_211_550_1e-10,
    ];
    const C: [f64; 6] = [
        4.166_666_666_666_660_2e-2,
        -1.388_888_888_887_411e-3,
        2.480_158_728_947_673e-5,
        -2.755_731_435_139_066_3e-7,
        2.087_572_321_298_175e-9,
        -1.135_964_755_778_819_5e-11,
    ];
    let k = round_small(x * std::f64::consts::FRAC_2_PI);
    let r = (x - k * PIO2_1) - k * PIO2_1T;
    let z = r * r;
    // Estrin's scheme (the same polynomials, a third of Horner's dependency chain).
    let z2 = z * z;
    let ps = (S[0] + z * S[1]) + z2 * ((S[2] + z * S[3]) + z2 * (S[4] + z * S[5]));
    let pc = (C[0] + z * C[1]) + z2 * ((C[2] + z * C[3]) + z2 * (C[4] + z * C[5]));
    let sr = r + r * z * ps;
    let cr = 1.0 - 0.5 * z + z2 * pc;
    // The quadrant k mod 4 from the low mantissa bits of k + 1.5·2⁵² (exact: k is an integer,
    // |k| < 2⁵¹; the same value as `(k as i64).rem_euclid(4)` without the saturating cast).
    match ((k + 6_755_399_441_055_744.0).to_bits() & 3) as i64 {
        0 => (sr, cr),
        1 => (cr, -sr),
        2 => (-sr, -cr),
        _ => (-cr, sr),
    }
}

/// `y.round()` (nearest, ties away from zero) for `|y| < 2⁵¹`, without the libm call that
/// `f64::round` becomes on baseline x86-64: adding and subtracting 1.5·2⁵² rounds `|y|` to the
/// nearest integer (ties to even, exact), ties are then moved away from zero.
#[inline(always)]
fn round_small(y: f64) -> f64 {
    const MAGIC: f64 = 6_755_399_441_055_744.0; // 1.5 · 2⁵²
    let a = y.abs();
    let mut r = (a + MAGIC) - MAGIC;
    if a - r == 0.5 {
        r += 1.0;
    }
    r.copysign(y)
}

/// Hold a point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hover {
    /// Position (m, ENU).
    pub p: Vec3,
    /// Heading (rad, ENU).
    pub yaw: f64,
}

impl Reference for Hover {
    fn sample(&self, _t: f64) -> RefSample {
        RefSample {
            p: self.p,
            v: Vec3::zeros(),
            a: Vec3::zeros(),
            yaw: self.yaw,
        }
    }
}

/// Minimum-jerk segment from `p0` to `p1` over `duration` (s), zero velocity and acceleration
/// at both ends: `p = p0 + (p1 − p0) s(τ)`, `s = 10τ³ − 15τ⁴ + 6τ⁵`, `τ = t/T`. Holds `p0`
/// before 0 and `p1` after `T`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MinJerk {
    /// Start (m).
    pub p0: Vec3,
    /// End (m).
    pub p1: Vec3,
    /// Segment time T (s, > 0).
    pub duration: f64,
    /// Heading (rad).
    pub yaw: f64,
}

impl MinJerk {
    /// Errors if `duration` is not finite and positive or a point is non-finite.
    pub fn new(p0: Vec3, p1: Vec3, duration: f64, yaw: f64) -> Result<Self, ControlError> {
        positive("duration", duration)?;
        if !(super::all_finite3(&p0) && super::all_finite3(&p1) && yaw.is_finite()) {
            return Err(ControlError::Invalid {
                name: "min_jerk",
                reason: "non-finite point or yaw",
            });
        }
        Ok(Self {
            p0,
            p1,
            duration,
            yaw,
        })
    }
}

impl Reference for MinJerk {
    fn sample(&self, t: f64) -> RefSample {
        let tt = self.duration;
        let tau = (t / tt).clamp(0.0, 1.0);
        let (t2, t3) = (tau * tau, tau * tau * tau);
        let s = t3 * (10.0 - 15.0 * tau + 6.0 * t2);
        let (ds, dds) = if t <= 0.0 || t >= tt {
            (0.0, 0.0)
        } else {
            (
                30.0 * t2 * (1.0 - tau) * (1.0 - tau) / tt,
                (60.0 * tau - 180.0 * t2 + 120.0 * t3) / (tt * tt),
            )
        };
        let d = self.p1 - self.p0;
        RefSample {
            p: self.p0 + d * s,
            v: d * ds,
            a: d * dds,
            yaw: self.yaw,
        }
    }
    fn duration(&self) -> Option<f64> {
        Some(self.duration)
    }
}

/// A smooth climb (or any transfer) from a start point to a target: a [`MinJerk`] segment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Climb(pub MinJerk);

impl Climb {
    /// Climb from `start` to `target` in `duration` (s).
    pub fn new(start: Vec3, target: Vec3, duration: f64, yaw: f64) -> Result<Self, ControlError> {
        MinJerk::new(start, target, duration, yaw).map(Climb)
    }
}

impl Reference for Climb {
    fn sample(&self, t: f64) -> RefSample {
        self.0.sample(t)
    }
    fn duration(&self) -> Option<f64> {
        self.0.duration()
    }
}

/// Horizontal circle `p = centre + radius (cos(ωt + phase), sin(ωt + phase), 0)`,
/// `ω = 2π/period` (counter-clockwise seen from above for `period > 0`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Circle {
    /// Centre (m).
    pub centre: Vec3,
    /// Radius (m).
    pub radius: f64,
    /// Period (s); negative runs clockwise.
    pub period: f64,
    /// Phase at t = 0 (rad).
    pub phase: f64,
    /// Heading (rad).
    pub yaw: f64,
}

impl Reference for Circle {
    fn sample(&self, t: f64) -> RefSample {
        let w = 2.0 * PI / self.period;
        let (s, c) = sin_cos(w * t + self.phase);
        let r = self.radius;
        RefSample {
            p: self.centre + Vec3::new(r * c, r * s, 0.0),
            v: Vec3::new(-r * w * s, r * w * c, 0.0),
            a: Vec3::new(-r * w * w * c, -r * w * w * s, 0.0),
            yaw: self.yaw,
        }
    }
}

/// Horizontal figure-eight (1:2 Lissajous) `p = centre + (ax sin ωt, ay sin 2ωt, 0)`,
/// `ω = 2π/period`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Figure8 {
    /// Centre (m).
    pub centre: Vec3,
    /// Half-width along East (m).
    pub ax: f64,
    /// Half-height along North (m).
    pub ay: f64,
    /// Period of one full eight (s).
    pub period: f64,
    /// Heading (rad).
    pub yaw: f64,
}

impl Reference for Figure8 {
    fn sample(&self, t: f64) -> RefSample {
        let w = 2.0 * PI / self.period;
        let (s1, c1) = sin_cos(w * t);
        let (s2, c2) = sin_cos(2.0 * w * t);
        RefSample {
            p: self.centre + Vec3::new(self.ax * s1, self.ay * s2, 0.0),
            v: Vec3::new(self.ax * w * c1, 2.0 * self.ay * w * c2, 0.0),
            a: Vec3::new(-self.ax * w * w * s1, -4.0 * self.ay * w * w * s2, 0.0),
            yaw: self.yaw,
        }
    }
}

/// Waypoints joined by [`MinJerk`] segments (stopping at each waypoint); holds the last point.
#[derive(Clone, Debug, PartialEq)]
pub struct Waypoints {
    segments: Vec<MinJerk>,
    starts: Vec<f64>,
    total: f64,
}

impl Waypoints {
    /// `points.len() ≥ 2`, `durations.len() == points.len() − 1`, each > 0.
    pub fn new(points: &[Vec3], durations: &[f64], yaw: f64) -> Result<Self, ControlError> {
        if points.len() < 2 {
            return Err(ControlError::Invalid {
                name: "waypoints",
                reason: "need at least 2 points",
            });
        }
        if durations.len() != points.len() - 1 {
            return Err(ControlError::BadLength {
                name: "durations",
                got: durations.len(),
                expected: points.len() - 1,
            });
        }
        let mut segments = Vec::with_capacity(durations.len());
        let mut starts = Vec::with_capacity(durations.len());
        let mut t = 0.0;
        for (w, &d) in points.windows(2).zip(durations) {
            segments.push(MinJerk::new(w[0], w[1], d, yaw)?);
            starts.push(t);
            t += d;
        }
        Ok(Self {
            segments,
            starts,
            total: t,
        })
    }

    /// Segment times from a mean speed (m/s): `T_i = max(|Δp_i|/speed, 0.1 s)`.
    pub fn with_speed(points: &[Vec3], speed: f64, yaw: f64) -> Result<Self, ControlError> {
        positive("speed", speed)?;
        let d: Vec<f64> = points
            .windows(2)
            .map(|w| ((w[1] - w[0]).norm() / speed).max(0.1))
            .collect();
        Self::new(points, &d, yaw)
    }
}

impl Reference for Waypoints {
    fn sample(&self, t: f64) -> RefSample {
        let i = self.starts.partition_point(|&s| s <= t).saturating_sub(1);
        self.segments[i].sample(t - self.starts[i])
    }
    fn duration(&self) -> Option<f64> {
        Some(self.total)
    }
}

/// References played one after another, each time-shifted to start where the previous ended.
/// Every segment but the last must have a finite duration. If the last one ends too, the
/// sequence then holds its final position and yaw with zero velocity and acceleration.
pub struct Sequence {
    segments: Vec<Box<dyn Reference + Send + Sync>>,
    starts: Vec<f64>,
    end: Option<(f64, RefSample)>,
}

impl std::fmt::Debug for Sequence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sequence")
            .field("starts", &self.starts)
            .field("end", &self.end)
            .finish()
    }
}

impl Sequence {
    /// Errors on an empty list or a non-final segment without a positive finite duration.
    pub fn new(segments: Vec<Box<dyn Reference + Send + Sync>>) -> Result<Self, ControlError> {
        if segments.is_empty() {
            return Err(ControlError::Invalid {
                name: "sequence",
                reason: "no segments",
            });
        }
        let mut starts = Vec::with_capacity(segments.len());
        let mut t = 0.0;
        let n = segments.len();
        let mut end = None;
        for (i, s) in segments.iter().enumerate() {
            starts.push(t);
            match s.duration() {
                Some(d) if d.is_finite() && d >= 0.0 => {
                    t += d;
                    if i == n - 1 {
                        let last = s.sample(d);
                        end = Some((
                            t,
                            RefSample {
                                v: Vec3::zeros(),
                                a: Vec3::zeros(),
                                ..last
                            },
                        ));
                    }
                }
                _ if i == n - 1 => {}
                _ => {
                    return Err(ControlError::Invalid {
                        name: "sequence",
                        reason: "every segment but the last needs a finite duration",
                    });
                }
            }
        }
        Ok(Self {
            segments,
            starts,
            end,
        })
    }
}

impl Reference for Sequence {
    fn sample(&self, t: f64) -> RefSample {
        if let Some((t_end, s)) = self.end
            && t >= t_end
        {
            return s;
        }
        let i = self.starts.partition_point(|&s| s <= t).saturating_sub(1);
        self.segments[i].sample(t - self.starts[i])
    }
    fn duration(&self) -> Option<f64> {
        self.end.map(|(t, _)| t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// v ≈ dp/dt and a ≈ dv/dt by central differences at many interior times.
    fn check_fd(r: &dyn Reference, t_max: f64, name: &str) {
        let h = 1e-5;
        let n = 400;
        for k in 1..n {
            let t = t_max * k as f64 / n as f64 + 0.000_123;
            let (sm, s0, sp) = (r.sample(t - h), r.sample(t), r.sample(t + h));
            let dp = (sp.p - sm.p) / (2.0 * h);
            let dv = (sp.v - sm.v) / (2.0 * h);
            let tol = 1e-5 * (1.0 + s0.v.norm() + s0.a.norm());
            assert!(
                (dp - s0.v).norm() < tol,
                "{name} t={t}: dp {dp:?} v {:?}",
                s0.v
            );
            assert!(
                (dv - s0.a).norm() < 1e-4 * (1.0 + s0.a.norm()),
                "{name} t={t}: dv {dv:?} a {:?}",
                s0.a
            );
            assert!(s0.is_finite());
        }
    }

    #[test]
    fn fast_sin_cos_matches_std() {
        let mut worst: f64 = 0.0;
        for k in -200_000..200_000 {
            let x = k as f64 * 0.005_123_7;
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            worst = worst.max((s - s0).abs()).max((c - c0).abs());
        }
        assert!(worst < 4e-16, "worst abs error {worst}");
        for x in [f64::NAN, f64::INFINITY, 1e6, -3e7] {
            let (s, c) = sin_cos(x);
            let (s0, c0) = x.sin_cos();
            assert!((s.is_nan() && s0.is_nan()) || (s == s0 && c == c0));
        }
    }

    /// The libm-free rounding used by `sin_cos` is `f64::round` bit for bit (ties included).
    #[test]
    fn round_small_equals_round() {
        let mut xs = vec![
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.5,
            -1.5,
            2.5,
            -2.5,
            0.49999999999999994,
        ];
        xs.extend([
            -0.49999999999999994,
            2251799813685247.5,
            -2251799813685246.5,
        ]);
        xs.extend((-100_000..100_000).map(|k| k as f64 * 0.25 + 1e-3 * (k % 7) as f64));
        xs.extend((0..2000).map(|k| 63_661.977_236_758_13 * (k as f64 / 2000.0 - 0.5)));
        for x in xs {
            assert_eq!(round_small(x).to_bits(), x.round().to_bits(), "x = {x}");
        }
    }

    #[test]
    fn paper_trajectory_matches_printed_formulas() {
        let r = PaperTrajectory::default();
        for k in 0..50 {
            let t = 0.37 * k as f64;
            let s = r.sample(t);
            let want_p = Vec3::new(
                10.0 * (1.0 - (PI * t / 10.0).cos()),
                5.0 * (PI * t / 5.0).sin(),
                9.0,
            );
            let want_v = Vec3::new(PI * (PI * t / 10.0).sin(), PI * (PI * t / 5.0).cos(), 0.0);
            assert!((s.p - want_p).norm() < 1e-12 && (s.v - want_v).norm() < 1e-12);
        }
        let s0 = r.sample(0.0);
        assert_eq!(s0.p, Vec3::new(0.0, 0.0, 9.0));
    }

    #[test]
    fn analytic_derivatives_match_finite_differences() {
        check_fd(&PaperTrajectory { altitude: 9.0 }, 30.0, "paper");
        check_fd(
            &Hover {
                p: Vec3::new(1.0, 2.0, 3.0),
                yaw: 0.5,
            },
            5.0,
            "hover",
        );
        let mj = MinJerk::new(
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(3.0, -2.0, 5.0),
            4.0,
            0.0,
        )
        .unwrap();
        check_fd(&mj, 6.0, "min_jerk");
        let cl = Climb::new(
            Vec3::new(-5.0, 3.0, 2.0),
            Vec3::new(-5.0, 3.0, 9.0),
            5.0,
            0.0,
        )
        .unwrap();
        check_fd(&cl, 7.0, "climb");
        let c = Circle {
            centre: Vec3::new(1.0, 1.0, 5.0),
            radius: 3.0,
            period: 8.0,
            phase: 0.3,
            yaw: 0.0,
        };
        check_fd(&c, 20.0, "circle");
        let f8 = Figure8 {
            centre: Vec3::new(0.0, 0.0, 5.0),
            ax: 4.0,
            ay: 2.0,
            period: 12.0,
            yaw: 1.0,
        };
        check_fd(&f8, 24.0, "figure8");
        let pts = [
            Vec3::zeros(),
            Vec3::new(2.0, 0.0, 1.0),
            Vec3::new(2.0, 3.0, 1.0),
            Vec3::new(0.0, 0.0, 2.0),
        ];
        let wp = Waypoints::with_speed(&pts, 1.5, 0.0).unwrap();
        check_fd(&wp, wp.duration().unwrap() + 2.0, "waypoints");
        let seq = Sequence::new(vec![
            Box::new(Climb::new(Vec3::zeros(), Vec3::new(0.0, 0.0, 5.0), 3.0, 0.0).unwrap()),
            Box::new(
                MinJerk::new(Vec3::new(0.0, 0.0, 5.0), Vec3::new(4.0, 0.0, 5.0), 2.0, 0.0).unwrap(),
            ),
        ])
        .unwrap();
        check_fd(&seq, 8.0, "sequence");
    }

    #[test]
    fn segments_join_and_hold() {
        let pts = [
            Vec3::zeros(),
            Vec3::new(2.0, 0.0, 0.0),
            Vec3::new(2.0, 2.0, 0.0),
        ];
        let wp = Waypoints::new(&pts, &[1.0, 2.0], 0.2).unwrap();
        assert_eq!(wp.duration(), Some(3.0));
        assert!((wp.sample(1.0).p - pts[1]).norm() < 1e-12);
        assert!((wp.sample(10.0).p - pts[2]).norm() < 1e-12);
        assert_eq!(wp.sample(10.0).v, Vec3::zeros());
        assert!((wp.sample(-1.0).p - pts[0]).norm() < 1e-12);
        let seq = Sequence::new(vec![Box::new(Hover {
            p: Vec3::new(1.0, 1.0, 1.0),
            yaw: 0.0,
        }) as Box<dyn Reference + Send + Sync>]);
        assert!(seq.unwrap().duration().is_none());
        // a non-final segment without duration is rejected
        let bad = Sequence::new(vec![
            Box::new(Hover {
                p: Vec3::zeros(),
                yaw: 0.0,
            }),
            Box::new(Hover {
                p: Vec3::zeros(),
                yaw: 0.0,
            }),
        ]);
        assert!(bad.is_err());
        // time shift: the second segment starts where the first ended
        let seq = Sequence::new(vec![
            Box::new(MinJerk::new(Vec3::zeros(), Vec3::new(1.0, 0.0, 0.0), 2.0, 0.0).unwrap()),
            Box::new(
                MinJerk::new(Vec3::new(1.0, 0.0, 0.0), Vec3::new(1.0, 5.0, 0.0), 3.0, 0.0).unwrap(),
            ),
        ])
        .unwrap();
        assert!((seq.sample(3.5).p - Vec3::new(1.0, 2.5, 0.0)).norm() < 1e-12);
        assert_eq!(seq.sample(99.0).p, Vec3::new(1.0, 5.0, 0.0));
        assert_eq!(seq.duration(), Some(5.0));
        assert!(Waypoints::new(&pts[..1], &[], 0.0).is_err());
        assert!(Waypoints::new(&pts, &[1.0], 0.0).is_err());
        assert!(MinJerk::new(Vec3::zeros(), Vec3::zeros(), 0.0, 0.0).is_err());
    }
}
