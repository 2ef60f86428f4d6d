use super::*;
use crate::linalg::Cholesky;
use faer::Mat;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

fn close(a: f64, b: f64, rel: f64, abs: f64) -> bool {
    (a - b).abs() <= abs + rel * a.abs().max(b.abs())
}

/// `n` points in `[0, 1]^d` and one draw of a GP with the given kernel at
/// them, plus noise of variance `noise` (reported per point).
fn draw_from_gp(hp: &Hyperparameters, n: usize, noise: f64, seed: u64) -> GpData {
    let d = hp.dim();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<f64> = (0..n * d).map(|_| rng.random_range(0.0..1.0)).collect();
    let k = crate::kernel::ArdKernel::new(hp.kernel(), hp.lengthscales(), hp.signal_variance())
        .unwrap();
    let cov = Mat::from_fn(n, n, |i, j| {
        k.eval(&x[i * d..(i + 1) * d], &x[j * d..(j + 1) * d])
            .unwrap()
            + if i == j { 1e-10 } else { 0.0 }
    });
    let chol = Cholesky::factor(cov.as_ref(), &JitterPolicy::default()).unwrap();
    let z: Vec<f64> = (0..n).map(|_| rng.sample(StandardNormal)).collect();
    let l = chol.l();
    let y: Vec<f64> = (0..n)
        .map(|i| {
            let f: f64 = (0..=i).map(|j| l[(i, j)] * z[j]).sum();
            hp.mean() + f + noise.sqrt() * rng.sample::<f64, _>(StandardNormal)
        })
        .collect();
    GpData::new(x, d, y, vec![noise; n]).unwrap()
}

fn se_config() -> FitConfig {
    FitParams {
        kernel: KernelKind::SquaredExponential,
        ..FitParams::default()
    }
    .check()
    .unwrap()
}

#[test]
fn config_is_checked() {
    assert!(
        FitParams {
            restarts: 0,
            ..FitParams::default()
        }
        .check()
        .is_err()
    );
    assert!(
        FitParams {
            restarts: 40,
            raw_samples: 8,
            ..FitParams::default()
        }
        .check()
        .is_err()
    );
    let mut p = FitParams::default();
    p.bounds.lengthscale.lower = 0.0;
    assert!(p.check().is_err());
    let mut p = FitParams::default();
    p.bounds.start_signal_variance.upper = 1e3;
    assert!(p.check().is_err());
    let mut p = FitParams::default();
    p.bounds.mean = Interval {
        lower: 1.0,
        upper: -1.0,
    };
    assert!(p.check().is_err());
    let mut p = FitParams::default();
    p.lbfgs.memory = 0;
    assert!(matches!(p.check(), Err(FitError::Optim(_))));
    assert!(FitParams::default().check().is_ok());
}

#[test]
fn map_recovers_the_lengthscale_of_a_known_gp() {
    // One relevant and one much smoother input; 60 points, small noise.
    let truth = Hyperparameters::new(
        KernelKind::SquaredExponential,
        vec![0.2, 1.5],
        2.0,
        10.0,
        0.0,
    )
    .unwrap();
    let data = draw_from_gp(&truth, 60, 0.01, 42);
    let model = FittedGp::fit(data, &se_config()).unwrap();
    let hp = model.hyperparameters();
    let l = hp.lengthscales();
    assert!(l[0] > 0.2 / 1.5 && l[0] < 0.2 * 1.5, "lengthscales {l:?}");
    assert!(l[1] > 0.5, "lengthscales {l:?}");
    assert!(
        hp.signal_variance() > 0.5 && hp.signal_variance() < 8.0,
        "{hp:?}"
    );
    assert!(model.report().converged, "{:?}", model.report());
}

