//! `hilbo.MetabolicEstimator`: the breath filter, the energy equation and one
//! of the estimators of `hilbo_core::estimate` (the metabolic UKF, the
//! scalar Kalman filter, the fixed-tau least-squares and window-mean
//! baselines), fed one breath at a time, as `hilbo estimate` and a live
//! session run them.

use hilbo_core::estimate::{
    Breath, BreathFilter, BreathFilterConfig, EnergyEquation, EnergyPreset, Estimator,
    EstimatorError, FixedTauLeastSquares, LeastSquaresConfig, MetabolicUkf, MetabolicUkfConfig,
    ScalarKalman, ScalarKalmanConfig, Verdict, WindowMean, WindowMeanConfig,
};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use serde_json::{Map, Value};

use crate::convert::{object, overlay, runtime_error, value_error};
use crate::optimizer::{PyEstimate, estimate_arg};

/// `ValueError` for bad input or settings, `RuntimeError` for a numerical
/// failure of a filter.
fn estimator_error(e: EstimatorError) -> PyErr {
    match e {
        EstimatorError::InvalidConfig { .. }
        | EstimatorError::NonFiniteInput { .. }
        | EstimatorError::NegativeTime(_)
        | EstimatorError::TimeNotIncreasing { .. }
        | EstimatorError::Estimate(_) => value_error(e),
        other => runtime_error(other),
    }
}

/// The outcome of one breath.
#[pyclass(module = "hilbo", name = "BreathUpdate", frozen)]
pub struct PyBreathUpdate {
    accepted: bool,
    reason: Option<&'static str>,
    power: Option<f64>,
    estimate: Option<PyEstimate>,
    gap_s: Option<f64>,
}

#[pymethods]
impl PyBreathUpdate {
    /// Whether the breath filter accepted the breath.
    #[getter]
    fn accepted(&self) -> bool {
        self.accepted
    }

    /// Why it was rejected (``"vo2_out_of_range"``, ``"rer_out_of_range"``,
    /// ``"duplicate_time"``, ...), ``None`` when accepted.
    #[getter]
    fn reason(&self) -> Option<&'static str> {
        self.reason
    }

    /// The power computed from an accepted breath (W, or W/kg with a body
    /// mass).
    #[getter]
    fn power(&self) -> Option<f64> {
        self.power
    }

    /// The estimate of the steady-state cost after this breath, ``None``
    /// when the breath was rejected or the estimator has too few breaths
    /// (the baselines).
    #[getter]
    fn estimate(&self) -> Option<PyEstimate> {
        self.estimate
    }

    /// The estimate's mean, or ``None``.
    #[getter]
    fn mean(&self) -> Option<f64> {
        self.estimate.map(|e| e.inner.mean())
    }

    /// The estimate's variance, or ``None``.
    #[getter]
    fn variance(&self) -> Option<f64> {
        self.estimate.map(|e| e.inner.variance())
    }

    /// The length of the gap before this breath (s) when it was longer
    /// than the filter's ``max_gap_s``.
    #[getter]
    fn gap_s(&self) -> Option<f64> {
        self.gap_s
    }

    fn __repr__(&self) -> String {
        match (self.reason, self.estimate) {
            (Some(r), _) => format!("BreathUpdate(accepted=False, reason='{r}')"),
            (None, Some(e)) => format!(
                "BreathUpdate(accepted=True, power={}, mean={}, variance={})",
                self.power.unwrap_or(f64::NAN),
                e.inner.mean(),
                e.inner.variance()
            ),
            (None, None) => format!(
                "BreathUpdate(accepted=True, power={}, estimate=None)",
                self.power.unwrap_or(f64::NAN)
            ),
        }
    }
}

/// A metabolic cost estimator fed one breath at a time.
#[pyclass(module = "hilbo", name = "MetabolicEstimator")]
pub struct PyMetabolicEstimator {
    kind: &'static str,
    estimator: Box<dyn Estimator + Send + Sync>,
    filter: BreathFilter,
    energy: EnergyEquation,
}

fn build(
    kind: &str,
    config: &Map<String, Value>,
) -> PyResult<(&'static str, Box<dyn Estimator + Send + Sync>)> {
    Ok(match kind {
        "ukf" => {
            let c: MetabolicUkfConfig = overlay(&MetabolicUkfConfig::default(), config, "ukf")?;
            (
                "ukf",
                Box::new(MetabolicUkf::new(c).map_err(estimator_error)?),
            )
        }
        "kf" => {
            // No defaults: the prior and the noise are the caller's.
            let shape = ScalarKalmanConfig::simulation(0.0, 1.0, 1.0);
            let Value::Object(fields) = serde_json::to_value(shape).map_err(runtime_error)? else {
                return Err(runtime_error("kf: settings are not a table"));
            };
            let missing: Vec<&str> = fields
                .keys()
                .filter(|k| !config.contains_key(*k))
                .map(String::as_str)
                .collect();
            if !missing.is_empty() {
                return Err(value_error(format!(
                    "kf: missing argument(s) {}",
                    missing.join(", ")
                )));
            }
            let c: ScalarKalmanConfig = overlay(&shape, config, "kf")?;
            (
                "kf",
                Box::new(ScalarKalman::new(c).map_err(estimator_error)?),
            )
        }
        "least-squares" | "least_squares" => {
            let c: LeastSquaresConfig =
                overlay(&LeastSquaresConfig::default(), config, "least-squares")?;
            (
                "least-squares",
                Box::new(FixedTauLeastSquares::new(c).map_err(estimator_error)?),
            )
        }
        "window" => {
            let c: WindowMeanConfig = overlay(&WindowMeanConfig::default(), config, "window")?;
            (
                "window",
                Box::new(WindowMean::new(c).map_err(estimator_error)?),
            )
        }
        other => {
            return Err(value_error(format!(
                "kind: unknown estimator `{other}`; expected one of: ukf, kf, least-squares, window"
            )));
        }
    })
}

