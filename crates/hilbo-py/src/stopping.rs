//! The stopping rules of `hilbo_core::stopping` (`hilbo.FixedWindow`,
//! `hilbo.SigmaOffset`, `hilbo.Gittins`, all `hilbo.StoppingRule`s), their
//! adaptive thresholds (Algorithm 2) and `hilbo.gittins_index`.
//!
//! A rule is built the way an experiment config builds it (`RuleConfig` ->
//! `check` -> `build`), with the Gittins index tables shared by every rule
//! of the process.

use std::sync::OnceLock;

use hilbo_core::stopping::{
    CheckedRuleConfig, Decision, ExplorationTraces, FixedConfig, GittinsCache, GittinsConfig,
    GittinsError, GittinsParams, OffsetConfig, RULE_SUCCESS_THRESHOLD, Rule, RuleConfig, RuleKind,
    StoppingError, StoppingRule, ThresholdSpec,
};
use numpy::{AllowTypeChange, PyArrayLike2, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;

use crate::convert::{runtime_error, to_python, value_error};
use crate::optimizer::estimate_arg;

fn cache() -> &'static GittinsCache {
    static CACHE: OnceLock<GittinsCache> = OnceLock::new();
    CACHE.get_or_init(GittinsCache::new)
}

/// `RuntimeError` for a rule consulted out of sequence, `ValueError` for
/// bad settings.
fn stopping_error(e: StoppingError) -> PyErr {
    match e {
        StoppingError::StepOutOfOrder { .. } | StoppingError::AlreadyStopped { .. } => {
            runtime_error(e)
        }
        other => value_error(other),
    }
}

