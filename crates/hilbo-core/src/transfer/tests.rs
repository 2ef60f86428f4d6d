use super::*;
use crate::basis::MeanFunction;
use crate::kernel::KernelKind;
use crate::optimizer::{Optimizer, OptimizerParams, OptimizerState, propose_on_state};
use crate::space::Space;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A person's landscape on the unit square: offset `c`, depth `a`, optimum
/// at `centre`.
fn person(c: f64, a: f64, centre: [f64; 2], x: &[f64]) -> f64 {
    let r2 = (x[0] - centre[0]).powi(2) + (x[1] - centre[1]).powi(2);
    c - a * (-r2 / 0.08).exp()
}

/// `n` noisy evaluations of a person at seeded random settings.
fn subject(label: &str, seed: u64, n: usize, f: impl Fn(&[f64]) -> f64) -> PriorSubject {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut s = PriorSubject {
        label: label.into(),
        x: Vec::new(),
        mean: Vec::new(),
        variance: Vec::new(),
    };
    for _ in 0..n {
        let x = vec![rng.random::<f64>(), rng.random::<f64>()];
        s.mean.push(f(&x) + 2.0 * (rng.random::<f64>() - 0.5));
        s.variance.push(1.0);
        s.x.push(x);
    }
    s
}

/// Five earlier people like each other: optima near (0.3, 0.7).
fn population() -> Vec<PriorSubject> {
    (0..5)
        .map(|k| {
            let kf = k as f64;
            subject(&format!("s{k}"), 100 + k, 30, move |x| {
                person(
                    300.0 + 10.0 * kf,
                    40.0 + 5.0 * kf,
                    [0.28 + 0.01 * kf, 0.72 - 0.01 * kf],
                    x,
                )
            })
        })
        .collect()
}

fn space() -> Space {
    Space::unit_cube(2)
}

fn params() -> OptimizerParams {
    OptimizerParams {
        cold_refit_every: 1,
        candidates: 256,
        restarts: 4,
        ..OptimizerParams::default()
    }
}

fn optimizer(prior: Option<PopulationPrior>) -> Optimizer {
    let mut opt = Optimizer::new(space(), params().check().unwrap());
    opt.set_prior(prior).unwrap();
    opt
}

fn fitted() -> PopulationPrior {
    PopulationPrior::fit(&population(), 2, PriorSettings::default()).unwrap()
}

/// The pooled prior mean is lowest near the population's optima and is
/// centred (the subjects' offsets are removed).
#[test]
fn the_prior_mean_has_the_populations_shape() {
    let prior = PriorMean::new(fitted()).unwrap();
    let at_optimum = prior.value(&[0.3, 0.7]).unwrap();
    let far = prior.value(&[0.9, 0.1]).unwrap();
    assert!(at_optimum < far - 25.0, "{at_optimum} vs {far}");
    assert!(far.abs() < 20.0, "{far}");
    assert_eq!(prior.spec().sources.len(), 5);
    // The gradient is the finite difference of the value.
    let u = [0.4, 0.55];
    let mut g = [0.0; 2];
    let v = prior.value_with_grad(&u, &mut g).unwrap();
    assert_eq!(v, prior.value(&u).unwrap());
    for k in 0..2 {
        let h = 1e-6;
        let (mut up, mut dn) = (u, u);
        up[k] += h;
        dn[k] -= h;
        let fd = (prior.value(&up).unwrap() - prior.value(&dn).unwrap()) / (2.0 * h);
        assert!(
            (fd - g[k]).abs() < 1e-4 * (1.0 + fd.abs()),
            "{k}: {fd} vs {}",
            g[k]
        );
    }
}

