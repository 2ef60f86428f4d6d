//! Acquisition objectives for the optimiser: one surrogate with one
//! acquisition function ([`SurrogateObjective`]), and a weighted mixture of
//! several ([`MixtureObjective`], the fully Bayesian proposal's
//! `a(x) = (1/S) sum_s a(x | theta_s)`, Snoek et al. 2012; for log-EI the log
//! of the averaged EI, [`Combination::LogMeanExp`]), with their gradients by
//! the chain rule through the [`super`] functions.

use super::*;

fn check_len(what: &'static str, expected: usize, found: usize) -> Result<(), AcquisitionError> {
    if expected == found {
        Ok(())
    } else {
        Err(AcquisitionError::LengthMismatch {
            what,
            expected,
            found,
        })
    }
}

/// One surrogate with one acquisition function.
#[derive(Debug)]
pub struct SurrogateObjective<'a, S: Surrogate> {
    surrogate: &'a S,
    function: AcquisitionFunction,
    d_mean: Vec<f64>,
    d_variance: Vec<f64>,
    predictions: Vec<Prediction>,
}

impl<'a, S: Surrogate> SurrogateObjective<'a, S> {
    /// The acquisition `function` of `surrogate`.
    ///
    /// # Errors
    /// [`AcquisitionError::ZeroDimension`] if the surrogate has no inputs.
    pub fn new(surrogate: &'a S, function: AcquisitionFunction) -> Result<Self, AcquisitionError> {
        let d = surrogate.dim();
        if d == 0 {
            return Err(AcquisitionError::ZeroDimension);
        }
        Ok(Self {
            surrogate,
            function,
            d_mean: vec![0.0; d],
            d_variance: vec![0.0; d],
            predictions: Vec::new(),
        })
    }

    /// The acquisition function.
    pub fn function(&self) -> AcquisitionFunction {
        self.function
    }
}

impl<S: Surrogate> AcquisitionObjective for SurrogateObjective<'_, S> {
    fn dim(&self) -> usize {
        self.surrogate.dim()
    }

    fn value_batch(&mut self, xs: &[f64], out: &mut [f64]) -> Result<(), AcquisitionError> {
        let d = self.surrogate.dim();
        check_len("candidate buffer", out.len() * d, xs.len())?;
        self.predictions.resize(
            out.len(),
            Prediction {
                mean: 0.0,
                variance: 0.0,
            },
        );
        self.surrogate
            .predict_batch(xs, &mut self.predictions)
            .map_err(AcquisitionError::surrogate)?;
        for (o, p) in out.iter_mut().zip(&self.predictions) {
            *o = if p.is_valid() {
                self.function.evaluate(*p).value
            } else {
                f64::NAN
            };
        }
        Ok(())
    }

    fn value_and_grad(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, AcquisitionError> {
        let d = self.surrogate.dim();
        check_len("x", d, x.len())?;
        check_len("gradient", d, grad.len())?;
        let p = self
            .surrogate
            .predict_with_grad(x, &mut self.d_mean, &mut self.d_variance)
            .map_err(AcquisitionError::surrogate)?;
        if !p.is_valid() {
            grad.iter_mut().for_each(|g| *g = f64::NAN);
            return Ok(f64::NAN);
        }
        let a = self.function.evaluate(p);
        for ((g, dm), dv) in grad.iter_mut().zip(&self.d_mean).zip(&self.d_variance) {
            *g = a.d_mean * dm + a.d_variance * dv;
        }
        Ok(a.value)
    }

    fn prediction(&mut self, x: &[f64]) -> Result<Prediction, AcquisitionError> {
        check_len("x", self.surrogate.dim(), x.len())?;
        self.surrogate
            .predict(x)
            .map_err(AcquisitionError::surrogate)
    }
}

/// How a [`MixtureObjective`] combines its components' values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Combination {
    /// `sum_k w_k a_k` (EI, PI, LCB).
    Mean,
    /// `ln sum_k w_k exp(a_k)`: the log of the averaged exponentiated values
    /// (log-EI: the log of the averaged EI).
    LogMeanExp,
}

impl Combination {
    /// [`Combination::LogMeanExp`] for log-EI, [`Combination::Mean`] otherwise.
    pub fn for_kind(kind: &AcquisitionKind) -> Self {
        if kind.is_log() {
            Self::LogMeanExp
        } else {
            Self::Mean
        }
    }
}

/// A weighted average of acquisition objectives (e.g. EI under several
/// hyperparameter samples, each with its own surrogate and incumbent).
#[derive(Debug)]
pub struct MixtureObjective<O> {
    components: Vec<O>,
    weights: Vec<f64>,
    combination: Combination,
    dim: usize,
    values: Vec<f64>,
    batch: Vec<f64>,
    grads: Vec<f64>,
    predictions: Vec<Prediction>,
}

