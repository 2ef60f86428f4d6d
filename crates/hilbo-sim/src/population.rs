//! A virtual population: forty seeded virtual subjects that differ in every
//! person-specific part of the landscape and of the breath stream, split
//! once into a tuning half and a held-out half.
//!
//! Each member is a [`VirtualSubject`] built by [`VirtualSubject::from_traits`]
//! (the landscape of the module [`crate::subject`], with a force-effort
//! cost) plus the two properties of its breath stream, the respiratory time
//! constant and the per-breath noise. With the effort cost
//! `- eta (F / F*)^2` in the benefit the optimum is no longer the ideal
//! profile: peak force moves below `F*` by an amount that depends on `eta`
//! and on the force response, so the optimum is computed numerically for
//! each member ([`crate::subject::maximise_benefit`]: a dense Sobol search
//! plus bounded L-BFGS polish) and the benefit's scale is set so that the
//! cost at that optimum is exactly `(1 - R) C_0`.
//!
//! # Distributions
//!
//! Member `i` (0..40) is drawn from ChaCha20 seeded with
//! `POPULATION_SEED + i`:
//!
//! | quantity | distribution |
//! |---|---|
//! | `C_0`, no-assistance cost | uniform 300-420 W |
//! | `R`, achievable reduction | uniform 0.20-0.35 |
//! | ideal peak force `F*` | uniform on 30-85 % of its range |
//! | ideal timings | uniform on 15-85 % of each range, redrawn until `t_on + 5 < t_pk < t_off - 5` |
//! | ideal curvatures | uniform on 15-85 % of each range |
//! | sensitivity `sigma` | uniform 0.75-1.33: every width is divided by it |
//! | widths before `sigma` | onset 8-13, peak 5-9, offset 8-14 % gait cycle; curvatures 0.4-0.7 |
//! | couplings `rho_1`, `rho_2` | uniform 0-0.4, 0.3-0.6 |
//! | wasted effort of mistimed assistance `kappa` | uniform 0.1-0.4 |
//! | force-effort cost `eta` | uniform 0.02-0.15 |
//! | slow drift `D(2400 s) - 1` | uniform -1 % to +5 % |
//! | drift time constant | uniform 900-3600 s |
//! | breath noise (coefficient of variation) | uniform 0.10-0.20 |
//! | respiratory time constant `tau` | uniform 30-60 s |
//! | breath-stream seed, session seed | uniform `u64` |
//!
//! A draw whose numerical optimum lies within [`BOUND_MARGIN`] of a bound
//! (in unit coordinates) is rejected and redrawn from the same stream, so no
//! member's optimum is on a bound.
//!
//! # The split
//!
//! Fixed by index parity: even indices (0, 2, ..., 38) are the **tuning**
//! half, odd indices (1, 3, ..., 39) the **held-out** half. Defaults are
//! compared on the tuning half only and reported on the held-out half.

use std::fmt;
use std::str::FromStr;

use hilbo_core::space::Space;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha20Rng;

use crate::subject::{DIM, SubjectError, SubjectTraits, VirtualSubject, draw_ideal, uniform};

/// Number of members.
pub const POPULATION_SIZE: usize = 40;
/// Seed of member 0; member `i` uses `POPULATION_SEED + i`.
pub const POPULATION_SEED: u64 = 0x5055_4c41_0000;
/// Smallest distance of an optimum from a bound, in unit coordinates.
pub const BOUND_MARGIN: f64 = 0.03;
/// Seed of member 0 of the mismatched population ([`Population::mismatched`]).
pub const MISMATCHED_SEED: u64 = 0x4d49_534d_0000;

/// Seed of member 0 of the confirmation population
/// ([`Population::confirmation`]).
pub const CONFIRMATION_SEED: u64 = 0x434f_4e46_0000;
/// Seed of member 0 of the fresh population `n` ([`Population::fresh`]):
/// `FRESH_SEED + n * 2^16`, member `i` adding `i`.
pub const FRESH_SEED: u64 = 0x4652_5348_0000_0000;
/// Draws per member before giving up on an interior optimum.
const MAX_DRAWS: usize = 200;

/// The half of the population a member belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Split {
    /// Even indices: defaults are chosen on these.
    Tuning,
    /// Odd indices: defaults are reported on these.
    HeldOut,
}

impl Split {
    /// The half of member `index` (parity).
    pub fn of(index: usize) -> Self {
        if index % 2 == 0 {
            Split::Tuning
        } else {
            Split::HeldOut
        }
    }
}

/// Which members to take.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Subset {
    /// The tuning half.
    Tuning,
    /// The held-out half.
    HeldOut,
    /// Everyone.
    All,
}

