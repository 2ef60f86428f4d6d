//! The ask/tell Bayesian optimiser (thesis Algorithm 1, 1.4).
//!
//! An [`Optimizer`] holds a [`Space`] and the finished evaluations
//! `(x_i, mu_i, sigma_i^2)` told to it. Each evaluation enters the Gaussian
//! process with its own fixed noise variance `s * sigma_i^2` on the diagonal
//! `Sigma` (eq 1.11; `s` is [`OptimizerParams::noise_scale`], default 1).
//!
//! [`Optimizer::ask`]:
//!
//! 1. refits the hyperparameters by MAP (eq 1.8 plus the log prior) when a
//!    refit is due, warm-started from the previous fit (every
//!    [`OptimizerParams::cold_refit_every`]-th refit starts cold instead, so a
//!    poor local optimum is not kept for ever);
//! 2. builds the posterior in the data's units from all data and the current
//!    hyperparameters;
//! 3. takes the incumbent `y* = min_i mu(x_i)`, the lowest posterior mean over
//!    the observed points (1.4: the best observed value may be an outlier);
//! 4. maximises the acquisition (log-EI by default: the same maximiser as EI,
//!    eq 1.7, but numerically usable far from the incumbent) over the unit cube
//!    with quasi-random candidates and multi-start bounded L-BFGS, with the
//!    incumbent as an extra start.
//!
//! After a refit the posterior is factored from scratch (O(n^3 / 3)); each
//! later [`Optimizer::tell`] extends the Cholesky factor by one row
//! ([`Gp::append`], O(n^2)) under the same hyperparameters, until the next
//! refit. A model that has to be rebuilt (after [`Optimizer::from_state`])
//! is built the same way, factored on the `fitted_on` observations of the
//! last fit and extended by the rest, so the next proposal is a pure
//! function of the state returned by [`Optimizer::state`]: a saved and
//! restored optimiser proposes exactly the same point, bit for bit.
//!
//! # References
//! - C. Liu (2018), *Bayesian Optimization of a Wearable Assistive Device
//!   Using an Estimator Stopping Process*, 1.2-1.4.
//! - S. Ament et al. (2023), *Unexpected Improvements to Expected Improvement
//!   for Bayesian Optimization*.

use serde::{Deserialize, Serialize};

use crate::Estimate;
use crate::acquisition::{
    AcquisitionError, AcquisitionFunction, AcquisitionKind, AcquisitionOptimizer,
    AcquisitionOptimizerConfig, Prediction, Surrogate, SurrogateObjective,
};
use crate::basis::{
    BasisColumn, MeanFunction, TILT_BOUND, bowl, bowl_with_grad, gls_weights, tilt, tilt_with_grad,
};
use crate::fit::{FitConfig, FitError, FitParams, FittedGp};
use crate::gp::{Gp, GpData, GpError, Hyperparameters};
use crate::kernel::KernelKind;
use crate::linalg::JitterPolicy;
use crate::prior::{HyperPriors, LengthscalePrior, Prior};
use crate::space::{Space, SpaceError};
use crate::transfer::{
    PopulationPrior, PriorMean, PriorWeighting, TransferError, ranking_weight, residuals,
    weight_posterior,
};

/// Observed points (and half as many quasi-random points) that start the
/// local searches of [`Optimizer::lowest_bound`].
pub const LOWEST_BOUND_STARTS: usize = 6;
/// Quasi-random points scored by [`Optimizer::lowest_bound`].
pub const LOWEST_BOUND_CANDIDATES: usize = 1024;

