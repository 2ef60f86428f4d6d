//! Estimator tuning from a subject's own recorded evaluations (the future
//! work of thesis 2.4).
//!
//! The same covariances behave differently across subjects (Figure 2.4), so
//! the measurement noise `P_w` (through `measurement_cv`) and the process
//! noise `P_v` (through `drift_cv_per_min`) are fitted to recorded
//! evaluations by maximising the one-step predictive log-likelihood of the
//! filter,
//!
//! `ell(theta) = sum_e sum_t log N(z_t; ẑ_{t|t-1}, P_y(t|t-1))`,
//!
//! the prediction-error decomposition of the marginal likelihood of the
//! state-space model: a `P_w` that is too small is penalised by large
//! normalised residuals, one that is too large by a large `log det P_y`,
//! which is the balance between smoothness and convergence the thesis asks
//! for. The other settings (priors, sigma points) are kept from the base
//! configuration.
//!
//! The drift is weakly identified by a few 3-minute evaluations: on ten of
//! them the likelihood is nearly flat between `1e-4` and `0.03` per
//! sqrt(min), and the plain maximum lands anywhere in that range (on eight
//! seeded synthetic subjects without drift: `1e-4` to `0.027`, and the
//! subjects tuned to the large values covered the truth 96-98 % of the time
//! at 3-5 min instead of 90 %). So by default the fit is penalised by a
//! Gaussian prior on `ln drift_cv_per_min` with sd 1 centred on the base
//! configuration's drift (a maximum a posteriori fit; `drift_prior_log_sd:
//! None` gives plain maximum likelihood): the drift leaves the default only
//! when the data pay for it. Over those eight subjects (tuned on 10
//! conditions, evaluated on 100 each) the 90 % interval covered 92.6 / 91.4
//! / 91.9 / 90.8 % at 1 / 2 / 3 / 5 min with the prior and 92.6 / 92.0 /
//! 93.0 / 92.4 % without; `measurement_cv` is recovered to within 3 % of
//! the true noise either way (`cargo run --release --example
//! estimator_accuracy -p hilbo-core`). [`TuneResult::log_likelihood`] is
//! the plain likelihood at the fit.
//!
//! The two parameters are searched on a log grid inside the configured
//! ranges, then on finer grids around the best point (`rounds` times,
//! shrinking the box to one grid step either side). Each likelihood is a
//! run of the filter over all recordings, so a search of `3 x 9 x 9`
//! evaluations over ten 3-minute recordings takes milliseconds. A
//! configuration under which a filter fails scores minus infinity.
//!
//! The live runner calls [`tune`] after the exploration phase with the
//! completed evaluations; the CLI exposes it as `hilbo estimate --tune`.

use serde::{Deserialize, Serialize};

use super::{Estimator, EstimatorError, MetabolicUkf, MetabolicUkfConfig};
use crate::Estimate;

/// One recorded evaluation: `(t, power)` pairs with `t` in seconds since the
/// parameter change, and the previous setting's cost if known.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recording {
    /// `(time_s, power)` in time order.
    pub samples: Vec<(f64, f64)>,
    /// The previous setting's estimate (passed to
    /// [`Estimator::reset_from`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub previous: Option<Estimate>,
}

/// Search ranges and effort (unchecked; [`tune`] checks them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct TuneConfig {
    /// Range of `measurement_cv`.
    pub measurement_cv_range: (f64, f64),
    /// Range of `drift_cv_per_min`.
    pub drift_range: (f64, f64),
    /// Grid points per axis and round (>= 3).
    pub grid_points: usize,
    /// Refinement rounds after the first grid (<= 10).
    pub rounds: usize,
    /// Recordings with fewer measurements are skipped (>= 2).
    pub min_samples: usize,
    /// Standard deviation of a Gaussian prior on `ln drift_cv_per_min`
    /// centred on the base configuration's drift (a penalised, maximum a
    /// posteriori fit); `None`, or a base drift of zero: plain maximum
    /// likelihood.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drift_prior_log_sd: Option<f64>,
}

impl Default for TuneConfig {
    fn default() -> Self {
        Self {
            measurement_cv_range: (0.02, 0.8),
            drift_range: (1e-4, 0.3),
            grid_points: 9,
            rounds: 3,
            min_samples: 5,
            drift_prior_log_sd: Some(1.0),
        }
    }
}

