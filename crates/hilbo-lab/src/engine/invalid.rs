//! Invalid evaluations: the operator's [`OperatorCommand::Invalidate`]
//! (see the engine's *Invalid evaluations*), the re-measure queue and the
//! model without the invalid data.
//!
//! [`OperatorCommand::Invalidate`]: super::OperatorCommand::Invalidate

use hilbo_core::optimizer::Optimizer;
use hilbo_core::stopping::StopReason;

use super::events::check_invalid_reason;
use super::{Action, AlarmKind, Engine, Phase, Proposer};

impl Engine {
    /// Mark `evaluation` (`None`: the current one) invalid for `reason`.
    pub(super) fn on_invalidate(
        &mut self,
        evaluation: Option<usize>,
        reason: &str,
        out: &mut Vec<Action>,
    ) {
        let reason = match check_invalid_reason(reason) {
            Ok(r) => r.to_string(),
            Err(why) => return self.alarm(AlarmKind::InvalidateRefused, why, out),
        };
        let current = self.current.as_ref().map(|c| c.index);
        match (evaluation, current) {
            (None, None) => self.alarm(
                AlarmKind::InvalidateRefused,
                "no evaluation is being measured: name a finished one by its index".into(),
                out,
            ),
            (None, Some(_)) => self.invalidate_current(reason, out),
            (Some(i), Some(c)) if i == c => self.invalidate_current(reason, out),
            (Some(i), _) => self.invalidate_finished(i, reason, out),
        }
    }

    /// End the current evaluation now (as a skip), invalid; queue its
    /// setting and go on.
    fn invalidate_current(&mut self, reason: String, out: &mut Vec<Action>) {
        let Some(cur) = self.current.as_ref() else {
            return;
        };
        let (index, phase, setting, condition) =
            (cur.index, cur.phase, cur.setting.clone(), cur.condition);
        self.finish_current_as(StopReason::Skipped, Some(reason), out);
        // A CMA-ES candidate that was not measured for its full window is
        // not told to CMA-ES, which asks for it again: no second copy in the
        // re-measure queue.
        if !(self.cmaes.is_some() && phase == Phase::Optimisation) {
            self.queue_remeasure(index, phase, setting, condition);
        }
        self.advance(out);
    }

    /// Mark a finished evaluation invalid: out of the model, the
    /// exploration traces (while exploring) and the validation results;
    /// its setting queued.
    fn invalidate_finished(&mut self, index: usize, reason: String, out: &mut Vec<Action>) {
        let Some(pos) = self.evaluations.iter().position(|e| e.index == index) else {
            let why = match self.evaluations.len() {
                0 => format!("there is no finished evaluation {index} (none has finished yet)"),
                n => format!(
                    "there is no finished evaluation {index} (finished: 0..={})",
                    self.evaluations[n - 1].index
                ),
            };
            return self.alarm(AlarmKind::InvalidateRefused, why, out);
        };
        if let Some(r) = &self.evaluations[pos].invalid {
            let why = format!("evaluation {index} is already invalid ({r})");
            return self.alarm(AlarmKind::InvalidateRefused, why, out);
        }
        let e = &self.evaluations[pos];
        if self.cmaes.is_some() && e.proposer == Proposer::Cmaes && e.reason == StopReason::Duration
        {
            let why = format!(
                "evaluation {index} has been told to CMA-ES, which cannot take a value back; mark a CMA-ES evaluation invalid while it is measured"
            );
            return self.alarm(AlarmKind::InvalidateRefused, why, out);
        }
        // Observations are the told, valid evaluations in order.
        let observation = self.evaluations[pos].told.then(|| {
            self.evaluations[..pos]
                .iter()
                .filter(|e| e.told && e.invalid.is_none())
                .count()
        });
        self.evaluations[pos].invalid = Some(reason);
        let record = self.evaluations[pos].clone();
        if let Some(k) = self.exploration_evals.iter().position(|&i| i == index) {
            self.exploration_evals.remove(k);
            self.exploration_traces.remove(k);
        }
        let mut condition = None;
        if let Some(k) = self.validation_evals.iter().position(|v| v.0 == index) {
            condition = Some(self.validation_evals.remove(k).1);
            self.validation.remove(k);
        }
        out.push(Action::EvaluationInvalidated(record.clone()));
        let setting = (!record.setting.is_empty()).then(|| record.setting.clone());
        self.queue_remeasure(index, record.phase, setting, condition);
        if let Some(k) = observation {
            self.forget_observation(k, out);
        } else if self.phase == Phase::Optimisation && self.current.is_none() {
            // Waiting for a proposal: a queued re-measure starts now.
            self.start_optimisation_evaluation(out);
        }
    }

    /// Queue the setting of invalid evaluation `index` to be measured
    /// next, unless the setting was re-measured `remeasure_invalid` times
    /// already or its phase is over. Returns whether it was queued.
    fn queue_remeasure(
        &mut self,
        index: usize,
        phase: Phase,
        setting: Option<Vec<f64>>,
        condition: Option<usize>,
    ) -> bool {
        let limit = self.config.quality().remeasure_invalid;
        let key = setting.clone().unwrap_or_default();
        let used = self
            .remeasured
            .iter()
            .find(|(x, _)| *x == key)
            .map_or(0, |(_, n)| *n);
        let open = match phase {
            Phase::Validation => self.phase == Phase::Validation && condition.is_some(),
            _ => {
                setting.is_some()
                    && matches!(
                        self.phase,
                        Phase::Exploration | Phase::Break | Phase::Optimisation
                    )
            }
        };
        if used >= limit || !open {
            return false;
        }
        match self.remeasured.iter_mut().find(|(x, _)| *x == key) {
            Some((_, n)) => *n += 1,
            None => self.remeasured.push((key, 1)),
        }
        match (phase, condition, setting) {
            (Phase::Validation, Some(ci), _) => {
                let at = self.validation_next.min(self.validation_order.len());
                self.validation_order.insert(at, ci);
                self.validation_of.insert(at, Some(index));
            }
            (_, _, Some(x)) => self.remeasure.push_back((x, index)),
            _ => return false,
        }
        true
    }

    /// Take observation `k` out of the optimiser (its hyperparameters are
    /// refitted on the rest when next needed), then renew what was derived
    /// from the old model: the pending proposals, the next setting, the
    /// incumbent of the running evaluation.
    fn forget_observation(&mut self, k: usize, out: &mut Vec<Action>) {
        let mut state = self.optimizer.state();
        if k < state.observations.len() {
            state.observations.remove(k);
        }
        state.hyperparameters = None;
        state.fitted_on = 0;
        match Optimizer::from_state(state) {
            Ok(o) => self.optimizer = o,
            Err(e) => {
                let why =
                    format!("the model could not be rebuilt without the invalid evaluation: {e}");
                self.alarm(AlarmKind::EstimatorFailed, why, out);
            }
        }
        if let Some(job) = self.pending_job.take() {
            self.background = None;
            out.push(Action::CancelBackgroundProposal { job });
        }
        if let Some((job, _, _)) = self.map_job.take() {
            out.push(Action::CancelBackgroundProposal { job });
        }
        self.next = None;
        match self.phase {
            Phase::Break => self.choose_next(out),
            Phase::Optimisation => {
                self.incumbent = self.optimizer.incumbent().ok();
                self.update_model_at_setting();
                if self.current.is_none() {
                    self.choose_next(out);
                    self.start_optimisation_evaluation(out);
                }
            }
            _ => {}
        }
    }
}
