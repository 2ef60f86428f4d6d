//! The time-budgeted simulation of the estimator stopping loop (thesis 3.5,
//! Appendix D).
//!
//! The file is about 1,200 lines (its tests are in `simulate/tests.rs`, the
//! CMA-ES trial in `simulate/cmaes.rs`): the simulation's config, the loop
//! and the trial dumps written for other implementations of the loop share
//! the trial's inputs and rule table, so they stay together.
//!
//! One *trial* of one configuration runs Bayesian optimisation on a benchmark
//! function `f` (Table 3.2) whose measurements are noisy:
//!
//! ```text
//! z = f(x) + e,   e ~ N(0, sd^2),   sd = the function's std (Table 3.2)
//! ```
//!
//! 1. **Exploration.** `E` quasi-random points (a seeded Owen-scrambled Sobol
//!    design), each measured for the full `N` measurements. The points and
//!    the measurement noise depend on the trial seed only, so every
//!    configuration of one trial sees the same exploration observations.
//! 2. **Estimation.** Every evaluation restarts a scalar Kalman filter with
//!    prior `P_x = (mean, sd^2)` of the function, process noise
//!    `P_v = sd^2 / 100` and measurement noise `P_w = c sd^2`, `c` in
//!    `{0.1, 1, 10}` ("under", "exact", "over";
//!    [`ScalarKalmanConfig::simulation`]).
//! 3. **Stopping.** After every measurement `t` of an evaluation the rule
//!    compares the filter's `N(mu_t, sigma_t^2)` with the GP's incumbent
//!    `N(mu*, sigma*^2)` (the observed point of lowest posterior mean), with
//!    the decide step the live engine and its what-if replay use
//!    ([`hilbo_core::stopping::decide_breath`], without a time cap). At a
//!    stop (or after `N` measurements) the optimiser is told
//!    `(x, mu_t, sigma_t^2)` and asked for the next point.
//! 4. **Budget.** The trial ends after `B` measurements in all (default
//!    `B = 3 E N`, 1080 for the thesis's `E = 8`, `N = 45`: exploration is a
//!    third of the time). An evaluation cut off by the budget is told as it
//!    stands.
//!
//! After every measurement after exploration the trial records the
//! normalised regret (eq 3.10)
//!
//! ```text
//! y_t = (f(x_t) - f(x*)) / (f(x_0) - f(x*))
//! ```
//!
//! with the noiseless `f`, `x_t` the GP's estimated minimum (the incumbent)
//! after measurement `t`, `x_0` that estimate right after exploration and
//! `f(x*)` the global minimum. `x_t` changes only when an evaluation is told.
//!
//! # Thresholds
//!
//! The thesis runs both rules with `T` in `{0, 0.25, 0.5, adaptive}`:
//!
//! - sigma-offset: `K = T` (higher is more risk averse);
//! - Gittins: `T` is the success threshold of the probability of improvement
//!   and `V` comes from the default minimum success count `s = floor(N / 2)`
//!   (eq 3.9); `T = 0` is the fixed window;
//! - adaptive: Algorithm 2 on the exploration traces (each exploration
//!   point's filter trace of `mu` and `sigma^2` over its `N` measurements),
//!   with a window of [`SimulationParams::adaptive_window`] steps either side.
//!   Algorithm 2 for Gittins needs a success threshold; the thesis does not
//!   give it, and the simulation uses [`SimulationParams::adaptive_success_threshold`]
//!   (default 0.5, the rule's default `T`).
//!
//! # Proposer settings
//!
//! The simulation asks the MAP optimiser ([`hilbo_core::optimizer`]) for a
//! point after every evaluation (or, with `fully_bayesian`, computes the
//! fully Bayesian proposal of [`hilbo_core::mcmc`] on the optimiser's state), and aggressive rules make 200 and more
//! evaluations per trial, so its settings decide the cost of a sweep. They
//! are options of [`SimulationParams`] (and of `hilbo simulate` /
//! `hilbo sweep`); the defaults, used by every built-in grid, are
//!
//! - [`SIMULATION_CANDIDATES`] = 512 quasi-random candidates (library: 2048)
//!   and [`SIMULATION_RESTARTS`] = 3 local searches plus the incumbent
//!   (library: 10), enough for the `d <= 6` benchmark functions;
//! - [`SIMULATION_REFIT_EVERY`] = 5: the hyperparameters are refitted (warm
//!   started) after every 5th evaluation, and in between the posterior's
//!   Cholesky factor is extended by one row per evaluation in `O(n^2)`.
//!
//! `docs/reproduction.md` compares the final regret under these settings
//! with the library's (2048 candidates, 10 searches, a refit after every
//! evaluation).
//!
//! # Seeds
//!
//! [`trial_seed`] derives a trial's seed from the base seed and the trial
//! index only (SplitMix64), and the streams (design, exploration noise,
//! optimisation noise, optimiser) are split from it by label. The result of
//! a trial is a pure function of its configuration and its seed.
//!
//! # References
//! - C. Liu (2018), *Bayesian Optimization of a Wearable Assistive Device
//!   Using an Estimator Stopping Process*, 3.4-3.5, Algorithm 2, Appendix D.
//! - S. Surjanovic and D. Bingham, *Virtual Library of Simulation
//!   Experiments* (the benchmark functions).

use std::str::FromStr;

