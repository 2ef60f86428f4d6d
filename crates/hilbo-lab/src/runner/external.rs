//! The external-source runner: a cart bridge over TCP or a file replay.
//!
//! # Session clock
//!
//! Session time is the cart's clock, the breath timestamps
//! ([`CartClock`]). The session starts ([`Event::Start`]) at the timestamp
//! of the first breath with a finite time, so a cart whose clock was already
//! running does not start the session with a long gap. A recorded or
//! simulated cart may run faster than real time: nothing in the engine
//! waits on the wall clock.
//!
//! # Ticks and silence
//!
//! Ticks fall on the grid `t_start + k tick_s` of session time, from two
//! places, whichever comes first:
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
//! - for a TCP source, the wall clock, while the cart says nothing: the
//!   session time is extrapolated as `t_last + s * wall time since the last
//!   breath was handled`, where `s` is the speed factor (`--speed`, 1 for a
//!   real cart), and every grid point it passes is ticked. No wall ticks at
//!   `--speed max`, and none for a file, whose gaps are in its timestamps
//!   (a paced replay thus raises a silence alarm when the breath after the
//!   gap is released, at the right session time), so that a file replay is
//!   exact at any pace.
//!
//! Either way a tick carries its grid time, so the sequence of events does
//! not depend on which of the two produced it as long as the cart keeps
//! breathing; a real silence (no breath for `silence_s`) raises the engine's
//! "cart silent" alarm with zero assistance, and the evaluation restarts
//! when breaths return.
//!
//! # Lines
//!
//! A line that is not a breath becomes an [`Event::Malformed`] (journaled,
//! counted). Every breath goes to the engine, whose breath filter rejects a
//! NaN, an implausible gas value or ratio, a duplicate or backwards time with
//! a reason (journaled in the `breaths` table). Bridge connections and
//! disconnections are shown through [`SessionHooks::notice`].
//!
//! # End of a file
//!
//! A file replay ends the session when the file ends: if the engine is not
//! done yet, an operator [`OperatorCommand::Stop`] is journaled at the last
//! session time (the running evaluation is finished and told if it has
//! enough breaths, the summary is built). A TCP source does not end; the
//! session ends with the budget or an operator stop.
//!
//! # Background proposals
//!
//! With `--speed max` a file replay runs under the simulated-time rule of
//! the virtual runner: the proposal requested at session time `t` is
//! computed at once and delivered before the first event at or after
//! `t + mcmc_compute_s`, so the replay is exact. Otherwise (a live cart, a
//! paced replay) the proposal is computed on a worker thread and delivered as
//! an [`Event::BackgroundProposal`] when it is done; it is journaled, so a
//! resume replays it where it happened.
//!
//! # Resume
//!
//! The journal is replayed into a fresh engine, the device gets the command
//! the engine believes is current, and the session continues with the
//! source. A file replay skips the lines already journaled (each breath or
//! malformed line is one event), so a killed replay resumes where it was;
//! a TCP bridge simply reconnects (breaths it sends again are rejected as
//! duplicate or backwards by the filter).

use std::collections::VecDeque;
use std::sync::mpsc;
use std::time::{Duration, Instant};

use hilbo_core::optimizer::{OptimizerState, Proposal};

use crate::clock::{CartClock, CartStep, Speed};
use crate::config::ExperimentConfig;
use crate::engine::{
    Admission, Engine, Event, MAX_CART_TIME_S, MapOutcome, OperatorCommand, Phase, Summary,
};
use crate::source::{ExternalSource, SourceItem, SourceSpec};

use super::{
    BackgroundProposer, Loop, RunError, RunOptions, SessionHooks, clock_time, open_journal,
};

/// The longest wall-clock wait between two polls of the operator.
pub const POLL: Duration = Duration::from_millis(50);

/// Most ticks inserted before one breath (a jump in the cart's clock).
pub const MAX_CATCH_UP_TICKS: usize = 200;

type JobTx = mpsc::Sender<(u64, OptimizerState)>;
type ResultRx = tokio::sync::mpsc::UnboundedReceiver<(u64, Option<Proposal>)>;

