//! The Gittins index of the Beta-Bernoulli bandit, computed by calibration.
//!
//! (About 950 lines, a tenth of them this documentation: the index, its
//! calibration, the truncation and the tables are one algorithm and stay
//! together; the tests are in `gittins/tests.rs`.)
//!
//! # The index
//!
//! A Bernoulli arm whose success probability has the posterior `Beta(a, b)`
//! pays 1 on a success and 0 on a failure; after a pull the posterior moves to
//! `Beta(a + 1, b)` with probability `p = a / (a + b)` and to `Beta(a, b + 1)`
//! otherwise (thesis eq 3.7, with `r(a, b) = p`). Offer a retirement option
//! paying `M` per step for ever, a lump sum `M / (1 - lambda)` at discount
//! `lambda`. The value of the optimal stopping problem, scaled by `1 - lambda`
//! so that it is a reward rate, is
//!
//! ```text
//! W(a, b; M) = max{ M, (1 - lambda) p + lambda [p W(a+1, b; M) + (1 - p) W(a, b+1; M)] }
//! ```
//!
//! (thesis eq 3.2 with `g = M / (1 - lambda)`). The Gittins index `nu(a, b)`
//! is the retirement rate at which retiring and pulling once more are equally
//! good (eq 3.8, "calibration"). It lies in `[p, 1]`.
//!
//! # Calibration
//!
//! Write `D(M) = C(M) - M` with `C(M) = (1 - lambda) p + lambda E[W(child; M)]`
//! the value of pulling once and then acting optimally. `D` is convex and
//! piecewise linear in `M` (a maximum over stopping policies of functions
//! affine in `M`), decreasing with slope `-(1 - lambda E[lambda^(tau - 1)])`,
//! which lies in `[-1, -(1 - lambda)]`; its root is `nu(a, b)`. One backward
//! induction over the states below `(a, b)` returns `D(M)` and its slope (the
//! derivative of the optimal policy's value, carried along the recursion), so
//! the root is found by Newton's method: on a convex decreasing function every
//! Newton iterate after the first lies left of the root and the iterates
//! increase to it; on a piecewise linear function they reach it in finitely
//! many steps (3 to 6 here, against 20 to 40 for bisection).
//! Because `|D'| >= 1 - lambda`, an iterate with `0 <= D(M) <= (1 - lambda) e`
//! is within `e` of the root.
//!
//! # Truncation
//!
//! The recursion visits only states that matter. A state left out (a
//! *leaf*) gets the value `max(M, p)` (retire now, or pull for ever: both
//! are policies, so this is a lower bound). The true value is at most
//! `E[max(M, theta)]`, `theta ~ Beta(a, b)` (knowing `theta` cannot hurt), so
//! a leaf's error is at most `E[(theta - p)^+]` on the far side of `M`, which
//! is bounded two ways, with `n = a + b`:
//!
//! - `sd(theta) / 2 <= 1 / (4 sqrt(n + 1))` for any leaf;
//! - `s^2 / delta * exp(-delta^2 / (2 s^2))`, `s^2 = 1 / (4 (n + 1))`, for a
//!   leaf with `|p - M| >= delta`: the Beta distribution is sub-Gaussian with
//!   variance proxy `1 / (4 (n + 1))` (Marchal and Arbel 2017).
//!
//! Expectations and `max` do not enlarge errors and each level discounts by
//! `lambda`, so the error of `D` at the root is at most the largest
//! `lambda^l * (leaf error)` over the leaves at levels `l`. With the budget
//! `eps = (1 - lambda) tolerance / 2`:
//!
//! - every state `d` levels below the root is a leaf, `d` the smallest depth
//!   with `lambda^d / (4 sqrt(n + d + 1)) <= eps`, i.e. an index error of at
//!   most `lambda^d / (4 (1 - lambda) sqrt(n + d + 1)) <= tolerance / 2`,
//!   a factor `4 sqrt(n + d + 1)` tighter than the plain
//!   `lambda^d / (1 - lambda)`; for `lambda = 1 - 1/45` and a tolerance of
//!   `1e-6`, `d` is about 610;
//! - above that depth, a state is a leaf when `|p - M| >= delta_l`, the
//!   band half-width that makes the second bound at most `eps / lambda^l`.
//!   The band holds about `5 sqrt(n)` states of a level rather than all
//!   `l + 1`, narrowing further at deep levels where `lambda^l` is small:
//!   about 36,000 states per backward induction at depth 610 instead of
//!   187,000.
//!
//! Newton stops within the other `eps`: the leaf values are lower bounds, so
//! each `D(M_k)` computed is at most the exact `D(M_k)` and at most `eps`
//! below it; an iterate with `0 <= D(M_k) <= eps` has `0 <= D(M_k) <= 2 eps`
//! exactly and is within `2 eps / (1 - lambda) = tolerance` below the index.
//! The computed index is never above the exact one and at most `tolerance`
//! below it.
//!
//! # Tables
//!
//! A [`GittinsTable`] holds the index of every state reachable within a
//! horizon of `N` pulls from the prior, `(alpha0 + s, beta0 + f)`,
//! `s + f <= N`, in a triangular array (lookup O(1)). States are computed a
//! level at a time from the deepest; states of one level share their
//! truncation plan, and each starts Newton at the mean index of its two
//! children, `p nu(a+1, b) + (1-p) nu(a, b+1)`, just below its own index, so
//! about 3 backward inductions per state suffice. A [`GittinsCache`] computes
//! a table once per (discount, priors, tolerance) and shares it (`Arc`)
//! across threads.
//!
//! # Parallelism
//!
//! The states of a level depend only on the level below, so they may be
//! calibrated in parallel. That parallelism comes from the crate's `parallel`
//! Cargo feature (rayon), off by default and enabled by the front ends
//! (`hilbo`, `hilbo-lab`, `hilbo-sim`, `hilbo-py`); without it this crate
//! starts no threads and a level is calibrated sequentially. Either way each
//! state is calibrated on its own and the results are collected in order, so
//! the tables are bit-identical with and without the feature.
//!
//! # References
//!
//! - J. C. Gittins and D. M. Jones (1979), "A dynamic allocation index for the
//!   discounted multiarmed bandit problem", *Biometrika* 66(3), 561-565
//!   (Table 1: the Bernoulli indices used in the tests).
//! - J. C. Gittins (1989), *Multi-armed Bandit Allocation Indices*, Wiley,
//!   chapter 7 (calibration, monotonicity of the Bernoulli index).
//! - J. Chakravorty and A. Mahajan (2014), "Multi-armed bandits, Gittins
//!   index, and its calculation", in *Methods and Applications of Statistics
//!   in Clinical Trials*, vol. 2, Wiley, 416-435.
//! - O. Marchal and J. Arbel (2017), "On the sub-Gaussianity of the Beta and
//!   Dirichlet distributions", *Electronic Communications in Probability*
//!   22, paper 54 (the variance proxy `1 / (4 (a + b + 1))`).
//! - C. Liu (2018), thesis, sections 3.1 and 3.3, eqs 3.2, 3.7-3.9.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock, PoisonError};

