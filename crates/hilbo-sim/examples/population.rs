//! The virtual population as a Markdown table: per member its half, the
//! achievable reduction, noise, tau, effort, sensitivity, the optimum and
//! how hard its landscape is (the mean share of the achievable reduction of
//! a uniformly random setting, and the fraction of the box within 10 % of
//! the achievable reduction). The last rows give the same two figures for
//! the built-in virtual subject of `hilbo run` (seeds 0-19) for comparison.
//!
//! ```sh
//! cargo run --release -p hilbo-sim --example population
//! ```

use hilbo_core::space::{Parameter, Space};
use hilbo_sim::population::Population;
use hilbo_sim::subject::VirtualSubject;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn difficulty(v: &VirtualSubject, space: &Space, seed: u64) -> (f64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = 20_000;
    let (mut sum, mut near) = (0.0, 0);
    for _ in 0..n {
        let u: Vec<f64> = (0..6).map(|_| rng.random::<f64>()).collect();
        let x = space.from_unit(&u).expect("unit point");
        let s = v.share_of_reduction(&x).expect("valid setting");
        sum += s;
        if s >= 0.9 {
            near += 1;
        }
    }
    (sum / n as f64, near as f64 / n as f64)
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let space = Space::new(vec![
        Parameter::new("peak_force", 80.0, 300.0)?,
        Parameter::new("onset", 0.0, 12.0)?,
        Parameter::new("peak_timing", 15.0, 35.0)?,
        Parameter::new("offset_timing", 38.0, 60.0)?,
        Parameter::new("curvature1", 0.1, 0.9)?,
        Parameter::new("curvature2", 0.1, 0.9)?,
    ])?;
    let p = Population::new(&space)?;
    println!(
        "| # | half | R % | noise % | tau s | eta | sensitivity | optimum (F, on, pk, off, c1, c2) | random share % | box within 10 % |"
    );
    println!("|---|---|---|---|---|---|---|---|---|---|");
    for m in p.members() {
        let v = &m.subject;
        let o = v.optimum();
        let (mean, near) = difficulty(v, &space, m.index as u64);
        println!(
            "| {} | {:?} | {:.1} | {:.1} | {:.0} | {:.2} | {:.2} | {:.0}, {:.1}, {:.1}, {:.1}, {:.2}, {:.2} | {:.1} | {:.2} % |",
            m.index,
            m.split,
            100.0 * v.reduction(),
            100.0 * m.noise_cv,
            m.tau_s,
            v.effort(),
            m.sensitivity,
            o[0],
            o[1],
            o[2],
            o[3],
            o[4],
            o[5],
            100.0 * mean,
            100.0 * near
        );
    }
    let (mut a, mut b) = (0.0, 0.0);
    for seed in 0..20 {
        let v = VirtualSubject::new(seed, &space)?;
        let (mean, near) = difficulty(&v, &space, seed);
        a += mean / 20.0;
        b += near / 20.0;
    }
    println!(
        "\nbuilt-in virtual subject, seeds 0-19: random share {:.1} %, box within 10 % {:.2} %",
        100.0 * a,
        100.0 * b
    );
    let (mut a, mut b) = (0.0, 0.0);
    for m in p.members() {
        let (mean, near) = difficulty(&m.subject, &space, m.index as u64);
        a += mean / 40.0;
        b += near / 40.0;
    }
    println!(
        "population: random share {:.1} %, box within 10 % {:.2} %",
        100.0 * a,
        100.0 * b
    );
    Ok(())
}
