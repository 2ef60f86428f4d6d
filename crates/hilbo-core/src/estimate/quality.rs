//! Breath quality checks: per-breath plausibility rules on VO2, VCO2, RER
//! and time.
//!
//! The default ranges are the project's own (no reference in the code or in
//! `docs/`; `docs/live-session.md` lists them); they are set in
//! [`BreathFilterConfig::default`], which the engine and `hilbo estimate`
//! use, and a caller can pass other limits (e.g. the Python
//! `MetabolicEstimator(breath_filter=...)`).
//!
//! A breath is rejected, with a [`RejectReason`], when
//!
//! - its time, VO2 or VCO2 is NaN or infinite ([`RejectReason::NonFinite`]);
//! - VO2 or VCO2 is outside `[lo, hi]` mL/min (default 100-3000;
//!   [`RejectReason::Vo2OutOfRange`], [`RejectReason::Vco2OutOfRange`]);
//!   values in L/min instead of mL/min fall below the range;
//! - RER = VCO2 / VO2 is outside `[lo, hi]` (default 0.6-2.2;
//!   [`RejectReason::RerOutOfRange`]);
//! - its time equals ([`RejectReason::DuplicateTime`]) or precedes
//!   ([`RejectReason::TimeBackwards`]) the last accepted breath's.
//!
//! Checks run in this order and the first failing one names the reason. An
//! accepted breath that follows the previous accepted one by more than
//! `max_gap_s` (default 30 s) is accepted and flagged as a [`Gap`]. Every
//! breath is counted: `accepted + sum(rejected) = breaths seen`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::{Breath, EstimatorError};

/// Why a breath was rejected.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum RejectReason {
    /// Time, VO2 or VCO2 is NaN or infinite.
    NonFinite,
    /// VO2 outside the allowed range.
    Vo2OutOfRange,
    /// VCO2 outside the allowed range.
    Vco2OutOfRange,
    /// RER outside the allowed range.
    RerOutOfRange,
    /// Same time as the last accepted breath.
    DuplicateTime,
    /// Earlier than the last accepted breath.
    TimeBackwards,
}

impl RejectReason {
    /// Every reason, in check order.
    pub const ALL: [RejectReason; 6] = [
        RejectReason::NonFinite,
        RejectReason::Vo2OutOfRange,
        RejectReason::Vco2OutOfRange,
        RejectReason::RerOutOfRange,
        RejectReason::DuplicateTime,
        RejectReason::TimeBackwards,
    ];

    /// The snake_case name used in JSON output.
    pub fn as_str(self) -> &'static str {
        match self {
            RejectReason::NonFinite => "non_finite",
            RejectReason::Vo2OutOfRange => "vo2_out_of_range",
            RejectReason::Vco2OutOfRange => "vco2_out_of_range",
            RejectReason::RerOutOfRange => "rer_out_of_range",
            RejectReason::DuplicateTime => "duplicate_time",
            RejectReason::TimeBackwards => "time_backwards",
        }
    }
}

impl std::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Limits of the breath filter (unchecked; [`BreathFilter::new`] checks them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BreathFilterConfig {
    /// Allowed VO2, mL/min (inclusive).
    pub vo2_range_ml_min: (f64, f64),
    /// Allowed VCO2, mL/min (inclusive).
    pub vco2_range_ml_min: (f64, f64),
    /// Allowed RER (inclusive).
    pub rer_range: (f64, f64),
    /// A longer interval between accepted breaths is flagged as a gap, s.
    pub max_gap_s: f64,
}

impl Default for BreathFilterConfig {
    fn default() -> Self {
        Self {
            vo2_range_ml_min: (100.0, 3000.0),
            vco2_range_ml_min: (100.0, 3000.0),
            rer_range: (0.6, 2.2),
            max_gap_s: 30.0,
        }
    }
}

fn check_range(
    field: &'static str,
    (lo, hi): (f64, f64),
    allowed: &'static str,
) -> Result<(), EstimatorError> {
    if !(lo.is_finite() && lo >= 0.0) {
        return Err(EstimatorError::InvalidConfig {
            field,
            value: lo,
            allowed,
        });
    }
    if !(hi.is_finite() && hi > lo) {
        return Err(EstimatorError::InvalidConfig {
            field,
            value: hi,
            allowed,
        });
    }
    Ok(())
}

/// A gap between two accepted breaths.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gap {
    /// Time of the breath before the gap, s.
    pub after_s: f64,
    /// Length of the gap, s.
    pub length_s: f64,
}

