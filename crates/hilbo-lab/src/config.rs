//! The experiment configuration (TOML) and its checked form.
//!
//! About 1,000 lines (the tests are in `config/tests.rs`, the `[quality]`
//! and `[optimiser]` sections in `config/`): every section's fields, their
//! defaults and the one [`ExperimentConfig::check`] that names a field and
//! its allowed range stay side by side, so a field and its check are read
//! together.
//!
//! An [`ExperimentConfig`] is plain serde data with a default for every field
//! (the thesis's subject trials, Chapter 4: the six force-profile parameters
//! of Table 4.1, 12 exploration points (two per parameter,
//! [`default_exploration`]), a 5-minute break, 40 minutes of
//! optimisation, fixed 45-breath measurement windows and the lower
//! confidence bound with `beta = 2` as acquisition ([`default_acquisition`]);
//! the Gittins rule, `rule = "gittins"`, with `T = 0.35`,
//! [`hilbo_core::stopping::SESSION_SUCCESS_THRESHOLD`]). [`ExperimentConfig::check`]
//! validates it once into a [`CheckedExperiment`] (the `ParamGuard` pattern):
//! only the checked type builds an engine, and every error names the field,
//! the value and the allowed range. Unknown fields are refused everywhere,
//! including inside `[[parameter]]` tables, so a typo is an error rather than
//! a silently ignored setting. [`ExperimentConfig::from_file`] names the file
//! in its errors ([`ConfigError::File`]).
//!
//! # The device-feasible space
//!
//! The parameter bounds and the device limits (`max_peak_force_n`, and the
//! timing order `onset + g <= peak`, `peak + g <= offset` with `g = 1` % of
//! the gait cycle) are intersected once here, in the [`SafetyGuard`]: the
//! optimiser searches the box with the force cap as its upper force bound
//! ([`CheckedExperiment::search_space`]) and every proposal is projected onto
//! the timing order ([`CheckedExperiment::feasible`]); the exploration design
//! is drawn from the feasible set (below); explicit settings (exploration
//! list, baseline, validation conditions) are checked against it. A space and
//! limits that leave no setting are refused naming both fields, so the guard
//! never has to refuse a setting the session planned.
//!
//! The exploration design of `exploration = n` is the first `n` points of a
//! scrambled Sobol sequence (seeded by `seed`) over the search box (with
//! `exploration_margin = m`, over its inner box `[m, 1 - m]` of every
//! range, the same points shrunk towards the centre) that lie in the
//! feasible set, scanning at most `64 n` points; if fewer qualify
//! (a feasible set under about 1/64 of the box), the rest are the
//! projections of the first rejected points. When the whole box is feasible
//! (the default space) this is exactly the first `n` Sobol points.
//!
//! The documented example is `examples/experiment.toml` at the repository
//! root.
//!
//! The file is about 900 lines of code and 300 of tests: the raw config, its
//! one check and the checked type's accessors are kept together so that a
//! field, its range and its reader are read in one place.
//!
//! # References
//! - C. Liu (2018), *Bayesian Optimization of a Wearable Assistive Device
//!   Using an Estimator Stopping Process*, Chapter 4 and Table 4.1.

use serde::{Deserialize, Serialize};

use hilbo_core::acquisition::AcquisitionKind;
use hilbo_core::basis::MeanFunction;
use hilbo_core::design::sobol;
use hilbo_core::estimate::{EnergyEquation, EnergyPreset, MetabolicUkfConfig};
use hilbo_core::mcmc::{McmcConfig, McmcParams};
use hilbo_core::optimizer::{ModelOptions, OptimizerParams};
use hilbo_core::space::{Parameter, Space};
use hilbo_core::stopping::{
    CheckedRuleConfig, RuleConfig, RuleKind, SESSION_OFFSET, SESSION_SUCCESS_THRESHOLD,
    StoppingError,
};

use crate::device::{DEFAULT_MAX_PEAK_FORCE_N, GuardError, SafetyGuard, default_space};

mod quality;
pub use quality::{MAX_REMEASURE, QualitySpec};
mod optimiser;
pub use optimiser::{
    CmaesProtocol, DEFAULT_INITIAL_STEP, DEFAULT_MEASUREMENT_S, OptimiserKind, OptimiserSpec,
};

/// The largest `mcmc_samples` (hyperparameter samples of the MCMC chain).
pub const MAX_MCMC_SAMPLES: usize = 256;

/// The exploration count of a config that names none: two Sobol points
/// per search parameter, at least 5 (the rule of Ax's generation strategy,
/// `calculate_num_initialization_trials`), 12 for the six parameters of
/// Table 4.1. The thesis explored 8; on the virtual population 12 reach
/// 4-6 points more of the achievable reduction than 8 in the same walking
/// time, on people no setting was tuned on (`docs/study.md`, "How many
/// exploration points").
pub fn default_exploration(parameters: usize) -> usize {
    (2 * parameters).max(5)
}

/// The duration (s) of a validation condition when `[validation]` gives
/// none.
pub const DEFAULT_VALIDATION_DURATION_S: f64 = 180.0;

/// Why an experiment configuration was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum ConfigError {
    /// A field is outside its allowed range.
    #[error("{field} = {value} is not allowed: must be {allowed}")]
    Field {
        /// The field (TOML path).
        field: String,
        /// The value given.
        value: String,
        /// The allowed range.
        allowed: String,
    },
    /// A setting (exploration point, baseline, validation condition) the
    /// device would refuse.
    #[error("{field} = {value} is refused: {reason}")]
    Setting {
        /// The field (TOML path).
        field: String,
        /// The setting given.
        value: String,
        /// Which limit it breaks.
        reason: String,
    },
    /// The TOML did not parse.
    #[error("experiment config: {0}")]
    Parse(String),
    /// A config file could not be read, parsed or checked.
    #[error("experiment config {path}: {error}")]
    File {
        /// The file.
        path: String,
        /// What is wrong in it.
        error: Box<ConfigError>,
    },
}