#[test]
fn fit_is_a_stationary_point_of_the_log_posterior() {
    let truth =
        Hyperparameters::new(KernelKind::Matern52, vec![0.3, 0.6, 0.9], 1.0, 0.0, 0.0).unwrap();
    let data = draw_from_gp(&truth, 30, 0.05, 7);
    let config = FitParams {
        learn_noise: true,
        ..FitParams::default()
    }
    .check()
    .unwrap();
    let model = FittedGp::fit(data, &config).unwrap();
    let d = 3;
    let std_data = model
        .data()
        .standardised(model.standardisation().0, model.standardisation().1);
    let mut ws = LmlWorkspace::new(
        &std_data,
        KernelKind::Matern52,
        true,
        0.0,
        JitterPolicy::default(),
    )
    .unwrap();
    let theta = model.standardised_hyperparameters().theta(true);
    let mut grad = vec![0.0; theta.len()];
    ws.value_and_grad(&theta, &mut grad).unwrap();
    config
        .params()
        .priors
        .log_density_theta(d, &theta, &mut grad);
    let b = HyperBounds::default();
    let (lo, hi) = (
        [
            b.lengthscale.lower.ln(),
            b.signal_variance.lower.ln(),
            b.mean.lower,
            b.noise_variance.lower.ln(),
        ],
        [
            b.lengthscale.upper.ln(),
            b.signal_variance.upper.ln(),
            b.mean.upper,
            b.noise_variance.upper.ln(),
        ],
    );
    for (k, &t) in theta.iter().enumerate() {
        let group = if k < d { 0 } else { k - d + 1 };
        let interior = t > lo[group] + 1e-6 && t < hi[group] - 1e-6;
        if interior {
            assert!(
                grad[k].abs() < 1e-3,
                "theta[{k}] = {t}: gradient {}",
                grad[k]
            );
        }
    }
}

#[test]
fn standardisation_makes_the_fit_affine_equivariant() {
    let truth = Hyperparameters::new(KernelKind::Matern52, vec![0.3, 0.5], 1.0, 0.0, 0.0).unwrap();
    let data = draw_from_gp(&truth, 20, 0.02, 3);
    let (a, b) = (37.0, 400.0);
    let scaled = GpData::new(
        data.inputs().to_vec(),
        2,
        data.observations().iter().map(|y| a * y + b).collect(),
        data.noise_variances().iter().map(|v| a * a * v).collect(),
    )
    .unwrap();
    let config = FitConfig::default();
    let m1 = FittedGp::fit(data, &config).unwrap();
    let m2 = FittedGp::fit(scaled, &config).unwrap();
    let (h1, h2) = (m1.hyperparameters(), m2.hyperparameters());
    for (l1, l2) in h1.lengthscales().iter().zip(h2.lengthscales()) {
        assert!(close(*l1, *l2, 1e-6, 0.0), "{l1} {l2}");
    }
    assert!(close(
        h2.signal_variance(),
        a * a * h1.signal_variance(),
        1e-6,
        0.0
    ));
    assert!(close(h2.mean(), a * h1.mean() + b, 1e-6, 1e-6));
    for q in [[0.2, 0.2], [0.7, 0.9]] {
        let (p1, p2) = (m1.predict(&q).unwrap(), m2.predict(&q).unwrap());
        assert!(close(p2.mean, a * p1.mean + b, 1e-7, 1e-7));
        assert!(close(p2.variance, a * a * p1.variance, 1e-6, 1e-9));
    }
    let n = 20.0;
    assert!(close(
        m2.log_marginal_likelihood(),
        m1.log_marginal_likelihood() - n * a.ln(),
        1e-8,
        1e-8
    ));
}

