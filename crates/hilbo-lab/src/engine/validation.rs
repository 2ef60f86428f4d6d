//! The validation phase (thesis 4.2, Table 4.2): the conditions (OPT, OFF,
//! FIX) measured in a seeded random order for `validation.duration_s` each,
//! and the reductions between them with delta-method intervals
//! ([`validation_reductions`]):
//!
//! ```text
//! r  ≈ 100 (1 - mu_a / mu_b)
//! sd ≈ (100 / mu_b) sqrt(s_a^2 + (mu_a / mu_b)^2 s_b^2)
//! ```

use serde::{Deserialize, Serialize};

use hilbo_core::Estimate;
use hilbo_core::stopping::StopReason;

use crate::config::Condition;

use super::{Action, AlarmKind, CostInterval, Engine, Phase, Proposer, guard_ok};

/// A result of the validation phase: one condition measured for
/// `validation.duration_s` (thesis 4.2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationResult {
    /// The condition.
    pub condition: Condition,
    /// `OPT`, `OFF`, `FIX` (`FIX 2`, ... when there are several fixed
    /// settings): the names of Table 4.2.
    #[serde(default)]
    pub label: String,
    /// Position in the measured (seeded random) order, 0-based.
    #[serde(default)]
    pub order: usize,
    /// The setting measured (`None`: zero assistance).
    pub setting: Option<Vec<f64>>,
    /// Start of its measurement (s, session time).
    #[serde(default)]
    pub start_s: f64,
    /// End (s).
    #[serde(default)]
    pub end_s: f64,
    /// Accepted breaths used.
    #[serde(default)]
    pub breaths: usize,
    /// [`StopReason::Duration`] when measured for the full duration;
    /// otherwise why it ended ([`StopReason::Stopped`],
    /// [`StopReason::Skipped`]). `None` only in journals that predate the
    /// field (written there as an empty string or not at all).
    #[serde(default, with = "super::reason_or_empty")]
    pub reason: Option<StopReason>,
    /// Its estimate (the UKF's steady-state cost at the end).
    pub estimate: Option<Estimate>,
    /// The same with a 95 % interval.
    #[serde(default)]
    pub cost: Option<CostInterval>,
}

/// A reduction of the validation table: `100 (1 - cost(condition) /
/// cost(against))` in percent, with a delta-method interval (see
/// [`validation_reductions`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValidationReduction {
    /// The condition (`OPT`, `FIX`, ...).
    pub condition: String,
    /// What it is compared against (`OFF`, `FIX`, ...).
    pub against: String,
    /// The reduction (%); positive: `condition` costs less.
    pub reduction_pct: f64,
    /// Its standard deviation (%, delta method).
    pub sd_pct: f64,
    /// `reduction_pct - 1.96 sd_pct`.
    pub lower95_pct: f64,
    /// `reduction_pct + 1.96 sd_pct`.
    pub upper95_pct: f64,
}

/// The reductions of Table 4.2 from the validation results: every measured
/// condition against every zero-assistance (`OFF`) condition (OPT vs OFF,
/// FIX vs OFF), then the best setting against every fixed one (OPT vs FIX).
///
/// With `a ~ N(mu_a, s_a^2)` the condition's cost and `b ~ N(mu_b, s_b^2)`
/// the reference's, taken as independent (separate breaths; the estimator
/// only borrows the previous level as its start value, eq 2.1), the
/// reduction `r = 100 (1 - a / b)` has, to first order (delta method),
///
/// ```text
/// r  ≈ 100 (1 - mu_a / mu_b)
/// sd ≈ (100 / mu_b) sqrt(s_a^2 + (mu_a / mu_b)^2 s_b^2)
/// ```
///
/// Conditions without an estimate, and references whose mean is not
/// positive, are left out.
pub fn validation_reductions(results: &[ValidationResult]) -> Vec<ValidationReduction> {
    let pair = |a: &ValidationResult, b: &ValidationResult| -> Option<ValidationReduction> {
        let (ea, eb) = (a.estimate?, b.estimate?);
        let (ma, mb) = (ea.mean(), eb.mean());
        if mb <= 0.0 {
            return None;
        }
        let q = ma / mb;
        let r = 100.0 * (1.0 - q);
        let sd = 100.0 / mb * (ea.variance() + q * q * eb.variance()).sqrt();
        Some(ValidationReduction {
            condition: a.label.clone(),
            against: b.label.clone(),
            reduction_pct: r,
            sd_pct: sd,
            lower95_pct: r - 1.96 * sd,
            upper95_pct: r + 1.96 * sd,
        })
    };
    let mut sorted: Vec<&ValidationResult> = results.iter().collect();
    sorted.sort_by_key(|v| match v.condition {
        Condition::Best => 0,
        Condition::Fixed(_) => 1,
        Condition::Zero => 2,
    });
    let mut out = Vec::new();
    for b in sorted.iter().filter(|v| v.condition == Condition::Zero) {
        for a in sorted.iter().filter(|v| v.condition != Condition::Zero) {
            out.extend(pair(a, b));
        }
    }
    for b in sorted
        .iter()
        .filter(|v| matches!(v.condition, Condition::Fixed(_)))
    {
        for a in sorted.iter().filter(|v| v.condition == Condition::Best) {
            out.extend(pair(a, b));
        }
    }
    out
}

/// The Table 4.2 names of checked validation conditions: `OPT`, `OFF`,
/// `FIX` (numbered `FIX 1`, `FIX 2`, ... when there are several; repeated
/// `OPT` or `OFF` are numbered the same way).
pub fn validation_labels(conditions: &[Condition]) -> Vec<String> {
    let base = |c: &Condition| match c {
        Condition::Best => "OPT",
        Condition::Zero => "OFF",
        Condition::Fixed(_) => "FIX",
    };
    let mut seen = std::collections::BTreeMap::<&str, usize>::new();
    let totals = conditions.iter().fold(
        std::collections::BTreeMap::<&str, usize>::new(),
        |mut m, c| {
            *m.entry(base(c)).or_default() += 1;
            m
        },
    );
    conditions
        .iter()
        .map(|c| {
            let b = base(c);
            let k = seen.entry(b).or_default();
            *k += 1;
            if totals.get(b).copied().unwrap_or(0) > 1 {
                format!("{b} {k}")
            } else {
                b.to_string()
            }
        })
        .collect()
}

impl Engine {
    pub(super) fn start_validation_condition(&mut self, out: &mut Vec<Action>) {
        let Some(&ci) = self.validation_order.get(self.validation_next) else {
            return self.finish_session(out);
        };
        let of = self
            .validation_of
            .get(self.validation_next)
            .copied()
            .flatten();
        self.validation_next += 1;
        let setting = match &self.config.validation()[ci] {
            Condition::Best => match self.best_setting() {
                Some(x) if guard_ok(&self.config, &x) => Some(x),
                _ => {
                    self.alarm(
                        AlarmKind::ProposalFailed,
                        "no best setting to validate (nothing was told to the optimiser): OPT skipped"
                            .into(),
                        out,
                    );
                    return self.start_validation_condition(out);
                }
            },
            Condition::Zero => None,
            Condition::Fixed(x) => Some(x.clone()),
        };
        let proposer = match of {
            Some(_) => Proposer::Remeasure,
            None => Proposer::Operator,
        };
        self.begin(Phase::Validation, setting, proposer, out);
        if let Some(c) = self.current.as_mut() {
            c.condition = Some(ci);
            c.remeasure_of = of;
        }
    }
}
