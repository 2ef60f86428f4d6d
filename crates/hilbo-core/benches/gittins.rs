//! Gittins index tables: the full table for an evaluation of N = 45
//! measurements (discount 1 - 1/45, every state within 45 steps of the
//! uniform prior, tolerance 1e-6), and an O(1) lookup.
//!
//! `cargo bench -p hilbo-core --features parallel --bench gittins`

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use hilbo_core::stopping::GittinsParams;

fn table(c: &mut Criterion) {
    let n = 45;
    let spec = GittinsParams::new(1.0 - 1.0 / n as f64)
        .with_tolerance(1e-6)
        .check()
        .expect("valid settings");
    let t = spec.table(n).expect("table");
    eprintln!(
        "N = {n}: {} states, truncation depth {} (prior state), {} Newton steps in all ({:.2} per state), truncation bound at that depth {:.2e}",
        t.len(),
        t.max_depth(),
        t.newton_steps(),
        t.newton_steps() as f64 / t.len() as f64,
        spec.truncation_bound(2.0, t.max_depth()),
    );
    let mut group = c.benchmark_group("gittins");
    group.sample_size(10);
    group.bench_function("table_n45_tol1e-6", |b| {
        b.iter(|| spec.table(black_box(n)).expect("table"))
    });
    group.bench_function("single_index_prior_tol1e-6", |b| {
        b.iter(|| spec.index(black_box(0), black_box(0)).expect("index"))
    });
    group.finish();
    c.bench_function("gittins_lookup", |b| {
        let mut k = 0usize;
        b.iter(|| {
            k = (k + 7) % 45;
            t.get(black_box(k / 2), black_box(k - k / 2))
        })
    });
}

criterion_group!(benches, table);
criterion_main!(benches);
