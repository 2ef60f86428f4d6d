use super::*;
use crate::fit::{FitParams, FittedGp};
use crate::gp::GpData;
use crate::optimizer::{Optimizer, OptimizerParams, ProposalSource};
use crate::space::Space;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// Run `sweeps` slice sweeps on `log_p` from `x0`; the chain of states.
fn run_chain(
    log_p: &mut dyn FnMut(&[f64]) -> f64,
    x0: &[f64],
    sweeps: usize,
    seed: u64,
) -> (Vec<Vec<f64>>, SliceStats) {
    let sampler = SliceSampler::checked(vec![1.0; x0.len()], 8).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut x = x0.to_vec();
    let mut lp = log_p(&x);
    let mut stats = SliceStats::default();
    let mut out = Vec::with_capacity(sweeps);
    for _ in 0..sweeps {
        lp = sampler
            .sweep(&mut x, lp, &mut |t| log_p(t), &mut rng, &mut stats)
            .unwrap();
        out.push(x.clone());
    }
    (out, stats)
}

fn column(chain: &[Vec<f64>], k: usize) -> Vec<f64> {
    chain.iter().map(|x| x[k]).collect()
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

fn var(v: &[f64]) -> f64 {
    let m = mean(v);
    v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (v.len() - 1) as f64
}

#[test]
fn slice_recovers_a_standard_normal() {
    let (chain, stats) = run_chain(&mut |x| -0.5 * x[0] * x[0], &[3.0], 4000, 1);
    let x = column(&chain[200..], 0);
    let ess = effective_sample_size(&x);
    // Mean within 4 Monte Carlo standard errors (sd 1 / sqrt(ESS)); the
    // variance within 4 standard errors of a variance estimate
    // (sqrt(2 / ESS) for a Gaussian).
    assert!(ess > 500.0, "ESS {ess}");
    assert!(mean(&x).abs() < 4.0 / ess.sqrt(), "mean {}", mean(&x));
    assert!(
        (var(&x) - 1.0).abs() < 4.0 * (2.0 / ess).sqrt(),
        "var {}",
        var(&x)
    );
    assert!(stats.evaluations_per_update() < 8.0);
    assert!(stats.first_draw_acceptance() > 0.2 && stats.first_draw_acceptance() < 1.0);
}

#[test]
fn slice_recovers_a_correlated_gaussian() {
    // rho = 0.8, unit variances: precision = [[1, -rho], [-rho, 1]] / (1 - rho^2).
    let rho: f64 = 0.8;
    let q = 1.0 / (1.0 - rho * rho);
    let (chain, _) = run_chain(
        &mut |x| -0.5 * q * (x[0] * x[0] - 2.0 * rho * x[0] * x[1] + x[1] * x[1]),
        &[0.0, 0.0],
        6000,
        2,
    );
    let chain = &chain[200..];
    let (a, b) = (column(chain, 0), column(chain, 1));
    let ess = effective_sample_size(&a).min(effective_sample_size(&b));
    assert!(ess > 300.0, "ESS {ess}");
    let tol = 4.0 / ess.sqrt();
    assert!(mean(&a).abs() < tol && mean(&b).abs() < tol);
    assert!((var(&a) - 1.0).abs() < 4.0 * (2.0 / ess).sqrt());
    assert!((var(&b) - 1.0).abs() < 4.0 * (2.0 / ess).sqrt());
    let (ma, mb) = (mean(&a), mean(&b));
    let cov = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - ma) * (y - mb))
        .sum::<f64>()
        / (a.len() - 1) as f64;
    // sd of a sample correlation ~ (1 - rho^2) / sqrt(ESS).
    assert!(
        (cov - rho).abs() < 4.0 * (1.0 - rho * rho) / ess.sqrt() + 0.02,
        "{cov}"
    );
}