/// Why the optimiser could not do what was asked.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum OptimizerError {
    /// A configuration value is out of range.
    #[error("optimizer config: `{field}` = {value} is out of range (allowed: {allowed})")]
    BadConfig {
        /// The field.
        field: &'static str,
        /// The value given.
        value: String,
        /// The allowed range.
        allowed: &'static str,
    },
    /// A point is not in the space.
    #[error("point is not in the parameter space: {0}")]
    Space(#[from] SpaceError),
    /// An observed mean is not finite.
    #[error("observed mean must be finite, got {0}")]
    BadMean(f64),
    /// An observed variance is negative or not finite.
    #[error("observed variance must be finite and >= 0, got {0}")]
    BadVariance(f64),
    /// `ask`, `incumbent` or `predict` before any observation.
    #[error("the optimizer has no observations yet: measure the exploration points first")]
    NoData,
    /// The hyperparameter fit failed.
    #[error("hyperparameter fit failed: {0}")]
    Fit(#[from] FitError),
    /// The Gaussian process could not be built or evaluated.
    #[error("Gaussian process: {0}")]
    Gp(#[from] GpError),
    /// The acquisition could not be optimised.
    #[error("acquisition: {0}")]
    Acquisition(#[from] AcquisitionError),
    /// The posterior at a point was not a valid Gaussian (non-finite mean).
    #[error("posterior is not a valid Gaussian: {0}")]
    BadPosterior(#[from] crate::EstimateError),
    /// A saved state is inconsistent.
    #[error("saved optimizer state is inconsistent: {0}")]
    BadState(String),
    /// The population prior could not be built or does not fit the space.
    #[error("prior from earlier subjects: {0}")]
    Prior(#[from] TransferError),
}

mod params;
pub use params::{IncumbentRule, ModelOptions, OptimizerConfig, OptimizerParams};

/// One finished evaluation: the setting and the estimator's belief about
/// its cost.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// The setting, in the space's units.
    pub x: Vec<f64>,
    /// Estimated cost `mu_t`.
    pub mean: f64,
    /// Its variance `sigma_t^2` (before the noise scale).
    pub variance: f64,
}

/// Which computation produced a proposal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum ProposalSource {
    /// MAP hyperparameters (1.3).
    Map,
    /// Acquisition averaged over sampled hyperparameters (1.3, 1.4).
    FullyBayesian {
        /// Number of hyperparameter samples.
        samples: usize,
    },
}

/// The next setting to measure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Proposal {
    /// The setting, in the space's units (always inside the bounds).
    pub x: Vec<f64>,
    /// The acquisition value there (log-EI for the default kind).
    pub acquisition: f64,
    /// The posterior of the latent cost there, in data units.
    pub posterior: Estimate,
    /// The incumbent value `y*` the acquisition improved on.
    pub incumbent_mean: f64,
    /// How many observations the model had.
    pub observations: usize,
    /// Which computation produced it.
    pub source: ProposalSource,
}

/// The best setting so far: the observed point with the lowest posterior
/// mean (thesis 1.4, 3.1).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Incumbent {
    /// Index of the observation.
    pub index: usize,
    /// The setting, in the space's units.
    pub x: Vec<f64>,
    /// Posterior `N(mu*, sigma*^2)` of the latent cost there.
    pub estimate: Estimate,
}

/// Everything needed to rebuild an [`Optimizer`] exactly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimizerState {
    /// The parameter space.
    pub space: Space,
    /// The settings.
    pub params: OptimizerParams,
    /// The observations, in the order told.
    pub observations: Vec<Observation>,
    /// The hyperparameters in use (data units), if a fit has happened.
    pub hyperparameters: Option<Hyperparameters>,
    /// Number of observations the hyperparameters were fitted on.
    pub fitted_on: usize,
    /// Number of refits so far.
    pub refits: usize,
    /// The prior from earlier subjects ([`crate::transfer`]), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<PopulationPrior>,
    /// The prior's weight `s` in use (absent without a prior).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_weight: Option<f64>,
    /// The bowl's weight `c` in use (absent without the bowl,
    /// [`crate::basis`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bowl_weight: Option<f64>,
    /// The shifted bowl's tilt `b` in use (absent without it,
    /// [`crate::basis`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bowl_tilt: Option<Vec<f64>>,
}

/// The hyperparameter fit of an optimiser: what a copy that proposed on
/// its own (beside a session loop, see [`propose_on_state`]) hands back, so
/// the original adopts the fit instead of repeating it
/// ([`Optimizer::adopt_fit`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FitUpdate {
    /// The hyperparameters in use (data units).
    pub hyperparameters: Option<Hyperparameters>,
    /// Number of observations they were fitted on.
    pub fitted_on: usize,
    /// Number of refits so far.
    pub refits: usize,
    /// The prior's weight fitted with them (absent without a prior).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior_weight: Option<f64>,
    /// The bowl's weight fitted with them (absent without the bowl).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bowl_weight: Option<f64>,
    /// The shifted bowl's tilt fitted with them (absent without it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bowl_tilt: Option<Vec<f64>>,
}

/// The MAP proposal on `state`, computed on a rebuilt copy of the
/// optimiser, with the copy's fit. Because the acquisition search is seeded
/// from the settings (and the number of observations), this is the proposal
/// the original would make with [`Optimizer::ask`]; adopting the returned
/// fit leaves the original as if it had asked itself.
///
/// # Errors
/// The errors of [`Optimizer::from_state`] and [`Optimizer::ask`].
pub fn propose_on_state(state: OptimizerState) -> Result<(Proposal, FitUpdate), OptimizerError> {
    let mut opt = Optimizer::from_state(state)?;
    let p = opt.ask()?;
    Ok((p, opt.fit_update()))
}

/// The ask/tell optimiser.
///
/// ```
/// # use hilbo_core::optimizer::{Optimizer, OptimizerConfig};
/// # use hilbo_core::space::Space;
/// let space = Space::from_bounds(&[(0.0, 1.0), (-2.0, 2.0)])?;
/// let mut opt = Optimizer::new(space, OptimizerConfig::default());
/// for (x, y) in [([0.1, 0.0], 3.0), ([0.9, 1.0], 2.0), ([0.5, -1.5], 2.5)] {
///     opt.tell(&x, y, 0.01)?;
/// }
/// let next = opt.ask()?;
/// assert!(opt.space().check(&next.x).is_ok());
/// assert_eq!(opt.incumbent()?.index, 1);
/// # Ok::<(), hilbo_core::optimizer::OptimizerError>(())
/// ```
#[derive(Debug, Clone)]
pub struct Optimizer {
    space: Space,
    config: OptimizerConfig,
    observations: Vec<Observation>,
    unit_x: Vec<Vec<f64>>,
    hyperparameters: Option<Hyperparameters>,
    fitted_on: usize,
    refits: usize,
    model: Option<Gp>,
    acquisition: AcquisitionOptimizer,
    prior: Option<PriorMean>,
    /// `p(u_i)` at every observation (empty without a prior).
    prior_at: Vec<f64>,
    /// The prior's weight `s` (0 without a prior).
    weight: f64,
    /// `q(u_i)` at every observation (empty without the bowl).
    bowl_at: Vec<f64>,
    /// The bowl's weight `c` (0 without the bowl).
    bowl: f64,
    /// The shifted bowl's tilt `b` (empty without it).
    tilt: Vec<f64>,
}

