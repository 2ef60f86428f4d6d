//! The phases of a session: exploration (every point for the full window),
//! the estimator tuning and the adaptive thresholds (Algorithm 2) at its
//! end, the break, optimisation under the time budget, the end of the
//! session and its summary.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use hilbo_core::Estimate;
use hilbo_core::estimate::{Estimator, MetabolicUkf, Recording, TuneConfig, tune};
use hilbo_core::stopping::{ExplorationTraces, RuleKind, StopReason, Window};

use crate::device::{DeviceCommand, ProfileParams};

use super::{
    Action, AlarmKind, CostInterval, CurrentEvaluation, Engine, EvaluationRecord, ExplorationRow,
    Phase, Proposer, Recommendation, Summary, guard_ok, recommend, validation_reductions,
};

impl Engine {
    pub(super) fn begin(
        &mut self,
        phase: Phase,
        setting: Option<Vec<f64>>,
        proposer: Proposer,
        out: &mut Vec<Action>,
    ) {
        let mut setting = setting;
        let command = match &setting {
            Some(x) => match ProfileParams::from_slice(x) {
                Ok(p) if guard_ok(&self.config, x) => DeviceCommand::Assist(p),
                _ => {
                    let why = crate::engine::view::check_setting(&self.config, x)
                        .err()
                        .unwrap_or_default();
                    self.alarm(
                        AlarmKind::SettingRefused,
                        format!(
                            "the safety guard refused the planned setting {x:?} ({why}): zero assistance, the evaluation is recorded without it"
                        ),
                        out,
                    );
                    setting = None;
                    DeviceCommand::ZeroAssistance
                }
            },
            None => DeviceCommand::ZeroAssistance,
        };
        out.push(Action::SetDevice { command });
        let index = self.next_index;
        self.next_index += 1;
        out.push(Action::EvaluationStarted {
            index,
            phase,
            setting: setting.clone(),
            time_s: self.time_s,
        });
        self.reset_measurement(phase);
        let held = if self.paused {
            Some("paused".to_string())
        } else if self.silent {
            Some("cart_silent".to_string())
        } else if self.device_fault {
            Some("device_fault".to_string())
        } else {
            None
        };
        if held.is_some() {
            // Held from the start: no assistance until released.
            out.push(Action::SetDevice {
                command: DeviceCommand::ZeroAssistance,
            });
        }
        self.current = Some(CurrentEvaluation {
            index,
            phase,
            setting,
            proposer,
            start_s: self.time_s,
            powers: Vec::new(),
            estimates: Vec::new(),
            statistics: Vec::new(),
            held,
            condition: None,
            remeasure_of: None,
            gases: Vec::new(),
        });
        self.update_model_at_setting();
    }

    /// With `stopping.with_model`, the model's prediction of the current
    /// optimisation evaluation's setting (none for the other phases, CMA-ES
    /// and a refused setting), from the model the incumbent comes from.
    pub(super) fn update_model_at_setting(&mut self) {
        self.model_at_setting = None;
        if !self.config.stop_with_model() || self.cmaes.is_some() {
            return;
        }
        if let Some(CurrentEvaluation {
            phase: Phase::Optimisation,
            setting: Some(x),
            ..
        }) = self.current.as_ref()
        {
            let x = x.clone();
            self.model_at_setting = self.optimizer.predict(&x).ok();
        }
    }

    /// Start the measurement of an evaluation of `phase` (or start it
    /// again after a pause): the decide step's window, the CMA-ES window's
    /// fit and the estimator from the last estimate.
    pub(super) fn reset_measurement(&mut self, phase: Phase) {
        let max_seconds = self.config.max_seconds();
        let window = match (phase, self.cmaes.as_ref()) {
            // The CMA-ES protocol: a fixed-length measurement, no time cap
            // beyond it.
            (Phase::Optimisation, Some(c)) => Window::Duration {
                seconds: c.measurement_s(),
            },
            (Phase::Optimisation, None) => Window::Rule { max_seconds },
            (Phase::Validation, _) => Window::Duration {
                seconds: self.config.validation_duration_s(),
            },
            _ => Window::Breaths {
                n: self.config.exploration_breaths(),
                max_seconds,
            },
        };
        self.evaluation.begin(window);
        if let Some(c) = self.cmaes.as_mut() {
            c.reset();
        }
        match self.previous {
            Some(p) => self.ukf.reset_from(p),
            None => self.ukf.reset(),
        }
    }

    pub(super) fn start_exploration_point(&mut self, out: &mut Vec<Action>) {
        if let Some((x, of)) = self.remeasure.pop_front() {
            return self.begin_remeasure(Phase::Exploration, x, of, out);
        }
        let i = self.exploration_next;
        let Some(x) = self.config.exploration().get(i).cloned() else {
            return self.end_exploration(out);
        };
        self.exploration_next += 1;
        out.push(Action::ProposalMade {
            source: Proposer::Exploration,
            setting: x.clone(),
            data_age: 0,
        });
        self.begin(Phase::Exploration, Some(x), Proposer::Exploration, out);
    }