impl Subset {
    /// Whether `split` is in the subset.
    pub fn contains(self, split: Split) -> bool {
        match self {
            Subset::All => true,
            Subset::Tuning => split == Split::Tuning,
            Subset::HeldOut => split == Split::HeldOut,
        }
    }
}

/// An unknown subset name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown subject subset {0:?}: use tuning, held-out or all")]
pub struct UnknownSubset(pub String);

impl FromStr for Subset {
    type Err = UnknownSubset;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "tuning" => Ok(Subset::Tuning),
            "held-out" | "heldout" => Ok(Subset::HeldOut),
            "all" => Ok(Subset::All),
            other => Err(UnknownSubset(other.to_string())),
        }
    }
}

impl fmt::Display for Subset {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Subset::Tuning => "tuning",
            Subset::HeldOut => "held-out",
            Subset::All => "all",
        })
    }
}

/// One member of the population.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    /// Index `0..POPULATION_SIZE`.
    pub index: usize,
    /// Its half.
    pub split: Split,
    /// The landscape (with its numerical optimum).
    pub subject: VirtualSubject,
    /// Width sensitivity `sigma` (widths divided by it).
    pub sensitivity: f64,
    /// Per-breath noise (coefficient of variation).
    pub noise_cv: f64,
    /// Respiratory time constant (s).
    pub tau_s: f64,
    /// Seed of the breath stream.
    pub breath_seed: u64,
    /// Seed of the session (exploration design, optimiser).
    pub session_seed: u64,
}

impl Member {
    /// Member `index` of the population on `space`.
    ///
    /// # Errors
    /// [`SubjectError`] if the space cannot hold a subject, or
    /// [`SubjectError::Search`] if no draw has an interior optimum.
    pub fn draw(index: usize, space: &Space) -> Result<Self, SubjectError> {
        Self::draw_with(index, space, POPULATION_SEED, &Self::ideal_ranges())
    }

    /// Member `index` of the confirmation population: the population's
    /// distributions, drawn from another seed ([`CONFIRMATION_SEED`]).
    ///
    /// # Errors
    /// As [`Member::draw`].
    pub fn draw_confirmation(index: usize, space: &Space) -> Result<Self, SubjectError> {
        Self::draw_with(index, space, CONFIRMATION_SEED, &Self::ideal_ranges())
    }

    /// Member `index` of the fresh population `n` ([`Population::fresh`]):
    /// the population's distributions from the seed `FRESH_SEED + n 2^16`.
    ///
    /// # Errors
    /// As [`Member::draw`].
    pub fn draw_fresh(index: usize, n: u32, space: &Space) -> Result<Self, SubjectError> {
        let seed = FRESH_SEED + (u64::from(n) << 16);
        Self::draw_with(index, space, seed, &Self::ideal_ranges())
    }

    /// The ranges of the ideal profile, as fractions of each parameter's
    /// range: 30-85 % for the peak force, 15-85 % for the others.
    fn ideal_ranges() -> [(f64, f64); DIM] {
        let mut inner = [(0.15, 0.85); DIM];
        inner[0] = (0.30, 0.85);
        inner
    }

    /// Member `index` of the mismatched population: the same distributions
    /// except the ideal profile, every ideal in the top 70-85 % of its range
    /// (late, high-force, strongly curved assistance), from another seed
    /// ([`MISMATCHED_SEED`]).
    ///
    /// # Errors
    /// As [`Member::draw`].
    pub fn draw_mismatched(index: usize, space: &Space) -> Result<Self, SubjectError> {
        Self::draw_with(index, space, MISMATCHED_SEED, &[(0.70, 0.85); DIM])
    }

    fn draw_with(
        index: usize,
        space: &Space,
        seed: u64,
        inner: &[(f64, f64); DIM],
    ) -> Result<Self, SubjectError> {
        let mut rng = ChaCha20Rng::seed_from_u64(seed.wrapping_add(index as u64));
        for _ in 0..MAX_DRAWS {
            let m = Self::draw_once(index, space, inner, &mut rng)?;
            if min_bound_distance(m.subject.optimum(), space) >= BOUND_MARGIN {
                return Ok(m);
            }
        }
        Err(SubjectError::Search)
    }