/// Run a session whose breaths come from a cart bridge (TCP) or a file
/// replay (see the module documentation). `hooks` see every event (replayed
/// ones with `live = false`), are polled for operator commands at least
/// every 50 ms of wall time, and are told the TCP address the source
/// listens on (`listening for breaths on tcp://...`).
///
/// # Errors
/// [`RunError`] for a bad config, a journal, device, source or resume
/// failure; [`RunError::Source`] with [`crate::source::SourceError::NotExternal`]
/// for [`SourceSpec::Virtual`].
pub fn run_external(
    config: ExperimentConfig,
    options: &RunOptions,
    source: &SourceSpec,
    proposer: Option<&mut dyn BackgroundProposer>,
    hooks: &mut dyn SessionHooks,
) -> Result<Summary, RunError> {
    if matches!(source, SourceSpec::Virtual) {
        return Err(crate::source::SourceError::NotExternal.into());
    }
    let (config, journal, replay) = open_journal(config, options)?;
    let checked = config.check()?;
    let device = options.device.open(checked.guard().clone())?;
    let engine = Engine::new(checked)?;
    let is_file = matches!(source, SourceSpec::File(_));
    let simulated_background = is_file && options.speed == Speed::Max;
    let mut lp = Loop::new(engine, None, device, journal, proposer.is_some());
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(RunError::Runtime)?;
    // A file is paced here, not by the source, so that a resume can skip the
    // journaled lines at once.
    let source = match source {
        SourceSpec::File(c) => SourceSpec::File(c.clone().with_pacing(Speed::Max)),
        other => other.clone(),
    };
    let mut state = State::new(options, is_file);
    // A live session computes MAP proposals on a worker thread, so the loop
    // keeps reading and journaling breaths while the optimiser works; a
    // file at full speed computes them at once (exact replay).
    lp.map_worker = !simulated_background;
    state.replay(&mut lp, &replay, hooks)?;
    lp.drain_follow_ups(hooks)?;
    std::thread::scope(|scope| {
        if lp.map_worker {
            let (job_tx, job_rx) = mpsc::channel::<(u64, OptimizerState)>();
            let (res_tx, res_rx) = tokio::sync::mpsc::unbounded_channel();
            scope.spawn(move || map_worker(job_rx, res_tx));
            state.map = Some(MapWorker {
                jobs: job_tx,
                results: res_rx,
                submitted: None,
            });
        }
        let r = run_with(
            &mut state,
            &mut lp,
            &rt,
            &source,
            proposer,
            simulated_background,
            hooks,
        );
        // Dropping the job sender ends the worker.
        state.map = None;
        r
    })?;
    lp.finish(options.journal.as_deref())
}

/// The source loop with the background (MCMC) proposer, if any.
fn run_with(
    state: &mut State,
    lp: &mut Loop,
    rt: &tokio::runtime::Runtime,
    source: &SourceSpec,
    proposer: Option<&mut dyn BackgroundProposer>,
    simulated_background: bool,
    hooks: &mut dyn SessionHooks,
) -> Result<(), RunError> {
    match proposer {
        Some(p) if !simulated_background => std::thread::scope(|scope| {
            let (job_tx, job_rx) = mpsc::channel::<(u64, OptimizerState)>();
            let (res_tx, res_rx) = tokio::sync::mpsc::unbounded_channel();
            scope.spawn(move || worker(p, job_rx, res_tx));
            let mut bg = Background::Worker {
                jobs: job_tx,
                results: res_rx,
                submitted: None,
            };
            let r = rt.block_on(state.run(lp, source, &mut bg, hooks));
            if lp.pending.is_some() {
                hooks.notice("waiting for the background proposal in progress to finish");
            }
            drop(bg);
            r
        }),
        Some(p) => {
            let mut bg = Background::Simulated(p);
            rt.block_on(state.run(lp, source, &mut bg, hooks))
        }
        None => rt.block_on(state.run(lp, source, &mut Background::None, hooks)),
    }
}

