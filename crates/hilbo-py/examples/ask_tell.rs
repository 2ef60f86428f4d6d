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

/// Hartmann-6, minimum -3.32237.
fn hartmann6(x: &[f64]) -> f64 {
    let mut total = 0.0;
    for i in 0..4 {
        let mut inner = 0.0;
        for j in 0..6 {
            inner += A[i][j] * (x[j] - P[i][j]).powi(2);
        }
        total -= ALPHA[i] * (-inner).exp();
    }
    total
}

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
        let y = hartmann6(&x);
        best = best.min(y);
        opt.tell(&x, y, 1e-4)?;
    }
    for _ in explore..evaluations {
        let x = opt.ask()?.x;
        let y = hartmann6(&x);
        best = best.min(y);
        opt.tell(&x, y, 1e-4)?;
    }
    let seconds = start.elapsed().as_secs_f64();
    println!("rust: {evaluations} evaluations in {seconds:.3} s, best {best:.6}");
    Ok(())
}