/// The outcome of checking one breath.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Verdict {
    /// Usable; `gap` is set when it follows a gap.
    Accepted {
        /// The gap before this breath, if longer than `max_gap_s`.
        gap: Option<Gap>,
    },
    /// Not usable.
    Rejected(RejectReason),
}

impl Verdict {
    /// Whether the breath was accepted.
    pub fn is_accepted(&self) -> bool {
        matches!(self, Verdict::Accepted { .. })
    }
}

/// Counts of a filter's decisions.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct QualityReport {
    /// Accepted breaths.
    pub accepted: usize,
    /// Rejected breaths by reason (only reasons that occurred).
    pub rejected: BTreeMap<RejectReason, usize>,
    /// Gaps longer than `max_gap_s`.
    pub gaps: Vec<Gap>,
}

impl QualityReport {
    /// Total rejected breaths.
    pub fn rejected_total(&self) -> usize {
        self.rejected.values().sum()
    }
}

/// A checked breath filter with its running counts.
#[derive(Debug, Clone)]
pub struct BreathFilter {
    config: BreathFilterConfig,
    last_time: Option<f64>,
    report: QualityReport,
}

impl BreathFilter {
    /// A filter with checked limits.
    ///
    /// # Errors
    /// [`EstimatorError::InvalidConfig`] when a range is not finite, negative
    /// or empty, or `max_gap_s` is not positive.
    pub fn new(config: BreathFilterConfig) -> Result<Self, EstimatorError> {
        check_range(
            "vo2_range_ml_min",
            config.vo2_range_ml_min,
            "finite with 0 <= lo < hi",
        )?;
        check_range(
            "vco2_range_ml_min",
            config.vco2_range_ml_min,
            "finite with 0 <= lo < hi",
        )?;
        check_range("rer_range", config.rer_range, "finite with 0 <= lo < hi")?;
        if !(config.max_gap_s.is_finite() && config.max_gap_s > 0.0) {
            return Err(EstimatorError::InvalidConfig {
                field: "max_gap_s",
                value: config.max_gap_s,
                allowed: "finite and > 0",
            });
        }
        Ok(Self {
            config,
            last_time: None,
            report: QualityReport::default(),
        })
    }

    /// The limits.
    pub fn config(&self) -> &BreathFilterConfig {
        &self.config
    }

    /// Check one breath, count the decision and return it.
    pub fn check(&mut self, breath: &Breath) -> Verdict {
        let verdict = self.judge(breath);
        match verdict {
            Verdict::Accepted { gap } => {
                self.report.accepted += 1;
                self.last_time = Some(breath.time_s);
                if let Some(g) = gap {
                    self.report.gaps.push(g);
                }
            }
            Verdict::Rejected(reason) => {
                *self.report.rejected.entry(reason).or_insert(0) += 1;
            }
        }
        verdict
    }

    fn judge(&self, b: &Breath) -> Verdict {
        let c = &self.config;
        if !(b.time_s.is_finite() && b.vo2_ml_min.is_finite() && b.vco2_ml_min.is_finite()) {
            return Verdict::Rejected(RejectReason::NonFinite);
        }
        let inside = |v: f64, (lo, hi): (f64, f64)| v >= lo && v <= hi;
        if !inside(b.vo2_ml_min, c.vo2_range_ml_min) {
            return Verdict::Rejected(RejectReason::Vo2OutOfRange);
        }
        if !inside(b.vco2_ml_min, c.vco2_range_ml_min) {
            return Verdict::Rejected(RejectReason::Vco2OutOfRange);
        }
        if !inside(b.rer(), c.rer_range) {
            return Verdict::Rejected(RejectReason::RerOutOfRange);
        }
        let mut gap = None;
        if let Some(prev) = self.last_time {
            let dt = b.time_s - prev;
            let tol = 1e-9 * prev.abs().max(1.0);
            if dt.abs() <= tol {
                return Verdict::Rejected(RejectReason::DuplicateTime);
            }
            if dt < 0.0 {
                return Verdict::Rejected(RejectReason::TimeBackwards);
            }
            if dt > c.max_gap_s {
                gap = Some(Gap {
                    after_s: prev,
                    length_s: dt,
                });
            }
        }
        Verdict::Accepted { gap }
    }

