//! Tests of [`super`].

use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn bowl(x: &[f64]) -> f64 {
    // Minimum 1.0 at (0.3, -0.5) in the space below.
    1.0 + (x[0] - 0.3).powi(2) * 4.0 + (x[1] + 0.5).powi(2)
}

fn space() -> Space {
    Space::from_bounds(&[(0.0, 1.0), (-2.0, 2.0)]).unwrap()
}

fn seeded(n: usize) -> Optimizer {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut opt = Optimizer::new(space(), OptimizerConfig::default());
    for _ in 0..n {
        let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
        opt.tell(&x, bowl(&x) + 0.01 * (rng.random::<f64>() - 0.5), 1e-4)
            .unwrap();
    }
    opt
}

/// The posterior-mean minimiser of a smooth bowl sampled away from its
/// minimum lies near the true minimum, below every observed point's
/// posterior mean; with a penalty the score is never above the best
/// observed point's score; a bad penalty is refused.
#[test]
fn lowest_bound_finds_the_model_minimum_between_observations() {
    let mut opt = Optimizer::new(space(), OptimizerConfig::default());
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut told = 0;
    while told < 25 {
        let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
        // Keep the observations at least 0.15 (unit) from the minimum.
        if (x[0] - 0.3).hypot((x[1] + 0.5) / 4.0) < 0.15 {
            continue;
        }
        opt.tell(&x, bowl(&x), 1e-4).unwrap();
        told += 1;
    }
    let (x, e) = opt.lowest_bound(0.0).unwrap();
    assert!(
        (x[0] - 0.3).abs() < 0.05 && (x[1] + 0.5).abs() < 0.2,
        "{x:?}"
    );
    let observed: Vec<Vec<f64>> = opt.observations().iter().map(|o| o.x.clone()).collect();
    let best_observed = observed
        .iter()
        .map(|x| opt.predict(x).unwrap().mean())
        .fold(f64::INFINITY, f64::min);
    assert!(e.mean() < best_observed, "{} vs {best_observed}", e.mean());
    assert!(bowl(&x) < 1.01, "{}", bowl(&x));
    let (_, e1) = opt.lowest_bound(1.0).unwrap();
    let best_score = observed
        .iter()
        .map(|x| {
            let p = opt.predict(x).unwrap();
            p.mean() + p.variance().sqrt()
        })
        .fold(f64::INFINITY, f64::min);
    assert!(e1.mean() + e1.variance().sqrt() <= best_score + 1e-9);
    assert!(matches!(
        opt.lowest_bound(-1.0),
        Err(OptimizerError::BadConfig { field: "kappa", .. })
    ));
    assert!(matches!(
        Optimizer::new(space(), OptimizerConfig::default()).lowest_bound(0.0),
        Err(OptimizerError::NoData)
    ));
}

#[test]
fn rejects_bad_tells() {
    let mut opt = Optimizer::new(space(), OptimizerConfig::default());
    assert!(matches!(
        opt.tell(&[2.0, 0.0], 1.0, 0.1),
        Err(OptimizerError::Space(SpaceError::OutOfBounds { .. }))
    ));
    assert!(matches!(
        opt.tell(&[0.5, 0.0], f64::NAN, 0.1),
        Err(OptimizerError::BadMean(_))
    ));
    assert!(matches!(
        opt.tell(&[0.5, 0.0], 1.0, -0.1),
        Err(OptimizerError::BadVariance(_))
    ));
    assert!(matches!(opt.ask(), Err(OptimizerError::NoData)));
    assert!(opt.observations().is_empty());
}

#[test]
fn rejects_bad_params() {
    let p = OptimizerParams {
        noise_scale: 0.0,
        ..OptimizerParams::default()
    };
    let err = p.check().unwrap_err().to_string();
    assert!(err.contains("noise_scale"), "{err}");
    let p = OptimizerParams {
        restarts: 0,
        ..OptimizerParams::default()
    };
    assert!(p.check().is_err());
}