impl ConfigError {
    /// The same error, naming the file it came from.
    pub fn in_file(self, path: &std::path::Path) -> Self {
        match self {
            ConfigError::File { .. } => self,
            other => ConfigError::File {
                path: path.display().to_string(),
                error: Box::new(other),
            },
        }
    }
}

/// A setting as it is written in TOML: `[200, 5, 25, 45, 0.5, 0.5]`.
fn fmt_setting(x: &[f64]) -> String {
    let parts: Vec<String> = x.iter().map(|v| v.to_string()).collect();
    format!("[{}]", parts.join(", "))
}

/// Which config field a stopping-rule error is about.
fn stopping_field(e: &StoppingError) -> &'static str {
    match e {
        StoppingError::MaxMeasurements { .. } => "max_breaths",
        StoppingError::MinMeasurements { .. } => "min_breaths",
        StoppingError::Offset { .. }
        | StoppingError::SuccessThreshold(_)
        | StoppingError::IndexThreshold { .. }
        | StoppingError::IndexThresholdTooHigh { .. } => "stopping.threshold",
        _ => "stopping",
    }
}

/// Which config fields a guard error (building the limits) is about.
fn guard_field(e: &GuardError) -> &'static str {
    match e {
        GuardError::BadMaximum { .. } => "max_peak_force_n",
        GuardError::NoForceRange { .. } => "max_peak_force_n / parameter peak_force.lower",
        GuardError::NoOrderedTiming { .. } => {
            "parameter onset_timing / peak_timing / offset_timing"
        }
        _ => "parameter",
    }
}

fn bad(field: impl Into<String>, value: impl ToString, allowed: impl Into<String>) -> ConfigError {
    ConfigError::Field {
        field: field.into(),
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

/// Exploration points: a count (a scrambled Sobol design over the space) or
/// an explicit list of settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ExplorationSpec {
    /// `points = 8`: that many Sobol points.
    Count(usize),
    /// `points = [[...], ...]`: these settings, in the space's units.
    List(Vec<Vec<f64>>),
}

/// The stopping rule and its threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StoppingSpec {
    /// `fixed` (default: every evaluation measured for `max_breaths`),
    /// `gittins` or `offset`. The default is the fixed window because, with
    /// the default acquisition (the lower confidence bound), it reached more
    /// of the achievable reduction than either stopping rule on the
    /// population study (`docs/study.md`, "The acquisition function").
    pub rule: RuleKind,
    /// Gittins: the success threshold `T` in `[0, 1)` (default 0.35,
    /// [`SESSION_SUCCESS_THRESHOLD`]); offset: `K` (default 0.25,
    /// [`SESSION_OFFSET`]); ignored by `fixed`.
    pub threshold: Option<f64>,
    /// Replace the thresholds by per-step ones from the exploration traces
    /// (Algorithm 2) after the exploration phase.
    pub adaptive: bool,
    /// Window `W` of the adaptive thresholds, `0..=N` (default 5; checked
    /// only with `adaptive = true`).
    pub adaptive_window: usize,
    /// Let the rule decide on the evaluation's estimate fused with the
    /// model's prediction of the setting's cost, made when the evaluation
    /// starts ([`hilbo_core::stopping::EvaluationProtocol::breath_with_model`]):
    /// a few breaths then stop a setting only when they outweigh what the
    /// other evaluations say of it. Default false; refused with `rule =
    /// "fixed"` and with CMA-ES, which never stop early; not written when
    /// false, so journals without it read back unchanged.
    #[serde(skip_serializing_if = "is_false")]
    pub with_model: bool,
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl Default for StoppingSpec {
    fn default() -> Self {
        Self {
            rule: RuleKind::Fixed,
            threshold: None,
            adaptive: false,
            adaptive_window: 5,
            with_model: false,
        }
    }
}

/// The estimator's noise settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorSpec {
    /// Fit `measurement_cv` and `drift_cv_per_min` to the exploration
    /// evaluations (`tune`) before optimisation (default true).
    pub tune: bool,
    /// Measurement noise `P_w` as a coefficient of variation, in (0, 1]
    /// (default 0.15).
    pub measurement_cv: f64,
    /// Process noise `P_v` as a drift per sqrt(minute), in [0, 1]
    /// (default 0.003).
    pub drift_cv_per_min: f64,
    /// Prior median of the time constant `tau` (s), in [5, 300] (default 42).
    pub tau_s: f64,
}

impl Default for EstimatorSpec {
    fn default() -> Self {
        let d = MetabolicUkfConfig::default();
        Self {
            tune: true,
            measurement_cv: d.measurement_cv,
            drift_cv_per_min: d.drift_cv_per_min,
            tau_s: d.tau_s,
        }
    }
}

/// A validation condition (thesis 4.2, Table 4.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ConditionSpec {
    /// `"best"` (the optimised setting, OPT) or `"zero"` (no assistance, OFF).
    Named(String),
    /// A fixed setting (FIX), in the space's units.
    Setting(Vec<f64>),
}

/// The optional validation phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ValidationSpec {
    /// Conditions, measured once each in a seeded random order.
    pub conditions: Vec<ConditionSpec>,
    /// Duration of each condition (s), in [30, 1800] (default 180).
    pub duration_s: f64,
}

impl Default for ValidationSpec {
    fn default() -> Self {
        Self {
            conditions: vec![
                ConditionSpec::Named("best".into()),
                ConditionSpec::Named("zero".into()),
            ],
            duration_s: DEFAULT_VALIDATION_DURATION_S,
        }
    }
}

/// How the session's final recommendation is chosen among the evaluated
/// settings (`engine::recommend`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RecommendationRule {
    /// The evaluated setting of lowest GP posterior mean (thesis 1.4, the
    /// optimiser's incumbent).
    LowestMean,
    /// The lowest posterior mean among the evaluated settings whose posterior
    /// standard deviation is at most `sd_ratio` times the smallest one.
    WellMeasured,
    /// The lowest `mean + penalty * sd` among the evaluated settings.
    Penalised,
}

