//! `hilbo suggest`: ask/tell through files. Reads the evaluations so far
//! (history CSV) and the parameter space (TOML), and prints the next setting
//! to measure.
//!
//! The proposal is the ask/tell optimiser's
//! ([`hilbo_core::optimizer::Optimizer`] with its default settings: Matérn
//! 5/2 kernel, MAP hyperparameters fitted on unit-cube inputs and
//! standardised outputs, incumbent = lowest posterior mean over the observed
//! points), with the mean function and the acquisition of a live session:
//! the bowl ([`hilbo_core::basis`], `docs/study.md`) and the lower
//! confidence bound `mu - 2 sigma` for MAP proposals, the constant and
//! log-EI for `--mcmc` (whose model has a constant mean); `--mean constant
//! --acquisition log-ei` gives the thesis's model and EI, the model of
//! `hilbo posterior`. Each history row enters the GP with its own fixed
//! noise variance (thesis eq 1.11). The same history, space and `--seed`
//! always give the same proposal.
//!
//! The reported `acquisition` is the value of the acquisition function
//! actually maximised: `beta sigma - mu` for the lower confidence bound (in
//! the units of the history's `mean` column), log-EI (natural logarithm of
//! the expected improvement, eq 1.7 with `xi = 0`) for `log-ei`; `mean` and
//! `variance` are the posterior of the latent cost at the proposed setting,
//! in the units of the history's `mean` column.
//!
//! `--prior-from A.sqlite B.sqlite ...` adds a prior from earlier subjects'
//! journals (over the same space): a population prior mean whose weight is
//! fitted with the hyperparameters ([`hilbo_core::transfer`],
//! `docs/priors.md`); MAP proposals only.
//!
//! How the proposal is computed is chosen by [`Method`] and carried out by
//! [`propose`], so that other proposers slot in beside the MAP one.

use std::path::PathBuf;

use anyhow::Context;
use hilbo_core::acquisition::AcquisitionKind;
use hilbo_core::basis::MeanFunction;
use hilbo_core::optimizer::{Optimizer, OptimizerParams, Proposal, ProposalSource};
use hilbo_core::space::Space;
use serde::Serialize;

use crate::files::{History, read_history, read_space};
use crate::output::print_json;

/// Arguments of `hilbo suggest`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// History CSV: one column per parameter (named as in the space, any
    /// order) plus `mean` and `variance`.
    #[arg(long, value_name = "FILE")]
    pub history: PathBuf,
    /// Parameter space TOML: `[[parameter]]` tables with `name`, `lower`,
    /// `upper` and an optional `unit`.
    #[arg(long, value_name = "FILE")]
    pub space: PathBuf,
    /// Print one JSON document `{"x", "acquisition", "mean", "variance", ..}`.
    #[arg(long)]
    pub json: bool,
    /// Seed of the quasi-random sequences (fit starts, candidates) and of
    /// the MCMC chain.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Fully Bayesian proposal: slice-sampled hyperparameters (warm-started
    /// at the MAP fit) and log-EI averaged over the samples (thesis 1.3).
    #[arg(long)]
    pub mcmc: bool,
    /// Hyperparameter samples kept with `--mcmc`, in 1..=256 (the range of
    /// the experiment config's `mcmc_samples`).
    #[arg(
        long,
        value_name = "N",
        default_value_t = 32,
        requires = "mcmc",
        value_parser = parse_samples
    )]
    pub samples: usize,
    /// Journals of earlier subjects' sessions over the same space: their
    /// evaluations form a prior for the model (MAP proposals only).
    #[arg(long, num_args = 1.., value_name = "JOURNAL", conflicts_with = "mcmc")]
    pub prior_from: Vec<PathBuf>,
    /// GP mean function: bowl (a constant and a fitted curvature rising
    /// from the centre of the box to its faces; the default of MAP
    /// proposals, as in a live session), shifted-bowl (the bowl with its
    /// centre fitted in the middle half of the box) or constant (the
    /// thesis's model; the default, and the only one, with --mcmc).
    #[arg(long, value_enum)]
    pub mean: Option<MeanArg>,
    /// Acquisition: lcb (the minimum of the lower confidence bound `mu -
    /// beta sigma`, `beta` from --beta; the default of MAP proposals, as in
    /// a live session) or log-ei (the thesis's expected improvement, in
    /// logs; the default with --mcmc).
    #[arg(long, value_enum)]
    pub acquisition: Option<AcquisitionArg>,
    /// `beta` of `--acquisition lcb`, finite and > 0 (default 2, a live
    /// session's).
    #[arg(long, value_name = "BETA")]
    pub beta: Option<f64>,
}

