//! Stopping rules: after every measurement of a setting, keep measuring it or
//! move on (thesis chapter 3, Appendix C).
//!
//! # The problem
//!
//! An evaluation of a setting takes at most `N` measurements. After
//! measurement `t` the estimator holds `N(mu_t, sigma_t^2)` for the setting's
//! cost and the Gaussian process holds `N(mu*, sigma*^2)` for the incumbent,
//! the best setting so far (3.1). Their difference is
//!
//! ```text
//! x_t - x* ~ N(mu, sigma^2),   mu = mu_t - mu*,   sigma^2 = sigma_t^2 + sigma*^2      (3.4)
//! ```
//!
//! A stopping rule is a finite-horizon optimal stopping problem (3.1-3.3):
//! maximise `E[lambda^tau g(X_tau) + sum_{i < tau} lambda^i r(X_i)]` over
//! stopping times `tau <= N`, solved by the backward induction
//! `J_N = g`, `J_n = max{g, r + lambda E J_{n+1}}` (3.2); Appendix C shows that
//! stopping at the first `t` with `J_t(X_t) = g(X_t)` is optimal (3.3).
//!
//! # The rules
//!
//! - [`FixedWindow`]: always `N` measurements (the baseline).
//! - [`SigmaOffset`] (3.5): state `X_t = mu`, reward `r(x) = K sigma - x` for
//!   continuing and `g = 0` for stopping; the optimal rule stops at the first
//!   step with `mu_t - mu* > K sigma`, that is `z = mu / sigma > K`
//!   ([`standardized_difference`]). A higher `K` is more risk averse.
//! - [`GittinsRule`] (3.6-3.9): a measurement is a success when the
//!   probability that the current setting is better, `PI = Phi((mu* - mu_t) /
//!   sigma)`, exceeds `T` ([`SuccessThreshold`]); the state is the Beta
//!   posterior `(alpha0 + successes, beta0 + failures)` (3.7), the discount
//!   `lambda = 1 - 1/N`, and the rule continues while the Gittins index of the
//!   state exceeds `V` (3.8, a one-armed bandit against a constant arm). `V`
//!   comes from a minimum success count `s` over the full window,
//!   `V = nu(alpha0 + s, beta0 + N - s)` (3.9, default `s = floor(N / 2)`), or
//!   is given. The index is computed exactly by calibration
//!   ([`GittinsSpec::index`], [`GittinsTable`]).
//! - Adaptive thresholds (3.4, Algorithm 2): per-step thresholds from the
//!   exploration phase's traces ([`adaptive_offset_thresholds`],
//!   [`adaptive_gittins_thresholds`]); every rule accepts a per-step threshold
//!   vector as well as a constant.
//!
//! Every rule also takes a minimum number of measurements `m` before any
//! stop (except the stop at the maximum length `N`): a parameter change takes
//! time to reach the device and the person, so the first measurements of a
//! setting say little about it.
//!
//! # Use
//!
//! Rules are built from configs in two steps (an unchecked, serde-able
//! [`RuleConfig`] -> [`RuleConfig::check`] -> [`CheckedRuleConfig`] ->
//! [`CheckedRuleConfig::build`] -> [`Rule`], one cloneable enum of the three
//! rules), then driven by [`StoppingRule::decide`] after every measurement.
//! The checked config answers every question about the rule's settings
//! ([`CheckedRuleConfig::threshold`],
//! [`CheckedRuleConfig::per_step_thresholds`], ...), so nothing converts it
//! back to the unchecked form to read one.
//!
//! Each default has one named home: [`SESSION_SUCCESS_THRESHOLD`] and
//! [`SESSION_OFFSET`] are the thresholds of a live session whose config names
//! a rule but no threshold (the experiment config, the what-if and the
//! dashboard read them); [`RULE_SUCCESS_THRESHOLD`] is the `T` of a bare
//! [`GittinsConfig`] (a rule written without one), a deliberately distinct
//! choice: `PI > 0.5`, a success when the setting is more likely better than
//! the incumbent than not.
//!
//!
//! ```
//! # use std::sync::Arc;
//! # use hilbo_core::Estimate;
//! # use hilbo_core::stopping::{GittinsCache, RuleConfig, StoppingRule};
//! let config: RuleConfig = toml::from_str(r#"
//!     rule = "gittins"
//!     max_measurements = 10
//!     success_threshold = 0.5
//! "#)?;
//! let cache = Arc::new(GittinsCache::new());
//! let mut rule = config.check()?.build(&cache)?;
//! let incumbent = Estimate::new(300.0, 25.0)?;
//! rule.start_evaluation();
//! let mut step = 0;
//! loop {
//!     step += 1;
//!     // A setting clearly costlier than the incumbent.
//!     let current = Estimate::new(340.0, 100.0 / step as f64)?;
//!     let decision = rule.decide(step, &current, &incumbent)?;
//!     if decision.is_stop() {
//!         break;
//!     }
//! }
//! assert!(step < 10);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! # References
//!
//! - C. Liu (2018), *Bayesian Optimization of a Wearable Assistive Device
//!   Using an Estimator Stopping Process*, chapter 3 and Appendix C.
//! - T. S. Ferguson (2006), *Optimal Stopping and Applications*, UCLA (the
//!   one-armed bandit as a stopping problem).
//! - J. C. Gittins and D. M. Jones (1979), *Biometrika* 66(3), 561-565.

