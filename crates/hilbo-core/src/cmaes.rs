//! The covariance matrix adaptation evolution strategy (CMA-ES), ask/tell,
//! in the unit cube: the comparator protocol of the Collins and Slade groups
//! (Zhang et al. 2017; Slade et al. 2022), where a *generation* of `lambda`
//! conditions is measured one at a time and then told at once.
//!
//! This is the standard `(mu/mu_w, lambda)`-CMA-ES of Hansen's tutorial
//! (equation numbers are the tutorial's, arXiv:1604.00772 v2, 2023), with
//! positive recombination weights only:
//!
//! ```text
//! defaults (Table 1)   lambda = 4 + floor(3 ln n),  mu = floor(lambda / 2)
//!                      w'_i = ln((lambda + 1) / 2) - ln i,  w_i = w'_i / sum_j w'_j   (i <= mu)
//!                      mu_eff = 1 / sum w_i^2
//!                      c_sigma = (mu_eff + 2) / (n + mu_eff + 5)
//!                      d_sigma = 1 + 2 max(0, sqrt((mu_eff - 1) / (n + 1)) - 1) + c_sigma
//!                      c_c = (4 + mu_eff / n) / (n + 4 + 2 mu_eff / n)
//!                      c_1 = 2 / ((n + 1.3)^2 + mu_eff)
//!                      c_mu = min(1 - c_1, 2 (mu_eff - 2 + 1 / mu_eff) / ((n + 2)^2 + mu_eff))
//! sample (38-40)       z_k ~ N(0, I),  y_k = B D z_k,  x_k = m + sigma y_k
//! recombine (41-42)    <y>_w = sum_{i<=mu} w_i y_{i:lambda},  m <- m + sigma <y>_w      (c_m = 1)
//! step size (43-44)    p_s <- (1 - c_s) p_s + sqrt(c_s (2 - c_s) mu_eff) C^{-1/2} <y>_w
//!                      sigma <- sigma exp((c_s / d_s) (|p_s| / E|N(0, I)| - 1))
//! covariance (45-47)   h_s = [|p_s| / sqrt(1 - (1 - c_s)^(2 (g + 1))) < (1.4 + 2 / (n + 1)) E|N(0, I)|]
//!                      p_c <- (1 - c_c) p_c + h_s sqrt(c_c (2 - c_c) mu_eff) <y>_w
//!                      C <- (1 + c_1 delta(h_s) - c_1 - c_mu) C + c_1 p_c p_c^T
//!                           + c_mu sum_{i<=mu} w_i y_{i:lambda} y_{i:lambda}^T,
//!                      delta(h_s) = (1 - h_s) c_c (2 - c_c)
//! ```
//!
//! with `E|N(0, I)| ~ sqrt(n) (1 - 1/(4n) + 1/(21 n^2))` and `C = B D^2 B^T`
//! recomputed after every generation (faer's self-adjoint eigendecomposition;
//! at `n <= 12` it costs microseconds). `y_{i:lambda}` is the step of the
//! `i`-th best told point; the steps are recomputed from the told points,
//! `y = (x - m) / sigma`, so a point repaired before it was measured is
//! learned from where it was measured.
//!
//! # Bounds
//!
//! The search is in `[0, 1]^n` (the session maps it to the parameter
//! bounds). A candidate outside the cube is **resampled** (a new `z`, up to
//! [`MAX_RESAMPLES`] times) and only then clipped to the cube. With positive
//! weights summing to one the new mean is a convex combination of told
//! points (`m' = sum w_i x_{i:lambda}`), so the mean never leaves the cube
//! either. Resampling truncates the sampling distribution at the bounds,
//! which slightly shrinks the steps there; the step-size rule still sees
//! `N(0, I)` draws away from them.
//!
//! # Why not the `cmaes` crate
//!
//! `cmaes` 0.2.2 (pengowen123/cmaes, 2023) drives the objective function
//! itself (`CMAES::next` evaluates a whole generation through a callback):
//! it has no ask/tell interface, which a session needs (one condition is
//! measured at a time, across events, and the state is rebuilt on replay),
//! it draws its seed from `rand::random` unless one is given, and it would
//! add a second `rand` and `nalgebra` to the build. The algorithm is a page
//! of linear algebra on top of faer, which hilbo already uses.
//!
//! # Determinism
//!
//! The normal draws come from a ChaCha8 stream seeded by the `u64` seed; the
//! state after `g` generations is a pure function of the seed and the points
//! and costs told, so a session replayed from its journal asks the same
//! candidates again.
//!
//! # References
//! - N. Hansen (2016, rev. 2023), *The CMA Evolution Strategy: A Tutorial*,
//!   arXiv:1604.00772.
//! - J. Zhang et al. (2017), "Human-in-the-loop optimization of exoskeleton
//!   assistance during walking", *Science* 356, 1280-1284.
//! - P. Slade et al. (2022), "Personalizing exoskeleton assistance while
//!   walking in the real world", *Nature* 610, 277-282.

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::evd::{self, ComputeEigenvectors};
use faer::{Mat, Par};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Candidates outside the unit cube are redrawn at most this many times
/// before they are clipped to it.
pub const MAX_RESAMPLES: usize = 100;

