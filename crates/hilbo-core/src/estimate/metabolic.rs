//! The metabolic unscented Kalman filter (thesis eq 2.1, 2.5, Table 2.1).
//!
//! # Model
//!
//! The parameters of eq 2.1 are constants of the evaluation (eq 2.5): the
//! state follows `x(t+1) = x(t) + v`, and a breath measures
//! `z = m_t(x) + w`, `m_t = c (1 - e^{-t/tau}) + c0 e^{-t/tau0}`.
//!
//! **Positivity.** The state is `x = [c0, c, ln tau0, ln tau]`: the time
//! constants are estimated on the log scale, so every sigma point has
//! positive time constants and the Gaussian on `ln tau` is a log-normal on
//! `tau` (time constants are scale parameters; their uncertainty is
//! multiplicative). The costs are kept on their natural scale: their prior
//! standard deviation is at most a third of their level, so sigma points stay
//! far from zero, and the output `N(mu_t, sigma_t^2)` for `c` is then read
//! directly from the state (`mu_t = x[1]`, `sigma_t^2 = P[1][1]`) without a
//! change of variables.
//!
//! # Scale: the reference level `L`
//!
//! Covariances are set relative to a reference level `L` (W), so one default
//! suits a 60 kg walker and a 100 kg runner. `L` is the previous setting's
//! cost when the evaluation starts with [`Estimator::reset_from`], else the
//! configured `level_w`, else the first measurement of the evaluation.
//!
//! # Defaults and why (Table 2.1, Figure 2.2)
//!
//! | covariance | default | reason |
//! |---|---|---|
//! | `P_x[c0]` | `(0.15 L)^2`, or the previous estimate's variance (floor `(0.02 L)^2`) | `c0` is the cost just before the change: known well after a completed evaluation; when `L` is a single breath it carries that breath's noise (~15 %) |
//! | `P_x[c]` | `(0.30 L)^2` | settings differ by 10-30 % of the cost (thesis 3.5); a wider prior makes early breaths move the estimate too much (Table 2.1, row `P_x`) |
//! | `P_x[ln tau0]`, `P_x[ln tau]` | mean `ln 42 s`, sd `0.25`, correlation `0.995` | 42 s is the time constant of Selinger & Donelan (2014); sd 0.25 puts 95 % of the prior between 26 and 69 s. The decay of the old cost and the rise of the new one are treated as symmetric (a linear first-order system has `tau0 = tau`; on- and off-kinetics of moderate exercise are close, Özyener et al. 2001): the prior sd of `ln(tau0 / tau)` is `0.25 sqrt(2 (1 - 0.995)) = 0.025`. One to three minutes of noisy breaths cannot separate the two time constants, so a looser coupling only widens the interval of `c` (see *Calibration*); uncorrelated time constants with sd 0.5 doubled the error at one minute |
//! | `P_w` | `(0.15 m_t)^2` | breath-by-breath noise of a metabolic cart is of the order of 10-20 % of the signal; the noise is multiplicative, so the variance follows the level: `R_t = (cv m̂_t)^2` with `m̂_t` the predicted measurement (floored at `0.05 L`), a heteroscedastic measurement model. Figure 2.2: a `P_w` ten times too small makes the estimate volatile, ten times too large makes it slow, so the default aims at the noise itself and [`tune`](super::tune::tune) refines it per subject |
//! | `P_v[c]` | `(0.003 L)^2` per minute | the model's error and slow drifts such as fatigue (Table 2.1, row `P_v`): a 0.3 %/sqrt(min) random walk, 0.5 % of the cost over three minutes, keeps a lower bound on the weight of late breaths without inflating the interval of a drift-free evaluation (at 1 %/sqrt(min) the 90 % interval covered 95 % at 3-5 min, see below); `P_v` is zero for `c0` and the time constants, which are constants of the evaluation; [`tune`](super::tune::tune) fits it per subject |
//!
//! The process noise is scaled by the time since the last breath, so irregular
//! breath intervals are handled consistently. Sigma points default to
//! `alpha = 1, beta = 2, kappa = 0` (no negative weights).
//!
//! # Calibration
//!
//! A Bayesian interval is calibrated when the truth is drawn from the prior
//! it assumes; it is conservative when the prior is wider than the
//! population of conditions. On seeded synthetic conditions (500 per row,
//! a previous cost `b ~ U(250, 450)` W known to 2 %, steps of `±U(10, 30) %`,
//! `tau0 = tau ~ U(30, 60)` s, breaths every 2-3 s, per-condition noise
//! `U(10, 20) %` with `measurement_cv` set to it), the coverage of the 90 %
//! interval `mean ± 1.645 sd` at 1 / 2 / 3 / 5 minutes and the mean of
//! `(mean - c)^2 / variance` (1 when the variance is right) at 2 minutes;
//! with 500 conditions the binomial sd of a coverage is 1.3 points:
//!
//! | setting (the rest at the defaults) | coverage 1 / 2 / 3 / 5 min | `(mean - c)^2 / var` at 2 min |
//! |---|---|---|
//! | correlation 0.98, drift 0.01 (the former defaults) | 92.8 / 92.4 / 93.6 / 94.0 % | 0.79 |
//! | correlation 0.98, drift 0 | 92.8 / 92.2 / 92.2 / 89.0 % | 0.80 |
//! | correlation 0.98, drift 0, sigma points `alpha` 0.1-1, `beta` 0 or 2, `kappa` -1 to 1, or the augmented form | within 0.6 points of the row above | 0.80-0.81 |
//! | correlation 0.999, drift 0 | 90.0 / 90.4 / 89.2 / 88.0 % | 0.96 |
//! | correlation 0.98, drift 0, `log_tau_sd` 0.2 | 91.8 / 90.8 / 89.8 / 87.8 % | 0.91 |
//! | correlation 0.995, drift 0.003 (the defaults) | 90.6 / 91.2 / 89.8 / 88.8 % | 0.92 |
//! | correlation 0.98, drift 0, `cost_rel_sd` 0.2 | 90.8 / 91.8 / 91.0 / 88.0 % | 0.85 |
//!
//! So the 20-25 % excess variance came from the prior of the time
//! constants, wider than the population (chiefly the loose coupling of
//! `tau0` and `tau`), and, after two minutes, from the drift random walk of a
//! drift-free truth; neither the sigma-point spread, the filter form nor the
//! measurement model changed it. Drawing the truth from the prior itself
//! (`c ~ N(L, (0.3 L)^2)`, time constants from their prior, drift-free)
//! gives 88.8 % at 2 min (mean normalised squared error 1.2): the unscented
//! approximation itself is, if anything, slightly overconfident, so a
//! tighter prior than the defaults would undercover. With `tau = 42 s` for
//! every condition the prior is wider than that (degenerate) population and
//! the interval stays conservative (93 % at 2 min); with on/off asymmetry
//! (`tau0 / tau ~ U(0.8, 1.25)`, log-uniform) every coupling strong enough
//! to help at 1-2 min undercovers (70 % at 2 min with correlation 0.98):
//! lower `log_tau_correlation` for data known to be asymmetric.
//! `cargo run --release --example estimator_accuracy -p hilbo-core` prints
//! the defaults and the former defaults on another seeded set (90.0 / 93.2
//! / 94.2 / 90.6 % against 91.8 / 94.8 / 94.8 / 94.8 %), and the test
//! `converges_and_covers_the_truth_across_seeded_conditions` asserts
//! 85-95 % at 1, 2 and 3 minutes.
//!
//! # References
//! - C. Liu (2018), thesis, eq 2.1, 2.5, Table 2.1, Figures 2.2-2.4.
//! - H. B. Özyener, H. B. Rossiter, S. A. Ward, B. J. Whipp (2001), *J. Physiol.* 533, 891-902.
//! - J. C. Selinger, J. M. Donelan (2014), *J. Appl. Physiol.* 117, 1406-1415.

