//! Unscented Kalman filters, generic over state and measurement dimensions
//! (thesis eq 2.2-2.4 and Appendix B).
//!
//! # The unscented transform (eq B.1, B.2)
//!
//! For an `n`-dimensional `x ~ (x̄, P)` the Merwe scaled sigma points are
//!
//! `chi_0 = x̄`, `chi_i = x̄ + gamma L_i`, `chi_{n+i} = x̄ - gamma L_i`
//! (`i = 1..n`), with `L L^T = P` (Cholesky, `L_i` the `i`-th column, which is
//! the `i`-th row of the upper factor used in eq B.1) and
//! `gamma = sqrt(n + lambda)`, `lambda = alpha^2 (n + kappa) - n`; the weights
//! are `W0^m = lambda / (n + lambda)`, `W0^c = W0^m + 1 - alpha^2 + beta`,
//! `Wi^m = Wi^c = 1 / (2 (n + lambda))`. The mean weights sum to one. A
//! function `y = g(x)` is then summarised by `ȳ = sum W^m g(chi)` and
//! `P_y = sum W^c (g(chi) - ȳ)(g(chi) - ȳ)^T`.
//!
//! # Two forms
//!
//! - [`UnscentedKalmanFilter`]: **additive noise**,
//!   `x(t+1) = F(x(t)) + v`, `z = H(x) + w` with `v ~ N(0, Q)`,
//!   `w ~ N(0, R)`. [`UnscentedKalmanFilter::predict`] propagates sigma
//!   points of `(x, P)` through `F` and adds `Q`;
//!   [`UnscentedKalmanFilter::update`] draws fresh sigma points from the
//!   predicted `(x, P)` (so the process noise reaches the measurement
//!   prediction), propagates them through `H`, adds `R` to `P_y` and applies
//!   eq 2.4: `K = P_xy P_y^{-1}`, `x += K (z - ẑ)`, `P -= K P_y K^T`.
//! - [`AugmentedUkf`]: the **augmented-state** form of Appendix B,
//!   `x^a = [x; v; w]`, `P^a = blockdiag(P, Q, R)`, with non-additive
//!   `F(x, v)` and `H(x, w)`; one set of `2 (n + n_v + n_w) + 1` sigma points
//!   serves the time and the measurement update. The sums of Appendix B that
//!   start at `i = 1` are taken from `i = 0` here, as in Wan & van der Merwe.
//!
//! Both forms share one unscented transform: a sigma-point generator per
//! form and a single pass that evaluates each point once and accumulates
//! the weighted means, covariances and cross covariance (taken about the
//! centre point's image, which leaves them unchanged and avoids
//! cancellation). Both are fixed-size (const generics, arrays on the
//! stack): an update allocates nothing (criterion, `cargo bench -p
//! hilbo-core --bench ukf`: 0.40 µs per breath for the metabolic filter in
//! the additive form, 0.72 µs augmented). The measurement dimension is a const parameter of
//! `update`/`step`, so one filter can take measurements of several sizes.
//!
//! # Numerical care
//!
//! Covariance square roots come from a Cholesky factorisation that accepts
//! positive semi-definite matrices (a zero pivot gives a zero column, so a
//! state with no uncertainty, or a zero `Q`, is fine) and retries with an
//! escalating diagonal jitter (`1e-12 .. 1e-4` times the mean diagonal) when
//! rounding makes a pivot slightly negative. `P` is re-symmetrised after
//! every step. The innovation covariance is solved with its Cholesky factor,
//! never inverted, and the one-step predictive log-likelihood
//! `log N(z; ẑ, P_y)` is returned with every update (used for tuning).
//!
//! Small dense matrices are hand-written on arrays rather than taken from a
//! linear-algebra crate: at these sizes (`n <= 10`) a fixed-size array
//! Cholesky is simpler and faster than a general dense one and keeps the
//! metabolic hot path free of heap allocation.
//!
//! # References
//! - S. J. Julier, J. K. Uhlmann (1997), "A new extension of the Kalman
//!   filter to nonlinear systems", *Proc. SPIE* 3068.
//! - E. A. Wan, R. van der Merwe (2000), "The unscented Kalman filter for
//!   nonlinear estimation", *IEEE AS-SPCC*, 153-158.
//! - R. van der Merwe (2004), *Sigma-point Kalman filters for probabilistic
//!   inference in dynamic state-space models*, PhD thesis, OHSU.
//! - C. Liu (2018), thesis, eq 2.2-2.5 and Appendix B.

