//! The CMA-ES protocol in the time-budgeted simulation (`SimulationParams::cmaes`):
//! the comparator of Zhang et al. (2017) and Slade et al. (2022) on the
//! benchmark functions, under the same budget and the same noise draws as
//! the GP configurations of a trial.
//!
//! ```text
//! every evaluation:  x = from_unit(candidate),  N measurements z = f(x) + sd e  (fixed window)
//!                    estimate = the trial's scalar Kalman filter after N (as for the GP rules)
//! CMA-ES:            told each full window; a generation of lambda updates it (hilbo_core::cmaes)
//! x_t:               from_unit(m), the CMA-ES mean
//! y_t:               (f(x_t) - f(x*)) / (f(x_0) - f(x*))   (eq 3.10)
//! ```
//!
//! CMA-ES has no exploration phase: it spends the whole budget `B` (the
//! GP's `E N` exploration measurements included) on its generations, so
//! both protocols use the same measurements. `x_0` and the normaliser of
//! eq 3.10 are the GP configurations' (the GP incumbent after the
//! trial's exploration design), so `y_t` of a CMA-ES trial and of a GP trial
//! with the same seed are on the same scale, and the regret is recorded
//! from measurement `E N + 1` on as for them. `evaluations` holds the
//! evaluations from that point on (the one spanning it with its
//! measurements after it); one cut off by the budget is not told.
//!
//! The CMA-ES seed is the trial seed, so a trial is a pure function of
//! its configuration and seed.

use hilbo_core::cmaes::{CmaesConfig, CmaesSession, default_population};
use hilbo_core::estimate::Estimator;
use hilbo_core::stopping::StopReason;
use serde::{Deserialize, Serialize};

use super::{
    EvaluationRecord, ExploredTrial, SimulationConfig, SimulationError, TrialResult, explore_trial,
};
use crate::functions::MomentSource;

/// The CMA-ES settings of a simulated configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CmaesSimulation {
    /// Population `lambda`, in 2..=64 (`None`: `4 + floor(3 ln d)`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub population: Option<usize>,
    /// Initial step size as a fraction of each range, in [0.01, 1]
    /// (default 0.3).
    pub initial_step: f64,
}

impl Default for CmaesSimulation {
    fn default() -> Self {
        Self {
            population: None,
            initial_step: 0.3,
        }
    }
}

impl CmaesSimulation {
    /// The strategy's settings for dimension `dim` and seed `seed`.
    ///
    /// # Errors
    /// [`SimulationError::BadConfig`] for a population outside 2..=64 or a
    /// step outside [0.01, 1].
    pub fn config(&self, dim: usize, seed: u64) -> Result<CmaesConfig, SimulationError> {
        let population = self.population.unwrap_or_else(|| default_population(dim));
        if !(2..=64).contains(&population) {
            return Err(SimulationError::BadConfig {
                field: "cmaes.population",
                value: population.to_string(),
                allowed: "2..=64",
            });
        }
        if !(self.initial_step.is_finite() && (0.01..=1.0).contains(&self.initial_step)) {
            return Err(SimulationError::BadConfig {
                field: "cmaes.initial_step",
                value: self.initial_step.to_string(),
                allowed: "[0.01, 1]",
            });
        }
        Ok(CmaesConfig {
            dim,
            population,
            initial_step: self.initial_step,
            initial_mean: None,
            seed,
        })
    }

    /// The id suffix: `-cmaes`, then `-p{lambda}` and `-s{step}` when not
    /// the defaults.
    pub fn suffix(&self) -> String {
        let mut s = String::from("-cmaes");
        if let Some(p) = self.population {
            s.push_str(&format!("-p{p}"));
        }
        if self.initial_step != 0.3 {
            s.push_str(&format!("-s{}", self.initial_step));
        }
        s
    }
}

fn cmaes_error(e: hilbo_core::cmaes::CmaesError) -> SimulationError {
    SimulationError::BadConfig {
        field: "cmaes",
        value: e.to_string(),
        allowed: "a valid CMA-ES",
    }
}

