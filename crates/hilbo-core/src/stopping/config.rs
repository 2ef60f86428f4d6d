//! Rule configs: unchecked (serde, for TOML and the command line) and
//! checked (cannot hold a bad value), in the style of linfa's `ParamGuard`.

use std::str::FromStr;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use super::gittins::{DEFAULT_TOLERANCE, GittinsCache, GittinsParams, GittinsSpec, GittinsTable};
use super::measures::SuccessThreshold;
use super::{
    ExplorationTraces, RULE_SUCCESS_THRESHOLD, StoppingError, adaptive_gittins_thresholds,
    adaptive_offset_thresholds,
};

/// A threshold as written in a config: one value for every step, or one
/// value per step (`N` of them; Algorithm 2 produces these).
///
/// In TOML: `offset = 0.5` or `offset = [0.9, 0.8, ...]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum ThresholdSpec {
    /// The same threshold at every step.
    Constant(f64),
    /// Threshold `i` applies after measurement `i + 1`.
    PerStep(Vec<f64>),
}

/// A checked threshold schedule.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Schedule {
    Constant(f64),
    PerStep(Arc<[f64]>),
}

impl Schedule {
    /// The threshold after measurement `step` (1-based, `1..=N`).
    pub(super) fn at(&self, step: usize) -> f64 {
        match self {
            Schedule::Constant(v) => *v,
            Schedule::PerStep(v) => v[step.clamp(1, v.len()) - 1],
        }
    }

    /// The constant value, if the schedule is one.
    fn constant(&self) -> Option<f64> {
        match self {
            Schedule::Constant(v) => Some(*v),
            Schedule::PerStep(_) => None,
        }
    }

    /// The per-step values, if the schedule has them.
    fn per_step(&self) -> Option<&[f64]> {
        match self {
            Schedule::Constant(_) => None,
            Schedule::PerStep(v) => Some(v),
        }
    }

    fn to_spec(&self) -> ThresholdSpec {
        match self {
            Schedule::Constant(v) => ThresholdSpec::Constant(*v),
            Schedule::PerStep(v) => ThresholdSpec::PerStep(v.to_vec()),
        }
    }

    /// Check every value with `ok`, and the length of a per-step vector.
    fn check(
        spec: &ThresholdSpec,
        n: usize,
        ok: impl Fn(f64) -> bool,
        err: impl Fn(Option<usize>, f64) -> StoppingError,
    ) -> Result<Self, StoppingError> {
        match spec {
            ThresholdSpec::Constant(v) => {
                if ok(*v) {
                    Ok(Schedule::Constant(*v))
                } else {
                    Err(err(None, *v))
                }
            }
            ThresholdSpec::PerStep(values) => {
                if values.len() != n {
                    return Err(StoppingError::ThresholdLength {
                        len: values.len(),
                        expected: n,
                    });
                }
                if let Some((i, v)) = values.iter().enumerate().find(|(_, v)| !ok(**v)) {
                    return Err(err(Some(i + 1), *v));
                }
                Ok(Schedule::PerStep(values.as_slice().into()))
            }
        }
    }
}

fn one() -> usize {
    1
}

fn rule_success_threshold() -> f64 {
    RULE_SUCCESS_THRESHOLD
}

fn default_prior() -> f64 {
    1.0
}

fn default_tolerance() -> f64 {
    DEFAULT_TOLERANCE
}

fn check_lengths(n: usize, m: usize, min_n: usize) -> Result<(), StoppingError> {
    if n < min_n {
        return Err(StoppingError::MaxMeasurements {
            value: n,
            min: min_n,
        });
    }
    if !(1..=n).contains(&m) {
        return Err(StoppingError::MinMeasurements { value: m, max: n });
    }
    Ok(())
}

/// Unchecked fixed-window settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixedConfig {
    /// Measurements per evaluation, `N >= 1`.
    pub max_measurements: usize,
}

/// Checked fixed-window settings.
#[derive(Debug, Clone, PartialEq)]
pub struct FixedParams {
    pub(super) n: usize,
}

impl FixedParams {
    /// `N`.
    pub fn max_measurements(&self) -> usize {
        self.n
    }
}

impl FixedConfig {
    /// Validate.
    ///
    /// # Errors
    /// [`StoppingError::MaxMeasurements`] when `N = 0`.
    pub fn check(&self) -> Result<FixedParams, StoppingError> {
        check_lengths(self.max_measurements, 1, 1)?;
        Ok(FixedParams {
            n: self.max_measurements,
        })
    }
}

