//! What goes in and out of the engine: the [`Event`]s the world tells it
//! (breaths, ticks, [`OperatorCommand`]s, device and proposal answers, with
//! a [`MapOutcome`]) and the [`Action`]s it asks for. Events are the
//! journal's log, so their serde names are the journal's.

use serde::{Deserialize, Serialize};

use hilbo_core::optimizer::{FitUpdate, OptimizerState, Proposal};

use crate::device::DeviceCommand;

use super::{AlarmRecord, DecisionRecord, EvaluationRecord, Phase, Proposer, Summary};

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
    /// Mark an evaluation invalid (the person stumbled, held the rails,
    /// the mask leaked): it is taken out of the model and its setting is
    /// measured again (see the engine's *Invalid evaluations*).
    Invalidate {
        /// The evaluation's index; `None`: the one being measured, which
        /// ends now.
        #[serde(default)]
        evaluation: Option<usize>,
        /// Why (required: 1 to [`MAX_INVALID_REASON_CHARS`] characters,
        /// not only blanks).
        reason: String,
    },
}

/// The longest reason of an [`OperatorCommand::Invalidate`], in characters.
pub const MAX_INVALID_REASON_CHARS: usize = 200;

/// The reason of an [`OperatorCommand::Invalidate`], trimmed.
///
/// # Errors
/// A message for the operator when it is empty (or only blanks) or longer
/// than [`MAX_INVALID_REASON_CHARS`] characters.
pub fn check_invalid_reason(reason: &str) -> Result<&str, String> {
    let r = reason.trim();
    let n = r.chars().count();
    if n == 0 {
        Err(
            "a reason is required to mark an evaluation invalid (e.g. \"stumbled\", \"mask leak\")"
                .into(),
        )
    } else if n > MAX_INVALID_REASON_CHARS {
        Err(format!(
            "the reason is {n} characters long; at most {MAX_INVALID_REASON_CHARS} are allowed"
        ))
    } else {
        Ok(r)
    }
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
        #[serde(with = "super::serde_nan")]
        time_s: f64,
        /// VO2 (mL/min).
        #[serde(with = "super::serde_nan")]
        vo2_ml_min: f64,
        /// VCO2 (mL/min).
        #[serde(with = "super::serde_nan")]
        vco2_ml_min: f64,
    },
    /// A line of the source that did not parse.
    Malformed {
        /// The line.
        line: String,
        /// Why.
        reason: String,
    },
    /// The breath source changed under the session (a live cart file was
    /// replaced, truncated or rewritten, a newer file appeared, a read
    /// failed or recovered): journaled and raised as
    /// [`AlarmKind::SourceChanged`](super::AlarmKind::SourceChanged).
    SourceChanged {
        /// What happened and what the source did.
        message: String,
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
            Event::SourceChanged { .. } => "source_changed",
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
        #[serde(with = "super::serde_nan")]
        time_s: f64,
        /// Why.
        reason: String,
    },
    /// The decision after an accepted breath.
    Decision(DecisionRecord),
    /// An evaluation finished.
    EvaluationFinished(EvaluationRecord),
    /// A finished evaluation was marked invalid afterwards: its record, now
    /// with `invalid` set (journaled as a second row of that evaluation; the
    /// last row of an evaluation is its final state).
    EvaluationInvalidated(EvaluationRecord),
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