/// One CMA-ES trial of `config` (which has `cmaes` set) with trial seed
/// `seed`.
///
/// # Errors
/// As [`super::run_trial`]: the GP of the normaliser, the filter, a bad
/// CMA-ES setting.
pub(super) fn run_cmaes_trial(
    config: &SimulationConfig,
    settings: &CmaesSimulation,
    trial: usize,
    seed: u64,
) -> Result<TrialResult, SimulationError> {
    let p = config.params();
    let f = p.function;
    let sd = f.moments(MomentSource::Thesis).std();
    let space = f.space();
    let f_min = f.minimum();
    let n = p.max_measurements;
    let explore = config.exploration_measurements();

    // The normaliser of eq 3.10: the GP configurations' x_0.
    let ExploredTrial {
        mut kf,
        inputs,
        mut opt,
        ..
    } = explore_trial(config, seed)?;
    let initial_gap = f.value_unchecked(&opt.incumbent()?.x) - f_min;
    let normalise = |fx: f64| super::normalised_regret(fx, f_min, initial_gap);

    let mut es = CmaesSession::new(&settings.config(f.dim(), seed)?).map_err(cmaes_error)?;
    let value_at_mean = |es: &CmaesSession| -> Result<f64, SimulationError> {
        let x = space
            .from_unit(es.mean())
            .map_err(hilbo_core::optimizer::OptimizerError::from)?;
        Ok(normalise(f.value_unchecked(&x)))
    };
    let budget = config.budget();
    let mut regret = Vec::with_capacity(budget - explore);
    let mut evaluations = Vec::new();
    let mut y = value_at_mean(&es)?;
    let mut k = 0;
    while k < budget {
        let u = es.candidate();
        let x = space
            .from_unit(&u)
            .map_err(hilbo_core::optimizer::OptimizerError::from)?;
        let fx = f.value_unchecked(&x);
        kf.reset();
        let mut estimate = None;
        let mut after = 0;
        let mut step = 0;
        while step < n && k < budget {
            step += 1;
            estimate = Some(kf.update(step as f64, fx + sd * inputs.noise[k])?);
            k += 1;
            let last = step == n || k == budget;
            if k > explore {
                after += 1;
                if !last {
                    regret.push(y);
                }
            }
        }
        let full = step == n;
        if full {
            if let Some(e) = estimate {
                es.report(&u, e.mean()).map_err(cmaes_error)?;
                y = value_at_mean(&es)?;
            }
        }
        if let (true, Some(e)) = (after > 0, estimate) {
            regret.push(y);
            evaluations.push(EvaluationRecord {
                x,
                length: after,
                end: if full {
                    StopReason::MaximumLength
                } else {
                    StopReason::Budget
                },
                mean: e.mean(),
                variance: e.variance(),
            });
        }
    }
    Ok(TrialResult {
        trial,
        regret,
        evaluations,
        initial_gap,
        adaptive_thresholds: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::functions::Benchmark;
    use crate::simulate::{PwLevel, SimulationParams, Threshold, run_trial, trial_csv};
    use hilbo_core::stopping::{GittinsCache, RuleKind};

    fn params(cmaes: Option<CmaesSimulation>) -> SimulationParams {
        SimulationParams {
            max_measurements: 6,
            exploration: 3,
            budget: Some(300),
            candidates: 128,
            restarts: 2,
            cmaes,
            ..SimulationParams::thesis(
                Benchmark::Branin,
                RuleKind::Fixed,
                Threshold::Value(0.0),
                PwLevel::Exact,
            )
        }
    }

    #[test]
    fn a_cmaes_trial_spends_the_budget_in_full_windows_and_improves() {
        let config = params(Some(CmaesSimulation::default())).check().unwrap();
        let cache = GittinsCache::new();
        let r = run_trial(&config, 0, 11, &cache).unwrap();
        assert_eq!(
            r.regret.len(),
            300 - 18,
            "one y per measurement after exploration"
        );
        let used: usize = r.evaluations.iter().map(|e| e.length).sum();
        assert_eq!(used, r.regret.len());
        let (last, full) = r.evaluations.split_last().unwrap();
        assert!(
            full.iter()
                .all(|e| e.length == 6 && e.end == StopReason::MaximumLength)
        );
        assert!(last.length <= 6);
        // The same normaliser as the GP configuration of the trial.
        let gp = run_trial(&params(None).check().unwrap(), 0, 11, &cache).unwrap();
        assert_eq!(r.initial_gap, gp.initial_gap);
        // 50 evaluations (8 generations of 6) find better than the start.
        assert!(
            r.final_regret() < r.regret[0],
            "{} vs {}",
            r.final_regret(),
            r.regret[0]
        );
        assert_eq!(
            r,
            run_trial(&config, 0, 11, &cache).unwrap(),
            "a pure function of the seed"
        );
        assert_ne!(r.regret, run_trial(&config, 0, 12, &cache).unwrap().regret);
        assert_eq!(trial_csv(&r).lines().count(), 1 + r.regret.len());
    }

    #[test]
    fn the_id_names_cmaes_and_bad_settings_are_refused() {
        let p = params(Some(CmaesSimulation {
            population: Some(8),
            initial_step: 0.2,
        }));
        assert!(p.id().ends_with("-cmaes-p8-s0.2"), "{}", p.id());
        assert!(!params(None).id().contains("cmaes"));
        let bad = params(Some(CmaesSimulation {
            population: Some(1),
            initial_step: 0.3,
        }));
        let e = bad.check().unwrap_err().to_string();
        assert!(
            e.contains("cmaes.population") && e.contains("2..=64"),
            "{e}"
        );
        let bad = params(Some(CmaesSimulation {
            population: None,
            initial_step: 2.0,
        }));
        assert!(
            bad.check()
                .unwrap_err()
                .to_string()
                .contains("cmaes.initial_step")
        );
    }
}