// Index loops mirror the matrix formulas above.
#![allow(clippy::needless_range_loop)]

use serde::{Deserialize, Serialize};

use super::EstimatorError;

/// Scaling parameters of the Merwe scaled sigma points (eq B.1), checked.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "RawPoints", into = "RawPoints")]
pub struct MerweScaledSigmaPoints {
    alpha: f64,
    beta: f64,
    kappa: f64,
}

#[derive(Serialize, Deserialize)]
struct RawPoints {
    alpha: f64,
    beta: f64,
    kappa: f64,
}

impl TryFrom<RawPoints> for MerweScaledSigmaPoints {
    type Error = EstimatorError;
    fn try_from(r: RawPoints) -> Result<Self, Self::Error> {
        Self::new(r.alpha, r.beta, r.kappa)
    }
}

impl From<MerweScaledSigmaPoints> for RawPoints {
    fn from(p: MerweScaledSigmaPoints) -> Self {
        RawPoints {
            alpha: p.alpha,
            beta: p.beta,
            kappa: p.kappa,
        }
    }
}

impl Default for MerweScaledSigmaPoints {
    /// `alpha = 1, beta = 2, kappa = 0`: `lambda = 0`, points at
    /// `±sqrt(n)` standard deviations, all weights non-negative.
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 2.0,
            kappa: 0.0,
        }
    }
}

impl MerweScaledSigmaPoints {
    /// Sigma points with spread `alpha`, prior-knowledge term `beta` (2 is
    /// optimal for Gaussians) and secondary scaling `kappa`.
    ///
    /// # Errors
    /// [`EstimatorError::InvalidConfig`] unless `0 < alpha <= 10`,
    /// `0 <= beta` and `kappa` are finite.
    pub fn new(alpha: f64, beta: f64, kappa: f64) -> Result<Self, EstimatorError> {
        if !(alpha > 0.0 && alpha <= 10.0) {
            return Err(EstimatorError::InvalidConfig {
                field: "alpha",
                value: alpha,
                allowed: "in (0, 10]",
            });
        }
        if !(beta >= 0.0 && beta.is_finite()) {
            return Err(EstimatorError::InvalidConfig {
                field: "beta",
                value: beta,
                allowed: "finite and >= 0",
            });
        }
        if !kappa.is_finite() {
            return Err(EstimatorError::InvalidConfig {
                field: "kappa",
                value: kappa,
                allowed: "finite",
            });
        }
        Ok(Self { alpha, beta, kappa })
    }

    /// `alpha`.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }
    /// `beta`.
    pub fn beta(&self) -> f64 {
        self.beta
    }
    /// `kappa`.
    pub fn kappa(&self) -> f64 {
        self.kappa
    }

    /// The weights for an `n`-dimensional state.
    ///
    /// # Errors
    /// [`EstimatorError::InvalidConfig`] when `n == 0` or `n + kappa <= 0`.
    pub fn weights(&self, n: usize) -> Result<SigmaWeights, EstimatorError> {
        let nf = n as f64;
        if n == 0 {
            return Err(EstimatorError::InvalidConfig {
                field: "state dimension",
                value: 0.0,
                allowed: ">= 1",
            });
        }
        if nf + self.kappa <= 0.0 {
            return Err(EstimatorError::InvalidConfig {
                field: "kappa",
                value: self.kappa,
                allowed: "> -n (the state dimension)",
            });
        }
        let lambda = self.alpha * self.alpha * (nf + self.kappa) - nf;
        let s = nf + lambda;
        let wm0 = lambda / s;
        Ok(SigmaWeights {
            n,
            lambda,
            wm0,
            wc0: wm0 + 1.0 - self.alpha * self.alpha + self.beta,
            wi: 1.0 / (2.0 * s),
            gamma: s.sqrt(),
        })
    }
}

/// Weights and spread of `2n + 1` sigma points (eq B.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SigmaWeights {
    n: usize,
    lambda: f64,
    wm0: f64,
    wc0: f64,
    wi: f64,
    gamma: f64,
}

