//! Acquisition functions for minimisation, the surrogate interface they read,
//! and their maximisation over the unit cube.
//!
//! # Maths
//!
//! The surrogate's posterior of the latent cost at `x` is
//! `N(mu(x), sigma(x)^2)`; the incumbent value `y*` is supplied by the caller
//! (thesis 1.4: the lowest posterior mean over the observed points, not the
//! lowest observation). With the improvement margin `delta = y* - mu + xi`
//! and `z = delta / sigma`:
//!
//! - **Expected improvement** (thesis eq 1.7):
//!   `EI = E[max(y* + xi - f, 0)] = delta Phi(z) + sigma phi(z) = sigma h(z)`,
//!   `h(z) = phi(z) + z Phi(z)`; `dEI/dmu = -Phi(z)`, `dEI/dsigma = phi(z)`.
//! - **Log expected improvement** (Ament et al. 2023):
//!   `ln EI = ln h(z) + ln sigma`, computed without forming `EI`, so it is
//!   finite and smooth where `EI` underflows (see [`special`]);
//!   `d/dmu = -(1/sigma) (Phi/h)(z)`, `d/dsigma = phi(z) / (sigma h(z))`.
//! - **Probability of improvement**: `PI = Phi(z)`,
//!   `dPI/dmu = -phi(z)/sigma`, `dPI/dsigma = -z phi(z)/sigma`; and
//!   `ln PI = ln Phi(z)` with `d/dz = phi/Phi`.
//! - **Lower confidence bound**: `LCB = mu - beta sigma` (lower is better);
//!   as an acquisition to *maximise* it enters negated, `beta sigma - mu`.
//!
//! Derivatives with respect to the variance follow from
//! `d/dvar = (d/dsigma) / (2 sigma)`, and gradients in `x` by the chain rule
//! from the surrogate's `d mu/dx` and `d var/dx`:
//! `d a/dx = (da/dmu) dmu/dx + (da/dvar) dvar/dx`.
//!
//! # The limit sigma -> 0
//!
//! A zero variance (an exactly interpolated point) is handled by its limit,
//! never by dividing by zero: `EI = max(delta, 0)`, `ln EI = ln max(delta, 0)`
//! (`-inf` when `delta <= 0`), `PI` is 1, 1/2 or 0 as `delta` is positive,
//! zero or negative, and `LCB = mu`. The derivatives in `mu` are the limits
//! (`dEI/dmu = -1, -1/2, 0`; `ln EI`: `-1/delta`; `PI`: 0); the derivatives in
//! `sigma` are the limits `phi(+-inf) = 0` (or `1/sqrt(2 pi)` for EI at
//! `delta = 0`, `-beta` for LCB), and the derivative in the *variance* is
//! reported as 0: its true value is 0 or `+inf`, and a surrogate's variance
//! has a minimum (`dvar/dx = 0`) wherever it reaches 0, so the product in the
//! chain rule is 0. Where a value is `-inf` (`ln EI`, `ln PI`) every
//! derivative is reported as 0. No function here returns NaN for a finite
//! mean, a finite non-negative variance and finite parameters.
//!
//! # Objectives and mixtures
//!
//! [`AcquisitionObjective`] is what the optimiser maximises: a value (higher
//! is better) and its gradient in `x`. [`SurrogateObjective`] joins one
//! [`Surrogate`] with one [`AcquisitionFunction`] (kind and incumbent);
//! [`MixtureObjective`] averages several, as the fully Bayesian treatment
//! averages EI over hyperparameter samples, each with its own incumbent:
//! `a(x) = sum_k w_k a_k(x)` for EI, PI and LCB, and
//! `ln sum_k w_k exp(a_k(x))` (the log of the averaged EI) for log-EI.
//!
//! # References
//!
//! - D. R. Jones, M. Schonlau, W. J. Welch (1998), "Efficient global
//!   optimization of expensive black-box functions", J. Global Optim. 13.
//! - S. Ament, S. Daulton, D. Eriksson, M. Balandat, E. Bakshy (2023),
//!   "Unexpected improvements to expected improvement for Bayesian
//!   optimization", NeurIPS.
//! - N. Srinivas, A. Krause, S. Kakade, M. Seeger (2010), "Gaussian process
//!   optimization in the bandit setting", ICML (confidence bounds).
//! - J. Snoek, H. Larochelle, R. P. Adams (2012), "Practical Bayesian
//!   optimization of machine learning algorithms", NeurIPS (EI averaged over
//!   hyperparameter samples).

