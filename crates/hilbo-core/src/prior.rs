//! Priors on the GP hyperparameters, evaluated in log space (thesis 1.3).
//!
//! The MAP fit optimises `t = ln p` for every positive hyperparameter `p`
//! (lengthscales, signal variance, homoscedastic noise variance), so a prior
//! density `p_P(p)` enters as the density of `t`, Jacobian included:
//! `ln p_T(t) = ln p_P(e^t) + t`.
//!
//! - **Log-normal** `ln p ~ N(mu, sigma^2)`:
//!   `ln p_T(t) = -(t - mu)^2 / (2 sigma^2) - ln(sigma sqrt(2 pi))`,
//!   `d/dt = -(t - mu) / sigma^2`.
//! - **Gamma** with shape `a` and rate `b` (mean `a / b`):
//!   `ln p_T(t) = a ln b - ln Gamma(a) + a t - b e^t`, `d/dt = a - b e^t`
//!   (the mode in `t` is at `p = a / b`).
//!
//! # Defaults
//!
//! [`HyperPriors::default`] assumes what the fit guarantees: inputs in the
//! unit cube and standardised outputs (zero mean, unit variance, per-point
//! noise variances divided by the output variance).
//!
//! - Lengthscales: `Gamma(3, 6)` (BoTorch's `SingleTaskGP` prior before
//!   version 0.12): mean 0.5, mode in log space at 0.5, 95 % of the mass in
//!   about `[0.1, 1.2]`. It keeps lengthscales at the scale of the cube, where
//!   a handful of evaluations per dimension can inform them, and its
//!   exponential tail `e^{-6 l}` stops an irrelevant input's lengthscale
//!   from running off, which matters with 10 to 50 points in 6 dimensions.
//!   (BoTorch's newer dimension-scaled `LogNormal(sqrt 2 + ln(d)/2, sqrt 3)`
//!   is available as [`LengthscalePrior::DimensionScaled`], in the form
//!   BoTorch's MAP fit actually optimises: see there.)
//! - Signal variance: `LogNormal(0, 1)`: with standardised outputs the
//!   variance of `f` is at most about 1 (less when the per-point noise takes
//!   a share), so the prior is centred at 1 with 95 % in `[0.14, 7.1]`, in
//!   the spirit of Spearmint's log-normal amplitude prior. BoTorch's old
//!   `Gamma(2, 0.15)` (mean 13) is so weak that it pushes the amplitude up
//!   when data are few.
//! - Homoscedastic noise variance (only when learned; the per-point
//!   variances from the estimator are fixed): `LogNormal(-4, 1)` (BoTorch
//!   0.12+), median 0.018 of the output variance: an extra term that stays
//!   small unless the data ask for it.
//! - The constant mean has a flat prior inside its box bounds.
//!
//! # References
//!
//! - J. Snoek, H. Larochelle and R. P. Adams (2012), Practical Bayesian
//!   optimization of machine learning algorithms (Spearmint).
//! - M. Balandat et al. (2020), BoTorch, `botorch/models/utils/gpytorch_modules.py`.
//! - C. Hvarfner, E. O. Hellsten and L. Nardi (2024), Vanilla Bayesian
//!   optimization performs great in high dimensions, ICML.

use serde::{Deserialize, Serialize};

/// Why a prior could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PriorError {
    /// A parameter is out of range.
    #[error("{prior} prior: `{field}` = {value} is invalid: must be {allowed}")]
    BadParameter {
        /// The prior family.
        prior: &'static str,
        /// The parameter.
        field: &'static str,
        /// Value given.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
}

/// A prior on a positive hyperparameter (checked on construction).
///
/// Serialised as `{"kind": "log_normal", "mu": .., "sigma": ..}` or
/// `{"kind": "gamma", "shape": .., "rate": ..}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "PriorKind", into = "PriorKind")]
pub struct Prior(PriorKind);

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
enum PriorKind {
    LogNormal { mu: f64, sigma: f64 },
    Gamma { shape: f64, rate: f64 },
}

impl TryFrom<PriorKind> for Prior {
    type Error = PriorError;
    fn try_from(k: PriorKind) -> Result<Self, PriorError> {
        match k {
            PriorKind::LogNormal { mu, sigma } => Prior::log_normal(mu, sigma),
            PriorKind::Gamma { shape, rate } => Prior::gamma(shape, rate),
        }
    }
}

