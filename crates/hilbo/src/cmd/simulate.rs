//! `hilbo simulate`: one configuration of the time-budgeted simulation
//! (thesis 3.5), many trials.
//!
//! `hilbo simulate --function F --rule fixed|offset|gittins --threshold T|adaptive
//! --pw under|exact|over --trials N --seed S --out DIR [--json]
//! [--max-measurements 45] [--exploration 8] [--budget B] [--refit-every K]
//! [--dump-trials DIR] [--optimiser gp|cmaes [--population L] [--initial-step S]]`.
//!
//! Writes `DIR/config.json` (the settings), `DIR/trial_NNNN.csv` (one row
//! per measurement after exploration: `measurement,y,evaluation,step,end`)
//! and `DIR/trials.csv` (per trial: final regret, evaluations, measurements
//! used, mean evaluation length). `--json` prints the per-trial results,
//! which depend on the seed only (no wall-clock figures). `--dump-trials DIR`
//! writes each trial's inputs and hilbo's result for a reference loop
//! (`bench/peers/paired.py`; see [`hilbo_sim::simulate::TrialDump`]).

use std::path::PathBuf;

use anyhow::Context;
use hilbo_core::basis::MeanFunction;
use hilbo_core::kernel::KernelKind;
use hilbo_core::optimizer::IncumbentRule;
use hilbo_core::prior::LengthscalePrior;
use hilbo_core::stopping::{GittinsCache, RuleKind};
use hilbo_sim::functions::Benchmark;
use hilbo_sim::simulate::{
    CmaesSimulation, ModelOptions, PwLevel, SIMULATION_CANDIDATES, SIMULATION_REFIT_EVERY,
    SIMULATION_RESTARTS, SimulationParams, Threshold, TrialResult, run_trial, trial_csv,
    trial_dump, trial_seed,
};
use hilbo_sim::sweep::write_atomic;
use serde::Serialize;

use crate::output::print_json;

