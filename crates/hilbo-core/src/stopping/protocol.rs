//! The *decide* step of an evaluation, written once for every caller, and
//! the [`EvaluationProtocol`] that holds what it needs between breaths and
//! between evaluations: the rule in force (as configured, or with the
//! thresholds adapted to the exploration, Algorithm 2) and the evaluation
//! under way (its [`Window`] and its step). The live engine
//! (`hilbo_lab::engine`), its what-if replay (`hilbo_lab::replay`) and the
//! simulations (`hilbo_sim::simulate`) each drive one; they differ only in
//! where the breaths and the incumbent come from and in what ends a
//! session (a time budget, a measurement budget, the journal's end).
//!
//! ```text
//! optimisation, incumbent x* known:  stop = rule(step, N(mu_t, s_t^2), N(mu*, s*^2))    (3.4-3.9)
//!   with the model's prediction N(m_x, v_x) at the setting (optional):
//!                                    stop = rule(step, N(mu_t, s_t^2) * N(m_x, v_x), N(mu*, s*^2))
//! optimisation, no incumbent yet:    stop = step >= N                                    (nothing to beat)
//! exploration:                       stop = step >= n_explore
//! a timed window (validation, CMA-ES): stop = elapsed >= d                               (no rule, no cap beyond d)
//! every evaluation but a timed one:  stop = stop or elapsed >= max_seconds               (a session's time cap)
//! ```
//!
//! The functions [`decide_breath`] (an optimisation evaluation),
//! [`decide_fixed`] (a fixed number of breaths) and [`decide_duration`] (a
//! fixed duration) are the rows of that table; [`EvaluationProtocol::breath`]
//! picks the row from the evaluation's [`Window`] and counts the step.
//!
//! The cycle of a session and where each step lives:
//!
//! | step | where |
//! |---|---|
//! | explore: the exploration design | [`crate::design`] |
//! | tune: the estimator's noise from the exploration's breaths | [`crate::estimate::tune()`] |
//! | adapt: per-step thresholds from the exploration's traces | [`EvaluationProtocol::adapt`] |
//! | ask: the next setting | [`crate::optimizer::Optimizer::ask`] |
//! | measure: the estimate after each breath | [`crate::estimate::Estimator`] |
//! | decide: stop or go on | [`EvaluationProtocol::breath`] |
//! | tell: the finished evaluation to the model | [`crate::optimizer::Optimizer::tell`] |
//!
//! A what-if replay is the same protocol built with another rule.
//!
//! A rule that cannot decide (an error) ends the evaluation as it is
//! ([`StopReason::RuleError`]); the error is handed back for the caller to
//! log. The time cap is checked after the rule, so a breath that both
//! crosses the threshold and reaches the cap is a threshold stop.

use super::config::CheckedRuleConfig;
use super::gittins::GittinsCache;
use super::rules::Rule;
use super::{ExplorationTraces, StopReason, StoppingError, StoppingRule, Verdict};
use crate::Estimate;

/// What one breath decides for its evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct BreathDecision {
    /// The statistic compared: the rule's (`z`, the Gittins index), or the
    /// breath count for a fixed length; NaN after a rule error.
    pub statistic: f64,
    /// Its threshold at this step (`K_t`, `V_t`, or the fixed length); NaN
    /// after a rule error.
    pub threshold: f64,
    /// Why the evaluation stops at this breath, if it does.
    pub stop: Option<StopReason>,
    /// The rule's error, when it could not decide (then `stop` is
    /// [`StopReason::RuleError`]).
    pub error: Option<String>,
}

impl BreathDecision {
    fn capped(mut self, elapsed_s: f64, max_seconds: f64) -> Self {
        if self.stop.is_none() && elapsed_s >= max_seconds {
            self.stop = Some(StopReason::MaximumDuration);
        }
        self
    }
}