use hilbo_core::Estimate;
use hilbo_core::design::sobol;
use hilbo_core::estimate::{Estimator, EstimatorError, ScalarKalman, ScalarKalmanConfig};
use hilbo_core::mcmc::{McmcConfig, McmcError, compute_fully_bayesian};
use hilbo_core::optimizer::{Optimizer, OptimizerError, OptimizerParams};
use hilbo_core::stopping::{
    CheckedRuleConfig, EvaluationProtocol, ExplorationTraces, GittinsCache, GittinsRule,
    RULE_SUCCESS_THRESHOLD, RuleConfig, RuleKind, StopReason, StoppingError, Window,
};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use crate::functions::{Benchmark, FunctionError, MomentSource};

/// Why a simulation could not be configured or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimulationError {
    /// A configuration value is out of range.
    #[error("simulation config: `{field}` = {value} is out of range (allowed: {allowed})")]
    BadConfig {
        /// The field.
        field: &'static str,
        /// The value given.
        value: String,
        /// The allowed range.
        allowed: &'static str,
    },
    /// A name (P_w level, threshold) that is not known.
    #[error("unknown {what} `{value}` (allowed: {allowed})")]
    UnknownName {
        /// What was being named.
        what: &'static str,
        /// The name given.
        value: String,
        /// The allowed names.
        allowed: &'static str,
    },
    /// The stopping rule could not be configured or built.
    #[error("stopping rule: {0}")]
    Stopping(#[from] StoppingError),
    /// The stopping rule could not decide a measurement (the error of
    /// [`hilbo_core::stopping::decide_breath`]).
    #[error("stopping rule: {0}")]
    Decision(String),
    /// The optimiser failed.
    #[error("optimiser: {0}")]
    Optimizer(#[from] OptimizerError),
    /// The estimator failed.
    #[error("estimator: {0}")]
    Estimator(#[from] EstimatorError),
    /// The benchmark function failed.
    #[error("benchmark function: {0}")]
    Function(#[from] FunctionError),
    /// The fully Bayesian proposal failed.
    #[error("fully Bayesian proposal: {0}")]
    Mcmc(#[from] McmcError),
}

/// Mixes the observation count into the seed of a fully Bayesian
/// proposal's chain.
const CHAIN_SEED_MIX: u64 = 0x9E37_79B9_7F4A_7C15;

/// The filter's measurement noise `P_w` relative to the true noise variance.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PwLevel {
    /// `P_w = sd^2 / 10`.
    Under,
    /// `P_w = sd^2`.
    Exact,
    /// `P_w = 10 sd^2`.
    Over,
}

impl PwLevel {
    /// The three levels, in the thesis's order.
    pub const ALL: [PwLevel; 3] = [PwLevel::Under, PwLevel::Exact, PwLevel::Over];

    /// The factor `c` in `P_w = c sd^2`.
    pub fn factor(self) -> f64 {
        match self {
            PwLevel::Under => 0.1,
            PwLevel::Exact => 1.0,
            PwLevel::Over => 10.0,
        }
    }

    /// `under`, `exact` or `over`.
    pub fn name(self) -> &'static str {
        match self {
            PwLevel::Under => "under",
            PwLevel::Exact => "exact",
            PwLevel::Over => "over",
        }
    }
}

impl FromStr for PwLevel {
    type Err = SimulationError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "under" => Ok(PwLevel::Under),
            "exact" => Ok(PwLevel::Exact),
            "over" => Ok(PwLevel::Over),
            other => Err(SimulationError::UnknownName {
                what: "P_w level",
                value: other.to_string(),
                allowed: "under, exact, over",
            }),
        }
    }
}

impl std::fmt::Display for PwLevel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The risk threshold `T` of a configuration: a number, or Algorithm 2.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Threshold {
    /// A constant `T` (sigma-offset `K = T`; Gittins success threshold `T`).
    Value(f64),
    /// Adaptive thresholds from the exploration traces (Algorithm 2).
    Adaptive,
}

impl Threshold {
    /// A label for files and plots: the number (`0`, `0.25`) or `adaptive`.
    pub fn label(&self) -> String {
        match self {
            Threshold::Value(v) => format!("{v}"),
            Threshold::Adaptive => "adaptive".to_string(),
        }
    }
}

impl FromStr for Threshold {
    type Err = SimulationError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if s.eq_ignore_ascii_case("adaptive") || s.eq_ignore_ascii_case("ad") {
            return Ok(Threshold::Adaptive);
        }
        s.parse::<f64>()
            .map(Threshold::Value)
            .map_err(|_| SimulationError::UnknownName {
                what: "threshold",
                value: s.to_string(),
                allowed: "a number, or `adaptive`",
            })
    }
}

