//! Explicit basis functions of the GP mean (Rasmussen and Williams 2006,
//! 2.7): the constant, the population prior mean of [`crate::transfer`],
//! and a bowl.
//!
//! # The bowl
//!
//! With [`MeanFunction::Bowl`] the mean has, besides the constant, the
//! basis function
//!
//! ```text
//! q(u) = sum_k (u_k - 1/2)^2          (u in the unit cube of the space)
//! ```
//!
//! with a weight `c >= 0`: the cost rises, by the same curvature along every
//! parameter, from the centre of the box towards its faces and corners.
//! With a constant mean, the GP's posterior mean reverts to the constant
//! away from the data, and the posterior variance is largest at the faces
//! and corners of the box, so Expected Improvement is drawn to the bounds
//! (the boundary over-exploration of Siivola et al. 2018), and among many
//! noisy evaluations the recommendation then often sits on a bound. A
//! device's box is chosen around the settings expected to help; `c` is
//! estimated from the data, so a person whose best setting is near a face
//! is still found there (the GP on the residual carries it), and `c = 0`
//! is the constant-mean model.
//!
//! # The shifted bowl
//!
//! With [`MeanFunction::ShiftedBowl`] the mean also has one linear column
//! `u_k - 1/2` per parameter, with weights `b_k`:
//!
//! ```text
//! c q(u) + sum_k b_k (u_k - 1/2) = c sum_k (u_k - m_k)^2 + const,   m_k = 1/2 - b_k / (2 c)
//! ```
//!
//! a bowl of the same curvature whose centre `m` the data choose. The tilt
//! is held to `|b_k| <= TILT_BOUND c` ([`TILT_BOUND`] = 0.5), which keeps
//! the centre in the middle half of the box (`m_k` in `[1/4, 3/4]`):
//! without a bound a mean with `c = 0` would be a plane, and Expected
//! Improvement would be drawn to the face it descends to; with the whole
//! box allowed (`|b_k| <= c`) the centre of a few noisy evaluations often
//! lands on a face, with the same effect (`docs/study.md`, "The shifted
//! bowl"). The weights are solved together (all flat), the tilt is then
//! clamped to its bound and the constant and `c` solved again with the
//! tilt fixed; the tilt is last held to the bound of that `c`.
//!
//! # The weights
//!
//! For observations `y` with covariance `C = K + Sigma` and basis columns
//! `B = [1, b_1, .., b_k]`, each `b_j` with a Gaussian prior `N(w0_j,
//! tau_j^2)` (or a flat one) and a box, the posterior mode of the weights
//! under the kernel is the generalised least-squares solution
//!
//! ```text
//! (B^T C^-1 B + diag(0, 1/tau_1^2, ..)) w = B^T C^-1 y + [0, w0_1/tau_1^2, ..]^T
//! ```
//!
//! ([`gls_weights`]); a weight outside its box is fixed at the bound and
//! the others are solved again. The constant is flat and unbounded. A
//! population prior without the bowl keeps its own two-column closed form
//! ([`crate::transfer::weight_posterior`], the same solution), whose
//! arithmetic the journals of earlier sessions with a prior were decided
//! with, so they replay bit for bit.
//!
//! # References
//! - C. E. Rasmussen and C. K. I. Williams (2006), *Gaussian Processes for
//!   Machine Learning*, 2.7.
//! - E. Siivola, A. Vehtari, J. Vanhatalo, J. González and M. R. Andersen
//!   (2018), Correcting boundary over-exploration deficiencies in Bayesian
//!   optimization with virtual derivative sign observations, IEEE MLSP.

use serde::{Deserialize, Serialize};

use crate::gp::{Gp, GpError};

/// The mean function of the optimiser's GP besides a population prior.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MeanFunction {
    /// A constant (the thesis's model).
    #[default]
    Constant,
    /// A constant and the bowl `c q(u)`, `c >= 0` (module docs).
    Bowl,
    /// A constant, the bowl and a tilt `sum_k b_k (u_k - 1/2)` with
    /// `|b_k| <= TILT_BOUND c`: a bowl whose centre the data choose in the
    /// middle half of the box (module docs).
    ShiftedBowl,
}