use serde::{Deserialize, Serialize};

/// Default tolerance on the index: `1e-6`.
pub const DEFAULT_TOLERANCE: f64 = 1e-6;
/// Smallest tolerance accepted (rounding in the recursion is around `1e-14`).
pub const MIN_TOLERANCE: f64 = 1e-10;
/// Largest tolerance accepted.
pub const MAX_TOLERANCE: f64 = 1e-2;
/// Largest truncation depth the calibration will use (about `4 * 10^8` state
/// updates per Newton step); a discount so close to 1 that the tolerance needs
/// more is rejected.
pub const MAX_DEPTH: usize = 20_000;
/// Largest number of state updates a table may need (about a minute of work).
pub const MAX_TABLE_WORK: f64 = 2e11;

const MAX_NEWTON_STEPS: usize = 200;

/// Why a Gittins index or table could not be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GittinsError {
    /// The discount is not in `(0, 1)`.
    #[error("discount must be in (0, 1), got {0}")]
    Discount(f64),
    /// A Beta parameter is not finite and positive.
    #[error("{name} must be finite and > 0, got {value}")]
    Prior {
        /// `alpha` or `beta`.
        name: &'static str,
        /// The value given.
        value: f64,
    },
    /// The tolerance is outside the accepted range.
    #[error("tolerance must be in [{MIN_TOLERANCE:e}, {MAX_TOLERANCE:e}], got {0}")]
    Tolerance(f64),
    /// The horizon of a table is zero.
    #[error("horizon must be at least 1 step, got 0")]
    Horizon,
    /// The discount is so close to 1 that the tolerance needs too deep a recursion.
    #[error(
        "discount {discount} with tolerance {tolerance:e} needs a truncation depth of about {depth}, more than the limit {MAX_DEPTH}; use a smaller discount or a larger tolerance"
    )]
    TooDeep {
        /// The discount.
        discount: f64,
        /// The tolerance.
        tolerance: f64,
        /// The depth that would be needed.
        depth: usize,
    },
    /// A table would take too long to compute.
    #[error(
        "a table with horizon {horizon} at discount {discount} needs about {work:.1e} state updates, more than the limit {MAX_TABLE_WORK:.0e}; use a smaller horizon or discount"
    )]
    TableTooLarge {
        /// The horizon asked for.
        horizon: usize,
        /// The discount.
        discount: f64,
        /// Estimated state updates.
        work: f64,
    },
    /// Newton's method did not converge (a numerical failure; should not happen).
    #[error("calibration of state ({alpha}, {beta}) did not converge (last residual {residual:e})")]
    NoConvergence {
        /// First Beta parameter of the state.
        alpha: f64,
        /// Second Beta parameter of the state.
        beta: f64,
        /// Residual `D(M)` at the last iterate.
        residual: f64,
    },
    /// A state outside a table was looked up.
    #[error(
        "state with {successes} successes and {failures} failures is outside the table (horizon {horizon})"
    )]
    OutsideTable {
        /// Successes asked for.
        successes: usize,
        /// Failures asked for.
        failures: usize,
        /// The table's horizon.
        horizon: usize,
    },
}