impl From<Prior> for PriorKind {
    fn from(p: Prior) -> Self {
        p.0
    }
}

const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

impl Prior {
    /// `ln p ~ N(mu, sigma^2)`.
    ///
    /// # Errors
    /// [`PriorError::BadParameter`] unless `mu` is finite and `sigma` finite
    /// and positive.
    pub fn log_normal(mu: f64, sigma: f64) -> Result<Self, PriorError> {
        if !mu.is_finite() {
            return Err(PriorError::BadParameter {
                prior: "log-normal",
                field: "mu",
                value: mu,
                allowed: "finite",
            });
        }
        if !(sigma.is_finite() && sigma > 0.0) {
            return Err(PriorError::BadParameter {
                prior: "log-normal",
                field: "sigma",
                value: sigma,
                allowed: "finite and > 0",
            });
        }
        Ok(Self(PriorKind::LogNormal { mu, sigma }))
    }

    /// `p ~ Gamma(shape, rate)` (mean `shape / rate`).
    ///
    /// # Errors
    /// [`PriorError::BadParameter`] unless both are finite and positive.
    pub fn gamma(shape: f64, rate: f64) -> Result<Self, PriorError> {
        for (field, value) in [("shape", shape), ("rate", rate)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(PriorError::BadParameter {
                    prior: "gamma",
                    field,
                    value,
                    allowed: "finite and > 0",
                });
            }
        }
        Ok(Self(PriorKind::Gamma { shape, rate }))
    }

    /// The log density of `t = ln p` (Jacobian included) and its derivative
    /// in `t`.
    ///
    /// ```
    /// # use hilbo_core::prior::Prior;
    /// let p = Prior::log_normal(0.0, 1.0)?;
    /// let (v, g) = p.log_density_log_space(0.0);
    /// assert!((v + 0.5 * (2.0 * std::f64::consts::PI).ln()).abs() < 1e-15);
    /// assert_eq!(g, 0.0);
    /// # Ok::<(), hilbo_core::prior::PriorError>(())
    /// ```
    pub fn log_density_log_space(&self, t: f64) -> (f64, f64) {
        match self.0 {
            PriorKind::LogNormal { mu, sigma } => {
                let z = (t - mu) / sigma;
                (-0.5 * z * z - sigma.ln() - LN_SQRT_2PI, -z / sigma)
            }
            PriorKind::Gamma { shape, rate } => {
                let e = t.exp();
                (
                    shape * rate.ln() - statrs::function::gamma::ln_gamma(shape) + shape * t
                        - rate * e,
                    shape - rate * e,
                )
            }
        }
    }

    /// The mode of the density of `t = ln p`: `mu` for the log-normal,
    /// `ln(shape / rate)` for the gamma.
    ///
    /// ```
    /// # use hilbo_core::prior::Prior;
    /// let g = Prior::gamma(3.0, 6.0)?;
    /// assert!((g.log_space_mode() - 0.5f64.ln()).abs() < 1e-15);
    /// assert!(g.log_density_log_space(g.log_space_mode()).1.abs() < 1e-12);
    /// # Ok::<(), hilbo_core::prior::PriorError>(())
    /// ```
    pub fn log_space_mode(&self) -> f64 {
        match self.0 {
            PriorKind::LogNormal { mu, .. } => mu,
            PriorKind::Gamma { shape, rate } => (shape / rate).ln(),
        }
    }

    /// The log density of `p` itself (no Jacobian); `-inf` for `p <= 0`.
    pub fn log_density(&self, p: f64) -> f64 {
        if p.is_nan() || p <= 0.0 {
            return f64::NEG_INFINITY;
        }
        let t = p.ln();
        self.log_density_log_space(t).0 - t
    }
}

