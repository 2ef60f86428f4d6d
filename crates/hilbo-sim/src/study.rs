//! Statistics of a population study: per-configuration summaries and paired
//! differences between configurations over the same subjects, with seeded
//! bootstrap intervals.
//!
//! For a quantity `y_i` per subject (the share of the achievable reduction
//! a configuration reached), a [`Described`] holds the mean, the median and
//! 95 % percentile-bootstrap intervals of both. For two configurations `a`
//! and `b` run on the same subjects, [`paired`] describes the differences
//! `d_i = y_i(a) - y_i(b)`, so the subject-to-subject spread (some people
//! are easier to optimise than others) cancels:
//!
//! ```text
//! resample r = 1..B:   i*_1..i*_n  uniform with replacement from 1..n   (ChaCha8, seeded)
//!                      m_r = mean(d_{i*}),  med_r = median(d_{i*})
//! 95 % interval:       the 2.5 % and 97.5 % quantiles of m_r (of med_r)
//! ```
//!
//! Quantiles are linear interpolations of the order statistics (type 7 of
//! Hyndman and Fan). An interval that excludes 0 is the "paired margin"
//! the defaults are judged by.
//!
//! # References
//! - B. Efron and R. Tibshirani (1993), *An Introduction to the Bootstrap*,
//!   chapter 13 (percentile intervals).
//! - R. J. Hyndman and Y. Fan (1996), *Sample quantiles in statistical
//!   packages*, The American Statistician 50(4).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Bootstrap resamples used by default.
pub const DEFAULT_RESAMPLES: usize = 10_000;

/// Mean, median and their 95 % bootstrap intervals of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Described {
    /// Sample size.
    pub n: usize,
    /// Mean.
    pub mean: f64,
    /// Median.
    pub median: f64,
    /// 95 % percentile-bootstrap interval of the mean.
    pub mean_ci: (f64, f64),
    /// 95 % percentile-bootstrap interval of the median.
    pub median_ci: (f64, f64),
    /// Values above zero.
    pub positive: usize,
    /// Values below zero.
    pub negative: usize,
}

/// The `q`-quantile (`0 <= q <= 1`) of sorted values, linear interpolation
/// between order statistics (type 7); NaN for an empty slice.
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = q.clamp(0.0, 1.0) * (n - 1) as f64;
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

fn sorted(values: &[f64]) -> Vec<f64> {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// The median; NaN for an empty slice.
pub fn median(values: &[f64]) -> f64 {
    quantile_sorted(&sorted(values), 0.5)
}

/// The mean; NaN for an empty slice.
pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// Describe `values` with `resamples` bootstrap resamples drawn from a
/// ChaCha8 stream seeded by `seed`. `None` for an empty sample or one with
/// a non-finite value.
pub fn describe(values: &[f64], resamples: usize, seed: u64) -> Option<Described> {
    if values.is_empty() || values.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let n = values.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut means = Vec::with_capacity(resamples);
    let mut medians = Vec::with_capacity(resamples);
    let mut draw = vec![0.0; n];
    for _ in 0..resamples.max(1) {
        for d in draw.iter_mut() {
            *d = values[rng.random_range(0..n)];
        }
        means.push(mean(&draw));
        medians.push(median(&draw));
    }
    let (means, medians) = (sorted(&means), sorted(&medians));
    Some(Described {
        n,
        mean: mean(values),
        median: median(values),
        mean_ci: (
            quantile_sorted(&means, 0.025),
            quantile_sorted(&means, 0.975),
        ),
        median_ci: (
            quantile_sorted(&medians, 0.025),
            quantile_sorted(&medians, 0.975),
        ),
        positive: values.iter().filter(|v| **v > 0.0).count(),
        negative: values.iter().filter(|v| **v < 0.0).count(),
    })
}

/// Describe the paired differences `a_i - b_i`. `None` if the lengths
/// differ or as [`describe`].
pub fn paired(a: &[f64], b: &[f64], resamples: usize, seed: u64) -> Option<Described> {
    if a.len() != b.len() {
        return None;
    }
    let d: Vec<f64> = a.iter().zip(b).map(|(x, y)| x - y).collect();
    describe(&d, resamples, seed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_interpolate_order_statistics() {
        let v = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(quantile_sorted(&v, 0.0), 1.0);
        assert_eq!(quantile_sorted(&v, 1.0), 4.0);
        assert!((quantile_sorted(&v, 0.5) - 2.5).abs() < 1e-15);
        assert!((quantile_sorted(&v, 1.0 / 3.0) - 2.0).abs() < 1e-15);
        assert_eq!(median(&[5.0, 1.0, 3.0]), 3.0);
        assert!(quantile_sorted(&[], 0.5).is_nan());
    }

    #[test]
    fn paired_differences_cancel_the_common_part() {
        // Large between-subject spread, a constant +1 shift: every resample
        // of the differences is exactly 1.
        let a: Vec<f64> = (0..20).map(|i| 100.0 * i as f64 + 1.0).collect();
        let b: Vec<f64> = (0..20).map(|i| 100.0 * i as f64).collect();
        let d = paired(&a, &b, 500, 3).unwrap();
        assert!((d.mean - 1.0).abs() < 1e-12 && (d.median - 1.0).abs() < 1e-12);
        assert!((d.mean_ci.0 - 1.0).abs() < 1e-9 && (d.mean_ci.1 - 1.0).abs() < 1e-9);
        assert_eq!((d.positive, d.negative), (20, 0));
        assert!(paired(&a, &b[..3], 10, 0).is_none());
    }

    #[test]
    fn bootstrap_interval_covers_and_is_seeded() {
        let v: Vec<f64> = (0..30).map(|i| ((i * 37) % 11) as f64 - 5.0).collect();
        let a = describe(&v, 2000, 7).unwrap();
        let b = describe(&v, 2000, 7).unwrap();
        assert_eq!(a, b);
        assert!(a.mean_ci.0 < a.mean && a.mean < a.mean_ci.1);
        // Roughly mean +- 1.96 sd / sqrt(n).
        let m = mean(&v);
        let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt();
        let half = 1.96 * sd / (v.len() as f64).sqrt();
        let width = a.mean_ci.1 - a.mean_ci.0;
        assert!(
            (width / (2.0 * half) - 1.0).abs() < 0.2,
            "{width} vs {}",
            2.0 * half
        );
        assert!(describe(&[1.0, f64::NAN], 10, 0).is_none());
        assert!(describe(&[], 10, 0).is_none());
    }
}