#[test]
fn converges_on_a_bowl() {
    let mut opt = seeded(8);
    for _ in 0..15 {
        let p = opt.ask().unwrap();
        assert!(opt.space().check(&p.x).is_ok());
        opt.tell(&p.x, bowl(&p.x), 1e-4).unwrap();
    }
    let inc = opt.incumbent().unwrap();
    assert!(
        bowl(&inc.x) < 1.01,
        "incumbent {:?} -> {}",
        inc.x,
        bowl(&inc.x)
    );
    assert!((inc.estimate.mean() - bowl(&inc.x)).abs() < 0.02);
}

#[test]
fn incumbent_is_lowest_posterior_mean_not_lowest_observation() {
    // A very noisy low observation next to precise ones: the posterior
    // mean discounts it (thesis 1.4, Figure 1.3).
    let space = Space::from_bounds(&[(0.0, 1.0)]).unwrap();
    let mut opt = Optimizer::new(space, OptimizerConfig::default());
    for i in 0..9 {
        let x = i as f64 / 8.0;
        opt.tell(&[x], 10.0 + (x - 0.5).powi(2), 1e-4).unwrap();
    }
    opt.tell(&[0.95], 5.0, 100.0).unwrap();
    let inc = opt.incumbent().unwrap();
    assert_eq!(inc.index, 4, "{inc:?}");
}

#[test]
fn save_and_resume_give_the_same_next_proposal() {
    let mut opt = seeded(12);
    let _ = opt.ask().unwrap();
    opt.tell(&[0.31, -0.4], 1.02, 1e-4).unwrap();
    let state = opt.state();
    let json = serde_json::to_string(&state).unwrap();
    let restored: OptimizerState = serde_json::from_str(&json).unwrap();
    assert_eq!(restored, state);
    let mut again = Optimizer::from_state(restored).unwrap();
    let a = opt.ask().unwrap();
    let b = again.ask().unwrap();
    assert_eq!(a, b);
}

