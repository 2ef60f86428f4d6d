//! `hilbo.Space`, `hilbo.Optimizer`, `hilbo.Incumbent` and `hilbo.Estimate`:
//! the ask/tell optimiser of `hilbo_core::optimizer`, its parameter space and
//! the Gaussian beliefs passed between estimators, stopping rules and the
//! optimiser.

use hilbo_core::Estimate;
use hilbo_core::design::sobol;
use hilbo_core::mcmc::{McmcConfig, McmcError, McmcParams, compute_fully_bayesian};
use hilbo_core::optimizer::{
    Optimizer, OptimizerError, OptimizerParams, OptimizerState, Proposal, ProposalSource,
};
use hilbo_core::space::{Parameter, Space, SpaceError};
use numpy::{PyArray1, PyArray2, PyArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyTuple};
use serde_json::Value;

use crate::convert::{matrix, object, overlay, runtime_error, to_python, value_error, vector};

/// A NumPy vector of floats.
type Vector<'py> = Bound<'py, PyArray1<f64>>;
/// A NumPy matrix of floats.
type Matrix<'py> = Bound<'py, PyArray2<f64>>;

/// The exception for an optimiser error: `ValueError` for bad input (a
/// setting, a point outside the space, a non-finite mean, a negative
/// variance, an inconsistent saved state), `RuntimeError` for the rest.
pub fn optimizer_error(e: OptimizerError) -> PyErr {
    match e {
        OptimizerError::BadConfig { .. }
        | OptimizerError::Space(_)
        | OptimizerError::BadMean(_)
        | OptimizerError::BadVariance(_)
        | OptimizerError::BadState(_) => value_error(e),
        other => runtime_error(other),
    }
}

fn mcmc_error(e: McmcError) -> PyErr {
    match e {
        McmcError::BadConfig { .. } => value_error(e),
        McmcError::Optimizer(inner) => optimizer_error(inner),
        other => runtime_error(other),
    }
}

fn space_error(e: SpaceError) -> PyErr {
    value_error(e)
}

/// A Gaussian belief `N(mean, variance)` about a cost.
///
/// Unpacks as a pair: ``mean, variance = estimate``.
#[pyclass(module = "hilbo", name = "Estimate", frozen)]
#[derive(Debug, Clone, Copy)]
pub struct PyEstimate {
    pub inner: Estimate,
}

impl PyEstimate {
    pub fn from_estimate(inner: Estimate) -> Self {
        Self { inner }
    }
}

/// An estimate argument: a `hilbo.Estimate` or a `(mean, variance)` pair.
pub fn estimate_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Estimate> {
    if let Ok(e) = obj.cast::<PyEstimate>() {
        return Ok(e.get().inner);
    }
    let (mean, variance): (f64, f64) = obj.extract().map_err(|_: PyErr| {
        PyTypeError::new_err(format!(
            "{name}: expected a hilbo.Estimate or a (mean, variance) pair, got {obj}"
        ))
    })?;
    Estimate::new(mean, variance).map_err(|e| value_error(format!("{name}: {e}")))
}

#[pymethods]
impl PyEstimate {
    #[new]
    fn new(mean: f64, variance: f64) -> PyResult<Self> {
        Estimate::new(mean, variance)
            .map(Self::from_estimate)
            .map_err(value_error)
    }

    /// The mean.
    #[getter]
    fn mean(&self) -> f64 {
        self.inner.mean()
    }

    /// The variance (>= 0).
    #[getter]
    fn variance(&self) -> f64 {
        self.inner.variance()
    }

    /// The standard deviation.
    #[getter]
    fn std(&self) -> f64 {
        self.inner.std_dev()
    }

    fn __iter__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let pair = PyTuple::new(py, [self.inner.mean(), self.inner.variance()])?;
        Ok(pair.try_iter()?.into_any())
    }

    fn __repr__(&self) -> String {
        format!(
            "Estimate(mean={}, variance={})",
            self.inner.mean(),
            self.inner.variance()
        )
    }
}

/// A box of named parameters.
#[pyclass(module = "hilbo", name = "Space", frozen)]
#[derive(Debug, Clone)]
pub struct PySpace {
    pub inner: Space,
}

fn bound_pair(obj: &Bound<'_, PyAny>, what: &str) -> PyResult<(f64, f64)> {
    obj.extract().map_err(|_: PyErr| {
        PyTypeError::new_err(format!(
            "bounds: {what}: expected a (lower, upper) pair of numbers, got {obj}"
        ))
    })
}