pub mod special;

mod optimizer;
pub use optimizer::{AcquisitionOptimizer, AcquisitionOptimizerConfig, AcquisitionOptimum};

use serde::{Deserialize, Serialize};
use special::{d_log_norm_cdf, ei_h_parts, log_ei_h_parts, log_norm_cdf, norm_cdf, norm_pdf};

/// Why an acquisition could not be built, evaluated or optimised.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AcquisitionError {
    /// `xi` or `beta` out of range.
    #[error("acquisition parameter {name} = {value} is invalid: must be {allowed}")]
    InvalidParameter {
        /// `"xi"` or `"beta"`.
        name: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// The incumbent value is NaN or infinite.
    #[error("incumbent value must be finite, got {0}")]
    NonFiniteIncumbent(f64),
    /// An [`AcquisitionOptimizerConfig`] field out of range.
    #[error("AcquisitionOptimizerConfig.{field} = {value} is invalid: must be {allowed}")]
    InvalidConfig {
        /// The field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// A buffer or point has the wrong length.
    #[error("{what} has length {found}, expected {expected}")]
    LengthMismatch {
        /// What was passed.
        what: &'static str,
        /// The expected length.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// The problem has no dimensions.
    #[error("the objective has dimension 0; at least 1 is needed")]
    ZeroDimension,
    /// A mixture with no components.
    #[error("a mixture objective needs at least one component")]
    EmptyMixture,
    /// A mixture weight that is negative, NaN or infinite, or weights that
    /// sum to zero.
    #[error(
        "mixture weight {index} = {value} is invalid: weights must be finite, >= 0 and not all 0"
    )]
    InvalidWeight {
        /// The component.
        index: usize,
        /// Its weight.
        value: f64,
    },
    /// Mixture components of different dimension.
    #[error("mixture component {index} has dimension {found}, component 0 has {expected}")]
    MixtureDimension {
        /// The component.
        index: usize,
        /// The dimension of component 0.
        expected: usize,
        /// Its dimension.
        found: usize,
    },
    /// A caller-given start point is not in the unit cube.
    #[error("extra start {start}, coordinate {coordinate} = {value} is outside [0, 1]")]
    StartOutsideCube {
        /// The start point.
        start: usize,
        /// The coordinate.
        coordinate: usize,
        /// Its value.
        value: f64,
    },
    /// Every candidate and start scored NaN or infinite.
    #[error("the acquisition is not finite at any of the {points} candidate and start points")]
    NoFiniteCandidate {
        /// How many points were scored.
        points: usize,
    },
    /// The surrogate failed to predict.
    #[error("surrogate prediction failed")]
    Surrogate(#[source] Box<dyn std::error::Error + Send + Sync + 'static>),
    /// The local optimiser rejected its input.
    #[error("local acquisition optimisation failed")]
    Optim(#[from] crate::optim::OptimError),
}

impl AcquisitionError {
    fn surrogate<E: std::error::Error + Send + Sync + 'static>(e: E) -> Self {
        Self::Surrogate(Box::new(e))
    }
}

/// A surrogate's Gaussian posterior of the latent cost `f` at one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Posterior mean of `f`.
    pub mean: f64,
    /// Posterior variance of `f`; `>= 0`.
    pub variance: f64,
}

impl Prediction {
    /// Whether the mean is finite and the variance finite and non-negative.
    pub fn is_valid(&self) -> bool {
        self.mean.is_finite() && self.variance.is_finite() && self.variance >= 0.0
    }
}

/// A probabilistic model of the cost over the unit cube `[0, 1]^dim` of its
/// inputs, read by the acquisition functions.
pub trait Surrogate {
    /// Why a prediction failed.
    type Error: std::error::Error + Send + Sync + 'static;

    /// The number of inputs.
    fn dim(&self) -> usize;

    /// The posterior of the latent `f` at `x` (length [`Surrogate::dim`]).
    ///
    /// # Errors
    /// Implementation-defined, e.g. a wrong length of `x`.
    fn predict(&self, x: &[f64]) -> Result<Prediction, Self::Error>;

