//! MAP fit of the GP hyperparameters (thesis 1.3, eq 1.8) on standardised
//! data, and the fitted model that predicts in the data's own units.
//!
//! # Standardisation
//!
//! [`FittedGp`] takes inputs already in the unit cube (`Space::to_unit`), raw
//! observations `y_i` and raw per-point variances `sigma_i^2`. It fits on
//! `y'_i = (y_i - ybar) / s_y`, `sigma'^2_i = sigma_i^2 / s_y^2` with `ybar`
//! the sample mean and `s_y` the sample standard deviation (`n - 1`
//! denominator; `s_y = 1` when `n = 1` or `s_y < 1e-8`, as BoTorch's
//! `Standardize`). Predictions map back: `mu = ybar + s_y mu'`,
//! `var = s_y^2 var'` (gradients likewise), and
//! `log p(y) = log p(y') - n ln s_y`. In data units the hyperparameters are
//! `s^2 = s_y^2 s'^2`, `m = ybar + s_y m'`, `s_n^2 = s_y^2 s'^2_n`, with the
//! lengthscales unchanged ([`FittedGp::hyperparameters`]); warm starts go
//! through these data-unit values so that a change of `ybar, s_y` after new
//! data does not move the starting point.
//!
//! # Objective
//!
//! Maximise `log p(y' | theta) + log p(theta)` over
//! `theta = [log l_1, .., log l_d, log s^2, m, (log s_n^2)]` with the priors
//! of [`crate::prior`] (flat in `m`), by minimising its negative with
//! [`crate::optim::minimize_box`]. Each evaluation costs one Cholesky
//! factorisation, one inverse from the factor and an `O(d n^2)` sweep
//! ([`crate::gp::LmlWorkspace`]). A factorisation that fails even with the
//! largest jitter makes the objective `+inf`, which the line search treats
//! as a failed trial.
//!
//! # Box bounds and starts
//!
//! The box ([`HyperBounds::default`], standardised units) is a safety net,
//! not a prior: lengthscales in `[0.01, 100]` (below 0.01 no design of
//! fewer than `100^d` points resolves anything in the unit cube; above 100
//! an input is irrelevant), signal variance in `[1e-3, 100]`, mean in
//! `[-10, 10]` (the standardised data lie within a few units of 0) and noise
//! variance in `[1e-8, 10]`. Starts come from a narrower start box
//! (lengthscales `[0.05, 2]`, signal variance `[0.1, 3]`, mean `[-1, 1]`,
//! noise `[1e-4, 0.3]`):
//!
//! - a cold fit scores the default point (the prior's centre: every
//!   lengthscale at the mode of its prior in log space, 0.5 for the default
//!   `Gamma(3, 6)`, `s^2 = 1`, `m = 0`, `s_n^2 = e^{-4}`) and
//!   `raw_samples` scrambled-Sobol points by the objective value alone (no
//!   gradient, a third of the cost) and runs L-BFGS from the best
//!   `restarts` of them;
//! - a warm fit ([`FittedGp::fit_warm`], [`FittedGp::refit`]) runs L-BFGS
//!   from the previous hyperparameters (clamped into the box) plus the best
//!   `warm_restarts` scored points.
//!
//! The best local optimum wins. [`FitReport`] says how it went.
//!
//! # Fixed hyperparameters
//!
//! For a posterior with given hyperparameters in the data's own units and
//! no standardisation (the CLI's `posterior --hyperparameters`), build a
//! [`crate::gp::Gp`] directly with [`crate::gp::Gp::new`].
//!
//! # References
//!
//! - C. E. Rasmussen and C. K. I. Williams (2006), *Gaussian Processes for
//!   Machine Learning*, section 5.4.
//! - M. Balandat et al. (2020), BoTorch: `Standardize`,
//!   `fit_gpytorch_mll` (multi-start L-BFGS-B on the marginal log likelihood).

use serde::{Deserialize, Serialize};

use crate::acquisition::{Prediction, Surrogate};
use crate::design::sobol_flat;
use crate::gp::{AppendInfo, Gp, GpData, GpError, Hyperparameters, LmlWorkspace};
use crate::kernel::KernelKind;
use crate::linalg::JitterPolicy;
use crate::optim::{LbfgsbConfig, OptimError, minimize_box};
use crate::prior::HyperPriors;

