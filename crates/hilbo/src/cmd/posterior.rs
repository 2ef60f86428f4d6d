//! `hilbo posterior`: the Gaussian-process posterior of the latent cost at
//! given points, and the log marginal likelihood of the history.
//!
//! # Model
//!
//! The history's rows `(x_i, y_i, sigma_i^2)` (columns: parameters, `mean`,
//! `variance`) are observations `y_i = f(x_i) + e_i`,
//! `e_i ~ N(0, sigma_i^2 + s_n^2)`, `f ~ GP(m, s^2 g(r^2))` with
//! `r^2 = sum_k (x_k - x'_k)^2 / l_k^2` (thesis eq 1.3, 1.4, 1.11; see
//! [`hilbo_core::gp`]). For each `--at` point the output is the posterior
//! mean and variance of the latent `f` (noise not included), and
//! `log_marginal_likelihood` is `log p(y | theta)` (eq 1.8) in the data's
//! units.
//!
//! # Units of the hyperparameters
//!
//! **The inputs are always used as given**: the lengthscales `l_k` are in
//! the units of the parameter columns (a lengthscale of 50 for a force in N
//! means 50 N), `s^2`, `m` and `s_n^2` in the units of the `mean` column
//! (`s^2` and `s_n^2` squared). There is no unit-cube scaling and no output
//! standardisation in the formulas above, so any GP implementation given the
//! same numbers (e.g. scikit-learn's `ConstantKernel(s^2) * RBF(l)` or
//! `* Matern(l, nu)` with `alpha = sigma_i^2 + s_n^2` on `y - m`) computes the
//! same posterior and log marginal likelihood. A `--space`, when given, only
//! checks that the history and the `--at` points lie inside it and fixes the
//! names and order of the parameter columns.
//!
//! - With `--hyperparameters HP.json` those values are used, nothing is
//!   fitted.
//! - Without, the hyperparameters are fitted by MAP exactly as the optimiser
//!   does (Matérn 5/2, [`hilbo_core::fit::FittedGp`] on unit-cube inputs and
//!   standardised outputs). The unit cube is the space's box, or without a
//!   space the history's bounding box per parameter (width 1 for a
//!   parameter with a single value). The fitted lengthscales are then
//!   converted to the input units (`l_k = width_k * l_k^unit`) and the
//!   posterior is computed from them as above; the `hyperparameters` field
//!   of the JSON output is in that form, so that passing it back with
//!   `--hyperparameters` reproduces the output.
//!
//! The Cholesky factorisation of `K + Sigma + s_n^2 I` adds an escalating
//! diagonal jitter only when it is not numerically positive definite (e.g.
//! duplicate points with zero variance); the jitter used is reported.
//!
//! The observation model is chosen by [`Likelihood`]. With
//! `--likelihood student-t` the points' posterior is that of the Student-t
//! model sampled by Gibbs steps ([`hilbo_core::mcmc::StudentTGp`], thesis
//! eq 1.9, 1.10; the history's variances are a floor under each point's
//! sampled outlier variance), fitted on the same unit cube and standardised
//! outputs as the MAP fit, averaged over the kept samples; `--seed` seeds the
//! chain. `hyperparameters` and `log_marginal_likelihood` then report the
//! Gaussian MAP fit the chain starts from, and `outlier_variances` the
//! posterior mean of each history row's outlier variance (data units).
//! `--hyperparameters` cannot be combined with it (the hyperparameters are
//! sampled).

use std::path::PathBuf;

use anyhow::Context;
use clap::ValueEnum;
use hilbo_core::fit::{FitConfig, FittedGp};
use hilbo_core::gp::{Gp, GpData, Hyperparameters};
use hilbo_core::linalg::JitterPolicy;
use hilbo_core::mcmc::{McmcParams, StudentTGp, StudentTParams};
use hilbo_core::space::Space;
use serde::Serialize;

use crate::files::{History, read_history, read_hyperparameters, read_points, read_space};
use crate::output::print_json;

/// Arguments of `hilbo posterior`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// History CSV: one column per parameter plus `mean` and `variance`.
    #[arg(long, value_name = "FILE")]
    pub history: PathBuf,
    /// Points CSV: the parameter columns (same names as the history).
    #[arg(long, value_name = "FILE")]
    pub at: PathBuf,
    /// Parameter space TOML; points outside it are rejected.
    #[arg(long, value_name = "FILE")]
    pub space: Option<PathBuf>,
    /// Fixed hyperparameters JSON `{"kernel", "lengthscales", "signal_variance",
    /// "mean", "noise_variance"}` in the data's own units; no fit.
    #[arg(long, value_name = "FILE")]
    pub hyperparameters: Option<PathBuf>,
    /// Observation model.
    #[arg(long, value_enum, default_value_t = Likelihood::Gaussian)]
    pub likelihood: Likelihood,
    /// Seed of the MAP fit's quasi-random starts (without --hyperparameters).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print one JSON document.
    #[arg(long)]
    pub json: bool,
}