    pub(super) fn end_exploration(&mut self, out: &mut Vec<Action>) {
        if self.config.tune_estimator() {
            self.tune_estimator();
        }
        if self.config.adaptive() {
            self.adapt_rule(out);
        }
        self.current = None;
        self.explored_s = Some(self.time_s - self.started_s);
        self.set_phase(Phase::Break, out);
        out.push(Action::SetDevice {
            command: DeviceCommand::ZeroAssistance,
        });
        self.break_end_s = self.time_s + self.config.break_s();
        self.choose_next(out);
        if self.config.break_s() <= 0.0 {
            self.start_optimisation(out);
        }
    }

    /// Measure `x` again, for the invalid evaluation `of`.
    pub(super) fn begin_remeasure(
        &mut self,
        phase: Phase,
        x: Vec<f64>,
        of: usize,
        out: &mut Vec<Action>,
    ) {
        out.push(Action::ProposalMade {
            source: Proposer::Remeasure,
            setting: x.clone(),
            data_age: 0,
        });
        self.begin(phase, Some(x), Proposer::Remeasure, out);
        if let Some(c) = self.current.as_mut() {
            c.remeasure_of = Some(of);
        }
    }

    pub(super) fn exploration_rows(&self) -> Vec<ExplorationRow> {
        self.exploration_traces.clone()
    }

    pub(super) fn tune_estimator(&mut self) {
        let recordings: Vec<Recording> = self
            .exploration_rows()
            .into_iter()
            .map(|(samples, _, previous)| Recording { samples, previous })
            .collect();
        if let Ok(result) = tune(self.config.ukf(), &recordings, &TuneConfig::default()) {
            if let Ok(ukf) = MetabolicUkf::new(result.config) {
                self.ukf = ukf;
            }
        }
    }

    pub(super) fn adapt_rule(&mut self, out: &mut Vec<Action>) {
        let n = self.evaluation.max_measurements();
        let rows: Vec<Vec<Estimate>> = self
            .exploration_rows()
            .into_iter()
            .filter(|(_, e, _)| !e.is_empty())
            .map(|(_, mut e, _)| {
                let last = e[e.len() - 1];
                e.resize(n, last);
                e.truncate(n);
                e
            })
            .collect();
        let window = self.config.adaptive_window();
        let adapted = ExplorationTraces::from_estimates(&rows)
            .and_then(|t| self.evaluation.adapt(&t, window, &self.cache));
        match adapted {
            Ok(()) => {}
            Err(e) => self.alarm(
                AlarmKind::EstimatorFailed,
                format!("adaptive thresholds unavailable, keeping the configured rule: {e}"),
                out,
            ),
        }
    }

    pub(super) fn start_optimisation(&mut self, out: &mut Vec<Action>) {
        self.opt_start_s = Some(self.time_s);
        // A proposal requested at the start of the break is late only from
        // now on.
        if let Some((_, at, _)) = self.map_job.as_mut() {
            *at = self.time_s;
        }
        self.set_phase(Phase::Optimisation, out);
        self.start_optimisation_evaluation(out);
    }

    pub(super) fn start_optimisation_evaluation(&mut self, out: &mut Vec<Action>) {
        if let Some((x, of)) = self.remeasure.pop_front() {
            // A re-measure comes before the override and the proposal,
            // which stay for the evaluation after it.
            self.incumbent = self.optimizer.incumbent().ok();
            self.begin_remeasure(Phase::Optimisation, x, of, out);
            return self.start_background_job(out);
        }
        if self.map_job.is_some() && self.override_setting.is_none() {
            // Waiting for the MAP proposal: it starts the evaluation.
            return;
        }
        let (x, proposer) = match self.override_setting.take() {
            Some(x) => (x, Proposer::Operator),
            None => match self.next.take() {
                Some(n) => n,
                None => {
                    self.choose_next(out);
                    match self.next.take() {
                        Some(n) => n,
                        None => return,
                    }
                }
            },
        };
        if self.cmaes.is_none() {
            self.incumbent = self.optimizer.incumbent().ok();
        }
        self.begin(Phase::Optimisation, Some(x), proposer, out);
        self.start_background_job(out);
    }

    /// Ask for the fully Bayesian proposal of the evaluation just begun
    /// (with `mcmc = true`).
    fn start_background_job(&mut self, out: &mut Vec<Action>) {
        if self.config.mcmc() {
            self.job += 1;
            self.pending_job = Some(self.job);
            self.background = None;
            out.push(Action::StartBackgroundProposal {
                job: self.job,
                state: self.optimizer.state(),
            });
        }
    }

    pub(super) fn budget_over(&self) -> bool {
        self.opt_start_s
            .is_some_and(|s| self.time_s - s >= self.budget_s())
    }

    pub(super) fn check_budget(&mut self, out: &mut Vec<Action>) {
        if self.phase == Phase::Optimisation && self.budget_over() {
            if self.current.is_some() {
                self.finish_current(StopReason::Budget, out);
            }
            self.end_optimisation(out);
        }
    }

