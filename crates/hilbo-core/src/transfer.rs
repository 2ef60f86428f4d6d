//! Priors from earlier subjects: a population prior mean with a learned
//! weight.
//!
//! # Model
//!
//! The finished evaluations of `K` earlier subjects `(x_kj, y_kj, v_kj)`
//! (settings in the unit cube, estimated costs and their variances) are
//! centred per subject, `y_kj - ybar_k` (people differ in their unassisted
//! cost; the prior is about the *shape* of the landscape), pooled, and fitted
//! by one MAP Gaussian process with a learned homoscedastic noise on top of
//! the per-point variances (the differences between people are noise to the
//! pooled model). Its posterior mean, less its constant, is the population
//! prior mean `p(x)`: how much costlier than average the population finds a
//! setting.
//!
//! The new subject's costs are modelled as
//!
//! ```text
//! y_i = m + s p(x_i) + g(x_i) + e_i,   g ~ GP(0, k),   e_i ~ N(0, sigma_i^2)
//! ```
//!
//! with the weight `s` given a Gaussian prior `N(s_0, tau^2)` (default
//! `N(1, 0.5^2)`) and a flat prior on `m`: an explicit linear mean with
//! basis `[1, p(x)]` (Rasmussen and Williams 2006, 2.7). For fixed kernel
//! hyperparameters, with `C = K + Sigma` and `B = [1, p(X)]`, the posterior
//! mode of `(m, s)` is the generalised least-squares solution
//!
//! ```text
//! (B^T C^{-1} B + diag(0, 1/tau^2)) [m, s]^T = B^T C^{-1} y + [0, s_0/tau^2]^T
//! ```
//!
//! ([`weight_posterior`]), clamped to `0 <= s <= MAX_WEIGHT`
//! ([`MAX_WEIGHT`]; `m` re-solved at the bound). With few data the weight
//! stays near `s_0` and the prior mean guides the search; as the new
//! person's data accumulate, `s` follows them, and it falls to 0 when they
//! disagree with the population (a negative weight, a landscape the
//! opposite of the population's, is clamped to no prior at all). With
//! `s = 0` the model is the no-prior model on the same data.
//!
//! The optimiser ([`crate::optimizer`]) uses it by fitting the kernel
//! hyperparameters on the residuals `y - s p(X)` and predicting
//! `s p(x) + g(x)`; the uncertainty of `p` and of `s` is not added to the
//! posterior variance.
//!
//! With [`PriorLengthscales::Population`] the earlier people also inform
//! the kernel of `g`: the session's lengthscale prior is moved, parameter
//! by parameter, so that its mode is at the pooled model's lengthscale
//! ([`crate::fit::FitParams::lengthscale_modes`]; a hierarchical prior on
//! the hyperparameters with the population's values as its centre, as in
//! the pre-trained priors of Wang et al. 2024). Eight exploration points in
//! six dimensions hardly determine six lengthscales; a hundred and more
//! pooled evaluations do.
//!
//! Why this and not an ensemble of the earlier subjects' models (RGPE,
//! Feurer, Letham and Bakshy 2018): with 8-40 noisy evaluations per person
//! in six dimensions, each earlier person's own model is weak, and a
//! ranking loss on 8 exploration points hardly separates them; one pooled
//! model and one weight are estimated from all the data and have a closed
//! form, so a resumed session recomputes them exactly.
//!
//! # References
//! - C. E. Rasmussen and C. K. I. Williams (2006), *Gaussian Processes for
//!   Machine Learning*, 2.7 (explicit basis functions).
//! - Z. Wang, G. E. Dahl, K. Swersky, C. Lee, Z. Nado, J. Gilmer, J. Snoek
//!   and Z. Ghahramani (2024), Pre-trained Gaussian processes for Bayesian
//!   optimization, JMLR 25 (HyperBO).
//! - M. Feurer, B. Letham and E. Bakshy (2018), Scalable meta-learning for
//!   Bayesian optimization using ranking-weighted Gaussian process
//!   ensembles, AutoML workshop (RGPE).

use serde::{Deserialize, Serialize};