impl SigmaWeights {
    /// Number of sigma points, `2n + 1`.
    pub fn count(&self) -> usize {
        2 * self.n + 1
    }
    /// `lambda`.
    pub fn lambda(&self) -> f64 {
        self.lambda
    }
    /// `sqrt(n + lambda)`, the spread of the points in standard deviations.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }
    /// Mean weight of point `i` (`0 <= i < 2n + 1`).
    pub fn mean(&self, i: usize) -> f64 {
        if i == 0 { self.wm0 } else { self.wi }
    }
    /// Covariance weight of point `i`.
    pub fn covariance(&self, i: usize) -> f64 {
        if i == 0 { self.wc0 } else { self.wi }
    }
}

/// The innovation of one measurement update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Innovation<const M: usize> {
    /// `z - ẑ`.
    pub residual: [f64; M],
    /// `P_y`, the predicted measurement covariance (including `R`).
    pub covariance: [[f64; M]; M],
    /// The one-step predictive log-likelihood `log N(z; ẑ, P_y)`.
    pub log_likelihood: f64,
}

// ---------------------------------------------------------------- linalg

/// Lower Cholesky factor. With `zero_tol = Some(tol)` a pivot in
/// `[-tol, tol]` gives a zero column (semi-definite matrices) and one below
/// `-tol` fails; with `None` every pivot must be positive (strict).
fn cholesky<const N: usize>(a: &[[f64; N]; N], zero_tol: Option<f64>) -> Option<[[f64; N]; N]> {
    let mut l = [[0.0; N]; N];
    for j in 0..N {
        let mut d = a[j][j];
        for k in 0..j {
            d -= l[j][k] * l[j][k];
        }
        if !d.is_finite() {
            return None;
        }
        match zero_tol {
            Some(tol) if d < -tol => return None,
            Some(tol) if d <= tol => continue, // zero column
            None if d <= 0.0 => return None,
            _ => {}
        }
        let ljj = d.sqrt();
        l[j][j] = ljj;
        for i in (j + 1)..N {
            let mut s = a[i][j];
            for k in 0..j {
                s -= l[i][k] * l[j][k];
            }
            l[i][j] = s / ljj;
        }
    }
    Some(l)
}

/// Lower Cholesky factor of a symmetric positive semi-definite matrix; zero
/// pivots (relative to the diagonal scale) give zero columns.
fn cholesky_psd<const N: usize>(a: &[[f64; N]; N]) -> Option<[[f64; N]; N]> {
    let scale = (0..N).map(|i| a[i][i].abs()).fold(0.0, f64::max);
    cholesky(a, Some(1e-13 * scale.max(f64::MIN_POSITIVE)))
}

/// [`cholesky_psd`] with an escalating diagonal jitter.
fn sqrt_psd<const N: usize>(
    a: &[[f64; N]; N],
    what: &'static str,
) -> Result<[[f64; N]; N], EstimatorError> {
    if let Some(l) = cholesky_psd(a) {
        return Ok(l);
    }
    let mean_diag = (0..N).map(|i| a[i][i].abs()).sum::<f64>() / N as f64;
    let base = mean_diag.max(f64::MIN_POSITIVE);
    let mut jitter = 1e-12 * base;
    while jitter <= 1e-4 * base {
        let mut b = *a;
        for (i, row) in b.iter_mut().enumerate() {
            row[i] += jitter;
        }
        if let Some(l) = cholesky_psd(&b) {
            return Ok(l);
        }
        jitter *= 10.0;
    }
    Err(EstimatorError::NotPositiveDefinite { what })
}

/// Strict Cholesky (for the innovation covariance that is solved with).
fn cholesky_pd<const M: usize>(a: &[[f64; M]; M]) -> Option<[[f64; M]; M]> {
    cholesky(a, None)
}

/// Solve `L y = b` (forward substitution).
fn forward<const M: usize>(l: &[[f64; M]; M], b: &[f64; M]) -> [f64; M] {
    let mut y = [0.0; M];
    for i in 0..M {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i][k] * y[k];
        }
        y[i] = s / l[i][i];
    }
    y
}

