//! The virtual subject's metabolic landscape: steady-state metabolic cost as
//! a smooth function of the six force-profile parameters (thesis Table 4.1)
//! and of session time.
//!
//! A dry run of a live session needs a person to walk on the treadmill. The
//! virtual subject is that person's *steady-state* metabolic cost `c(x, t)` in
//! watts: what the metabolic cart would settle at after a few minutes at
//! setting `x`, at session time `t`. Breath-by-breath data (the first-order
//! respiratory response of eq 2.1, breath timing and noise) are generated from
//! it elsewhere; this module is only the landscape and its drift.
//!
//! # The model
//!
//! The setting `x = (F, t_on, t_pk, t_off, c_1, c_2)` is, in order, the peak
//! force in N, the onset, peak and offset timings in % of the gait cycle and
//! the two curvatures (the force at the midpoints onset-peak and peak-offset
//! as a fraction of `F`). For a subject with person-specific optimum
//! `x* = (F*, t_on*, t_pk*, t_off*, c_1*, c_2*)`:
//!
//! ```text
//! c(x, t) = C_0 (1 - r B(x)) D(t)
//!
//! B(x)    = g(F) ((1 + kappa) h(x) - kappa) - eta (F / F*)^2   benefit; eta = 0: B(x*) = 1
//! g(F)    = ((F / F*) exp(1 - F / F*))^2                    force response, g(0) = 0, max g(F*) = 1
//! h(x)    = exp(-q(x) (1 + F / F*) / 4)                     timing/shape match, h = 1 on the optimal timing
//! q(x)    = d_on^2 + d_pk^2 + d_off^2 - 2 rho_1 d_on d_pk - 2 rho_2 d_pk d_off + d_1^2 + d_2^2
//! d_j     = (x_j - x*_j) / s_j
//! D(t)    = 1 + delta (1 - exp(-t / tau_D)),  tau_D = 1800 s  fatigue drift
//! ```
//!
//! `eta >= 0` is a **force-effort cost** (the wasted effort of carrying and
//! resisting assistance, growing with force whether it is well timed or
//! not). [`VirtualSubject::new`] has `eta = 0`, so its optimum is the ideal
//! profile `x*` and `r` is the reduction there. With `eta > 0` (the members
//! of [`crate::population`], built by [`VirtualSubject::from_traits`]) the
//! optimal force lies below `F*`, the optimum `x_opt` is computed
//! numerically ([`maximise_benefit`]) and `r = R / B(x_opt)`, so that the
//! achievable reduction `1 - c(x_opt) / C_0` is the drawn `R` in every case.
//! [`VirtualSubject::optimum`] is always the cost's minimiser,
//! [`VirtualSubject::ideal`] the profile `x*`.
//!
//! - `C_0` is the cost of walking with the device and no assistance (zero
//!   force), `r` the fractional reduction at the optimum: `c(x*, 0) = (1 - r) C_0`.
//!   Since `g <= 1` and `(1 + kappa) h - kappa <= 1`, `B <= 1` with equality
//!   only at `x*`, so `x*` is the unique global minimiser at every `t`.
//! - **Interactions.** The timing term's precision grows with force (the
//!   factor `(1 + F / F*) / 2`: timing matters more at high force) and the
//!   timing benefit is multiplied by the force response (at zero force timing
//!   does not matter at all). Assistance at the wrong moment costs more than
//!   none (`kappa`: a badly timed profile reaches up to `(1 + r kappa) C_0`).
//!   Peak and offset timing are coupled (`rho_2 > 0`: moving both together
//!   costs less than moving them apart), and so, more weakly, are onset and
//!   peak (`rho_1`). The quadratic form is positive definite because
//!   `rho_1^2 + rho_2^2 < 1`.
//! - The model is a composition of polynomials and exponentials, so it is
//!   infinitely differentiable everywhere.
//!
//! Everything person-specific is drawn from the seed (ChaCha20), once:
//!
//! | quantity | distribution |
//! |---|---|
//! | `C_0`, no-assistance cost | uniform 300-420 W (gross metabolic power walking at 1.25 m/s, 70-90 kg) |
//! | `r`, reduction at the optimum | uniform 0.20-0.35 (cf. Table 4.2: 35 % OPT for subject 1) |
//! | `x*`, the optimum | each coordinate uniform on the middle 60 % of its safe range; timings redrawn until `t_on* + 5 < t_pk* < t_off* - 5` |
//! | `s_on`, `s_pk`, `s_off` | uniform 8-13, 5-9, 8-14 % gait cycle |
//! | `s_1`, `s_2` | uniform 0.4-0.7 |
//! | `rho_1`, `rho_2` | uniform 0-0.4, 0.3-0.6 |
//! | `kappa` | uniform 0.2-0.4 |
//! | `delta` | such that `D(2400 s) - 1` (the rise over 40 minutes) is uniform 2-5 % |
//!
//! Over the default exosuit box (peak force 80-300 N, onset 0-12 %, peak
//! 15-35 %, offset 38-60 %, curvatures 0.1-0.9), seeds 0-9, the cost of a
//! uniformly random setting averages 0.88-0.98 `C_0` with a standard
//! deviation of 5-9 % of `C_0`; 15-55 % of the box is more than 10 % better
//! than no assistance, and the worst settings cost 5-12 % more than none.
//!
//! The safe range of each parameter is the [`Space`] the subject is built
//! with, so the optimum always lies inside the bounds the device accepts.
//! A subject is a pure function of `(seed, space)`: two subjects built alike
//! give bit-identical costs, so a resumed session meets the same person.
//!
//! # References
//!
//! - C. Liu (2018), *Bayesian Optimization of a Wearable Assistive Device Using
//!   an Estimator Stopping Process*, Harvard: Table 4.1 (the parameters),
//!   Table 4.2 (reductions of 7-35 % against no assistance), eq 2.1.
//! - Y. Ding, M. Kim, S. Kuindersma and C. J. Walsh (2018), *Human-in-the-loop
//!   optimization of hip assistance with a soft exosuit during walking*,
//!   Science Robotics 3(15): participant-specific optima in peak and offset
//!   timing, a 17.4 % mean reduction.

