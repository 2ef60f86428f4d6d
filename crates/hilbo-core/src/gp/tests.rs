use super::*;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const KINDS: [KernelKind; 4] = [
    KernelKind::SquaredExponential,
    KernelKind::Matern12,
    KernelKind::Matern32,
    KernelKind::Matern52,
];

fn close(a: f64, b: f64, rel: f64, abs: f64) -> bool {
    (a - b).abs() <= abs + rel * a.abs().max(b.abs())
}

/// Random data in the unit cube with a smooth signal.
fn random_data(n: usize, d: usize, seed: u64, noise_scale: f64) -> GpData {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<f64> = (0..n * d).map(|_| rng.random_range(0.0..1.0)).collect();
    let y: Vec<f64> = (0..n)
        .map(|i| {
            let p = &x[i * d..(i + 1) * d];
            (3.0 * p[0]).sin() + p.iter().sum::<f64>() + 0.1 * rng.random_range(-1.0..1.0)
        })
        .collect();
    let noise: Vec<f64> = (0..n)
        .map(|_| noise_scale * rng.random_range(0.0..1.0))
        .collect();
    GpData::new(x, d, y, noise).unwrap()
}

fn hyper(kind: KernelKind, d: usize, s2: f64, mean: f64, noise: f64) -> Hyperparameters {
    let ls: Vec<f64> = (0..d).map(|k| 0.3 + 0.2 * k as f64).collect();
    Hyperparameters::new(kind, ls, s2, mean, noise).unwrap()
}

// Reference values from scikit-learn 1.9.1, GaussianProcessRegressor with
// alpha = NOISE (per-point), kernel ConstantKernel(1.3) * RBF / Matern
// (lengthscales [0.35, 0.6, 1.2], all bounds fixed), optimizer=None,
// normalize_y=False, fitted on Y - 0.4 (sklearn has a zero mean; the
// constant mean 0.4 is added back to the predicted means). Variances are
// the diagonal of `predict(XS, return_cov=True)`.
const X: [f64; 27] = [
    0.13377582482868344,
    0.4093016413203383,
    0.47913361337880767,
    0.8537254587407795,
    0.6438938494845718,
    0.1116821029240519,
    0.5271168074307719,
    0.30047879504489594,
    0.4458209406450786,
    0.49716479766985155,
    0.7722273963894984,
    0.06520615211965597,
    0.7171830316050759,
    0.1954634073155963,
    0.420720262536713,
    0.5495359683851708,
    0.45232063016306345,
    0.944009866874416,
    0.1183155519109883,
    0.9131581107819676,
    0.12744083692848318,
    0.6920489444166332,
    0.8654567596727739,
    0.7849295297927128,
    0.9217193136441867,
    0.5408713092548565,
    0.7150374433803504,
];
const Y: [f64; 9] = [
    0.3764231119419099,
    0.7653831427104412,
    0.9139641530947876,
    1.3654087613325792,
    0.5778679100551963,
    0.6912598016580045,
    1.2061262655969593,
    1.1066628317334266,
    0.2931082640230082,
];
const NOISE: [f64; 9] = [
    0.031990460246287114,
    0.030211351052128032,
    0.021603761809424433,
    0.010433766171075397,
    0.043912068891471784,
    0.03626134453535003,
    0.00852111425073837,
    0.045198966431357845,
    0.03376346097561199,
];
const XS: [f64; 15] = [
    0.4803885123357614,
    0.34876263487192194,
    0.25682848385565216,
    0.543863614331725,
    0.44081303833481933,
    0.7226317493307501,
    0.2604907354799729,
    0.978993550241387,
    0.3317893929382091,
    0.9856961638564613,
    0.02116241095918936,
    0.6603094932602388,
    0.4908937775733858,
    0.6005572391852606,
    0.7088520309850925,
];
// SE
const SE_MEAN: [f64; 5] = [
    0.9769042855550196,
    0.8489548969084286,
    1.3393481888138807,
    0.034838981851532,
    1.0127103536212485,
];
const SE_VAR: [f64; 5] = [
    0.034611484419258653,
    0.01924896014941746,
    0.10833161376144784,
    0.38732475769553054,
    0.04543861821431494,
];
const SE_LML: f64 = -6.317328172045801;
// M12
const M12_MEAN: [f64; 5] = [
    0.9117861743182634,
    0.8179400142242208,
    1.0855610655332715,
    0.3992438923597103,
    0.9413947664261342,
];
const M12_VAR: [f64; 5] = [
    0.43253234253631667,
    0.3185906063664329,
    0.6801737016905753,
    0.9805568908770292,
    0.5226187037986132,
];
const M12_LML: f64 = -8.990344555325247;
// M32
const M32_MEAN: [f64; 5] = [
    0.9842530192027708,
    0.840400136933912,
    1.2520392022813902,
    0.2621888115788773,
    0.9929311090689087,
];
const M32_VAR: [f64; 5] = [
    0.11840095402130779,
    0.06248546248863973,
    0.3324729241504749,
    0.7486506322229658,
    0.18756633257701694,
];
const M32_LML: f64 = -7.919547654840823;
// M52
const M52_MEAN: [f64; 5] = [
    0.9945874456689909,
    0.8471290699155472,
    1.2908782129591572,
    0.19503495524594752,
    1.0014477544041238,
];
const M52_VAR: [f64; 5] = [
    0.06952510908995646,
    0.03521533170172719,
    0.23426981901462818,
    0.6357703898975182,
    0.11377997697535935,
];
const M52_LML: f64 = -7.421711243026073;

