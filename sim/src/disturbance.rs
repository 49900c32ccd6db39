//! External disturbance forces d(t) of the paper's model (42), in newtons, world ENU (z up).
//!
//! Every variant is a pure function of time (and, for gusts, of a seed), so a run is
//! reproducible and the same `d(t)` can be evaluated by the integrator at RK4 sub-points.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Number of sinusoidal components per axis in the seeded gust model.
const GUST_COMPONENTS: usize = 6;

/// A disturbance force model d(t) (N, ENU).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Disturbance {
    /// d = 0.
    #[default]
    None,
    /// Table 1 (Section IV.A):
    /// d = [2(sin t + sin 0.5t − cos 0.8t), 2(cos t + sin 0.5t − cos 0.8t), 2 sin 0.5t].
    Table1,
    /// Section IV.B (used for Table 2):
    /// d = [sin 4t − cos t, 2(cos 4t + sin 2t − cos t), sin 3t · cos 2t − cos t].
    Section4b,
    /// A constant force (e.g. steady wind), N.
    Constant {
        /// Force, N, ENU.
        force: [f64; 3],
    },
    /// Seeded random gusts: a sum of sinusoids with random frequencies in
    /// `[0.05, max_freq_hz]` Hz and random phases, scaled so that each axis has the given RMS
    /// amplitude, plus a constant mean. Deterministic for a given seed.
    Gusts {
        /// Seed of the random generator.
        seed: u64,
        /// RMS amplitude of the fluctuating part per axis, N.
        rms: f64,
        /// Highest component frequency, Hz.
        max_freq_hz: f64,
        /// Mean force, N, ENU.
        #[serde(default)]
        mean: [f64; 3],
    },
}

/// A command-line disturbance (`--disturbance gusts:1,0.5`) that did not parse; the message
/// quotes it and says what was expected.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum SpecError {
    /// One of the comma-separated numbers is not a number.
    #[error("bad number {number:?} in disturbance {spec:?}: {source}")]
    Number {
        /// The text that is not a number.
        number: String,
        /// The whole disturbance given.
        spec: String,
        /// Why it did not parse.
        source: std::num::ParseFloatError,
    },
    /// `constant:` without exactly three finite forces (the text after the colon).
    #[error("constant disturbance needs 3 finite numbers, got {0:?}")]
    Constant(String),
    /// `gusts:` without a whole seed and at most two more numbers (the text after the colon).
    #[error("gusts needs SEED[,RMS[,MAX_FREQ_HZ]], got {0:?}")]
    GustsShape(String),
    /// `gusts:` with a negative RMS or too low a frequency (the text after the colon).
    #[error("gusts: rms must be >= 0 and max_freq_hz > 0.05, got {0:?}")]
    GustsRange(String),
    /// None of the known forms.
    #[error(
        "unknown disturbance {0:?}: expected none, table1, section4b, constant:FX,FY,FZ or \
         gusts:SEED[,RMS[,HZ]]"
    )]
    Unknown(String),
}

/// A disturbance parameter out of range ([`Disturbance::validate`]); the message starts with
/// the field's name, so a caller can put the table's path in front.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DisturbanceError {
    /// A constant force component is not finite.
    #[error("force must be finite, got {0:?}")]
    Force([f64; 3]),
    /// The gusts' RMS is negative or not a number.
    #[error("rms must be >= 0 N, got {0}")]
    Rms(f64),
    /// The gusts' highest frequency is at or below the lowest component's.
    #[error("max_freq_hz must be > 0.05 Hz (the lowest gust component), got {0}")]
    MaxFreq(f64),
    /// A mean force component is not finite.
    #[error("mean must be finite, got {0:?}")]
    Mean([f64; 3]),
}

/// The comma-separated numbers `args` of the disturbance `spec`.
fn spec_numbers(spec: &str, args: &str) -> Result<Vec<f64>, SpecError> {
    args.split(',')
        .map(|x| {
            x.trim().parse::<f64>().map_err(|source| SpecError::Number {
                number: x.to_owned(),
                spec: spec.to_owned(),
                source,
            })
        })
        .collect()
}

impl Disturbance {
    /// A light wind for a realistic standalone simulator: a 1 N breeze from the north-west
    /// (0.8 N east, −0.5 N north: about 0.5 m/s² on the 2 kg airframe) with 0.5 N RMS gusts
    /// up to 0.5 Hz.
    pub fn light_wind() -> Self {
        Disturbance::Gusts {
            seed: 1,
            rms: 0.5,
            max_freq_hz: 0.5,
            mean: [0.8, -0.5, 0.0],
        }
    }

    /// Parses the short names used on command lines: `none`, `table1`, `section4b`,
    /// `constant:FX,FY,FZ`, `gusts:SEED[,RMS[,MAX_FREQ_HZ]]`.
    pub fn parse(s: &str) -> Result<Self, SpecError> {
        let (head, tail) = match s.split_once(':') {
            Some((h, t)) => (h, Some(t)),
            None => (s, None),
        };
        match (head, tail) {
            ("none", None) => Ok(Disturbance::None),
            ("table1", None) => Ok(Disturbance::Table1),
            ("section4b", None) => Ok(Disturbance::Section4b),
            ("constant", Some(t)) => Self::parse_constant(s, t),
            ("gusts", Some(t)) => Self::parse_gusts(s, t),
            _ => Err(SpecError::Unknown(s.to_owned())),
        }
    }