/// Solve `L^T x = y` (back substitution).
fn backward<const M: usize>(l: &[[f64; M]; M], y: &[f64; M]) -> [f64; M] {
    let mut x = [0.0; M];
    for i in (0..M).rev() {
        let mut s = y[i];
        for k in (i + 1)..M {
            s -= l[k][i] * x[k];
        }
        x[i] = s / l[i][i];
    }
    x
}

fn symmetrise<const N: usize>(p: &mut [[f64; N]; N]) {
    for i in 0..N {
        for j in (i + 1)..N {
            let m = 0.5 * (p[i][j] + p[j][i]);
            p[i][j] = m;
            p[j][i] = m;
        }
    }
}

fn all_finite<const N: usize>(x: &[f64; N], p: &[[f64; N]; N]) -> bool {
    x.iter().all(|v| v.is_finite()) && p.iter().flatten().all(|v| v.is_finite())
}

fn check_square<const N: usize>(
    m: &[[f64; N]; N],
    what: &'static str,
) -> Result<(), EstimatorError> {
    for i in 0..N {
        for j in 0..N {
            let (a, b) = (m[i][j], m[j][i]);
            if !a.is_finite() {
                return Err(EstimatorError::NonFiniteInput { what, value: a });
            }
            if (a - b).abs() > 1e-9 * (a.abs() + b.abs()).max(1e-300) {
                return Err(EstimatorError::NotPositiveDefinite { what });
            }
        }
    }
    cholesky_psd(m)
        .map(|_| ())
        .ok_or(EstimatorError::NotPositiveDefinite { what })
}

/// Apply the Kalman gain: with the cross covariance `pxz` (N x M), the
/// innovation covariance `s` (M x M) and the residual, update `x`, `p` and
/// return the innovation.
fn kalman_correct<const N: usize, const M: usize>(
    x: &mut [f64; N],
    p: &mut [[f64; N]; N],
    pxz: &[[f64; M]; N],
    s: [[f64; M]; M],
    residual: [f64; M],
) -> Result<Innovation<M>, EstimatorError> {
    let ls = cholesky_pd(&s).ok_or(EstimatorError::NotPositiveDefinite { what: "innovation" })?;
    // K = Pxz S^{-1}: row i of K solves S k_i = pxz_i.
    let mut k = [[0.0; M]; N];
    for i in 0..N {
        k[i] = backward(&ls, &forward(&ls, &pxz[i]));
    }
    for i in 0..N {
        for m in 0..M {
            x[i] += k[i][m] * residual[m];
        }
    }
    // P -= K S K^T = K Pxz^T.
    for i in 0..N {
        for j in 0..N {
            let mut acc = 0.0;
            for m in 0..M {
                acc += k[i][m] * pxz[j][m];
            }
            p[i][j] -= acc;
        }
    }
    symmetrise(p);
    let u = forward(&ls, &residual);
    let maha: f64 = u.iter().map(|v| v * v).sum();
    let logdet: f64 = (0..M).map(|i| 2.0 * ls[i][i].ln()).sum();
    let log_likelihood = -0.5 * (M as f64 * (2.0 * std::f64::consts::PI).ln() + logdet + maha);
    if !all_finite(x, p) {
        return Err(EstimatorError::Diverged);
    }
    Ok(Innovation {
        residual,
        covariance: s,
        log_likelihood,
    })
}

// ---------------------------------------------------------------- transform

/// Weighted moments of the images `(a_k, b_k)` of the sigma points: the
/// means under `W^m`, the covariances and the cross covariance under `W^c`.
struct Moments<const A: usize, const B: usize> {
    mean_a: [f64; A],
    mean_b: [f64; B],
    cov_a: [[f64; A]; A],
    cov_b: [[f64; B]; B],
    cov_ab: [[f64; B]; A],
}