/// The final recommendation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecommendationSpec {
    /// `lowest-mean`, `well-measured` or `penalised`; unset: see
    /// [`RecommendationSpec::rule_for`].
    pub rule: Option<RecommendationRule>,
    /// `well-measured`: the largest posterior sd of a candidate, as a
    /// multiple of the smallest posterior sd of an evaluated setting, in
    /// [1, 100] (default 2).
    pub sd_ratio: f64,
    /// `penalised`: the weight of the posterior sd, in [0, 10] (default 1).
    pub penalty: f64,
}

impl Default for RecommendationSpec {
    fn default() -> Self {
        Self {
            rule: None,
            sd_ratio: 2.0,
            penalty: 1.0,
        }
    }
}

impl RecommendationSpec {
    /// The rule a session of engine protocol `protocol` applies: the
    /// configured one, or when none is configured `well-measured` from
    /// protocol 3 on and `lowest-mean` (the thesis's incumbent) before, so a
    /// journal written with an older protocol replays with the rule it was
    /// run with (`well-measured` is the default because it never recommends
    /// a setting much less certain than the best-measured ones without the
    /// model's stated reason; on the held-out half of the population study
    /// it changed 1 of 180 recommendations, `docs/study.md`).
    pub fn rule_for(&self, protocol: u32) -> RecommendationRule {
        self.rule.unwrap_or(if protocol >= 3 {
            RecommendationRule::WellMeasured
        } else {
            RecommendationRule::LowestMean
        })
    }
}

/// The mean function of a session of engine protocol `protocol` whose
/// `[model]` names none: the bowl ([`hilbo_core::basis`]) from protocol 4
/// on for MAP proposals, a constant before (so a journal written with an
/// older protocol replays with the model it was run with) and with
/// `mcmc = true` (the MCMC proposals' model). The bowl is the default
/// because, on the held-out half of the population study, it raised the
/// default session's share of the achievable reduction by 8-9 points at
/// 8, 16 and 40 minutes, intervals clear of zero (`docs/study.md`).
pub fn default_mean(config: &ExperimentConfig, protocol: u32) -> MeanFunction {
    match config.model.mean {
        Some(m) => m,
        None if protocol >= 4 && !config.mcmc => MeanFunction::Bowl,
        None => MeanFunction::Constant,
    }
}

/// The optimiser's settings for a new session (engine protocol
/// [`crate::engine::PROTOCOL`]): the thesis's proposer settings with the
/// session's seed and the config's `[model]` ([`default_mean`] when it
/// names no mean function).
///
/// # Errors
/// A `[model]` field out of range, named `model.<field>`.
pub fn optimizer_params(config: &ExperimentConfig) -> Result<OptimizerParams, ConfigError> {
    optimizer_params_for(config, crate::engine::PROTOCOL)
}

/// As [`optimizer_params`], for a session of engine protocol `protocol`.
///
/// # Errors
/// As [`optimizer_params`].
pub fn optimizer_params_for(
    config: &ExperimentConfig,
    protocol: u32,
) -> Result<OptimizerParams, ConfigError> {
    let mut params = OptimizerParams {
        seed: config.seed,
        ..OptimizerParams::default()
    };
    config.model.apply(&mut params).map_err(|e| match e {
        hilbo_core::optimizer::OptimizerError::BadConfig {
            field,
            value,
            allowed,
        } => bad(field, value, allowed),
        other => bad("model", "", other.to_string()),
    })?;
    params.mean = default_mean(config, protocol);
    params.acquisition = default_acquisition(config, protocol);
    params
        .clone()
        .check()
        .map_err(|e| bad("model", "", e.to_string()))?;
    Ok(params)
}

/// The acquisition function of a session of engine protocol `protocol`:
/// the config's `[model] acquisition` if it names one, else the lower
/// confidence bound `mu - 2 sigma` ([`DEFAULT_LCB_BETA`]) from protocol 5 on
/// for MAP proposals, and log-EI with `xi = 0` (the thesis's EI) before it
/// (so a journal written with an older protocol replays with the acquisition
/// it was run with) and with `mcmc = true` (whose proposals were measured
/// with log-EI only). The lower confidence bound is the default because on
/// forty people no study had seen, together with the fixed window, it
/// raised the share of the achievable reduction by 1.0 / 1.6 / 3.9 points
/// at 8 / 16 / 40 minutes (34 of 40 people better at 40, interval clear of
/// zero; `docs/study.md`, "The acquisition function").
pub fn default_acquisition(config: &ExperimentConfig, protocol: u32) -> AcquisitionKind {
    match config.model.acquisition {
        Some(a) => a,
        None if protocol >= 5 && !config.mcmc => AcquisitionKind::LowerConfidenceBound {
            beta: DEFAULT_LCB_BETA,
        },
        None => AcquisitionKind::default(),
    }
}

/// `beta` of the default acquisition, the lower confidence bound
/// `mu - beta sigma` ([`default_acquisition`]): chosen among 0.5-7 on the
/// tuning half of the population study, as the one value ahead of log-EI at
/// 8, 16 and 40 minutes under both the Gittins rule and the fixed window.
pub const DEFAULT_LCB_BETA: f64 = 2.0;

