//! One replay of a journal: its events handed, in order, to an engine
//! built from the journaled config, each shown to an observer with the
//! actions it produced.
//!
//! ```text
//! journal --config--> Engine::new --events--> engine.handle(event) -> actions
//!                                                |
//!                     observer.before(engine, seq, event)   (may end the replay)
//!                     observer.after(engine, seq, event, actions)
//! ```
//!
//! Everything that reads a session back goes through it:
//!
//! | reader | observes |
//! |---|---|
//! | `hilbo run --resume` ([`crate::runner`]) | records the derived rows again, follows the clock and the source, the proposal requests |
//! | `hilbo replay` and the what-if ([`crate::replay`]) | the decisions and evaluations; the rule and estimator after exploration |
//! | the dashboard of a journal ([`crate::dashboard::replay_journal`]) | its model |
//! | `hilbo export` of an unfinished session ([`crate::export`]) | the summary so far, the evaluation in progress |
//!
//! The engine is deterministic (no clock, seeded randomness, proposals
//! computed beside the loop are journaled as events), so a replay reaches
//! the state the session had at its last journaled event.

use std::ops::ControlFlow;

use crate::config::{ConfigError, ExperimentConfig};
use crate::engine::{Action, Engine, EngineError, Event};
use crate::journal::{Journal, JournalError};

/// What a replay shows its events to (one required method).
pub trait ReplayObserver {
    /// Before the engine handles `event` (journal sequence number `seq`):
    /// [`ControlFlow::Break`] ends the replay before it.
    fn before(&mut self, engine: &Engine, seq: u64, event: &Event) -> ControlFlow<()> {
        let _ = (engine, seq, event);
        ControlFlow::Continue(())
    }

    /// After the engine handled `event`, with the actions it produced:
    /// [`ControlFlow::Break`] ends the replay after it.
    fn after(
        &mut self,
        engine: &Engine,
        seq: u64,
        event: &Event,
        actions: &[Action],
    ) -> ControlFlow<()>;
}

impl<F: FnMut(&Engine, &Event, &[Action])> ReplayObserver for F {
    fn after(
        &mut self,
        engine: &Engine,
        _: u64,
        event: &Event,
        actions: &[Action],
    ) -> ControlFlow<()> {
        self(engine, event, actions);
        ControlFlow::Continue(())
    }
}

/// An observer that looks at nothing (the engine's final state only).
#[derive(Debug, Default, Clone, Copy)]
pub struct Unobserved;

impl ReplayObserver for Unobserved {
    fn after(&mut self, _: &Engine, _: u64, _: &Event, _: &[Action]) -> ControlFlow<()> {
        ControlFlow::Continue(())
    }
}

/// Why a journal could not be replayed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum JournalReplayError {
    /// The journal could not be read.
    #[error("journal: {0}")]
    Journal(#[from] JournalError),
    /// The journaled config is not a valid experiment.
    #[error("the journaled config: {0}")]
    Config(#[from] ConfigError),
    /// The engine could not be built from it.
    #[error("rebuilding the engine: {0}")]
    Engine(#[from] EngineError),
}

/// Replay `events` (sequence number, event) into `engine`; returns how many
/// the engine handled.
pub fn replay_events<'a, O: ReplayObserver + ?Sized>(
    engine: &mut Engine,
    events: impl IntoIterator<Item = (u64, &'a Event)>,
    observer: &mut O,
) -> usize {
    let mut handled = 0;
    for (seq, event) in events {
        if observer.before(engine, seq, event).is_break() {
            break;
        }
        let actions = engine.handle(event);
        handled += 1;
        if observer.after(engine, seq, event, &actions).is_break() {
            break;
        }
    }
    handled
}

/// The journaled config and events of `journal`.
///
/// # Errors
/// [`JournalReplayError::Journal`].
pub fn read(
    journal: &Journal,
) -> Result<(ExperimentConfig, Vec<(u64, Event)>), JournalReplayError> {
    let config: ExperimentConfig = journal.config()?;
    let events = journal
        .events::<Event>()?
        .into_iter()
        .map(|e| (e.seq, e.event))
        .collect();
    Ok((config, events))
}

/// Replay `journal` into a fresh engine built from its journaled config,
/// showing every event to `observer`; returns the engine.
///
/// # Errors
/// [`JournalReplayError`] when the journal cannot be read or its config
/// does not build an engine.
pub fn replay<O: ReplayObserver + ?Sized>(
    journal: &Journal,
    observer: &mut O,
) -> Result<Engine, JournalReplayError> {
    let (config, events) = read(journal)?;
    let mut engine = Engine::new(config.check()?)?;
    replay_events(&mut engine, events.iter().map(|(s, e)| (*s, e)), observer);
    Ok(engine)
}