/// `--acquisition`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AcquisitionArg {
    /// The lower confidence bound `mu - beta sigma`.
    Lcb,
    /// Log expected improvement with `xi = 0`.
    #[value(alias = "log_ei")]
    LogEi,
}

/// `--mean`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MeanArg {
    /// A constant (the thesis's model).
    Constant,
    /// A constant and the bowl ([`hilbo_core::basis`]).
    Bowl,
    /// A constant and a bowl whose centre the data choose inside the box
    /// ([`hilbo_core::basis`]; also `shifted_bowl`, as in the config).
    #[value(alias = "shifted_bowl")]
    ShiftedBowl,
}

/// The largest `--samples`: the experiment config's cap on `mcmc_samples`.
pub const MAX_SAMPLES: usize = hilbo_lab::config::MAX_MCMC_SAMPLES;

fn parse_samples(text: &str) -> Result<usize, String> {
    match text.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_SAMPLES).contains(&n) => Ok(n),
        _ => Err(format!(
            "--samples {text} is not allowed: must be an integer in 1..={MAX_SAMPLES}"
        )),
    }
}

/// How the next setting is computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// MAP hyperparameters, then the acquisition maximised (thesis 1.3, 1.4).
    Map,
    /// Hyperparameters sampled by MCMC, the acquisition averaged over them.
    FullyBayesian {
        /// Kept samples.
        samples: usize,
    },
}

/// Checked options of a proposal.
#[derive(Debug, Clone)]
pub struct ProposeOptions {
    /// Which proposer runs.
    pub method: Method,
    /// Seed of the quasi-random sequences.
    pub seed: u64,
    /// A prior from earlier subjects (MAP proposals only).
    pub prior: Option<hilbo_core::transfer::PopulationPrior>,
    /// The GP's mean function (the constant only with MCMC).
    pub mean: MeanFunction,
    /// The acquisition function.
    pub acquisition: AcquisitionKind,
}

impl ProposeOptions {
    fn from_args(args: &Args) -> anyhow::Result<Self> {
        let mean = match (args.mean, args.mcmc) {
            (Some(m @ (MeanArg::Bowl | MeanArg::ShiftedBowl)), true) => anyhow::bail!(
                "--mean {} needs MAP proposals: the fully Bayesian proposal (--mcmc) has a constant mean",
                if m == MeanArg::Bowl {
                    "bowl"
                } else {
                    "shifted-bowl"
                }
            ),
            (Some(MeanArg::Constant), _) | (None, true) => MeanFunction::Constant,
            (Some(MeanArg::Bowl), false) | (None, false) => MeanFunction::Bowl,
            (Some(MeanArg::ShiftedBowl), false) => MeanFunction::ShiftedBowl,
        };
        let lcb = || {
            let beta = args.beta.unwrap_or(hilbo_lab::config::DEFAULT_LCB_BETA);
            AcquisitionKind::lower_confidence_bound(beta).map_err(|_| {
                anyhow::anyhow!("--beta {beta} is not allowed: must be finite and > 0")
            })
        };
        let acquisition = match args.acquisition {
            Some(AcquisitionArg::Lcb) => lcb()?,
            None if !args.mcmc => lcb()?,
            Some(AcquisitionArg::LogEi) | None => {
                if args.beta.is_some() {
                    anyhow::bail!(
                        "--beta is the lower confidence bound's: it needs --acquisition lcb (the default only of MAP proposals)"
                    );
                }
                AcquisitionKind::default()
            }
        };
        Ok(Self {
            acquisition,
            method: if args.mcmc {
                Method::FullyBayesian {
                    samples: args.samples,
                }
            } else {
                Method::Map
            },
            seed: args.seed,
            prior: None,
            mean,
        })
    }
}

/// The next setting for `history` in `space` (the history's columns already
/// in the space's order, see [`read_history`]).
///
/// # Errors
/// When a history row is rejected by the optimiser or the fit or the
/// acquisition maximisation fails.
pub fn propose(
    history: &History,
    space: &Space,
    options: &ProposeOptions,
) -> anyhow::Result<Proposal> {
    match options.method {
        Method::Map => propose_map(history, space, options),
        Method::FullyBayesian { samples } => {
            if options.prior.is_some() {
                anyhow::bail!("a prior from earlier subjects works with MAP proposals only");
            }
            if options.mean != MeanFunction::Constant {
                anyhow::bail!("the fully Bayesian proposal has a constant mean");
            }
            let mut opt = told_optimizer(history, space, options, None)?;
            // The MAP fit is the chain's warm start.
            opt.model()?;
            let config = hilbo_core::mcmc::McmcParams {
                samples,
                seed: options.seed,
                ..hilbo_core::mcmc::McmcParams::default()
            }
            .check()?;
            Ok(hilbo_core::mcmc::compute_fully_bayesian(
                &opt.state(),
                &config,
            )?)
        }
    }
}