/// The experiment, as written in TOML (every field optional).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExperimentConfig {
    /// Seed of the design, the optimiser and the virtual subject.
    pub seed: u64,
    /// The parameter space as `[[parameter]]` tables, Table 4.1 order
    /// (default: the exosuit's six parameters).
    pub parameter: Option<Vec<Parameter>>,
    /// Maximum peak force (N) the device may receive (default 300).
    pub max_peak_force_n: f64,
    /// Exploration points: a count or a list (default: a count of two per
    /// search parameter, at least 5, [`default_exploration`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exploration: Option<ExplorationSpec>,
    /// The Sobol design of `exploration = n` fills the inner box that
    /// leaves this share of every parameter's range free at each end, in
    /// [0, 0.45] (default 0: the whole box). Refused with an exploration
    /// list.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exploration_margin: Option<f64>,
    /// Maximum breaths per evaluation `N`, in 2..=200 (default 45).
    pub max_breaths: usize,
    /// Maximum seconds per evaluation, in [20, 1800] (default 150).
    pub max_seconds: f64,
    /// Breaths before a stop is allowed, `1..=max_breaths` (default 6).
    pub min_breaths: usize,
    /// Breaths of an exploration evaluation, in 2..=200 (default: the same
    /// window as the optimisation's, `max_breaths`). `max_seconds` applies
    /// as well. Exploration is measured in full, so a long optimisation
    /// window, which the stopping rule cuts short for settings unlikely to
    /// win, need not make exploration long.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exploration_breaths: Option<usize>,
    /// The stopping rule.
    pub stopping: StoppingSpec,
    /// The estimator.
    pub estimator: EstimatorSpec,
    /// Optimisation time budget (min), in (0, 600] (default 40).
    pub budget_min: f64,
    /// The most walking time of the session (min), in (0, 600] (default:
    /// none): exploration and optimisation together (the break not
    /// counted). The optimisation ends when it is reached, even before
    /// `budget_min`; exploration is always measured in full, so a limit
    /// shorter than the exploration leaves no optimisation, and validation
    /// conditions, if any, are measured after it. A CMA-ES session has no
    /// exploration: its limit is its optimisation time.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub walking_limit_min: Option<f64>,
    /// The break after exploration (min), in [0, 60] (default 5).
    pub break_min: f64,
    /// Seconds without a breath before the cart counts as silent, in
    /// [5, 600] (default 20).
    pub silence_s: f64,
    /// The largest forward jump (s) of the cart's clock from the session
    /// clock that a breath may make, in [5, 3600] (default 60): a breath
    /// further ahead is rejected as `time_jump` and moves no clock, until 5
    /// consecutive breaths agree on the new clock (see
    /// [`crate::engine`], *Session clock*).
    pub max_breath_gap_s: f64,
    /// Ask for a fully Bayesian (MCMC) proposal at the start of every
    /// optimisation evaluation (default false: MAP only).
    pub mcmc: bool,
    /// Modelled compute time of the MCMC proposal in session seconds, in
    /// [0, 600] (default 30): under the simulated clock the proposal is
    /// delivered at `start + mcmc_compute_s`.
    pub mcmc_compute_s: f64,
    /// Hyperparameter samples kept by the MCMC chain, in 1..=256 (default
    /// 32): the acquisition is averaged over them.
    pub mcmc_samples: usize,
    /// Chain sweeps discarded before the first kept sample, in 0..=2000
    /// (default 64; the chain starts at the MAP fit).
    pub mcmc_burn_in: usize,
    /// Energy equation (default `brockway`).
    pub energy_equation: EnergyPreset,
    /// Body mass (kg) to report W/kg, in [20, 250] (default: W).
    pub body_mass_kg: Option<f64>,
    /// A baseline setting for the reported reduction (default: the first
    /// exploration point).
    pub baseline: Option<Vec<f64>>,
    /// The optional validation phase.
    pub validation: Option<ValidationSpec>,
    /// How the final recommendation is chosen.
    pub recommendation: RecommendationSpec,
    /// The GP model, acquisition search and incumbent (`[model]`; default:
    /// the thesis's).
    pub model: ModelOptions,
    /// Priors from earlier subjects (`[prior]`, [`crate::prior`]; default:
    /// none).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prior: Option<crate::prior::PriorSpec>,
    /// Invalid evaluations and the plausibility check (`[quality]`).
    pub quality: QualitySpec,
    /// The optimiser (`[optimiser]`: `kind = "gp"`, the default, or
    /// `"cmaes"`, the CMA-ES protocol; see [`OptimiserSpec`]).
    #[serde(skip_serializing_if = "OptimiserSpec::is_default")]
    pub optimiser: OptimiserSpec,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            parameter: None,
            max_peak_force_n: DEFAULT_MAX_PEAK_FORCE_N,
            exploration: None,
            exploration_margin: None,
            max_breaths: 45,
            max_seconds: 150.0,
            exploration_breaths: None,
            min_breaths: 6,
            stopping: StoppingSpec::default(),
            estimator: EstimatorSpec::default(),
            budget_min: 40.0,
            walking_limit_min: None,
            break_min: 5.0,
            silence_s: 20.0,
            max_breath_gap_s: 60.0,
            mcmc: false,
            mcmc_compute_s: 30.0,
            mcmc_samples: 32,
            mcmc_burn_in: 64,
            energy_equation: EnergyPreset::Brockway,
            body_mass_kg: None,
            baseline: None,
            validation: None,
            recommendation: RecommendationSpec::default(),
            model: ModelOptions::default(),
            prior: None,
            quality: QualitySpec::default(),
            optimiser: OptimiserSpec::default(),
        }
    }
}

fn in_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<f64, ConfigError> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(v)
    } else {
        Err(bad(field, v, format!("in [{lo}, {hi}]")))
    }
}

/// A validated experiment; only this type builds an engine.
///
/// Every setting a session reads is a typed accessor here, read from the
/// checked values; the configuration as written ([`raw`](Self::raw)) is kept
/// only for the journal, which stores it.
#[derive(Debug, Clone)]
pub struct CheckedExperiment {
    raw: ExperimentConfig,
    space: Space,
    guard: SafetyGuard,
    exploration: Vec<Vec<f64>>,
    rule: CheckedRuleConfig,
    ukf: MetabolicUkfConfig,
    energy: EnergyEquation,
    validation: Vec<Condition>,
    validation_duration_s: f64,
    optimizer: OptimizerParams,
    cmaes: Option<CmaesProtocol>,
    mcmc_chain: McmcConfig,
    prior: Option<hilbo_core::transfer::PopulationPrior>,
}

/// A checked validation condition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Condition {
    /// The best setting found (OPT).
    Best,
    /// Zero assistance (OFF).
    Zero,
    /// A fixed setting (FIX).
    Fixed(Vec<f64>),
}

