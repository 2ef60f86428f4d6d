//! Bounded limited-memory quasi-Newton minimisation.
//!
//! [`minimize_box`] minimises a smooth `f: R^n -> R` with an analytic gradient
//! over a box `l <= x <= u` (bounds may be infinite). It serves the MAP fit of
//! the Gaussian-process hyperparameters (thesis 1.3, in log space) and the
//! multi-start maximisation of the acquisition function over the unit cube
//! (thesis eq 1.7).
//!
//! # Method
//!
//! A *projected* L-BFGS method with an active set (Bertsekas 1982; Kim, Sra
//! and Dhillon 2010), not the full L-BFGS-B of Byrd, Lu, Nocedal and Zhu
//! (generalised Cauchy point plus subspace minimisation). At the iterate `x`
//! with gradient `g`:
//!
//! 1. The *fixed* set holds the coordinates at a bound whose gradient points
//!    out of the box: `x_i = l_i, g_i > 0` or `x_i = u_i, g_i < 0`. All others
//!    are free.
//! 2. The direction is `d = -H_F g_F` on the free coordinates and `0` on the
//!    fixed ones, where `H_F` is the L-BFGS inverse-Hessian approximation
//!    built by the two-loop recursion from the stored pairs
//!    `(s_k, y_k) = (x_{k+1} - x_k, g_{k+1} - g_k)` restricted to the free
//!    coordinates (a pair whose restricted curvature `s_F . y_F` is not
//!    positive is left out, so `H_F` stays positive definite), with the
//!    initial scaling `H_0 = (s.y / y.y) I` from the newest usable pair.
//!    Components of a free coordinate at a bound that would leave the box are
//!    zeroed. If `g . d >= 0` the memory is cleared and `d = -g_F`.
//! 3. A line search along the *projected path* `x(t) = P(x + t d)`:
//!    the sufficient-decrease (Armijo) test
//!    `f(x(t)) <= f(x) + c1 g . (x(t) - x)`, `c1 = 1e-4`, and, while no
//!    coordinate is clipped (the path is then a straight line), the weak Wolfe
//!    curvature test `g(x(t)) . d >= c2 g . d`, `c2 = 0.9`, by the bracketing
//!    bisection of Lewis and Overton (2013): a failed Armijo test (or a
//!    non-finite value or gradient) halves the step towards the last good
//!    one, a failed curvature test doubles it. Once the path bends at a bound
//!    the Armijo test alone decides. The first iteration (and any iteration
//!    after a reset) starts at `t = min(1, 1/||d||)`, later ones at `t = 1`.
//!    If the search runs out of trials it takes the best Armijo point it saw;
//!    if there was none, the memory is cleared and a steepest-descent step is
//!    tried; if that fails too the run stops (not converged).
//! 4. The pair `(s, y)` is stored when `s . y > eps y . y`.
//!
//! Why this rather than full L-BFGS-B: the problems here are small (a handful
//! to a few dozen variables), smooth, and mostly interior or with few active
//! bounds. The projected method reaches the same KKT points with far less
//! machinery, every step it takes is feasible, and the weak Wolfe search is
//! the simplest one that keeps `s . y > 0` on interior steps. A non-finite
//! objective (a GP likelihood whose Cholesky factorisation fails at an
//! extreme hyperparameter) is simply a failed trial. The `argmin` crate has
//! L-BFGS but no bound constraints.
//!
//! # Stopping
//!
//! Converged when the projected gradient `||P(x - g) - x||_inf` is at most
//! `projected_gradient_tolerance`, or when an accepted step lowers `f` by at
//! most `relative_function_tolerance * max(|f_k|, |f_{k+1}|, 1)` (the
//! `factr * epsmch` test of L-BFGS-B). Not converged when the iteration or
//! evaluation budget runs out or no descent step can be found.
//!
//! # Allocation
//!
//! All work buffers (iterate, trial point, gradients, direction, the
//! `memory x n` history, best point) are allocated once per call.
//!
//! # References
//!
//! - D. P. Bertsekas (1982), "Projected Newton methods for optimization
//!   problems with simple constraints", SIAM J. Control Optim. 20(2).
//! - D. Kim, S. Sra, I. S. Dhillon (2010), "Tackling box-constrained
//!   optimization via a new projected quasi-Newton approach", SIAM J. Sci.
//!   Comput. 32(6).
//! - A. S. Lewis, M. L. Overton (2013), "Nonsmooth optimization via
//!   quasi-Newton methods", Math. Program. 141 (the weak Wolfe bisection).
//! - J. Nocedal, S. J. Wright (2006), *Numerical Optimization*, 2nd ed.,
//!   algorithm 7.4 (two-loop recursion).
//! - R. H. Byrd, P. Lu, J. Nocedal, C. Zhu (1995), "A limited memory
//!   algorithm for bound constrained optimization", SIAM J. Sci. Comput.
//!   16(5) (the stopping tests).

