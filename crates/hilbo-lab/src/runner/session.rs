//! The session loop: one loop over a breath source and a clock.
//!
//! ```text
//! breath source: the virtual subject | an external source (file:, tcp://, ...)
//! clock:         simulated (paced by --speed, or --speed max) | the cart's
//! loop:
//!   submit open proposal requests; take the workers' answers
//!   operator commands (at the session time the clock has reached)
//!   wall ticks (a live cart that is silent)
//!   the next step: the source's next breath or line, or the clock's tick,
//!     waited for on the wall clock (pacing) in slices of at most POLL
//!   -> an MCMC proposal due by then (in session time) first
//!   -> journal, engine, device, derived rows, hooks (Loop::emit)
//! ```
//!
//! # The simulated clock
//!
//! With the virtual subject, session time is the simulated clock
//! ([`SimClock`]): the session starts at 0, ticks fall every `tick_s`, and
//! the next event is the earlier of the subject's next breath (its time is
//! known before the breath is drawn) and the next tick, a breath first on a
//! tie. The wall clock only paces (`--speed`; none at `--speed max`). The
//! breath is drawn when it is due, after every event before it, so it
//! follows the device commands up to its time.
//!
//! # The cart's clock
//!
//! With an external source, session time is the cart's clock, the breath
//! timestamps ([`CartClock`]). The session starts ([`Event::Start`]) at the
//! timestamp of the first breath with a finite time, so a cart whose clock
//! was already running does not start the session with a long gap. Ticks
//! fall on the grid `t_start + k tick_s` of session time, from two places,
//! whichever comes first:
//!
//! - the cart's timestamps: before a breath at `t` that the engine admits
//!   ([`Engine::admission`]), a tick for every grid point below `t` not yet
//!   ticked (at most [`MAX_CATCH_UP_TICKS`]; a longer jump keeps the last
//!   ones; the loop ends even where `tick_s` is below the spacing of `f64`).
//!   A gap in the timestamps is thus seen as silence even in a replay at
//!   `--speed max`. A breath the engine rejects (a far-future timestamp, a
//!   jump beyond `max_breath_gap_s`, implausible gases) inserts no tick and
//!   moves neither the cart clock nor the pacing of a file; a breath that
//!   re-anchors the session clock restarts the grid at its time;
//! - for a live source (not a file), the wall clock, while the cart says
//!   nothing: the session time is extrapolated as `t_last + s * wall time
//!   since the last breath was handled`, where `s` is the speed factor
//!   (`--speed`, 1 for a real cart), and every grid point it passes is
//!   ticked. No wall ticks at `--speed max`, and none for a file, whose gaps
//!   are in its timestamps (a paced replay thus raises a silence alarm when
//!   the breath after the gap is released, at the right session time), so
//!   that a file replay is exact at any pace.
//!
//! A tick carries its grid time, so the sequence of events does not depend
//! on which of the two produced it as long as the cart keeps breathing.
//!
//! # Lines and the end of a file
//!
//! A line that is not a breath becomes an [`Event::Malformed`]. Bridge
//! connections and disconnections are shown through
//! [`SessionHooks::notice`]; a live cart file changing under its reader is
//! shown and, once the session has started, journaled as an
//! [`Event::SourceChanged`]. A file replay ends the session when the file
//! ends: if the engine is not done, an operator [`OperatorCommand::Stop`]
//! is journaled at the last session time. A live source does not end; the
//! session ends with the budget or an operator stop.
//!
//! # Proposals
//!
//! The simulated clock and a file at `--speed max` compute proposals in
//! session time; a live cart and a paced file on worker threads (see
//! [`super::proposals`]).
//!
//! # Resume
//!
//! The journal is replayed into a fresh engine ([`Loop::replay`]); the
//! clock and the source follow the replayed events: the virtual subject
//! draws each journaled breath again (and checks its time), a file skips the
//! lines already journaled (each breath or malformed line is one event), a
//! TCP bridge simply reconnects (breaths it sends again are rejected as
//! duplicate or backwards by the filter).

use std::collections::VecDeque;
use std::path::PathBuf;
use std::time::Duration;

use tokio::time::Instant;

use crate::clock::{CartClock, CartStep, SimClock, Speed};
use crate::engine::{Admission, Engine, Event, MAX_CART_TIME_S, OperatorCommand, Phase};
use crate::source::{ExternalSource, SourceItem, SourceSpec};

