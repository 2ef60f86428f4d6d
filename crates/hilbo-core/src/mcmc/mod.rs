//! Fully Bayesian Gaussian-process models by Markov chain Monte Carlo
//! (thesis 1.3, 1.4, eq 1.8-1.10).
//!
//! Instead of the single MAP point of [`crate::fit`], the hyperparameters
//! `theta = [log l_1, .., log l_d, log s^2, m, (log s_n^2)]` are sampled from
//! their posterior `p(theta | y) ∝ p(y | theta) p(theta)` (eq 1.8 without the
//! maximisation) and predictions and acquisitions are averaged over the
//! samples:
//!
//! - [`slice`](mod@slice): univariate slice sampling with stepping out and shrinking
//!   (Neal 2003), applied coordinate by coordinate (as Spearmint does), and
//!   the effective sample size by Geyer's initial monotone sequence;
//! - [`fully_bayesian`]: the hyperparameter chain on standardised outputs
//!   (the same standardisation, priors and box as the MAP fit) and the
//!   integrated acquisition `a(x) = (1/M) sum_k EI_k(x)` (log-mean-exp for
//!   log-EI), each sample with its own incumbent, maximised by the same
//!   [`crate::acquisition::AcquisitionOptimizer`] as the MAP path;
//! - [`student_t`]: the Student-t likelihood (eq 1.9) as a scale mixture of
//!   Gaussians (eq 1.10) sampled by Gibbs steps, after GPstuff's
//!   `lik_gaussiansmt`.
//!
//! Chain settings are given as [`McmcParams`] and checked once into a
//! [`McmcConfig`]; only the checked type runs.
//!
//! # References
//!
//! - R. M. Neal (2003), Slice sampling, *Annals of Statistics* 31(3).
//! - J. Snoek, H. Larochelle and R. P. Adams (2012), Practical Bayesian
//!   optimization of machine learning algorithms, NeurIPS (Spearmint).
//! - C. J. Geyer (1992), Practical Markov chain Monte Carlo, *Statistical
//!   Science* 7(4) (initial monotone sequence estimator).
//! - J. Vanhatalo, P. Jylänki and A. Vehtari (2009), Gaussian process
//!   regression with Student-t likelihood, NeurIPS; GPstuff
//!   `lik_gaussiansmt.m`.

pub mod fully_bayesian;
pub mod slice;
pub mod student_t;

#[cfg(test)]
mod tests;

pub use fully_bayesian::{
    FullyBayesianProposal, HyperSamples, McmcDiagnostics, compute_fully_bayesian,
    fully_bayesian_proposal,
};
pub use slice::{SliceSampler, SliceStats, effective_sample_size};
pub use student_t::{NuSetting, StudentTConfig, StudentTGp, StudentTParams};

use serde::{Deserialize, Serialize};

use crate::acquisition::AcquisitionError;
use crate::fit::FitError;
use crate::gp::GpError;
use crate::linalg::LinalgError;
use crate::optimizer::OptimizerError;
use crate::space::SpaceError;