use hilbo_core::design::sobol;
use hilbo_core::optim::{LbfgsbConfig, minimize_box};
use hilbo_core::space::Space;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;

/// Number of parameters of the landscape (Table 4.1).
pub const DIM: usize = 6;

/// Position of the peak force in a setting.
const FORCE: usize = 0;
/// Positions of the onset, peak and offset timings.
const ONSET: usize = 1;
const PEAK: usize = 2;
const OFFSET: usize = 3;

/// Trait names of the ideal profile's coordinates (in errors).
const IDEAL_FIELDS: [&str; DIM] = [
    "ideal peak force",
    "ideal onset",
    "ideal peak timing",
    "ideal offset timing",
    "ideal curvature 1",
    "ideal curvature 2",
];

/// Fatigue time constant `tau` in seconds.
pub const FATIGUE_TAU_S: f64 = 1800.0;

/// Why a subject cannot be built or a cost cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum SubjectError {
    /// The space does not have the six parameters of Table 4.1.
    #[error("the virtual subject needs a space of {DIM} parameters (Table 4.1 order), got {0}")]
    WrongSpaceDimension(usize),
    /// The peak-force bounds allow negative forces.
    #[error("peak force lower bound must be >= 0 N, got {0}")]
    NegativeForceBound(f64),
    /// The timing bounds leave no room for `onset + 5 < peak < offset - 5`.
    #[error(
        "the timing bounds (onset [{onset_lower}, {onset_upper}], peak [{peak_lower}, {peak_upper}], offset [{offset_lower}, {offset_upper}]) leave no room for an optimum with onset + 5 < peak < offset - 5"
    )]
    NoOrderedOptimum {
        /// Onset lower bound.
        onset_lower: f64,
        /// Onset upper bound.
        onset_upper: f64,
        /// Peak lower bound.
        peak_lower: f64,
        /// Peak upper bound.
        peak_upper: f64,
        /// Offset lower bound.
        offset_lower: f64,
        /// Offset upper bound.
        offset_upper: f64,
    },
    /// A setting has the wrong number of coordinates.
    #[error("a setting has {DIM} parameters, got {0}")]
    WrongDimension(usize),
    /// A setting's coordinate is NaN or infinite.
    #[error("parameter {index} of the setting is {value}, it must be finite")]
    NonFiniteSetting {
        /// 0-based parameter position.
        index: usize,
        /// Value given.
        value: f64,
    },
    /// Negative peak force.
    #[error("peak force {0} N is negative")]
    NegativeForce(f64),
    /// Session time negative or not finite.
    #[error("session time {0} s must be finite and >= 0")]
    BadTime(f64),
    /// A subject trait is outside its range.
    #[error("subject trait {field} = {value} is outside its range")]
    BadTrait {
        /// The trait.
        field: &'static str,
        /// Its value.
        value: f64,
    },
    /// The numerical search for the optimum failed.
    #[error("the search for the optimum found no finite benefit")]
    Search,
}

