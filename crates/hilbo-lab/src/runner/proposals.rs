//! The proposal service: the MAP proposal on all data and the fully
//! Bayesian (MCMC) proposal (thesis 1.4), asked for by the engine's actions
//! and answered as events.
//!
//! ```text
//! Action::RequestMapProposal { job, state }       -> Event::MapProposal { job, outcome }
//! Action::StartBackgroundProposal { job, state }  -> Event::BackgroundProposal { job, proposal }
//! Action::CancelBackgroundProposal { job }        -> the request is dropped
//! ```
//!
//! Two ways to compute, chosen by the session's clock:
//!
//! - **in session time** (the simulated clock, a file at `--speed max`):
//!   a MAP proposal is computed at once and handled before any other
//!   event, as if computed inside the engine; an MCMC proposal requested at
//!   session time `t` is computed when the session reaches
//!   `t + mcmc_compute_s` and handled before the first event at or after
//!   that time. Whether it is ready at a stop is thus decided in session
//!   time, and the session is a pure function of its inputs;
//! - **on worker threads** (a live cart, a paced file): one thread per
//!   kind computes the latest job sent to it (older queued jobs are
//!   superseded) and the loop receives the result as an event when it is
//!   done, so the loop never waits for the optimiser. A result whose job was
//!   cancelled or answered meanwhile is dropped. A worker that stops (a
//!   panic) is reported once; MAP proposals are then computed on the loop
//!   and the MCMC proposer is given up (MAP at every stop).
//!
//! When the MAP proposal is not ready at a stop, the engine waits for it:
//! the device keeps the setting it has (guard-checked when it was sent), no
//! breath is attributed, and a `proposal_late` alarm says so after
//! [`crate::engine::PROPOSAL_LATE_S`].

use std::sync::mpsc;
use std::thread::Scope;

use hilbo_core::optimizer::{OptimizerState, Proposal};
use tokio::sync::mpsc::{UnboundedReceiver, error::TryRecvError};

use super::BackgroundProposer;
use crate::engine::{Action, Event, MapOutcome};

/// What the service has for the loop.
#[derive(Debug)]
pub(crate) enum Answer {
    /// An event to journal and handle.
    Event(Event),
    /// A message for [`super::SessionHooks::notice`].
    Notice(String),
}

/// A result received from a worker (`None`: the worker is gone).
pub(crate) enum Received {
    Map(Option<(u64, MapOutcome)>),
    Mcmc(Option<(u64, Option<Proposal>)>),
}

/// A worker thread and its channels.
struct Worker<R> {
    jobs: mpsc::Sender<(u64, OptimizerState)>,
    results: UnboundedReceiver<(u64, R)>,
    submitted: Option<u64>,
}

impl<R: Send> Worker<R> {
    /// Start a thread in `scope` that computes the latest job sent until
    /// the sender is dropped.
    fn spawn<'scope>(
        scope: &'scope Scope<'scope, '_>,
        mut compute: impl FnMut(OptimizerState) -> R + Send + 'scope,
    ) -> Self
    where
        R: 'scope,
    {
        let (jobs, job_rx) = mpsc::channel::<(u64, OptimizerState)>();
        let (res_tx, results) = tokio::sync::mpsc::unbounded_channel();
        scope.spawn(move || {
            while let Ok(mut job) = job_rx.recv() {
                while let Ok(newer) = job_rx.try_recv() {
                    job = newer;
                }
                let r = compute(job.1);
                if res_tx.send((job.0, r)).is_err() {
                    return;
                }
            }
        });
        Self {
            jobs,
            results,
            submitted: None,
        }
    }

    /// Send `job` unless it was sent already (a failed send means the
    /// worker is gone, which its closed result channel reports).
    fn submit(&mut self, job: u64, state: &OptimizerState) {
        if self.submitted != Some(job) {
            self.submitted = Some(job);
            let _ = self.jobs.send((job, state.clone()));
        }
    }
}

/// The session's proposal service (see the module documentation).
pub(crate) struct ProposalService<'p> {
    /// The MCMC proposer computed in session time (no worker).
    inline: Option<&'p mut dyn BackgroundProposer>,
    /// Whether MCMC proposals are wanted at all.
    mcmc_on: bool,
    mcmc_compute_s: f64,
    /// The requested MCMC proposal: (due session time, job, state).
    mcmc: Option<(f64, u64, OptimizerState)>,
    /// The requested MAP proposal: (job, state).
    map: Option<(u64, OptimizerState)>,
    map_worker: Option<Worker<MapOutcome>>,
    mcmc_worker: Option<Worker<Option<Proposal>>>,
}

impl<'p> ProposalService<'p> {
    /// Proposals computed in session time.
    pub(crate) fn in_session_time(
        proposer: Option<&'p mut dyn BackgroundProposer>,
        mcmc_compute_s: f64,
    ) -> Self {
        Self {
            mcmc_on: proposer.is_some(),
            inline: proposer,
            mcmc_compute_s,
            mcmc: None,
            map: None,
            map_worker: None,
            mcmc_worker: None,
        }
    }