mod adaptive;
mod config;
mod gittins;
mod measures;
mod protocol;
mod rules;

use serde::{Deserialize, Serialize};

use crate::{Estimate, EstimateError};

pub use adaptive::{ExplorationTraces, adaptive_gittins_thresholds, adaptive_offset_thresholds};
pub use config::{
    CheckedRuleConfig, FixedConfig, FixedParams, GittinsConfig, GittinsRuleParams, OffsetConfig,
    OffsetParams, RuleConfig, RuleKind, ThresholdSpec,
};
pub use gittins::{
    DEFAULT_TOLERANCE, GittinsCache, GittinsError, GittinsParams, GittinsSpec, GittinsTable,
    MAX_DEPTH, MAX_TABLE_WORK, MAX_TOLERANCE, MIN_TOLERANCE, TableEntry,
};
pub use measures::{
    SuccessThreshold, probability_of_improvement, standard_normal_cdf, standardized_difference,
};
pub use protocol::{
    BreathDecision, EvaluationProtocol, Window, decide_breath, decide_duration, decide_fixed,
};
pub use rules::{FixedWindow, GittinsRule, Rule, SigmaOffset};

/// The Gittins success threshold `T` of a live session whose config names no
/// threshold (the experiment's `[stopping] threshold`, the what-if's
/// `--threshold`).
pub const SESSION_SUCCESS_THRESHOLD: f64 = 0.35;

/// The sigma-offset `K` of a live session whose config names no threshold.
pub const SESSION_OFFSET: f64 = 0.25;

/// The success threshold `T` of a [`GittinsConfig`] that gives none: a
/// success when the setting is more likely better than the incumbent than
/// not (`PI > 0.5`). Distinct from [`SESSION_SUCCESS_THRESHOLD`] on purpose:
/// a rule config is a rule on its own, not a session.
pub const RULE_SUCCESS_THRESHOLD: f64 = 0.5;

/// A stopping rule, consulted after every measurement of an evaluation.
pub trait StoppingRule {
    /// Forget the previous evaluation and start a new one.
    fn start_evaluation(&mut self);

    /// Decide after measurement `step` (1-based: the number of measurements
    /// of this evaluation so far), given the current estimate
    /// `N(mu_t, sigma_t^2)` and the incumbent `N(mu*, sigma*^2)`.
    ///
    /// # Errors
    /// [`StoppingError::StepOutOfOrder`] when `step` is not one more than
    /// the previous step of this evaluation (1 after
    /// [`start_evaluation`](Self::start_evaluation)), and
    /// [`StoppingError::AlreadyStopped`] after a stop.
    fn decide(
        &mut self,
        step: usize,
        current: &Estimate,
        incumbent: &Estimate,
    ) -> Result<Decision, StoppingError>;

    /// The maximum length `N` of an evaluation.
    fn max_measurements(&self) -> usize;
}

impl<R: StoppingRule + ?Sized> StoppingRule for Box<R> {
    fn start_evaluation(&mut self) {
        (**self).start_evaluation();
    }
    fn decide(
        &mut self,
        step: usize,
        current: &Estimate,
        incumbent: &Estimate,
    ) -> Result<Decision, StoppingError> {
        (**self).decide(step, current, incumbent)
    }
    fn max_measurements(&self) -> usize {
        (**self).max_measurements()
    }
}

/// What a rule decided after a measurement, with the numbers it compared
/// (the dashboard and the journal show both).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// The measurement count the decision was made at (1-based).
    pub step: usize,
    /// Continue or stop.
    pub verdict: Verdict,
    /// What [`statistic`](Self::statistic) measures.
    pub kind: StatisticKind,
    /// The decision statistic: the measurement count (fixed window), the
    /// standardised difference `z` (sigma-offset; infinite only when both
    /// variances are zero; JSON has no infinity and writes `null`) or the
    /// Gittins index (Gittins).
    pub statistic: f64,
    /// The threshold the statistic was compared with at this step: `N`,
    /// `K_t` or `V_t`.
    pub threshold: f64,
    /// Whether the statistic was on the stopping side of the threshold
    /// (`z > K_t`, or index `<= V_t`), even when the minimum-measurements
    /// guard held the stop back.
    pub crossed: bool,
    /// The probability of improvement of this measurement (Gittins only).
    pub probability_of_improvement: Option<f64>,
}