/// Why [`minimize_box`] could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum OptimError {
    /// A bound vector does not have the length of `x0`.
    #[error("{name} has length {found}, expected {expected} (the length of x0)")]
    LengthMismatch {
        /// `"lower"` or `"upper"`.
        name: &'static str,
        /// The length of `x0`.
        expected: usize,
        /// The length given.
        found: usize,
    },
    /// `lower[index] > upper[index]`, or a bound is NaN.
    #[error(
        "bounds at index {index} are invalid: lower {lower} must be <= upper {upper} and neither NaN"
    )]
    InvalidBounds {
        /// The coordinate.
        index: usize,
        /// Its lower bound.
        lower: f64,
        /// Its upper bound.
        upper: f64,
    },
    /// A coordinate of the start point is NaN, or infinite with no finite
    /// bound to project it onto.
    #[error("x0[{index}] = {value} is not finite after projection into the box")]
    NonFiniteInitialPoint {
        /// The coordinate.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// The objective value or gradient is not finite at the (projected)
    /// start point.
    #[error(
        "objective is not finite at the start point: value {value}, first non-finite gradient component {gradient_index:?}"
    )]
    NonFiniteStart {
        /// The value returned at the start.
        value: f64,
        /// The first non-finite gradient component, if any.
        gradient_index: Option<usize>,
    },
    /// A configuration field is out of range.
    #[error("LbfgsbConfig.{field} = {value} is invalid: must be {allowed}")]
    InvalidConfig {
        /// The field name.
        field: &'static str,
        /// Its value.
        value: f64,
        /// The allowed range.
        allowed: &'static str,
    },
}

/// Settings of [`minimize_box`].
#[derive(Debug, Clone)]
pub struct LbfgsbConfig {
    /// Number of stored correction pairs `(s, y)`; at least 1.
    pub memory: usize,
    /// Maximum number of accepted steps.
    pub max_iterations: usize,
    /// Stop when `||P(x - g) - x||_inf` is at most this; finite, `>= 0`.
    pub projected_gradient_tolerance: f64,
    /// Stop when an accepted step lowers `f` by at most this times
    /// `max(|f_k|, |f_{k+1}|, 1)`; finite, `>= 0`.
    pub relative_function_tolerance: f64,
    /// Maximum number of objective evaluations, including the first; at
    /// least 1.
    pub max_evaluations: usize,
}

impl Default for LbfgsbConfig {
    /// `memory = 10`, `max_iterations = 200`,
    /// `projected_gradient_tolerance = 1e-6`,
    /// `relative_function_tolerance = 1e-10`, `max_evaluations = 1000`.
    fn default() -> Self {
        Self {
            memory: 10,
            max_iterations: 200,
            projected_gradient_tolerance: 1e-6,
            relative_function_tolerance: 1e-10,
            max_evaluations: 1000,
        }
    }
}

