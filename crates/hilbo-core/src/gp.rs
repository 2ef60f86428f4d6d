//! Gaussian-process regression with fixed per-point noise (thesis eq 1.11).
//!
//! # Model
//!
//! Observations `y_i = f(x_i) + e_i`, `e_i ~ N(0, sigma_i^2 + s_n^2)`, with
//! `f ~ GP(m, k)`: a constant mean `m`, a kernel `k` from [`crate::kernel`],
//! *fixed* per-point variances `sigma_i^2` (the estimator's variance of each
//! evaluation, thesis 1.4) and an optional homoscedastic variance `s_n^2`
//! (0 when unused). With `C = K(X, X) + Sigma + s_n^2 I` (plus the reported
//! Cholesky jitter `j I`, see [`crate::linalg`]), `C = L L^T`,
//! `r = y - m 1` and `alpha = C^{-1} r`, the posterior of the *latent* `f`
//! at `x` (eq 1.11, with the mean added back) is
//!
//! - `mu(x) = m + k_*^T alpha`, `k_* = K(X, x)`,
//! - `var(x) = k(x, x) - v^T v`, `v = L^{-1} k_*`.
//!
//! The variance is computed in this form (a sum of squares subtracted from
//! the prior variance, never through `C^{-1}`) and only then clamped at 0
//! from below. The gradients in `x` are
//!
//! - `d mu/dx = (dk_*/dx)^T alpha`,
//! - `d var/dx = -2 (dk_*/dx)^T w`, `w = L^{-T} v = C^{-1} k_*`
//!
//! (`dk(x, x)/dx = 0` for a stationary kernel).
//!
//! # Log marginal likelihood
//!
//! Eq 1.8 with the per-point noise:
//! `log p(y | theta) = -r^T alpha / 2 - sum_i log L_ii - (n/2) log(2 pi)`.
//! Its gradient with respect to each hyperparameter `t` (Rasmussen and
//! Williams eq 5.9) is `(1/2) tr((alpha alpha^T - C^{-1}) dC/dt)`, computed
//! with one factorisation, one inverse from the factor and one `O(d n^2)`
//! sweep over the pairs:
//!
//! - `t = log l_k`: `dC_ij/dt = -2 s^2 g'(r_ij^2) (x_ik - x_jk)^2 / l_k^2`,
//! - `t = log s^2`: `dC/dt = K`,
//! - `t = m`: `d log p / dm = 1^T alpha`,
//! - `t = log s_n^2`: `dC/dt = s_n^2 I`.
//!
//! The hyperparameter vector used by [`LmlWorkspace`] and the MAP fit is
//! `theta = [log l_1, .., log l_d, log s^2, m]`, followed by `log s_n^2` when
//! the homoscedastic noise is learned.
//!
//! # Appending data
//!
//! [`Gp::append`] keeps the hyperparameters and extends the Cholesky factor
//! by one row in `O(n^2)` ([`crate::linalg::Cholesky::append`], at the
//! existing jitter); only when the extended matrix is not positive definite
//! (e.g. a duplicate point with zero noise) does it refactor from scratch with
//! escalating jitter. Either way the outcome is reported ([`AppendInfo`]).
//!
//! # References
//!
//! - C. E. Rasmussen and C. K. I. Williams (2006), *Gaussian Processes for
//!   Machine Learning*, Algorithm 2.1, eq 2.30 and 5.9.
//! - K. Kersting, C. Plagemann, P. Pfaff and W. Burgard (2007), Most likely
//!   heteroscedastic Gaussian process regression, ICML (fixed per-point
//!   noise).

use faer::Mat;
use serde::{Deserialize, Serialize};

use crate::acquisition::{Prediction, Surrogate};
use crate::kernel::{ArdKernel, KernelError, KernelKind};
use crate::linalg::{Cholesky, JitterPolicy, LinalgError};

const LN_2PI: f64 = 1.837_877_066_409_345_3;

