//! Slice-sampled GP hyperparameters and the integrated acquisition
//! (thesis 1.3, 1.4).
//!
//! # The chain
//!
//! On the standardised data of [`crate::fit`] (`y' = (y - ybar) / s_y`,
//! `sigma'^2_i = sigma_i^2 / s_y^2`) the target is the log posterior the MAP
//! fit maximises,
//! `ln p(theta | y') = ln p(y' | theta) + ln p(theta) + const`
//! (eq 1.8 with the per-point noise of eq 1.11 and the priors of
//! [`crate::prior`], flat in the mean), restricted to the fit's box
//! [`crate::fit::HyperBounds`] (outside it the density is 0: the box is
//! where the mean's flat prior lives, and it keeps the chain away from
//! lengthscales no design can resolve). Each sweep updates every coordinate
//! of `theta` once by a slice step ([`super::slice`]); each density
//! evaluation is one Cholesky factorisation ([`crate::gp::LmlWorkspace`]).
//! A factorisation that fails even with the largest jitter counts as
//! density 0; a start where the density is not finite is an error.
//!
//! The chain starts at the MAP hyperparameters when the optimiser state has
//! them (they need not be fitted on the newest data: they are a start, not
//! a result), else at a fresh MAP fit, so that the burn-in only needs to
//! move from the mode into the bulk. After `burn_in` sweeps every
//! `thinning`-th state is kept.
//!
//! # The integrated acquisition
//!
//! With `M` kept samples `theta_k`, each gives a GP `mu_k, sigma_k^2` in data
//! units and its own incumbent `y*_k = min_i mu_k(x_i)` over the observed
//! points (thesis 1.4), and the acquisition is their average,
//! `EI(x) = (1/M) sum_k EI_k(x; y*_k)`, or for log-EI the logarithm of that
//! average, `ln (1/M) sum_k exp(ln EI_k(x))` (log-mean-exp, stable far from
//! the incumbents). It is maximised by the same
//! [`crate::acquisition::AcquisitionOptimizer`] (same candidates, restarts
//! and seed) as the MAP path, with every sample's incumbent point as an
//! extra start. The reported posterior is the mixture's moment-matched
//! Gaussian and the reported incumbent value the mean of the `y*_k`.
//!
//! # References
//!
//! - J. Snoek, H. Larochelle and R. P. Adams (2012), Practical Bayesian
//!   optimization of machine learning algorithms, NeurIPS, section 3.2
//!   (integrated acquisition by slice sampling).
//! - R. M. Neal (2003), Slice sampling, *Annals of Statistics* 31(3).

use std::sync::atomic::{AtomicBool, Ordering};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::slice::{SliceStats, effective_sample_size};
use super::{McmcConfig, McmcError};
use crate::Estimate;
use crate::acquisition::{
    AcquisitionFunction, AcquisitionOptimizer, Combination, MixtureObjective, Prediction,
    SurrogateObjective,
};
use crate::fit::{FitConfig, FittedGp, standardisation, to_data_units};
use crate::gp::{Gp, GpData, Hyperparameters, LmlWorkspace};
use crate::kernel::KernelKind;
use crate::optimizer::{OptimizerState, Proposal, ProposalSource};

/// How a chain went.
#[derive(Debug, Clone, PartialEq)]
pub struct McmcDiagnostics {
    /// Slice-sampler counts over all sweeps (burn-in included).
    pub stats: SliceStats,
    /// Sweeps made.
    pub sweeps: usize,
    /// Names of the sampled coordinates (`log_lengthscale_1`, ..,
    /// `log_signal_variance`, `mean`, `log_noise_variance`).
    pub parameter_names: Vec<String>,
    /// Effective sample size of the kept samples, per coordinate.
    pub effective_sample_sizes: Vec<f64>,
    /// Mean log posterior (standardised units) over the kept samples.
    pub mean_log_posterior: f64,
}

impl McmcDiagnostics {
    /// The smallest effective sample size over the coordinates.
    pub fn min_effective_sample_size(&self) -> f64 {
        self.effective_sample_sizes
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min)
    }
}

pub(crate) fn parameter_names(dim: usize, learn_noise: bool) -> Vec<String> {
    let mut names: Vec<String> = (1..=dim).map(|k| format!("log_lengthscale_{k}")).collect();
    names.push("log_signal_variance".into());
    names.push("mean".into());
    if learn_noise {
        names.push("log_noise_variance".into());
    }
    names
}