    fn draw_once(
        index: usize,
        space: &Space,
        inner: &[(f64, f64); DIM],
        rng: &mut ChaCha20Rng,
    ) -> Result<Self, SubjectError> {
        let no_assistance_w = uniform(rng, 300.0, 420.0);
        let reduction = uniform(rng, 0.20, 0.35);
        let ideal = draw_ideal(rng, space, inner)?;
        let sensitivity = uniform(rng, 0.75, 1.33);
        let widths = [
            1.0,
            uniform(rng, 8.0, 13.0) / sensitivity,
            uniform(rng, 5.0, 9.0) / sensitivity,
            uniform(rng, 8.0, 14.0) / sensitivity,
            uniform(rng, 0.4, 0.7) / sensitivity,
            uniform(rng, 0.4, 0.7) / sensitivity,
        ];
        let rho_onset_peak = uniform(rng, 0.0, 0.4);
        let rho_peak_offset = uniform(rng, 0.3, 0.6);
        let kappa = uniform(rng, 0.1, 0.4);
        let effort = uniform(rng, 0.02, 0.15);
        let drift_rise_40_min = uniform(rng, -0.01, 0.05);
        let fatigue_tau_s = uniform(rng, 900.0, 3600.0);
        let noise_cv = uniform(rng, 0.10, 0.20);
        let tau_s = uniform(rng, 30.0, 60.0);
        let breath_seed: u64 = rng.random();
        let session_seed: u64 = rng.random();
        let subject = VirtualSubject::from_traits(
            &SubjectTraits {
                seed: breath_seed,
                no_assistance_w,
                reduction,
                ideal,
                widths,
                rho_onset_peak,
                rho_peak_offset,
                kappa,
                effort,
                drift_rise_40_min,
                fatigue_tau_s,
            },
            space,
        )?;
        Ok(Self {
            index,
            split: Split::of(index),
            subject,
            sensitivity,
            noise_cv,
            tau_s,
            breath_seed,
            session_seed,
        })
    }
}

/// The smallest distance of `x` from a bound of `space`, in unit
/// coordinates (0 on a bound, 0.5 at the centre of every range).
pub fn min_bound_distance(x: &[f64], space: &Space) -> f64 {
    x.iter()
        .zip(space.parameters())
        .map(|(v, p)| {
            let u = (v - p.lower()) / p.width();
            u.min(1.0 - u)
        })
        .fold(f64::INFINITY, f64::min)
}

/// The forty members.
#[derive(Debug, Clone, PartialEq)]
pub struct Population {
    members: Vec<Member>,
}

