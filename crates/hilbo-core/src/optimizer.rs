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
use crate::fit::{FitConfig, FitError, FitParams, FittedGp};
use crate::gp::{Gp, GpData, GpError, Hyperparameters};
use crate::kernel::KernelKind;
use crate::linalg::JitterPolicy;
use crate::prior::{HyperPriors, LengthscalePrior, Prior};
use crate::space::{Space, SpaceError};
use crate::transfer::{PopulationPrior, PriorMean, TransferError, residuals, weight_posterior};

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

/// Unchecked optimiser settings (serde, for TOML and JSON);
/// [`OptimizerParams::check`] turns them into an [`OptimizerConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimizerParams {
    /// Kernel family (default Matérn 5/2).
    pub kernel: KernelKind,
    /// Acquisition function (default log-EI with `xi = 0`).
    pub acquisition: AcquisitionKind,
    /// Learn a homoscedastic noise variance besides the fixed per-point ones
    /// (default `false`, the thesis's model eq 1.11).
    pub learn_noise: bool,
    /// Scale `s` of the told variances on the GP diagonal, `> 0` (default 1).
    pub noise_scale: f64,
    /// Refit the hyperparameters after every `refit_every` new observations,
    /// `>= 1` (default 1: every ask after new data).
    pub refit_every: usize,
    /// Every `cold_refit_every`-th refit starts from scratch rather than
    /// from the previous fit, `>= 1` (default 10; 1 = always cold).
    pub cold_refit_every: usize,
    /// L-BFGS runs of a cold fit, `>= 1` (default 2).
    pub fit_restarts: usize,
    /// Extra scored starts of a warm fit (default 0).
    pub warm_restarts: usize,
    /// Quasi-random candidates scored before the local searches, `>= 1`
    /// (default 2048).
    pub candidates: usize,
    /// Local searches from the best candidates, `1..=candidates` (default 10).
    pub restarts: usize,
    /// Seed of the quasi-random sequences (fit starts, candidates).
    pub seed: u64,
    /// Prior on the lengthscales (default `gamma`, `Gamma(3, 6)`;
    /// `dimension_scaled` is BoTorch's current default).
    pub lengthscale_prior: LengthscalePrior,
    /// Prior on the signal variance of the standardised outputs (default
    /// `LogNormal(0, 1)`).
    pub signal_variance_prior: Prior,
    /// Start a local acquisition search at the incumbent besides the best
    /// candidates (default `true`).
    pub incumbent_start: bool,
    /// Draw a new quasi-random candidate set at every proposal (seeded from
    /// `seed` and the number of observations, so a proposal stays a pure
    /// function of the state) instead of reusing one set (default `false`).
    pub fresh_candidates: bool,
    /// How the incumbent (the recommended setting, and what the stopping
    /// rules compare with) is chosen among the observed points (default
    /// `posterior_mean`).
    pub incumbent: IncumbentRule,
}

/// The GP model, acquisition search and incumbent of a proposer, the part of
/// [`OptimizerParams`] that the simulations (`[model]` of a simulation
/// config) and live sessions (`[model]` of the experiment config) vary; the
/// default is the thesis's model ([`ModelOptions::thesis`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ModelOptions {
    /// Kernel family (thesis: Matérn 5/2).
    pub kernel: KernelKind,
    /// Lengthscale prior (thesis: `Gamma(3, 6)`).
    pub lengthscale_prior: LengthscalePrior,
    /// `sigma` of the `LogNormal(0, sigma)` signal-variance prior on
    /// standardised outputs, `> 0` (thesis: 1).
    pub signal_prior_sigma: f64,
    /// Learn a homoscedastic noise on top of the per-point variances
    /// (thesis: no).
    pub learn_noise: bool,
    /// Start a local acquisition search at the incumbent (thesis: yes).
    pub incumbent_start: bool,
    /// New acquisition candidates at every proposal (thesis: one set).
    pub fresh_candidates: bool,
    /// The incumbent rule (thesis: lowest posterior mean).
    pub incumbent: IncumbentRule,
}

impl Default for ModelOptions {
    fn default() -> Self {
        Self::thesis()
    }
}

impl ModelOptions {
    /// The thesis's model: Matérn 5/2, `Gamma(3, 6)` lengthscales,
    /// `LogNormal(0, 1)` signal variance, no learned noise, a local search
    /// from the incumbent, one candidate set, the lowest posterior mean as
    /// incumbent.
    pub fn thesis() -> Self {
        Self {
            kernel: KernelKind::Matern52,
            lengthscale_prior: LengthscalePrior::Gamma,
            signal_prior_sigma: 1.0,
            learn_noise: false,
            incumbent_start: true,
            fresh_candidates: false,
            incumbent: IncumbentRule::PosteriorMean,
        }
    }