/// The posterior of the latent cost: the model of the residuals plus the
/// weighted prior mean, `s p(x) + g(x)` ([`crate::transfer`]); without a
/// prior, the Gaussian process itself.
#[derive(Debug, Clone, Copy)]
pub struct Posterior<'a> {
    gp: &'a Gp,
    prior: Option<(&'a PriorMean, f64)>,
    /// `p` at the training points.
    prior_at: &'a [f64],
    /// The bowl's weight, if the mean has the bowl.
    bowl: Option<f64>,
    /// `q` at the training points.
    bowl_at: &'a [f64],
    /// The shifted bowl's tilt (empty without it).
    tilt: &'a [f64],
    /// The training points in the unit cube (for the tilt).
    unit_x: &'a [Vec<f64>],
}

impl Posterior<'_> {
    /// The Gaussian process of the residuals (of the costs without a prior).
    pub fn gp(&self) -> &Gp {
        self.gp
    }

    /// The prior's weight `s`, if there is a prior.
    pub fn prior_weight(&self) -> Option<f64> {
        self.prior.map(|(_, s)| s)
    }

    /// Posterior means at the training points, in `O(n)`
    /// ([`Gp::training_means`] plus the weighted prior there).
    pub fn training_means(&self) -> Vec<f64> {
        let mut means = self.gp.training_means();
        if let Some((_, s)) = self.prior {
            for (m, p) in means.iter_mut().zip(self.prior_at) {
                *m += s * p;
            }
        }
        if let Some(c) = self.bowl {
            for (m, q) in means.iter_mut().zip(self.bowl_at) {
                *m += c * q;
            }
        }
        if !self.tilt.is_empty() {
            for (m, u) in means.iter_mut().zip(self.unit_x) {
                *m += tilt(u, self.tilt);
            }
        }
        means
    }
}

impl Surrogate for Posterior<'_> {
    type Error = GpError;

    fn dim(&self) -> usize {
        self.gp.data().dim()
    }

    fn predict(&self, x: &[f64]) -> Result<Prediction, GpError> {
        let mut p = self.gp.predict(x)?;
        if let Some((prior, s)) = self.prior {
            p.mean += s * prior.value(x)?;
        }
        if let Some(c) = self.bowl {
            p.mean += c * bowl(x) + tilt(x, self.tilt);
        }
        Ok(p)
    }

    fn predict_with_grad(
        &self,
        x: &[f64],
        d_mean: &mut [f64],
        d_variance: &mut [f64],
    ) -> Result<Prediction, GpError> {
        let mut p = self.gp.predict_with_grad(x, d_mean, d_variance)?;
        if let Some((prior, s)) = self.prior {
            let mut g = vec![0.0; x.len()];
            p.mean += s * prior.value_with_grad(x, &mut g)?;
            for (d, g) in d_mean.iter_mut().zip(&g) {
                *d += s * g;
            }
        }
        if let Some(c) = self.bowl {
            p.mean += c * bowl_with_grad(x, c, d_mean) + tilt_with_grad(x, self.tilt, d_mean);
        }
        Ok(p)
    }

    fn predict_batch(&self, xs: &[f64], out: &mut [Prediction]) -> Result<(), GpError> {
        self.gp.predict_batch(xs, out)?;
        if let Some((prior, s)) = self.prior {
            let d = self.dim();
            for (i, o) in out.iter_mut().enumerate() {
                o.mean += s * prior.value(&xs[i * d..(i + 1) * d])?;
            }
        }
        if let Some(c) = self.bowl {
            let d = self.dim();
            for (i, o) in out.iter_mut().enumerate() {
                let x = &xs[i * d..(i + 1) * d];
                o.mean += c * bowl(x) + tilt(x, self.tilt);
            }
        }
        Ok(())
    }
}

impl Optimizer {
    /// An optimiser with no observations.
    pub fn new(space: Space, mut config: OptimizerConfig) -> Self {
        let priors = config.params.priors(space.dim());
        config.fit = config.fit.with_priors(priors);
        let acquisition = AcquisitionOptimizer::new(config.acquisition.clone());
        Self {
            space,
            config,
            observations: Vec::new(),
            unit_x: Vec::new(),
            hyperparameters: None,
            fitted_on: 0,
            refits: 0,
            model: None,
            acquisition,
            prior: None,
            prior_at: Vec::new(),
            weight: 0.0,
            bowl_at: Vec::new(),
            bowl: 0.0,
            tilt: Vec::new(),
        }
    }

    /// Whether the mean has the bowl ([`crate::basis`]).
    fn has_bowl(&self) -> bool {
        self.config.params.mean.has_bowl()
    }

    /// Whether the mean has the shifted bowl's tilt ([`crate::basis`]).
    fn has_tilt(&self) -> bool {
        self.config.params.mean == MeanFunction::ShiftedBowl
    }

    /// The bowl's weight `c` in use, if the mean has the bowl.
    pub fn bowl_weight(&self) -> Option<f64> {
        self.has_bowl().then_some(self.bowl)
    }

    /// The shifted bowl's tilt `b` in use, if the mean has it (zeros
    /// before the first fit).
    pub fn bowl_tilt(&self) -> Option<Vec<f64>> {
        self.has_tilt().then(|| self.tilt_or_zeros())
    }

    /// The tilt, zeros before the first fit.
    fn tilt_or_zeros(&self) -> Vec<f64> {
        if self.tilt.is_empty() {
            vec![0.0; self.space.dim()]
        } else {
            self.tilt.clone()
        }
    }

    /// The bowl and the tilt at a unit-cube point (0 without the bowl).
    fn trend(&self, u: &[f64]) -> f64 {
        self.bowl * bowl(u) + tilt(u, &self.tilt)
    }

