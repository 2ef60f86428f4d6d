//! Tests of [`super`].

use super::*;
use hilbo_core::space::Parameter;
use proptest::prelude::*;

pub(crate) fn space() -> Space {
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

fn subject(seed: u64) -> VirtualSubject {
    VirtualSubject::new(seed, &space()).unwrap()
}

fn zero_force() -> [f64; DIM] {
    [0.0, 6.0, 25.0, 49.0, 0.5, 0.5]
}

#[test]
fn optimum_inside_bounds_with_stated_reduction() {
    let s = space();
    for seed in 0..200 {
        let v = subject(seed);
        let x = v.optimum();
        assert!(s.check(x).is_ok(), "seed {seed}: {x:?}");
        assert!(x[ONSET] + 5.0 < x[PEAK] && x[PEAK] < x[OFFSET] - 5.0);
        assert!((0.20..=0.35).contains(&v.reduction()));
        assert!((300.0..=420.0).contains(&v.no_assistance_cost()));
        let best = v.steady_state_cost(x, 0.0).unwrap();
        let off = v.steady_state_cost(&zero_force(), 0.0).unwrap();
        assert!((off - v.no_assistance_cost()).abs() < 1e-9);
        assert!((best - v.optimal_cost()).abs() < 1e-9);
        assert!((1.0 - best / off - v.reduction()).abs() < 1e-12);
    }
}

#[test]
fn zero_force_ignores_timing() {
    let v = subject(3);
    let a = v
        .steady_state_cost(&[0.0, 0.0, 15.0, 38.0, 0.1, 0.9], 0.0)
        .unwrap();
    let b = v
        .steady_state_cost(&[0.0, 12.0, 35.0, 60.0, 0.9, 0.1], 0.0)
        .unwrap();
    assert!((a - b).abs() < 1e-12 && (a - v.no_assistance_cost()).abs() < 1e-12);
}

#[test]
fn optimum_beats_random_settings() {
    use rand::Rng;
    let s = space();
    for seed in [1, 2, 3] {
        let v = subject(seed);
        let best = v.optimal_cost();
        let mut rng = ChaCha20Rng::seed_from_u64(100 + seed);
        for _ in 0..20_000 {
            let u: Vec<f64> = (0..DIM).map(|_| rng.random::<f64>()).collect();
            let x = s.from_unit(&u).unwrap();
            let c = v.steady_state_cost(&x, 0.0).unwrap();
            assert!(c > best, "seed {seed}: {x:?} gives {c} <= {best}");
        }
    }
}

#[test]
fn timing_matters_more_at_high_force() {
    let v = subject(11);
    let x = v.optimum().to_vec();
    // (cost increase from a 4 % later peak, fraction of the benefit lost)
    let shift = |force: f64| {
        let mut a = x.clone();
        a[FORCE] = force;
        let mut b = a.clone();
        b[PEAK] += 4.0;
        let ca = v.steady_state_cost(&a, 0.0).unwrap();
        let cb = v.steady_state_cost(&b, 0.0).unwrap();
        let lost = 1.0 - v.benefit(&b).unwrap() / v.benefit(&a).unwrap();
        (cb - ca, lost)
    };
    let (low, low_lost) = shift(0.5 * x[FORCE]);
    let (high, high_lost) = shift(x[FORCE]);
    assert!(low > 0.0 && high > 1.5 * low, "low {low}, high {high}");
    assert!(high_lost > 1.1 * low_lost, "lost {low_lost} vs {high_lost}");
}

#[test]
fn drift_is_a_few_percent_over_forty_minutes() {
    for seed in 0..50 {
        let v = subject(seed);
        assert_eq!(v.drift(0.0).unwrap(), 1.0);
        let rise = v.drift(2400.0).unwrap() - 1.0;
        assert!((0.02 - 1e-12..=0.05 + 1e-12).contains(&rise), "{rise}");
        assert!(v.drift(1200.0).unwrap() < v.drift(2400.0).unwrap());
        let x = v.optimum();
        let ratio = v.steady_state_cost(x, 2400.0).unwrap() / v.steady_state_cost(x, 0.0).unwrap();
        assert!((ratio - 1.0 - rise).abs() < 1e-12);
    }
}

#[test]
fn deterministic_per_seed_and_seeds_differ() {
    assert_eq!(subject(42), subject(42));
    let x = [200.0, 5.0, 25.0, 45.0, 0.5, 0.5];
    assert_eq!(
        subject(42).steady_state_cost(&x, 600.0).unwrap().to_bits(),
        subject(42).steady_state_cost(&x, 600.0).unwrap().to_bits()
    );
    let optima: Vec<Vec<f64>> = (0..20).map(|s| subject(s).optimum().to_vec()).collect();
    for i in 0..optima.len() {
        for j in 0..i {
            let dist: f64 = optima[i]
                .iter()
                .zip(&optima[j])
                .zip(space().parameters())
                .map(|((a, b), p)| ((a - b) / p.width()).powi(2))
                .sum::<f64>()
                .sqrt();
            assert!(dist > 1e-3, "seeds {i} and {j} share an optimum");
        }
    }
}

#[test]
fn bad_inputs_are_errors() {
    let v = subject(0);
    let x = v.optimum().to_vec();
    assert_eq!(
        v.steady_state_cost(&x[..5], 0.0),
        Err(SubjectError::WrongDimension(5))
    );
    assert!(matches!(
        v.steady_state_cost(&[f64::NAN, 1.0, 20.0, 40.0, 0.5, 0.5], 0.0),
        Err(SubjectError::NonFiniteSetting { index: 0, .. })
    ));
    assert_eq!(
        v.steady_state_cost(&[-1.0, 1.0, 20.0, 40.0, 0.5, 0.5], 0.0),
        Err(SubjectError::NegativeForce(-1.0))
    );
    assert_eq!(
        v.steady_state_cost(&x, -1.0),
        Err(SubjectError::BadTime(-1.0))
    );
    assert!(matches!(
        v.steady_state_cost(&x, f64::INFINITY),
        Err(SubjectError::BadTime(_))
    ));
    let small = Space::unit_cube(3);
    assert_eq!(
        VirtualSubject::new(0, &small),
        Err(SubjectError::WrongSpaceDimension(3))
    );
    let overlapping = Space::new(vec![
        Parameter::new("f", 80.0, 300.0).unwrap(),
        Parameter::new("on", 30.0, 40.0).unwrap(),
        Parameter::new("pk", 10.0, 20.0).unwrap(),
        Parameter::new("off", 0.0, 10.0).unwrap(),
        Parameter::new("c1", 0.0, 1.0).unwrap(),
        Parameter::new("c2", 0.0, 1.0).unwrap(),
    ])
    .unwrap();
    assert!(matches!(
        VirtualSubject::new(0, &overlapping),
        Err(SubjectError::NoOrderedOptimum { .. })
    ));
}

fn traits(effort: f64) -> SubjectTraits {
    SubjectTraits {
        seed: 4,
        no_assistance_w: 350.0,
        reduction: 0.3,
        ideal: [200.0, 4.0, 24.0, 47.0, 0.4, 0.6],
        widths: [1.0, 10.0, 7.0, 11.0, 0.5, 0.55],
        rho_onset_peak: 0.2,
        rho_peak_offset: 0.45,
        kappa: 0.3,
        effort,
        drift_rise_40_min: 0.03,
        fatigue_tau_s: 1800.0,
    }
}

/// With an effort cost the optimum is at the ideal timings and curvatures
/// and at the force `f F*` solving `exp(2 (1 - f)) (1 - f) = eta` (the
/// stationary point of `f^2 exp(2 (1 - f)) - eta f^2` on the ideal
/// timing, where `h = 1`); the numerical search finds it, and the cost
/// there is `(1 - R) C_0`.
#[test]
fn numerical_optimum_matches_the_force_equation() {
    for eta in [0.05, 0.15, 0.3] {
        let v = VirtualSubject::from_traits(&traits(eta), &space()).unwrap();
        let (mut lo, mut hi) = (0.0, 1.0);
        for _ in 0..100 {
            let f: f64 = 0.5 * (lo + hi);
            if (2.0 * (1.0 - f)).exp() * (1.0 - f) > eta {
                lo = f;
            } else {
                hi = f;
            }
        }
        let f = 0.5 * (lo + hi);
        let x = v.optimum();
        assert!(
            (x[FORCE] - 200.0 * f).abs() < 0.05,
            "eta {eta}: {} vs {}",
            x[FORCE],
            200.0 * f
        );
        for j in 1..DIM {
            let w = space().parameters()[j].width();
            assert!(
                (x[j] - v.ideal()[j]).abs() < 1e-4 * w,
                "eta {eta}, {j}: {x:?}"
            );
        }
        let c = v.steady_state_cost(x, 0.0).unwrap();
        assert!((c - v.optimal_cost()).abs() < 1e-9 * c);
        assert!((v.share_of_reduction(x).unwrap() - 1.0).abs() < 1e-12);
        let mut ideal = v.ideal().to_vec();
        ideal[FORCE] = 200.0;
        assert!(v.steady_state_cost(&ideal, 0.0).unwrap() > c);
    }
    // Without effort the traits give the ideal profile exactly.
    let v = VirtualSubject::from_traits(&traits(0.0), &space()).unwrap();
    assert_eq!(v.optimum(), v.ideal());
    assert_eq!(v.reduction(), 0.3);
}

#[test]
fn bad_traits_are_named() {
    let mut t = traits(0.1);
    t.reduction = 1.2;
    assert!(matches!(
        VirtualSubject::from_traits(&t, &space()),
        Err(SubjectError::BadTrait {
            field: "reduction",
            ..
        })
    ));
    let mut t = traits(0.1);
    t.ideal[2] = 50.0;
    assert!(matches!(
        VirtualSubject::from_traits(&t, &space()),
        Err(SubjectError::BadTrait {
            field: "ideal peak timing",
            ..
        })
    ));
    let mut t = traits(0.1);
    t.rho_peak_offset = 0.99;
    t.rho_onset_peak = 0.5;
    assert!(VirtualSubject::from_traits(&t, &space()).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    /// Smooth: central-difference gradients are bounded and agree between
    /// step h and h/2 (the error of a C^3 function shrinks as h^2), and
    /// second differences are bounded.
    #[test]
    fn smooth(seed in 0u64..50, u in proptest::collection::vec(0.0..=1.0f64, DIM), t in 0.0..3000.0f64) {
        let v = subject(seed);
        let s = space();
        let x = s.from_unit(&u).unwrap();
        let f = |y: &[f64]| v.steady_state_cost(y, t).unwrap();
        let fx = f(&x);
        for (j, p) in s.parameters().iter().enumerate() {
            let h = 1e-3 * p.width();
            let at = |step: f64| {
                let mut y = x.clone();
                y[j] += step;
                f(&y)
            };
            let g1 = (at(h) - at(-h)) / (2.0 * h);
            let g2 = (at(h / 2.0) - at(-h / 2.0)) / h;
            let second = (at(h) - 2.0 * fx + at(-h)) / (h * h);
            // Per unit of the parameter's range: bounded by a few C_0.
            prop_assert!((g1 * p.width()).abs() < 5.0 * v.no_assistance_cost(), "gradient {}", g1);
            prop_assert!(((g1 - g2) * p.width()).abs() < 1e-3 * v.no_assistance_cost(), "{} vs {}", g1, g2);
            prop_assert!((second * p.width() * p.width()).abs() < 50.0 * v.no_assistance_cost(), "second {}", second);
        }
    }
}
