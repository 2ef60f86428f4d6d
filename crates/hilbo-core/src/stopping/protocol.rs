//! The *decide* step of an evaluation, written once for every caller: the
//! live engine, its what-if replay and the simulations decide a breath with
//! [`decide_breath`] (an optimisation evaluation) or [`decide_fixed`] (an
//! exploration evaluation: a fixed number of breaths).
//!
//! ```text
//! optimisation, incumbent x* known:  stop = rule(step, N(mu_t, s_t^2), N(mu*, s*^2))    (3.4-3.9)
//! optimisation, no incumbent yet:    stop = step >= N                                    (nothing to beat)
//! exploration:                       stop = step >= n_explore
//! every evaluation:                  stop = stop or elapsed >= max_seconds               (a session's time cap)
//! ```
//!
//! A rule that cannot decide (an error) ends the evaluation as it is
//! ([`StopReason::RuleError`]); the error is handed back for the caller to
//! log. The time cap is checked after the rule, so a breath that both
//! crosses the threshold and reaches the cap is a threshold stop.

use super::{StopReason, StoppingRule, Verdict};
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

#[cfg(test)]
mod tests {
    use super::*;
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