    /// Whether these are the thesis's settings.
    pub fn is_thesis(&self) -> bool {
        *self == Self::thesis()
    }

    /// The settings that differ from the thesis's, as an id suffix:
    /// `-se` / `-m32` / `-m12` (kernel), `-lsd` (dimension-scaled
    /// lengthscale prior), `-sv0.1` (signal prior sigma), `-noise`,
    /// `-noinc` (no search from the incumbent), `-fresh` (fresh candidates),
    /// `-pen1` (penalised incumbent, `kappa = 1`).
    pub fn suffix(&self) -> String {
        let t = Self::thesis();
        let mut id = String::new();
        if self.kernel != t.kernel {
            id.push_str(match self.kernel {
                KernelKind::SquaredExponential => "-se",
                KernelKind::Matern32 => "-m32",
                KernelKind::Matern12 => "-m12",
                KernelKind::Matern52 => "-m52",
            });
        }
        if self.lengthscale_prior != t.lengthscale_prior {
            id.push_str("-lsd");
        }
        if self.signal_prior_sigma != t.signal_prior_sigma {
            id.push_str(&format!("-sv{}", self.signal_prior_sigma));
        }
        if self.learn_noise {
            id.push_str("-noise");
        }
        if !self.incumbent_start {
            id.push_str("-noinc");
        }
        if self.fresh_candidates {
            id.push_str("-fresh");
        }
        if let IncumbentRule::Penalised { kappa } = self.incumbent {
            id.push_str(&format!("-pen{kappa}"));
        }
        id
    }

    /// Set these fields of `params`.
    ///
    /// # Errors
    /// [`OptimizerError::BadConfig`] for a signal prior sigma that is not
    /// finite and positive.
    pub fn apply(&self, params: &mut OptimizerParams) -> Result<(), OptimizerError> {
        params.kernel = self.kernel;
        params.lengthscale_prior = self.lengthscale_prior;
        params.signal_variance_prior =
            Prior::log_normal(0.0, self.signal_prior_sigma).map_err(|_| {
                OptimizerError::BadConfig {
                    field: "model.signal_prior_sigma",
                    value: self.signal_prior_sigma.to_string(),
                    allowed: "finite and > 0",
                }
            })?;
        params.learn_noise = self.learn_noise;
        params.incumbent_start = self.incumbent_start;
        params.fresh_candidates = self.fresh_candidates;
        params.incumbent = self.incumbent;
        Ok(())
    }
}

/// How the incumbent is chosen among the observed points `x_i`, with
/// posterior `N(mu_i, s_i^2)` of the latent cost.
///
/// - `posterior_mean`: `argmin mu_i` (thesis 1.4);
/// - `penalised`: `argmin mu_i + kappa s_i`, `kappa >= 0`: a point measured
///   briefly (large `s_i`) must look better by `kappa` posterior standard
///   deviations than a well-measured one to be recommended, a lower
///   confidence bound on the cost (upper bound on the benefit).
///
/// The acquisition always improves on the lowest posterior mean.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum IncumbentRule {
    /// Lowest posterior mean.
    #[default]
    PosteriorMean,
    /// Lowest `mu_i + kappa s_i`.
    Penalised {
        /// `kappa >= 0`.
        kappa: f64,
    },
}

impl Default for OptimizerParams {
    fn default() -> Self {
        Self {
            kernel: KernelKind::Matern52,
            acquisition: AcquisitionKind::default(),
            learn_noise: false,
            noise_scale: 1.0,
            refit_every: 1,
            cold_refit_every: 10,
            fit_restarts: 2,
            warm_restarts: 0,
            candidates: 2048,
            restarts: 10,
            seed: 0,
            lengthscale_prior: LengthscalePrior::Gamma,
            signal_variance_prior: HyperPriors::default().signal_variance,
            incumbent_start: true,
            fresh_candidates: false,
            incumbent: IncumbentRule::PosteriorMean,
        }
    }
}