    /// Use (or, with `None`, stop using) a prior from earlier subjects. The
    /// weight starts at the prior's `weight_mean` and is refitted with the
    /// hyperparameters; the next proposal refits.
    ///
    /// # Errors
    /// [`OptimizerError::BadState`] for a prior of another dimension,
    /// [`OptimizerError::Prior`] if it cannot be built or evaluated.
    pub fn set_prior(&mut self, prior: Option<PopulationPrior>) -> Result<(), OptimizerError> {
        self.model = None;
        self.hyperparameters = None;
        self.fitted_on = 0;
        self.refits = 0;
        let Some(spec) = prior else {
            self.prior = None;
            self.prior_at.clear();
            self.weight = 0.0;
            return Ok(());
        };
        if spec.dim() != self.space.dim() {
            return Err(OptimizerError::BadState(format!(
                "the prior is over {} parameters, the space has {}",
                spec.dim(),
                self.space.dim()
            )));
        }
        let prior = PriorMean::new(spec)?;
        self.prior_at = self
            .unit_x
            .iter()
            .map(|u| prior.value(u))
            .collect::<Result<_, _>>()?;
        self.weight = prior.spec().settings.weight_mean;
        self.prior = Some(prior);
        Ok(())
    }

    /// The prior from earlier subjects, if any.
    pub fn prior(&self) -> Option<&PopulationPrior> {
        self.prior.as_ref().map(PriorMean::spec)
    }

    /// The prior's weight `s` in use, if there is a prior.
    pub fn prior_weight(&self) -> Option<f64> {
        self.prior.as_ref().map(|_| self.weight)
    }

