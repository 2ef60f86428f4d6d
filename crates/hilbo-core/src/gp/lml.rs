//! The log marginal likelihood (eq 1.8 with the per-point noise) and its
//! gradient in the hyperparameters (Rasmussen and Williams eq 5.9), on
//! reusable buffers for the MAP fit's inner loop; the equations are in the
//! [`super`] module documentation, *Log marginal likelihood*.

use faer::Mat;

use super::*;

/// Reusable buffers to evaluate the log marginal likelihood and its
/// gradient at many hyperparameter vectors on the same data (the MAP fit's
/// inner loop): one factorisation, one inverse and one `O(d n^2)` sweep per
/// evaluation, no allocation beyond faer's scratch.
#[derive(Debug)]
pub struct LmlWorkspace<'a> {
    data: &'a GpData,
    kind: KernelKind,
    learn_noise: bool,
    fixed_noise: f64,
    jitter: JitterPolicy,
    /// `(x_ik - x_jk)^2` for pairs `i > j`, pair-major.
    sq: Vec<f64>,
    /// `s^2 g'(r_ij^2)` per pair.
    dk: Vec<f64>,
    inv_l2: Vec<f64>,
    acc: Vec<f64>,
    cov: Mat<f64>,
    chol: Cholesky,
    inv: Mat<f64>,
    residual: Vec<f64>,
    alpha: Vec<f64>,
}

impl<'a> LmlWorkspace<'a> {
    /// Buffers for `data`, kernel family `kind`; the homoscedastic noise is
    /// the last entry of `theta` when `learn_noise`, else `fixed_noise`.
    ///
    /// # Errors
    /// [`GpError::BadHyperparameter`] for a negative or non-finite
    /// `fixed_noise`.
    pub fn new(
        data: &'a GpData,
        kind: KernelKind,
        learn_noise: bool,
        fixed_noise: f64,
        jitter: JitterPolicy,
    ) -> Result<Self, GpError> {
        if !(fixed_noise.is_finite() && fixed_noise >= 0.0) {
            return Err(GpError::BadHyperparameter {
                field: "noise_variance",
                value: fixed_noise,
                allowed: "finite and >= 0",
            });
        }
        let (n, d) = (data.len(), data.dim());
        let pairs = n * n.saturating_sub(1) / 2;
        let mut sq = Vec::with_capacity(pairs * d);
        for i in 0..n {
            for j in 0..i {
                let (xi, xj) = (data.point(i), data.point(j));
                sq.extend((0..d).map(|k| (xi[k] - xj[k]) * (xi[k] - xj[k])));
            }
        }
        Ok(Self {
            data,
            kind,
            learn_noise,
            fixed_noise,
            jitter,
            sq,
            dk: vec![0.0; pairs],
            inv_l2: vec![0.0; d],
            acc: vec![0.0; d],
            cov: Mat::zeros(n, n),
            chol: Cholesky::factor(Mat::<f64>::zeros(0, 0).as_ref(), &JitterPolicy::none())?,
            inv: Mat::zeros(n, n),
            residual: vec![0.0; n],
            alpha: vec![0.0; n],
        })
    }

    /// Length of `theta`: `d + 2`, or `d + 3` when the noise is learned.
    pub fn n_params(&self) -> usize {
        self.data.dim() + 2 + usize::from(self.learn_noise)
    }

    /// Jitter used by the last successful evaluation.
    pub fn last_jitter(&self) -> f64 {
        self.chol.jitter()
    }