use crate::fit::{FitError, FitParams, FittedGp};
use crate::gp::{Gp, GpData, GpError, Hyperparameters};
use crate::linalg::JitterPolicy;

/// The largest weight `s` of the prior mean.
pub const MAX_WEIGHT: f64 = 3.0;

/// Why a population prior could not be built or used.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TransferError {
    /// No earlier subject has an evaluation.
    #[error("a prior needs at least one earlier subject with at least two evaluations")]
    NoData,
    /// A subject's evaluations do not fit the space.
    #[error("earlier subject `{label}`: {reason}")]
    BadSubject {
        /// The subject's label (e.g. its journal's file name).
        label: String,
        /// What is wrong.
        reason: String,
    },
    /// A setting is out of range.
    #[error("prior: `{field}` = {value} is out of range (allowed: {allowed})")]
    BadConfig {
        /// The field.
        field: &'static str,
        /// The value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
    /// The pooled model could not be fitted.
    #[error("fitting the population model: {0}")]
    Fit(#[from] FitError),
    /// The pooled model could not be built.
    #[error("population model: {0}")]
    Gp(#[from] GpError),
}

/// One earlier subject's finished evaluations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PriorSubject {
    /// Where they come from (a journal's file name, a member's index).
    pub label: String,
    /// The settings, in the unit cube of the parameter space.
    pub x: Vec<Vec<f64>>,
    /// The estimated costs.
    pub mean: Vec<f64>,
    /// Their variances.
    pub variance: Vec<f64>,
}

/// Where a new person's lengthscales are drawn towards.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorLengthscales {
    /// The session's own lengthscale prior, the same on every parameter
    /// (the default).
    #[default]
    Own,
    /// The session's lengthscale prior moved, parameter by parameter, so
    /// that its mode is at the pooled model's lengthscale of that parameter
    /// (its shape unchanged): what the earlier people's landscapes say about
    /// how fast the cost changes along each parameter.
    Population,
}

/// The weight prior `N(weight_mean, weight_sd^2)`, the lengthscales' centre
/// and the fit's seed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PriorSettings {
    /// Prior mean `s_0` of the weight, in `[0, 3]` (default 1: the new
    /// person is like the population).
    pub weight_mean: f64,
    /// Prior sd `tau` of the weight, in `(0, 10]` (default 0.5).
    pub weight_sd: f64,
    /// Where the residual GP's lengthscales are drawn towards (default
    /// [`PriorLengthscales::Own`]).
    pub lengthscales: PriorLengthscales,
    /// How the weight is judged (default [`PriorWeighting::Posterior`]; not
    /// written when it is the default, so states of before read back
    /// unchanged).
    #[serde(skip_serializing_if = "PriorWeighting::is_posterior")]
    pub weighting: PriorWeighting,
    /// Seed of the pooled fit's starts.
    pub seed: u64,
}

/// How the prior's weight `s` is chosen at a refit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PriorWeighting {
    /// The posterior mode under the weight prior (the default).
    #[default]
    Posterior,
    /// The posterior mode times the probability that the prior ranks the
    /// person's own evaluations better than the person's own model does
    /// out of sample ([`ranking_weight`], after RGPE): a prior whose
    /// valley the person's data contradict loses its weight.
    Ranking,
}

impl PriorWeighting {
    /// Whether this is the default, [`PriorWeighting::Posterior`] (which
    /// serialisations leave out).
    pub fn is_posterior(&self) -> bool {
        *self == Self::Posterior
    }
}

impl Default for PriorSettings {
    fn default() -> Self {
        Self {
            weight_mean: 1.0,
            weight_sd: 0.5,
            lengthscales: PriorLengthscales::Own,
            weighting: PriorWeighting::Posterior,
            seed: 0,
        }
    }
}

