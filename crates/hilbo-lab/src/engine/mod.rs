//! The sans-IO session engine: `handle(event) -> actions` (thesis Chapter 4,
//! Figure 4.1; `docs/architecture.md`).
//!
//! The engine reads no clock, opens no socket and draws no unseeded random
//! number: its state after `n` events is a pure function of the checked
//! experiment and those events, so replaying a journal rebuilds it exactly.
//!
//! # Phases
//!
//! `Idle -> Exploration -> Break -> Optimisation -> (Validation) -> Done`.
//!
//! - **Exploration**: every exploration point is measured for the full
//!   window (`max_breaths` breaths or `max_seconds`), and told to the
//!   optimiser. Their traces feed the estimator tuning (`tune = true`) and the
//!   adaptive thresholds (Algorithm 2).
//! - **Break**: zero assistance for `break_min`; the first proposal is made
//!   at its start.
//! - **Optimisation**: after every accepted breath the power
//!   `P = (a VO2 + b VCO2) / 60` (thesis 2.1), the UKF estimate
//!   `N(mu_t, sigma_t^2)` of the steady-state cost (eq 2.1, 2.5, time since
//!   the parameter change) and the stopping decision against the GP
//!   incumbent `N(mu*, sigma*^2)` (3.4-3.9). On a stop the optimiser is told
//!   `(x, mu_t, sigma_t^2)` (eq 1.11) and the next setting is taken at once:
//!   the fully Bayesian proposal if its [`Event::BackgroundProposal`] arrived
//!   for this evaluation, otherwise the MAP proposal on all data (1.4). The
//!   phase ends when the budget is used up; the running evaluation is then
//!   finished (and told if it has at least `min_breaths` breaths).
//! - **Validation** (optional, thesis 4.2, Table 4.2): the conditions (OPT:
//!   the incumbent; OFF: zero assistance; FIX: fixed profiles) in a seeded
//!   random order (a ChaCha8 shuffle seeded from `seed`), each for
//!   `duration_s`, never told to the optimiser. Each is reported with its
//!   final estimate and 95 % interval, and [`validation_reductions`] gives
//!   OPT vs OFF, FIX vs OFF and OPT vs FIX with delta-method intervals.
//!   Without a best setting (nothing told) OPT is skipped with an alarm.
//!
//! # Faults and operator commands
//!
//! - A breath the filter rejects (non-finite, implausible gases or RER,
//!   duplicate or backwards time) is reported and skipped; a malformed line
//!   is counted. Neither stops the session.
//! - Pause sets zero assistance and holds the evaluation; **on resume the
//!   evaluation restarts its estimate** (the setting is sent again, its
//!   breaths so far are dropped), since the person's metabolism has moved
//!   towards the unassisted cost in the meantime and eq 2.1's start value no
//!   longer holds. The same restart follows cart silence (no accepted breath
//!   for `silence_s`, seen on a `Tick`: an alarm and zero assistance until
//!   breaths return) and a device fault (an alarm and zero assistance until
//!   the device acknowledges a command again).
//! - Skip finishes the current evaluation at once (told only if it has at
//!   least `min_breaths` breaths). Stop ends the session. Override replaces
//!   the next setting, after the bounds and the safety guard accepted it
//!   (otherwise an alarm, and the proposal stands).
//!
//! Every setting in a [`Action::SetDevice`] has passed the safety guard.
//! Proposals come from the device-feasible set (the optimiser searches
//! [`CheckedExperiment::search_space`] and each proposal is projected by
//! [`CheckedExperiment::feasible`]), so the guard is not expected to refuse a
//! planned setting. If it ever does, that is an alarm
//! ([`AlarmKind::SettingRefused`]), the device gets zero assistance, and the
//! evaluation is recorded as what the device received: no setting (zero
//! assistance), never told to the optimiser.
//!
//! # Session clock
//!
//! The session clock `t_s` is the latest time of a start, tick, command,
//! device event or **accepted** breath; it moves only forward. A breath at
//! cart time `t` is judged against it before the breath filter sees it:
//!
//! - `|t| > MAX_CART_TIME_S` ([`MAX_CART_TIME_S`], 1e10 s) is rejected as
//!   `time_out_of_range`;
//! - once the session runs, `t - t_s > max_breath_gap_s` (default 60 s) is
//!   rejected as `time_jump`. A rejected breath, whatever the reason, moves
//!   no clock: not the session clock, not the filter's last time, so the
//!   breaths after one implausible timestamp are accepted as before;
//! - a genuine jump of the cart's clock (a cart restarted with a continuing
//!   clock after minutes of silence, a replayed file with a gap) shows as
//!   breaths that are all beyond the jump but agree with each other. When
//!   [`REANCHOR_BREATHS`] (5) breaths in a row are each beyond the jump,
//!   acceptable to the filter and at most `max_breath_gap_s` after the one
//!   before, the fifth re-anchors the clock: the session clock moves to it
//!   (the gap counts as session time, as a silence does), a `clock_jump`
//!   alarm is raised and the running evaluation restarts its estimate. An
//!   accepted breath on the old clock in between ends the run, so a single
//!   bad timestamp, or a few scattered ones, never moves the clock.
//!
//! A breath counts for the evaluation in progress only if it was measured
//! wholly after its setting was sent: with `t_p` the previous accepted
//! breath (the start time for the first) and `t_0` the evaluation's start,
//! only if `t > t_0` and `t_p >= t_0`. The breath that starts the session,
//! the breath during which a tick ended the break (the break ends on the
//! session clock, at the first tick at or after its end) and the breath
//! that ends a hold are journaled but not attributed.
//!
//! # References
//! - C. Liu (2018), thesis, 1.4, Chapters 2-4, Algorithm 2.

use std::sync::Arc;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use hilbo_core::Estimate;
use hilbo_core::estimate::{
    Breath, BreathFilter, BreathFilterConfig, Estimator, MetabolicUkf, Recording, TuneConfig,
    Verdict as BreathVerdict, tune,
};
use hilbo_core::optimizer::{FitUpdate, Incumbent, Optimizer, OptimizerState, Proposal};
use hilbo_core::stopping::{
    CheckedRuleConfig, ExplorationTraces, GittinsCache, Rule, RuleKind, StopReason, StoppingRule,
    Verdict,
};

use crate::config::{CheckedExperiment, Condition};
use crate::device::{DeviceCommand, ProfileParams};

mod reason_or_empty;
mod recommend;
mod serde_nan;

pub use recommend::{Candidate, Recommendation, recommend};
pub mod view;

/// The session phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Before `Start`.
    Idle,
    /// Measuring the exploration points.
    Exploration,
    /// Zero assistance between exploration and optimisation.
    Break,
    /// Continuous optimisation.
    Optimisation,
    /// Measuring the validation conditions.
    Validation,
    /// Finished.
    Done,
}

/// Consecutive breaths beyond `max_breath_gap_s` that must agree on a new
/// cart clock before the session clock follows it (see the module
/// documentation, *Session clock*).
pub const REANCHOR_BREATHS: usize = 5;

/// The largest magnitude of a cart timestamp (s) the engine takes: about
/// 317 years, far beyond a Unix-epoch clock (1.8e9 s), yet small enough
/// that a tick of 0.1 s still changes the number (`f64` spacing at 1e10 is
/// 2e-6 s).
pub const MAX_CART_TIME_S: f64 = 1.0e10;

/// The decision protocol of a new session (see [`Event::Start`]): 1 counts
/// a breath for an evaluation only if it was measured wholly after its
/// setting was sent. An engine replays a journal with the protocol it was
/// written with, so an older journal resumes and replays exactly.
pub const PROTOCOL: u32 = 1;

