//! Tests of [`super`].

use super::*;

#[test]
fn weights_sum_to_one_for_many_settings() {
    for &(alpha, beta, kappa) in &[
        (1.0, 2.0, 0.0),
        (1e-3, 2.0, 0.0),
        (0.5, 2.0, -1.0),
        (1.0, 0.0, 3.0),
    ] {
        let pts = MerweScaledSigmaPoints::new(alpha, beta, kappa).unwrap();
        for n in 1..=9 {
            if n as f64 + kappa <= 0.0 {
                continue;
            }
            let w = pts.weights(n).unwrap();
            let sm: f64 = (0..w.count()).map(|i| w.mean(i)).sum();
            assert!((sm - 1.0).abs() < 1e-9, "{alpha} {kappa} {n}: {sm}");
            // covariance weights sum to 1 + (1 - alpha^2 + beta)
            let sc: f64 = (0..w.count()).map(|i| w.covariance(i)).sum();
            assert!((sc - (2.0 - alpha * alpha + beta)).abs() < 1e-6 * sc.abs().max(1.0));
        }
    }
    assert!(MerweScaledSigmaPoints::new(0.0, 2.0, 0.0).is_err());
    assert!(MerweScaledSigmaPoints::default().weights(0).is_err());
    let p = MerweScaledSigmaPoints::new(1.0, 2.0, -3.0).unwrap();
    assert!(p.weights(3).is_err());
}

#[test]
fn unscented_transform_is_exact_for_linear_maps() {
    // predict through a linear F must give A x, A P A^T + Q.
    let a = [[1.0, 0.5], [-0.2, 0.9]];
    let p0 = [[2.0, 0.3], [0.3, 1.0]];
    let q = [[0.1, 0.0], [0.0, 0.2]];
    let mut ukf = UnscentedKalmanFilter::new([1.0, -2.0], p0, Default::default()).unwrap();
    ukf.predict(
        |x| {
            [
                a[0][0] * x[0] + a[0][1] * x[1],
                a[1][0] * x[0] + a[1][1] * x[1],
            ]
        },
        &q,
    )
    .unwrap();
    let xe = [1.0 - 1.0, -0.2 - 1.8];
    for i in 0..2 {
        assert!((ukf.state()[i] - xe[i]).abs() < 1e-12);
        for j in 0..2 {
            let mut ape = q[i][j];
            for k in 0..2 {
                for l in 0..2 {
                    ape += a[i][k] * p0[k][l] * a[j][l];
                }
            }
            assert!((ukf.covariance()[i][j] - ape).abs() < 1e-12);
        }
    }
}

/// A textbook linear Kalman filter for `x' = x + v`, `z = H_t x + w`.
fn linear_kf(
    x: &mut [f64; 2],
    p: &mut [[f64; 2]; 2],
    q: &[[f64; 2]; 2],
    h: [f64; 2],
    r: f64,
    z: f64,
) -> f64 {
    for a in 0..2 {
        for b in 0..2 {
            p[a][b] += q[a][b];
        }
    }
    let ph = [
        p[0][0] * h[0] + p[0][1] * h[1],
        p[1][0] * h[0] + p[1][1] * h[1],
    ];
    let s = h[0] * ph[0] + h[1] * ph[1] + r;
    let k = [ph[0] / s, ph[1] / s];
    let y = z - (h[0] * x[0] + h[1] * x[1]);
    for a in 0..2 {
        x[a] += k[a] * y;
        for b in 0..2 {
            p[a][b] -= k[a] * s * k[b];
        }
    }
    -0.5 * ((2.0 * std::f64::consts::PI * s).ln() + y * y / s)
}

#[test]
fn linear_model_equals_the_kalman_filter_in_both_forms() {
    // State [c, c0] of the fixed-tau first-order response: H_t is linear.
    let q = [[1.0, 0.2], [0.2, 0.5]];
    let r = 400.0;
    let x0 = [350.0, 300.0];
    let p0 = [[900.0, 10.0], [10.0, 100.0]];
    let data = [
        (0.0, 305.0),
        (2.5, 290.0),
        (5.0, 320.0),
        (7.4, 333.0),
        (60.0, 371.0),
        (90.0, 380.0),
    ];
    for points in [
        MerweScaledSigmaPoints::default(),
        MerweScaledSigmaPoints::new(0.5, 2.0, 1.0).unwrap(),
    ] {
        let (mut x, mut p) = (x0, p0);
        let mut add = UnscentedKalmanFilter::new(x0, p0, points).unwrap();
        let mut aug = AugmentedUkf::<2, 2>::new(x0, p0, points).unwrap();
        for &(t, z) in &data {
            let b = (-t / 42.0_f64).exp();
            let h = [1.0 - b, b];
            let ll = linear_kf(&mut x, &mut p, &q, h, r, z);
            add.predict(|s| *s, &q).unwrap();
            let ia = add
                .update(|s| [h[0] * s[0] + h[1] * s[1]], &[z], &[[r]])
                .unwrap();
            let ib = aug
                .step(
                    |s, v| [s[0] + v[0], s[1] + v[1]],
                    |s, w| [h[0] * s[0] + h[1] * s[1] + w[0]],
                    &q,
                    &[[r]],
                    &[z],
                )
                .unwrap();
            for f in [
                (add.state(), add.covariance()),
                (aug.state(), aug.covariance()),
            ] {
                for a in 0..2 {
                    assert!((f.0[a] - x[a]).abs() < 1e-9, "t = {t}");
                    for c in 0..2 {
                        assert!((f.1[a][c] - p[a][c]).abs() < 1e-9, "t = {t}");
                    }
                }
            }
            assert!((ia.log_likelihood - ll).abs() < 1e-9);
            assert!((ib.log_likelihood - ll).abs() < 1e-9);
        }
    }
}

#[test]
fn semi_definite_covariances_are_accepted() {
    let p = [[1.0, 0.0], [0.0, 0.0]];
    let mut ukf = UnscentedKalmanFilter::new([0.0, 5.0], p, Default::default()).unwrap();
    let inn = ukf.update(|x| [x[0] + x[1]], &[6.0], &[[1.0]]).unwrap();
    assert!((ukf.state()[0] - 0.5).abs() < 1e-12);
    assert!((ukf.state()[1] - 5.0).abs() < 1e-12);
    assert!((inn.covariance[0][0] - 2.0).abs() < 1e-12);
    let bad = [[1.0, 2.0], [2.0, 1.0]];
    assert!(UnscentedKalmanFilter::new([0.0, 0.0], bad, Default::default()).is_err());
}
