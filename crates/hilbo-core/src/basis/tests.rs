use super::*;
use crate::gp::{GpData, Hyperparameters};
use crate::kernel::KernelKind;
use crate::linalg::JitterPolicy;

fn grid(n: usize) -> Vec<Vec<f64>> {
    crate::design::sobol(n, 2, 5)
}

fn gp_on(x: &[Vec<f64>], noise: f64) -> Gp {
    let y = vec![0.0; x.len()];
    let data = GpData::from_rows(x, &y, &vec![noise; x.len()]).unwrap();
    let h = Hyperparameters::new(KernelKind::Matern52, vec![0.3, 0.3], 1.0, 0.0, 0.0).unwrap();
    Gp::new(data, &h, JitterPolicy::default()).unwrap()
}

fn flat_bowl(values: &[f64]) -> BasisColumn<'_> {
    BasisColumn {
        values,
        prior: None,
        lower: 0.0,
        upper: f64::INFINITY,
        fallback: 0.0,
    }
}

#[test]
fn the_bowl_gradient_is_its_finite_difference() {
    let u = [0.2, 0.9, 0.55];
    let mut g = vec![0.0; 3];
    let q = bowl_with_grad(&u, 2.5, &mut g);
    assert!((q - bowl(&u)).abs() < 1e-15);
    for k in 0..3 {
        let h = 1e-6;
        let (mut a, mut b) = (u, u);
        a[k] += h;
        b[k] -= h;
        let fd = 2.5 * (bowl(&a) - bowl(&b)) / (2.0 * h);
        assert!((fd - g[k]).abs() < 1e-7, "{k}: {fd} vs {}", g[k]);
    }
    assert_eq!(bowl(&[0.5, 0.5]), 0.0);
    assert!((bowl(&[0.0, 1.0]) - 0.5).abs() < 1e-15);
}

#[test]
fn a_bowl_in_the_data_is_recovered_and_an_inverted_one_is_clamped_to_zero() {
    let x = grid(24);
    let gp = gp_on(&x, 1e-6);
    let q: Vec<f64> = x.iter().map(|u| bowl(u)).collect();
    let y: Vec<f64> = q.iter().map(|q| 300.0 + 40.0 * q).collect();
    let (m, w) = gls_weights(&gp, &y, &[flat_bowl(&q)]).unwrap();
    assert!((m - 300.0).abs() < 1e-4, "{m}");
    assert!((w[0] - 40.0).abs() < 1e-4, "{w:?}");
    // The opposite: the weight is fixed at 0 and the constant is the GLS
    // constant of the data alone.
    let y: Vec<f64> = q.iter().map(|q| 300.0 - 40.0 * q).collect();
    let (m, w) = gls_weights(&gp, &y, &[flat_bowl(&q)]).unwrap();
    assert_eq!(w[0], 0.0);
    let (m0, none) = gls_weights(&gp, &y, &[]).unwrap();
    assert!(none.is_empty());
    assert!((m - m0).abs() < 1e-9, "{m} vs {m0}");
}

#[test]
fn the_weights_are_the_posterior_mode_and_a_prior_pulls_them() {
    // y = m + s p + c q + noise; the mode of the log posterior of (m, s, c)
    // under the GP covariance and N(1, 0.5^2) on s.
    let x = grid(16);
    let gp = gp_on(&x, 0.05);
    let p: Vec<f64> = x.iter().map(|u| (3.0 * u[0]).sin()).collect();
    let q: Vec<f64> = x.iter().map(|u| bowl(u)).collect();
    let y: Vec<f64> = (0..x.len())
        .map(|i| 2.0 + 0.4 * p[i] + 3.0 * q[i] + 0.1 * ((i * 7 % 5) as f64 - 2.0))
        .collect();
    let cols = [
        BasisColumn {
            values: &p,
            prior: Some((1.0, 0.5)),
            lower: 0.0,
            upper: 3.0,
            fallback: 1.0,
        },
        flat_bowl(&q),
    ];
    let (m, w) = gls_weights(&gp, &y, &cols).unwrap();
    let log_post = |m: f64, s: f64, c: f64| {
        let mut r: Vec<f64> = (0..y.len())
            .map(|i| y[i] - m - s * p[i] - c * q[i])
            .collect();
        let r0 = r.clone();
        gp.solve_in_place(&mut r).unwrap();
        let quad: f64 = r.iter().zip(&r0).map(|(a, b)| a * b).sum();
        -0.5 * quad - 0.5 * (s - 1.0) * (s - 1.0) / 0.25
    };
    let best = log_post(m, w[0], w[1]);
    let h = 1e-3;
    for (dm, ds, dc) in [
        (h, 0.0, 0.0),
        (-h, 0.0, 0.0),
        (0.0, h, 0.0),
        (0.0, -h, 0.0),
        (0.0, 0.0, h),
        (0.0, 0.0, -h),
    ] {
        assert!(
            log_post(m + dm, w[0] + ds, w[1] + dc) < best,
            "({dm}, {ds}, {dc})"
        );
    }
    assert!(w[0] > 0.0 && w[0] < 3.0 && w[1] > 0.0, "{w:?}");
}

#[test]
fn mismatched_lengths_are_refused() {
    let x = grid(6);
    let gp = gp_on(&x, 0.1);
    let q = vec![0.0; 5];
    assert!(gls_weights(&gp, &[0.0; 6], &[flat_bowl(&q)]).is_err());
    assert!(gls_weights(&gp, &[0.0; 5], &[]).is_err());
}