/// Seconds of session time after which a MAP proposal computed beside the
/// loop that has not arrived raises [`AlarmKind::ProposalLate`] (once per
/// request). A proposal takes milliseconds to a second even at hundreds of
/// evaluations, so this means the worker is stuck or the machine is
/// overloaded.
pub const PROPOSAL_LATE_S: f64 = 10.0;

/// How a breath relates to the session clock, judged before it is handled
/// ([`Engine::admission`]); handling it gives the same verdict.
#[derive(Debug, Clone, PartialEq)]
pub enum Admission {
    /// Plausible and accepted by the breath filter: the session clock moves
    /// to its time.
    Accepted,
    /// The last of [`REANCHOR_BREATHS`] consecutive, mutually consistent
    /// breaths beyond `max_breath_gap_s`: the session clock re-anchors to it
    /// (an alarm; the evaluation restarts).
    Reanchor {
        /// How far ahead of the session clock it is (s).
        jump_s: f64,
    },
    /// Rejected, with the reason journaled; the session clock stays.
    Rejected {
        /// `time_jump`, `time_out_of_range` or a breath filter reason.
        reason: String,
    },
}

impl Admission {
    /// Whether handling the breath moves the session clock.
    pub fn moves_clock(&self) -> bool {
        !matches!(self, Admission::Rejected { .. })
    }
}

/// A run of breaths beyond the allowed jump that agree with each other.
#[derive(Debug, Clone, Copy, PartialEq)]
struct JumpRun {
    last_s: f64,
    count: usize,
}

/// How the clock checks classify a breath before the filter sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
enum ClockClass {
    /// Rejected by the clock checks (reason), with the jump run to keep.
    Rejected(&'static str, Option<JumpRun>),
    /// Up to the breath filter.
    Filter,
    /// Re-anchor (the filter accepts it).
    Reanchor(f64),
}

/// An operator command (CLI or dashboard).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "command")]
pub enum OperatorCommand {
    /// Zero assistance; hold the evaluation.
    Pause,
    /// Resume after a pause (the evaluation restarts its estimate).
    Resume,
    /// Finish the current evaluation now.
    Skip,
    /// End the session.
    Stop,
    /// Use this setting for the next optimisation evaluation.
    Override {
        /// The setting, in the space's units.
        setting: Vec<f64>,
    },
}

/// What the world tells the engine.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "event")]
pub enum Event {
    /// Open the session.
    Start {
        /// Session time (s).
        time_s: f64,
        /// The engine's decision protocol the session was run with
        /// ([`PROTOCOL`] for a new session). Journals written before this
        /// field existed read as 0 and replay with the rules they were run
        /// with: every accepted breath after an evaluation's start counts
        /// for it (since protocol 1, only breaths measured wholly after the
        /// setting was sent; see *Session clock*).
        #[serde(default)]
        protocol: u32,
        /// Whether the session's MAP proposals are computed beside the
        /// loop ([`Action::RequestMapProposal`], answered by
        /// [`Event::MapProposal`]) rather than inside [`Engine::handle`].
        /// Journals written before this field existed read as `false`.
        #[serde(default)]
        map_beside: bool,
    },
    /// A breath from the cart (not yet checked). Non-finite numbers are
    /// journaled as `null`.
    Breath {
        /// Cart time (s).
        #[serde(with = "serde_nan")]
        time_s: f64,
        /// VO2 (mL/min).
        #[serde(with = "serde_nan")]
        vo2_ml_min: f64,
        /// VCO2 (mL/min).
        #[serde(with = "serde_nan")]
        vco2_ml_min: f64,
    },
    /// A line of the source that did not parse.
    Malformed {
        /// The line.
        line: String,
        /// Why.
        reason: String,
    },
    /// The clock.
    Tick {
        /// Session time (s).
        time_s: f64,
    },
    /// An operator command.
    Command {
        /// Session time (s).
        time_s: f64,
        /// The command.
        command: OperatorCommand,
    },
    /// The device link delivered a command.
    DeviceAck {
        /// Session time (s).
        time_s: f64,
    },
    /// The device link failed or refused.
    DeviceFault {
        /// Session time (s).
        time_s: f64,
        /// What went wrong.
        message: String,
    },
    /// The fully Bayesian proposal requested by
    /// [`Action::StartBackgroundProposal`].
    BackgroundProposal {
        /// The job it answers.
        job: u64,
        /// The proposal.
        proposal: Proposal,
    },
    /// The MAP proposal requested by [`Action::RequestMapProposal`],
    /// computed beside the loop.
    MapProposal {
        /// The job it answers.
        job: u64,
        /// The proposal and the fit it was made with, or why there is none.
        outcome: MapOutcome,
    },
}

/// The answer to [`Action::RequestMapProposal`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "outcome")]
pub enum MapOutcome {
    /// The proposal, and the hyperparameter fit the engine's optimiser
    /// adopts ([`Optimizer::adopt_fit`]).
    Proposed {
        /// The proposal.
        proposal: Proposal,
        /// The fit.
        fit: FitUpdate,
    },
    /// No proposal could be computed.
    Failed {
        /// Why.
        message: String,
    },
}

impl MapOutcome {
    /// Compute the MAP proposal on `state` (what a runner does for
    /// [`Action::RequestMapProposal`], on a worker thread or at once).
    pub fn compute(state: OptimizerState) -> Self {
        match hilbo_core::optimizer::propose_on_state(state) {
            Ok((proposal, fit)) => MapOutcome::Proposed { proposal, fit },
            Err(e) => MapOutcome::Failed {
                message: e.to_string(),
            },
        }
    }
}

impl Event {
    /// A short kind for the journal.
    pub fn kind(&self) -> &'static str {
        match self {
            Event::Start { .. } => "start",
            Event::Breath { .. } => "breath",
            Event::Malformed { .. } => "malformed",
            Event::Tick { .. } => "tick",
            Event::Command { .. } => "command",
            Event::DeviceAck { .. } => "device_ack",
            Event::DeviceFault { .. } => "device_fault",
            Event::BackgroundProposal { .. } => "background_proposal",
            Event::MapProposal { .. } => "map_proposal",
        }
    }

    /// The event's session time, if it carries a finite one.
    pub fn time_s(&self) -> Option<f64> {
        let t = match self {
            Event::Start { time_s, .. }
            | Event::Breath { time_s, .. }
            | Event::Tick { time_s }
            | Event::Command { time_s, .. }
            | Event::DeviceAck { time_s }
            | Event::DeviceFault { time_s, .. } => *time_s,
            _ => return None,
        };
        t.is_finite().then_some(t)
    }
}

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
    /// Whether it was told to the optimiser.
    pub told: bool,
}

/// A result of the validation phase: one condition measured for
/// `validation.duration_s` (thesis 4.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationResult {
    /// The condition.
    pub condition: Condition,
    /// `OPT`, `OFF`, `FIX` (`FIX 2`, ... when there are several fixed
    /// settings): the names of Table 4.2.
    #[serde(default)]
    pub label: String,
    /// Position in the measured (seeded random) order, 0-based.
    #[serde(default)]
    pub order: usize,
    /// The setting measured (`None`: zero assistance).
    pub setting: Option<Vec<f64>>,
    /// Start of its measurement (s, session time).
    #[serde(default)]
    pub start_s: f64,
    /// End (s).
    #[serde(default)]
    pub end_s: f64,
    /// Accepted breaths used.
    #[serde(default)]
    pub breaths: usize,
    /// [`StopReason::Duration`] when measured for the full duration;
    /// otherwise why it ended ([`StopReason::Stopped`],
    /// [`StopReason::Skipped`]). `None` only in journals that predate the
    /// field (written there as an empty string or not at all).
    #[serde(default, with = "reason_or_empty")]
    pub reason: Option<StopReason>,
    /// Its estimate (the UKF's steady-state cost at the end).
    pub estimate: Option<Estimate>,
    /// The same with a 95 % interval.
    #[serde(default)]
    pub cost: Option<CostInterval>,
}