fn default_prior() -> f64 {
    1.0
}

fn default_tolerance() -> f64 {
    DEFAULT_TOLERANCE
}

/// Unchecked settings of a Gittins index computation (as read from TOML or
/// the command line). [`GittinsParams::check`] turns them into a
/// [`GittinsSpec`], which only holds valid values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GittinsParams {
    /// Discount `lambda`, in `(0, 1)`.
    pub discount: f64,
    /// First Beta parameter of the prior (pseudo-successes), `> 0`. Default 1.
    #[serde(default = "default_prior")]
    pub alpha: f64,
    /// Second Beta parameter of the prior (pseudo-failures), `> 0`. Default 1.
    #[serde(default = "default_prior")]
    pub beta: f64,
    /// Largest error allowed on an index, in
    /// `[MIN_TOLERANCE, MAX_TOLERANCE]`. Default `1e-6`.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
}

impl GittinsParams {
    /// Settings with the uniform prior `Beta(1, 1)` and the default tolerance.
    pub fn new(discount: f64) -> Self {
        Self {
            discount,
            alpha: 1.0,
            beta: 1.0,
            tolerance: DEFAULT_TOLERANCE,
        }
    }

    /// The same settings with prior `Beta(alpha, beta)`.
    pub fn with_prior(self, alpha: f64, beta: f64) -> Self {
        Self {
            alpha,
            beta,
            ..self
        }
    }

    /// The same settings with another tolerance.
    pub fn with_tolerance(self, tolerance: f64) -> Self {
        Self { tolerance, ..self }
    }

    /// Validate.
    ///
    /// # Errors
    /// [`GittinsError::Discount`], [`GittinsError::Prior`] or
    /// [`GittinsError::Tolerance`] naming the bad value, and
    /// [`GittinsError::TooDeep`] when the discount is so close to 1 that the
    /// tolerance would need a recursion deeper than [`MAX_DEPTH`].
    pub fn check(&self) -> Result<GittinsSpec, GittinsError> {
        let Self {
            discount,
            alpha,
            beta,
            tolerance,
        } = *self;
        if !(discount > 0.0 && discount < 1.0) {
            return Err(GittinsError::Discount(discount));
        }
        for (name, value) in [("alpha", alpha), ("beta", beta)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(GittinsError::Prior { name, value });
            }
        }
        if !(MIN_TOLERANCE..=MAX_TOLERANCE).contains(&tolerance) {
            return Err(GittinsError::Tolerance(tolerance));
        }
        let spec = GittinsSpec {
            discount,
            alpha,
            beta,
            tolerance,
        };
        // The prior is the shallowest state, so it needs the deepest recursion.
        spec.depth_for(alpha + beta)?;
        Ok(spec)
    }
}

/// Checked settings of a Gittins index computation: discount in `(0, 1)`,
/// finite positive prior, tolerance in range. Built by [`GittinsParams::check`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GittinsSpec {
    discount: f64,
    alpha: f64,
    beta: f64,
    tolerance: f64,
}

impl GittinsSpec {
    /// The discount `lambda`.
    pub fn discount(&self) -> f64 {
        self.discount
    }

    /// First Beta parameter of the prior.
    pub fn alpha(&self) -> f64 {
        self.alpha
    }

