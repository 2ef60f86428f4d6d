//! The Rust side of `bench/python/ask_tell.py`: a 200-evaluation ask/tell
//! loop on Hartmann-6 (8 Sobol exploration points, then 192 proposals, each
//! evaluation told with variance 1e-4), timed as a whole. The Python script
//! runs the same loop through `import hilbo`; both print the wall-clock
//! time and the best value found, which agree when the two loops made the
//! same proposals.
//!
//! Run: `cargo run --release -p hilbo-py --example ask_tell [-- EVALUATIONS]`.

use std::time::Instant;

use hilbo_core::design::sobol;
use hilbo_core::optimizer::{Optimizer, OptimizerConfig, OptimizerError};
use hilbo_core::space::Space;
use hilbo_sim::functions::Benchmark;

fn main() -> Result<(), OptimizerError> {
    let evaluations: usize = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(200);
    let explore = 8.min(evaluations);
    let start = Instant::now();
    let space = Space::unit_cube(6);
    let mut opt = Optimizer::new(space.clone(), OptimizerConfig::default());
    let mut best = f64::INFINITY;
    for u in sobol(explore, 6, 0) {
        let x = space.from_unit(&u)?;
        let y = Benchmark::Hartmann6.value_unchecked(&x);
        best = best.min(y);
        opt.tell(&x, y, 1e-4)?;
    }
    for _ in explore..evaluations {
        let x = opt.ask()?.x;
        let y = Benchmark::Hartmann6.value_unchecked(&x);
        best = best.min(y);
        opt.tell(&x, y, 1e-4)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    println!("rust: {evaluations} evaluations in {seconds:.3} s, best {best:.6}");
    Ok(())
}
