use super::*;

fn sphere(u: &[f64]) -> f64 {
    u.iter().map(|v| (v - 0.3).powi(2)).sum()
}

/// Rosenbrock on `[-2, 2]^n` mapped to the cube: minimum 0 at `u = 0.75`.
fn rosenbrock(u: &[f64]) -> f64 {
    let x: Vec<f64> = u.iter().map(|v| 4.0 * v - 2.0).collect();
    x.windows(2)
        .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
        .sum()
}

/// Evaluations until the best cost of a generation is below `target`
/// (`None` within `max_evals`); checks every point and mean on the way.
fn run(f: fn(&[f64]) -> f64, seed: u64, target: f64, max_evals: usize) -> (Option<usize>, Cmaes) {
    let mut config = CmaesConfig::new(6);
    config.seed = seed;
    let mut es = Cmaes::new(&config).unwrap();
    let mut evals = 0;
    while evals < max_evals {
        let xs = es.ask();
        assert!(xs.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
        let fs: Vec<f64> = xs.iter().map(|x| f(x)).collect();
        evals += xs.len();
        es.tell(&xs, &fs).unwrap();
        assert!(es.mean().iter().all(|v| (0.0..=1.0).contains(v)));
        if fs.iter().copied().fold(f64::INFINITY, f64::min) < target {
            return (Some(evals), es);
        }
    }
    (None, es)
}

#[test]
fn tutorial_defaults_in_six_dimensions() {
    assert_eq!(default_population(6), 9);
    assert_eq!(default_population(2), 6);
    assert_eq!(default_population(1), 4);
    let es = Cmaes::new(&CmaesConfig::new(6)).unwrap();
    assert_eq!(es.population(), 9);
    assert_eq!(es.parents(), 4);
    let w: f64 = es.weights.iter().sum();
    assert!((w - 1.0).abs() < 1e-12);
    assert!(es.weights.windows(2).all(|p| p[0] > p[1]));
    // mu_eff of lambda = 9: 1 / sum w_i^2 with w' = ln 5 - ln i.
    let raw: Vec<f64> = (1..=4).map(|i| 5f64.ln() - (i as f64).ln()).collect();
    let s: f64 = raw.iter().sum();
    let expect = 1.0 / raw.iter().map(|r| (r / s).powi(2)).sum::<f64>();
    assert!((es.mu_eff() - expect).abs() < 1e-12);
    assert!(es.mu_eff() > 2.5 && es.mu_eff() < 3.0);
    assert_eq!(es.mean(), &[0.5; 6]);
}

#[test]
fn converges_on_the_sphere_in_six_dimensions() {
    for seed in 0..5 {
        let (evals, es) = run(sphere, seed, 1e-10, 3000);
        let evals = evals.unwrap_or_else(|| panic!("seed {seed}: no convergence"));
        // About 1000 evaluations (110 generations of 9) in 6-D.
        assert!((500..=2000).contains(&evals), "seed {seed}: {evals}");
        assert!(es.mean().iter().all(|v| (v - 0.3).abs() < 1e-4));
        assert!(es.sigma() < 1e-3);
    }
}

#[test]
fn converges_on_rosenbrock_in_six_dimensions() {
    let mut solved = 0;
    for seed in 0..5 {
        let (evals, es) = run(rosenbrock, seed, 1e-8, 15_000);
        if let Some(e) = evals {
            assert!(e > 1000, "seed {seed}: {e} is implausibly fast");
            assert!(
                es.mean().iter().all(|v| (v - 0.75).abs() < 1e-3),
                "seed {seed}"
            );
            solved += 1;
        }
    }
    // Rosenbrock has a local minimum near x_1 = -1 that a small population
    // finds now and then; most runs find the global one.
    assert!(solved >= 4, "{solved} of 5 solved");
}

#[test]
fn an_optimum_on_a_bound_is_approached_from_inside() {
    let corner = |u: &[f64]| u.iter().map(|v| v * v).sum::<f64>();
    let mut es = Cmaes::new(&CmaesConfig::new(6)).unwrap();
    for _ in 0..200 {
        let xs = es.ask();
        assert!(xs.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
        let fs: Vec<f64> = xs.iter().map(|x| corner(x)).collect();
        es.tell(&xs, &fs).unwrap();
        assert!(es.mean().iter().all(|v| (0.0..=1.0).contains(v)));
    }
    assert!(es.mean().iter().all(|v| *v < 0.01), "{:?}", es.mean());
}

#[test]
fn a_seed_fixes_every_candidate_and_another_changes_them() {
    let gens = |seed| {
        let mut c = CmaesConfig::new(6);
        c.seed = seed;
        let mut es = Cmaes::new(&c).unwrap();
        let mut all = Vec::new();
        for _ in 0..5 {
            let xs = es.ask();
            let fs: Vec<f64> = xs.iter().map(|x| sphere(x)).collect();
            es.tell(&xs, &fs).unwrap();
            all.push(xs);
        }
        (all, es.mean().to_vec())
    };
    assert_eq!(gens(7), gens(7));
    assert_ne!(gens(7).0, gens(8).0);
}

#[test]
fn the_session_asks_one_candidate_at_a_time_and_tells_a_generation() {
    let mut direct = Cmaes::new(&CmaesConfig::new(3)).unwrap();
    let mut session = CmaesSession::new(&CmaesConfig::new(3)).unwrap();
    let lambda = direct.population();
    for _ in 0..3 {
        let xs = direct.ask();
        let fs: Vec<f64> = xs.iter().map(|x| sphere(x)).collect();
        for (k, (x, f)) in xs.iter().zip(&fs).enumerate() {
            assert_eq!(session.position(), k);
            assert_eq!(&session.candidate(), x);
            assert_eq!(&session.candidate(), x, "the same until reported");
            assert_eq!(session.report(x, *f).unwrap(), k + 1 == lambda);
        }
        direct.tell(&xs, &fs).unwrap();
        assert_eq!(session.mean(), direct.mean());
    }
    assert_eq!(session.strategy().generation(), 3);
}

#[test]
fn bad_settings_and_bad_points_are_refused_by_name() {
    let with = |f: fn(&mut CmaesConfig)| {
        let mut c = CmaesConfig::new(6);
        f(&mut c);
        Cmaes::new(&c).unwrap_err().to_string()
    };
    assert!(with(|c| c.dim = 0).starts_with("dim = 0"));
    assert!(with(|c| c.population = 1).starts_with("population = 1"));
    assert!(
        with(|c| c.initial_step = 0.0)
            .contains("initial_step = 0 is not allowed: must be in [0.01, 1]")
    );
    assert!(with(|c| c.initial_step = f64::NAN).starts_with("initial_step"));
    assert!(with(|c| c.initial_mean = Some(vec![1.5; 6])).starts_with("initial_mean"));
    let mut es = Cmaes::new(&CmaesConfig::new(2)).unwrap();
    let xs = es.ask();
    let fs = vec![1.0; xs.len()];
    assert!(matches!(
        es.tell(&xs[1..], &fs[1..]),
        Err(CmaesError::WrongCount { .. })
    ));
    let mut out = xs.clone();
    out[2] = vec![1.2, 0.5];
    assert!(matches!(
        es.tell(&out, &fs),
        Err(CmaesError::BadPoint { index: 2, .. })
    ));
    let mut nan = fs.clone();
    nan[0] = f64::NAN;
    assert!(matches!(
        es.tell(&xs, &nan),
        Err(CmaesError::BadPoint { index: 0, .. })
    ));
    assert_eq!(es.generation(), 0, "a refused tell changes nothing");
    es.tell(&xs, &fs).unwrap();
    assert_eq!(es.generation(), 1);
}
