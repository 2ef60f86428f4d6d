//! The safety guard: the last check before a setting reaches the device,
//! and the feasible set every proposal is drawn from.
//!
//! A [`SafetyGuard`] is built once from the configured parameter space and
//! the maximum peak force, and turns a [`DeviceCommand`] into a
//! [`SafeSetting`], or refuses it. A setting passes only if
//!
//! 1. every value is finite;
//! 2. every value lies inside its configured bounds;
//! 3. the peak force is at most the configured maximum `F_max`;
//! 4. `onset + g <= peak` and `peak + g <= offset` with the timing gap
//!    `g =` [`MIN_TIMING_GAP`] (1 % of the gait cycle);
//! 5. it is a valid force profile (Table 4.1, see [`super::profile`]).
//!
//! The refusal names the parameter and the bound; the caller raises the
//! alarm and commands zero assistance.
//!
//! # The feasible set
//!
//! The settings the guard accepts form the polytope
//!
//! ```text
//! F = { x in B' : x_onset + g <= x_peak,  x_peak + g <= x_offset }
//! B' = the configured box with the peak-force upper bound replaced by min(upper, F_max)
//! ```
//!
//! The guard must never be the thing that discovers an infeasible setting,
//! so everything that proposes settings works inside `F`:
//!
//! - the optimiser's space is the box `B'` ([`SafetyGuard::search_space`]):
//!   the force cap is a bound, which a box expresses exactly;
//! - the timing order is not a box: a proposal of `B'` (the acquisition
//!   maximiser's, MAP or fully Bayesian, and each point of the exploration
//!   design) is **projected** onto `F` before it is proposed
//!   ([`SafetyGuard::project`]), and the projected setting is the one sent,
//!   measured and told to the optimiser. When every point of `B'` is in `F`
//!   (the default space, whose timing ranges leave gaps of at least 3 %),
//!   the projection is the identity;
//! - explicit settings (an exploration list, a baseline, a fixed validation
//!   condition, an operator override) are checked against `F` and refused
//!   with the parameter and the bound named.
//!
//! The projection is the Euclidean one in the unit-cube coordinates of the
//! optimiser (`u_j = (x_j - lower_j) / width_j`, so it minimises
//! `sum_j ((x_j - z_j) / width_j)^2`): force and curvatures are clamped to
//! their bounds; for the timings, with `y = (onset, peak - g, offset - 2 g)`
//! the constraints become `y_1 <= y_2 <= y_3` inside shifted bounds, a
//! weighted isotonic regression with bounds. Its solution pools consecutive
//! coordinates into blocks of equal value, each block at its weighted mean
//! clamped to the intersection of its members' bounds; with three
//! coordinates there are four block structures, and the projection is the
//! nearest of those candidates that satisfies the order (the optimum is one
//! of them: at the optimum the order constraints between its blocks are
//! inactive, so it is the candidate of its own block structure).
//!
//! A configuration for which `F` is empty (`F_max` not above the peak-force
//! lower bound, or timing bounds that leave no ordered setting) is refused
//! by [`SafetyGuard::new`], naming the fields.
//!
//! [`SafeSetting`] can only be made here, and the packet encoders and every
//! [`super::DeviceLink`] take nothing else, so no code path reaches a socket
//! without this check.
//!
//! **Zero assistance** is a profile of zero force. It is sent as peak force
//! 0 N with the other five parameters at the centres of their configured
//! bounds (for the default space: onset 6 %, peak 25 %, offset 49 %,
//! curvatures 0.5, 0.5), projected onto the timing order when the centres do
//! not satisfy it, so a receiver that checks the shape of every setting
//! accepts it too. It is the only setting allowed below the peak-force lower
//! bound, and the framed packet marks it with its own kind byte.

use hilbo_core::space::{Parameter, Space};

use super::DeviceCommand;
use super::defaults::{DEFAULT_MAX_PEAK_FORCE_N, default_space};
use super::profile::{ForceProfile, PARAMETER_NAMES, ProfileError, ProfileParams};