impl LbfgsbConfig {
    /// Check every field.
    ///
    /// # Errors
    /// [`OptimError::InvalidConfig`] naming the first bad field.
    pub fn validate(&self) -> Result<(), OptimError> {
        if self.memory < 1 {
            return Err(OptimError::InvalidConfig {
                field: "memory",
                value: self.memory as f64,
                allowed: ">= 1",
            });
        }
        if self.max_evaluations < 1 {
            return Err(OptimError::InvalidConfig {
                field: "max_evaluations",
                value: self.max_evaluations as f64,
                allowed: ">= 1",
            });
        }
        let tol_ok = |v: f64| v.is_finite() && v >= 0.0;
        if !tol_ok(self.projected_gradient_tolerance) {
            return Err(OptimError::InvalidConfig {
                field: "projected_gradient_tolerance",
                value: self.projected_gradient_tolerance,
                allowed: "finite and >= 0",
            });
        }
        if !tol_ok(self.relative_function_tolerance) {
            return Err(OptimError::InvalidConfig {
                field: "relative_function_tolerance",
                value: self.relative_function_tolerance,
                allowed: "finite and >= 0",
            });
        }
        Ok(())
    }
}

/// The result of [`minimize_box`]: the best point seen.
#[derive(Debug, Clone)]
pub struct Minimum {
    /// The best point seen; always inside the box.
    pub x: Vec<f64>,
    /// `f(x)`; finite, never above the value at the projected start.
    pub value: f64,
    /// Accepted steps.
    pub iterations: usize,
    /// Objective evaluations, including the first.
    pub evaluations: usize,
    /// Whether a convergence test (projected gradient or relative decrease)
    /// passed, rather than a budget running out or the line search failing.
    pub converged: bool,
}

/// Sufficient-decrease constant of the Armijo test.
const C1: f64 = 1e-4;
/// Curvature constant of the weak Wolfe test.
const C2: f64 = 0.9;
/// Maximum trials per line search.
const MAX_LINE_SEARCH_TRIALS: usize = 40;

