//! Maximisation of an acquisition objective over the unit cube (thesis eq
//! 1.7).
//!
//! The method is a multi-start local search: a global screen of an
//! Owen-scrambled Sobol design, then projected L-BFGS with an active set
//! (Bertsekas 1982; Kim, Sra and Dhillon 2010; not the full L-BFGS-B of
//! Byrd et al. 1995) from the best candidates, as implemented and referenced
//! in [`crate::optim`].
//!
//! 1. Score `candidates` points of a seeded Owen-scrambled Sobol design
//!    ([`crate::design::sobol_flat`]) with one batched call
//!    ([`AcquisitionObjective::value_batch`]).
//! 2. From the best `restarts` finite candidates, plus any caller-given
//!    starts (e.g. the incumbent `x*`), run the bounded quasi-Newton
//!    minimiser [`crate::optim::minimize_box`] on `-a(x) / s` over `[0, 1]^d`,
//!    where `s = |a|` at the best candidate (or 1 if that is 0), so that the
//!    minimiser's absolute tolerances act relative to the size of the
//!    acquisition (EI can be `1e-8` and smaller).
//! 3. Return the best point seen (candidate or polished), its value and the
//!    objective's prediction there.
//!
//! The candidate design is cached between calls with the same dimension,
//! size and seed; the score buffer is reused. A start from which the local
//! search cannot begin (non-finite value or gradient there) is skipped; if no
//! candidate or start scores finite the call fails with
//! [`AcquisitionError::NoFiniteCandidate`]; a surrogate error is returned as
//! is. The result is never NaN and always inside `[0, 1]^d`.

use super::{AcquisitionError, AcquisitionObjective, Prediction};
use crate::design::sobol_flat;
use crate::optim::{LbfgsbConfig, OptimError, minimize_box};

/// Checked settings of the [`AcquisitionOptimizer`].
#[derive(Debug, Clone)]
pub struct AcquisitionOptimizerConfig {
    candidates: usize,
    restarts: usize,
    seed: u64,
    lbfgs: LbfgsbConfig,
}

impl Default for AcquisitionOptimizerConfig {
    /// 2048 Sobol candidates, 10 restarts, seed 0, and the local search
    /// settings `memory = 10`, `max_iterations = 100`,
    /// `projected_gradient_tolerance = 1e-7`,
    /// `relative_function_tolerance = 1e-12`, `max_evaluations = 300`.
    fn default() -> Self {
        Self {
            candidates: 2048,
            restarts: 10,
            seed: 0,
            lbfgs: LbfgsbConfig {
                memory: 10,
                max_iterations: 100,
                projected_gradient_tolerance: 1e-7,
                relative_function_tolerance: 1e-12,
                max_evaluations: 300,
            },
        }
    }
}

impl AcquisitionOptimizerConfig {
    /// Settings with `candidates` Sobol points, `restarts` local searches from
    /// the best of them, the Sobol `seed` and the local search settings.
    ///
    /// # Errors
    /// [`AcquisitionError::InvalidConfig`] if `candidates` or `restarts` is 0
    /// or `restarts > candidates`; [`AcquisitionError::Optim`] if `lbfgs` is
    /// invalid.
    pub fn new(
        candidates: usize,
        restarts: usize,
        seed: u64,
        lbfgs: LbfgsbConfig,
    ) -> Result<Self, AcquisitionError> {
        if candidates < 1 {
            return Err(AcquisitionError::InvalidConfig {
                field: "candidates",
                value: candidates as f64,
                allowed: ">= 1",
            });
        }
        if restarts < 1 || restarts > candidates {
            return Err(AcquisitionError::InvalidConfig {
                field: "restarts",
                value: restarts as f64,
                allowed: ">= 1 and <= candidates",
            });
        }
        lbfgs.validate()?;
        Ok(Self {
            candidates,
            restarts,
            seed,
            lbfgs,
        })
    }

    /// The same settings with another Sobol seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }

    /// Number of Sobol candidates.
    pub fn candidates(&self) -> usize {
        self.candidates
    }

    /// Number of local searches from the best candidates.
    pub fn restarts(&self) -> usize {
        self.restarts
    }

    /// Sobol seed.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Local search settings.
    pub fn lbfgs(&self) -> &LbfgsbConfig {
        &self.lbfgs
    }
}

/// The maximiser found by [`AcquisitionOptimizer::optimize`].
#[derive(Debug, Clone, PartialEq)]
pub struct AcquisitionOptimum {
    /// The point, in `[0, 1]^d`.
    pub x: Vec<f64>,
    /// The objective's value there (finite; for log-EI, the logarithm).
    pub value: f64,
    /// The objective's prediction there.
    pub prediction: Prediction,
    /// Objective evaluations: candidates plus local-search evaluations.
    pub evaluations: usize,
    /// Local searches run.
    pub local_searches: usize,
}

