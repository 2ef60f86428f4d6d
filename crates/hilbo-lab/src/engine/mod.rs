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
//!   window (`exploration_breaths` breaths, default `max_breaths`, or
//!   `max_seconds`), and told to the optimiser. Their traces feed the estimator tuning (`tune = true`) and the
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
//! # Invalid evaluations
//!
//! [`OperatorCommand::Invalidate`] marks an evaluation whose measurement
//! went wrong invalid, with the operator's reason (required, at most
//! [`MAX_INVALID_REASON_CHARS`] characters; a bad or impossible one is
//! refused with [`AlarmKind::InvalidateRefused`] and changes nothing):
//!
//! - the current one ends at once, as a skip, and is never told; its final
//!   estimate is not the next evaluation's start value;
//! - a finished one is marked afterwards ([`Action::EvaluationInvalidated`]):
//!   if it was told, its observation is taken out of the optimiser and the
//!   hyperparameters are refitted on the rest when next needed; the pending
//!   proposals (MCMC and MAP) made on the old data are cancelled and the
//!   next setting chosen again; the running optimisation evaluation is
//!   compared with the incumbent of the new model from its next breath.
//!   An exploration evaluation marked invalid while exploring is left out
//!   of the estimator tuning and the adaptive thresholds (after exploration
//!   they stay as they were); a validation one is left out of the results
//!   and the reductions.
//!
//! An invalid evaluation stays in the journal, the summary's count
//! ([`Summary::invalid_evaluations`]) and the export, with its reason; it is
//! no part of the model, the incumbent, the stopping rule's best so far,
//! the recommendation or the OPT validation condition. Its setting is
//! measured again at the next opportunity, before any override or proposal:
//! the next exploration or optimisation evaluation, or (a validation
//! condition) the next condition, as a normal evaluation chosen by
//! [`Proposer::Remeasure`] with `remeasure_of` naming the invalid one. Each
//! setting is re-measured at most `[quality] remeasure_invalid` times
//! (default 1; 0: never); a re-measure that is marked invalid in turn counts
//! against the same setting. Re-measures still queued when optimisation
//! ends are dropped. Without a re-measure (the limit reached, or 0) the
//! proposer may still choose the same setting as an ordinary proposal: for
//! an evaluation invalidated while it ran the model's data did not change,
//! so the next MAP proposal is usually that setting. The command is journaled as an event like every
//! other, so a replay and `--resume` reach the same state.
//!
//! Since protocol 2 each evaluation's breaths are checked as a whole when
//! it ends ([`quality`]): an implausible one raises
//! [`AlarmKind::ImplausibleEvaluation`] naming it and why, for the
//! operator to confirm; nothing is invalidated automatically. Since
//! protocol 3 a config without `[recommendation] rule` recommends with
//! `well-measured` ([`recommend`]); older journals keep `lowest-mean`.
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
//! # Layout
//!
//! One state machine, one file per concern: this file holds the [`Engine`]
//! and its event dispatch ([`Engine::handle`]); `events` what goes in and
//! out ([`Event`], [`Action`]); `records` what it reports
//! ([`DecisionRecord`], [`EvaluationRecord`], [`Summary`], [`Snapshot`]);
//! `clock` the session clock ([`Admission`]); `measure` one breath through
//! measure, decide and tell; `proposals` the next setting; `phases` the
//! phase transitions and the summary; `operator` ticks and commands;
//! `invalid` invalid evaluations and their re-measure; `quality` the
//! plausibility check;
//! `validation` the validation phase; `recommend` the final recommendation.
//!
//! # References
//! - C. Liu (2018), thesis, 1.4, Chapters 2-4, Algorithm 2.

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use hilbo_core::Estimate;
use hilbo_core::estimate::{BreathFilter, BreathFilterConfig, MetabolicUkf};
use hilbo_core::optimizer::{Incumbent, Optimizer, OptimizerParams, Proposal};
use hilbo_core::stopping::{CheckedRuleConfig, EvaluationProtocol, GittinsCache};

use crate::config::CheckedExperiment;
use crate::device::{DeviceCommand, ProfileParams};

mod clock;
mod cmaes;
mod events;
mod invalid;
mod measure;
mod operator;
mod phases;
mod proposals;
pub mod quality;
mod reason_or_empty;
mod recommend;
mod records;
mod serde_nan;
mod validation;
pub mod view;

