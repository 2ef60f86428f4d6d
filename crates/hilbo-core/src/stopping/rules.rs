//! The three rules and [`Rule`], the one cloneable enum of them that
//! [`CheckedRuleConfig::build`] returns.
//!
//! Each rule sees, after measurement `t` of an evaluation of at most `N`,
//! the estimate `N(mu_t, sigma_t^2)` of the current setting and the
//! incumbent `N(mu*, sigma*^2)`, through their difference
//!
//! ```text
//! x_t - x* ~ N(mu, sigma^2),   mu = mu_t - mu*,   sigma^2 = sigma_t^2 + sigma*^2      (3.4)
//! ```
//!
//! - [`FixedWindow`]: always `N` measurements (the baseline).
//! - [`SigmaOffset`], thesis 3.5: state `X_t = mu`, reward `r(x) = K sigma -
//!   x` for continuing, `g(x) = 0` for stopping; the optimal rule stops at
//!   the first `t` with `mu > K sigma`, computed as `z = mu / sigma > K_t`
//!   ([`standardized_difference`]).
//! - [`GittinsRule`], thesis 3.6-3.9: a measurement is a success when the
//!   probability of improvement `PI = Phi((mu* - mu_t) / sigma)` (3.6)
//!   exceeds `T`; the state is `X_t = (alpha_t + alpha0, beta_t + beta0)`
//!   with the Beta-posterior transition and reward
//!   `r(X_t) = (alpha_t + alpha0) / (alpha_t + alpha0 + beta_t + beta0)`
//!   (3.7); the Gittins index `nu(X_t) = (1 - lambda) min_K {J_t(X_t) = K}`
//!   at discount `lambda = 1 - 1/N` lies in `[0, 1]` (3.8, read from the
//!   table of [`super::GittinsCache`]); the rule continues while
//!   `nu(X_t) > V_t`, with `V` given or set from a minimum success count `s`
//!   over the full window, `V = nu(alpha0 + s, beta0 + N - s)` (3.9).
//!
//! Every rule stops at `N` and never on the threshold before the minimum
//! number of measurements `m`.
//!
//! # References
//!
//! - C. Liu (2018), *Bayesian Optimization of a Wearable Assistive Device
//!   Using an Estimator Stopping Process*, sections 3.2-3.3, eq 3.4-3.9.
//! - T. S. Ferguson (2006), *Optimal Stopping and Applications*, UCLA.

use std::sync::Arc;

use super::config::{CheckedRuleConfig, FixedParams, GittinsRuleParams, OffsetParams, Schedule};
use super::gittins::{GittinsCache, GittinsTable};
use super::measures::{SuccessThreshold, probability_of_improvement, standardized_difference};
use super::{Decision, StatisticKind, StopReason, StoppingError, StoppingRule, Verdict};
use crate::Estimate;

/// Step bookkeeping shared by the rules: steps come 1, 2, ... and end at a
/// stop.
#[derive(Debug, Clone, Default)]
struct Steps {
    last: usize,
    stopped: bool,
}

impl Steps {
    fn reset(&mut self) {
        *self = Self::default();
    }

    fn advance(&mut self, step: usize) -> Result<(), StoppingError> {
        if self.stopped {
            return Err(StoppingError::AlreadyStopped { step: self.last });
        }
        if step != self.last + 1 {
            return Err(StoppingError::StepOutOfOrder {
                expected: self.last + 1,
                got: step,
            });
        }
        self.last = step;
        Ok(())
    }

    fn record(&mut self, verdict: Verdict) -> Verdict {
        self.stopped = matches!(verdict, Verdict::Stop(_));
        verdict
    }
}

/// The verdict at `step` of an evaluation of at most `n` measurements with
/// minimum `m`, given whether the statistic crossed its threshold.
fn verdict(step: usize, n: usize, m: usize, crossed: bool) -> Verdict {
    if crossed && step >= m {
        Verdict::Stop(StopReason::ThresholdCrossed)
    } else if step >= n {
        Verdict::Stop(StopReason::MaximumLength)
    } else {
        Verdict::Continue
    }
}

