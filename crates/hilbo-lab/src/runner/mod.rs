//! The session runner: the one loop that connects a breath source, the
//! device link, the engine, a clock, the proposal service and the journal.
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
//! One loop, [`run_session`], over a breath source and a clock
//! (`runner/session.rs`):
//!
//! - the virtual subject on the simulated clock: session time is the
//!   virtual breaths' timestamps and ticks every `tick_s`; the wall clock
//!   only paces (`--speed`, none at `--speed max`);
//! - an external source (a cart bridge over TCP, a file replay, or any
//!   other [`SourceSpec`] that [`crate::source::ExternalSource`] opens) on
//!   the cart's clock: session time is the breath timestamps; the wall
//!   clock only drives silence detection (a live source) or paces a file.
//!
//! [`run_virtual`] and [`run_external`] are [`run_session`] with the source
//! named. Proposals go through one service (`runner/proposals.rs`): the
//! MAP and the MCMC proposals are requested by actions and answered as
//! events, computed in session time (the virtual subject, a file at
//! `--speed max`: a run is a pure function of its inputs) or on worker
//! threads (a live session). Without a [`BackgroundProposer`] the engine
//! falls back to MAP at every stop.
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

mod proposals;
mod session;

use std::fmt;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use hilbo_core::estimate::BreathStream;
use hilbo_core::optimizer::{OptimizerState, Proposal};
use hilbo_core::space::Space;

use crate::clock::Speed;
use crate::config::{ConfigError, ExperimentConfig};
use crate::device::{DeviceCommand, DeviceError, DeviceLink, DeviceTarget, ProfileParams};
use crate::engine::{Action, Engine, EngineError, Event, OperatorCommand, Phase, Summary};
use crate::journal::{
    AlarmRow, BreathRow, BreathVerdict, DecisionRow, DeviceCommandRow, EvaluationRow, Journal,
    JournalError, ProposalRow, SessionMeta,
};
use crate::journal_replay::{ReplayObserver, replay_events};
use crate::source::{SourceError, SourceSpec};

use proposals::{Answer, ProposalService, Received};
use session::{Breaths, Clock};

pub use session::{MAX_CATCH_UP_TICKS, POLL};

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
/// `Send`, so that a live session can run it on a worker thread.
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

/// Options of [`run_session`].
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
    /// The virtual subject of [`SourceSpec::Virtual`] (the front end
    /// provides it; `None` refuses a virtual session).
    pub subject: Option<SubjectFactory>,
}

/// The constructor of a function that builds a virtual subject.
type BuildSubject = dyn Fn(u64, &Space) -> Result<Box<dyn BreathStream>, String> + Send + Sync;

/// Builds the virtual subject of a session from the experiment's seed and
/// parameter space, which a resume reads from the journal. The front end
/// provides it (`hilbo` gives `hilbo_sim`'s virtual subject, `hilbo study` a
/// population member), so the live crate does not depend on the
/// simulations.
#[derive(Clone)]
pub struct SubjectFactory(Arc<BuildSubject>);

impl SubjectFactory {
    /// A factory calling `build(seed, space)`.
    pub fn new(
        build: impl Fn(u64, &Space) -> Result<Box<dyn BreathStream>, String> + Send + Sync + 'static,
    ) -> Self {
        Self(Arc::new(build))
    }

    /// The subject of a session with this seed and space.
    ///
    /// # Errors
    /// The factory's message when the subject cannot be built.
    pub fn build(&self, seed: u64, space: &Space) -> Result<Box<dyn BreathStream>, String> {
        (self.0)(seed, space)
    }
}

impl fmt::Debug for SubjectFactory {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("SubjectFactory")
    }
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
            let config = config.with_resolved_defaults();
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

/// The loop's state: the engine and everything the engine's actions act on.
struct Loop<'p> {
    engine: Engine,
    fx: Effects<'p>,
}

/// What the engine's actions act on: the device, the journal, the proposal
/// service and the virtual subject (whose cost follows the device).
struct Effects<'p> {
    /// The virtual subject, whose cost follows the device commands.
    stream: Option<Box<dyn BreathStream>>,
    device: Box<dyn DeviceLink + Send>,
    journal: Option<Journal>,
    /// MAP and MCMC proposals, asked for by actions, answered as events.
    proposals: ProposalService<'p>,
    /// Events the device produced, handled next.
    follow_ups: Vec<Event>,
    /// Session time: the largest event time so far.
    now: f64,
}

