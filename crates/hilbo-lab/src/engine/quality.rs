//! The plausibility check of a finished evaluation: its breaths as a whole.
//!
//! A single breath the filter accepts can still belong to a measurement
//! that went wrong: a mask that leaks dilutes both gases, so VCO2 / VO2
//! (the respiratory exchange ratio, RER) jumps; a person who holds the
//! rails or stumbles changes the breathing pattern; a cart that drops
//! breaths leaves gaps. With `RER_k = VCO2_k / VO2_k` of the evaluation's
//! breaths `k = 1..n` (those counted for it, after its last restart) and
//! `t_k` their times, the evaluation is flagged when
//!
//! ```text
//! max_k |RER_k - RER_{k-1}|                   > max_rer_step
//! |mean(RER_1..RER_h) - mean(RER_h+1..RER_n)| > max_rer_shift   (h = n / 2, n >= 6)
//! max_k (t_k - t_{k-1})                       > max_breath_interval_s
//! ```
//!
//! (`[quality]`, [`crate::config::QualitySpec`]). A flag is an alarm, not a
//! verdict: the operator, who saw the person, confirms it by marking the
//! evaluation invalid.

use crate::config::QualitySpec;

/// Breaths in each half for the half-to-half RER comparison.
pub const MIN_HALF_BREATHS: usize = 3;

/// Why the breaths `(time_s, vo2, vco2)` of one evaluation look
/// implausible, or `None`. Breaths with a non-positive VO2 are skipped for
/// the RER (the breath filter rejects them before they get here).
pub fn implausible(breaths: &[(f64, f64, f64)], spec: &QualitySpec) -> Option<String> {
    let mut why = Vec::new();
    let rer: Vec<f64> = breaths
        .iter()
        .filter(|b| b.1 > 0.0)
        .map(|b| b.2 / b.1)
        .collect();
    if let Some((k, step)) = first_max(rer.windows(2).map(|w| (w[1] - w[0]).abs())) {
        if step > spec.max_rer_step {
            why.push(format!(
                "the RER changed by {step:.2} between breaths {} and {} (limit {})",
                k + 1,
                k + 2,
                spec.max_rer_step
            ));
        }
    }
    if rer.len() >= 2 * MIN_HALF_BREATHS {
        let h = rer.len() / 2;
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        let (a, b) = (mean(&rer[..h]), mean(&rer[h..]));
        if (a - b).abs() > spec.max_rer_shift {
            why.push(format!(
                "the mean RER moved from {a:.2} in the first half to {b:.2} in the second (limit {})",
                spec.max_rer_shift
            ));
        }
    }
    if let Some((k, gap)) = first_max(breaths.windows(2).map(|w| w[1].0 - w[0].0)) {
        if gap > spec.max_breath_interval_s {
            why.push(format!(
                "{gap:.1} s passed between breaths {} and {} (limit {} s)",
                k + 1,
                k + 2,
                spec.max_breath_interval_s
            ));
        }
    }
    (!why.is_empty()).then(|| why.join("; "))
}

/// The position and value of the first largest of `values`.
fn first_max(values: impl Iterator<Item = f64>) -> Option<(usize, f64)> {
    values.enumerate().fold(None, |best, (k, v)| match best {
        Some((_, b)) if b >= v => best,
        _ => Some((k, v)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` breaths every 2.5 s at VO2 1000 mL/min with RER `rer(k)`.
    fn breaths(n: usize, rer: impl Fn(usize) -> f64) -> Vec<(f64, f64, f64)> {
        (0..n)
            .map(|k| (2.5 * k as f64, 1000.0, 1000.0 * rer(k)))
            .collect()
    }

    #[test]
    fn steady_breaths_with_ordinary_noise_pass() {
        let spec = QualitySpec::default();
        // +-0.03 breath to breath around 0.85, every 2.5 s.
        let b = breaths(20, |k| 0.85 + if k % 2 == 0 { 0.03 } else { -0.03 });
        assert_eq!(implausible(&b, &spec), None);
        assert_eq!(implausible(&[], &spec), None);
        assert_eq!(implausible(&b[..1], &spec), None);
    }

    #[test]
    fn a_sudden_rer_jump_between_breaths_is_flagged() {
        let spec = QualitySpec::default();
        // A leak at breath 8: RER 0.85 -> 1.25 for one breath.
        let b = breaths(16, |k| if k == 7 { 1.25 } else { 0.85 });
        let why = implausible(&b, &spec).expect("flagged");
        assert!(
            why.contains("breaths 7 and 8") && why.contains("0.40"),
            "{why}"
        );
        // Just under the limit: not flagged.
        let b = breaths(16, |k| if k == 7 { 1.14 } else { 0.85 });
        assert_eq!(implausible(&b, &spec), None);
    }

    #[test]
    fn a_shift_between_the_halves_is_flagged() {
        let spec = QualitySpec::default();
        // A slow drift 0.80 -> 1.02 in small steps: no single step is large,
        // the halves differ by about 0.11... then 0.2.
        let slow = breaths(12, |k| 0.80 + 0.02 * k as f64);
        let halves = implausible(&slow, &spec);
        assert_eq!(halves, None, "a 0.12 shift is within 0.15");
        let b = breaths(12, |k| 0.80 + 0.035 * k as f64);
        let why = implausible(&b, &spec).expect("flagged");
        assert!(
            why.contains("first half") && !why.contains("between breaths"),
            "{why}"
        );
        // Too few breaths for halves: a shift alone is not judged.
        let b = breaths(5, |k| 0.80 + 0.07 * k as f64);
        assert_eq!(implausible(&b, &spec), None);
    }

    #[test]
    fn a_long_gap_between_breaths_is_flagged() {
        let spec = QualitySpec {
            max_breath_interval_s: 10.0,
            ..QualitySpec::default()
        };
        let mut b = breaths(10, |_| 0.85);
        for x in b.iter_mut().skip(6) {
            x.0 += 12.0;
        }
        let why = implausible(&b, &spec).expect("flagged");
        assert!(
            why.contains("14.5 s") && why.contains("breaths 6 and 7"),
            "{why}"
        );
        let b = breaths(10, |_| 0.85);
        assert_eq!(implausible(&b, &spec), None);
    }
}