/// The observation model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Likelihood {
    /// Gaussian noise with the history's per-point variances (eq 1.11).
    Gaussian,
    /// Student-t noise by Gibbs sampling (eq 1.9, 1.10), MCMC.
    #[value(name = "student-t")]
    StudentT,
}

/// Where the hyperparameters come from.
#[derive(Debug, Clone)]
pub enum HyperparameterSource {
    /// Given, in the inputs' units.
    Fixed(Hyperparameters),
    /// MAP fit on the unit cube of this box (lower, width per parameter).
    Map {
        /// `(lower, width)` per parameter.
        scaling: Vec<(f64, f64)>,
        /// Seed of the fit's starts.
        seed: u64,
    },
}

/// Checked options of [`posterior`].
#[derive(Debug, Clone)]
pub struct PosteriorOptions {
    /// The observation model.
    pub likelihood: Likelihood,
    /// The hyperparameters.
    pub hyperparameters: HyperparameterSource,
}

/// The posterior at one point.
#[derive(Debug, Clone, Serialize)]
pub struct PointPosterior {
    /// The point, in the inputs' units.
    pub x: Vec<f64>,
    /// Posterior mean of the latent `f`.
    pub mean: f64,
    /// Posterior variance of the latent `f`.
    pub variance: f64,
}

/// What [`posterior`] computed.
#[derive(Debug, Clone, Serialize)]
pub struct PosteriorReport {
    /// `log p(y | theta)` in the data's units.
    pub log_marginal_likelihood: f64,
    /// One entry per `--at` point, in file order.
    pub points: Vec<PointPosterior>,
    /// The hyperparameters used, in the inputs' units.
    pub hyperparameters: Hyperparameters,
    /// Whether they were fitted (MAP) rather than given.
    pub fitted: bool,
    /// Diagonal jitter the factorisation needed (0 when none).
    pub jitter: f64,
    /// Student-t only: posterior mean outlier variance per history row.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outlier_variances: Option<Vec<f64>>,
}

/// The unit-cube box for the MAP fit: the space's, or the history's
/// bounding box.
fn scaling(history: &History, space: Option<&Space>) -> Vec<(f64, f64)> {
    match space {
        Some(s) => s
            .parameters()
            .iter()
            .map(|p| (p.lower(), p.width()))
            .collect(),
        None => (0..history.names.len())
            .map(|j| {
                let lo = history.x.iter().map(|x| x[j]).fold(f64::INFINITY, f64::min);
                let hi = history
                    .x
                    .iter()
                    .map(|x| x[j])
                    .fold(f64::NEG_INFINITY, f64::max);
                let w = hi - lo;
                (lo, if w > 0.0 && w.is_finite() { w } else { 1.0 })
            })
            .collect(),
    }
}

fn map_hyperparameters(
    history: &History,
    scaling: &[(f64, f64)],
    seed: u64,
) -> anyhow::Result<Hyperparameters> {
    let unit: Vec<Vec<f64>> = history
        .x
        .iter()
        .map(|x| {
            x.iter()
                .zip(scaling)
                .map(|(v, (lo, w))| ((v - lo) / w).clamp(0.0, 1.0))
                .collect()
        })
        .collect();
    let data = GpData::from_rows(&unit, &history.mean, &history.variance)?;
    let fitted = FittedGp::fit(data, &FitConfig::default().with_seed(seed))
        .context("MAP fit of the hyperparameters")?;
    let h = fitted.hyperparameters();
    let lengthscales = h
        .lengthscales()
        .iter()
        .zip(scaling)
        .map(|(l, (_, w))| l * w)
        .collect();
    Ok(Hyperparameters::new(
        h.kernel(),
        lengthscales,
        h.signal_variance(),
        h.mean(),
        h.noise_variance(),
    )?)
}

/// The posterior at `at` given `history`.
///
/// # Errors
/// When the fit fails, the hyperparameters do not match the data, or the
/// covariance cannot be factored with any allowed jitter.
pub fn posterior(
    history: &History,
    at: &[Vec<f64>],
    options: &PosteriorOptions,
) -> anyhow::Result<PosteriorReport> {
    match options.likelihood {
        Likelihood::Gaussian => gaussian_posterior(history, at, &options.hyperparameters),
        Likelihood::StudentT => student_t_posterior(history, at, &options.hyperparameters),
    }
}

fn to_unit(x: &[f64], scaling: &[(f64, f64)]) -> Vec<f64> {
    x.iter()
        .zip(scaling)
        .map(|(v, (lo, w))| ((v - lo) / w).clamp(0.0, 1.0))
        .collect()
}