use super::{Effects, Loop, RunError, SessionHooks, clock_time};

/// The longest wall-clock wait between two polls of the operator.
pub const POLL: Duration = Duration::from_millis(50);

/// Most ticks inserted before one breath (a jump in the cart's clock).
pub const MAX_CATCH_UP_TICKS: usize = 200;

/// Where the breaths come from.
pub(super) enum Breaths {
    /// The virtual subject (the stream itself is [`Loop::stream`], since it
    /// follows the device commands).
    Virtual {
        /// The journal, for a resume error.
        journal: PathBuf,
    },
    /// An external source, opened when the loop starts.
    External(External),
}

/// An external source and what the loop keeps about it.
pub(super) struct External {
    spec: SourceSpec,
    source: Option<ExternalSource>,
    /// A file: paced and ended here, resumed by skipping lines.
    is_file: bool,
    /// Lines to skip on resume (breaths and malformed lines journaled).
    skip: u64,
    /// Items read but not yet due (a file), with the wall time they are due.
    held: VecDeque<(SourceItem, Option<Instant>)>,
    ended: bool,
}

impl Breaths {
    /// An external source. A file is paced by the loop, not by the source,
    /// so that a resume can skip the journaled lines at once.
    pub(super) fn external(spec: &SourceSpec) -> Self {
        let is_file = matches!(spec, SourceSpec::File(_));
        let spec = match spec {
            SourceSpec::File(c) => SourceSpec::File(c.clone().with_pacing(Speed::Max)),
            other => other.clone(),
        };
        Breaths::External(External {
            spec,
            source: None,
            is_file,
            skip: 0,
            held: VecDeque::new(),
            ended: false,
        })
    }

    /// Follow a replayed event (before the engine handles it).
    fn replayed(&mut self, fx: &mut Effects<'_>, ev: &Event) -> Result<(), RunError> {
        match (self, ev) {
            (Breaths::Virtual { journal }, Event::Breath { time_s, .. }) => {
                if let Some(stream) = fx.stream.as_mut() {
                    let b = stream.next_breath();
                    if b.time_s.to_bits() != time_s.to_bits() {
                        return Err(RunError::Resume {
                            path: journal.clone(),
                            why: format!(
                                "a journaled breath at {time_s} s, the virtual subject breathes at {} s",
                                b.time_s
                            ),
                        });
                    }
                }
            }
            (Breaths::External(x), Event::Breath { .. } | Event::Malformed { .. }) => x.skip += 1,
            _ => {}
        }
        Ok(())
    }
}

/// The session clock.
pub(super) enum Clock {
    /// The simulated clock of the virtual subject.
    Simulated(Simulated),
    /// The cart's clock of an external source.
    Cart(Cart),
}

/// The simulated clock and its tick grid.
pub(super) struct Simulated {
    clock: Option<SimClock>,
    speed: Speed,
    tick_s: f64,
    next_tick: f64,
    started: bool,
}

/// The cart's clock, its tick grid and the pacing of a file.
pub(super) struct Cart {
    tick_s: f64,
    /// Session seconds per wall second for silence (None: no wall ticks).
    wall_factor: Option<f64>,
    /// Pacing of a file replay (None: as fast as read).
    pacing: Option<f64>,
    cart: CartClock,
    started: bool,
    next_tick: f64,
    last_breath_wall: Instant,
    /// File pacing anchor: (first cart time, its wall time, latest time).
    schedule: Option<(f64, Instant, f64)>,
}

impl Clock {
    /// The simulated clock.
    pub(super) fn simulated(speed: Speed, tick_s: f64) -> Self {
        let tick_s = tick_s.max(0.1);
        Clock::Simulated(Simulated {
            clock: None,
            speed,
            tick_s,
            next_tick: tick_s,
            started: false,
        })
    }

    /// The cart's clock; `is_file`: the breaths are paced by `speed` and
    /// the wall clock inserts no ticks; otherwise `speed` is how fast the
    /// cart runs, for silence.
    pub(super) fn cart(speed: Speed, tick_s: f64, is_file: bool) -> Self {
        let factor = match speed {
            Speed::Factor(f) => Some(f.get()),
            Speed::Max => None,
        };
        Clock::Cart(Cart {
            tick_s: tick_s.max(0.1),
            wall_factor: if is_file { None } else { factor },
            pacing: if is_file { factor } else { None },
            cart: CartClock::new(),
            started: false,
            next_tick: f64::INFINITY,
            last_breath_wall: Instant::now(),
            schedule: None,
        })
    }