pub(crate) fn ess_per_coordinate(samples: &[Vec<f64>], n_theta: usize) -> Vec<f64> {
    (0..n_theta)
        .map(|k| {
            let chain: Vec<f64> = samples.iter().map(|t| t[k]).collect();
            effective_sample_size(&chain)
        })
        .collect()
}

/// The box of the fit (`theta` space): `(lower, upper)`.
pub(crate) fn theta_box(fit: &FitConfig, dim: usize, learn_noise: bool) -> (Vec<f64>, Vec<f64>) {
    let b = &fit.params().bounds;
    let mut lower = vec![b.lengthscale.lower.ln(); dim];
    let mut upper = vec![b.lengthscale.upper.ln(); dim];
    lower.push(b.signal_variance.lower.ln());
    upper.push(b.signal_variance.upper.ln());
    lower.push(b.mean.lower);
    upper.push(b.mean.upper);
    if learn_noise {
        lower.push(b.noise_variance.lower.ln());
        upper.push(b.noise_variance.upper.ln());
    }
    (lower, upper)
}

/// The standardised `theta` of data-unit hyperparameters, clamped into the box.
pub(crate) fn standardised_theta(
    h: &Hyperparameters,
    shift: f64,
    scale: f64,
    learn_noise: bool,
    lower: &[f64],
    upper: &[f64],
) -> Result<Vec<f64>, McmcError> {
    let std = Hyperparameters::new(
        h.kernel(),
        h.lengthscales().to_vec(),
        h.signal_variance() / (scale * scale),
        (h.mean() - shift) / scale,
        h.noise_variance() / (scale * scale),
    )?;
    let mut t = std.theta(learn_noise);
    for k in 0..t.len() {
        t[k] = t[k].clamp(lower[k], upper[k]);
    }
    Ok(t)
}

/// Hyperparameter samples from a slice-sampled chain.
#[derive(Debug, Clone)]
pub struct HyperSamples {
    kernel: KernelKind,
    dim: usize,
    thetas: Vec<Vec<f64>>,
    shift: f64,
    scale: f64,
    diagnostics: McmcDiagnostics,
}