/// Why a fit failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FitError {
    /// A configuration value is out of range.
    #[error("fit configuration `{field}` = {value} is invalid: must be {allowed}")]
    BadConfig {
        /// Name of the field.
        field: &'static str,
        /// Value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// A fit needs at least one observation.
    #[error("cannot fit a GP to no observations")]
    NoData,
    /// An input coordinate is outside the unit cube.
    #[error(
        "training point {point}, coordinate {coordinate}: {value} is outside the unit cube [0, 1]"
    )]
    OutsideUnitCube {
        /// Point (0-based).
        point: usize,
        /// Coordinate (0-based).
        coordinate: usize,
        /// Value given.
        value: f64,
    },
    /// The warm-start hyperparameters do not match the data or configuration.
    #[error(
        "warm start has {got} lengthscales and kernel {kernel:?}, expected {expected} and {expected_kernel:?}"
    )]
    WarmStartMismatch {
        /// Lengthscales expected (input dimension).
        expected: usize,
        /// Lengthscales given.
        got: usize,
        /// Kernel of the configuration.
        expected_kernel: KernelKind,
        /// Kernel of the warm start.
        kernel: KernelKind,
    },
    /// The objective could not be evaluated at any start.
    #[error("the log posterior is not finite at any of the {starts} starting points")]
    NoValidStart {
        /// Starts tried.
        starts: usize,
    },
    /// A GP operation failed.
    #[error("gp: {0}")]
    Gp(#[from] GpError),
    /// The optimiser rejected its input.
    #[error("optimiser: {0}")]
    Optim(#[from] OptimError),
}

/// A closed interval `[lower, upper]` of a positive hyperparameter (or of
/// the mean), in standardised units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower end.
    pub lower: f64,
    /// Upper end.
    pub upper: f64,
}

impl Interval {
    const fn new(lower: f64, upper: f64) -> Self {
        Self { lower, upper }
    }

    fn check(&self, field: &'static str, positive: bool) -> Result<(), FitError> {
        if !(self.lower.is_finite() && (!positive || self.lower > 0.0)) {
            return Err(FitError::BadConfig {
                field,
                value: self.lower,
                allowed: if positive {
                    "a finite lower end > 0"
                } else {
                    "a finite lower end"
                },
            });
        }
        if !(self.upper.is_finite() && self.upper > self.lower) {
            return Err(FitError::BadConfig {
                field,
                value: self.upper,
                allowed: "a finite upper end > the lower end",
            });
        }
        Ok(())
    }

    fn log(&self) -> (f64, f64) {
        (self.lower.ln(), self.upper.ln())
    }
}

/// The optimisation box and the start box (standardised units).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HyperBounds {
    /// Box for every lengthscale.
    pub lengthscale: Interval,
    /// Box for the signal variance.
    pub signal_variance: Interval,
    /// Box for the constant mean.
    pub mean: Interval,
    /// Box for the learned homoscedastic noise variance.
    pub noise_variance: Interval,
    /// Start box for lengthscales.
    pub start_lengthscale: Interval,
    /// Start box for the signal variance.
    pub start_signal_variance: Interval,
    /// Start box for the mean.
    pub start_mean: Interval,
    /// Start box for the noise variance.
    pub start_noise_variance: Interval,
}

impl Default for HyperBounds {
    /// The boxes of the module docs.
    fn default() -> Self {
        Self {
            lengthscale: Interval::new(0.01, 100.0),
            signal_variance: Interval::new(1e-3, 100.0),
            mean: Interval::new(-10.0, 10.0),
            noise_variance: Interval::new(1e-8, 10.0),
            start_lengthscale: Interval::new(0.05, 2.0),
            start_signal_variance: Interval::new(0.1, 3.0),
            start_mean: Interval::new(-1.0, 1.0),
            start_noise_variance: Interval::new(1e-4, 0.3),
        }
    }
}

