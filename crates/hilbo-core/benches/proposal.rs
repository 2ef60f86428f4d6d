//! The optimiser's per-iteration cost on noisy Hartmann-6 data (noise std
//! 0.38, d = 6), read from `bench/peers/data/hartmann6_n{n}.csv`, the very
//! files `bench/peers/peers.py` gives BoTorch and scikit-optimize:
//!
//! - `proposal/n`: a fresh [`Optimizer`] (default config) told all `n`
//!   points, then `ask`: a cold MAP fit plus the log-EI maximisation (the
//!   side-by-side figure; `peers.py` reads
//!   `target/criterion/proposal/<n>/new/estimates.json`);
//! - `proposal_append/n`: an optimiser already fitted on the first `n - 1`
//!   points is told the `n`-th, then `ask`: a warm-started refit plus the
//!   maximisation, the path a live session takes after each evaluation.
//!
//! Building and telling the optimiser is setup, outside the timed part.
//!
//! Run: `cargo bench -p hilbo-core --features parallel --bench proposal`.

use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use hilbo_core::optimizer::{Optimizer, OptimizerConfig};
use hilbo_core::space::Space;
use std::hint::black_box;

const SIZES: [usize; 5] = [10, 25, 50, 100, 250];
const DIM: usize = 6;

fn csv_text(n: usize) -> &'static str {
    match n {
        10 => include_str!("../../../bench/peers/data/hartmann6_n10.csv"),
        25 => include_str!("../../../bench/peers/data/hartmann6_n25.csv"),
        50 => include_str!("../../../bench/peers/data/hartmann6_n50.csv"),
        100 => include_str!("../../../bench/peers/data/hartmann6_n100.csv"),
        250 => include_str!("../../../bench/peers/data/hartmann6_n250.csv"),
        _ => panic!("no data file for n = {n}"),
    }
}

/// Rows `(x, mean, variance)` of a `x1..x6,mean,variance` file.
fn history(n: usize) -> Vec<(Vec<f64>, f64, f64)> {
    csv_text(n)
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|s| s.trim().parse().expect("a number in the benchmark data"))
                .collect();
            assert_eq!(v.len(), DIM + 2, "benchmark row width");
            (v[..DIM].to_vec(), v[DIM], v[DIM + 1])
        })
        .collect()
}

fn told(rows: &[(Vec<f64>, f64, f64)]) -> Optimizer {
    let mut opt = Optimizer::new(Space::unit_cube(DIM), OptimizerConfig::default());
    for (x, m, v) in rows {
        opt.tell(x, *m, *v).expect("valid benchmark row");
    }
    opt
}

fn benches(c: &mut Criterion) {
    let mut group = c.benchmark_group("proposal");
    group.sample_size(20);
    for &n in &SIZES {
        let rows = history(n);
        assert_eq!(rows.len(), n);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_batched(
                || told(&rows),
                |mut opt| black_box(opt.ask().expect("proposal")),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();

    let mut group = c.benchmark_group("proposal_append");
    group.sample_size(20);
    for &n in &SIZES {
        let rows = history(n);
        let mut base = told(&rows[..n - 1]);
        base.ask().expect("proposal on n - 1 points");
        let (x, m, v) = rows[n - 1].clone();
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_batched(
                || base.clone(),
                |mut opt| {
                    opt.tell(&x, m, v).expect("valid row");
                    black_box(opt.ask().expect("proposal"))
                },
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();

    // CPU time per proposal (not a criterion figure): wall-clock medians are
    // inflated when other processes share the cores; the time this thread
    // spent on a CPU (Linux `schedstat`) much less so.
    for &n in &SIZES {
        let rows = history(n);
        let reps = 10;
        let mut cpu_ns = 0u64;
        let mut ok = true;
        for _ in 0..reps {
            let mut opt = told(&rows);
            let (Some(t0), p, Some(t1)) = (thread_cpu_ns(), opt.ask(), thread_cpu_ns()) else {
                ok = false;
                break;
            };
            black_box(p.expect("proposal"));
            cpu_ns += t1 - t0;
        }
        if ok {
            eprintln!(
                "proposal/{n}: {:.2} ms CPU time per cold proposal (mean of {reps})",
                cpu_ns as f64 / reps as f64 * 1e-6
            );
        }
    }
}

/// Nanoseconds this thread has run on a CPU, from `/proc/thread-self/schedstat`.
fn thread_cpu_ns() -> Option<u64> {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()
}

criterion_group!(proposal, benches);
criterion_main!(proposal);