#[test]
fn matches_scikit_learn_with_fixed_hyperparameters() {
    let data = GpData::new(X.to_vec(), 3, Y.to_vec(), NOISE.to_vec()).unwrap();
    let cases = [
        (KernelKind::SquaredExponential, SE_MEAN, SE_VAR, SE_LML),
        (KernelKind::Matern12, M12_MEAN, M12_VAR, M12_LML),
        (KernelKind::Matern32, M32_MEAN, M32_VAR, M32_LML),
        (KernelKind::Matern52, M52_MEAN, M52_VAR, M52_LML),
    ];
    for (kind, means, vars, lml) in cases {
        let hp = Hyperparameters::new(kind, vec![0.35, 0.6, 1.2], 1.3, 0.4, 0.0).unwrap();
        let gp = Gp::new(data.clone(), &hp, JitterPolicy::default()).unwrap();
        assert_eq!(gp.jitter(), 0.0);
        assert!(
            close(gp.log_marginal_likelihood(), lml, 1e-6, 0.0),
            "{kind:?}: lml {} vs {lml}",
            gp.log_marginal_likelihood()
        );
        let mut batch = vec![
            Prediction {
                mean: 0.0,
                variance: 0.0
            };
            5
        ];
        gp.predict_batch(&XS, &mut batch).unwrap();
        for c in 0..5 {
            let p = gp.predict(&XS[c * 3..(c + 1) * 3]).unwrap();
            assert!(
                close(p.mean, means[c], 1e-6, 0.0),
                "{kind:?} mean {c}: {} vs {}",
                p.mean,
                means[c]
            );
            assert!(
                close(p.variance, vars[c], 1e-6, 0.0),
                "{kind:?} var {c}: {} vs {}",
                p.variance,
                vars[c]
            );
            assert!(close(batch[c].mean, means[c], 1e-6, 0.0));
            assert!(close(batch[c].variance, vars[c], 1e-6, 0.0));
        }
    }
}

#[test]
fn noiseless_data_are_interpolated() {
    for kind in KINDS {
        let mut data = random_data(12, 2, 7, 0.0);
        data.noise.iter_mut().for_each(|v| *v = 0.0);
        let hp = hyper(kind, 2, 1.0, 0.5, 0.0);
        let gp = Gp::new(data.clone(), &hp, JitterPolicy::default()).unwrap();
        for i in 0..data.len() {
            let p = gp.predict(data.point(i)).unwrap();
            // Tolerance covers the reported jitter (0 here unless needed).
            let tol = 1e-8 + 1e3 * gp.jitter();
            assert!(
                close(p.mean, data.y[i], 0.0, tol),
                "{kind:?} point {i}: {} vs {}",
                p.mean,
                data.y[i]
            );
            assert!(
                p.variance < tol,
                "{kind:?} point {i}: variance {}",
                p.variance
            );
        }
    }
}