/// Unchecked sigma-offset settings (3.5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OffsetConfig {
    /// Maximum measurements per evaluation, `N >= 1`.
    pub max_measurements: usize,
    /// No stop on the threshold before this many measurements, `1..=N`.
    /// Default 1 (no guard).
    #[serde(default = "one")]
    pub min_measurements: usize,
    /// `K`: stop at the first step with `(mu_t - mu*) / sigma > K`. Any
    /// number but NaN (`+inf` never stops on the threshold); higher is more
    /// risk averse.
    pub offset: ThresholdSpec,
}

impl OffsetConfig {
    /// Settings with a constant `K` and no minimum.
    pub fn new(max_measurements: usize, offset: f64) -> Self {
        Self {
            max_measurements,
            min_measurements: 1,
            offset: ThresholdSpec::Constant(offset),
        }
    }

    /// Validate.
    ///
    /// # Errors
    /// [`StoppingError::MaxMeasurements`], [`StoppingError::MinMeasurements`],
    /// [`StoppingError::Offset`] (a NaN `K`) or
    /// [`StoppingError::ThresholdLength`] (a per-step vector not of length `N`).
    pub fn check(&self) -> Result<OffsetParams, StoppingError> {
        let (n, m) = (self.max_measurements, self.min_measurements);
        check_lengths(n, m, 1)?;
        let k = Schedule::check(
            &self.offset,
            n,
            |k| !k.is_nan(),
            |step, value| StoppingError::Offset { step, value },
        )?;
        Ok(OffsetParams { n, m, k })
    }
}

/// Checked sigma-offset settings.
#[derive(Debug, Clone, PartialEq)]
pub struct OffsetParams {
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) k: Schedule,
}

impl OffsetParams {
    /// `N`.
    pub fn max_measurements(&self) -> usize {
        self.n
    }

    /// The minimum number of measurements.
    pub fn min_measurements(&self) -> usize {
        self.m
    }

    /// `K_t` after measurement `step` (1-based).
    pub fn offset_at(&self, step: usize) -> f64 {
        self.k.at(step)
    }
}

/// Unchecked Gittins-rule settings (3.6-3.9).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GittinsConfig {
    /// Maximum measurements per evaluation, `N >= 2`; the discount is
    /// `1 - 1/N`.
    pub max_measurements: usize,
    /// No stop on the threshold before this many measurements, `1..=N`.
    /// Default 1 (no guard).
    #[serde(default = "one")]
    pub min_measurements: usize,
    /// `T` in `[0, 1)`: a measurement is a success when `PI > T`. Default
    /// [`RULE_SUCCESS_THRESHOLD`] (0.5); `T = 0` is the fixed window.
    #[serde(default = "rule_success_threshold")]
    pub success_threshold: f64,
    /// `V` given directly, constant or per step, in `[0, 1]`: continue while
    /// the index is above it. Excludes `min_successes`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index_threshold: Option<ThresholdSpec>,
    /// `s` in `0..=N`: `V = nu(alpha0 + s, beta0 + N - s)` (3.9). Default
    /// `floor(N / 2)` when `index_threshold` is not given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_successes: Option<usize>,
    /// Prior pseudo-successes `alpha0 > 0`. Default 1.
    #[serde(default = "default_prior")]
    pub alpha0: f64,
    /// Prior pseudo-failures `beta0 > 0`. Default 1.
    #[serde(default = "default_prior")]
    pub beta0: f64,
    /// Tolerance of the Gittins indices. Default `1e-6`.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
}

impl GittinsConfig {
    /// Settings with the defaults: `T =` [`RULE_SUCCESS_THRESHOLD`],
    /// `s = floor(N / 2)`, uniform prior, no minimum, tolerance `1e-6`.
    pub fn new(max_measurements: usize) -> Self {
        Self {
            max_measurements,
            min_measurements: 1,
            success_threshold: RULE_SUCCESS_THRESHOLD,
            index_threshold: None,
            min_successes: None,
            alpha0: 1.0,
            beta0: 1.0,
            tolerance: DEFAULT_TOLERANCE,
        }
    }

