//! Tests of [`super`].

use super::*;
use hilbo_core::acquisition::AcquisitionKind;
use hilbo_core::kernel::KernelKind;
use hilbo_core::optimizer::IncumbentRule;
use hilbo_core::prior::LengthscalePrior;
use hilbo_core::stopping::StoppingRule;

fn small(rule: RuleKind, threshold: Threshold) -> SimulationConfig {
    SimulationParams {
        max_measurements: 6,
        exploration: 3,
        budget: Some(40),
        candidates: 128,
        restarts: 2,
        ..SimulationParams::thesis(Benchmark::Branin, rule, threshold, PwLevel::Exact)
    }
    .check()
    .unwrap()
}

#[test]
fn fully_bayesian_proposals_are_deterministic_and_differ_from_map() {
    let cache = GittinsCache::new();
    let map = small(RuleKind::Fixed, Threshold::Value(0.0));
    let fb = SimulationParams {
        fully_bayesian: true,
        ..map.params().clone()
    }
    .check()
    .unwrap();
    assert!(fb.params().id().ends_with("-mcmc"));
    let a = run_trial(&fb, 0, trial_seed(5, 0), &cache).unwrap();
    let b = run_trial(&fb, 0, trial_seed(5, 0), &cache).unwrap();
    let m = run_trial(&map, 0, trial_seed(5, 0), &cache).unwrap();
    let xs =
        |r: &TrialResult| -> Vec<Vec<f64>> { r.evaluations.iter().map(|e| e.x.clone()).collect() };
    assert_eq!(xs(&a), xs(&b));
    assert_eq!(a.regret, b.regret);
    // The same exploration data (evaluations lists the optimisation
    // phase only), then other proposals.
    assert!((a.initial_gap - m.initial_gap).abs() < 1e-12);
    assert_ne!(xs(&a), xs(&m));
}

#[test]
fn stopping_with_the_model_changes_the_stops_and_spends_the_same_budget() {
    let cache = GittinsCache::new();
    let plain = small(RuleKind::Offset, Threshold::Value(0.25));
    let informed = SimulationParams {
        stop_with_model: true,
        ..plain.params().clone()
    }
    .check()
    .unwrap();
    assert!(informed.params().id().ends_with("-sm"));
    let lengths =
        |r: &TrialResult| -> Vec<usize> { r.evaluations.iter().map(|e| e.length).collect() };
    let mut differ = 0;
    for t in 0..4 {
        let a = run_trial(&plain, t, trial_seed(3, t), &cache).unwrap();
        let b = run_trial(&informed, t, trial_seed(3, t), &cache).unwrap();
        assert_eq!(b.measurements_used(), a.measurements_used());
        assert_eq!(
            b,
            run_trial(&informed, t, trial_seed(3, t), &cache).unwrap()
        );
        // The first proposal is the same (the same exploration and model).
        assert_eq!(a.evaluations[0].x, b.evaluations[0].x);
        differ += usize::from(lengths(&a) != lengths(&b));
    }
    assert!(differ > 0, "the model's prediction never changed a stop");
    // The fixed window never stops early: the option is refused with it.
    let fixed = SimulationParams {
        stop_with_model: true,
        ..small(RuleKind::Fixed, Threshold::Value(0.0))
            .params()
            .clone()
    };
    let e = fixed.check().unwrap_err().to_string();
    assert!(e.contains("stop_with_model"), "{e}");
}

#[test]
fn deterministic_for_a_seed() {
    let cache = GittinsCache::new();
    let c = small(RuleKind::Offset, Threshold::Value(0.25));
    let a = run_trials(&c, 2, 7, &cache).unwrap();
    let b = run_trials(&c, 2, 7, &cache).unwrap();
    assert_eq!(a, b);
    let other = run_trials(&c, 2, 8, &cache).unwrap();
    assert_ne!(a, other);
}

#[test]
fn budget_is_spent_exactly_and_regret_is_normalised() {
    let cache = GittinsCache::new();
    for (rule, t) in [
        (RuleKind::Offset, Threshold::Value(0.0)),
        (RuleKind::Gittins, Threshold::Value(0.5)),
        (RuleKind::Offset, Threshold::Adaptive),
        (RuleKind::Gittins, Threshold::Adaptive),
    ] {
        let c = small(rule, t);
        let r = run_trial(&c, 0, trial_seed(1, 0), &cache).unwrap();
        assert_eq!(r.regret.len(), 40 - 18);
        assert_eq!(r.measurements_used(), 40 - 18);
        assert!(
            r.regret
                .iter()
                .all(|y| (0.0..=1.0 + 1e-12).contains(y) || *y > 1.0)
        );
        assert!(r.regret.iter().all(|y| *y >= 0.0));
        assert!(r.initial_gap > 0.0);
        assert_eq!(r.adaptive_thresholds.is_some(), t == Threshold::Adaptive);
        let csv = trial_csv(&r);
        assert_eq!(csv.lines().count(), 1 + 22);
    }
}

