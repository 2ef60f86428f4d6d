//! What the engine reports: who chose a setting ([`Proposer`]), alarms, the
//! decision after every accepted breath ([`DecisionRecord`]: the estimate
//! `N(mu_t, sigma_t^2)`, the rule's statistic and threshold, thesis
//! 3.4-3.9), finished evaluations ([`EvaluationRecord`]), the session
//! [`Summary`] with 95 % intervals `mu ± 1.96 sigma` ([`CostInterval`]), and
//! the dashboard's [`Snapshot`] with the rule in force ([`RuleView`]).

use serde::{Deserialize, Serialize};

use hilbo_core::Estimate;
use hilbo_core::optimizer::Incumbent;
use hilbo_core::stopping::{CheckedRuleConfig, RuleKind, StopReason};

use super::{Phase, Recommendation, ValidationReduction, ValidationResult};

/// Which proposer chose a setting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Proposer {
    /// The exploration design.
    Exploration,
    /// The fully Bayesian (MCMC) proposal.
    Mcmc,
    /// The MAP proposal.
    Map,
    /// The operator.
    Operator,
    /// A fallback (the incumbent) when no proposal could be computed.
    Fallback,
    /// The setting of an evaluation the operator marked invalid, measured
    /// again (the evaluation's `remeasure_of` names which).
    Remeasure,
    /// The CMA-ES protocol's candidate (`[optimiser] kind = "cmaes"`).
    Cmaes,
}

/// Alarm kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlarmKind {
    /// No accepted breath for longer than `silence_s`.
    CartSilent,
    /// Breaths are back after silence.
    CartBack,
    /// The device link failed.
    DeviceFault,
    /// An operator override was refused.
    OverrideRefused,
    /// A proposal could not be computed or was unusable.
    ProposalFailed,
    /// The estimator or the stopping rule failed on a breath.
    EstimatorFailed,
    /// The cart's clock jumped beyond `max_breath_gap_s` and
    /// [`REANCHOR_BREATHS`] consecutive breaths agreed on the new clock: the
    /// session clock followed it and the evaluation restarted.
    ClockJump,
    /// The safety guard refused a planned setting; zero assistance was
    /// sent and the evaluation is recorded without that setting.
    SettingRefused,
    /// The MAP proposal computed beside the loop was not ready
    /// [`PROPOSAL_LATE_S`] after it was needed (its request, or the end of
    /// the break for the one requested at the break's start); no evaluation
    /// runs until it is.
    ProposalLate,
    /// The breath source changed under the session (see
    /// [`Event::SourceChanged`](super::Event::SourceChanged)); breaths go on.
    SourceChanged,
    /// A finished evaluation's breaths look implausible as a whole (a
    /// sudden shift of the respiratory exchange ratio, a long gap between
    /// breaths; see `[quality]`): the operator may confirm it by marking the
    /// evaluation invalid. Nothing is invalidated automatically.
    ImplausibleEvaluation,
    /// An operator's invalidation was refused (no such evaluation, already
    /// invalid, no reason given); nothing changed.
    InvalidateRefused,
}

impl AlarmKind {
    /// The snake_case name.
    pub fn as_str(self) -> &'static str {
        match self {
            AlarmKind::CartSilent => "cart_silent",
            AlarmKind::CartBack => "cart_back",
            AlarmKind::DeviceFault => "device_fault",
            AlarmKind::OverrideRefused => "override_refused",
            AlarmKind::ProposalFailed => "proposal_failed",
            AlarmKind::EstimatorFailed => "estimator_failed",
            AlarmKind::ClockJump => "clock_jump",
            AlarmKind::SettingRefused => "setting_refused",
            AlarmKind::ProposalLate => "proposal_late",
            AlarmKind::SourceChanged => "source_changed",
            AlarmKind::ImplausibleEvaluation => "implausible_evaluation",
            AlarmKind::InvalidateRefused => "invalidate_refused",
        }
    }
}

/// One raised alarm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlarmRecord {
    /// Session time (s).
    pub time_s: f64,
    /// Kind.
    pub kind: AlarmKind,
    /// Message for the operator.
    pub message: String,
}

