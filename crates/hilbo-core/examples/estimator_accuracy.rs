//! Accuracy of the metabolic estimators on seeded synthetic conditions.
//!
//! ```sh
//! cargo run --release --example estimator_accuracy -p hilbo-core [-- --conditions 200 --seed 1]
//! ```
//!
//! Each condition: a previous cost `b ~ U(250, 450)` W, a step of
//! `±U(10, 30) %` to `c`, a first-order response with `tau` (42 s, or drawn
//! from `U(30, 60)` s), breaths every 2-3 s with 15 % multiplicative noise,
//! three minutes. The UKF starts from the previous setting's estimate
//! `N(b (1 + 0.02 e), (0.02 b)^2)` (what a completed 2-3 min evaluation
//! gives); "UKF cold" knows nothing and takes its level from the first
//! breath; the tuned UKF is fitted by `tune` to 10 separate training
//! conditions (the exploration phase). The least-squares baseline
//! (Selinger & Donelan, tau = 42 s) fits start and steady state.
//!
//! Printed: median absolute error of `c` at 1 and 2 minutes (W and % of
//! `c`), and the coverage of the 90 % interval `mean ± 1.645 sd` at 1, 2, 3
//! and 5 minutes (conditions last five minutes).
//!
//! Then the calibration tables: `tau ~ U(30, 60)` s with per-condition
//! noise `U(10, 20) %`, the UKF told the true noise or left at its default
//! 15 %, with the mean normalised squared error `(mean - c)^2 / variance`
//! (1 when the variance is right); the same with the wider time-constant
//! prior and drift of the sensitivity analysis in the `metabolic` module
//! docs; and the per-subject check of `tune`: eight subjects, each with its
//! own noise level, tuned on 10 conditions of 3 minutes and evaluated on 100
//! others of the same subject.

#![allow(clippy::needless_range_loop)]

