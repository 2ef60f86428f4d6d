//! `hilbo study`: the live protocol on the virtual population, paired
//! across configurations.
//!
//! `hilbo study --subjects tuning|held-out|all [--variant NAME ...]
//! [--config [LABEL=]FILE ...] [--budgets 8,16,40] [--threads N] [--json]`.
//!
//! Every (configuration, subject, budget) is one full session through the
//! real engine and runner ([`run_virtual`], the code path of `hilbo run` on
//! the virtual subject at `--speed max`, no dashboard, no journal): the
//! member's breath stream ([`VirtualBreaths::with_subject`], its own tau and
//! noise), the session seed of the member (so every configuration meets the
//! same exploration design and the same breath noise), the configuration's
//! `budget_min` replaced by the budget, no validation phase. **Budgets are
//! separate sessions**, not checkpoints of one 40-minute session: a 16-minute
//! session ends, finishes its last evaluation and recommends exactly as a
//! 16-minute session in the lab would.
//!
//! The result of a session is the share of the achievable reduction its
//! recommended setting reaches on the member's true landscape,
//! `(C_0 - c(x_rec)) / (C_0 - c(x_opt))` ([`VirtualSubject::share_of_reduction`]).
//! The table gives, per configuration and budget, the mean and median share
//! over the subjects with a 95 % bootstrap interval, and for every
//! configuration after the first the paired difference to the first
//! ([`hilbo_sim::study::paired`]).
//!
//! Every engine session also reports each finished evaluation against the
//! member's truth, the best share among the settings it measured and the
//! share of the model's own minimum over the space
//! ([`Optimizer::lowest_bound`]), which separate what the recommendation
//! loses from what the search never found; `--noise-scale` scales every
//! member's breath noise.
//!
//! A configuration with a `[prior]` table (its `from` is ignored) meets
//! every member with a prior from earlier subjects: the finished sessions
//! (the default configuration, `--prior-budget` minutes, each member's own
//! seeds) of `--prior-subjects` members of the *other* half, members
//! `i + 1, i + 3, ...` (mod 40), so a held-out member's prior comes from
//! tuning members only. A configuration named by `--mismatched-prior` takes
//! those members from the mismatched population instead
//! ([`Population::mismatched`]: every ideal in the top 70-85 % of its
//! range), people unlike the ones it is tested on; one named by
//! `--inverted-prior` takes the population's earlier sessions with every
//! evaluation's deviation from its subject's mean negated, a prior that
//! points at the worst settings.
//!
//! The variant `earlier-studies` is the protocol of the earlier studies,
//! run outside the engine on the same breath streams: the same exploration
//! design, fixed 2-minute windows, the fixed-tau (42 s) least-squares
//! estimate of each window, the same GP optimiser (MAP), the incumbent
//! (lowest posterior mean at an observed point) recommended.
//!
//! The variant `cmaes` is the CMA-ES protocol of the Collins and Slade
//! groups through the engine (`[optimiser] kind = "cmaes"` over the
//! defaults: generations of 9 conditions, 2-minute windows, least squares,
//! the CMA-ES mean recommended). It has no exploration and no break, so at
//! a given budget it has walked that much less than the GP protocols.

use std::path::PathBuf;

use anyhow::{Context, bail};
use rayon::prelude::*;
use serde::Serialize;

use hilbo_core::acquisition::AcquisitionKind;
use hilbo_core::estimate::BreathStream;
use hilbo_core::estimate::{Estimator, FixedTauLeastSquares, LeastSquaresConfig};
use hilbo_core::optimizer::Optimizer;
use hilbo_core::space::Space;
use hilbo_core::stopping::RuleKind;
use hilbo_core::transfer::{PopulationPrior, PriorSettings, PriorSubject};
use hilbo_lab::clock::Speed;
use hilbo_lab::config::ExperimentConfig;
use hilbo_lab::device::{DeviceCommand, ProfileParams};
use hilbo_lab::mcmc_proposer::McmcProposer;
use hilbo_lab::runner::{BackgroundProposer, RunOptions, SubjectFactory, run_virtual};
use hilbo_sim::breaths::{VirtualBreaths, VirtualConfig};
use hilbo_sim::population::{Member, POPULATION_SIZE, Population, Subset};
use hilbo_sim::study::{DEFAULT_RESAMPLES, Described, describe, paired};

