//! `hilbo.VirtualSubject`: the virtual person of `hilbo run` (the default
//! source), as a cart a Python loop can be tried on before a real one.

use hilbo_core::estimate::BreathStream;
use hilbo_lab::device::default_space;
use hilbo_sim::breaths::{VirtualBreaths, VirtualConfig};
use pyo3::prelude::*;

use crate::convert::{value_error, vector};
use crate::optimizer::PySpace;

/// A virtual person walking with the device: a person-specific metabolic
/// landscape over the six force-profile parameters (the device space,
/// :attr:`space`), a first-order response (``tau_s``, 42 s by default) and
/// breath-by-breath VO2 / VCO2 with multiplicative noise (``noise_cv``,
/// 15 %), on a simulated clock that advances one breath (2-3 s) per
/// :meth:`breath`. The same subject and breaths as ``hilbo run`` with the
/// same seed.
#[pyclass(module = "hilbo", name = "VirtualSubject")]
#[derive(Debug)]
pub struct PyVirtualSubject {
    stream: VirtualBreaths,
    space: PySpace,
    /// Session time of the last :meth:`set`.
    set_at_s: f64,
    /// Session time of the last breath.
    now_s: f64,
}

#[pymethods]
impl PyVirtualSubject {
    #[new]
    #[pyo3(signature = (seed = 0, *, tau_s = 42.0, noise_cv = 0.15))]
    fn new(seed: u64, tau_s: f64, noise_cv: f64) -> PyResult<Self> {
        if !(tau_s.is_finite() && (1.0..=600.0).contains(&tau_s)) {
            return Err(value_error(format!(
                "tau_s = {tau_s}: must be in [1, 600] seconds"
            )));
        }
        if !(noise_cv.is_finite() && (0.0..=1.0).contains(&noise_cv)) {
            return Err(value_error(format!(
                "noise_cv = {noise_cv}: must be in [0, 1]"
            )));
        }
        let space = default_space();
        let mut config = VirtualConfig::new(seed);
        config.tau_s = tau_s;
        config.noise_cv = noise_cv;
        let stream = VirtualBreaths::new(config, &space).map_err(value_error)?;
        Ok(Self {
            stream,
            space: PySpace { inner: space },
            set_at_s: 0.0,
            now_s: 0.0,
        })
    }

    /// The device space (Table 4.1: peak force, peak time, rise, fall,
    /// curvatures).
    #[getter]
    fn space(&self) -> PySpace {
        self.space.clone()
    }

    /// Session time of the last breath (s).
    #[getter]
    fn time_s(&self) -> f64 {
        self.now_s
    }

    /// Send the device the setting ``x`` (six values inside :attr:`space`),
    /// or zero assistance with ``None``, from now on.
    #[pyo3(signature = (x))]
    fn set(&mut self, x: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
        let setting = match x {
            None => None,
            Some(x) => {
                let x = vector(x, "x")?;
                self.space.inner.check(&x).map_err(value_error)?;
                Some(x)
            }
        };
        self.stream.set_setting(self.now_s, setting.as_deref());
        self.set_at_s = self.now_s;
        Ok(())
    }

    /// The next breath: ``(t, vo2_ml_min, vco2_ml_min)`` with ``t`` the
    /// seconds since the last :meth:`set` (what
    /// :meth:`MetabolicEstimator.update` takes).
    fn breath(&mut self) -> (f64, f64, f64) {
        let b = self.stream.next_breath();
        self.now_s = b.time_s;
        (b.time_s - self.set_at_s, b.vo2_ml_min, b.vco2_ml_min)
    }

    /// The true steady-state cost of ``x`` (W), without drift or noise.
    fn cost(&self, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let x = vector(x, "x")?;
        self.stream
            .subject()
            .steady_state_cost(&x, 0.0)
            .map_err(value_error)
    }

    /// The share of the achievable reduction ``x`` reaches: 0 at zero
    /// assistance, 1 at the subject's optimum.
    fn share(&self, x: &Bound<'_, PyAny>) -> PyResult<f64> {
        let x = vector(x, "x")?;
        self.stream
            .subject()
            .share_of_reduction(&x)
            .map_err(value_error)
    }

    /// The subject's optimal setting.
    #[getter]
    fn optimum(&self) -> Vec<f64> {
        self.stream.subject().optimum().to_vec()
    }

    fn __repr__(&self) -> String {
        format!(
            "VirtualSubject(seed={}, t={:.1} s)",
            self.stream.subject().seed(),
            self.now_s
        )
    }
}