/// An optimiser with the default settings (and the options' seed and mean
/// function) told `history`.
fn told_optimizer(
    history: &History,
    space: &Space,
    options: &ProposeOptions,
    prior: Option<hilbo_core::transfer::PopulationPrior>,
) -> anyhow::Result<Optimizer> {
    let config = OptimizerParams {
        seed: options.seed,
        mean: options.mean,
        acquisition: options.acquisition,
        ..OptimizerParams::default()
    }
    .check()?;
    let mut opt = Optimizer::new(space.clone(), config);
    opt.set_prior(prior)?;
    for (i, x) in history.x.iter().enumerate() {
        opt.tell(x, history.mean[i], history.variance[i])
            .with_context(|| format!("history row {}", i + 1))?;
    }
    Ok(opt)
}

fn propose_map(
    history: &History,
    space: &Space,
    options: &ProposeOptions,
) -> anyhow::Result<Proposal> {
    let mut opt = told_optimizer(history, space, options, options.prior.clone())?;
    Ok(opt.ask()?)
}

#[derive(Serialize)]
struct JsonProposal<'a> {
    x: &'a [f64],
    acquisition: f64,
    mean: f64,
    variance: f64,
    names: &'a [String],
    acquisition_function: &'static str,
    #[serde(skip_serializing_if = "Option::is_none")]
    beta: Option<f64>,
    incumbent_mean: f64,
    observations: usize,
    method: &'static str,
    mean_function: MeanFunction,
}

/// Run `hilbo suggest`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let space = read_space(&args.space)?;
    let history = read_history(&args.history, Some(&space))?;
    let mut options = ProposeOptions::from_args(&args)?;
    if !args.prior_from.is_empty() {
        let mut subjects = Vec::new();
        for path in &args.prior_from {
            subjects.push(hilbo_lab::prior::read_journal(path, &space)?);
        }
        let settings = hilbo_core::transfer::PriorSettings {
            seed: args.seed,
            ..hilbo_core::transfer::PriorSettings::default()
        };
        options.prior = Some(hilbo_core::transfer::PopulationPrior::fit(
            &subjects,
            space.dim(),
            settings,
        )?);
    }
    let p = propose(&history, &space, &options)
        .with_context(|| format!("no proposal for the history {}", args.history.display()))?;
    let beta = match options.acquisition {
        AcquisitionKind::LowerConfidenceBound { beta } => Some(beta),
        _ => None,
    };
    if args.json {
        return print_json(&JsonProposal {
            x: &p.x,
            acquisition: p.acquisition,
            mean: p.posterior.mean(),
            variance: p.posterior.variance(),
            names: &history.names,
            acquisition_function: if beta.is_some() { "lcb" } else { "log_ei" },
            beta,
            incumbent_mean: p.incumbent_mean,
            observations: p.observations,
            method: match p.source {
                ProposalSource::Map => "map",
                _ => "fully_bayesian",
            },
            mean_function: options.mean,
        });
    }
    println!("next setting ({} evaluations so far):", p.observations);
    for (param, x) in space.parameters().iter().zip(&p.x) {
        match param.unit() {
            Some(u) => println!("  {} = {x} {u}", param.name()),
            None => println!("  {} = {x}", param.name()),
        }
    }
    println!(
        "posterior there: mean {}, variance {} (sd {})",
        p.posterior.mean(),
        p.posterior.variance(),
        p.posterior.variance().sqrt()
    );
    match beta {
        Some(beta) => println!(
            "lower confidence bound there: mean - {beta} sd = {} (the incumbent mean is {})",
            -p.acquisition, p.incumbent_mean
        ),
        None => println!(
            "log expected improvement {} over the incumbent mean {}",
            p.acquisition, p.incumbent_mean
        ),
    }
    println!(
        "mean function: {}",
        match options.mean {
            MeanFunction::Constant => "constant",
            MeanFunction::Bowl => "bowl",
            MeanFunction::ShiftedBowl => "shifted bowl",
        }
    );
    Ok(())
}
