//! Seeded synthetic breaths, drawn the same way by every generator: a mean
//! power trajectory `m_t` becomes breaths through [`BreathDraw::breath_at`].
//!
//! ```text
//! e_i, e'_i ~ N(0, 1), drawn in this order, one pair a breath
//! P_i     = m_{t_i} exp(s e_i - s^2 / 2),  s^2 = ln(1 + cv^2)     BreathNoise::LogNormal
//! P_i     = max(m_{t_i} (1 + cv e_i), 0.05 m_{t_i})                BreathNoise::Gaussian
//! RER_i   = clamp(rer + rer_sd e'_i, 0.7, rer_max)
//! (VO2_i, VCO2_i) = EnergyEquation::gases_for_power(P_i, RER_i)    so power(VO2_i, VCO2_i) = P_i
//! ```
//!
//! The breath times are each generator's own.
//!
//! **Two noise laws.** [`synthetic_breaths`] (one condition: a first-order
//! response to a step in cost, for the estimators' tests, the tuning and
//! `examples/estimator_accuracy.rs`) uses the log-normal law: always
//! positive, mean exactly 1 and coefficient of variation `cv`, so an
//! estimator's error is measured against the true steady state. The
//! virtual subject's breath stream (`hilbo_sim::breaths::VirtualBreaths`,
//! the breaths of `hilbo run` on the virtual subject and of `hilbo study`)
//! uses the Gaussian law `1 + cv e` held above 5 % of `m`, with the RER
//! clamped at 1.0 rather than 1.1. Both stay as they were written: changing
//! either law would change every number computed with it (the published
//! study results, the estimator and tuning tests).
//!
//! The breath times of [`synthetic_breaths`] are
//! `t_i = t_{i-1} + U(interval_lo, interval_hi)` (the first at `t = 0`, the
//! parameter change, the interval drawn after the breath's noise and RER);
//! `m_t` is eq 2.1 with `tau0` defaulting to `tau`. Every draw comes from
//! the caller's RNG: the same seed gives the same breaths.
//!
//! [`BreathStream`] is the other kind of synthetic breaths: an unbounded
//! stream from a simulated person whose cost follows the device's setting,
//! the breath source of a live session on a virtual subject. The core only
//! defines it; the virtual subject that implements it lives in `hilbo-sim`
//! (drawing each breath with [`BreathDraw::breath_at`] and
//! [`BreathNoise::Gaussian`]) and the front end hands it to the session
//! runner.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use super::model::two_time_constant;
use super::{Breath, EnergyEquation, EstimatorError};

/// A seeded, unbounded stream of breaths from a simulated person walking
/// with the device: what a metabolic cart would report. The session runner
/// tells it every setting the device accepted, at its session time, and
/// draws its breaths in session time; replaying the same settings at the
/// same times must give the same breaths, bit for bit (a resumed session
/// meets the same person).
pub trait BreathStream: Send {
    /// The device holds `setting` (`None`: zero assistance) from session
    /// time `time_s` on.
    fn set_setting(&mut self, time_s: f64, setting: Option<&[f64]>);
    /// Session time of the next breath (s).
    fn peek_time(&self) -> f64;
    /// Produce the next breath (its time in session seconds).
    fn next_breath(&mut self) -> Breath;
}

/// The law of a synthetic breath's power around its mean power `m`, given
/// the breath's standard-normal draw `e` (see the module doc for which
/// generator uses which, and why there are two).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BreathNoise {
    /// `P = m exp(s e - s^2 / 2)`, `s^2 = ln(1 + cv^2)`: multiplicative
    /// log-normal noise with mean 1 and coefficient of variation `cv`,
    /// always positive ([`synthetic_breaths`]).
    LogNormal {
        /// The coefficient of variation.
        cv: f64,
    },
    /// `P = max(m (1 + cv e), 0.05 m)`: Gaussian noise of sd `cv m`, held
    /// above 5 % of `m` (the virtual subject's breaths).
    Gaussian {
        /// The coefficient of variation.
        cv: f64,
    },
}

impl BreathNoise {
    /// The power of a breath of mean power `m` whose noise draw is `e`.
    pub fn power(&self, m: f64, e: f64) -> f64 {
        match *self {
            BreathNoise::LogNormal { cv } => {
                let s2 = (1.0 + cv * cv).ln();
                let s = s2.sqrt();
                m * (s * e - 0.5 * s2).exp()
            }
            BreathNoise::Gaussian { cv } => (m * (1.0 + cv * e)).max(0.05 * m),
        }
    }
}