#[test]
fn slice_recovers_a_gamma() {
    // Gamma(shape 3, rate 2): mean 1.5, variance 0.75, support x > 0.
    let (chain, _) = run_chain(
        &mut |x| {
            if x[0] <= 0.0 {
                f64::NEG_INFINITY
            } else {
                2.0 * x[0].ln() - 2.0 * x[0]
            }
        },
        &[1.0],
        5000,
        3,
    );
    let x = column(&chain[200..], 0);
    assert!(x.iter().all(|v| *v > 0.0));
    let ess = effective_sample_size(&x);
    let sd = 0.75f64.sqrt();
    assert!(
        (mean(&x) - 1.5).abs() < 4.0 * sd / ess.sqrt(),
        "{}",
        mean(&x)
    );
    // Variance of the variance estimate: (m4 - s^4) / ESS, m4 = 3 s^4 (1 + 2/shape).
    let m4 = 3.0 * 0.75f64.powi(2) * (1.0 + 2.0 / 3.0);
    let tol = 4.0 * ((m4 - 0.5625) / ess).sqrt();
    assert!((var(&x) - 0.75).abs() < tol, "{}", var(&x));
}

#[test]
fn ess_of_iid_and_ar1_chains() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let iid: Vec<f64> = (0..4000).map(|_| rng.sample(StandardNormal)).collect();
    let e = effective_sample_size(&iid);
    assert!((e / 4000.0 - 1.0).abs() < 0.15, "{e}");
    let phi = 0.9;
    let mut x = 0.0;
    let ar: Vec<f64> = (0..20000)
        .map(|_| {
            let z: f64 = rng.sample(StandardNormal);
            x = phi * x + z;
            x
        })
        .collect();
    // ESS = n (1 - phi) / (1 + phi) = n / 19.
    let e = effective_sample_size(&ar);
    assert!((e / (20000.0 / 19.0) - 1.0).abs() < 0.3, "{e}");
    assert_eq!(effective_sample_size(&[1.0, 1.0, 1.0, 1.0, 1.0]), 5.0);
}

#[test]
fn bad_settings_are_errors_naming_the_field() {
    let cases = [
        (
            McmcParams {
                samples: 0,
                ..McmcParams::default()
            },
            "samples",
        ),
        (
            McmcParams {
                thinning: 0,
                ..McmcParams::default()
            },
            "thinning",
        ),
        (
            McmcParams {
                step_width: 0.0,
                ..McmcParams::default()
            },
            "step_width",
        ),
        (
            McmcParams {
                step_width: f64::NAN,
                ..McmcParams::default()
            },
            "step_width",
        ),
        (
            McmcParams {
                max_step_out: 0,
                ..McmcParams::default()
            },
            "max_step_out",
        ),
    ];
    for (p, field) in cases {
        let e = p.check().unwrap_err();
        assert!(
            matches!(&e, McmcError::BadConfig { field: f, .. } if *f == field),
            "{e}"
        );
        assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
    }
    for (nu, field) in [
        (NuSetting::Fixed { nu: 0.0 }, "nu"),
        (NuSetting::Fixed { nu: -1.0 }, "nu"),
        (
            NuSetting::Sampled {
                lower: 0.0,
                upper: 3.0,
            },
            "nu.lower",
        ),
        (
            NuSetting::Sampled {
                lower: 4.0,
                upper: 3.0,
            },
            "nu.upper",
        ),
    ] {
        let e = StudentTParams {
            nu,
            ..StudentTParams::default()
        }
        .check()
        .unwrap_err();
        assert!(e.to_string().contains(&format!("`{field}`")), "{e}");
    }
    let e = StudentTParams {
        tau2_rate: 0.0,
        ..StudentTParams::default()
    }
    .check()
    .unwrap_err();
    assert!(e.to_string().contains("tau2_rate"), "{e}");
    assert!(SliceSampler::checked(vec![1.0, -1.0], 4).is_err());
}

#[test]
fn non_finite_start_is_an_error() {
    let sampler = SliceSampler::checked(vec![1.0], 4).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut x = [0.0];
    let r = sampler.sweep(
        &mut x,
        f64::NEG_INFINITY,
        &mut |_| 0.0,
        &mut rng,
        &mut SliceStats::default(),
    );
    assert!(matches!(r, Err(McmcError::NonFiniteStart { .. })));
}

fn small_chain() -> McmcConfig {
    McmcParams {
        burn_in: 8,
        samples: 6,
        thinning: 1,
        ..McmcParams::default()
    }
    .check()
    .unwrap()
}