/// `weight_posterior` is the mode of the log posterior of `(m, s)`: the
/// Gaussian log likelihood of `y - m - s p` under the model's covariance
/// plus the weight's log prior, checked by finite differences and by
/// perturbation; a landscape opposite to the prior clamps the weight at 0.
#[test]
fn the_weight_is_the_posterior_mode() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let n = 12;
    let x: Vec<Vec<f64>> = (0..n)
        .map(|_| vec![rng.random::<f64>(), rng.random::<f64>()])
        .collect();
    let p: Vec<f64> = x.iter().map(|u| 10.0 * (3.0 * u[0]).sin() + u[1]).collect();
    let y: Vec<f64> = p
        .iter()
        .map(|p| 50.0 + 0.7 * p + rng.random::<f64>() - 0.5)
        .collect();
    let noise = vec![0.5; n];
    let h = Hyperparameters::new(KernelKind::Matern52, vec![0.4, 0.6], 4.0, 0.0, 0.0).unwrap();
    let gp = Gp::new(
        GpData::from_rows(&x, &y, &noise).unwrap(),
        &h,
        JitterPolicy::default(),
    )
    .unwrap();
    let settings = PriorSettings {
        weight_mean: 1.0,
        weight_sd: 0.5,
        seed: 0,
        ..PriorSettings::default()
    };
    let log_post = |m: f64, s: f64| {
        let r = residuals(&y, &p, s);
        let hm = with_mean(&h, m).unwrap();
        let g = Gp::new(
            GpData::from_rows(&x, &r, &noise).unwrap(),
            &hm,
            JitterPolicy::default(),
        )
        .unwrap();
        g.log_marginal_likelihood() - (s - 1.0).powi(2) / (2.0 * 0.25)
    };
    let (m, s) = weight_posterior(&gp, &y, &p, &settings).unwrap();
    assert!(s > 0.5 && s < 0.95, "{s}");
    let best = log_post(m, s);
    for (dm, ds) in [(1e-3, 0.0), (-1e-3, 0.0), (0.0, 1e-3), (0.0, -1e-3)] {
        assert!(log_post(m + dm, s + ds) < best, "({dm}, {ds})");
        let h = 1e-4;
        let fd = if dm != 0.0 {
            (log_post(m + h, s) - log_post(m - h, s)) / (2.0 * h)
        } else {
            (log_post(m, s + h) - log_post(m, s - h)) / (2.0 * h)
        };
        assert!(fd.abs() < 1e-3, "gradient {fd}");
    }
    // The opposite landscape: the unconstrained mode is negative, clamped.
    let anti: Vec<f64> = p.iter().map(|p| 50.0 - p).collect();
    let (_, s) = weight_posterior(&gp, &anti, &p, &settings).unwrap();
    assert_eq!(s, 0.0);
    // Wrong lengths are refused.
    assert!(weight_posterior(&gp, &y[..3], &p, &settings).is_err());
}