/// Compute MAP proposals for the latest job sent (older queued jobs are
/// superseded) until the sender is dropped.
fn map_worker(
    jobs: mpsc::Receiver<(u64, OptimizerState)>,
    results: tokio::sync::mpsc::UnboundedSender<(u64, MapOutcome)>,
) {
    while let Ok(mut job) = jobs.recv() {
        while let Ok(newer) = jobs.try_recv() {
            job = newer;
        }
        let outcome = MapOutcome::compute(job.1);
        if results.send((job.0, outcome)).is_err() {
            return;
        }
    }
}

/// The MAP proposal worker of a live session.
struct MapWorker {
    jobs: JobTx,
    results: tokio::sync::mpsc::UnboundedReceiver<(u64, MapOutcome)>,
    submitted: Option<u64>,
}

/// Compute proposals for the latest job sent (older queued jobs are
/// superseded) until the sender is dropped.
fn worker(
    proposer: &mut dyn BackgroundProposer,
    jobs: mpsc::Receiver<(u64, OptimizerState)>,
    results: tokio::sync::mpsc::UnboundedSender<(u64, Option<Proposal>)>,
) {
    while let Ok(mut job) = jobs.recv() {
        while let Ok(newer) = jobs.try_recv() {
            job = newer;
        }
        let p = proposer.propose(&job.1);
        if results.send((job.0, p)).is_err() {
            return;
        }
    }
}

enum Background<'a> {
    None,
    /// Computed at once, delivered at `t + mcmc_compute_s` session time.
    Simulated(&'a mut dyn BackgroundProposer),
    /// Computed on a worker thread.
    Worker {
        jobs: JobTx,
        results: ResultRx,
        submitted: Option<u64>,
    },
}

struct State {
    tick_s: f64,
    /// Session seconds per wall second for silence (None: no wall ticks,
    /// `--speed max` or a file).
    wall_factor: Option<f64>,
    /// Pacing of a file replay (None: as fast as read).
    pacing: Option<f64>,
    is_file: bool,
    cart: CartClock,
    started: bool,
    next_tick: f64,
    last_breath_wall: Instant,
    /// File lines to skip on resume (breaths and malformed lines journaled).
    skip: u64,
    /// File pacing anchor: (first cart time, its wall time, latest time).
    schedule: Option<(f64, Instant, f64)>,
    /// An item read but not yet due.
    held: VecDeque<(SourceItem, Option<Instant>)>,
    /// The MAP proposal worker (a live session).
    map: Option<MapWorker>,
}

impl State {
    fn new(options: &RunOptions, is_file: bool) -> Self {
        let factor = match options.speed {
            Speed::Factor(f) => Some(f.get()),
            Speed::Max => None,
        };
        Self {
            tick_s: options.tick_s.max(0.1),
            // A file's gaps are in its timestamps: no wall ticks, so a
            // replay is exact at any pace.
            wall_factor: if is_file { None } else { factor },
            pacing: if is_file { factor } else { None },
            is_file,
            cart: CartClock::new(),
            started: false,
            next_tick: f64::INFINITY,
            last_breath_wall: Instant::now(),
            skip: 0,
            schedule: None,
            held: VecDeque::new(),
            map: None,
        }
    }

    fn replay(
        &mut self,
        lp: &mut Loop,
        events: &[(u64, Event)],
        hooks: &mut dyn SessionHooks,
    ) -> Result<(), RunError> {
        let tick_s = self.tick_s;
        lp.replay(events, hooks, |lp, ev| {
            match ev {
                Event::Start { time_s, .. } => {
                    self.started = true;
                    self.next_tick = time_s + tick_s;
                }
                Event::Tick { time_s } => self.next_tick = time_s + tick_s,
                Event::Breath {
                    time_s,
                    vo2_ml_min,
                    vco2_ml_min,
                } => {
                    match lp.engine.admission(*time_s, *vo2_ml_min, *vco2_ml_min) {
                        Admission::Accepted => {
                            self.cart.observe(*time_s);
                        }
                        Admission::Reanchor { .. } => {
                            self.cart.observe(*time_s);
                            self.next_tick = time_s + tick_s;
                        }
                        Admission::Rejected { .. } => {}
                    }
                    self.skip += 1;
                }
                Event::Malformed { .. } => self.skip += 1,
                _ => {}
            }
            Ok(())
        })?;
        if !events.is_empty() && lp.engine.phase() != Phase::Done {
            lp.resend_current(hooks);
        }
        if !self.is_file {
            self.skip = 0;
        }
        self.last_breath_wall = Instant::now();
        Ok(())
    }