    pub(super) fn end_optimisation(&mut self, out: &mut Vec<Action>) {
        self.opt_end_s = Some(self.time_s);
        if let Some(job) = self.pending_job.take() {
            out.push(Action::CancelBackgroundProposal { job });
        }
        if let Some((job, _, _)) = self.map_job.take() {
            out.push(Action::CancelBackgroundProposal { job });
        }
        self.next = None;
        self.remeasure.clear();
        if self.config.validation().is_empty() {
            return self.finish_session(out);
        }
        let mut order: Vec<usize> = (0..self.config.validation().len()).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed() ^ 0x5641_4c49);
        order.shuffle(&mut rng);
        self.validation_of = vec![None; order.len()];
        self.validation_order = order;
        self.validation_next = 0;
        self.set_phase(Phase::Validation, out);
        self.start_validation_condition(out);
    }

    pub(super) fn finish_session(&mut self, out: &mut Vec<Action>) {
        if self.current.is_some() {
            self.finish_current(StopReason::Stopped, out);
        }
        if let Some(job) = self.pending_job.take() {
            out.push(Action::CancelBackgroundProposal { job });
        }
        if let Some((job, _, _)) = self.map_job.take() {
            out.push(Action::CancelBackgroundProposal { job });
        }
        out.push(Action::SetDevice {
            command: DeviceCommand::ZeroAssistance,
        });
        self.set_phase(Phase::Done, out);
        let summary = self.build_summary();
        self.summary = Some(summary.clone());
        out.push(Action::SessionFinished(summary));
    }

    /// The final recommendation under the configured rule.
    pub(super) fn recommendation(&mut self) -> Option<Recommendation> {
        recommend(
            &mut self.optimizer,
            &self.evaluations,
            self.config.recommendation(),
            self.protocol,
            self.config.energy().unit(),
        )
    }

    /// The recommended setting: the CMA-ES mean, or the chosen candidate
    /// of the recommendation rule.
    pub(super) fn best_setting(&mut self) -> Option<Vec<f64>> {
        if self.cmaes.is_some() {
            return self.cmaes_best();
        }
        self.recommendation().map(|r| r.chosen.setting)
    }

    pub(super) fn build_summary(&mut self) -> Summary {
        let (recommendation, best_setting, best_cost) = if self.cmaes.is_some() {
            let x = self.cmaes_best();
            let cost = x
                .as_ref()
                .and_then(|x| self.optimizer.predict(x).ok())
                .map(CostInterval::from);
            (None, x, cost)
        } else {
            let r = self.recommendation();
            let x = r.as_ref().map(|r| r.chosen.setting.clone());
            let cost = r.as_ref().map(|r| r.chosen.posterior);
            (r, x, cost)
        };
        let baseline_setting = self
            .config
            .baseline()
            .map(<[f64]>::to_vec)
            .or_else(|| self.config.exploration().first().cloned());
        let baseline_cost = baseline_setting
            .as_ref()
            .and_then(|x| self.optimizer.predict(x).ok());
        let reduction_pct = match (best_cost, baseline_cost) {
            (Some(b), Some(a)) if a.mean() > 0.0 => Some(100.0 * (1.0 - b.mean / a.mean())),
            _ => None,
        };
        let opt: Vec<&EvaluationRecord> = self
            .evaluations
            .iter()
            .filter(|e| e.phase == Phase::Optimisation)
            .collect();
        let optimisation_breaths: usize = opt.iter().map(|e| e.breaths).sum();
        // A CMA-ES evaluation or one of the fixed window is a full window
        // already (one cut by the budget or an operator's skip is not a
        // stop): nothing is saved.
        let fixed = if self.cmaes.is_some() || self.config.rule().kind() == RuleKind::Fixed {
            opt.len() as f64
        } else {
            optimisation_breaths as f64 / self.config.max_breaths() as f64
        };
        let report = self.filter.report();
        Summary {
            best_setting,
            best_cost,
            baseline_setting,
            baseline_cost: baseline_cost.map(CostInterval::from),
            reduction_pct,
            unit: self.config.energy().unit().to_string(),
            time_used_s: self.time_s,
            optimisation_time_s: self
                .opt_start_s
                .map(|s| self.opt_end_s.unwrap_or(self.time_s) - s)
                .unwrap_or(0.0),
            evaluations: self.evaluations.len(),
            optimisation_evaluations: opt.len(),
            optimisation_breaths,
            fixed_window_evaluations: fixed,
            evaluations_saved: opt.len() as f64 - fixed,
            breaths_accepted: report.accepted,
            breaths_rejected: report.rejected_total() + self.clock_rejected,
            malformed: self.malformed,
            alarms: self.alarms.len(),
            invalid_evaluations: self
                .evaluations
                .iter()
                .filter(|e| e.invalid.is_some())
                .count(),
            validation: self.validation.clone(),
            validation_reductions: validation_reductions(&self.validation),
            recommendation,
        }
    }
}
