//! Tests of [`super`].

use super::*;
use proptest::prelude::*;

fn rosenbrock(x: &[f64], g: &mut [f64]) -> f64 {
    let (a, b) = (x[0], x[1]);
    g[0] = -2.0 * (1.0 - a) - 400.0 * a * (b - a * a);
    g[1] = 200.0 * (b - a * a);
    (1.0 - a).powi(2) + 100.0 * (b - a * a).powi(2)
}

#[test]
fn rosenbrock_converges_to_one_one() {
    let m = minimize_box(
        rosenbrock,
        &[-1.2, 1.0],
        &[-5.0, -5.0],
        &[5.0, 5.0],
        &LbfgsbConfig::default(),
    )
    .unwrap();
    assert!(m.converged, "{m:?}");
    assert!(
        (m.x[0] - 1.0).abs() < 1e-5 && (m.x[1] - 1.0).abs() < 1e-5,
        "{m:?}"
    );
    assert!(m.value < 1e-10);
    assert!(m.iterations < 100, "{m:?}");
}

#[test]
fn rosenbrock_with_infinite_bounds() {
    let inf = f64::INFINITY;
    let m = minimize_box(
        rosenbrock,
        &[-1.2, 1.0],
        &[-inf, -inf],
        &[inf, inf],
        &LbfgsbConfig::default(),
    )
    .unwrap();
    assert!(
        (m.x[0] - 1.0).abs() < 1e-5 && (m.x[1] - 1.0).abs() < 1e-5,
        "{m:?}"
    );
}

#[test]
fn rosenbrock_high_dimensional() {
    // Extended Rosenbrock in 10 dimensions.
    let n = 10;
    let f = |x: &[f64], g: &mut [f64]| {
        g.iter_mut().for_each(|v| *v = 0.0);
        let mut v = 0.0;
        for i in 0..n - 1 {
            let t = x[i + 1] - x[i] * x[i];
            v += 100.0 * t * t + (1.0 - x[i]).powi(2);
            g[i] += -400.0 * x[i] * t - 2.0 * (1.0 - x[i]);
            g[i + 1] += 200.0 * t;
        }
        v
    };
    let cfg = LbfgsbConfig {
        max_iterations: 1000,
        max_evaluations: 5000,
        ..LbfgsbConfig::default()
    };
    let m = minimize_box(f, &vec![-1.0; n], &vec![-3.0; n], &vec![3.0; n], &cfg).unwrap();
    for xi in &m.x {
        assert!((xi - 1.0).abs() < 1e-4, "{m:?}");
    }
}

/// f = 0.5 (x - c)' A (x - c) with A positive definite and coupled.
fn quadratic(x: &[f64], g: &mut [f64]) -> f64 {
    let a = [[3.0, 1.0, 0.5], [1.0, 2.0, 0.3], [0.5, 0.3, 1.5]];
    let c = [2.0, -1.5, 0.4];
    let r: Vec<f64> = (0..3).map(|i| x[i] - c[i]).collect();
    let mut v = 0.0;
    for i in 0..3 {
        g[i] = (0..3).map(|j| a[i][j] * r[j]).sum();
        v += 0.5 * r[i] * g[i];
    }
    v
}

#[test]
fn quadratic_outside_box_ends_on_face_with_kkt() {
    let lower = [0.0, 0.0, 0.0];
    let upper = [1.0, 1.0, 1.0];
    let m = minimize_box(
        quadratic,
        &[0.5, 0.5, 0.5],
        &lower,
        &upper,
        &LbfgsbConfig::default(),
    )
    .unwrap();
    assert!(m.converged, "{m:?}");
    let mut g = [0.0; 3];
    quadratic(&m.x, &mut g);
    let tol = 1e-6;
    for i in 0..3 {
        assert!(m.x[i] >= lower[i] && m.x[i] <= upper[i]);
        if m.x[i] <= lower[i] {
            assert!(g[i] >= -tol, "i={i} g={g:?} x={:?}", m.x);
        } else if m.x[i] >= upper[i] {
            assert!(g[i] <= tol, "i={i} g={g:?} x={:?}", m.x);
        } else {
            assert!(g[i].abs() <= tol, "i={i} g={g:?} x={:?}", m.x);
        }
    }
    // c = (2, -1.5, 0.4): x0 on its upper face, x1 on its lower face.
    assert!(
        (m.x[0] - 1.0).abs() < 1e-12 && m.x[1].abs() < 1e-12,
        "{:?}",
        m.x
    );
    // Interior x2 solves a[2][0](x0-c0) + a[2][1](x1-c1) + a[2][2](x2-c2) = 0.
    let x2 = 0.4 - (0.5 * (1.0 - 2.0) + 0.3 * (0.0 + 1.5)) / 1.5;
    assert!((m.x[2] - x2).abs() < 1e-6, "{:?} vs {x2}", m.x);
}

#[test]
fn nan_region_is_backtracked() {
    // Minimum of the smooth part at (2, 2), but f is NaN where x + y > 3.
    let f = |x: &[f64], g: &mut [f64]| {
        if x[0] + x[1] > 3.0 {
            g[0] = f64::NAN;
            g[1] = f64::NAN;
            return f64::NAN;
        }
        g[0] = 2.0 * (x[0] - 2.0);
        g[1] = 2.0 * (x[1] - 2.0);
        (x[0] - 2.0).powi(2) + (x[1] - 2.0).powi(2)
    };
    let m = minimize_box(
        f,
        &[0.0, 0.0],
        &[-5.0, -5.0],
        &[5.0, 5.0],
        &LbfgsbConfig::default(),
    )
    .unwrap();
    assert!(m.value.is_finite());
    assert!(m.x[0] + m.x[1] <= 3.0);
    // The best feasible value is 0.5 at (1.5, 1.5).
    assert!(m.value < 0.55, "{m:?}");
}