    /// The posterior at `x`, writing `d mean / dx` into `d_mean` and
    /// `d variance / dx` into `d_variance` (both of length `dim`).
    ///
    /// # Errors
    /// Implementation-defined, e.g. a wrong length of `x` or of a buffer.
    fn predict_with_grad(
        &self,
        x: &[f64],
        d_mean: &mut [f64],
        d_variance: &mut [f64],
    ) -> Result<Prediction, Self::Error>;

    /// The posteriors at `n` points stored row-major in `xs` (`n * dim`
    /// values) into `out` (length `n`). The default loops over
    /// [`Surrogate::predict`]; implementations may batch the work.
    ///
    /// # Errors
    /// The first error of [`Surrogate::predict`]. Implementations also fail
    /// (or panic, documented) when `xs.len() != out.len() * dim`; callers in
    /// this crate always pass matching lengths.
    fn predict_batch(&self, xs: &[f64], out: &mut [Prediction]) -> Result<(), Self::Error> {
        let d = self.dim();
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.predict(&xs[i * d..(i + 1) * d])?;
        }
        Ok(())
    }
}

/// An acquisition value and its derivatives with respect to the
/// prediction's mean, standard deviation and variance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AcquisitionValue {
    /// The value.
    pub value: f64,
    /// `d value / d mean`.
    pub d_mean: f64,
    /// `d value / d sigma`.
    pub d_std: f64,
    /// `d value / d variance` (`= d_std / (2 sigma)`; 0 at zero variance).
    pub d_variance: f64,
}

impl AcquisitionValue {
    fn new(value: f64, d_mean: f64, d_std: f64, sigma: f64) -> Self {
        let d_variance = if sigma > 0.0 {
            d_std / (2.0 * sigma)
        } else {
            0.0
        };
        Self {
            value,
            d_mean,
            d_std,
            d_variance,
        }
    }

    fn minus_infinity() -> Self {
        Self {
            value: f64::NEG_INFINITY,
            d_mean: 0.0,
            d_std: 0.0,
            d_variance: 0.0,
        }
    }
}

/// `(sigma, delta)` of a prediction; a negative variance counts as 0.
fn sigma_delta(p: Prediction, incumbent: f64, xi: f64) -> (f64, f64) {
    (p.variance.max(0.0).sqrt(), incumbent - p.mean + xi)
}

/// Expected improvement below `incumbent` (thesis eq 1.7), with margin `xi`.
///
/// ```
/// use hilbo_core::acquisition::{expected_improvement, Prediction};
/// let ei = expected_improvement(Prediction { mean: 0.0, variance: 1.0 }, 0.0, 0.0);
/// assert!((ei.value - 0.398942280401433).abs() < 1e-12);
/// ```
pub fn expected_improvement(p: Prediction, incumbent: f64, xi: f64) -> AcquisitionValue {
    let (sigma, delta) = sigma_delta(p, incumbent, xi);
    if sigma <= 0.0 {
        let (value, d_mean, d_std) = if delta > 0.0 {
            (delta, -1.0, 0.0)
        } else if delta < 0.0 {
            (0.0, 0.0, 0.0)
        } else {
            (0.0, -0.5, norm_pdf(0.0))
        };
        return AcquisitionValue::new(value, d_mean, d_std, 0.0);
    }
    let z = delta / sigma;
    if !z.is_finite() {
        // sigma is subnormal-small relative to delta: the sigma -> 0 limit.
        let value = delta.max(0.0);
        let d_mean = if delta > 0.0 { -1.0 } else { 0.0 };
        return AcquisitionValue::new(value, d_mean, 0.0, sigma);
    }
    let (h, cdf, pdf) = ei_h_parts(z);
    // For z > -1 the form delta Phi + sigma phi avoids multiplying h by a
    // sigma that may be tiny next to delta.
    let value = if z > -1.0 {
        delta * cdf + sigma * pdf
    } else {
        sigma * h
    };
    AcquisitionValue::new(value, -cdf, pdf, sigma)
}

