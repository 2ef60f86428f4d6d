//! The session runner: the loop that connects a breath source, the device
//! link, the engine, a clock and the journal.
//!
//! ```text
//! next event (virtual subject, cart bridge, file replay, clock, operator, background proposal)
//!   -> journal.append_event (committed)      before the engine sees it
//!   -> engine.handle(event) -> actions
//!   -> SetDevice: device.send; a failure becomes a DeviceFault event (and a
//!      delivery after a fault a DeviceAck), handled next
//!   -> derived rows (breaths, decisions, evaluations, proposals, device commands, alarms)
//!   -> hooks.observe(engine, event, actions, live)
//! ```
//!
//! Two runners share this loop:
//!
//! - [`run_virtual`] (module `subject`): the virtual subject under a
//!   simulated clock. Session time is the virtual breaths' timestamps and
//!   ticks every `tick_s`; the wall clock only paces (`--speed`). A
//!   background (fully Bayesian) proposal requested at session time `t` is
//!   delivered at `t + mcmc_compute_s`, so a run is a pure function of its
//!   seed.
//! - [`run_external`] (module `external`): a cart bridge over TCP or a file
//!   replay. Session time is the cart's clock (the breath timestamps); the
//!   wall clock only drives silence detection; a background proposal is
//!   computed on a worker thread and delivered as an event when it is done.
//!
//! Without a [`BackgroundProposer`] the engine falls back to MAP at every
//! stop.
//!
//! # Resume
//!
//! `--resume` replays the journaled events into a fresh engine built from
//! the journaled config, records their derived rows again (rows are keyed by
//! event and ordinal and written with `INSERT OR REPLACE`, so a row lost
//! between an event and its derived rows is filled in and the others are
//! rewritten identically), puts the device where the engine believes it is,
//! and continues with the source. With the virtual subject the decisions
//! after a resume equal those of an uninterrupted run.
//!
//! # Device faults
//!
//! A failed send becomes an [`Event::DeviceFault`]: an alarm, zero
//! assistance and the evaluation held. While the engine waits for the
//! device, every [`Event::Tick`] (every `tick_s` of session time) retries
//! zero assistance; the first delivery becomes an [`Event::DeviceAck`],
//! which releases the evaluation (its estimate restarts with the setting
//! sent again). A device that stays unreachable thus costs one alarm per
//! failed attempt and never blocks the session.
//! Every command goes through the safety guard inside
//! [`DeviceLink::send`], so no out-of-bounds value reaches the socket.
//!
//! # References
//! - C. Liu (2018), thesis, 1.4 and Chapter 4.

mod external;
mod subject;

use std::path::{Path, PathBuf};

use hilbo_core::optimizer::{OptimizerState, Proposal};

use crate::clock::Speed;
use crate::config::{ConfigError, ExperimentConfig};
use crate::device::{DeviceCommand, DeviceError, DeviceLink, DeviceTarget, ProfileParams};
use crate::engine::{Action, Engine, EngineError, Event, MapOutcome, OperatorCommand, Summary};
use crate::journal::{
    AlarmRow, BreathRow, BreathVerdict, DecisionRow, DeviceCommandRow, EvaluationRow, Journal,
    JournalError, ProposalRow, SessionMeta,
};
use crate::source::SourceError;
use crate::virtual_source::VirtualBreaths;

pub use external::run_external;
pub use subject::run_virtual;