#[test]
fn fixed_window_and_gittins_zero_use_full_evaluations() {
    let cache = GittinsCache::new();
    for (rule, t) in [
        (RuleKind::Fixed, Threshold::Value(0.0)),
        (RuleKind::Gittins, Threshold::Value(0.0)),
    ] {
        let c = SimulationParams {
            budget: Some(8 * 45 + 4 * 45),
            candidates: 128,
            restarts: 2,
            ..SimulationParams::thesis(Benchmark::Branin, rule, t, PwLevel::Exact)
        }
        .check()
        .unwrap();
        let r = run_trial(&c, 0, trial_seed(3, 0), &cache).unwrap();
        assert_eq!(r.evaluations.len(), 4);
        assert!(r.evaluations.iter().all(|e| e.length == 45));
    }
}

#[test]
fn same_exploration_across_configurations() {
    // x_0 is fixed by the exploration data, which P_w changes only
    // through the filter; for one P_w all rules share it.
    let cache = GittinsCache::new();
    let a = run_trial(
        &small(RuleKind::Offset, Threshold::Value(0.5)),
        0,
        trial_seed(5, 0),
        &cache,
    )
    .unwrap();
    let b = run_trial(
        &small(RuleKind::Gittins, Threshold::Value(0.25)),
        0,
        trial_seed(5, 0),
        &cache,
    )
    .unwrap();
    assert_eq!(a.initial_gap.to_bits(), b.initial_gap.to_bits());
}

#[test]
fn bad_configs_are_rejected() {
    let base = SimulationParams::thesis(
        Benchmark::Ackley,
        RuleKind::Gittins,
        Threshold::Value(1.5),
        PwLevel::Over,
    );
    assert!(matches!(
        base.check(),
        Err(SimulationError::BadConfig {
            field: "threshold",
            ..
        })
    ));
    let p = SimulationParams {
        budget: Some(100),
        threshold: Threshold::Value(0.25),
        ..base.clone()
    };
    assert!(matches!(
        p.check(),
        Err(SimulationError::BadConfig {
            field: "budget",
            ..
        })
    ));
    assert!("sideways".parse::<PwLevel>().is_err());
    assert!("abc".parse::<Threshold>().is_err());
    assert_eq!(
        "adaptive".parse::<Threshold>().unwrap(),
        Threshold::Adaptive
    );
}

/// The rule of a dump, read as its docs say another loop must read it.
fn table_stops(t: &RuleTable, trace: &[Estimate], inc: &Estimate) -> usize {
    let (mut s, mut f) = (0, 0);
    for (i, e) in trace.iter().enumerate() {
        let step = i + 1;
        let z = hilbo_core::stopping::standardized_difference(e, inc);
        let crossed = match t.kind {
            RuleKind::Fixed => false,
            RuleKind::Offset => z > t.offset.as_ref().unwrap()[i],
            RuleKind::Gittins => {
                let pi = hilbo_core::stopping::standard_normal_cdf(-z);
                let thr = t.success_threshold.unwrap();
                if thr == 0.0 || pi > thr {
                    s += 1;
                } else {
                    f += 1;
                }
                t.gittins_index.as_ref().unwrap()[s][f] <= t.index_threshold.as_ref().unwrap()[i]
            }
        };
        if (crossed && step >= t.min_measurements) || step >= t.max_measurements {
            return step;
        }
    }
    trace.len()
}

#[test]
fn dumped_rule_tables_stop_where_the_rules_stop() {
    use rand::{Rng, SeedableRng};
    let cache = GittinsCache::new();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for (rule, t) in [
        (RuleKind::Fixed, Threshold::Value(0.0)),
        (RuleKind::Offset, Threshold::Value(0.5)),
        (RuleKind::Gittins, Threshold::Value(0.5)),
        (RuleKind::Gittins, Threshold::Value(0.0)),
    ] {
        let c = SimulationParams::thesis(Benchmark::Branin, rule, t, PwLevel::Exact)
            .check()
            .unwrap();
        let table = RuleTable::new(&c.rule, &cache).unwrap();
        assert_eq!(table.kind, rule);
        let mut built = c.rule.build(&cache).unwrap();
        let mut lengths = Vec::new();
        for _ in 0..200 {
            let inc =
                Estimate::new(rng.random_range(-1.0..1.0), rng.random_range(0.0..1.0)).unwrap();
            let drift = rng.random_range(-0.1..0.1);
            let trace: Vec<Estimate> = (1..=45)
                .map(|k| {
                    let mean = drift * k as f64 + rng.random_range(-0.5..0.5);
                    Estimate::new(mean, 1.0 / k as f64).unwrap()
                })
                .collect();
            built.start_evaluation();
            let mut stop = 45;
            for (i, e) in trace.iter().enumerate() {
                if built.decide(i + 1, e, &inc).unwrap().is_stop() {
                    stop = i + 1;
                    break;
                }
            }
            assert_eq!(table_stops(&table, &trace, &inc), stop, "{rule:?} {t:?}");
            lengths.push(stop);
        }
        // The traces exercise early stops for the threshold rules.
        let early = lengths.iter().filter(|&&l| l < 45).count();
        assert_eq!(
            early > 0,
            rule != RuleKind::Fixed && t != Threshold::Value(0.0)
        );
    }
}