    /// Follow a replayed event (before the engine handles it).
    fn replayed(&mut self, engine: &Engine, ev: &Event) {
        match self {
            Clock::Simulated(s) => match ev {
                Event::Start { .. } => s.started = true,
                Event::Tick { time_s } => s.next_tick = time_s + s.tick_s,
                _ => {}
            },
            Clock::Cart(c) => match ev {
                Event::Start { time_s, .. } => {
                    c.started = true;
                    c.next_tick = time_s + c.tick_s;
                }
                Event::Tick { time_s } => c.next_tick = time_s + c.tick_s,
                Event::Breath {
                    time_s,
                    vo2_ml_min,
                    vco2_ml_min,
                } => match engine.admission(*time_s, *vo2_ml_min, *vco2_ml_min) {
                    Admission::Accepted => {
                        c.cart.observe(*time_s);
                    }
                    Admission::Reanchor { .. } => {
                        c.cart.observe(*time_s);
                        c.next_tick = time_s + c.tick_s;
                    }
                    Admission::Rejected { .. } => {}
                },
                _ => {}
            },
        }
    }

    /// The session time of an operator command taken now, before a step at
    /// `next` (session time): where the simulated clock's schedule has got
    /// to (at most `next`), else the present.
    fn command_time(&self, now: f64, next: Option<f64>) -> f64 {
        match self {
            Clock::Simulated(Simulated {
                clock: Some(clock), ..
            }) => match clock.reached_s() {
                Some(reached) => now.max(reached.min(next.unwrap_or(reached))),
                None => now,
            },
            _ => now,
        }
    }

    /// The session time at which a simulated-time proposal due by then is
    /// delivered before `event`: its scheduled time on the simulated clock,
    /// the time it moves the session clock to on the cart's.
    fn scheduled(&self, engine: &Engine, event: &Event) -> Option<f64> {
        match self {
            Clock::Simulated(_) => event.time_s(),
            Clock::Cart(_) => clock_time(engine, event),
        }
    }
}

/// What the loop does next.
enum Step {
    /// The virtual subject's next breath, at this session time.
    VirtualBreath(f64),
    /// The simulated clock's next tick.
    SimTick(f64),
    /// The first held item of an external source.
    Held,
    /// Read the external source.
    Read,
    /// The file ended.
    Ended,
}