use crate::output::print_json;

mod external;
mod priors;
mod report;
use external::ExternalProposer;
use priors::{Contrast, check_without_prior, member_priors, parse_contrast, prior_kind};
use report::{CellSummary, StudyReport, markdown};

/// Which population a study meets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum PopulationChoice {
    /// [`Population::new`].
    Main,
    /// [`Population::confirmation`].
    Confirmation,
    /// [`Population::mismatched`].
    Corner,
    /// [`Population::fresh`], number `--fresh`.
    Fresh,
}

/// Arguments of `hilbo study`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Which members: `tuning` (even indices), `held-out` (odd) or `all`.
    #[arg(long)]
    subjects: String,
    /// Which population: `main` (the one every table of `docs/study.md` was
    /// measured and tuned on) or `confirmation` (forty other people drawn
    /// the same way, from another seed, for confirming a decision on people
    /// no study has looked at; with `--subjects all`) or `corner` (the
    /// mismatched population of `--mismatched-prior`: every ideal in the top
    /// 70-85 % of its range, so every member's best setting lies towards
    /// one corner of the box, for checking that a decision does not rest on
    /// best settings near the centre).
    /// Or `fresh`: forty new people drawn like `main`'s from a seed of their
    /// own, one set for each number `--fresh N` (1, 2, ...), so that each
    /// decision can be confirmed once on people no study has looked at.
    #[arg(long, value_enum, default_value_t = PopulationChoice::Main)]
    population: PopulationChoice,
    /// The number of the fresh population (`--population fresh`), >= 1.
    #[arg(long)]
    fresh: Option<u32>,
    /// A built-in configuration: `default`, `fixed-window` (the default with
    /// the fixed window, which is the default's rule since engine protocol
    /// 5), `gittins` (the default with the Gittins rule, `T = 0.35`),
    /// `log-ei` (the default with log-EI, the acquisition before protocol
    /// 5), `earlier-studies` (fixed 2-minute windows,
    /// least squares, outside the engine), `earlier-studies-external` (the
    /// same protocol with the proposals of `--proposer`) or `cmaes` (the
    /// CMA-ES protocol through the engine, `[optimiser] kind = "cmaes"`).
    /// Repeatable.
    #[arg(long)]
    variant: Vec<String>,
    /// The program that proposes the settings of `earlier-studies-external`
    /// (run with `sh -c`, once per session; JSON lines on stdin and stdout,
    /// see `docs/study.md`), e.g. `python bench/peers/study_botorch.py`.
    #[arg(long, value_name = "CMD")]
    proposer: Option<String>,
    /// An experiment config (TOML), as `FILE` or `LABEL=FILE`. Repeatable.
    /// Its seed and budget are replaced per session, its validation phase
    /// is dropped.
    #[arg(long)]
    config: Vec<String>,
    /// Optimisation budgets in minutes, each a separate session.
    #[arg(long, default_value = "8,16,40", value_delimiter = ',')]
    budgets: Vec<f64>,
    /// The budgets are minutes of walking, exploration and optimisation
    /// together (the break not counted): each session's optimisation ends
    /// when its exploration and optimisation have taken the budget
    /// (`walking_limit_min`), so configurations with more or less
    /// exploration compare at equal walking time.
    #[arg(long)]
    walking: bool,
    /// Worker threads.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Only the first N members of the subset.
    #[arg(long)]
    limit: Option<usize>,
    /// Sessions per member, configuration and budget, in 1..=20: replicate
    /// `r > 0` gives the member other breath noise and another session seed
    /// (replicate 0 is the member's own), and the member's share is the mean
    /// over its replicates, so the paired differences between members carry
    /// less of the breath noise.
    #[arg(long, default_value_t = 1)]
    replicates: usize,
    /// Multiply every member's breath noise (coefficient of variation) by
    /// this factor, in (0, 3]: how much of what a configuration loses is
    /// the breath noise (1: the population as drawn).
    #[arg(long, default_value_t = 1.0)]
    noise_scale: f64,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = DEFAULT_RESAMPLES)]
    resamples: usize,
    /// Seed of the bootstrap.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print everything (sessions and statistics) as JSON instead of tables.
    #[arg(long)]
    json: bool,
    /// Also write the JSON report to this file.
    #[arg(long)]
    save: Option<PathBuf>,
    /// Earlier subjects in the prior of a configuration with `[prior]`, in
    /// 1..=20.
    #[arg(long, default_value_t = 5)]
    prior_subjects: usize,
    /// Optimisation budget (min) of the earlier subjects' sessions.
    #[arg(long, default_value_t = 40.0)]
    prior_budget: f64,
    /// A configuration (label) whose prior comes from the mismatched
    /// population. Repeatable.
    #[arg(long, value_name = "LABEL")]
    mismatched_prior: Vec<String>,
    /// A configuration (label) whose prior is the earlier subjects'
    /// landscape turned upside down (every evaluation's deviation from its
    /// subject's mean negated): the worst possible prior. Repeatable.
    #[arg(long, value_name = "LABEL")]
    inverted_prior: Vec<String>,
    /// A paired difference across budgets, `A@8-B@16`: configuration `A`
    /// at 8 minutes minus `B` at 16, member by member. Repeatable.
    #[arg(long, value_name = "A@MIN-B@MIN")]
    contrast: Vec<String>,
}