/// Unchecked settings of one simulated configuration (serde, for the grid
/// manifest); [`SimulationParams::check`] turns them into a
/// [`SimulationConfig`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulationParams {
    /// The benchmark function.
    pub function: Benchmark,
    /// The stopping rule.
    pub rule: RuleKind,
    /// `T` (ignored by the fixed window).
    pub threshold: Threshold,
    /// The filter's `P_w`.
    pub pw: PwLevel,
    /// Maximum measurements per evaluation `N`, `>= 2` (thesis: 45).
    pub max_measurements: usize,
    /// Exploration points `E`, `>= 1` (thesis: 8).
    pub exploration: usize,
    /// Total measurements `B`, `>= E N + 1`; `None`: `3 E N`.
    pub budget: Option<usize>,
    /// Refit the GP hyperparameters after every `refit_every` evaluations,
    /// `>= 1` (default [`SIMULATION_REFIT_EVERY`]; between refits the
    /// posterior's factor is extended by one row per evaluation).
    pub refit_every: usize,
    /// Window `W` of Algorithm 2, steps either side (default 2).
    pub adaptive_window: usize,
    /// Success threshold `T` of the adaptive Gittins rule, in `[0, 1)`
    /// (default 0.5).
    pub adaptive_success_threshold: f64,
    /// Quasi-random candidates of the acquisition maximiser (default
    /// [`SIMULATION_CANDIDATES`]; the library default is 2048).
    pub candidates: usize,
    /// Local searches of the acquisition maximiser, `1..=candidates`
    /// (default [`SIMULATION_RESTARTS`]; the library default is 10).
    pub restarts: usize,
    /// Propose fully Bayesian (slice-sampled hyperparameters, log-EI
    /// averaged over the samples, [`hilbo_core::mcmc`]) instead of MAP
    /// (default `false`). The chain of a proposal is seeded from the trial
    /// seed and the number of observations, so a run stays a pure function
    /// of its seed.
    #[serde(default, skip_serializing_if = "is_false")]
    pub fully_bayesian: bool,
    /// Let the rule decide on the evaluation's estimate fused with the GP's
    /// prediction of the setting's value made before its first measurement
    /// ([`EvaluationProtocol::breath_with_model`]; default `false`, the
    /// thesis's rule on the filter's estimate alone).
    #[serde(default, skip_serializing_if = "is_false")]
    pub stop_with_model: bool,
    /// The GP model, acquisition search and incumbent (default
    /// [`ModelOptions::thesis`]).
    #[serde(default, skip_serializing_if = "ModelOptions::is_thesis")]
    pub model: ModelOptions,
    /// Run the CMA-ES protocol instead of the GP and the rule (default
    /// `None`; `cmaes` module below): fixed windows of `N`, generations
    /// told at once, the CMA-ES mean as `x_t`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cmaes: Option<CmaesSimulation>,
}

mod cmaes;
pub use cmaes::CmaesSimulation;

pub use hilbo_core::optimizer::ModelOptions;

fn is_false(b: &bool) -> bool {
    !*b
}

/// Quasi-random candidates of the acquisition maximiser in the simulations
/// (the library's default for live sessions is 2048). The benchmark
/// functions have `d <= 6`; see "Proposer settings" in the module docs.
pub const SIMULATION_CANDIDATES: usize = 512;

/// Local L-BFGS searches of the acquisition maximiser in the simulations
/// (plus the incumbent as an extra start; the library's default is 10).
pub const SIMULATION_RESTARTS: usize = 3;

/// Evaluations between hyperparameter refits in the simulations (the
/// library's default is 1).
pub const SIMULATION_REFIT_EVERY: usize = 5;

impl SimulationParams {
    /// The thesis's setting for a function, rule, threshold and `P_w`:
    /// `N = 45`, `E = 8`, `B = 1080`, with the simulation's proposer
    /// settings ([`SIMULATION_CANDIDATES`], [`SIMULATION_RESTARTS`],
    /// [`SIMULATION_REFIT_EVERY`]).
    pub fn thesis(function: Benchmark, rule: RuleKind, threshold: Threshold, pw: PwLevel) -> Self {
        Self {
            function,
            rule,
            threshold,
            pw,
            max_measurements: 45,
            exploration: 8,
            budget: None,
            refit_every: SIMULATION_REFIT_EVERY,
            adaptive_window: 2,
            adaptive_success_threshold: RULE_SUCCESS_THRESHOLD,
            candidates: SIMULATION_CANDIDATES,
            restarts: SIMULATION_RESTARTS,
            fully_bayesian: false,
            stop_with_model: false,
            model: ModelOptions::thesis(),
            cmaes: None,
        }
    }

    /// A short identifier, unique within a grid, usable as a folder name:
    /// `hartmann6-offset-0.25-exact`, then [`variant`](Self::variant).
    pub fn id(&self) -> String {
        format!(
            "{}-{}-{}-{}{}",
            self.function.name(),
            self.rule.name(),
            self.threshold.label(),
            self.pw.name(),
            self.variant()
        )
    }

    /// The settings other than function, rule, threshold and `P_w` that
    /// differ from the thesis's, as a suffix (empty for the thesis's):
    /// `-e4` (exploration), `-n30` (`N`), `-b900` (budget), `-r5`
    /// (`refit_every`), `-w3` (window), `-ta0.25` (adaptive Gittins `T`),
    /// `-c512` (candidates), `-l4` (local searches), `-mcmc` (fully
    /// Bayesian proposals), `-sm` (the rule decides with the model's
    /// prediction), then [`ModelOptions::suffix`], then
    /// [`CmaesSimulation::suffix`] (`-cmaes`).
    pub fn variant(&self) -> String {
        let mut id = String::new();
        let d = SimulationParams::thesis(self.function, self.rule, self.threshold, self.pw);
        if self.exploration != d.exploration {
            id.push_str(&format!("-e{}", self.exploration));
        }
        if self.max_measurements != d.max_measurements {
            id.push_str(&format!("-n{}", self.max_measurements));
        }
        if let Some(b) = self.budget {
            id.push_str(&format!("-b{b}"));
        }
        if self.refit_every != d.refit_every {
            id.push_str(&format!("-r{}", self.refit_every));
        }
        if self.adaptive_window != d.adaptive_window {
            id.push_str(&format!("-w{}", self.adaptive_window));
        }
        if (self.adaptive_success_threshold - d.adaptive_success_threshold).abs() > 0.0 {
            id.push_str(&format!("-ta{}", self.adaptive_success_threshold));
        }
        if self.candidates != d.candidates {
            id.push_str(&format!("-c{}", self.candidates));
        }
        if self.restarts != d.restarts {
            id.push_str(&format!("-l{}", self.restarts));
        }
        if self.fully_bayesian {
            id.push_str("-mcmc");
        }
        if self.stop_with_model {
            id.push_str("-sm");
        }
        id.push_str(&self.model.suffix());
        if let Some(c) = &self.cmaes {
            id.push_str(&c.suffix());
        }
        id
    }