#[test]
fn dumped_noise_is_consumed_in_measurement_order() {
    // Replaying every evaluation of a trial from its dump (a fresh filter
    // per evaluation, draw k at measurement k) gives the estimates the
    // trial told its optimiser.
    let cache = GittinsCache::new();
    let c = small(RuleKind::Offset, Threshold::Value(0.25));
    let seed = trial_seed(2, 0);
    let r = run_trial(&c, 0, seed, &cache).unwrap();
    let d = trial_dump(&c, 0, seed, &cache, &r).unwrap();
    assert_eq!(d.noise.len(), c.budget());
    assert_eq!(d.design.len(), 3);
    assert_eq!(d.hilbo.measurements_used, c.budget() - 18);
    let f = Benchmark::Branin;
    for (x, v) in d.design.iter().zip(&d.design_values) {
        assert_eq!(f.value_unchecked(x), *v);
    }
    let mut kf = ScalarKalman::new(d.kalman).unwrap();
    let mut k = 18;
    for e in &r.evaluations {
        kf.reset();
        let fx = f.value_unchecked(&e.x);
        let mut last = None;
        for step in 1..=e.length {
            last = Some(
                kf.update(step as f64, fx + d.noise_std * d.noise[k])
                    .unwrap(),
            );
            k += 1;
        }
        let last = last.unwrap();
        assert_eq!(last.mean(), e.mean);
        assert_eq!(last.variance(), e.variance);
    }
    assert_eq!(k, c.budget());
    // The draws are standard normal-ish and shared across rules.
    let other = small(RuleKind::Gittins, Threshold::Value(0.5));
    assert_eq!(
        trial_inputs(&other, seed).unwrap(),
        trial_inputs(&c, seed).unwrap()
    );
    let mean = d.noise.iter().sum::<f64>() / d.noise.len() as f64;
    assert!(mean.abs() < 0.5, "{mean}");
}

#[test]
fn model_options_reach_the_optimiser_and_the_id() {
    let base = SimulationParams::thesis(
        Benchmark::Branin,
        RuleKind::Fixed,
        Threshold::Value(0.0),
        PwLevel::Exact,
    );
    assert_eq!(base.id(), "branin-fixed-0-exact");
    let p = SimulationParams {
        model: ModelOptions {
            kernel: KernelKind::SquaredExponential,
            lengthscale_prior: LengthscalePrior::DimensionScaled,
            signal_prior_sigma: 0.1,
            incumbent: IncumbentRule::Penalised { kappa: 1.0 },
            ..ModelOptions::thesis()
        },
        ..base.clone()
    };
    assert_eq!(p.id(), "branin-fixed-0-exact-se-lsd-sv0.1-pen1");
    let c = p.check().unwrap();
    assert_eq!(c.optimizer.kernel, KernelKind::SquaredExponential);
    assert_eq!(
        c.optimizer.incumbent,
        IncumbentRule::Penalised { kappa: 1.0 }
    );
    let lcb = SimulationParams {
        model: ModelOptions {
            acquisition: Some(AcquisitionKind::LowerConfidenceBound { beta: 2.0 }),
            ..ModelOptions::thesis()
        },
        ..base.clone()
    };
    assert_eq!(lcb.id(), "branin-fixed-0-exact-lcb2");
    assert_eq!(
        lcb.check().unwrap().optimizer.acquisition,
        AcquisitionKind::LowerConfidenceBound { beta: 2.0 }
    );
    // Naming the default acquisition is the thesis's id.
    let named = SimulationParams {
        model: ModelOptions {
            acquisition: Some(AcquisitionKind::default()),
            ..ModelOptions::thesis()
        },
        ..base.clone()
    };
    assert_eq!(named.id(), "branin-fixed-0-exact");
    let bad_beta = SimulationParams {
        model: ModelOptions {
            acquisition: Some(AcquisitionKind::LowerConfidenceBound { beta: -1.0 }),
            ..ModelOptions::thesis()
        },
        ..base.clone()
    };
    assert!(matches!(
        bad_beta.check(),
        Err(SimulationError::BadConfig {
            field: "model.acquisition.beta",
            ..
        })
    ));
    let bad = SimulationParams {
        model: ModelOptions {
            signal_prior_sigma: 0.0,
            ..ModelOptions::thesis()
        },
        ..base
    };
    assert!(matches!(
        bad.check(),
        Err(SimulationError::BadConfig {
            field: "model.signal_prior_sigma",
            ..
        })
    ));
}

#[test]
fn trial_seeds_depend_on_trial_only() {
    assert_ne!(trial_seed(0, 0), trial_seed(0, 1));
    assert_eq!(trial_seed(9, 4), trial_seed(9, 4));
}