    /// Validate the values that need no index table (those that do are
    /// checked by [`GittinsRule::new`](super::GittinsRule::new)).
    ///
    /// # Errors
    /// [`StoppingError::MaxMeasurements`] (`N < 2`),
    /// [`StoppingError::MinMeasurements`], [`StoppingError::SuccessThreshold`],
    /// [`StoppingError::IndexThreshold`], [`StoppingError::ThresholdLength`],
    /// [`StoppingError::MinSuccesses`] (`s > N`),
    /// [`StoppingError::ThresholdConflict`] and [`StoppingError::Gittins`]
    /// (bad prior or tolerance).
    pub fn check(&self) -> Result<GittinsRuleParams, StoppingError> {
        let (n, m) = (self.max_measurements, self.min_measurements);
        check_lengths(n, m, 2)?;
        let t = SuccessThreshold::new(self.success_threshold)?;
        let v = match (&self.index_threshold, self.min_successes) {
            (Some(_), Some(_)) => return Err(StoppingError::ThresholdConflict),
            (Some(spec), None) => IndexThreshold::Given(Schedule::check(
                spec,
                n,
                |v| (0.0..=1.0).contains(&v),
                |step, value| StoppingError::IndexThreshold { step, value },
            )?),
            (None, Some(s)) if s > n => {
                return Err(StoppingError::MinSuccesses { value: s, max: n });
            }
            (None, Some(s)) => IndexThreshold::MinSuccesses(s),
            (None, None) => IndexThreshold::MinSuccesses(n / 2),
        };
        let spec = GittinsParams {
            discount: 1.0 - 1.0 / n as f64,
            alpha: self.alpha0,
            beta: self.beta0,
            tolerance: self.tolerance,
        }
        .check()?;
        Ok(GittinsRuleParams { n, m, t, v, spec })
    }
}

/// How `V` is set.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum IndexThreshold {
    Given(Schedule),
    MinSuccesses(usize),
}

/// Checked Gittins-rule settings (the table-dependent checks happen when
/// the rule is built).
#[derive(Debug, Clone, PartialEq)]
pub struct GittinsRuleParams {
    pub(super) n: usize,
    pub(super) m: usize,
    pub(super) t: SuccessThreshold,
    pub(super) v: IndexThreshold,
    pub(super) spec: GittinsSpec,
}

impl GittinsRuleParams {
    /// `N`.
    pub fn max_measurements(&self) -> usize {
        self.n
    }

    /// The minimum number of measurements.
    pub fn min_measurements(&self) -> usize {
        self.m
    }

    /// `T`.
    pub fn success_threshold(&self) -> SuccessThreshold {
        self.t
    }

    /// The index settings: discount `1 - 1/N`, prior, tolerance.
    pub fn spec(&self) -> &GittinsSpec {
        &self.spec
    }

    /// The minimum success count `s`, when `V` is set from one.
    pub fn min_successes(&self) -> Option<usize> {
        match self.v {
            IndexThreshold::MinSuccesses(s) => Some(s),
            IndexThreshold::Given(_) => None,
        }
    }

    /// Resolve `V` against the table and check it (see
    /// [`StoppingError::IndexThresholdTooHigh`]).
    pub(super) fn resolve(&self, table: &GittinsTable) -> Result<Schedule, StoppingError> {
        let n = self.n;
        let m = self.m.max(1);
        let limit = table.index(m, 0)?;
        match &self.v {
            IndexThreshold::Given(Schedule::Constant(v)) => {
                if *v < limit {
                    Ok(Schedule::Constant(*v))
                } else {
                    Err(StoppingError::IndexThresholdTooHigh {
                        value: *v,
                        limit,
                        min_measurements: m,
                    })
                }
            }
            IndexThreshold::Given(per_step) => Ok(per_step.clone()),
            IndexThreshold::MinSuccesses(s) => {
                let v = table.index(*s, n - s)?;
                if v < limit {
                    Ok(Schedule::Constant(v))
                } else {
                    // V(s) rises with s: report the largest s that passes.
                    let mut max = 0;
                    for cand in 0..=n {
                        if table.index(cand, n - cand)? < limit {
                            max = cand;
                        }
                    }
                    Err(StoppingError::MinSuccessesTooHigh {
                        value: *s,
                        max,
                        index_threshold: v,
                        limit,
                        min_measurements: m,
                    })
                }
            }
        }
    }
}