/// The outcome of [`tune`].
#[derive(Debug, Clone, PartialEq)]
pub struct TuneResult {
    /// The base configuration with the fitted noise.
    pub config: MetabolicUkfConfig,
    /// The predictive log-likelihood at the fitted noise.
    pub log_likelihood: f64,
    /// The predictive log-likelihood of the base configuration.
    pub base_log_likelihood: f64,
    /// Recordings used.
    pub recordings: usize,
    /// Measurements used.
    pub measurements: usize,
}

/// The one-step predictive log-likelihood of `config` over `recordings`.
///
/// # Errors
/// [`EstimatorError::InvalidConfig`] for a bad configuration; a filter
/// failure on the data (bad input, numerical breakdown) is returned as is.
pub fn predictive_log_likelihood(
    config: &MetabolicUkfConfig,
    recordings: &[Recording],
) -> Result<f64, EstimatorError> {
    let mut ukf = MetabolicUkf::new(*config)?;
    let mut total = 0.0;
    for rec in recordings {
        match rec.previous {
            Some(p) => ukf.reset_from(p),
            None => ukf.reset(),
        }
        for &(t, z) in &rec.samples {
            total += ukf.update_with_likelihood(t, z)?.1;
        }
    }
    Ok(total)
}

fn check_range(field: &'static str, (lo, hi): (f64, f64)) -> Result<(), EstimatorError> {
    if !(lo > 0.0 && lo.is_finite()) {
        return Err(EstimatorError::InvalidConfig {
            field,
            value: lo,
            allowed: "a range 0 < lo < hi <= 5",
        });
    }
    if !(hi > lo && hi <= 5.0) {
        return Err(EstimatorError::InvalidConfig {
            field,
            value: hi,
            allowed: "a range 0 < lo < hi <= 5",
        });
    }
    Ok(())
}