/// Decide breath `step` (1-based) of an optimisation evaluation with
/// `rule`, given the evaluation's estimate after it and the incumbent's
/// (`None` before any evaluation has finished: only the rule's maximum
/// length `N` stops it then), `elapsed_s` since the setting was sent and the
/// evaluation's time cap `max_seconds` (infinite for none).
pub fn decide_breath(
    rule: &mut dyn StoppingRule,
    step: usize,
    estimate: &Estimate,
    incumbent: Option<&Estimate>,
    elapsed_s: f64,
    max_seconds: f64,
) -> BreathDecision {
    let decision = match incumbent {
        Some(inc) => match rule.decide(step, estimate, inc) {
            Ok(d) => BreathDecision {
                statistic: d.statistic,
                threshold: d.threshold,
                stop: match d.verdict {
                    Verdict::Continue => None,
                    Verdict::Stop(r) => Some(r),
                },
                error: None,
            },
            Err(e) => BreathDecision {
                statistic: f64::NAN,
                threshold: f64::NAN,
                stop: Some(StopReason::RuleError),
                error: Some(e.to_string()),
            },
        },
        None => return decide_fixed(step, rule.max_measurements(), elapsed_s, max_seconds),
    };
    decision.capped(elapsed_s, max_seconds)
}

/// Decide breath `step` (1-based) of an evaluation of fixed length `n`
/// breaths (the exploration's), with the time cap `max_seconds`.
pub fn decide_fixed(step: usize, n: usize, elapsed_s: f64, max_seconds: f64) -> BreathDecision {
    BreathDecision {
        statistic: step as f64,
        threshold: n as f64,
        stop: (step >= n).then_some(StopReason::MaximumLength),
        error: None,
    }
    .capped(elapsed_s, max_seconds)
}

/// Decide a breath `elapsed_s` after the setting was sent, of a window of
/// fixed duration `duration_s` (a validation condition, a CMA-ES
/// measurement): it ends at the first breath at or after `duration_s`, as
/// [`StopReason::Duration`]. The statistic is the elapsed time, the
/// threshold the duration.
pub fn decide_duration(elapsed_s: f64, duration_s: f64) -> BreathDecision {
    BreathDecision {
        statistic: elapsed_s,
        threshold: duration_s,
        stop: (elapsed_s >= duration_s).then_some(StopReason::Duration),
        error: None,
    }
}

/// How the length of an evaluation is decided.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Window {
    /// The stopping rule against the incumbent (an optimisation evaluation),
    /// with the session's time cap `max_seconds` (infinite for none).
    Rule {
        /// The time cap (s).
        max_seconds: f64,
    },
    /// A fixed number of breaths (an exploration point), with the time cap.
    Breaths {
        /// The length in breaths.
        n: usize,
        /// The time cap (s).
        max_seconds: f64,
    },
    /// A fixed duration (a validation condition, a CMA-ES measurement).
    Duration {
        /// The duration (s).
        seconds: f64,
    },
}

/// The stopping side of a session's evaluation cycle: the rule in force and
/// the evaluation under way. Cloneable, so an engine that holds one can be
/// forked.
#[derive(Debug, Clone)]
pub struct EvaluationProtocol {
    config: CheckedRuleConfig,
    rule: Rule,
    window: Window,
    step: usize,
}

impl EvaluationProtocol {
    /// The protocol with the configured rule (no evaluation under way; the
    /// first [`begin`](Self::begin) starts one).
    ///
    /// # Errors
    /// As [`CheckedRuleConfig::build`].
    pub fn new(config: CheckedRuleConfig, cache: &GittinsCache) -> Result<Self, StoppingError> {
        let rule = config.build(cache)?;
        let window = Window::Rule {
            max_seconds: f64::INFINITY,
        };
        Ok(Self {
            config,
            rule,
            window,
            step: 0,
        })
    }

    /// The rule in force, as a config (the adapted thresholds after
    /// [`adapt`](Self::adapt)).
    pub fn rule_config(&self) -> &CheckedRuleConfig {
        &self.config
    }

