//! GP benchmarks on noisy Hartmann-6 data (noise std 0.38, the function's
//! standard deviation over the cube), d = 6:
//!
//! - `gp_fit_cold/n`: MAP fit from scratch (`FittedGp::fit`, default config);
//! - `gp_append_refit/n`: append the n-th point to a model fitted on n - 1
//!   points (O(n^2) factor update) and refit warm-started (`refit`);
//! - `gp_append_refit_ask/n`: the same plus maximising log-EI over the cube
//!   with the default acquisition optimiser (the per-iteration cost of the
//!   optimiser: MAP fit + acquisition optimisation);
//! - `gp_lml_grad/n`: one log-marginal-likelihood value and gradient.
//!
//! Run: `cargo bench -p hilbo-core --features parallel --bench gp`.

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use hilbo_core::acquisition::{
    AcquisitionFunction, AcquisitionKind, AcquisitionOptimizer, AcquisitionOptimizerConfig,
    SurrogateObjective,
};
use hilbo_core::fit::{FitConfig, FittedGp};
use hilbo_core::gp::{GpData, LmlWorkspace};
use hilbo_core::kernel::KernelKind;
use hilbo_core::linalg::JitterPolicy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::hint::black_box;

const NOISE_STD: f64 = 0.38;
const SIZES: [usize; 5] = [10, 25, 50, 100, 250];

/// Hartmann-6 (minimum -3.32237 at (0.20169, 0.150011, 0.476874, 0.275332,
/// 0.311652, 0.6573)).
fn hartmann6(x: &[f64]) -> f64 {
    const ALPHA: [f64; 4] = [1.0, 1.2, 3.0, 3.2];
    const A: [[f64; 6]; 4] = [
        [10.0, 3.0, 17.0, 3.5, 1.7, 8.0],
        [0.05, 10.0, 17.0, 0.1, 8.0, 14.0],
        [3.0, 3.5, 1.7, 10.0, 17.0, 8.0],
        [17.0, 8.0, 0.05, 10.0, 0.1, 14.0],
    ];
    const P: [[f64; 6]; 4] = [
        [0.1312, 0.1696, 0.5569, 0.0124, 0.8283, 0.5886],
        [0.2329, 0.4135, 0.8307, 0.3736, 0.1004, 0.9991],
        [0.2348, 0.1451, 0.3522, 0.2883, 0.3047, 0.6650],
        [0.4047, 0.8828, 0.8732, 0.5743, 0.1091, 0.0381],
    ];
    -(0..4)
        .map(|i| {
            let e: f64 = (0..6).map(|j| A[i][j] * (x[j] - P[i][j]).powi(2)).sum();
            ALPHA[i] * (-e).exp()
        })
        .sum::<f64>()
}

fn data(n: usize, seed: u64) -> GpData {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let x: Vec<f64> = (0..n * 6).map(|_| rng.random_range(0.0..1.0)).collect();
    let y: Vec<f64> = x
        .chunks_exact(6)
        .map(|p| hartmann6(p) + NOISE_STD * rng.sample::<f64, _>(StandardNormal))
        .collect();
    GpData::new(x, 6, y, vec![NOISE_STD * NOISE_STD; n]).expect("valid benchmark data")
}

fn prefix(d: &GpData, n: usize) -> GpData {
    GpData::new(
        d.inputs()[..n * 6].to_vec(),
        6,
        d.observations()[..n].to_vec(),
        d.noise_variances()[..n].to_vec(),
    )
    .expect("valid prefix")
}

fn incumbent(model: &FittedGp) -> f64 {
    (0..model.len())
        .map(|i| {
            model
                .predict(model.data().point(i))
                .map(|p| p.mean)
                .unwrap_or(f64::INFINITY)
        })
        .fold(f64::INFINITY, f64::min)
}

fn benches(c: &mut Criterion) {
    let config = FitConfig::default();
    let mut group = c.benchmark_group("gp_fit_cold");
    group.sample_size(20);
    for &n in &SIZES {
        let d = data(n, 1);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_batched(
                || d.clone(),
                |d| black_box(FittedGp::fit(d, &config).expect("fit")),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();

    let mut group = c.benchmark_group("gp_append_refit");
    group.sample_size(20);
    for &n in &SIZES {
        let d = data(n, 1);
        let base = FittedGp::fit(prefix(&d, n - 1), &config).expect("fit");
        let (x, y) = (d.point(n - 1).to_vec(), d.observations()[n - 1]);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_batched(
                || base.clone(),
                |mut m| {
                    m.append(&x, y, NOISE_STD * NOISE_STD).expect("append");
                    black_box(m.refit(&config).expect("refit"))
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();

    let mut group = c.benchmark_group("gp_append_refit_ask");
    group.sample_size(20);
    for &n in &SIZES {
        let d = data(n, 1);
        let base = FittedGp::fit(prefix(&d, n - 1), &config).expect("fit");
        let (x, y) = (d.point(n - 1).to_vec(), d.observations()[n - 1]);
        let mut optimizer = AcquisitionOptimizer::new(AcquisitionOptimizerConfig::default());
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_batched(
                || base.clone(),
                |mut m| {
                    m.append(&x, y, NOISE_STD * NOISE_STD).expect("append");
                    let m = m.refit(&config).expect("refit");
                    let f = AcquisitionFunction::new(
                        AcquisitionKind::LogExpectedImprovement { xi: 0.0 },
                        incumbent(&m),
                    )
                    .expect("acquisition");
                    let mut objective = SurrogateObjective::new(&m, f).expect("objective");
                    black_box(optimizer.optimize(&mut objective, &[]).expect("optimum"))
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();

    let mut group = c.benchmark_group("gp_lml_grad");
    for &n in &SIZES {
        let d = data(n, 1);
        let mut ws = LmlWorkspace::new(
            &d,
            KernelKind::Matern52,
            false,
            0.0,
            JitterPolicy::default(),
        )
        .expect("workspace");
        let theta = [-1.0, -0.8, -0.6, -0.9, -1.1, -0.7, 0.0, 0.0];
        let mut grad = [0.0; 8];
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| black_box(ws.value_and_grad(&theta, &mut grad).expect("lml")))
        });
    }
    group.finish();

    // Fit statistics for the report (not timed).
    for &n in &SIZES {
        let d = data(n, 1);
        let cold = FittedGp::fit(d.clone(), &config).expect("fit");
        let base = FittedGp::fit(prefix(&d, n - 1), &config).expect("fit");
        let mut m = base.clone();
        m.append(
            d.point(n - 1),
            d.observations()[n - 1],
            NOISE_STD * NOISE_STD,
        )
        .expect("append");
        let warm = m.refit(&config).expect("refit");
        let h = cold.hyperparameters();
        eprintln!(
            "n = {n}: cold {} evals / {} iters, log posterior {:.4}; warm {} evals, log posterior {:.4}; lengthscales {:?}, s2 {:.3}",
            cold.report().evaluations,
            cold.report().iterations,
            cold.report().log_posterior,
            warm.report().evaluations,
            warm.report().log_posterior,
            h.lengthscales()
                .iter()
                .map(|l| (l * 100.0).round() / 100.0)
                .collect::<Vec<_>>(),
            h.signal_variance(),
        );
    }
}

criterion_group!(gp, benches);
criterion_main!(gp);