/// The default population size `4 + floor(3 ln n)` (tutorial, Table 1).
pub fn default_population(dim: usize) -> usize {
    4 + (3.0 * (dim.max(1) as f64).ln()).floor() as usize
}

/// Why a CMA-ES could not be built or told.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum CmaesError {
    /// A setting is out of range.
    #[error("{field} = {value} is not allowed: must be {allowed}")]
    BadConfig {
        /// The setting.
        field: &'static str,
        /// The value given.
        value: String,
        /// The allowed range.
        allowed: String,
    },
    /// A generation was told with the wrong number of points.
    #[error("a generation of {expected} points was told {got}")]
    WrongCount {
        /// The population size.
        expected: usize,
        /// Points told.
        got: usize,
    },
    /// A told point or cost is unusable.
    #[error("told point {index} is unusable: {reason}")]
    BadPoint {
        /// Index in the generation.
        index: usize,
        /// What is wrong.
        reason: String,
    },
    /// The covariance matrix could not be decomposed.
    #[error("the covariance matrix could not be decomposed: {0}")]
    Decomposition(String),
}

/// The settings of a CMA-ES in `[0, 1]^dim`.
#[derive(Debug, Clone, PartialEq)]
pub struct CmaesConfig {
    /// The dimension `n`, in `1..=64`.
    pub dim: usize,
    /// The population size `lambda`, in `2..=1000`.
    pub population: usize,
    /// The initial step size `sigma_0` (a fraction of each range), in
    /// `[0.01, 1]`.
    pub initial_step: f64,
    /// The initial mean, in the cube (`None`: the centre).
    pub initial_mean: Option<Vec<f64>>,
    /// The seed of the normal draws.
    pub seed: u64,
}

impl CmaesConfig {
    /// The tutorial's defaults for `dim`: population `4 + floor(3 ln n)`,
    /// step 0.3, the centre of the cube, seed 0.
    pub fn new(dim: usize) -> Self {
        Self {
            dim,
            population: default_population(dim),
            initial_step: 0.3,
            initial_mean: None,
            seed: 0,
        }
    }
}

/// A CMA-ES in the unit cube (see the module documentation).
#[derive(Debug, Clone)]
pub struct Cmaes {
    n: usize,
    lambda: usize,
    weights: Vec<f64>,
    mu_eff: f64,
    c_sigma: f64,
    d_sigma: f64,
    c_c: f64,
    c_1: f64,
    c_mu: f64,
    chi_n: f64,
    mean: Vec<f64>,
    sigma: f64,
    p_sigma: Vec<f64>,
    p_c: Vec<f64>,
    c: Mat<f64>,
    b: Mat<f64>,
    d: Vec<f64>,
    generation: usize,
    rng: ChaCha8Rng,
}

fn bad(field: &'static str, value: impl ToString, allowed: impl Into<String>) -> CmaesError {
    CmaesError::BadConfig {
        field,
        value: value.to_string(),
        allowed: allowed.into(),
    }
}