    fn assemble(&mut self, theta: &[f64]) -> Result<(f64, f64, f64), GpError> {
        check_len("hyperparameter vector", self.n_params(), theta.len())?;
        let d = self.data.dim();
        for (k, &t) in theta.iter().enumerate() {
            // A learned log-noise of -inf means s_n^2 = 0 (allowed).
            let last_noise = self.learn_noise && k == d + 2 && t == f64::NEG_INFINITY;
            if !(t.is_finite() || last_noise) {
                return Err(GpError::BadHyperparameter {
                    field: "theta",
                    value: t,
                    allowed: "finite",
                });
            }
        }
        for (k, &t) in theta[..d].iter().enumerate() {
            let l2 = (2.0 * t).exp();
            if !(l2.is_finite() && l2 > 0.0) {
                return Err(KernelError::BadLengthscale {
                    index: k,
                    value: t.exp(),
                }
                .into());
            }
            self.inv_l2[k] = 1.0 / l2;
        }
        let s2 = theta[d].exp();
        if !(s2.is_finite() && s2 > 0.0) {
            return Err(KernelError::BadSignalVariance(s2).into());
        }
        let mean = theta[d + 1];
        let noise = if self.learn_noise {
            theta[d + 2].exp()
        } else {
            self.fixed_noise
        };
        if !noise.is_finite() {
            return Err(GpError::BadHyperparameter {
                field: "noise_variance",
                value: noise,
                allowed: "finite",
            });
        }
        let n = self.data.len();
        let mut p = 0;
        for i in 0..n {
            self.cov[(i, i)] = s2 + self.data.noise[i] + noise;
            for j in 0..i {
                let sq = &self.sq[p * d..(p + 1) * d];
                let r2: f64 = sq.iter().zip(&self.inv_l2).map(|(a, b)| a * b).sum();
                let prof = crate::kernel::Kernel::profile(&self.kind, r2);
                self.cov[(i, j)] = s2 * prof.value;
                self.dk[p] = s2 * prof.d_r2;
                p += 1;
            }
        }
        self.chol.refactor(self.cov.as_ref(), &self.jitter)?;
        for i in 0..n {
            self.residual[i] = self.data.y[i] - mean;
        }
        self.alpha.copy_from_slice(&self.residual);
        self.chol.solve_vec(&mut self.alpha)?;
        let fit_alpha: f64 = self
            .residual
            .iter()
            .zip(&self.alpha)
            .map(|(a, b)| a * b)
            .sum();
        let lml = -0.5 * fit_alpha - 0.5 * self.chol.log_det() - 0.5 * n as f64 * LN_2PI;
        Ok((lml, s2, noise))
    }

    /// `log p(y | theta)`.
    ///
    /// # Errors
    /// [`GpError`] on a wrong length or non-finite `theta`, or a failed
    /// factorisation.
    pub fn value(&mut self, theta: &[f64]) -> Result<f64, GpError> {
        Ok(self.assemble(theta)?.0)
    }

    /// `log p(y | theta)`, with its gradient in `theta` written to `grad`.
    ///
    /// # Errors
    /// As [`LmlWorkspace::value`], or a `grad` of the wrong length.
    pub fn value_and_grad(&mut self, theta: &[f64], grad: &mut [f64]) -> Result<f64, GpError> {
        check_len("gradient buffer", self.n_params(), grad.len())?;
        let (lml, s2, noise) = self.assemble(theta)?;
        let (n, d) = (self.data.len(), self.data.dim());
        self.chol.inverse_lower_into(self.inv.as_mut())?;
        self.acc.iter_mut().for_each(|a| *a = 0.0);
        let mut g_s2 = 0.0;
        let mut trace_w = 0.0;
        let mut p = 0;
        for i in 0..n {
            let ai = self.alpha[i];
            let w_ii = ai * ai - self.inv[(i, i)];
            trace_w += w_ii;
            g_s2 += w_ii * s2;
            for j in 0..i {
                let w = ai * self.alpha[j] - self.inv[(i, j)];
                g_s2 += 2.0 * w * self.cov[(i, j)];
                let wd = w * self.dk[p];
                let sq = &self.sq[p * d..(p + 1) * d];
                for (a, s) in self.acc.iter_mut().zip(sq) {
                    *a += wd * s;
                }
                p += 1;
            }
        }
        for ((g, inv_l2), acc) in grad[..d].iter_mut().zip(&self.inv_l2).zip(&self.acc) {
            // 0.5 * 2 (pairs counted once) * (-2 s^2 g' sq / l^2)
            *g = -2.0 * inv_l2 * acc;
        }
        grad[d] = 0.5 * g_s2;
        grad[d + 1] = self.alpha.iter().sum();
        if self.learn_noise {
            grad[d + 2] = 0.5 * noise * trace_w;
        }
        Ok(lml)
    }
}