/// How a synthetic breath is drawn from its mean power: the noise law, the
/// RER's law and the energy equation its gases satisfy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BreathDraw {
    /// The noise of the breath's power.
    pub noise: BreathNoise,
    /// Mean respiratory exchange ratio.
    pub rer: f64,
    /// Breath-to-breath sd of the RER.
    pub rer_sd: f64,
    /// Upper clamp of the RER (the lower is 0.7).
    pub rer_max: f64,
    /// The energy equation the gases must satisfy.
    pub energy: EnergyEquation,
}

impl BreathDraw {
    /// The breath at `time_s` of mean power `m`: draws the noise `e` then
    /// the RER's `e'` from `rng` (two standard normals, in this order, and
    /// nothing else), and inverts the energy equation for VO2 and VCO2.
    pub fn breath_at<R: Rng + ?Sized>(&self, time_s: f64, m: f64, rng: &mut R) -> Breath {
        let e: f64 = StandardNormal.sample(rng);
        let power = self.noise.power(m, e);
        let er: f64 = StandardNormal.sample(rng);
        let rer = (self.rer + self.rer_sd * er).clamp(0.7, self.rer_max);
        let (vo2, vco2) = self.energy.gases_for_power(power, rer);
        Breath::new(time_s, vo2, vco2)
    }
}

/// What to generate (unchecked; [`synthetic_breaths`] checks it).
#[derive(Debug, Clone, PartialEq)]
pub struct SyntheticConfig {
    /// Cost before the change, `c0` (W, or W/kg with a body mass).
    pub start_cost: f64,
    /// Steady-state cost after the change, `c`.
    pub cost: f64,
    /// Time constant `tau` of the rise (s).
    pub tau_s: f64,
    /// Time constant `tau0` of the decay of `c0` (s); `None`: `tau`.
    pub tau0_s: Option<f64>,
    /// Length of the condition (s).
    pub duration_s: f64,
    /// Breath interval range (s).
    pub interval_s: (f64, f64),
    /// Multiplicative per-breath noise (coefficient of variation).
    pub noise_cv: f64,
    /// Mean respiratory exchange ratio.
    pub rer: f64,
    /// Breath-to-breath sd of the RER.
    pub rer_sd: f64,
    /// The energy equation the gases must satisfy.
    pub energy: EnergyEquation,
    /// Time added to every breath (s).
    pub time_offset_s: f64,
    /// Marker set on the first breath.
    pub marker: Option<String>,
}

impl Default for SyntheticConfig {
    fn default() -> Self {
        Self {
            start_cost: 300.0,
            cost: 350.0,
            tau_s: 42.0,
            tau0_s: None,
            duration_s: 180.0,
            interval_s: (2.0, 3.0),
            noise_cv: 0.15,
            rer: 0.85,
            rer_sd: 0.02,
            energy: EnergyEquation::default(),
            time_offset_s: 0.0,
            marker: None,
        }
    }
}

fn bad(field: &'static str, value: f64, allowed: &'static str) -> EstimatorError {
    EstimatorError::InvalidConfig {
        field,
        value,
        allowed,
    }
}