    /// The counts so far.
    pub fn report(&self) -> &QualityReport {
        &self.report
    }

    /// Forget the last time and the counts (a new condition).
    pub fn reset(&mut self) {
        self.last_time = None;
        self.report = QualityReport::default();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_reason_is_exercised_and_counted() {
        let mut f = BreathFilter::new(BreathFilterConfig::default()).unwrap();
        let cases = [
            (Breath::new(0.0, 1000.0, 850.0), None),
            (
                Breath::new(f64::NAN, 1000.0, 850.0),
                Some(RejectReason::NonFinite),
            ),
            (
                Breath::new(3.0, f64::INFINITY, 850.0),
                Some(RejectReason::NonFinite),
            ),
            // L/min instead of mL/min falls below the range
            (
                Breath::new(3.0, 1.0, 0.85),
                Some(RejectReason::Vo2OutOfRange),
            ),
            (
                Breath::new(3.0, 3500.0, 850.0),
                Some(RejectReason::Vo2OutOfRange),
            ),
            (
                Breath::new(3.0, 1000.0, 50.0),
                Some(RejectReason::Vco2OutOfRange),
            ),
            (
                Breath::new(3.0, 1000.0, 500.0),
                Some(RejectReason::RerOutOfRange),
            ),
            (
                Breath::new(3.0, 1000.0, 2300.0),
                Some(RejectReason::RerOutOfRange),
            ),
            (
                Breath::new(0.0, 1000.0, 850.0),
                Some(RejectReason::DuplicateTime),
            ),
            (
                Breath::new(-1.0, 1000.0, 850.0),
                Some(RejectReason::TimeBackwards),
            ),
            (Breath::new(2.5, 1000.0, 850.0), None),
        ];
        for (b, want) in &cases {
            let v = f.check(b);
            match want {
                None => assert!(v.is_accepted(), "{b:?} -> {v:?}"),
                Some(r) => assert_eq!(v, Verdict::Rejected(*r), "{b:?}"),
            }
        }
        let r = f.report();
        assert_eq!(r.accepted, 2);
        assert_eq!(r.accepted + r.rejected_total(), cases.len());
        for reason in RejectReason::ALL {
            assert!(
                r.rejected.get(&reason).copied().unwrap_or(0) > 0,
                "{reason}"
            );
        }
        assert_eq!(r.rejected[&RejectReason::Vo2OutOfRange], 2);
        assert_eq!(r.rejected[&RejectReason::NonFinite], 2);
        assert!(r.gaps.is_empty());
    }

    #[test]
    fn gaps_are_flagged_not_rejected() {
        let mut f = BreathFilter::new(BreathFilterConfig::default()).unwrap();
        assert!(f.check(&Breath::new(10.0, 1000.0, 850.0)).is_accepted());
        let v = f.check(&Breath::new(45.0, 1000.0, 850.0));
        assert_eq!(
            v,
            Verdict::Accepted {
                gap: Some(Gap {
                    after_s: 10.0,
                    length_s: 35.0
                })
            }
        );
        assert_eq!(f.report().gaps.len(), 1);
        f.reset();
        assert_eq!(f.report(), &QualityReport::default());
    }

    #[test]
    fn config_is_checked() {
        let bad = BreathFilterConfig {
            rer_range: (1.0, 0.5),
            ..Default::default()
        };
        assert!(matches!(
            BreathFilter::new(bad),
            Err(EstimatorError::InvalidConfig {
                field: "rer_range",
                ..
            })
        ));
        let bad = BreathFilterConfig {
            max_gap_s: 0.0,
            ..Default::default()
        };
        assert!(BreathFilter::new(bad).is_err());
    }

    #[test]
    fn reasons_serialise_snake_case() {
        let s = serde_json::to_string(&RejectReason::Vo2OutOfRange).unwrap();
        assert_eq!(s, "\"vo2_out_of_range\"");
        for r in RejectReason::ALL {
            assert_eq!(
                serde_json::to_string(&r).unwrap(),
                format!("\"{}\"", r.as_str())
            );
        }
    }
}