#[test]
fn data_unit_hyperparameters_reproduce_the_fitted_posterior() {
    let truth = Hyperparameters::new(KernelKind::Matern32, vec![0.4, 0.4], 3.0, 5.0, 0.0).unwrap();
    let data = draw_from_gp(&truth, 15, 0.1, 11);
    let config = FitParams {
        kernel: KernelKind::Matern32,
        learn_noise: true,
        ..FitParams::default()
    }
    .check()
    .unwrap();
    let model = FittedGp::fit(data.clone(), &config).unwrap();
    let gp = Gp::new(data, model.hyperparameters(), JitterPolicy::default()).unwrap();
    assert!(close(
        gp.log_marginal_likelihood(),
        model.log_marginal_likelihood(),
        1e-9,
        1e-9
    ));
    let mut out = vec![
        Prediction {
            mean: 0.0,
            variance: 0.0
        };
        2
    ];
    model
        .predict_batch(&[0.1, 0.9, 0.5, 0.5], &mut out)
        .unwrap();
    for (c, q) in [[0.1, 0.9], [0.5, 0.5]].iter().enumerate() {
        let (a, b) = (gp.predict(q).unwrap(), model.predict(q).unwrap());
        assert!(close(a.mean, b.mean, 1e-10, 1e-10));
        assert!(close(a.variance, b.variance, 1e-9, 1e-12));
        assert!(close(out[c].mean, b.mean, 1e-12, 1e-12));
        let (mut dm1, mut dv1, mut dm2, mut dv2) = ([0.0; 2], [0.0; 2], [0.0; 2], [0.0; 2]);
        gp.predict_with_grad(q, &mut dm1, &mut dv1).unwrap();
        model.predict_with_grad(q, &mut dm2, &mut dv2).unwrap();
        for k in 0..2 {
            assert!(close(dm1[k], dm2[k], 1e-8, 1e-10));
            assert!(close(dv1[k], dv2[k], 1e-8, 1e-10));
        }
    }
}

#[test]
fn warm_refit_at_the_optimum_stays_there() {
    let truth = Hyperparameters::new(KernelKind::Matern52, vec![0.3, 0.5], 1.0, 0.0, 0.0).unwrap();
    let data = draw_from_gp(&truth, 25, 0.05, 5);
    let config = FitConfig::default();
    let cold = FittedGp::fit(data, &config).unwrap();
    let warm = cold.refit(&config).unwrap();
    assert!(warm.report().warm_started && warm.report().warm_start_won);
    assert_eq!(warm.report().runs, 1);
    assert!(close(
        warm.report().log_posterior,
        cold.report().log_posterior,
        1e-8,
        1e-8
    ));
    assert!(warm.report().evaluations < cold.report().evaluations);
}

#[test]
fn append_then_refit() {
    let truth = Hyperparameters::new(KernelKind::Matern52, vec![0.3, 0.5], 1.0, 0.0, 0.0).unwrap();
    let data = draw_from_gp(&truth, 21, 0.05, 8);
    let first = GpData::new(
        data.inputs()[..40].to_vec(),
        2,
        data.observations()[..20].to_vec(),
        vec![0.05; 20],
    )
    .unwrap();
    let config = FitConfig::default();
    let mut model = FittedGp::fit(first, &config).unwrap();
    let info = model
        .append(data.point(20), data.observations()[20], 0.05)
        .unwrap();
    assert!(info.incremental);
    assert_eq!(model.len(), 21);
    // Same hyperparameters in data units: equal to a fresh GP on all data.
    let gp = Gp::new(
        data.clone(),
        model.hyperparameters(),
        JitterPolicy::default(),
    )
    .unwrap();
    let (a, b) = (
        gp.predict(&[0.3, 0.3]).unwrap(),
        model.predict(&[0.3, 0.3]).unwrap(),
    );
    assert!(close(a.mean, b.mean, 1e-9, 1e-10) && close(a.variance, b.variance, 1e-8, 1e-12));
    let refit = model.refit(&config).unwrap();
    assert_eq!(refit.len(), 21);
    assert!(refit.report().warm_started);
    assert!(model.append(&[1.5, 0.0], 0.0, 0.0).is_err());
    assert!(model.append(&[0.5, 0.0], f64::NAN, 0.0).is_err());
    assert_eq!(model.len(), 21);
}