/// The decision after one accepted breath.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionRecord {
    /// Evaluation index.
    pub evaluation: usize,
    /// Breath count in the evaluation (1-based).
    pub step: usize,
    /// Session time (s).
    pub time_s: f64,
    /// Seconds since the parameter change.
    pub elapsed_s: f64,
    /// Measured power (W or W/kg).
    pub power: f64,
    /// The estimate `N(mu_t, sigma_t^2)`.
    pub estimate: Estimate,
    /// The rule's statistic (Gittins index, z, or the breath count).
    pub statistic: f64,
    /// The threshold it was compared with.
    pub threshold: f64,
    /// Whether the evaluation stops here.
    pub stop: bool,
}

/// A finished evaluation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationRecord {
    /// Index (0, 1, ...).
    pub index: usize,
    /// Phase it belonged to.
    pub phase: Phase,
    /// The setting.
    pub setting: Vec<f64>,
    /// Who chose it.
    pub proposer: Proposer,
    /// Start (s, session time of the last parameter change).
    pub start_s: f64,
    /// End (s).
    pub end_s: f64,
    /// Accepted breaths used.
    pub breaths: usize,
    /// Final estimate, if any breath was accepted.
    pub estimate: Option<Estimate>,
    /// Last statistic.
    pub statistic: Option<f64>,
    /// Why it ended (written `threshold`, `max_breaths`, `max_seconds`,
    /// `rule_error`, `skipped`, `budget`, `stopped`, `duration`).
    pub reason: StopReason,
    /// Whether it was told to the optimiser (an evaluation marked invalid
    /// afterwards keeps `true`, but its observation was taken out of the
    /// model again).
    pub told: bool,
    /// Why the operator marked it invalid (`None`: valid). An invalid
    /// evaluation is kept in the journal and the export but is no part of
    /// the model, the incumbent, the recommendation or the validation.
    /// Journals written before the field existed read as valid.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub invalid: Option<String>,
    /// The evaluation this one measures again ([`Proposer::Remeasure`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remeasure_of: Option<usize>,
}

/// A cost with a 95 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CostInterval {
    /// Mean.
    pub mean: f64,
    /// Standard deviation.
    pub sd: f64,
    /// `mean - 1.96 sd`.
    pub lower95: f64,
    /// `mean + 1.96 sd`.
    pub upper95: f64,
}

impl From<Estimate> for CostInterval {
    fn from(e: Estimate) -> Self {
        let sd = e.std_dev();
        Self {
            mean: e.mean(),
            sd,
            lower95: e.mean() - 1.96 * sd,
            upper95: e.mean() + 1.96 * sd,
        }
    }
}

/// The final summary of a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// The recommended setting ([`Summary::recommendation`]), if any
    /// evaluation was told.
    pub best_setting: Option<Vec<f64>>,
    /// Its GP posterior cost.
    pub best_cost: Option<CostInterval>,
    /// The baseline (configured, else the first exploration point).
    pub baseline_setting: Option<Vec<f64>>,
    /// The baseline's GP posterior cost.
    pub baseline_cost: Option<CostInterval>,
    /// `1 - best / baseline`, in percent.
    pub reduction_pct: Option<f64>,
    /// Unit of the costs (`W` or `W/kg`).
    pub unit: String,
    /// Session time used (s).
    pub time_used_s: f64,
    /// Optimisation time used (s).
    pub optimisation_time_s: f64,
    /// All finished evaluations.
    pub evaluations: usize,
    /// Optimisation evaluations.
    pub optimisation_evaluations: usize,
    /// Optimisation breaths used.
    pub optimisation_breaths: usize,
    /// Evaluations a fixed window of `max_breaths` would have completed with
    /// the same breaths (for the CMA-ES protocol and the fixed window, whose
    /// windows are fixed already, the evaluations themselves).
    pub fixed_window_evaluations: f64,
    /// `optimisation_evaluations - fixed_window_evaluations`.
    pub evaluations_saved: f64,
    /// Accepted breaths.
    pub breaths_accepted: usize,
    /// Rejected breaths.
    pub breaths_rejected: usize,
    /// Malformed lines.
    pub malformed: usize,
    /// Alarms raised.
    pub alarms: usize,
    /// Evaluations marked invalid by the operator (counted in
    /// `evaluations`, `optimisation_evaluations` and `optimisation_breaths`,
    /// which count time spent; no part of the model).
    #[serde(default)]
    pub invalid_evaluations: usize,
    /// Validation results in the measured order (empty without a
    /// validation phase).
    pub validation: Vec<ValidationResult>,
    /// The reductions OPT vs OFF, FIX vs OFF, OPT vs FIX of the validation
    /// results ([`validation_reductions`]).
    #[serde(default)]
    pub validation_reductions: Vec<ValidationReduction>,
    /// How the best setting was chosen ([`recommend`]): the rule, the
    /// chosen candidate, the runner-up and the reason.
    #[serde(default)]
    pub recommendation: Option<Recommendation>,
}