/// With a prior from people like the new one, four evaluations give a
/// better model of the new person than without, and the weight stays near
/// 1.
#[test]
fn a_matching_prior_improves_the_early_model() {
    let new = |x: &[f64]| person(350.0, 45.0, [0.31, 0.69], x);
    let mut with = optimizer(Some(fitted()));
    let mut without = optimizer(None);
    for u in [[0.1, 0.1], [0.9, 0.2], [0.6, 0.9], [0.5, 0.5]] {
        with.tell(&u, new(&u), 1.0).unwrap();
        without.tell(&u, new(&u), 1.0).unwrap();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let (mut e_with, mut e_without) = (0.0, 0.0);
    for _ in 0..200 {
        let u = [rng.random::<f64>(), rng.random::<f64>()];
        e_with += (with.predict(&u).unwrap().mean() - new(&u)).powi(2);
        e_without += (without.predict(&u).unwrap().mean() - new(&u)).powi(2);
    }
    assert!(e_with < 0.5 * e_without, "{e_with} vs {e_without}");
    let s = with.prior_weight().unwrap();
    assert!(s > 0.6 && s < 1.6, "{s}");
    assert_eq!(without.prior_weight(), None);
    // The first proposal goes to the population's optimum.
    let next = with.ask().unwrap();
    assert!(
        (next.x[0] - 0.3).hypot(next.x[1] - 0.7) < 0.15,
        "{:?}",
        next.x
    );
}

/// A prior from people whose landscape is the opposite of the new
/// person's: the weight falls to 0 as the data come in, and from then on
/// every proposal is the no-prior model's, bit for bit.
#[test]
fn a_mismatched_prior_reduces_to_the_no_prior_model() {
    let subjects: Vec<PriorSubject> = (0..5)
        .map(|k| {
            subject(&format!("m{k}"), 200 + k, 30, |x| {
                300.0 - person(0.0, 40.0, [0.3, 0.7], x)
            })
        })
        .collect();
    let prior = PopulationPrior::fit(&subjects, 2, PriorSettings::default()).unwrap();
    let new = |x: &[f64]| person(350.0, 45.0, [0.3, 0.7], x);
    let mut with = optimizer(Some(prior));
    let mut without = optimizer(None);
    for u in crate::design::sobol(6, 2, 3) {
        with.tell(&u, new(&u), 1.0).unwrap();
        without.tell(&u, new(&u), 1.0).unwrap();
    }
    let mut weights = Vec::new();
    let mut agree = Vec::new();
    for _ in 0..8 {
        let a = with.ask().unwrap();
        let b = without.ask().unwrap();
        weights.push(with.prior_weight().unwrap());
        agree.push(a == b);
        // Both are told the no-prior model's proposal, so the data agree.
        with.tell(&b.x, new(&b.x), 1.0).unwrap();
        without.tell(&b.x, new(&b.x), 1.0).unwrap();
    }
    // The weight starts below its prior mean of 1 and falls to 0 ...
    assert!(weights[0] < 0.8, "{weights:?}");
    assert!(weights.windows(2).all(|w| w[1] <= w[0]), "{weights:?}");
    assert_eq!(*weights.last().unwrap(), 0.0, "{weights:?}");
    // ... and once a fit started from weight 0 (every fit is cold here),
    // the model is the no-prior model: the same proposals, bit for bit.
    let mut checked = 0;
    for i in 1..weights.len() {
        if weights[i - 1] == 0.0 && weights[i] == 0.0 {
            assert!(agree[i], "proposal {i}; weights {weights:?}");
            checked += 1;
        }
    }
    assert!(checked >= 3, "{weights:?}");
}

/// The weight follows the new person's data: high while they agree, and
/// lower once the new person's optimum shows to be elsewhere.
#[test]
fn the_weight_falls_as_the_data_disagree() {
    let new = |x: &[f64]| person(350.0, 45.0, [0.8, 0.2], x);
    let mut opt = optimizer(Some(fitted()));
    for u in [[0.5, 0.5], [0.1, 0.9]] {
        opt.tell(&u, new(&u), 1.0).unwrap();
    }
    opt.ask().unwrap();
    let early = opt.prior_weight().unwrap();
    for u in crate::design::sobol(24, 2, 5) {
        opt.tell(&u, new(&u), 1.0).unwrap();
    }
    opt.ask().unwrap();
    let late = opt.prior_weight().unwrap();
    assert!(early > 0.8, "{early}");
    assert!(late < 0.5 * early, "{early} -> {late}");
}

/// A saved optimiser with a prior resumes to the same proposal, through
/// JSON; a copy's fit adopted by the original gives the original's own
/// proposal.
#[test]
fn a_prior_is_part_of_the_state() {
    let new = |x: &[f64]| person(350.0, 45.0, [0.31, 0.69], x);
    let mut opt = optimizer(Some(fitted()));
    for u in crate::design::sobol(5, 2, 1) {
        opt.tell(&u, new(&u), 1.0).unwrap();
    }
    let (p, fit) = propose_on_state(opt.state()).unwrap();
    let mut adopted = Optimizer::from_state(opt.state()).unwrap();
    adopted.adopt_fit(fit).unwrap();
    let own = opt.ask().unwrap();
    assert_eq!(p, own);
    opt.tell(&own.x, new(&own.x), 1.0).unwrap();
    adopted.tell(&own.x, new(&own.x), 1.0).unwrap();
    let json = serde_json::to_string(&opt.state()).unwrap();
    let state: OptimizerState = serde_json::from_str(&json).unwrap();
    assert!(state.prior.is_some() && state.prior_weight.is_some());
    let mut again = Optimizer::from_state(state).unwrap();
    let a = opt.ask().unwrap();
    assert_eq!(again.ask().unwrap(), a);
    assert_eq!(adopted.ask().unwrap(), a);
    // A state without a prior still reads (older journals) and has none.
    let plain = serde_json::to_string(&optimizer(None).state()).unwrap();
    assert!(!plain.contains("\"prior\""), "{plain}");
    let mut bad: OptimizerState = serde_json::from_str(&json).unwrap();
    bad.prior_weight = None;
    assert!(Optimizer::from_state(bad).is_err());
}

#[test]
fn bad_subjects_and_settings_are_named() {
    let mut s = population();
    s[2].x[3] = vec![0.5];
    let e = PopulationPrior::fit(&s, 2, PriorSettings::default()).unwrap_err();
    assert!(e.to_string().contains("`s2`"), "{e}");
    assert!(
        e.to_string().contains("evaluation 3 has 1 parameters"),
        "{e}"
    );
    let mut s = population();
    s[1].x[0] = vec![1.5, 0.5];
    let e = PopulationPrior::fit(&s, 2, PriorSettings::default()).unwrap_err();
    assert!(e.to_string().contains("outside the space"), "{e}");
    assert!(matches!(
        PopulationPrior::fit(&[], 2, PriorSettings::default()),
        Err(TransferError::NoData)
    ));
    let bad = PriorSettings {
        weight_sd: 0.0,
        ..PriorSettings::default()
    };
    let e = PopulationPrior::fit(&population(), 2, bad).unwrap_err();
    assert!(e.to_string().contains("weight_sd"), "{e}");
    let mut opt = Optimizer::new(Space::unit_cube(3), params().check().unwrap());
    assert!(opt.set_prior(Some(fitted())).is_err());
}

/// `lengthscales = population` hands the pooled model's lengthscales to the
/// new person's fit as the modes of their priors; `own` hands none.
#[test]
fn population_lengthscales_are_the_pooled_model_s() {
    let own = PopulationPrior::fit(&population(), 2, PriorSettings::default()).unwrap();
    assert_eq!(own.lengthscale_modes(), None);
    let settings = PriorSettings {
        lengthscales: PriorLengthscales::Population,
        ..PriorSettings::default()
    };
    let pop = PopulationPrior::fit(&population(), 2, settings).unwrap();
    assert_eq!(
        pop.lengthscale_modes().as_deref(),
        Some(pop.hyperparameters.lengthscales())
    );
    // The setting travels with the journaled prior.
    let json = serde_json::to_string(&pop).unwrap();
    let back: PopulationPrior = serde_json::from_str(&json).unwrap();
    assert_eq!(back.settings.lengthscales, PriorLengthscales::Population);
    // A prior written before the setting existed reads as `own`.
    let old = json.replace(",\"lengthscales\":\"population\"", "");
    assert_ne!(old, json);
    let back: PopulationPrior = serde_json::from_str(&old).unwrap();
    assert_eq!(back.settings.lengthscales, PriorLengthscales::Own);
}

/// The RGPE-style ranking weight: near 1 for a prior that orders the
/// person's evaluations as the person's landscape does, near 0 for one that
/// orders them the other way round, 1 without a pair to judge by, the same
/// for the same seed; wrong lengths are refused.
#[test]
fn the_ranking_weight_judges_how_the_prior_orders_the_data() {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let n = 14;
    let x: Vec<Vec<f64>> = (0..n)
        .map(|_| vec![rng.random::<f64>(), rng.random::<f64>()])
        .collect();
    let truth: Vec<f64> = x.iter().map(|u| person(0.0, 40.0, [0.3, 0.7], u)).collect();
    let y: Vec<f64> = truth
        .iter()
        .map(|t| 350.0 + t + 0.5 * (rng.random::<f64>() - 0.5))
        .collect();
    let noise = vec![1.0; n];
    // A kernel too smooth for the landscape: the own model's
    // leave-one-out predictions are poor, as with few evaluations.
    let h = Hyperparameters::new(KernelKind::Matern52, vec![2.0, 2.0], 100.0, 0.0, 0.0).unwrap();
    let gp = Gp::new(
        GpData::from_rows(&x, &y, &noise).unwrap(),
        &h,
        JitterPolicy::default(),
    )
    .unwrap();
    let own = vec![y.iter().sum::<f64>() / n as f64; n];
    let good = ranking_weight(&gp, &y, &own, &truth, 1).unwrap();
    let inverted: Vec<f64> = truth.iter().map(|t| -t).collect();
    let bad = ranking_weight(&gp, &y, &own, &inverted, 1).unwrap();
    assert!(good > 0.9, "{good}");
    assert!(bad < 0.05, "{bad}");
    assert_eq!(ranking_weight(&gp, &y, &own, &truth, 1).unwrap(), good);
    assert!((0.0..=1.0).contains(&good) && (0.0..=1.0).contains(&bad));
    assert!(ranking_weight(&gp, &y[..3], &own, &truth, 1).is_err());
    // Two observations have one pair, too few to judge a ranking by.
    let two = Gp::new(
        GpData::from_rows(&x[..2], &y[..2], &noise[..2]).unwrap(),
        &h,
        JitterPolicy::default(),
    )
    .unwrap();
    assert_eq!(
        ranking_weight(&two, &y[..2], &own[..2], &inverted[..2], 1).unwrap(),
        1.0
    );
}

/// With `weighting = ranking`, a prior that points away from the new
/// person's optimum loses its weight faster than its posterior mode alone
/// would, and a matching one keeps most of it; the weighting is part of the
/// state.
#[test]
fn a_ranked_prior_loses_its_weight_when_it_misranks() {
    let ranked =
        |settings: PriorSettings| PopulationPrior::fit(&population(), 2, settings).unwrap();
    let by_ranking = PriorSettings {
        weighting: PriorWeighting::Ranking,
        ..PriorSettings::default()
    };
    let elsewhere = |x: &[f64]| person(350.0, 45.0, [0.8, 0.2], x);
    let alike = |x: &[f64]| person(350.0, 45.0, [0.31, 0.69], x);
    for mean in [MeanFunction::Constant, MeanFunction::Bowl] {
        let weight = |prior: PopulationPrior, f: &dyn Fn(&[f64]) -> f64| {
            let config = OptimizerParams { mean, ..params() }.check().unwrap();
            let mut opt = Optimizer::new(space(), config);
            opt.set_prior(Some(prior)).unwrap();
            for u in crate::design::sobol(12, 2, 5) {
                opt.tell(&u, f(&u), 1.0).unwrap();
            }
            opt.ask().unwrap();
            opt.prior_weight().unwrap()
        };
        let posterior_far = weight(ranked(PriorSettings::default()), &elsewhere);
        let ranked_far = weight(ranked(by_ranking), &elsewhere);
        assert!(
            ranked_far < 0.5 * posterior_far,
            "{mean:?}: {ranked_far} vs {posterior_far}"
        );
        let posterior_near = weight(ranked(PriorSettings::default()), &alike);
        let ranked_near = weight(ranked(by_ranking), &alike);
        assert!(
            ranked_near > 0.5 * posterior_near,
            "{mean:?}: {ranked_near} vs {posterior_near}"
        );
    }
    let mut opt = optimizer(Some(ranked(by_ranking)));
    for u in crate::design::sobol(12, 2, 5) {
        opt.tell(&u, alike(&u), 1.0).unwrap();
    }
    let json = serde_json::to_string(&opt.state()).unwrap();
    assert!(json.contains("\"weighting\":\"ranking\""), "{json}");
    let mut again = Optimizer::from_state(serde_json::from_str(&json).unwrap()).unwrap();
    assert_eq!(again.ask().unwrap(), opt.ask().unwrap());
    // The default is not written, so states of before read back unchanged.
    let plain = serde_json::to_string(&PriorSettings::default()).unwrap();
    assert!(!plain.contains("weighting"), "{plain}");
}