/// Why the guard refused a setting or a configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GuardError {
    /// A value is NaN or infinite.
    #[error("{name} is {value}: not a finite number")]
    NonFinite {
        /// Parameter name.
        name: &'static str,
        /// Value requested.
        value: f64,
    },
    /// A value is outside its configured bounds.
    #[error("{name} = {value} is outside its safe bounds [{lower}, {upper}]")]
    OutOfBounds {
        /// Parameter name.
        name: &'static str,
        /// Value requested.
        value: f64,
        /// Configured lower bound.
        lower: f64,
        /// Configured upper bound.
        upper: f64,
    },
    /// The timings are not increasing by at least [`MIN_TIMING_GAP`].
    #[error(
        "timings must satisfy onset + {gap} <= peak and peak + {gap} <= offset (% gait cycle), got onset {onset}, peak {peak}, offset {offset}"
    )]
    NotOrdered {
        /// The minimum gap, % gait cycle.
        gap: f64,
        /// Onset timing.
        onset: f64,
        /// Peak timing.
        peak: f64,
        /// Offset timing.
        offset: f64,
    },
    /// Peak force above the configured maximum.
    #[error("peak_force = {value} N exceeds the configured maximum {max} N")]
    AboveMaximumForce {
        /// Value requested.
        value: f64,
        /// Configured maximum.
        max: f64,
    },
    /// Not a valid force profile.
    #[error("not a valid force profile: {0}")]
    Profile(#[from] ProfileError),
    /// The configured space does not have the six parameters.
    #[error("the device space must have 6 parameters (Table 4.1 order), got {0}")]
    WrongDimension(usize),
    /// The configured maximum force is not a positive finite number.
    #[error("max_peak_force_n must be a finite number > 0 N, got {max}")]
    BadMaximum {
        /// Configured maximum.
        max: f64,
    },
    /// The maximum force leaves no peak force inside the configured bounds.
    #[error(
        "max_peak_force_n = {max} N leaves no setting: it must be above the lower bound of parameter peak_force ({lower} N)"
    )]
    NoForceRange {
        /// Configured maximum.
        max: f64,
        /// Peak-force lower bound of the space.
        lower: f64,
    },
    /// A configured bound is physically impossible.
    #[error(
        "configured bounds of {name} [{lower}, {upper}] must lie within [{allowed_lower}, {allowed_upper}]"
    )]
    ImpossibleBounds {
        /// Parameter name.
        name: &'static str,
        /// Configured lower bound.
        lower: f64,
        /// Configured upper bound.
        upper: f64,
        /// Smallest allowed value.
        allowed_lower: f64,
        /// Largest allowed value.
        allowed_upper: f64,
    },
    /// The timing bounds leave no setting with `onset + g <= peak` and
    /// `peak + g <= offset`.
    #[error(
        "the bounds of parameters onset_timing [{}, {}], peak_timing [{}, {}] and offset_timing [{}, {}] leave no setting with onset + {gap} <= peak and peak + {gap} <= offset (% gait cycle)",
        onset.0, onset.1, peak.0, peak.1, offset.0, offset.1
    )]
    NoOrderedTiming {
        /// Bounds of the onset timing.
        onset: (f64, f64),
        /// Bounds of the peak timing.
        peak: (f64, f64),
        /// Bounds of the offset timing.
        offset: (f64, f64),
        /// The minimum gap, % gait cycle.
        gap: f64,
    },
}

/// The least gap between onset and peak and between peak and offset timing
/// of a setting the guard accepts, % gait cycle.
pub const MIN_TIMING_GAP: f64 = 1.0;

/// Rounding slack of the gap check (% gait cycle), so that a projected
/// setting (whose gaps are `g` up to rounding) passes.
const GAP_SLACK: f64 = 1e-9;

/// A setting that passed the guard; only [`SafetyGuard`] makes one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeSetting {
    values: [f64; 6],
    zero_assistance: bool,
}