/// The unscented transform shared by both filter forms: `point(k)` gives the
/// images of sigma point `k` (`0 <= k < w.count()`, `k = 0` the centre).
///
/// One pass, each point evaluated once and nothing stored: the sums are
/// taken about the centre's image (`s_k = a_k - a_0`), which leaves the
/// covariances unchanged and avoids cancellation, and
/// `sum W^c (a - ā)(b - b̄)^T = sum W^c s t^T - m_a c_b^T - c_a m_b^T
/// + (sum W^c) m_a m_b^T` with `m = sum W^m s`, `c = sum W^c s`.
fn weighted_moments<const A: usize, const B: usize, P>(w: &SigmaWeights, point: P) -> Moments<A, B>
where
    P: Fn(usize) -> ([f64; A], [f64; B]),
{
    let (a0, b0) = point(0);
    let (mut ma, mut mb) = ([0.0; A], [0.0; B]);
    let (mut ca, mut cb) = ([0.0; A], [0.0; B]);
    let mut saa = [[0.0; A]; A];
    let mut sbb = [[0.0; B]; B];
    let mut sab = [[0.0; B]; A];
    let mut wc_sum = w.covariance(0);
    for k in 1..w.count() {
        let (a, b) = point(k);
        let (wm, wc) = (w.mean(k), w.covariance(k));
        wc_sum += wc;
        let mut da = [0.0; A];
        let mut db = [0.0; B];
        for i in 0..A {
            da[i] = a[i] - a0[i];
            ma[i] += wm * da[i];
            ca[i] += wc * da[i];
        }
        for i in 0..B {
            db[i] = b[i] - b0[i];
            mb[i] += wm * db[i];
            cb[i] += wc * db[i];
        }
        for i in 0..A {
            for j in 0..A {
                saa[i][j] += wc * da[i] * da[j];
            }
            for j in 0..B {
                sab[i][j] += wc * da[i] * db[j];
            }
        }
        for i in 0..B {
            for j in 0..B {
                sbb[i][j] += wc * db[i] * db[j];
            }
        }
    }
    let centre =
        |s: f64, mi: f64, ci: f64, mj: f64, cj: f64| s - mi * cj - ci * mj + wc_sum * mi * mj;
    let mut m = Moments {
        mean_a: a0,
        mean_b: b0,
        cov_a: [[0.0; A]; A],
        cov_b: [[0.0; B]; B],
        cov_ab: [[0.0; B]; A],
    };
    for i in 0..A {
        m.mean_a[i] += ma[i];
        for j in 0..A {
            m.cov_a[i][j] = centre(saa[i][j], ma[i], ca[i], ma[j], ca[j]);
        }
        for j in 0..B {
            m.cov_ab[i][j] = centre(sab[i][j], ma[i], ca[i], mb[j], cb[j]);
        }
    }
    for i in 0..B {
        m.mean_b[i] += mb[i];
        for j in 0..B {
            m.cov_b[i][j] = centre(sbb[i][j], mb[i], cb[i], mb[j], cb[j]);
        }
    }
    m
}

/// Sigma point `k` of the additive form: the centre `x` (`k = 0`),
/// `x + d_{k-1}` (`1 <= k <= N`) or `x - d_{k-N-1}`, with `d_j` the `j`-th
/// column of `gamma L`.
fn additive_point<const N: usize>(x: &[f64; N], d: &[[f64; N]; N], k: usize) -> [f64; N] {
    let mut p = *x;
    if k > 0 {
        let (j, sign) = if k <= N {
            (k - 1, 1.0)
        } else {
            (k - N - 1, -1.0)
        };
        for i in 0..N {
            p[i] += sign * d[j][i];
        }
    }
    p
}

/// A finite initial state with a symmetric positive semi-definite covariance.
fn check_initial<const N: usize>(x0: &[f64; N], p0: &[[f64; N]; N]) -> Result<(), EstimatorError> {
    if let Some(v) = x0.iter().find(|v| !v.is_finite()) {
        return Err(EstimatorError::NonFiniteInput {
            what: "initial state",
            value: *v,
        });
    }
    check_square(p0, "initial state")
}

fn check_measurement<const M: usize>(z: &[f64; M]) -> Result<(), EstimatorError> {
    match z.iter().find(|v| !v.is_finite()) {
        Some(v) => Err(EstimatorError::NonFiniteInput {
            what: "measurement",
            value: *v,
        }),
        None => Ok(()),
    }
}

fn residual<const M: usize>(z: &[f64; M], predicted: &[f64; M]) -> [f64; M] {
    let mut r = [0.0; M];
    for m in 0..M {
        r[m] = z[m] - predicted[m];
    }
    r
}