impl ExperimentConfig {
    /// The exploration as configured, or the default count
    /// ([`default_exploration`] of the configured parameters, the six of
    /// Table 4.1 without a `[[parameter]]` list).
    pub fn exploration_spec(&self) -> ExplorationSpec {
        match &self.exploration {
            Some(spec) => spec.clone(),
            None => ExplorationSpec::Count(default_exploration(
                self.parameter.as_ref().map_or(6, Vec::len),
            )),
        }
    }

    /// This config with the defaults that a later release might change
    /// written out (the exploration count), as a new session's journal
    /// keeps it, so that a resume and a replay explore as the session did.
    #[must_use]
    pub fn with_resolved_defaults(mut self) -> Self {
        self.exploration = Some(self.exploration_spec());
        self
    }

    /// Parse TOML.
    ///
    /// # Errors
    /// [`ConfigError::Parse`] with the parser's message (it names the line
    /// and an unknown field).
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Parse(e.to_string().trim_end().to_string()))
    }

    /// Read and parse a TOML file.
    ///
    /// # Errors
    /// [`ConfigError::File`] naming the file, around the read error or the
    /// [`ConfigError::Parse`] of [`ExperimentConfig::from_toml`].
    pub fn from_file(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| ConfigError::Parse(format!("cannot read the file: {e}")).in_file(path))?;
        Self::from_toml(&text).map_err(|e| e.in_file(path))
    }

    /// What a new session refuses besides [`ExperimentConfig::check`]:
    /// a `[stopping] threshold`, or `adaptive = true`, with the fixed window,
    /// which has no threshold to adapt (the default rule since engine
    /// protocol 5; a config written for the Gittins default of before would
    /// otherwise run without its rule).
    /// Not part of `check`, so that a journal of an older session that
    /// named both still resumes and replays.
    ///
    /// # Errors
    /// [`ConfigError::Field`] naming `stopping.threshold` or
    /// `stopping.adaptive`.
    pub fn check_new_session(&self) -> Result<(), ConfigError> {
        if let Some(t) = self.stopping.threshold
            && self.stopping.rule == RuleKind::Fixed
        {
            return Err(bad(
                "stopping.threshold",
                t,
                "not set with rule = \"fixed\" (the default rule: the fixed window has no threshold); name rule = \"gittins\" or \"offset\" with it",
            ));
        }
        if self.stopping.adaptive && self.stopping.rule == RuleKind::Fixed {
            return Err(bad(
                "stopping.adaptive",
                true,
                "false with rule = \"fixed\" (the default rule: the fixed window has no threshold to adapt); name rule = \"gittins\" or \"offset\" with it",
            ));
        }
        Ok(())
    }

    /// Validate.
    ///
    /// # Errors
    /// [`ConfigError::Field`] naming the first bad field and its allowed
    /// range.
    pub fn check(self) -> Result<CheckedExperiment, ConfigError> {
        let space = match &self.parameter {
            None => default_space(),
            Some(p) => Space::new(p.clone()).map_err(|e| bad("parameter", e, "a valid space"))?,
        };
        let guard = SafetyGuard::new(space.clone(), self.max_peak_force_n).map_err(|e| {
            let value = match &e {
                GuardError::BadMaximum { .. } | GuardError::NoForceRange { .. } => {
                    self.max_peak_force_n.to_string()
                }
                _ => "the [[parameter]] bounds".to_string(),
            };
            ConfigError::Setting {
                field: guard_field(&e).to_string(),
                value,
                reason: e.to_string(),
            }
        })?;
        let check_setting = |field: &str, x: &[f64]| -> Result<(), ConfigError> {
            let refused = |reason: String| ConfigError::Setting {
                field: field.to_string(),
                value: fmt_setting(x),
                reason,
            };
            space.check(x).map_err(|e| refused(e.to_string()))?;
            guard
                .check(&crate::device::DeviceCommand::Assist(
                    crate::device::ProfileParams::from_slice(x)
                        .map_err(|e| refused(e.to_string()))?,
                ))
                .map_err(|e| refused(e.to_string()))?;
            Ok(())
        };
        let exploration = match &self.exploration_spec() {
            ExplorationSpec::Count(n) => {
                if !(1..=64).contains(n) {
                    return Err(bad("exploration", n, "a count in 1..=64 or a list"));
                }
                let margin = self.exploration_margin.unwrap_or(0.0);
                if !(margin.is_finite() && (0.0..=0.45).contains(&margin)) {
                    return Err(bad("exploration_margin", margin, "in [0, 0.45]"));
                }
                feasible_design(&guard, *n, margin, self.seed)
                    .map_err(|e| bad("exploration", n, e.to_string()))?
            }
            ExplorationSpec::List(list) => {
                if let Some(m) = self.exploration_margin {
                    return Err(bad(
                        "exploration_margin",
                        m,
                        "unset with an exploration list (the margin places a Sobol design; a list is measured as given)",
                    ));
                }
                if list.is_empty() || list.len() > 64 {
                    return Err(bad("exploration", list.len(), "1..=64 settings"));
                }
                for (i, x) in list.iter().enumerate() {
                    check_setting(&format!("exploration[{i}]"), x)?;
                }
                list.clone()
            }
        };
        if !(2..=200).contains(&self.max_breaths) {
            return Err(bad("max_breaths", self.max_breaths, "in 2..=200"));
        }
        in_range("max_seconds", self.max_seconds, 20.0, 1800.0)?;
        if !(1..=self.max_breaths).contains(&self.min_breaths) {
            return Err(bad(
                "min_breaths",
                self.min_breaths,
                format!("in 1..={} (max_breaths)", self.max_breaths),
            ));
        }
        if let Some(b) = self.exploration_breaths {
            if !(2..=200).contains(&b) {
                return Err(bad("exploration_breaths", b, "in 2..=200"));
            }
            if self.stopping.adaptive && b < self.max_breaths {
                return Err(bad(
                    "exploration_breaths",
                    b,
                    format!(
                        "at least max_breaths ({}) with stopping.adaptive: the adaptive thresholds are computed from full-length exploration traces",
                        self.max_breaths
                    ),
                ));
            }
        }
        let n = self.max_breaths;
        let m = self.min_breaths;
        let cmaes = optimiser::check(&self, guard.search_space().dim())?;
        let rule_kind = if cmaes.is_some() {
            RuleKind::Fixed
        } else {
            self.stopping.rule
        };
        if self.stopping.with_model && rule_kind == RuleKind::Fixed {
            return Err(bad(
                "stopping.with_model",
                true,
                "false with rule = \"fixed\" (the fixed window never stops an evaluation early)",
            ));
        }
        let threshold = self.stopping.threshold.unwrap_or(match rule_kind {
            RuleKind::Offset => SESSION_OFFSET,
            // The fixed window has no threshold.
            RuleKind::Fixed | RuleKind::Gittins => SESSION_SUCCESS_THRESHOLD,
        });
        let rule_config = RuleConfig::of_kind(rule_kind, n, threshold).with_min_measurements(m);
        let rule = rule_config.check().map_err(|e| {
            let field = stopping_field(&e);
            let value = match field {
                "max_breaths" => n.to_string(),
                "min_breaths" => m.to_string(),
                "stopping.threshold" => self
                    .stopping
                    .threshold
                    .map_or_else(|| "(default)".to_string(), |t| t.to_string()),
                _ => format!("rule {}", self.stopping.rule.name()),
            };
            ConfigError::Setting {
                field: field.to_string(),
                value,
                reason: e.to_string(),
            }
        })?;
        if self.stopping.adaptive && self.stopping.adaptive_window > n {
            return Err(bad(
                "stopping.adaptive_window",
                self.stopping.adaptive_window,
                format!("in 0..={n} (max_breaths)"),
            ));
        }
        let e = &self.estimator;
        if !(e.measurement_cv.is_finite() && e.measurement_cv > 0.0 && e.measurement_cv <= 1.0) {
            return Err(bad(
                "estimator.measurement_cv",
                e.measurement_cv,
                "in (0, 1]",
            ));
        }
        in_range("estimator.drift_cv_per_min", e.drift_cv_per_min, 0.0, 1.0)?;
        in_range("estimator.tau_s", e.tau_s, 5.0, 300.0)?;
        let ukf = MetabolicUkfConfig {
            measurement_cv: e.measurement_cv,
            drift_cv_per_min: e.drift_cv_per_min,
            tau_s: e.tau_s,
            ..MetabolicUkfConfig::default()
        };
        hilbo_core::estimate::MetabolicUkf::new(ukf).map_err(|err| ConfigError::Setting {
            field: "estimator".to_string(),
            value: format!(
                "measurement_cv {}, drift_cv_per_min {}, tau_s {}",
                e.measurement_cv, e.drift_cv_per_min, e.tau_s
            ),
            reason: err.to_string(),
        })?;
        if !(self.budget_min.is_finite() && self.budget_min > 0.0 && self.budget_min <= 600.0) {
            return Err(bad("budget_min", self.budget_min, "in (0, 600]"));
        }
        in_range("break_min", self.break_min, 0.0, 60.0)?;
        if let Some(w) = self.walking_limit_min {
            if !(w.is_finite() && w > 0.0 && w <= 600.0) {
                return Err(bad("walking_limit_min", w, "in (0, 600]"));
            }
        }
        in_range("silence_s", self.silence_s, 5.0, 600.0)?;
        in_range("max_breath_gap_s", self.max_breath_gap_s, 5.0, 3600.0)?;
        self.quality.check()?;
        in_range("mcmc_compute_s", self.mcmc_compute_s, 0.0, 600.0)?;
        if !(1..=MAX_MCMC_SAMPLES).contains(&self.mcmc_samples) {
            return Err(bad(
                "mcmc_samples",
                self.mcmc_samples,
                format!("in 1..={MAX_MCMC_SAMPLES}"),
            ));
        }
        if self.mcmc_burn_in > 2000 {
            return Err(bad("mcmc_burn_in", self.mcmc_burn_in, "in 0..=2000"));
        }
        in_range(
            "recommendation.sd_ratio",
            self.recommendation.sd_ratio,
            1.0,
            100.0,
        )?;
        in_range(
            "recommendation.penalty",
            self.recommendation.penalty,
            0.0,
            10.0,
        )?;
        in_range(
            "model.signal_prior_sigma",
            self.model.signal_prior_sigma,
            0.05,
            10.0,
        )?;
        if self.mcmc && self.model.mean.is_some_and(|m| m.has_bowl()) {
            return Err(bad(
                "model.mean",
                if self.model.mean == Some(hilbo_core::basis::MeanFunction::Bowl) {
                    "bowl"
                } else {
                    "shifted_bowl"
                },
                "\"constant\" with mcmc = true (the MCMC proposals have a constant mean)",
            ));
        }
        let optimizer = optimizer_params(&self)?;
        let mcmc_chain = McmcParams {
            samples: self.mcmc_samples,
            burn_in: self.mcmc_burn_in,
            seed: self.seed,
            ..McmcParams::default()
        }
        .check()
        .map_err(|e| {
            bad(
                "mcmc_samples / mcmc_burn_in",
                self.mcmc_samples,
                e.to_string(),
            )
        })?;
        let mut energy = EnergyEquation::preset(self.energy_equation);
        if let Some(kg) = self.body_mass_kg {
            in_range("body_mass_kg", kg, 20.0, 250.0)?;
            energy = energy
                .with_body_mass(kg)
                .map_err(|err| bad("body_mass_kg", kg, err.to_string()))?;
        }
        if let Some(b) = &self.baseline {
            check_setting("baseline", b)?;
        }
        let mut validation = Vec::new();
        if let Some(v) = &self.validation {
            in_range("validation.duration_s", v.duration_s, 30.0, 1800.0)?;
            if v.conditions.is_empty() || v.conditions.len() > 16 {
                return Err(bad(
                    "validation.conditions",
                    v.conditions.len(),
                    "1..=16 conditions",
                ));
            }
            for (i, c) in v.conditions.iter().enumerate() {
                validation.push(match c {
                    ConditionSpec::Named(s) if s == "best" => Condition::Best,
                    ConditionSpec::Named(s) if s == "zero" => Condition::Zero,
                    ConditionSpec::Named(s) => {
                        return Err(bad(
                            format!("validation.conditions[{i}]"),
                            format!("{s:?}"),
                            "\"best\", \"zero\" or a setting",
                        ));
                    }
                    ConditionSpec::Setting(x) => {
                        check_setting(&format!("validation.conditions[{i}]"), x)?;
                        Condition::Fixed(x.clone())
                    }
                });
            }
        }
        let validation_duration_s = self
            .validation
            .as_ref()
            .map_or(DEFAULT_VALIDATION_DURATION_S, |v| v.duration_s);
        let prior = match &self.prior {
            None => None,
            Some(p) => Some(check_prior(p, &self, guard.search_space())?),
        };
        let mut exploration = exploration;
        if let (Some(spec), Some(fitted)) = (&self.prior, &prior) {
            guide_exploration(spec, fitted, &self, &guard, &mut exploration)?;
        }
        Ok(CheckedExperiment {
            raw: self,
            space,
            guard,
            exploration,
            rule,
            ukf,
            energy,
            validation,
            validation_duration_s,
            optimizer,
            cmaes,
            mcmc_chain,
            prior,
        })
    }
}