impl OptimizerParams {
    /// Validate.
    ///
    /// # Errors
    /// [`OptimizerError::BadConfig`] naming the field and its allowed range.
    pub fn check(self) -> Result<OptimizerConfig, OptimizerError> {
        let bad = |field, value: String, allowed| OptimizerError::BadConfig {
            field,
            value,
            allowed,
        };
        if !(self.noise_scale.is_finite() && self.noise_scale > 0.0) {
            return Err(bad(
                "noise_scale",
                self.noise_scale.to_string(),
                "finite and > 0",
            ));
        }
        if self.refit_every < 1 {
            return Err(bad("refit_every", "0".into(), ">= 1"));
        }
        if self.cold_refit_every < 1 {
            return Err(bad("cold_refit_every", "0".into(), ">= 1"));
        }
        if self.fit_restarts < 1 {
            return Err(bad("fit_restarts", "0".into(), ">= 1"));
        }
        self.acquisition.validate()?;
        if let IncumbentRule::Penalised { kappa } = self.incumbent
            && !(kappa.is_finite() && kappa >= 0.0)
        {
            return Err(bad("incumbent.kappa", kappa.to_string(), "finite and >= 0"));
        }
        let acquisition = AcquisitionOptimizerConfig::new(
            self.candidates,
            self.restarts,
            self.seed,
            AcquisitionOptimizerConfig::default().lbfgs().clone(),
        )?;
        let fit = FitParams {
            kernel: self.kernel,
            learn_noise: self.learn_noise,
            restarts: self.fit_restarts,
            warm_restarts: self.warm_restarts,
            seed: self.seed,
            ..FitParams::default()
        }
        .check()?;
        Ok(OptimizerConfig {
            params: self,
            fit,
            acquisition,
        })
    }

    /// The hyperparameter priors for a `dim`-dimensional space.
    pub fn priors(&self, dim: usize) -> HyperPriors {
        HyperPriors {
            lengthscale: self.lengthscale_prior.prior(dim),
            signal_variance: self.signal_variance_prior,
            ..HyperPriors::default()
        }
    }
}

/// Checked optimiser settings.
#[derive(Debug, Clone)]
pub struct OptimizerConfig {
    params: OptimizerParams,
    fit: FitConfig,
    acquisition: AcquisitionOptimizerConfig,
}

impl OptimizerConfig {
    /// The settings this config was checked from.
    pub fn params(&self) -> &OptimizerParams {
        &self.params
    }

    /// The checked MAP-fit settings derived from the params.
    pub fn fit(&self) -> &FitConfig {
        &self.fit
    }