#[test]
fn refit_every_k_keeps_hyperparameters_between_refits() {
    let params = OptimizerParams {
        refit_every: 3,
        ..OptimizerParams::default()
    };
    let mut opt = Optimizer::new(space(), params.check().unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..6 {
        let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
        opt.tell(&x, bowl(&x), 1e-3).unwrap();
    }
    opt.ask().unwrap();
    let h = opt.hyperparameters().cloned().unwrap();
    opt.tell(&[0.2, 0.2], bowl(&[0.2, 0.2]), 1e-3).unwrap();
    opt.ask().unwrap();
    assert_eq!(opt.hyperparameters(), Some(&h));
    opt.tell(&[0.4, 0.2], bowl(&[0.4, 0.2]), 1e-3).unwrap();
    opt.tell(&[0.6, 0.2], bowl(&[0.6, 0.2]), 1e-3).unwrap();
    opt.ask().unwrap();
    assert_ne!(opt.hyperparameters(), Some(&h));
}

#[test]
fn appended_model_matches_a_refactored_one_and_resumes_bit_for_bit() {
    // Between refits the model is extended row by row; it must agree with
    // a model factored from scratch on the same data, and a restored
    // optimiser (which replays the appends) must propose the same point.
    let params = OptimizerParams {
        refit_every: 4,
        ..OptimizerParams::default()
    };
    let mut opt = Optimizer::new(space(), params.check().unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..8 {
        let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
        opt.tell(&x, bowl(&x), 1e-3).unwrap();
    }
    let _ = opt.ask().unwrap();
    for _ in 0..3 {
        let p = opt.ask().unwrap();
        opt.tell(&p.x, bowl(&p.x), 1e-3).unwrap();
    }
    assert_eq!(opt.state().fitted_on, 8);
    let h = opt.hyperparameters().cloned().unwrap();
    let fresh = Gp::new(opt.data().unwrap(), &h, JitterPolicy::default()).unwrap();
    let appended = opt.model().unwrap().clone();
    assert_eq!(appended.len(), 11);
    for x in [[0.2, 0.3], [0.9, -1.9], [0.5, 1.0]] {
        let (a, b) = (appended.predict(&x).unwrap(), fresh.predict(&x).unwrap());
        assert!((a.mean - b.mean).abs() < 1e-9, "{a:?} vs {b:?}");
        assert!((a.variance - b.variance).abs() < 1e-9, "{a:?} vs {b:?}");
    }
    let mut again = Optimizer::from_state(opt.state()).unwrap();
    assert_eq!(opt.ask().unwrap(), again.ask().unwrap());
    assert_eq!(opt.hyperparameters(), Some(&h));
}

#[test]
fn penalised_incumbent_prefers_the_well_measured_point() {
    // A briefly measured point looks a little better than a precisely
    // measured neighbour region: the lowest posterior mean takes it, a
    // penalty of one posterior sd does not; kappa = 0 is the plain rule.
    let space = Space::from_bounds(&[(0.0, 1.0)]).unwrap();
    let tell_all = |params: OptimizerParams| {
        let mut opt = Optimizer::new(space.clone(), params.check().unwrap());
        for i in 0..7 {
            let x = i as f64 / 10.0;
            opt.tell(&[x], 10.0 + 0.01 * (x - 0.3).powi(2), 1e-4)
                .unwrap();
        }
        opt.tell(&[1.0], 9.0, 0.25).unwrap();
        opt
    };
    let mut plain = tell_all(OptimizerParams::default());
    let inc = plain.incumbent().unwrap();
    assert_eq!(inc.index, 7, "{inc:?}");
    let mut zero = tell_all(OptimizerParams {
        incumbent: IncumbentRule::Penalised { kappa: 0.0 },
        ..OptimizerParams::default()
    });
    assert_eq!(zero.incumbent().unwrap(), inc);
    let kappa = 3.0;
    let mut pen = tell_all(OptimizerParams {
        incumbent: IncumbentRule::Penalised { kappa },
        ..OptimizerParams::default()
    });
    let chosen = pen.incumbent().unwrap();
    assert_ne!(chosen.index, 7, "{chosen:?}");
    // It minimises mu + kappa s over all observed points.
    let score = |o: &mut Optimizer, x: &[f64]| {
        let e = o.predict(x).unwrap();
        e.mean() + kappa * e.variance().sqrt()
    };
    let best = score(&mut pen, &chosen.x);
    let xs: Vec<Vec<f64>> = pen.observations().iter().map(|o| o.x.clone()).collect();
    for x in &xs {
        assert!(score(&mut pen, x) >= best - 1e-12, "{x:?}");
    }
    // The acquisition still improves on the lowest posterior mean.
    assert_eq!(pen.ask().unwrap().incumbent_mean, inc.estimate.mean());
    let bad = OptimizerParams {
        incumbent: IncumbentRule::Penalised { kappa: -1.0 },
        ..OptimizerParams::default()
    };
    assert!(bad.check().is_err());
}

#[test]
fn fresh_candidates_change_the_search_and_resume_exactly() {
    let fresh = OptimizerParams {
        fresh_candidates: true,
        incumbent_start: false,
        candidates: 64,
        restarts: 1,
        ..OptimizerParams::default()
    };
    let mut a = Optimizer::new(space(), fresh.clone().check().unwrap());
    let mut b = Optimizer::new(
        space(),
        OptimizerParams {
            fresh_candidates: false,
            ..fresh
        }
        .check()
        .unwrap(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut differ = false;
    for _ in 0..6 {
        let x = [rng.random::<f64>(), rng.random::<f64>() * 4.0 - 2.0];
        a.tell(&x, bowl(&x), 1e-3).unwrap();
        b.tell(&x, bowl(&x), 1e-3).unwrap();
    }
    for _ in 0..4 {
        let pa = a.ask().unwrap();
        let pb = b.ask().unwrap();
        differ |= pa.x != pb.x;
        let mut again = Optimizer::from_state(a.state()).unwrap();
        assert_eq!(again.ask().unwrap(), pa);
        a.tell(&pa.x, bowl(&pa.x), 1e-3).unwrap();
        b.tell(&pa.x, bowl(&pa.x), 1e-3).unwrap();
    }
    assert!(differ);
}

#[test]
fn dimension_scaled_prior_is_botorchs_map_objective() {
    // GPyTorch's LogNormal(mu, s) prior on l, without a Jacobian, is in
    // t = ln l the density of N(mu - s^2, s^2) up to a constant: the
    // difference of log densities between two points must agree.
    for d in [2usize, 6] {
        let p = LengthscalePrior::DimensionScaled.prior(d);
        let mu = 2f64.sqrt() + 0.5 * (d as f64).ln();
        let s2 = 3.0;
        let gpytorch = |l: f64| -l.ln() - (l.ln() - mu).powi(2) / (2.0 * s2);
        let (a, b) = (0.2f64, 3.0f64);
        let here = p.log_density_log_space(a.ln()).0 - p.log_density_log_space(b.ln()).0;
        assert!(
            (here - (gpytorch(a) - gpytorch(b))).abs() < 1e-12,
            "d = {d}"
        );
        assert!((p.log_space_mode() - (mu - s2)).abs() < 1e-15);
    }
    // Wider than Gamma(3, 6): a lengthscale of 3 is far less penalised.
    let g = LengthscalePrior::Gamma.prior(2);
    let s = LengthscalePrior::DimensionScaled.prior(2);
    let drop = |p: Prior| {
        p.log_density_log_space(p.log_space_mode()).0 - p.log_density_log_space(3f64.ln()).0
    };
    assert!(drop(s) < drop(g), "{} vs {}", drop(s), drop(g));
}

#[test]
fn duplicate_points_and_zero_variance_work() {
    let mut opt = Optimizer::new(space(), OptimizerConfig::default());
    for _ in 0..3 {
        opt.tell(&[0.5, 0.0], 2.0, 0.0).unwrap();
    }
    opt.tell(&[0.1, 1.0], 3.0, 0.0).unwrap();
    let p = opt.ask().unwrap();
    assert!(opt.space().check(&p.x).is_ok());
    assert!(p.acquisition.is_finite());
}

fn mean_params(mean: MeanFunction) -> OptimizerParams {
    OptimizerParams {
        mean,
        ..OptimizerParams::default()
    }
}

fn bowl_params() -> OptimizerParams {
    mean_params(MeanFunction::Bowl)
}

/// An optimiser on the unit square with `mean`, told `cost` with variance
/// 1 at `n` points of the Sobol design of `seed`.
fn told(mean: MeanFunction, n: usize, seed: u64, cost: impl Fn(&[f64]) -> f64) -> Optimizer {
    let mut opt = Optimizer::new(Space::unit_cube(2), mean_params(mean).check().unwrap());
    for u in crate::design::sobol(n, 2, seed) {
        opt.tell(&u, cost(&u), 1.0).unwrap();
    }
    opt
}

/// A cost that rises from the centre of the unit square, with a valley
/// off-centre: the bowl's weight is fitted near the data's curvature, the
/// next proposal is inside the box, and a resumed optimiser and a proposal
/// beside the loop reproduce it exactly.
#[test]
fn the_bowl_is_fitted_resumed_and_adopted_exactly() {
    let cost = |u: &[f64]| {
        300.0 + 40.0 * crate::basis::bowl(u)
            - 8.0 * (-((u[0] - 0.6).powi(2) + (u[1] - 0.4).powi(2)) / 0.02).exp()
    };
    let mut opt = told(MeanFunction::Bowl, 10, 3, cost);
    let (p, fit) = propose_on_state(opt.state()).unwrap();
    let own = opt.ask().unwrap();
    assert_eq!(p, own);
    let c = opt.bowl_weight().unwrap();
    assert!(c > 20.0 && c < 60.0, "bowl weight {c}");
    assert!(
        own.x.iter().all(|v| (0.05..=0.95).contains(v)),
        "{:?}",
        own.x
    );
    let mut adopted = Optimizer::from_state(opt.state()).unwrap();
    adopted.adopt_fit(fit.clone()).unwrap();
    assert_eq!(fit.bowl_weight, Some(c));
    opt.tell(&own.x, cost(&own.x), 1.0).unwrap();
    adopted.tell(&own.x, cost(&own.x), 1.0).unwrap();
    let json = serde_json::to_string(&opt.state()).unwrap();
    let state: OptimizerState = serde_json::from_str(&json).unwrap();
    assert!(state.bowl_weight.is_some());
    let mut again = Optimizer::from_state(state).unwrap();
    let a = opt.ask().unwrap();
    assert_eq!(again.ask().unwrap(), a);
    assert_eq!(adopted.ask().unwrap(), a);
    // The weight and the mean function must agree.
    let mut bad: OptimizerState = serde_json::from_str(&json).unwrap();
    bad.bowl_weight = None;
    assert!(Optimizer::from_state(bad).is_err());
    let mut bad: OptimizerState = serde_json::from_str(&json).unwrap();
    bad.bowl_weight = Some(-1.0);
    assert!(Optimizer::from_state(bad).is_err());
    let plain = serde_json::to_string(
        &Optimizer::new(Space::unit_cube(2), OptimizerConfig::default()).state(),
    )
    .unwrap();
    assert!(!plain.contains("bowl"), "{plain}");
}

/// Data that fall from the centre to the faces give the bowl no weight,
/// and the model and its proposals are then the constant-mean model's, bit
/// for bit.
#[test]
fn an_inverted_bowl_gets_no_weight_and_the_constant_model_s_proposals() {
    let cost = |u: &[f64]| 300.0 - 40.0 * crate::basis::bowl(u);
    let mut with = Optimizer::new(Space::unit_cube(2), bowl_params().check().unwrap());
    let mut without = Optimizer::new(Space::unit_cube(2), OptimizerConfig::default());
    for u in crate::design::sobol(8, 2, 3) {
        with.tell(&u, cost(&u), 1.0).unwrap();
        without.tell(&u, cost(&u), 1.0).unwrap();
    }
    let a = with.ask().unwrap();
    assert_eq!(with.bowl_weight(), Some(0.0));
    assert_eq!(a, without.ask().unwrap());
    assert_eq!(with.hyperparameters(), without.hyperparameters());
}

/// The bowl's weight cannot be told apart from the constant with one
/// observation, or with every observation at one setting: it is then 0,
/// and proposals are still inside the space with a finite acquisition.
#[test]
fn the_bowl_with_one_setting_gets_no_weight() {
    let mut one = Optimizer::new(space(), bowl_params().check().unwrap());
    one.tell(&[0.2, 1.0], 2.0, 0.01).unwrap();
    let p = one.ask().unwrap();
    assert!(one.space().check(&p.x).is_ok() && p.acquisition.is_finite());
    assert_eq!(one.bowl_weight(), Some(0.0));
    let mut same = Optimizer::new(space(), bowl_params().check().unwrap());
    for y in [2.0, 2.5, 1.5] {
        same.tell(&[0.9, -1.0], y, 0.0).unwrap();
    }
    let p = same.ask().unwrap();
    assert!(same.space().check(&p.x).is_ok() && p.acquisition.is_finite());
    assert_eq!(same.bowl_weight(), Some(0.0));
}

/// A bowl whose minimum is off the box's centre: the shifted bowl puts its
/// centre near the minimum, keeps the tilt within its bound, proposes near
/// the minimum, and resumes exactly; a state whose tilt is missing, of the
/// wrong length or beyond the bound is refused.
#[test]
fn the_shifted_bowl_finds_an_off_centre_minimum_and_resumes_exactly() {
    let m = [0.8, 0.25];
    let cost = |u: &[f64]| 300.0 + 40.0 * ((u[0] - m[0]).powi(2) + (u[1] - m[1]).powi(2));
    let mut opt = told(MeanFunction::ShiftedBowl, 10, 3, cost);
    let (p, fit) = propose_on_state(opt.state()).unwrap();
    let own = opt.ask().unwrap();
    assert_eq!(p, own);
    let c = opt.bowl_weight().unwrap();
    let b = opt.bowl_tilt().unwrap();
    assert!(c > 20.0 && c < 60.0, "bowl weight {c}");
    assert!(
        b.iter().all(|b| b.abs() <= crate::basis::TILT_BOUND * c),
        "{b:?} beyond {c}"
    );
    let centre = crate::basis::bowl_centre(c, &b);
    for (got, want) in centre.iter().zip(m) {
        assert!((got - want).abs() < 0.1, "centre {centre:?}, minimum {m:?}");
    }
    for (got, want) in own.x.iter().zip(m) {
        assert!((got - want).abs() < 0.15, "proposal {:?}", own.x);
    }
    assert_eq!(fit.bowl_tilt.as_deref(), Some(&b[..]));
    let mut adopted = Optimizer::from_state(opt.state()).unwrap();
    adopted.adopt_fit(fit).unwrap();
    opt.tell(&own.x, cost(&own.x), 1.0).unwrap();
    adopted.tell(&own.x, cost(&own.x), 1.0).unwrap();
    let json = serde_json::to_string(&opt.state()).unwrap();
    let mut again = Optimizer::from_state(serde_json::from_str(&json).unwrap()).unwrap();
    let a = opt.ask().unwrap();
    assert_eq!(again.ask().unwrap(), a);
    assert_eq!(adopted.ask().unwrap(), a);
    let state = || -> OptimizerState { serde_json::from_str(&json).unwrap() };
    let mut bad = state();
    bad.bowl_tilt = None;
    assert!(Optimizer::from_state(bad).is_err());
    let mut bad = state();
    bad.bowl_tilt = Some(vec![0.0]);
    assert!(Optimizer::from_state(bad).is_err());
    let mut bad = state();
    let c = bad.bowl_weight.unwrap();
    bad.bowl_tilt = Some(vec![crate::basis::TILT_BOUND * c * 1.01, 0.0]);
    assert!(Optimizer::from_state(bad).is_err());
    let mut bad = state();
    bad.bowl_tilt = Some(vec![f64::NAN, 0.0]);
    assert!(Optimizer::from_state(bad).is_err());
    // A plain bowl's state has no tilt, and refuses one.
    let mut plain = Optimizer::new(Space::unit_cube(2), bowl_params().check().unwrap());
    plain.tell(&[0.2, 0.3], 1.0, 0.1).unwrap();
    let mut bad = plain.state();
    assert!(bad.bowl_tilt.is_none());
    bad.bowl_tilt = Some(vec![0.0, 0.0]);
    assert!(Optimizer::from_state(bad).is_err());
}

/// The posterior mean's gradient with the bowl and its tilt matches
/// central finite differences.
#[test]
fn the_shifted_bowl_s_gradient_matches_finite_differences() {
    let cost = |u: &[f64]| 300.0 + 40.0 * ((u[0] - 0.9).powi(2) + (u[1] - 0.2).powi(2));
    let mut opt = told(MeanFunction::ShiftedBowl, 8, 5, cost);
    opt.ask().unwrap();
    assert!(opt.bowl_tilt().unwrap().iter().any(|b| b.abs() > 1.0));
    let post = opt.posterior().unwrap();
    let x = [0.37, 0.61];
    let (mut dm, mut dv) = ([0.0; 2], [0.0; 2]);
    let p = post.predict_with_grad(&x, &mut dm, &mut dv).unwrap();
    assert_eq!(p.mean, post.predict(&x).unwrap().mean);
    let h = 1e-6;
    for k in 0..2 {
        let (mut up, mut down) = (x, x);
        up[k] += h;
        down[k] -= h;
        let fd = (post.predict(&up).unwrap().mean - post.predict(&down).unwrap().mean) / (2.0 * h);
        assert!(
            (fd - dm[k]).abs() < 1e-4 * (1.0 + fd.abs()),
            "{k}: {fd} vs {}",
            dm[k]
        );
    }
}

/// A cost with no curvature gives the bowl no weight and the shifted bowl
/// no tilt: its model is then the constant-mean model's.
#[test]
fn the_shifted_bowl_without_curvature_has_no_tilt() {
    let cost = |u: &[f64]| 300.0 - 40.0 * crate::basis::bowl(u) + 10.0 * u[0];
    let mut opt = told(MeanFunction::ShiftedBowl, 8, 3, cost);
    let p = opt.ask().unwrap();
    assert!(opt.space().check(&p.x).is_ok() && p.acquisition.is_finite());
    assert_eq!(opt.bowl_weight(), Some(0.0));
    assert_eq!(opt.bowl_tilt(), Some(vec![0.0, 0.0]));
}