/// Generate the breaths of one condition.
///
/// # Errors
/// [`EstimatorError::InvalidConfig`] for non-positive costs or time
/// constants, an empty or non-positive interval range, a negative noise or
/// an RER outside 0.5-1.5.
///
/// ```
/// # use hilbo_core::estimate::{synthetic_breaths, SyntheticConfig};
/// # use rand::SeedableRng;
/// let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
/// let breaths = synthetic_breaths(&SyntheticConfig::default(), &mut rng)?;
/// assert!(breaths.len() > 50);
/// # Ok::<(), hilbo_core::estimate::EstimatorError>(())
/// ```
pub fn synthetic_breaths<R: Rng + ?Sized>(
    config: &SyntheticConfig,
    rng: &mut R,
) -> Result<Vec<Breath>, EstimatorError> {
    let c = config;
    let positive = |field, v: f64| {
        if v > 0.0 && v.is_finite() {
            Ok(())
        } else {
            Err(bad(field, v, "finite and > 0"))
        }
    };
    positive("start_cost", c.start_cost)?;
    positive("cost", c.cost)?;
    positive("tau_s", c.tau_s)?;
    positive("duration_s", c.duration_s)?;
    let tau0 = c.tau0_s.unwrap_or(c.tau_s);
    positive("tau0_s", tau0)?;
    let (lo, hi) = c.interval_s;
    positive("interval_s (lower)", lo)?;
    if !(hi >= lo && hi.is_finite()) {
        return Err(bad("interval_s (upper)", hi, "finite and >= the lower"));
    }
    if !(c.noise_cv >= 0.0 && c.noise_cv <= 2.0) {
        return Err(bad("noise_cv", c.noise_cv, "in [0, 2]"));
    }
    if !(c.rer >= 0.5 && c.rer <= 1.5) {
        return Err(bad("rer", c.rer, "in [0.5, 1.5]"));
    }
    if !(c.rer_sd >= 0.0 && c.rer_sd <= 0.5) {
        return Err(bad("rer_sd", c.rer_sd, "in [0, 0.5]"));
    }
    if !c.time_offset_s.is_finite() {
        return Err(bad("time_offset_s", c.time_offset_s, "finite"));
    }
    let draw = BreathDraw {
        noise: BreathNoise::LogNormal { cv: c.noise_cv },
        rer: c.rer,
        rer_sd: c.rer_sd,
        rer_max: 1.1,
        energy: c.energy,
    };
    let mut out = Vec::with_capacity((c.duration_s / lo) as usize + 2);
    let mut t = 0.0;
    while t <= c.duration_s {
        let m = two_time_constant(t, c.start_cost, c.cost, tau0, c.tau_s);
        let mut b = draw.breath_at(t + c.time_offset_s, m, rng);
        if out.is_empty() {
            b.marker = c.marker.clone();
        }
        out.push(b);
        t += if hi > lo {
            rng.random_range(lo..hi)
        } else {
            lo
        };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// `(time, power, VO2, VCO2)` of a breath: its time exactly, the rest to
    /// a relative 1e-12 (a change of a draw or of the noise law moves them by
    /// far more; `exp` and `ln` may differ in the last bit between
    /// platforms).
    fn assert_breaths(got: &[Breath], want: &[[f64; 4]]) {
        let e = EnergyEquation::default();
        let rows: Vec<[f64; 4]> = got
            .iter()
            .map(|b| {
                let p = e.power(b.vo2_ml_min, b.vco2_ml_min);
                [b.time_s, p, b.vo2_ml_min, b.vco2_ml_min]
            })
            .collect();
        assert_eq!(rows.len(), want.len());
        for (row, w) in rows.iter().zip(want) {
            assert_eq!(row[0], w[0], "time {row:?} {w:?}");
            for (a, b) in row[1..].iter().zip(&w[1..]) {
                assert!((a - b).abs() <= 1e-12 * b.abs(), "{row:?} {w:?}");
            }
        }
    }

    /// The first breaths of seed 11 with the default config, as the
    /// generator has always drawn them (log-normal noise, then the RER,
    /// then the interval).
    #[test]
    fn the_first_breaths_of_a_seed_are_pinned() {
        let b = synthetic_breaths(
            &SyntheticConfig::default(),
            &mut ChaCha8Rng::seed_from_u64(11),
        )
        .unwrap();
        assert_breaths(&b[..4], &PINNED);
    }

    const PINNED: [[f64; 4]; 4] = [
        [0.0, 266.2579921246195, 787.7248509330823, 646.3417957886176],
        [
            2.3953416120554225,
            305.99155664553996,
            900.4515108463067,
            760.5337802440425,
        ],
        [
            5.264266162761976,
            237.0713978519173,
            697.7755933558735,
            588.7282778879504,
        ],
        [
            8.245352168807965,
            244.61062724640757,
            720.8982215464898,
            604.0233085462647,
        ],
    ];

    #[test]
    fn seeded_and_consistent_with_the_energy_equation() {
        let cfg = SyntheticConfig::default();
        let a = synthetic_breaths(&cfg, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        let b = synthetic_breaths(&cfg, &mut ChaCha8Rng::seed_from_u64(1)).unwrap();
        assert_eq!(a, b);
        for w in a.windows(2) {
            let dt = w[1].time_s - w[0].time_s;
            assert!((2.0..3.0).contains(&dt));
        }
        for br in &a {
            assert!((0.7..=1.1).contains(&br.rer()));
        }
        // Late breaths average to the steady state (the noise has mean 1)
        // with the configured coefficient of variation.
        let e = EnergyEquation::default();
        let long = SyntheticConfig {
            duration_s: 3000.0,
            ..cfg.clone()
        };
        let many = synthetic_breaths(&long, &mut ChaCha8Rng::seed_from_u64(2)).unwrap();
        let ps: Vec<f64> = many
            .iter()
            .filter(|b| b.time_s > 400.0)
            .map(|b| e.power(b.vo2_ml_min, b.vco2_ml_min))
            .collect();
        let n = ps.len() as f64;
        let mean = ps.iter().sum::<f64>() / n;
        let sd = (ps.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt();
        assert!(
            (mean - 350.0).abs() < 3.0 * 0.15 * 350.0 / n.sqrt() + 1.0,
            "{mean}"
        );
        assert!((sd / 350.0 - 0.15).abs() < 0.02, "{sd}");
        assert!(
            synthetic_breaths(
                &SyntheticConfig {
                    cost: 0.0,
                    ..Default::default()
                },
                &mut ChaCha8Rng::seed_from_u64(0)
            )
            .is_err()
        );
    }
}
