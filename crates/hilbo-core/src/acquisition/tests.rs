// Index loops read closest to the formulas in these tests.
#![allow(clippy::needless_range_loop)]

use super::*;
use crate::design::sobol_flat;
use crate::optim::{LbfgsbConfig, minimize_box};
use proptest::prelude::*;

fn pred(mean: f64, variance: f64) -> Prediction {
    Prediction { mean, variance }
}

fn rel_close(a: f64, b: f64, rtol: f64, atol: f64) -> bool {
    (a - b).abs() <= rtol * a.abs().max(b.abs()) + atol
}

// ---------------------------------------------------------------- values

#[test]
fn ei_reference_values_from_design_notes() {
    // DESIGN.md section 5: EI(mu, sigma, best, xi).
    let cases = [
        (-0.5, 1.0, 0.0, 0.0, 0.697_796_557_401_306),
        (0.5, 1.0, 0.0, 0.0, 0.197_796_557_401_306),
        (0.0, 1.0, 0.0, 0.0, 0.398_942_280_401_433),
    ];
    for (mu, sigma, best, xi, want) in cases {
        let got = expected_improvement(pred(mu, sigma * sigma), best, xi).value;
        assert!((got - want).abs() < 1e-12, "EI({mu}) = {got}, want {want}");
        let f = AcquisitionFunction::new(AcquisitionKind::expected_improvement(xi).unwrap(), best)
            .unwrap();
        assert!((f.evaluate(pred(mu, sigma * sigma)).value - want).abs() < 1e-12);
    }
}

#[test]
fn ei_scales_and_shifts() {
    // EI(mu, sigma, y, xi) = sigma EI((mu - y - xi)/sigma, 1, 0, 0).
    let (mu, sigma, y, xi) = (1.3, 0.4, 1.1, 0.05);
    let a = expected_improvement(pred(mu, sigma * sigma), y, xi).value;
    let b = sigma * expected_improvement(pred((mu - y - xi) / sigma, 1.0), 0.0, 0.0).value;
    assert!(rel_close(a, b, 1e-14, 0.0), "{a} vs {b}");
}

#[test]
fn ei_matches_monte_carlo_free_identity() {
    // E[max(y - f, 0)] by quadrature (trapezoid on a fine grid) equals EI.
    let (mu, sigma, y) = (0.7, 0.9, 0.2);
    let n = 200_000;
    let (lo, hi) = (mu - 12.0 * sigma, mu + 12.0 * sigma);
    let h = (hi - lo) / n as f64;
    let mut q = 0.0;
    for i in 0..=n {
        let f = lo + i as f64 * h;
        let w = if i == 0 || i == n { 0.5 } else { 1.0 };
        let dens = special::norm_pdf((f - mu) / sigma) / sigma;
        q += w * (y - f).max(0.0) * dens * h;
    }
    let ei = expected_improvement(pred(mu, sigma * sigma), y, 0.0).value;
    assert!(rel_close(q, ei, 1e-8, 0.0), "quadrature {q} vs EI {ei}");
}

#[test]
fn log_ei_equals_ln_ei_where_representable() {
    let mut z = -37.0;
    while z <= 30.0 {
        for &sigma in &[1e-3, 0.3, 1.0, 7.0] {
            let mu = -z * sigma; // incumbent 0, xi 0
            let p = pred(mu, sigma * sigma);
            let ei = expected_improvement(p, 0.0, 0.0).value;
            let lei = log_expected_improvement(p, 0.0, 0.0).value;
            assert!(ei > 0.0, "EI underflow at z = {z}");
            assert!(
                rel_close(lei, ei.ln(), 1e-10, 1e-13),
                "z = {z} sigma = {sigma}: log-EI {lei}, ln EI {}",
                ei.ln()
            );
        }
        z += 0.0625;
    }
}

#[test]
fn log_ei_finite_and_monotone_far_in_the_tail() {
    let mut prev = f64::NEG_INFINITY;
    let mut z = -1e6;
    while z < 50.0 {
        let v = log_expected_improvement(pred(-z, 1.0), 0.0, 0.0);
        assert!(v.value.is_finite(), "z = {z}");
        assert!(v.d_mean.is_finite() && v.d_std.is_finite() && v.d_variance.is_finite());
        assert!(v.value > prev, "not increasing at z = {z}");
        prev = v.value;
        z = if z < -100.0 { z * 0.9 } else { z + 0.01 };
    }
    // A value from 60-digit mpmath at z = -1000.
    let v = log_expected_improvement(pred(1000.0, 1.0), 0.0, 0.0).value;
    assert!(rel_close(v, -500_014.734_452_091_16, 1e-14, 0.0));
    // And beyond.
    let v = log_expected_improvement(pred(1e10, 1.0), 0.0, 0.0).value;
    assert!(rel_close(v, -5.0e19, 1e-14, 0.0));
}