    async fn run(
        &mut self,
        lp: &mut Loop,
        spec: &SourceSpec,
        bg: &mut Background<'_>,
        hooks: &mut dyn SessionHooks,
    ) -> Result<(), RunError> {
        if lp.engine.phase() == Phase::Done {
            return Ok(());
        }
        let mut source = ExternalSource::open(spec).await?;
        match &source {
            ExternalSource::Tcp(t) => hooks.notice(&format!(
                "listening for breaths on tcp://{}",
                t.local_addr()
            )),
            ExternalSource::Live(l) => hooks.notice(&match l.followed_at_open() {
                Some(file) => format!(
                    "following {} ({} breath(s) already in it were measured before the session and are not used)",
                    file.display(),
                    l.backlog()
                ),
                None => format!("waiting for the cart to write to {spec}"),
            }),
            _ => {}
        }
        while self.skip > 0 {
            match source.next().await? {
                Some(SourceItem::Breath { .. } | SourceItem::Malformed { .. }) => self.skip -= 1,
                Some(_) => {}
                None => break,
            }
        }
        let mut ended = false;
        while lp.engine.phase() != Phase::Done {
            self.submit(lp, bg);
            self.submit_map(lp);
            while let Some((job, outcome)) =
                self.map.as_mut().and_then(|m| m.results.try_recv().ok())
            {
                self.deliver_map(lp, bg, job, outcome, hooks)?;
            }
            if let Background::Worker { results, .. } = bg {
                while let Ok((job, p)) = results.try_recv() {
                    self.deliver(lp, job, p, hooks)?;
                }
            }
            while let Some(command) = hooks.poll_command() {
                self.emit(
                    lp,
                    bg,
                    Event::Command {
                        time_s: lp.now,
                        command,
                    },
                    hooks,
                )?;
            }
            if lp.engine.phase() == Phase::Done {
                break;
            }
            self.wall_ticks(lp, bg, hooks)?;
            if ended {
                // The file ended: finish the session.
                hooks.notice("the breath file ended: the session is stopped");
                let stop = Event::Command {
                    time_s: lp.now,
                    command: OperatorCommand::Stop,
                };
                self.emit(lp, bg, stop, hooks)?;
                break;
            }
            // A held file item that is due.
            if let Some((_, due)) = self.held.front() {
                let now = Instant::now();
                match due {
                    Some(at) if *at > now => {
                        tokio::time::sleep((*at - now).min(POLL)).await;
                    }
                    _ => {
                        if let Some((item, _)) = self.held.pop_front() {
                            self.item(lp, bg, item, hooks)?;
                        }
                    }
                }
                continue;
            }
            let worker_alive = matches!(bg, Background::Worker { .. });
            let map_alive = self.map.is_some();
            let next = tokio::select! {
                biased;
                r = async {
                    match self.map.as_mut() {
                        Some(m) => m.results.recv().await,
                        None => None,
                    }
                }, if map_alive => {
                    match r {
                        Some((job, outcome)) => self.deliver_map(lp, bg, job, outcome, hooks)?,
                        // The worker is gone (it panicked): compute MAP
                        // proposals on the loop from now on.
                        None => {
                            hooks.notice("the MAP proposal worker stopped: proposals are computed on the session loop from now on");
                            self.map = None;
                            lp.map_worker = false;
                            if let Some(m) = lp.map_request.as_ref() {
                                lp.follow_ups.insert(0, Event::MapProposal {
                                    job: m.0,
                                    outcome: MapOutcome::compute(m.1.clone()),
                                });
                                lp.map_request = None;
                                lp.drain_follow_ups(hooks)?;
                            }
                        }
                    }
                    continue;
                }
                r = async {
                    match bg {
                        Background::Worker { results, .. } => results.recv().await,
                        _ => None,
                    }
                }, if worker_alive => {
                    match r {
                        Some((job, p)) => self.deliver(lp, job, p, hooks)?,
                        // The worker is gone (a closed channel answers at
                        // once, so waiting on it again would spin): MAP
                        // proposals from now on.
                        None => {
                            hooks.notice(
                                "the background proposer stopped: MAP proposals from now on",
                            );
                            lp.pending = None;
                            *bg = Background::None;
                        }
                    }
                    continue;
                }
                item = source.next() => item?,
                _ = tokio::time::sleep(POLL) => continue,
            };
            match next {
                None => ended = true,
                Some(item) if self.is_file => {
                    let due = self.release(&lp.engine, &item);
                    self.held.push_back((item, due));
                }
                Some(item) => self.item(lp, bg, item, hooks)?,
            }
        }
        Ok(())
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

    fn item(
        &mut self,
        lp: &mut Loop,
        bg: &mut Background<'_>,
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
                // Only a breath the engine admits moves the clocks (the
                // session's, the cart's, the tick grid): a rejected one, a
                // far-future timestamp above all, inserts no tick.
                let admitted = if !self.started {
                    let start = time_s.is_finite() && time_s.abs() <= MAX_CART_TIME_S;
                    if start {
                        self.started = true;
                        self.next_tick = time_s + self.tick_s;
                        self.emit(
                            lp,
                            bg,
                            Event::Start {
                                time_s,
                                protocol: crate::engine::PROTOCOL,
                                map_beside: true,
                            },
                            hooks,
                        )?;
                    }
                    start
                } else {
                    match lp.engine.admission(time_s, vo2_ml_min, vco2_ml_min) {
                        Admission::Accepted => {
                            self.catch_up(lp, bg, time_s, hooks)?;
                            true
                        }
                        Admission::Reanchor { .. } => {
                            // The engine restarts the evaluation; the tick
                            // grid restarts at the new clock.
                            self.next_tick = time_s + self.tick_s;
                            true
                        }
                        Admission::Rejected { .. } => false,
                    }
                };
                let advanced = admitted
                    && matches!(
                        self.cart.observe(time_s),
                        CartStep::First | CartStep::Forward(_)
                    );
                let breath = Event::Breath {
                    time_s,
                    vo2_ml_min,
                    vco2_ml_min,
                };
                self.emit(lp, bg, breath, hooks)?;
                // After handling: a slow step (a proposal at a stop) must not
                // count as cart silence.
                if advanced {
                    self.last_breath_wall = Instant::now();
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
                self.emit(lp, bg, ev, hooks)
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
                // Before the first breath there is no session to journal
                // it in; the notice is all.
                if self.started {
                    self.emit(lp, bg, Event::SourceChanged { message }, hooks)?;
                }
                Ok(())
            }
        }
    }