/// Unchecked fit settings; [`FitParams::check`] turns them into a
/// [`FitConfig`].
#[derive(Debug, Clone)]
pub struct FitParams {
    /// Kernel family (default Matérn 5/2).
    pub kernel: KernelKind,
    /// Learn a homoscedastic noise variance on top of the fixed per-point
    /// variances (default `false`: the thesis's model, eq 1.11).
    pub learn_noise: bool,
    /// Priors (default [`HyperPriors::default`]).
    pub priors: HyperPriors,
    /// Where the lengthscale prior has its mode on each input (unit-cube
    /// lengthscales, one per input), or `None` (the default) for the
    /// prior's own mode on every input. The prior of `ln l_k` is moved so
    /// that its mode is at `ln lengthscale_modes[k]`, its shape unchanged;
    /// the default start puts every lengthscale at its mode. A population
    /// prior uses it to centre a new person's lengthscales on the earlier
    /// people's ([`crate::transfer`]).
    pub lengthscale_modes: Option<Vec<f64>>,
    /// Boxes (default [`HyperBounds::default`]).
    pub bounds: HyperBounds,
    /// L-BFGS runs of a cold fit, `>= 1` (default 2).
    pub restarts: usize,
    /// Extra L-BFGS runs of a warm fit besides the warm start (default 0).
    pub warm_restarts: usize,
    /// Sobol points scored by value to choose the starts (default 16).
    pub raw_samples: usize,
    /// Seed of the scrambled Sobol sequence.
    pub seed: u64,
    /// Settings of each L-BFGS run.
    pub lbfgs: LbfgsbConfig,
    /// Cholesky jitter policy.
    pub jitter: JitterPolicy,
}

impl Default for FitParams {
    fn default() -> Self {
        Self {
            kernel: KernelKind::Matern52,
            learn_noise: false,
            priors: HyperPriors::default(),
            lengthscale_modes: None,
            bounds: HyperBounds::default(),
            restarts: 2,
            warm_restarts: 0,
            raw_samples: 16,
            seed: 0,
            lbfgs: LbfgsbConfig {
                memory: 10,
                max_iterations: 100,
                projected_gradient_tolerance: 1e-5,
                relative_function_tolerance: 1e-9,
                max_evaluations: 300,
            },
            jitter: JitterPolicy::default(),
        }
    }
}

impl FitParams {
    /// Validate.
    ///
    /// # Errors
    /// [`FitError::BadConfig`] for `restarts = 0`, an empty or non-finite
    /// interval, a start box not inside the optimisation box, or
    /// [`FitError::Optim`] for a bad L-BFGS configuration.
    pub fn check(self) -> Result<FitConfig, FitError> {
        if self.restarts < 1 {
            return Err(FitError::BadConfig {
                field: "restarts",
                value: self.restarts as f64,
                allowed: ">= 1",
            });
        }
        if self.restarts > 1 + self.raw_samples {
            return Err(FitError::BadConfig {
                field: "restarts",
                value: self.restarts as f64,
                allowed: "<= 1 + raw_samples",
            });
        }
        if self.warm_restarts > self.raw_samples + 1 {
            return Err(FitError::BadConfig {
                field: "warm_restarts",
                value: self.warm_restarts as f64,
                allowed: "<= 1 + raw_samples",
            });
        }
        let b = &self.bounds;
        let pairs = [
            (
                "bounds.lengthscale",
                b.lengthscale,
                b.start_lengthscale,
                true,
            ),
            (
                "bounds.signal_variance",
                b.signal_variance,
                b.start_signal_variance,
                true,
            ),
            ("bounds.mean", b.mean, b.start_mean, false),
            (
                "bounds.noise_variance",
                b.noise_variance,
                b.start_noise_variance,
                true,
            ),
        ];
        for (field, outer, start, positive) in pairs {
            outer.check(field, positive)?;
            start.check(field, positive)?;
            if start.lower < outer.lower || start.upper > outer.upper {
                return Err(FitError::BadConfig {
                    field,
                    value: start.lower,
                    allowed: "a start box inside the optimisation box",
                });
            }
        }
        if let Some(modes) = &self.lengthscale_modes {
            for &l in modes {
                if !(l.is_finite() && l >= b.lengthscale.lower && l <= b.lengthscale.upper) {
                    return Err(FitError::BadConfig {
                        field: "lengthscale_modes",
                        value: l,
                        allowed: "inside bounds.lengthscale",
                    });
                }
            }
        }
        self.lbfgs.validate()?;
        Ok(FitConfig { params: self })
    }
}

/// Validated fit settings (see [`FitParams`]); the default is
/// `FitParams::default()`, which is valid.
#[derive(Debug, Clone, Default)]
pub struct FitConfig {
    params: FitParams,
}

impl FitConfig {
    /// The settings.
    pub fn params(&self) -> &FitParams {
        &self.params
    }

    /// Kernel family.
    pub fn kernel(&self) -> KernelKind {
        self.params.kernel
    }