    /// The posterior (refitting first if due): the residual model plus the
    /// weighted prior mean.
    ///
    /// # Errors
    /// As [`Optimizer::model`].
    pub fn posterior(&mut self) -> Result<Posterior<'_>, OptimizerError> {
        self.model()?;
        self.built_posterior()
    }

    fn built_posterior(&self) -> Result<Posterior<'_>, OptimizerError> {
        let gp = self.model.as_ref().ok_or(OptimizerError::NoData)?;
        Ok(Posterior {
            gp,
            prior: self.prior.as_ref().map(|p| (p, self.weight)),
            prior_at: &self.prior_at,
            bowl: self.bowl_weight(),
            bowl_at: &self.bowl_at,
            tilt: &self.tilt,
            unit_x: &self.unit_x,
        })
    }

    /// The parameter space.
    pub fn space(&self) -> &Space {
        &self.space
    }

    /// The settings.
    pub fn config(&self) -> &OptimizerConfig {
        &self.config
    }

    /// The observations, in the order told.
    pub fn observations(&self) -> &[Observation] {
        &self.observations
    }

    /// The hyperparameters in use (data units), once fitted.
    pub fn hyperparameters(&self) -> Option<&Hyperparameters> {
        self.hyperparameters.as_ref()
    }

    /// Add a finished evaluation: the setting `x` (space units), the
    /// estimated cost and its variance.
    ///
    /// # Errors
    /// [`OptimizerError::Space`] for a point outside the space,
    /// [`OptimizerError::BadMean`] or [`OptimizerError::BadVariance`].
    pub fn tell(&mut self, x: &[f64], mean: f64, variance: f64) -> Result<(), OptimizerError> {
        let u = self.space.to_unit(x)?;
        if !mean.is_finite() {
            return Err(OptimizerError::BadMean(mean));
        }
        if !(variance.is_finite() && variance >= 0.0) {
            return Err(OptimizerError::BadVariance(variance));
        }
        let noise = variance * self.config.params.noise_scale;
        let p = match &self.prior {
            Some(prior) => Some(prior.value(&u)?),
            None => None,
        };
        let trend = self.trend(&u);
        if let Some(gp) = self.model.as_mut() {
            // Same hyperparameters until the next refit: extend the factor in
            // O(n^2); a failure only drops the model, which is then rebuilt.
            let y = mean - self.weight * p.unwrap_or(0.0) - trend;
            if gp.append(&u, y, noise).is_err() {
                self.model = None;
            }
        }
        if let Some(p) = p {
            self.prior_at.push(p);
        }
        if self.has_bowl() {
            self.bowl_at.push(bowl(&u));
        }
        self.observations.push(Observation {
            x: x.to_vec(),
            mean,
            variance,
        });
        self.unit_x.push(u);
        Ok(())
    }

    /// The model's data: the observations, less the weighted prior mean
    /// when there is a prior.
    fn data(&self) -> Result<GpData, OptimizerError> {
        let scale = self.config.params.noise_scale;
        let mut y: Vec<f64> = self.observations.iter().map(|o| o.mean).collect();
        if self.prior.is_some() {
            y = residuals(&y, &self.prior_at, self.weight);
        }
        if self.has_bowl() {
            y = residuals(&y, &self.bowl_at, self.bowl);
        }
        if !self.tilt.is_empty() {
            for (y, u) in y.iter_mut().zip(&self.unit_x) {
                *y -= tilt(u, &self.tilt);
            }
        }
        let v: Vec<f64> = self
            .observations
            .iter()
            .map(|o| o.variance * scale)
            .collect();
        Ok(GpData::from_rows(&self.unit_x, &y, &v)?)
    }

    /// Refit the hyperparameters if a refit is due. Returns whether it did.
    fn refit_if_due(&mut self) -> Result<bool, OptimizerError> {
        let n = self.observations.len();
        if n == 0 {
            return Err(OptimizerError::NoData);
        }
        let due = match self.hyperparameters {
            None => true,
            Some(_) => n >= self.fitted_on + self.config.params.refit_every,
        };
        if !due {
            return Ok(false);
        }
        let data = self.data()?;
        let cold = self.refits % self.config.params.cold_refit_every == 0;
        // A population prior may centre the lengthscales on the earlier
        // people's ([`crate::transfer::PriorLengthscales`]).
        let modes = self
            .prior
            .as_ref()
            .and_then(|p| p.spec().lengthscale_modes());
        let shifted;
        let fit_config = match modes {
            None => &self.config.fit,
            Some(m) => {
                shifted = self.config.fit.clone().with_lengthscale_modes(Some(m));
                &shifted
            }
        };
        let fitted = match (&self.hyperparameters, cold) {
            (Some(h), false) => FittedGp::fit_warm(data.clone(), fit_config, h)?,
            _ => FittedGp::fit(data.clone(), fit_config)?,
        };
        let mut h = fitted.hyperparameters().clone();
        if self.has_bowl() {
            // Kernel fitted on the residuals under the last weights; then
            // the weights and the constant by their closed form under it.
            let gp = Gp::new(data, &h, JitterPolicy::default())?;
            let y: Vec<f64> = self.observations.iter().map(|o| o.mean).collect();
            let tilt_values: Vec<Vec<f64>> = if self.has_tilt() {
                (0..self.space.dim())
                    .map(|k| self.unit_x.iter().map(|u| u[k] - 0.5).collect())
                    .collect()
            } else {
                Vec::new()
            };
            let mut columns = Vec::with_capacity(2 + tilt_values.len());
            if let Some(prior) = &self.prior {
                let st = &prior.spec().settings;
                columns.push(BasisColumn {
                    values: &self.prior_at,
                    prior: Some((st.weight_mean, st.weight_sd)),
                    lower: 0.0,
                    upper: crate::transfer::MAX_WEIGHT,
                    fallback: st.weight_mean,
                });
            }
            columns.push(BasisColumn {
                values: &self.bowl_at,
                prior: None,
                lower: 0.0,
                upper: f64::INFINITY,
                fallback: 0.0,
            });
            let (m, w) = if tilt_values.is_empty() {
                gls_weights(&gp, &y, &columns)?
            } else {
                // The tilt with the constant, c and a prior's weight, all
                // flat; the tilt then held to |b_k| <= TILT_BOUND c and the
                // others solved again with it fixed.
                let n_fixed = columns.len();
                for values in &tilt_values {
                    columns.push(BasisColumn {
                        values,
                        prior: None,
                        lower: f64::NEG_INFINITY,
                        upper: f64::INFINITY,
                        fallback: 0.0,
                    });
                }
                let (_, mut joint) = gls_weights(&gp, &y, &columns)?;
                let b = joint.split_off(n_fixed);
                let c = TILT_BOUND * joint[n_fixed - 1].max(0.0);
                let b: Vec<f64> = b.iter().map(|b| b.clamp(-c, c)).collect();
                let y_less: Vec<f64> = y
                    .iter()
                    .zip(&self.unit_x)
                    .map(|(y, u)| y - tilt(u, &b))
                    .collect();
                columns.truncate(n_fixed);
                let (m, w) = gls_weights(&gp, &y_less, &columns)?;
                // The re-solved c may be smaller than the first: the tilt
                // is held to the bound of the c in use (0 with c = 0).
                let c = TILT_BOUND * w[n_fixed - 1].max(0.0);
                self.tilt = b.iter().map(|b| b.clamp(-c, c)).collect();
                (m, w)
            };
            let (m, w) = match &self.prior {
                Some(prior) if prior.spec().settings.weighting == PriorWeighting::Ranking => {
                    // The own model is the bowl (and the tilt) without the
                    // prior; the prior's weight is scaled by how much better
                    // it ranks the person's data, the rest solved again with
                    // the prior's part fixed.
                    let y_less: Vec<f64> = y
                        .iter()
                        .zip(&self.unit_x)
                        .map(|(y, u)| y - tilt(u, &self.tilt))
                        .collect();
                    let bowl_column = [columns[columns.len() - 1]];
                    let (m0, w0) = gls_weights(&gp, &y_less, &bowl_column)?;
                    let own: Vec<f64> = self
                        .bowl_at
                        .iter()
                        .zip(&self.unit_x)
                        .map(|(q, u)| m0 + w0[0] * q + tilt(u, &self.tilt))
                        .collect();
                    let f = ranking_weight(&gp, &y, &own, &self.prior_at, self.ranking_seed())?;
                    let s = w[0] * f;
                    let y_fixed: Vec<f64> = y_less
                        .iter()
                        .zip(&self.prior_at)
                        .map(|(y, p)| y - s * p)
                        .collect();
                    let (m, wb) = gls_weights(&gp, &y_fixed, &bowl_column)?;
                    let c = TILT_BOUND * wb[0].max(0.0);
                    for b in &mut self.tilt {
                        *b = b.clamp(-c, c);
                    }
                    (m, vec![s, wb[0]])
                }
                _ => (m, w),
            };
            if self.prior.is_some() {
                self.weight = w[0];
            }
            self.bowl = w[w.len() - 1];
            // With every weight at 0 the fitted constant is kept, as for
            // the prior alone: the model is then the constant-mean model.
            if self.bowl > 0.0 || (self.prior.is_some() && self.weight > 0.0) {
                h = crate::transfer::with_mean(&h, m)?;
            }
        } else if let Some(prior) = &self.prior {
            // Kernel fitted on the residuals under the last weight; then the
            // weight and the constant by their closed form under that kernel.
            let gp = Gp::new(data, &h, JitterPolicy::default())?;
            let y: Vec<f64> = self.observations.iter().map(|o| o.mean).collect();
            let (m, s) = weight_posterior(&gp, &y, &self.prior_at, &prior.spec().settings)?;
            let (m, s) = if prior.spec().settings.weighting == PriorWeighting::Ranking {
                // The own model is the constant; the weight scaled by how
                // much better the prior ranks the person's data, the
                // constant solved again with the prior's part fixed.
                let (m0, _) = gls_weights(&gp, &y, &[])?;
                let own = vec![m0; y.len()];
                let f = ranking_weight(&gp, &y, &own, &self.prior_at, self.ranking_seed())?;
                let s = s * f;
                let (m, _) = gls_weights(&gp, &residuals(&y, &self.prior_at, s), &[])?;
                (m, s)
            } else {
                (m, s)
            };
            self.weight = s;
            // At s = 0 the fitted constant is kept: it is the same value up
            // to the fit's tolerance, and the model is then exactly the
            // no-prior model.
            if s > 0.0 {
                h = crate::transfer::with_mean(&h, m)?;
            }
        }
        self.hyperparameters = Some(h);
        self.fitted_on = n;
        self.refits += 1;
        self.model = None;
        Ok(true)
    }

    /// The seed of a refit's [`ranking_weight`]: the optimiser's seed and
    /// the number of observations, so a refit is a pure function of the
    /// state.
    fn ranking_seed(&self) -> u64 {
        let n = self.observations.len() as u64;
        self.config.params.seed ^ n.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15)
    }

    /// The posterior model on all data (refitting first if due).
    ///
    /// # Errors
    /// [`OptimizerError::NoData`], or a fit or GP error.
    pub fn model(&mut self) -> Result<&Gp, OptimizerError> {
        self.refit_if_due()?;
        if self.model.is_none() {
            self.model = Some(self.build_model()?);
        }
        self.model.as_ref().ok_or(OptimizerError::NoData)
    }

    /// The posterior model built the way a live optimiser builds it: factored
    /// on the `fitted_on` observations the hyperparameters were fitted on,
    /// then extended by one row per later observation ([`Gp::append`]). The
    /// result depends on the state only, so a restored optimiser has the same
    /// model, bit for bit, as the one it was saved from.
    fn build_model(&self) -> Result<Gp, OptimizerError> {
        let h = self
            .hyperparameters
            .as_ref()
            .ok_or(OptimizerError::NoData)?;
        let data = self.data()?;
        let base = self.fitted_on.clamp(1, data.len());
        let dim = data.dim();
        let head = GpData::new(
            data.inputs()[..base * dim].to_vec(),
            dim,
            data.observations()[..base].to_vec(),
            data.noise_variances()[..base].to_vec(),
        )?;
        let mut gp = Gp::new(head, h, JitterPolicy::default())?;
        for i in base..data.len() {
            gp.append(
                data.point(i),
                data.observations()[i],
                data.noise_variances()[i],
            )?;
        }
        Ok(gp)
    }

    /// Posterior of the latent cost at `x` (space units).
    ///
    /// # Errors
    /// [`OptimizerError::Space`], [`OptimizerError::NoData`], or a model error.
    pub fn predict(&mut self, x: &[f64]) -> Result<Estimate, OptimizerError> {
        let u = self.space.to_unit(x)?;
        let p = self.posterior()?.predict(&u)?;
        estimate_from(p)
    }

    /// The incumbent: the observed setting with the lowest posterior mean.
    ///
    /// # Errors
    /// [`OptimizerError::NoData`], or a model error.
    pub fn incumbent(&mut self) -> Result<Incumbent, OptimizerError> {
        let (index, p) = self.incumbent_prediction()?;
        Ok(Incumbent {
            index,
            x: self.observations[index].x.clone(),
            estimate: estimate_from(p)?,
        })
    }

    /// The incumbent under [`OptimizerParams::incumbent`]: the means at all
    /// observed points in `O(n)` ([`Gp::training_means`]), then the full
    /// posterior at the lowest mean only or, for a penalised choice, at the
    /// points in order of their means until no further one can win (a point
    /// with `mu_i >= min_j (mu_j + kappa s_j)` cannot).
    fn incumbent_prediction(&mut self) -> Result<(usize, Prediction), OptimizerError> {
        let (best, p) = self.lowest_mean_prediction()?;
        let IncumbentRule::Penalised { kappa } = self.config.params.incumbent else {
            return Ok((best, p));
        };
        let model = self.built_posterior()?;
        let means = model.training_means();
        let mut order: Vec<usize> = (0..means.len()).collect();
        order.sort_by(|a, b| means[*a].total_cmp(&means[*b]));
        let score = |p: &Prediction| p.mean + kappa * p.variance.max(0.0).sqrt();
        let (mut chosen, mut chosen_p) = (best, p);
        let mut bound = score(&chosen_p);
        for &i in &order {
            if means[i] >= bound {
                break;
            }
            if i == best {
                continue;
            }
            let q = model.predict(&self.unit_x[i])?;
            if score(&q) < bound {
                bound = score(&q);
                chosen = i;
                chosen_p = q;
            }
        }
        Ok((chosen, chosen_p))
    }

    /// The observed point of lowest posterior mean and its posterior.
    fn lowest_mean_prediction(&mut self) -> Result<(usize, Prediction), OptimizerError> {
        self.model()?;
        let model = self.built_posterior()?;
        let means = model.training_means();
        let mut best = 0;
        for (i, m) in means.iter().enumerate() {
            if *m < means[best] {
                best = i;
            }
        }
        let p = model.predict(&self.unit_x[best])?;
        Ok((best, p))
    }

    /// Propose the next setting by maximising the acquisition under the MAP
    /// hyperparameters.
    ///
    /// # Errors
    /// [`OptimizerError::NoData`] before the first observation, or a fit,
    /// model or acquisition error. Never returns a point outside the space.
    pub fn ask(&mut self) -> Result<Proposal, OptimizerError> {
        let (index, best) = self.lowest_mean_prediction()?;
        let starts = if self.config.params.incumbent_start {
            vec![self.unit_x[index].clone()]
        } else {
            Vec::new()
        };
        if self.config.params.fresh_candidates {
            let n = self.observations.len() as u64;
            let mixed = (n.wrapping_add(1)).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            self.acquisition
                .set_seed(self.config.params.seed ^ (mixed >> 32));
        }
        let kind = self.config.params.acquisition;
        let function = AcquisitionFunction::new(kind, best.mean)?;
        // Field by field, so that the acquisition optimiser stays mutable.
        let gp = Posterior {
            gp: self.model.as_ref().ok_or(OptimizerError::NoData)?,
            prior: self.prior.as_ref().map(|p| (p, self.weight)),
            prior_at: &self.prior_at,
            bowl: self.bowl_weight(),
            bowl_at: &self.bowl_at,
            tilt: &self.tilt,
            unit_x: &self.unit_x,
        };
        let mut objective = SurrogateObjective::new(&gp, function)?;
        let optimum = self.acquisition.optimize(&mut objective, &starts)?;
        let x = self.space.from_unit(&optimum.x)?;
        Ok(Proposal {
            x,
            acquisition: optimum.value,
            posterior: estimate_from(optimum.prediction)?,
            incumbent_mean: best.mean,
            observations: self.observations.len(),
            source: ProposalSource::Map,
        })
    }

    /// The setting of lowest `mu(x) + kappa sigma(x)` anywhere in the space
    /// (not only at observed points), with the posterior there.
    ///
    /// The posterior mean pools every noisy evaluation near a setting, so
    /// its minimiser can be better than any single evaluated setting; the
    /// penalty `kappa >= 0` keeps it where the model is sure (`kappa = 0`:
    /// the posterior-mean minimiser). Bounded L-BFGS on the unit cube from
    /// the [`LOWEST_BOUND_STARTS`] observed points of lowest score and the
    /// best of [`LOWEST_BOUND_CANDIDATES`] seeded Sobol points; the result is
    /// never worse than the best observed point's score.
    ///
    /// # Errors
    /// [`OptimizerError::NoData`], [`OptimizerError::BadConfig`] for a
    /// negative or non-finite `kappa`, or a model error.
    pub fn lowest_bound(&mut self, kappa: f64) -> Result<(Vec<f64>, Estimate), OptimizerError> {
        if !(kappa.is_finite() && kappa >= 0.0) {
            return Err(OptimizerError::BadConfig {
                field: "kappa",
                value: kappa.to_string(),
                allowed: "finite and >= 0",
            });
        }
        let seed = self.config.params.seed;
        let dim = self.space.dim();
        let unit_x = self.unit_x.clone();
        self.model()?;
        let gp = self.built_posterior()?;
        let score = |p: &Prediction| p.mean + kappa * p.variance.max(0.0).sqrt();
        let mut starts: Vec<(f64, Vec<f64>)> = Vec::with_capacity(unit_x.len() + 4);
        for u in &unit_x {
            starts.push((score(&gp.predict(u)?), u.clone()));
        }
        starts.sort_by(|a, b| a.0.total_cmp(&b.0));
        starts.truncate(LOWEST_BOUND_STARTS);
        let mut random: Vec<(f64, Vec<f64>)> = Vec::new();
        for u in crate::design::sobol(LOWEST_BOUND_CANDIDATES, dim, seed ^ 0x4c42) {
            random.push((score(&gp.predict(&u)?), u));
        }
        random.sort_by(|a, b| a.0.total_cmp(&b.0));
        starts.extend(random.into_iter().take(LOWEST_BOUND_STARTS / 2));
        let (lower, upper) = (vec![0.0; dim], vec![1.0; dim]);
        let mut best = starts[0].clone();
        let (mut dm, mut dv) = (vec![0.0; dim], vec![0.0; dim]);
        for (_, u0) in &starts {
            let objective = |u: &[f64], g: &mut [f64]| -> f64 {
                match gp.predict_with_grad(u, &mut dm, &mut dv) {
                    Ok(p) => {
                        let sd = p.variance.max(0.0).sqrt();
                        for k in 0..g.len() {
                            g[k] = dm[k]
                                + if sd > 1e-12 {
                                    kappa * dv[k] / (2.0 * sd)
                                } else {
                                    0.0
                                };
                        }
                        p.mean + kappa * sd
                    }
                    Err(_) => f64::NAN,
                }
            };
            if let Ok(m) = crate::optim::minimize_box(
                objective,
                u0,
                &lower,
                &upper,
                &crate::optim::LbfgsbConfig::default(),
            ) {
                if m.value < best.0 {
                    best = (m.value, m.x);
                }
            }
        }
        let p = gp.predict(&best.1)?;
        Ok((self.space.from_unit(&best.1)?, estimate_from(p)?))
    }

    /// The current hyperparameter fit.
    pub fn fit_update(&self) -> FitUpdate {
        FitUpdate {
            hyperparameters: self.hyperparameters.clone(),
            fitted_on: self.fitted_on,
            refits: self.refits,
            prior_weight: self.prior_weight(),
            bowl_weight: self.bowl_weight(),
            bowl_tilt: self.bowl_tilt(),
        }
    }

    /// Take over a fit made by a copy of this optimiser on the same
    /// observations ([`propose_on_state`]). A fit that is not newer than
    /// this one is ignored; otherwise the model is rebuilt from the adopted
    /// hyperparameters when next needed.
    ///
    /// # Errors
    /// [`OptimizerError::BadState`] when the fit claims more observations
    /// than are stored or has lengthscales of another dimension.
    pub fn adopt_fit(&mut self, fit: FitUpdate) -> Result<(), OptimizerError> {
        if fit.refits <= self.refits {
            return Ok(());
        }
        if fit.fitted_on > self.observations.len() {
            return Err(OptimizerError::BadState(format!(
                "fitted on {} observations but only {} are stored",
                fit.fitted_on,
                self.observations.len()
            )));
        }
        if let Some(h) = &fit.hyperparameters {
            if h.dim() != self.space.dim() {
                return Err(OptimizerError::BadState(format!(
                    "hyperparameters have {} lengthscales for a {}-dimensional space",
                    h.dim(),
                    self.space.dim()
                )));
            }
        }
        if self.prior.is_some() != fit.prior_weight.is_some() {
            return Err(OptimizerError::BadState(
                "the fit and the optimiser disagree on whether there is a prior".into(),
            ));
        }
        self.hyperparameters = fit.hyperparameters;
        self.fitted_on = fit.fitted_on;
        self.refits = fit.refits;
        if self.has_bowl() != fit.bowl_weight.is_some() {
            return Err(OptimizerError::BadState(
                "the fit and the optimiser disagree on whether the mean has the bowl".into(),
            ));
        }
        if let Some(s) = fit.prior_weight {
            self.weight = s;
        }
        if self.has_tilt() != fit.bowl_tilt.is_some() {
            return Err(OptimizerError::BadState(
                "the fit and the optimiser disagree on whether the bowl is shifted".into(),
            ));
        }
        if let Some(c) = fit.bowl_weight {
            self.bowl = c;
        }
        if let Some(b) = fit.bowl_tilt {
            self.tilt = b;
        }
        self.model = None;
        Ok(())
    }

    /// Everything needed to rebuild this optimiser exactly.
    pub fn state(&self) -> OptimizerState {
        OptimizerState {
            space: self.space.clone(),
            params: self.config.params.clone(),
            observations: self.observations.clone(),
            hyperparameters: self.hyperparameters.clone(),
            fitted_on: self.fitted_on,
            refits: self.refits,
            prior: self.prior().cloned(),
            prior_weight: self.prior_weight(),
            bowl_weight: self.bowl_weight(),
            bowl_tilt: self.bowl_tilt(),
        }
    }

    /// Rebuild an optimiser from [`Optimizer::state`].
    ///
    /// # Errors
    /// [`OptimizerError::BadConfig`] for bad params,
    /// [`OptimizerError::BadState`] for an inconsistent state, or the
    /// errors of [`Optimizer::tell`] for a bad observation.
    pub fn from_state(state: OptimizerState) -> Result<Self, OptimizerError> {
        let config = state.params.check()?;
        let mut opt = Optimizer::new(state.space, config);
        let has_prior = state.prior.is_some();
        opt.set_prior(state.prior)?;
        if has_prior != state.prior_weight.is_some() {
            return Err(OptimizerError::BadState(
                "a prior needs its weight and a weight its prior".into(),
            ));
        }
        if let Some(s) = state.prior_weight {
            if !(s.is_finite() && (0.0..=crate::transfer::MAX_WEIGHT).contains(&s)) {
                return Err(OptimizerError::BadState(format!(
                    "prior weight {s} is not in [0, 3]"
                )));
            }
            opt.weight = s;
        }
        if opt.has_bowl() != state.bowl_weight.is_some() {
            return Err(OptimizerError::BadState(
                "a mean with the bowl needs its weight and a weight the bowl".into(),
            ));
        }
        if let Some(c) = state.bowl_weight {
            if !(c.is_finite() && c >= 0.0) {
                return Err(OptimizerError::BadState(format!(
                    "bowl weight {c} is not finite and >= 0"
                )));
            }
            opt.bowl = c;
        }
        if opt.has_tilt() != state.bowl_tilt.is_some() {
            return Err(OptimizerError::BadState(
                "a shifted bowl needs its tilt and a tilt the shifted bowl".into(),
            ));
        }
        if let Some(b) = state.bowl_tilt {
            let c = TILT_BOUND * opt.bowl;
            if b.len() != opt.space.dim() || b.iter().any(|b| !(b.is_finite() && b.abs() <= c)) {
                return Err(OptimizerError::BadState(format!(
                    "the bowl's tilt needs {} finite entries within +-{c} ({TILT_BOUND} times the bowl's weight)",
                    opt.space.dim()
                )));
            }
            opt.tilt = b;
        }
        for o in &state.observations {
            opt.tell(&o.x, o.mean, o.variance)?;
        }
        if state.fitted_on > opt.observations.len() {
            return Err(OptimizerError::BadState(format!(
                "fitted on {} observations but only {} are stored",
                state.fitted_on,
                opt.observations.len()
            )));
        }
        if let Some(h) = &state.hyperparameters {
            if h.dim() != opt.space.dim() {
                return Err(OptimizerError::BadState(format!(
                    "hyperparameters have {} lengthscales for a {}-dimensional space",
                    h.dim(),
                    opt.space.dim()
                )));
            }
        }
        opt.hyperparameters = state.hyperparameters;
        opt.fitted_on = state.fitted_on;
        opt.refits = state.refits;
        Ok(opt)
    }
}

fn estimate_from(p: Prediction) -> Result<Estimate, OptimizerError> {
    Ok(Estimate::new(p.mean, p.variance.max(0.0))?)
}

#[cfg(test)]
mod tests;