impl PriorSettings {
    /// Validate.
    ///
    /// # Errors
    /// [`TransferError::BadConfig`] naming the field and its range.
    pub fn check(&self) -> Result<(), TransferError> {
        if !(self.weight_mean.is_finite() && (0.0..=MAX_WEIGHT).contains(&self.weight_mean)) {
            return Err(TransferError::BadConfig {
                field: "weight_mean",
                value: self.weight_mean,
                allowed: "in [0, 3]",
            });
        }
        if !(self.weight_sd.is_finite() && self.weight_sd > 0.0 && self.weight_sd <= 10.0) {
            return Err(TransferError::BadConfig {
                field: "weight_sd",
                value: self.weight_sd,
                allowed: "in (0, 10]",
            });
        }
        Ok(())
    }
}

/// Who contributed to a prior.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PriorSource {
    /// The subject's label.
    pub label: String,
    /// Its evaluations.
    pub evaluations: usize,
    /// The mean of its estimates, subtracted before pooling.
    pub mean: f64,
}

/// A fitted population prior: the pooled, centred data and the MAP
/// hyperparameters of their model. Plain data, so it is journaled with a
/// session and rebuilt exactly ([`PriorMean::new`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PopulationPrior {
    /// The earlier subjects.
    pub sources: Vec<PriorSource>,
    /// Pooled settings (unit cube).
    pub x: Vec<Vec<f64>>,
    /// Pooled centred costs.
    pub y: Vec<f64>,
    /// Their variances.
    pub variance: Vec<f64>,
    /// The pooled model's hyperparameters (data units).
    pub hyperparameters: Hyperparameters,
    /// The weight prior.
    pub settings: PriorSettings,
}

impl PopulationPrior {
    /// Centre, pool and fit the earlier subjects' evaluations in a
    /// `dim`-dimensional unit cube. Subjects with fewer than two
    /// evaluations are refused (one value has no shape).
    ///
    /// # Errors
    /// [`TransferError::BadSubject`] for a setting of another dimension or
    /// outside the unit cube, a non-finite value, a negative variance, or
    /// mismatched lengths; [`TransferError::NoData`];
    /// [`TransferError::BadConfig`]; a fit error.
    pub fn fit(
        subjects: &[PriorSubject],
        dim: usize,
        settings: PriorSettings,
    ) -> Result<Self, TransferError> {
        settings.check()?;
        if subjects.is_empty() {
            return Err(TransferError::NoData);
        }
        let (mut x, mut y, mut variance, mut sources) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for s in subjects {
            let bad = |reason: String| TransferError::BadSubject {
                label: s.label.clone(),
                reason,
            };
            let n = s.mean.len();
            if s.x.len() != n || s.variance.len() != n {
                return Err(bad(format!(
                    "{} settings, {} estimates and {} variances",
                    s.x.len(),
                    n,
                    s.variance.len()
                )));
            }
            if n < 2 {
                return Err(bad(format!("{n} evaluation(s); at least 2 are needed")));
            }
            for (j, u) in s.x.iter().enumerate() {
                if u.len() != dim {
                    return Err(bad(format!(
                        "evaluation {j} has {} parameters, the space has {dim}",
                        u.len()
                    )));
                }
                if u.iter().any(|v| !(0.0..=1.0).contains(v)) {
                    return Err(bad(format!("evaluation {j} is outside the space")));
                }
                if !(s.mean[j].is_finite() && s.variance[j].is_finite() && s.variance[j] >= 0.0) {
                    return Err(bad(format!(
                        "evaluation {j}: estimate {} with variance {}",
                        s.mean[j], s.variance[j]
                    )));
                }
            }
            let mean = s.mean.iter().sum::<f64>() / n as f64;
            x.extend(s.x.iter().cloned());
            y.extend(s.mean.iter().map(|v| v - mean));
            variance.extend_from_slice(&s.variance);
            sources.push(PriorSource {
                label: s.label.clone(),
                evaluations: n,
                mean,
            });
        }
        let config = FitParams {
            learn_noise: true,
            seed: settings.seed,
            ..FitParams::default()
        }
        .check()?;
        let data = GpData::from_rows(&x, &y, &variance)?;
        let fitted = FittedGp::fit(data, &config)?;
        Ok(Self {
            sources,
            x,
            y,
            variance,
            hyperparameters: fitted.hyperparameters().clone(),
            settings,
        })
    }