/// The evaluation being measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurrentEvaluation {
    /// Index.
    pub index: usize,
    /// Phase.
    pub phase: Phase,
    /// Setting (`None`: zero assistance, validation only).
    pub setting: Option<Vec<f64>>,
    /// Who chose it.
    pub proposer: Proposer,
    /// Start of the current measurement (s).
    pub start_s: f64,
    /// `(elapsed_s, power)` of the accepted breaths.
    pub powers: Vec<(f64, f64)>,
    /// Estimate after each breath.
    pub estimates: Vec<Estimate>,
    /// `(statistic, threshold)` after each breath.
    pub statistics: Vec<(f64, f64)>,
    /// Why it is held (`paused`, `cart_silent`, `device_fault`), if it is.
    pub held: Option<String>,
    /// Validation condition index, in validation.
    pub condition: Option<usize>,
    /// The evaluation this one measures again ([`Proposer::Remeasure`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub remeasure_of: Option<usize>,
    /// `(time_s, vo2, vco2)` of the breaths behind `powers`, for the
    /// plausibility check at the end (not serialised).
    #[serde(skip)]
    pub gases: Vec<(f64, f64, f64)>,
}

/// Everything the dashboard shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Snapshot {
    /// Phase.
    pub phase: Phase,
    /// Session time (s).
    pub time_s: f64,
    /// Optimisation budget (s).
    pub budget_s: f64,
    /// Optimisation budget left (s).
    pub budget_left_s: f64,
    /// The current evaluation.
    pub current: Option<CurrentEvaluation>,
    /// Finished evaluations.
    pub evaluations: Vec<EvaluationRecord>,
    /// The incumbent.
    pub incumbent: Option<Incumbent>,
    /// The next setting, if chosen.
    pub next_setting: Option<Vec<f64>>,
    /// Alarms.
    pub alarms: Vec<AlarmRecord>,
    /// Operator pause in force.
    pub paused: bool,
    /// Breaths accepted / rejected, malformed lines.
    pub breaths_accepted: usize,
    /// Rejected breaths.
    pub breaths_rejected: usize,
    /// Malformed lines.
    pub malformed: usize,
    /// The stopping rule in force.
    pub rule: RuleView,
}

/// The stopping rule in force, for display: after an adaptive exploration
/// phase (Algorithm 2) the per-step thresholds that replaced the configured
/// one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RuleView {
    /// `gittins`, `offset` or `fixed`.
    pub kind: RuleKind,
    /// The constant threshold: Gittins `T` (a measurement is a success when
    /// `PI > T`) or offset `K`; `None` for the fixed window or when only
    /// per-step thresholds apply.
    pub threshold: Option<f64>,
    /// Per-step thresholds in force (Gittins `V_i` or offset `K_i`; entry `i`
    /// applies after measurement `i + 1`), if any.
    pub per_step: Option<Vec<f64>>,
    /// Whether the config asks for adaptive thresholds.
    pub adaptive: bool,
    /// Maximum measurements `N`.
    pub max_measurements: usize,
    /// No stop on the threshold before this many measurements.
    pub min_measurements: usize,
}

impl RuleView {
    pub(super) fn new(rule: &CheckedRuleConfig, adaptive: bool) -> Self {
        Self {
            kind: rule.kind(),
            threshold: rule.threshold(),
            per_step: rule.per_step_thresholds().map(<[f64]>::to_vec),
            adaptive,
            max_measurements: rule.max_measurements(),
            min_measurements: rule.min_measurements(),
        }
    }
}
