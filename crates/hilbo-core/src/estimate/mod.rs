//! Metabolic cost estimation: from a metabolic cart's breaths to a Gaussian
//! belief `N(mu_t, sigma_t^2)` about the steady-state cost `c` of the setting
//! being evaluated (thesis Chapter 2, Appendix B, Figures 2.1-2.4).
//!
//! The pipeline, one breath at a time:
//!
//! 1. [`breath::Breath`]: time, VO2 and VCO2 (mL/min) as the cart reports them.
//! 2. [`quality::BreathFilter`]: rejects impossible breaths (range, RER,
//!    non-finite values, duplicate or backwards timestamps), counting every
//!    rejection with its [`quality::RejectReason`], and flags gaps.
//! 3. [`energy::EnergyEquation`]: gas exchange to power,
//!    `P[W] = (a VO2 + b VCO2) / 60` with `a = 16.58`, `b = 4.51` kJ/L
//!    (Brockway, 1987) by default (thesis 2.1).
//! 4. An [`Estimator`] turns `(t, P)` pairs, `t` in seconds since the
//!    parameter change, into an [`Estimate`] of `c`:
//!    - [`metabolic::MetabolicUkf`]: the unscented Kalman filter on the
//!      two-time-constant model `m_t = c (1 - e^{-t/tau}) + c0 e^{-t/tau0}`
//!      (eq 2.1, 2.5), built on the generic filters of [`ukf`];
//!    - [`kalman::ScalarKalman`]: the scalar Kalman filter of the simulations
//!      (thesis 3.5: identity `F` and `H`, additive noise);
//!    - [`baseline::FixedTauLeastSquares`] (Selinger & Donelan, 2014) and
//!      [`baseline::WindowMean`], the baselines.
//! 5. [`tune::tune`]: fits the measurement and process noise of the UKF to a
//!    subject's own recorded evaluations by maximising the one-step
//!    predictive likelihood (the future work of thesis 2.4).
//!
//! [`synth`] generates seeded synthetic breaths (a first-order response to a
//! step in cost, irregular breath intervals, multiplicative noise) for tests,
//! the virtual subject and the accuracy evaluation
//! (`cargo run --release --example estimator_accuracy -p hilbo-core`).
//!
//! # Accuracy
//!
//! On 200 seeded synthetic conditions (seed 1: a previous cost
//! `b ~ U(250, 450)` W known to 2 %, steps of `±U(10, 30) %`,
//! `tau ~ U(30, 60)` s, 15 % noise, breaths every 2-3 s), the median absolute
//! error of `c` and the coverage of the 90 % interval `mean ± 1.645 sd`
//! (the example above prints this table, the one for `tau = 42 s`, the
//! calibration tables and the per-subject check of the tuning):
//!
//! | estimator | error at 1 min | error at 2 min | 90 % coverage 1 / 2 / 3 / 5 min |
//! |---|---|---|---|
//! | UKF | 14.2 W (4.1 %) | 9.3 W (2.7 %) | 91.0 / 90.0 / 92.5 / 93.0 % |
//! | UKF tuned on 10 other conditions | 13.9 W (4.1 %) | 9.3 W (2.7 %) | 91.0 / 90.0 / 94.0 / 93.5 % |
//! | UKF without the previous estimate | 17.7 W (5.2 %) | 10.3 W (2.9 %) | 91.5 / 86.5 / 93.5 / 93.5 % |
//! | least squares, tau = 42 s | 19.4 W (5.6 %) | 10.5 W (2.9 %) | 86.0 / 84.5 / 91.0 / 92.0 % |
//! | mean of the last 120 s | 37.2 W (10.9 %) | 23.1 W (7.0 %) | 10.0 / 19.0 / 76.5 / 90.5 % |
//!
//! With 200 conditions the binomial sd of a coverage is 2.1 points; the
//! calibration of the UKF's interval and the choice of its defaults are in
//! [`metabolic`] (*Calibration*), the tuning's in [`tune::tune`].
//!
//! # References
//! - J. M. Brockway (1987), "Derivation of formulae used to calculate energy
//!   expenditure in man", *Human Nutrition: Clinical Nutrition* 41, 463-471.
//! - F. Péronnet, D. Massicotte (1991), "Table of nonprotein respiratory
//!   quotient: an update", *Can. J. Sport Sci.* 16, 23-29.
//! - J. B. de V. Weir (1949), "New methods for calculating metabolic rate
//!   with special reference to protein metabolism", *J. Physiol.* 109, 1-9.
//! - J. C. Selinger, J. M. Donelan (2014), "Estimating instantaneous
//!   energetic cost during non-steady-state gait", *J. Appl. Physiol.* 117,
//!   1406-1415.
//! - E. A. Wan, R. van der Merwe (2000), "The unscented Kalman filter for
//!   nonlinear estimation", *IEEE AS-SPCC*, 153-158.
//! - C. Liu (2018), thesis, Chapter 2 and Appendix B.