#[pymethods]
impl PySpace {
    #[new]
    #[pyo3(signature = (bounds, *, units = None))]
    fn new(bounds: &Bound<'_, PyAny>, units: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let mut params = Vec::new();
        if let Ok(d) = bounds.cast::<PyDict>() {
            for (k, v) in d.iter() {
                let name: String = k.extract().map_err(|_: PyErr| {
                    PyTypeError::new_err(format!("bounds: names must be strings, got {k}"))
                })?;
                let (lo, hi) = bound_pair(&v, &format!("`{name}`"))?;
                params.push(Parameter::new(name, lo, hi).map_err(space_error)?);
            }
        } else {
            let iter = bounds.try_iter().map_err(|_| {
                PyTypeError::new_err(
                    "bounds: expected a dict {name: (lower, upper)} or a sequence of (lower, upper) pairs",
                )
            })?;
            for (i, item) in iter.enumerate() {
                let (lo, hi) = bound_pair(&item?, &format!("item {i}"))?;
                params.push(Parameter::new(format!("x{}", i + 1), lo, hi).map_err(space_error)?);
            }
        }
        if let Some(u) = units {
            for (k, v) in u.iter() {
                let name: String = k.extract()?;
                let unit: String = v.extract()?;
                let p = params
                    .iter_mut()
                    .find(|p| p.name() == name)
                    .ok_or_else(|| value_error(format!("units: no parameter named `{name}`")))?;
                *p = p.clone().with_unit(unit);
            }
        }
        Space::new(params)
            .map(|inner| Self { inner })
            .map_err(space_error)
    }

    /// A space from the TOML of `hilbo suggest --space` (``[[parameter]]``
    /// tables with ``name``, ``lower``, ``upper`` and an optional ``unit``).
    #[staticmethod]
    fn from_toml(text: &str) -> PyResult<Self> {
        toml::from_str(text)
            .map(|inner| Self { inner })
            .map_err(|e| {
                value_error(format!(
                    "text: not a valid parameter space: {}",
                    e.to_string().trim_end()
                ))
            })
    }

    /// The number of parameters.
    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }

    fn __len__(&self) -> usize {
        self.inner.dim()
    }

    /// The parameter names, in order.
    #[getter]
    fn names(&self) -> Vec<String> {
        self.inner
            .parameters()
            .iter()
            .map(|p| p.name().to_string())
            .collect()
    }

    /// The units (``None`` where none was given).
    #[getter]
    fn units(&self) -> Vec<Option<String>> {
        self.inner
            .parameters()
            .iter()
            .map(|p| p.unit().map(str::to_string))
            .collect()
    }

    /// The bounds as a ``(dim, 2)`` array of (lower, upper) rows.
    #[getter]
    fn bounds<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let flat: Vec<f64> = self
            .inner
            .parameters()
            .iter()
            .flat_map(|p| [p.lower(), p.upper()])
            .collect();
        PyArray1::from_vec(py, flat).reshape([self.inner.dim(), 2])
    }

    /// ``n`` points of an Owen-scrambled Sobol sequence in the space, as an
    /// ``(n, dim)`` array: the usual exploration design before the first
    /// ``Optimizer.ask``.
    #[pyo3(signature = (n, *, seed = 0))]
    fn sobol<'py>(
        &self,
        py: Python<'py>,
        n: usize,
        seed: u64,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let dim = self.inner.dim();
        let mut flat = Vec::with_capacity(n * dim);
        for u in sobol(n, dim, seed) {
            flat.extend(self.inner.from_unit(&u).map_err(space_error)?);
        }
        PyArray1::from_vec(py, flat).reshape([n, dim])
    }

    /// Whether ``x`` is inside the bounds (``ValueError`` for a point of the
    /// wrong length).
    fn contains(&self, x: &Bound<'_, PyAny>) -> PyResult<bool> {
        let x = vector(x, "x")?;
        match self.inner.check(&x) {
            Ok(()) => Ok(true),
            Err(e @ SpaceError::WrongDimension { .. }) => Err(value_error(format!("x: {e}"))),
            Err(_) => Ok(false),
        }
    }

    fn __repr__(&self) -> String {
        let items: Vec<String> = self
            .inner
            .parameters()
            .iter()
            .map(|p| format!("'{}': ({}, {})", p.name(), p.lower(), p.upper()))
            .collect();
        format!("Space({{{}}})", items.join(", "))
    }
}

/// The incumbent: the observed setting with the lowest posterior mean.
#[pyclass(module = "hilbo", name = "Incumbent", frozen)]
pub struct PyIncumbent {
    index: usize,
    x: Vec<f64>,
    estimate: Estimate,
}

#[pymethods]
impl PyIncumbent {
    /// Index of the observation (order of ``tell``).
    #[getter]
    fn index(&self) -> usize {
        self.index
    }

