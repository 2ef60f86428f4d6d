//! Fully Bayesian proposal benchmark on noisy Hartmann-6 (d = 6), the data
//! of `bench/peers/data/hartmann6_n{n}.csv` shared with the BoTorch peer
//! (`bench/peers/peers.py run --fully-bayesian`):
//!
//! - `mcmc_proposal/n`: [`compute_fully_bayesian`] with the default chain
//!   (64 burn-in sweeps, 32 kept samples, thinning 2, i.e. 128 coordinate-wise
//!   slice sweeps over the 8 hyperparameters) warm-started from the MAP
//!   hyperparameters, then log-EI averaged over the 32 samples and
//!   maximised with the default acquisition optimiser (2048 Sobol
//!   candidates, 10 L-BFGS restarts). The MAP fit is setup, outside the
//!   timed part (in the anytime proposer it is the previous ask's).
//!
//! Before timing, one untimed run per size prints the chain's effective
//! sample size (the minimum over the hyperparameters) and effective samples
//! per second of the whole proposal.
//!
//! Run: `cargo bench -p hilbo-core --features parallel --bench mcmc`.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Instant;

use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use hilbo_core::mcmc::{McmcConfig, compute_fully_bayesian, fully_bayesian_proposal};
use hilbo_core::optimizer::{Optimizer, OptimizerConfig, OptimizerState};
use hilbo_core::space::Space;

const SIZES: [usize; 3] = [10, 25, 50];

fn load(n: usize) -> Vec<(Vec<f64>, f64, f64)> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../bench/peers/data")
        .join(format!("hartmann6_n{n}.csv"));
    let text = std::fs::read_to_string(&path).expect("benchmark data file");
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|s| s.trim().parse().expect("number"))
                .collect();
            (v[..6].to_vec(), v[6], v[7])
        })
        .collect()
}

fn state(n: usize) -> OptimizerState {
    let mut opt = Optimizer::new(Space::unit_cube(6), OptimizerConfig::default());
    for (x, y, v) in load(n) {
        opt.tell(&x, y, v).expect("valid observation");
    }
    opt.model().expect("MAP fit");
    opt.state()
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("mcmc_proposal");
    group.sample_size(10);
    let config = McmcConfig::default();
    for n in SIZES {
        let s = state(n);
        let t = Instant::now();
        let r = fully_bayesian_proposal(&s, &config, None).expect("proposal");
        let secs = t.elapsed().as_secs_f64();
        let ess = r.diagnostics.min_effective_sample_size();
        eprintln!(
            "mcmc_proposal/{n}: {} hyperparameters, min ESS {ess:.1} ({:?}), {:.1} effective samples/s, \
             {:.2} evaluations/update, first-draw acceptance {:.2}",
            r.diagnostics.effective_sample_sizes.len(),
            r.diagnostics
                .effective_sample_sizes
                .iter()
                .map(|e| (e * 10.0).round() / 10.0)
                .collect::<Vec<_>>(),
            ess / secs,
            r.diagnostics.stats.evaluations_per_update(),
            r.diagnostics.stats.first_draw_acceptance(),
        );
        group.bench_with_input(BenchmarkId::from_parameter(n), &s, |b, s| {
            b.iter(|| black_box(compute_fully_bayesian(s, &config).expect("proposal")))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