pub mod baseline;
pub mod breath;
pub mod energy;
mod error;
pub mod kalman;
pub mod metabolic;
pub mod model;
pub mod quality;
pub mod synth;
pub mod tune;
pub mod ukf;

pub use baseline::{FixedTauLeastSquares, LeastSquaresConfig, WindowMean, WindowMeanConfig};
pub use breath::Breath;
pub use energy::{EnergyEquation, EnergyPreset};
pub use error::EstimatorError;
pub use kalman::{ScalarKalman, ScalarKalmanConfig};
pub use metabolic::{MetabolicUkf, MetabolicUkfConfig, UkfForm};
pub use quality::{BreathFilter, BreathFilterConfig, QualityReport, RejectReason, Verdict};
pub use synth::{BreathDraw, BreathNoise, BreathStream, SyntheticConfig, synthetic_breaths};
pub use tune::{Recording, TuneConfig, TuneResult, tune};

use crate::Estimate;

/// An online estimator of the steady-state cost of the setting under
/// evaluation: fed one measurement at a time, it yields `N(mu_t, sigma_t^2)`.
///
/// `time_s` is the time in seconds since the parameter change (the start of
/// the evaluation); it must be finite, non-negative and non-decreasing within
/// an evaluation. `power` is the measured cost (W, or W/kg when the energy
/// equation normalises by body mass; any unit for the scalar filter of the
/// simulations).
///
/// The trait is object safe: the live engine and the simulations can hold a
/// `Box<dyn Estimator>`.
///
/// ```
/// # use hilbo_core::estimate::{Estimator, MetabolicUkf, MetabolicUkfConfig};
/// let mut ukf = MetabolicUkf::new(MetabolicUkfConfig::default())?;
/// let e = ukf.update(2.5, 350.0)?;
/// assert!(e.variance() > 0.0);
/// # Ok::<(), hilbo_core::estimate::EstimatorError>(())
/// ```
pub trait Estimator {
    /// Incorporate one measurement and return the updated estimate of `c`.
    ///
    /// # Errors
    /// [`EstimatorError::NonFiniteInput`], [`EstimatorError::NegativeTime`],
    /// [`EstimatorError::TimeNotIncreasing`] for bad input (the state is left
    /// unchanged); [`EstimatorError::NotEnoughData`] while an estimator that
    /// has no prior (the baselines) cannot yet estimate; numerical failures
    /// of the filters.
    fn update(&mut self, time_s: f64, power: f64) -> Result<Estimate, EstimatorError>;

    /// The current estimate of `c`, if there is one.
    fn estimate(&self) -> Option<Estimate>;

    /// Start a new evaluation with the configured prior.
    fn reset(&mut self);

    /// Start a new evaluation knowing the cost of the previous setting (the
    /// start value `c0` of eq 2.1). Estimators without a start value ignore
    /// it (the baselines, the scalar filter); the metabolic UKF ignores a
    /// non-positive mean.
    fn reset_from(&mut self, previous: Estimate) {
        let _ = previous;
        self.reset();
    }

    /// A short name (`ukf`, `kf`, `least-squares`, `window`).
    fn name(&self) -> &'static str;
}

/// Check the common input contract of [`Estimator::update`].
pub(crate) fn check_input(
    time_s: f64,
    power: f64,
    last_time: Option<f64>,
) -> Result<(), EstimatorError> {
    if !time_s.is_finite() {
        return Err(EstimatorError::NonFiniteInput {
            what: "time_s",
            value: time_s,
        });
    }
    if !power.is_finite() {
        return Err(EstimatorError::NonFiniteInput {
            what: "power",
            value: power,
        });
    }
    if time_s < 0.0 {
        return Err(EstimatorError::NegativeTime(time_s));
    }
    if let Some(prev) = last_time {
        if time_s < prev {
            return Err(EstimatorError::TimeNotIncreasing {
                previous: prev,
                got: time_s,
            });
        }
    }
    Ok(())
}
