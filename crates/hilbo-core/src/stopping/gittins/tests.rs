//! Tests of [`super`].

use super::*;
use proptest::prelude::*;

fn spec(discount: f64) -> GittinsSpec {
    GittinsParams::new(discount).check().unwrap()
}

/// Gittins and Jones (1979) / Gittins (1989), Bernoulli bandit, uniform
/// prior, as listed in DESIGN.md section 5.
#[test]
fn published_values() {
    let s = spec(0.9);
    let table = s.table(4).unwrap();
    for (a, b, nu) in [
        (1, 1, 0.7029),
        (2, 1, 0.8001),
        (3, 1, 0.8452),
        (1, 2, 0.5001),
        (2, 2, 0.6346),
        (1, 3, 0.3796),
        (3, 3, 0.6010),
    ] {
        let got = table.index(a - 1, b - 1).unwrap();
        assert!((got - nu).abs() < 1e-4, "({a}, {b}): {got} vs {nu}");
        let single = s.index(a - 1, b - 1).unwrap();
        assert!((single - nu).abs() < 1e-4, "({a}, {b}): {single} vs {nu}");
    }
    let got = spec(0.99).index(0, 0).unwrap();
    assert!((got - 0.8699).abs() < 1e-4, "{got}");
}

/// Independent values: a separate calibration by bisection and a
/// restart-in-state fixed point (Katehakis and Veinott 1987) solved by
/// the secant method, both with truncation depth giving lambda^d < 1e-12;
/// the two agreed to 1e-14.
const REFERENCE: &[(f64, f64, f64, f64)] = &[
    (0.9, 1.0, 1.0, 0.7028891938),
    (0.9, 2.0, 1.0, 0.8000562828),
    (0.9, 3.0, 1.0, 0.8451957750),
    (0.9, 1.0, 2.0, 0.5001287850),
    (0.9, 2.0, 2.0, 0.6346330180),
    (0.9, 1.0, 3.0, 0.3796283381),
    (0.9, 3.0, 3.0, 0.6009986684),
    (0.99, 1.0, 1.0, 0.8698599944),
    (0.5, 1.0, 1.0, 0.5590188346),
    (0.5, 3.0, 2.0, 0.6288999921),
    (0.7, 1.0, 1.0, 0.6045957711),
    (0.7, 2.0, 5.0, 0.3236984605),
    (0.7, 6.0, 3.0, 0.6969765007),
    (0.95, 1.0, 1.0, 0.7614336343),
    (0.95, 4.0, 7.0, 0.4528231040),
    (0.95, 10.0, 2.0, 0.8838089569),
    (1.0 - 1.0 / 45.0, 1.0, 1.0, 0.8213262763),
    (1.0 - 1.0 / 45.0, 23.0, 23.0, 0.5388252909),
    (1.0 - 1.0 / 45.0, 2.0, 1.0, 0.8777944703),
    (1.0 - 1.0 / 45.0, 12.0, 30.0, 0.3249069988),
    (0.9, 0.5, 0.5, 0.7733810094),
    (0.8, 2.5, 1.5, 0.7068108235),
];

#[test]
fn independent_reference_values_within_tolerance() {
    for &(discount, a, b, nu) in REFERENCE {
        for tol in [1e-6, 1e-9] {
            let s = GittinsParams::new(discount)
                .with_prior(a, b)
                .with_tolerance(tol)
                .check()
                .unwrap();
            let got = s.index(0, 0).unwrap();
            // One-sided: never above the exact value, at most tol below
            // (reference values carry 5e-11 of rounding).
            assert!(
                got <= nu + 1e-10 && got >= nu - tol - 1e-10,
                "discount {discount} ({a}, {b}) tol {tol}: {got} vs {nu}"
            );
        }
    }
}

#[test]
fn table_matches_single_calibrations() {
    let s = GittinsParams::new(0.95)
        .with_prior(2.0, 3.0)
        .check()
        .unwrap();
    let table = s.table(6).unwrap();
    assert_eq!(table.len(), 28);
    assert_eq!(table.entries().count(), 28);
    for e in table.entries() {
        let single = s.index(e.successes, e.failures).unwrap();
        assert!(
            (single - e.index).abs() <= s.tolerance(),
            "{e:?} vs {single}"
        );
        assert!((e.alpha - 2.0 - e.successes as f64).abs() < 1e-12);
    }
    assert_eq!(table.get(7, 0), None);
    assert!(matches!(
        table.index(3, 4),
        Err(GittinsError::OutsideTable { horizon: 6, .. })
    ));
    // The reference values at 0.95 from a Beta(1, 1) prior.
    let t = spec(0.95).table(11).unwrap();
    assert!((t.index(3, 6).unwrap() - 0.4528231040).abs() < 1e-6);
    assert!((t.index(9, 1).unwrap() - 0.8838089569).abs() < 1e-6);
}

/// The table a rule with N = 45 uses, against the independent values.
#[test]
fn table_for_45_measurements() {
    let s = spec(1.0 - 1.0 / 45.0);
    let t = s.table(45).unwrap();
    assert_eq!(t.len(), 46 * 47 / 2);
    for (succ, fail, nu) in [
        (0, 0, 0.8213262763),
        (1, 0, 0.8777944703),
        (22, 22, 0.5388252909),
        (11, 29, 0.3249069988),
    ] {
        let got = t.index(succ, fail).unwrap();
        assert!(
            got <= nu + 1e-10 && got >= nu - 1e-6 - 1e-10,
            "({succ}, {fail}): {got}"
        );
    }
}