    /// Whether the homoscedastic noise is learned.
    pub fn learn_noise(&self) -> bool {
        self.params.learn_noise
    }

    /// The same configuration with another Sobol seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.params.seed = seed;
        self
    }

    /// The same configuration with other priors (a [`Prior`](crate::prior::Prior)
    /// is checked when it is built, so no check is needed here).
    pub fn with_priors(mut self, priors: HyperPriors) -> Self {
        self.params.priors = priors;
        self
    }

    /// The same configuration with the lengthscale prior's mode on each
    /// input at `modes` ([`FitParams::lengthscale_modes`]), each clamped
    /// into the lengthscale box (`None` restores the prior's own mode).
    pub fn with_lengthscale_modes(mut self, modes: Option<Vec<f64>>) -> Self {
        let b = self.params.bounds.lengthscale;
        self.params.lengthscale_modes =
            modes.map(|m| m.into_iter().map(|l| l.clamp(b.lower, b.upper)).collect());
        self
    }
}

/// How a fit went.
#[derive(Debug, Clone, PartialEq)]
pub struct FitReport {
    /// Best log posterior `log p(y' | theta) + log p(theta)` (standardised).
    pub log_posterior: f64,
    /// L-BFGS runs made.
    pub runs: usize,
    /// Whether one of them started at the warm start.
    pub warm_started: bool,
    /// Whether the winning run started at the warm start.
    pub warm_start_won: bool,
    /// Whether the winning run met its convergence test.
    pub converged: bool,
    /// Objective evaluations in all (scoring and L-BFGS).
    pub evaluations: usize,
    /// L-BFGS iterations in all.
    pub iterations: usize,
    /// Jitter of the final factorisation.
    pub jitter: f64,
}

/// A GP whose hyperparameters were fitted by MAP on standardised data;
/// predictions are in the data's units.
#[derive(Debug, Clone)]
pub struct FittedGp {
    raw: GpData,
    gp: Gp,
    data_hyper: Hyperparameters,
    shift: f64,
    scale: f64,
    learn_noise: bool,
    report: FitReport,
}

pub(crate) fn standardisation(y: &[f64]) -> (f64, f64) {
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    if y.len() < 2 {
        return (mean, 1.0);
    }
    let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / (n - 1.0);
    let sd = var.sqrt();
    (mean, if sd >= 1e-8 { sd } else { 1.0 })
}

pub(crate) fn to_data_units(
    h: &Hyperparameters,
    shift: f64,
    scale: f64,
) -> Result<Hyperparameters, GpError> {
    let s2 = scale * scale;
    Hyperparameters::new(
        h.kernel(),
        h.lengthscales().to_vec(),
        h.signal_variance() * s2,
        shift + scale * h.mean(),
        h.noise_variance() * s2,
    )
}

struct Problem<'a> {
    ws: LmlWorkspace<'a>,
    priors: HyperPriors,
    /// Per-input shift of the lengthscale prior in log space (empty: none).
    shift: Vec<f64>,
    dim: usize,
    evaluations: usize,
}

impl Problem<'_> {
    /// Negative log posterior and its gradient; `+inf` when not computable.
    fn objective(&mut self, theta: &[f64], grad: &mut [f64]) -> f64 {
        self.evaluations += 1;
        match self.ws.value_and_grad(theta, grad) {
            Ok(lml) => {
                let lp = self
                    .priors
                    .log_density_theta_shifted(self.dim, theta, &self.shift, grad);
                grad.iter_mut().for_each(|g| *g = -*g);
                -(lml + lp)
            }
            Err(_) => {
                grad.iter_mut().for_each(|g| *g = 0.0);
                f64::INFINITY
            }
        }
    }

    fn value(&mut self, theta: &[f64], scratch: &mut [f64]) -> f64 {
        self.evaluations += 1;
        match self.ws.value(theta) {
            Ok(lml) => {
                let lp =
                    self.priors
                        .log_density_theta_shifted(self.dim, theta, &self.shift, scratch);
                -(lml + lp)
            }
            Err(_) => f64::INFINITY,
        }
    }
}

