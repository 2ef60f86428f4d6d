//! One accepted breath through measure, decide and tell: the power
//! `P = (a VO2 + b VCO2) / 60` (thesis 2.1), the UKF estimate
//! `N(mu_t, sigma_t^2)` of the steady-state cost (eq 2.1, 2.5), the stopping
//! decision against the incumbent `N(mu*, sigma*^2)` (3.4-3.9, a
//! [`StopReason`] when it stops), and on a stop the optimiser told
//! `(x, mu_t, sigma_t^2)` (eq 1.11).

use hilbo_core::estimate::{Breath, Estimator, Verdict as BreathVerdict};
use hilbo_core::stopping::StopReason;

use super::{
    Action, AlarmKind, ClockClass, CostInterval, DecisionRecord, Engine, EvaluationRecord, Phase,
    REANCHOR_BREATHS, ValidationResult, validation_labels,
};

impl Engine {
    pub(super) fn on_breath(&mut self, time_s: f64, vo2: f64, vco2: f64, out: &mut Vec<Action>) {
        let breath = Breath::new(time_s, vo2, vco2);
        let class = self.clock_class(&breath);
        if let ClockClass::Rejected(reason, run) = class {
            self.jump_run = run;
            self.clock_rejected += 1;
            out.push(Action::BreathRejected {
                time_s,
                reason: reason.to_string(),
            });
            return;
        }
        match self.filter.check(&breath) {
            BreathVerdict::Rejected(reason) => {
                out.push(Action::BreathRejected {
                    time_s,
                    reason: reason.as_str().to_string(),
                });
                return;
            }
            BreathVerdict::Accepted { .. } => {}
        }
        self.jump_run = None;
        // The breath covers the interval since the previous accepted one.
        let previous_s = self.last_breath_s;
        let clock_before = self.time_s;
        if time_s > self.time_s {
            self.time_s = time_s;
        }
        self.last_breath_s = time_s;
        if let ClockClass::Reanchor(jump) = class {
            self.silent = false;
            self.alarm(
                AlarmKind::ClockJump,
                format!(
                    "the cart's clock jumped {jump:.1} s ahead (from {clock_before:.1} s to \
                     {time_s:.1} s) and {REANCHOR_BREATHS} consecutive breaths agree: the \
                     session clock follows it, the evaluation restarts"
                ),
                out,
            );
            if let Some(c) = self.current.as_mut() {
                c.held.get_or_insert_with(|| "clock_jump".into());
            }
            self.release_hold(out);
        } else if self.silent {
            self.silent = false;
            self.alarm(AlarmKind::CartBack, "breaths are back".into(), out);
            self.release_hold(out);
        }
        let measuring = matches!(
            self.phase,
            Phase::Exploration | Phase::Optimisation | Phase::Validation
        );
        let Some(cur) = self.current.as_ref() else {
            return;
        };
        if !measuring || cur.held.is_some() {
            return;
        }
        // Only a breath measured wholly after the setting was sent counts
        // for it: not the breath that started the session, nor the one
        // during which a tick ended the break or a hold.
        if self.protocol >= 1 && !(time_s > cur.start_s && previous_s >= cur.start_s) {
            return;
        }
        let power = self.config.energy().power(vo2, vco2);
        let elapsed = (time_s - cur.start_s).max(0.0);
        let updated = match self.cmaes.as_mut() {
            Some(c) => c.update(elapsed, power),
            None => self.ukf.update(elapsed, power).map(Some),
        };
        let estimate = match updated {
            Ok(Some(e)) => e,
            // The least-squares fit needs three breaths.
            Ok(None) => return,
            Err(e) => {
                self.alarm(
                    AlarmKind::EstimatorFailed,
                    format!("breath at {time_s} s skipped by the estimator: {e}"),
                    out,
                );
                return;
            }
        };
        let index = cur.index;
        let incumbent = self.incumbent.as_ref().map(|i| i.estimate);
        let d = self.evaluation.breath_with_model(
            &estimate,
            incumbent.as_ref(),
            self.model_at_setting.as_ref(),
            elapsed,
        );
        let step = self.evaluation.step();
        if let Some(e) = &d.error {
            self.alarm(AlarmKind::EstimatorFailed, e.clone(), out);
        }
        let (statistic, threshold, stop) = (d.statistic, d.threshold, d.stop);
        if let Some(c) = self.current.as_mut() {
            c.powers.push((elapsed, power));
            c.gases.push((time_s, vo2, vco2));
            c.estimates.push(estimate);
            c.statistics.push((statistic, threshold));
        }
        out.push(Action::Decision(DecisionRecord {
            evaluation: index,
            step,
            time_s,
            elapsed_s: elapsed,
            power,
            estimate,
            statistic: if statistic.is_finite() {
                statistic
            } else {
                0.0
            },
            threshold: if threshold.is_finite() {
                threshold
            } else {
                0.0
            },
            stop: stop.is_some(),
        }));
        if let Some(reason) = stop {
            self.finish_current(reason, out);
            self.advance(out);
        }
    }

