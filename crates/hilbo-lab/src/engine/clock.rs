//! The session clock: how a breath's cart time is judged against it before
//! the breath filter sees it ([`Admission`]; out-of-range times, forward
//! jumps beyond `max_breath_gap_s`, and the re-anchoring after
//! [`REANCHOR_BREATHS`] consistent breaths). See the engine's module
//! documentation, *Session clock*.

use hilbo_core::estimate::{Breath, Verdict as BreathVerdict};

use super::{Engine, Phase};

/// Consecutive breaths beyond `max_breath_gap_s` that must agree on a new
/// cart clock before the session clock follows it (see the module
/// documentation, *Session clock*).
pub const REANCHOR_BREATHS: usize = 5;

/// The largest magnitude of a cart timestamp (s) the engine takes: about
/// 317 years, far beyond a Unix-epoch clock (1.8e9 s), yet small enough
/// that a tick of 0.1 s still changes the number (`f64` spacing at 1e10 is
/// 2e-6 s).
pub const MAX_CART_TIME_S: f64 = 1.0e10;

/// How a breath relates to the session clock, judged before it is handled
/// ([`Engine::admission`]); handling it gives the same verdict.
#[derive(Debug, Clone, PartialEq)]
pub enum Admission {
    /// Plausible and accepted by the breath filter: the session clock moves
    /// to its time.
    Accepted,
    /// The last of [`REANCHOR_BREATHS`] consecutive, mutually consistent
    /// breaths beyond `max_breath_gap_s`: the session clock re-anchors to it
    /// (an alarm; the evaluation restarts).
    Reanchor {
        /// How far ahead of the session clock it is (s).
        jump_s: f64,
    },
    /// Rejected, with the reason journaled; the session clock stays.
    Rejected {
        /// `time_jump`, `time_out_of_range` or a breath filter reason.
        reason: String,
    },
}

impl Admission {
    /// Whether handling the breath moves the session clock.
    pub fn moves_clock(&self) -> bool {
        !matches!(self, Admission::Rejected { .. })
    }
}

/// A run of breaths beyond the allowed jump that agree with each other.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct JumpRun {
    pub(super) last_s: f64,
    pub(super) count: usize,
}

/// How the clock checks classify a breath before the filter sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum ClockClass {
    /// Rejected by the clock checks (reason), with the jump run to keep.
    Rejected(&'static str, Option<JumpRun>),
    /// Up to the breath filter.
    Filter,
    /// Re-anchor (the filter accepts it).
    Reanchor(f64),
}

impl Engine {
    /// How the breath `(time_s, vo2, vco2)` would be handled now, without
    /// handling it: whether it is accepted and moves the session clock, or
    /// re-anchors it, or is rejected (and why). A runner asks this before it
    /// inserts the ticks a breath's time implies, so that a rejected breath
    /// moves no clock.
    pub fn admission(&self, time_s: f64, vo2_ml_min: f64, vco2_ml_min: f64) -> Admission {
        let breath = Breath::new(time_s, vo2_ml_min, vco2_ml_min);
        match self.clock_class(&breath) {
            ClockClass::Rejected(reason, _) => Admission::Rejected {
                reason: reason.to_string(),
            },
            ClockClass::Reanchor(jump_s) => Admission::Reanchor { jump_s },
            ClockClass::Filter => match self.filter.clone().check(&breath) {
                BreathVerdict::Accepted { .. } => Admission::Accepted,
                BreathVerdict::Rejected(r) => Admission::Rejected {
                    reason: r.as_str().to_string(),
                },
            },
        }
    }

    /// The clock checks of a breath (see the module documentation): a
    /// timestamp beyond [`MAX_CART_TIME_S`] is out of range; once the
    /// session runs, one more than `max_breath_gap_s` ahead of the session
    /// clock is a jump, unless it is the [`REANCHOR_BREATHS`]-th of
    /// consecutive jumped breaths, each at most `max_breath_gap_s` after the
    /// one before and each acceptable to the filter.
    pub(super) fn clock_class(&self, b: &Breath) -> ClockClass {
        let t = b.time_s;
        if !t.is_finite() {
            return ClockClass::Filter;
        }
        if t.abs() > MAX_CART_TIME_S {
            return ClockClass::Rejected("time_out_of_range", self.jump_run);
        }
        if self.phase == Phase::Idle {
            return ClockClass::Filter;
        }
        let gap = self.config.max_breath_gap_s();
        let jump = t - self.time_s;
        if jump <= gap {
            return ClockClass::Filter;
        }
        if !self.filter.clone().check(b).is_accepted() {
            // Implausible gases: the filter's reason, and no vote for a new
            // clock.
            return ClockClass::Filter;
        }
        let run = match self.jump_run {
            Some(r) if t > r.last_s && t - r.last_s <= gap => JumpRun {
                last_s: t,
                count: r.count + 1,
            },
            _ => JumpRun {
                last_s: t,
                count: 1,
            },
        };
        if run.count >= REANCHOR_BREATHS {
            ClockClass::Reanchor(jump)
        } else {
            ClockClass::Rejected("time_jump", Some(run))
        }
    }
}