    /// Ticks for the grid points below a breath at `t`: at most
    /// [`MAX_CATCH_UP_TICKS`] (a longer gap keeps the last ones), and the
    /// loop ends even where adding `tick_s` no longer changes the number.
    fn catch_up(
        &mut self,
        lp: &mut Loop,
        bg: &mut Background<'_>,
        t: f64,
        hooks: &mut dyn SessionHooks,
    ) -> Result<(), RunError> {
        let gap = ((t - self.next_tick) / self.tick_s).floor();
        if gap > MAX_CATCH_UP_TICKS as f64 {
            self.next_tick += (gap - MAX_CATCH_UP_TICKS as f64) * self.tick_s;
        }
        let mut n = 0;
        while self.next_tick < t && lp.engine.phase() != Phase::Done && n <= MAX_CATCH_UP_TICKS {
            let tick = Event::Tick {
                time_s: self.next_tick,
            };
            self.step_grid(t);
            n += 1;
            self.emit(lp, bg, tick, hooks)?;
        }
        Ok(())
    }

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

    /// Ticks for the grid points the wall clock has passed since the last
    /// breath.
    fn wall_ticks(
        &mut self,
        lp: &mut Loop,
        bg: &mut Background<'_>,
        hooks: &mut dyn SessionHooks,
    ) -> Result<(), RunError> {
        let (Some(f), true) = (self.wall_factor, self.started) else {
            return Ok(());
        };
        let Some(last) = self.cart.now_s() else {
            return Ok(());
        };
        let t = last + self.last_breath_wall.elapsed().as_secs_f64() * f;
        let mut n = 0;
        while self.next_tick <= t && lp.engine.phase() != Phase::Done && n < MAX_CATCH_UP_TICKS {
            let tick = Event::Tick {
                time_s: self.next_tick,
            };
            let before = self.next_tick;
            self.step_grid(t);
            n += 1;
            self.emit(lp, bg, tick, hooks)?;
            if self.next_tick <= before {
                break;
            }
        }
        Ok(())
    }