impl SafeSetting {
    /// The six values in Table 4.1 order, as sent.
    pub fn values(&self) -> [f64; 6] {
        self.values
    }
    /// The values as named parameters.
    pub fn params(&self) -> ProfileParams {
        ProfileParams::from_array(self.values)
    }
    /// Whether this is the zero-assistance command.
    pub fn is_zero_assistance(&self) -> bool {
        self.zero_assistance
    }
}

/// The checked safety limits (see the module documentation).
#[derive(Debug, Clone, PartialEq)]
pub struct SafetyGuard {
    space: Space,
    search: Space,
    lower: [f64; 6],
    upper: [f64; 6],
    max_peak_force_n: f64,
    zero: [f64; 6],
}

impl SafetyGuard {
    /// Limits from a space (Table 4.1 order) and a maximum peak force (N).
    ///
    /// # Errors
    /// [`GuardError::WrongDimension`], [`GuardError::ImpossibleBounds`] (peak
    /// force below 0, a timing outside `[0, 100]`, a curvature outside
    /// `[0, 1]`), [`GuardError::BadMaximum`], or, when the feasible set is
    /// empty, [`GuardError::NoForceRange`] or [`GuardError::NoOrderedTiming`].
    pub fn new(space: Space, max_peak_force_n: f64) -> Result<Self, GuardError> {
        if space.dim() != 6 {
            return Err(GuardError::WrongDimension(space.dim()));
        }
        let p = space.parameters();
        let lower: [f64; 6] = std::array::from_fn(|j| p[j].lower());
        let upper: [f64; 6] = std::array::from_fn(|j| p[j].upper());
        let physical = [
            (0.0, f64::INFINITY),
            (0.0, 100.0),
            (0.0, 100.0),
            (0.0, 100.0),
            (0.0, 1.0),
            (0.0, 1.0),
        ];
        for j in 0..6 {
            let (lo, hi) = physical[j];
            if lower[j] < lo || upper[j] > hi {
                return Err(GuardError::ImpossibleBounds {
                    name: PARAMETER_NAMES[j],
                    lower: lower[j],
                    upper: upper[j],
                    allowed_lower: lo,
                    allowed_upper: hi,
                });
            }
        }
        if !(max_peak_force_n.is_finite() && max_peak_force_n > 0.0) {
            return Err(GuardError::BadMaximum {
                max: max_peak_force_n,
            });
        }
        if max_peak_force_n <= lower[0] {
            return Err(GuardError::NoForceRange {
                max: max_peak_force_n,
                lower: lower[0],
            });
        }
        let mut upper = upper;
        upper[0] = upper[0].min(max_peak_force_n);
        if !timing_feasible(&lower, &upper) {
            return Err(GuardError::NoOrderedTiming {
                onset: (lower[1], upper[1]),
                peak: (lower[2], upper[2]),
                offset: (lower[3], upper[3]),
                gap: MIN_TIMING_GAP,
            });
        }
        let search = Space::new(
            p.iter()
                .enumerate()
                .map(|(j, q)| {
                    let r = Parameter::new(q.name(), lower[j], upper[j])?;
                    Ok(match q.unit() {
                        Some(u) => r.with_unit(u),
                        None => r,
                    })
                })
                .collect::<Result<Vec<_>, hilbo_core::space::SpaceError>>()
                .expect("bounds of a valid space, the upper force bound lowered above the lower"),
        )
        .expect("the names of a valid space");
        let mut zero: [f64; 6] = std::array::from_fn(|j| 0.5 * (lower[j] + upper[j]));
        if !(zero[1] + MIN_TIMING_GAP <= zero[2] && zero[2] + MIN_TIMING_GAP <= zero[3]) {
            let t = project_timings(&lower, &upper, [zero[1], zero[2], zero[3]]);
            zero[1..4].copy_from_slice(&t);
        }
        zero[0] = 0.0;
        Ok(Self {
            space,
            search,
            lower,
            upper,
            max_peak_force_n,
            zero,
        })
    }