/// Why a session could not run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    /// The config is bad.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// The engine could not be built.
    #[error(transparent)]
    Engine(#[from] EngineError),
    /// The journal failed.
    #[error("journal: {0}")]
    Journal(#[from] JournalError),
    /// The device could not be opened.
    #[error(transparent)]
    Device(#[from] DeviceError),
    /// The breath source could not be opened or failed.
    #[error("breath source: {0}")]
    Source(#[from] SourceError),
    /// The asynchronous runtime of an external source could not start.
    #[error("cannot start the source runtime: {0}")]
    Runtime(std::io::Error),
    /// The virtual subject could not be built.
    #[error("virtual subject: {0}")]
    Subject(String),
    /// A resumed journal does not replay.
    #[error("cannot resume {path}: {why}")]
    Resume {
        /// The journal.
        path: PathBuf,
        /// Why.
        why: String,
    },
}

/// A fully Bayesian proposer run beside the session (one required method).
///
/// `Send`, so that [`run_external`] can run it on a worker thread.
pub trait BackgroundProposer: Send {
    /// The proposal for `state`, or `None` if it cannot be computed.
    fn propose(&mut self, state: &OptimizerState) -> Option<Proposal>;
}

/// What a session shows and takes from outside the engine: progress lines,
/// the dashboard. All methods have defaults, so an implementation overrides
/// only what it needs.
pub trait SessionHooks {
    /// Called after every event with the engine after handling it and the
    /// actions it produced. `live` is `false` for events replayed from the
    /// journal on `--resume` (their effects were shown before the crash).
    fn observe(&mut self, engine: &Engine, event: &Event, actions: &[Action], live: bool) {
        let _ = (engine, event, actions, live);
    }

    /// An operator command to apply now, if any. Polled between events and
    /// at least every 50 ms of wall time while the runner waits (on the
    /// simulated clock, or for the cart); the command becomes an
    /// [`Event::Command`] at the current session time and is journaled like
    /// every other event.
    fn poll_command(&mut self) -> Option<OperatorCommand> {
        None
    }

    /// A message about the session's transport that is not an engine event:
    /// the address a TCP source listens on, a bridge connecting or
    /// disconnecting, the end of a replayed file, a failed device retry.
    fn notice(&mut self, message: &str) {
        let _ = message;
    }
}

/// Hooks that do nothing.
#[derive(Debug, Default, Clone, Copy)]
pub struct NoHooks;

impl SessionHooks for NoHooks {}

impl<F: FnMut(&Engine, &Event, &[Action])> SessionHooks for F {
    fn observe(&mut self, engine: &Engine, event: &Event, actions: &[Action], live: bool) {
        if live {
            self(engine, event, actions)
        }
    }
}

/// Options of [`run_virtual`] and [`run_external`].
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Wall-clock pacing: the simulated clock of the virtual subject; for a
    /// file replay the pacing of its breaths; for a TCP source how many
    /// times faster than real time the cart runs (silence detection only).
    pub speed: Speed,
    /// Journal file (created; must not exist unless resuming).
    pub journal: Option<PathBuf>,
    /// Resume from this journal instead of starting afresh.
    pub resume: bool,
    /// The device.
    pub device: DeviceTarget,
    /// Tick interval (s, session time).
    pub tick_s: f64,
    /// What the journal's metadata says about the run.
    pub meta: SessionMeta,
    /// [`run_virtual`]: this breath stream instead of the virtual subject
    /// drawn from the config's seed (a population member).
    pub subject: Option<VirtualBreaths>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            speed: Speed::Max,
            journal: None,
            resume: false,
            device: DeviceTarget::Simulated,
            tick_s: 5.0,
            meta: SessionMeta::default(),
            subject: None,
        }
    }
}

/// Open or create the journal; on resume, the journaled config (which then
/// replaces `config`) and the events to replay.
#[allow(clippy::type_complexity)]
fn open_journal(
    config: ExperimentConfig,
    options: &RunOptions,
) -> Result<(ExperimentConfig, Option<Journal>, Vec<(u64, Event)>), RunError> {
    Ok(match (&options.journal, options.resume) {
        (Some(path), true) => {
            let j = Journal::open(path)?;
            let config: ExperimentConfig = j.config()?;
            let events = j
                .events::<Event>()?
                .into_iter()
                .map(|e| (e.seq, e.event))
                .collect();
            (config, Some(j), events)
        }
        (Some(path), false) => {
            let j = Journal::create(path, &config, &options.meta)?;
            (config, Some(j), Vec::new())
        }
        (None, _) => (config, None, Vec::new()),
    })
}

/// The session time `event` moves the clock to: its time, for a breath only
/// if the engine admits it (a rejected breath, a far-future timestamp above
/// all, moves no clock; see [`crate::engine`], *Session clock*).
pub(crate) fn clock_time(engine: &Engine, event: &Event) -> Option<f64> {
    match event {
        Event::Breath {
            time_s,
            vo2_ml_min,
            vco2_ml_min,
        } => engine
            .admission(*time_s, *vo2_ml_min, *vco2_ml_min)
            .moves_clock()
            .then_some(*time_s)
            .filter(|t| t.is_finite()),
        other => other.time_s(),
    }
}