    /// The input dimension.
    pub fn dim(&self) -> usize {
        self.hyperparameters.dim()
    }

    /// The modes of the new person's lengthscale priors: the pooled model's
    /// lengthscales with [`PriorLengthscales::Population`], `None` (the
    /// session's own prior) with [`PriorLengthscales::Own`].
    pub fn lengthscale_modes(&self) -> Option<Vec<f64>> {
        match self.settings.lengthscales {
            PriorLengthscales::Own => None,
            PriorLengthscales::Population => Some(self.hyperparameters.lengthscales().to_vec()),
        }
    }
}

/// A [`PopulationPrior`] ready to evaluate: `p(x)`, the pooled posterior
/// mean less its constant.
#[derive(Debug, Clone)]
pub struct PriorMean {
    spec: PopulationPrior,
    gp: Gp,
}

impl PriorMean {
    /// Build the pooled model from the journaled data and hyperparameters.
    ///
    /// # Errors
    /// [`TransferError::Gp`] for inconsistent data, [`TransferError::BadConfig`]
    /// for a bad weight prior.
    pub fn new(spec: PopulationPrior) -> Result<Self, TransferError> {
        spec.settings.check()?;
        let data = GpData::from_rows(&spec.x, &spec.y, &spec.variance)?;
        let gp = Gp::new(data, &spec.hyperparameters, JitterPolicy::default())?;
        Ok(Self { spec, gp })
    }

    /// The prior it was built from.
    pub fn spec(&self) -> &PopulationPrior {
        &self.spec
    }

    /// The input dimension.
    pub fn dim(&self) -> usize {
        self.spec.dim()
    }

    /// `p(u)` at a unit-cube point.
    ///
    /// # Errors
    /// [`GpError`] for a point of the wrong length or a non-finite one.
    pub fn value(&self, u: &[f64]) -> Result<f64, GpError> {
        let mut g = vec![0.0; u.len()];
        self.value_with_grad(u, &mut g)
    }

    /// `p(u)` and `dp/du` into `grad`.
    ///
    /// # Errors
    /// As [`PriorMean::value`], and a gradient buffer of the wrong length.
    pub fn value_with_grad(&self, u: &[f64], grad: &mut [f64]) -> Result<f64, GpError> {
        Ok(self.gp.mean_with_grad(u, grad)? - self.spec.hyperparameters.mean())
    }
}

/// The posterior mode `(m, s)` of the constant and the prior weight for
/// observations `y` with prior-mean values `p` under the covariance of
/// `gp` (its data's inputs and noise and its kernel; its observations and
/// mean are not used), weight prior `N(s0, tau^2)`, `s` clamped to
/// `[0, MAX_WEIGHT]`.
///
/// # Errors
/// [`GpError::DimensionMismatch`] when `y` or `p` do not have one entry per
/// training point of `gp`, or a solve error.
pub fn weight_posterior(
    gp: &Gp,
    y: &[f64],
    p: &[f64],
    settings: &PriorSettings,
) -> Result<(f64, f64), GpError> {
    let n = gp.len();
    for (what, v) in [("observations", y), ("prior-mean values", p)] {
        if v.len() != n {
            return Err(GpError::DimensionMismatch {
                what,
                expected: n,
                got: v.len(),
            });
        }
    }
    let mut c1 = vec![1.0; n];
    gp.solve_in_place(&mut c1)?;
    let mut cp = p.to_vec();
    gp.solve_in_place(&mut cp)?;
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let prec = 1.0 / (settings.weight_sd * settings.weight_sd);
    let a11 = c1.iter().sum::<f64>();
    let a12 = dot(&c1, p);
    let a22 = dot(&cp, p) + prec;
    let b1 = dot(&c1, y);
    let b2 = dot(&cp, y) + settings.weight_mean * prec;
    let det = a11 * a22 - a12 * a12;
    let s = if det > 0.0 && a11 > 0.0 {
        (a11 * b2 - a12 * b1) / det
    } else {
        settings.weight_mean
    };
    let s = if s.is_finite() {
        s.clamp(0.0, MAX_WEIGHT)
    } else {
        settings.weight_mean
    };
    let m = (b1 - a12 * s) / a11;
    Ok((m, s))
}