    /// The default exosuit limits: [`default_space`] and
    /// [`DEFAULT_MAX_PEAK_FORCE_N`].
    pub fn default_exosuit() -> Self {
        Self::new(default_space(), DEFAULT_MAX_PEAK_FORCE_N)
            .expect("the default exosuit limits are valid")
    }

    /// The configured space.
    pub fn space(&self) -> &Space {
        &self.space
    }

    /// The space proposals are searched in: the configured box with the
    /// peak-force upper bound lowered to the maximum peak force (see the
    /// module documentation). Its points may still break the timing order;
    /// [`SafetyGuard::project`] repairs them.
    pub fn search_space(&self) -> &Space {
        &self.search
    }

    /// Whether the guard accepts `x` (six values, Table 4.1 order) as an
    /// assistance setting.
    pub fn accepts(&self, x: &[f64]) -> bool {
        ProfileParams::from_slice(x)
            .map(|p| self.check(&DeviceCommand::Assist(p)).is_ok())
            .unwrap_or(false)
    }

    /// The nearest setting the guard accepts (in the unit-cube metric of
    /// [`SafetyGuard::search_space`], see the module documentation); the
    /// identity on accepted settings.
    ///
    /// # Errors
    /// [`GuardError::Profile`] unless `x` has six values,
    /// [`GuardError::NonFinite`] for a NaN or infinite value.
    pub fn project(&self, x: &[f64]) -> Result<Vec<f64>, GuardError> {
        let v = ProfileParams::from_slice(x)?.to_array();
        for (name, value) in PARAMETER_NAMES.into_iter().zip(v) {
            if !value.is_finite() {
                return Err(GuardError::NonFinite { name, value });
            }
        }
        let mut out: [f64; 6] = std::array::from_fn(|j| v[j].clamp(self.lower[j], self.upper[j]));
        let t = project_timings(&self.lower, &self.upper, [v[1], v[2], v[3]]);
        out[1..4].copy_from_slice(&t);
        Ok(out.to_vec())
    }

    /// The configured maximum peak force, N.
    pub fn max_peak_force_n(&self) -> f64 {
        self.max_peak_force_n
    }

    /// The zero-assistance setting.
    pub fn zero_assistance(&self) -> SafeSetting {
        SafeSetting {
            values: self.zero,
            zero_assistance: true,
        }
    }

    /// Check a command.
    ///
    /// # Errors
    /// [`GuardError::NonFinite`], [`GuardError::OutOfBounds`],
    /// [`GuardError::NotOrdered`], [`GuardError::AboveMaximumForce`] or
    /// [`GuardError::Profile`], naming the parameter and the bound.
    pub fn check(&self, command: &DeviceCommand) -> Result<SafeSetting, GuardError> {
        let params = match command {
            DeviceCommand::ZeroAssistance => return Ok(self.zero_assistance()),
            DeviceCommand::Assist(p) => p,
        };
        let v = params.to_array();
        for (name, value) in PARAMETER_NAMES.into_iter().zip(v) {
            if !value.is_finite() {
                return Err(GuardError::NonFinite { name, value });
            }
        }
        if v[0] > self.max_peak_force_n {
            return Err(GuardError::AboveMaximumForce {
                value: v[0],
                max: self.max_peak_force_n,
            });
        }
        for j in 0..6 {
            if v[j] < self.lower[j] || v[j] > self.upper[j] {
                return Err(GuardError::OutOfBounds {
                    name: PARAMETER_NAMES[j],
                    value: v[j],
                    lower: self.lower[j],
                    upper: self.upper[j],
                });
            }
        }
        let ordered = v[1] < v[2]
            && v[2] < v[3]
            && v[2] - v[1] >= MIN_TIMING_GAP - GAP_SLACK
            && v[3] - v[2] >= MIN_TIMING_GAP - GAP_SLACK;
        if !ordered {
            return Err(GuardError::NotOrdered {
                gap: MIN_TIMING_GAP,
                onset: v[1],
                peak: v[2],
                offset: v[3],
            });
        }
        // The shape check of the profile itself (defence in depth).
        ForceProfile::new(*params, self.max_peak_force_n)?;
        Ok(SafeSetting {
            values: v,
            zero_assistance: false,
        })
    }
}