/// Always `N` measurements.
#[derive(Debug, Clone)]
pub struct FixedWindow {
    n: usize,
    steps: Steps,
}

impl FixedWindow {
    /// The rule for checked settings.
    pub fn new(params: &FixedParams) -> Self {
        Self {
            n: params.n,
            steps: Steps::default(),
        }
    }
}

impl StoppingRule for FixedWindow {
    fn start_evaluation(&mut self) {
        self.steps.reset();
    }

    fn decide(
        &mut self,
        step: usize,
        _current: &Estimate,
        _incumbent: &Estimate,
    ) -> Result<Decision, StoppingError> {
        self.steps.advance(step)?;
        let verdict = self.steps.record(verdict(step, self.n, self.n, false));
        Ok(Decision {
            step,
            verdict,
            kind: StatisticKind::MeasurementCount,
            statistic: step as f64,
            threshold: self.n as f64,
            crossed: false,
            probability_of_improvement: None,
        })
    }

    fn max_measurements(&self) -> usize {
        self.n
    }
}

/// Stop at the first step with `(mu_t - mu*) / sigma > K_t` (thesis 3.5),
/// not before the minimum number of measurements.
#[derive(Debug, Clone)]
pub struct SigmaOffset {
    params: OffsetParams,
    steps: Steps,
}

impl SigmaOffset {
    /// The rule for checked settings.
    pub fn new(params: &OffsetParams) -> Self {
        Self {
            params: params.clone(),
            steps: Steps::default(),
        }
    }
}

impl StoppingRule for SigmaOffset {
    fn start_evaluation(&mut self) {
        self.steps.reset();
    }

    fn decide(
        &mut self,
        step: usize,
        current: &Estimate,
        incumbent: &Estimate,
    ) -> Result<Decision, StoppingError> {
        self.steps.advance(step)?;
        let z = standardized_difference(current, incumbent);
        let k = self.params.k.at(step);
        let crossed = z > k;
        let verdict = self
            .steps
            .record(verdict(step, self.params.n, self.params.m, crossed));
        Ok(Decision {
            step,
            verdict,
            kind: StatisticKind::StandardizedDifference,
            statistic: z,
            threshold: k,
            crossed,
            probability_of_improvement: None,
        })
    }

    fn max_measurements(&self) -> usize {
        self.params.n
    }
}

/// The Gittins-index rule (thesis 3.6-3.9): count a success when
/// `PI > T`, continue while the index of `(alpha0 + successes, beta0 +
/// failures)` at discount `1 - 1/N` exceeds `V_t`.
#[derive(Debug, Clone)]
pub struct GittinsRule {
    n: usize,
    m: usize,
    t: SuccessThreshold,
    v: Schedule,
    table: Arc<GittinsTable>,
    successes: usize,
    failures: usize,
    steps: Steps,
}

impl GittinsRule {
    /// The rule for checked settings, with its index table from `cache`.
    ///
    /// # Errors
    /// [`StoppingError::Gittins`] when the table cannot be computed;
    /// [`StoppingError::IndexThresholdTooHigh`] or
    /// [`StoppingError::MinSuccessesTooHigh`] when a constant `V` is not below
    /// the index after `m` successes and no failures (such a rule would stop
    /// an evaluation of nothing but successes, and with `T = 0` would not be
    /// the fixed window).
    pub fn new(params: &GittinsRuleParams, cache: &GittinsCache) -> Result<Self, StoppingError> {
        let table = cache.table(&params.spec, params.n)?;
        Self::with_table(params, table)
    }

    /// The rule with a table computed elsewhere.
    ///
    /// # Errors
    /// [`StoppingError::WrongTable`] when the table was computed for other
    /// settings or a shorter horizon than `N`; otherwise as [`new`](Self::new).
    pub fn with_table(
        params: &GittinsRuleParams,
        table: Arc<GittinsTable>,
    ) -> Result<Self, StoppingError> {
        if table.spec() != &params.spec || table.horizon() < params.n {
            return Err(StoppingError::WrongTable {
                table_discount: table.spec().discount(),
                table_horizon: table.horizon(),
                discount: params.spec.discount(),
                horizon: params.n,
            });
        }
        let v = params.resolve(&table)?;
        Ok(Self {
            n: params.n,
            m: params.m,
            t: params.t,
            v,
            table,
            successes: 0,
            failures: 0,
            steps: Steps::default(),
        })
    }

