//! The virtual-subject runner: session time is a simulated clock.
//!
//! ```text
//! next event = earliest of { next virtual breath, next tick, background proposal due }
//!   -> pace on the wall clock (t / speed; none at --speed max)
//!   -> journal, engine, device, derived rows (see the parent module)
//! ```
//!
//! Ticks fall every `tick_s` of session time. A background (fully Bayesian)
//! proposal requested at session time `t` is computed synchronously and
//! delivered as an event at `t + mcmc_compute_s`, so whether it is ready at
//! a stop is decided in simulated time and a run is a pure function of its
//! seed. On `--resume` the virtual breaths are regenerated as the journal is
//! replayed (they are a pure function of the seed and the device history),
//! and every replayed breath is checked against the regenerated one.

use std::time::Instant;

use crate::clock::Speed;
use crate::config::ExperimentConfig;
use crate::engine::{Engine, Event, OperatorCommand, Phase, Summary};
use crate::virtual_source::{VirtualBreaths, VirtualConfig};

use super::{BackgroundProposer, Loop, RunError, RunOptions, SessionHooks, open_journal};

/// Run a session on the virtual subject. `hooks` see every event with the
/// engine after handling it and the actions it produced (progress lines, the
/// dashboard), and may inject operator commands.
///
/// # Errors
/// [`RunError`] for a bad config, a journal, device or resume failure.
pub fn run_virtual(
    config: ExperimentConfig,
    options: &RunOptions,
    mut proposer: Option<&mut dyn BackgroundProposer>,
    hooks: &mut dyn SessionHooks,
) -> Result<Summary, RunError> {
    let (config, journal, replay) = open_journal(config, options)?;
    let checked = config.check()?;
    let stream = match &options.subject {
        Some(stream) => stream.clone(),
        None => {
            let mut vc = VirtualConfig::new(checked.seed());
            vc.tau_s = 42.0;
            VirtualBreaths::new(vc, checked.space())
                .map_err(|e| RunError::Subject(e.to_string()))?
        }
    };
    let device = options.device.open(checked.guard().clone())?;
    let engine = Engine::new(checked)?;
    let mut lp = Loop::new(engine, Some(stream), device, journal, proposer.is_some());
    let tick_s = options.tick_s.max(0.1);
    let mut next_tick = tick_s;
    let resumed = !replay.is_empty();
    let path = options.journal.clone().unwrap_or_default();
    lp.replay(&replay, hooks, |lp, ev| {
        match ev {
            Event::Breath { time_s, .. } => {
                if let Some(stream) = lp.stream.as_mut() {
                    let b = stream.next_breath();
                    if b.time_s.to_bits() != time_s.to_bits() {
                        return Err(RunError::Resume {
                            path: path.clone(),
                            why: format!(
                                "a journaled breath at {time_s} s, the virtual subject breathes at {} s",
                                b.time_s
                            ),
                        });
                    }
                }
            }
            Event::Tick { time_s } => next_tick = time_s + tick_s,
            _ => {}
        }
        Ok(())
    })?;
    if resumed && lp.engine.phase() != Phase::Done {
        lp.resend_current(hooks);
    }
    let wall0 = Instant::now();
    let t0 = lp.now;
    let mut first = !resumed;
    while lp.engine.phase() != Phase::Done {
        let event = if first {
            first = false;
            Event::Start {
                time_s: 0.0,
                protocol: crate::engine::PROTOCOL,
                map_beside: true,
            }
        } else if let Some(command) = hooks.poll_command() {
            Event::Command {
                time_s: lp.now,
                command,
            }
        } else if !lp.follow_ups.is_empty() {
            lp.follow_ups.remove(0)
        } else {
            let tb = lp.stream.as_ref().map_or(f64::INFINITY, |s| s.peek_time());
            match lp.pending.take() {
                Some((td, job, state)) if td <= tb.min(next_tick) => {
                    let p = proposer.as_mut().and_then(|p| p.propose(&state));
                    match p {
                        Some(proposal) => Event::BackgroundProposal { job, proposal },
                        None => continue,
                    }
                }
                other => {
                    lp.pending = other;
                    match lp.stream.as_mut() {
                        Some(s) if tb <= next_tick => {
                            let b = s.next_breath();
                            Event::Breath {
                                time_s: b.time_s,
                                vo2_ml_min: b.vo2_ml_min,
                                vco2_ml_min: b.vco2_ml_min,
                            }
                        }
                        _ => {
                            let e = Event::Tick { time_s: next_tick };
                            next_tick += tick_s;
                            e
                        }
                    }
                }
            }
        };
        let due = event.time_s().map_or(lp.now, |t| lp.now.max(t));
        let event = match pace(options.speed, wall0, due - t0, hooks) {
            // A command arrived while waiting: it happens at the session
            // time the wall clock has reached, and the event waited for
            // comes after it.
            Some((command, waited_s)) => {
                lp.follow_ups.insert(0, event);
                Event::Command {
                    time_s: lp.now.max(t0 + waited_s),
                    command,
                }
            }
            None => event,
        };
        lp.emit(event, hooks)?;
    }
    lp.finish(options.journal.as_deref())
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