/// The loop state shared by both runners.
struct Loop {
    engine: Engine,
    /// The virtual subject, whose cost follows the device commands.
    stream: Option<VirtualBreaths>,
    device: Box<dyn DeviceLink + Send>,
    journal: Option<Journal>,
    /// Whether a background proposer exists.
    background: bool,
    /// A requested background proposal: (due session time, job, state).
    pending: Option<(f64, u64, OptimizerState)>,
    /// A requested MAP proposal not yet answered: (job, state).
    map_request: Option<(u64, OptimizerState)>,
    /// MAP proposals go to a worker thread (a live session); otherwise they
    /// are computed at once and answered before the next event.
    map_worker: bool,
    /// Events the device produced, handled next.
    follow_ups: Vec<Event>,
    mcmc_compute_s: f64,
    /// Session time: the largest event time so far.
    now: f64,
}

impl Loop {
    fn new(
        engine: Engine,
        stream: Option<VirtualBreaths>,
        device: Box<dyn DeviceLink + Send>,
        journal: Option<Journal>,
        background: bool,
    ) -> Self {
        let mcmc_compute_s = engine.config().mcmc_compute_s();
        Self {
            engine,
            stream,
            device,
            journal,
            background,
            pending: None,
            map_request: None,
            map_worker: false,
            follow_ups: Vec::new(),
            mcmc_compute_s,
            now: 0.0,
        }
    }

    /// Journal `event`, hand it to the engine, apply the actions and show
    /// them to `hooks` (live).
    fn emit(&mut self, event: Event, hooks: &mut dyn SessionHooks) -> Result<(), RunError> {
        if let Some(t) = clock_time(&self.engine, &event) {
            self.now = self.now.max(t);
        }
        let now = self.now;
        let seq = match self.journal.as_mut() {
            Some(j) => j.append_event(now, event.kind(), &event)?,
            None => 0,
        };
        let actions = self.engine.handle(&event);
        self.answered(&event);
        self.apply(now, seq, &actions, true)?;
        self.record_unused_breath(seq, &event, &actions)?;
        if matches!(event, Event::Tick { .. }) {
            self.retry_device(now, seq, hooks)?;
        }
        hooks.observe(&self.engine, &event, &actions, true);
        Ok(())
    }

    /// Emit the device's follow-up events until there are none.
    fn drain_follow_ups(&mut self, hooks: &mut dyn SessionHooks) -> Result<(), RunError> {
        while !self.follow_ups.is_empty() {
            let e = self.follow_ups.remove(0);
            self.emit(e, hooks)?;
        }
        Ok(())
    }

    /// Replay journaled events into the engine (not sent to the device;
    /// derived rows recorded again, see the module documentation).
    fn replay(
        &mut self,
        events: &[(u64, Event)],
        hooks: &mut dyn SessionHooks,
        mut each: impl FnMut(&mut Self, &Event) -> Result<(), RunError>,
    ) -> Result<(), RunError> {
        if events.is_empty() {
            return Ok(());
        }
        if let Some(j) = self.journal.as_mut() {
            j.begin_batch()?;
        }
        for (seq, ev) in events {
            each(self, ev)?;
            if let Some(t) = clock_time(&self.engine, ev) {
                self.now = self.now.max(t);
            }
            let actions = self.engine.handle(ev);
            self.answered(ev);
            self.apply(self.now, *seq, &actions, false)?;
            self.record_unused_breath(*seq, ev, &actions)?;
            hooks.observe(&self.engine, ev, &actions, false);
            if let Event::BackgroundProposal { .. } = ev {
                self.pending = None;
            }
        }
        if let Some(j) = self.journal.as_mut() {
            j.commit_batch()?;
        }
        // Killed while a MAP proposal was being computed: ask again.
        self.serve_map();
        hooks.notice(&format!(
            "resumed: {} journaled events replayed, session time {:.1} s, phase {:?}",
            events.len(),
            self.now,
            self.engine.phase()
        ));
        Ok(())
    }

    /// A MAP proposal event answers the request it names.
    fn answered(&mut self, event: &Event) {
        if let Event::MapProposal { job, .. } = event {
            if self.map_request.as_ref().is_some_and(|r| r.0 == *job) {
                self.map_request = None;
            }
        }
    }