/// A threshold argument: one number, or one per measurement.
fn threshold(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<ThresholdSpec> {
    if let Ok(v) = obj.extract::<f64>() {
        return Ok(ThresholdSpec::Constant(v));
    }
    obj.extract::<Vec<f64>>()
        .map(ThresholdSpec::PerStep)
        .map_err(|_| {
            PyTypeError::new_err(format!(
                "{name}: expected a number or a sequence of numbers (one per measurement), got {obj}"
            ))
        })
}

/// What a rule decided after a measurement, with the numbers it compared.
#[pyclass(module = "hilbo", name = "Decision", frozen)]
pub struct PyDecision {
    inner: Decision,
}

fn snake<T: serde::Serialize>(v: &T) -> String {
    match serde_json::to_value(v) {
        Ok(serde_json::Value::String(s)) => s,
        Ok(serde_json::Value::Object(m)) => m.keys().next().cloned().unwrap_or_default(),
        _ => String::new(),
    }
}

#[pymethods]
impl PyDecision {
    /// The measurement count the decision was made at (1-based).
    #[getter]
    fn step(&self) -> usize {
        self.inner.step
    }

    /// Whether the rule said stop.
    #[getter]
    fn stop(&self) -> bool {
        self.inner.is_stop()
    }

    /// ``"continue"`` or ``"stop"``.
    #[getter]
    fn verdict(&self) -> String {
        snake(&self.inner.verdict)
    }

    /// Why the evaluation stopped (``"threshold"`` or
    /// ``"max_breaths"``), ``None`` to continue.
    #[getter]
    fn reason(&self) -> Option<String> {
        match serde_json::to_value(self.inner.verdict) {
            Ok(serde_json::Value::Object(m)) => m
                .values()
                .next()
                .and_then(|v| v.as_str().map(str::to_string)),
            _ => None,
        }
    }

    /// What the statistic measures: ``"measurement_count"``,
    /// ``"standardized_difference"`` or ``"gittins_index"``.
    #[getter]
    fn kind(&self) -> String {
        snake(&self.inner.kind)
    }

    /// The decision statistic: the measurement count, ``z = (mu_t - mu*) /
    /// sigma`` (eq 3.4-3.5) or the Gittins index (eq 3.7-3.8).
    #[getter]
    fn statistic(&self) -> f64 {
        self.inner.statistic
    }

    /// The threshold the statistic was compared with at this step.
    #[getter]
    fn threshold(&self) -> f64 {
        self.inner.threshold
    }

    /// Whether the statistic was on the stopping side of the threshold,
    /// even when the minimum-measurements guard held the stop back.
    #[getter]
    fn crossed(&self) -> bool {
        self.inner.crossed
    }

    /// The probability of improvement of this measurement (Gittins only).
    #[getter]
    fn probability_of_improvement(&self) -> Option<f64> {
        self.inner.probability_of_improvement
    }

    fn __bool__(&self) -> bool {
        self.inner.is_stop()
    }

    fn __repr__(&self) -> String {
        format!(
            "Decision(step={}, verdict='{}', statistic={}, threshold={})",
            self.inner.step,
            self.verdict(),
            self.inner.statistic,
            self.inner.threshold
        )
    }
}

/// A stopping rule, consulted after every measurement of an evaluation.
#[pyclass(module = "hilbo", name = "StoppingRule", subclass)]
pub struct PyStoppingRule {
    config: CheckedRuleConfig,
    rule: Rule,
    step: usize,
}

impl PyStoppingRule {
    fn from_config(py: Python<'_>, config: RuleConfig) -> PyResult<Self> {
        let checked = config.check().map_err(stopping_error)?;
        Self::from_checked(py, checked)
    }

    fn from_checked(py: Python<'_>, checked: CheckedRuleConfig) -> PyResult<Self> {
        // A Gittins rule computes its index table here (once per setting).
        let rule = py
            .detach(|| checked.build(cache()))
            .map_err(stopping_error)?;
        Ok(Self {
            config: checked,
            rule,
            step: 0,
        })
    }

    /// The rule as an instance of its own class.
    fn into_python(self, py: Python<'_>) -> PyResult<Py<PyAny>> {
        let kind = self.config.kind();
        let init = PyClassInitializer::from(self);
        Ok(match kind {
            RuleKind::Fixed => Py::new(py, init.add_subclass(PyFixedWindow {}))?.into_any(),
            RuleKind::Offset => Py::new(py, init.add_subclass(PySigmaOffset {}))?.into_any(),
            RuleKind::Gittins => Py::new(py, init.add_subclass(PyGittins {}))?.into_any(),
        })
    }
}

#[pymethods]
impl PyStoppingRule {
    /// Forget the previous evaluation and start a new one.
    fn start_evaluation(&mut self) {
        self.rule.start_evaluation();
        self.step = 0;
    }

    /// Decide after the next measurement, given the current estimate
    /// ``N(mu_t, sigma_t^2)`` and the incumbent ``N(mu*, sigma*^2)`` (each a
    /// ``hilbo.Estimate`` or a ``(mean, variance)`` pair). With ``model``,
    /// the model's prediction of the setting made before its first
    /// measurement, the rule decides on the estimate fused with it
    /// (precisions added; the live sessions' ``stopping.with_model``).
    #[pyo3(signature = (estimate, incumbent, model = None))]
    fn decide(
        &mut self,
        estimate: &Bound<'_, PyAny>,
        incumbent: &Bound<'_, PyAny>,
        model: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<PyDecision> {
        let mut current = estimate_arg(estimate, "estimate")?;
        if let Some(m) = model {
            current = current.fused(&estimate_arg(m, "model")?);
        }
        let best = estimate_arg(incumbent, "incumbent")?;
        let step = self.step + 1;
        let d = self
            .rule
            .decide(step, &current, &best)
            .map_err(stopping_error)?;
        self.step = step;
        Ok(PyDecision { inner: d })
    }

    /// Measurements of the current evaluation so far.
    #[getter]
    fn step(&self) -> usize {
        self.step
    }

    /// The maximum length ``N`` of an evaluation.
    #[getter]
    fn max_measurements(&self) -> usize {
        self.rule.max_measurements()
    }

    /// ``"fixed"``, ``"offset"`` or ``"gittins"``.
    #[getter]
    fn kind(&self) -> &'static str {
        self.config.kind().name()
    }

    /// The settings, as in an experiment's ``[stopping]`` table.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.config.to_config())
    }

    /// The same rule with per-step thresholds from the exploration phase's
    /// traces (thesis Algorithm 2): ``means[i][j]`` and ``variances[i][j]``
    /// are the estimate after measurement ``j + 1`` of exploration point
    /// ``i``, ``N`` measurements per point; ``window`` steps either side.
    #[pyo3(signature = (means, variances, *, window = 5))]
    fn adapt(
        &self,
        py: Python<'_>,
        means: &Bound<'_, PyAny>,
        variances: &Bound<'_, PyAny>,
        window: usize,
    ) -> PyResult<Py<PyAny>> {
        let m = rows(means, "means")?;
        let v = rows(variances, "variances")?;
        let traces = ExplorationTraces::new(&m, &v).map_err(stopping_error)?;
        let adapted = py
            .detach(|| self.config.adapt(&traces, window, cache()))
            .map_err(stopping_error)?;
        PyStoppingRule::from_checked(py, adapted)?.into_python(py)
    }

    fn __repr__(&self) -> String {
        format!(
            "{}({})",
            match self.config.kind() {
                RuleKind::Fixed => "FixedWindow",
                RuleKind::Offset => "SigmaOffset",
                RuleKind::Gittins => "Gittins",
            },
            serde_json::to_string(&self.config.to_config()).unwrap_or_default()
        )
    }
}