#[test]
fn pi_and_log_pi_agree() {
    for &z in &[-30.0, -8.0, -3.0, -0.5, 0.0, 1.0, 4.0, 9.0] {
        let p = pred(-z * 0.5, 0.25);
        let pi = probability_of_improvement(p, 0.0, 0.0).value;
        let lpi = log_probability_of_improvement(p, 0.0, 0.0).value;
        assert!(
            rel_close(lpi, pi.ln(), 1e-12, 1e-15),
            "z = {z}: {lpi} vs {}",
            pi.ln()
        );
        assert!(rel_close(pi, special::norm_cdf(z), 1e-15, 0.0));
    }
    let deep = log_probability_of_improvement(pred(1000.0, 1.0), 0.0, 0.0).value;
    assert!(rel_close(deep, -500_007.826_694_812_18, 1e-14, 0.0));
}

#[test]
fn lcb_value_and_sign() {
    let v = lower_confidence_bound(pred(2.0, 0.25), 3.0);
    assert!((v.value - 0.5).abs() < 1e-15);
    let f = AcquisitionFunction::new(AcquisitionKind::lower_confidence_bound(3.0).unwrap(), 0.0)
        .unwrap();
    let a = f.evaluate(pred(2.0, 0.25));
    assert!((a.value + 0.5).abs() < 1e-15 && (a.d_mean + 1.0).abs() < 1e-15);
    assert!((a.d_std - 3.0).abs() < 1e-15 && (a.d_variance - 3.0).abs() < 1e-15);
}

#[test]
fn zero_variance_limits_are_finite_and_documented() {
    let all = |p: Prediction, y: f64| {
        [
            expected_improvement(p, y, 0.0),
            log_expected_improvement(p, y, 0.0),
            probability_of_improvement(p, y, 0.0),
            log_probability_of_improvement(p, y, 0.0),
            lower_confidence_bound(p, 2.0),
        ]
    };
    for &(mean, y) in &[(1.0, 2.0), (2.0, 1.0), (1.5, 1.5)] {
        for &var in &[0.0, -0.0, 1e-320, 1e-300] {
            for v in all(pred(mean, var), y) {
                assert!(!v.value.is_nan(), "{mean} {y} {var}: {v:?}");
                assert!(!v.d_mean.is_nan() && !v.d_std.is_nan() && !v.d_variance.is_nan());
            }
        }
    }
    let ei = expected_improvement(pred(1.0, 0.0), 2.0, 0.5);
    assert!((ei.value - 1.5).abs() < 1e-15 && (ei.d_mean + 1.0).abs() < 1e-15);
    assert!(ei.d_variance.abs() < 1e-300);
    assert!(expected_improvement(pred(2.0, 0.0), 1.0, 0.0).value.abs() < 1e-300);
    assert!((log_expected_improvement(pred(1.0, 0.0), 2.0, 0.0).value).abs() < 1e-15);
    assert_eq!(
        log_expected_improvement(pred(2.0, 0.0), 1.0, 0.0).value,
        f64::NEG_INFINITY
    );
    assert!((probability_of_improvement(pred(1.5, 0.0), 1.5, 0.0).value - 0.5).abs() < 1e-15);
    // Continuity: tiny sigma approaches the limit.
    let near = expected_improvement(pred(1.0, 1e-20), 2.0, 0.5).value;
    assert!((near - 1.5).abs() < 1e-12);
}

// ---------------------------------------------------------- derivatives

type AcqFn = fn(Prediction, f64, f64) -> AcquisitionValue;

fn lcb_as(p: Prediction, _y: f64, beta: f64) -> AcquisitionValue {
    lower_confidence_bound(p, beta.max(0.1))
}

const FUNCTIONS: [(&str, AcqFn); 5] = [
    ("ei", expected_improvement),
    ("log_ei", log_expected_improvement),
    ("pi", probability_of_improvement),
    ("log_pi", log_probability_of_improvement),
    ("lcb", lcb_as),
];