impl Cmaes {
    /// A CMA-ES with the tutorial's strategy parameters for `config`.
    ///
    /// # Errors
    /// [`CmaesError::BadConfig`] naming the setting out of range.
    pub fn new(config: &CmaesConfig) -> Result<Self, CmaesError> {
        let n = config.dim;
        if !(1..=64).contains(&n) {
            return Err(bad("dim", n, "in 1..=64"));
        }
        let lambda = config.population;
        if !(2..=1000).contains(&lambda) {
            return Err(bad("population", lambda, "in 2..=1000"));
        }
        let s0 = config.initial_step;
        if !(s0.is_finite() && (0.01..=1.0).contains(&s0)) {
            return Err(bad("initial_step", s0, "in [0.01, 1]"));
        }
        let mean = match &config.initial_mean {
            None => vec![0.5; n],
            Some(m) => {
                if m.len() != n
                    || m.iter()
                        .any(|v| !(v.is_finite() && (0.0..=1.0).contains(v)))
                {
                    return Err(bad(
                        "initial_mean",
                        format!("{m:?}"),
                        format!("{n} coordinates in [0, 1]"),
                    ));
                }
                m.clone()
            }
        };
        let mu = lambda / 2;
        let raw: Vec<f64> = (1..=mu)
            .map(|i| ((lambda as f64 + 1.0) / 2.0).ln() - (i as f64).ln())
            .collect();
        let total: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|w| w / total).collect();
        let mu_eff = 1.0 / weights.iter().map(|w| w * w).sum::<f64>();
        let nf = n as f64;
        let c_sigma = (mu_eff + 2.0) / (nf + mu_eff + 5.0);
        let d_sigma = 1.0 + 2.0 * (((mu_eff - 1.0) / (nf + 1.0)).sqrt() - 1.0).max(0.0) + c_sigma;
        let c_c = (4.0 + mu_eff / nf) / (nf + 4.0 + 2.0 * mu_eff / nf);
        let c_1 = 2.0 / ((nf + 1.3).powi(2) + mu_eff);
        let c_mu =
            (1.0 - c_1).min(2.0 * (mu_eff - 2.0 + 1.0 / mu_eff) / ((nf + 2.0).powi(2) + mu_eff));
        let chi_n = nf.sqrt() * (1.0 - 1.0 / (4.0 * nf) + 1.0 / (21.0 * nf * nf));
        Ok(Self {
            n,
            lambda,
            weights,
            mu_eff,
            c_sigma,
            d_sigma,
            c_c,
            c_1,
            c_mu,
            chi_n,
            mean,
            sigma: s0,
            p_sigma: vec![0.0; n],
            p_c: vec![0.0; n],
            c: Mat::identity(n, n),
            b: Mat::identity(n, n),
            d: vec![1.0; n],
            generation: 0,
            rng: ChaCha8Rng::seed_from_u64(config.seed),
        })
    }

    /// The dimension `n`.
    pub fn dim(&self) -> usize {
        self.n
    }

    /// The population size `lambda`.
    pub fn population(&self) -> usize {
        self.lambda
    }

    /// The number of parents `mu = floor(lambda / 2)`.
    pub fn parents(&self) -> usize {
        self.weights.len()
    }

    /// The effective selection mass `mu_eff`.
    pub fn mu_eff(&self) -> f64 {
        self.mu_eff
    }

    /// The distribution mean `m` (in the cube): the recommendation.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The step size `sigma`.
    pub fn sigma(&self) -> f64 {
        self.sigma
    }

    /// Generations told so far.
    pub fn generation(&self) -> usize {
        self.generation
    }

    /// The covariance matrix `C` (row `i`, column `j`).
    pub fn covariance(&self, i: usize, j: usize) -> f64 {
        self.c[(i, j)]
    }

    /// The next generation: `lambda` points in `[0, 1]^n` (eq 38-40, with
    /// resampling at the bounds, see the module documentation). Call once per
    /// generation, then [`Cmaes::tell`] the points with their costs.
    pub fn ask(&mut self) -> Vec<Vec<f64>> {
        (0..self.lambda).map(|_| self.sample()).collect()
    }

    fn sample(&mut self) -> Vec<f64> {
        let n = self.n;
        let mut x = vec![0.0; n];
        for _ in 0..=MAX_RESAMPLES {
            let z: Vec<f64> = (0..n)
                .map(|_| StandardNormal.sample(&mut self.rng))
                .collect();
            for (i, xi) in x.iter_mut().enumerate() {
                let y: f64 = (0..n).map(|k| self.b[(i, k)] * self.d[k] * z[k]).sum();
                *xi = self.mean[i] + self.sigma * y;
            }
            if x.iter().all(|v| (0.0..=1.0).contains(v)) {
                return x;
            }
        }
        x.iter_mut().for_each(|v| *v = v.clamp(0.0, 1.0));
        x
    }

    /// Tell one generation: `lambda` points (those asked, or where they were
    /// actually measured) and their costs (lower is better). Updates the
    /// mean, the step size and the covariance (eq 41-47). Ties in cost keep
    /// the order told.
    ///
    /// # Errors
    /// [`CmaesError::WrongCount`] unless exactly `lambda` points and costs;
    /// [`CmaesError::BadPoint`] for a point of the wrong length, outside the
    /// cube or with a non-finite cost; [`CmaesError::Decomposition`] if the
    /// new covariance cannot be decomposed. On an error the state is
    /// unchanged.
    pub fn tell(&mut self, points: &[Vec<f64>], costs: &[f64]) -> Result<(), CmaesError> {
        let (n, lambda) = (self.n, self.lambda);
        if points.len() != lambda || costs.len() != lambda {
            return Err(CmaesError::WrongCount {
                expected: lambda,
                got: points.len().min(costs.len()),
            });
        }
        for (index, (x, f)) in points.iter().zip(costs).enumerate() {
            let reason = if x.len() != n {
                format!("{} coordinates, expected {n}", x.len())
            } else if x
                .iter()
                .any(|v| !(v.is_finite() && (0.0..=1.0).contains(v)))
            {
                "a coordinate outside [0, 1]".to_string()
            } else if !f.is_finite() {
                format!("cost {f}")
            } else {
                continue;
            };
            return Err(CmaesError::BadPoint { index, reason });
        }
        let mut order: Vec<usize> = (0..lambda).collect();
        order.sort_by(|a, b| costs[*a].total_cmp(&costs[*b]));
        let steps: Vec<Vec<f64>> = order[..self.weights.len()]
            .iter()
            .map(|&k| {
                (0..n)
                    .map(|i| (points[k][i] - self.mean[i]) / self.sigma)
                    .collect()
            })
            .collect();
        // (41-42) recombination, c_m = 1.
        let mut y_w = vec![0.0; n];
        for (w, y) in self.weights.iter().zip(&steps) {
            for i in 0..n {
                y_w[i] += w * y[i];
            }
        }
        let mean: Vec<f64> = (0..n)
            .map(|i| (self.mean[i] + self.sigma * y_w[i]).clamp(0.0, 1.0))
            .collect();
        // (43) C^{-1/2} <y>_w = B D^{-1} B^T <y>_w.
        let mut bty = vec![0.0; n];
        for (k, v) in bty.iter_mut().enumerate() {
            *v = (0..n).map(|i| self.b[(i, k)] * y_w[i]).sum::<f64>() / self.d[k];
        }
        let inv_sqrt_y: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|k| self.b[(i, k)] * bty[k]).sum())
            .collect();
        let cs = self.c_sigma;
        let ks = (cs * (2.0 - cs) * self.mu_eff).sqrt();
        let p_sigma: Vec<f64> = (0..n)
            .map(|i| (1.0 - cs) * self.p_sigma[i] + ks * inv_sqrt_y[i])
            .collect();
        let norm_ps = p_sigma.iter().map(|v| v * v).sum::<f64>().sqrt();
        // (44) step size.
        let sigma = self.sigma * ((cs / self.d_sigma) * (norm_ps / self.chi_n - 1.0)).exp();
        // (45) h_sigma and the evolution path.
        let g = self.generation as f64 + 1.0;
        let h_sigma = norm_ps / (1.0 - (1.0 - cs).powf(2.0 * g)).sqrt()
            < (1.4 + 2.0 / (n as f64 + 1.0)) * self.chi_n;
        let cc = self.c_c;
        let kc = if h_sigma {
            (cc * (2.0 - cc) * self.mu_eff).sqrt()
        } else {
            0.0
        };
        let p_c: Vec<f64> = (0..n)
            .map(|i| (1.0 - cc) * self.p_c[i] + kc * y_w[i])
            .collect();
        // (47) covariance: rank-one and rank-mu updates (sum w_i = 1).
        let delta = if h_sigma { 0.0 } else { cc * (2.0 - cc) };
        let keep = 1.0 + self.c_1 * delta - self.c_1 - self.c_mu;
        let mut c = Mat::<f64>::zeros(n, n);
        for i in 0..n {
            for j in 0..=i {
                let rank_mu: f64 = self
                    .weights
                    .iter()
                    .zip(&steps)
                    .map(|(w, y)| w * y[i] * y[j])
                    .sum();
                let v = keep * self.c[(i, j)] + self.c_1 * p_c[i] * p_c[j] + self.c_mu * rank_mu;
                c[(i, j)] = v;
                c[(j, i)] = v;
            }
        }
        let (b, d) = decompose(&c)?;
        self.mean = mean;
        self.sigma = sigma;
        self.p_sigma = p_sigma;
        self.p_c = p_c;
        self.c = c;
        self.b = b;
        self.d = d;
        self.generation += 1;
        Ok(())
    }
}