#[test]
fn a_noisier_point_pulls_the_mean_less() {
    // Two points at the same place: y = 0 with small variance, y = 1 with a
    // variance that grows; the mean there moves towards 0.
    let hp = hyper(KernelKind::Matern52, 1, 1.0, 0.0, 0.0);
    let mean_at = |var_b: f64| {
        let data = GpData::from_rows(&[vec![0.5], vec![0.5]], &[0.0, 1.0], &[0.01, var_b]).unwrap();
        Gp::new(data, &hp, JitterPolicy::default())
            .unwrap()
            .predict(&[0.5])
            .unwrap()
            .mean
    };
    let (m1, m2, m3) = (mean_at(0.01), mean_at(0.1), mean_at(10.0));
    assert!(m1 > m2 && m2 > m3, "{m1} {m2} {m3}");
    // Equal variances: the mean is the precision-weighted average shrunk to the prior.
    // Posterior of f at x: prior N(0, 1), two observations 0 and 1 with variance 0.01.
    let expected = (1.0 / 0.01) / (1.0 + 2.0 / 0.01);
    assert!(close(m1, expected, 1e-10, 0.0), "{m1} vs {expected}");
}

#[test]
fn duplicate_points_with_zero_noise_use_reported_jitter() {
    let hp = hyper(KernelKind::SquaredExponential, 2, 1.0, 0.0, 0.0);
    let rows = vec![vec![0.2, 0.3], vec![0.2, 0.3], vec![0.8, 0.1]];
    let data = GpData::from_rows(&rows, &[1.0, 1.0, -0.5], &[0.0, 0.0, 0.0]).unwrap();
    let gp = Gp::new(data, &hp, JitterPolicy::default()).unwrap();
    assert!(gp.jitter() > 0.0, "jitter must be reported");
    let p = gp.predict(&[0.2, 0.3]).unwrap();
    assert!(close(p.mean, 1.0, 0.0, 1e-4), "{}", p.mean);
    assert!(p.variance >= 0.0 && p.variance < 1e-4);
    assert!(gp.log_marginal_likelihood().is_finite());
    // Without jitter the same data cannot be factored.
    let data = GpData::from_rows(&rows, &[1.0, 1.0, -0.5], &[0.0, 0.0, 0.0]).unwrap();
    assert!(matches!(
        Gp::new(data, &hp, JitterPolicy::none()),
        Err(GpError::Linalg(_))
    ));
}

#[test]
fn duplicate_noisy_points_average() {
    // Duplicates with equal noise are equivalent to one point with half the
    // variance and the mean observation.
    let hp = hyper(KernelKind::Matern32, 1, 2.0, 0.1, 0.0);
    let a = GpData::from_rows(
        &[vec![0.3], vec![0.3], vec![0.9]],
        &[1.0, 2.0, 0.0],
        &[0.2, 0.2, 0.05],
    )
    .unwrap();
    let b = GpData::from_rows(&[vec![0.3], vec![0.9]], &[1.5, 0.0], &[0.1, 0.05]).unwrap();
    let ga = Gp::new(a, &hp, JitterPolicy::default()).unwrap();
    let gb = Gp::new(b, &hp, JitterPolicy::default()).unwrap();
    assert_eq!(ga.jitter(), 0.0);
    for x in [0.0, 0.3, 0.5, 1.0] {
        let (pa, pb) = (ga.predict(&[x]).unwrap(), gb.predict(&[x]).unwrap());
        assert!(close(pa.mean, pb.mean, 1e-10, 1e-12));
        assert!(close(pa.variance, pb.variance, 1e-10, 1e-12));
    }
}