impl HyperSamples {
    /// Sample the hyperparameters of a GP on `data` (unit-cube inputs, raw
    /// outputs and per-point variances) under the kernel, priors, box,
    /// noise setting and jitter of `fit`, starting at `start` (data units;
    /// the default point of the MAP fit when `None`). `cancel` is checked
    /// between sweeps.
    ///
    /// # Errors
    /// [`McmcError::NoData`], [`McmcError::NonFiniteStart`] when the
    /// posterior cannot be evaluated at the start, [`McmcError::Cancelled`],
    /// [`McmcError::ShrinkFailed`], or a GP error for a mismatched start.
    pub fn sample(
        data: &GpData,
        fit: &FitConfig,
        mcmc: &McmcConfig,
        start: Option<&Hyperparameters>,
        cancel: Option<&AtomicBool>,
    ) -> Result<Self, McmcError> {
        if data.is_empty() {
            return Err(McmcError::NoData);
        }
        let p = fit.params();
        let (d, learn_noise) = (data.dim(), p.learn_noise);
        let (shift, scale) = standardisation(data.observations());
        let std_data = data.standardised(shift, scale);
        let n_theta = d + 2 + usize::from(learn_noise);
        let (lower, upper) = theta_box(fit, d, learn_noise);
        let mut theta = match start {
            Some(h) => {
                if h.dim() != d {
                    return Err(crate::gp::GpError::DimensionMismatch {
                        what: "start lengthscales",
                        expected: d,
                        got: h.dim(),
                    }
                    .into());
                }
                standardised_theta(h, shift, scale, learn_noise, &lower, &upper)?
            }
            None => {
                let mut t = vec![0.5f64.ln(); d];
                t.push(0.0);
                t.push(0.0);
                if learn_noise {
                    t.push(-4.0);
                }
                t
            }
        };
        let mut ws = LmlWorkspace::new(&std_data, p.kernel, learn_noise, 0.0, p.jitter)?;
        let priors = p.priors;
        let mut scratch = vec![0.0; n_theta];
        let mut log_post = |t: &[f64]| -> f64 {
            if t.iter()
                .zip(lower.iter().zip(&upper))
                .any(|(v, (lo, hi))| !(v >= lo && v <= hi))
            {
                return f64::NEG_INFINITY;
            }
            match ws.value(t) {
                Ok(lml) => {
                    scratch.iter_mut().for_each(|g| *g = 0.0);
                    lml + priors.log_density_theta(d, t, &mut scratch)
                }
                Err(_) => f64::NEG_INFINITY,
            }
        };
        let mut lp = log_post(&theta);
        if !lp.is_finite() {
            return Err(McmcError::NonFiniteStart { value: lp });
        }
        let prm = mcmc.params();
        let sampler = mcmc.slice_sampler(n_theta);
        let mut rng = ChaCha8Rng::seed_from_u64(prm.seed);
        let mut stats = SliceStats::default();
        let mut thetas = Vec::with_capacity(prm.samples);
        let mut lps = Vec::with_capacity(prm.samples);
        let sweeps = mcmc.sweeps();
        for s in 0..sweeps {
            if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
                return Err(McmcError::Cancelled);
            }
            lp = sampler.sweep(&mut theta, lp, &mut log_post, &mut rng, &mut stats)?;
            if s >= prm.burn_in && (s - prm.burn_in + 1) % prm.thinning == 0 {
                thetas.push(theta.clone());
                lps.push(lp);
            }
        }
        let diagnostics = McmcDiagnostics {
            stats,
            sweeps,
            parameter_names: parameter_names(d, learn_noise),
            effective_sample_sizes: ess_per_coordinate(&thetas, n_theta),
            mean_log_posterior: lps.iter().sum::<f64>() / lps.len().max(1) as f64,
        };
        Ok(Self {
            kernel: p.kernel,
            dim: d,
            thetas,
            shift,
            scale,
            diagnostics,
        })
    }

    /// Number of kept samples.
    pub fn len(&self) -> usize {
        self.thetas.len()
    }

    /// Whether no sample was kept (never after a successful run).
    pub fn is_empty(&self) -> bool {
        self.thetas.is_empty()
    }

    /// The kept samples as `theta` vectors in standardised units.
    pub fn standardised_thetas(&self) -> &[Vec<f64>] {
        &self.thetas
    }

    /// The standardisation `(ybar, s_y)` of the data.
    pub fn standardisation(&self) -> (f64, f64) {
        (self.shift, self.scale)
    }

    /// The kept samples as hyperparameters in data units.
    ///
    /// # Errors
    /// A GP error if a sample maps to invalid hyperparameters (not expected:
    /// the box keeps every value finite).
    pub fn hyperparameters(&self) -> Result<Vec<Hyperparameters>, McmcError> {
        self.thetas
            .iter()
            .map(|t| {
                let h = Hyperparameters::from_theta(self.kernel, self.dim, t, 0.0)?;
                Ok(to_data_units(&h, self.shift, self.scale)?)
            })
            .collect()
    }

    /// How the chain went.
    pub fn diagnostics(&self) -> &McmcDiagnostics {
        &self.diagnostics
    }
}

/// A fully Bayesian proposal with the chain's diagnostics.
#[derive(Debug, Clone)]
pub struct FullyBayesianProposal {
    /// The proposal (`source` is [`ProposalSource::FullyBayesian`]).
    pub proposal: Proposal,
    /// How the chain went.
    pub diagnostics: McmcDiagnostics,
    /// Whether the chain started at the state's MAP hyperparameters (else a
    /// MAP fit was run first).
    pub started_at_state_map: bool,
}