/// `ln` of [`expected_improvement`], computed stably (Ament et al. 2023):
/// finite, smooth and increasing in `z` far below where `EI` underflows.
///
/// ```
/// use hilbo_core::acquisition::{log_expected_improvement, Prediction};
/// // z = -1000: EI underflows to 0, its logarithm does not.
/// let l = log_expected_improvement(Prediction { mean: 1000.0, variance: 1.0 }, 0.0, 0.0);
/// assert!((l.value + 500014.73445209116).abs() < 1e-8);
/// ```
pub fn log_expected_improvement(p: Prediction, incumbent: f64, xi: f64) -> AcquisitionValue {
    let (sigma, delta) = sigma_delta(p, incumbent, xi);
    if sigma <= 0.0 {
        if delta > 0.0 {
            return AcquisitionValue::new(delta.ln(), -1.0 / delta, 0.0, 0.0);
        }
        return AcquisitionValue::minus_infinity();
    }
    let z = delta / sigma;
    if !z.is_finite() {
        if delta > 0.0 {
            return AcquisitionValue::new(delta.ln(), -1.0 / delta, 0.0, sigma);
        }
        return AcquisitionValue::minus_infinity();
    }
    let (log_h, dz, phi_over_h) = log_ei_h_parts(z);
    let value = log_h + sigma.ln();
    if !value.is_finite() {
        return AcquisitionValue::minus_infinity();
    }
    // d/dmu = -(Phi/h)/sigma; d/dsigma = (1 - z Phi/h)/sigma = phi/(h sigma).
    AcquisitionValue::new(value, -dz / sigma, phi_over_h / sigma, sigma)
}

/// Probability of improvement `Phi((incumbent - mu + xi) / sigma)`.
pub fn probability_of_improvement(p: Prediction, incumbent: f64, xi: f64) -> AcquisitionValue {
    let (sigma, delta) = sigma_delta(p, incumbent, xi);
    if sigma <= 0.0 || !(delta / sigma).is_finite() {
        let value = if delta > 0.0 {
            1.0
        } else if delta < 0.0 {
            0.0
        } else {
            0.5
        };
        return AcquisitionValue::new(value, 0.0, 0.0, sigma);
    }
    let z = delta / sigma;
    let pdf = norm_pdf(z);
    AcquisitionValue::new(norm_cdf(z), -pdf / sigma, -z * pdf / sigma, sigma)
}

/// `ln` of [`probability_of_improvement`], finite far into the left tail.
pub fn log_probability_of_improvement(p: Prediction, incumbent: f64, xi: f64) -> AcquisitionValue {
    let (sigma, delta) = sigma_delta(p, incumbent, xi);
    if sigma <= 0.0 || !(delta / sigma).is_finite() {
        if delta > 0.0 {
            return AcquisitionValue::new(0.0, 0.0, 0.0, sigma);
        } else if delta < 0.0 {
            return AcquisitionValue::minus_infinity();
        }
        return AcquisitionValue::new(-std::f64::consts::LN_2, 0.0, 0.0, sigma);
    }
    let z = delta / sigma;
    let value = log_norm_cdf(z);
    if !value.is_finite() {
        return AcquisitionValue::minus_infinity();
    }
    let dz = d_log_norm_cdf(z);
    AcquisitionValue::new(value, -dz / sigma, -z * dz / sigma, sigma)
}

/// The lower confidence bound `mu - beta sigma` itself (lower is better; the
/// acquisition to maximise is its negation, see [`AcquisitionKind`]).
pub fn lower_confidence_bound(p: Prediction, beta: f64) -> AcquisitionValue {
    let sigma = p.variance.max(0.0).sqrt();
    AcquisitionValue::new(p.mean - beta * sigma, 1.0, -beta, sigma)
}

/// Which acquisition function, with its parameter.
///
/// Build with the checked constructors (or deserialise, which checks too);
/// [`AcquisitionFunction::new`] checks a value built by hand.
///
/// ```
/// use hilbo_core::acquisition::AcquisitionKind;
/// let k = AcquisitionKind::log_expected_improvement(0.0)?;
/// let json = serde_json::to_string(&k).unwrap();
/// assert_eq!(json, r#"{"kind":"log_expected_improvement","xi":0.0}"#);
/// assert!(AcquisitionKind::lower_confidence_bound(0.0).is_err());
/// # Ok::<(), hilbo_core::acquisition::AcquisitionError>(())
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(
    tag = "kind",
    rename_all = "snake_case",
    try_from = "RawKind",
    into = "RawKind"
)]
pub enum AcquisitionKind {
    /// Expected improvement with margin `xi >= 0` (thesis eq 1.7).
    ExpectedImprovement {
        /// Improvement margin; finite, `>= 0`.
        xi: f64,
    },
    /// Log expected improvement with margin `xi >= 0`.
    LogExpectedImprovement {
        /// Improvement margin; finite, `>= 0`.
        xi: f64,
    },
    /// Probability of improvement with margin `xi >= 0`.
    ProbabilityOfImprovement {
        /// Improvement margin; finite, `>= 0`.
        xi: f64,
    },
    /// Negated lower confidence bound `beta sigma - mu`, `beta > 0`.
    LowerConfidenceBound {
        /// Exploration weight; finite, `> 0`.
        beta: f64,
    },
}