/// Minimise `f` over the box `lower <= x <= upper` by projected L-BFGS (see
/// the module documentation).
///
/// `f(x, grad)` returns the value at `x` and writes the gradient into `grad`
/// (of the length of `x0`). A non-finite value or gradient at a trial point
/// is a failed trial: the line search backtracks. Infinite bounds mean no
/// bound. `x0` is first projected into the box.
///
/// ```
/// use hilbo_core::optim::{minimize_box, LbfgsbConfig};
/// // min (x - 2)^2 over [0, 1]: the bound x = 1.
/// let m = minimize_box(
///     |x, g| {
///         g[0] = 2.0 * (x[0] - 2.0);
///         (x[0] - 2.0).powi(2)
///     },
///     &[0.5], &[0.0], &[1.0], &LbfgsbConfig::default(),
/// )?;
/// assert!((m.x[0] - 1.0).abs() < 1e-12 && m.converged);
/// # Ok::<(), hilbo_core::optim::OptimError>(())
/// ```
///
/// # Errors
/// - [`OptimError::LengthMismatch`] if `lower` or `upper` differ in length
///   from `x0`;
/// - [`OptimError::InvalidBounds`] if `lower[i] > upper[i]` or a bound is NaN;
/// - [`OptimError::NonFiniteInitialPoint`] if a coordinate of `x0` is NaN (or
///   infinite and unbounded on that side);
/// - [`OptimError::NonFiniteStart`] if `f` or its gradient is not finite at
///   the projected start;
/// - [`OptimError::InvalidConfig`] if `config` is out of range.
pub fn minimize_box<F>(
    mut f: F,
    x0: &[f64],
    lower: &[f64],
    upper: &[f64],
    config: &LbfgsbConfig,
) -> Result<Minimum, OptimError>
where
    F: FnMut(&[f64], &mut [f64]) -> f64,
{
    config.validate()?;
    let n = x0.len();
    for (name, v) in [("lower", lower), ("upper", upper)] {
        if v.len() != n {
            return Err(OptimError::LengthMismatch {
                name,
                expected: n,
                found: v.len(),
            });
        }
    }
    for i in 0..n {
        let (l, u) = (lower[i], upper[i]);
        if l.is_nan() || u.is_nan() || l > u {
            return Err(OptimError::InvalidBounds {
                index: i,
                lower: l,
                upper: u,
            });
        }
    }
    let mut x: Vec<f64> = Vec::with_capacity(n);
    for i in 0..n {
        let v = x0[i].clamp(lower[i], upper[i]);
        if !v.is_finite() {
            return Err(OptimError::NonFiniteInitialPoint {
                index: i,
                value: x0[i],
            });
        }
        x.push(v);
    }

    let mut g = vec![0.0; n];
    let mut fx = f(&x, &mut g);
    let mut evaluations = 1;
    let bad_grad = g.iter().position(|v| !v.is_finite());
    if !fx.is_finite() || bad_grad.is_some() {
        return Err(OptimError::NonFiniteStart {
            value: fx,
            gradient_index: bad_grad,
        });
    }

    let mut ws = Workspace::new(n, config.memory);
    let mut best_f = fx;
    ws.best_x.copy_from_slice(&x);

    let mut iterations = 0;
    let mut converged = false;
    loop {
        if projected_gradient_norm(&x, &g, lower, upper) <= config.projected_gradient_tolerance {
            converged = true;
            break;
        }
        if iterations >= config.max_iterations || evaluations >= config.max_evaluations {
            break;
        }

        // Free set and search direction.
        for i in 0..n {
            ws.free[i] = !((x[i] <= lower[i] && g[i] > 0.0) || (x[i] >= upper[i] && g[i] < 0.0));
        }
        ws.history.direction(&g, &ws.free, &mut ws.d);
        let mut gd = feasible_slope(&x, &g, lower, upper, &mut ws.d);
        if gd.is_nan() || gd >= 0.0 {
            ws.history.clear();
            steepest_descent(&g, &ws.free, &mut ws.d);
            gd = feasible_slope(&x, &g, lower, upper, &mut ws.d);
            if gd.is_nan() || gd >= 0.0 {
                // Only possible when the projected gradient is zero, caught above.
                break;
            }
        }
        let t0 = if ws.history.is_empty() {
            (1.0 / norm2(&ws.d)).min(1.0)
        } else {
            1.0
        };

        let mut search = LineSearch {
            x: &x,
            fx,
            g: &g,
            gd,
            lower,
            upper,
            max_evaluations: config.max_evaluations,
        };
        let outcome = search.run(&mut f, t0, &mut ws, &mut evaluations, &mut best_f);
        let f_new = match outcome {
            Some(v) => v,
            None => {
                if ws.history.is_empty() {
                    break;
                }
                ws.history.clear();
                continue;
            }
        };

        // Curvature pair, then move.
        for i in 0..n {
            ws.s[i] = ws.xt[i] - x[i];
            ws.y[i] = ws.gt[i] - g[i];
        }
        ws.history.push(&ws.s, &ws.y);
        x.copy_from_slice(&ws.xt);
        g.copy_from_slice(&ws.gt);
        let f_old = fx;
        fx = f_new;
        iterations += 1;
        let scale = f_old.abs().max(fx.abs()).max(1.0);
        if f_old - fx <= config.relative_function_tolerance * scale {
            converged = true;
            break;
        }
    }

    let mut out = ws.best_x;
    // The best point was built by clamping; clamp again to be safe against
    // any rounding in the copy.
    for i in 0..n {
        out[i] = out[i].clamp(lower[i], upper[i]);
    }
    Ok(Minimum {
        x: out,
        value: best_f,
        iterations,
        evaluations,
        converged,
    })
}