    /// The setting.
    #[getter]
    fn x<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        PyArray1::from_slice(py, &self.x)
    }

    /// The posterior ``N(mu*, sigma*^2)`` of the latent cost there.
    #[getter]
    fn estimate(&self) -> PyEstimate {
        PyEstimate::from_estimate(self.estimate)
    }

    /// ``mu*``.
    #[getter]
    fn mean(&self) -> f64 {
        self.estimate.mean()
    }

    /// ``sigma*^2``.
    #[getter]
    fn variance(&self) -> f64 {
        self.estimate.variance()
    }

    fn __repr__(&self) -> String {
        format!(
            "Incumbent(index={}, x={:?}, mean={}, variance={})",
            self.index,
            self.x,
            self.estimate.mean(),
            self.estimate.variance()
        )
    }
}

/// The ask/tell Bayesian optimiser (GP with per-point noise, log-EI).
#[pyclass(module = "hilbo", name = "Optimizer")]
pub struct PyOptimizer {
    inner: Optimizer,
    mcmc: Option<McmcConfig>,
    last: Option<Proposal>,
}

/// `mcmc` as given: `False`/`None` (MAP proposals), `True` (the default
/// chain) or a dict of chain settings.
fn mcmc_arg(obj: Option<&Bound<'_, PyAny>>, seed: u64) -> PyResult<Option<McmcConfig>> {
    let base = McmcParams {
        seed,
        ..McmcParams::default()
    };
    let Some(obj) = obj else { return Ok(None) };
    if obj.is_none() {
        return Ok(None);
    }
    let params = if let Ok(b) = obj.cast::<PyBool>() {
        if !b.is_true() {
            return Ok(None);
        }
        base
    } else if let Ok(d) = obj.cast::<PyDict>() {
        overlay(&base, &object(d, "mcmc")?, "mcmc")?
    } else {
        return Err(PyTypeError::new_err(format!(
            "mcmc: expected a bool or a dict of chain settings, got {obj}"
        )));
    };
    params.check().map(Some).map_err(mcmc_error)
}

impl PyOptimizer {
    fn from_optimizer(inner: Optimizer, mcmc: Option<McmcConfig>) -> Self {
        Self {
            inner,
            mcmc,
            last: None,
        }
    }
}

fn proposal_dict<'py>(py: Python<'py>, p: &Proposal) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("x", PyArray1::from_slice(py, &p.x))?;
    d.set_item("acquisition", p.acquisition)?;
    d.set_item("mean", p.posterior.mean())?;
    d.set_item("variance", p.posterior.variance())?;
    d.set_item("incumbent_mean", p.incumbent_mean)?;
    d.set_item("observations", p.observations)?;
    let (method, samples) = match p.source {
        ProposalSource::Map => ("map", None),
        ProposalSource::FullyBayesian { samples } => ("fully_bayesian", Some(samples)),
    };
    d.set_item("method", method)?;
    d.set_item("samples", samples)?;
    Ok(d)
}

#[pymethods]
impl PyOptimizer {
    #[new]
    #[pyo3(signature = (space, *, seed = 0, kernel = "matern52", mcmc = None, **options))]
    fn new(
        space: &PySpace,
        seed: u64,
        kernel: &str,
        mcmc: Option<&Bound<'_, PyAny>>,
        options: Option<&Bound<'_, PyDict>>,
    ) -> PyResult<Self> {
        let mut overrides = match options {
            Some(d) => object(d, "options")?,
            None => Default::default(),
        };
        overrides.insert("seed".into(), Value::from(seed));
        overrides.insert("kernel".into(), Value::from(kernel));
        let params: OptimizerParams =
            overlay(&OptimizerParams::default(), &overrides, "Optimizer")?;
        let config = params.check().map_err(optimizer_error)?;
        let mcmc = mcmc_arg(mcmc, seed)?;
        if mcmc.is_some() && config.params().mean != hilbo_core::basis::MeanFunction::Constant {
            return Err(value_error(
                "mean = \"bowl\" or \"shifted_bowl\" needs MAP proposals (mcmc=None): the fully Bayesian proposal has a constant mean",
            ));
        }
        Ok(Self::from_optimizer(
            Optimizer::new(space.inner.clone(), config),
            mcmc,
        ))
    }

    /// The parameter space.
    #[getter]
    fn space(&self) -> PySpace {
        PySpace {
            inner: self.inner.space().clone(),
        }
    }

    /// Whether proposals are fully Bayesian (MCMC over the hyperparameters).
    #[getter]
    fn mcmc(&self) -> bool {
        self.mcmc.is_some()
    }

    fn __len__(&self) -> usize {
        self.inner.observations().len()
    }