/// How a configuration is run.
#[derive(Debug, Clone)]
enum Protocol {
    /// Through the engine.
    Engine(Box<ExperimentConfig>),
    /// The earlier studies' protocol, outside the engine, with hilbo's MAP
    /// proposals or (`Some`) those of an external program.
    EarlierStudies(Box<ExperimentConfig>, Option<String>),
}

#[derive(Debug, Clone)]
struct Variant {
    label: String,
    protocol: Protocol,
}

fn builtin(name: &str, proposer: Option<&String>) -> anyhow::Result<Protocol> {
    Ok(match name {
        "default" => Protocol::Engine(Box::default()),
        "fixed-window" => {
            let mut c = ExperimentConfig::default();
            c.stopping.rule = RuleKind::Fixed;
            Protocol::Engine(Box::new(c))
        }
        "gittins" => {
            let mut c = ExperimentConfig::default();
            c.stopping.rule = RuleKind::Gittins;
            Protocol::Engine(Box::new(c))
        }
        "log-ei" => {
            let mut c = ExperimentConfig::default();
            c.model.acquisition = Some(AcquisitionKind::default());
            Protocol::Engine(Box::new(c))
        }
        "earlier-studies" => Protocol::EarlierStudies(Box::default(), None),
        "earlier-studies-external" => match proposer {
            Some(cmd) => Protocol::EarlierStudies(Box::default(), Some(cmd.clone())),
            None => bail!("--variant earlier-studies-external needs --proposer CMD"),
        },
        "cmaes" => {
            let mut c = ExperimentConfig::default();
            c.optimiser.kind = hilbo_lab::config::OptimiserKind::Cmaes;
            Protocol::Engine(Box::new(c))
        }
        other => {
            bail!(
                "unknown --variant {other:?}: use default, fixed-window, gittins, log-ei, earlier-studies, earlier-studies-external or cmaes"
            )
        }
    })
}

fn variants(args: &Args) -> anyhow::Result<Vec<Variant>> {
    let mut out = Vec::new();
    for name in &args.variant {
        out.push(Variant {
            label: name.clone(),
            protocol: builtin(name, args.proposer.as_ref())?,
        });
    }
    for spec in &args.config {
        let (label, path) = match spec.split_once('=') {
            Some((l, p)) if !l.is_empty() => (l.to_string(), PathBuf::from(p)),
            _ => {
                let p = PathBuf::from(spec);
                let stem = p
                    .file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_else(|| spec.clone());
                (stem, p)
            }
        };
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        let config =
            ExperimentConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?;
        check_without_prior(&config).with_context(|| format!("in {}", path.display()))?;
        config
            .check_new_session()
            .with_context(|| format!("in {}", path.display()))?;
        out.push(Variant {
            label,
            protocol: Protocol::Engine(Box::new(config)),
        });
    }
    if out.is_empty() {
        for name in ["default", "gittins"] {
            out.push(Variant {
                label: name.into(),
                protocol: builtin(name, args.proposer.as_ref())?,
            });
        }
    }
    let mut seen = std::collections::HashSet::new();
    for v in &out {
        if !seen.insert(v.label.clone()) {
            bail!("two configurations are labelled {:?}", v.label);
        }
    }
    Ok(out)
}