fn check_derivatives(name: &str, f: AcqFn, mu: f64, sigma: f64, y: f64, xi: f64) {
    let a = f(pred(mu, sigma * sigma), y, xi);
    let hm = 1e-6 * sigma;
    let fd_mu = (f(pred(mu + hm, sigma * sigma), y, xi).value
        - f(pred(mu - hm, sigma * sigma), y, xi).value)
        / (2.0 * hm);
    let hs = 1e-6 * sigma;
    let fd_sigma = (f(pred(mu, (sigma + hs).powi(2)), y, xi).value
        - f(pred(mu, (sigma - hs).powi(2)), y, xi).value)
        / (2.0 * hs);
    let var = sigma * sigma;
    let hv = 1e-6 * var;
    let fd_var =
        (f(pred(mu, var + hv), y, xi).value - f(pred(mu, var - hv), y, xi).value) / (2.0 * hv);
    // Absolute floors at 100x the rounding noise of the differences: the
    // log functions are sums ln h(z) + ln sigma that can cancel.
    let scale = if name.starts_with("log") {
        a.value.abs() + sigma.ln().abs() + 1.0
    } else {
        a.value.abs()
    };
    let floor = 1e-8 * scale.max(1e-300) / sigma;
    let floor_var = 1e-8 * scale.max(1e-300) / var;
    assert!(
        rel_close(fd_mu, a.d_mean, 2e-5, floor),
        "{name} d/dmu at mu={mu} sigma={sigma} y={y} xi={xi}: fd {fd_mu}, an {}",
        a.d_mean
    );
    assert!(
        rel_close(fd_sigma, a.d_std, 2e-5, floor),
        "{name} d/dsigma at mu={mu} sigma={sigma} y={y} xi={xi}: fd {fd_sigma}, an {}",
        a.d_std
    );
    assert!(
        rel_close(fd_var, a.d_variance, 2e-5, floor_var),
        "{name} d/dvar at mu={mu} sigma={sigma} y={y} xi={xi}: fd {fd_var}, an {}",
        a.d_variance
    );
}

proptest! {
    #[test]
    fn derivatives_match_finite_differences(
        mu in -5.0f64..5.0,
        log_sigma in -3.0f64..1.5,
        y in -5.0f64..5.0,
        xi in 0.0f64..1.0,
    ) {
        let sigma = log_sigma.exp();
        for (name, f) in FUNCTIONS {
            check_derivatives(name, f, mu, sigma, y, xi);
        }
    }

    #[test]
    fn log_derivatives_match_in_the_far_tail(z in -2000.0f64..-5.0, sigma in 0.1f64..3.0) {
        let mu = -z * sigma;
        check_derivatives("log_ei", log_expected_improvement, mu, sigma, 0.0, 0.0);
        check_derivatives("log_pi", log_probability_of_improvement, mu, sigma, 0.0, 0.0);
    }
}

// ---------------------------------------------------------------- kinds

#[test]
fn kinds_are_checked() {
    assert!(AcquisitionKind::expected_improvement(-0.1).is_err());
    assert!(AcquisitionKind::expected_improvement(f64::NAN).is_err());
    assert!(AcquisitionKind::log_expected_improvement(f64::INFINITY).is_err());
    assert!(AcquisitionKind::probability_of_improvement(0.0).is_ok());
    assert!(AcquisitionKind::lower_confidence_bound(0.0).is_err());
    assert!(AcquisitionKind::lower_confidence_bound(-1.0).is_err());
    assert!(AcquisitionKind::lower_confidence_bound(2.0).is_ok());
    let hand = AcquisitionKind::ExpectedImprovement { xi: -1.0 };
    assert!(matches!(
        AcquisitionFunction::new(hand, 0.0),
        Err(AcquisitionError::InvalidParameter { name: "xi", .. })
    ));
    let ok = AcquisitionKind::default();
    assert!(matches!(
        AcquisitionFunction::new(ok, f64::NAN),
        Err(AcquisitionError::NonFiniteIncumbent(_))
    ));
    let msg = AcquisitionKind::lower_confidence_bound(-1.0)
        .unwrap_err()
        .to_string();
    assert!(msg.contains("beta") && msg.contains("-1"), "{msg}");
}

