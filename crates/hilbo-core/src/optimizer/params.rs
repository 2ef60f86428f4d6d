//! The optimiser's settings: [`OptimizerParams`] as written (TOML, JSON,
//! Python keywords), checked once into an [`OptimizerConfig`]; the model
//! options and the incumbent rule.

use super::*;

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
    /// The GP's mean function besides a population prior (default
    /// `constant`; `bowl`, [`crate::basis`]).
    pub mean: MeanFunction,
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
    /// The mean function, or `None` for the front end's default: a
    /// constant for the simulations (the thesis's model), the bowl
    /// ([`crate::basis`]) for a live session of engine protocol 4 or later.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean: Option<MeanFunction>,
    /// The acquisition function, or `None` for log-EI with `xi = 0` (the
    /// thesis's EI, eq 1.7, computed in logs). `xi` is in the cost's own
    /// units; the lower confidence bound's `beta` counts posterior sds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub acquisition: Option<AcquisitionKind>,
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
            mean: None,
            acquisition: None,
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
    /// `-pen1` (penalised incumbent, `kappa = 1`), `-bowl` / `-sbowl` (mean
    /// function), `-ei0.1` / `-logei0.1` / `-pi0.1` / `-lcb2` (an
    /// acquisition other than log-EI with `xi = 0`).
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
        match self.mean {
            Some(MeanFunction::Bowl) => id.push_str("-bowl"),
            Some(MeanFunction::ShiftedBowl) => id.push_str("-sbowl"),
            _ => {}
        }
        match self.acquisition {
            None => {}
            Some(a) if a == AcquisitionKind::default() => {}
            Some(AcquisitionKind::ExpectedImprovement { xi }) => id.push_str(&format!("-ei{xi}")),
            Some(AcquisitionKind::LogExpectedImprovement { xi }) => {
                id.push_str(&format!("-logei{xi}"))
            }
            Some(AcquisitionKind::ProbabilityOfImprovement { xi }) => {
                id.push_str(&format!("-pi{xi}"))
            }
            Some(AcquisitionKind::LowerConfidenceBound { beta }) => {
                id.push_str(&format!("-lcb{beta}"))
            }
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
        params.mean = self.mean.unwrap_or_default();
        if let Some(acquisition) = self.acquisition {
            if let Err(crate::acquisition::AcquisitionError::InvalidParameter {
                name,
                value,
                allowed,
            }) = acquisition.validate()
            {
                return Err(OptimizerError::BadConfig {
                    field: if name == "xi" {
                        "model.acquisition.xi"
                    } else {
                        "model.acquisition.beta"
                    },
                    value: value.to_string(),
                    allowed,
                });
            }
            params.acquisition = acquisition;
        }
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
            mean: MeanFunction::Constant,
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
    pub(super) params: OptimizerParams,
    pub(super) fit: FitConfig,
    pub(super) acquisition: AcquisitionOptimizerConfig,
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