/// Which prior the lengthscales get (unit-cube inputs, `d` dimensions).
///
/// - `gamma`: `Gamma(3, 6)` whatever `d` (the default; see the module docs);
/// - `dimension_scaled`: BoTorch's `SingleTaskGP` default since 0.12 (after
///   Hvarfner et al. 2024), `LogNormal(mu_d, sqrt 3)` with
///   `mu_d = sqrt 2 + ln(d) / 2`, *as BoTorch's MAP fit uses it*. GPyTorch
///   adds the log density of the lengthscale `l` itself,
///   `-ln l - (ln l - mu_d)^2 / 6`, with no Jacobian for the change to the
///   optimised variable; in `t = ln l` that is, up to a constant, a normal
///   density with centre `mu_d - 3` and variance 3. Here the prior is a
///   density of `t` ([`Prior::log_density_log_space`]), so the same
///   objective is `LogNormal(mu_d - 3, sqrt 3)`: its mode is at
///   `l = e^{mu_d - 3}`, 0.29 at `d = 2`, 0.41 at `d = 4`, 0.50 at `d = 6`,
///   with a much wider spread than `Gamma(3, 6)` (95 % of the log-space
///   mass within a factor `e^{3.4} = 30` of the mode). The distribution's
///   own median `e^{mu_d}` (5.8 at `d = 2`, 10 at `d = 6`) is not what the
///   MAP fit is drawn to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LengthscalePrior {
    /// `Gamma(3, 6)`.
    #[default]
    Gamma,
    /// BoTorch's MAP objective: `LogNormal(sqrt 2 + ln(d) / 2 - 3, sqrt 3)`
    /// as a density of `ln l`.
    DimensionScaled,
}

impl LengthscalePrior {
    /// The prior for `dim` input dimensions (`dim >= 1`; 0 is read as 1).
    pub fn prior(self, dim: usize) -> Prior {
        match self {
            LengthscalePrior::Gamma => Prior(PriorKind::Gamma {
                shape: 3.0,
                rate: 6.0,
            }),
            LengthscalePrior::DimensionScaled => Prior(PriorKind::LogNormal {
                mu: std::f64::consts::SQRT_2 + 0.5 * (dim.max(1) as f64).ln() - 3.0,
                sigma: 3f64.sqrt(),
            }),
        }
    }
}

/// Priors on the positive hyperparameters of the GP (the mean is flat).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HyperPriors {
    /// Prior on every lengthscale (unit-cube inputs).
    pub lengthscale: Prior,
    /// Prior on the signal variance (standardised outputs).
    pub signal_variance: Prior,
    /// Prior on the learned homoscedastic noise variance (standardised).
    pub noise_variance: Prior,
}

impl Default for HyperPriors {
    /// `Gamma(3, 6)`, `LogNormal(0, 1)` and `LogNormal(-4, 1)`; see the
    /// module docs for why.
    fn default() -> Self {
        Self {
            lengthscale: Prior(PriorKind::Gamma {
                shape: 3.0,
                rate: 6.0,
            }),
            signal_variance: Prior(PriorKind::LogNormal {
                mu: 0.0,
                sigma: 1.0,
            }),
            noise_variance: Prior(PriorKind::LogNormal {
                mu: -4.0,
                sigma: 1.0,
            }),
        }
    }
}

impl HyperPriors {
    /// `sum ln p_T(theta_k)` over the hyperparameter vector
    /// `[log l_1, .., log l_d, log s^2, m, (log s_n^2)]` (flat in `m`), with
    /// its gradient *added* to `grad`. `dim` is `d`; the noise term is used
    /// when `theta.len() == d + 3`.
    pub(crate) fn log_density_theta(&self, dim: usize, theta: &[f64], grad: &mut [f64]) -> f64 {
        self.log_density_theta_shifted(dim, theta, &[], grad)
    }