    /// Proposals computed on worker threads started in `scope`.
    pub(crate) fn on_workers(
        scope: &'p Scope<'p, '_>,
        proposer: Option<&'p mut dyn BackgroundProposer>,
    ) -> Self {
        let mcmc_on = proposer.is_some();
        let mcmc_worker = proposer.map(|p| Worker::spawn(scope, move |s| p.propose(&s)));
        Self {
            inline: None,
            mcmc_on,
            mcmc_compute_s: 0.0,
            mcmc: None,
            map: None,
            map_worker: Some(Worker::spawn(scope, MapOutcome::compute)),
            mcmc_worker,
        }
    }

    /// Take note of a request or cancellation among the engine's actions
    /// (at session time `t`).
    pub(crate) fn request(&mut self, t: f64, action: &Action) {
        match action {
            Action::StartBackgroundProposal { job, state } if self.mcmc_on => {
                self.mcmc = Some((t + self.mcmc_compute_s, *job, state.clone()));
            }
            Action::RequestMapProposal { job, state } => {
                self.map = Some((*job, state.clone()));
            }
            Action::CancelBackgroundProposal { job } => {
                if self.mcmc.as_ref().is_some_and(|m| m.1 == *job) {
                    self.mcmc = None;
                }
                if self.map.as_ref().is_some_and(|m| m.0 == *job) {
                    self.map = None;
                }
            }
            _ => {}
        }
    }

    /// An answer event (live or replayed) settles the request it names.
    pub(crate) fn answered(&mut self, event: &Event) {
        match event {
            Event::MapProposal { job, .. } if self.map.as_ref().is_some_and(|m| m.0 == *job) => {
                self.map = None;
            }
            Event::BackgroundProposal { job, .. }
                if self.mcmc.as_ref().is_some_and(|m| m.1 == *job) =>
            {
                self.mcmc = None;
            }
            _ => {}
        }
    }

    /// Send the open requests to their workers.
    pub(crate) fn submit(&mut self) {
        if let (Some(w), Some((job, state))) = (self.map_worker.as_mut(), self.map.as_ref()) {
            w.submit(*job, state);
        }
        if let (Some(w), Some((_, job, state))) = (self.mcmc_worker.as_mut(), self.mcmc.as_ref()) {
            w.submit(*job, state);
        }
    }

    /// Without a MAP worker: the requested MAP proposal, computed now.
    pub(crate) fn inline_map(&mut self) -> Option<Event> {
        if self.map_worker.is_some() {
            return None;
        }
        let (job, state) = self.map.take()?;
        Some(Event::MapProposal {
            job,
            outcome: MapOutcome::compute(state),
        })
    }

    /// In session time: the MCMC proposal due at or before session time
    /// `at`, computed now.
    pub(crate) fn due(&mut self, at: f64) -> Option<Answer> {
        if self.mcmc.as_ref().is_none_or(|m| m.0 > at) {
            return None;
        }
        let proposer = self.inline.as_mut()?;
        let (_, job, state) = self.mcmc.take()?;
        Some(match proposer.propose(&state) {
            Some(proposal) => Answer::Event(Event::BackgroundProposal { job, proposal }),
            None => cannot_compute(job),
        })
    }

    /// Whether a worker may still answer.
    pub(crate) fn has_workers(&self) -> bool {
        self.map_worker.is_some() || self.mcmc_worker.is_some()
    }

    /// Whether an MCMC proposal is being computed on a worker.
    pub(crate) fn mcmc_in_progress(&self) -> bool {
        self.mcmc_worker.is_some() && self.mcmc.is_some()
    }

    /// The next worker result (waits forever without workers; cancel-safe).
    pub(crate) async fn recv(&mut self) -> Received {
        let (map, mcmc) = (&mut self.map_worker, &mut self.mcmc_worker);
        tokio::select! {
            biased;
            r = async {
                match map {
                    Some(w) => w.results.recv().await,
                    None => std::future::pending().await,
                }
            } => Received::Map(r),
            r = async {
                match mcmc {
                    Some(w) => w.results.recv().await,
                    None => std::future::pending().await,
                }
            } => Received::Mcmc(r),
        }
    }

    /// A worker result that is ready, if any.
    pub(crate) fn try_recv(&mut self) -> Option<Received> {
        fn ready<R>(w: &mut Option<Worker<R>>) -> Option<Option<(u64, R)>> {
            match w.as_mut()?.results.try_recv() {
                Ok(r) => Some(Some(r)),
                Err(TryRecvError::Empty) => None,
                Err(TryRecvError::Disconnected) => Some(None),
            }
        }
        if let Some(r) = ready(&mut self.map_worker) {
            return Some(Received::Map(r));
        }
        ready(&mut self.mcmc_worker).map(Received::Mcmc)
    }