impl<'p> Loop<'p> {
    fn new(
        engine: Engine,
        stream: Option<Box<dyn BreathStream>>,
        device: Box<dyn DeviceLink + Send>,
        journal: Option<Journal>,
        proposals: ProposalService<'p>,
    ) -> Self {
        Self {
            engine,
            fx: Effects {
                stream,
                device,
                journal,
                proposals,
                follow_ups: Vec::new(),
                now: 0.0,
            },
        }
    }

    /// Journal `event`, hand it to the engine, apply the actions and show
    /// them to `hooks` (live).
    fn emit(&mut self, event: Event, hooks: &mut dyn SessionHooks) -> Result<(), RunError> {
        if let Some(t) = clock_time(&self.engine, &event) {
            self.fx.now = self.fx.now.max(t);
        }
        let now = self.fx.now;
        let seq = match self.fx.journal.as_mut() {
            Some(j) => j.append_event(now, event.kind(), &event)?,
            None => 0,
        };
        let actions = self.engine.handle(&event);
        self.fx.proposals.answered(&event);
        self.fx.apply(now, seq, &actions, true)?;
        self.fx.record_unused_breath(seq, &event, &actions)?;
        if matches!(event, Event::Tick { .. }) {
            self.retry_device(now, seq, hooks)?;
        }
        hooks.observe(&self.engine, &event, &actions, true);
        Ok(())
    }

    /// Emit `event`, then what it leads to: a MAP proposal computed on the
    /// loop (handled before any other event, as if computed inline) and the
    /// device's follow-up events, until there are none.
    fn emit_all(&mut self, event: Event, hooks: &mut dyn SessionHooks) -> Result<(), RunError> {
        self.emit(event, hooks)?;
        self.drain(hooks)
    }

    /// Emit the loop-computed MAP answers and the device's follow-ups.
    fn drain(&mut self, hooks: &mut dyn SessionHooks) -> Result<(), RunError> {
        loop {
            self.fx.proposals.submit();
            if let Some(e) = self.fx.proposals.inline_map() {
                self.emit(e, hooks)?;
            } else if self.fx.follow_ups.is_empty() {
                return Ok(());
            } else {
                let e = self.fx.follow_ups.remove(0);
                self.emit(e, hooks)?;
            }
        }
    }

    /// A simulated-time proposal due by session time `t`, first.
    fn deliver_due(&mut self, t: f64, hooks: &mut dyn SessionHooks) -> Result<(), RunError> {
        match self.fx.proposals.due(t) {
            Some(answer) => self.answer(answer, hooks),
            None => Ok(()),
        }
    }

    /// A worker's result.
    fn receive(&mut self, r: Received, hooks: &mut dyn SessionHooks) -> Result<(), RunError> {
        match self.fx.proposals.accept(r) {
            Some(answer) => self.answer(answer, hooks),
            None => Ok(()),
        }
    }

    fn answer(&mut self, answer: Answer, hooks: &mut dyn SessionHooks) -> Result<(), RunError> {
        match answer {
            Answer::Event(e) => self.emit_all(e, hooks),
            Answer::Notice(n) => {
                hooks.notice(&n);
                // A lost MAP worker: its open request is answered on the loop.
                self.drain(hooks)
            }
        }
    }