    /// Finish the current evaluation; tell the optimiser when it has enough
    /// breaths.
    pub(super) fn finish_current(&mut self, reason: StopReason, out: &mut Vec<Action>) {
        self.finish_current_as(reason, None, out);
    }

    /// [`Self::finish_current`]; with `invalid`, the evaluation is marked
    /// invalid for that reason: not told, not the next start value, no
    /// exploration trace, no validation result.
    pub(super) fn finish_current_as(
        &mut self,
        reason: StopReason,
        invalid: Option<String>,
        out: &mut Vec<Action>,
    ) {
        self.model_at_setting = None;
        let Some(cur) = self.current.take() else {
            return;
        };
        let valid = invalid.is_none();
        let estimate = cur.estimates.last().copied();
        let min = self.config.min_breaths();
        let mut told = false;
        if let (Some(e), Some(x), true) = (estimate, cur.setting.as_ref(), valid) {
            if cur.phase != Phase::Validation && cur.estimates.len() >= min {
                match self.optimizer.tell(x, e.mean(), e.variance()) {
                    Ok(()) => told = true,
                    Err(err) => self.alarm(AlarmKind::EstimatorFailed, err.to_string(), out),
                }
            }
            self.previous = Some(e);
        }
        if cur.phase == Phase::Optimisation && valid {
            self.cmaes_report(cur.proposer, reason, cur.setting.as_deref(), estimate, out);
        }
        if cur.phase == Phase::Exploration && valid {
            self.exploration_traces
                .push((cur.powers.clone(), cur.estimates.clone(), None));
            self.exploration_evals.push(cur.index);
        }
        if cur.phase == Phase::Validation && valid {
            if let Some(ci) = cur.condition {
                if let Some(c) = self.config.validation().get(ci) {
                    let label = validation_labels(self.config.validation()).swap_remove(ci);
                    self.validation_evals.push((cur.index, ci));
                    // One past the last kept result (an invalid one is
                    // taken out, its place in the order stays used).
                    let order = self.validation.last().map_or(0, |v| v.order + 1);
                    self.validation.push(ValidationResult {
                        condition: c.clone(),
                        label,
                        order,
                        setting: cur.setting.clone(),
                        start_s: cur.start_s,
                        end_s: self.time_s,
                        breaths: cur.estimates.len(),
                        reason: Some(reason),
                        estimate,
                        cost: estimate.map(CostInterval::from),
                    });
                }
            }
        }
        let record = EvaluationRecord {
            index: cur.index,
            phase: cur.phase,
            setting: cur.setting.clone().unwrap_or_default(),
            proposer: cur.proposer,
            start_s: cur.start_s,
            end_s: self.time_s,
            breaths: cur.estimates.len(),
            estimate,
            statistic: cur.statistics.last().map(|s| s.0).filter(|s| s.is_finite()),
            reason,
            told,
            invalid,
            remeasure_of: cur.remeasure_of,
        };
        self.evaluations.push(record.clone());
        out.push(Action::EvaluationFinished(record));
        if valid && self.protocol >= 2 {
            if let Some(why) = super::quality::implausible(&cur.gases, self.config.quality()) {
                let msg = format!(
                    "evaluation {} looks implausible: {why}; if the measurement went wrong, mark it invalid to measure it again",
                    cur.index
                );
                self.alarm(AlarmKind::ImplausibleEvaluation, msg, out);
            }
        }
    }

    /// After an evaluation finished by its rule: start the next one.
    pub(super) fn advance(&mut self, out: &mut Vec<Action>) {
        match self.phase {
            Phase::Exploration => self.start_exploration_point(out),
            Phase::Optimisation => {
                if self.budget_over() {
                    self.end_optimisation(out);
                } else {
                    self.choose_next(out);
                    self.start_optimisation_evaluation(out);
                }
            }
            Phase::Validation => self.start_validation_condition(out),
            _ => {}
        }
    }
}
