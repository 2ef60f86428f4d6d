//! The CMA-ES protocol inside the engine (`[optimiser] kind = "cmaes"`,
//! `crate::config::OptimiserSpec`; the strategy is
//! [`hilbo_core::cmaes`]).
//!
//! ```text
//! Start -> Optimisation at once (no exploration, no break: the first generation explores)
//! each evaluation:  x = feasible(from_unit(candidate)),  measured for measurement_s,
//!                   estimate = fixed-tau (42 s) least squares of its breaths (Selinger & Donelan)
//! a full window:    CMA-ES told (to_unit(x), mu_t); after lambda of them the generation
//!                   updates the mean, the step size and the covariance (tutorial eq 41-47)
//! recommendation:   feasible(from_unit(m)), the mean after the last complete generation
//! ```
//!
//! Only an evaluation that ran its full window is told to CMA-ES: one cut by
//! the budget, skipped, stopped or held without breaths leaves its candidate
//! to be measured again (an operator override is measured and told to the
//! GP only). The GP is still told every evaluation with at least
//! `min_breaths` estimates, for the dashboard's picture and the summary's
//! cost at the recommended setting; it proposes nothing.
//!
//! The state is not journaled: it is a pure function of the seed and the
//! evaluations, so a resume or a replay of the journal, which hands the
//! engine the same events, rebuilds it and asks the same candidates.

use hilbo_core::cmaes::{CmaesError, CmaesSession};
use hilbo_core::estimate::{Estimator, EstimatorError, FixedTauLeastSquares, LeastSquaresConfig};
use hilbo_core::{Estimate, stopping::StopReason};

use super::{Action, AlarmKind, Engine, Proposer, guard_ok};
use crate::config::CmaesProtocol;

/// The CMA-ES state of a session.
#[derive(Debug, Clone)]
pub(super) struct CmaesRun {
    session: CmaesSession,
    measurement_s: f64,
    estimator: FixedTauLeastSquares,
}

impl CmaesRun {
    pub(super) fn new(protocol: &CmaesProtocol) -> Result<Self, CmaesError> {
        let estimator = FixedTauLeastSquares::new(LeastSquaresConfig::default()).map_err(|e| {
            CmaesError::BadConfig {
                field: "estimator",
                value: "least squares".into(),
                allowed: e.to_string(),
            }
        })?;
        Ok(Self {
            session: CmaesSession::new(protocol.config())?,
            measurement_s: protocol.measurement_s(),
            estimator,
        })
    }

    /// The fixed measurement of a condition (s).
    pub(super) fn measurement_s(&self) -> f64 {
        self.measurement_s
    }

    /// Generations told so far.
    pub(super) fn generation(&self) -> usize {
        self.session.strategy().generation()
    }

    /// Start a new measurement.
    pub(super) fn reset(&mut self) {
        self.estimator.reset();
    }

    /// One breath's power at `elapsed` s: the estimate, `None` while the fit
    /// needs more breaths.
    pub(super) fn update(
        &mut self,
        elapsed: f64,
        power: f64,
    ) -> Result<Option<Estimate>, EstimatorError> {
        match self.estimator.update(elapsed, power) {
            Ok(e) => Ok(Some(e)),
            Err(EstimatorError::NotEnoughData { .. }) => Ok(None),
            Err(e) => Err(e),
        }
    }
}

impl Engine {
    /// The CMA-ES candidate as the next setting (projected onto the
    /// device-feasible set; the guard checks it again when it is sent).
    pub(super) fn cmaes_next(&mut self, out: &mut Vec<Action>) {
        let Some(run) = self.cmaes.as_mut() else {
            return;
        };
        let u = run.session.candidate();
        let x = self
            .config
            .search_space()
            .from_unit(&u)
            .ok()
            .map(|x| self.config.feasible(&x).unwrap_or(x));
        match x {
            Some(x) if guard_ok(&self.config, &x) => {
                out.push(Action::ProposalMade {
                    source: Proposer::Cmaes,
                    setting: x.clone(),
                    data_age: 0,
                });
                self.next = Some((x, Proposer::Cmaes));
            }
            _ => self.alarm(
                AlarmKind::ProposalFailed,
                format!("the CMA-ES candidate {u:?} has no safe setting"),
                out,
            ),
        }
    }

    /// Tell CMA-ES a finished evaluation of its candidate, if it ran the
    /// full window.
    pub(super) fn cmaes_report(
        &mut self,
        proposer: Proposer,
        reason: StopReason,
        setting: Option<&[f64]>,
        estimate: Option<Estimate>,
        out: &mut Vec<Action>,
    ) {
        let (Some(x), Some(e)) = (setting, estimate) else {
            return;
        };
        if proposer != Proposer::Cmaes || reason != StopReason::Duration {
            return;
        }
        let Some(run) = self.cmaes.as_mut() else {
            return;
        };
        let reported = self
            .config
            .search_space()
            .to_unit(x)
            .map_err(|err| err.to_string())
            .and_then(|u| {
                let u: Vec<f64> = u.iter().map(|v| v.clamp(0.0, 1.0)).collect();
                run.session
                    .report(&u, e.mean())
                    .map_err(|err| err.to_string())
            });
        if let Err(why) = reported {
            self.alarm(
                AlarmKind::ProposalFailed,
                format!("CMA-ES could not be told the evaluation: {why}"),
                out,
            );
        }
    }

    /// The CMA-ES recommendation: the mean, as a feasible setting.
    pub(super) fn cmaes_best(&self) -> Option<Vec<f64>> {
        let run = self.cmaes.as_ref()?;
        let x = self
            .config
            .search_space()
            .from_unit(run.session.mean())
            .ok()?;
        let x = self.config.feasible(&x).unwrap_or(x);
        guard_ok(&self.config, &x).then_some(x)
    }
}

#[cfg(test)]
#[path = "cmaes_tests.rs"]
mod tests;