/// `[prior]`: the weight prior in range, the prior loaded, over the search
/// space's dimension, and no MCMC proposals (which do not use it).
fn check_prior(
    p: &crate::prior::PriorSpec,
    config: &ExperimentConfig,
    space: &Space,
) -> Result<hilbo_core::transfer::PopulationPrior, ConfigError> {
    p.settings(0)?;
    let fitted = p.fitted.as_ref().ok_or_else(|| {
        bad(
            "prior.fitted",
            "none",
            "the prior fitted from the journals of prior.from (hilbo run fits it from prior.from or --prior-from)",
        )
    })?;
    if fitted.dim() != space.dim() {
        return Err(bad(
            "prior.fitted",
            format!("{} parameters", fitted.dim()),
            format!("a prior over the {} parameters of the space", space.dim()),
        ));
    }
    if fitted.settings.weight_mean != p.weight_mean || fitted.settings.weight_sd != p.weight_sd {
        return Err(bad(
            "prior.fitted",
            "another weight prior",
            "fitted with prior.weight_mean and prior.weight_sd",
        ));
    }
    if fitted.settings.weighting != p.weighting {
        return Err(bad(
            "prior.fitted",
            "another prior.weighting",
            "fitted with prior.weighting",
        ));
    }
    if fitted.settings.lengthscales != p.lengthscales {
        return Err(bad(
            "prior.fitted",
            "another prior.lengthscales",
            "fitted with prior.lengthscales",
        ));
    }
    if config.mcmc {
        return Err(bad(
            "mcmc",
            true,
            "false with a [prior] (the MCMC proposals do not use it)",
        ));
    }
    Ok(fitted.clone())
}