    /// `constant:FX,FY,FZ`, `args` being what follows the colon of `spec`.
    fn parse_constant(spec: &str, args: &str) -> Result<Self, SpecError> {
        let v = spec_numbers(spec, args)?;
        if v.len() != 3 || v.iter().any(|x| !x.is_finite()) {
            return Err(SpecError::Constant(args.to_owned()));
        }
        Ok(Disturbance::Constant {
            force: [v[0], v[1], v[2]],
        })
    }

    /// `gusts:SEED[,RMS[,MAX_FREQ_HZ]]` (RMS and the frequency default to 1), `args` being
    /// what follows the colon of `spec`.
    fn parse_gusts(spec: &str, args: &str) -> Result<Self, SpecError> {
        let v = spec_numbers(spec, args)?;
        if v.is_empty() || v.len() > 3 || v[0] < 0.0 || v[0].fract() != 0.0 {
            return Err(SpecError::GustsShape(args.to_owned()));
        }
        let rms = v.get(1).copied().unwrap_or(1.0);
        let max_freq_hz = v.get(2).copied().unwrap_or(1.0);
        if !(rms.is_finite() && rms >= 0.0 && max_freq_hz.is_finite() && max_freq_hz > 0.05) {
            return Err(SpecError::GustsRange(args.to_owned()));
        }
        Ok(Disturbance::Gusts {
            seed: v[0] as u64,
            rms,
            max_freq_hz,
            mean: [0.0; 3],
        })
    }

    /// Checks the parameters (finite forces; gusts: RMS >= 0, highest frequency above the
    /// lowest component's 0.05 Hz). Messages name the field.
    pub fn validate(&self) -> Result<(), DisturbanceError> {
        let finite = |a: &[f64; 3]| a.iter().all(|x| x.is_finite());
        match self {
            Disturbance::None | Disturbance::Table1 | Disturbance::Section4b => Ok(()),
            Disturbance::Constant { force } if !finite(force) => {
                Err(DisturbanceError::Force(*force))
            }
            Disturbance::Constant { .. } => Ok(()),
            Disturbance::Gusts {
                rms,
                max_freq_hz,
                mean,
                ..
            } => {
                if !(rms.is_finite() && *rms >= 0.0) {
                    return Err(DisturbanceError::Rms(*rms));
                }
                if !(max_freq_hz.is_finite() && *max_freq_hz > 0.05) {
                    return Err(DisturbanceError::MaxFreq(*max_freq_hz));
                }
                if !finite(mean) {
                    return Err(DisturbanceError::Mean(*mean));
                }
                Ok(())
            }
        }
    }

    /// Precomputes what the model needs (the gust components) so that [`DisturbanceModel::force`]
    /// does no allocation and no random draws.
    pub fn model(&self) -> DisturbanceModel {
        let mut gusts = [[(0.0, 0.0, 0.0); GUST_COMPONENTS]; 3];
        if let Disturbance::Gusts {
            seed,
            rms,
            max_freq_hz,
            ..
        } = *self
        {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            // Each component has amplitude a; the RMS of a sum of K sinusoids of amplitude a is
            // a·sqrt(K/2), so a = rms·sqrt(2/K).
            let a = rms * (2.0 / GUST_COMPONENTS as f64).sqrt();
            for axis in gusts.iter_mut() {
                for c in axis.iter_mut() {
                    let f = rng.gen_range(0.05..max_freq_hz);
                    let phase = rng.gen_range(0.0..std::f64::consts::TAU);
                    *c = (a, std::f64::consts::TAU * f, phase);
                }
            }
        }
        DisturbanceModel {
            kind: self.clone(),
            gusts,
        }
    }
}

/// A ready-to-evaluate disturbance (see [`Disturbance::model`]).
#[derive(Clone, Debug)]
pub struct DisturbanceModel {
    kind: Disturbance,
    /// (amplitude N, angular frequency rad/s, phase rad) per axis and component.
    gusts: [[(f64, f64, f64); GUST_COMPONENTS]; 3],
}

impl DisturbanceModel {
    /// The disturbance force d(t), N, ENU.
    pub fn force(&self, t: f64) -> Vector3<f64> {
        match &self.kind {
            Disturbance::None => Vector3::zeros(),
            Disturbance::Table1 => {
                // Each distinct angle evaluated once (3 trig calls instead of 5).
                let (s1, c1) = t.sin_cos();
                let s05 = (0.5 * t).sin();
                let common = s05 - (0.8 * t).cos();
                Vector3::new(2.0 * (s1 + common), 2.0 * (c1 + common), 2.0 * s05)
            }
            Disturbance::Section4b => {
                let (s4, c4) = (4.0 * t).sin_cos();
                let (s2, c2) = (2.0 * t).sin_cos();
                let c1 = t.cos();
                Vector3::new(s4 - c1, 2.0 * (c4 + s2 - c1), (3.0 * t).sin() * c2 - c1)
            }
            Disturbance::Constant { force } => Vector3::from(*force),
            Disturbance::Gusts { mean, .. } => {
                let mut d = Vector3::from(*mean);
                for (k, axis) in self.gusts.iter().enumerate() {
                    d[k] += axis
                        .iter()
                        .map(|&(a, w, ph)| a * (w * t + ph).sin())
                        .sum::<f64>();
                }
                d
            }
        }
    }