/// A stopping rule's settings, selected by name (`rule = "fixed"`,
/// `"offset"` or `"gittins"`), as read from an experiment's TOML:
///
/// ```toml
/// [stopping]
/// rule = "offset"
/// max_measurements = 45
/// min_measurements = 3
/// offset = 0.25
/// ```
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "rule")]
pub enum RuleConfig {
    /// Fixed window.
    #[serde(rename = "fixed")]
    Fixed(FixedConfig),
    /// Sigma-offset.
    #[serde(rename = "offset")]
    SigmaOffset(OffsetConfig),
    /// Gittins index.
    #[serde(rename = "gittins")]
    Gittins(GittinsConfig),
}

/// The three rule names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RuleKind {
    /// `fixed`.
    Fixed,
    /// `offset`.
    Offset,
    /// `gittins`.
    Gittins,
}

impl RuleKind {
    /// The name used in configs and on the command line.
    pub fn name(&self) -> &'static str {
        match self {
            RuleKind::Fixed => "fixed",
            RuleKind::Offset => "offset",
            RuleKind::Gittins => "gittins",
        }
    }
}

impl FromStr for RuleKind {
    type Err = StoppingError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "fixed" => Ok(RuleKind::Fixed),
            "offset" => Ok(RuleKind::Offset),
            "gittins" => Ok(RuleKind::Gittins),
            other => Err(StoppingError::UnknownRule(other.to_string())),
        }
    }
}

impl std::fmt::Display for RuleKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl RuleConfig {
    /// The rule `kind` with maximum length `n` and the threshold
    /// `threshold` (`K` of sigma-offset, the success threshold `T` of
    /// Gittins; the fixed window has none), every other setting at its
    /// default. The one constructor of a rule by kind, for the sessions'
    /// and the simulations' configs alike; [`check`](Self::check) checks
    /// the threshold.
    pub fn of_kind(kind: RuleKind, n: usize, threshold: f64) -> Self {
        match kind {
            RuleKind::Fixed => RuleConfig::Fixed(FixedConfig {
                max_measurements: n,
            }),
            RuleKind::Offset => RuleConfig::SigmaOffset(OffsetConfig::new(n, threshold)),
            RuleKind::Gittins => {
                let mut c = GittinsConfig::new(n);
                c.success_threshold = threshold;
                RuleConfig::Gittins(c)
            }
        }
    }

    /// The same rule with at least `m` measurements before a threshold stop
    /// (the fixed window, which has no threshold stop, is unchanged).
    #[must_use]
    pub fn with_min_measurements(mut self, m: usize) -> Self {
        match &mut self {
            RuleConfig::Fixed(_) => {}
            RuleConfig::SigmaOffset(c) => c.min_measurements = m,
            RuleConfig::Gittins(c) => c.min_measurements = m,
        }
        self
    }

    /// Which rule.
    pub fn kind(&self) -> RuleKind {
        match self {
            RuleConfig::Fixed(_) => RuleKind::Fixed,
            RuleConfig::SigmaOffset(_) => RuleKind::Offset,
            RuleConfig::Gittins(_) => RuleKind::Gittins,
        }
    }

    /// Validate.
    ///
    /// # Errors
    /// As the variant's `check`.
    pub fn check(&self) -> Result<CheckedRuleConfig, StoppingError> {
        Ok(match self {
            RuleConfig::Fixed(c) => CheckedRuleConfig::Fixed(c.check()?),
            RuleConfig::SigmaOffset(c) => CheckedRuleConfig::SigmaOffset(c.check()?),
            RuleConfig::Gittins(c) => CheckedRuleConfig::Gittins(c.check()?),
        })
    }
}

/// Checked settings of one of the rules.
#[derive(Debug, Clone, PartialEq)]
pub enum CheckedRuleConfig {
    /// Fixed window.
    Fixed(FixedParams),
    /// Sigma-offset.
    SigmaOffset(OffsetParams),
    /// Gittins index.
    Gittins(GittinsRuleParams),
}

impl CheckedRuleConfig {
    /// Which rule.
    pub fn kind(&self) -> RuleKind {
        match self {
            CheckedRuleConfig::Fixed(_) => RuleKind::Fixed,
            CheckedRuleConfig::SigmaOffset(_) => RuleKind::Offset,
            CheckedRuleConfig::Gittins(_) => RuleKind::Gittins,
        }
    }

    /// `N`.
    pub fn max_measurements(&self) -> usize {
        match self {
            CheckedRuleConfig::Fixed(p) => p.n,
            CheckedRuleConfig::SigmaOffset(p) => p.n,
            CheckedRuleConfig::Gittins(p) => p.n,
        }
    }