// ---------------------------------------------------------------- additive

/// The additive-noise unscented Kalman filter with `N` states.
#[derive(Debug, Clone, PartialEq)]
pub struct UnscentedKalmanFilter<const N: usize> {
    x: [f64; N],
    p: [[f64; N]; N],
    weights: SigmaWeights,
}

impl<const N: usize> UnscentedKalmanFilter<N> {
    /// A filter with initial state `x0`, covariance `p0` and sigma points.
    ///
    /// # Errors
    /// [`EstimatorError::NonFiniteInput`] for non-finite entries,
    /// [`EstimatorError::NotPositiveDefinite`] when `p0` is not symmetric
    /// positive semi-definite, [`EstimatorError::InvalidConfig`] for bad
    /// sigma-point parameters.
    pub fn new(
        x0: [f64; N],
        p0: [[f64; N]; N],
        points: MerweScaledSigmaPoints,
    ) -> Result<Self, EstimatorError> {
        check_initial(&x0, &p0)?;
        Ok(Self {
            x: x0,
            p: p0,
            weights: points.weights(N)?,
        })
    }

    /// The state mean.
    pub fn state(&self) -> &[f64; N] {
        &self.x
    }

    /// The state covariance.
    pub fn covariance(&self) -> &[[f64; N]; N] {
        &self.p
    }

    /// The sigma-point weights.
    pub fn weights(&self) -> &SigmaWeights {
        &self.weights
    }

    fn offsets(&self) -> Result<[[f64; N]; N], EstimatorError> {
        // Column j of gamma L is offset j.
        let l = sqrt_psd(&self.p, "state")?;
        let g = self.weights.gamma;
        let mut d = [[0.0; N]; N];
        for (j, dj) in d.iter_mut().enumerate() {
            for (k, v) in dj.iter_mut().enumerate() {
                *v = g * l[k][j];
            }
        }
        Ok(d)
    }

    /// Time update through `f` with additive process noise `q`
    /// (eq 2.3 by the unscented transform).
    ///
    /// # Errors
    /// [`EstimatorError::NotPositiveDefinite`] or [`EstimatorError::Diverged`].
    pub fn predict<F>(&mut self, f: F, q: &[[f64; N]; N]) -> Result<(), EstimatorError>
    where
        F: Fn(&[f64; N]) -> [f64; N],
    {
        let d = self.offsets()?;
        let m = weighted_moments(&self.weights, |k| (f(&additive_point(&self.x, &d, k)), []));
        let (xm, mut p) = (m.mean_a, m.cov_a);
        for a in 0..N {
            for b in 0..N {
                p[a][b] += q[a][b];
            }
        }
        symmetrise(&mut p);
        if !all_finite(&xm, &p) {
            return Err(EstimatorError::Diverged);
        }
        self.x = xm;
        self.p = p;
        Ok(())
    }

    /// Time update for `F = identity`: `P += q` (exact; what [`predict`]
    /// computes for the identity, without the sigma points).
    ///
    /// [`predict`]: UnscentedKalmanFilter::predict
    pub fn predict_identity(&mut self, q: &[[f64; N]; N]) {
        for a in 0..N {
            for b in 0..N {
                self.p[a][b] += q[a][b];
            }
        }
    }

    /// Measurement update with `z = h(x) + w`, `w ~ N(0, r)` (eq 2.4).
    ///
    /// # Errors
    /// [`EstimatorError::NonFiniteInput`] for a non-finite `z`,
    /// [`EstimatorError::NotPositiveDefinite`] or [`EstimatorError::Diverged`];
    /// the state is unchanged on error.
    pub fn update<const M: usize, H>(
        &mut self,
        h: H,
        z: &[f64; M],
        r: &[[f64; M]; M],
    ) -> Result<Innovation<M>, EstimatorError>
    where
        H: Fn(&[f64; N]) -> [f64; M],
    {
        check_measurement(z)?;
        let d = self.offsets()?;
        // a = the sigma point itself, so cov_ab is P_xz and mean_a is x.
        let m = weighted_moments(&self.weights, |k| {
            let chi = additive_point(&self.x, &d, k);
            (chi, h(&chi))
        });
        let mut s = m.cov_b;
        for a in 0..M {
            for b in 0..M {
                s[a][b] += r[a][b];
            }
        }
        let residual = residual(z, &m.mean_b);
        let (mut x, mut p) = (self.x, self.p);
        let innov = kalman_correct(&mut x, &mut p, &m.cov_ab, s, residual)?;
        self.x = x;
        self.p = p;
        Ok(innov)
    }
}