/// `[prior] guided = K`: the last `K` of the `exploration = n` points
/// replaced by the prior's ([`crate::prior::guided_points`]); `K` in `0..n`,
/// and only with a count (an explicit list is the operator's own design).
fn guide_exploration(
    spec: &crate::prior::PriorSpec,
    fitted: &hilbo_core::transfer::PopulationPrior,
    config: &ExperimentConfig,
    guard: &SafetyGuard,
    exploration: &mut [Vec<f64>],
) -> Result<(), ConfigError> {
    let k = spec.guided;
    if k == 0 {
        return Ok(());
    }
    let ExplorationSpec::Count(n) = config.exploration_spec() else {
        return Err(bad(
            "prior.guided",
            k,
            "0 with an explicit exploration list (guided points replace Sobol points of exploration = n)",
        ));
    };
    if k >= n {
        return Err(bad(
            "prior.guided",
            k,
            format!("in 0..{n} (exploration = {n}: at least one Sobol point stays)"),
        ));
    }
    let points = crate::prior::guided_points(fitted, guard.search_space(), k, config.seed, |x| {
        guard.accepts(x)
    })
    .map_err(|e| bad("prior.guided", k, e.to_string()))?;
    let start = exploration.len() - points.len();
    for (slot, x) in exploration[start..].iter_mut().zip(points) {
        *slot = x;
    }
    Ok(())
}

/// `n` exploration points in the feasible set of `guard` (see the module
/// documentation): Sobol points of the search box, shrunk towards its
/// centre to leave `margin` of every range free at each end, that the
/// guard accepts, then projections of rejected ones.
fn feasible_design(
    guard: &SafetyGuard,
    n: usize,
    margin: f64,
    seed: u64,
) -> Result<Vec<Vec<f64>>, hilbo_core::space::SpaceError> {
    let space = guard.search_space();
    let dim = space.dim();
    let inner = |u: &[f64]| -> Vec<f64> {
        u.iter()
            .map(|v| margin + (1.0 - 2.0 * margin) * v)
            .collect()
    };
    let first = sobol(n, dim, seed)
        .iter()
        .map(|u| space.from_unit(&inner(u)))
        .collect::<Result<Vec<_>, _>>()?;
    if first.iter().all(|x| guard.accepts(x)) {
        return Ok(first);
    }
    let mut kept = Vec::with_capacity(n);
    let mut rejected = Vec::new();
    for u in sobol(64 * n, dim, seed) {
        let x = space.from_unit(&inner(&u))?;
        if guard.accepts(&x) {
            kept.push(x);
            if kept.len() == n {
                return Ok(kept);
            }
        } else if rejected.len() < n {
            rejected.push(x);
        }
    }
    for x in rejected {
        if kept.len() == n {
            break;
        }
        if let Ok(p) = guard.project(&x) {
            kept.push(p);
        }
    }
    Ok(kept)
}