    /// The checked acquisition-optimiser settings derived from the params.
    pub fn acquisition(&self) -> &AcquisitionOptimizerConfig {
        &self.acquisition
    }
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        OptimizerParams::default()
            .check()
            .expect("the default optimizer params are valid")
    }
}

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
        }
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
        if let Some(gp) = self.model.as_mut() {
            // Same hyperparameters until the next refit: extend the factor in
            // O(n^2); a failure only drops the model, which is then rebuilt.
            let y = mean - self.weight * p.unwrap_or(0.0);
            if gp.append(&u, y, noise).is_err() {
                self.model = None;
            }
        }
        if let Some(p) = p {
            self.prior_at.push(p);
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
        let fitted = match (&self.hyperparameters, cold) {
            (Some(h), false) => FittedGp::fit_warm(data.clone(), &self.config.fit, h)?,
            _ => FittedGp::fit(data.clone(), &self.config.fit)?,
        };
        let mut h = fitted.hyperparameters().clone();
        if let Some(prior) = &self.prior {
            // Kernel fitted on the residuals under the last weight; then the
            // weight and the constant by their closed form under that kernel.
            let gp = Gp::new(data, &h, JitterPolicy::default())?;
            let y: Vec<f64> = self.observations.iter().map(|o| o.mean).collect();
            let (m, s) = weight_posterior(&gp, &y, &self.prior_at, &prior.spec().settings)?;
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
        if let Some(s) = fit.prior_weight {
            self.weight = s;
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
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn bowl(x: &[f64]) -> f64 {
        // Minimum 1.0 at (0.3, -0.5) in the space below.
        1.0 + (x[0] - 0.3).powi(2) * 4.0 + (x[1] + 0.5).powi(2)
    }

    fn space() -> Space {
        Space::from_bounds(&[(0.0, 1.0), (-2.0, 2.0)]).unwrap()
    }

    fn seeded(n: usize) -> Optimizer {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut opt = Optimizer::new(space(), OptimizerConfig::default());
        for _ in 0..n {
            let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
            opt.tell(&x, bowl(&x) + 0.01 * (rng.random::<f64>() - 0.5), 1e-4)
                .unwrap();
        }
        opt
    }

    /// The posterior-mean minimiser of a smooth bowl sampled away from its
    /// minimum lies near the true minimum, below every observed point's
    /// posterior mean; with a penalty the score is never above the best
    /// observed point's score; a bad penalty is refused.
    #[test]
    fn lowest_bound_finds_the_model_minimum_between_observations() {
        let mut opt = Optimizer::new(space(), OptimizerConfig::default());
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut told = 0;
        while told < 25 {
            let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
            // Keep the observations at least 0.15 (unit) from the minimum.
            if (x[0] - 0.3).hypot((x[1] + 0.5) / 4.0) < 0.15 {
                continue;
            }
            opt.tell(&x, bowl(&x), 1e-4).unwrap();
            told += 1;
        }
        let (x, e) = opt.lowest_bound(0.0).unwrap();
        assert!(
            (x[0] - 0.3).abs() < 0.05 && (x[1] + 0.5).abs() < 0.2,
            "{x:?}"
        );
        let observed: Vec<Vec<f64>> = opt.observations().iter().map(|o| o.x.clone()).collect();
        let best_observed = observed
            .iter()
            .map(|x| opt.predict(x).unwrap().mean())
            .fold(f64::INFINITY, f64::min);
        assert!(e.mean() < best_observed, "{} vs {best_observed}", e.mean());
        assert!(bowl(&x) < 1.01, "{}", bowl(&x));
        let (_, e1) = opt.lowest_bound(1.0).unwrap();
        let best_score = observed
            .iter()
            .map(|x| {
                let p = opt.predict(x).unwrap();
                p.mean() + p.variance().sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        assert!(e1.mean() + e1.variance().sqrt() <= best_score + 1e-9);
        assert!(matches!(
            opt.lowest_bound(-1.0),
            Err(OptimizerError::BadConfig { field: "kappa", .. })
        ));
        assert!(matches!(
            Optimizer::new(space(), OptimizerConfig::default()).lowest_bound(0.0),
            Err(OptimizerError::NoData)
        ));
    }

    #[test]
    fn rejects_bad_tells() {
        let mut opt = Optimizer::new(space(), OptimizerConfig::default());
        assert!(matches!(
            opt.tell(&[2.0, 0.0], 1.0, 0.1),
            Err(OptimizerError::Space(SpaceError::OutOfBounds { .. }))
        ));
        assert!(matches!(
            opt.tell(&[0.5, 0.0], f64::NAN, 0.1),
            Err(OptimizerError::BadMean(_))
        ));
        assert!(matches!(
            opt.tell(&[0.5, 0.0], 1.0, -0.1),
            Err(OptimizerError::BadVariance(_))
        ));
        assert!(matches!(opt.ask(), Err(OptimizerError::NoData)));
        assert!(opt.observations().is_empty());
    }

    #[test]
    fn rejects_bad_params() {
        let p = OptimizerParams {
            noise_scale: 0.0,
            ..OptimizerParams::default()
        };
        let err = p.check().unwrap_err().to_string();
        assert!(err.contains("noise_scale"), "{err}");
        let p = OptimizerParams {
            restarts: 0,
            ..OptimizerParams::default()
        };
        assert!(p.check().is_err());
    }

    #[test]
    fn converges_on_a_bowl() {
        let mut opt = seeded(8);
        for _ in 0..15 {
            let p = opt.ask().unwrap();
            assert!(opt.space().check(&p.x).is_ok());
            opt.tell(&p.x, bowl(&p.x), 1e-4).unwrap();
        }
        let inc = opt.incumbent().unwrap();
        assert!(
            bowl(&inc.x) < 1.01,
            "incumbent {:?} -> {}",
            inc.x,
            bowl(&inc.x)
        );
        assert!((inc.estimate.mean() - bowl(&inc.x)).abs() < 0.02);
    }

    #[test]
    fn incumbent_is_lowest_posterior_mean_not_lowest_observation() {
        // A very noisy low observation next to precise ones: the posterior
        // mean discounts it (thesis 1.4, Figure 1.3).
        let space = Space::from_bounds(&[(0.0, 1.0)]).unwrap();
        let mut opt = Optimizer::new(space, OptimizerConfig::default());
        for i in 0..9 {
            let x = i as f64 / 8.0;
            opt.tell(&[x], 10.0 + (x - 0.5).powi(2), 1e-4).unwrap();
        }
        opt.tell(&[0.95], 5.0, 100.0).unwrap();
        let inc = opt.incumbent().unwrap();
        assert_eq!(inc.index, 4, "{inc:?}");
    }

    #[test]
    fn save_and_resume_give_the_same_next_proposal() {
        let mut opt = seeded(12);
        let _ = opt.ask().unwrap();
        opt.tell(&[0.31, -0.4], 1.02, 1e-4).unwrap();
        let state = opt.state();
        let json = serde_json::to_string(&state).unwrap();
        let restored: OptimizerState = serde_json::from_str(&json).unwrap();
        assert_eq!(restored, state);
        let mut again = Optimizer::from_state(restored).unwrap();
        let a = opt.ask().unwrap();
        let b = again.ask().unwrap();
        assert_eq!(a, b);
    }

    #[test]
    fn refit_every_k_keeps_hyperparameters_between_refits() {
        let params = OptimizerParams {
            refit_every: 3,
            ..OptimizerParams::default()
        };
        let mut opt = Optimizer::new(space(), params.check().unwrap());
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..6 {
            let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
            opt.tell(&x, bowl(&x), 1e-3).unwrap();
        }
        opt.ask().unwrap();
        let h = opt.hyperparameters().cloned().unwrap();
        opt.tell(&[0.2, 0.2], bowl(&[0.2, 0.2]), 1e-3).unwrap();
        opt.ask().unwrap();
        assert_eq!(opt.hyperparameters(), Some(&h));
        opt.tell(&[0.4, 0.2], bowl(&[0.4, 0.2]), 1e-3).unwrap();
        opt.tell(&[0.6, 0.2], bowl(&[0.6, 0.2]), 1e-3).unwrap();
        opt.ask().unwrap();
        assert_ne!(opt.hyperparameters(), Some(&h));
    }

    #[test]
    fn appended_model_matches_a_refactored_one_and_resumes_bit_for_bit() {
        // Between refits the model is extended row by row; it must agree with
        // a model factored from scratch on the same data, and a restored
        // optimiser (which replays the appends) must propose the same point.
        let params = OptimizerParams {
            refit_every: 4,
            ..OptimizerParams::default()
        };
        let mut opt = Optimizer::new(space(), params.check().unwrap());
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..8 {
            let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
            opt.tell(&x, bowl(&x), 1e-3).unwrap();
        }
        let _ = opt.ask().unwrap();
        for _ in 0..3 {
            let p = opt.ask().unwrap();
            opt.tell(&p.x, bowl(&p.x), 1e-3).unwrap();
        }
        assert_eq!(opt.state().fitted_on, 8);
        let h = opt.hyperparameters().cloned().unwrap();
        let fresh = Gp::new(opt.data().unwrap(), &h, JitterPolicy::default()).unwrap();
        let appended = opt.model().unwrap().clone();
        assert_eq!(appended.len(), 11);
        for x in [[0.2, 0.3], [0.9, -1.9], [0.5, 1.0]] {
            let (a, b) = (appended.predict(&x).unwrap(), fresh.predict(&x).unwrap());
            assert!((a.mean - b.mean).abs() < 1e-9, "{a:?} vs {b:?}");
            assert!((a.variance - b.variance).abs() < 1e-9, "{a:?} vs {b:?}");
        }
        let mut again = Optimizer::from_state(opt.state()).unwrap();
        assert_eq!(opt.ask().unwrap(), again.ask().unwrap());
        assert_eq!(opt.hyperparameters(), Some(&h));
    }

    #[test]
    fn penalised_incumbent_prefers_the_well_measured_point() {
        // A briefly measured point looks a little better than a precisely
        // measured neighbour region: the lowest posterior mean takes it, a
        // penalty of one posterior sd does not; kappa = 0 is the plain rule.
        let space = Space::from_bounds(&[(0.0, 1.0)]).unwrap();
        let tell_all = |params: OptimizerParams| {
            let mut opt = Optimizer::new(space.clone(), params.check().unwrap());
            for i in 0..7 {
                let x = i as f64 / 10.0;
                opt.tell(&[x], 10.0 + 0.01 * (x - 0.3).powi(2), 1e-4)
                    .unwrap();
            }
            opt.tell(&[1.0], 9.0, 0.25).unwrap();
            opt
        };
        let mut plain = tell_all(OptimizerParams::default());
        let inc = plain.incumbent().unwrap();
        assert_eq!(inc.index, 7, "{inc:?}");
        let mut zero = tell_all(OptimizerParams {
            incumbent: IncumbentRule::Penalised { kappa: 0.0 },
            ..OptimizerParams::default()
        });
        assert_eq!(zero.incumbent().unwrap(), inc);
        let kappa = 3.0;
        let mut pen = tell_all(OptimizerParams {
            incumbent: IncumbentRule::Penalised { kappa },
            ..OptimizerParams::default()
        });
        let chosen = pen.incumbent().unwrap();
        assert_ne!(chosen.index, 7, "{chosen:?}");
        // It minimises mu + kappa s over all observed points.
        let score = |o: &mut Optimizer, x: &[f64]| {
            let e = o.predict(x).unwrap();
            e.mean() + kappa * e.variance().sqrt()
        };
        let best = score(&mut pen, &chosen.x);
        let xs: Vec<Vec<f64>> = pen.observations().iter().map(|o| o.x.clone()).collect();
        for x in &xs {
            assert!(score(&mut pen, x) >= best - 1e-12, "{x:?}");
        }
        // The acquisition still improves on the lowest posterior mean.
        assert_eq!(pen.ask().unwrap().incumbent_mean, inc.estimate.mean());
        let bad = OptimizerParams {
            incumbent: IncumbentRule::Penalised { kappa: -1.0 },
            ..OptimizerParams::default()
        };
        assert!(bad.check().is_err());
    }

    #[test]
    fn fresh_candidates_change_the_search_and_resume_exactly() {
        let fresh = OptimizerParams {
            fresh_candidates: true,
            incumbent_start: false,
            candidates: 64,
            restarts: 1,
            ..OptimizerParams::default()
        };
        let mut a = Optimizer::new(space(), fresh.clone().check().unwrap());
        let mut b = Optimizer::new(
            space(),
            OptimizerParams {
                fresh_candidates: false,
                ..fresh
            }
            .check()
            .unwrap(),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut differ = false;
        for _ in 0..6 {
            let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
            a.tell(&x, bowl(&x), 1e-3).unwrap();
            b.tell(&x, bowl(&x), 1e-3).unwrap();
        }
        for _ in 0..4 {
            let pa = a.ask().unwrap();
            let pb = b.ask().unwrap();
            differ |= pa.x != pb.x;
            let mut again = Optimizer::from_state(a.state()).unwrap();
            assert_eq!(again.ask().unwrap(), pa);
            a.tell(&pa.x, bowl(&pa.x), 1e-3).unwrap();
            b.tell(&pa.x, bowl(&pa.x), 1e-3).unwrap();
        }
        assert!(differ);
    }

    #[test]
    fn dimension_scaled_prior_is_botorchs_map_objective() {
        // GPyTorch's LogNormal(mu, s) prior on l, without a Jacobian, is in
        // t = ln l the density of N(mu - s^2, s^2) up to a constant: the
        // difference of log densities between two points must agree.
        for d in [2usize, 6] {
            let p = LengthscalePrior::DimensionScaled.prior(d);
            let mu = 2f64.sqrt() + 0.5 * (d as f64).ln();
            let s2 = 3.0;
            let gpytorch = |l: f64| -l.ln() - (l.ln() - mu).powi(2) / (2.0 * s2);
            let (a, b) = (0.2f64, 3.0f64);
            let here = p.log_density_log_space(a.ln()).0 - p.log_density_log_space(b.ln()).0;
            assert!(
                (here - (gpytorch(a) - gpytorch(b))).abs() < 1e-12,
                "d = {d}"
            );
            assert!((p.log_space_mode() - (mu - s2)).abs() < 1e-15);
        }
        // Wider than Gamma(3, 6): a lengthscale of 3 is far less penalised.
        let g = LengthscalePrior::Gamma.prior(2);
        let s = LengthscalePrior::DimensionScaled.prior(2);
        let drop = |p: Prior| {
            p.log_density_log_space(p.log_space_mode()).0 - p.log_density_log_space(3f64.ln()).0
        };
        assert!(drop(s) < drop(g), "{} vs {}", drop(s), drop(g));
    }

    #[test]
    fn duplicate_points_and_zero_variance_work() {
        let mut opt = Optimizer::new(space(), OptimizerConfig::default());
        for _ in 0..3 {
            opt.tell(&[0.5, 0.0], 2.0, 0.0).unwrap();
        }
        opt.tell(&[0.1, 1.0], 3.0, 0.0).unwrap();
        let p = opt.ask().unwrap();
        assert!(opt.space().check(&p.x).is_ok());
        assert!(p.acquisition.is_finite());
    }
}