fn rows(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<Vec<f64>>> {
    let a: PyArrayLike2<'_, f64, AllowTypeChange> = obj.extract().map_err(|_: PyErr| {
        PyTypeError::new_err(format!(
            "{name}: expected a two-dimensional array (points x measurements)"
        ))
    })?;
    let cols = a.shape()[1];
    let flat: Vec<f64> = a.as_array().iter().copied().collect();
    Ok(flat.chunks(cols.max(1)).map(<[f64]>::to_vec).collect())
}

/// The fixed window: always ``max_measurements`` measurements.
#[pyclass(module = "hilbo", name = "FixedWindow", extends = PyStoppingRule)]
pub struct PyFixedWindow {}

#[pymethods]
impl PyFixedWindow {
    #[new]
    fn new(py: Python<'_>, max_measurements: usize) -> PyResult<PyClassInitializer<Self>> {
        let base =
            PyStoppingRule::from_config(py, RuleConfig::Fixed(FixedConfig { max_measurements }))?;
        Ok(PyClassInitializer::from(base).add_subclass(Self {}))
    }
}

/// Sigma-offset (thesis 3.5): stop at the first step with
/// ``(mu_t - mu*) / sigma > offset``.
#[pyclass(module = "hilbo", name = "SigmaOffset", extends = PyStoppingRule)]
pub struct PySigmaOffset {}

#[pymethods]
impl PySigmaOffset {
    #[new]
    #[pyo3(signature = (max_measurements, offset, *, min_measurements = 1))]
    fn new(
        py: Python<'_>,
        max_measurements: usize,
        offset: &Bound<'_, PyAny>,
        min_measurements: usize,
    ) -> PyResult<PyClassInitializer<Self>> {
        let config = OffsetConfig {
            min_measurements,
            offset: threshold(offset, "offset")?,
            ..OffsetConfig::new(max_measurements, 0.0)
        };
        let base = PyStoppingRule::from_config(py, RuleConfig::SigmaOffset(config))?;
        Ok(PyClassInitializer::from(base).add_subclass(Self {}))
    }
}

/// The Gittins-index rule (thesis 3.6-3.9): continue while the index of the
/// Beta state of successes (``PI > success_threshold``) and failures is
/// above ``V``.
#[pyclass(module = "hilbo", name = "Gittins", extends = PyStoppingRule)]
pub struct PyGittins {}

#[pymethods]
impl PyGittins {
    #[new]
    #[pyo3(signature = (
        max_measurements,
        *,
        success_threshold = RULE_SUCCESS_THRESHOLD,
        index_threshold = None,
        min_successes = None,
        min_measurements = 1,
        alpha0 = 1.0,
        beta0 = 1.0,
        tolerance = None,
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        max_measurements: usize,
        success_threshold: f64,
        index_threshold: Option<&Bound<'_, PyAny>>,
        min_successes: Option<usize>,
        min_measurements: usize,
        alpha0: f64,
        beta0: f64,
        tolerance: Option<f64>,
    ) -> PyResult<PyClassInitializer<Self>> {
        let defaults = GittinsConfig::new(max_measurements);
        let config = GittinsConfig {
            min_measurements,
            success_threshold,
            index_threshold: index_threshold
                .filter(|v| !v.is_none())
                .map(|v| threshold(v, "index_threshold"))
                .transpose()?,
            min_successes,
            alpha0,
            beta0,
            tolerance: tolerance.unwrap_or(defaults.tolerance),
            ..defaults
        };
        let base = PyStoppingRule::from_config(py, RuleConfig::Gittins(config))?;
        Ok(PyClassInitializer::from(base).add_subclass(Self {}))
    }
}

/// The Gittins index of the Beta state ``(alpha, beta)`` at ``discount``.
#[pyfunction]
#[pyo3(signature = (alpha, beta, discount, *, tolerance = None))]
pub fn gittins_index(
    py: Python<'_>,
    alpha: f64,
    beta: f64,
    discount: f64,
    tolerance: Option<f64>,
) -> PyResult<f64> {
    let mut params = GittinsParams::new(discount).with_prior(alpha, beta);
    if let Some(t) = tolerance {
        params = params.with_tolerance(t);
    }
    let spec = params.check().map_err(gittins_error)?;
    py.detach(|| spec.index(0, 0)).map_err(gittins_error)
}

fn gittins_error(e: GittinsError) -> PyErr {
    value_error(e)
}

/// Register the classes and functions of this module.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyDecision>()?;
    m.add_class::<PyStoppingRule>()?;
    m.add_class::<PyFixedWindow>()?;
    m.add_class::<PySigmaOffset>()?;
    m.add_class::<PyGittins>()?;
    m.add_function(wrap_pyfunction!(gittins_index, m)?)?;
    Ok(())
}