impl FittedGp {
    /// Fit from scratch. `data` holds unit-cube inputs, raw observations and
    /// raw per-point variances.
    ///
    /// # Errors
    /// [`FitError::NoData`], [`FitError::OutsideUnitCube`], or
    /// [`FitError::NoValidStart`] when the covariance cannot be factored at
    /// any start.
    ///
    /// ```
    /// # use hilbo_core::fit::{FitConfig, FittedGp};
    /// # use hilbo_core::gp::GpData;
    /// let rows: Vec<Vec<f64>> = (0..8).map(|i| vec![i as f64 / 7.0]).collect();
    /// let y: Vec<f64> = rows.iter().map(|x| 300.0 + 20.0 * (6.0 * x[0]).sin()).collect();
    /// let data = GpData::from_rows(&rows, &y, &[4.0; 8])?;
    /// let model = FittedGp::fit(data, &FitConfig::default())?;
    /// let p = model.predict(&[3.0 / 7.0])?;
    /// assert!((p.mean - y[3]).abs() < 3.0);
    /// # Ok::<(), hilbo_core::fit::FitError>(())
    /// ```
    pub fn fit(data: GpData, config: &FitConfig) -> Result<Self, FitError> {
        Self::fit_inner(data, config, None)
    }

    /// Fit starting from `previous` (data units, e.g. the last fit's
    /// [`FittedGp::hyperparameters`]) plus `warm_restarts` scored starts.
    ///
    /// # Errors
    /// As [`FittedGp::fit`], and [`FitError::WarmStartMismatch`].
    pub fn fit_warm(
        data: GpData,
        config: &FitConfig,
        previous: &Hyperparameters,
    ) -> Result<Self, FitError> {
        Self::fit_inner(data, config, Some(previous))
    }

    /// Refit on the current data (including appended points), warm-started
    /// from the current hyperparameters.
    ///
    /// # Errors
    /// As [`FittedGp::fit_warm`].
    pub fn refit(&self, config: &FitConfig) -> Result<Self, FitError> {
        Self::fit_inner(self.raw.clone(), config, Some(&self.data_hyper))
    }