    /// Validate.
    ///
    /// # Errors
    /// [`SimulationError::BadConfig`] naming the field and its range, or
    /// [`SimulationError::Stopping`] / [`SimulationError::Optimizer`] for a
    /// rule or optimiser setting the library rejects.
    pub fn check(&self) -> Result<SimulationConfig, SimulationError> {
        let bad = |field, value: String, allowed| SimulationError::BadConfig {
            field,
            value,
            allowed,
        };
        let n = self.max_measurements;
        if n < 2 {
            return Err(bad("max_measurements", n.to_string(), ">= 2"));
        }
        if self.exploration < 1 {
            return Err(bad("exploration", "0".into(), ">= 1"));
        }
        let explore = self.exploration * n;
        let budget = self.budget.unwrap_or(3 * explore);
        if budget <= explore {
            return Err(bad(
                "budget",
                budget.to_string(),
                "> exploration x max_measurements",
            ));
        }
        if self.stop_with_model && (self.rule == RuleKind::Fixed || self.cmaes.is_some()) {
            return Err(bad(
                "stop_with_model",
                "true".into(),
                "false with the fixed window or CMA-ES (neither stops an evaluation early)",
            ));
        }
        if !(0.0..1.0).contains(&self.adaptive_success_threshold) {
            return Err(bad(
                "adaptive_success_threshold",
                self.adaptive_success_threshold.to_string(),
                "[0, 1)",
            ));
        }
        let threshold = match (self.rule, self.threshold) {
            (RuleKind::Fixed, _) => 0.0,
            (RuleKind::Offset, Threshold::Value(k)) => {
                if !k.is_finite() {
                    return Err(bad(
                        "threshold",
                        k.to_string(),
                        "a finite sigma-offset K, or `adaptive`",
                    ));
                }
                k
            }
            // The adaptive thresholds replace K after exploration.
            (RuleKind::Offset, Threshold::Adaptive) => 0.0,
            (RuleKind::Gittins, Threshold::Value(t)) => {
                if !(0.0..1.0).contains(&t) {
                    return Err(bad(
                        "threshold",
                        t.to_string(),
                        "a Gittins success threshold T in [0, 1), or `adaptive`",
                    ));
                }
                t
            }
            (RuleKind::Gittins, Threshold::Adaptive) => self.adaptive_success_threshold,
        };
        let rule = RuleConfig::of_kind(self.rule, n, threshold).check()?;
        if self.refit_every < 1 {
            return Err(bad("refit_every", "0".into(), ">= 1"));
        }
        let mut optimizer = OptimizerParams {
            refit_every: self.refit_every,
            candidates: self.candidates,
            restarts: self.restarts,
            ..OptimizerParams::default()
        };
        self.model.apply(&mut optimizer).map_err(|e| match e {
            OptimizerError::BadConfig {
                field,
                value,
                allowed,
            } => SimulationError::BadConfig {
                field,
                value,
                allowed,
            },
            other => SimulationError::BadConfig {
                field: "model",
                value: other.to_string(),
                allowed: "a valid model",
            },
        })?;
        // Reject bad optimiser settings now rather than in the first trial.
        optimizer.clone().check()?;
        if let Some(c) = &self.cmaes {
            c.config(self.function.dim(), 0)?;
        }
        Ok(SimulationConfig {
            params: self.clone(),
            rule,
            optimizer,
            budget,
        })
    }
}

/// Checked settings of one simulated configuration.
#[derive(Debug, Clone)]
pub struct SimulationConfig {
    params: SimulationParams,
    rule: CheckedRuleConfig,
    optimizer: OptimizerParams,
    budget: usize,
}

impl SimulationConfig {
    /// The settings this was checked from.
    pub fn params(&self) -> &SimulationParams {
        &self.params
    }

    /// The total measurement budget `B`.
    pub fn budget(&self) -> usize {
        self.budget
    }

    /// Measurements spent on exploration, `E N`.
    pub fn exploration_measurements(&self) -> usize {
        self.params.exploration * self.params.max_measurements
    }
}

/// How an evaluation ended.
/// How an evaluation after exploration ended, named as the result files
/// name it: `rule` ([`StopReason::ThresholdCrossed`], the rule stopped it
/// before `N`), `full` ([`StopReason::MaximumLength`], it ran the full `N`)
/// or `budget` ([`StopReason::Budget`], the budget ran out first).
pub mod end_name {
    use hilbo_core::stopping::StopReason;
    use serde::{Deserialize, Deserializer, Serializer};

    /// The result files' name of a reason.
    pub fn name(reason: StopReason) -> &'static str {
        match reason {
            StopReason::ThresholdCrossed => "rule",
            StopReason::MaximumLength => "full",
            _ => "budget",
        }
    }

    /// Write the name.
    ///
    /// # Errors
    /// As the serializer's.
    pub fn serialize<S: Serializer>(reason: &StopReason, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(name(*reason))
    }

    /// Read a name.
    ///
    /// # Errors
    /// A name other than `rule`, `full` and `budget`.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<StopReason, D::Error> {
        match String::deserialize(d)?.as_str() {
            "rule" => Ok(StopReason::ThresholdCrossed),
            "full" => Ok(StopReason::MaximumLength),
            "budget" => Ok(StopReason::Budget),
            other => Err(serde::de::Error::unknown_variant(
                other,
                &["rule", "full", "budget"],
            )),
        }
    }
}