/// One session's result.
#[derive(Debug, Clone, Serialize)]
pub struct SessionResult {
    /// Configuration label.
    pub config: String,
    /// Member index.
    pub subject: usize,
    /// Replicate (0: the member's own seeds).
    pub replicate: usize,
    /// Optimisation budget (min).
    pub budget_min: f64,
    /// The recommended setting.
    pub recommended: Option<Vec<f64>>,
    /// Share of the achievable reduction it reaches (0 without a
    /// recommendation).
    pub share: f64,
    /// Whether a coordinate of the recommendation is within 1 % of its
    /// range from a bound.
    pub on_bound: bool,
    /// Optimisation evaluations.
    pub optimisation_evaluations: usize,
    /// Breaths of the recommended setting's evaluations (0 if unknown).
    pub recommended_breaths: usize,
    /// The largest share among the settings the session measured and told
    /// the optimiser: what a recommendation that knew the true landscape
    /// could have chosen (NaN when unknown).
    pub best_measured_share: f64,
    /// The share of the posterior-mean minimiser over the whole space at the
    /// end of the session (NaN when unknown).
    pub model_minimum_share: f64,
    /// The share of the minimiser of posterior mean + 1 sd over the space.
    pub model_lowest_bound_share: f64,
    /// The prior's weight at the end of the session (with a prior only).
    pub prior_weight: Option<f64>,
    /// Every finished evaluation (engine sessions only).
    pub evaluations: Vec<EvaluationDiagnosis>,
}

/// One finished evaluation of a study session, against the truth.
#[derive(Debug, Clone, Serialize)]
pub struct EvaluationDiagnosis {
    /// Phase (`exploration`, `optimisation`, ...).
    pub phase: String,
    /// Accepted breaths attributed to it.
    pub breaths: usize,
    /// Why it ended.
    pub reason: String,
    /// Whether the optimiser was told.
    pub told: bool,
    /// Its estimate of the steady-state cost (W) and sd.
    pub mean: Option<f64>,
    /// Standard deviation of the estimate (W).
    pub sd: Option<f64>,
    /// The true steady-state cost of its setting (W, without drift).
    pub true_cost: Option<f64>,
    /// The share of the achievable reduction of its setting.
    pub share: Option<f64>,
}

/// Collects the finished evaluations of a session and its optimiser at the
/// end.
#[derive(Default)]
struct Evaluations(Vec<hilbo_lab::engine::EvaluationRecord>, Option<Optimizer>);

impl hilbo_lab::runner::SessionHooks for Evaluations {
    fn observe(
        &mut self,
        engine: &hilbo_lab::engine::Engine,
        _event: &hilbo_lab::engine::Event,
        actions: &[hilbo_lab::engine::Action],
        _live: bool,
    ) {
        if self.1.is_none() && engine.phase() == hilbo_lab::engine::Phase::Done {
            self.1 = Some(engine.optimizer().clone());
        }
        for a in actions {
            if let hilbo_lab::engine::Action::EvaluationFinished(r) = a {
                self.0.push(r.clone());
            }
        }
    }
}

fn on_bound(x: &[f64], space: &Space) -> bool {
    hilbo_sim::population::min_bound_distance(x, space) < 0.01
}