use serde::{Deserialize, Serialize};

use super::model::two_time_constant;
use super::ukf::{AugmentedUkf, MerweScaledSigmaPoints, UnscentedKalmanFilter};
use super::{Estimator, EstimatorError, check_input};
use crate::Estimate;

/// Which unscented filter form runs the metabolic model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum UkfForm {
    /// Additive noise (the default; fewer sigma points).
    #[default]
    Additive,
    /// The augmented state of Appendix B.
    Augmented,
}

/// Configuration of the metabolic UKF (unchecked; [`MetabolicUkf::new`]
/// checks it). Relative quantities are fractions of the reference level `L`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MetabolicUkfConfig {
    /// Reference level `L` in W (or W/kg); `None`: the first measurement.
    pub level_w: Option<f64>,
    /// Prior sd of `c0` relative to `L` when no previous estimate is given.
    pub start_rel_sd: f64,
    /// Lower bound of the prior sd of `c0` (relative to `L`) when it comes
    /// from a previous estimate.
    pub start_floor_rel_sd: f64,
    /// Prior sd of `c` relative to `L`.
    pub cost_rel_sd: f64,
    /// Prior median of `tau` (s).
    pub tau_s: f64,
    /// Prior median of `tau0` (s).
    pub tau0_s: f64,
    /// Prior sd of `ln tau`.
    pub log_tau_sd: f64,
    /// Prior sd of `ln tau0`.
    pub log_tau0_sd: f64,
    /// Prior correlation of `ln tau0` and `ln tau`, in (-1, 1).
    pub log_tau_correlation: f64,
    /// Measurement noise sd relative to the predicted measurement:
    /// `P_w = (measurement_cv m_t)^2`.
    pub measurement_cv: f64,
    /// Random-walk sd of `c` relative to `L` per sqrt(minute):
    /// `P_v[c] = (drift_cv_per_min L)^2 dt / 60 s`.
    pub drift_cv_per_min: f64,
    /// Sigma-point scaling.
    pub sigma_points: MerweScaledSigmaPoints,
    /// Filter form.
    pub form: UkfForm,
}

