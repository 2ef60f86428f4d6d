//! The session runner: the loop that connects a breath source, the device
//! link, the engine, a clock and the journal.
//!
//! ```text
//! next event = earliest of { next virtual breath, next tick, background proposal due }
//!   -> pace on the wall clock (t / speed; none at --speed max)
//!   -> journal.append_event (committed)      before the engine sees it
//!   -> engine.handle(event) -> actions
//!   -> SetDevice: device.send -> the virtual subject's cost switches; a failure becomes
//!      a DeviceFault event (and a delivery after a fault a DeviceAck), handled next
//!   -> derived rows (decisions, evaluations, proposals, device commands, alarms)
//! ```
//!
//! Session time is the simulated clock: the virtual breaths' timestamps and
//! ticks every `tick_s`. A background (fully Bayesian) proposal requested at
//! session time `t` is delivered as an event at `t + mcmc_compute_s`, so
//! whether it is ready at a stop is decided in simulated time and a run is a
//! pure function of its seed. Without a [`BackgroundProposer`] the engine
//! falls back to MAP at every stop.
//!
//! `--resume` replays the journaled events into a fresh engine built from the
//! journaled config, re-applying every device command to the virtual subject
//! at its session time and regenerating the virtual breaths as they are
//! replayed, then continues: the decisions after a resume equal those of an
//! uninterrupted run.
//!
//! # References
//! - C. Liu (2018), thesis, 1.4 and Chapter 4.

use std::path::{Path, PathBuf};
use std::time::Instant;

use hilbo_core::optimizer::{OptimizerState, Proposal};

use crate::clock::Speed;
use crate::config::{ConfigError, ExperimentConfig};
use crate::device::{DeviceError, DeviceLink, DeviceTarget};
use crate::engine::{Action, Engine, EngineError, Event, OperatorCommand, Phase, Summary};
use crate::journal::{
    AlarmRow, BreathRow, BreathVerdict, DecisionRow, DeviceCommandRow, EvaluationRow, Journal,
    JournalError, ProposalRow, SessionMeta,
};
use crate::virtual_source::{VirtualBreaths, VirtualConfig};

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
pub trait BackgroundProposer {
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
    /// while the runner waits on the wall clock; the command becomes an
    /// [`Event::Command`] at the current session time and is journaled like
    /// every other event.
    fn poll_command(&mut self) -> Option<OperatorCommand> {
        None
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

/// Options of [`run_virtual`].
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Wall-clock pacing.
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
        }
    }
}

struct Loop<'a> {
    engine: Engine,
    stream: VirtualBreaths,
    device: Box<dyn DeviceLink + Send>,
    journal: Option<Journal>,
    proposer: Option<&'a mut dyn BackgroundProposer>,
    pending: Option<(f64, u64, OptimizerState)>,
    follow_ups: Vec<Event>,
    mcmc_compute_s: f64,
}