#[test]
fn empty_gp_is_the_prior() {
    let data = GpData::new(vec![], 2, vec![], vec![]).unwrap();
    let gp = Gp::new(
        data,
        &hyper(KernelKind::Matern52, 2, 1.7, 0.3, 0.0),
        JitterPolicy::default(),
    )
    .unwrap();
    let p = gp.predict(&[0.1, 0.2]).unwrap();
    assert_eq!((p.mean, p.variance), (0.3, 1.7));
    assert_eq!(gp.log_marginal_likelihood(), 0.0);
}

#[test]
fn append_equals_refactor() {
    for kind in KINDS {
        let full = random_data(15, 3, 11, 0.05);
        let hp = hyper(kind, 3, 1.2, 0.2, 0.01);
        let first = GpData::new(
            full.x[..10 * 3].to_vec(),
            3,
            full.y[..10].to_vec(),
            full.noise[..10].to_vec(),
        )
        .unwrap();
        let mut gp = Gp::new(first, &hp, JitterPolicy::default()).unwrap();
        for i in 10..15 {
            let info = gp.append(full.point(i), full.y[i], full.noise[i]).unwrap();
            assert!(info.incremental);
        }
        let reference = Gp::new(full.clone(), &hp, JitterPolicy::default()).unwrap();
        assert!(close(
            gp.log_marginal_likelihood(),
            reference.log_marginal_likelihood(),
            1e-10,
            1e-10
        ));
        for q in [[0.1, 0.2, 0.3], [0.9, 0.5, 0.4], [0.5, 0.5, 0.5]] {
            let (a, b) = (gp.predict(&q).unwrap(), reference.predict(&q).unwrap());
            assert!(close(a.mean, b.mean, 1e-10, 1e-12));
            assert!(close(a.variance, b.variance, 1e-8, 1e-12));
        }
    }
}

#[test]
fn append_of_a_noiseless_duplicate_refactors_with_jitter() {
    let hp = hyper(KernelKind::SquaredExponential, 1, 1.0, 0.0, 0.0);
    let data = GpData::from_rows(&[vec![0.2], vec![0.6]], &[0.0, 1.0], &[0.0, 0.0]).unwrap();
    let mut gp = Gp::new(data, &hp, JitterPolicy::default()).unwrap();
    assert_eq!(gp.jitter(), 0.0);
    let info = gp.append(&[0.2], 0.0, 0.0).unwrap();
    assert!(!info.incremental);
    assert!(info.jitter > 0.0);
    assert_eq!(gp.len(), 3);
    assert!(close(gp.predict(&[0.2]).unwrap().mean, 0.0, 0.0, 1e-4));
}

#[test]
fn bad_inputs_are_errors_not_panics() {
    let hp = hyper(KernelKind::Matern52, 2, 1.0, 0.0, 0.0);
    assert!(matches!(
        GpData::new(vec![0.0; 3], 2, vec![1.0, 2.0], vec![0.0, 0.0]),
        Err(GpError::DimensionMismatch { .. })
    ));
    assert!(matches!(
        GpData::new(vec![0.0, f64::NAN], 2, vec![1.0], vec![0.0]),
        Err(GpError::NonFiniteInput {
            point: 0,
            coordinate: 1,
            ..
        })
    ));
    assert!(matches!(
        GpData::new(vec![0.0, 0.0], 2, vec![f64::INFINITY], vec![0.0]),
        Err(GpError::NonFiniteObservation { .. })
    ));
    assert!(matches!(
        GpData::new(vec![0.0, 0.0], 2, vec![1.0], vec![-1e-9]),
        Err(GpError::BadNoiseVariance { .. })
    ));
    assert!(matches!(
        GpData::new(vec![], 0, vec![], vec![]),
        Err(GpError::ZeroDimension)
    ));
    let data = random_data(5, 2, 3, 0.1);
    assert!(matches!(
        Gp::new(
            data.clone(),
            &hyper(KernelKind::Matern52, 3, 1.0, 0.0, 0.0),
            JitterPolicy::default()
        ),
        Err(GpError::DimensionMismatch { .. })
    ));
    let mut gp = Gp::new(data, &hp, JitterPolicy::default()).unwrap();
    assert!(gp.predict(&[0.1]).is_err());
    assert!(gp.predict(&[0.1, f64::NAN]).is_err());
    assert!(
        gp.predict_with_grad(&[0.1, 0.2], &mut [0.0; 1], &mut [0.0; 2])
            .is_err()
    );
    let mut out = vec![
        Prediction {
            mean: 0.0,
            variance: 0.0
        };
        2
    ];
    assert!(gp.predict_batch(&[0.1, 0.2, 0.3], &mut out).is_err());
    assert!(gp.append(&[0.1, f64::NAN], 1.0, 0.0).is_err());
    assert!(gp.append(&[0.1, 0.2], 1.0, f64::NAN).is_err());
    assert_eq!(gp.len(), 5);
    assert!(Hyperparameters::new(KernelKind::Matern52, vec![1.0], 1.0, f64::NAN, 0.0).is_err());
    assert!(Hyperparameters::new(KernelKind::Matern52, vec![1.0], 1.0, 0.0, -1.0).is_err());
    assert!(Hyperparameters::new(KernelKind::Matern52, vec![-1.0], 1.0, 0.0, 0.0).is_err());
}