/// One evaluation after exploration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationRecord {
    /// The setting measured.
    pub x: Vec<f64>,
    /// Its number of measurements.
    pub length: usize,
    /// How it ended: [`StopReason::ThresholdCrossed`],
    /// [`StopReason::MaximumLength`] or [`StopReason::Budget`] (see
    /// [`end_name`]).
    #[serde(with = "end_name")]
    pub end: StopReason,
    /// The estimate told to the GP, `mu_t`.
    pub mean: f64,
    /// Its variance `sigma_t^2`.
    pub variance: f64,
}

/// The outcome of one trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialResult {
    /// The trial index.
    pub trial: usize,
    /// `y_t` (eq 3.10) after each measurement after exploration; entry `k`
    /// is after measurement `E N + k + 1` of the trial.
    pub regret: Vec<f64>,
    /// The evaluations after exploration, in order.
    pub evaluations: Vec<EvaluationRecord>,
    /// `f(x_0) - f(x*)`, the normaliser of eq 3.10.
    pub initial_gap: f64,
    /// The per-step thresholds in use (adaptive only): `K_t` or `V_t`.
    pub adaptive_thresholds: Option<Vec<f64>>,
}

impl TrialResult {
    /// `y_t` at the end of the budget.
    pub fn final_regret(&self) -> f64 {
        self.regret.last().copied().unwrap_or(1.0)
    }

    /// Number of evaluations after exploration (including one cut off by
    /// the budget).
    pub fn evaluations_count(&self) -> usize {
        self.evaluations.len()
    }

    /// Measurements used after exploration.
    pub fn measurements_used(&self) -> usize {
        self.evaluations.iter().map(|e| e.length).sum()
    }

    /// Mean length of the evaluations after exploration.
    pub fn mean_evaluation_length(&self) -> f64 {
        if self.evaluations.is_empty() {
            return 0.0;
        }
        self.measurements_used() as f64 / self.evaluations.len() as f64
    }
}

/// SplitMix64 step: a well-mixed 64-bit value from `x`.
fn splitmix(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    x ^ (x >> 31)
}

/// The seed of trial `trial` under base seed `seed`: depends on these two
/// only, never on the configuration, so all configurations of a trial share
/// the exploration design and observations.
pub fn trial_seed(seed: u64, trial: usize) -> u64 {
    splitmix(splitmix(seed) ^ (trial as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93))
}

/// A stream of the trial, split by label.
fn stream(seed: u64, label: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(splitmix(seed ^ splitmix(label)))
}

const STREAM_EXPLORATION: u64 = 1;
const STREAM_OPTIMISATION: u64 = 2;

/// What a trial measures, fixed by its seed before it starts: the
/// exploration design and one standard-normal draw per measurement of the
/// budget.
///
/// Measurement `k` of the trial (counted from 0 over exploration and
/// optimisation alike) observes `z_k = f(x) + sd * noise[k]`, `sd` the
/// function's noise std. The first `E N` draws come from the trial's
/// exploration stream, the rest from its optimisation stream, so the draws
/// (and the exploration observations) are the same for every configuration
/// of a trial with the same `E`, `N` and budget. Another implementation of
/// the loop that reads these inputs (`hilbo simulate --dump-trials`) sees the
/// same noise at its `k`-th measurement, whatever it proposes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialInputs {
    /// The `E` exploration points, in the space's units.
    pub design: Vec<Vec<f64>>,
    /// `B` standard-normal draws, consumed in measurement order.
    pub noise: Vec<f64>,
}

/// The exploration design and noise draws of a trial with seed `seed`.
///
/// # Errors
/// [`SimulationError::Optimizer`] if a design point cannot be mapped into
/// the space (it always can: the design is in the unit cube).
pub fn trial_inputs(config: &SimulationConfig, seed: u64) -> Result<TrialInputs, SimulationError> {
    let p = &config.params;
    let f = p.function;
    let space = f.space();
    // The design's seed is the trial seed's low half, as every published
    // simulation has used (trial seeds are splitmix hashes, so trials do not
    // share it); the noise streams use the whole seed.
    let design = sobol(p.exploration, f.dim(), seed & 0xFFFF_FFFF)
        .iter()
        .map(|u| space.from_unit(u).map_err(OptimizerError::from))
        .collect::<Result<Vec<_>, _>>()?;
    let explore = config.exploration_measurements();
    let mut noise = Vec::with_capacity(config.budget);
    let mut rng = stream(seed, STREAM_EXPLORATION);
    noise.extend((0..explore).map(|_| -> f64 { StandardNormal.sample(&mut rng) }));
    let mut rng = stream(seed, STREAM_OPTIMISATION);
    noise.extend((explore..config.budget).map(|_| -> f64 { StandardNormal.sample(&mut rng) }));
    Ok(TrialInputs { design, noise })
}