/// A reduction of the validation table: `100 (1 - cost(condition) /
/// cost(against))` in percent, with a delta-method interval (see
/// [`validation_reductions`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationReduction {
    /// The condition (`OPT`, `FIX`, ...).
    pub condition: String,
    /// What it is compared against (`OFF`, `FIX`, ...).
    pub against: String,
    /// The reduction (%); positive: `condition` costs less.
    pub reduction_pct: f64,
    /// Its standard deviation (%, delta method).
    pub sd_pct: f64,
    /// `reduction_pct - 1.96 sd_pct`.
    pub lower95_pct: f64,
    /// `reduction_pct + 1.96 sd_pct`.
    pub upper95_pct: f64,
}

/// The reductions of Table 4.2 from the validation results: every measured
/// condition against every zero-assistance (`OFF`) condition (OPT vs OFF,
/// FIX vs OFF), then the best setting against every fixed one (OPT vs FIX).
///
/// With `a ~ N(mu_a, s_a^2)` the condition's cost and `b ~ N(mu_b, s_b^2)`
/// the reference's, taken as independent (separate breaths; the estimator
/// only borrows the previous level as its start value, eq 2.1), the
/// reduction `r = 100 (1 - a / b)` has, to first order (delta method),
///
/// ```text
/// r  ≈ 100 (1 - mu_a / mu_b)
/// sd ≈ (100 / mu_b) sqrt(s_a^2 + (mu_a / mu_b)^2 s_b^2)
/// ```
///
/// Conditions without an estimate, and references whose mean is not
/// positive, are left out.
pub fn validation_reductions(results: &[ValidationResult]) -> Vec<ValidationReduction> {
    let pair = |a: &ValidationResult, b: &ValidationResult| -> Option<ValidationReduction> {
        let (ea, eb) = (a.estimate?, b.estimate?);
        let (ma, mb) = (ea.mean(), eb.mean());
        if mb <= 0.0 {
            return None;
        }
        let q = ma / mb;
        let r = 100.0 * (1.0 - q);
        let sd = 100.0 / mb * (ea.variance() + q * q * eb.variance()).sqrt();
        Some(ValidationReduction {
            condition: a.label.clone(),
            against: b.label.clone(),
            reduction_pct: r,
            sd_pct: sd,
            lower95_pct: r - 1.96 * sd,
            upper95_pct: r + 1.96 * sd,
        })
    };
    let mut sorted: Vec<&ValidationResult> = results.iter().collect();
    sorted.sort_by_key(|v| match v.condition {
        Condition::Best => 0,
        Condition::Fixed(_) => 1,
        Condition::Zero => 2,
    });
    let mut out = Vec::new();
    for b in sorted.iter().filter(|v| v.condition == Condition::Zero) {
        for a in sorted.iter().filter(|v| v.condition != Condition::Zero) {
            out.extend(pair(a, b));
        }
    }
    for b in sorted
        .iter()
        .filter(|v| matches!(v.condition, Condition::Fixed(_)))
    {
        for a in sorted.iter().filter(|v| v.condition == Condition::Best) {
            out.extend(pair(a, b));
        }
    }
    out
}