impl MeanFunction {
    /// Whether the mean has the bowl (with or without the tilt).
    pub fn has_bowl(self) -> bool {
        matches!(self, MeanFunction::Bowl | MeanFunction::ShiftedBowl)
    }
}

/// The bowl `q(u) = sum_k (u_k - 1/2)^2` at a unit-cube point.
pub fn bowl(u: &[f64]) -> f64 {
    u.iter().map(|v| (v - 0.5) * (v - 0.5)).sum()
}

/// `q(u)` and `dq/du` added to `grad` times `c`.
pub fn bowl_with_grad(u: &[f64], c: f64, grad: &mut [f64]) -> f64 {
    for (g, v) in grad.iter_mut().zip(u) {
        *g += c * 2.0 * (v - 0.5);
    }
    bowl(u)
}

/// The bound on the shifted bowl's tilt, `|b_k| <= TILT_BOUND c`: the
/// centre stays within `1/2 +- TILT_BOUND / 2` of the box's centre.
pub const TILT_BOUND: f64 = 0.5;

/// The tilt `sum_k b_k (u_k - 1/2)` at a unit-cube point (0 for an empty
/// `b`).
pub fn tilt(u: &[f64], b: &[f64]) -> f64 {
    u.iter().zip(b).map(|(v, b)| b * (v - 0.5)).sum()
}

/// The tilt at `u`, its gradient `b` added to `grad`.
pub fn tilt_with_grad(u: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
    for (g, b) in grad.iter_mut().zip(b) {
        *g += b;
    }
    tilt(u, b)
}

/// The centre of the shifted bowl `c q(u) + tilt(u, b)` in the unit cube:
/// `1/2 - b_k / (2 c)` (the box's centre for `c = 0`).
pub fn bowl_centre(c: f64, b: &[f64]) -> Vec<f64> {
    b.iter()
        .map(|b| if c > 0.0 { 0.5 - b / (2.0 * c) } else { 0.5 })
        .collect()
}

/// One non-constant basis column for [`gls_weights`].
#[derive(Debug, Clone, Copy)]
pub struct BasisColumn<'a> {
    /// The basis function at every training point.
    pub values: &'a [f64],
    /// Its weight's Gaussian prior `(mean, sd)`, or `None` for a flat one.
    pub prior: Option<(f64, f64)>,
    /// The weight's box.
    pub lower: f64,
    /// The weight's box.
    pub upper: f64,
    /// The weight used when the system is singular.
    pub fallback: f64,
}