    /// The model this was built from.
    pub fn kind(&self) -> &Disturbance {
        &self.kind
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn table1_matches_the_paper_at_known_times() {
        let m = Disturbance::Table1.model();
        // t = 0: sin 0 = 0, cos 0 = 1 → d = [2(0 + 0 − 1), 2(1 + 0 − 1), 0] = [−2, 0, 0].
        assert!((m.force(0.0) - Vector3::new(-2.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn section4b_matches_the_paper_at_known_times() {
        let m = Disturbance::Section4b.model();
        // t = 0: [0 − 1, 2(1 + 0 − 1), 0 − 1] = [−1, 0, −1].
        assert!((m.force(0.0) - Vector3::new(-1.0, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn table1_and_section4b_match_the_printed_formulas_at_many_times() {
        let (a, b) = (Disturbance::Table1.model(), Disturbance::Section4b.model());
        for k in 0..2000 {
            let t = k as f64 * 0.0173;
            let da = Vector3::new(
                2.0 * (t.sin() + (0.5 * t).sin() - (0.8 * t).cos()),
                2.0 * (t.cos() + (0.5 * t).sin() - (0.8 * t).cos()),
                2.0 * (0.5 * t).sin(),
            );
            let db = Vector3::new(
                (4.0 * t).sin() - t.cos(),
                2.0 * ((4.0 * t).cos() + (2.0 * t).sin() - t.cos()),
                (3.0 * t).sin() * (2.0 * t).cos() - t.cos(),
            );
            assert!((a.force(t) - da).norm() < 1e-14, "table1 at t = {t}");
            assert!((b.force(t) - db).norm() < 1e-14, "section4b at t = {t}");
        }
    }

    #[test]
    fn gusts_are_deterministic_and_have_the_requested_rms() {
        let d = Disturbance::Gusts {
            seed: 7,
            rms: 1.5,
            max_freq_hz: 2.0,
            mean: [0.0; 3],
        };
        let (a, b) = (d.model(), d.model());
        let n = 200_000;
        let mut sq = 0.0;
        for i in 0..n {
            let t = i as f64 * 0.01;
            assert_eq!(a.force(t), b.force(t));
            sq += a.force(t).x.powi(2);
        }
        let rms = (sq / n as f64).sqrt();
        assert!((rms - 1.5).abs() < 0.15, "rms {rms}");
        let other = Disturbance::Gusts {
            seed: 8,
            rms: 1.5,
            max_freq_hz: 2.0,
            mean: [0.0; 3],
        };
        assert_ne!(a.force(1.0), other.model().force(1.0));
    }

    #[test]
    fn parse_accepts_the_documented_forms_and_rejects_the_rest() {
        assert_eq!(Disturbance::parse("table1").unwrap(), Disturbance::Table1);
        assert_eq!(
            Disturbance::parse("section4b").unwrap(),
            Disturbance::Section4b
        );
        assert_eq!(
            Disturbance::parse("constant:1,2,3").unwrap(),
            Disturbance::Constant {
                force: [1.0, 2.0, 3.0]
            }
        );
        assert!(matches!(
            Disturbance::parse("gusts:3,0.5"),
            Ok(Disturbance::Gusts { seed: 3, .. })
        ));
        for bad in [
            "wind",
            "constant:1,2",
            "constant:1,nan,3",
            "gusts:-1",
            "gusts:x",
            "table1:3",
        ] {
            assert!(Disturbance::parse(bad).is_err(), "{bad} should be rejected");
        }
    }

    #[test]
    fn parse_messages_quote_the_spec_and_say_what_was_expected() {
        for (bad, want) in [
            (
                "constant:1,x,3",
                "bad number \"x\" in disturbance \"constant:1,x,3\": invalid float literal",
            ),
            (
                "constant:1,2",
                "constant disturbance needs 3 finite numbers, got \"1,2\"",
            ),
            (
                "gusts:-1",
                "gusts needs SEED[,RMS[,MAX_FREQ_HZ]], got \"-1\"",
            ),
            (
                "gusts:1,0.5,0.01",
                "gusts: rms must be >= 0 and max_freq_hz > 0.05, got \"1,0.5,0.01\"",
            ),
            (
                "wind",
                "unknown disturbance \"wind\": expected none, table1, section4b, \
                 constant:FX,FY,FZ or gusts:SEED[,RMS[,HZ]]",
            ),
        ] {
            assert_eq!(Disturbance::parse(bad).unwrap_err().to_string(), want);
        }
    }
}