impl Population {
    /// All [`POPULATION_SIZE`] members on `space`.
    ///
    /// # Errors
    /// As [`Member::draw`].
    pub fn new(space: &Space) -> Result<Self, SubjectError> {
        let members = (0..POPULATION_SIZE)
            .map(|i| Member::draw(i, space))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { members })
    }

    /// A deliberately mismatched population of [`POPULATION_SIZE`] members
    /// ([`Member::draw_mismatched`]): people unlike the population's, whose
    /// finished sessions make a misleading prior for its members.
    ///
    /// # Errors
    /// As [`Population::new`].
    pub fn mismatched(space: &Space) -> Result<Self, SubjectError> {
        let members = (0..POPULATION_SIZE)
            .map(|i| Member::draw_mismatched(i, space))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { members })
    }

    /// The confirmation population of [`POPULATION_SIZE`] members
    /// ([`Member::draw_confirmation`]): people drawn like the population's,
    /// from another seed, kept for confirming on people no study has seen
    /// a decision taken on the population's halves.
    ///
    /// # Errors
    /// As [`Population::new`].
    pub fn confirmation(space: &Space) -> Result<Self, SubjectError> {
        let members = (0..POPULATION_SIZE)
            .map(|i| Member::draw_confirmation(i, space))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { members })
    }

    /// The fresh population number `n` of [`POPULATION_SIZE`] members
    /// ([`Member::draw_fresh`]): people drawn like the population's from a
    /// seed of their own, one new set of people for each `n`, so that a
    /// decision can be confirmed once on people no study has looked at
    /// (each `n` is used once, and the number is written with the result).
    ///
    /// # Errors
    /// As [`Population::new`].
    pub fn fresh(n: u32, space: &Space) -> Result<Self, SubjectError> {
        let members = (0..POPULATION_SIZE)
            .map(|i| Member::draw_fresh(i, n, space))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self { members })
    }

    /// Every member, by index.
    pub fn members(&self) -> &[Member] {
        &self.members
    }

    /// The members of `subset`, by index.
    pub fn subset(&self, subset: Subset) -> Vec<&Member> {
        self.members
            .iter()
            .filter(|m| subset.contains(m.split))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hilbo_core::space::Parameter;

    fn space() -> Space {
        Space::new(vec![
            Parameter::new("peak_force", 80.0, 300.0).unwrap(),
            Parameter::new("onset", 0.0, 12.0).unwrap(),
            Parameter::new("peak_timing", 15.0, 35.0).unwrap(),
            Parameter::new("offset_timing", 38.0, 60.0).unwrap(),
            Parameter::new("curvature1", 0.1, 0.9).unwrap(),
            Parameter::new("curvature2", 0.1, 0.9).unwrap(),
        ])
        .unwrap()
    }

    #[test]
    fn forty_members_split_by_parity_with_stated_ranges() {
        let s = space();
        let p = Population::new(&s).unwrap();
        assert_eq!(p.members().len(), 40);
        let tuning = p.subset(Subset::Tuning);
        let held = p.subset(Subset::HeldOut);
        assert_eq!((tuning.len(), held.len()), (20, 20));
        assert!(tuning.iter().all(|m| m.index % 2 == 0));
        assert!(held.iter().all(|m| m.index % 2 == 1));
        assert_eq!(p.subset(Subset::All).len(), 40);
        for m in p.members() {
            let v = &m.subject;
            assert!((0.20..=0.35).contains(&v.reduction()));
            assert!((0.10..=0.20).contains(&m.noise_cv));
            assert!((30.0..=60.0).contains(&m.tau_s));
            assert!((0.02..=0.15).contains(&v.effort()));
            assert!(min_bound_distance(v.optimum(), &s) >= BOUND_MARGIN);
            // The cost at the optimum is (1 - R) C_0 and the share there is 1.
            let c = v.steady_state_cost(v.optimum(), 0.0).unwrap();
            assert!(
                (c - v.optimal_cost()).abs() < 1e-9 * c,
                "member {}",
                m.index
            );
            assert!((v.share_of_reduction(v.optimum()).unwrap() - 1.0).abs() < 1e-12);
            let zero = [0.0, 5.0, 25.0, 45.0, 0.5, 0.5];
            assert!(v.share_of_reduction(&zero).unwrap().abs() < 1e-12);
            // The effort cost moves the optimal force below the ideal one.
            assert!(v.optimum()[0] < v.ideal()[0] - 1.0, "member {}", m.index);
        }
        // The population differs: ideal forces, reductions, noise and tau spread.
        let spread = |f: &dyn Fn(&Member) -> f64| {
            let v: Vec<f64> = p.members().iter().map(f).collect();
            v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - v.iter().copied().fold(f64::INFINITY, f64::min)
        };
        assert!(spread(&|m| m.subject.optimum()[0]) > 80.0);
        assert!(spread(&|m| m.subject.reduction()) > 0.1);
        assert!(spread(&|m| m.noise_cv) > 0.07);
        assert!(spread(&|m| m.tau_s) > 20.0);
        assert!(spread(&|m| m.sensitivity) > 0.5);
    }

    /// The numerical optimum is the minimum: no point of a dense random
    /// sample and no small step from it is cheaper, and the projected
    /// gradient vanishes.
    #[test]
    fn numerical_optimum_is_the_minimum() {
        let s = space();
        let mut rng = ChaCha20Rng::seed_from_u64(99);
        for index in [0, 1, 7, 22, 39] {
            let m = Member::draw(index, &s).unwrap();
            let v = &m.subject;
            let best = v.steady_state_cost(v.optimum(), 0.0).unwrap();
            for _ in 0..20_000 {
                let u: Vec<f64> = (0..DIM).map(|_| rng.random::<f64>()).collect();
                let x = s.from_unit(&u).unwrap();
                assert!(v.steady_state_cost(&x, 0.0).unwrap() > best);
            }
            let u0 = s.to_unit(v.optimum()).unwrap();
            for j in 0..DIM {
                for step in [-1e-2, -1e-3, 1e-3, 1e-2] {
                    let mut u = u0.clone();
                    u[j] += step;
                    let x = s.from_unit(&u).unwrap();
                    let c = v.steady_state_cost(&x, 0.0).unwrap();
                    assert!(c >= best, "member {index}, coordinate {j}, step {step}");
                }
                let h = 1e-5;
                let mut a = u0.clone();
                a[j] += h;
                let mut b = u0.clone();
                b[j] -= h;
                let g = (v.steady_state_cost(&s.from_unit(&a).unwrap(), 0.0).unwrap()
                    - v.steady_state_cost(&s.from_unit(&b).unwrap(), 0.0).unwrap())
                    / (2.0 * h);
                // Per unit range, relative to C_0: flat at the optimum.
                assert!(
                    g.abs() < 1e-3 * v.no_assistance_cost(),
                    "member {index}: gradient {g}"
                );
            }
        }
    }

    #[test]
    fn members_are_deterministic_and_distinct() {
        let s = space();
        assert_eq!(Member::draw(5, &s).unwrap(), Member::draw(5, &s).unwrap());
        let a = Member::draw(5, &s).unwrap();
        let b = Member::draw(6, &s).unwrap();
        assert_ne!(a.subject.optimum(), b.subject.optimum());
        assert_ne!(a.breath_seed, b.breath_seed);
    }

    #[test]
    fn subset_names_parse() {
        assert_eq!("tuning".parse::<Subset>().unwrap(), Subset::Tuning);
        assert_eq!("held-out".parse::<Subset>().unwrap(), Subset::HeldOut);
        assert_eq!("all".parse::<Subset>().unwrap(), Subset::All);
        assert!("half".parse::<Subset>().is_err());
        assert_eq!(Subset::HeldOut.to_string(), "held-out");
    }

    /// The mismatched population's optima sit in the top of every timing
    /// and curvature range, where few of the population's members have
    /// theirs; it is seeded apart from the population.
    #[test]
    fn the_mismatched_population_is_unlike_the_population() {
        let s = space();
        let unit = |m: &Member, j: usize| {
            let p = &s.parameters()[j];
            (m.subject.optimum()[j] - p.lower()) / p.width()
        };
        let mismatched: Vec<Member> = (0..6)
            .map(|i| Member::draw_mismatched(i, &s).unwrap())
            .collect();
        for m in &mismatched {
            for j in 1..DIM {
                assert!(
                    unit(m, j) > 0.6,
                    "member {}, parameter {j}: {}",
                    m.index,
                    unit(m, j)
                );
            }
        }
        let ordinary: Vec<Member> = (0..6).map(|i| Member::draw(i, &s).unwrap()).collect();
        let inside = ordinary
            .iter()
            .filter(|m| (1..DIM).all(|j| unit(m, j) > 0.6))
            .count();
        assert_eq!(inside, 0);
        assert_ne!(mismatched[0].session_seed, ordinary[0].session_seed);
    }

    /// The confirmation population is other people drawn the same way: no
    /// member shares a seed or an optimum with the population's, and the
    /// population's members are unchanged by its existence.
    #[test]
    fn the_confirmation_population_is_other_people_drawn_alike() {
        let s = space();
        let ordinary: Vec<Member> = (0..6).map(|i| Member::draw(i, &s).unwrap()).collect();
        let fresh: Vec<Member> = (0..6)
            .map(|i| Member::draw_confirmation(i, &s).unwrap())
            .collect();
        for (a, b) in ordinary.iter().zip(&fresh) {
            assert_eq!(a.index, b.index);
            assert_eq!(a.split, b.split);
            assert_ne!(a.session_seed, b.session_seed);
            assert_ne!(a.breath_seed, b.breath_seed);
            assert_ne!(a.subject.optimum(), b.subject.optimum());
            // The same distributions: inside their documented ranges.
            assert!((0.10..=0.20).contains(&b.noise_cv), "{}", b.noise_cv);
            assert!((30.0..=60.0).contains(&b.tau_s), "{}", b.tau_s);
            assert!(min_bound_distance(b.subject.optimum(), &s) >= BOUND_MARGIN);
        }
        assert_eq!(
            Member::draw_confirmation(3, &s).unwrap().session_seed,
            fresh[3].session_seed
        );
    }

    /// Each fresh population is other people again: no seed shared with
    /// the population, the confirmation population or another fresh one,
    /// drawn from the same distributions, and the same people for the same
    /// number.
    #[test]
    fn fresh_populations_are_new_people_drawn_alike() {
        let s = space();
        for i in 0..4 {
            let seeds: Vec<u64> = [
                Member::draw(i, &s).unwrap(),
                Member::draw_confirmation(i, &s).unwrap(),
                Member::draw_fresh(i, 1, &s).unwrap(),
                Member::draw_fresh(i, 2, &s).unwrap(),
            ]
            .iter()
            .map(|m| m.session_seed)
            .collect();
            for a in 0..seeds.len() {
                for b in a + 1..seeds.len() {
                    assert_ne!(seeds[a], seeds[b], "member {i}: {a} and {b}");
                }
            }
            let m = Member::draw_fresh(i, 1, &s).unwrap();
            assert_eq!(m.split, Member::draw(i, &s).unwrap().split);
            assert!((0.10..=0.20).contains(&m.noise_cv), "{}", m.noise_cv);
            assert!((30.0..=60.0).contains(&m.tau_s), "{}", m.tau_s);
            assert!(min_bound_distance(m.subject.optimum(), &s) >= BOUND_MARGIN);
            assert_eq!(
                Member::draw_fresh(i, 1, &s).unwrap().breath_seed,
                m.breath_seed
            );
        }
    }
}