    /// Second Beta parameter of the prior.
    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// Largest error allowed on an index.
    pub fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// The bound on the index error caused by cutting the recursion `depth`
    /// levels below a state with `a + b = n`:
    /// `lambda^depth / (4 (1 - lambda) sqrt(n + depth + 1))`.
    pub fn truncation_bound(&self, n: f64, depth: usize) -> f64 {
        let d = depth as f64;
        self.discount.powf(d) / (4.0 * (1.0 - self.discount) * (n + d + 1.0).sqrt())
    }

    /// The truncation depth used for a state with `a + b = n`: the smallest
    /// depth (at least 1) whose [`truncation_bound`](Self::truncation_bound)
    /// is at most half the tolerance.
    ///
    /// # Errors
    /// [`GittinsError::TooDeep`] when that depth exceeds [`MAX_DEPTH`].
    pub fn depth_for(&self, n: f64) -> Result<usize, GittinsError> {
        let target = 0.5 * self.tolerance;
        // log of the bound is decreasing in depth: bisect on [1, MAX_DEPTH].
        if self.truncation_bound(n, MAX_DEPTH) > target {
            let ln_l = self.discount.ln();
            let guess = ((target * 4.0 * (1.0 - self.discount)).ln() / ln_l).ceil();
            return Err(GittinsError::TooDeep {
                discount: self.discount,
                tolerance: self.tolerance,
                depth: if guess.is_finite() && guess > MAX_DEPTH as f64 {
                    guess as usize
                } else {
                    MAX_DEPTH + 1
                },
            });
        }
        let (mut lo, mut hi) = (1usize, MAX_DEPTH);
        if self.truncation_bound(n, lo) <= target {
            return Ok(lo);
        }
        while hi - lo > 1 {
            let mid = lo + (hi - lo) / 2;
            if self.truncation_bound(n, mid) <= target {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Ok(hi)
    }

    /// The Gittins index of the state `(alpha + successes, beta + failures)`,
    /// a reward rate in `[0, 1]`, never above the exact index and at most
    /// the tolerance below it.
    ///
    /// ```
    /// # use hilbo_core::stopping::GittinsParams;
    /// let spec = GittinsParams::new(0.9).check()?;
    /// let nu = spec.index(0, 0)?; // Beta(1, 1)
    /// assert!((nu - 0.7029).abs() < 1e-4);
    /// # Ok::<(), hilbo_core::stopping::GittinsError>(())
    /// ```
    ///
    /// # Errors
    /// [`GittinsError::TooDeep`] (only for states shallower than the prior,
    /// which cannot happen) or [`GittinsError::NoConvergence`].
    pub fn index(&self, successes: usize, failures: usize) -> Result<f64, GittinsError> {
        let a = self.alpha + successes as f64;
        let b = self.beta + failures as f64;
        let plan = Plan::new(self, a + b)?;
        let mut scratch = Scratch::new(plan.depth);
        calibrate(a, b, self, &plan, a / (a + b), &mut scratch).map(|c| c.index)
    }

    /// The table of indices of every state within `horizon` steps of the
    /// prior.
    ///
    /// # Errors
    /// [`GittinsError::Horizon`] for a zero horizon,
    /// [`GittinsError::TableTooLarge`] when the table would take too long,
    /// [`GittinsError::NoConvergence`] on a numerical failure.
    pub fn table(&self, horizon: usize) -> Result<GittinsTable, GittinsError> {
        GittinsTable::compute(*self, horizon)
    }

    fn key(&self) -> [u64; 4] {
        [
            self.discount.to_bits(),
            self.alpha.to_bits(),
            self.beta.to_bits(),
            self.tolerance.to_bits(),
        ]
    }
}

/// Result of one calibration.
#[derive(Debug, Clone, Copy)]
struct Calibration {
    index: f64,
    newton_steps: usize,
}

/// Where the recursion below a state with `a + b = n0` is cut: the depth and,
/// for each level `l < depth`, the half-width `delta_l` of the band of success
/// probabilities `|p - M| < delta_l` that is recursed into (see
/// [`Plan::new`]). It depends only on `n0`, so the states of one level of a
/// table share it.
#[derive(Debug, Clone)]
struct Plan {
    depth: usize,
    delta: Vec<f64>,
}

impl Plan {
    /// A leaf of the recursion gets the value `max(M, p)`; its error is at
    /// most `E[max(M, theta)] - max(M, p) <= E[(theta - p)^+]` on the far side
    /// of `M`. Two bounds on it, with `theta ~ Beta(a', b')`, `n = a' + b'`:
    ///
    /// - `sd(theta) / 2 <= 1 / (4 sqrt(n + 1))` (any leaf);
    /// - `s^2 / delta exp(-delta^2 / (2 s^2))` when `|p - M| >= delta`, with
    ///   `s^2 = 1 / (4 (n + 1))`: `Beta(a', b')` is sub-Gaussian with variance
    ///   proxy `1 / (4 (n + 1))` (Marchal and Arbel 2017), so
    ///   `E[(theta - M)^+] <= int_delta^inf exp(-t^2 / (2 s^2)) dt`.
    ///
    /// The error of `D(M)` at the root is at most the largest
    /// `lambda^l * (leaf error)` over the leaves (expectation and `max` do not
    /// enlarge errors, each level discounts by `lambda`). A level `l` is all
    /// leaves once the first bound times `lambda^l` is below `eps`; before
    /// that, states with `|p - M| >= delta_l` are leaves, `delta_l = u s` with
    /// `u = max(1, sqrt(2 ln(s / eps_l)))`, `eps_l = eps / lambda^l`, which
    /// makes the second bound at most `eps_l`.
    fn new(spec: &GittinsSpec, n0: f64) -> Result<Self, GittinsError> {
        let depth = spec.depth_for(n0)?;
        let lambda = spec.discount;
        let eps = 0.5 * spec.tolerance * (1.0 - lambda);
        let delta = (0..depth)
            .map(|l| {
                let n = n0 + l as f64;
                let s = 0.5 / (n + 1.0).sqrt();
                let eps_l = eps / lambda.powi(l as i32);
                let u = (2.0 * (s / eps_l).ln()).sqrt().max(1.0);
                u * s
            })
            .collect();
        Ok(Self { depth, delta })
    }

    /// An upper bound on the states one backward induction visits.
    fn cells(&self, n0: f64) -> f64 {
        self.delta
            .iter()
            .enumerate()
            .map(|(l, d)| (l as f64 + 1.0).min(2.0 * d * (n0 + l as f64) + 2.0))
            .sum()
    }
}

/// Work buffers of one calibration: values `W` and derivatives `dW/dM` of
/// two adjacent levels, indexed by the number of successes below the root.
struct Scratch {
    w: Vec<f64>,
    dw: Vec<f64>,
    w_next: Vec<f64>,
    dw_next: Vec<f64>,
    ks: Vec<f64>,
}

impl Scratch {
    fn new(depth: usize) -> Self {
        Self {
            w: vec![0.0; depth + 2],
            dw: vec![0.0; depth + 2],
            w_next: vec![0.0; depth + 2],
            dw_next: vec![0.0; depth + 2],
            ks: (0..depth + 2).map(|k| k as f64).collect(),
        }
    }

    fn ensure(&mut self, depth: usize) {
        if self.ks.len() < depth + 2 {
            *self = Self::new(depth);
        }
    }
}

/// Leaf values `max(M, p)` and their derivatives for the states `range` of
/// a level whose states have `p = (a + k) * inv_n`.
fn fill_leaves(
    w: &mut [f64],
    dw: &mut [f64],
    ks: &[f64],
    range: std::ops::Range<usize>,
    a: f64,
    inv_n: f64,
    m: f64,
) {
    let (w, dw, ks) = (&mut w[range.clone()], &mut dw[range.clone()], &ks[range]);
    for ((w, dw), &k) in w.iter_mut().zip(dw.iter_mut()).zip(ks) {
        let p = (a + k) * inv_n;
        let retire = m >= p;
        *w = if retire { m } else { p };
        *dw = if retire { 1.0 } else { 0.0 };
    }
}

/// `D(M)` and `D'(M)` for the state `(a, b)`, `a + b = n0`, by backward
/// induction over the band of states given by `plan` (see the module docs
/// and [`Plan::new`]). The result is within `eps = tolerance (1 - lambda) /
/// 2` below the exact `D(M)`.
fn residual(a: f64, n0: f64, lambda: f64, plan: &Plan, m: f64, s: &mut Scratch) -> (f64, f64) {
    let rate = 1.0 - lambda;
    // Child level values are valid (computed) on `valid`; elsewhere they are
    // leaves, filled on demand.
    let mut valid = 0..0;
    for level in (1..plan.depth).rev() {
        let n = n0 + level as f64;
        let delta = plan.delta[level];
        let lo = ((m - delta) * n - a).ceil().max(0.0);
        let hi = ((m + delta) * n - a).floor().min(level as f64);
        if matches!(
            lo.partial_cmp(&hi),
            None | Some(std::cmp::Ordering::Greater)
        ) {
            valid = 0..0;
            continue;
        }
        let (lo, hi) = (lo as usize, hi as usize);
        // Children needed: lo ..= hi + 1 at level + 1.
        let inv_child = 1.0 / (n + 1.0);
        let need = lo..hi + 2;
        if valid.is_empty() {
            fill_leaves(&mut s.w, &mut s.dw, &s.ks, need.clone(), a, inv_child, m);
        } else {
            if need.start < valid.start {
                let r = need.start..valid.start.min(need.end);
                fill_leaves(&mut s.w, &mut s.dw, &s.ks, r, a, inv_child, m);
            }
            if need.end > valid.end {
                let r = valid.end.max(need.start)..need.end;
                fill_leaves(&mut s.w, &mut s.dw, &s.ks, r, a, inv_child, m);
            }
        }
        let inv_n = 1.0 / n;
        let len = hi - lo + 1;
        let w0 = &s.w[lo..lo + len];
        let w1 = &s.w[lo + 1..lo + 1 + len];
        let d0 = &s.dw[lo..lo + len];
        let d1 = &s.dw[lo + 1..lo + 1 + len];
        let ks = &s.ks[lo..lo + len];
        let wn = &mut s.w_next[lo..lo + len];
        let dwn = &mut s.dw_next[lo..lo + len];
        for i in 0..len {
            let p = (a + ks[i]) * inv_n;
            let q = 1.0 - p;
            let c = rate * p + lambda * (p * w1[i] + q * w0[i]);
            let dc = lambda * (p * d1[i] + q * d0[i]);
            let cont = c > m;
            wn[i] = if cont { c } else { m };
            dwn[i] = if cont { dc } else { 1.0 };
        }
        std::mem::swap(&mut s.w, &mut s.w_next);
        std::mem::swap(&mut s.dw, &mut s.dw_next);
        valid = lo..hi + 1;
    }
    // The root's children, at level 1.
    let inv_child = 1.0 / (n0 + 1.0);
    for k in 0..2 {
        if !valid.contains(&k) {
            fill_leaves(&mut s.w, &mut s.dw, &s.ks, k..k + 1, a, inv_child, m);
        }
    }
    let p = a / n0;
    let q = 1.0 - p;
    let c = rate * p + lambda * (p * s.w[1] + q * s.w[0]);
    let dc = lambda * (p * s.dw[1] + q * s.dw[0]);
    (c - m, dc - 1.0)
}

/// Newton's method on `D(M) = 0` from `start` (see the module docs).
///
/// Each `D(M_k)` is computed exactly for a recursion whose leaves (chosen at
/// `M_k`) take lower-bound values, so it is a convex piecewise linear
/// function `L_k <= D`, within `eps` of `D` at `M_k`. An iterate with
/// `0 <= L_k(M_k) <= eps` therefore has `0 <= D(M_k) <= 2 eps`, and since
/// `|D'| >= 1 - lambda`, `M_k` is at most `2 eps / (1 - lambda) = tolerance`
/// below the index and not above it.
fn calibrate(
    a: f64,
    b: f64,
    spec: &GittinsSpec,
    plan: &Plan,
    start: f64,
    scratch: &mut Scratch,
) -> Result<Calibration, GittinsError> {
    scratch.ensure(plan.depth);
    let lambda = spec.discount;
    let n0 = a + b;
    let accept = 0.5 * spec.tolerance * (1.0 - lambda);
    let mut m = start;
    let mut last = f64::NAN;
    for step in 1..=MAX_NEWTON_STEPS {
        let (d, slope) = residual(a, n0, lambda, plan, m, scratch);
        last = d;
        if (0.0..=accept).contains(&d) {
            return Ok(Calibration {
                index: m,
                newton_steps: step,
            });
        }
        // slope <= -(1 - lambda) < 0 by construction.
        let next = m - d / slope;
        if !next.is_finite() {
            break;
        }
        if (next - m).abs() <= 4.0 * f64::EPSILON {
            // Converged to rounding: the remaining step is below the accuracy
            // of D itself.
            return Ok(Calibration {
                index: next.min(m),
                newton_steps: step,
            });
        }
        m = next;
    }
    Err(GittinsError::NoConvergence {
        alpha: a,
        beta: b,
        residual: last,
    })
}

/// The Gittins indices of all states within a horizon of the prior.
///
/// State `(successes, failures)` means `Beta(alpha + successes, beta +
/// failures)`; the table holds every state with `successes + failures <=
/// horizon`. Lookup is O(1).
#[derive(Debug, Clone, PartialEq)]
pub struct GittinsTable {
    spec: GittinsSpec,
    horizon: usize,
    values: Vec<f64>,
    max_depth: usize,
    newton_steps: usize,
}

/// One entry of a [`GittinsTable`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TableEntry {
    /// Successes since the prior.
    pub successes: usize,
    /// Failures since the prior.
    pub failures: usize,
    /// First Beta parameter of the state (`alpha0 + successes`).
    pub alpha: f64,
    /// Second Beta parameter of the state (`beta0 + failures`).
    pub beta: f64,
    /// The Gittins index.
    pub index: f64,
}

fn offset(level: usize) -> usize {
    level * (level + 1) / 2
}

/// Calibrates the states of one level of a table: `level` the level,
/// `below` the indices of the level below (`None` at the horizon).
type RowFn =
    fn(&GittinsSpec, &Plan, usize, Option<&[f64]>) -> Result<Vec<Calibration>, GittinsError>;

/// Calibrates state `successes` of level `level` (see [`RowFn`]).
fn calibrate_state(
    spec: &GittinsSpec,
    plan: &Plan,
    level: usize,
    below: Option<&[f64]>,
    successes: usize,
    scratch: &mut Scratch,
) -> Result<Calibration, GittinsError> {
    let a = spec.alpha + successes as f64;
    let b = spec.beta + (level - successes) as f64;
    let p = a / (a + b);
    // Start at the children's mean index: the children's success
    // probabilities average to p and their exploration bonus is smaller, so
    // this is just below the index (Newton recovers from either side).
    let start = below.map_or(p, |row| p * row[successes + 1] + (1.0 - p) * row[successes]);
    calibrate(a, b, spec, plan, start, scratch)
}

/// [`RowFn`], one state after another on the calling thread. Each state is
/// calibrated independently (the scratch buffers carry no state between
/// calibrations) and the results are in order of successes.
#[cfg(any(test, not(feature = "parallel")))]
fn calibrate_row_sequential(
    spec: &GittinsSpec,
    plan: &Plan,
    level: usize,
    below: Option<&[f64]>,
) -> Result<Vec<Calibration>, GittinsError> {
    let mut scratch = Scratch::new(plan.depth);
    (0..=level)
        .map(|successes| calibrate_state(spec, plan, level, below, successes, &mut scratch))
        .collect()
}

/// [`RowFn`], the states spread over rayon's threads; element for element
/// the same as [`calibrate_row_sequential`] (independent calibrations,
/// collected in order).
#[cfg(feature = "parallel")]
fn calibrate_row(
    spec: &GittinsSpec,
    plan: &Plan,
    level: usize,
    below: Option<&[f64]>,
) -> Result<Vec<Calibration>, GittinsError> {
    use rayon::prelude::*;
    (0..=level)
        .into_par_iter()
        .map_init(
            || Scratch::new(plan.depth),
            |scratch, successes| calibrate_state(spec, plan, level, below, successes, scratch),
        )
        .collect()
}

/// [`RowFn`]: sequential, the `parallel` feature being off.
#[cfg(not(feature = "parallel"))]
fn calibrate_row(
    spec: &GittinsSpec,
    plan: &Plan,
    level: usize,
    below: Option<&[f64]>,
) -> Result<Vec<Calibration>, GittinsError> {
    calibrate_row_sequential(spec, plan, level, below)
}

impl GittinsTable {
    fn compute(spec: GittinsSpec, horizon: usize) -> Result<Self, GittinsError> {
        Self::compute_with(spec, horizon, calibrate_row)
    }