impl Decision {
    /// Whether the rule said stop.
    pub fn is_stop(&self) -> bool {
        matches!(self.verdict, Verdict::Stop(_))
    }
}

/// Continue measuring the current setting, or stop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// Take another measurement.
    Continue,
    /// End the evaluation.
    Stop(StopReason),
}

/// Why an evaluation stopped: the one list of reasons shared by the rules,
/// the session engine, its replay and the simulations.
///
/// A rule's [`Verdict::Stop`] is only ever
/// [`ThresholdCrossed`](Self::ThresholdCrossed) or
/// [`MaximumLength`](Self::MaximumLength); the other reasons end an
/// evaluation from outside the rule. The serialised names (`threshold`,
/// `max_breaths`, ...) are those journals have always stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[non_exhaustive]
pub enum StopReason {
    /// The statistic crossed the threshold (and the minimum number of
    /// measurements was reached).
    #[serde(rename = "threshold")]
    ThresholdCrossed,
    /// The evaluation reached its maximum length `N`.
    #[serde(rename = "max_breaths")]
    MaximumLength,
    /// The evaluation reached its maximum duration (a session's
    /// `max_seconds`).
    #[serde(rename = "max_seconds")]
    MaximumDuration,
    /// The rule could not decide (an error); the evaluation ends as it is.
    #[serde(rename = "rule_error")]
    RuleError,
    /// The time or measurement budget ran out first.
    #[serde(rename = "budget")]
    Budget,
    /// The operator skipped the setting.
    #[serde(rename = "skipped")]
    Skipped,
    /// The operator stopped the session.
    #[serde(rename = "stopped")]
    Stopped,
    /// A validation condition was measured for its full duration.
    #[serde(rename = "duration")]
    Duration,
}

impl StopReason {
    /// The name journals, exports and reports use (`threshold`,
    /// `max_breaths`, `max_seconds`, `rule_error`, `budget`, `skipped`,
    /// `stopped`, `duration`).
    pub fn as_str(&self) -> &'static str {
        match self {
            StopReason::ThresholdCrossed => "threshold",
            StopReason::MaximumLength => "max_breaths",
            StopReason::MaximumDuration => "max_seconds",
            StopReason::RuleError => "rule_error",
            StopReason::Budget => "budget",
            StopReason::Skipped => "skipped",
            StopReason::Stopped => "stopped",
            StopReason::Duration => "duration",
        }
    }

    /// Whether the evaluation was ended from outside the measurement (the
    /// budget or the operator), so a rule that does not stop earlier would
    /// have run until the same moment.
    pub fn is_external(&self) -> bool {
        matches!(
            self,
            StopReason::Budget | StopReason::Skipped | StopReason::Stopped
        )
    }
}

impl std::fmt::Display for StopReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.pad(self.as_str())
    }
}

/// What a [`Decision`]'s statistic measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum StatisticKind {
    /// The number of measurements (fixed window).
    MeasurementCount,
    /// `z = (mu_t - mu*) / sigma` (sigma-offset, eq 3.4-3.5).
    StandardizedDifference,
    /// The Gittins index of the Beta state (eq 3.7-3.8).
    GittinsIndex,
}