#[pymethods]
impl PyMetabolicEstimator {
    #[new]
    #[pyo3(signature = (kind = "ukf", *, energy = "brockway", body_mass_kg = None, breath_filter = None, **config))]
    fn new(
        kind: &str,
        energy: &str,
        body_mass_kg: Option<f64>,
        breath_filter: Option<&Bound<'_, PyDict>>,
        config: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let config = match config {
            Some(d) => object(d, kind)?,
            None => Map::new(),
        };
        let (kind, estimator) = build(kind, &config)?;
        let preset: EnergyPreset = serde_json::from_value(Value::from(energy)).map_err(|_| {
            value_error(format!(
                "energy: unknown energy equation `{energy}`; expected one of: brockway, peronnet-massicotte, weir"
            ))
        })?;
        let mut equation = EnergyEquation::preset(preset);
        if let Some(kg) = body_mass_kg {
            equation = equation.with_body_mass(kg).map_err(estimator_error)?;
        }
        let filter_config = match breath_filter {
            Some(d) => overlay(
                &BreathFilterConfig::default(),
                &object(d, "breath_filter")?,
                "breath_filter",
            )?,
            None => BreathFilterConfig::default(),
        };
        let filter = BreathFilter::new(filter_config).map_err(estimator_error)?;
        Ok(Self {
            kind,
            estimator,
            filter,
            energy: equation,
        })
    }

    /// The estimator: ``"ukf"``, ``"kf"``, ``"least-squares"`` or
    /// ``"window"``.
    #[getter]
    fn kind(&self) -> &'static str {
        self.kind
    }

    /// The unit of the power and the estimates (``"W"`` or ``"W/kg"``).
    #[getter]
    fn unit(&self) -> &'static str {
        self.energy.unit()
    }

    /// The power of a breath by the energy equation,
    /// ``(a VO2 + b VCO2) / 60`` (W; per kg with a body mass).
    fn power(&self, vo2_ml_min: f64, vco2_ml_min: f64) -> f64 {
        self.energy.power(vo2_ml_min, vco2_ml_min)
    }

    /// Feed one breath: ``time_s`` in seconds since the start of the
    /// evaluation (the parameter change), VO2 and VCO2 in mL/min.
    fn update(
        &mut self,
        time_s: f64,
        vo2_ml_min: f64,
        vco2_ml_min: f64,
    ) -> PyResult<PyBreathUpdate> {
        let breath = Breath::new(time_s, vo2_ml_min, vco2_ml_min);
        // A breath the estimator refuses (a negative time) leaves the filter
        // as it was.
        let before = self.filter.clone();
        match self.filter.check(&breath) {
            Verdict::Rejected(reason) => Ok(PyBreathUpdate {
                accepted: false,
                reason: Some(reason.as_str()),
                power: None,
                estimate: None,
                gap_s: None,
            }),
            Verdict::Accepted { gap } => {
                let power = self.energy.power(vo2_ml_min, vco2_ml_min);
                let estimate = match self.estimator.update(time_s, power) {
                    Ok(e) => Some(PyEstimate::from_estimate(e)),
                    Err(EstimatorError::NotEnoughData { .. }) => None,
                    Err(e) => {
                        self.filter = before;
                        return Err(estimator_error(e));
                    }
                };
                Ok(PyBreathUpdate {
                    accepted: true,
                    reason: None,
                    power: Some(power),
                    estimate,
                    gap_s: gap.map(|g| g.length_s),
                })
            }
        }
    }

    /// Start a new evaluation. With ``previous`` (the last estimate of the
    /// setting before, a ``hilbo.Estimate`` or ``(mean, variance)``), the UKF
    /// starts from it (``c0`` of eq 2.1); the other estimators ignore it.
    #[pyo3(signature = (previous = None))]
    fn reset(&mut self, previous: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        match previous {
            Some(p) if !p.is_none() => {
                let e = estimate_arg(p, "previous")?;
                self.estimator.reset_from(e);
            }
            _ => self.estimator.reset(),
        }
        self.filter.reset();
        Ok(())
    }

    /// The current estimate, or ``None``.
    #[getter]
    fn estimate(&self) -> Option<PyEstimate> {
        self.estimator.estimate().map(PyEstimate::from_estimate)
    }

    /// Breaths accepted since the last reset.
    #[getter]
    fn accepted(&self) -> usize {
        self.filter.report().accepted
    }

    /// Breaths rejected since the last reset, by reason.
    #[getter]
    fn rejections(&self) -> std::collections::BTreeMap<&'static str, usize> {
        self.filter
            .report()
            .rejected
            .iter()
            .map(|(r, n)| (r.as_str(), *n))
            .collect()
    }

    fn __repr__(&self) -> String {
        format!(
            "MetabolicEstimator('{}', accepted={}, rejected={})",
            self.kind,
            self.filter.report().accepted,
            self.filter.report().rejected_total()
        )
    }
}