#[test]
fn kinds_round_trip_through_serde_and_reject_bad_values() {
    for k in [
        AcquisitionKind::expected_improvement(0.01).unwrap(),
        AcquisitionKind::log_expected_improvement(0.0).unwrap(),
        AcquisitionKind::probability_of_improvement(0.1).unwrap(),
        AcquisitionKind::lower_confidence_bound(2.5).unwrap(),
    ] {
        let s = serde_json::to_string(&k).unwrap();
        let back: AcquisitionKind = serde_json::from_str(&s).unwrap();
        assert_eq!(k, back);
    }
    let toml_kind: AcquisitionKind =
        toml::from_str("kind = \"lower_confidence_bound\"\nbeta = 2.0").unwrap();
    assert_eq!(
        toml_kind,
        AcquisitionKind::LowerConfidenceBound { beta: 2.0 }
    );
    assert!(
        serde_json::from_str::<AcquisitionKind>(r#"{"kind":"expected_improvement","xi":-1}"#)
            .is_err()
    );
    assert!(
        serde_json::from_str::<AcquisitionKind>(r#"{"kind":"lower_confidence_bound","beta":0}"#)
            .is_err()
    );
}

// ------------------------------------------------------- toy surrogates

/// mean = m0 + sum c_i (x_i - a_i)^2; variance = v0 (0.3 + 0.7 s(x)) with
/// s(x) = mean_i sin^2(w x_i) (w = 0 gives a constant variance v0).
#[derive(Debug, Clone)]
struct Bowl {
    centre: Vec<f64>,
    curvature: Vec<f64>,
    m0: f64,
    v0: f64,
    w: f64,
}

#[derive(Debug, thiserror::Error)]
#[error("toy surrogate: x has length {0}")]
struct ToyError(usize);

impl Bowl {
    fn new(d: usize, w: f64) -> Self {
        Self {
            centre: (0..d)
                .map(|i| 0.2 + 0.6 * ((i * 7 + 3) % 10) as f64 / 10.0)
                .collect(),
            curvature: (0..d).map(|i| 1.0 + 0.5 * i as f64).collect(),
            m0: 0.0,
            v0: 0.01,
            w,
        }
    }

    fn eval(&self, x: &[f64], grad: Option<(&mut [f64], &mut [f64])>) -> Prediction {
        let d = x.len();
        let mut mean = self.m0;
        let mut s = 0.0;
        for i in 0..d {
            mean += self.curvature[i] * (x[i] - self.centre[i]).powi(2);
            s += (self.w * x[i]).sin().powi(2) / d as f64;
        }
        let variance = if self.w > 0.0 {
            self.v0 * (0.3 + 0.7 * s)
        } else {
            self.v0
        };
        if let Some((dm, dv)) = grad {
            for i in 0..d {
                dm[i] = 2.0 * self.curvature[i] * (x[i] - self.centre[i]);
                dv[i] = if self.w > 0.0 {
                    self.v0 * 0.7 / d as f64 * self.w * (2.0 * self.w * x[i]).sin()
                } else {
                    0.0
                };
            }
        }
        Prediction { mean, variance }
    }
}

impl Surrogate for Bowl {
    type Error = ToyError;
    fn dim(&self) -> usize {
        self.centre.len()
    }
    fn predict(&self, x: &[f64]) -> Result<Prediction, ToyError> {
        if x.len() != self.dim() {
            return Err(ToyError(x.len()));
        }
        Ok(self.eval(x, None))
    }
    fn predict_with_grad(
        &self,
        x: &[f64],
        d_mean: &mut [f64],
        d_variance: &mut [f64],
    ) -> Result<Prediction, ToyError> {
        if x.len() != self.dim() {
            return Err(ToyError(x.len()));
        }
        Ok(self.eval(x, Some((d_mean, d_variance))))
    }
}

fn kinds() -> Vec<AcquisitionKind> {
    vec![
        AcquisitionKind::expected_improvement(0.0).unwrap(),
        AcquisitionKind::log_expected_improvement(0.01).unwrap(),
        AcquisitionKind::probability_of_improvement(0.0).unwrap(),
        AcquisitionKind::lower_confidence_bound(2.0).unwrap(),
    ]
}

fn fd_gradient<O: AcquisitionObjective>(obj: &mut O, x: &[f64]) -> Vec<f64> {
    let d = x.len();
    let mut g = vec![0.0; d];
    let mut xp = x.to_vec();
    let mut scratch = vec![0.0; d];
    for i in 0..d {
        let h = 1e-6;
        xp[i] = x[i] + h;
        let fp = obj.value_and_grad(&xp, &mut scratch).unwrap();
        xp[i] = x[i] - h;
        let fm = obj.value_and_grad(&xp, &mut scratch).unwrap();
        xp[i] = x[i];
        g[i] = (fp - fm) / (2.0 * h);
    }
    g
}

proptest! {
    #[test]
    fn objective_gradient_in_x_matches_finite_differences(
        x in proptest::collection::vec(0.01f64..0.99, 4),
        incumbent in -0.02f64..0.1,
    ) {
        let bowl = Bowl::new(4, 5.0);
        for kind in kinds() {
            let f = AcquisitionFunction::new(kind, incumbent).unwrap();
            let mut obj = SurrogateObjective::new(&bowl, f).unwrap();
            let mut g = vec![0.0; 4];
            let v = obj.value_and_grad(&x, &mut g).unwrap();
            prop_assume!(v.is_finite());
            let fd = fd_gradient(&mut obj, &x);
            let scale = g.iter().chain(&fd).fold(0.0f64, |m, v| m.max(v.abs()));
            for i in 0..4 {
                prop_assert!(
                    (g[i] - fd[i]).abs() <= 1e-5 * scale + 1e-12,
                    "{kind:?} i={i}: an {} fd {}", g[i], fd[i]
                );
            }
        }
    }

    #[test]
    fn mixture_gradient_matches_finite_differences(
        x in proptest::collection::vec(0.01f64..0.99, 3),
    ) {
        let bowls: Vec<Bowl> = (0..3).map(|k| {
            let mut b = Bowl::new(3, 4.0 + k as f64);
            b.m0 = 0.01 * k as f64;
            b
        }).collect();
        for kind in [AcquisitionKind::expected_improvement(0.0).unwrap(),
                     AcquisitionKind::log_expected_improvement(0.0).unwrap()] {
            let comps: Vec<_> = bowls.iter().enumerate().map(|(k, b)| {
                SurrogateObjective::new(b, AcquisitionFunction::new(kind, 0.02 * k as f64).unwrap()).unwrap()
            }).collect();
            let mut mix = MixtureObjective::new(comps, vec![1.0, 2.0, 1.0], Combination::for_kind(&kind)).unwrap();
            let mut g = vec![0.0; 3];
            let v = mix.value_and_grad(&x, &mut g).unwrap();
            prop_assume!(v.is_finite());
            let fd = fd_gradient(&mut mix, &x);
            let scale = g.iter().chain(&fd).fold(0.0f64, |m, v| m.max(v.abs()));
            for i in 0..3 {
                prop_assert!((g[i] - fd[i]).abs() <= 1e-5 * scale + 1e-12,
                    "{kind:?} i={i}: an {} fd {}", g[i], fd[i]);
            }
        }
    }
}

#[test]
fn log_mixture_is_the_log_of_the_averaged_ei() {
    let bowls: Vec<Bowl> = (0..3)
        .map(|k| {
            let mut b = Bowl::new(2, 3.0);
            b.m0 = 0.02 * k as f64;
            b
        })
        .collect();
    let incumbents = [0.0, 0.01, 0.05];
    let weights = [0.2, 0.5, 0.3];
    let mk = |kind: AcquisitionKind| -> Vec<_> {
        bowls
            .iter()
            .zip(incumbents)
            .map(|(b, y)| {
                SurrogateObjective::new(b, AcquisitionFunction::new(kind, y).unwrap()).unwrap()
            })
            .collect()
    };
    let ei = AcquisitionKind::expected_improvement(0.0).unwrap();
    let lei = AcquisitionKind::log_expected_improvement(0.0).unwrap();
    let mut mean = MixtureObjective::new(mk(ei), weights.to_vec(), Combination::Mean).unwrap();
    let mut logm =
        MixtureObjective::new(mk(lei), weights.to_vec(), Combination::LogMeanExp).unwrap();
    let xs = sobol_flat(64, 2, 3);
    let mut a = vec![0.0; 64];
    let mut b = vec![0.0; 64];
    mean.value_batch(&xs, &mut a).unwrap();
    logm.value_batch(&xs, &mut b).unwrap();
    for i in 0..64 {
        assert!(
            rel_close(b[i], a[i].ln(), 1e-12, 1e-14),
            "{} vs {}",
            b[i],
            a[i].ln()
        );
        // Batch agrees with the pointwise path.
        let mut g = [0.0; 2];
        let v = logm.value_and_grad(&xs[2 * i..2 * i + 2], &mut g).unwrap();
        assert!(rel_close(v, b[i], 1e-14, 0.0));
    }
    // Moment-matched prediction.
    let p = mean.prediction(&[0.5, 0.5]).unwrap();
    let ps: Vec<Prediction> = bowls
        .iter()
        .map(|b| b.predict(&[0.5, 0.5]).unwrap())
        .collect();
    let m: f64 = weights.iter().zip(&ps).map(|(w, p)| w * p.mean).sum();
    let s2: f64 = weights
        .iter()
        .zip(&ps)
        .map(|(w, p)| w * (p.variance + p.mean * p.mean))
        .sum();
    assert!(rel_close(p.mean, m, 1e-14, 0.0) && rel_close(p.variance, s2 - m * m, 1e-12, 0.0));
}

#[test]
fn mixture_construction_is_checked() {
    let b = Bowl::new(2, 0.0);
    let c = Bowl::new(3, 0.0);
    let f = AcquisitionFunction::new(AcquisitionKind::default(), 0.0).unwrap();
    let comp = |s| SurrogateObjective::new(s, f).unwrap();
    assert!(matches!(
        MixtureObjective::<SurrogateObjective<Bowl>>::new(vec![], vec![], Combination::Mean),
        Err(AcquisitionError::EmptyMixture)
    ));
    assert!(matches!(
        MixtureObjective::new(vec![comp(&b), comp(&c)], vec![1.0, 1.0], Combination::Mean),
        Err(AcquisitionError::MixtureDimension { index: 1, .. })
    ));
    assert!(matches!(
        MixtureObjective::new(vec![comp(&b), comp(&b)], vec![1.0, -1.0], Combination::Mean),
        Err(AcquisitionError::InvalidWeight { index: 1, .. })
    ));
    assert!(matches!(
        MixtureObjective::new(vec![comp(&b)], vec![0.0], Combination::Mean),
        Err(AcquisitionError::InvalidWeight { .. })
    ));
    assert!(matches!(
        MixtureObjective::new(vec![comp(&b)], vec![1.0, 1.0], Combination::Mean),
        Err(AcquisitionError::LengthMismatch { .. })
    ));
}

// ------------------------------------------------------------ optimiser

fn in_cube(x: &[f64]) -> bool {
    x.iter().all(|v| (0.0..=1.0).contains(v))
}

#[test]
fn optimiser_finds_the_known_argmax_with_constant_variance() {
    // With a constant variance EI, log-EI and PI decrease in mu, so the
    // argmax is the argmin of the bowl over the cube: clamp(centre).
    for centre in [vec![0.3, 0.7, 0.55], vec![1.4, 0.25, -0.3]] {
        let mut bowl = Bowl::new(3, 0.0);
        bowl.centre = centre.clone();
        let want: Vec<f64> = centre.iter().map(|c| c.clamp(0.0, 1.0)).collect();
        for kind in kinds() {
            let f = AcquisitionFunction::new(kind, 0.05).unwrap();
            let mut obj = SurrogateObjective::new(&bowl, f).unwrap();
            let mut opt = AcquisitionOptimizer::new(AcquisitionOptimizerConfig::default());
            let best = opt.optimize(&mut obj, &[]).unwrap();
            assert!(in_cube(&best.x) && best.value.is_finite());
            for i in 0..3 {
                assert!(
                    (best.x[i] - want[i]).abs() < 1e-4,
                    "{kind:?}: {:?} vs {want:?}",
                    best.x
                );
            }
            let p = bowl.predict(&best.x).unwrap();
            assert!(rel_close(best.prediction.mean, p.mean, 1e-15, 0.0));
            assert!(rel_close(best.value, f.evaluate(p).value, 1e-15, 0.0));
        }
    }
}

/// The best EI of a 100,000-point Sobol search, polished from its 20 best
/// points.
fn brute_force_best<O: AcquisitionObjective>(obj: &mut O, d: usize) -> f64 {
    let n = 100_000;
    let xs = sobol_flat(n, d, 987_654);
    let mut scores = vec![0.0; n];
    obj.value_batch(&xs, &mut scores).unwrap();
    let mut idx: Vec<usize> = (0..n).filter(|&i| scores[i].is_finite()).collect();
    idx.sort_by(|a, b| scores[*b].total_cmp(&scores[*a]));
    let mut best = scores[idx[0]];
    let cfg = LbfgsbConfig {
        projected_gradient_tolerance: 0.0,
        relative_function_tolerance: 0.0,
        max_iterations: 500,
        max_evaluations: 2000,
        ..LbfgsbConfig::default()
    };
    let scale = 1.0 / best.abs();
    for &i in idx.iter().take(20) {
        let m = minimize_box(
            |x, g| {
                let v = obj.value_and_grad(x, g).unwrap();
                g.iter_mut().for_each(|gi| *gi *= -scale);
                -v * scale
            },
            &xs[i * d..(i + 1) * d],
            &vec![0.0; d],
            &vec![1.0; d],
            &cfg,
        )
        .unwrap();
        best = best.max(-m.value / scale);
    }
    best
}

#[test]
fn optimiser_reaches_99_percent_of_brute_force_ei() {
    let d = 6;
    let bowl = Bowl::new(d, 6.0);
    for incumbent in [-0.2, -0.05, 0.0, 0.02, 0.1] {
        let f = AcquisitionFunction::new(
            AcquisitionKind::expected_improvement(0.0).unwrap(),
            incumbent,
        )
        .unwrap();
        let mut obj = SurrogateObjective::new(&bowl, f).unwrap();
        let reference = brute_force_best(&mut obj, d);
        let mut opt = AcquisitionOptimizer::new(AcquisitionOptimizerConfig::default());
        let got = opt.optimize(&mut obj, &[]).unwrap();
        assert!(in_cube(&got.x));
        assert!(
            got.value >= 0.99 * reference,
            "incumbent {incumbent}: optimiser EI {} < 99 % of brute force {reference}",
            got.value
        );
        // And log-EI finds the same maximiser's value.
        let lf = AcquisitionFunction::new(
            AcquisitionKind::log_expected_improvement(0.0).unwrap(),
            incumbent,
        )
        .unwrap();
        let mut lobj = SurrogateObjective::new(&bowl, lf).unwrap();
        let lgot = opt.optimize(&mut lobj, &[]).unwrap();
        assert!(
            lgot.value.exp() >= 0.99 * reference,
            "log-EI: {} vs {reference}",
            lgot.value.exp()
        );
    }
}

#[test]
fn optimiser_uses_extra_starts_and_checks_them() {
    let bowl = Bowl::new(2, 0.0);
    let f = AcquisitionFunction::new(AcquisitionKind::default(), 0.0).unwrap();
    let mut obj = SurrogateObjective::new(&bowl, f).unwrap();
    let cfg = AcquisitionOptimizerConfig::new(1, 1, 4, LbfgsbConfig::default()).unwrap();
    let mut opt = AcquisitionOptimizer::new(cfg);
    let got = opt
        .optimize(&mut obj, std::slice::from_ref(&bowl.centre))
        .unwrap();
    assert!(got.local_searches == 2);
    for i in 0..2 {
        assert!((got.x[i] - bowl.centre[i]).abs() < 1e-6);
    }
    assert!(matches!(
        opt.optimize(&mut obj, &[vec![0.5, 1.5]]),
        Err(AcquisitionError::StartOutsideCube {
            start: 0,
            coordinate: 1,
            ..
        })
    ));
    assert!(matches!(
        opt.optimize(&mut obj, &[vec![0.5]]),
        Err(AcquisitionError::LengthMismatch { .. })
    ));
}

#[test]
fn optimiser_is_deterministic_per_seed() {
    let bowl = Bowl::new(4, 7.0);
    let f = AcquisitionFunction::new(AcquisitionKind::default(), 0.01).unwrap();
    let mut obj = SurrogateObjective::new(&bowl, f).unwrap();
    let mut a = AcquisitionOptimizer::new(AcquisitionOptimizerConfig::default().with_seed(5));
    let mut b = AcquisitionOptimizer::new(AcquisitionOptimizerConfig::default().with_seed(5));
    assert_eq!(
        a.optimize(&mut obj, &[]).unwrap(),
        b.optimize(&mut obj, &[]).unwrap()
    );
}

#[test]
fn config_is_checked() {
    let l = LbfgsbConfig::default();
    assert!(matches!(
        AcquisitionOptimizerConfig::new(0, 1, 0, l.clone()),
        Err(AcquisitionError::InvalidConfig {
            field: "candidates",
            ..
        })
    ));
    assert!(matches!(
        AcquisitionOptimizerConfig::new(10, 0, 0, l.clone()),
        Err(AcquisitionError::InvalidConfig {
            field: "restarts",
            ..
        })
    ));
    assert!(matches!(
        AcquisitionOptimizerConfig::new(10, 11, 0, l.clone()),
        Err(AcquisitionError::InvalidConfig {
            field: "restarts",
            ..
        })
    ));
    let bad = LbfgsbConfig { memory: 0, ..l };
    assert!(matches!(
        AcquisitionOptimizerConfig::new(10, 2, 0, bad),
        Err(AcquisitionError::Optim(_))
    ));
}

/// A surrogate that is NaN where `x_0 > cut` and errors on demand.
struct Broken {
    inner: Bowl,
    cut: f64,
    fail: bool,
}

impl Surrogate for Broken {
    type Error = ToyError;
    fn dim(&self) -> usize {
        self.inner.dim()
    }
    fn predict(&self, x: &[f64]) -> Result<Prediction, ToyError> {
        if self.fail {
            return Err(ToyError(x.len()));
        }
        if x[0] > self.cut {
            return Ok(pred(f64::NAN, f64::NAN));
        }
        self.inner.predict(x)
    }
    fn predict_with_grad(
        &self,
        x: &[f64],
        dm: &mut [f64],
        dv: &mut [f64],
    ) -> Result<Prediction, ToyError> {
        if self.fail {
            return Err(ToyError(x.len()));
        }
        if x[0] > self.cut {
            return Ok(pred(f64::NAN, f64::NAN));
        }
        self.inner.predict_with_grad(x, dm, dv)
    }
}

#[test]
fn optimiser_handles_nan_regions_and_reports_failures() {
    // Bowl centred at x0 = 0.9 but NaN beyond 0.6: the answer is finite,
    // in the cube and in the valid region, near x0 = 0.6.
    let mut inner = Bowl::new(2, 0.0);
    inner.centre = vec![0.9, 0.4];
    let broken = Broken {
        inner,
        cut: 0.6,
        fail: false,
    };
    let f = AcquisitionFunction::new(AcquisitionKind::expected_improvement(0.0).unwrap(), 0.05)
        .unwrap();
    let mut obj = SurrogateObjective::new(&broken, f).unwrap();
    let mut opt = AcquisitionOptimizer::new(AcquisitionOptimizerConfig::default());
    let got = opt.optimize(&mut obj, &[]).unwrap();
    assert!(
        got.value.is_finite() && in_cube(&got.x) && got.x[0] <= 0.6,
        "{got:?}"
    );
    // The NaN region is a failed trial, not a constraint the local search
    // can follow, so the answer along its edge is only roughly polished.
    assert!(got.x[0] > 0.59 && (got.x[1] - 0.4).abs() < 2e-2, "{got:?}");

    // Everywhere NaN: an error, not a default value.
    let all_nan = Broken {
        inner: Bowl::new(2, 0.0),
        cut: -1.0,
        fail: false,
    };
    let mut obj = SurrogateObjective::new(&all_nan, f).unwrap();
    assert!(matches!(
        opt.optimize(&mut obj, &[]),
        Err(AcquisitionError::NoFiniteCandidate { points: 2048 })
    ));

    // A failing surrogate: its error, with the source chained.
    let failing = Broken {
        inner: Bowl::new(2, 0.0),
        cut: 2.0,
        fail: true,
    };
    let mut obj = SurrogateObjective::new(&failing, f).unwrap();
    let err = opt.optimize(&mut obj, &[]).unwrap_err();
    assert!(matches!(err, AcquisitionError::Surrogate(_)));
    assert!(std::error::Error::source(&err).is_some());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn optimiser_result_is_finite_inside_cube_and_beats_candidates(
        seed in 0u64..1000,
        incumbent in -0.05f64..0.1,
        w in 0.0f64..9.0,
        kind_index in 0usize..4,
    ) {
        let bowl = Bowl::new(3, w);
        let kind = kinds()[kind_index];
        let f = AcquisitionFunction::new(kind, incumbent).unwrap();
        let mut obj = SurrogateObjective::new(&bowl, f).unwrap();
        let cfg = AcquisitionOptimizerConfig::new(256, 4, seed, LbfgsbConfig::default()).unwrap();
        let mut opt = AcquisitionOptimizer::new(cfg);
        let got = opt.optimize(&mut obj, &[]).unwrap();
        prop_assert!(in_cube(&got.x));
        prop_assert!(got.value.is_finite());
        let xs = sobol_flat(256, 3, seed);
        let mut s = vec![0.0; 256];
        obj.value_batch(&xs, &mut s).unwrap();
        let best_candidate = s.iter().copied().filter(|v| v.is_finite()).fold(f64::NEG_INFINITY, f64::max);
        prop_assert!(got.value >= best_candidate);
    }
}