impl Default for MetabolicUkfConfig {
    fn default() -> Self {
        Self {
            level_w: None,
            start_rel_sd: 0.15,
            start_floor_rel_sd: 0.02,
            cost_rel_sd: 0.30,
            tau_s: 42.0,
            tau0_s: 42.0,
            log_tau_sd: 0.25,
            log_tau0_sd: 0.25,
            log_tau_correlation: 0.995,
            measurement_cv: 0.15,
            drift_cv_per_min: 0.003,
            sigma_points: MerweScaledSigmaPoints::default(),
            form: UkfForm::Additive,
        }
    }
}

impl MetabolicUkfConfig {
    fn check(&self) -> Result<(), EstimatorError> {
        let pos = |field: &'static str, v: f64, hi: f64, allowed: &'static str| {
            if v > 0.0 && v <= hi {
                Ok(())
            } else {
                Err(EstimatorError::InvalidConfig {
                    field,
                    value: v,
                    allowed,
                })
            }
        };
        if let Some(l) = self.level_w {
            pos("level_w", l, 1e6, "in (0, 1e6]")?;
        }
        pos("start_rel_sd", self.start_rel_sd, 2.0, "in (0, 2]")?;
        pos(
            "start_floor_rel_sd",
            self.start_floor_rel_sd,
            2.0,
            "in (0, 2]",
        )?;
        pos("cost_rel_sd", self.cost_rel_sd, 2.0, "in (0, 2]")?;
        pos("tau_s", self.tau_s, 3600.0, "in (0, 3600] s")?;
        pos("tau0_s", self.tau0_s, 3600.0, "in (0, 3600] s")?;
        pos("log_tau_sd", self.log_tau_sd, 5.0, "in (0, 5]")?;
        pos("log_tau0_sd", self.log_tau0_sd, 5.0, "in (0, 5]")?;
        pos("measurement_cv", self.measurement_cv, 5.0, "in (0, 5]")?;
        if !(self.log_tau_correlation > -1.0 && self.log_tau_correlation < 1.0) {
            return Err(EstimatorError::InvalidConfig {
                field: "log_tau_correlation",
                value: self.log_tau_correlation,
                allowed: "in (-1, 1)",
            });
        }
        if !(self.drift_cv_per_min >= 0.0 && self.drift_cv_per_min <= 5.0) {
            return Err(EstimatorError::InvalidConfig {
                field: "drift_cv_per_min",
                value: self.drift_cv_per_min,
                allowed: "in [0, 5]",
            });
        }
        self.sigma_points.weights(4)?;
        Ok(())
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Filter {
    Additive(UnscentedKalmanFilter<4>),
    Augmented(AugmentedUkf<4, 4>),
}

impl Filter {
    fn state(&self) -> (&[f64; 4], &[[f64; 4]; 4]) {
        match self {
            Filter::Additive(f) => (f.state(), f.covariance()),
            Filter::Augmented(f) => (f.state(), f.covariance()),
        }
    }
}

/// The metabolic UKF: after each breath, `N(mu_t, sigma_t^2)` for the
/// steady-state cost `c`.
#[derive(Debug, Clone, PartialEq)]
pub struct MetabolicUkf {
    config: MetabolicUkfConfig,
    start: Option<Estimate>,
    level: Option<f64>,
    filter: Option<Filter>,
    last_time: Option<f64>,
    measurements: usize,
    last_log_likelihood: Option<f64>,
}

fn response(x: &[f64; 4], t: f64) -> f64 {
    two_time_constant(t, x[0], x[1], x[2].exp(), x[3].exp())
}

impl MetabolicUkf {
    /// A filter with a checked configuration.
    ///
    /// # Errors
    /// [`EstimatorError::InvalidConfig`] naming the field out of range.
    pub fn new(config: MetabolicUkfConfig) -> Result<Self, EstimatorError> {
        config.check()?;
        let mut f = Self {
            config,
            start: None,
            level: None,
            filter: None,
            last_time: None,
            measurements: 0,
            last_log_likelihood: None,
        };
        f.reset();
        Ok(f)
    }

    /// The configuration.
    pub fn config(&self) -> &MetabolicUkfConfig {
        &self.config
    }

    /// The reference level `L` of this evaluation, once known.
    pub fn level(&self) -> Option<f64> {
        self.level
    }

    /// Measurements incorporated in this evaluation.
    pub fn measurements(&self) -> usize {
        self.measurements
    }

    /// The one-step predictive log-likelihood of the last measurement.
    pub fn last_log_likelihood(&self) -> Option<f64> {
        self.last_log_likelihood
    }

    /// The posterior means of `(c0, c, tau0, tau)` (time constants as the
    /// exponential of the mean log), once initialised.
    pub fn parameters(&self) -> Option<[f64; 4]> {
        self.filter.as_ref().map(|f| {
            let x = f.state().0;
            [x[0], x[1], x[2].exp(), x[3].exp()]
        })
    }

    /// The model's prediction `m_t` at the posterior mean.
    pub fn predict_response(&self, t_s: f64) -> Option<f64> {
        self.filter.as_ref().map(|f| response(f.state().0, t_s))
    }

    fn init(&mut self, level: f64) -> Result<(), EstimatorError> {
        let c = &self.config;
        let (c0, var0) = match self.start {
            Some(s) => (
                s.mean(),
                s.variance().max((c.start_floor_rel_sd * level).powi(2)),
            ),
            None => (level, (c.start_rel_sd * level).powi(2)),
        };
        let x0 = [c0, level, c.tau0_s.ln(), c.tau_s.ln()];
        let cross = c.log_tau_correlation * c.log_tau0_sd * c.log_tau_sd;
        let p0 = [
            [var0, 0.0, 0.0, 0.0],
            [0.0, (c.cost_rel_sd * level).powi(2), 0.0, 0.0],
            [0.0, 0.0, c.log_tau0_sd.powi(2), cross],
            [0.0, 0.0, cross, c.log_tau_sd.powi(2)],
        ];
        self.filter = Some(match c.form {
            UkfForm::Additive => {
                Filter::Additive(UnscentedKalmanFilter::new(x0, p0, c.sigma_points)?)
            }
            UkfForm::Augmented => Filter::Augmented(AugmentedUkf::new(x0, p0, c.sigma_points)?),
        });
        self.level = Some(level);
        Ok(())
    }

    /// Incorporate one measurement; returns the estimate of `c` and the
    /// one-step predictive log-likelihood of the measurement.
    ///
    /// # Errors
    /// As [`Estimator::update`]; the state is unchanged on error.
    pub fn update_with_likelihood(
        &mut self,
        time_s: f64,
        power: f64,
    ) -> Result<(Estimate, f64), EstimatorError> {
        check_input(time_s, power, self.last_time)?;
        if self.filter.is_none() {
            if power <= 0.0 {
                return Err(EstimatorError::InvalidConfig {
                    field: "level (the first measurement)",
                    value: power,
                    allowed: "> 0",
                });
            }
            let level = self.level.unwrap_or(power);
            self.init(level)?;
        }
        let level = self.level.unwrap_or(power);
        let dt = time_s - self.last_time.unwrap_or(0.0);
        let mut q = [[0.0; 4]; 4];
        q[1][1] = (self.config.drift_cv_per_min * level).powi(2) * dt / 60.0;
        let cv = self.config.measurement_cv;
        let Some(filter) = self.filter.as_mut() else {
            return Err(EstimatorError::Diverged);
        };
        let predicted = response(filter.state().0, time_s).max(0.05 * level);
        let r = [[(cv * predicted).powi(2)]];
        let mut next = filter.clone();
        let innov = match &mut next {
            Filter::Additive(f) => {
                f.predict_identity(&q);
                f.update(|x| [response(x, time_s)], &[power], &r)?
            }
            Filter::Augmented(f) => f.step(
                |x, v| [x[0] + v[0], x[1] + v[1], x[2] + v[2], x[3] + v[3]],
                |x, w| [response(x, time_s) + w[0]],
                &q,
                &r,
                &[power],
            )?,
        };
        let (x, p) = next.state();
        let est = Estimate::new(x[1], p[1][1])?;
        *filter = next;
        self.last_time = Some(time_s);
        self.measurements += 1;
        self.last_log_likelihood = Some(innov.log_likelihood);
        Ok((est, innov.log_likelihood))
    }
}

impl Estimator for MetabolicUkf {
    fn update(&mut self, time_s: f64, power: f64) -> Result<Estimate, EstimatorError> {
        self.update_with_likelihood(time_s, power).map(|(e, _)| e)
    }

    fn estimate(&self) -> Option<Estimate> {
        match &self.filter {
            Some(f) => {
                let (x, p) = f.state();
                Estimate::new(x[1], p[1][1]).ok()
            }
            None => self
                .level
                .and_then(|l| Estimate::new(l, (self.config.cost_rel_sd * l).powi(2)).ok()),
        }
    }

    fn reset(&mut self) {
        self.start = None;
        self.filter = None;
        self.last_time = None;
        self.measurements = 0;
        self.last_log_likelihood = None;
        self.level = self.config.level_w;
        if let Some(l) = self.level {
            // The configured level was checked in `new`, so this cannot fail;
            // if it did, initialisation is retried on the first measurement.
            if self.init(l).is_err() {
                self.filter = None;
            }
        }
    }

    fn reset_from(&mut self, previous: Estimate) {
        self.reset();
        if previous.mean() > 0.0 {
            self.start = Some(previous);
            self.level = Some(previous.mean());
            if self.init(previous.mean()).is_err() {
                self.filter = None;
            }
        }
    }

    fn name(&self) -> &'static str {
        "ukf"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::model::first_order;

    #[test]
    fn config_is_checked() {
        for bad in [
            MetabolicUkfConfig {
                measurement_cv: 0.0,
                ..Default::default()
            },
            MetabolicUkfConfig {
                tau_s: -1.0,
                ..Default::default()
            },
            MetabolicUkfConfig {
                log_tau_correlation: 1.0,
                ..Default::default()
            },
            MetabolicUkfConfig {
                level_w: Some(f64::NAN),
                ..Default::default()
            },
            MetabolicUkfConfig {
                drift_cv_per_min: -0.1,
                ..Default::default()
            },
        ] {
            assert!(
                matches!(
                    MetabolicUkf::new(bad),
                    Err(EstimatorError::InvalidConfig { .. })
                ),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn noiseless_step_converges_in_both_forms() {
        for form in [UkfForm::Additive, UkfForm::Augmented] {
            let mut f = MetabolicUkf::new(MetabolicUkfConfig {
                form,
                ..Default::default()
            })
            .unwrap();
            f.reset_from(Estimate::new(300.0, 25.0).unwrap());
            let mut t = 0.0;
            let mut last = None;
            while t < 300.0 {
                last = Some(f.update(t, first_order(t, 300.0, 380.0, 42.0)).unwrap());
                t += 2.5;
            }
            let e = last.unwrap();
            assert!((e.mean() - 380.0).abs() < 4.0, "{form:?}: {e:?}");
            assert!(e.variance() < 100.0);
            let p = f.parameters().unwrap();
            assert!(p[3] > 20.0 && p[3] < 80.0, "{p:?}");
        }
    }

    /// On seeded synthetic steps (15 % noise, 2-3 s breaths, steps of
    /// 10-30 %, `tau0 = tau ~ U(30, 60)` s, the previous cost known to 2 %)
    /// the estimate converges to the true `c`, and its 90 % interval is
    /// calibrated: it covers the truth in 85-95 % of 300 conditions at 1, 2
    /// and 3 minutes (the binomial sd is 1.7 points), and the mean
    /// normalised squared error at 2 minutes is near 1.
    #[test]
    fn converges_and_covers_the_truth_across_seeded_conditions() {
        use crate::estimate::{EnergyEquation, SyntheticConfig, synthetic_breaths};
        use rand::{Rng, SeedableRng};
        use rand_distr::{Distribution, StandardNormal};
        let energy = EnergyEquation::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2024);
        let mut f = MetabolicUkf::new(MetabolicUkfConfig::default()).unwrap();
        let n = 300;
        let checkpoints = [60.0, 120.0, 180.0];
        let (mut covered, mut nees_2min) = ([0usize; 3], 0.0);
        let (mut rel_err_3min, mut sd_ratio) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let b: f64 = rng.random_range(250.0..450.0);
            let step: f64 =
                rng.random_range(0.1..0.3) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let c = b * (1.0 + step);
            let cfg = SyntheticConfig {
                start_cost: b,
                cost: c,
                tau_s: rng.random_range(30.0..60.0),
                duration_s: 180.0,
                ..Default::default()
            };
            let breaths = synthetic_breaths(&cfg, &mut rng).unwrap();
            let e: f64 = StandardNormal.sample(&mut rng);
            f.reset_from(Estimate::new(b * (1.0 + 0.02 * e), (0.02 * b).powi(2)).unwrap());
            let mut at = [None; 3];
            for br in &breaths {
                let e = f
                    .update(br.time_s, energy.power(br.vo2_ml_min, br.vco2_ml_min))
                    .unwrap();
                for (k, &cp) in checkpoints.iter().enumerate() {
                    if br.time_s <= cp {
                        at[k] = Some(e);
                    }
                }
            }
            for (k, e) in at.iter().enumerate() {
                let e = e.unwrap();
                if (e.mean() - c).abs() <= 1.645 * e.std_dev() {
                    covered[k] += 1;
                }
            }
            let e2 = at[1].unwrap();
            nees_2min += (e2.mean() - c).powi(2) / e2.variance();
            let e = at[2].unwrap();
            rel_err_3min.push((e.mean() - c).abs() / c);
            sd_ratio.push(e.std_dev() / c);
        }
        rel_err_3min.sort_by(f64::total_cmp);
        let median = rel_err_3min[n / 2];
        assert!(median < 0.03, "median relative error at 3 min {median}");
        let mean_sd = sd_ratio.iter().sum::<f64>() / n as f64;
        assert!(mean_sd < 0.05, "posterior sd at 3 min {mean_sd}");
        for (k, cov) in covered.iter().enumerate() {
            let frac = *cov as f64 / n as f64;
            assert!(
                (0.85..=0.95).contains(&frac),
                "coverage at {}: {frac}",
                checkpoints[k]
            );
        }
        let nees = nees_2min / n as f64;
        assert!(
            (0.75..=1.3).contains(&nees),
            "mean normalised squared error {nees}"
        );
    }

    #[test]
    fn bad_input_leaves_state_unchanged() {
        let mut f = MetabolicUkf::new(MetabolicUkfConfig::default()).unwrap();
        assert!(f.estimate().is_none());
        f.update(5.0, 350.0).unwrap();
        let before = f.clone();
        assert!(matches!(
            f.update(4.0, 350.0),
            Err(EstimatorError::TimeNotIncreasing { .. })
        ));
        assert!(f.update(6.0, f64::NAN).is_err());
        assert!(f.update(-1.0, 350.0).is_err());
        assert_eq!(f, before);
        f.reset();
        assert_eq!(f.measurements(), 0);
        assert!(f.update(0.0, -5.0).is_err());
    }

    /// Cross-check against an independent implementation: filterpy 2.0's
    /// `UnscentedKalmanFilter` with `MerweScaledSigmaPoints(4, alpha = 1,
    /// beta = 2, kappa = 0)`, identity `fx`, the same `hx`, `Q` and `R`, and
    /// the sigma points redrawn from the predicted `(x, P)` before each
    /// update (`ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)`), for the
    /// configuration below (time-constant correlation 0.98, drift 1 %/sqrt
    /// min). Columns: `t, z, mean of c, variance of c, mean of ln tau,
    /// log-likelihood`.
    #[test]
    fn matches_filterpy_on_a_fixed_sequence() {
        let reference: [(f64, f64, f64, f64, f64, f64); 8] = [
            (
                0.0,
                310.0,
                300.0,
                8100.0,
                3.737669618283368,
                -4.758671891578092,
            ),
            (
                2.4,
                295.0,
                298.88536476371127,
                8003.2538292212375,
                3.7377133817091006,
                -4.7464607785961705,
            ),
            (
                5.1,
                330.0,
                311.54123665126434,
                7621.0913365287115,
                3.7373213697921046,
                -4.96659377303445,
            ),
            (
                7.3,
                352.0,
                337.6918975311446,
                6990.4956882468705,
                3.733969601186406,
                -5.32551652919524,
            ),
            (
                10.0,
                341.0,
                356.30848106063513,
                6140.283481120533,
                3.7276968003772932,
                -5.031478992102288,
            ),
            (
                12.8,
                380.0,
                393.513411061503,
                5217.816831809007,
                3.7095427706624027,
                -5.618745338521788,
            ),
            (
                15.1,
                362.0,
                409.5556808699739,
                4425.205281121953,
                3.6958884124076623,
                -5.081490782989464,
            ),
            (
                17.6,
                371.0,
                423.38833778226666,
                3758.827062044842,
                3.6821613967800833,
                -5.0955509122588065,
            ),
        ];
        let mut f = MetabolicUkf::new(MetabolicUkfConfig {
            log_tau_correlation: 0.98,
            drift_cv_per_min: 0.01,
            ..Default::default()
        })
        .unwrap();
        f.reset_from(Estimate::new(300.0, 36.0).unwrap());
        for (t, z, c, var, ln_tau, ll) in reference {
            let (e, got_ll) = f.update_with_likelihood(t, z).unwrap();
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs().max(1.0);
            assert!(close(e.mean(), c), "t = {t}: {} vs {c}", e.mean());
            assert!(
                close(e.variance(), var),
                "t = {t}: {} vs {var}",
                e.variance()
            );
            assert!(close(f.parameters().unwrap()[3].ln(), ln_tau), "t = {t}");
            assert!(close(got_ll, ll), "t = {t}: {got_ll} vs {ll}");
        }
    }

    #[test]
    fn configured_level_gives_a_prior_estimate() {
        let f = MetabolicUkf::new(MetabolicUkfConfig {
            level_w: Some(400.0),
            ..Default::default()
        })
        .unwrap();
        let e = f.estimate().unwrap();
        assert_eq!(e.mean(), 400.0);
        assert!((e.std_dev() - 120.0).abs() < 1e-9);
    }
}