#[test]
fn hyperparameters_json_has_the_cli_shape() {
    let json = r#"{"kernel": "matern52", "lengthscales": [0.2, 0.5], "signal_variance": 2.0, "mean": 1.5, "noise_variance": 0.0}"#;
    let hp: Hyperparameters = serde_json::from_str(json).unwrap();
    assert_eq!(hp.kernel(), KernelKind::Matern52);
    assert_eq!(hp.lengthscales(), &[0.2, 0.5]);
    assert_eq!(
        (hp.signal_variance(), hp.mean(), hp.noise_variance()),
        (2.0, 1.5, 0.0)
    );
    let back: serde_json::Value = serde_json::to_value(&hp).unwrap();
    let expected: serde_json::Value = serde_json::from_str(json).unwrap();
    assert_eq!(back, expected);
    for bad in [
        r#"{"kernel": "rbf", "lengthscales": [0.2], "signal_variance": 2.0, "mean": 1.5, "noise_variance": 0.0}"#,
        r#"{"kernel": "se", "lengthscales": [0.0], "signal_variance": 2.0, "mean": 1.5, "noise_variance": 0.0}"#,
        r#"{"kernel": "se", "lengthscales": [0.2], "signal_variance": 2.0, "mean": 1.5, "noise_variance": -1.0}"#,
        r#"{"kernel": "se", "lengthscales": [0.2], "signal_variance": 2.0, "mean": 1.5}"#,
        r#"{"kernel": "se", "lengthscales": [0.2], "signal_variance": 2.0, "mean": 1.5, "noise_variance": 0.0, "extra": 1}"#,
    ] {
        assert!(
            serde_json::from_str::<Hyperparameters>(bad).is_err(),
            "{bad}"
        );
    }
}

#[test]
fn theta_round_trip() {
    let hp = hyper(KernelKind::Matern32, 3, 1.4, -0.2, 0.03);
    let back = Hyperparameters::from_theta(KernelKind::Matern32, 3, &hp.theta(true), 0.0).unwrap();
    for (a, b) in hp.lengthscales().iter().zip(back.lengthscales()) {
        assert!(close(*a, *b, 1e-14, 0.0));
    }
    assert!(close(back.noise_variance(), 0.03, 1e-14, 0.0));
    let fixed =
        Hyperparameters::from_theta(KernelKind::Matern32, 3, &hp.theta(false), 0.07).unwrap();
    assert_eq!(fixed.noise_variance(), 0.07);
}