    /// Replay journaled events into the engine through the one journal
    /// replay ([`crate::journal_replay`]): not sent to the device, derived
    /// rows recorded again (see the module documentation). `each` sees
    /// every event before the engine handles it (the clock and the source
    /// follow the journal).
    fn replay(
        &mut self,
        events: &[(u64, Event)],
        hooks: &mut dyn SessionHooks,
        each: impl FnMut(&Engine, &mut Effects<'p>, &Event) -> Result<(), RunError>,
    ) -> Result<(), RunError> {
        if events.is_empty() {
            return Ok(());
        }
        if let Some(j) = self.fx.journal.as_mut() {
            j.begin_batch()?;
        }
        let mut resume = Resume {
            fx: &mut self.fx,
            hooks: &mut *hooks,
            each,
            error: None,
        };
        replay_events(
            &mut self.engine,
            events.iter().map(|(s, e)| (*s, e)),
            &mut resume,
        );
        if let Some(e) = resume.error {
            return Err(e);
        }
        if let Some(j) = self.fx.journal.as_mut() {
            j.commit_batch()?;
        }
        // Killed while a MAP proposal was being computed: it is asked for
        // again (the request was replayed), answered after the replay.
        hooks.notice(&format!(
            "resumed: {} journaled events replayed, session time {:.1} s, phase {:?}",
            events.len(),
            self.fx.now,
            self.engine.phase()
        ));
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
        if !self.engine.wants_device_ack() || !self.fx.follow_ups.is_empty() {
            return Ok(());
        }
        let command = DeviceCommand::ZeroAssistance;
        match self.fx.device.send(&command) {
            Ok(_) => {
                if let Some(s) = self.fx.stream.as_mut() {
                    s.set_setting(t, None);
                }
                self.fx.follow_ups.push(Event::DeviceAck { time_s: t });
                self.fx.journal_command(t, seq, &command, true, None)
            }
            Err(e) => {
                hooks.notice(&format!("device retry failed: {e}"));
                self.fx.journal_command(t, seq, &command, false, Some(e))
            }
        }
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
        if let Err(e) = self.fx.device.send(&cmd) {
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
        if let Some(j) = self.fx.journal.take() {
            j.close()?;
        }
        Ok(summary)
    }
}

/// The resume's observer of the journal replay: the derived rows, the
/// proposal requests, the virtual subject's device, the hooks (not live).
struct Resume<'a, 'p, F> {
    fx: &'a mut Effects<'p>,
    hooks: &'a mut dyn SessionHooks,
    each: F,
    /// The first failure; it ends the replay.
    error: Option<RunError>,
}

impl<'p, F> Resume<'_, 'p, F> {
    fn fail(&mut self, r: Result<(), RunError>) -> ControlFlow<()> {
        match r {
            Ok(()) => ControlFlow::Continue(()),
            Err(e) => {
                self.error = Some(e);
                ControlFlow::Break(())
            }
        }
    }
}

impl<'p, F> ReplayObserver for Resume<'_, 'p, F>
where
    F: FnMut(&Engine, &mut Effects<'p>, &Event) -> Result<(), RunError>,
{
    fn before(&mut self, engine: &Engine, _: u64, event: &Event) -> ControlFlow<()> {
        let r = (self.each)(engine, self.fx, event);
        if let Some(t) = clock_time(engine, event) {
            self.fx.now = self.fx.now.max(t);
        }
        self.fail(r)
    }

    fn after(
        &mut self,
        engine: &Engine,
        seq: u64,
        event: &Event,
        actions: &[Action],
    ) -> ControlFlow<()> {
        self.fx.proposals.answered(event);
        let now = self.fx.now;
        let r = self
            .fx
            .apply(now, seq, actions, false)
            .and_then(|()| self.fx.record_unused_breath(seq, event, actions));
        self.hooks.observe(engine, event, actions, false);
        self.fail(r)
    }
}

impl Effects<'_> {
    /// Apply the effects of `actions` (at session time `t`).
    fn apply(&mut self, t: f64, seq: u64, actions: &[Action], live: bool) -> Result<(), RunError> {
        for a in actions {
            match a {
                Action::SetDevice { command } => {
                    if !live {
                        if let Some(s) = self.stream.as_mut() {
                            s.set_setting(t, command.setting().as_deref());
                        }
                        continue;
                    }
                    self.send(t, seq, command)?;
                }
                Action::StartBackgroundProposal { .. }
                | Action::RequestMapProposal { .. }
                | Action::CancelBackgroundProposal { .. } => self.proposals.request(t, a),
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
                    s.set_setting(t, command.setting().as_deref());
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
            Action::EvaluationFinished(e) | Action::EvaluationInvalidated(e) => j
                .record_evaluation(&EvaluationRow {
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
}

/// Run a session: the breaths of `source` (the virtual subject for
/// [`SourceSpec::Virtual`], drawn from the config's seed or given as
/// [`RunOptions::subject`]; otherwise an external source), on the simulated
/// clock (the virtual subject) or the cart's (see the module documentation
/// of the loop, `runner/session.rs`). `proposer` computes the fully
/// Bayesian proposals (none: MAP at every stop). `hooks` see every event
/// with the engine after handling it and the actions it produced (replayed
/// ones with `live = false`), are polled for operator commands at least
/// every 50 ms of wall time, and are told about the transport (the TCP
/// address the source listens on: `listening for breaths on tcp://...`).
///
/// # Errors
/// [`RunError`] for a bad config, a journal, device, source or resume
/// failure.
pub fn run_session(
    config: ExperimentConfig,
    options: &RunOptions,
    source: &SourceSpec,
    proposer: Option<&mut dyn BackgroundProposer>,
    hooks: &mut dyn SessionHooks,
) -> Result<Summary, RunError> {
    let is_virtual = matches!(source, SourceSpec::Virtual);
    // Refused before the journal is touched, so a refused session leaves no
    // file.
    let factory = match (is_virtual, &options.subject) {
        (true, None) => {
            return Err(RunError::Subject(
                "no virtual subject was given to the session".into(),
            ));
        }
        (true, Some(f)) => Some(f),
        (false, _) => None,
    };
    let (config, journal, events) = open_journal(config, options)?;
    let checked = config.check()?;
    let is_file = matches!(source, SourceSpec::File(_));
    let stream = factory
        .map(|f| f.build(checked.seed(), checked.space()))
        .transpose()
        .map_err(RunError::Subject)?;
    let device = options.device.open(checked.guard().clone())?;
    let mcmc_compute_s = checked.mcmc_compute_s();
    let engine = Engine::new(checked)?;
    let (mut breaths, mut clock) = if is_virtual {
        (
            Breaths::Virtual {
                journal: options.journal.clone().unwrap_or_default(),
            },
            Clock::simulated(options.speed, options.tick_s),
        )
    } else {
        (
            Breaths::external(source),
            Clock::cart(options.speed, options.tick_s, is_file),
        )
    };
    // Proposals in session time where session time does not depend on the
    // wall clock (exact, a pure function of the inputs); on workers otherwise.
    let in_session_time = is_virtual || (is_file && options.speed == Speed::Max);
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(RunError::Runtime)?;
    std::thread::scope(|scope| {
        let proposer = proposer.map(|p| p as &mut dyn BackgroundProposer);
        let proposals = if in_session_time {
            ProposalService::in_session_time(proposer, mcmc_compute_s)
        } else {
            ProposalService::on_workers(scope, proposer)
        };
        let mut lp = Loop::new(engine, stream, device, journal, proposals);
        session::replay(&mut lp, &events, &mut breaths, &mut clock, hooks)?;
        if !events.is_empty() && lp.engine.phase() != Phase::Done {
            lp.resend_current(hooks);
        }
        lp.drain(hooks)?;
        let r = rt.block_on(session::drive(&mut lp, &mut breaths, &mut clock, hooks));
        if lp.fx.proposals.mcmc_in_progress() {
            hooks.notice("waiting for the background proposal in progress to finish");
        }
        r?;
        // Dropping the loop closes the workers' channels; the scope joins them.
        lp.finish(options.journal.as_deref())
    })
}

/// [`run_session`] on the virtual subject.
///
/// # Errors
/// As [`run_session`].
pub fn run_virtual(
    config: ExperimentConfig,
    options: &RunOptions,
    proposer: Option<&mut dyn BackgroundProposer>,
    hooks: &mut dyn SessionHooks,
) -> Result<Summary, RunError> {
    run_session(config, options, &SourceSpec::Virtual, proposer, hooks)
}

/// [`run_session`] on an external source (a cart bridge over TCP, a file
/// replay, ...).
///
/// # Errors
/// As [`run_session`]; [`RunError::Source`] with
/// [`crate::source::SourceError::NotExternal`] for [`SourceSpec::Virtual`].
pub fn run_external(
    config: ExperimentConfig,
    options: &RunOptions,
    source: &SourceSpec,
    proposer: Option<&mut dyn BackgroundProposer>,
    hooks: &mut dyn SessionHooks,
) -> Result<Summary, RunError> {
    if matches!(source, SourceSpec::Virtual) {
        return Err(SourceError::NotExternal.into());
    }
    run_session(config, options, source, proposer, hooks)
}

/// The default journal file name.
pub const DEFAULT_JOURNAL: &str = "hilbo-session.sqlite";

/// Whether `path` holds a journal already.
pub fn journal_exists(path: &Path) -> bool {
    path.exists()
}

#[cfg(test)]
mod tests;