    /// Add a finished evaluation: the setting ``x``, the estimated cost and
    /// its variance (the estimator's ``N(mu_t, sigma_t^2)``).
    fn tell(&mut self, x: &Bound<'_, PyAny>, mean: f64, variance: f64) -> PyResult<()> {
        let x = vector(x, "x")?;
        self.inner.tell(&x, mean, variance).map_err(optimizer_error)
    }

    /// The next setting to measure.
    fn ask<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let mcmc = self.mcmc.clone();
        let opt = &mut self.inner;
        let p = py.detach(|| -> PyResult<Proposal> {
            match mcmc {
                None => opt.ask().map_err(optimizer_error),
                Some(config) => {
                    // The MAP fit is the chain's warm start (as `hilbo suggest --mcmc`).
                    opt.model().map_err(optimizer_error)?;
                    compute_fully_bayesian(&opt.state(), &config).map_err(mcmc_error)
                }
            }
        })?;
        let x = PyArray1::from_slice(py, &p.x);
        self.last = Some(p);
        Ok(x)
    }

    /// The last proposal of ``ask`` with its details, or ``None``.
    #[getter]
    fn last_proposal<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        self.last.as_ref().map(|p| proposal_dict(py, p)).transpose()
    }

    /// Posterior means and variances of the latent cost at the rows of ``X``.
    #[allow(non_snake_case)]
    fn posterior<'py>(
        &mut self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
    ) -> PyResult<(Vector<'py>, Vector<'py>)> {
        let dim = self.inner.space().dim();
        let (flat, n) = matrix(X, "X", dim)?;
        let opt = &mut self.inner;
        let (means, variances) = py.detach(|| -> PyResult<(Vec<f64>, Vec<f64>)> {
            let mut means = Vec::with_capacity(n);
            let mut variances = Vec::with_capacity(n);
            for row in flat.chunks_exact(dim.max(1)).take(n) {
                let e = opt.predict(row).map_err(optimizer_error)?;
                means.push(e.mean());
                variances.push(e.variance());
            }
            Ok((means, variances))
        })?;
        Ok((
            PyArray1::from_vec(py, means),
            PyArray1::from_vec(py, variances),
        ))
    }

    /// The incumbent: the observed setting with the lowest posterior mean.
    fn best(&mut self, py: Python<'_>) -> PyResult<PyIncumbent> {
        let opt = &mut self.inner;
        let inc = py.detach(|| opt.incumbent()).map_err(optimizer_error)?;
        Ok(PyIncumbent {
            index: inc.index,
            x: inc.x,
            estimate: inc.estimate,
        })
    }

    /// The observations told so far: ``(X, means, variances)``.
    #[getter]
    fn observations<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Matrix<'py>, Vector<'py>, Vector<'py>)> {
        let obs = self.inner.observations();
        let dim = self.inner.space().dim();
        let flat: Vec<f64> = obs.iter().flat_map(|o| o.x.iter().copied()).collect();
        let x = PyArray1::from_vec(py, flat).reshape([obs.len(), dim])?;
        let m = PyArray1::from_vec(py, obs.iter().map(|o| o.mean).collect());
        let v = PyArray1::from_vec(py, obs.iter().map(|o| o.variance).collect());
        Ok((x, m, v))
    }

    /// The fitted hyperparameters (data units) as a dict, or ``None``
    /// before the first fit.
    #[getter]
    fn hyperparameters<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyAny>>> {
        self.inner
            .hyperparameters()
            .map(|h| to_python(py, h))
            .transpose()
    }

    /// The settings (``OptimizerParams``) as a dict.
    #[getter]
    fn options<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, self.inner.config().params())
    }

    /// The saved state, as JSON: the same document as the Rust
    /// ``OptimizerState``. ``Optimizer.from_json`` restores an optimiser
    /// that proposes the same next point, bit for bit.
    fn to_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.inner.state()).map_err(runtime_error)
    }

    /// Restore an optimiser saved by ``to_json`` (or by the Rust
    /// ``Optimizer::state``).
    #[staticmethod]
    #[pyo3(signature = (text, *, mcmc = None))]
    fn from_json(text: &str, mcmc: Option<&Bound<'_, PyAny>>) -> PyResult<Self> {
        let state: OptimizerState = serde_json::from_str(text)
            .map_err(|e| value_error(format!("text: not a saved optimizer state: {e}")))?;
        let seed = state.params.seed;
        let inner = Optimizer::from_state(state).map_err(optimizer_error)?;
        Ok(Self::from_optimizer(inner, mcmc_arg(mcmc, seed)?))
    }

    fn __repr__(&self) -> String {
        format!(
            "Optimizer(dim={}, observations={}, kernel={}, mcmc={})",
            self.inner.space().dim(),
            self.inner.observations().len(),
            serde_json::to_value(self.inner.config().params().kernel)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default(),
            if self.mcmc.is_some() { "True" } else { "False" }
        )
    }
}
