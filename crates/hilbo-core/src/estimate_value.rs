//! A Gaussian belief about a scalar cost.
//!
//! Estimators produce it after every measurement (`N(mu_t, sigma_t^2)`,
//! thesis eq 2.4), the Gaussian process produces it for the incumbent
//! (`N(mu*, sigma*^2)`, thesis 3.1), and the stopping rules compare the two
//! (thesis eq 3.4).

use serde::{Deserialize, Serialize};

/// Why an [`Estimate`] could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum EstimateError {
    /// The mean was NaN or infinite.
    #[error("estimate mean must be finite, got {0}")]
    NonFiniteMean(f64),
    /// The variance was NaN, infinite or negative.
    #[error("estimate variance must be finite and >= 0, got {0}")]
    BadVariance(f64),
}

/// A Gaussian belief `N(mean, variance)` about a scalar quantity.
///
/// The fields are private so that an `Estimate` always holds a finite mean and
/// a finite, non-negative variance.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawEstimate", into = "RawEstimate")]
pub struct Estimate {
    mean: f64,
    variance: f64,
}

#[derive(Serialize, Deserialize)]
struct RawEstimate {
    mean: f64,
    variance: f64,
}

impl TryFrom<RawEstimate> for Estimate {
    type Error = EstimateError;
    fn try_from(raw: RawEstimate) -> Result<Self, Self::Error> {
        Estimate::new(raw.mean, raw.variance)
    }
}

impl From<Estimate> for RawEstimate {
    fn from(e: Estimate) -> Self {
        RawEstimate {
            mean: e.mean,
            variance: e.variance,
        }
    }
}

impl Estimate {
    /// A belief with the given mean and variance.
    ///
    /// # Errors
    /// [`EstimateError`] when the mean is not finite or the variance is not
    /// finite and non-negative.
    ///
    /// ```
    /// # use hilbo_core::Estimate;
    /// let e = Estimate::new(350.0, 25.0)?;
    /// assert_eq!(e.std_dev(), 5.0);
    /// # Ok::<(), hilbo_core::EstimateError>(())
    /// ```
    pub fn new(mean: f64, variance: f64) -> Result<Self, EstimateError> {
        if !mean.is_finite() {
            return Err(EstimateError::NonFiniteMean(mean));
        }
        if !(variance.is_finite() && variance >= 0.0) {
            return Err(EstimateError::BadVariance(variance));
        }
        Ok(Self { mean, variance })
    }

    /// The mean.
    pub fn mean(&self) -> f64 {
        self.mean
    }

    /// The variance (never negative).
    pub fn variance(&self) -> f64 {
        self.variance
    }

    /// The standard deviation.
    pub fn std_dev(&self) -> f64 {
        self.variance.sqrt()
    }

    /// The belief given two independent beliefs about the same quantity,
    /// the product of the two Gaussians: precisions add, and the mean is the
    /// precision-weighted mean,
    ///
    /// ```text
    /// 1 / v = 1 / v_a + 1 / v_b,   m = v (m_a / v_a + m_b / v_b).
    /// ```
    ///
    /// A belief with variance 0 is certain and wins (two certain ones: their
    /// average).
    ///
    /// ```
    /// # use hilbo_core::Estimate;
    /// let a = Estimate::new(300.0, 100.0)?;
    /// let b = Estimate::new(330.0, 200.0)?;
    /// let f = a.fused(&b);
    /// assert!((f.mean() - 310.0).abs() < 1e-9);
    /// assert!((f.variance() - 200.0 / 3.0).abs() < 1e-9);
    /// # Ok::<(), hilbo_core::EstimateError>(())
    /// ```
    pub fn fused(&self, other: &Estimate) -> Estimate {
        match (self.variance == 0.0, other.variance == 0.0) {
            (true, true) => Estimate {
                mean: 0.5 * (self.mean + other.mean),
                variance: 0.0,
            },
            (true, false) => *self,
            (false, true) => *other,
            (false, false) => {
                let (pa, pb) = (1.0 / self.variance, 1.0 / other.variance);
                let variance = 1.0 / (pa + pb);
                Estimate {
                    mean: variance * (self.mean * pa + other.mean * pb),
                    variance,
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejects_bad_values() {
        assert!(Estimate::new(f64::NAN, 1.0).is_err());
        assert!(Estimate::new(1.0, -1e-12).is_err());
        assert!(Estimate::new(1.0, f64::INFINITY).is_err());
        assert!(Estimate::new(1.0, 0.0).is_ok());
    }

    #[test]
    fn fusing_adds_precisions_and_is_symmetric() {
        let a = Estimate::new(310.0, 400.0).unwrap();
        let b = Estimate::new(290.0, 25.0).unwrap();
        let (ab, ba) = (a.fused(&b), b.fused(&a));
        assert!((ab.mean() - ba.mean()).abs() < 1e-12);
        assert!((ab.variance() - ba.variance()).abs() < 1e-12);
        assert!((1.0 / ab.variance() - (1.0 / 400.0 + 1.0 / 25.0)).abs() < 1e-12);
        // Between the two, nearer the more certain one.
        assert!(ab.mean() > 290.0 && ab.mean() < 300.0);
        assert!(ab.variance() < 25.0);
        // A vague belief hardly moves a sharp one.
        let vague = Estimate::new(1e4, 1e12).unwrap();
        assert!((b.fused(&vague).mean() - 290.0).abs() < 1e-4);
        // A certain belief wins; two certain ones average.
        let sure = Estimate::new(280.0, 0.0).unwrap();
        assert_eq!(a.fused(&sure), sure);
        assert_eq!(sure.fused(&a), sure);
        let other = Estimate::new(300.0, 0.0).unwrap();
        assert_eq!(sure.fused(&other), Estimate::new(290.0, 0.0).unwrap());
    }

    #[test]
    fn serde_round_trip_checks_values() {
        let e = Estimate::new(2.0, 0.5).unwrap();
        let s = serde_json::to_string(&e).unwrap();
        assert_eq!(serde_json::from_str::<Estimate>(&s).unwrap(), e);
        assert!(serde_json::from_str::<Estimate>(r#"{"mean":1.0,"variance":-2.0}"#).is_err());
    }
}