fn bowl_optimizer(n: usize) -> Optimizer {
    let space = Space::from_bounds(&[(0.0, 1.0), (-2.0, 2.0)]).unwrap();
    let params = OptimizerParams {
        candidates: 256,
        restarts: 2,
        ..OptimizerParams::default()
    };
    let mut opt = Optimizer::new(space, params.check().unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for _ in 0..n {
        let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
        let y = 1.0 + 4.0 * (x[0] - 0.3).powi(2) + (x[1] + 0.5).powi(2);
        opt.tell(&x, y + 0.02 * rng.sample::<f64, _>(StandardNormal), 4e-4)
            .unwrap();
    }
    opt
}

#[test]
fn hyperparameter_chain_is_finite_and_near_the_map() {
    let mut opt = bowl_optimizer(10);
    opt.ask().unwrap();
    let state = opt.state();
    let h = state.hyperparameters.clone().unwrap();
    let unit: Vec<Vec<f64>> = state
        .observations
        .iter()
        .map(|o| state.space.to_unit(&o.x).unwrap())
        .collect();
    let y: Vec<f64> = state.observations.iter().map(|o| o.mean).collect();
    let v: Vec<f64> = state.observations.iter().map(|o| o.variance).collect();
    let data = GpData::from_rows(&unit, &y, &v).unwrap();
    let fit = opt.config().fit().clone();
    let s = HyperSamples::sample(&data, &fit, &small_chain(), Some(&h), None).unwrap();
    assert_eq!(s.len(), 6);
    let diag = s.diagnostics();
    assert_eq!(diag.sweeps, 14);
    assert_eq!(diag.parameter_names.len(), 4);
    assert!(diag.effective_sample_sizes.iter().all(|e| *e > 0.0));
    assert!(diag.mean_log_posterior.is_finite());
    for hs in s.hyperparameters().unwrap() {
        for (a, b) in hs.lengthscales().iter().zip(h.lengthscales()) {
            // Within a factor e^3 of the MAP lengthscales.
            assert!((a.ln() - b.ln()).abs() < 3.0, "{a} vs {b}");
        }
    }
    // A cancelled chain stops.
    let flag = std::sync::atomic::AtomicBool::new(true);
    assert!(matches!(
        HyperSamples::sample(&data, &fit, &small_chain(), Some(&h), Some(&flag)),
        Err(McmcError::Cancelled)
    ));
}

#[test]
fn fully_bayesian_proposal_is_inside_the_space_and_reproducible() {
    let mut opt = bowl_optimizer(10);
    // Without stored hyperparameters the chain starts at a fresh MAP fit.
    let cold = fully_bayesian_proposal(&opt.state(), &small_chain(), None).unwrap();
    assert!(!cold.started_at_state_map);
    opt.ask().unwrap();
    let state = opt.state();
    let a = fully_bayesian_proposal(&state, &small_chain(), None).unwrap();
    assert!(a.started_at_state_map);
    assert!(opt.space().check(&a.proposal.x).is_ok());
    assert_eq!(
        a.proposal.source,
        ProposalSource::FullyBayesian { samples: 6 }
    );
    assert!(a.proposal.acquisition.is_finite());
    assert_eq!(a.proposal.observations, 10);
    let b = compute_fully_bayesian(&state, &small_chain()).unwrap();
    assert_eq!(a.proposal, b);
    // The incumbent lies within the observed values (the bowl's minimum is 1).
    let ys: Vec<f64> = state.observations.iter().map(|o| o.mean).collect();
    let lo = ys.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(a.proposal.incumbent_mean > 0.9 && a.proposal.incumbent_mean < lo + 0.1);
    let empty = Optimizer::new(opt.space().clone(), opt.config().clone()).state();
    assert!(matches!(
        compute_fully_bayesian(&empty, &small_chain()),
        Err(McmcError::NoData)
    ));
    // A state whose mean has the bowl is refused, not proposed on as if it
    // had a constant mean.
    let mut with_bowl = state.clone();
    with_bowl.params.mean = crate::basis::MeanFunction::Bowl;
    with_bowl.bowl_weight = Some(0.0);
    let e = compute_fully_bayesian(&with_bowl, &small_chain()).unwrap_err();
    assert!(matches!(e, McmcError::UnsupportedModel(_)));
    assert!(e.to_string().contains("bowl"), "{e}");
}

/// 1-D test function on [0, 1].
fn truth(x: f64) -> f64 {
    (6.0 * x).sin() + 0.5 * x
}

/// `n` points on a grid with noise sd 0.1; every tenth point (from index
/// 3) is a gross outlier `+3`.
fn outlier_data(n: usize, outliers: bool, seed: u64) -> (Vec<Vec<f64>>, Vec<f64>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let rows: Vec<Vec<f64>> = (0..n).map(|i| vec![i as f64 / (n - 1) as f64]).collect();
    let y = rows
        .iter()
        .enumerate()
        .map(|(i, x)| {
            let z: f64 = rng.sample(StandardNormal);
            let gross = if outliers && i % 10 == 3 { 3.0 } else { 0.0 };
            truth(x[0]) + 0.1 * z + gross
        })
        .collect();
    (rows, y)
}

fn student_t_config() -> StudentTConfig {
    StudentTParams {
        chain: McmcParams {
            burn_in: 60,
            samples: 30,
            thinning: 2,
            seed: 5,
            ..McmcParams::default()
        },
        ..StudentTParams::default()
    }
    .check()
    .unwrap()
}

fn rmse_against_truth(pred: &[crate::acquisition::Prediction], grid: &[f64]) -> f64 {
    (pred
        .iter()
        .zip(grid)
        .map(|(p, x)| (p.mean - truth(*x)).powi(2))
        .sum::<f64>()
        / grid.len() as f64)
        .sqrt()
}

fn gaussian_map(data: GpData) -> FittedGp {
    let cfg = FitParams {
        learn_noise: true,
        ..FitParams::default()
    }
    .check()
    .unwrap();
    FittedGp::fit(data, &cfg).unwrap()
}

#[test]
fn student_t_beats_gaussian_map_with_outliers() {
    let (rows, y) = outlier_data(30, true, 21);
    let data = GpData::from_rows(&rows, &y, &[1e-4; 30]).unwrap();
    let grid: Vec<f64> = (0..50).map(|i| i as f64 / 49.0).collect();
    let st = StudentTGp::fit(&data, &student_t_config()).unwrap();
    let pt = st.predict(&grid).unwrap();
    assert!(pt.iter().all(|p| p.is_valid()));
    let map = gaussian_map(data);
    let mut pg = vec![
        crate::acquisition::Prediction {
            mean: 0.0,
            variance: 0.0
        };
        50
    ];
    map.predict_batch(&grid, &mut pg).unwrap();
    let (rt, rg) = (
        rmse_against_truth(&pt, &grid),
        rmse_against_truth(&pg, &grid),
    );
    assert!(rt < 0.5 * rg, "Student-t RMSE {rt}, Gaussian MAP RMSE {rg}");
    assert!(rt < 0.2, "Student-t RMSE {rt}");
    // The outliers get the large latent variances.
    let v = st.outlier_variances();
    let mut inliers: Vec<f64> = (0..30).filter(|i| i % 10 != 3).map(|i| v[i]).collect();
    inliers.sort_by(f64::total_cmp);
    let median = inliers[inliers.len() / 2];
    for i in [3, 13, 23] {
        assert!(
            v[i] > 20.0 * median,
            "V_{i} = {}, inlier median {median}",
            v[i]
        );
    }
    assert_eq!(st.nu_mean(), 4.0);
}

#[test]
fn student_t_and_gaussian_agree_without_outliers() {
    let (rows, y) = outlier_data(20, false, 22);
    let data = GpData::from_rows(&rows, &y, &[1e-4; 20]).unwrap();
    let grid: Vec<f64> = (0..30).map(|i| i as f64 / 29.0).collect();
    let st = StudentTGp::fit(&data, &student_t_config()).unwrap();
    let pt = st.predict(&grid).unwrap();
    let map = gaussian_map(data);
    let mut pg = vec![
        crate::acquisition::Prediction {
            mean: 0.0,
            variance: 0.0
        };
        30
    ];
    map.predict_batch(&grid, &mut pg).unwrap();
    let diff = pt
        .iter()
        .zip(&pg)
        .map(|(a, b)| (a.mean - b.mean).abs())
        .fold(0.0, f64::max);
    // The function ranges over about 2.3; the noise sd is 0.1.
    assert!(diff < 0.1, "max |mu_t - mu_map| = {diff}");
    assert!(rmse_against_truth(&pt, &grid) < 0.12);
}