    /// Successes in the current evaluation.
    pub fn successes(&self) -> usize {
        self.successes
    }

    /// Failures in the current evaluation.
    pub fn failures(&self) -> usize {
        self.failures
    }

    /// `V_t` after measurement `step` (1-based).
    pub fn index_threshold_at(&self, step: usize) -> f64 {
        self.v.at(step)
    }

    /// The index table the rule uses.
    pub fn table(&self) -> &Arc<GittinsTable> {
        &self.table
    }
}

impl StoppingRule for GittinsRule {
    fn start_evaluation(&mut self) {
        self.steps.reset();
        self.successes = 0;
        self.failures = 0;
    }

    fn decide(
        &mut self,
        step: usize,
        current: &Estimate,
        incumbent: &Estimate,
    ) -> Result<Decision, StoppingError> {
        self.steps.advance(step)?;
        let pi = probability_of_improvement(current, incumbent);
        if self.t.is_success(pi) {
            self.successes += 1;
        } else {
            self.failures += 1;
        }
        // step <= n = horizon, so the state is in the table.
        let index = self.table.index(self.successes, self.failures)?;
        let v = self.v.at(step);
        let crossed = index <= v;
        let verdict = self.steps.record(verdict(step, self.n, self.m, crossed));
        Ok(Decision {
            step,
            verdict,
            kind: StatisticKind::GittinsIndex,
            statistic: index,
            threshold: v,
            crossed,
            probability_of_improvement: Some(pi),
        })
    }

    fn max_measurements(&self) -> usize {
        self.n
    }
}

/// One of the three rules, by value: cloneable (a session engine that holds
/// one can be forked), and what [`CheckedRuleConfig::build`] returns.
#[derive(Debug, Clone)]
pub enum Rule {
    /// Fixed window.
    Fixed(FixedWindow),
    /// Sigma-offset (3.5).
    SigmaOffset(SigmaOffset),
    /// Gittins index (3.6-3.9).
    Gittins(GittinsRule),
}

impl Rule {
    fn inner(&self) -> &dyn StoppingRule {
        match self {
            Rule::Fixed(r) => r,
            Rule::SigmaOffset(r) => r,
            Rule::Gittins(r) => r,
        }
    }

    fn inner_mut(&mut self) -> &mut dyn StoppingRule {
        match self {
            Rule::Fixed(r) => r,
            Rule::SigmaOffset(r) => r,
            Rule::Gittins(r) => r,
        }
    }
}

impl StoppingRule for Rule {
    fn start_evaluation(&mut self) {
        self.inner_mut().start_evaluation();
    }

    fn decide(
        &mut self,
        step: usize,
        current: &Estimate,
        incumbent: &Estimate,
    ) -> Result<Decision, StoppingError> {
        self.inner_mut().decide(step, current, incumbent)
    }

    fn max_measurements(&self) -> usize {
        self.inner().max_measurements()
    }
}