/// `C = B D^2 B^T`: the eigenvectors `B` and the square roots `D` of the
/// eigenvalues (floored at `1e-20` times the largest, so `D^{-1}` exists).
fn decompose(c: &Mat<f64>) -> Result<(Mat<f64>, Vec<f64>), CmaesError> {
    let n = c.nrows();
    let par = Par::Seq;
    let mut u = Mat::<f64>::zeros(n, n);
    let mut s = faer::diag::Diag::<f64>::zeros(n);
    let mut buf = MemBuffer::new(evd::self_adjoint_evd_scratch::<f64>(
        n,
        ComputeEigenvectors::Yes,
        par,
        Default::default(),
    ));
    evd::self_adjoint_evd(
        c.as_ref(),
        s.as_mut(),
        Some(u.as_mut()),
        par,
        MemStack::new(&mut buf),
        Default::default(),
    )
    .map_err(|e| CmaesError::Decomposition(format!("{e:?}")))?;
    let eig: Vec<f64> = (0..n).map(|i| s[i]).collect();
    let top = eig.iter().copied().fold(0.0_f64, f64::max);
    if !(top.is_finite() && top > 0.0) {
        return Err(CmaesError::Decomposition(format!("eigenvalues {eig:?}")));
    }
    let d = eig.iter().map(|e| e.max(1e-20 * top).sqrt()).collect();
    Ok((u, d))
}