    /// [`Self::compute`] with the levels calibrated by `calibrate_row`.
    fn compute_with(
        spec: GittinsSpec,
        horizon: usize,
        calibrate_row: RowFn,
    ) -> Result<Self, GittinsError> {
        if horizon == 0 {
            return Err(GittinsError::Horizon);
        }
        let n0 = spec.alpha + spec.beta;
        let mut plans = Vec::with_capacity(horizon + 1);
        let mut work = 0.0;
        for level in 0..=horizon {
            let plan = Plan::new(&spec, n0 + level as f64)?;
            // About 5 Newton steps over the band for each of level + 1 states.
            work += 5.0 * plan.cells(n0 + level as f64) * (level as f64 + 1.0);
            plans.push(plan);
        }
        if work > MAX_TABLE_WORK {
            return Err(GittinsError::TableTooLarge {
                horizon,
                discount: spec.discount,
                work,
            });
        }
        let mut values = vec![0.0; offset(horizon + 1)];
        let mut newton_steps = 0;
        for level in (0..=horizon).rev() {
            let plan = &plans[level];
            let below: Option<&[f64]> =
                (level < horizon).then(|| &values[offset(level + 1)..offset(level + 2)]);
            let results = calibrate_row(&spec, plan, level, below)?;
            for (slot, c) in values[offset(level)..offset(level + 1)]
                .iter_mut()
                .zip(&results)
            {
                *slot = c.index;
                newton_steps += c.newton_steps;
            }
        }
        Ok(Self {
            spec,
            horizon,
            values,
            max_depth: plans[0].depth,
            newton_steps,
        })
    }