/// Run the session to its end (or to the end of a file): the one loop.
pub(super) async fn drive(
    lp: &mut Loop<'_>,
    breaths: &mut Breaths,
    clock: &mut Clock,
    hooks: &mut dyn SessionHooks,
) -> Result<(), RunError> {
    if lp.engine.phase() == Phase::Done {
        return Ok(());
    }
    open(breaths, hooks).await?;
    if let Clock::Simulated(s) = clock {
        s.clock =
            Some(SimClock::new(lp.fx.now, s.speed).map_err(|e| RunError::Subject(e.to_string()))?);
        if !s.started {
            s.started = true;
            let start = Event::Start {
                time_s: 0.0,
                protocol: crate::engine::PROTOCOL,
                map_beside: true,
            };
            lp.emit_all(start, hooks)?;
        }
    }
    while lp.engine.phase() != Phase::Done {
        lp.fx.proposals.submit();
        while let Some(r) = lp.fx.proposals.try_recv() {
            lp.receive(r, hooks)?;
        }
        if lp.engine.phase() == Phase::Done {
            break;
        }
        let (step, at, due) = next_step(lp, breaths, clock);
        // Operator commands, at the session time the clock has reached.
        let mut commanded = false;
        while let Some(command) = hooks.poll_command() {
            commanded = true;
            let time_s = clock.command_time(lp.fx.now, at);
            lp.emit_all(Event::Command { time_s, command }, hooks)?;
        }
        if commanded {
            continue;
        }
        wall_ticks(lp, clock, hooks)?;
        if lp.engine.phase() == Phase::Done {
            break;
        }
        // Pacing: wait for the step, in slices, taking the workers' answers.
        if let Some(due) = due {
            let now = Instant::now();
            if due > now {
                let slice = (due - now).min(POLL);
                if lp.fx.proposals.has_workers() {
                    tokio::select! {
                        biased;
                        r = lp.fx.proposals.recv() => lp.receive(r, hooks)?,
                        _ = tokio::time::sleep(slice) => {}
                    }
                } else {
                    tokio::time::sleep(slice).await;
                }
                continue;
            }
        }
        match step {
            Step::VirtualBreath(t) => {
                if let Clock::Simulated(s) = clock {
                    if let Some(c) = s.clock.as_mut() {
                        c.arrive(lp.fx.now.max(t));
                    }
                }
                lp.deliver_due(t, hooks)?;
                let Some(stream) = lp.fx.stream.as_mut() else {
                    break;
                };
                let b = stream.next_breath();
                let breath = Event::Breath {
                    time_s: b.time_s,
                    vo2_ml_min: b.vo2_ml_min,
                    vco2_ml_min: b.vco2_ml_min,
                };
                lp.emit_all(breath, hooks)?;
            }
            Step::SimTick(t) => {
                if let Clock::Simulated(s) = clock {
                    s.next_tick += s.tick_s;
                    if let Some(c) = s.clock.as_mut() {
                        c.arrive(lp.fx.now.max(t));
                    }
                }
                scheduled(lp, clock, Event::Tick { time_s: t }, hooks)?;
            }
            Step::Held => {
                if let Breaths::External(x) = breaths {
                    if let Some((item, _)) = x.held.pop_front() {
                        item_event(lp, clock, item, hooks)?;
                    }
                }
            }
            Step::Ended => {
                hooks.notice("the breath file ended: the session is stopped");
                let stop = Event::Command {
                    time_s: lp.fx.now,
                    command: OperatorCommand::Stop,
                };
                lp.emit_all(stop, hooks)?;
                break;
            }
            Step::Read => {
                let Breaths::External(x) = breaths else {
                    break;
                };
                let Some(source) = x.source.as_mut() else {
                    break;
                };
                let workers = lp.fx.proposals.has_workers();
                let item = tokio::select! {
                    biased;
                    r = lp.fx.proposals.recv(), if workers => {
                        lp.receive(r, hooks)?;
                        continue;
                    }
                    item = source.next() => item?,
                    _ = tokio::time::sleep(POLL) => continue,
                };
                match item {
                    None => x.ended = true,
                    Some(item) if x.is_file => {
                        let due = match clock {
                            Clock::Cart(c) => c.release(&lp.engine, &item),
                            Clock::Simulated(_) => None,
                        };
                        x.held.push_back((item, due));
                    }
                    Some(item) => item_event(lp, clock, item, hooks)?,
                }
            }
        }
    }
    Ok(())
}

/// Follow the replayed journal (the clock and the source).
pub(super) fn replay(
    lp: &mut Loop<'_>,
    events: &[(u64, Event)],
    breaths: &mut Breaths,
    clock: &mut Clock,
    hooks: &mut dyn SessionHooks,
) -> Result<(), RunError> {
    lp.replay(events, hooks, |engine, fx, ev| {
        clock.replayed(engine, ev);
        breaths.replayed(fx, ev)
    })?;
    if let Breaths::External(x) = breaths {
        if !x.is_file {
            x.skip = 0;
        }
    }
    if let Clock::Cart(c) = clock {
        c.last_breath_wall = Instant::now();
    }
    Ok(())
}

/// Open an external source: tell its address, skip what was journaled.
async fn open(breaths: &mut Breaths, hooks: &mut dyn SessionHooks) -> Result<(), RunError> {
    let Breaths::External(x) = breaths else {
        return Ok(());
    };
    let mut source = ExternalSource::open(&x.spec).await?;
    match &source {
        ExternalSource::Tcp(t) => hooks.notice(&format!(
            "listening for breaths on tcp://{}",
            t.local_addr()
        )),
        ExternalSource::Live(l) => hooks.notice(&match l.followed_at_open() {
            Some(file) => format!(
                "following {} ({} breath(s) already in it were written before hilbo opened it, with no setting of this run on the device, and are not used)",
                file.display(),
                l.backlog()
            ),
            None => format!("waiting for the cart to write to {}", x.spec),
        }),
        _ => {}
    }
    while x.skip > 0 {
        match source.next().await? {
            Some(SourceItem::Breath { .. } | SourceItem::Malformed { .. }) => x.skip -= 1,
            Some(_) => {}
            None => break,
        }
    }
    x.source = Some(source);
    Ok(())
}