    /// The rule's maximum length `N`.
    pub fn max_measurements(&self) -> usize {
        self.rule.max_measurements()
    }

    /// Replace the rule in force by the same rule with per-step thresholds
    /// from the exploration's traces (Algorithm 2, window `window`). On an
    /// error the rule in force is kept.
    ///
    /// # Errors
    /// As [`CheckedRuleConfig::adapt`] and [`CheckedRuleConfig::build`].
    pub fn adapt(
        &mut self,
        traces: &ExplorationTraces,
        window: usize,
        cache: &GittinsCache,
    ) -> Result<(), StoppingError> {
        let config = self.config.adapt(traces, window, cache)?;
        let rule = config.build(cache)?;
        self.config = config;
        self.rule = rule;
        Ok(())
    }

    /// Start an evaluation (or start its measurement again, after a pause)
    /// decided by `window`: the rule forgets the last evaluation and the
    /// step count starts at 0.
    pub fn begin(&mut self, window: Window) {
        self.rule.start_evaluation();
        self.window = window;
        self.step = 0;
    }

    /// Breaths decided since [`begin`](Self::begin).
    pub fn step(&self) -> usize {
        self.step
    }

    /// Decide the next breath of the evaluation under way, with its
    /// estimate after the breath, `elapsed_s` since the setting was sent and
    /// the incumbent the rule decides against (`None` before any evaluation
    /// has finished).
    pub fn breath(
        &mut self,
        estimate: &Estimate,
        incumbent: Option<&Estimate>,
        elapsed_s: f64,
    ) -> BreathDecision {
        self.breath_with_model(estimate, incumbent, None, elapsed_s)
    }

