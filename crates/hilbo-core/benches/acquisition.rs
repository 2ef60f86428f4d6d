//! Acquisition benchmarks: log-EI evaluation, and the acquisition optimiser
//! on an analytic toy surrogate in d = 6.
//!
//! Run: `cargo bench -p hilbo-core --features parallel --bench acquisition`.

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use hilbo_core::acquisition::{
    AcquisitionFunction, AcquisitionKind, AcquisitionOptimizer, AcquisitionOptimizerConfig,
    Prediction, Surrogate, SurrogateObjective, expected_improvement, log_expected_improvement,
};
use hilbo_core::design::sobol_flat;
use std::hint::black_box;

/// mean = sum c_i (x_i - a_i)^2, variance = v0 (0.3 + 0.7 mean_i sin^2(w x_i)).
struct Bowl {
    centre: Vec<f64>,
    curvature: Vec<f64>,
    v0: f64,
    w: f64,
}

#[derive(Debug)]
struct Never;
impl std::fmt::Display for Never {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("never")
    }
}
impl std::error::Error for Never {}

impl Bowl {
    fn new(d: usize) -> Self {
        Self {
            centre: (0..d)
                .map(|i| 0.2 + 0.06 * ((i * 7 + 3) % 10) as f64)
                .collect(),
            curvature: (0..d).map(|i| 1.0 + 0.5 * i as f64).collect(),
            v0: 0.01,
            w: 6.0,
        }
    }
}

impl Surrogate for Bowl {
    type Error = Never;
    fn dim(&self) -> usize {
        self.centre.len()
    }
    fn predict(&self, x: &[f64]) -> Result<Prediction, Never> {
        let d = x.len() as f64;
        let mut mean = 0.0;
        let mut s = 0.0;
        for ((xi, c), k) in x.iter().zip(&self.centre).zip(&self.curvature) {
            mean += k * (xi - c).powi(2);
            s += (self.w * xi).sin().powi(2) / d;
        }
        Ok(Prediction {
            mean,
            variance: self.v0 * (0.3 + 0.7 * s),
        })
    }
    fn predict_with_grad(
        &self,
        x: &[f64],
        dm: &mut [f64],
        dv: &mut [f64],
    ) -> Result<Prediction, Never> {
        let d = x.len() as f64;
        for i in 0..x.len() {
            dm[i] = 2.0 * self.curvature[i] * (x[i] - self.centre[i]);
            dv[i] = self.v0 * 0.7 / d * self.w * (2.0 * self.w * x[i]).sin();
        }
        self.predict(x)
    }
}

fn bench_values(c: &mut Criterion) {
    // 1024 predictions spanning z from -50 to 5 (incumbent 0, sigma 1).
    let preds: Vec<Prediction> = (0..1024)
        .map(|i| Prediction {
            mean: 50.0 - 55.0 * i as f64 / 1023.0,
            variance: 1.0,
        })
        .collect();
    c.bench_function("log_ei_1024_points_z_-50_to_5", |b| {
        b.iter(|| {
            let mut s = 0.0;
            for p in &preds {
                s += log_expected_improvement(black_box(*p), 0.0, 0.0).value;
            }
            s
        })
    });
    c.bench_function("ei_1024_points_z_-50_to_5", |b| {
        b.iter(|| {
            let mut s = 0.0;
            for p in &preds {
                s += expected_improvement(black_box(*p), 0.0, 0.0).value;
            }
            s
        })
    });
}

fn bench_optimiser(c: &mut Criterion) {
    let d = 6;
    let bowl = Bowl::new(d);
    let f = AcquisitionFunction::new(AcquisitionKind::log_expected_improvement(0.0).unwrap(), 0.0)
        .unwrap();
    let mut group = c.benchmark_group("acquisition_optimiser_d6");
    group.sample_size(30);
    let mut opt = AcquisitionOptimizer::new(AcquisitionOptimizerConfig::default());
    group.bench_function("log_ei_2048_candidates_10_restarts_cached_design", |b| {
        b.iter(|| {
            let mut obj = SurrogateObjective::new(&bowl, f).unwrap();
            black_box(opt.optimize(&mut obj, &[]).unwrap())
        })
    });
    group.bench_function("log_ei_2048_candidates_10_restarts_fresh_design", |b| {
        b.iter_batched(
            || AcquisitionOptimizer::new(AcquisitionOptimizerConfig::default()),
            |mut opt| {
                let mut obj = SurrogateObjective::new(&bowl, f).unwrap();
                black_box(opt.optimize(&mut obj, &[]).unwrap())
            },
            BatchSize::SmallInput,
        )
    });
    group.finish();
    c.bench_function("sobol_flat_2048x6", |b| {
        b.iter(|| sobol_flat(2048, 6, black_box(1)))
    });
}

criterion_group!(benches, bench_values, bench_optimiser);
criterion_main!(benches);