/// The next step, its session time and the wall time it is due (`None`:
/// now).
fn next_step(
    lp: &Loop<'_>,
    breaths: &Breaths,
    clock: &Clock,
) -> (Step, Option<f64>, Option<Instant>) {
    match (breaths, clock) {
        (Breaths::Virtual { .. }, Clock::Simulated(s)) => {
            let tb = lp
                .fx
                .stream
                .as_ref()
                .map_or(f64::INFINITY, |s| s.peek_time());
            let (step, t) = if tb <= s.next_tick {
                (Step::VirtualBreath(tb), tb)
            } else {
                (Step::SimTick(s.next_tick), s.next_tick)
            };
            let due = s.clock.as_ref().and_then(|c| c.deadline(lp.fx.now.max(t)));
            (step, Some(t), due)
        }
        (Breaths::External(x), _) => match x.held.front() {
            Some((item, due)) => {
                let t = match item {
                    SourceItem::Breath { time_s, .. } => Some(*time_s),
                    _ => None,
                };
                (Step::Held, t, *due)
            }
            None if x.ended => (Step::Ended, None, None),
            None => (Step::Read, None, None),
        },
        // The virtual subject always runs on the simulated clock.
        (Breaths::Virtual { .. }, Clock::Cart(_)) => (Step::Ended, None, None),
    }
}

/// Emit `event` after a simulated-time proposal due by its scheduled time.
fn scheduled(
    lp: &mut Loop<'_>,
    clock: &Clock,
    event: Event,
    hooks: &mut dyn SessionHooks,
) -> Result<(), RunError> {
    if let Some(t) = clock.scheduled(&lp.engine, &event) {
        lp.deliver_due(t, hooks)?;
    }
    lp.emit_all(event, hooks)
}

/// One item of an external source, on the cart's clock.
fn item_event(
    lp: &mut Loop<'_>,
    clock: &mut Clock,
    item: SourceItem,
    hooks: &mut dyn SessionHooks,
) -> Result<(), RunError> {
    match item {
        SourceItem::Breath {
            time_s,
            vo2_ml_min,
            vco2_ml_min,
            ..
        } => {
            let Clock::Cart(c) = clock else {
                return Ok(());
            };
            // Only a breath the engine admits moves the clocks (the
            // session's, the cart's, the tick grid): a rejected one, a
            // far-future timestamp above all, inserts no tick.
            let admitted = if !c.started {
                let start = time_s.is_finite() && time_s.abs() <= MAX_CART_TIME_S;
                if start {
                    c.started = true;
                    c.next_tick = time_s + c.tick_s;
                    let start = Event::Start {
                        time_s,
                        protocol: crate::engine::PROTOCOL,
                        map_beside: true,
                    };
                    scheduled(lp, clock, start, hooks)?;
                }
                start
            } else {
                match lp.engine.admission(time_s, vo2_ml_min, vco2_ml_min) {
                    Admission::Accepted => {
                        catch_up(lp, clock, time_s, hooks)?;
                        true
                    }
                    Admission::Reanchor { .. } => {
                        // The engine restarts the evaluation; the tick grid
                        // restarts at the new clock.
                        c.next_tick = time_s + c.tick_s;
                        true
                    }
                    Admission::Rejected { .. } => false,
                }
            };
            let Clock::Cart(c) = clock else {
                return Ok(());
            };
            let advanced = admitted
                && matches!(
                    c.cart.observe(time_s),
                    CartStep::First | CartStep::Forward(_)
                );
            let breath = Event::Breath {
                time_s,
                vo2_ml_min,
                vco2_ml_min,
            };
            scheduled(lp, clock, breath, hooks)?;
            // After handling: a slow step (a proposal at a stop) must not
            // count as cart silence.
            if let (true, Clock::Cart(c)) = (advanced, clock) {
                c.last_breath_wall = Instant::now();
            }
            Ok(())
        }
        SourceItem::Malformed {
            line_number,
            line,
            reason,
        } => {
            let ev = Event::Malformed {
                line,
                reason: format!("line {line_number}: {reason}"),
            };
            scheduled(lp, clock, ev, hooks)
        }
        SourceItem::Connected { peer } => {
            hooks.notice(&format!("cart bridge connected from {peer}"));
            Ok(())
        }
        SourceItem::Disconnected { peer, reason } => {
            hooks.notice(&format!("cart bridge {peer} disconnected: {reason}"));
            Ok(())
        }
        SourceItem::Changed { message } => {
            hooks.notice(&message);
            // Before the first breath there is no session to journal it
            // in; the notice is all.
            if matches!(clock, Clock::Cart(Cart { started: true, .. })) {
                scheduled(lp, clock, Event::SourceChanged { message }, hooks)?;
            }
            Ok(())
        }
    }
}

