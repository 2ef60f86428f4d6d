//! # hilbo-core
//!
//! The numerical heart of hilbo: human-in-the-loop Bayesian optimisation with
//! an estimator stopping process (Liu, 2018, "Bayesian Optimization of a
//! Wearable Assistive Device Using an Estimator Stopping Process").
//!
//! The crate does no IO. It holds:
//!
//! - [`space`]: the parameter space (names, bounds, units) and its mapping to
//!   the unit cube;
//! - [`estimate`]: metabolic cost estimation (energy equations, breath
//!   quality, the metabolic UKF, the scalar Kalman filter, baselines,
//!   tuning, synthetic breaths);
//! - [`Estimate`]: a Gaussian belief `N(mean, variance)` about a cost, the
//!   currency passed between estimators, stopping rules and the optimiser;
//! - [`cmaes`]: an ask/tell CMA-ES in the unit cube (the comparator protocol);
//! - [`stopping`]: stopping rules (fixed window, sigma-offset, Gittins index,
//!   adaptive thresholds) and the Gittins index by calibration.
//!
//! Further modules (kernels, the Gaussian process, acquisition functions,
//! estimators, stopping rules) each open with the mathematics they implement
//! and the thesis equations they follow.
//!
//! The crate starts no threads unless its `parallel` Cargo feature (off by
//! default, enabled by the front ends) is on, which calibrates Gittins tables
//! in parallel with rayon, with results bit-identical to the sequential path.
#![warn(missing_docs)]

pub mod acquisition;
pub mod basis;
pub mod cmaes;
pub mod design;
pub mod estimate;
pub mod fit;
pub mod gp;
pub mod kernel;
pub mod linalg;
pub mod mcmc;
pub mod optim;
pub mod optimizer;
pub mod prior;
pub mod space;
pub mod stopping;
pub mod transfer;

mod estimate_value;
pub use estimate_value::{Estimate, EstimateError};
