//! # hilbo-py
//!
//! The Python package `hilbo` (`import hilbo`), a thin layer over the Rust
//! crates: the ask/tell optimiser (`hilbo_core::optimizer`), the metabolic
//! estimators (`hilbo_core::estimate`), the stopping rules
//! (`hilbo_core::stopping`), the session journal (`hilbo_lab::export`) and
//! the virtual subject of `hilbo run` (`hilbo_sim::breaths`).
//! Every number is computed by the Rust code; this crate converts arguments
//! (NumPy arrays in and out, keyword arguments overlaid on the Rust configs'
//! defaults), maps errors to Python exceptions with the Rust messages
//! (`ValueError` for bad input), and releases the GIL while fits, MCMC
//! chains, Gittins tables and journal reads run.
//!
//! Built into an abi3 wheel (CPython 3.9+) by maturin:
//! `pip install ./crates/hilbo-py`; see `docs/python.md`.

use pyo3::prelude::*;

mod convert;
mod estimator;
mod journal;
mod optimizer;
mod stopping;
mod subject;

/// The compiled part of the `hilbo` package.
#[pymodule]
fn _hilbo(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<optimizer::PyEstimate>()?;
    m.add_class::<optimizer::PySpace>()?;
    m.add_class::<optimizer::PyIncumbent>()?;
    m.add_class::<optimizer::PyOptimizer>()?;
    m.add_class::<estimator::PyBreathUpdate>()?;
    m.add_class::<estimator::PyMetabolicEstimator>()?;
    stopping::register(m)?;
    m.add_class::<subject::PyVirtualSubject>()?;
    m.add_function(wrap_pyfunction!(journal::_read_journal_json, m)?)?;
    Ok(())
}