    /// What a worker result means for the loop: an answer to a request still
    /// open, a notice, or nothing (a stale result).
    pub(crate) fn accept(&mut self, received: Received) -> Option<Answer> {
        match received {
            Received::Map(Some((job, outcome))) => {
                if self.map.as_ref().is_none_or(|m| m.0 != job) {
                    return None;
                }
                Some(Answer::Event(Event::MapProposal { job, outcome }))
            }
            Received::Mcmc(Some((job, proposal))) => {
                if self.mcmc.as_ref().is_none_or(|m| m.1 != job) {
                    return None;
                }
                self.mcmc = None;
                Some(match proposal {
                    Some(proposal) => Answer::Event(Event::BackgroundProposal { job, proposal }),
                    None => cannot_compute(job),
                })
            }
            Received::Map(None) => {
                // The request stays open; `inline_map` answers it now.
                self.map_worker = None;
                Some(Answer::Notice(
                    "the MAP proposal worker stopped: proposals are computed on the session loop from now on".into(),
                ))
            }
            Received::Mcmc(None) => {
                self.mcmc_worker = None;
                self.mcmc = None;
                self.mcmc_on = false;
                Some(Answer::Notice(
                    "the background proposer stopped: MAP proposals from now on".into(),
                ))
            }
        }
    }
}

fn cannot_compute(job: u64) -> Answer {
    Answer::Notice(format!(
        "background proposal {job} could not be computed; MAP at the next stop"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use hilbo_core::optimizer::Optimizer;

    use crate::testing::optimizer_state as state;

    /// Proposes the state's first observation, counting calls.
    struct Echo(usize);

    impl BackgroundProposer for Echo {
        fn propose(&mut self, state: &OptimizerState) -> Option<Proposal> {
            self.0 += 1;
            let mut opt = Optimizer::from_state(state.clone()).ok()?;
            opt.ask().ok()
        }
    }

    #[test]
    fn in_session_time_mcmc_is_due_after_its_compute_time_and_map_at_once() {
        let mut echo = Echo(0);
        let mut svc = ProposalService::in_session_time(Some(&mut echo), 30.0);
        let s = state(5);
        svc.request(
            100.0,
            &Action::StartBackgroundProposal {
                job: 1,
                state: s.clone(),
            },
        );
        assert!(svc.due(129.9).is_none(), "not due before t + compute");
        match svc.due(130.0) {
            Some(Answer::Event(Event::BackgroundProposal { job: 1, .. })) => {}
            other => panic!("{other:?}"),
        }
        assert!(svc.due(1.0e9).is_none(), "delivered once");
        svc.request(140.0, &Action::RequestMapProposal { job: 2, state: s });
        assert!(matches!(
            svc.inline_map(),
            Some(Event::MapProposal { job: 2, .. })
        ));
        assert!(svc.inline_map().is_none());
        drop(svc);
        assert_eq!(echo.0, 1);
    }

    #[test]
    fn a_cancelled_request_is_not_computed_and_a_stale_result_is_dropped() {
        let mut echo = Echo(0);
        let mut svc = ProposalService::in_session_time(Some(&mut echo), 0.0);
        let s = state(5);
        svc.request(
            0.0,
            &Action::StartBackgroundProposal {
                job: 3,
                state: s.clone(),
            },
        );
        svc.request(0.0, &Action::CancelBackgroundProposal { job: 3 });
        assert!(svc.due(10.0).is_none());
        svc.request(0.0, &Action::RequestMapProposal { job: 4, state: s });
        svc.answered(&Event::MapProposal {
            job: 4,
            outcome: MapOutcome::Failed {
                message: "replayed".into(),
            },
        });
        assert!(svc.inline_map().is_none(), "answered by the journal");
        assert!(
            svc.accept(Received::Map(Some((
                9,
                MapOutcome::Failed {
                    message: "stale".into()
                }
            ))))
            .is_none()
        );
        drop(svc);
        assert_eq!(echo.0, 0);
    }

    #[test]
    fn workers_answer_as_events_and_a_lost_worker_falls_back_to_the_loop() {
        let mut echo = Echo(0);
        std::thread::scope(|scope| {
            let mut svc = ProposalService::on_workers(scope, Some(&mut echo));
            let s = state(5);
            svc.request(
                0.0,
                &Action::RequestMapProposal {
                    job: 1,
                    state: s.clone(),
                },
            );
            svc.request(0.0, &Action::StartBackgroundProposal { job: 2, state: s });
            assert!(svc.inline_map().is_none(), "a worker computes it");
            svc.submit();
            let rt = tokio::runtime::Builder::new_current_thread()
                .build()
                .expect("runtime");
            let mut got = Vec::new();
            while got.len() < 2 {
                let r = rt.block_on(svc.recv());
                if let Some(Answer::Event(e)) = svc.accept(r) {
                    svc.answered(&e);
                    got.push(e.kind().to_string());
                }
            }
            got.sort();
            assert_eq!(got, ["background_proposal", "map_proposal"]);
            assert!(!svc.mcmc_in_progress());
            // A closed worker: reported, then MAP on the loop.
            let notice = svc.accept(Received::Map(None));
            assert!(matches!(notice, Some(Answer::Notice(_))));
            svc.request(
                0.0,
                &Action::RequestMapProposal {
                    job: 5,
                    state: state(5),
                },
            );
            assert!(matches!(
                svc.inline_map(),
                Some(Event::MapProposal { job: 5, .. })
            ));
        });
        assert_eq!(echo.0, 1);
    }
}