/// Why a stopping rule could not be configured or consulted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum StoppingError {
    /// The maximum length is too small.
    #[error("max_measurements must be at least {min}, got {value}")]
    MaxMeasurements {
        /// The value given.
        value: usize,
        /// The smallest allowed.
        min: usize,
    },
    /// The minimum number of measurements is outside `1..=N`.
    #[error("min_measurements must be in 1..={max} (max_measurements), got {value}")]
    MinMeasurements {
        /// The value given.
        value: usize,
        /// `N`.
        max: usize,
    },
    /// A sigma-offset `K` is NaN.
    #[error("sigma-offset threshold K{} must be a number in [-inf, +inf], got {value}", step_label(*.step))]
    Offset {
        /// The step of a per-step threshold (1-based), if any.
        step: Option<usize>,
        /// The value given.
        value: f64,
    },
    /// A per-step threshold vector has the wrong length.
    #[error("per-step thresholds need one value per measurement: got {len}, expected {expected}")]
    ThresholdLength {
        /// Length given.
        len: usize,
        /// `N`.
        expected: usize,
    },
    /// The success threshold `T` is outside `[0, 1)`.
    #[error("success threshold T must be in [0, 1), got {0}")]
    SuccessThreshold(f64),
    /// A Gittins index threshold `V` is outside `[0, 1]`.
    #[error("Gittins index threshold V{} must be in [0, 1], got {value}", step_label(*.step))]
    IndexThreshold {
        /// The step of a per-step threshold (1-based), if any.
        step: Option<usize>,
        /// The value given.
        value: f64,
    },
    /// A constant `V` so high that an evaluation of nothing but successes
    /// would stop at the first allowed step.
    #[error(
        "Gittins index threshold V = {value} must be below {limit}, the index after {min_measurements} successes and no failures; otherwise an evaluation whose every measurement is a success would stop at step {min_measurements}"
    )]
    IndexThresholdTooHigh {
        /// `V`.
        value: f64,
        /// The index of `(alpha0 + m, beta0)`.
        limit: f64,
        /// `m` (at least 1).
        min_measurements: usize,
    },
    /// The minimum success count `s` is larger than `N`.
    #[error("min_successes must be in 0..={max} (max_measurements), got {value}")]
    MinSuccesses {
        /// `s`.
        value: usize,
        /// `N`.
        max: usize,
    },
    /// The minimum success count `s` gives a `V` so high that an evaluation
    /// of nothing but successes would stop at the first allowed step.
    #[error(
        "min_successes = {value} gives V = {index_threshold}, not below {limit}, the index after {min_measurements} successes and no failures (an evaluation whose every measurement is a success would stop at step {min_measurements}); min_successes must be in 0..={max}"
    )]
    MinSuccessesTooHigh {
        /// `s`.
        value: usize,
        /// The largest `s` allowed.
        max: usize,
        /// `V = nu(alpha0 + s, beta0 + N - s)`.
        index_threshold: f64,
        /// The index of `(alpha0 + m, beta0)`.
        limit: f64,
        /// `m` (at least 1).
        min_measurements: usize,
    },
    /// Both `index_threshold` and `min_successes` were given.
    #[error("give either index_threshold (V) or min_successes (s), not both")]
    ThresholdConflict,
    /// A rule name is unknown.
    #[error("unknown stopping rule `{0}`; expected one of: fixed, offset, gittins")]
    UnknownRule(String),
    /// The Gittins index could not be computed.
    #[error(transparent)]
    Gittins(#[from] GittinsError),
    /// `decide` was called with a step out of sequence.
    #[error("measurement step {got} out of order: expected step {expected}")]
    StepOutOfOrder {
        /// The step expected next.
        expected: usize,
        /// The step given.
        got: usize,
    },
    /// `decide` was called after the evaluation stopped.
    #[error(
        "the evaluation stopped at step {step}; call start_evaluation before the next measurement"
    )]
    AlreadyStopped {
        /// The step of the stop.
        step: usize,
    },
    /// No exploration traces were given.
    #[error("exploration traces are empty: need at least one exploration point")]
    EmptyTraces,
    /// An exploration trace has no measurements.
    #[error("exploration trace row {row} is empty: need at least one measurement")]
    EmptyTraceRow {
        /// Row (exploration point, 0-based).
        row: usize,
    },
    /// Exploration trace rows differ in length.
    #[error(
        "exploration traces are ragged: row {row} of the {matrix} has {len} measurements, row 0 of the means has {expected}"
    )]
    RaggedTraces {
        /// `means` or `variances`.
        matrix: &'static str,
        /// Row (exploration point, 0-based).
        row: usize,
        /// Its length.
        len: usize,
        /// The length of row 0 of the means.
        expected: usize,
    },
    /// The mean and variance matrices have different numbers of rows.
    #[error("exploration traces: {means} rows of means but {variances} rows of variances")]
    TraceRows {
        /// Rows of means.
        means: usize,
        /// Rows of variances.
        variances: usize,
    },
    /// An entry of the traces is not a valid estimate.
    #[error("exploration trace row {row}, measurement {column}: {source}")]
    TraceEntry {
        /// Row (exploration point, 0-based).
        row: usize,
        /// Measurement (1-based).
        column: usize,
        /// What is wrong with it.
        source: EstimateError,
    },
    /// A Gittins table given to a rule was computed for other settings.
    #[error(
        "the Gittins table (discount {table_discount}, horizon {table_horizon}) does not fit the rule (discount {discount}, prior and tolerance as configured, horizon {horizon})"
    )]
    WrongTable {
        /// The table's discount.
        table_discount: f64,
        /// The table's horizon.
        table_horizon: usize,
        /// The rule's discount `1 - 1/N`.
        discount: f64,
        /// `N`.
        horizon: usize,
    },
    /// The Gittins table is too short for the traces.
    #[error("the Gittins table covers {horizon} steps but the traces have {measurements}")]
    TableTooShort {
        /// The table's horizon.
        horizon: usize,
        /// Measurements per trace.
        measurements: usize,
    },
}

fn step_label(step: Option<usize>) -> String {
    step.map_or_else(String::new, |s| format!(" at step {s}"))
}