/// Run one trial of `config` with the trial seed `seed` (see
/// [`trial_seed`]); Gittins tables come from `cache`.
///
/// # Errors
/// [`SimulationError::Optimizer`] when the GP cannot be fitted or its
/// acquisition maximised, [`SimulationError::Stopping`] when a rule cannot be
/// built (a Gittins table that cannot be computed), and estimator errors.
pub fn run_trial(
    config: &SimulationConfig,
    trial: usize,
    seed: u64,
    cache: &GittinsCache,
) -> Result<TrialResult, SimulationError> {
    let p = &config.params;
    if let Some(c) = &p.cmaes {
        return cmaes::run_cmaes_trial(config, c, trial, seed);
    }
    let f = p.function;
    let sd = f.moments(MomentSource::Thesis).std();
    let f_min = f.minimum();
    let n = p.max_measurements;
    let explore = config.exploration_measurements();
    let ExploredTrial {
        mut kf,
        inputs,
        mut opt,
        means,
        variances,
    } = explore_trial(config, seed)?;
    let (rule_config, adaptive_thresholds) = trial_rule(config, &means, &variances, cache)?;
    let mut protocol = EvaluationProtocol::new(rule_config, cache)?;
    let mut noise = inputs.noise[explore..].iter().copied();
    let mut next_z = |fx: f64| -> Result<f64, SimulationError> {
        // `inputs.noise` holds one draw per measurement of the budget, and
        // the loop below never measures more than the budget.
        let e = noise.next().ok_or(SimulationError::BadConfig {
            field: "noise draws",
            value: inputs.noise.len().to_string(),
            allowed: "one per measurement of the budget",
        })?;
        Ok(fx + sd * e)
    };

    let incumbent = opt.incumbent()?;
    let initial_gap = f.value_unchecked(&incumbent.x) - f_min;
    let normalise = |fx: f64| normalised_regret(fx, f_min, initial_gap);

    let remaining = config.budget - config.exploration_measurements();
    let mut regret = Vec::with_capacity(remaining);
    let mut evaluations = Vec::new();
    let mut incumbent_estimate = incumbent.estimate;
    let mut y = 1.0;
    while regret.len() < remaining {
        let x = if config.params.fully_bayesian {
            let n = opt.observations().len() as u64;
            let chain = McmcConfig::default().with_seed(seed ^ n.wrapping_mul(CHAIN_SEED_MIX));
            compute_fully_bayesian(&opt.state(), &chain)?.x
        } else {
            opt.ask()?.x
        };
        let fx = f.value_unchecked(&x);
        let model = if config.params.stop_with_model {
            Some(opt.predict(&x)?)
        } else {
            None
        };
        kf.reset();
        // The decide step every loop shares; a simulation has no clock (no
        // time cap), and its budget is its own.
        protocol.begin(Window::Rule {
            max_seconds: f64::INFINITY,
        });
        let (estimate, end, step) = loop {
            let step = protocol.step() + 1;
            let e: Estimate = kf.update(step as f64, next_z(fx)?)?;
            let decision =
                protocol.breath_with_model(&e, Some(&incumbent_estimate), model.as_ref(), 0.0);
            if let Some(error) = decision.error {
                return Err(SimulationError::Decision(error));
            }
            let budget_left = regret.len() + 1 < remaining;
            if decision.stop.is_some() || !budget_left {
                // The N-th measurement ends the evaluation in full, even
                // when the threshold is crossed there too.
                let end = match decision.stop {
                    _ if step >= n => StopReason::MaximumLength,
                    Some(reason) => reason,
                    None => StopReason::Budget,
                };
                break (e, end, step);
            }
            regret.push(y);
        };
        opt.tell(&x, estimate.mean(), estimate.variance())?;
        let inc = opt.incumbent()?;
        incumbent_estimate = inc.estimate;
        y = normalise(f.value_unchecked(&inc.x));
        regret.push(y);
        evaluations.push(EvaluationRecord {
            x,
            length: step,
            end,
            mean: estimate.mean(),
            variance: estimate.variance(),
        });
    }
    Ok(TrialResult {
        trial,
        regret,
        evaluations,
        initial_gap,
        adaptive_thresholds,
    })
}

/// The normalised regret of eq 3.10, `(f(x_t) - f*) / (f(x_0) - f*)`, for
/// `fx = f(x_t)`, the minimum `f_min` and the gap `initial_gap = f(x_0) -
/// f*` after exploration (0 when exploration found the minimum itself).
pub(crate) fn normalised_regret(fx: f64, f_min: f64, initial_gap: f64) -> f64 {
    if initial_gap > 0.0 {
        (fx - f_min) / initial_gap
    } else {
        0.0
    }
}

/// Per exploration point, a trace of `N` values.
type Traces = Vec<Vec<f64>>;

/// The filter's trace `(mu_t, sigma_t^2)`, `t = 1..N`, at every exploration
/// point, from the first `E N` noise draws.
/// A trial at the end of its exploration, the same for every
/// configuration of the trial (and CMA-ES's normaliser): its inputs, the
/// scalar Kalman filter, the optimiser told the exploration's final
/// estimates, and the exploration's traces.
pub(crate) struct ExploredTrial {
    /// The filter of the trial's measurements.
    pub(crate) kf: ScalarKalman,
    /// The exploration design and the noise draws.
    pub(crate) inputs: TrialInputs,
    /// The GP optimiser, told the exploration.
    pub(crate) opt: Optimizer,
    /// The exploration's estimate traces: means and variances.
    pub(crate) means: Traces,
    /// See [`ExploredTrial::means`].
    pub(crate) variances: Traces,
}

/// Run the exploration of trial `seed` of `config` (see [`ExploredTrial`]).
pub(crate) fn explore_trial(
    config: &SimulationConfig,
    seed: u64,
) -> Result<ExploredTrial, SimulationError> {
    let p = &config.params;
    let f = p.function;
    let moments = f.moments(MomentSource::Thesis);
    let kf_config =
        ScalarKalmanConfig::simulation(moments.mean(), moments.variance(), p.pw.factor());
    let mut kf = ScalarKalman::new(kf_config)?;
    let inputs = trial_inputs(config, seed)?;
    let mut optimizer_params = config.optimizer.clone();
    optimizer_params.seed = seed;
    let mut opt = Optimizer::new(f.space(), optimizer_params.check()?);
    let (means, variances) = exploration_traces(config, &inputs, &mut kf)?;
    for ((x, m), v) in inputs.design.iter().zip(&means).zip(&variances) {
        if let (Some(m), Some(v)) = (m.last(), v.last()) {
            opt.tell(x, *m, *v)?;
        }
    }
    Ok(ExploredTrial {
        kf,
        inputs,
        opt,
        means,
        variances,
    })
}