#[derive(Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum RawKind {
    ExpectedImprovement { xi: f64 },
    LogExpectedImprovement { xi: f64 },
    ProbabilityOfImprovement { xi: f64 },
    LowerConfidenceBound { beta: f64 },
}

impl TryFrom<RawKind> for AcquisitionKind {
    type Error = AcquisitionError;
    fn try_from(raw: RawKind) -> Result<Self, Self::Error> {
        let k = match raw {
            RawKind::ExpectedImprovement { xi } => Self::ExpectedImprovement { xi },
            RawKind::LogExpectedImprovement { xi } => Self::LogExpectedImprovement { xi },
            RawKind::ProbabilityOfImprovement { xi } => Self::ProbabilityOfImprovement { xi },
            RawKind::LowerConfidenceBound { beta } => Self::LowerConfidenceBound { beta },
        };
        k.validate()?;
        Ok(k)
    }
}

impl From<AcquisitionKind> for RawKind {
    fn from(k: AcquisitionKind) -> Self {
        match k {
            AcquisitionKind::ExpectedImprovement { xi } => Self::ExpectedImprovement { xi },
            AcquisitionKind::LogExpectedImprovement { xi } => Self::LogExpectedImprovement { xi },
            AcquisitionKind::ProbabilityOfImprovement { xi } => {
                Self::ProbabilityOfImprovement { xi }
            }
            AcquisitionKind::LowerConfidenceBound { beta } => Self::LowerConfidenceBound { beta },
        }
    }
}

impl Default for AcquisitionKind {
    /// Log expected improvement with `xi = 0`.
    fn default() -> Self {
        Self::LogExpectedImprovement { xi: 0.0 }
    }
}

fn check_xi(xi: f64) -> Result<f64, AcquisitionError> {
    if xi.is_finite() && xi >= 0.0 {
        Ok(xi)
    } else {
        Err(AcquisitionError::InvalidParameter {
            name: "xi",
            value: xi,
            allowed: "finite and >= 0",
        })
    }
}

impl AcquisitionKind {
    /// Expected improvement.
    ///
    /// # Errors
    /// [`AcquisitionError::InvalidParameter`] unless `xi` is finite and `>= 0`.
    pub fn expected_improvement(xi: f64) -> Result<Self, AcquisitionError> {
        Ok(Self::ExpectedImprovement { xi: check_xi(xi)? })
    }

    /// Log expected improvement.
    ///
    /// # Errors
    /// [`AcquisitionError::InvalidParameter`] unless `xi` is finite and `>= 0`.
    pub fn log_expected_improvement(xi: f64) -> Result<Self, AcquisitionError> {
        Ok(Self::LogExpectedImprovement { xi: check_xi(xi)? })
    }

    /// Probability of improvement.
    ///
    /// # Errors
    /// [`AcquisitionError::InvalidParameter`] unless `xi` is finite and `>= 0`.
    pub fn probability_of_improvement(xi: f64) -> Result<Self, AcquisitionError> {
        Ok(Self::ProbabilityOfImprovement { xi: check_xi(xi)? })
    }

    /// (Negated) lower confidence bound.
    ///
    /// # Errors
    /// [`AcquisitionError::InvalidParameter`] unless `beta` is finite and `> 0`.
    pub fn lower_confidence_bound(beta: f64) -> Result<Self, AcquisitionError> {
        if beta.is_finite() && beta > 0.0 {
            Ok(Self::LowerConfidenceBound { beta })
        } else {
            Err(AcquisitionError::InvalidParameter {
                name: "beta",
                value: beta,
                allowed: "finite and > 0",
            })
        }
    }