use hilbo_core::Estimate;
use hilbo_core::estimate::{
    EnergyEquation, Estimator, FixedTauLeastSquares, LeastSquaresConfig, MetabolicUkf,
    MetabolicUkfConfig, Recording, SyntheticConfig, TuneConfig, WindowMean, WindowMeanConfig,
    synthetic_breaths, tune,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

struct Condition {
    cost: f64,
    noise_cv: f64,
    previous: Estimate,
    samples: Vec<(f64, f64)>,
}

const CHECKPOINTS: [f64; 4] = [60.0, 120.0, 180.0, 300.0];

fn condition(rng: &mut ChaCha8Rng, random_tau: bool, noise_cv: f64) -> Condition {
    let energy = EnergyEquation::default();
    let b: f64 = rng.random_range(250.0..450.0);
    let step: f64 = rng.random_range(0.10..0.30) * if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    let c = b * (1.0 + step);
    let tau = if random_tau {
        rng.random_range(30.0..60.0)
    } else {
        42.0
    };
    let cfg = SyntheticConfig {
        start_cost: b,
        cost: c,
        tau_s: tau,
        duration_s: 300.0,
        noise_cv,
        ..Default::default()
    };
    let breaths = synthetic_breaths(&cfg, rng).expect("valid synthetic config");
    let e: f64 = StandardNormal.sample(rng);
    let prev_sd = 0.02 * b;
    Condition {
        cost: c,
        noise_cv,
        previous: Estimate::new(b + prev_sd * e, prev_sd * prev_sd).expect("finite"),
        samples: breaths
            .iter()
            .map(|br| (br.time_s, energy.power(br.vo2_ml_min, br.vco2_ml_min)))
            .collect(),
    }
}

#[derive(Default)]
struct Tally {
    err: [Vec<f64>; 4],
    rel: [Vec<f64>; 4],
    nees: [f64; 4],
    covered: [usize; 4],
    n: [usize; 4],
}

impl Tally {
    fn coverage(&self, k: usize) -> f64 {
        100.0 * self.covered[k] as f64 / self.n[k] as f64
    }
}

fn run(est: &mut dyn Estimator, cond: &Condition, use_previous: bool, tally: &mut Tally) {
    if use_previous {
        est.reset_from(cond.previous);
    } else {
        est.reset();
    }
    let mut at: [Option<Estimate>; 4] = [None; 4];
    for &(t, z) in &cond.samples {
        let r = est.update(t, z);
        for (k, &cp) in CHECKPOINTS.iter().enumerate() {
            if t <= cp {
                at[k] = r.as_ref().ok().copied();
            }
        }
    }
    for k in 0..4 {
        tally.n[k] += 1;
        match at[k] {
            Some(e) => {
                let d = (e.mean() - cond.cost).abs();
                tally.err[k].push(d);
                tally.rel[k].push(100.0 * d / cond.cost);
                tally.nees[k] += d * d / e.variance();
                if d <= 1.645 * e.std_dev() {
                    tally.covered[k] += 1;
                }
            }
            None => {
                tally.err[k].push(f64::INFINITY);
                tally.rel[k].push(f64::INFINITY);
            }
        }
    }
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let get = |flag: &str, default: u64| -> u64 {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(default)
    };
    let n = get("--conditions", 200) as usize;
    let seed = get("--seed", 1);

    for (scenario, random_tau) in [("tau = 42 s", false), ("tau ~ U(30, 60) s", true)] {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let training: Vec<Condition> = (0..10)
            .map(|_| condition(&mut rng, random_tau, 0.15))
            .collect();
        let conditions: Vec<Condition> = (0..n)
            .map(|_| condition(&mut rng, random_tau, 0.15))
            .collect();
        let base = MetabolicUkfConfig::default();
        let tuned = tune(&base, &recordings(&training), &TuneConfig::default()).expect("tuning");

        let mut ukf = MetabolicUkf::new(base).expect("config");
        let mut ukf_tuned = MetabolicUkf::new(tuned.config).expect("config");
        let mut ls = FixedTauLeastSquares::new(LeastSquaresConfig::default()).expect("config");
        let mut window = WindowMean::new(WindowMeanConfig::default()).expect("config");
        let mut rows: Vec<(&str, Tally)> = vec![
            ("UKF", Tally::default()),
            ("UKF tuned", Tally::default()),
            ("UKF cold", Tally::default()),
            ("least squares", Tally::default()),
            ("window 120 s", Tally::default()),
        ];
        for c in &conditions {
            run(&mut ukf, c, true, &mut rows[0].1);
            run(&mut ukf_tuned, c, true, &mut rows[1].1);
            run(&mut ukf, c, false, &mut rows[2].1);
            run(&mut ls, c, false, &mut rows[3].1);
            run(&mut window, c, false, &mut rows[4].1);
        }
        println!(
            "\n{n} conditions, {scenario}, 15 % noise, 2-3 s breaths, steps ±10-30 % (seed {seed})"
        );
        println!(
            "tuned on 10 training conditions: measurement_cv = {:.3}, drift_cv_per_min = {:.4}",
            tuned.config.measurement_cv, tuned.config.drift_cv_per_min
        );
        println!(
            "| estimator | median abs err 1 min (W, %) | median abs err 2 min (W, %) | 90 % coverage 1 / 2 / 3 / 5 min |"
        );
        println!("|---|---|---|---|");
        for (name, t) in &rows {
            println!(
                "| {name} | {:.1} ({:.1} %) | {:.1} ({:.1} %) | {:.1} / {:.1} / {:.1} / {:.1} % |",
                median(&t.err[0]),
                median(&t.rel[0]),
                median(&t.err[1]),
                median(&t.rel[1]),
                t.coverage(0),
                t.coverage(1),
                t.coverage(2),
                t.coverage(3),
            );
        }
    }

    // Calibration: noise U(10, 20) %, tau ~ U(30, 60) s.
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let conditions: Vec<Condition> = (0..n)
        .map(|_| {
            let cv = rng.random_range(0.10..0.20);
            condition(&mut rng, true, cv)
        })
        .collect();
    let base = MetabolicUkfConfig::default();
    let wide = MetabolicUkfConfig {
        log_tau_correlation: 0.98,
        drift_cv_per_min: 0.01,
        ..base
    };
    println!(
        "\ncalibration: {n} conditions, tau ~ U(30, 60) s, noise U(10, 20) %, 2-3 s breaths, steps ±10-30 % (seed {seed})"
    );
    println!(
        "| UKF | 90 % coverage 1 / 2 / 3 / 5 min | mean (mean - c)^2 / variance 1 / 2 / 3 / 5 min |"
    );
    println!("|---|---|---|");
    for (name, cfg, known) in [
        ("defaults, measurement_cv = the true noise", base, true),
        ("defaults, measurement_cv = 0.15", base, false),
        (
            "log_tau_correlation 0.98, drift 0.01, true noise",
            wide,
            true,
        ),
    ] {
        let mut t = Tally::default();
        for c in &conditions {
            let cfg = MetabolicUkfConfig {
                measurement_cv: if known {
                    c.noise_cv
                } else {
                    cfg.measurement_cv
                },
                ..cfg
            };
            let mut f = MetabolicUkf::new(cfg).expect("config");
            run(&mut f, c, true, &mut t);
        }
        let nees = |k: usize| t.nees[k] / t.n[k] as f64;
        println!(
            "| {name} | {:.1} / {:.1} / {:.1} / {:.1} % | {:.2} / {:.2} / {:.2} / {:.2} |",
            t.coverage(0),
            t.coverage(1),
            t.coverage(2),
            t.coverage(3),
            nees(0),
            nees(1),
            nees(2),
            nees(3)
        );
    }

    // Tuning on a subject's own data.
    println!(
        "\nper-subject tuning: 10 conditions of 3 min to tune, 100 to evaluate, tau ~ U(30, 60) s (seed {seed})"
    );
    println!(
        "| subject | noise | drift prior | tuned cv | tuned drift | 90 % coverage 1 / 2 / 3 / 5 min |"
    );
    println!("|---|---|---|---|---|---|");
    let mut rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(1));
    let mut pooled = [Tally::default(), Tally::default()];
    for subject in 0..8 {
        let cv = rng.random_range(0.10..0.20);
        let conds: Vec<Condition> = (0..110).map(|_| condition(&mut rng, true, cv)).collect();
        let mut training = recordings(&conds[..10]);
        for r in &mut training {
            r.samples.retain(|s| s.0 <= 180.0);
        }
        for (i, prior) in [Some(1.0), None].into_iter().enumerate() {
            let options = TuneConfig {
                drift_prior_log_sd: prior,
                ..TuneConfig::default()
            };
            let tuned = tune(&base, &training, &options).expect("tuning");
            let mut f = MetabolicUkf::new(tuned.config).expect("config");
            let mut t = Tally::default();
            for c in &conds[10..] {
                run(&mut f, c, true, &mut t);
                run(&mut f, c, true, &mut pooled[i]);
            }
            println!(
                "| {subject} | {:.1} % | {} | {:.3} | {:.4} | {:.0} / {:.0} / {:.0} / {:.0} % |",
                100.0 * cv,
                prior.map_or("none (ML)".to_string(), |s| format!("ln-sd {s}")),
                tuned.config.measurement_cv,
                tuned.config.drift_cv_per_min,
                t.coverage(0),
                t.coverage(1),
                t.coverage(2),
                t.coverage(3),
            );
        }
    }
    for (i, name) in ["ln-sd 1 (default)", "none (ML)"].iter().enumerate() {
        let t = &pooled[i];
        println!(
            "| all 800 | | {name} | | | {:.1} / {:.1} / {:.1} / {:.1} % |",
            t.coverage(0),
            t.coverage(1),
            t.coverage(2),
            t.coverage(3),
        );
    }
}

fn recordings(conditions: &[Condition]) -> Vec<Recording> {
    conditions
        .iter()
        .map(|c| Recording {
            samples: c.samples.clone(),
            previous: Some(c.previous),
        })
        .collect()
}