pub use clock::{Admission, MAX_CART_TIME_S, REANCHOR_BREATHS};
use clock::{ClockClass, JumpRun};
pub use events::{
    Action, Event, MAX_INVALID_REASON_CHARS, MapOutcome, OperatorCommand, check_invalid_reason,
};
pub use recommend::{Candidate, Recommendation, recommend};
pub use records::{
    AlarmKind, AlarmRecord, CostInterval, CurrentEvaluation, DecisionRecord, EvaluationRecord,
    Proposer, RuleView, Snapshot, Summary,
};
pub use validation::{
    ValidationReduction, ValidationResult, validation_labels, validation_reductions,
};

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

/// The decision protocol of a new session (see [`Event::Start`]): 1 counts
/// a breath for an evaluation only if it was measured wholly after its
/// setting was sent. An engine replays a journal with the protocol it was
/// written with, so an older journal resumes and replays exactly.
/// 2 adds the plausibility check at the end of every evaluation
/// ([`AlarmKind::ImplausibleEvaluation`]); an older journal replays without
/// it, so its alarms stay those it was run with.
/// 3 recommends with `well-measured` when the config names no
/// `[recommendation] rule` ([`crate::config::RecommendationSpec::rule_for`]);
/// an older journal recommends (and validates) with `lowest-mean`, as it
/// was run.
/// 4 gives the GP the bowl mean function when the config's `[model]` names
/// none ([`crate::config::default_mean`]); an older journal proposes with a
/// constant mean, as it was run.
/// 5 proposes with the lower confidence bound (`beta = 2`) when the config's
/// `[model]` names no acquisition ([`crate::config::default_acquisition`]);
/// an older journal proposes with log-EI, as it was run.
pub const PROTOCOL: u32 = 5;

