//! Read-only views of the engine for the dashboard: GP posterior slices
//! through the incumbent.
//!
//! For each parameter `j` the slice holds the posterior of the latent cost
//! `f` (thesis eq 1.3-1.4, with the fixed per-point noise of eq 1.11) along
//! the line `x(t) = x*` with `x_j = t`, `t` evenly spaced from the lower to
//! the upper bound, where `x*` is the incumbent (the observed setting with
//! the lowest posterior mean). Each point carries the mean `mu(x)` and the
//! standard deviation `sigma(x)`, so a chart draws `mu ± 2 sigma`.
//!
//! The view works on a clone of the optimiser: the engine's own optimiser is
//! never refitted or touched, so computing a view cannot change a decision
//! and a replayed journal still gives the same decisions bit for bit. The
//! posterior changes only when an evaluation is told, so a caller computes
//! the slices after an [`super::Action::EvaluationFinished`], not per breath.
//!
//! # References
//! - C. Liu (2018), thesis, 1.3-1.4 (posterior, incumbent), eq 1.11.

use serde::{Deserialize, Serialize};

use hilbo_core::optimizer::OptimizerError;

use super::Engine;

/// The smallest number of points per slice.
pub const MIN_SLICE_POINTS: usize = 2;

/// The posterior along one parameter through the incumbent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosteriorSlice {
    /// The parameter's name.
    pub name: String,
    /// Its unit, if any.
    pub unit: Option<String>,
    /// The parameter's values (space units), ascending from lower to upper.
    pub x: Vec<f64>,
    /// Posterior mean of the cost at each value.
    pub mean: Vec<f64>,
    /// Posterior standard deviation of the cost at each value.
    pub sd: Vec<f64>,
    /// The incumbent's value of this parameter.
    pub incumbent: f64,
}

/// Slices of the posterior through the incumbent, one per parameter.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PosteriorSlices {
    /// The incumbent setting the slices pass through.
    pub incumbent: Vec<f64>,
    /// The incumbent's posterior mean.
    pub incumbent_mean: f64,
    /// The incumbent's posterior standard deviation.
    pub incumbent_sd: f64,
    /// Observations the model holds.
    pub observations: usize,
    /// One slice per parameter, in space order.
    pub slices: Vec<PosteriorSlice>,
}

/// Why a view could not be computed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ViewError {
    /// Fewer than [`MIN_SLICE_POINTS`] points per slice were asked for.
    #[error("posterior slices need at least {MIN_SLICE_POINTS} points per parameter, got {0}")]
    TooFewPoints(usize),
    /// The optimiser has no data yet or its model failed.
    #[error("posterior: {0}")]
    Optimizer(#[from] OptimizerError),
}

impl Engine {
    /// The optimiser: every setting told so far and the model on them.
    pub fn optimizer(&self) -> &hilbo_core::optimizer::Optimizer {
        &self.optimizer
    }

    /// The posterior slices through the incumbent, `points` values per
    /// parameter.
    ///
    /// # Errors
    /// [`ViewError::TooFewPoints`] for `points < 2`;
    /// [`ViewError::Optimizer`] before the first told evaluation or when the
    /// model cannot be built.
    pub fn posterior_slices(&self, points: usize) -> Result<PosteriorSlices, ViewError> {
        if points < MIN_SLICE_POINTS {
            return Err(ViewError::TooFewPoints(points));
        }
        let mut optimizer = self.optimizer.clone();
        let incumbent = optimizer.incumbent()?;
        let space = optimizer.space().clone();
        let mut slices = Vec::with_capacity(space.dim());
        for (j, p) in space.parameters().iter().enumerate() {
            let mut x = Vec::with_capacity(points);
            let mut mean = Vec::with_capacity(points);
            let mut sd = Vec::with_capacity(points);
            let mut at = incumbent.x.clone();
            for k in 0..points {
                let t = p.lower() + p.width() * k as f64 / (points - 1) as f64;
                at[j] = t;
                let e = optimizer.predict(&at)?;
                x.push(t);
                mean.push(e.mean());
                sd.push(e.std_dev());
            }
            slices.push(PosteriorSlice {
                name: p.name().to_string(),
                unit: p.unit().map(str::to_string),
                x,
                mean,
                sd,
                incumbent: incumbent.x[j],
            });
        }
        Ok(PosteriorSlices {
            incumbent_mean: incumbent.estimate.mean(),
            incumbent_sd: incumbent.estimate.std_dev(),
            incumbent: incumbent.x,
            observations: optimizer.observations().len(),
            slices,
        })
    }

    /// Check a setting with the same checks the engine applies to an
    /// operator override: the space's bounds, the profile's constraints
    /// (Table 4.1) and the safety guard (peak force).
    ///
    /// # Errors
    /// The first failed check's message, naming the value and its range.
    pub fn check_setting(&self, x: &[f64]) -> Result<(), String> {
        check_setting(&self.config, x)
    }
}

/// [`Engine::check_setting`] on a checked experiment, for callers that hold
/// the config but not the engine.
///
/// # Errors
/// The first failed check's message.
pub fn check_setting(config: &crate::config::CheckedExperiment, x: &[f64]) -> Result<(), String> {
    use crate::device::{DeviceCommand, ProfileParams};
    config.space().check(x).map_err(|e| e.to_string())?;
    let p = ProfileParams::from_slice(x).map_err(|e| e.to_string())?;
    config
        .guard()
        .check(&DeviceCommand::Assist(p))
        .map(|_| ())
        .map_err(|e| e.to_string())
}