/// The posterior mode `(m, w)` of the constant and the weights of
/// `columns` for observations `y` under the covariance of `gp` (its data's
/// inputs and noise and its kernel; its observations and mean are not
/// used); see the module docs.
///
/// # Errors
/// [`GpError::DimensionMismatch`] when `y` or a column does not have one
/// entry per training point of `gp`, or a solve error.
pub fn gls_weights(
    gp: &Gp,
    y: &[f64],
    columns: &[BasisColumn<'_>],
) -> Result<(f64, Vec<f64>), GpError> {
    let n = gp.len();
    if y.len() != n {
        return Err(GpError::DimensionMismatch {
            what: "observations",
            expected: n,
            got: y.len(),
        });
    }
    for c in columns {
        if c.values.len() != n {
            return Err(GpError::DimensionMismatch {
                what: "basis values",
                expected: n,
                got: c.values.len(),
            });
        }
    }
    let k = columns.len() + 1;
    // Columns of B: the constant, then each basis function.
    let mut cols: Vec<Vec<f64>> = Vec::with_capacity(k);
    cols.push(vec![1.0; n]);
    cols.extend(columns.iter().map(|c| c.values.to_vec()));
    let mut solved = cols.clone();
    for s in &mut solved {
        gp.solve_in_place(s)?;
    }
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut a = vec![vec![0.0; k]; k];
    let mut b = vec![0.0; k];
    for i in 0..k {
        for j in 0..k {
            a[i][j] = dot(&solved[i], &cols[j]);
        }
        b[i] = dot(&solved[i], y);
    }
    for (j, c) in columns.iter().enumerate() {
        if let Some((mean, sd)) = c.prior {
            let prec = 1.0 / (sd * sd);
            a[j + 1][j + 1] += prec;
            b[j + 1] += mean * prec;
        }
    }
    // Fix weights at their bounds one at a time until the free ones are
    // inside theirs.
    let mut fixed: Vec<Option<f64>> = vec![None; k];
    loop {
        let free: Vec<usize> = (0..k).filter(|&i| fixed[i].is_none()).collect();
        let mut sub_a: Vec<Vec<f64>> = free
            .iter()
            .map(|&i| free.iter().map(|&j| a[i][j]).collect())
            .collect();
        let mut sub_b: Vec<f64> = free
            .iter()
            .map(|&i| {
                b[i] - (0..k)
                    .filter_map(|j| fixed[j].map(|w| a[i][j] * w))
                    .sum::<f64>()
            })
            .collect();
        let w_free = solve_small(&mut sub_a, &mut sub_b);
        let mut w = vec![0.0; k];
        for (slot, &i) in free.iter().enumerate() {
            w[i] = match &w_free {
                Some(v) if v[slot].is_finite() => v[slot],
                _ if i == 0 => 0.0,
                _ => columns[i - 1].fallback,
            };
        }
        for (i, f) in fixed.iter().enumerate() {
            if let Some(v) = f {
                w[i] = *v;
            }
        }
        let worst = (1..k)
            .filter(|&i| fixed[i].is_none())
            .filter_map(|i| {
                let c = &columns[i - 1];
                let excess = (c.lower - w[i]).max(w[i] - c.upper);
                (excess > 0.0).then_some((i, excess))
            })
            .max_by(|x, y| x.1.total_cmp(&y.1));
        match worst {
            Some((i, _)) => {
                let c = &columns[i - 1];
                fixed[i] = Some(w[i].clamp(c.lower, c.upper));
            }
            None => {
                if w_free.is_none() && free.contains(&0) {
                    // A singular system: the constant by the weighted mean
                    // of what the weights leave.
                    let r: Vec<f64> = (0..n)
                        .map(|t| y[t] - (1..k).map(|i| w[i] * cols[i][t]).sum::<f64>())
                        .collect();
                    let a11 = a[0][0];
                    if a11 > 0.0 {
                        w[0] = dot(&solved[0], &r) / a11;
                    }
                }
                let m = w[0];
                return Ok((m, w[1..].to_vec()));
            }
        }
    }
}

/// Solve `a x = b` by Gaussian elimination with partial pivoting (`a` of a
/// few rows); `None` when singular.
fn solve_small(a: &mut [Vec<f64>], b: &mut [f64]) -> Option<Vec<f64>> {
    let k = b.len();
    let scale = a
        .iter()
        .flat_map(|r| r.iter())
        .fold(0.0f64, |s, v| s.max(v.abs()));
    if k == 0 {
        return Some(Vec::new());
    }
    if !(scale > 0.0 && scale.is_finite()) {
        return None;
    }
    for col in 0..k {
        let pivot = (col..k).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[pivot][col].abs() <= 1e-12 * scale {
            return None;
        }
        a.swap(col, pivot);
        b.swap(col, pivot);
        for row in col + 1..k {
            let f = a[row][col] / a[col][col];
            let (above, below) = a.split_at_mut(row);
            for (x, p) in below[0][col..].iter_mut().zip(&above[col][col..]) {
                *x -= f * p;
            }
            b[row] -= f * b[col];
        }
    }
    let mut x = vec![0.0; k];
    for row in (0..k).rev() {
        let s: f64 = (row + 1..k).map(|j| a[row][j] * x[j]).sum();
        x[row] = (b[row] - s) / a[row][row];
    }
    Some(x)
}

#[cfg(test)]
mod tests;