fn student_t_posterior(
    history: &History,
    at: &[Vec<f64>],
    source: &HyperparameterSource,
) -> anyhow::Result<PosteriorReport> {
    let HyperparameterSource::Map { scaling, seed } = source else {
        anyhow::bail!(
            "--likelihood student-t samples the hyperparameters by MCMC; drop --hyperparameters"
        );
    };
    let mut report = gaussian_posterior(history, at, source)?;
    let unit: Vec<Vec<f64>> = history.x.iter().map(|x| to_unit(x, scaling)).collect();
    let data = GpData::from_rows(&unit, &history.mean, &history.variance)?;
    let defaults = StudentTParams::default();
    let config = StudentTParams {
        chain: McmcParams {
            seed: *seed,
            ..defaults.chain.clone()
        },
        ..defaults
    }
    .check()?;
    let model = StudentTGp::fit(&data, &config).context("Student-t Gibbs sampler")?;
    // Query points are mapped without clamping (the model extrapolates).
    let flat: Vec<f64> = at
        .iter()
        .flat_map(|x| x.iter().zip(scaling).map(|(v, (lo, w))| (v - lo) / w))
        .collect();
    let preds = model.predict(&flat)?;
    for (p, q) in report.points.iter_mut().zip(preds) {
        p.mean = q.mean;
        p.variance = q.variance;
    }
    report.outlier_variances = Some(model.outlier_variances());
    Ok(report)
}

fn gaussian_posterior(
    history: &History,
    at: &[Vec<f64>],
    source: &HyperparameterSource,
) -> anyhow::Result<PosteriorReport> {
    let (hyper, fitted) = match source {
        HyperparameterSource::Fixed(h) => (h.clone(), false),
        HyperparameterSource::Map { scaling, seed } => {
            (map_hyperparameters(history, scaling, *seed)?, true)
        }
    };
    let data = GpData::from_rows(&history.x, &history.mean, &history.variance)?;
    let gp = Gp::new(data, &hyper, JitterPolicy::default())
        .context("conditioning the Gaussian process on the history")?;
    let points = at
        .iter()
        .map(|x| {
            let p = gp.predict(x)?;
            Ok(PointPosterior {
                x: x.clone(),
                mean: p.mean,
                variance: p.variance,
            })
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok(PosteriorReport {
        log_marginal_likelihood: gp.log_marginal_likelihood(),
        points,
        hyperparameters: hyper,
        fitted,
        jitter: gp.jitter(),
        outlier_variances: None,
    })
}

/// Refuse a report with a non-finite number (hyperparameters outside the
/// numerically usable range): never print `null` as a posterior.
fn check_finite(report: &PosteriorReport) -> anyhow::Result<()> {
    if !report.log_marginal_likelihood.is_finite() {
        anyhow::bail!(
            "the log marginal likelihood is {} with these hyperparameters (lengthscales, signal_variance or noise_variance outside the numerically usable range)",
            report.log_marginal_likelihood
        );
    }
    for (i, p) in report.points.iter().enumerate() {
        if !(p.mean.is_finite() && p.variance.is_finite()) {
            anyhow::bail!(
                "the posterior at --at row {} is not finite (mean {}, variance {}): lengthscales, signal_variance or noise_variance are outside the numerically usable range",
                i + 1,
                p.mean,
                p.variance
            );
        }
    }
    Ok(())
}

/// Run `hilbo posterior`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let space = args.space.as_deref().map(read_space).transpose()?;
    let history = read_history(&args.history, space.as_ref())?;
    let at = read_points(&args.at, &history.names, space.as_ref())?;
    let hyperparameters = match &args.hyperparameters {
        Some(path) => HyperparameterSource::Fixed(read_hyperparameters(path, history.names.len())?),
        None => HyperparameterSource::Map {
            scaling: scaling(&history, space.as_ref()),
            seed: args.seed,
        },
    };
    let options = PosteriorOptions {
        likelihood: args.likelihood,
        hyperparameters,
    };
    let report = posterior(&history, &at, &options)
        .and_then(|r| check_finite(&r).map(|()| r))
        .with_context(|| {
            let mut files = format!("the history {}", args.history.display());
            if let Some(h) = &args.hyperparameters {
                files += &format!(" with the hyperparameters {}", h.display());
            }
            format!("no posterior for {files}")
        })?;
    if args.json {
        return print_json(&report);
    }
    let h = &report.hyperparameters;
    println!(
        "{} hyperparameters: kernel {}, lengthscales {:?}, signal variance {}, mean {}, noise variance {}",
        if report.fitted { "MAP" } else { "given" },
        serde_json::to_value(h.kernel())?
            .as_str()
            .unwrap_or("unknown"),
        h.lengthscales(),
        h.signal_variance(),
        h.mean(),
        h.noise_variance()
    );
    println!("log marginal likelihood {}", report.log_marginal_likelihood);
    if report.jitter > 0.0 {
        println!("diagonal jitter added: {}", report.jitter);
    }
    println!("{},mean,variance", history.names.join(","));
    for p in &report.points {
        let xs: Vec<String> = p.x.iter().map(f64::to_string).collect();
        println!("{},{},{}", xs.join(","), p.mean, p.variance);
    }
    Ok(())
}