impl CheckedExperiment {
    /// The configuration this was checked from (what the journal stores).
    pub fn raw(&self) -> &ExperimentConfig {
        &self.raw
    }
    /// The configured parameter space (the `[[parameter]]` bounds).
    pub fn space(&self) -> &Space {
        &self.space
    }
    /// The space the optimiser searches: the configured bounds with the peak
    /// force capped at `max_peak_force_n` (the guard's
    /// [`SafetyGuard::search_space`]).
    pub fn search_space(&self) -> &Space {
        self.guard.search_space()
    }
    /// The device safety guard (bounds and maximum force).
    pub fn guard(&self) -> &SafetyGuard {
        &self.guard
    }
    /// A proposed point of [`CheckedExperiment::search_space`] as the setting
    /// to measure: its projection onto the set the device accepts (the
    /// identity on accepted settings; `None` for a point of the wrong length
    /// or with a non-finite value). Every returned setting passes the guard.
    pub fn feasible(&self, x: &[f64]) -> Option<Vec<f64>> {
        self.guard
            .project(x)
            .ok()
            .filter(|p| self.space.check(p).is_ok() && self.guard.accepts(p))
    }
    /// The exploration settings, in order.
    pub fn exploration(&self) -> &[Vec<f64>] {
        &self.exploration
    }
    /// The checked stopping rule (before any adaptation).
    pub fn rule(&self) -> &CheckedRuleConfig {
        &self.rule
    }
    /// Whether the thresholds are replaced by per-step ones from the
    /// exploration traces after exploration (Algorithm 2).
    pub fn adaptive(&self) -> bool {
        self.raw.stopping.adaptive
    }
    /// Window `W` of the adaptive thresholds (Algorithm 2).
    pub fn adaptive_window(&self) -> usize {
        self.raw.stopping.adaptive_window
    }
    /// Whether the rule decides with the model's prediction at the setting
    /// ([`StoppingSpec::with_model`]).
    pub fn stop_with_model(&self) -> bool {
        self.raw.stopping.with_model
    }
    /// The session's seed: the exploration design, the optimiser, the MCMC
    /// chain, the validation order and
    /// the virtual subject.
    pub fn seed(&self) -> u64 {
        self.raw.seed
    }
    /// Maximum breaths per evaluation `N` (the rule's maximum length).
    pub fn max_breaths(&self) -> usize {
        self.rule.max_measurements()
    }
    /// Breaths of an exploration evaluation (`exploration_breaths`, default
    /// `max_breaths`).
    pub fn exploration_breaths(&self) -> usize {
        self.raw.exploration_breaths.unwrap_or(self.max_breaths())
    }
    /// Breaths before a stop is allowed, and the fewest an evaluation needs
    /// to be told to the optimiser.
    pub fn min_breaths(&self) -> usize {
        self.raw.min_breaths
    }
    /// Maximum seconds per evaluation.
    pub fn max_seconds(&self) -> f64 {
        self.raw.max_seconds
    }
    /// The optimisation time budget (s of session time).
    pub fn budget_s(&self) -> f64 {
        self.raw.budget_min * 60.0
    }
    /// The walking limit (s of session time, the break not counted), if
    /// any.
    pub fn walking_limit_s(&self) -> Option<f64> {
        self.raw.walking_limit_min.map(|w| w * 60.0)
    }
    /// The break after exploration (s).
    pub fn break_s(&self) -> f64 {
        self.raw.break_min * 60.0
    }
    /// Seconds without a breath before the cart counts as silent.
    pub fn silence_s(&self) -> f64 {
        self.raw.silence_s
    }

    /// Invalid evaluations and the plausibility check (`[quality]`).
    pub fn quality(&self) -> &QualitySpec {
        &self.raw.quality
    }
    /// The largest forward jump (s) of the cart's clock a breath may make.
    pub fn max_breath_gap_s(&self) -> f64 {
        self.raw.max_breath_gap_s
    }
    /// Whether the estimator's noise is tuned to the exploration evaluations.
    pub fn tune_estimator(&self) -> bool {
        self.raw.estimator.tune
    }
    /// Whether every optimisation evaluation asks for an MCMC proposal.
    pub fn mcmc(&self) -> bool {
        self.raw.mcmc
    }
    /// Modelled compute time of the MCMC proposal (session seconds).
    pub fn mcmc_compute_s(&self) -> f64 {
        self.raw.mcmc_compute_s
    }
    /// The checked MCMC chain: `mcmc_samples`, `mcmc_burn_in`, the other
    /// settings of [`McmcParams::default`], seeded from the session's seed.
    pub fn mcmc_chain(&self) -> &McmcConfig {
        &self.mcmc_chain
    }
    /// The optimiser's settings (seed and `[model]`), checked.
    pub fn optimizer_params(&self) -> &OptimizerParams {
        &self.optimizer
    }
    /// The CMA-ES protocol, when `[optimiser] kind = "cmaes"` (`None`: the
    /// GP proposes the settings).
    pub fn cmaes(&self) -> Option<&CmaesProtocol> {
        self.cmaes.as_ref()
    }
    /// The prior from earlier subjects, if any.
    pub fn prior(&self) -> Option<&hilbo_core::transfer::PopulationPrior> {
        self.prior.as_ref()
    }
    /// How the final recommendation is chosen.
    pub fn recommendation(&self) -> &RecommendationSpec {
        &self.raw.recommendation
    }
    /// The baseline setting for the reported reduction, if configured.
    pub fn baseline(&self) -> Option<&[f64]> {
        self.raw.baseline.as_deref()
    }
    /// Duration (s) of each validation condition.
    pub fn validation_duration_s(&self) -> f64 {
        self.validation_duration_s
    }
    /// The estimator's configuration (before any tuning).
    pub fn ukf(&self) -> &MetabolicUkfConfig {
        &self.ukf
    }
    /// The energy equation.
    pub fn energy(&self) -> &EnergyEquation {
        &self.energy
    }
    /// The validation conditions (empty: no validation phase).
    pub fn validation(&self) -> &[Condition] {
        &self.validation
    }

    /// The same experiment with another guard (to test what happens when
    /// the guard refuses a setting the checked config planned).
    #[cfg(test)]
    pub(crate) fn with_guard(mut self, guard: SafetyGuard) -> Self {
        self.guard = guard;
        self
    }
}

#[cfg(test)]
mod tests;