/// A steady-state metabolic cost landscape over device settings.
///
/// The one required method is the cost in watts of holding `x` at session
/// time `session_time_s`, once the respiratory response has settled.
pub trait Landscape {
    /// Steady-state metabolic cost (W) of setting `x` at `session_time_s`.
    ///
    /// # Errors
    /// When `x` or the time is not a valid input of the landscape.
    fn steady_state_cost(&self, x: &[f64], session_time_s: f64) -> Result<f64, SubjectError>;
}

/// A seeded virtual subject (see the module documentation for the model).
///
/// ```
/// use hilbo_core::space::{Parameter, Space};
/// use hilbo_sim::subject::VirtualSubject;
/// let space = Space::new(vec![
///     Parameter::new("peak_force", 80.0, 300.0)?,
///     Parameter::new("onset", 0.0, 12.0)?,
///     Parameter::new("peak_timing", 15.0, 35.0)?,
///     Parameter::new("offset_timing", 38.0, 60.0)?,
///     Parameter::new("curvature1", 0.1, 0.9)?,
///     Parameter::new("curvature2", 0.1, 0.9)?,
/// ])?;
/// let subject = VirtualSubject::new(7, &space)?;
/// let best = subject.steady_state_cost(subject.optimum(), 0.0)?;
/// let off = subject.no_assistance_cost();
/// assert!((1.0 - best / off - subject.reduction()).abs() < 1e-12);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct VirtualSubject {
    seed: u64,
    no_assistance_w: f64,
    /// The achievable reduction `R = r max B`.
    reduction: f64,
    /// The scale `r` of the benefit in the cost.
    scale: f64,
    /// The ideal profile `x*` of the benefit terms.
    ideal: [f64; DIM],
    /// The minimiser of the cost (equal to `ideal` without effort cost).
    optimum: [f64; DIM],
    /// Widths of the timing and curvature terms, coordinates 1..6.
    widths: [f64; DIM],
    rho_onset_peak: f64,
    rho_peak_offset: f64,
    kappa: f64,
    /// Force-effort weight `eta`.
    effort: f64,
    delta: f64,
    fatigue_tau_s: f64,
}

/// Everything person-specific about a virtual subject, before its optimum is
/// computed ([`VirtualSubject::from_traits`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SubjectTraits {
    /// The seed the traits were drawn from (reported by [`VirtualSubject::seed`]).
    pub seed: u64,
    /// `C_0`, the no-assistance cost (W), positive.
    pub no_assistance_w: f64,
    /// The achievable reduction `R` at the optimum, in (0, 1).
    pub reduction: f64,
    /// The ideal profile `x*` (the benefit's maximiser), inside the space.
    pub ideal: [f64; DIM],
    /// Widths `s_j` of the timing and curvature terms (coordinates 1..6;
    /// coordinate 0 is unused), positive.
    pub widths: [f64; DIM],
    /// Onset-peak coupling `rho_1`.
    pub rho_onset_peak: f64,
    /// Peak-offset coupling `rho_2`, with `rho_1^2 + rho_2^2 < 1`.
    pub rho_peak_offset: f64,
    /// Cost of mistimed assistance `kappa`, `>= 0`.
    pub kappa: f64,
    /// Force-effort weight `eta >= 0` (wasted effort of carrying force).
    pub effort: f64,
    /// Drift of the cost over the first 40 minutes (`D(2400 s) - 1`), `> -0.5`.
    pub drift_rise_40_min: f64,
    /// Time constant of the drift (s), positive.
    pub fatigue_tau_s: f64,
}