/// Whether the timing bounds (indices 1..=3) hold a setting with
/// `onset + g <= peak` and `peak + g <= offset`: the smallest such onset,
/// peak and offset, taken greedily, stay inside their upper bounds.
fn timing_feasible(lower: &[f64; 6], upper: &[f64; 6]) -> bool {
    let g = MIN_TIMING_GAP;
    let peak = lower[2].max(lower[1] + g);
    let offset = lower[3].max(peak + g);
    peak <= upper[2] && offset <= upper[3]
}

/// The projection of the timings `z = (onset, peak, offset)` onto
/// `{ onset + g <= peak, peak + g <= offset }` inside the bounds, in the
/// metric `sum_j ((x_j - z_j) / width_j)^2` (the module documentation
/// explains the block candidates). The bounds must be feasible
/// ([`timing_feasible`]).
fn project_timings(lower: &[f64; 6], upper: &[f64; 6], z: [f64; 3]) -> [f64; 3] {
    let g = MIN_TIMING_GAP;
    // Already feasible (as the guard's check counts it): unchanged, so the
    // projection is exactly the identity on accepted settings.
    let inside = (0..3).all(|i| lower[i + 1] <= z[i] && z[i] <= upper[i + 1]);
    if inside
        && z[0] < z[1]
        && z[1] < z[2]
        && z[1] - z[0] >= g - GAP_SLACK
        && z[2] - z[1] >= g - GAP_SLACK
    {
        return z;
    }
    // Shifted problem: y = (onset, peak - g, offset - 2 g), y1 <= y2 <= y3.
    let shift = [0.0, g, 2.0 * g];
    let lo: [f64; 3] = std::array::from_fn(|i| lower[i + 1] - shift[i]);
    let hi: [f64; 3] = std::array::from_fn(|i| upper[i + 1] - shift[i]);
    let zy: [f64; 3] = std::array::from_fn(|i| z[i] - shift[i]);
    let w: [f64; 3] = std::array::from_fn(|i| {
        let width = upper[i + 1] - lower[i + 1];
        1.0 / (width * width)
    });
    // The block structures of three ordered coordinates (the last is one
    // block of all three).
    #[allow(clippy::single_range_in_vec_init)]
    let structures: [&[std::ops::Range<usize>]; 4] =
        [&[0..1, 1..2, 2..3], &[0..2, 2..3], &[0..1, 1..3], &[0..3]];
    let mut best: Option<([f64; 3], f64)> = None;
    for blocks in structures {
        let mut y = [0.0; 3];
        let mut possible = true;
        for b in blocks {
            let lo_b = b.clone().map(|i| lo[i]).fold(f64::NEG_INFINITY, f64::max);
            let hi_b = b.clone().map(|i| hi[i]).fold(f64::INFINITY, f64::min);
            if lo_b > hi_b {
                possible = false;
                break;
            }
            let sw: f64 = b.clone().map(|i| w[i]).sum();
            let mean = b.clone().map(|i| w[i] * zy[i]).sum::<f64>() / sw;
            let value = mean.clamp(lo_b, hi_b);
            for i in b.clone() {
                y[i] = value;
            }
        }
        if !(possible && y[0] <= y[1] && y[1] <= y[2]) {
            continue;
        }
        let d: f64 = (0..3).map(|i| w[i] * (y[i] - zy[i]).powi(2)).sum();
        if best.is_none_or(|(_, bd)| d < bd) {
            best = Some((y, d));
        }
    }
    // The greedy point is feasible when no candidate is (rounding only).
    let y = best.map(|(y, _)| y).unwrap_or_else(|| {
        let a = lo[0];
        let b = lo[1].max(a);
        [a, b, lo[2].max(b)]
    });
    let mut x: [f64; 3] =
        std::array::from_fn(|i| (y[i] + shift[i]).clamp(lower[i + 1], upper[i + 1]));
    // Rounding of the shift may leave a gap a few ulps short of g; the
    // guard's slack covers it, and the order itself is kept exactly (the
    // values are clamped, hence finite).
    if x[0] >= x[1] {
        x[1] = x[0] + g;
    }
    if x[1] >= x[2] {
        x[2] = x[1] + g;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use hilbo_core::space::Parameter;

    fn assist(v: [f64; 6]) -> DeviceCommand {
        DeviceCommand::Assist(ProfileParams::from_array(v))
    }

    #[test]
    fn accepts_inside_and_refuses_outside() {
        let g = SafetyGuard::default_exosuit();
        let ok = g
            .check(&assist([200.0, 5.0, 25.0, 45.0, 0.5, 0.5]))
            .unwrap();
        assert_eq!(ok.values(), [200.0, 5.0, 25.0, 45.0, 0.5, 0.5]);
        assert!(!ok.is_zero_assistance());
        // The corners of the box are fine.
        assert!(g.check(&assist([80.0, 0.0, 15.0, 38.0, 0.1, 0.1])).is_ok());
        assert!(
            g.check(&assist([300.0, 12.0, 35.0, 60.0, 0.9, 0.9]))
                .is_ok()
        );

        let err = g
            .check(&assist([200.0, 5.0, 36.0, 45.0, 0.5, 0.5]))
            .unwrap_err();
        assert_eq!(
            err,
            GuardError::OutOfBounds {
                name: "peak_timing",
                value: 36.0,
                lower: 15.0,
                upper: 35.0
            }
        );
        assert!(
            err.to_string()
                .contains("peak_timing = 36 is outside its safe bounds [15, 35]")
        );
        let err = g
            .check(&assist([301.0, 5.0, 25.0, 45.0, 0.5, 0.5]))
            .unwrap_err();
        assert!(matches!(err, GuardError::AboveMaximumForce { max, .. } if max == 300.0));
        assert!(matches!(
            g.check(&assist([50.0, 5.0, 25.0, 45.0, 0.5, 0.5])),
            Err(GuardError::OutOfBounds {
                name: "peak_force",
                ..
            })
        ));
        assert!(matches!(
            g.check(&assist([200.0, 5.0, 25.0, 45.0, f64::NAN, 0.5])),
            Err(GuardError::NonFinite {
                name: "curvature1",
                ..
            })
        ));
        assert!(matches!(
            g.check(&assist([f64::INFINITY, 5.0, 25.0, 45.0, 0.5, 0.5])),
            Err(GuardError::NonFinite {
                name: "peak_force",
                ..
            })
        ));
    }

    #[test]
    fn configured_maximum_below_upper_bound() {
        let g = SafetyGuard::new(default_space(), 220.0).unwrap();
        assert!(g.check(&assist([220.0, 5.0, 25.0, 45.0, 0.5, 0.5])).is_ok());
        assert!(matches!(
            g.check(&assist([220.5, 5.0, 25.0, 45.0, 0.5, 0.5])),
            Err(GuardError::AboveMaximumForce { .. })
        ));
    }

    #[test]
    fn ordering_checked_with_overlapping_bounds() {
        let space = Space::new(
            PARAMETER_NAMES
                .iter()
                .zip([
                    (0.0, 300.0),
                    (0.0, 50.0),
                    (10.0, 60.0),
                    (20.0, 90.0),
                    (0.0, 1.0),
                    (0.0, 1.0),
                ])
                .map(|(n, (lo, hi))| Parameter::new(*n, lo, hi).unwrap())
                .collect(),
        )
        .unwrap();
        let g = SafetyGuard::new(space, 300.0).unwrap();
        assert!(matches!(
            g.check(&assist([100.0, 40.0, 30.0, 50.0, 0.5, 0.5])),
            Err(GuardError::NotOrdered { .. })
        ));
        assert!(matches!(
            g.check(&assist([100.0, 30.0, 30.0, 50.0, 0.5, 0.5])),
            Err(GuardError::NotOrdered { .. })
        ));
    }

    fn space_of(bounds: [(f64, f64); 6]) -> Space {
        Space::new(
            PARAMETER_NAMES
                .iter()
                .zip(bounds)
                .map(|(n, (lo, hi))| Parameter::new(*n, lo, hi).unwrap())
                .collect(),
        )
        .unwrap()
    }

    #[test]
    fn the_gap_is_required_and_the_cap_is_a_bound_of_the_search_space() {
        let g = SafetyGuard::new(default_space(), 150.0).unwrap();
        assert_eq!(g.search_space().parameters()[0].upper(), 150.0);
        assert_eq!(g.space().parameters()[0].upper(), 300.0);
        assert_eq!(g.search_space().parameters()[0].unit(), Some("N"));
        let o = SafetyGuard::new(
            space_of([
                (0.0, 300.0),
                (0.0, 50.0),
                (10.0, 60.0),
                (20.0, 90.0),
                (0.0, 1.0),
                (0.0, 1.0),
            ]),
            300.0,
        )
        .unwrap();
        assert!(o.accepts(&[100.0, 20.0, 21.0, 22.0, 0.5, 0.5]));
        assert!(!o.accepts(&[100.0, 20.0, 20.5, 22.0, 0.5, 0.5]));
        // Projection: identity inside, ordered outside.
        let inside = [100.0, 20.0, 30.0, 50.0, 0.5, 0.5];
        assert_eq!(o.project(&inside).unwrap(), inside.to_vec());
        let p = o.project(&[500.0, 40.0, 30.0, 25.0, 2.0, -1.0]).unwrap();
        assert!(o.accepts(&p), "{p:?}");
        assert_eq!((p[0], p[4], p[5]), (300.0, 1.0, 0.0));
        assert!(matches!(
            o.project(&[100.0, f64::NAN, 30.0, 50.0, 0.5, 0.5]),
            Err(GuardError::NonFinite { .. })
        ));
        assert!(o.project(&[1.0; 5]).is_err());
    }

    #[test]
    fn timing_bounds_without_an_ordered_setting_are_refused() {
        let e = SafetyGuard::new(
            space_of([
                (80.0, 300.0),
                (30.0, 40.0),
                (10.0, 30.5),
                (38.0, 60.0),
                (0.1, 0.9),
                (0.1, 0.9),
            ]),
            300.0,
        )
        .unwrap_err();
        assert!(matches!(e, GuardError::NoOrderedTiming { .. }), "{e}");
        let msg = e.to_string();
        assert!(
            msg.contains("onset_timing [30, 40]") && msg.contains("peak_timing [10, 30.5]"),
            "{msg}"
        );
        // With the peak bound just wide enough, a single ordered timing exists.
        let g = SafetyGuard::new(
            space_of([
                (80.0, 300.0),
                (30.0, 40.0),
                (10.0, 31.0),
                (38.0, 60.0),
                (0.1, 0.9),
                (0.1, 0.9),
            ]),
            300.0,
        )
        .unwrap();
        let p = g.project(&[200.0, 35.0, 20.0, 50.0, 0.5, 0.5]).unwrap();
        assert!(g.accepts(&p), "{p:?}");
        assert!(
            (p[1] - 30.0).abs() < 1e-9 && (p[2] - 31.0).abs() < 1e-9,
            "{p:?}"
        );
    }

    proptest::proptest! {
        /// On random bounds: the projection is accepted, is the identity on
        /// accepted points, and no accepted point of a random sample is
        /// nearer (in the unit-cube metric) than the projection.
        #[test]
        fn projection_is_feasible_and_nearest(
            lo in proptest::array::uniform3(0.0..95.0f64),
            width in proptest::array::uniform3(0.5..60.0f64),
            z in proptest::array::uniform3(-20.0..120.0f64),
            seed in 0u64..1_000_000,
        ) {
            use rand::{Rng, SeedableRng};
            let b: [(f64, f64); 3] = std::array::from_fn(|i| (lo[i], (lo[i] + width[i]).min(100.0)));
            proptest::prop_assume!(b.iter().all(|(l, h)| l < h));
            let space = space_of([(80.0, 300.0), b[0], b[1], b[2], (0.1, 0.9), (0.1, 0.9)]);
            let Ok(g) = SafetyGuard::new(space, 300.0) else {
                // Refused: no ordered setting may exist. Greedy from below.
                let pk = b[1].0.max(b[0].0 + MIN_TIMING_GAP);
                let off = b[2].0.max(pk + MIN_TIMING_GAP);
                proptest::prop_assert!(pk > b[1].1 || off > b[2].1);
                return Ok(());
            };
            let x = [200.0, z[0], z[1], z[2], 0.5, 0.5];
            let p = g.project(&x).unwrap();
            proptest::prop_assert!(g.accepts(&p), "{:?} -> {:?}", x, p);
            proptest::prop_assert_eq!(g.project(&p).unwrap(), p.clone());
            let w: [f64; 3] = std::array::from_fn(|i| 1.0 / (b[i].1 - b[i].0).powi(2));
            let dist = |y: &[f64]| (0..3).map(|i| w[i] * (y[i + 1] - x[i + 1]).powi(2)).sum::<f64>();
            let dp = dist(&p);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
            for _ in 0..400 {
                let y = [
                    200.0,
                    rng.random_range(b[0].0..=b[0].1),
                    rng.random_range(b[1].0..=b[1].1),
                    rng.random_range(b[2].0..=b[2].1),
                    0.5,
                    0.5,
                ];
                if g.accepts(&y) {
                    proptest::prop_assert!(dp <= dist(&y) + 1e-9, "{:?} nearer than {:?} to {:?}", y, p, x);
                }
            }
        }
    }

    #[test]
    fn zero_assistance_representation() {
        let g = SafetyGuard::default_exosuit();
        let z = g.check(&DeviceCommand::ZeroAssistance).unwrap();
        assert!(z.is_zero_assistance());
        assert_eq!(z.values(), [0.0, 6.0, 25.0, 49.0, 0.5, 0.5]);
        let profile = ForceProfile::new(z.params(), g.max_peak_force_n()).unwrap();
        assert!(
            profile
                .sample(101)
                .unwrap()
                .force_n
                .iter()
                .all(|&f| f == 0.0)
        );
    }

    #[test]
    fn bad_configurations() {
        assert_eq!(
            SafetyGuard::new(Space::unit_cube(5), 300.0),
            Err(GuardError::WrongDimension(5))
        );
        assert!(matches!(
            SafetyGuard::new(default_space(), 50.0),
            Err(GuardError::NoForceRange { .. })
        ));
        assert!(matches!(
            SafetyGuard::new(default_space(), 80.0),
            Err(GuardError::NoForceRange { .. })
        ));
        assert!(matches!(
            SafetyGuard::new(default_space(), -1.0),
            Err(GuardError::BadMaximum { .. })
        ));
        assert!(matches!(
            SafetyGuard::new(default_space(), f64::NAN),
            Err(GuardError::BadMaximum { .. })
        ));
        let bounds = [
            (80.0, 300.0),
            (0.0, 12.0),
            (15.0, 35.0),
            (38.0, 120.0),
            (0.1, 0.9),
            (0.1, 0.9),
        ];
        let space = Space::new(
            PARAMETER_NAMES
                .iter()
                .zip(bounds)
                .map(|(n, (lo, hi))| Parameter::new(*n, lo, hi).unwrap())
                .collect(),
        )
        .unwrap();
        assert!(matches!(
            SafetyGuard::new(space, 300.0),
            Err(GuardError::ImpossibleBounds {
                name: "offset_timing",
                ..
            })
        ));
    }
}