    /// The settings the table was computed with.
    pub fn spec(&self) -> &GittinsSpec {
        &self.spec
    }

    /// The horizon: the table holds all states with `successes + failures <=
    /// horizon`.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The deepest truncation used (that of the prior state).
    pub fn max_depth(&self) -> usize {
        self.max_depth
    }

    /// Total Newton steps over all states (a measure of the work done).
    pub fn newton_steps(&self) -> usize {
        self.newton_steps
    }

    /// Number of states in the table.
    pub fn len(&self) -> usize {
        self.values.len()
    }

    /// Whether the table is empty (never: a table has a horizon of at least 1).
    pub fn is_empty(&self) -> bool {
        self.values.is_empty()
    }

    /// The index of `(alpha + successes, beta + failures)`, or `None` outside
    /// the horizon. O(1).
    pub fn get(&self, successes: usize, failures: usize) -> Option<f64> {
        let level = successes.checked_add(failures)?;
        if level > self.horizon {
            return None;
        }
        self.values.get(offset(level) + successes).copied()
    }

    /// Like [`get`](Self::get), with an error naming the state.
    ///
    /// # Errors
    /// [`GittinsError::OutsideTable`] when `successes + failures > horizon`.
    pub fn index(&self, successes: usize, failures: usize) -> Result<f64, GittinsError> {
        self.get(successes, failures)
            .ok_or(GittinsError::OutsideTable {
                successes,
                failures,
                horizon: self.horizon,
            })
    }