/// Arguments of `hilbo simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Benchmark function: hartmann6, ackley, levy or branin.
    #[arg(long)]
    function: String,
    /// Stopping rule: fixed, offset (sigma-offset) or gittins.
    #[arg(long)]
    rule: String,
    /// Risk threshold T (sigma-offset K = T; Gittins success threshold in
    /// [0, 1)) or `adaptive` (Algorithm 2). Ignored by the fixed window.
    #[arg(long, default_value = "0", allow_hyphen_values = true)]
    threshold: String,
    /// The filter's measurement noise: under (var/10), exact (var), over (10 var).
    #[arg(long, default_value = "exact")]
    pw: String,
    /// Number of trials.
    #[arg(long, default_value_t = 10)]
    trials: usize,
    /// Base seed; trial seeds derive from it and the trial index only.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Print the per-trial results as JSON.
    #[arg(long)]
    json: bool,
    /// Maximum measurements per evaluation N.
    #[arg(long, default_value_t = 45)]
    max_measurements: usize,
    /// Exploration points.
    #[arg(long, default_value_t = 8)]
    exploration: usize,
    /// Total measurements (default 3 x exploration x N).
    #[arg(long)]
    budget: Option<usize>,
    /// Refit the GP hyperparameters after every K evaluations (warm
    /// started; in between the posterior is extended by one row per
    /// evaluation).
    #[arg(long, default_value_t = SIMULATION_REFIT_EVERY)]
    refit_every: usize,
    /// Window W of Algorithm 2 (adaptive thresholds), steps either side.
    #[arg(long, default_value_t = 2)]
    adaptive_window: usize,
    /// Quasi-random candidates of the acquisition maximiser (the library's
    /// default for live sessions is 2048).
    #[arg(long, default_value_t = SIMULATION_CANDIDATES)]
    candidates: usize,
    /// Local searches of the acquisition maximiser from the best candidates
    /// (the library's default is 10).
    #[arg(long, default_value_t = SIMULATION_RESTARTS)]
    restarts: usize,
    /// Fully Bayesian proposals (slice-sampled hyperparameters, log-EI
    /// averaged over 32 samples) instead of MAP.
    #[arg(long)]
    mcmc: bool,
    /// The stopping rule decides on the evaluation's estimate fused with
    /// the GP's prediction of the setting, made before its first
    /// measurement (the live `stopping.with_model`; not with `--rule
    /// fixed` or CMA-ES).
    #[arg(long)]
    stop_with_model: bool,
    /// Also write every trial's inputs for another implementation of the
    /// loop to DIR/trial_NNNN.json: the exploration design, one
    /// standard-normal noise draw per measurement (consumed in measurement
    /// order), the filter, the rule with its thresholds and Gittins index
    /// table, and hilbo's result.
    #[arg(long)]
    dump_trials: Option<PathBuf>,
    /// GP kernel: matern52 (thesis), matern32, matern12 or se.
    #[arg(long, default_value = "matern52")]
    kernel: String,
    /// Lengthscale prior: gamma (Gamma(3, 6), thesis) or dimension_scaled
    /// (LogNormal(sqrt 2 + ln(d)/2, sqrt 3), BoTorch's default).
    #[arg(long, default_value = "gamma")]
    lengthscale_prior: String,
    /// sigma of the LogNormal(0, sigma) signal-variance prior (thesis: 1).
    #[arg(long, default_value_t = 1.0)]
    signal_prior_sigma: f64,
    /// Learn a homoscedastic noise on top of the per-point variances.
    #[arg(long)]
    learn_noise: bool,
    /// Do not start a local acquisition search at the incumbent.
    #[arg(long)]
    no_incumbent_start: bool,
    /// Draw new acquisition candidates at every proposal.
    #[arg(long)]
    fresh_candidates: bool,
    /// Incumbent: the observed point of lowest posterior mean + KAPPA
    /// posterior standard deviations (0: lowest posterior mean, the thesis).
    #[arg(long, default_value_t = 0.0)]
    incumbent_kappa: f64,
    /// GP mean function: constant (thesis), bowl (a constant and a fitted
    /// curvature rising from the centre of the box to its faces) or
    /// shifted_bowl (the bowl with its centre fitted in the middle half of
    /// the box).
    #[arg(long, default_value = "constant")]
    mean: String,
    /// Lower confidence bound `mu - BETA sigma` as acquisition, BETA > 0
    /// (a live session's default is 2); without it, log-EI (the thesis's).
    #[arg(long, value_name = "BETA")]
    lcb: Option<f64>,
    /// Optimiser: gp (the GP with the stopping rule, default) or cmaes (the
    /// CMA-ES protocol: fixed windows of N, generations told at once, the
    /// CMA-ES mean as the estimated minimum; `--rule` and `--threshold` are
    /// then not used).
    #[arg(long, default_value = "gp")]
    optimiser: String,
    /// CMA-ES population size, 2..=64 (default 4 + floor(3 ln d)).
    #[arg(long)]
    population: Option<usize>,
    /// CMA-ES initial step size as a fraction of each range, [0.01, 1].
    #[arg(long, default_value_t = 0.3)]
    initial_step: f64,
}

#[derive(Serialize)]
struct TrialOutput {
    trial: usize,
    final_regret: f64,
    evaluations: usize,
    measurements_used: usize,
    mean_evaluation_length: f64,
}

#[derive(Serialize)]
struct Output<'a> {
    config: &'a SimulationParams,
    id: String,
    trials: Vec<TrialOutput>,
}

fn summary(r: &TrialResult) -> TrialOutput {
    TrialOutput {
        trial: r.trial,
        final_regret: r.final_regret(),
        evaluations: r.evaluations_count(),
        measurements_used: r.measurements_used(),
        mean_evaluation_length: r.mean_evaluation_length(),
    }
}

/// Turn the raw arguments into checked settings.
pub fn params(args: &Args) -> anyhow::Result<SimulationParams> {
    let function = Benchmark::from_name(&args.function)?;
    let rule: RuleKind = args.rule.parse().context("reading --rule")?;
    let threshold: Threshold = args.threshold.parse().context("reading --threshold")?;
    let pw: PwLevel = args.pw.parse().context("reading --pw")?;
    anyhow::ensure!(args.trials >= 1, "--trials must be >= 1, got 0");
    let cmaes = match args.optimiser.as_str() {
        "gp" => {
            anyhow::ensure!(
                args.population.is_none(),
                "--population is a CMA-ES setting: use it with --optimiser cmaes"
            );
            None
        }
        "cmaes" => {
            anyhow::ensure!(
                args.dump_trials.is_none(),
                "--dump-trials writes the GP loop's inputs: not with --optimiser cmaes"
            );
            Some(CmaesSimulation {
                population: args.population,
                initial_step: args.initial_step,
            })
        }
        other => anyhow::bail!("--optimiser must be gp or cmaes, got {other:?}"),
    };
    Ok(SimulationParams {
        cmaes,
        max_measurements: args.max_measurements,
        exploration: args.exploration,
        budget: args.budget,
        refit_every: args.refit_every,
        adaptive_window: args.adaptive_window,
        candidates: args.candidates,
        restarts: args.restarts,
        fully_bayesian: args.mcmc,
        stop_with_model: args.stop_with_model,
        model: model_options(args)?,
        ..SimulationParams::thesis(function, rule, threshold, pw)
    })
}