/// The fully Bayesian proposal for an optimiser state: sample the
/// hyperparameters, average the acquisition of `state.params` over the
/// samples and maximise it as [`crate::optimizer::Optimizer::ask`] does.
/// `cancel` is checked between sweeps and before the acquisition search.
///
/// # Errors
/// [`McmcError::NoData`], [`McmcError::Cancelled`], a sampler failure, a
/// bad state (params or observations), or an acquisition error. The
/// proposal is checked: inside the space, finite acquisition and posterior
/// ([`McmcError::InvalidProposal`] otherwise).
pub fn fully_bayesian_proposal(
    state: &OptimizerState,
    mcmc: &McmcConfig,
    cancel: Option<&AtomicBool>,
) -> Result<FullyBayesianProposal, McmcError> {
    let config = state.params.clone().check()?;
    if state.params.mean != crate::basis::MeanFunction::Constant {
        return Err(McmcError::UnsupportedModel(
            "the bowl mean function (mean = \"bowl\")",
        ));
    }
    if state.prior.is_some() {
        return Err(McmcError::UnsupportedModel("a prior from earlier subjects"));
    }
    if state.observations.is_empty() {
        return Err(McmcError::NoData);
    }
    let space = &state.space;
    let d = space.dim();
    let unit: Vec<Vec<f64>> = state
        .observations
        .iter()
        .map(|o| space.to_unit(&o.x))
        .collect::<Result<_, _>>()?;
    let y: Vec<f64> = state.observations.iter().map(|o| o.mean).collect();
    let v: Vec<f64> = state
        .observations
        .iter()
        .map(|o| o.variance * state.params.noise_scale)
        .collect();
    let data = GpData::from_rows(&unit, &y, &v)?;
    let fit = config.fit();
    let usable = state
        .hyperparameters
        .as_ref()
        .filter(|h| h.dim() == d && h.kernel() == fit.kernel());
    let (start, started_at_state_map) = match usable {
        Some(h) => (h.clone(), true),
        None => (
            FittedGp::fit(data.clone(), fit)?.hyperparameters().clone(),
            false,
        ),
    };
    let samples = HyperSamples::sample(&data, fit, mcmc, Some(&start), cancel)?;
    if cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
        return Err(McmcError::Cancelled);
    }
    let jitter = fit.params().jitter;
    let gps: Vec<Gp> = samples
        .hyperparameters()?
        .iter()
        .map(|h| Gp::new(data.clone(), h, jitter))
        .collect::<Result<_, _>>()?;
    let n = data.len();
    let flat = data.inputs();
    let mut out = vec![
        Prediction {
            mean: 0.0,
            variance: 0.0
        };
        n
    ];
    let kind = state.params.acquisition;
    let mut components = Vec::with_capacity(gps.len());
    let mut incumbents = Vec::with_capacity(gps.len());
    let mut start_index: Vec<usize> = Vec::new();
    for gp in &gps {
        gp.predict_batch(flat, &mut out)?;
        let mut best = 0;
        for (i, p) in out.iter().enumerate() {
            if p.mean < out[best].mean {
                best = i;
            }
        }
        if !start_index.contains(&best) {
            start_index.push(best);
        }
        let y_star = out[best].mean;
        incumbents.push(y_star);
        components.push(SurrogateObjective::new(
            gp,
            AcquisitionFunction::new(kind, y_star)?,
        )?);
    }
    let mut mixture = MixtureObjective::equal(components, Combination::for_kind(&kind))?;
    let starts: Vec<Vec<f64>> = start_index.iter().map(|&i| unit[i].clone()).collect();
    let mut optimizer = AcquisitionOptimizer::new(config.acquisition().clone());
    let optimum = optimizer.optimize(&mut mixture, &starts)?;
    let x = space.from_unit(&optimum.x)?;
    space.check(&x)?;
    if !optimum.value.is_finite() {
        return Err(McmcError::InvalidProposal(format!(
            "acquisition value {}",
            optimum.value
        )));
    }
    let posterior = Estimate::new(optimum.prediction.mean, optimum.prediction.variance)
        .map_err(|e| McmcError::InvalidProposal(e.to_string()))?;
    let incumbent_mean = incumbents.iter().sum::<f64>() / incumbents.len() as f64;
    Ok(FullyBayesianProposal {
        proposal: Proposal {
            x,
            acquisition: optimum.value,
            posterior,
            incumbent_mean,
            observations: n,
            source: ProposalSource::FullyBayesian {
                samples: samples.len(),
            },
        },
        diagnostics: samples.diagnostics().clone(),
        started_at_state_map,
    })
}

/// [`fully_bayesian_proposal`] without cancellation, returning only the
/// proposal: deterministic for a given state and config (the live engine's
/// simulated clock runs it synchronously).
///
/// # Errors
/// As [`fully_bayesian_proposal`].
pub fn compute_fully_bayesian(
    state: &OptimizerState,
    mcmc: &McmcConfig,
) -> Result<Proposal, McmcError> {
    Ok(fully_bayesian_proposal(state, mcmc, None)?.proposal)
}