/// `||P(x - g) - x||_inf`.
fn projected_gradient_norm(x: &[f64], g: &[f64], lower: &[f64], upper: &[f64]) -> f64 {
    let mut m: f64 = 0.0;
    for i in 0..x.len() {
        let p = (x[i] - g[i]).clamp(lower[i], upper[i]) - x[i];
        m = m.max(p.abs());
    }
    m
}

/// Zero components of `d` that would leave the box at once; return `g . d`.
fn feasible_slope(x: &[f64], g: &[f64], lower: &[f64], upper: &[f64], d: &mut [f64]) -> f64 {
    let mut gd = 0.0;
    for i in 0..x.len() {
        if (x[i] <= lower[i] && d[i] < 0.0) || (x[i] >= upper[i] && d[i] > 0.0) {
            d[i] = 0.0;
        }
        gd += g[i] * d[i];
    }
    gd
}

fn steepest_descent(g: &[f64], free: &[bool], d: &mut [f64]) {
    for i in 0..g.len() {
        d[i] = if free[i] { -g[i] } else { 0.0 };
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm2(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// Buffers allocated once per call.
struct Workspace {
    history: History,
    free: Vec<bool>,
    d: Vec<f64>,
    xt: Vec<f64>,
    gt: Vec<f64>,
    x_lo: Vec<f64>,
    g_lo: Vec<f64>,
    s: Vec<f64>,
    y: Vec<f64>,
    best_x: Vec<f64>,
}

impl Workspace {
    fn new(n: usize, memory: usize) -> Self {
        Self {
            history: History::new(n, memory),
            free: vec![true; n],
            d: vec![0.0; n],
            xt: vec![0.0; n],
            gt: vec![0.0; n],
            x_lo: vec![0.0; n],
            g_lo: vec![0.0; n],
            s: vec![0.0; n],
            y: vec![0.0; n],
            best_x: vec![0.0; n],
        }
    }
}

/// A line search along the projected path from `x` in direction `d`
/// (held in the workspace).
struct LineSearch<'a> {
    x: &'a [f64],
    fx: f64,
    g: &'a [f64],
    gd: f64,
    lower: &'a [f64],
    upper: &'a [f64],
    max_evaluations: usize,
}

impl LineSearch<'_> {
    /// On success the accepted point and gradient are in `ws.xt`, `ws.gt`
    /// and its value is returned.
    fn run<F>(
        &mut self,
        f: &mut F,
        t0: f64,
        ws: &mut Workspace,
        evaluations: &mut usize,
        best_f: &mut f64,
    ) -> Option<f64>
    where
        F: FnMut(&[f64], &mut [f64]) -> f64,
    {
        let n = self.x.len();
        let mut lo = 0.0;
        let mut hi = f64::INFINITY;
        let mut f_lo = f64::NAN;
        let mut t = t0;
        for _ in 0..MAX_LINE_SEARCH_TRIALS {
            if *evaluations >= self.max_evaluations {
                break;
            }
            let mut clipped = false;
            let mut decrease = 0.0;
            for i in 0..n {
                let v = self.x[i] + t * ws.d[i];
                let c = v.clamp(self.lower[i], self.upper[i]);
                if v < self.lower[i] || v > self.upper[i] {
                    clipped = true;
                }
                ws.xt[i] = c;
                decrease += self.g[i] * (c - self.x[i]);
            }
            let ft = f(&ws.xt, &mut ws.gt);
            *evaluations += 1;
            let finite = ft.is_finite() && ws.gt.iter().all(|v| v.is_finite());
            if finite && ft < *best_f {
                *best_f = ft;
                ws.best_x.copy_from_slice(&ws.xt);
            }
            if !finite || decrease.is_nan() || decrease >= 0.0 || ft > self.fx + C1 * decrease {
                hi = t;
            } else if !clipped && dot(&ws.gt, &ws.d) < C2 * self.gd {
                lo = t;
                f_lo = ft;
                ws.x_lo.copy_from_slice(&ws.xt);
                ws.g_lo.copy_from_slice(&ws.gt);
            } else {
                return Some(ft);
            }
            t = if hi.is_finite() {
                0.5 * (lo + hi)
            } else {
                2.0 * lo
            };
            if hi.is_finite() && hi - lo <= f64::EPSILON * hi {
                break;
            }
        }
        if lo > 0.0 {
            ws.xt.copy_from_slice(&ws.x_lo);
            ws.gt.copy_from_slice(&ws.g_lo);
            return Some(f_lo);
        }
        None
    }
}

/// The L-BFGS memory: a ring buffer of `(s, y)` pairs, stored flat.
struct History {
    n: usize,
    memory: usize,
    s: Vec<f64>,
    y: Vec<f64>,
    start: usize,
    len: usize,
    alpha: Vec<f64>,
    rho: Vec<f64>,
}

impl History {
    fn new(n: usize, memory: usize) -> Self {
        Self {
            n,
            memory,
            s: vec![0.0; n * memory],
            y: vec![0.0; n * memory],
            start: 0,
            len: 0,
            alpha: vec![0.0; memory],
            rho: vec![0.0; memory],
        }
    }

    fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn clear(&mut self) {
        self.len = 0;
        self.start = 0;
    }

    /// Slot of the `k`-th oldest pair.
    fn slot(&self, k: usize) -> usize {
        (self.start + k) % self.memory
    }

    fn push(&mut self, s: &[f64], y: &[f64]) {
        let sy = dot(s, y);
        let yy = dot(y, y);
        if !sy.is_finite() || sy <= f64::EPSILON * yy {
            return;
        }
        let slot = if self.len < self.memory {
            self.len += 1;
            self.slot(self.len - 1)
        } else {
            let slot = self.start;
            self.start = (self.start + 1) % self.memory;
            slot
        };
        let n = self.n;
        self.s[slot * n..(slot + 1) * n].copy_from_slice(s);
        self.y[slot * n..(slot + 1) * n].copy_from_slice(y);
    }

    /// `d = -H_F g_F` on the free coordinates, 0 elsewhere (two-loop
    /// recursion on the pairs restricted to the free set).
    fn direction(&mut self, g: &[f64], free: &[bool], d: &mut [f64]) {
        let n = self.n;
        for i in 0..n {
            d[i] = if free[i] { g[i] } else { 0.0 };
        }
        let mut gamma = 1.0;
        let mut have_gamma = false;
        for k in (0..self.len).rev() {
            let slot = self.slot(k);
            let s = &self.s[slot * n..(slot + 1) * n];
            let y = &self.y[slot * n..(slot + 1) * n];
            let (mut sy, mut yy) = (0.0, 0.0);
            for i in 0..n {
                if free[i] {
                    sy += s[i] * y[i];
                    yy += y[i] * y[i];
                }
            }
            if sy > f64::EPSILON * yy && yy > 0.0 {
                self.rho[k] = 1.0 / sy;
                if !have_gamma {
                    gamma = sy / yy;
                    have_gamma = true;
                }
            } else {
                self.rho[k] = 0.0;
            }
            // First loop (newest to oldest); d holds q, zero on fixed coords.
            if self.rho[k] > 0.0 {
                let a = self.rho[k] * dot(s, d);
                self.alpha[k] = a;
                for i in 0..n {
                    if free[i] {
                        d[i] -= a * y[i];
                    }
                }
            }
        }
        for v in d.iter_mut() {
            *v *= gamma;
        }
        for k in 0..self.len {
            if self.rho[k] > 0.0 {
                let slot = self.slot(k);
                let s = &self.s[slot * n..(slot + 1) * n];
                let y = &self.y[slot * n..(slot + 1) * n];
                let b = self.rho[k] * dot(y, d);
                let a = self.alpha[k];
                for i in 0..n {
                    if free[i] {
                        d[i] += (a - b) * s[i];
                    }
                }
            }
        }
        for v in d.iter_mut() {
            *v = -*v;
        }
    }
}

#[cfg(test)]
mod tests;