#[test]
fn bad_data_are_errors() {
    let config = FitConfig::default();
    let empty = GpData::new(vec![], 2, vec![], vec![]).unwrap();
    assert!(matches!(
        FittedGp::fit(empty, &config),
        Err(FitError::NoData)
    ));
    let outside = GpData::from_rows(&[vec![0.5, 1.2]], &[1.0], &[0.0]).unwrap();
    assert!(matches!(
        FittedGp::fit(outside, &config),
        Err(FitError::OutsideUnitCube {
            point: 0,
            coordinate: 1,
            ..
        })
    ));
    let data = GpData::from_rows(&[vec![0.5, 0.2]], &[1.0], &[0.0]).unwrap();
    let wrong = Hyperparameters::new(KernelKind::Matern52, vec![0.5], 1.0, 0.0, 0.0).unwrap();
    assert!(matches!(
        FittedGp::fit_warm(data, &config, &wrong),
        Err(FitError::WarmStartMismatch { .. })
    ));
}

#[test]
fn single_point_and_duplicates_with_zero_variance_fit() {
    let config = FitConfig::default();
    let one = GpData::from_rows(&[vec![0.5, 0.2]], &[3.0], &[0.0]).unwrap();
    let m = FittedGp::fit(one, &config).unwrap();
    assert!(close(m.predict(&[0.5, 0.2]).unwrap().mean, 3.0, 0.0, 1e-3));
    let dup = GpData::from_rows(
        &[vec![0.5, 0.2], vec![0.5, 0.2], vec![0.1, 0.9]],
        &[3.0, 3.0, 1.0],
        &[0.0, 0.0, 0.0],
    )
    .unwrap();
    let m = FittedGp::fit(dup, &config).unwrap();
    assert!(m.jitter() > 0.0 && m.report().jitter > 0.0);
    let p = m.predict(&[0.5, 0.2]).unwrap();
    assert!(close(p.mean, 3.0, 0.0, 1e-2) && p.variance >= 0.0);
}

/// The lengthscale prior moved per input: with three points in two
/// dimensions the fit follows the modes it is given (short along the first
/// input, long along the second, and the other way round); a mode per
/// input is required and each must lie in the lengthscale box.
#[test]
fn lengthscale_modes_move_the_prior_per_input() {
    let truth = Hyperparameters::new(KernelKind::Matern52, vec![0.5, 0.5], 1.0, 0.0, 0.0).unwrap();
    let data = draw_from_gp(&truth, 3, 0.05, 11);
    let fit_with = |modes: Option<Vec<f64>>| {
        let config = FitConfig::default().with_lengthscale_modes(modes);
        FittedGp::fit(data.clone(), &config)
            .unwrap()
            .hyperparameters()
            .lengthscales()
            .to_vec()
    };
    let a = fit_with(Some(vec![0.1, 2.0]));
    assert!(a[0] < 0.3 && a[1] > 1.0, "{a:?}");
    let b = fit_with(Some(vec![2.0, 0.1]));
    assert!(b[0] > 1.0 && b[1] < 0.3, "{b:?}");
    // Modes at the prior's own mode fit as no modes at all.
    let own = FitParams::default()
        .priors
        .lengthscale
        .log_space_mode()
        .exp();
    for (x, y) in fit_with(Some(vec![own, own])).iter().zip(fit_with(None)) {
        assert!((x - y).abs() < 1e-6 * y, "{x} vs {y}");
    }
    let wrong = FitConfig::default().with_lengthscale_modes(Some(vec![0.5]));
    assert!(matches!(
        FittedGp::fit(data.clone(), &wrong),
        Err(FitError::BadConfig {
            field: "lengthscale_modes",
            ..
        })
    ));
    let outside = FitParams {
        lengthscale_modes: Some(vec![0.5, 1000.0]),
        ..FitParams::default()
    };
    assert!(matches!(
        outside.check(),
        Err(FitError::BadConfig {
            field: "lengthscale_modes",
            ..
        })
    ));
}