pub(crate) fn exploration_traces(
    config: &SimulationConfig,
    inputs: &TrialInputs,
    kf: &mut ScalarKalman,
) -> Result<(Traces, Traces), SimulationError> {
    let p = &config.params;
    let f = p.function;
    let n = p.max_measurements;
    let sd = f.moments(MomentSource::Thesis).std();
    let mut means = Vec::with_capacity(p.exploration);
    let mut variances = Vec::with_capacity(p.exploration);
    for (i, x) in inputs.design.iter().enumerate() {
        let fx = f.value_unchecked(x);
        kf.reset();
        let (mut m, mut v) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for step in 0..n {
            let e = inputs
                .noise
                .get(i * n + step)
                .copied()
                .ok_or(SimulationError::BadConfig {
                    field: "noise draws",
                    value: inputs.noise.len().to_string(),
                    allowed: "one per measurement of the budget",
                })?;
            let est = kf.update(step as f64, fx + sd * e)?;
            m.push(est.mean());
            v.push(est.variance());
        }
        means.push(m);
        variances.push(v);
    }
    Ok((means, variances))
}

/// The rule of a trial: the configured one, or for adaptive thresholds the
/// one Algorithm 2 derives from the exploration traces (with its per-step
/// thresholds).
fn trial_rule(
    config: &SimulationConfig,
    means: &[Vec<f64>],
    variances: &[Vec<f64>],
    cache: &GittinsCache,
) -> Result<(CheckedRuleConfig, Option<Vec<f64>>), SimulationError> {
    let p = &config.params;
    Ok(match p.threshold {
        Threshold::Adaptive if p.rule != RuleKind::Fixed => {
            let traces = ExplorationTraces::new(means, variances)?;
            let adapted = config.rule.adapt(&traces, p.adaptive_window, cache)?;
            let values = adapted.per_step_thresholds().map(<[f64]>::to_vec);
            (adapted, values)
        }
        _ => (config.rule.clone(), None),
    })
}

/// A stopping rule written out in full for another implementation of the
/// loop: its thresholds per step and, for Gittins, its index table, so that
/// the other loop needs no Gittins computation of its own.
///
/// At measurement `t` (1-based) of an evaluation with filter estimate
/// `N(mu_t, sigma_t^2)` and incumbent `N(mu*, sigma*^2)`:
///
/// - `fixed`: stop at `t = N`;
/// - `offset`: stop when `t >= min_measurements` and
///   `(mu_t - mu*) / sqrt(sigma_t^2 + sigma*^2) > offset[t - 1]`, or at `N`;
/// - `gittins`: `PI = Phi((mu* - mu_t) / sqrt(sigma_t^2 + sigma*^2))` is a
///   success when `PI > success_threshold` (always when the threshold is 0);
///   with `s` successes and `f` failures so far, stop when
///   `t >= min_measurements` and `gittins_index[s][f] <= index_threshold[t - 1]`,
///   or at `N`.
///
/// (With both variances zero the standardised difference is `+-inf` or 0 by
/// the sign of `mu_t - mu*`.)
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RuleTable {
    /// `fixed`, `offset` or `gittins`.
    pub kind: RuleKind,
    /// `N`.
    pub max_measurements: usize,
    /// The minimum number of measurements before a threshold stop.
    pub min_measurements: usize,
    /// Sigma-offset `K_t`, `t = 1..N`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<Vec<f64>>,
    /// Gittins success threshold `T`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success_threshold: Option<f64>,
    /// Gittins `V_t`, `t = 1..N`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index_threshold: Option<Vec<f64>>,
    /// Gittins index `gittins_index[s][f]` for `s + f <= N`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gittins_index: Option<Vec<Vec<f64>>>,
}

impl RuleTable {
    /// The table of a checked rule (Gittins tables from `cache`).
    ///
    /// # Errors
    /// [`SimulationError::Stopping`] when a Gittins rule cannot be built.
    pub fn new(rule: &CheckedRuleConfig, cache: &GittinsCache) -> Result<Self, SimulationError> {
        let n = rule.max_measurements();
        Ok(match rule {
            CheckedRuleConfig::Fixed(_) => Self {
                kind: RuleKind::Fixed,
                max_measurements: n,
                min_measurements: n,
                offset: None,
                success_threshold: None,
                index_threshold: None,
                gittins_index: None,
            },
            CheckedRuleConfig::SigmaOffset(p) => Self {
                kind: RuleKind::Offset,
                max_measurements: n,
                min_measurements: p.min_measurements(),
                offset: Some((1..=n).map(|t| p.offset_at(t)).collect()),
                success_threshold: None,
                index_threshold: None,
                gittins_index: None,
            },
            CheckedRuleConfig::Gittins(p) => {
                let g = GittinsRule::new(p, cache)?;
                let table = g.table();
                let mut index = Vec::with_capacity(n + 1);
                for s in 0..=n {
                    let row = (0..=n - s)
                        .map(|f| table.index(s, f))
                        .collect::<Result<Vec<_>, _>>()
                        .map_err(StoppingError::from)?;
                    index.push(row);
                }
                Self {
                    kind: RuleKind::Gittins,
                    max_measurements: n,
                    min_measurements: p.min_measurements(),
                    offset: None,
                    success_threshold: Some(p.success_threshold().value()),
                    index_threshold: Some((1..=n).map(|t| g.index_threshold_at(t)).collect()),
                    gittins_index: Some(index),
                }
            }
        })
    }
}

