//! The next setting (thesis 1.4): the fully Bayesian (MCMC) proposal if it
//! arrived for this evaluation, otherwise the MAP proposal on all data,
//! asked for as an action and answered as an event so the loop never waits
//! on the optimiser.

use hilbo_core::optimizer::Proposal;

use super::{Action, AlarmKind, Engine, MapOutcome, Phase, Proposer, guard_ok};

impl Engine {
    /// Choose the next setting: the background proposal if it arrived and is
    /// usable, else MAP, else the incumbent.
    pub(super) fn choose_next(&mut self, out: &mut Vec<Action>) {
        if self.cmaes.is_some() {
            return self.cmaes_next(out);
        }
        let n_obs = self.optimizer.observations().len();
        if let Some(job) = self.pending_job.take() {
            if let Some(mut p) = self.background.take() {
                if let Some(x) = self.config.feasible(&p.x) {
                    p.x = x;
                }
                if guard_ok(&self.config, &p.x) {
                    let age = n_obs.saturating_sub(p.observations);
                    out.push(Action::ProposalMade {
                        source: Proposer::Mcmc,
                        setting: p.x.clone(),
                        data_age: age,
                    });
                    self.next = Some((p.x, Proposer::Mcmc));
                    return;
                }
                self.alarm(
                    AlarmKind::ProposalFailed,
                    "the background proposal is outside the safe bounds; using MAP".into(),
                    out,
                );
            } else {
                out.push(Action::CancelBackgroundProposal { job });
            }
        }
        if self.map_beside {
            if self.map_job.is_none() {
                self.job += 1;
                self.map_job = Some((self.job, self.time_s, false));
                out.push(Action::RequestMapProposal {
                    job: self.job,
                    state: self.optimizer.state(),
                });
            }
            return;
        }
        let asked = self.optimizer.ask().map_err(|e| e.to_string());
        self.take_map_proposal(asked, out);
    }

    /// The MAP proposal computed beside the loop: adopt its fit, take it
    /// (as [`Self::choose_next`] takes an inline one) and start the
    /// evaluation that waited for it.
    pub(super) fn on_map_proposal(
        &mut self,
        job: u64,
        outcome: &MapOutcome,
        out: &mut Vec<Action>,
    ) {
        if self.map_job.is_none_or(|(j, _, _)| j != job) {
            return;
        }
        self.map_job = None;
        let asked = match outcome {
            MapOutcome::Proposed { proposal, fit } => match self.optimizer.adopt_fit(fit.clone()) {
                Ok(()) => Ok(proposal.clone()),
                Err(e) => Err(e.to_string()),
            },
            MapOutcome::Failed { message } => Err(message.clone()),
        };
        if self.phase != Phase::Optimisation || self.current.is_some() {
            // An operator override started an evaluation meanwhile: the
            // proposal is kept for the next stop.
            if let Ok(p) = asked {
                self.take_map_proposal(Ok(p), out);
            }
            return;
        }
        self.take_map_proposal(asked, out);
        self.start_optimisation_evaluation(out);
    }

    /// Take a MAP proposal (or its failure) as the next setting: projected
    /// onto the device-feasible set and guard-checked, else the incumbent.
    pub(super) fn take_map_proposal(
        &mut self,
        asked: Result<Proposal, String>,
        out: &mut Vec<Action>,
    ) {
        let asked = asked.map(|mut p| {
            if let Some(x) = self.config.feasible(&p.x) {
                p.x = x;
            }
            p
        });
        match asked {
            Ok(p) if guard_ok(&self.config, &p.x) => {
                out.push(Action::ProposalMade {
                    source: Proposer::Map,
                    setting: p.x.clone(),
                    data_age: 0,
                });
                self.next = Some((p.x, Proposer::Map));
            }
            other => {
                let why = match other {
                    Err(e) => e,
                    Ok(_) => "the MAP proposal is outside the safe bounds".into(),
                };
                let fallback = self
                    .optimizer
                    .incumbent()
                    .map(|i| i.x)
                    .ok()
                    .filter(|x| guard_ok(&self.config, x))
                    .or_else(|| self.config.exploration().first().cloned());
                self.alarm(
                    AlarmKind::ProposalFailed,
                    format!("no proposal ({why}); measuring the incumbent again"),
                    out,
                );
                if let Some(x) = fallback {
                    out.push(Action::ProposalMade {
                        source: Proposer::Fallback,
                        setting: x.clone(),
                        data_age: 0,
                    });
                    self.next = Some((x, Proposer::Fallback));
                }
            }
        }
    }
}