/// `member` with the seeds of replicate `r` (0: its own).
fn replicate_of(member: &Member, r: usize) -> Member {
    let mut m = member.clone();
    if r > 0 {
        let mix = (r as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        m.breath_seed ^= mix;
        m.session_seed ^= mix.rotate_left(17);
    }
    m
}

fn stream_of(member: &Member) -> VirtualBreaths {
    let mut vc = VirtualConfig::new(member.breath_seed);
    vc.tau_s = member.tau_s;
    vc.noise_cv = member.noise_cv;
    VirtualBreaths::with_subject(vc, member.subject.clone())
}

/// The session's virtual subject: `member` (whatever the session's seed).
fn subject_of(member: &Member) -> SubjectFactory {
    let stream = stream_of(member);
    SubjectFactory::new(move |_, _| Ok(Box::new(stream.clone()) as Box<dyn BreathStream>))
}

fn session_config(base: &ExperimentConfig, member: &Member, budget: f64) -> ExperimentConfig {
    let mut c = base.clone();
    c.seed = member.session_seed;
    c.budget_min = budget;
    c.validation = None;
    c
}

fn run_engine(
    label: &str,
    base: &ExperimentConfig,
    member: &Member,
    budget: f64,
    space: &Space,
    prior: Option<&PopulationPrior>,
) -> anyhow::Result<SessionResult> {
    let mut config = session_config(base, member, budget);
    if let (Some(spec), Some(p)) = (config.prior.as_mut(), prior) {
        spec.from.clear();
        spec.fitted = Some(p.clone());
    }
    let checked = config.clone().check()?;
    let mut mcmc = checked
        .mcmc()
        .then(|| McmcProposer::from_experiment(&checked));
    let proposer = mcmc.as_mut().map(|p| p as &mut dyn BackgroundProposer);
    let options = RunOptions {
        speed: Speed::Max,
        journal: None,
        subject: Some(subject_of(member)),
        ..RunOptions::default()
    };
    let mut finished = Evaluations::default();
    let summary = run_virtual(config, &options, proposer, &mut finished)
        .with_context(|| format!("{label}, subject {}, {budget} min", member.index))?;
    let mut evaluations = Vec::new();
    for r in &finished.0 {
        let truth = if r.setting.is_empty() {
            None
        } else {
            Some((
                member.subject.steady_state_cost(&r.setting, 0.0)?,
                member.subject.share_of_reduction(&r.setting)?,
            ))
        };
        evaluations.push(EvaluationDiagnosis {
            phase: format!("{:?}", r.phase).to_lowercase(),
            breaths: r.breaths,
            reason: r.reason.as_str().to_string(),
            told: r.told,
            mean: r.estimate.as_ref().map(|e| e.mean()),
            sd: r.estimate.as_ref().map(|e| e.variance().sqrt()),
            true_cost: truth.map(|t| t.0),
            share: truth.map(|t| t.1),
        });
    }
    let mut model_shares = [f64::NAN; 2];
    let prior_weight = finished.1.as_ref().and_then(|o| o.prior_weight());
    if let Some(mut opt) = finished.1.take() {
        for (k, kappa) in [0.0, 1.0].into_iter().enumerate() {
            if let Ok((x, _)) = opt.lowest_bound(kappa) {
                model_shares[k] = member.subject.share_of_reduction(&x)?;
            }
        }
    }
    let best_measured_share = evaluations
        .iter()
        .filter(|e| e.told)
        .filter_map(|e| e.share)
        .fold(f64::NAN, f64::max);
    let recommended = summary.best_setting.clone();
    let share = match &recommended {
        Some(x) => member.subject.share_of_reduction(x)?,
        None => 0.0,
    };
    Ok(SessionResult {
        config: label.to_string(),
        subject: member.index,
        replicate: 0,
        budget_min: budget,
        on_bound: recommended.as_deref().is_some_and(|x| on_bound(x, space)),
        recommended,
        share,
        optimisation_evaluations: summary.optimisation_evaluations,
        recommended_breaths: summary
            .recommendation
            .as_ref()
            .map_or(0, |r| r.chosen.breaths),
        best_measured_share,
        model_minimum_share: model_shares[0],
        model_lowest_bound_share: model_shares[1],
        prior_weight,
        evaluations,
    })
}

/// Where the earlier studies' protocol gets its settings.
enum Proposals {
    /// hilbo's GP optimiser with MAP hyperparameters.
    Map(Box<Optimizer>),
    /// Another program (`--proposer`).
    External(ExternalProposer),
}

/// The earlier studies' protocol on `member`: the exploration design of
/// `base`, 2-minute windows, the fixed-tau least-squares estimate, MAP
/// proposals of a constant-mean GP (or those of the program `proposer`),
/// the incumbent recommended.
fn run_earlier_studies(
    label: &str,
    base: &ExperimentConfig,
    proposer: Option<&str>,
    member: &Member,
    budget: f64,
    space: &Space,
) -> anyhow::Result<SessionResult> {
    const WINDOW_S: f64 = 120.0;
    let config = session_config(base, member, budget);
    let checked = config.check()?;
    let energy = *checked.energy();
    let mut stream = stream_of(member);
    let mut proposals = match proposer {
        // The earlier studies' GP (BoTorch's SingleTaskGP, proposing by
        // expected improvement) has a constant mean and log-EI, whatever
        // the engine's defaults.
        None => Proposals::Map(Box::new(Optimizer::new(
            space.clone(),
            hilbo_core::optimizer::OptimizerParams {
                mean: hilbo_core::basis::MeanFunction::Constant,
                acquisition: AcquisitionKind::default(),
                ..checked.optimizer_params().clone()
            }
            .check()?,
        ))),
        Some(cmd) => Proposals::External(ExternalProposer::spawn(cmd, member.session_seed)?),
    };
    let mut ls = FixedTauLeastSquares::new(LeastSquaresConfig::default())?;
    let mut t = 0.0;
    let mut measure = |x: &[f64],
                       t: &mut f64,
                       stream: &mut VirtualBreaths,
                       proposals: &mut Proposals|
     -> anyhow::Result<()> {
        let command = DeviceCommand::Assist(ProfileParams::from_slice(x)?);
        stream.set_setting(*t, command.setting().as_deref());
        let start = *t;
        ls.reset();
        while stream.peek_time() < start + WINDOW_S {
            let b = stream.next_breath();
            let power = energy.power(b.vo2_ml_min, b.vco2_ml_min);
            let _ = ls.update(b.time_s - start, power);
        }
        *t = start + WINDOW_S;
        if let Some(e) = ls.estimate() {
            let variance = e.variance().max(1e-9);
            match proposals {
                Proposals::Map(opt) => opt.tell(x, e.mean(), variance)?,
                Proposals::External(p) => p.tell(x, e.mean(), variance),
            }
        }
        Ok(())
    };
    for x in checked.exploration() {
        measure(x, &mut t, &mut stream, &mut proposals)?;
    }
    // The break: zero assistance.
    let explored = t;
    stream.set_setting(t, None);
    t += checked.break_s();
    while stream.peek_time() < t {
        stream.next_breath();
    }
    let mut end = t + budget * 60.0;
    if let Some(limit) = checked.walking_limit_s() {
        end = end.min(t + (limit - explored).max(0.0));
    }
    let mut evaluations = 0;
    let accept = |x: &[f64]| checked.feasible(x);
    while t + WINDOW_S <= end + 1e-9 {
        let x = match &mut proposals {
            Proposals::Map(opt) => opt.ask()?.x,
            Proposals::External(p) => p.ask("next", checked.search_space(), accept)?,
        };
        measure(&x, &mut t, &mut stream, &mut proposals)?;
        evaluations += 1;
    }
    let recommended = match &mut proposals {
        Proposals::Map(opt) => opt.incumbent().ok().map(|i| i.x),
        Proposals::External(p) => Some(p.ask("best", checked.search_space(), accept)?),
    };
    let share = match &recommended {
        Some(x) => member.subject.share_of_reduction(x)?,
        None => 0.0,
    };
    Ok(SessionResult {
        config: label.to_string(),
        subject: member.index,
        replicate: 0,
        budget_min: budget,
        on_bound: recommended.as_deref().is_some_and(|x| on_bound(x, space)),
        recommended,
        share,
        optimisation_evaluations: evaluations,
        recommended_breaths: 0,
        best_measured_share: f64::NAN,
        model_minimum_share: f64::NAN,
        model_lowest_bound_share: f64::NAN,
        prior_weight: None,
        evaluations: Vec::new(),
    })
}

/// Run `hilbo study`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let subset: Subset = args.subjects.parse()?;
    let variants = variants(&args)?;
    if args.budgets.is_empty()
        || args
            .budgets
            .iter()
            .any(|b| !(b.is_finite() && *b > 0.0 && *b <= 600.0))
    {
        bail!("--budgets must be minutes in (0, 600]");
    }
    let space = {
        let base = match &variants[0].protocol {
            Protocol::Engine(c) | Protocol::EarlierStudies(c, _) => c,
        };
        check_without_prior(base)?.space().clone()
    };
    for v in &variants {
        let c = match &v.protocol {
            Protocol::Engine(c) | Protocol::EarlierStudies(c, _) => c,
        };
        if check_without_prior(c)?.space() != &space {
            bail!(
                "configuration {} has another parameter space: a study compares configurations on the same population",
                v.label
            );
        }
    }
    if !(args.noise_scale.is_finite() && args.noise_scale > 0.0 && args.noise_scale <= 3.0) {
        bail!("--noise-scale must be in (0, 3], got {}", args.noise_scale);
    }
    let population = match args.population {
        PopulationChoice::Main => Population::new(&space)?,
        PopulationChoice::Confirmation => Population::confirmation(&space)?,
        PopulationChoice::Corner => Population::mismatched(&space)?,
        PopulationChoice::Fresh => match args.fresh {
            Some(n) if n >= 1 => Population::fresh(n, &space)?,
            Some(n) => bail!("--fresh must be >= 1, got {n}"),
            None => bail!("--population fresh needs --fresh N (the population's number, >= 1)"),
        },
    };
    if args.fresh.is_some() && args.population != PopulationChoice::Fresh {
        bail!("--fresh is the number of a fresh population; it needs --population fresh");
    }
    let mut scaled: Vec<Member> = population.subset(subset).into_iter().cloned().collect();
    if let Some(n) = args.limit {
        scaled.truncate(n);
    }
    for m in &mut scaled {
        m.noise_cv *= args.noise_scale;
    }
    let members: Vec<&Member> = scaled.iter().collect();
    if !(1..=20).contains(&args.replicates) {
        bail!("--replicates must be in 1..=20");
    }
    let mut jobs = Vec::new();
    for v in &variants {
        for m in &members {
            for b in &args.budgets {
                for r in 0..args.replicates {
                    jobs.push((v, *m, *b, r));
                }
            }
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.max(1))
        .build()?;
    for text in &args.contrast {
        let (a, b) = parse_contrast(text)?;
        for (label, budget) in [&a, &b] {
            if !variants.iter().any(|v| &v.label == label) || !args.budgets.contains(budget) {
                bail!(
                    "--contrast {text}: the study has no configuration {label:?} at {budget} min"
                );
            }
        }
    }
    let priors = member_priors(&args, &variants, &members, &population, &space, &pool)?;
    let prior_of = |v: &Variant, m: &Member| -> Option<PopulationPrior> {
        let Protocol::Engine(c) = &v.protocol else {
            return None;
        };
        let spec = c.prior.as_ref()?;
        let mut p = priors.get(&(prior_kind(&args, &v.label), m.index))?.clone();
        p.settings.weight_mean = spec.weight_mean;
        p.settings.weight_sd = spec.weight_sd;
        p.settings.lengthscales = spec.lengthscales;
        p.settings.weighting = spec.weighting;
        Some(p)
    };
    let done = std::sync::atomic::AtomicUsize::new(0);
    let total = jobs.len();
    let quiet = args.json;
    let sessions: Vec<SessionResult> = pool.install(|| {
        jobs.par_iter()
            .map(|(v, m, b, rep)| {
                let m = &replicate_of(m, *rep);
                let walking = |c: &ExperimentConfig| {
                    let mut c = c.clone();
                    if args.walking {
                        c.walking_limit_min = Some(*b);
                    }
                    c
                };
                let r = match &v.protocol {
                    Protocol::Engine(c) => run_engine(
                        &v.label,
                        &walking(c),
                        m,
                        *b,
                        &space,
                        prior_of(v, m).as_ref(),
                    ),
                    Protocol::EarlierStudies(c, proposer) => run_earlier_studies(
                        &v.label,
                        &walking(c),
                        proposer.as_deref(),
                        m,
                        *b,
                        &space,
                    ),
                }
                .map(|mut s| {
                    s.replicate = *rep;
                    s
                });
                let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
                if !quiet && (n % 20 == 0 || n == total) {
                    eprintln!("hilbo study: {n}/{total} sessions");
                }
                r
            })
            .collect::<anyhow::Result<Vec<_>>>()
    })?;
    let report = summarise(&args, subset, &members, &variants, sessions)?;
    if let Some(path) = &args.save {
        std::fs::write(path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        print_json(&report)?;
    } else {
        print!("{}", markdown(&report));
    }
    Ok(())
}

fn summarise(
    args: &Args,
    subset: Subset,
    members: &[&Member],
    variants: &[Variant],
    sessions: Vec<SessionResult>,
) -> anyhow::Result<StudyReport> {
    // A member's share: the mean over its replicates.
    let shares = |c: &str, b: f64| -> Vec<f64> {
        members
            .iter()
            .filter_map(|m| {
                let mine: Vec<f64> = sessions
                    .iter()
                    .filter(|s| s.config == c && s.subject == m.index && s.budget_min == b)
                    .map(|s| s.share)
                    .collect();
                (!mine.is_empty()).then(|| mine.iter().sum::<f64>() / mine.len() as f64)
            })
            .collect()
    };
    let mut cells = Vec::new();
    for v in variants {
        for b in &args.budgets {
            let y = shares(&v.label, *b);
            let these: Vec<&SessionResult> = sessions
                .iter()
                .filter(|s| s.config == v.label && s.budget_min == *b)
                .collect();
            let versus_first = (v.label != variants[0].label)
                .then(|| {
                    paired(
                        &y,
                        &shares(&variants[0].label, *b),
                        args.resamples,
                        args.seed,
                    )
                })
                .flatten();
            cells.push(CellSummary {
                config: v.label.clone(),
                budget_min: *b,
                share: describe(&y, args.resamples, args.seed),
                on_bound: these.iter().filter(|s| s.on_bound).count(),
                mean_evaluations: these
                    .iter()
                    .map(|s| s.optimisation_evaluations as f64)
                    .sum::<f64>()
                    / these.len().max(1) as f64,
                best_measured: these.iter().map(|s| s.best_measured_share).sum::<f64>()
                    / these.len().max(1) as f64,
                mean_prior_weight: {
                    let w: Vec<f64> = these.iter().filter_map(|s| s.prior_weight).collect();
                    (!w.is_empty()).then(|| w.iter().sum::<f64>() / w.len() as f64)
                },
                versus_first,
            });
        }
    }
    let mut contrasts = Vec::new();
    for text in &args.contrast {
        let (a, b) = parse_contrast(text)?;
        for (label, budget) in [&a, &b] {
            if !variants.iter().any(|v| &v.label == label) || !args.budgets.contains(budget) {
                bail!(
                    "--contrast {text}: the study has no configuration {label:?} at {budget} min"
                );
            }
        }
        let difference = paired(
            &shares(&a.0, a.1),
            &shares(&b.0, b.1),
            args.resamples,
            args.seed,
        );
        contrasts.push(Contrast { a, b, difference });
    }
    Ok(StudyReport {
        subjects: subset.to_string(),
        population: match args.population {
            PopulationChoice::Main => "main".into(),
            PopulationChoice::Confirmation => "confirmation".into(),
            PopulationChoice::Corner => "corner".into(),
            PopulationChoice::Fresh => format!("fresh {}", args.fresh.unwrap_or_default()),
        },
        members: members.iter().map(|m| m.index).collect(),
        configs: variants.iter().map(|v| v.label.clone()).collect(),
        budgets: args.budgets.clone(),
        walking: args.walking,
        replicates: args.replicates,
        noise_scale: args.noise_scale,
        cells,
        contrasts,
        sessions,
    })
}