#[test]
fn errors_name_the_problem() {
    let cfg = LbfgsbConfig::default();
    let f = |_: &[f64], _: &mut [f64]| 0.0;
    assert!(matches!(
        minimize_box(f, &[0.0, 0.0], &[0.0], &[1.0, 1.0], &cfg),
        Err(OptimError::LengthMismatch {
            name: "lower",
            expected: 2,
            found: 1
        })
    ));
    assert!(matches!(
        minimize_box(f, &[0.0, 0.0], &[0.0, 0.0], &[1.0], &cfg),
        Err(OptimError::LengthMismatch { name: "upper", .. })
    ));
    assert!(matches!(
        minimize_box(f, &[0.0, 0.0], &[0.0, 2.0], &[1.0, 1.0], &cfg),
        Err(OptimError::InvalidBounds { index: 1, .. })
    ));
    assert!(matches!(
        minimize_box(f, &[0.0], &[f64::NAN], &[1.0], &cfg),
        Err(OptimError::InvalidBounds { index: 0, .. })
    ));
    let inf = f64::INFINITY;
    assert!(matches!(
        minimize_box(f, &[0.0, f64::NAN], &[-inf, -inf], &[inf, inf], &cfg),
        Err(OptimError::NonFiniteInitialPoint { index: 1, .. })
    ));
    let nan_f = |_: &[f64], _: &mut [f64]| f64::NAN;
    assert!(matches!(
        minimize_box(nan_f, &[0.0], &[0.0], &[1.0], &cfg),
        Err(OptimError::NonFiniteStart { .. })
    ));
    let nan_g = |_: &[f64], g: &mut [f64]| {
        g[0] = f64::INFINITY;
        1.0
    };
    assert!(matches!(
        minimize_box(nan_g, &[0.0], &[0.0], &[1.0], &cfg),
        Err(OptimError::NonFiniteStart {
            gradient_index: Some(0),
            ..
        })
    ));
    let bad = LbfgsbConfig {
        memory: 0,
        ..LbfgsbConfig::default()
    };
    assert!(matches!(
        minimize_box(f, &[0.0], &[0.0], &[1.0], &bad),
        Err(OptimError::InvalidConfig {
            field: "memory",
            ..
        })
    ));
}

#[test]
fn start_outside_box_is_projected() {
    let m = minimize_box(
        |x, g| {
            g[0] = 2.0 * x[0];
            x[0] * x[0]
        },
        &[7.0],
        &[1.0],
        &[2.0],
        &LbfgsbConfig::default(),
    )
    .unwrap();
    assert!((m.x[0] - 1.0).abs() < 1e-15 && m.converged);
}

#[test]
fn empty_problem() {
    let m = minimize_box(|_, _| 3.0, &[], &[], &[], &LbfgsbConfig::default()).unwrap();
    assert!(m.x.is_empty() && (m.value - 3.0).abs() < 1e-15 && m.converged);
}

/// A smooth multimodal test function with a NaN region.
fn wavy(x: &[f64], g: &mut [f64], centre: &[f64]) -> f64 {
    let mut v = 0.0;
    let mut r2 = 0.0;
    for i in 0..x.len() {
        let r = x[i] - centre[i];
        r2 += r * r;
        v += r * r + 0.3 * (3.0 * x[i]).sin();
        g[i] = 2.0 * r + 0.9 * (3.0 * x[i]).cos();
    }
    if r2 > 40.0 {
        g.iter_mut().for_each(|v| *v = f64::NAN);
        return f64::NAN;
    }
    v
}

proptest! {
    #[test]
    fn result_inside_box_and_no_worse_than_start(
        dims in 1usize..6,
        seed in proptest::collection::vec(-3.0f64..3.0, 18),
    ) {
        let lower: Vec<f64> = (0..dims).map(|i| seed[i] - 1.0).collect();
        let upper: Vec<f64> = (0..dims).map(|i| seed[i] + 0.5 + seed[6 + i].abs()).collect();
        let x0: Vec<f64> = (0..dims).map(|i| seed[12 + i]).collect();
        let centre: Vec<f64> = (0..dims).map(|i| seed[6 + i] * 1.5).collect();
        let mut g0 = vec![0.0; dims];
        let start: Vec<f64> = (0..dims).map(|i| x0[i].clamp(lower[i], upper[i])).collect();
        let f0 = wavy(&start, &mut g0, &centre);
        prop_assume!(f0.is_finite());
        let m = minimize_box(|x, g| wavy(x, g, &centre), &x0, &lower, &upper,
                             &LbfgsbConfig::default()).unwrap();
        for i in 0..dims {
            prop_assert!(m.x[i] >= lower[i] && m.x[i] <= upper[i]);
        }
        prop_assert!(m.value <= f0);
        let mut g = vec![0.0; dims];
        let v = wavy(&m.x, &mut g, &centre);
        prop_assert!((v - m.value).abs() <= 1e-12 * v.abs().max(1.0));
    }
}