    /// [`breath`](Self::breath), with the model's prediction of the
    /// setting's cost made before its first breath (the GP posterior of the
    /// latent cost at the setting, on the other evaluations' data). An
    /// optimisation evaluation's rule then decides on the evaluation's
    /// estimate fused with that prediction ([`Estimate::fused`]): the
    /// independent evidence of the other evaluations and of this one's
    /// breaths, so that a few breaths stop a setting only when they outweigh
    /// what the model already knows of it. The estimate told to the
    /// optimiser at the end is the evaluation's own, as without a model
    /// (the model has the other evaluations already). `None`: as
    /// [`breath`](Self::breath).
    pub fn breath_with_model(
        &mut self,
        estimate: &Estimate,
        incumbent: Option<&Estimate>,
        model: Option<&Estimate>,
        elapsed_s: f64,
    ) -> BreathDecision {
        self.step += 1;
        match self.window {
            Window::Rule { max_seconds } => {
                let informed = model.map(|m| estimate.fused(m));
                decide_breath(
                    &mut self.rule,
                    self.step,
                    informed.as_ref().unwrap_or(estimate),
                    incumbent,
                    elapsed_s,
                    max_seconds,
                )
            }
            Window::Breaths { n, max_seconds } => {
                decide_fixed(self.step, n, elapsed_s, max_seconds)
            }
            Window::Duration { seconds } => decide_duration(elapsed_s, seconds),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stopping::standardized_difference;
    use crate::stopping::{FixedConfig, FixedWindow, OffsetConfig, SigmaOffset};

    fn est(mean: f64, var: f64) -> Estimate {
        Estimate::new(mean, var).unwrap()
    }

    #[test]
    fn without_an_incumbent_only_the_length_and_the_cap_stop() {
        let mut rule = FixedWindow::new(
            &FixedConfig {
                max_measurements: 3,
            }
            .check()
            .unwrap(),
        );
        let e = est(10.0, 1.0);
        let d = decide_breath(&mut rule, 2, &e, None, 5.0, 100.0);
        assert_eq!((d.statistic, d.threshold, d.stop), (2.0, 3.0, None));
        let d = decide_breath(&mut rule, 3, &e, None, 5.0, 100.0);
        assert_eq!(d.stop, Some(StopReason::MaximumLength));
        let d = decide_breath(&mut rule, 1, &e, None, 100.0, 100.0);
        assert_eq!(d.stop, Some(StopReason::MaximumDuration));
    }

    #[test]
    fn the_rule_decides_against_the_incumbent_and_the_cap_comes_after_it() {
        let mut rule = SigmaOffset::new(&OffsetConfig::new(50, 0.5).check().unwrap());
        rule.start_evaluation();
        // Far worse than the incumbent: z = (20 - 10) / sqrt(2) > 0.5.
        let worse = est(20.0, 1.0);
        let inc = est(10.0, 1.0);
        let d = decide_breath(&mut rule, 1, &worse, Some(&inc), 500.0, 100.0);
        assert_eq!(d.stop, Some(StopReason::ThresholdCrossed));
        assert!((d.statistic - 10.0 / 2f64.sqrt()).abs() < 1e-12);
        assert_eq!(d.threshold, 0.5);
        // Better than the incumbent: continues, unless the cap is reached.
        rule.start_evaluation();
        let better = est(5.0, 1.0);
        let d = decide_breath(&mut rule, 1, &better, Some(&inc), 10.0, 100.0);
        assert_eq!(d.stop, None);
        let d = decide_breath(&mut rule, 2, &better, Some(&inc), 100.0, 100.0);
        assert_eq!(d.stop, Some(StopReason::MaximumDuration));
    }

    #[test]
    fn a_rule_error_ends_the_evaluation_with_the_error() {
        let mut rule = FixedWindow::new(
            &FixedConfig {
                max_measurements: 5,
            }
            .check()
            .unwrap(),
        );
        rule.start_evaluation();
        let e = est(10.0, 1.0);
        // Step 2 before step 1: out of order.
        let d = decide_breath(&mut rule, 2, &e, Some(&e), 1.0, 100.0);
        assert_eq!(d.stop, Some(StopReason::RuleError));
        assert!(d.statistic.is_nan() && d.threshold.is_nan());
        assert!(d.error.is_some());
    }

    #[test]
    fn a_timed_window_ends_at_the_first_breath_at_or_after_its_duration() {
        let d = decide_duration(119.9, 120.0);
        assert_eq!((d.statistic, d.threshold, d.stop), (119.9, 120.0, None));
        assert_eq!(
            decide_duration(120.0, 120.0).stop,
            Some(StopReason::Duration)
        );
        assert_eq!(
            decide_duration(130.0, 120.0).stop,
            Some(StopReason::Duration)
        );
    }

    #[test]
    fn with_the_model_the_rule_decides_on_the_fused_estimate() {
        let cache = GittinsCache::new();
        let config = OffsetConfig::new(4, 0.5).check().unwrap();
        let mut p =
            EvaluationProtocol::new(CheckedRuleConfig::SigmaOffset(config), &cache).unwrap();
        // A few breaths say 40 W worse than the incumbent, with sd 20 W.
        let (few, inc) = (est(340.0, 400.0), est(300.0, 16.0));
        p.begin(Window::Rule { max_seconds: 100.0 });
        assert_eq!(
            p.breath_with_model(&few, Some(&inc), None, 1.0),
            {
                let mut q = p.clone();
                q.begin(Window::Rule { max_seconds: 100.0 });
                q.breath(&few, Some(&inc), 1.0)
            },
            "no model: as breath"
        );
        // The model knows the setting well (its neighbours were measured)
        // and expects it at 300 +- 5 W: the fused estimate is 302.4 +- 4.9 W,
        // z = 2.4 / 6.3 = 0.38 < 0.5, the rule goes on.
        let sharp = est(300.0, 25.0);
        p.begin(Window::Rule { max_seconds: 100.0 });
        let d = p.breath_with_model(&few, Some(&inc), Some(&sharp), 1.0);
        let fused = few.fused(&sharp);
        assert!((d.statistic - standardized_difference(&fused, &inc)).abs() < 1e-12);
        assert_eq!(d.stop, None);
        // A vague prediction leaves the decision to the breaths: stop.
        let vague = est(300.0, 1e8);
        p.begin(Window::Rule { max_seconds: 100.0 });
        let d = p.breath_with_model(&few, Some(&inc), Some(&vague), 1.0);
        assert_eq!(d.stop, Some(StopReason::ThresholdCrossed));
        // The model is not consulted outside an optimisation evaluation.
        p.begin(Window::Breaths {
            n: 2,
            max_seconds: f64::INFINITY,
        });
        let d = p.breath_with_model(&few, Some(&inc), Some(&sharp), 1.0);
        assert_eq!((d.statistic, d.threshold), (1.0, 2.0));
    }

    #[test]
    fn the_protocol_counts_the_steps_and_picks_the_row_of_its_window() {
        let cache = GittinsCache::new();
        let config = OffsetConfig::new(4, 0.5).check().unwrap();
        let mut p =
            EvaluationProtocol::new(CheckedRuleConfig::SigmaOffset(config), &cache).unwrap();
        let (worse, inc) = (est(20.0, 1.0), est(10.0, 1.0));
        // An exploration point: the rule is not asked, the length decides.
        p.begin(Window::Breaths {
            n: 2,
            max_seconds: f64::INFINITY,
        });
        assert_eq!(p.breath(&worse, Some(&inc), 1.0).stop, None);
        assert_eq!(
            p.breath(&worse, Some(&inc), 2.0).stop,
            Some(StopReason::MaximumLength)
        );
        assert_eq!(p.step(), 2);
        // An optimisation evaluation: the same as decide_breath at each step.
        p.begin(Window::Rule { max_seconds: 100.0 });
        assert_eq!(p.step(), 0);
        let mut rule = SigmaOffset::new(&OffsetConfig::new(4, 0.5).check().unwrap());
        rule.start_evaluation();
        let d = p.breath(&worse, Some(&inc), 1.0);
        assert_eq!(
            d,
            decide_breath(&mut rule, 1, &worse, Some(&inc), 1.0, 100.0)
        );
        assert_eq!(d.stop, Some(StopReason::ThresholdCrossed));
        // A timed window ignores the rule and the breath count.
        p.begin(Window::Duration { seconds: 10.0 });
        assert_eq!(p.breath(&worse, Some(&inc), 9.0).stop, None);
        assert_eq!(
            p.breath(&worse, Some(&inc), 10.0).stop,
            Some(StopReason::Duration)
        );
    }

    #[test]
    fn adapting_replaces_the_rule_in_force_and_a_failure_keeps_it() {
        let cache = GittinsCache::new();
        let config = CheckedRuleConfig::SigmaOffset(OffsetConfig::new(3, 0.5).check().unwrap());
        let mut p = EvaluationProtocol::new(config.clone(), &cache).unwrap();
        let means = vec![vec![10.0, 11.0, 12.0], vec![12.0, 11.5, 11.0]];
        let variances = vec![vec![4.0, 2.0, 1.0]; 2];
        let traces = ExplorationTraces::new(&means, &variances).unwrap();
        p.adapt(&traces, 1, &cache).unwrap();
        assert_eq!(p.rule_config(), &config.adapt(&traces, 1, &cache).unwrap());
        // Traces of another length: refused, the adapted rule stays.
        let short = ExplorationTraces::new(&[vec![1.0, 2.0]], &[vec![1.0, 1.0]]).unwrap();
        let before = p.rule_config().clone();
        assert!(p.adapt(&short, 1, &cache).is_err());
        assert_eq!(p.rule_config(), &before);
    }

    #[test]
    fn fixed_length() {
        assert_eq!(decide_fixed(7, 8, 1.0, f64::INFINITY).stop, None);
        assert_eq!(
            decide_fixed(8, 8, 1.0, f64::INFINITY).stop,
            Some(StopReason::MaximumLength)
        );
        // The length comes first when both are reached.
        assert_eq!(
            decide_fixed(8, 8, 200.0, 100.0).stop,
            Some(StopReason::MaximumLength)
        );
    }
}