/// Why a sampler or a fully Bayesian proposal failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum McmcError {
    /// A sampler setting is out of range.
    #[error("MCMC configuration `{field}` = {value} is invalid: must be {allowed}")]
    BadConfig {
        /// Name of the field.
        field: &'static str,
        /// Value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// The log density is not finite where the chain starts.
    #[error("the log posterior density is not finite at the start of the chain ({value})")]
    NonFiniteStart {
        /// The value found.
        value: f64,
    },
    /// A slice could not be shrunk onto an acceptable point.
    #[error(
        "slice sampling of coordinate {coordinate} found no point inside the slice after {shrinks} shrinks"
    )]
    ShrinkFailed {
        /// The coordinate being updated.
        coordinate: usize,
        /// Shrinks made.
        shrinks: usize,
    },
    /// There are no observations to condition on.
    #[error("a fully Bayesian model needs at least one observation")]
    NoData,
    /// The state's model is one the fully Bayesian proposal does not have
    /// (its GP has a constant mean).
    #[error(
        "the fully Bayesian proposal has a constant mean and no prior: {0} needs MAP proposals"
    )]
    UnsupportedModel(&'static str),
    /// The run was cancelled through its flag.
    #[error("the sampler was cancelled")]
    Cancelled,
    /// A proposal came out non-finite or outside the space.
    #[error("the fully Bayesian proposal is invalid: {0}")]
    InvalidProposal(String),
    /// A Gaussian-process operation failed.
    #[error("gp: {0}")]
    Gp(#[from] GpError),
    /// A factorisation failed.
    #[error("linear algebra: {0}")]
    Linalg(#[from] LinalgError),
    /// The MAP fit used for the warm start failed.
    #[error("MAP warm start: {0}")]
    Fit(#[from] FitError),
    /// The integrated acquisition could not be optimised.
    #[error("acquisition: {0}")]
    Acquisition(#[from] AcquisitionError),
    /// The optimiser state could not be used.
    #[error("optimizer: {0}")]
    Optimizer(#[from] OptimizerError),
    /// A point could not be mapped to or from the space.
    #[error("space: {0}")]
    Space(#[from] SpaceError),
}

/// Unchecked chain settings; [`McmcParams::check`] turns them into a
/// [`McmcConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct McmcParams {
    /// Sweeps discarded before the first kept sample (default 64; the chain
    /// starts at the MAP point when one is known, so little burn-in is
    /// needed).
    pub burn_in: usize,
    /// Samples kept, `>= 1` (default 32).
    pub samples: usize,
    /// Sweeps between kept samples, `>= 1` (default 2).
    pub thinning: usize,
    /// Initial slice width `w` in the sampled coordinates (log units for
    /// the positive hyperparameters, standardised units for the mean),
    /// finite and `> 0` (default 1.0).
    pub step_width: f64,
    /// Largest number of stepping-out steps per side and update, `>= 1`
    /// (default 8).
    pub max_step_out: usize,
    /// Seed of the chain's random numbers.
    pub seed: u64,
}

impl Default for McmcParams {
    fn default() -> Self {
        Self {
            burn_in: 64,
            samples: 32,
            thinning: 2,
            step_width: 1.0,
            max_step_out: 8,
            seed: 0,
        }
    }
}

impl McmcParams {
    /// Validate.
    ///
    /// # Errors
    /// [`McmcError::BadConfig`] naming the field: `samples = 0`,
    /// `thinning = 0`, `max_step_out = 0`, or a `step_width` that is not
    /// finite and positive.
    ///
    /// ```
    /// # use hilbo_core::mcmc::McmcParams;
    /// let err = McmcParams { samples: 0, ..McmcParams::default() }.check().unwrap_err();
    /// assert!(err.to_string().contains("`samples`"));
    /// ```
    pub fn check(self) -> Result<McmcConfig, McmcError> {
        let bad = |field, value: f64, allowed| McmcError::BadConfig {
            field,
            value,
            allowed,
        };
        if self.samples < 1 {
            return Err(bad("samples", 0.0, ">= 1"));
        }
        if self.thinning < 1 {
            return Err(bad("thinning", 0.0, ">= 1"));
        }
        if self.max_step_out < 1 {
            return Err(bad("max_step_out", 0.0, ">= 1"));
        }
        if !(self.step_width.is_finite() && self.step_width > 0.0) {
            return Err(bad("step_width", self.step_width, "finite and > 0"));
        }
        Ok(McmcConfig { params: self })
    }
}

/// Checked chain settings (see [`McmcParams`]); the default is
/// `McmcParams::default()`, which is valid.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct McmcConfig {
    params: McmcParams,
}

impl McmcConfig {
    /// The settings.
    pub fn params(&self) -> &McmcParams {
        &self.params
    }

    /// Total sweeps: `burn_in + samples * thinning`.
    pub fn sweeps(&self) -> usize {
        self.params.burn_in + self.params.samples * self.params.thinning
    }

    /// The same settings with another seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.params.seed = seed;
        self
    }

    /// The same settings keeping `samples` samples (`>= 1`).
    ///
    /// # Errors
    /// [`McmcError::BadConfig`] for `samples = 0`.
    pub fn with_samples(self, samples: usize) -> Result<Self, McmcError> {
        McmcParams {
            samples,
            ..self.params
        }
        .check()
    }

    fn slice_sampler(&self, dim: usize) -> SliceSampler {
        SliceSampler::new(vec![self.params.step_width; dim], self.params.max_step_out)
    }
}