/// Samples of the own model's leave-one-out predictions in
/// [`ranking_weight`].
pub const RANKING_SAMPLES: usize = 256;

/// The probability that the population prior ranks the person's
/// evaluations better than the person's own model does, the weight RGPE
/// gives a base model (Feurer, Letham and Bakshy 2018).
///
/// The ranking loss of values `f` is the number of pairs `i < j` that `f`
/// and the observations `y` order differently. The prior's values are
/// `p`; the own model's are its leave-one-out predictions of each `y_i`
/// from the others, `N(y_i - a_i / d_i, 1 / d_i)` with `a = K^-1 (y -
/// own_mean)` and `d_i = [K^-1]_ii` (Rasmussen and Williams 2006, 5.12),
/// under the covariance of `gp` (its inputs, noise and kernel; its
/// observations are not used) and the own model's mean `own_mean` at the
/// observed points. The result is the share of [`RANKING_SAMPLES`] draws of
/// those predictions (ChaCha8 seeded by `seed`) whose loss exceeds the
/// prior's, ties counted half; 1 with fewer than three observations (no
/// pair to judge by).
///
/// # Errors
/// [`GpError::DimensionMismatch`] when `y`, `own_mean` or `p` do not have
/// one entry per training point of `gp`, or a solve error.
pub fn ranking_weight(
    gp: &Gp,
    y: &[f64],
    own_mean: &[f64],
    p: &[f64],
    seed: u64,
) -> Result<f64, GpError> {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let n = gp.len();
    for (what, v) in [
        ("observations", y),
        ("own-model means", own_mean),
        ("prior-mean values", p),
    ] {
        if v.len() != n {
            return Err(GpError::DimensionMismatch {
                what,
                expected: n,
                got: v.len(),
            });
        }
    }
    if n < 3 {
        return Ok(1.0);
    }
    let mut a: Vec<f64> = y.iter().zip(own_mean).map(|(y, m)| y - m).collect();
    gp.solve_in_place(&mut a)?;
    let mut loo = Vec::with_capacity(n);
    for i in 0..n {
        let mut e = vec![0.0; n];
        e[i] = 1.0;
        gp.solve_in_place(&mut e)?;
        let d = e[i];
        if !(d.is_finite() && d > 0.0) {
            return Ok(1.0);
        }
        loo.push((y[i] - a[i] / d, (1.0 / d).sqrt()));
    }
    let loss = |f: &[f64]| {
        let mut k = 0usize;
        for i in 0..n {
            for j in i + 1..n {
                if (f[i] < f[j]) != (y[i] < y[j]) {
                    k += 1;
                }
            }
        }
        k
    };
    let prior_loss = loss(p);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut f = vec![0.0; n];
    let mut wins = 0.0;
    for _ in 0..RANKING_SAMPLES {
        for (f, (mu, sd)) in f.iter_mut().zip(&loo) {
            let z: f64 = StandardNormal.sample(&mut rng);
            *f = mu + sd * z;
        }
        let own = loss(&f);
        if prior_loss < own {
            wins += 1.0;
        } else if prior_loss == own {
            wins += 0.5;
        }
    }
    Ok(wins / RANKING_SAMPLES as f64)
}

/// The model's residual observations `y_i - s p_i`.
pub fn residuals(y: &[f64], p: &[f64], s: f64) -> Vec<f64> {
    y.iter().zip(p).map(|(y, p)| y - s * p).collect()
}

/// The hyperparameters `h` with the constant mean `m`.
///
/// # Errors
/// [`GpError::BadHyperparameter`] for a non-finite `m`.
pub fn with_mean(h: &Hyperparameters, m: f64) -> Result<Hyperparameters, GpError> {
    Hyperparameters::new(
        h.kernel(),
        h.lengthscales().to_vec(),
        h.signal_variance(),
        m,
        h.noise_variance(),
    )
}

#[cfg(test)]
mod tests;