impl<O: AcquisitionObjective> MixtureObjective<O> {
    /// A mixture of `components` with `weights` (normalised to sum to 1),
    /// combined by `combination`.
    ///
    /// # Errors
    /// [`AcquisitionError::EmptyMixture`], [`AcquisitionError::LengthMismatch`]
    /// (weights vs components), [`AcquisitionError::InvalidWeight`],
    /// [`AcquisitionError::MixtureDimension`], [`AcquisitionError::ZeroDimension`].
    pub fn new(
        components: Vec<O>,
        weights: Vec<f64>,
        combination: Combination,
    ) -> Result<Self, AcquisitionError> {
        if components.is_empty() {
            return Err(AcquisitionError::EmptyMixture);
        }
        check_len("weights", components.len(), weights.len())?;
        let dim = components[0].dim();
        if dim == 0 {
            return Err(AcquisitionError::ZeroDimension);
        }
        for (index, c) in components.iter().enumerate() {
            if c.dim() != dim {
                return Err(AcquisitionError::MixtureDimension {
                    index,
                    expected: dim,
                    found: c.dim(),
                });
            }
        }
        for (index, &w) in weights.iter().enumerate() {
            if !(w.is_finite() && w >= 0.0) {
                return Err(AcquisitionError::InvalidWeight { index, value: w });
            }
        }
        let total: f64 = weights.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return Err(AcquisitionError::InvalidWeight {
                index: 0,
                value: weights[0],
            });
        }
        let k = components.len();
        Ok(Self {
            weights: weights.iter().map(|w| w / total).collect(),
            components,
            combination,
            dim,
            values: vec![0.0; k],
            batch: Vec::new(),
            grads: vec![0.0; k * dim],
            predictions: vec![
                Prediction {
                    mean: 0.0,
                    variance: 0.0
                };
                k
            ],
        })
    }

    /// An equally weighted mixture.
    ///
    /// # Errors
    /// As for [`MixtureObjective::new`].
    pub fn equal(components: Vec<O>, combination: Combination) -> Result<Self, AcquisitionError> {
        let w = vec![1.0; components.len()];
        Self::new(components, w, combination)
    }

    /// The normalised weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Combine `values[k]` (component values at one point).
    fn combine(weights: &[f64], combination: Combination, values: &[f64]) -> f64 {
        match combination {
            Combination::Mean => weights.iter().zip(values).map(|(w, v)| w * v).sum(),
            Combination::LogMeanExp => {
                let m = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                if values.iter().any(|v| v.is_nan()) {
                    return f64::NAN;
                }
                if !m.is_finite() {
                    return m;
                }
                let s: f64 = weights
                    .iter()
                    .zip(values)
                    .map(|(w, v)| w * (v - m).exp())
                    .sum();
                m + s.ln()
            }
        }
    }
}

impl<O: AcquisitionObjective> AcquisitionObjective for MixtureObjective<O> {
    fn dim(&self) -> usize {
        self.dim
    }

    fn value_batch(&mut self, xs: &[f64], out: &mut [f64]) -> Result<(), AcquisitionError> {
        let n = out.len();
        check_len("candidate buffer", n * self.dim, xs.len())?;
        let k = self.components.len();
        self.batch.resize(n * k, 0.0);
        for (c, comp) in self.components.iter_mut().enumerate() {
            comp.value_batch(xs, &mut self.batch[c * n..(c + 1) * n])?;
        }
        for (i, o) in out.iter_mut().enumerate() {
            for c in 0..k {
                self.values[c] = self.batch[c * n + i];
            }
            *o = Self::combine(&self.weights, self.combination, &self.values);
        }
        Ok(())
    }

    fn value_and_grad(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, AcquisitionError> {
        let d = self.dim;
        check_len("x", d, x.len())?;
        check_len("gradient", d, grad.len())?;
        for (c, comp) in self.components.iter_mut().enumerate() {
            self.values[c] = comp.value_and_grad(x, &mut self.grads[c * d..(c + 1) * d])?;
        }
        let value = Self::combine(&self.weights, self.combination, &self.values);
        grad.iter_mut().for_each(|g| *g = 0.0);
        match self.combination {
            Combination::Mean => {
                for (w, gc) in self.weights.iter().zip(self.grads.chunks_exact(d)) {
                    for (g, gi) in grad.iter_mut().zip(gc) {
                        *g += w * gi;
                    }
                }
            }
            Combination::LogMeanExp => {
                if value.is_finite() {
                    // d/dx ln sum w e^a = sum (w e^(a - value)) da/dx.
                    let parts = self.weights.iter().zip(&self.values);
                    for ((w, v), gc) in parts.zip(self.grads.chunks_exact(d)) {
                        let share = w * (v - value).exp();
                        if share > 0.0 {
                            for (g, gi) in grad.iter_mut().zip(gc) {
                                *g += share * gi;
                            }
                        }
                    }
                }
            }
        }
        Ok(value)
    }

    fn prediction(&mut self, x: &[f64]) -> Result<Prediction, AcquisitionError> {
        for (c, comp) in self.components.iter_mut().enumerate() {
            self.predictions[c] = comp.prediction(x)?;
        }
        let mean: f64 = self
            .weights
            .iter()
            .zip(&self.predictions)
            .map(|(w, p)| w * p.mean)
            .sum();
        let second: f64 = self
            .weights
            .iter()
            .zip(&self.predictions)
            .map(|(w, p)| w * (p.variance + (p.mean - mean).powi(2)))
            .sum();
        Ok(Prediction {
            mean,
            variance: second.max(0.0),
        })
    }
}