    fn fit_inner(
        data: GpData,
        config: &FitConfig,
        warm: Option<&Hyperparameters>,
    ) -> Result<Self, FitError> {
        let p = &config.params;
        if data.is_empty() {
            return Err(FitError::NoData);
        }
        let d = data.dim();
        for i in 0..data.len() {
            for (coordinate, &value) in data.point(i).iter().enumerate() {
                if !(0.0..=1.0).contains(&value) {
                    return Err(FitError::OutsideUnitCube {
                        point: i,
                        coordinate,
                        value,
                    });
                }
            }
        }
        if let Some(w) = warm
            && (w.dim() != d || w.kernel() != p.kernel)
        {
            return Err(FitError::WarmStartMismatch {
                expected: d,
                got: w.dim(),
                expected_kernel: p.kernel,
                kernel: w.kernel(),
            });
        }
        let (shift, scale) = standardisation(data.observations());
        let std_data = data.standardised(shift, scale);
        let n_theta = d + 2 + usize::from(p.learn_noise);
        let b = &p.bounds;
        let mut lower = vec![0.0; n_theta];
        let mut upper = vec![0.0; n_theta];
        let mut start_lower = vec![0.0; n_theta];
        let mut start_upper = vec![0.0; n_theta];
        let mut set = |k: usize, outer: (f64, f64), start: (f64, f64)| {
            lower[k] = outer.0;
            upper[k] = outer.1;
            start_lower[k] = start.0;
            start_upper[k] = start.1;
        };
        for k in 0..d {
            set(k, b.lengthscale.log(), b.start_lengthscale.log());
        }
        set(d, b.signal_variance.log(), b.start_signal_variance.log());
        set(
            d + 1,
            (b.mean.lower, b.mean.upper),
            (b.start_mean.lower, b.start_mean.upper),
        );
        if p.learn_noise {
            set(d + 2, b.noise_variance.log(), b.start_noise_variance.log());
        }

        // The lengthscale prior's mode on each input, in log space.
        let (ls_lo, ls_hi) = b.lengthscale.log();
        let own_mode = p.priors.lengthscale.log_space_mode();
        let modes: Vec<f64> = match &p.lengthscale_modes {
            None => vec![own_mode.clamp(ls_lo, ls_hi); d],
            Some(m) if m.len() == d => m.iter().map(|l| l.ln().clamp(ls_lo, ls_hi)).collect(),
            Some(m) => {
                return Err(FitError::BadConfig {
                    field: "lengthscale_modes",
                    value: m.len() as f64,
                    allowed: "one per input",
                });
            }
        };
        let ls_shift = match &p.lengthscale_modes {
            None => Vec::new(),
            Some(_) => modes.iter().map(|t| t - own_mode).collect(),
        };
        let mut problem = Problem {
            ws: LmlWorkspace::new(&std_data, p.kernel, p.learn_noise, 0.0, p.jitter)?,
            priors: p.priors,
            shift: ls_shift,
            dim: d,
            evaluations: 0,
        };

        // Candidate starts: the default point and scaled Sobol points.
        let n_scored = match warm {
            None => p.raw_samples,
            Some(_) if p.warm_restarts > 0 => p.raw_samples,
            Some(_) => 0,
        };
        let mut candidates: Vec<Vec<f64>> = Vec::with_capacity(n_scored + 1);
        // The prior's mode in log space (ln 0.5 for the default Gamma(3, 6)),
        // kept inside the box.
        let mut default_theta = modes;
        default_theta.push(0.0);
        default_theta.push(0.0);
        if p.learn_noise {
            default_theta.push(-4.0);
        }
        if warm.is_none() || p.warm_restarts > 0 {
            candidates.push(default_theta);
        }
        if n_scored > 0 {
            let unit = sobol_flat(n_scored, n_theta, p.seed);
            for u in unit.chunks_exact(n_theta) {
                candidates.push(
                    (0..n_theta)
                        .map(|k| start_lower[k] + u[k] * (start_upper[k] - start_lower[k]))
                        .collect(),
                );
            }
        }
        let mut scratch = vec![0.0; n_theta];
        let mut scored: Vec<(f64, Vec<f64>)> = candidates
            .into_iter()
            .map(|t| (problem.value(&t, &mut scratch), t))
            .filter(|(v, _)| v.is_finite())
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));

        let mut starts: Vec<(bool, Vec<f64>)> = Vec::new();
        let take = match warm {
            None => p.restarts,
            Some(_) => p.warm_restarts,
        };
        if let Some(w) = warm {
            let std_hp = Hyperparameters::new(
                w.kernel(),
                w.lengthscales().to_vec(),
                w.signal_variance() / (scale * scale),
                (w.mean() - shift) / scale,
                w.noise_variance() / (scale * scale),
            )?;
            let mut t = std_hp.theta(p.learn_noise);
            for k in 0..n_theta {
                t[k] = t[k].clamp(lower[k], upper[k]);
            }
            starts.push((true, t));
        }
        starts.extend(scored.into_iter().take(take).map(|(_, t)| (false, t)));

        let mut best: Option<(f64, Vec<f64>, bool, bool)> = None;
        let mut runs = 0;
        let mut iterations = 0;
        let n_starts = starts.len();
        for (is_warm, t0) in starts {
            let result = minimize_box(
                |theta: &[f64], grad: &mut [f64]| problem.objective(theta, grad),
                &t0,
                &lower,
                &upper,
                &p.lbfgs,
            );
            runs += 1;
            match result {
                Ok(m) => {
                    iterations += m.iterations;
                    if m.value.is_finite() && best.as_ref().is_none_or(|b| m.value < b.0) {
                        best = Some((m.value, m.x, is_warm, m.converged));
                    }
                }
                Err(OptimError::NonFiniteStart { .. }) => {}
                Err(e) => return Err(e.into()),
            }
        }
        let evaluations = problem.evaluations;
        let Some((value, theta, warm_start_won, converged)) = best else {
            return Err(FitError::NoValidStart { starts: n_starts });
        };
        let hp = Hyperparameters::from_theta(p.kernel, d, &theta, 0.0)?;
        let gp = Gp::new(std_data, &hp, p.jitter)?;
        let report = FitReport {
            log_posterior: -value,
            runs,
            warm_started: warm.is_some(),
            warm_start_won,
            converged,
            evaluations,
            iterations,
            jitter: gp.jitter(),
        };
        let data_hyper = to_data_units(gp.hyperparameters(), shift, scale)?;
        Ok(Self {
            raw: data,
            gp,
            data_hyper,
            shift,
            scale,
            learn_noise: p.learn_noise,
            report,
        })
    }

    /// The fitted hyperparameters in the data's units (see the module docs).
    pub fn hyperparameters(&self) -> &Hyperparameters {
        &self.data_hyper
    }

    /// The hyperparameters in standardised units.
    pub fn standardised_hyperparameters(&self) -> &Hyperparameters {
        self.gp.hyperparameters()
    }

    /// The standardisation `(ybar, s_y)`.
    pub fn standardisation(&self) -> (f64, f64) {
        (self.shift, self.scale)
    }

    /// The GP on standardised data.
    pub fn standardised_gp(&self) -> &Gp {
        &self.gp
    }

    /// The data in the units given (unit-cube inputs, raw outputs).
    pub fn data(&self) -> &GpData {
        &self.raw
    }

    /// Whether the homoscedastic noise was learned.
    pub fn learns_noise(&self) -> bool {
        self.learn_noise
    }

    /// How the fit went.
    pub fn report(&self) -> &FitReport {
        &self.report
    }

    /// Jitter of the current factorisation.
    pub fn jitter(&self) -> f64 {
        self.gp.jitter()
    }

    /// Number of observations.
    pub fn len(&self) -> usize {
        self.raw.len()
    }

    /// Whether there are no observations (never, after a fit).
    pub fn is_empty(&self) -> bool {
        self.raw.is_empty()
    }

    /// `log p(y | theta)` in the data's units: `log p(y') - n ln s_y`.
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.gp.log_marginal_likelihood() - self.raw.len() as f64 * self.scale.ln()
    }

    /// Add an observation (unit-cube `x`, raw `y` and variance) keeping the
    /// hyperparameters and the standardisation, in `O(n^2)` when possible.
    ///
    /// # Errors
    /// [`FitError::OutsideUnitCube`] or [`FitError::Gp`]; the model is
    /// unchanged on error.
    pub fn append(
        &mut self,
        x: &[f64],
        y: f64,
        noise_variance: f64,
    ) -> Result<AppendInfo, FitError> {
        for (coordinate, &value) in x.iter().enumerate() {
            if !(0.0..=1.0).contains(&value) {
                return Err(FitError::OutsideUnitCube {
                    point: self.raw.len(),
                    coordinate,
                    value,
                });
            }
        }
        let mut raw = self.raw.clone();
        raw.push(x, y, noise_variance)?;
        let info = self.gp.append(
            x,
            (y - self.shift) / self.scale,
            noise_variance / (self.scale * self.scale),
        )?;
        self.raw = raw;
        Ok(info)
    }

    fn to_data_units(&self, p: Prediction) -> Prediction {
        Prediction {
            mean: self.shift + self.scale * p.mean,
            variance: self.scale * self.scale * p.variance,
        }
    }

    /// Posterior of the latent `f` at unit-cube `x`, in data units.
    ///
    /// # Errors
    /// [`GpError`] for a bad `x`.
    pub fn predict(&self, x: &[f64]) -> Result<Prediction, GpError> {
        Ok(self.to_data_units(self.gp.predict(x)?))
    }

    /// Posterior and its gradients in `x`, in data units.
    ///
    /// # Errors
    /// [`GpError`] for a bad `x` or buffer.
    pub fn predict_with_grad(
        &self,
        x: &[f64],
        d_mean: &mut [f64],
        d_variance: &mut [f64],
    ) -> Result<Prediction, GpError> {
        let p = self.gp.predict_with_grad(x, d_mean, d_variance)?;
        d_mean.iter_mut().for_each(|g| *g *= self.scale);
        d_variance
            .iter_mut()
            .for_each(|g| *g *= self.scale * self.scale);
        Ok(self.to_data_units(p))
    }

    /// Posteriors at the row-major points `xs`, in data units.
    ///
    /// # Errors
    /// [`GpError`] for a bad buffer or coordinate.
    pub fn predict_batch(&self, xs: &[f64], out: &mut [Prediction]) -> Result<(), GpError> {
        self.gp.predict_batch(xs, out)?;
        for o in out.iter_mut() {
            *o = self.to_data_units(*o);
        }
        Ok(())
    }
}

impl Surrogate for FittedGp {
    type Error = GpError;

    fn dim(&self) -> usize {
        self.raw.dim()
    }

    fn predict(&self, x: &[f64]) -> Result<Prediction, GpError> {
        FittedGp::predict(self, x)
    }

    fn predict_with_grad(
        &self,
        x: &[f64],
        d_mean: &mut [f64],
        d_variance: &mut [f64],
    ) -> Result<Prediction, GpError> {
        FittedGp::predict_with_grad(self, x, d_mean, d_variance)
    }

    fn predict_batch(&self, xs: &[f64], out: &mut [Prediction]) -> Result<(), GpError> {
        FittedGp::predict_batch(self, xs, out)
    }
}

#[cfg(test)]
mod tests;