#[test]
fn workspace_value_matches_gp() {
    let data = random_data(20, 3, 5, 0.05);
    for kind in KINDS {
        let hp = hyper(kind, 3, 0.8, 0.3, 0.02);
        let gp = Gp::new(data.clone(), &hp, JitterPolicy::default()).unwrap();
        let mut ws = LmlWorkspace::new(&data, kind, true, 0.0, JitterPolicy::default()).unwrap();
        let v = ws.value(&hp.theta(true)).unwrap();
        assert!(close(v, gp.log_marginal_likelihood(), 1e-12, 1e-12));
        let mut ws = LmlWorkspace::new(&data, kind, false, 0.02, JitterPolicy::default()).unwrap();
        assert!(close(
            ws.value(&hp.theta(false)).unwrap(),
            gp.log_marginal_likelihood(),
            1e-12,
            1e-12
        ));
        assert!(ws.value(&[0.0; 3]).is_err());
        assert!(ws.value(&[0.0, f64::NAN, 0.0, 0.0, 0.0]).is_err());
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn lml_gradient_matches_finite_differences(
        kind_index in 0usize..4,
        seed in 0u64..10_000,
        n in 2usize..15,
        log_l in proptest::collection::vec(-1.5f64..0.5, 3),
        log_s2 in -1.0f64..1.0,
        mean in -1.0f64..1.0,
        log_noise in -6.0f64..-1.0,
        learn_noise in proptest::bool::ANY,
    ) {
        let kind = KINDS[kind_index];
        let data = random_data(n, 3, seed, 0.05);
        let mut ws = LmlWorkspace::new(&data, kind, learn_noise, 0.01, JitterPolicy::none()).unwrap();
        let mut theta = log_l.clone();
        theta.push(log_s2);
        theta.push(mean);
        if learn_noise {
            theta.push(log_noise);
        }
        let mut grad = vec![0.0; theta.len()];
        let v = ws.value_and_grad(&theta, &mut grad).unwrap();
        prop_assert!(v.is_finite());
        let h = 1e-5;
        for k in 0..theta.len() {
            let mut up = theta.clone();
            up[k] += h;
            let mut down = theta.clone();
            down[k] -= h;
            let fd = (ws.value(&up).unwrap() - ws.value(&down).unwrap()) / (2.0 * h);
            prop_assert!(close(grad[k], fd, 1e-5, 1e-5), "{:?} theta[{}]: {} vs {}", kind, k, grad[k], fd);
        }
    }

    #[test]
    fn posterior_gradients_match_finite_differences(
        kind_index in 0usize..4,
        seed in 0u64..10_000,
        n in 1usize..12,
        x in proptest::collection::vec(0.0f64..1.0, 3),
    ) {
        let kind = KINDS[kind_index];
        let data = random_data(n, 3, seed, 0.05);
        // Matérn 1/2 is not differentiable at training points.
        let min_dist2 = (0..n)
            .map(|i| data.point(i).iter().zip(&x).map(|(a, b)| (a - b) * (a - b)).sum::<f64>())
            .fold(f64::INFINITY, f64::min);
        prop_assume!(min_dist2 > 1e-4);
        let gp = Gp::new(data, &hyper(kind, 3, 1.1, 0.2, 0.0), JitterPolicy::default()).unwrap();
        let (mut dm, mut dv) = (vec![0.0; 3], vec![0.0; 3]);
        let p = gp.predict_with_grad(&x, &mut dm, &mut dv).unwrap();
        let q = gp.predict(&x).unwrap();
        prop_assert!(close(p.mean, q.mean, 1e-12, 1e-12) && close(p.variance, q.variance, 1e-12, 1e-12));
        let h = 1e-6;
        for k in 0..3 {
            let mut up = x.clone();
            up[k] += h;
            let mut down = x.clone();
            down[k] -= h;
            let (pu, pd) = (gp.predict(&up).unwrap(), gp.predict(&down).unwrap());
            let fd_m = (pu.mean - pd.mean) / (2.0 * h);
            let fd_v = (pu.variance - pd.variance) / (2.0 * h);
            prop_assert!(close(dm[k], fd_m, 1e-5, 1e-6), "{:?} mean {}: {} vs {}", kind, k, dm[k], fd_m);
            prop_assert!(close(dv[k], fd_v, 1e-5, 1e-6), "{:?} var {}: {} vs {}", kind, k, dv[k], fd_v);
        }
    }

    #[test]
    fn posterior_variance_is_never_negative(
        kind_index in 0usize..4,
        seed in 0u64..10_000,
        n in 1usize..30,
        zero_noise in proptest::bool::ANY,
        duplicate in proptest::bool::ANY,
        log_l in -3.0f64..1.5,
    ) {
        let kind = KINDS[kind_index];
        let mut data = random_data(n, 2, seed, if zero_noise { 0.0 } else { 0.05 });
        if duplicate {
            let p = data.point(0).to_vec();
            let (y, v) = (data.y[0], data.noise[0]);
            data.push(&p, y + 0.1, v).unwrap();
        }
        let hp = Hyperparameters::new(kind, vec![log_l.exp(); 2], 1.0, 0.0, 0.0).unwrap();
        let gp = Gp::new(data.clone(), &hp, JitterPolicy::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
        let mut queries: Vec<Vec<f64>> = (0..data.len()).map(|i| data.point(i).to_vec()).collect();
        queries.extend((0..20).map(|_| vec![rng.random_range(0.0..1.0), rng.random_range(0.0..1.0)]));
        for q in &queries {
            let raw = gp.predict_unclamped(q).unwrap();
            // Negative before clamping only at round-off level.
            prop_assert!(raw.variance > -1e-9, "{:?}: raw variance {}", kind, raw.variance);
            let p = gp.predict(q).unwrap();
            prop_assert!(p.variance >= 0.0 && p.variance <= 1.0 + 1e-12);
        }
    }

    #[test]
    fn training_means_equal_predictions_at_the_training_points(
        kind_index in 0usize..4,
        seed in 0u64..10_000,
        noise in prop_oneof![Just(0.0), 1e-3f64..0.5],
    ) {
        // mu(x_i) = y_i - D_ii alpha_i, with and without learned noise and
        // with the jitter of a duplicated noiseless point.
        let kind = KINDS[kind_index];
        let mut data = random_data(12, 3, seed, 0.05);
        let first = data.point(0).to_vec();
        data.push(&first, 1.0, 0.0).unwrap();
        let gp = Gp::new(data, &hyper(kind, 3, 1.3, 0.2, noise), JitterPolicy::default()).unwrap();
        let means = gp.training_means();
        prop_assert_eq!(means.len(), gp.len());
        for (i, m) in means.iter().enumerate() {
            let p = gp.predict(gp.data().point(i)).unwrap();
            prop_assert!(close(*m, p.mean, 1e-8, 1e-8), "point {}: {} vs {}", i, m, p.mean);
        }
    }

    #[test]
    fn batch_equals_pointwise(kind_index in 0usize..4, seed in 0u64..10_000, m in 1usize..8) {
        let kind = KINDS[kind_index];
        let gp = Gp::new(random_data(10, 2, seed, 0.02), &hyper(kind, 2, 1.0, 0.1, 0.0), JitterPolicy::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let xs: Vec<f64> = (0..m * 2).map(|_| rng.random_range(0.0..1.0)).collect();
        let mut out = vec![Prediction { mean: 0.0, variance: 0.0 }; m];
        gp.predict_batch(&xs, &mut out).unwrap();
        for c in 0..m {
            let p = gp.predict(&xs[c * 2..(c + 1) * 2]).unwrap();
            prop_assert!(close(out[c].mean, p.mean, 1e-12, 1e-12));
            prop_assert!(close(out[c].variance, p.variance, 1e-10, 1e-12));
        }
    }
}

#[test]
fn gp_gradient_method_matches_workspace() {
    let data = random_data(10, 2, 9, 0.05);
    let hp = hyper(KernelKind::Matern52, 2, 1.0, 0.0, 0.0);
    let gp = Gp::new(data, &hp, JitterPolicy::default()).unwrap();
    let g = gp.log_marginal_likelihood_gradient(true).unwrap();
    assert_eq!(g.len(), 5);
    assert_eq!(g[4], 0.0);
    let g2 = gp.log_marginal_likelihood_gradient(false).unwrap();
    for k in 0..4 {
        assert!(close(g[k], g2[k], 1e-12, 1e-12));
    }
}