/// Seconds of session time after which a MAP proposal computed beside the
/// loop that has not arrived raises [`AlarmKind::ProposalLate`] (once per
/// request). A proposal takes milliseconds to a second even at hundreds of
/// evaluations, so this means the worker is stuck or the machine is
/// overloaded.
pub const PROPOSAL_LATE_S: f64 = 10.0;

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
    /// The rule in force and the evaluation under way (the decide step).
    evaluation: EvaluationProtocol,
    ukf: MetabolicUkf,
    filter: BreathFilter,
    optimizer: Optimizer,
    phase: Phase,
    time_s: f64,
    opt_start_s: Option<f64>,
    opt_end_s: Option<f64>,
    break_end_s: f64,
    /// Session time of [`Event::Start`].
    started_s: f64,
    /// How long exploration took (s of session time; 0 for CMA-ES, which
    /// has none), once it has ended.
    explored_s: Option<f64>,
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
    /// The model's prediction of the current optimisation evaluation's
    /// setting, with `stopping.with_model` (updated with the incumbent).
    model_at_setting: Option<Estimate>,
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
    /// The evaluation index of each exploration trace.
    exploration_evals: Vec<usize>,
    /// Settings of invalid evaluations to measure next: (setting, the
    /// invalid evaluation).
    remeasure: std::collections::VecDeque<(Vec<f64>, usize)>,
    /// How many times each setting was queued for a re-measure.
    remeasured: Vec<(Vec<f64>, usize)>,
    /// (evaluation index, condition index) of each validation result.
    validation_evals: Vec<(usize, usize)>,
    /// For each entry of `validation_order`, the invalid evaluation it
    /// measures again, if it is a re-measure.
    validation_of: Vec<Option<usize>>,
    /// The CMA-ES protocol's state (`[optimiser] kind = "cmaes"`).
    cmaes: Option<cmaes::CmaesRun>,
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
        let evaluation = EvaluationProtocol::new(config.rule().clone(), &cache)?;
        let ukf = MetabolicUkf::new(*config.ukf())?;
        let filter = BreathFilter::new(BreathFilterConfig::default())?;
        let params = config.optimizer_params().clone();
        let mut optimizer = Optimizer::new(config.search_space().clone(), params.check()?);
        optimizer.set_prior(config.prior().cloned())?;
        let cmaes = config
            .cmaes()
            .map(cmaes::CmaesRun::new)
            .transpose()
            .map_err(|e| {
                EngineError::Model(crate::config::ConfigError::Field {
                    field: "optimiser".into(),
                    value: "cmaes".into(),
                    allowed: e.to_string(),
                })
            })?;
        Ok(Self {
            config,
            cache,
            evaluation,
            ukf,
            filter,
            optimizer,
            phase: Phase::Idle,
            time_s: 0.0,
            opt_start_s: None,
            opt_end_s: None,
            break_end_s: 0.0,
            started_s: 0.0,
            explored_s: None,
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
            model_at_setting: None,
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
            exploration_evals: Vec::new(),
            remeasure: std::collections::VecDeque::new(),
            remeasured: Vec::new(),
            validation_evals: Vec::new(),
            validation_of: Vec::new(),
            cmaes,
        })
    }

    /// The model's prediction of the current optimisation evaluation's
    /// setting that its stopping rule decides with (`stopping.with_model`).
    pub(crate) fn model_at_setting(&self) -> Option<Estimate> {
        self.model_at_setting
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

    /// Whether the engine waits for a [`Event::DeviceAck`] after a fault.
    pub fn wants_device_ack(&self) -> bool {
        self.device_fault
    }

    /// CMA-ES generations told so far (`None` unless `[optimiser] kind =
    /// "cmaes"`).
    pub fn cmaes_generations(&self) -> Option<usize> {
        self.cmaes.as_ref().map(|c| c.generation())
    }

    /// The summary, once the session is done.
    pub fn summary(&self) -> Option<&Summary> {
        self.summary.as_ref()
    }

    /// The stopping rule in force (after the adaptive thresholds of
    /// Algorithm 2 once exploration is over, if configured).
    pub fn rule_config(&self) -> &CheckedRuleConfig {
        self.evaluation.rule_config()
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

    /// The optimisation budget: the config's, shortened by a walking limit
    /// to what exploration left of it.
    fn budget_s(&self) -> f64 {
        let budget = self.config.budget_s();
        match (self.config.walking_limit_s(), self.explored_s) {
            (Some(limit), Some(explored)) => budget.min((limit - explored).max(0.0)),
            _ => budget,
        }
    }

    /// Rebuild the (still empty) optimiser with the mean function and the
    /// acquisition of the session's protocol when they are not those of a
    /// new session ([`crate::config::default_mean`],
    /// [`crate::config::default_acquisition`]): an older journal proposes
    /// as it was run.
    fn use_protocol_model(&mut self) -> Result<(), EngineError> {
        let mean = crate::config::default_mean(self.config.raw(), self.protocol);
        let acquisition = crate::config::default_acquisition(self.config.raw(), self.protocol);
        let current = self.config.optimizer_params();
        if mean == current.mean && acquisition == current.acquisition {
            return Ok(());
        }
        let params = OptimizerParams {
            mean,
            acquisition,
            ..current.clone()
        };
        let mut optimizer = Optimizer::new(self.config.search_space().clone(), params.check()?);
        optimizer.set_prior(self.config.prior().cloned())?;
        self.optimizer = optimizer;
        Ok(())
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
                    if let Err(e) = self.use_protocol_model() {
                        self.alarm(AlarmKind::ProposalFailed, e.to_string(), &mut out);
                    }
                    self.map_beside = *map_beside && !self.inline_only;
                    self.time_s = *time_s;
                    self.started_s = *time_s;
                    self.last_breath_s = *time_s;
                    if self.cmaes.is_some() {
                        // CMA-ES: the first generation is the exploration.
                        self.explored_s = Some(0.0);
                        self.start_optimisation(&mut out);
                    } else {
                        self.set_phase(Phase::Exploration, &mut out);
                        self.start_exploration_point(&mut out);
                    }
                }
            }
            Event::Breath {
                time_s,
                vo2_ml_min,
                vco2_ml_min,
            } => self.on_breath(*time_s, *vo2_ml_min, *vco2_ml_min, &mut out),
            Event::Malformed { .. } => self.malformed += 1,
            Event::SourceChanged { message } => {
                self.alarm(AlarmKind::SourceChanged, message.clone(), &mut out);
            }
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
            rule: RuleView::new(self.evaluation.rule_config(), self.config.adaptive()),
        }
    }
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_invalid;
#[cfg(test)]
mod tests_validation;

#[cfg(test)]
mod rule_view_tests {
    use super::*;
    use crate::config::ExperimentConfig;
    use hilbo_core::stopping::RuleKind;

    #[test]
    fn the_snapshot_describes_the_rule_as_data() {
        let fixed = Engine::new(ExperimentConfig::default().check().unwrap()).unwrap();
        let rule = fixed.snapshot().rule;
        assert_eq!(rule.kind, RuleKind::Fixed);
        assert_eq!(rule.max_measurements, 45);
        let mut config = ExperimentConfig::default();
        config.stopping.rule = RuleKind::Gittins;
        let engine = Engine::new(config.check().unwrap()).unwrap();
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