    /// No stop on the threshold before this many measurements (1 for the
    /// fixed window, which never stops on one).
    pub fn min_measurements(&self) -> usize {
        match self {
            CheckedRuleConfig::Fixed(_) => 1,
            CheckedRuleConfig::SigmaOffset(p) => p.m,
            CheckedRuleConfig::Gittins(p) => p.m,
        }
    }

    /// The rule's constant threshold: Gittins `T` (a measurement is a
    /// success when `PI > T`) or a constant offset `K`; `None` for the fixed
    /// window and for per-step offsets.
    pub fn threshold(&self) -> Option<f64> {
        match self {
            CheckedRuleConfig::Fixed(_) => None,
            CheckedRuleConfig::SigmaOffset(p) => p.k.constant(),
            CheckedRuleConfig::Gittins(p) => Some(p.t.value()),
        }
    }

    /// The per-step thresholds in force, if any (offset `K_i` or Gittins
    /// `V_i`; entry `i` applies after measurement `i + 1`), as after
    /// [`adapt`](Self::adapt).
    pub fn per_step_thresholds(&self) -> Option<&[f64]> {
        match self {
            CheckedRuleConfig::Fixed(_) => None,
            CheckedRuleConfig::SigmaOffset(p) => p.k.per_step(),
            CheckedRuleConfig::Gittins(p) => match &p.v {
                IndexThreshold::Given(s) => s.per_step(),
                IndexThreshold::MinSuccesses(_) => None,
            },
        }
    }

    /// The same rule with per-step thresholds from the exploration phase's
    /// traces (Algorithm 2, window `window`): `K_t` for sigma-offset, `V_t`
    /// for Gittins (replacing a given `V` or `s`). A fixed window is returned
    /// unchanged.
    ///
    /// # Errors
    /// [`StoppingError::ThresholdLength`] when the traces do not have `N`
    /// measurements; for Gittins, as [`build`](Self::build).
    pub fn adapt(
        &self,
        traces: &ExplorationTraces,
        window: usize,
        cache: &GittinsCache,
    ) -> Result<CheckedRuleConfig, StoppingError> {
        let n = self.max_measurements();
        if !matches!(self, CheckedRuleConfig::Fixed(_)) && traces.measurements() != n {
            return Err(StoppingError::ThresholdLength {
                len: traces.measurements(),
                expected: n,
            });
        }
        Ok(match self {
            CheckedRuleConfig::Fixed(p) => CheckedRuleConfig::Fixed(p.clone()),
            CheckedRuleConfig::SigmaOffset(p) => {
                let k = adaptive_offset_thresholds(traces, window);
                CheckedRuleConfig::SigmaOffset(OffsetParams {
                    k: Schedule::PerStep(k.into()),
                    ..p.clone()
                })
            }
            CheckedRuleConfig::Gittins(p) => {
                let table = cache.table(&p.spec, n)?;
                let v = adaptive_gittins_thresholds(traces, window, p.t, &table)?;
                CheckedRuleConfig::Gittins(GittinsRuleParams {
                    v: IndexThreshold::Given(Schedule::PerStep(v.into())),
                    ..p.clone()
                })
            }
        })
    }

    /// Back to an unchecked config (for writing the settings used, e.g.
    /// after [`adapt`](Self::adapt)).
    pub fn to_config(&self) -> RuleConfig {
        match self {
            CheckedRuleConfig::Fixed(p) => RuleConfig::Fixed(FixedConfig {
                max_measurements: p.n,
            }),
            CheckedRuleConfig::SigmaOffset(p) => RuleConfig::SigmaOffset(OffsetConfig {
                max_measurements: p.n,
                min_measurements: p.m,
                offset: p.k.to_spec(),
            }),
            CheckedRuleConfig::Gittins(p) => {
                let (index_threshold, min_successes) = match &p.v {
                    IndexThreshold::Given(s) => (Some(s.to_spec()), None),
                    IndexThreshold::MinSuccesses(s) => (None, Some(*s)),
                };
                RuleConfig::Gittins(GittinsConfig {
                    max_measurements: p.n,
                    min_measurements: p.m,
                    success_threshold: p.t.value(),
                    index_threshold,
                    min_successes,
                    alpha0: p.spec.alpha(),
                    beta0: p.spec.beta(),
                    tolerance: p.spec.tolerance(),
                })
            }
        }
    }
}