    /// Check the parameter of a value built by hand.
    ///
    /// # Errors
    /// [`AcquisitionError::InvalidParameter`] as for the constructors.
    pub fn validate(&self) -> Result<(), AcquisitionError> {
        match *self {
            Self::ExpectedImprovement { xi }
            | Self::LogExpectedImprovement { xi }
            | Self::ProbabilityOfImprovement { xi } => check_xi(xi).map(|_| ()),
            Self::LowerConfidenceBound { beta } => Self::lower_confidence_bound(beta).map(|_| ()),
        }
    }

    /// Whether the values are logarithms (mixtures then average `exp`).
    pub fn is_log(&self) -> bool {
        matches!(self, Self::LogExpectedImprovement { .. })
    }
}

/// An acquisition function: a utility of a prediction, higher is better.
pub trait Acquisition {
    /// The value and its derivatives in the prediction's mean and variance.
    fn evaluate(&self, prediction: Prediction) -> AcquisitionValue;
}

/// A checked [`AcquisitionKind`] with its incumbent `y*`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AcquisitionFunction {
    kind: AcquisitionKind,
    incumbent: f64,
}

impl AcquisitionFunction {
    /// The acquisition `kind` against the incumbent value `incumbent`.
    ///
    /// # Errors
    /// [`AcquisitionError::InvalidParameter`] for a bad `xi` / `beta`,
    /// [`AcquisitionError::NonFiniteIncumbent`] for a NaN or infinite
    /// incumbent.
    pub fn new(kind: AcquisitionKind, incumbent: f64) -> Result<Self, AcquisitionError> {
        kind.validate()?;
        if !incumbent.is_finite() {
            return Err(AcquisitionError::NonFiniteIncumbent(incumbent));
        }
        Ok(Self { kind, incumbent })
    }

    /// The kind.
    pub fn kind(&self) -> AcquisitionKind {
        self.kind
    }

    /// The incumbent value `y*`.
    pub fn incumbent(&self) -> f64 {
        self.incumbent
    }
}

impl Acquisition for AcquisitionFunction {
    fn evaluate(&self, p: Prediction) -> AcquisitionValue {
        let y = self.incumbent;
        match self.kind {
            AcquisitionKind::ExpectedImprovement { xi } => expected_improvement(p, y, xi),
            AcquisitionKind::LogExpectedImprovement { xi } => log_expected_improvement(p, y, xi),
            AcquisitionKind::ProbabilityOfImprovement { xi } => {
                probability_of_improvement(p, y, xi)
            }
            AcquisitionKind::LowerConfidenceBound { beta } => {
                let v = lower_confidence_bound(p, beta);
                AcquisitionValue {
                    value: -v.value,
                    d_mean: -v.d_mean,
                    d_std: -v.d_std,
                    d_variance: -v.d_variance,
                }
            }
        }
    }
}

/// What the acquisition optimiser maximises over the unit cube.
///
/// Methods take `&mut self` so that implementations keep their scratch
/// buffers and evaluate without allocating.
pub trait AcquisitionObjective {
    /// The number of inputs.
    fn dim(&self) -> usize;

    /// Values at `n` points stored row-major in `xs` into `out` (length `n`).
    /// A point where the surrogate's prediction is invalid (NaN, negative
    /// variance) scores NaN.
    ///
    /// # Errors
    /// [`AcquisitionError::LengthMismatch`] if `xs.len() != out.len() * dim`;
    /// [`AcquisitionError::Surrogate`] if a prediction fails.
    fn value_batch(&mut self, xs: &[f64], out: &mut [f64]) -> Result<(), AcquisitionError>;

    /// The value at `x` and its gradient in `x` written into `grad`.
    ///
    /// # Errors
    /// As for [`AcquisitionObjective::value_batch`].
    fn value_and_grad(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, AcquisitionError>;

    /// The predictive distribution at `x` (for a mixture, its moment-matched
    /// Gaussian: the weighted mean, and the weighted second moment minus the
    /// squared mean).
    ///
    /// # Errors
    /// As for [`AcquisitionObjective::value_batch`].
    fn prediction(&mut self, x: &[f64]) -> Result<Prediction, AcquisitionError>;
}

mod objective;
pub use objective::{Combination, MixtureObjective, SurrogateObjective};

#[cfg(test)]
mod tests;