fn model_options(args: &Args) -> anyhow::Result<ModelOptions> {
    let kernel: KernelKind = serde_json::from_value(serde_json::Value::String(args.kernel.clone()))
        .map_err(|_| anyhow::anyhow!("--kernel must be matern52, matern32, matern12 or se"))?;
    let lengthscale_prior: LengthscalePrior = serde_json::from_value(serde_json::Value::String(
        args.lengthscale_prior.clone(),
    ))
    .map_err(|_| anyhow::anyhow!("--lengthscale-prior must be gamma or dimension_scaled"))?;
    anyhow::ensure!(
        args.incumbent_kappa.is_finite() && args.incumbent_kappa >= 0.0,
        "--incumbent-kappa must be finite and >= 0, got {}",
        args.incumbent_kappa
    );
    let mean: MeanFunction =
        serde_json::from_value(serde_json::Value::String(args.mean.clone()))
            .map_err(|_| anyhow::anyhow!("--mean must be constant, bowl or shifted_bowl"))?;
    Ok(ModelOptions {
        mean: mean.has_bowl().then_some(mean),
        acquisition: match args.lcb {
            None => None,
            Some(beta) => Some(
                hilbo_core::acquisition::AcquisitionKind::lower_confidence_bound(beta).map_err(
                    |_| anyhow::anyhow!("--lcb {beta} is not allowed: must be finite and > 0"),
                )?,
            ),
        },
        kernel,
        lengthscale_prior,
        signal_prior_sigma: args.signal_prior_sigma,
        learn_noise: args.learn_noise,
        incumbent_start: !args.no_incumbent_start,
        fresh_candidates: args.fresh_candidates,
        incumbent: if args.incumbent_kappa > 0.0 {
            IncumbentRule::Penalised {
                kappa: args.incumbent_kappa,
            }
        } else {
            IncumbentRule::PosteriorMean
        },
    })
}

/// Run `hilbo simulate`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let params = params(&args)?;
    let config = params.check()?;
    let cache = GittinsCache::new();
    let config_json = serde_json::to_string_pretty(&params)?;
    write_atomic(&args.out.join("config.json"), config_json.as_bytes())?;
    let mut table =
        String::from("trial,final_regret,evaluations,measurements_used,mean_evaluation_length\n");
    let mut trials = Vec::with_capacity(args.trials);
    for t in 0..args.trials {
        let r = run_trial(&config, t, trial_seed(args.seed, t), &cache)
            .with_context(|| format!("trial {t}"))?;
        write_atomic(
            &args.out.join(format!("trial_{t:04}.csv")),
            trial_csv(&r).as_bytes(),
        )?;
        if let Some(dir) = &args.dump_trials {
            let dump = trial_dump(&config, t, trial_seed(args.seed, t), &cache, &r)
                .with_context(|| format!("dump of trial {t}"))?;
            write_atomic(
                &dir.join(format!("trial_{t:04}.json")),
                serde_json::to_string(&dump)?.as_bytes(),
            )?;
        }
        let s = summary(&r);
        table.push_str(&format!(
            "{},{:?},{},{},{:?}\n",
            s.trial, s.final_regret, s.evaluations, s.measurements_used, s.mean_evaluation_length
        ));
        if !args.json {
            eprintln!(
                "trial {t}: final regret {:.4}, {} evaluations, mean length {:.1}",
                s.final_regret, s.evaluations, s.mean_evaluation_length
            );
        }
        trials.push(s);
    }
    write_atomic(&args.out.join("trials.csv"), table.as_bytes())?;
    if args.json {
        print_json(&Output {
            config: &params,
            id: params.id(),
            trials,
        })
    } else {
        let n = trials.len() as f64;
        let mean = trials.iter().map(|t| t.final_regret).sum::<f64>() / n;
        println!(
            "{}: {} trials, mean final regret {mean:.4}; results in {}",
            params.id(),
            trials.len(),
            args.out.display()
        );
        Ok(())
    }
}