/// Why a Gaussian process could not be built, updated or evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GpError {
    /// A buffer or point has the wrong number of entries.
    #[error("{what} has {got} entries, expected {expected}")]
    DimensionMismatch {
        /// Which argument.
        what: &'static str,
        /// Entries expected.
        expected: usize,
        /// Entries given.
        got: usize,
    },
    /// Training inputs need at least one dimension.
    #[error("training inputs need at least one dimension")]
    ZeroDimension,
    /// A training input coordinate is NaN or infinite.
    #[error("training point {point}, coordinate {coordinate}: value {value} is not finite")]
    NonFiniteInput {
        /// Point (0-based).
        point: usize,
        /// Coordinate (0-based).
        coordinate: usize,
        /// Value given.
        value: f64,
    },
    /// An observation is NaN or infinite.
    #[error("observation {index} is not finite: {value}")]
    NonFiniteObservation {
        /// Point (0-based).
        index: usize,
        /// Value given.
        value: f64,
    },
    /// A per-point noise variance is negative, NaN or infinite.
    #[error("noise variance of point {index} must be finite and >= 0, got {value}")]
    BadNoiseVariance {
        /// Point (0-based).
        index: usize,
        /// Value given.
        value: f64,
    },
    /// A query point coordinate is NaN or infinite.
    #[error("query coordinate {coordinate} is not finite: {value}")]
    NonFiniteQuery {
        /// Coordinate (0-based).
        coordinate: usize,
        /// Value given.
        value: f64,
    },
    /// A hyperparameter is out of range.
    #[error("hyperparameter `{field}` = {value} is invalid: must be {allowed}")]
    BadHyperparameter {
        /// Name of the hyperparameter.
        field: &'static str,
        /// Value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// The kernel rejected its parameters.
    #[error("kernel: {0}")]
    Kernel(#[from] KernelError),
    /// The covariance matrix could not be factored.
    #[error("covariance matrix: {0}")]
    Linalg(#[from] LinalgError),
}

/// Training data: inputs (row-major `n x d`), observations and fixed
/// per-point noise variances, validated on construction.
#[derive(Debug, Clone, PartialEq)]
pub struct GpData {
    dim: usize,
    x: Vec<f64>,
    y: Vec<f64>,
    noise: Vec<f64>,
}

fn check_point(point: usize, x: &[f64]) -> Result<(), GpError> {
    for (coordinate, &value) in x.iter().enumerate() {
        if !value.is_finite() {
            return Err(GpError::NonFiniteInput {
                point,
                coordinate,
                value,
            });
        }
    }
    Ok(())
}

fn check_observation(index: usize, y: f64, noise: f64) -> Result<(), GpError> {
    if !y.is_finite() {
        return Err(GpError::NonFiniteObservation { index, value: y });
    }
    if !(noise.is_finite() && noise >= 0.0) {
        return Err(GpError::BadNoiseVariance {
            index,
            value: noise,
        });
    }
    Ok(())
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), GpError> {
    if expected != got {
        return Err(GpError::DimensionMismatch {
            what,
            expected,
            got,
        });
    }
    Ok(())
}

fn check_query(x: &[f64], dim: usize) -> Result<(), GpError> {
    check_len("query point", dim, x.len())?;
    for (coordinate, &value) in x.iter().enumerate() {
        if !value.is_finite() {
            return Err(GpError::NonFiniteQuery { coordinate, value });
        }
    }
    Ok(())
}

impl GpData {
    /// Data from row-major inputs `x` (`n * dim` values), observations `y`
    /// and noise variances (both of length `n`). `n = 0` is allowed (the
    /// posterior is then the prior).
    ///
    /// # Errors
    /// [`GpError`] on `dim = 0`, mismatched lengths, a non-finite value or a
    /// negative noise variance.
    pub fn new(
        x: Vec<f64>,
        dim: usize,
        y: Vec<f64>,
        noise_variances: Vec<f64>,
    ) -> Result<Self, GpError> {
        if dim == 0 {
            return Err(GpError::ZeroDimension);
        }
        let n = y.len();
        check_len("input buffer", n * dim, x.len())?;
        check_len("noise variances", n, noise_variances.len())?;
        for i in 0..n {
            check_point(i, &x[i * dim..(i + 1) * dim])?;
            check_observation(i, y[i], noise_variances[i])?;
        }
        Ok(Self {
            dim,
            x,
            y,
            noise: noise_variances,
        })
    }

    /// Data from one `Vec` per point.
    ///
    /// # Errors
    /// As [`GpData::new`], and [`GpError::DimensionMismatch`] when the points
    /// differ in length or there are none (the dimension is then unknown).
    pub fn from_rows(
        rows: &[Vec<f64>],
        y: &[f64],
        noise_variances: &[f64],
    ) -> Result<Self, GpError> {
        let dim = rows
            .first()
            .map(Vec::len)
            .ok_or(GpError::DimensionMismatch {
                what: "training points",
                expected: 1,
                got: 0,
            })?;
        let mut x = Vec::with_capacity(rows.len() * dim);
        for row in rows {
            check_len("training point", dim, row.len())?;
            x.extend_from_slice(row);
        }
        Self::new(x, dim, y.to_vec(), noise_variances.to_vec())
    }

    /// Add one observation.
    ///
    /// # Errors
    /// As [`GpData::new`]; the data are unchanged on error.
    pub fn push(&mut self, x: &[f64], y: f64, noise_variance: f64) -> Result<(), GpError> {
        check_len("training point", self.dim, x.len())?;
        check_point(self.len(), x)?;
        check_observation(self.len(), y, noise_variance)?;
        self.x.extend_from_slice(x);
        self.y.push(y);
        self.noise.push(noise_variance);
        Ok(())
    }

    /// Number of observations `n`.
    pub fn len(&self) -> usize {
        self.y.len()
    }

    /// Whether there are no observations.
    pub fn is_empty(&self) -> bool {
        self.y.is_empty()
    }

    /// Input dimension `d`.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Point `i` (panics if `i >= n`, like slice indexing).
    pub fn point(&self, i: usize) -> &[f64] {
        &self.x[i * self.dim..(i + 1) * self.dim]
    }

    /// All inputs, row-major.
    pub fn inputs(&self) -> &[f64] {
        &self.x
    }

    /// Observations.
    pub fn observations(&self) -> &[f64] {
        &self.y
    }

    /// Fixed per-point noise variances.
    pub fn noise_variances(&self) -> &[f64] {
        &self.noise
    }

    /// The same inputs with observations and noise variances mapped by
    /// `y -> (y - shift) / scale`, `var -> var / scale^2` (`scale > 0`).
    pub(crate) fn standardised(&self, shift: f64, scale: f64) -> Self {
        Self {
            dim: self.dim,
            x: self.x.clone(),
            y: self.y.iter().map(|y| (y - shift) / scale).collect(),
            noise: self.noise.iter().map(|v| v / (scale * scale)).collect(),
        }
    }
}

/// The GP hyperparameters, in the units of the data they apply to.
///
/// Serialised exactly as the CLI's `HP.json`:
/// `{"kernel": "matern52", "lengthscales": [..], "signal_variance": v,
/// "mean": m, "noise_variance": 0.0}`. Fields are private so that every
/// value is valid (lengthscales and signal variance finite and positive, mean
/// finite, noise variance finite and non-negative).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawHyperparameters", into = "RawHyperparameters")]
pub struct Hyperparameters {
    kernel: KernelKind,
    lengthscales: Vec<f64>,
    signal_variance: f64,
    mean: f64,
    noise_variance: f64,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawHyperparameters {
    kernel: KernelKind,
    lengthscales: Vec<f64>,
    signal_variance: f64,
    mean: f64,
    noise_variance: f64,
}

impl TryFrom<RawHyperparameters> for Hyperparameters {
    type Error = GpError;
    fn try_from(r: RawHyperparameters) -> Result<Self, GpError> {
        Hyperparameters::new(
            r.kernel,
            r.lengthscales,
            r.signal_variance,
            r.mean,
            r.noise_variance,
        )
    }
}

impl From<Hyperparameters> for RawHyperparameters {
    fn from(h: Hyperparameters) -> Self {
        Self {
            kernel: h.kernel,
            lengthscales: h.lengthscales,
            signal_variance: h.signal_variance,
            mean: h.mean,
            noise_variance: h.noise_variance,
        }
    }
}

impl Hyperparameters {
    /// Checked hyperparameters.
    ///
    /// # Errors
    /// [`GpError::Kernel`] for bad lengthscales or signal variance,
    /// [`GpError::BadHyperparameter`] for a non-finite mean or a negative or
    /// non-finite noise variance.
    ///
    /// ```
    /// # use hilbo_core::gp::Hyperparameters;
    /// # use hilbo_core::kernel::KernelKind;
    /// let hp = Hyperparameters::new(KernelKind::Matern52, vec![0.3, 0.5], 1.0, 0.0, 0.0)?;
    /// let json = serde_json::to_string(&hp).unwrap();
    /// assert!(json.starts_with(r#"{"kernel":"matern52","lengthscales":[0.3,0.5]"#));
    /// # Ok::<(), hilbo_core::gp::GpError>(())
    /// ```
    pub fn new(
        kernel: KernelKind,
        lengthscales: Vec<f64>,
        signal_variance: f64,
        mean: f64,
        noise_variance: f64,
    ) -> Result<Self, GpError> {
        ArdKernel::new(kernel, &lengthscales, signal_variance)?;
        if !mean.is_finite() {
            return Err(GpError::BadHyperparameter {
                field: "mean",
                value: mean,
                allowed: "finite",
            });
        }
        if !(noise_variance.is_finite() && noise_variance >= 0.0) {
            return Err(GpError::BadHyperparameter {
                field: "noise_variance",
                value: noise_variance,
                allowed: "finite and >= 0",
            });
        }
        Ok(Self {
            kernel,
            lengthscales,
            signal_variance,
            mean,
            noise_variance,
        })
    }

    /// Hyperparameters from `theta = [log l_1, .., log l_d, log s^2, m]`
    /// (+ `log s_n^2` when `theta` has `d + 3` entries; otherwise the noise
    /// variance is `fixed_noise`).
    ///
    /// # Errors
    /// [`GpError::DimensionMismatch`] when `theta` has neither `d + 2` nor
    /// `d + 3` entries, or as [`Hyperparameters::new`].
    pub fn from_theta(
        kernel: KernelKind,
        dim: usize,
        theta: &[f64],
        fixed_noise: f64,
    ) -> Result<Self, GpError> {
        if theta.len() != dim + 2 && theta.len() != dim + 3 {
            return Err(GpError::DimensionMismatch {
                what: "hyperparameter vector",
                expected: dim + 2,
                got: theta.len(),
            });
        }
        let noise = if theta.len() == dim + 3 {
            theta[dim + 2].exp()
        } else {
            fixed_noise
        };
        Self::new(
            kernel,
            theta[..dim].iter().map(|t| t.exp()).collect(),
            theta[dim].exp(),
            theta[dim + 1],
            noise,
        )
    }

    /// `theta = [log l_1, .., log l_d, log s^2, m]`, plus `log s_n^2` when
    /// `learn_noise` (a zero noise variance maps to `ln(f64::MIN_POSITIVE)`;
    /// clamp to a box before optimising).
    pub fn theta(&self, learn_noise: bool) -> Vec<f64> {
        let mut t: Vec<f64> = self.lengthscales.iter().map(|l| l.ln()).collect();
        t.push(self.signal_variance.ln());
        t.push(self.mean);
        if learn_noise {
            t.push(self.noise_variance.max(f64::MIN_POSITIVE).ln());
        }
        t
    }

    /// The kernel family.
    pub fn kernel(&self) -> KernelKind {
        self.kernel
    }

    /// Lengthscales, one per input.
    pub fn lengthscales(&self) -> &[f64] {
        &self.lengthscales
    }

    /// Signal variance `s^2`.
    pub fn signal_variance(&self) -> f64 {
        self.signal_variance
    }

    /// Constant mean `m`.
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// Homoscedastic noise variance `s_n^2` added to the per-point variances.
    pub fn noise_variance(&self) -> f64 {
        self.noise_variance
    }

    /// Input dimension `d`.
    pub fn dim(&self) -> usize {
        self.lengthscales.len()
    }

    fn ard_kernel(&self) -> Result<ArdKernel, GpError> {
        Ok(ArdKernel::new(
            self.kernel,
            &self.lengthscales,
            self.signal_variance,
        )?)
    }
}

/// What [`Gp::append`] did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AppendInfo {
    /// Whether the factor was extended in `O(n^2)` (else refactored).
    pub incremental: bool,
    /// Jitter of the factor after the append.
    pub jitter: f64,
}

/// A Gaussian process conditioned on data, with fixed hyperparameters.
#[derive(Debug, Clone)]
pub struct Gp {
    data: GpData,
    hyper: Hyperparameters,
    kernel: ArdKernel,
    jitter_policy: JitterPolicy,
    chol: Cholesky,
    residual: Vec<f64>,
    alpha: Vec<f64>,
    lml: f64,
}

/// Covariance `K + Sigma + s_n^2 I` (lower triangle) into `out`.
fn covariance(data: &GpData, kernel: &ArdKernel, noise: f64) -> Mat<f64> {
    let n = data.len();
    let s2 = kernel.signal_variance();
    Mat::from_fn(n, n, |i, j| {
        if i == j {
            s2 + data.noise[i] + noise
        } else if i > j {
            kernel.eval_unchecked(data.point(i), data.point(j))
        } else {
            0.0
        }
    })
}

impl Gp {
    /// Condition a GP with hyperparameters `hyper` on `data` (same units; no
    /// standardisation), factoring with `jitter`.
    ///
    /// # Errors
    /// [`GpError::DimensionMismatch`] when `hyper` and `data` differ in
    /// dimension, [`GpError::Linalg`] when no jitter allowed by `jitter`
    /// makes the covariance positive definite.
    ///
    /// ```
    /// # use hilbo_core::gp::{Gp, GpData, Hyperparameters};
    /// # use hilbo_core::kernel::KernelKind;
    /// # use hilbo_core::linalg::JitterPolicy;
    /// let data = GpData::from_rows(&[vec![0.1], vec![0.7]], &[1.0, 2.0], &[0.01, 0.04])?;
    /// let hp = Hyperparameters::new(KernelKind::SquaredExponential, vec![0.3], 1.0, 1.5, 0.0)?;
    /// let gp = Gp::new(data, &hp, JitterPolicy::default())?;
    /// let p = gp.predict(&[0.1])?;
    /// assert!((p.mean - 1.0).abs() < 0.1 && p.variance < 0.02);
    /// # Ok::<(), hilbo_core::gp::GpError>(())
    /// ```
    pub fn new(
        data: GpData,
        hyper: &Hyperparameters,
        jitter: JitterPolicy,
    ) -> Result<Self, GpError> {
        check_len("lengthscales", data.dim(), hyper.dim())?;
        let kernel = hyper.ard_kernel()?;
        let cov = covariance(&data, &kernel, hyper.noise_variance);
        let chol = Cholesky::factor(cov.as_ref(), &jitter)?;
        let residual: Vec<f64> = data.y.iter().map(|y| y - hyper.mean).collect();
        let mut gp = Self {
            data,
            hyper: hyper.clone(),
            kernel,
            jitter_policy: jitter,
            chol,
            alpha: residual.clone(),
            residual,
            lml: 0.0,
        };
        gp.update_alpha()?;
        Ok(gp)
    }

    fn update_alpha(&mut self) -> Result<(), GpError> {
        self.alpha.clear();
        self.alpha.extend_from_slice(&self.residual);
        self.chol.solve_vec(&mut self.alpha)?;
        let fit: f64 = self
            .residual
            .iter()
            .zip(&self.alpha)
            .map(|(r, a)| r * a)
            .sum();
        let n = self.data.len() as f64;
        self.lml = -0.5 * fit - 0.5 * self.chol.log_det() - 0.5 * n * LN_2PI;
        Ok(())
    }

    /// The training data.
    pub fn data(&self) -> &GpData {
        &self.data
    }

    /// The hyperparameters.
    pub fn hyperparameters(&self) -> &Hyperparameters {
        &self.hyper
    }

    /// Number of observations.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the GP has no observations.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Jitter added to the diagonal of the covariance (0 when none was needed).
    pub fn jitter(&self) -> f64 {
        self.chol.jitter()
    }

    /// The jitter policy used for factorisations.
    pub fn jitter_policy(&self) -> &JitterPolicy {
        &self.jitter_policy
    }

    /// `alpha = C^{-1} (y - m)`.
    pub fn alpha(&self) -> &[f64] {
        &self.alpha
    }

    /// Log marginal likelihood `log p(y | theta)` (eq 1.8 with the per-point
    /// noise and the jitter actually used).
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.lml
    }

    /// Gradient of the log marginal likelihood with respect to
    /// `[log l_1, .., log l_d, log s^2, m]` and, when `learn_noise`,
    /// `log s_n^2` (whose derivative is 0 at `s_n^2 = 0`).
    ///
    /// # Errors
    /// [`GpError::Linalg`] if the covariance cannot be refactored (it could be
    /// at construction, so this is not expected).
    pub fn log_marginal_likelihood_gradient(&self, learn_noise: bool) -> Result<Vec<f64>, GpError> {
        let mut ws = LmlWorkspace::new(
            &self.data,
            self.hyper.kernel,
            learn_noise,
            self.hyper.noise_variance,
            self.jitter_policy,
        )?;
        let theta = if learn_noise && self.hyper.noise_variance <= 0.0 {
            // d/d log s_n^2 at s_n^2 = 0 is 0; evaluate without the term.
            let mut t = self.hyper.theta(false);
            t.push(f64::NEG_INFINITY);
            t
        } else {
            self.hyper.theta(learn_noise)
        };
        let mut grad = vec![0.0; theta.len()];
        ws.value_and_grad(&theta, &mut grad)?;
        Ok(grad)
    }

    /// Add one observation, keeping the hyperparameters, in `O(n^2)` when the
    /// extended covariance is positive definite at the current jitter.
    ///
    /// # Errors
    /// [`GpError`] for a bad point (the GP is unchanged) or a failed
    /// refactorisation.
    pub fn append(
        &mut self,
        x: &[f64],
        y: f64,
        noise_variance: f64,
    ) -> Result<AppendInfo, GpError> {
        check_len("training point", self.data.dim, x.len())?;
        check_point(self.len(), x)?;
        check_observation(self.len(), y, noise_variance)?;
        let c: Vec<f64> = (0..self.len())
            .map(|i| self.kernel.eval_unchecked(self.data.point(i), x))
            .collect();
        let d = self.kernel.signal_variance() + noise_variance + self.hyper.noise_variance;
        let incremental = self.chol.append(&c, d).is_ok();
        self.data.push(x, y, noise_variance)?;
        self.residual.push(y - self.hyper.mean);
        if !incremental {
            let cov = covariance(&self.data, &self.kernel, self.hyper.noise_variance);
            if let Err(e) = self.chol.refactor(cov.as_ref(), &self.jitter_policy) {
                // Restore the previous state before reporting.
                let n = self.len() - 1;
                self.data.x.truncate(n * self.data.dim);
                self.data.y.truncate(n);
                self.data.noise.truncate(n);
                self.residual.truncate(n);
                let cov = covariance(&self.data, &self.kernel, self.hyper.noise_variance);
                self.chol.refactor(cov.as_ref(), &self.jitter_policy)?;
                self.update_alpha()?;
                return Err(e.into());
            }
        }
        self.update_alpha()?;
        Ok(AppendInfo {
            incremental,
            jitter: self.chol.jitter(),
        })
    }

    /// Posterior means of the latent `f` at the training points, in `O(n)`
    /// from `alpha`: with `C = K + D`, `D = diag(sigma_i^2 + s_n^2 + j)`,
    /// `C alpha = y - m` gives `K alpha = y - m - D alpha`, so
    /// `mu(x_i) = m + (K alpha)_i = y_i - D_ii alpha_i` (the same value as
    /// [`Gp::predict`] at `x_i` up to rounding, without the `O(n^3)` of
    /// predicting at all `n` points).
    pub fn training_means(&self) -> Vec<f64> {
        let extra = self.hyper.noise_variance + self.chol.jitter();
        self.data
            .y
            .iter()
            .zip(&self.data.noise)
            .zip(&self.alpha)
            .map(|((y, noise), a)| y - (noise + extra) * a)
            .collect()
    }

    /// `C^{-1} v` in place, with the factor of this model's covariance
    /// (`v` of length `n`).
    pub(crate) fn solve_in_place(&self, v: &mut [f64]) -> Result<(), GpError> {
        check_len("right-hand side", self.len(), v.len())?;
        self.chol.solve_vec(v)?;
        Ok(())
    }

    /// Posterior mean of `f` at `x` and `d mean / dx` into `grad`, without
    /// the variance (`O(n d)`).
    ///
    /// # Errors
    /// [`GpError`] when `x` or `grad` has the wrong length or `x` a
    /// non-finite coordinate.
    pub(crate) fn mean_with_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64, GpError> {
        let d = self.data.dim;
        check_query(x, d)?;
        check_len("mean gradient buffer", d, grad.len())?;
        grad.iter_mut().for_each(|g| *g = 0.0);
        let mut row = vec![0.0; d];
        let mut mean = self.hyper.mean;
        for (i, a) in self.alpha.iter().enumerate() {
            mean += a * self
                .kernel
                .grad_x_unchecked(x, self.data.point(i), &mut row);
            for k in 0..d {
                grad[k] += a * row[k];
            }
        }
        Ok(mean)
    }

    /// Posterior of `f` at `x` with the variance before clamping.
    pub(crate) fn predict_unclamped(&self, x: &[f64]) -> Result<Prediction, GpError> {
        check_query(x, self.data.dim)?;
        let n = self.len();
        let mut v: Vec<f64> = (0..n)
            .map(|i| self.kernel.eval_unchecked(self.data.point(i), x))
            .collect();
        let mean = self.hyper.mean + v.iter().zip(&self.alpha).map(|(k, a)| k * a).sum::<f64>();
        self.chol.solve_lower_vec(&mut v)?;
        let variance = self.kernel.signal_variance() - v.iter().map(|t| t * t).sum::<f64>();
        Ok(Prediction { mean, variance })
    }

    /// Posterior mean and variance of the latent `f` at `x`.
    ///
    /// # Errors
    /// [`GpError`] when `x` has the wrong length or a non-finite coordinate.
    pub fn predict(&self, x: &[f64]) -> Result<Prediction, GpError> {
        let mut p = self.predict_unclamped(x)?;
        p.variance = p.variance.max(0.0);
        Ok(p)
    }

    /// Posterior at `x` with `d mean/dx` and `d variance/dx` (the latter 0
    /// where the variance is clamped at 0).
    ///
    /// # Errors
    /// [`GpError`] when `x` or a buffer has the wrong length or `x` a
    /// non-finite coordinate.
    pub fn predict_with_grad(
        &self,
        x: &[f64],
        d_mean: &mut [f64],
        d_variance: &mut [f64],
    ) -> Result<Prediction, GpError> {
        let d = self.data.dim;
        check_query(x, d)?;
        check_len("mean gradient buffer", d, d_mean.len())?;
        check_len("variance gradient buffer", d, d_variance.len())?;
        let n = self.len();
        let mut v = vec![0.0; n];
        let mut dk = vec![0.0; n * d];
        for i in 0..n {
            v[i] = self
                .kernel
                .grad_x_unchecked(x, self.data.point(i), &mut dk[i * d..(i + 1) * d]);
        }
        let mean = self.hyper.mean + v.iter().zip(&self.alpha).map(|(k, a)| k * a).sum::<f64>();
        self.chol.solve_lower_vec(&mut v)?;
        let raw_variance = self.kernel.signal_variance() - v.iter().map(|t| t * t).sum::<f64>();
        // w = L^{-T} v = C^{-1} k_*
        self.chol.solve_upper_vec(&mut v)?;
        d_mean.iter_mut().for_each(|g| *g = 0.0);
        d_variance.iter_mut().for_each(|g| *g = 0.0);
        for i in 0..n {
            let (a, w) = (self.alpha[i], v[i]);
            let row = &dk[i * d..(i + 1) * d];
            for k in 0..d {
                d_mean[k] += row[k] * a;
                d_variance[k] -= 2.0 * row[k] * w;
            }
        }
        if raw_variance <= 0.0 {
            d_variance.iter_mut().for_each(|g| *g = 0.0);
        }
        Ok(Prediction {
            mean,
            variance: raw_variance.max(0.0),
        })
    }

    /// Posteriors at the `m = out.len()` points stored row-major in `xs`:
    /// one `n x m` cross-covariance matrix and one triangular solve with `m`
    /// right-hand sides.
    ///
    /// # Errors
    /// [`GpError`] when `xs.len() != m * d` or a coordinate is not finite.
    pub fn predict_batch(&self, xs: &[f64], out: &mut [Prediction]) -> Result<(), GpError> {
        let (d, n, m) = (self.data.dim, self.len(), out.len());
        check_len("query buffer", m * d, xs.len())?;
        for (coordinate, &value) in xs.iter().enumerate() {
            if !value.is_finite() {
                return Err(GpError::NonFiniteQuery {
                    coordinate: coordinate % d,
                    value,
                });
            }
        }
        let mut cross = Mat::from_fn(n, m, |i, c| {
            self.kernel
                .eval_unchecked(self.data.point(i), &xs[c * d..(c + 1) * d])
        });
        for (c, o) in out.iter_mut().enumerate() {
            let col = cross.col(c);
            o.mean = self.hyper.mean + (0..n).map(|i| col[i] * self.alpha[i]).sum::<f64>();
        }
        self.chol.solve_lower_in_place(cross.as_mut())?;
        let s2 = self.kernel.signal_variance();
        for (c, o) in out.iter_mut().enumerate() {
            let col = cross.col(c);
            o.variance = (s2 - (0..n).map(|i| col[i] * col[i]).sum::<f64>()).max(0.0);
        }
        Ok(())
    }
}

impl Surrogate for Gp {
    type Error = GpError;

    fn dim(&self) -> usize {
        self.data.dim
    }

    fn predict(&self, x: &[f64]) -> Result<Prediction, GpError> {
        Gp::predict(self, x)
    }

    fn predict_with_grad(
        &self,
        x: &[f64],
        d_mean: &mut [f64],
        d_variance: &mut [f64],
    ) -> Result<Prediction, GpError> {
        Gp::predict_with_grad(self, x, d_mean, d_variance)
    }

    fn predict_batch(&self, xs: &[f64], out: &mut [Prediction]) -> Result<(), GpError> {
        Gp::predict_batch(self, xs, out)
    }
}

mod lml;
pub use lml::LmlWorkspace;

#[cfg(test)]
mod tests;