    /// Without a worker, compute the requested MAP proposal now; it is
    /// handled next, before any other event (as if computed inline).
    fn serve_map(&mut self) {
        if self.map_worker {
            return;
        }
        if let Some((job, state)) = self.map_request.take() {
            self.follow_ups.insert(
                0,
                Event::MapProposal {
                    job,
                    outcome: MapOutcome::compute(state),
                },
            );
        }
    }

    /// Apply the effects of `actions` (at session time `t`).
    fn apply(&mut self, t: f64, seq: u64, actions: &[Action], live: bool) -> Result<(), RunError> {
        for a in actions {
            match a {
                Action::SetDevice { command } => {
                    if !live {
                        if let Some(s) = self.stream.as_mut() {
                            s.set_device(t, command);
                        }
                        continue;
                    }
                    self.send(t, seq, command)?;
                }
                Action::StartBackgroundProposal { job, state } if self.background => {
                    self.pending = Some((t + self.mcmc_compute_s, *job, state.clone()));
                }
                Action::RequestMapProposal { job, state } => {
                    self.map_request = Some((*job, state.clone()));
                    if live {
                        self.serve_map();
                    }
                }
                Action::CancelBackgroundProposal { job }
                    if self.pending.as_ref().is_some_and(|p| p.1 == *job) =>
                {
                    self.pending = None;
                }
                Action::CancelBackgroundProposal { job }
                    if self.map_request.as_ref().is_some_and(|p| p.0 == *job) =>
                {
                    self.map_request = None;
                }
                _ => {}
            }
            self.record(t, seq, a)?;
        }
        Ok(())
    }

    /// Send a command to the device and journal it; a failure becomes a
    /// [`Event::DeviceFault`]. The acknowledgement that ends a fault comes
    /// only from a retry on a later tick ([`Loop::retry_device`]): UDP has no
    /// receipt, and the send right after a fault may succeed only because
    /// the error of the one before was just reported.
    fn send(&mut self, t: f64, seq: u64, command: &DeviceCommand) -> Result<bool, RunError> {
        let result = self.device.send(command);
        let delivered = result.is_ok();
        match &result {
            Ok(_) => {
                if let Some(s) = self.stream.as_mut() {
                    s.set_device(t, command);
                }
            }
            Err(e) => self.follow_ups.push(Event::DeviceFault {
                time_s: t,
                message: e.to_string(),
            }),
        }
        self.journal_command(t, seq, command, delivered, result.err())?;
        Ok(delivered)
    }

    fn journal_command(
        &mut self,
        t: f64,
        seq: u64,
        command: &DeviceCommand,
        delivered: bool,
        error: Option<DeviceError>,
    ) -> Result<(), RunError> {
        if let Some(j) = self.journal.as_mut() {
            j.record_device_command(&DeviceCommandRow {
                event_seq: seq,
                session_time_s: t,
                delivered,
                payload: serde_json::json!({
                    "command": command,
                    "error": error.map(|e| e.to_string()),
                }),
            })?;
        }
        Ok(())
    }

    /// While the engine waits for the device after a fault, retry zero
    /// assistance (on every tick). A delivery becomes a
    /// [`Event::DeviceAck`]; a failure is journaled and shown, without a
    /// new alarm.
    fn retry_device(
        &mut self,
        t: f64,
        seq: u64,
        hooks: &mut dyn SessionHooks,
    ) -> Result<(), RunError> {
        if !self.engine.wants_device_ack() || !self.follow_ups.is_empty() {
            return Ok(());
        }
        let command = DeviceCommand::ZeroAssistance;
        match self.device.send(&command) {
            Ok(_) => {
                if let Some(s) = self.stream.as_mut() {
                    s.set_device(t, &command);
                }
                self.follow_ups.push(Event::DeviceAck { time_s: t });
                self.journal_command(t, seq, &command, true, None)
            }
            Err(e) => {
                hooks.notice(&format!("device retry failed: {e}"));
                self.journal_command(t, seq, &command, false, Some(e))
            }
        }
    }