    /// Journal and handle one event (and the device's follow-ups); a
    /// simulated-time background proposal that is due comes first.
    fn emit(
        &mut self,
        lp: &mut Loop,
        bg: &mut Background<'_>,
        event: Event,
        hooks: &mut dyn SessionHooks,
    ) -> Result<(), RunError> {
        if let (Background::Simulated(p), Some(t)) = (&mut *bg, clock_time(&lp.engine, &event)) {
            if let Some((due, job, state)) = lp.pending.take() {
                if due <= t {
                    if let Some(proposal) = p.propose(&state) {
                        lp.emit(Event::BackgroundProposal { job, proposal }, hooks)?;
                        lp.drain_follow_ups(hooks)?;
                    }
                } else {
                    lp.pending = Some((due, job, state));
                }
            }
        }
        lp.emit(event, hooks)?;
        lp.drain_follow_ups(hooks)?;
        self.submit(lp, bg);
        Ok(())
    }

    /// Send a requested MAP job to its worker.
    fn submit_map(&mut self, lp: &Loop) {
        if let (Some(m), Some((job, state))) = (self.map.as_mut(), lp.map_request.as_ref()) {
            if m.submitted != Some(*job) {
                m.submitted = Some(*job);
                let _ = m.jobs.send((*job, state.clone()));
            }
        }
    }

    /// A MAP worker's result: an event if its job is still wanted.
    fn deliver_map(
        &mut self,
        lp: &mut Loop,
        bg: &mut Background<'_>,
        job: u64,
        outcome: MapOutcome,
        hooks: &mut dyn SessionHooks,
    ) -> Result<(), RunError> {
        if lp.map_request.as_ref().is_none_or(|r| r.0 != job) {
            return Ok(());
        }
        self.emit(lp, bg, Event::MapProposal { job, outcome }, hooks)
    }

    /// Send a new background job to the worker.
    fn submit(&mut self, lp: &Loop, bg: &mut Background<'_>) {
        if let (
            Background::Worker {
                jobs, submitted, ..
            },
            Some((_, job, state)),
        ) = (bg, lp.pending.as_ref())
        {
            if *submitted != Some(*job) {
                *submitted = Some(*job);
                // A send fails only if the worker is gone; MAP takes over.
                let _ = jobs.send((*job, state.clone()));
            }
        }
    }

    /// A worker's result: an event if its job is still wanted.
    fn deliver(
        &mut self,
        lp: &mut Loop,
        job: u64,
        proposal: Option<Proposal>,
        hooks: &mut dyn SessionHooks,
    ) -> Result<(), RunError> {
        if lp.pending.as_ref().is_none_or(|p| p.1 != job) {
            return Ok(());
        }
        lp.pending = None;
        match proposal {
            Some(proposal) => {
                lp.emit(Event::BackgroundProposal { job, proposal }, hooks)?;
                lp.drain_follow_ups(hooks)
            }
            None => {
                hooks.notice(&format!(
                    "background proposal {job} could not be computed; MAP at the next stop"
                ));
                Ok(())
            }
        }
    }
}