#[test]
fn index_lies_between_mean_and_one() {
    let t = spec(0.97).table(20).unwrap();
    for e in t.entries() {
        let p = e.alpha / (e.alpha + e.beta);
        assert!(e.index >= p - 1e-12 && e.index <= 1.0, "{e:?}");
    }
}

#[test]
fn depth_meets_the_stated_bound() {
    let s = spec(1.0 - 1.0 / 45.0);
    let d = s.depth_for(2.0).unwrap();
    assert!(s.truncation_bound(2.0, d) <= 0.5e-6);
    assert!(s.truncation_bound(2.0, d - 1) > 0.5e-6);
    // Deeper states need less depth.
    assert!(s.depth_for(47.0).unwrap() <= d);
}

#[test]
fn rejects_bad_settings() {
    assert_eq!(
        GittinsParams::new(1.0).check(),
        Err(GittinsError::Discount(1.0))
    );
    assert!(matches!(
        GittinsParams::new(0.0).check(),
        Err(GittinsError::Discount(_))
    ));
    assert!(matches!(
        GittinsParams::new(f64::NAN).check(),
        Err(GittinsError::Discount(_))
    ));
    assert!(matches!(
        GittinsParams::new(0.9).with_prior(0.0, 1.0).check(),
        Err(GittinsError::Prior { name: "alpha", .. })
    ));
    assert!(matches!(
        GittinsParams::new(0.9).with_prior(1.0, -2.0).check(),
        Err(GittinsError::Prior { name: "beta", .. })
    ));
    assert!(matches!(
        GittinsParams::new(0.9).with_tolerance(0.5).check(),
        Err(GittinsError::Tolerance(_))
    ));
    assert!(matches!(
        GittinsParams::new(0.99999).check(),
        Err(GittinsError::TooDeep { .. })
    ));
    assert_eq!(spec(0.9).table(0), Err(GittinsError::Horizon));
    let msg = GittinsError::Discount(1.5).to_string();
    assert!(msg.contains("(0, 1)") && msg.contains("1.5"), "{msg}");
}

#[test]
fn cache_shares_tables() {
    let cache = GittinsCache::new();
    let s = spec(0.9);
    let t1 = cache.table(&s, 5).unwrap();
    let t2 = cache.table(&s, 5).unwrap();
    assert!(Arc::ptr_eq(&t1, &t2));
    let t3 = cache.table(&s, 8).unwrap();
    assert_eq!(t3.horizon(), 8);
    assert!(Arc::ptr_eq(&t3, &cache.table(&s, 2).unwrap()));
    let other = GittinsParams::new(0.9)
        .with_tolerance(1e-8)
        .check()
        .unwrap();
    let t4 = cache.table(&other, 5).unwrap();
    assert!(!Arc::ptr_eq(&t1, &t4));
    assert_eq!(cache.len(), 2);
    // Shared between threads.
    let cache = Arc::new(cache);
    let handles: Vec<_> = (0..4)
        .map(|_| {
            let c = Arc::clone(&cache);
            std::thread::spawn(move || c.table(&s, 8).map(|t| t.get(1, 1)))
        })
        .collect();
    for h in handles {
        assert_eq!(h.join().unwrap().unwrap(), t3.get(1, 1));
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    /// The index rises with successes and falls with failures.
    #[test]
    fn index_monotone(
        discount in 0.5f64..0.97,
        alpha in 0.2f64..5.0,
        beta in 0.2f64..5.0,
    ) {
        let s = GittinsParams::new(discount).with_prior(alpha, beta).check().unwrap();
        let t = s.table(8).unwrap();
        let tol = s.tolerance();
        for level in 0..8 {
            for succ in 0..=level {
                let fail = level - succ;
                let here = t.get(succ, fail).unwrap();
                prop_assert!(t.get(succ + 1, fail).unwrap() > here - tol);
                prop_assert!(t.get(succ, fail + 1).unwrap() < here + tol);
                // And strictly, beyond the tolerance, two steps apart.
                if level + 2 <= 8 {
                    prop_assert!(t.get(succ + 2, fail).unwrap() > here + tol);
                    prop_assert!(t.get(succ, fail + 2).unwrap() < here - tol);
                }
            }
        }
    }
}

/// The table of the public path (parallel with the `parallel` feature)
/// is bit for bit that of the sequential path.
#[test]
fn parallel_and_sequential_tables_agree_bitwise() {
    for (params, horizon) in [
        (GittinsParams::new(0.9), 40),
        (GittinsParams::new(0.98).with_prior(0.7, 2.5), 25),
        (GittinsParams::new(0.95).with_tolerance(1e-8), 30),
    ] {
        let spec = params.check().unwrap();
        let public = GittinsTable::compute(spec, horizon).unwrap();
        let sequential =
            GittinsTable::compute_with(spec, horizon, calibrate_row_sequential).unwrap();
        let bits = |t: &GittinsTable| t.values.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&public), bits(&sequential), "{params:?}");
        assert_eq!(public.newton_steps, sequential.newton_steps);
        assert_eq!(public.max_depth, sequential.max_depth);
    }
}