// ---------------------------------------------------------------- augmented

/// The augmented-state unscented Kalman filter of Appendix B with `N` states
/// and `V` process-noise components; measurement and measurement-noise
/// dimensions are parameters of [`AugmentedUkf::step`].
#[derive(Debug, Clone, PartialEq)]
pub struct AugmentedUkf<const N: usize, const V: usize> {
    x: [f64; N],
    p: [[f64; N]; N],
    points: MerweScaledSigmaPoints,
}

impl<const N: usize, const V: usize> AugmentedUkf<N, V> {
    /// A filter with initial state `x0`, covariance `p0` and sigma points.
    ///
    /// # Errors
    /// As [`UnscentedKalmanFilter::new`].
    pub fn new(
        x0: [f64; N],
        p0: [[f64; N]; N],
        points: MerweScaledSigmaPoints,
    ) -> Result<Self, EstimatorError> {
        check_initial(&x0, &p0)?;
        points.weights(N + V + 1)?;
        Ok(Self {
            x: x0,
            p: p0,
            points,
        })
    }

    /// The state mean.
    pub fn state(&self) -> &[f64; N] {
        &self.x
    }

    /// The state covariance.
    pub fn covariance(&self) -> &[[f64; N]; N] {
        &self.p
    }

    /// One time and measurement update (Appendix B): sigma points of
    /// `x^a = [x; v; w] ~ N([x̂; 0; 0], blockdiag(P, q, r))` go through
    /// `x' = f(x, v)` and `z = h(x', w)`.
    ///
    /// # Errors
    /// [`EstimatorError::NonFiniteInput`], [`EstimatorError::NotPositiveDefinite`]
    /// (also for a `q` or `r` that is not positive semi-definite),
    /// [`EstimatorError::InvalidConfig`] or [`EstimatorError::Diverged`]; the
    /// state is unchanged on error.
    pub fn step<const M: usize, const W: usize, F, H>(
        &mut self,
        f: F,
        h: H,
        q: &[[f64; V]; V],
        r: &[[f64; W]; W],
        z: &[f64; M],
    ) -> Result<Innovation<M>, EstimatorError>
    where
        F: Fn(&[f64; N], &[f64; V]) -> [f64; N],
        H: Fn(&[f64; N], &[f64; W]) -> [f64; M],
    {
        check_measurement(z)?;
        let dim = N + V + W;
        let w = self.points.weights(dim)?;
        let g = w.gamma;
        let lx = sqrt_psd(&self.p, "state")?;
        let lv = sqrt_psd(q, "process noise")?;
        let lw = sqrt_psd(r, "measurement noise")?;
        // Sigma point k: centre (k = 0) or +/- gamma times column j of the
        // block-diagonal square root.
        let m = weighted_moments(&w, |k| {
            let mut xs = self.x;
            let mut vs = [0.0; V];
            let mut ws = [0.0; W];
            if k > 0 {
                let j = (k - 1) % dim;
                let sign = if k <= dim { g } else { -g };
                if j < N {
                    for i in 0..N {
                        xs[i] += sign * lx[i][j];
                    }
                } else if j < N + V {
                    for i in 0..V {
                        vs[i] = sign * lv[i][j - N];
                    }
                } else {
                    for i in 0..W {
                        ws[i] = sign * lw[i][j - N - V];
                    }
                }
            }
            let xf = f(&xs, &vs);
            let zk = h(&xf, &ws);
            (xf, zk)
        });
        let residual = residual(z, &m.mean_b);
        let (mut xm, mut pxx) = (m.mean_a, m.cov_a);
        let innov = kalman_correct(&mut xm, &mut pxx, &m.cov_ab, m.cov_b, residual)?;
        self.x = xm;
        self.p = pxx;
        Ok(innov)
    }
}

#[cfg(test)]
mod tests;