/// Multi-start acquisition maximiser with reusable buffers.
#[derive(Debug, Clone)]
pub struct AcquisitionOptimizer {
    config: AcquisitionOptimizerConfig,
    cache_dim: usize,
    design: Vec<f64>,
    scores: Vec<f64>,
    order: Vec<usize>,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl AcquisitionOptimizer {
    /// An optimiser with these settings.
    pub fn new(config: AcquisitionOptimizerConfig) -> Self {
        Self {
            config,
            cache_dim: 0,
            design: Vec::new(),
            scores: Vec::new(),
            order: Vec::new(),
            lower: Vec::new(),
            upper: Vec::new(),
        }
    }

    /// The settings.
    pub fn config(&self) -> &AcquisitionOptimizerConfig {
        &self.config
    }

    /// Change the Sobol seed (the cached design is rebuilt on next use).
    pub fn set_seed(&mut self, seed: u64) {
        if seed != self.config.seed {
            self.config.seed = seed;
            self.cache_dim = 0;
        }
    }

    /// Maximise `objective` over `[0, 1]^d`; `extra_starts` are further
    /// local-search starts (each of length `d`, inside the cube).
    ///
    /// # Errors
    /// - [`AcquisitionError::ZeroDimension`] if `objective.dim() == 0`;
    /// - [`AcquisitionError::LengthMismatch`] / [`AcquisitionError::StartOutsideCube`]
    ///   for a bad extra start;
    /// - [`AcquisitionError::NoFiniteCandidate`] if no point scores finite;
    /// - errors of the objective (e.g. [`AcquisitionError::Surrogate`]).
    pub fn optimize<O: AcquisitionObjective + ?Sized>(
        &mut self,
        objective: &mut O,
        extra_starts: &[Vec<f64>],
    ) -> Result<AcquisitionOptimum, AcquisitionError> {
        let d = objective.dim();
        if d == 0 {
            return Err(AcquisitionError::ZeroDimension);
        }
        for (start, x) in extra_starts.iter().enumerate() {
            if x.len() != d {
                return Err(AcquisitionError::LengthMismatch {
                    what: "extra start",
                    expected: d,
                    found: x.len(),
                });
            }
            for (coordinate, &value) in x.iter().enumerate() {
                if !(0.0..=1.0).contains(&value) {
                    return Err(AcquisitionError::StartOutsideCube {
                        start,
                        coordinate,
                        value,
                    });
                }
            }
        }
        let n = self.config.candidates;
        if self.cache_dim != d {
            self.design = sobol_flat(n, d, self.config.seed);
            self.lower = vec![0.0; d];
            self.upper = vec![1.0; d];
            self.cache_dim = d;
        }
        self.scores.resize(n, 0.0);
        objective.value_batch(&self.design, &mut self.scores)?;

        // Best finite candidates, highest first, ties by index.
        self.order.clear();
        self.order
            .extend((0..n).filter(|&i| self.scores[i].is_finite()));
        let scores = &self.scores;
        let by_score = |a: &usize, b: &usize| scores[*b].total_cmp(&scores[*a]).then(a.cmp(b));
        let k = self.config.restarts.min(self.order.len());
        if k > 0 && k < self.order.len() {
            self.order.select_nth_unstable_by(k - 1, by_score);
            self.order.truncate(k);
        }
        self.order.sort_unstable_by(by_score);

        let mut best_x: Vec<f64> = Vec::new();
        let mut best_value = f64::NEG_INFINITY;
        if let Some(&i) = self.order.first() {
            best_value = self.scores[i];
            best_x.extend_from_slice(&self.design[i * d..(i + 1) * d]);
        }
        let scale = if best_value.is_finite() && best_value.abs() > 0.0 {
            best_value.abs()
        } else {
            1.0
        };
        let inv_scale = 1.0 / scale;

        let mut evaluations = n;
        let mut local_searches = 0;
        let starts = self
            .order
            .iter()
            .map(|&i| &self.design[i * d..(i + 1) * d])
            .chain(extra_starts.iter().map(Vec::as_slice));
        for x0 in starts {
            let mut failure: Option<AcquisitionError> = None;
            let result = minimize_box(
                |x, g| {
                    if failure.is_some() {
                        return f64::NAN;
                    }
                    match objective.value_and_grad(x, g) {
                        Ok(v) => {
                            g.iter_mut().for_each(|gi| *gi *= -inv_scale);
                            -v * inv_scale
                        }
                        Err(e) => {
                            failure = Some(e);
                            f64::NAN
                        }
                    }
                },
                x0,
                &self.lower,
                &self.upper,
                &self.config.lbfgs,
            );
            if let Some(e) = failure {
                return Err(e);
            }
            local_searches += 1;
            match result {
                Ok(m) => {
                    evaluations += m.evaluations;
                    let value = -m.value * scale;
                    if value.is_finite() && value > best_value {
                        best_value = value;
                        best_x.clear();
                        best_x.extend_from_slice(&m.x);
                    }
                }
                Err(OptimError::NonFiniteStart { .. }) => evaluations += 1,
                Err(e) => return Err(e.into()),
            }
        }

        if !best_value.is_finite() {
            return Err(AcquisitionError::NoFiniteCandidate {
                points: n + extra_starts.len(),
            });
        }
        for v in &mut best_x {
            *v = v.clamp(0.0, 1.0);
        }
        let prediction = objective.prediction(&best_x)?;
        Ok(AcquisitionOptimum {
            x: best_x,
            value: best_value,
            prediction,
            evaluations,
            local_searches,
        })
    }
}