/// The Table 4.2 names of checked validation conditions: `OPT`, `OFF`,
/// `FIX` (numbered `FIX 1`, `FIX 2`, ... when there are several; repeated
/// `OPT` or `OFF` are numbered the same way).
pub fn validation_labels(conditions: &[Condition]) -> Vec<String> {
    let base = |c: &Condition| match c {
        Condition::Best => "OPT",
        Condition::Zero => "OFF",
        Condition::Fixed(_) => "FIX",
    };
    let mut seen = std::collections::BTreeMap::<&str, usize>::new();
    let totals = conditions.iter().fold(
        std::collections::BTreeMap::<&str, usize>::new(),
        |mut m, c| {
            *m.entry(base(c)).or_default() += 1;
            m
        },
    );
    conditions
        .iter()
        .map(|c| {
            let b = base(c);
            let k = seen.entry(b).or_default();
            *k += 1;
            if totals.get(b).copied().unwrap_or(0) > 1 {
                format!("{b} {k}")
            } else {
                b.to_string()
            }
        })
        .collect()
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
    /// the same breaths.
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

/// What the engine asks the world to do.
// The summary makes `SessionFinished` large; an action lives only until the
// runner has applied it, so its size does not matter here.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "action")]
pub enum Action {
    /// Send this (guard-checked) command to the device.
    SetDevice {
        /// The command.
        command: DeviceCommand,
    },
    /// Compute a fully Bayesian proposal on this state; answer with
    /// [`Event::BackgroundProposal`] with the same job.
    StartBackgroundProposal {
        /// Job number.
        job: u64,
        /// The optimiser's state at the start of the evaluation.
        state: OptimizerState,
    },
    /// Compute the MAP proposal on this state beside the loop
    /// ([`MapOutcome::compute`]); answer with [`Event::MapProposal`] with
    /// the same job. Until it arrives no evaluation runs: the device keeps
    /// the setting of the evaluation that just ended (it passed the guard).
    RequestMapProposal {
        /// Job number.
        job: u64,
        /// The optimiser's state after the evaluation that just ended.
        state: OptimizerState,
    },
    /// The job is no longer needed.
    CancelBackgroundProposal {
        /// Job number.
        job: u64,
    },
    /// An evaluation started.
    EvaluationStarted {
        /// Index.
        index: usize,
        /// Phase.
        phase: Phase,
        /// Setting (`None`: zero assistance).
        setting: Option<Vec<f64>>,
        /// Session time (s).
        time_s: f64,
    },
    /// A breath was rejected.
    BreathRejected {
        /// Session time of the breath (may be non-finite; journaled as null).
        #[serde(with = "serde_nan")]
        time_s: f64,
        /// Why.
        reason: String,
    },
    /// The decision after an accepted breath.
    Decision(DecisionRecord),
    /// An evaluation finished.
    EvaluationFinished(EvaluationRecord),
    /// The next setting was chosen.
    ProposalMade {
        /// Who chose it.
        source: Proposer,
        /// The setting.
        setting: Vec<f64>,
        /// Observations the optimiser had then, minus those the proposal
        /// was computed on (0: all data).
        data_age: usize,
    },
    /// An alarm.
    Alarm(AlarmRecord),
    /// The phase changed.
    PhaseChanged {
        /// From.
        from: Phase,
        /// To.
        to: Phase,
        /// Session time (s).
        time_s: f64,
    },
    /// The session ended.
    SessionFinished(Summary),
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
    fn new(rule: &CheckedRuleConfig, adaptive: bool) -> Self {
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

/// Why the engine could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EngineError {
    /// The stopping rule could not be built.
    #[error("stopping rule: {0}")]
    Rule(#[from] hilbo_core::stopping::StoppingError),
    /// The estimator could not be built.
    #[error("estimator: {0}")]
    Estimator(#[from] hilbo_core::estimate::EstimatorError),
    /// The optimiser config is bad.
    #[error("optimiser: {0}")]
    Optimizer(#[from] hilbo_core::optimizer::OptimizerError),
    /// The experiment's `[model]` is bad.
    #[error("{0}")]
    Model(#[from] crate::config::ConfigError),
}

/// The session engine. `Clone` copies the whole state (the Gittins table is
/// shared), so a benchmark or a what-if can fork a session mid-evaluation.
#[derive(Clone)]
pub struct Engine {
    config: CheckedExperiment,
    cache: Arc<GittinsCache>,
    rule_config: CheckedRuleConfig,
    rule: Rule,
    ukf: MetabolicUkf,
    filter: BreathFilter,
    optimizer: Optimizer,
    phase: Phase,
    time_s: f64,
    opt_start_s: Option<f64>,
    opt_end_s: Option<f64>,
    break_end_s: f64,
    current: Option<CurrentEvaluation>,
    next_index: usize,
    exploration_next: usize,
    next: Option<(Vec<f64>, Proposer)>,
    override_setting: Option<Vec<f64>>,
    job: u64,
    pending_job: Option<u64>,
    background: Option<Proposal>,
    /// The decision protocol (set by [`Event::Start`]).
    protocol: u32,
    /// MAP proposals are computed beside the loop (set by [`Event::Start`]).
    map_beside: bool,
    /// Ignore `map_beside` (a what-if computes its own proposals).
    inline_only: bool,
    /// The MAP proposal requested and not yet answered: (job, requested at,
    /// late alarm raised).
    map_job: Option<(u64, f64, bool)>,
    evaluations: Vec<EvaluationRecord>,
    alarms: Vec<AlarmRecord>,
    previous: Option<Estimate>,
    incumbent: Option<Incumbent>,
    last_breath_s: f64,
    /// Breaths beyond `max_breath_gap_s` in a row that agree with each
    /// other.
    jump_run: Option<JumpRun>,
    /// Breaths rejected by the clock checks (not by the filter).
    clock_rejected: usize,
    paused: bool,
    silent: bool,
    device_fault: bool,
    malformed: usize,
    validation_order: Vec<usize>,
    validation_next: usize,
    validation: Vec<ValidationResult>,
    summary: Option<Summary>,
    exploration_traces: Vec<ExplorationRow>,
}

type ExplorationRow = (Vec<(f64, f64)>, Vec<Estimate>, Option<Estimate>);

fn guard_ok(config: &CheckedExperiment, x: &[f64]) -> bool {
    config.space().check(x).is_ok()
        && ProfileParams::from_slice(x)
            .ok()
            .map(|p| config.guard().check(&DeviceCommand::Assist(p)).is_ok())
            .unwrap_or(false)
}

impl Engine {
    /// Compute MAP proposals inside [`Engine::handle`] whatever
    /// [`Event::Start`] says (a what-if, whose data differ from the
    /// journaled session's, cannot use the journaled proposals).
    pub fn force_inline_proposals(&mut self) {
        self.inline_only = true;
        self.map_beside = false;
    }

    /// Whether a MAP proposal computed beside the loop is awaited.
    pub fn awaiting_proposal(&self) -> bool {
        self.map_job.is_some()
    }

    /// A fresh engine in phase `Idle`; feed it [`Event::Start`].
    ///
    /// # Errors
    /// [`EngineError`] if the rule, the estimator or the optimiser cannot be
    /// built from the checked config.
    pub fn new(config: CheckedExperiment) -> Result<Self, EngineError> {
        let cache = Arc::new(GittinsCache::new());
        let rule_config = config.rule().clone();
        let rule = rule_config.build(&cache)?;
        let ukf = MetabolicUkf::new(*config.ukf())?;
        let filter = BreathFilter::new(BreathFilterConfig::default())?;
        let params = config.optimizer_params().clone();
        let optimizer = Optimizer::new(config.search_space().clone(), params.check()?);
        Ok(Self {
            config,
            cache,
            rule_config,
            rule,
            ukf,
            filter,
            optimizer,
            phase: Phase::Idle,
            time_s: 0.0,
            opt_start_s: None,
            opt_end_s: None,
            break_end_s: 0.0,
            current: None,
            next_index: 0,
            exploration_next: 0,
            next: None,
            override_setting: None,
            job: 0,
            pending_job: None,
            background: None,
            protocol: PROTOCOL,
            map_beside: false,
            inline_only: false,
            map_job: None,
            evaluations: Vec::new(),
            alarms: Vec::new(),
            previous: None,
            incumbent: None,
            last_breath_s: 0.0,
            jump_run: None,
            clock_rejected: 0,
            paused: false,
            silent: false,
            device_fault: false,
            malformed: 0,
            validation_order: Vec::new(),
            validation_next: 0,
            validation: Vec::new(),
            summary: None,
            exploration_traces: Vec::new(),
        })
    }

    /// The checked experiment.
    pub fn config(&self) -> &CheckedExperiment {
        &self.config
    }

    /// The phase.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// The session clock (s): the latest time of a start, tick, command,
    /// device event or accepted breath.
    pub fn now_s(&self) -> f64 {
        self.time_s
    }

    /// How the breath `(time_s, vo2, vco2)` would be handled now, without
    /// handling it: whether it is accepted and moves the session clock, or
    /// re-anchors it, or is rejected (and why). A runner asks this before it
    /// inserts the ticks a breath's time implies, so that a rejected breath
    /// moves no clock.
    pub fn admission(&self, time_s: f64, vo2_ml_min: f64, vco2_ml_min: f64) -> Admission {
        let breath = Breath::new(time_s, vo2_ml_min, vco2_ml_min);
        match self.clock_class(&breath) {
            ClockClass::Rejected(reason, _) => Admission::Rejected {
                reason: reason.to_string(),
            },
            ClockClass::Reanchor(jump_s) => Admission::Reanchor { jump_s },
            ClockClass::Filter => match self.filter.clone().check(&breath) {
                BreathVerdict::Accepted { .. } => Admission::Accepted,
                BreathVerdict::Rejected(r) => Admission::Rejected {
                    reason: r.as_str().to_string(),
                },
            },
        }
    }

    /// The clock checks of a breath (see the module documentation): a
    /// timestamp beyond [`MAX_CART_TIME_S`] is out of range; once the
    /// session runs, one more than `max_breath_gap_s` ahead of the session
    /// clock is a jump, unless it is the [`REANCHOR_BREATHS`]-th of
    /// consecutive jumped breaths, each at most `max_breath_gap_s` after the
    /// one before and each acceptable to the filter.
    fn clock_class(&self, b: &Breath) -> ClockClass {
        let t = b.time_s;
        if !t.is_finite() {
            return ClockClass::Filter;
        }
        if t.abs() > MAX_CART_TIME_S {
            return ClockClass::Rejected("time_out_of_range", self.jump_run);
        }
        if self.phase == Phase::Idle {
            return ClockClass::Filter;
        }
        let gap = self.config.max_breath_gap_s();
        let jump = t - self.time_s;
        if jump <= gap {
            return ClockClass::Filter;
        }
        if !self.filter.clone().check(b).is_accepted() {
            // Implausible gases: the filter's reason, and no vote for a new
            // clock.
            return ClockClass::Filter;
        }
        let run = match self.jump_run {
            Some(r) if t > r.last_s && t - r.last_s <= gap => JumpRun {
                last_s: t,
                count: r.count + 1,
            },
            _ => JumpRun {
                last_s: t,
                count: 1,
            },
        };
        if run.count >= REANCHOR_BREATHS {
            ClockClass::Reanchor(jump)
        } else {
            ClockClass::Rejected("time_jump", Some(run))
        }
    }

    /// Whether the engine waits for a [`Event::DeviceAck`] after a fault.
    pub fn wants_device_ack(&self) -> bool {
        self.device_fault
    }

    /// The summary, once the session is done.
    pub fn summary(&self) -> Option<&Summary> {
        self.summary.as_ref()
    }

    /// The stopping rule in force (after the adaptive thresholds of
    /// Algorithm 2 once exploration is over, if configured).
    pub fn rule_config(&self) -> &CheckedRuleConfig {
        &self.rule_config
    }

    /// The estimator in force (tuned on the exploration traces once
    /// exploration is over, if `tune = true`), in its current state.
    pub fn estimator(&self) -> &MetabolicUkf {
        &self.ukf
    }

    /// The summary of the session so far (the final one once it is done):
    /// what an unfinished (crashed) journal replays to.
    /// (`&mut`: the optimiser may have to fit its model first.)
    pub fn summary_so_far(&mut self) -> Summary {
        match &self.summary {
            Some(s) => s.clone(),
            None => self.build_summary(),
        }
    }

    fn budget_s(&self) -> f64 {
        self.config.budget_s()
    }

    /// Handle one event.
    pub fn handle(&mut self, event: &Event) -> Vec<Action> {
        let mut out = Vec::new();
        if self.phase == Phase::Done {
            return out;
        }
        if let Some(t) = event.time_s() {
            if t > self.time_s && !matches!(event, Event::Breath { .. }) {
                self.time_s = t;
            }
        }
        match event {
            Event::Start {
                time_s,
                protocol,
                map_beside,
            } => {
                if self.phase == Phase::Idle {
                    self.protocol = *protocol;
                    self.map_beside = *map_beside && !self.inline_only;
                    self.time_s = *time_s;
                    self.last_breath_s = *time_s;
                    self.set_phase(Phase::Exploration, &mut out);
                    self.start_exploration_point(&mut out);
                }
            }
            Event::Breath {
                time_s,
                vo2_ml_min,
                vco2_ml_min,
            } => self.on_breath(*time_s, *vo2_ml_min, *vco2_ml_min, &mut out),
            Event::Malformed { .. } => self.malformed += 1,
            Event::Tick { .. } => self.on_tick(&mut out),
            Event::Command { command, .. } => self.on_command(command, &mut out),
            Event::DeviceAck { .. } => {
                if self.device_fault {
                    self.device_fault = false;
                    self.release_hold(&mut out);
                }
            }
            Event::DeviceFault { message, .. } => {
                self.alarm(AlarmKind::DeviceFault, message.clone(), &mut out);
                if !self.device_fault {
                    self.device_fault = true;
                    out.push(Action::SetDevice {
                        command: DeviceCommand::ZeroAssistance,
                    });
                    if let Some(c) = self.current.as_mut() {
                        c.held.get_or_insert_with(|| "device_fault".into());
                    }
                }
            }
            Event::BackgroundProposal { job, proposal } => {
                if self.pending_job == Some(*job) {
                    self.background = Some(proposal.clone());
                }
            }
            Event::MapProposal { job, outcome } => self.on_map_proposal(*job, outcome, &mut out),
        }
        if self.phase != Phase::Idle {
            self.check_budget(&mut out);
        }
        out
    }

    fn set_phase(&mut self, to: Phase, out: &mut Vec<Action>) {
        out.push(Action::PhaseChanged {
            from: self.phase,
            to,
            time_s: self.time_s,
        });
        self.phase = to;
    }

    fn alarm(&mut self, kind: AlarmKind, message: String, out: &mut Vec<Action>) {
        let a = AlarmRecord {
            time_s: self.time_s,
            kind,
            message,
        };
        self.alarms.push(a.clone());
        out.push(Action::Alarm(a));
    }

    fn begin(
        &mut self,
        phase: Phase,
        setting: Option<Vec<f64>>,
        proposer: Proposer,
        out: &mut Vec<Action>,
    ) {
        let mut setting = setting;
        let command = match &setting {
            Some(x) => match ProfileParams::from_slice(x) {
                Ok(p) if guard_ok(&self.config, x) => DeviceCommand::Assist(p),
                _ => {
                    let why = crate::engine::view::check_setting(&self.config, x)
                        .err()
                        .unwrap_or_default();
                    self.alarm(
                        AlarmKind::SettingRefused,
                        format!(
                            "the safety guard refused the planned setting {x:?} ({why}): zero assistance, the evaluation is recorded without it"
                        ),
                        out,
                    );
                    setting = None;
                    DeviceCommand::ZeroAssistance
                }
            },
            None => DeviceCommand::ZeroAssistance,
        };
        out.push(Action::SetDevice { command });
        let index = self.next_index;
        self.next_index += 1;
        out.push(Action::EvaluationStarted {
            index,
            phase,
            setting: setting.clone(),
            time_s: self.time_s,
        });
        self.reset_measurement();
        let held = if self.paused {
            Some("paused".to_string())
        } else if self.silent {
            Some("cart_silent".to_string())
        } else if self.device_fault {
            Some("device_fault".to_string())
        } else {
            None
        };
        if held.is_some() {
            // Held from the start: no assistance until released.
            out.push(Action::SetDevice {
                command: DeviceCommand::ZeroAssistance,
            });
        }
        self.current = Some(CurrentEvaluation {
            index,
            phase,
            setting,
            proposer,
            start_s: self.time_s,
            powers: Vec::new(),
            estimates: Vec::new(),
            statistics: Vec::new(),
            held,
            condition: None,
        });
    }

    fn reset_measurement(&mut self) {
        self.rule.start_evaluation();
        match self.previous {
            Some(p) => self.ukf.reset_from(p),
            None => self.ukf.reset(),
        }
    }

    fn start_exploration_point(&mut self, out: &mut Vec<Action>) {
        let i = self.exploration_next;
        let Some(x) = self.config.exploration().get(i).cloned() else {
            return self.end_exploration(out);
        };
        self.exploration_next += 1;
        out.push(Action::ProposalMade {
            source: Proposer::Exploration,
            setting: x.clone(),
            data_age: 0,
        });
        self.begin(Phase::Exploration, Some(x), Proposer::Exploration, out);
    }

    fn end_exploration(&mut self, out: &mut Vec<Action>) {
        if self.config.tune_estimator() {
            self.tune_estimator();
        }
        if self.config.adaptive() {
            self.adapt_rule(out);
        }
        self.current = None;
        self.set_phase(Phase::Break, out);
        out.push(Action::SetDevice {
            command: DeviceCommand::ZeroAssistance,
        });
        self.break_end_s = self.time_s + self.config.break_s();
        self.choose_next(out);
        if self.config.break_s() <= 0.0 {
            self.start_optimisation(out);
        }
    }

    fn exploration_rows(&self) -> Vec<ExplorationRow> {
        self.exploration_traces.clone()
    }

    fn tune_estimator(&mut self) {
        let recordings: Vec<Recording> = self
            .exploration_rows()
            .into_iter()
            .map(|(samples, _, previous)| Recording { samples, previous })
            .collect();
        if let Ok(result) = tune(self.config.ukf(), &recordings, &TuneConfig::default()) {
            if let Ok(ukf) = MetabolicUkf::new(result.config) {
                self.ukf = ukf;
            }
        }
    }

    fn adapt_rule(&mut self, out: &mut Vec<Action>) {
        let n = self.rule_config.max_measurements();
        let rows: Vec<Vec<Estimate>> = self
            .exploration_rows()
            .into_iter()
            .filter(|(_, e, _)| !e.is_empty())
            .map(|(_, mut e, _)| {
                let last = e[e.len() - 1];
                e.resize(n, last);
                e.truncate(n);
                e
            })
            .collect();
        let window = self.config.adaptive_window();
        let adapted = ExplorationTraces::from_estimates(&rows)
            .and_then(|t| self.rule_config.adapt(&t, window, &self.cache))
            .and_then(|c| c.build(&self.cache).map(|r| (c, r)));
        match adapted {
            Ok((c, r)) => {
                self.rule_config = c;
                self.rule = r;
            }
            Err(e) => self.alarm(
                AlarmKind::EstimatorFailed,
                format!("adaptive thresholds unavailable, keeping the configured rule: {e}"),
                out,
            ),
        }
    }

    fn start_optimisation(&mut self, out: &mut Vec<Action>) {
        self.opt_start_s = Some(self.time_s);
        // A proposal requested at the start of the break is late only from
        // now on.
        if let Some((_, at, _)) = self.map_job.as_mut() {
            *at = self.time_s;
        }
        self.set_phase(Phase::Optimisation, out);
        self.start_optimisation_evaluation(out);
    }

    fn start_optimisation_evaluation(&mut self, out: &mut Vec<Action>) {
        if self.map_job.is_some() && self.override_setting.is_none() {
            // Waiting for the MAP proposal: it starts the evaluation.
            return;
        }
        let (x, proposer) = match self.override_setting.take() {
            Some(x) => (x, Proposer::Operator),
            None => match self.next.take() {
                Some(n) => n,
                None => {
                    self.choose_next(out);
                    match self.next.take() {
                        Some(n) => n,
                        None => return,
                    }
                }
            },
        };
        self.incumbent = self.optimizer.incumbent().ok();
        self.begin(Phase::Optimisation, Some(x), proposer, out);
        if self.config.mcmc() {
            self.job += 1;
            self.pending_job = Some(self.job);
            self.background = None;
            out.push(Action::StartBackgroundProposal {
                job: self.job,
                state: self.optimizer.state(),
            });
        }
    }

    /// Choose the next setting: the background proposal if it arrived and is
    /// usable, else MAP, else the incumbent.
    fn choose_next(&mut self, out: &mut Vec<Action>) {
        let n_obs = self.optimizer.observations().len();
        if let Some(job) = self.pending_job.take() {
            if let Some(mut p) = self.background.take() {
                if let Some(x) = self.config.feasible(&p.x) {
                    p.x = x;
                }
                if guard_ok(&self.config, &p.x) {
                    let age = n_obs.saturating_sub(p.observations);
                    out.push(Action::ProposalMade {
                        source: Proposer::Mcmc,
                        setting: p.x.clone(),
                        data_age: age,
                    });
                    self.next = Some((p.x, Proposer::Mcmc));
                    return;
                }
                self.alarm(
                    AlarmKind::ProposalFailed,
                    "the background proposal is outside the safe bounds; using MAP".into(),
                    out,
                );
            } else {
                out.push(Action::CancelBackgroundProposal { job });
            }
        }
        if self.map_beside {
            if self.map_job.is_none() {
                self.job += 1;
                self.map_job = Some((self.job, self.time_s, false));
                out.push(Action::RequestMapProposal {
                    job: self.job,
                    state: self.optimizer.state(),
                });
            }
            return;
        }
        let asked = self.optimizer.ask().map_err(|e| e.to_string());
        self.take_map_proposal(asked, out);
    }

    /// The MAP proposal computed beside the loop: adopt its fit, take it
    /// (as [`Self::choose_next`] takes an inline one) and start the
    /// evaluation that waited for it.
    fn on_map_proposal(&mut self, job: u64, outcome: &MapOutcome, out: &mut Vec<Action>) {
        if self.map_job.is_none_or(|(j, _, _)| j != job) {
            return;
        }
        self.map_job = None;
        let asked = match outcome {
            MapOutcome::Proposed { proposal, fit } => match self.optimizer.adopt_fit(fit.clone()) {
                Ok(()) => Ok(proposal.clone()),
                Err(e) => Err(e.to_string()),
            },
            MapOutcome::Failed { message } => Err(message.clone()),
        };
        if self.phase != Phase::Optimisation || self.current.is_some() {
            // An operator override started an evaluation meanwhile: the
            // proposal is kept for the next stop.
            if let Ok(p) = asked {
                self.take_map_proposal(Ok(p), out);
            }
            return;
        }
        self.take_map_proposal(asked, out);
        self.start_optimisation_evaluation(out);
    }

    /// Take a MAP proposal (or its failure) as the next setting: projected
    /// onto the device-feasible set and guard-checked, else the incumbent.
    fn take_map_proposal(&mut self, asked: Result<Proposal, String>, out: &mut Vec<Action>) {
        let asked = asked.map(|mut p| {
            if let Some(x) = self.config.feasible(&p.x) {
                p.x = x;
            }
            p
        });
        match asked {
            Ok(p) if guard_ok(&self.config, &p.x) => {
                out.push(Action::ProposalMade {
                    source: Proposer::Map,
                    setting: p.x.clone(),
                    data_age: 0,
                });
                self.next = Some((p.x, Proposer::Map));
            }
            other => {
                let why = match other {
                    Err(e) => e,
                    Ok(_) => "the MAP proposal is outside the safe bounds".into(),
                };
                let fallback = self
                    .optimizer
                    .incumbent()
                    .map(|i| i.x)
                    .ok()
                    .filter(|x| guard_ok(&self.config, x))
                    .or_else(|| self.config.exploration().first().cloned());
                self.alarm(
                    AlarmKind::ProposalFailed,
                    format!("no proposal ({why}); measuring the incumbent again"),
                    out,
                );
                if let Some(x) = fallback {
                    out.push(Action::ProposalMade {
                        source: Proposer::Fallback,
                        setting: x.clone(),
                        data_age: 0,
                    });
                    self.next = Some((x, Proposer::Fallback));
                }
            }
        }
    }

    fn on_breath(&mut self, time_s: f64, vo2: f64, vco2: f64, out: &mut Vec<Action>) {
        let breath = Breath::new(time_s, vo2, vco2);
        let class = self.clock_class(&breath);
        if let ClockClass::Rejected(reason, run) = class {
            self.jump_run = run;
            self.clock_rejected += 1;
            out.push(Action::BreathRejected {
                time_s,
                reason: reason.to_string(),
            });
            return;
        }
        match self.filter.check(&breath) {
            BreathVerdict::Rejected(reason) => {
                out.push(Action::BreathRejected {
                    time_s,
                    reason: reason.as_str().to_string(),
                });
                return;
            }
            BreathVerdict::Accepted { .. } => {}
        }
        self.jump_run = None;
        // The breath covers the interval since the previous accepted one.
        let previous_s = self.last_breath_s;
        let clock_before = self.time_s;
        if time_s > self.time_s {
            self.time_s = time_s;
        }
        self.last_breath_s = time_s;
        if let ClockClass::Reanchor(jump) = class {
            self.silent = false;
            self.alarm(
                AlarmKind::ClockJump,
                format!(
                    "the cart's clock jumped {jump:.1} s ahead (from {clock_before:.1} s to \
                     {time_s:.1} s) and {REANCHOR_BREATHS} consecutive breaths agree: the \
                     session clock follows it, the evaluation restarts"
                ),
                out,
            );
            if let Some(c) = self.current.as_mut() {
                c.held.get_or_insert_with(|| "clock_jump".into());
            }
            self.release_hold(out);
        } else if self.silent {
            self.silent = false;
            self.alarm(AlarmKind::CartBack, "breaths are back".into(), out);
            self.release_hold(out);
        }
        let measuring = matches!(
            self.phase,
            Phase::Exploration | Phase::Optimisation | Phase::Validation
        );
        let Some(cur) = self.current.as_ref() else {
            return;
        };
        if !measuring || cur.held.is_some() {
            return;
        }
        // Only a breath measured wholly after the setting was sent counts
        // for it: not the breath that started the session, nor the one
        // during which a tick ended the break or a hold.
        if self.protocol >= 1 && !(time_s > cur.start_s && previous_s >= cur.start_s) {
            return;
        }
        let power = self.config.energy().power(vo2, vco2);
        let elapsed = (time_s - cur.start_s).max(0.0);
        let estimate = match self.ukf.update(elapsed, power) {
            Ok(e) => e,
            Err(e) => {
                self.alarm(
                    AlarmKind::EstimatorFailed,
                    format!("breath at {time_s} s skipped by the estimator: {e}"),
                    out,
                );
                return;
            }
        };
        let step = cur.estimates.len() + 1;
        let index = cur.index;
        let phase = self.phase;
        let max_s = self.config.max_seconds();
        let (statistic, threshold, stop) = match phase {
            Phase::Optimisation => {
                let incumbent = self.incumbent.as_ref().map(|i| i.estimate);
                match incumbent {
                    Some(inc) => match self.rule.decide(step, &estimate, &inc) {
                        Ok(d) => {
                            let reason = match d.verdict {
                                Verdict::Continue => None,
                                Verdict::Stop(r) => Some(r),
                            };
                            (d.statistic, d.threshold, reason)
                        }
                        Err(e) => {
                            self.alarm(AlarmKind::EstimatorFailed, e.to_string(), out);
                            (f64::NAN, f64::NAN, Some(StopReason::RuleError))
                        }
                    },
                    None => {
                        let n = self.rule.max_measurements();
                        (
                            step as f64,
                            n as f64,
                            (step >= n).then_some(StopReason::MaximumLength),
                        )
                    }
                }
            }
            Phase::Validation => {
                let d = self.config.validation_duration_s();
                (elapsed, d, (elapsed >= d).then_some(StopReason::Duration))
            }
            _ => {
                let n = self.config.max_breaths();
                (
                    step as f64,
                    n as f64,
                    (step >= n).then_some(StopReason::MaximumLength),
                )
            }
        };
        let stop = stop.or_else(|| {
            (phase != Phase::Validation && elapsed >= max_s).then_some(StopReason::MaximumDuration)
        });
        if let Some(c) = self.current.as_mut() {
            c.powers.push((elapsed, power));
            c.estimates.push(estimate);
            c.statistics.push((statistic, threshold));
        }
        out.push(Action::Decision(DecisionRecord {
            evaluation: index,
            step,
            time_s,
            elapsed_s: elapsed,
            power,
            estimate,
            statistic: if statistic.is_finite() {
                statistic
            } else {
                0.0
            },
            threshold: if threshold.is_finite() {
                threshold
            } else {
                0.0
            },
            stop: stop.is_some(),
        }));
        if let Some(reason) = stop {
            self.finish_current(reason, out);
            self.advance(out);
        }
    }

    /// Finish the current evaluation; tell the optimiser when it has enough
    /// breaths.
    fn finish_current(&mut self, reason: StopReason, out: &mut Vec<Action>) {
        let Some(cur) = self.current.take() else {
            return;
        };
        let estimate = cur.estimates.last().copied();
        let min = self.config.min_breaths();
        let mut told = false;
        if let (Some(e), Some(x)) = (estimate, cur.setting.as_ref()) {
            if cur.phase != Phase::Validation && cur.estimates.len() >= min {
                match self.optimizer.tell(x, e.mean(), e.variance()) {
                    Ok(()) => told = true,
                    Err(err) => self.alarm(AlarmKind::EstimatorFailed, err.to_string(), out),
                }
            }
            self.previous = Some(e);
        }
        if cur.phase == Phase::Exploration {
            self.exploration_traces
                .push((cur.powers.clone(), cur.estimates.clone(), None));
        }
        if cur.phase == Phase::Validation {
            if let Some(ci) = cur.condition {
                if let Some(c) = self.config.validation().get(ci) {
                    let label = validation_labels(self.config.validation()).swap_remove(ci);
                    self.validation.push(ValidationResult {
                        condition: c.clone(),
                        label,
                        order: self.validation.len(),
                        setting: cur.setting.clone(),
                        start_s: cur.start_s,
                        end_s: self.time_s,
                        breaths: cur.estimates.len(),
                        reason: Some(reason),
                        estimate,
                        cost: estimate.map(CostInterval::from),
                    });
                }
            }
        }
        let record = EvaluationRecord {
            index: cur.index,
            phase: cur.phase,
            setting: cur.setting.clone().unwrap_or_default(),
            proposer: cur.proposer,
            start_s: cur.start_s,
            end_s: self.time_s,
            breaths: cur.estimates.len(),
            estimate,
            statistic: cur.statistics.last().map(|s| s.0).filter(|s| s.is_finite()),
            reason,
            told,
        };
        self.evaluations.push(record.clone());
        out.push(Action::EvaluationFinished(record));
    }

    /// After an evaluation finished by its rule: start the next one.
    fn advance(&mut self, out: &mut Vec<Action>) {
        match self.phase {
            Phase::Exploration => self.start_exploration_point(out),
            Phase::Optimisation => {
                if self.budget_over() {
                    self.end_optimisation(out);
                } else {
                    self.choose_next(out);
                    self.start_optimisation_evaluation(out);
                }
            }
            Phase::Validation => self.start_validation_condition(out),
            _ => {}
        }
    }

    fn budget_over(&self) -> bool {
        self.opt_start_s
            .is_some_and(|s| self.time_s - s >= self.budget_s())
    }

    fn check_budget(&mut self, out: &mut Vec<Action>) {
        if self.phase == Phase::Optimisation && self.budget_over() {
            if self.current.is_some() {
                self.finish_current(StopReason::Budget, out);
            }
            self.end_optimisation(out);
        }
    }

    fn end_optimisation(&mut self, out: &mut Vec<Action>) {
        self.opt_end_s = Some(self.time_s);
        if let Some(job) = self.pending_job.take() {
            out.push(Action::CancelBackgroundProposal { job });
        }
        if let Some((job, _, _)) = self.map_job.take() {
            out.push(Action::CancelBackgroundProposal { job });
        }
        self.next = None;
        if self.config.validation().is_empty() {
            return self.finish_session(out);
        }
        let mut order: Vec<usize> = (0..self.config.validation().len()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed() ^ 0x5641_4c49);
        order.shuffle(&mut rng);
        self.validation_order = order;
        self.validation_next = 0;
        self.set_phase(Phase::Validation, out);
        self.start_validation_condition(out);
    }

    fn start_validation_condition(&mut self, out: &mut Vec<Action>) {
        let Some(&ci) = self.validation_order.get(self.validation_next) else {
            return self.finish_session(out);
        };
        self.validation_next += 1;
        let setting = match &self.config.validation()[ci] {
            Condition::Best => match self.recommendation() {
                Some(r) if guard_ok(&self.config, &r.chosen.setting) => Some(r.chosen.setting),
                _ => {
                    self.alarm(
                        AlarmKind::ProposalFailed,
                        "no best setting to validate (nothing was told to the optimiser): OPT skipped"
                            .into(),
                        out,
                    );
                    return self.start_validation_condition(out);
                }
            },
            Condition::Zero => None,
            Condition::Fixed(x) => Some(x.clone()),
        };
        self.begin(Phase::Validation, setting, Proposer::Operator, out);
        if let Some(c) = self.current.as_mut() {
            c.condition = Some(ci);
        }
    }

    fn finish_session(&mut self, out: &mut Vec<Action>) {
        if self.current.is_some() {
            self.finish_current(StopReason::Stopped, out);
        }
        if let Some(job) = self.pending_job.take() {
            out.push(Action::CancelBackgroundProposal { job });
        }
        if let Some((job, _, _)) = self.map_job.take() {
            out.push(Action::CancelBackgroundProposal { job });
        }
        out.push(Action::SetDevice {
            command: DeviceCommand::ZeroAssistance,
        });
        self.set_phase(Phase::Done, out);
        let summary = self.build_summary();
        self.summary = Some(summary.clone());
        out.push(Action::SessionFinished(summary));
    }

    /// The final recommendation under the configured rule.
    fn recommendation(&mut self) -> Option<Recommendation> {
        recommend(
            &mut self.optimizer,
            &self.evaluations,
            self.config.recommendation(),
            self.config.energy().unit(),
        )
    }

    fn build_summary(&mut self) -> Summary {
        let recommendation = self.recommendation();
        let baseline_setting = self
            .config
            .baseline()
            .map(<[f64]>::to_vec)
            .or_else(|| self.config.exploration().first().cloned());
        let baseline_cost = baseline_setting
            .as_ref()
            .and_then(|x| self.optimizer.predict(x).ok());
        let best_cost = recommendation.as_ref().map(|r| r.chosen.posterior);
        let reduction_pct = match (best_cost, baseline_cost) {
            (Some(b), Some(a)) if a.mean() > 0.0 => Some(100.0 * (1.0 - b.mean / a.mean())),
            _ => None,
        };
        let opt: Vec<&EvaluationRecord> = self
            .evaluations
            .iter()
            .filter(|e| e.phase == Phase::Optimisation)
            .collect();
        let optimisation_breaths: usize = opt.iter().map(|e| e.breaths).sum();
        let fixed = optimisation_breaths as f64 / self.config.max_breaths() as f64;
        let report = self.filter.report();
        Summary {
            best_setting: recommendation.as_ref().map(|r| r.chosen.setting.clone()),
            best_cost,
            baseline_setting,
            baseline_cost: baseline_cost.map(CostInterval::from),
            reduction_pct,
            unit: self.config.energy().unit().to_string(),
            time_used_s: self.time_s,
            optimisation_time_s: self
                .opt_start_s
                .map(|s| self.opt_end_s.unwrap_or(self.time_s) - s)
                .unwrap_or(0.0),
            evaluations: self.evaluations.len(),
            optimisation_evaluations: opt.len(),
            optimisation_breaths,
            fixed_window_evaluations: fixed,
            evaluations_saved: opt.len() as f64 - fixed,
            breaths_accepted: report.accepted,
            breaths_rejected: report.rejected_total() + self.clock_rejected,
            malformed: self.malformed,
            alarms: self.alarms.len(),
            validation: self.validation.clone(),
            validation_reductions: validation_reductions(&self.validation),
            recommendation,
        }
    }

    fn on_tick(&mut self, out: &mut Vec<Action>) {
        if self.phase == Phase::Break && self.time_s >= self.break_end_s {
            self.start_optimisation(out);
            return;
        }
        if let Some((job, at, false)) = self.map_job {
            // During the break the proposal is not needed yet.
            if self.phase != Phase::Break && self.time_s - at >= PROPOSAL_LATE_S {
                self.map_job = Some((job, at, true));
                self.alarm(
                    AlarmKind::ProposalLate,
                    format!(
                        "the MAP proposal is not ready {:.0} s after the evaluation ended; the device keeps the last setting and no breath is attributed until it arrives",
                        self.time_s - at
                    ),
                    out,
                );
            }
        }
        let measuring = matches!(
            self.phase,
            Phase::Exploration | Phase::Optimisation | Phase::Validation
        );
        let silence = self.config.silence_s();
        let since = self
            .current
            .as_ref()
            .map(|c| c.start_s.max(self.last_breath_s))
            .unwrap_or(self.last_breath_s);
        if measuring && !self.silent && !self.paused && self.time_s - since > silence {
            self.silent = true;
            self.alarm(
                AlarmKind::CartSilent,
                format!(
                    "no breath for {:.0} s (limit {silence} s): zero assistance, evaluation held",
                    self.time_s - since
                ),
                out,
            );
            out.push(Action::SetDevice {
                command: DeviceCommand::ZeroAssistance,
            });
            if let Some(c) = self.current.as_mut() {
                c.held.get_or_insert_with(|| "cart_silent".into());
            }
        }
        if self.phase == Phase::Validation {
            // A validation condition also ends on time without breaths.
            let d = self.config.validation_duration_s();
            if self
                .current
                .as_ref()
                .is_some_and(|c| c.held.is_none() && self.time_s - c.start_s >= d + silence)
            {
                self.finish_current(StopReason::Duration, out);
                self.start_validation_condition(out);
            }
        }
    }

    /// A hold (pause, silence, device fault) ended: release the evaluation
    /// and restart its estimate once no other hold remains.
    fn release_hold(&mut self, out: &mut Vec<Action>) {
        let other = self.paused || self.silent || self.device_fault;
        let Some(c) = self.current.as_mut() else {
            return;
        };
        if c.held.is_none() {
            return;
        }
        if other {
            c.held = Some(
                if self.paused {
                    "paused"
                } else if self.silent {
                    "cart_silent"
                } else {
                    "device_fault"
                }
                .into(),
            );
            return;
        }
        c.held = None;
        c.start_s = self.time_s;
        c.powers.clear();
        c.estimates.clear();
        c.statistics.clear();
        let command = match c
            .setting
            .as_ref()
            .and_then(|x| ProfileParams::from_slice(x).ok())
        {
            Some(p) => DeviceCommand::Assist(p),
            None => DeviceCommand::ZeroAssistance,
        };
        out.push(Action::SetDevice { command });
        self.reset_measurement();
    }

    fn on_command(&mut self, command: &OperatorCommand, out: &mut Vec<Action>) {
        match command {
            OperatorCommand::Pause => {
                if !self.paused {
                    self.paused = true;
                    out.push(Action::SetDevice {
                        command: DeviceCommand::ZeroAssistance,
                    });
                    if let Some(c) = self.current.as_mut() {
                        c.held = Some("paused".into());
                    }
                }
            }
            OperatorCommand::Resume => {
                if self.paused {
                    self.paused = false;
                    self.release_hold(out);
                }
            }
            OperatorCommand::Skip => {
                if self.current.is_some() {
                    self.finish_current(StopReason::Skipped, out);
                    self.advance(out);
                }
            }
            OperatorCommand::Stop => self.finish_session(out),
            OperatorCommand::Override { setting } => {
                if guard_ok(&self.config, setting) {
                    self.override_setting = Some(setting.clone());
                    out.push(Action::ProposalMade {
                        source: Proposer::Operator,
                        setting: setting.clone(),
                        data_age: 0,
                    });
                } else {
                    let why = self
                        .config
                        .space()
                        .check(setting)
                        .err()
                        .map(|e| e.to_string())
                        .or_else(|| {
                            ProfileParams::from_slice(setting)
                                .err()
                                .map(|e| e.to_string())
                        })
                        .or_else(|| {
                            ProfileParams::from_slice(setting).ok().and_then(|p| {
                                self.config
                                    .guard()
                                    .check(&DeviceCommand::Assist(p))
                                    .err()
                                    .map(|e| e.to_string())
                            })
                        })
                        .unwrap_or_default();
                    self.alarm(
                        AlarmKind::OverrideRefused,
                        format!("override {setting:?} refused: {why}"),
                        out,
                    );
                }
            }
        }
    }

    /// Everything the dashboard shows.
    pub fn snapshot(&self) -> Snapshot {
        let budget_s = self.budget_s();
        let used = self.opt_start_s.map(|s| self.time_s - s).unwrap_or(0.0);
        let report = self.filter.report();
        Snapshot {
            phase: self.phase,
            time_s: self.time_s,
            budget_s,
            budget_left_s: (budget_s - used).max(0.0),
            current: self.current.clone(),
            evaluations: self.evaluations.clone(),
            incumbent: self.incumbent.clone(),
            next_setting: self
                .override_setting
                .clone()
                .or_else(|| self.next.as_ref().map(|n| n.0.clone())),
            alarms: self.alarms.clone(),
            paused: self.paused,
            breaths_accepted: report.accepted,
            breaths_rejected: report.rejected_total() + self.clock_rejected,
            malformed: self.malformed,
            rule: RuleView::new(&self.rule_config, self.config.adaptive()),
        }
    }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod rule_view_tests {
    use super::*;
    use crate::config::ExperimentConfig;

    #[test]
    fn the_snapshot_describes_the_rule_as_data() {
        let engine = Engine::new(ExperimentConfig::default().check().unwrap()).unwrap();
        let rule = engine.snapshot().rule;
        assert_eq!(rule.kind, RuleKind::Gittins);
        assert_eq!(rule.threshold, Some(0.35));
        assert_eq!(rule.per_step, None);
        assert!(!rule.adaptive);
        assert_eq!(rule.max_measurements, 45);
        let v = serde_json::to_value(&rule).unwrap();
        assert_eq!(v["kind"], "gittins");
        assert_eq!(serde_json::from_value::<RuleView>(v).unwrap(), rule);
    }
}