/// A CMA-ES measured one candidate at a time: the session's view.
///
/// [`candidate`](Self::candidate) is the point to measure next (a new
/// generation is asked when the last one is used up);
/// [`report`](Self::report) records where it was measured and its cost,
/// and tells the generation once all `lambda` candidates are reported. A
/// candidate that could not be measured is simply asked for again.
#[derive(Debug, Clone)]
pub struct CmaesSession {
    es: Cmaes,
    asked: Vec<Vec<f64>>,
    points: Vec<Vec<f64>>,
    costs: Vec<f64>,
}

impl CmaesSession {
    /// A session over a fresh CMA-ES.
    ///
    /// # Errors
    /// [`CmaesError::BadConfig`] as [`Cmaes::new`].
    pub fn new(config: &CmaesConfig) -> Result<Self, CmaesError> {
        Ok(Self {
            es: Cmaes::new(config)?,
            asked: Vec::new(),
            points: Vec::new(),
            costs: Vec::new(),
        })
    }

    /// The strategy.
    pub fn strategy(&self) -> &Cmaes {
        &self.es
    }

    /// The distribution mean (in the cube): the recommendation.
    pub fn mean(&self) -> &[f64] {
        self.es.mean()
    }

    /// The candidate to measure next, in the cube; the same one until it is
    /// reported.
    pub fn candidate(&mut self) -> Vec<f64> {
        if self.points.len() >= self.asked.len() {
            self.asked = self.es.ask();
            self.points.clear();
            self.costs.clear();
        }
        self.asked[self.points.len()].clone()
    }

    /// Which candidate of its generation is next (`0..lambda`).
    pub fn position(&self) -> usize {
        self.points.len() % self.es.population()
    }

    /// Report the current candidate as measured at `x` (in the cube) with
    /// `cost`. Returns whether this completed and told a generation.
    ///
    /// # Errors
    /// [`CmaesError::BadPoint`] for a bad point or cost (nothing recorded),
    /// or the error of [`Cmaes::tell`] (the generation is then asked again).
    pub fn report(&mut self, x: &[f64], cost: f64) -> Result<bool, CmaesError> {
        if self.points.len() >= self.asked.len() {
            self.candidate();
        }
        let index = self.points.len();
        if x.len() != self.es.dim()
            || x.iter()
                .any(|v| !(v.is_finite() && (0.0..=1.0).contains(v)))
        {
            return Err(CmaesError::BadPoint {
                index,
                reason: "outside the cube".into(),
            });
        }
        if !cost.is_finite() {
            return Err(CmaesError::BadPoint {
                index,
                reason: format!("cost {cost}"),
            });
        }
        self.points.push(x.to_vec());
        self.costs.push(cost);
        if self.points.len() < self.asked.len() {
            return Ok(false);
        }
        let told = self.es.tell(&self.points, &self.costs);
        self.asked.clear();
        self.points.clear();
        self.costs.clear();
        told.map(|()| true)
    }
}

#[cfg(test)]
mod tests;