/// Fit `measurement_cv` and `drift_cv_per_min` of `base` to `recordings`.
///
/// # Errors
/// [`EstimatorError::InvalidConfig`] for bad ranges or a bad base
/// configuration; [`EstimatorError::NoRecordings`] when no recording has
/// `min_samples` measurements.
pub fn tune(
    base: &MetabolicUkfConfig,
    recordings: &[Recording],
    options: &TuneConfig,
) -> Result<TuneResult, EstimatorError> {
    check_range("measurement_cv_range", options.measurement_cv_range)?;
    check_range("drift_range", options.drift_range)?;
    if options.grid_points < 3 || options.grid_points > 101 {
        return Err(EstimatorError::InvalidConfig {
            field: "grid_points",
            value: options.grid_points as f64,
            allowed: "in 3..=101",
        });
    }
    if options.rounds > 10 {
        return Err(EstimatorError::InvalidConfig {
            field: "rounds",
            value: options.rounds as f64,
            allowed: "in 0..=10",
        });
    }
    MetabolicUkf::new(*base)?;
    if let Some(sd) = options.drift_prior_log_sd {
        if !(sd > 0.0 && sd <= 10.0) {
            return Err(EstimatorError::InvalidConfig {
                field: "drift_prior_log_sd",
                value: sd,
                allowed: "in (0, 10]",
            });
        }
    }
    let min = options.min_samples.max(2);
    let used: Vec<Recording> = recordings
        .iter()
        .filter(|r| r.samples.len() >= min)
        .cloned()
        .collect();
    if used.is_empty() {
        return Err(EstimatorError::NoRecordings { need: min });
    }
    let measurements = used.iter().map(|r| r.samples.len()).sum();
    let score = |cv: f64, drift: f64| -> f64 {
        let cfg = MetabolicUkfConfig {
            measurement_cv: cv,
            drift_cv_per_min: drift,
            ..*base
        };
        let prior = match options.drift_prior_log_sd {
            Some(sd) if base.drift_cv_per_min > 0.0 => {
                let u = (drift / base.drift_cv_per_min).ln() / sd;
                -0.5 * u * u
            }
            _ => 0.0,
        };
        predictive_log_likelihood(&cfg, &used).map_or(f64::NEG_INFINITY, |ll| ll + prior)
    };
    let base_ll = predictive_log_likelihood(base, &used).unwrap_or(f64::NEG_INFINITY);

    let (mut a_lo, mut a_hi) = (
        options.measurement_cv_range.0.ln(),
        options.measurement_cv_range.1.ln(),
    );
    let (mut b_lo, mut b_hi) = (options.drift_range.0.ln(), options.drift_range.1.ln());
    let g = options.grid_points;
    let mut best = (f64::NEG_INFINITY, a_lo, b_lo);
    for _ in 0..=options.rounds {
        let da = (a_hi - a_lo) / (g - 1) as f64;
        let db = (b_hi - b_lo) / (g - 1) as f64;
        for i in 0..g {
            for j in 0..g {
                let (la, lb) = (a_lo + i as f64 * da, b_lo + j as f64 * db);
                let s = score(la.exp(), lb.exp());
                if s > best.0 {
                    best = (s, la, lb);
                }
            }
        }
        let (ra, rb) = (
            options.measurement_cv_range.0.ln()..=options.measurement_cv_range.1.ln(),
            options.drift_range.0.ln()..=options.drift_range.1.ln(),
        );
        a_lo = (best.1 - da).max(*ra.start());
        a_hi = (best.1 + da).min(*ra.end());
        b_lo = (best.2 - db).max(*rb.start());
        b_hi = (best.2 + db).min(*rb.end());
    }
    if !best.0.is_finite() {
        return Err(EstimatorError::Diverged);
    }
    let config = MetabolicUkfConfig {
        measurement_cv: best.1.exp(),
        drift_cv_per_min: best.2.exp(),
        ..*base
    };
    Ok(TuneResult {
        log_likelihood: predictive_log_likelihood(&config, &used)?,
        config,
        base_log_likelihood: base_ll,
        recordings: used.len(),
        measurements,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::{EnergyEquation, SyntheticConfig, synthetic_breaths};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn recordings(cv: f64, seed: u64) -> Vec<Recording> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let e = EnergyEquation::default();
        (0..10)
            .map(|i| {
                let start = 300.0 + 10.0 * i as f64;
                let cfg = SyntheticConfig {
                    start_cost: start,
                    cost: start * if i % 2 == 0 { 1.2 } else { 0.85 },
                    noise_cv: cv,
                    ..Default::default()
                };
                let b = synthetic_breaths(&cfg, &mut rng).unwrap();
                Recording {
                    samples: b
                        .iter()
                        .map(|b| (b.time_s, e.power(b.vo2_ml_min, b.vco2_ml_min)))
                        .collect(),
                    previous: Some(Estimate::new(start, (0.02 * start).powi(2)).unwrap()),
                }
            })
            .collect()
    }

    #[test]
    fn recovers_the_measurement_noise() {
        for &cv in &[0.05, 0.15, 0.3] {
            let base = MetabolicUkfConfig {
                measurement_cv: 0.5,
                ..Default::default()
            };
            let r = tune(&base, &recordings(cv, 11), &TuneConfig::default()).unwrap();
            let got = r.config.measurement_cv;
            assert!((got / cv - 1.0).abs() < 0.2, "true cv {cv}, tuned {got}");
            // drift-free data: the drift prior keeps the fit within a
            // factor e of the base drift
            let drift = r.config.drift_cv_per_min / base.drift_cv_per_min;
            assert!(drift.ln().abs() < 1.0, "drift ratio {drift}");
            assert!(r.log_likelihood >= r.base_log_likelihood);
            assert_eq!(r.recordings, 10);
        }
    }

    #[test]
    fn rejects_bad_options_and_empty_data() {
        let base = MetabolicUkfConfig::default();
        assert!(matches!(
            tune(&base, &[], &TuneConfig::default()),
            Err(EstimatorError::NoRecordings { .. })
        ));
        let bad = TuneConfig {
            measurement_cv_range: (0.5, 0.1),
            ..Default::default()
        };
        assert!(tune(&base, &recordings(0.1, 1), &bad).is_err());
        let bad_prior = TuneConfig {
            drift_prior_log_sd: Some(0.0),
            ..Default::default()
        };
        assert!(tune(&base, &recordings(0.1, 1), &bad_prior).is_err());
        let no_drift = MetabolicUkfConfig {
            drift_cv_per_min: 0.0,
            ..base
        };
        let ml = TuneConfig {
            drift_prior_log_sd: None,
            ..Default::default()
        };
        // A zero base drift cannot centre the prior: plain maximum likelihood.
        assert_eq!(
            tune(&no_drift, &recordings(0.1, 1), &TuneConfig::default()).unwrap(),
            tune(&no_drift, &recordings(0.1, 1), &ml).unwrap()
        );
    }
}