    /// A breath the filter accepted but no evaluation used (between
    /// evaluations, in the break, while held) still gets its row, so that
    /// the `breaths` table holds every breath.
    fn record_unused_breath(
        &mut self,
        seq: u64,
        event: &Event,
        actions: &[Action],
    ) -> Result<(), RunError> {
        let (Event::Breath { time_s, .. }, Some(j)) = (event, self.journal.as_mut()) else {
            return Ok(());
        };
        let judged = actions
            .iter()
            .any(|a| matches!(a, Action::Decision(_) | Action::BreathRejected { .. }));
        if judged || !time_s.is_finite() {
            return Ok(());
        }
        j.record_breath(&BreathRow {
            event_seq: seq,
            session_time_s: *time_s,
            evaluation: None,
            verdict: BreathVerdict::Accepted,
            payload: serde_json::json!({ "used": false }),
        })?;
        Ok(())
    }

    fn record(&mut self, t: f64, seq: u64, a: &Action) -> Result<(), RunError> {
        let Some(j) = self.journal.as_mut() else {
            return Ok(());
        };
        match a {
            Action::Decision(d) => {
                j.record_breath(&BreathRow {
                    event_seq: seq,
                    session_time_s: d.time_s,
                    evaluation: Some(d.evaluation as u64),
                    verdict: BreathVerdict::Accepted,
                    payload: serde_json::json!({ "power": d.power }),
                })?;
                j.record_decision(&DecisionRow {
                    event_seq: seq,
                    session_time_s: d.time_s,
                    evaluation: d.evaluation as u64,
                    stop: d.stop,
                    payload: d,
                })?
            }
            Action::BreathRejected { time_s, reason } => j.record_breath(&BreathRow {
                event_seq: seq,
                session_time_s: t,
                evaluation: None,
                verdict: BreathVerdict::Rejected {
                    reason: reason.clone(),
                },
                payload: serde_json::json!({
                    "time_s": time_s.is_finite().then_some(*time_s),
                }),
            })?,
            Action::EvaluationFinished(e) => j.record_evaluation(&EvaluationRow {
                event_seq: seq,
                evaluation: e.index as u64,
                start_s: e.start_s,
                end_s: e.end_s,
                payload: e,
            })?,
            Action::ProposalMade { source, .. } => j.record_proposal(&ProposalRow {
                event_seq: seq,
                session_time_s: t,
                evaluation: None,
                proposer: serde_json::to_value(source)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_string))
                    .unwrap_or_default(),
                payload: a,
            })?,
            Action::Alarm(al) => j.record_alarm(&AlarmRow {
                event_seq: seq,
                session_time_s: t,
                kind: al.kind.as_str().to_string(),
                message: al.message.clone(),
                payload: serde_json::Value::Null,
            })?,
            Action::SessionFinished(s) => j.record_session_summary(seq, s)?,
            _ => {}
        }
        Ok(())
    }

    /// The command the engine believes the device has (for a resume).
    fn current_command(&self) -> DeviceCommand {
        self.engine
            .snapshot()
            .current
            .and_then(|c| if c.held.is_some() { None } else { c.setting })
            .and_then(|x| ProfileParams::from_slice(&x).ok())
            .map(DeviceCommand::Assist)
            .unwrap_or(DeviceCommand::ZeroAssistance)
    }

    /// After a replay: put the device where the engine believes it is.
    fn resend_current(&mut self, hooks: &mut dyn SessionHooks) {
        let cmd = self.current_command();
        if let Err(e) = self.device.send(&cmd) {
            hooks.notice(&format!(
                "re-sending the device command after resume failed: {e}"
            ));
        }
    }

    /// The summary at the end, and close the journal.
    fn finish(mut self, journal: Option<&Path>) -> Result<Summary, RunError> {
        let summary = self
            .engine
            .summary()
            .cloned()
            .ok_or_else(|| RunError::Resume {
                path: journal.map(Path::to_path_buf).unwrap_or_default(),
                why: "the session ended without a summary".into(),
            })?;
        if let Some(j) = self.journal.take() {
            j.close()?;
        }
        Ok(summary)
    }
}

/// The default journal file name.
pub const DEFAULT_JOURNAL: &str = "hilbo-session.sqlite";

/// Whether `path` holds a journal already.
pub fn journal_exists(path: &Path) -> bool {
    path.exists()
}