pub(crate) fn uniform(rng: &mut ChaCha20Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

impl VirtualSubject {
    /// The subject drawn from `seed`, with its optimum inside `space` (the six
    /// parameters of Table 4.1, in order: peak force N, onset, peak, offset
    /// timing in % gait cycle, curvature 1, curvature 2).
    ///
    /// # Errors
    /// [`SubjectError::WrongSpaceDimension`], [`SubjectError::NegativeForceBound`]
    /// or [`SubjectError::NoOrderedOptimum`] when the timing bounds cannot hold
    /// an ordered optimum.
    pub fn new(seed: u64, space: &Space) -> Result<Self, SubjectError> {
        check_space(space)?;
        let mut rng = ChaCha20Rng::seed_from_u64(seed);
        let no_assistance_w = uniform(&mut rng, 300.0, 420.0);
        let reduction = uniform(&mut rng, 0.20, 0.35);
        let ideal = draw_ideal(&mut rng, space, &[(0.2, 0.8); DIM])?;
        let widths = [
            1.0,
            uniform(&mut rng, 8.0, 13.0),
            uniform(&mut rng, 5.0, 9.0),
            uniform(&mut rng, 8.0, 14.0),
            uniform(&mut rng, 0.4, 0.7),
            uniform(&mut rng, 0.4, 0.7),
        ];
        let rho_onset_peak = uniform(&mut rng, 0.0, 0.4);
        let rho_peak_offset = uniform(&mut rng, 0.3, 0.6);
        let kappa = uniform(&mut rng, 0.2, 0.4);
        let rise_40_min = uniform(&mut rng, 0.02, 0.05);
        Self::from_traits(
            &SubjectTraits {
                seed,
                no_assistance_w,
                reduction,
                ideal,
                widths,
                rho_onset_peak,
                rho_peak_offset,
                kappa,
                effort: 0.0,
                drift_rise_40_min: rise_40_min,
                fatigue_tau_s: FATIGUE_TAU_S,
            },
            space,
        )
    }

    /// The subject with these traits. Without an effort cost (`eta = 0`) the
    /// optimum is the ideal profile and `r = R` exactly. With one, the
    /// optimum is computed numerically ([`maximise_benefit`]: a dense
    /// scrambled-Sobol search of the space plus a bounded quasi-Newton polish
    /// of the best candidates) and `r = R / max B`, so the cost at the
    /// optimum is `(1 - R) C_0` whatever the effort.
    ///
    /// # Errors
    /// [`SubjectError::WrongSpaceDimension`], [`SubjectError::NegativeForceBound`],
    /// [`SubjectError::BadTrait`] for a trait outside its stated range or an
    /// ideal profile outside `space`.
    pub fn from_traits(traits: &SubjectTraits, space: &Space) -> Result<Self, SubjectError> {
        check_space(space)?;
        let t = traits;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        let checks: [(&'static str, f64, bool); 9] = [
            (
                "no_assistance_w",
                t.no_assistance_w,
                positive(t.no_assistance_w),
            ),
            (
                "reduction",
                t.reduction,
                t.reduction.is_finite() && t.reduction > 0.0 && t.reduction < 1.0,
            ),
            ("kappa", t.kappa, t.kappa.is_finite() && t.kappa >= 0.0),
            ("effort", t.effort, t.effort.is_finite() && t.effort >= 0.0),
            (
                "drift_rise_40_min",
                t.drift_rise_40_min,
                t.drift_rise_40_min.is_finite() && t.drift_rise_40_min > -0.5,
            ),
            ("fatigue_tau_s", t.fatigue_tau_s, positive(t.fatigue_tau_s)),
            (
                "rho_onset_peak^2 + rho_peak_offset^2",
                t.rho_onset_peak.powi(2) + t.rho_peak_offset.powi(2),
                t.rho_onset_peak.powi(2) + t.rho_peak_offset.powi(2) < 1.0,
            ),
            (
                "widths",
                t.widths[1..].iter().copied().fold(f64::INFINITY, f64::min),
                t.widths[1..].iter().all(|w| positive(*w)),
            ),
            ("ideal peak force", t.ideal[FORCE], positive(t.ideal[FORCE])),
        ];
        if let Some((field, value, _)) = checks.iter().find(|c| !c.2) {
            return Err(SubjectError::BadTrait {
                field,
                value: *value,
            });
        }
        if let Some((j, v)) = t.ideal.iter().enumerate().find(|(j, v)| {
            let p = &space.parameters()[*j];
            !(v.is_finite() && **v >= p.lower() && **v <= p.upper())
        }) {
            return Err(SubjectError::BadTrait {
                field: IDEAL_FIELDS[j],
                value: *v,
            });
        }
        let delta = t.drift_rise_40_min / (1.0 - (-2400.0 / t.fatigue_tau_s).exp());
        let mut s = Self {
            seed: t.seed,
            no_assistance_w: t.no_assistance_w,
            reduction: t.reduction,
            scale: t.reduction,
            ideal: t.ideal,
            optimum: t.ideal,
            widths: t.widths,
            rho_onset_peak: t.rho_onset_peak,
            rho_peak_offset: t.rho_peak_offset,
            kappa: t.kappa,
            effort: t.effort,
            delta,
            fatigue_tau_s: t.fatigue_tau_s,
        };
        if t.effort > 0.0 {
            let (x, best) = maximise_benefit(&s, space, t.seed)?;
            s.optimum.copy_from_slice(&x);
            s.scale = t.reduction / best;
        }
        Ok(s)
    }

    /// The seed the subject was drawn from.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The person-specific optimal setting: the minimiser of the cost (at
    /// every session time, since the drift is a common factor).
    pub fn optimum(&self) -> &[f64] {
        &self.optimum
    }

    /// The ideal profile `x*` of the benefit terms (the optimum without the
    /// effort cost).
    pub fn ideal(&self) -> &[f64] {
        &self.ideal
    }

    /// The force-effort weight `eta` (0 for [`VirtualSubject::new`]).
    pub fn effort(&self) -> f64 {
        self.effort
    }

    /// The cost of mistimed assistance `kappa`.
    pub fn kappa(&self) -> f64 {
        self.kappa
    }

    /// The timing and curvature widths `s_1..s_5` (coordinates 1..6).
    pub fn widths(&self) -> &[f64] {
        &self.widths[1..]
    }

    /// Fractional reduction `R` of the cost at the optimum against no
    /// assistance (at equal session time); in `[0.20, 0.35]` for
    /// [`VirtualSubject::new`].
    pub fn reduction(&self) -> f64 {
        self.reduction
    }

    /// `C_0`: the steady-state cost (W) of walking with zero assistance at the
    /// start of the session (zero force: the timings do not matter).
    pub fn no_assistance_cost(&self) -> f64 {
        self.no_assistance_w
    }

    /// The cost (W) at the optimum at the start of the session, `(1 - R) C_0`.
    pub fn optimal_cost(&self) -> f64 {
        self.no_assistance_w * (1.0 - self.reduction)
    }

    /// The share of the achievable reduction that setting `x` reaches:
    /// `(C_0 - c(x, t)) / (C_0 - c(x_opt, t))`, the same at every `t`. 1 at
    /// the optimum, 0 for no assistance, negative for a setting worse than
    /// none.
    ///
    /// # Errors
    /// As [`VirtualSubject::benefit`].
    pub fn share_of_reduction(&self, x: &[f64]) -> Result<f64, SubjectError> {
        Ok(self.scale * self.benefit(x)? / self.reduction)
    }

    /// The drift factor `D(t)` (1 at `t = 0`; rising by 2-5 % over 40
    /// minutes for [`VirtualSubject::new`]).
    ///
    /// # Errors
    /// [`SubjectError::BadTime`] for a negative or non-finite time.
    pub fn drift(&self, session_time_s: f64) -> Result<f64, SubjectError> {
        if !(session_time_s.is_finite() && session_time_s >= 0.0) {
            return Err(SubjectError::BadTime(session_time_s));
        }
        Ok(1.0 + self.delta * (1.0 - (-session_time_s / self.fatigue_tau_s).exp()))
    }

    /// The steady-state cost (W) of `x` at `session_time_s`:
    /// `C_0 (1 - r B(x)) D(t)`. Any physically valid setting is accepted,
    /// also outside the optimisation bounds (zero assistance has `F = 0`).
    ///
    /// # Errors
    /// As [`VirtualSubject::benefit`] and [`VirtualSubject::drift`].
    pub fn steady_state_cost(&self, x: &[f64], session_time_s: f64) -> Result<f64, SubjectError> {
        let drift = self.drift(session_time_s)?;
        let b = self.benefit(x)?;
        Ok(self.no_assistance_w * (1.0 - self.scale * b) * drift)
    }

    /// The benefit `B(x) = g(F) ((1 + kappa) h(x) - kappa) - eta (F / F*)^2`
    /// (at most 1, reached only at the optimum when `eta = 0`).
    ///
    /// # Errors
    /// [`SubjectError::WrongDimension`], [`SubjectError::NonFiniteSetting`] or
    /// [`SubjectError::NegativeForce`].
    pub fn benefit(&self, x: &[f64]) -> Result<f64, SubjectError> {
        if x.len() != DIM {
            return Err(SubjectError::WrongDimension(x.len()));
        }
        if let Some((index, &value)) = x.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(SubjectError::NonFiniteSetting { index, value });
        }
        if x[FORCE] < 0.0 {
            return Err(SubjectError::NegativeForce(x[FORCE]));
        }
        let f = x[FORCE] / self.ideal[FORCE];
        let g = (f * (1.0 - f).exp()).powi(2);
        let mut d = [0.0; DIM - 1];
        for (j, dj) in d.iter_mut().enumerate() {
            *dj = (x[j + 1] - self.ideal[j + 1]) / self.widths[j + 1];
        }
        let q = d.iter().map(|v| v * v).sum::<f64>()
            - 2.0 * self.rho_onset_peak * d[0] * d[1]
            - 2.0 * self.rho_peak_offset * d[1] * d[2];
        let h = (-q * (1.0 + f) / 4.0).exp();
        Ok(g * ((1.0 + self.kappa) * h - self.kappa) - self.effort * f * f)
    }
}

fn check_space(space: &Space) -> Result<(), SubjectError> {
    if space.dim() != DIM {
        return Err(SubjectError::WrongSpaceDimension(space.dim()));
    }
    let p = space.parameters();
    if p[FORCE].lower() < 0.0 {
        return Err(SubjectError::NegativeForceBound(p[FORCE].lower()));
    }
    Ok(())
}

/// An ideal profile: coordinate `j` uniform on the fraction `inner[j]` of
/// its range, the timings redrawn until `t_on + 5 < t_pk < t_off - 5`.
pub(crate) fn draw_ideal(
    rng: &mut ChaCha20Rng,
    space: &Space,
    inner: &[(f64, f64); DIM],
) -> Result<[f64; DIM], SubjectError> {
    let p = space.parameters();
    let draw = |rng: &mut ChaCha20Rng, j: usize| {
        p[j].lower() + uniform(rng, inner[j].0, inner[j].1) * p[j].width()
    };
    let mut ideal = [0.0; DIM];
    for (j, o) in ideal.iter_mut().enumerate() {
        *o = draw(rng, j);
    }
    let ordered = |o: &[f64; DIM]| o[ONSET] + 5.0 < o[PEAK] && o[PEAK] < o[OFFSET] - 5.0;
    let mut tries = 0;
    while !ordered(&ideal) {
        tries += 1;
        if tries > 10_000 {
            return Err(SubjectError::NoOrderedOptimum {
                onset_lower: p[ONSET].lower(),
                onset_upper: p[ONSET].upper(),
                peak_lower: p[PEAK].lower(),
                peak_upper: p[PEAK].upper(),
                offset_lower: p[OFFSET].lower(),
                offset_upper: p[OFFSET].upper(),
            });
        }
        for j in [ONSET, PEAK, OFFSET] {
            ideal[j] = draw(rng, j);
        }
    }
    Ok(ideal)
}

/// Points of the dense search in [`maximise_benefit`].
pub const DENSE_POINTS: usize = 8192;
/// Best dense candidates polished in [`maximise_benefit`].
pub const POLISHED: usize = 8;

/// The maximiser of `B` over `space` and its value: `B` at [`DENSE_POINTS`]
/// scrambled Sobol points (seeded by `seed`) and at the ideal profile, then
/// bounded L-BFGS ([`minimize_box`], central-difference gradients in unit
/// coordinates) from the [`POLISHED`] best of them; the best polished point.
///
/// # Errors
/// [`SubjectError::Search`] if no polish succeeds (never for a valid subject).
pub fn maximise_benefit(
    subject: &VirtualSubject,
    space: &Space,
    seed: u64,
) -> Result<(Vec<f64>, f64), SubjectError> {
    let value = |u: &[f64]| -> f64 {
        match space.from_unit(u) {
            Ok(x) => subject.benefit(&x).unwrap_or(f64::NEG_INFINITY),
            Err(_) => f64::NEG_INFINITY,
        }
    };
    // The starts' design uses the seed's low half, as every population
    // has been built with (it only places the starts of the search).
    let mut starts: Vec<(f64, Vec<f64>)> = sobol(DENSE_POINTS, DIM, seed & 0xFFFF_FFFF)
        .into_iter()
        .map(|u| (value(&u), u))
        .collect();
    if let Ok(u) = space.to_unit(&subject.ideal) {
        starts.push((value(&u), u));
    }
    starts.sort_by(|a, b| b.0.total_cmp(&a.0));
    let lower = [0.0; DIM];
    let upper = [1.0; DIM];
    let config = LbfgsbConfig {
        projected_gradient_tolerance: 1e-9,
        relative_function_tolerance: 1e-15,
        ..LbfgsbConfig::default()
    };
    let mut best: Option<(f64, Vec<f64>)> = None;
    for (v0, u0) in starts.into_iter().take(POLISHED) {
        let objective = |u: &[f64], g: &mut [f64]| {
            let h = 1e-7;
            let mut y = u.to_vec();
            for j in 0..DIM {
                let (lo, hi) = ((u[j] - h).max(0.0), (u[j] + h).min(1.0));
                y[j] = hi;
                let fh = value(&y);
                y[j] = lo;
                let fl = value(&y);
                y[j] = u[j];
                g[j] = -(fh - fl) / (hi - lo);
            }
            -value(u)
        };
        let Ok(m) = minimize_box(objective, &u0, &lower, &upper, &config) else {
            continue;
        };
        let (v, u) = if -m.value >= v0 {
            (-m.value, m.x)
        } else {
            (v0, u0)
        };
        if best.as_ref().is_none_or(|b| v > b.0) {
            best = Some((v, u));
        }
    }
    let (v, u) = best.ok_or(SubjectError::Search)?;
    let x = space.from_unit(&u).map_err(|_| SubjectError::Search)?;
    Ok((x, v))
}

impl Landscape for VirtualSubject {
    fn steady_state_cost(&self, x: &[f64], session_time_s: f64) -> Result<f64, SubjectError> {
        VirtualSubject::steady_state_cost(self, x, session_time_s)
    }
}

#[cfg(test)]
pub(crate) mod tests;