/// hilbo's own outcome of a dumped trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DumpedResult {
    /// `y_T`.
    pub final_regret: f64,
    /// `f(x_0) - f(x*)`.
    pub initial_gap: f64,
    /// Evaluations after exploration.
    pub evaluations: usize,
    /// Measurements after exploration.
    pub measurements_used: usize,
    /// The length of each evaluation after exploration.
    pub lengths: Vec<usize>,
}

/// One trial written out for another implementation of the loop
/// (`hilbo simulate --dump-trials DIR`, one JSON file per trial): the
/// function, the filter, the exploration design, the noise draws, the rule
/// with its thresholds, and hilbo's outcome.
///
/// A loop that follows these inputs measures the exploration point `i` at
/// measurements `i N .. (i + 1) N`, then its own proposals, observing
/// `f(x) + noise_std * noise[k]` at its `k`-th measurement (0-based, over
/// the whole trial), filters every evaluation with a fresh [`ScalarKalman`]
/// of `kalman`, and stops by `rule` until `budget` measurements are used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialDump {
    /// The configuration's id ([`SimulationParams::id`]).
    pub id: String,
    /// The id without the model options ([`ModelOptions::suffix`]): the
    /// same for every model variant of one trial protocol, whose dumps
    /// differ in `hilbo` only.
    pub cell: String,
    /// The trial index.
    pub trial: usize,
    /// The trial seed.
    pub seed: u64,
    /// The benchmark function's name.
    pub function: String,
    /// Its box, per coordinate.
    pub bounds: Vec<(f64, f64)>,
    /// Its global minimum `f(x*)`.
    pub minimum: f64,
    /// The measurement noise std.
    pub noise_std: f64,
    /// The filter of every evaluation.
    pub kalman: ScalarKalmanConfig,
    /// `N`.
    pub max_measurements: usize,
    /// `B`.
    pub budget: usize,
    /// The exploration points (space units).
    pub design: Vec<Vec<f64>>,
    /// `f` at the exploration points (a check for the other loop's `f`).
    pub design_values: Vec<f64>,
    /// The standard-normal draws, one per measurement.
    pub noise: Vec<f64>,
    /// The stopping rule in use (after Algorithm 2, if adaptive).
    pub rule: RuleTable,
    /// hilbo's outcome.
    pub hilbo: DumpedResult,
}

/// The dump of trial `trial` (seed `seed`) of `config`, with hilbo's result
/// `result` of that trial.
///
/// # Errors
/// As [`run_trial`].
pub fn trial_dump(
    config: &SimulationConfig,
    trial: usize,
    seed: u64,
    cache: &GittinsCache,
    result: &TrialResult,
) -> Result<TrialDump, SimulationError> {
    let p = &config.params;
    let f = p.function;
    let moments = f.moments(MomentSource::Thesis);
    let kalman = ScalarKalmanConfig::simulation(moments.mean(), moments.variance(), p.pw.factor());
    let mut kf = ScalarKalman::new(kalman)?;
    let inputs = trial_inputs(config, seed)?;
    let (means, variances) = exploration_traces(config, &inputs, &mut kf)?;
    let (rule, _) = trial_rule(config, &means, &variances, cache)?;
    Ok(TrialDump {
        id: p.id(),
        cell: SimulationParams {
            model: ModelOptions::thesis(),
            ..p.clone()
        }
        .id(),
        trial,
        seed,
        function: f.name().to_string(),
        bounds: f.bounds(),
        minimum: f.minimum(),
        noise_std: moments.std(),
        kalman,
        max_measurements: p.max_measurements,
        budget: config.budget,
        design_values: inputs.design.iter().map(|x| f.value_unchecked(x)).collect(),
        design: inputs.design,
        noise: inputs.noise,
        rule: RuleTable::new(&rule, cache)?,
        hilbo: DumpedResult {
            final_regret: result.final_regret(),
            initial_gap: result.initial_gap,
            evaluations: result.evaluations_count(),
            measurements_used: result.measurements_used(),
            lengths: result.evaluations.iter().map(|e| e.length).collect(),
        },
    })
}

/// Run trials `0..trials` of `config` under base seed `seed`, in order.
///
/// # Errors
/// As [`run_trial`].
pub fn run_trials(
    config: &SimulationConfig,
    trials: usize,
    seed: u64,
    cache: &GittinsCache,
) -> Result<Vec<TrialResult>, SimulationError> {
    (0..trials)
        .map(|t| run_trial(config, t, trial_seed(seed, t), cache))
        .collect()
}

/// The per-measurement rows of a trial as CSV: `measurement,y,evaluation,step,end`
/// (`measurement` counts from 1 after exploration; `end` is empty while an
/// evaluation continues, else `rule`, `full` or `budget`).
pub fn trial_csv(result: &TrialResult) -> String {
    // Quoting only when a field needs it: these numbers and end names
    // never do, so each row is the plain join of its fields.
    let mut w = csv::WriterBuilder::new()
        .quote_style(csv::QuoteStyle::Necessary)
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let infallible = "writing CSV into memory cannot fail";
    w.write_record(["measurement", "y", "evaluation", "step", "end"])
        .expect(infallible);
    let mut k = 0;
    for (i, e) in result.evaluations.iter().enumerate() {
        for step in 1..=e.length {
            let end = if step == e.length {
                end_name::name(e.end)
            } else {
                ""
            };
            let y = result.regret.get(k).copied().unwrap_or(f64::NAN);
            k += 1;
            w.write_record([
                k.to_string(),
                format!("{y:?}"),
                (i + 1).to_string(),
                step.to_string(),
                end.to_string(),
            ])
            .expect(infallible);
        }
    }
    String::from_utf8(w.into_inner().expect(infallible)).expect("CSV of strings is UTF-8")
}

#[cfg(test)]
mod tests;