    /// As [`HyperPriors::log_density_theta`], with the prior of `ln l_k`
    /// moved by `shift[k]` in log space (its density at `ln l_k - shift[k]`;
    /// an empty `shift` moves none).
    pub(crate) fn log_density_theta_shifted(
        &self,
        dim: usize,
        theta: &[f64],
        shift: &[f64],
        grad: &mut [f64],
    ) -> f64 {
        let mut total = 0.0;
        for k in 0..dim {
            let t = theta[k] - shift.get(k).copied().unwrap_or(0.0);
            let (v, g) = self.lengthscale.log_density_log_space(t);
            total += v;
            grad[k] += g;
        }
        let (v, g) = self.signal_variance.log_density_log_space(theta[dim]);
        total += v;
        grad[dim] += g;
        if theta.len() == dim + 3 {
            let (v, g) = self.noise_variance.log_density_log_space(theta[dim + 2]);
            total += v;
            grad[dim + 2] += g;
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn rejects_bad_parameters() {
        assert!(Prior::log_normal(f64::NAN, 1.0).is_err());
        assert!(Prior::log_normal(0.0, 0.0).is_err());
        assert!(Prior::gamma(0.0, 1.0).is_err());
        assert!(Prior::gamma(1.0, f64::INFINITY).is_err());
        assert!(
            serde_json::from_str::<Prior>(r#"{"kind":"gamma","shape":-1.0,"rate":1.0}"#).is_err()
        );
        let p: Prior =
            serde_json::from_str(r#"{"kind":"log_normal","mu":-4.0,"sigma":1.0}"#).unwrap();
        assert_eq!(p, Prior::log_normal(-4.0, 1.0).unwrap());
        let s = serde_json::to_string(&Prior::gamma(3.0, 6.0).unwrap()).unwrap();
        assert_eq!(s, r#"{"kind":"gamma","shape":3.0,"rate":6.0}"#);
    }

    #[test]
    fn gamma_density_matches_statrs() {
        use statrs::distribution::{Continuous, Gamma};
        let g = Gamma::new(3.0, 6.0).unwrap();
        let p = Prior::gamma(3.0, 6.0).unwrap();
        for x in [0.05, 0.3, 0.5, 1.0, 2.5] {
            assert!((p.log_density(x) - g.ln_pdf(x)).abs() < 1e-12, "{x}");
        }
    }

    #[test]
    fn log_normal_density_matches_statrs() {
        use statrs::distribution::{Continuous, LogNormal};
        let d = LogNormal::new(-4.0, 1.0).unwrap();
        let p = Prior::log_normal(-4.0, 1.0).unwrap();
        for x in [1e-4, 0.01, 0.02, 0.5] {
            assert!((p.log_density(x) - d.ln_pdf(x)).abs() < 1e-12, "{x}");
        }
    }

    #[test]
    fn log_space_density_integrates_to_one() {
        // Trapezoid rule over t: the Jacobian makes it a density in t.
        for p in [
            Prior::gamma(3.0, 6.0).unwrap(),
            Prior::log_normal(0.0, 1.0).unwrap(),
            Prior::gamma(1.1, 0.05).unwrap(),
        ] {
            let (a, b, m) = (-30.0, 10.0, 200_000);
            let h = (b - a) / m as f64;
            let total: f64 = (0..=m)
                .map(|i| {
                    let w = if i == 0 || i == m { 0.5 } else { 1.0 };
                    w * p.log_density_log_space(a + h * i as f64).0.exp()
                })
                .sum::<f64>()
                * h;
            assert!((total - 1.0).abs() < 1e-8, "{p:?}: {total}");
        }
    }

    proptest! {
        #[test]
        fn gradient_matches_finite_differences(t in -5.0f64..3.0, which in 0usize..3) {
            let p = [
                Prior::gamma(3.0, 6.0).unwrap(),
                Prior::log_normal(0.0, 1.0).unwrap(),
                Prior::log_normal(-4.0, 1.0).unwrap(),
            ][which];
            let h = 1e-6;
            let fd = (p.log_density_log_space(t + h).0 - p.log_density_log_space(t - h).0) / (2.0 * h);
            let g = p.log_density_log_space(t).1;
            prop_assert!((g - fd).abs() < 1e-6 * (1.0 + g.abs()), "{} vs {}", g, fd);
        }
    }

    #[test]
    fn theta_density_sums_terms() {
        let priors = HyperPriors::default();
        let theta = [-0.5, -1.0, 0.2, 0.3, -3.0];
        let mut grad = [0.0; 5];
        let v = priors.log_density_theta(2, &theta, &mut grad);
        let expected = priors.lengthscale.log_density_log_space(-0.5).0
            + priors.lengthscale.log_density_log_space(-1.0).0
            + priors.signal_variance.log_density_log_space(0.2).0
            + priors.noise_variance.log_density_log_space(-3.0).0;
        assert!((v - expected).abs() < 1e-14);
        assert_eq!(grad[3], 0.0);
        let mut grad4 = [0.0; 4];
        let v4 = priors.log_density_theta(2, &theta[..4], &mut grad4);
        assert!((v - v4 - priors.noise_variance.log_density_log_space(-3.0).0).abs() < 1e-14);
    }
}