impl Loop<'_> {
    /// Apply the effects of `actions` (at session time `t`).
    fn apply(&mut self, t: f64, seq: u64, actions: &[Action], live: bool) -> Result<(), RunError> {
        for a in actions {
            match a {
                Action::SetDevice { command } => {
                    if !live {
                        self.stream.set_device(t, command);
                        continue;
                    }
                    let result = self.device.send(command);
                    let delivered = result.is_ok();
                    match &result {
                        Ok(_) => {
                            self.stream.set_device(t, command);
                            if self.engine.wants_device_ack() {
                                self.follow_ups.push(Event::DeviceAck { time_s: t });
                            }
                        }
                        Err(e) => self.follow_ups.push(Event::DeviceFault {
                            time_s: t,
                            message: e.to_string(),
                        }),
                    }
                    if let Some(j) = self.journal.as_mut() {
                        j.record_device_command(&DeviceCommandRow {
                            event_seq: seq,
                            session_time_s: t,
                            delivered,
                            payload: serde_json::json!({
                                "command": command,
                                "error": result.err().map(|e| e.to_string()),
                            }),
                        })?;
                    }
                }
                Action::StartBackgroundProposal { job, state } if self.proposer.is_some() => {
                    self.pending = Some((t + self.mcmc_compute_s, *job, state.clone()));
                }
                Action::CancelBackgroundProposal { job }
                    if self.pending.as_ref().is_some_and(|p| p.1 == *job) =>
                {
                    self.pending = None;
                }
                _ => {}
            }
            if live {
                self.record(t, seq, a)?;
            }
        }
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
            Action::BreathRejected { reason, .. } => j.record_breath(&BreathRow {
                event_seq: seq,
                session_time_s: t,
                evaluation: None,
                verdict: BreathVerdict::Rejected {
                    reason: reason.clone(),
                },
                payload: serde_json::Value::Null,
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
}

/// Run a session on the virtual subject. `hooks` see every event with the
/// engine after handling it and the actions it produced (progress lines, the
/// dashboard), and may inject operator commands.
///
/// # Errors
/// [`RunError`] for a bad config, a journal, device or resume failure.
pub fn run_virtual(
    config: ExperimentConfig,
    options: &RunOptions,
    proposer: Option<&mut dyn BackgroundProposer>,
    hooks: &mut dyn SessionHooks,
) -> Result<Summary, RunError> {
    let (config, journal, replay) = match (&options.journal, options.resume) {
        (Some(path), true) => {
            let j = Journal::open(path)?;
            let config: ExperimentConfig = j.config()?;
            let events: Vec<Event> = j.events::<Event>()?.into_iter().map(|e| e.event).collect();
            (config, Some(j), events)
        }
        (Some(path), false) => {
            let j = Journal::create(path, &config, &options.meta)?;
            (config, Some(j), Vec::new())
        }
        (None, _) => (config, None, Vec::new()),
    };
    let checked = config.check()?;
    let mcmc_compute_s = checked.raw().mcmc_compute_s;
    let mut vc = VirtualConfig::new(checked.raw().seed);
    vc.tau_s = 42.0;
    let stream =
        VirtualBreaths::new(vc, checked.space()).map_err(|e| RunError::Subject(e.to_string()))?;
    let device = options.device.open(checked.guard().clone())?;
    let engine = Engine::new(checked)?;
    let mut lp = Loop {
        engine,
        stream,
        device,
        journal,
        proposer,
        pending: None,
        follow_ups: Vec::new(),
        mcmc_compute_s,
    };
    let tick_s = options.tick_s.max(0.1);
    let mut next_tick = tick_s;
    let mut now = 0.0_f64;
    let resumed = !replay.is_empty();
    // Replay.
    for (i, ev) in replay.iter().enumerate() {
        if let Event::Breath { time_s, .. } = ev {
            let b = lp.stream.next_breath();
            if b.time_s.to_bits() != time_s.to_bits() {
                return Err(RunError::Resume {
                    path: options.journal.clone().unwrap_or_default(),
                    why: format!(
                        "event {} is a breath at {time_s} s, the virtual subject breathes at {} s",
                        i + 1,
                        b.time_s
                    ),
                });
            }
        }
        if let Event::Tick { time_s } = ev {
            next_tick = time_s + tick_s;
        }
        if let Some(t) = ev.time_s() {
            now = now.max(t);
        }
        let actions = lp.engine.handle(ev);
        lp.apply(now, i as u64 + 1, &actions, false)?;
        hooks.observe(&lp.engine, ev, &actions, false);
        if let Event::BackgroundProposal { .. } = ev {
            lp.pending = None;
        }
    }
    if resumed && lp.engine.phase() != Phase::Done {
        // Put the device where the engine believes it is.
        if let Some(cmd) = lp.stream_command() {
            let _ = lp.device.send(&cmd);
        }
    }
    let wall0 = Instant::now();
    let t0 = now;
    let mut first = !resumed;
    while lp.engine.phase() != Phase::Done {
        let event = if first {
            first = false;
            Event::Start { time_s: 0.0 }
        } else if let Some(command) = hooks.poll_command() {
            Event::Command {
                time_s: now,
                command,
            }
        } else if !lp.follow_ups.is_empty() {
            lp.follow_ups.remove(0)
        } else {
            let tb = lp.stream.peek_time();
            match lp.pending.take() {
                Some((td, job, state)) if td <= tb.min(next_tick) => {
                    let p = lp.proposer.as_mut().and_then(|p| p.propose(&state));
                    match p {
                        Some(proposal) => Event::BackgroundProposal { job, proposal },
                        None => continue,
                    }
                }
                other => {
                    lp.pending = other;
                    if tb <= next_tick {
                        let b = lp.stream.next_breath();
                        Event::Breath {
                            time_s: b.time_s,
                            vo2_ml_min: b.vo2_ml_min,
                            vco2_ml_min: b.vco2_ml_min,
                        }
                    } else {
                        let e = Event::Tick { time_s: next_tick };
                        next_tick += tick_s;
                        e
                    }
                }
            }
        };
        if let Some(t) = event.time_s() {
            now = now.max(t);
        }
        let event = match pace(options.speed, wall0, now - t0, hooks) {
            // A command arrived while waiting: it happens at the session
            // time the wall clock has reached, and the event waited for
            // comes after it.
            Some((command, waited_s)) => {
                lp.follow_ups.insert(0, event);
                now = now.max(t0 + waited_s);
                Event::Command {
                    time_s: now,
                    command,
                }
            }
            None => event,
        };
        let seq = match lp.journal.as_mut() {
            Some(j) => j.append_event(now, event.kind(), &event)?,
            None => 0,
        };
        let actions = lp.engine.handle(&event);
        lp.apply(now, seq, &actions, true)?;
        hooks.observe(&lp.engine, &event, &actions, true);
    }
    let summary = lp
        .engine
        .summary()
        .cloned()
        .ok_or_else(|| RunError::Resume {
            path: options.journal.clone().unwrap_or_default(),
            why: "the session ended without a summary".into(),
        })?;
    if let Some(j) = lp.journal.take() {
        j.close()?;
    }
    Ok(summary)
}

/// Wait on the wall clock until session time `session_s` (since `wall0`),
/// in slices short enough that an operator command is taken within 50 ms.
/// Returns the command and the session time (since `wall0`) it arrived at.
fn pace(
    speed: Speed,
    wall0: Instant,
    session_s: f64,
    hooks: &mut dyn SessionHooks,
) -> Option<(OperatorCommand, f64)> {
    let target = wall0 + speed.wall_for(session_s)?;
    loop {
        let here = Instant::now();
        if target <= here {
            return None;
        }
        std::thread::sleep((target - here).min(std::time::Duration::from_millis(50)));
        if let Some(c) = hooks.poll_command() {
            let reached = speed
                .session_for(Instant::now() - wall0)
                .unwrap_or(session_s);
            return Some((c, reached.min(session_s)));
        }
    }
}

impl Loop<'_> {
    fn stream_command(&self) -> Option<crate::device::DeviceCommand> {
        self.engine
            .snapshot()
            .current
            .and_then(|c| if c.held.is_some() { None } else { c.setting })
            .and_then(|x| crate::device::ProfileParams::from_slice(&x).ok())
            .map(crate::device::DeviceCommand::Assist)
    }
}

/// The default journal file name.
pub const DEFAULT_JOURNAL: &str = "hilbo-session.sqlite";

/// Whether `path` holds a journal already.
pub fn journal_exists(path: &Path) -> bool {
    path.exists()
}