    /// All entries, by level (`successes + failures`) and then by successes.
    pub fn entries(&self) -> impl Iterator<Item = TableEntry> + '_ {
        (0..=self.horizon).flat_map(move |level| {
            (0..=level).map(move |successes| {
                let failures = level - successes;
                TableEntry {
                    successes,
                    failures,
                    alpha: self.spec.alpha + successes as f64,
                    beta: self.spec.beta + failures as f64,
                    index: self.values[offset(level) + successes],
                }
            })
        })
    }
}

type Slot = Arc<OnceLock<Result<Arc<GittinsTable>, GittinsError>>>;

/// A thread-safe cache of Gittins tables, one per (discount, prior,
/// tolerance); a request for a longer horizon than the cached table replaces
/// it with a longer one (which holds the shorter one's states too).
///
/// Share it behind an `Arc` between the rules of parallel trials: a table is
/// computed once, even when many threads ask for it at the same time.
///
/// ```
/// # use std::sync::Arc;
/// # use hilbo_core::stopping::{GittinsCache, GittinsParams};
/// let cache = Arc::new(GittinsCache::new());
/// let spec = GittinsParams::new(0.9).check()?;
/// let table = cache.table(&spec, 4)?;
/// let again = cache.table(&spec, 3)?;
/// assert!(Arc::ptr_eq(&table, &again));
/// # Ok::<(), hilbo_core::stopping::GittinsError>(())
/// ```
#[derive(Debug, Default)]
pub struct GittinsCache {
    slots: Mutex<HashMap<[u64; 4], (usize, Slot)>>,
}

impl GittinsCache {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// The table for `spec` covering at least `horizon` steps, computed on
    /// first use.
    ///
    /// # Errors
    /// As [`GittinsSpec::table`].
    pub fn table(
        &self,
        spec: &GittinsSpec,
        horizon: usize,
    ) -> Result<Arc<GittinsTable>, GittinsError> {
        let slot = {
            let mut slots = self.slots.lock().unwrap_or_else(PoisonError::into_inner);
            match slots.get(&spec.key()) {
                Some((h, slot)) if *h >= horizon => Arc::clone(slot),
                _ => {
                    let slot: Slot = Arc::new(OnceLock::new());
                    slots.insert(spec.key(), (horizon, Arc::clone(&slot)));
                    slot
                }
            }
        };
        // Computed outside the map's lock; other threads asking for the same
        // table wait here rather than computing it again.
        slot.get_or_init(|| spec.table(horizon).map(Arc::new))
            .clone()
    }

    /// Number of tables held.
    pub fn len(&self) -> usize {
        self.slots
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .len()
    }

    /// Whether the cache holds no table.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

#[cfg(test)]
mod tests;