/// Ticks for the grid points below a breath at `t`: at most
/// [`MAX_CATCH_UP_TICKS`] (a longer gap keeps the last ones), and the loop
/// ends even where adding `tick_s` no longer changes the number.
fn catch_up(
    lp: &mut Loop<'_>,
    clock: &mut Clock,
    t: f64,
    hooks: &mut dyn SessionHooks,
) -> Result<(), RunError> {
    let Clock::Cart(c) = clock else {
        return Ok(());
    };
    let gap = ((t - c.next_tick) / c.tick_s).floor();
    if gap > MAX_CATCH_UP_TICKS as f64 {
        c.next_tick += (gap - MAX_CATCH_UP_TICKS as f64) * c.tick_s;
    }
    let mut n = 0;
    loop {
        let Clock::Cart(c) = clock else {
            return Ok(());
        };
        if !(c.next_tick < t && lp.engine.phase() != Phase::Done && n <= MAX_CATCH_UP_TICKS) {
            return Ok(());
        }
        let tick = Event::Tick {
            time_s: c.next_tick,
        };
        c.step_grid(t);
        n += 1;
        scheduled(lp, clock, tick, hooks)?;
    }
}

/// Ticks for the grid points the wall clock has passed since the last
/// breath (a live source at a finite speed).
fn wall_ticks(
    lp: &mut Loop<'_>,
    clock: &mut Clock,
    hooks: &mut dyn SessionHooks,
) -> Result<(), RunError> {
    let Clock::Cart(c) = clock else {
        return Ok(());
    };
    let (Some(f), true) = (c.wall_factor, c.started) else {
        return Ok(());
    };
    let Some(last) = c.cart.now_s() else {
        return Ok(());
    };
    let t = last + c.last_breath_wall.elapsed().as_secs_f64() * f;
    let mut n = 0;
    loop {
        let Clock::Cart(c) = clock else {
            return Ok(());
        };
        if !(c.next_tick <= t && lp.engine.phase() != Phase::Done && n < MAX_CATCH_UP_TICKS) {
            return Ok(());
        }
        let tick = Event::Tick {
            time_s: c.next_tick,
        };
        let before = c.next_tick;
        c.step_grid(t);
        let stuck = c.next_tick <= before;
        n += 1;
        scheduled(lp, clock, tick, hooks)?;
        if stuck {
            return Ok(());
        }
    }
}

impl Cart {
    /// The next grid point; where `tick_s` is below the spacing of `f64`
    /// at this time, the grid resumes at `limit` instead of standing still.
    fn step_grid(&mut self, limit: f64) {
        let next = self.next_tick + self.tick_s;
        self.next_tick = if next > self.next_tick {
            next
        } else {
            limit.max(self.next_tick) + self.tick_s
        };
    }

    /// When a file item is released (None: now). Only a breath the engine
    /// admits is paced: a rejected one (a far-future timestamp) is released
    /// at once, and a re-anchoring one restarts the schedule.
    fn release(&mut self, engine: &Engine, item: &SourceItem) -> Option<Instant> {
        let (
            SourceItem::Breath {
                time_s,
                vo2_ml_min,
                vco2_ml_min,
                ..
            },
            Some(f),
        ) = (item, self.pacing)
        else {
            return None;
        };
        if !time_s.is_finite() {
            return None;
        }
        let admission = if self.started {
            engine.admission(*time_s, *vo2_ml_min, *vco2_ml_min)
        } else {
            Admission::Accepted
        };
        match admission {
            Admission::Rejected { .. } => return None,
            Admission::Reanchor { .. } => {
                self.schedule = Some((*time_s, Instant::now(), *time_s));
                return None;
            }
            Admission::Accepted => {}
        }
        match &mut self.schedule {
            None => {
                self.schedule = Some((*time_s, Instant::now(), *time_s));
                None
            }
            Some((t0, w0, latest)) => {
                if *time_s <= *latest {
                    return None;
                }
                *latest = *time_s;
                w0.checked_add(Duration::from_secs_f64(((*time_s - *t0) / f).min(1.0e7)))
            }
        }
    }
}