impl CheckedRuleConfig {
    /// Build the rule. A Gittins rule takes its index table from `cache`
    /// (computed there on first use, shared after).
    ///
    /// # Errors
    /// For Gittins: [`StoppingError::Gittins`] when the table cannot be
    /// computed, [`StoppingError::IndexThresholdTooHigh`] or
    /// [`StoppingError::MinSuccessesTooHigh`] when `V` is too high.
    pub fn build(&self, cache: &GittinsCache) -> Result<Rule, StoppingError> {
        Ok(match self {
            CheckedRuleConfig::Fixed(p) => Rule::Fixed(FixedWindow::new(p)),
            CheckedRuleConfig::SigmaOffset(p) => Rule::SigmaOffset(SigmaOffset::new(p)),
            CheckedRuleConfig::Gittins(p) => Rule::Gittins(GittinsRule::new(p, cache)?),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::{
        FixedConfig, GittinsConfig, GittinsError, GittinsParams, OffsetConfig, RuleConfig,
        ThresholdSpec, standard_normal_cdf,
    };
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use std::sync::OnceLock;

    fn est(m: f64, v: f64) -> Estimate {
        Estimate::new(m, v).unwrap()
    }

    fn cache() -> &'static GittinsCache {
        static CACHE: OnceLock<GittinsCache> = OnceLock::new();
        CACHE.get_or_init(GittinsCache::new)
    }

    /// Run a rule over a trace; the verdicts until the stop.
    fn run(rule: &mut dyn StoppingRule, trace: &[Estimate], incumbent: &Estimate) -> Vec<Decision> {
        rule.start_evaluation();
        let mut out = Vec::new();
        for (i, e) in trace.iter().enumerate() {
            let d = rule.decide(i + 1, e, incumbent).unwrap();
            out.push(d);
            if d.is_stop() {
                break;
            }
        }
        out
    }

    fn random_trace(rng: &mut ChaCha8Rng, n: usize) -> Vec<Estimate> {
        // Means wander widely around the incumbent (0) so that PI takes every
        // value including underflow; variances shrink, sometimes to zero.
        let scale = 10f64.powf(rng.random_range(-2.0..3.0));
        (1..=n)
            .map(|t| {
                let mean = scale * rng.random_range(-1.0..1.0);
                let var = if rng.random_bool(0.1) {
                    0.0
                } else {
                    rng.random_range(0.0..1.0) / t as f64
                };
                est(mean, var)
            })
            .collect()
    }

    #[test]
    fn fixed_window_stops_at_n() {
        let mut rule = FixedWindow::new(
            &FixedConfig {
                max_measurements: 3,
            }
            .check()
            .unwrap(),
        );
        let inc = est(0.0, 1.0);
        let ds = run(&mut rule, &[est(9.0, 1.0); 5], &inc);
        assert_eq!(ds.len(), 3);
        assert_eq!(ds[2].verdict, Verdict::Stop(StopReason::MaximumLength));
        assert_eq!(ds[1].verdict, Verdict::Continue);
        assert_eq!((ds[2].statistic, ds[2].threshold), (3.0, 3.0));
        // After the stop: an error until the next evaluation.
        assert_eq!(
            rule.decide(4, &inc, &inc),
            Err(StoppingError::AlreadyStopped { step: 3 })
        );
        rule.start_evaluation();
        assert_eq!(
            rule.decide(2, &inc, &inc),
            Err(StoppingError::StepOutOfOrder {
                expected: 1,
                got: 2
            })
        );
        assert!(rule.decide(1, &inc, &inc).is_ok());
    }

    #[test]
    fn sigma_offset_stops_exactly_at_first_crossing() {
        // Incumbent N(10, 1). Current means and variances give
        // z = (mu - 10) / sqrt(var + 1): 0, 0.4, 0.5 (not > 0.5), 0.6 -> stop at 4.
        let inc = est(10.0, 1.0);
        let trace = [
            est(10.0, 3.0), // z = 0
            est(10.8, 3.0), // z = 0.4
            est(11.0, 3.0), // z = 0.5, equal: not a crossing
            est(11.2, 3.0), // z = 0.6
            est(20.0, 3.0),
        ];
        let params = OffsetConfig::new(10, 0.5).check().unwrap();
        let mut rule = SigmaOffset::new(&params);
        let ds = run(&mut rule, &trace, &inc);
        assert_eq!(ds.len(), 4);
        assert!((ds[1].statistic - 0.4).abs() < 1e-12);
        assert!(!ds[2].crossed);
        assert_eq!(ds[3].verdict, Verdict::Stop(StopReason::ThresholdCrossed));
        assert!((ds[3].statistic - 0.6).abs() < 1e-12);
        assert_eq!(ds[3].threshold, 0.5);
        assert_eq!(ds[3].kind, StatisticKind::StandardizedDifference);

        // Zero variances: the sign of the difference decides.
        let inc0 = est(10.0, 0.0);
        let mut rule = SigmaOffset::new(&OffsetConfig::new(5, 3.0).check().unwrap());
        let ds = run(
            &mut rule,
            &[est(9.0, 0.0), est(10.0, 0.0), est(10.001, 0.0)],
            &inc0,
        );
        assert_eq!(ds.len(), 3);
        assert_eq!(ds[0].statistic, f64::NEG_INFINITY);
        assert_eq!(ds[1].statistic, 0.0);
        assert!(ds[2].is_stop() && ds[2].statistic.is_infinite());
    }

    #[test]
    fn sigma_offset_per_step_thresholds() {
        let inc = est(0.0, 0.5);
        let config = OffsetConfig {
            max_measurements: 3,
            min_measurements: 1,
            offset: ThresholdSpec::PerStep(vec![2.0, 1.5, 0.0]),
        };
        let mut rule = SigmaOffset::new(&config.check().unwrap());
        // z = 1.8 at every step (mean 1.8, var 0.5 + 0.5 = 1).
        let ds = run(&mut rule, &[est(1.8, 0.5); 3], &inc);
        assert_eq!(ds.len(), 2);
        assert_eq!(ds[0].threshold, 2.0);
        assert!(ds[1].is_stop());
        assert_eq!(ds[1].threshold, 1.5);
    }

    #[test]
    fn minimum_measurements_guard() {
        let inc = est(0.0, 1.0);
        let bad = [est(100.0, 1.0); 10];
        // Sigma-offset: crossing from step 1, held until step m = 4.
        let mut config = OffsetConfig::new(10, 0.0);
        config.min_measurements = 4;
        let mut rule = SigmaOffset::new(&config.check().unwrap());
        let ds = run(&mut rule, &bad, &inc);
        assert_eq!(ds.len(), 4);
        assert!(ds[..3].iter().all(|d| d.crossed && !d.is_stop()));
        assert_eq!(ds[3].verdict, Verdict::Stop(StopReason::ThresholdCrossed));
        // Gittins: every measurement a failure, held until m = 6.
        let mut g = GittinsConfig::new(10);
        g.min_measurements = 6;
        let mut rule = GittinsRule::new(&g.check().unwrap(), cache()).unwrap();
        let ds = run(&mut rule, &bad, &inc);
        assert_eq!(ds.len(), 6);
        assert!(ds[..5].iter().all(|d| !d.is_stop()));
        assert!(ds[5].is_stop());
        // The maximum length overrides the guard: m = N.
        let mut config = OffsetConfig::new(3, 0.0);
        config.min_measurements = 3;
        let mut rule = SigmaOffset::new(&config.check().unwrap());
        assert_eq!(run(&mut rule, &bad, &inc).len(), 3);
        // m outside 1..=N is rejected.
        config.min_measurements = 4;
        assert_eq!(
            config.check().unwrap_err(),
            StoppingError::MinMeasurements { value: 4, max: 3 }
        );
        config.min_measurements = 0;
        assert!(config.check().is_err());
    }

    #[test]
    fn gittins_counts_successes_and_uses_the_table() {
        let n = 10;
        let params = GittinsConfig::new(n).check().unwrap();
        let mut rule = GittinsRule::new(&params, cache()).unwrap();
        let table = Arc::clone(rule.table());
        // V from s = N / 2 = 5: the index of (1 + 5, 1 + 5).
        let v = table.get(5, 5).unwrap();
        assert_eq!(rule.index_threshold_at(1), v);
        let inc = est(0.0, 1.0);
        rule.start_evaluation();
        // Success (PI = Phi(1) > 0.5), then failures (PI = Phi(-1)).
        let d1 = rule.decide(1, &est(-1.0, 0.0), &inc).unwrap();
        assert_eq!(d1.statistic, table.get(1, 0).unwrap());
        assert!((d1.probability_of_improvement.unwrap() - standard_normal_cdf(1.0)).abs() < 1e-15);
        assert_eq!(d1.verdict, Verdict::Continue);
        let mut step = 1;
        loop {
            step += 1;
            let d = rule.decide(step, &est(1.0, 0.0), &inc).unwrap();
            assert_eq!(d.statistic, table.get(1, step - 1).unwrap());
            assert_eq!((rule.successes(), rule.failures()), (1, step - 1));
            if d.is_stop() {
                // Stops at the first state whose index is not above V.
                assert!(d.statistic <= v);
                assert!(table.get(1, step - 2).unwrap() > v);
                break;
            }
        }
        rule.start_evaluation();
        assert_eq!((rule.successes(), rule.failures()), (0, 0));
    }

    #[test]
    fn v_from_half_the_window() {
        for n in [2, 7, 45] {
            let params = GittinsConfig::new(n).check().unwrap();
            assert_eq!(params.min_successes(), Some(n / 2));
            let rule = GittinsRule::new(&params, cache()).unwrap();
            let spec = params.spec();
            assert!((spec.discount() - (1.0 - 1.0 / n as f64)).abs() < 1e-15);
            let direct = spec.index(n / 2, n - n / 2).unwrap();
            assert!((rule.index_threshold_at(3) - direct).abs() <= spec.tolerance());
        }
        // A table for other settings is refused.
        let other = GittinsParams::new(0.5).check().unwrap().table(8).unwrap();
        assert!(matches!(
            GittinsRule::with_table(&GittinsConfig::new(8).check().unwrap(), Arc::new(other)),
            Err(StoppingError::WrongTable { horizon: 8, .. })
        ));
        // Given directly instead.
        let mut g = GittinsConfig::new(8);
        g.index_threshold = Some(ThresholdSpec::Constant(0.4));
        let rule = GittinsRule::new(&g.check().unwrap(), cache()).unwrap();
        assert_eq!(rule.index_threshold_at(1), 0.4);
        // Not both.
        g.min_successes = Some(3);
        assert_eq!(g.check().unwrap_err(), StoppingError::ThresholdConflict);
    }

    #[test]
    fn gittins_rejects_out_of_range_thresholds() {
        let mut g = GittinsConfig::new(10);
        g.success_threshold = 1.0;
        assert_eq!(g.check().unwrap_err(), StoppingError::SuccessThreshold(1.0));
        g.success_threshold = 0.5;
        g.index_threshold = Some(ThresholdSpec::Constant(1.5));
        assert!(matches!(
            g.check().unwrap_err(),
            StoppingError::IndexThreshold { step: None, .. }
        ));
        g.index_threshold = Some(ThresholdSpec::PerStep(vec![0.5; 9]));
        assert_eq!(
            g.check().unwrap_err(),
            StoppingError::ThresholdLength {
                len: 9,
                expected: 10
            }
        );
        let mut steps = vec![0.5; 10];
        steps[6] = f64::NAN;
        g.index_threshold = Some(ThresholdSpec::PerStep(steps));
        assert!(matches!(
            g.check().unwrap_err(),
            StoppingError::IndexThreshold { step: Some(7), .. }
        ));
        // V above the index after one success: rejected when built.
        g.index_threshold = Some(ThresholdSpec::Constant(0.99));
        let err = GittinsRule::new(&g.check().unwrap(), cache()).unwrap_err();
        assert!(
            matches!(err, StoppingError::IndexThresholdTooHigh { .. }),
            "{err}"
        );
        g.index_threshold = None;
        g.min_successes = Some(10);
        let err = GittinsRule::new(&g.check().unwrap(), cache()).unwrap_err();
        let StoppingError::MinSuccessesTooHigh { max, .. } = err else {
            panic!("{err}")
        };
        assert!(max < 10);
        g.min_successes = Some(max);
        assert!(GittinsRule::new(&g.check().unwrap(), cache()).is_ok());
        g.min_successes = Some(11);
        assert_eq!(
            g.check().unwrap_err(),
            StoppingError::MinSuccesses { value: 11, max: 10 }
        );
        let one = GittinsConfig::new(1);
        assert_eq!(
            one.check().unwrap_err(),
            StoppingError::MaxMeasurements { value: 1, min: 2 }
        );
        let mut p = GittinsConfig::new(10);
        p.alpha0 = 0.0;
        assert!(matches!(
            p.check().unwrap_err(),
            StoppingError::Gittins(GittinsError::Prior { name: "alpha", .. })
        ));
    }

    #[test]
    fn gittins_zero_threshold_is_the_fixed_window_on_extreme_traces() {
        // PI underflows to 0 (z = 100) or is exactly 0 (zero variances).
        let inc = est(0.0, 0.0);
        let trace: Vec<Estimate> = (0..45)
            .map(|i| {
                if i % 2 == 0 {
                    est(100.0, 1.0)
                } else {
                    est(1.0, 0.0)
                }
            })
            .collect();
        assert_eq!(probability_of_improvement(&trace[0], &inc), 0.0);
        assert_eq!(probability_of_improvement(&trace[1], &inc), 0.0);
        for m in [1, 5] {
            let mut g = GittinsConfig::new(45);
            g.success_threshold = 0.0;
            g.min_measurements = m;
            let mut rule = GittinsRule::new(&g.check().unwrap(), cache()).unwrap();
            let ds = run(&mut rule, &trace, &inc);
            assert_eq!(ds.len(), 45);
            assert_eq!(ds[44].verdict, Verdict::Stop(StopReason::MaximumLength));
            assert!(ds.iter().all(|d| !d.crossed));
        }
        // With T > 0 the same trace stops early.
        let mut g = GittinsConfig::new(45);
        g.success_threshold = 1e-300;
        let mut rule = GittinsRule::new(&g.check().unwrap(), cache()).unwrap();
        assert!(run(&mut rule, &trace, &inc).len() < 45);
    }

    #[test]
    fn config_from_toml_and_names() {
        let c: RuleConfig = toml::from_str(
            r#"
            rule = "offset"
            max_measurements = 45
            min_measurements = 3
            offset = 0.25
            "#,
        )
        .unwrap();
        assert_eq!(c.kind().name(), "offset");
        let checked = c.check().unwrap();
        assert_eq!(checked.max_measurements(), 45);
        assert_eq!(checked.to_config(), c);
        let c: RuleConfig = toml::from_str(
            r#"
            rule = "gittins"
            max_measurements = 45
            success_threshold = 0.35
            index_threshold = [0.1, 0.2]
            "#,
        )
        .unwrap();
        assert!(matches!(
            c.check().unwrap_err(),
            StoppingError::ThresholdLength {
                len: 2,
                expected: 45
            }
        ));
        let c: RuleConfig = toml::from_str("rule = \"fixed\"\nmax_measurements = 45").unwrap();
        assert_eq!(c.kind(), "fixed".parse().unwrap());
        assert!(
            toml::from_str::<RuleConfig>("rule = \"fixed\"\nmax_measurements = 4\nk = 1").is_err()
        );
        assert!(toml::from_str::<RuleConfig>("rule = \"other\"\nmax_measurements = 4").is_err());
        assert!("sigma".parse::<super::super::RuleKind>().is_err());
        let json = serde_json::to_string(&RuleConfig::Gittins(GittinsConfig::new(9))).unwrap();
        assert!(json.contains("\"rule\":\"gittins\""), "{json}");
        let back: RuleConfig = serde_json::from_str(&json).unwrap();
        assert_eq!(back, RuleConfig::Gittins(GittinsConfig::new(9)));
    }

    #[test]
    fn the_checked_config_reads_its_thresholds() {
        let c = OffsetConfig::new(3, 0.25);
        let checked = RuleConfig::SigmaOffset(c).check().unwrap();
        assert_eq!(checked.threshold(), Some(0.25));
        assert_eq!(checked.per_step_thresholds(), None);
        assert_eq!(checked.min_measurements(), 1);
        let mut c = OffsetConfig::new(3, 0.0);
        c.offset = ThresholdSpec::PerStep(vec![0.3, 0.2, 0.1]);
        c.min_measurements = 2;
        let checked = RuleConfig::SigmaOffset(c).check().unwrap();
        assert_eq!(checked.threshold(), None);
        assert_eq!(checked.per_step_thresholds(), Some(&[0.3, 0.2, 0.1][..]));
        assert_eq!(checked.min_measurements(), 2);
        let checked = RuleConfig::Gittins(GittinsConfig::new(4)).check().unwrap();
        assert_eq!(
            checked.threshold(),
            Some(super::super::RULE_SUCCESS_THRESHOLD)
        );
        assert_eq!(checked.per_step_thresholds(), None);
        let mut g = GittinsConfig::new(3);
        g.index_threshold = Some(ThresholdSpec::PerStep(vec![0.5, 0.4, 0.3]));
        let checked = RuleConfig::Gittins(g).check().unwrap();
        assert_eq!(checked.per_step_thresholds(), Some(&[0.5, 0.4, 0.3][..]));
        let fixed = RuleConfig::Fixed(FixedConfig {
            max_measurements: 3,
        })
        .check()
        .unwrap();
        assert_eq!(
            (fixed.threshold(), fixed.per_step_thresholds()),
            (None, None)
        );
    }

    #[test]
    fn rules_from_config_run_and_fork() {
        let inc = est(0.0, 1.0);
        for text in [
            "rule = \"fixed\"\nmax_measurements = 6",
            "rule = \"offset\"\nmax_measurements = 6\noffset = 0.5",
            "rule = \"gittins\"\nmax_measurements = 6",
        ] {
            let c: RuleConfig = toml::from_str(text).unwrap();
            let mut rule = c.check().unwrap().build(cache()).unwrap();
            assert_eq!(rule.max_measurements(), 6);
            let mut fork = rule.clone();
            let ds = run(&mut rule, &[est(-0.1, 1.0); 6], &inc);
            assert_eq!(ds.len(), 6, "{text}");
            assert_eq!(run(&mut fork, &[est(-0.1, 1.0); 6], &inc), ds);
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]

        /// T = 0 never stops before N: identical to the fixed window,
        /// whatever the estimates.
        #[test]
        fn gittins_zero_threshold_equals_fixed_window(
            seed in any::<u64>(),
            n in 2usize..46,
            m in 1usize..6,
        ) {
            let m = m.min(n);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let trace = random_trace(&mut rng, n);
            let inc = est(rng.random_range(-1.0..1.0), rng.random_range(0.0..0.5));
            let mut g = GittinsConfig::new(n);
            g.success_threshold = 0.0;
            g.min_measurements = m;
            let mut gittins = GittinsRule::new(&g.check().unwrap(), cache()).unwrap();
            let mut fixed = FixedWindow::new(&FixedConfig { max_measurements: n }.check().unwrap());
            let a: Vec<Verdict> = run(&mut gittins, &trace, &inc).iter().map(|d| d.verdict).collect();
            let b: Vec<Verdict> = run(&mut fixed, &trace, &inc).iter().map(|d| d.verdict).collect();
            prop_assert_eq!(a.len(), n);
            prop_assert_eq!(a, b);
        }

        /// Sigma-offset stops at the first step (from m on) with z > K, or at N.
        #[test]
        fn sigma_offset_first_crossing(
            seed in any::<u64>(),
            n in 1usize..30,
            k in -2.0f64..2.0,
            m in 1usize..5,
        ) {
            let m = m.min(n);
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let trace = random_trace(&mut rng, n);
            let inc = est(0.0, rng.random_range(0.0..0.5));
            let mut config = OffsetConfig::new(n, k);
            config.min_measurements = m;
            let mut rule = SigmaOffset::new(&config.check().unwrap());
            let ds = run(&mut rule, &trace, &inc);
            let expected = trace
                .iter()
                .enumerate()
                .position(|(i, e)| i + 1 >= m && {
                    let diff = e.mean() - inc.mean();
                    let sd = (e.variance() + inc.variance()).sqrt();
                    if sd > 0.0 { diff > k * sd } else { diff > 0.0 || (diff >= 0.0 && k < 0.0) }
                })
                .map_or(n, |i| i + 1);
            prop_assert_eq!(ds.len(), expected);
        }
    }
}
