//! The engine's validation phase (thesis 4.2, Table 4.2): the seeded order
//! of the conditions, their durations and settings, the reductions by the
//! delta method and the condition labels.

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use hilbo_core::stopping::StopReason;

use super::tests::{drive, small};
use super::*;
use crate::config::Condition;
use crate::config::ExperimentConfig;

fn with_validation(seed: u64, conditions: Vec<crate::config::ConditionSpec>) -> ExperimentConfig {
    ExperimentConfig {
        seed,
        budget_min: 2.0,
        validation: Some(crate::config::ValidationSpec {
            conditions,
            duration_s: 60.0,
        }),
        ..small()
    }
}

fn four_conditions() -> Vec<crate::config::ConditionSpec> {
    use crate::config::ConditionSpec;
    vec![
        ConditionSpec::Named("best".into()),
        ConditionSpec::Named("zero".into()),
        ConditionSpec::Setting(vec![240.0, 5.0, 25.0, 50.0, 0.5, 0.5]),
        ConditionSpec::Setting(vec![150.0, 2.0, 20.0, 45.0, 0.3, 0.6]),
    ]
}

/// The validation evaluations' (start, finish) action indices.
fn validation_spans(actions: &[Action]) -> Vec<(usize, usize, EvaluationRecord)> {
    let mut spans = Vec::new();
    let mut start = None;
    for (i, a) in actions.iter().enumerate() {
        match a {
            Action::EvaluationStarted {
                phase: Phase::Validation,
                ..
            } => start = Some(i),
            Action::EvaluationFinished(e) if e.phase == Phase::Validation => {
                spans.push((start.take().unwrap(), i, e.clone()));
            }
            _ => {}
        }
    }
    spans
}

#[test]
fn validation_order_is_a_seeded_permutation() {
    let mut orders = std::collections::BTreeSet::new();
    for seed in 1..=6 {
        let (engine, _, actions) = drive(with_validation(seed, four_conditions()), false);
        let summary = engine.summary().unwrap();
        let labels: Vec<&str> = summary
            .validation
            .iter()
            .map(|v| v.label.as_str())
            .collect();
        // Every condition exactly once.
        let mut sorted = labels.clone();
        sorted.sort();
        assert_eq!(sorted, vec!["FIX 1", "FIX 2", "OFF", "OPT"], "seed {seed}");
        // The order is the seeded shuffle of the condition indices.
        let mut expected: Vec<usize> = (0..4).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5641_4c49);
        expected.shuffle(&mut rng);
        let names = ["OPT", "OFF", "FIX 1", "FIX 2"];
        let expected: Vec<&str> = expected.iter().map(|&i| names[i]).collect();
        assert_eq!(labels, expected, "seed {seed}");
        for (k, v) in summary.validation.iter().enumerate() {
            assert_eq!(v.order, k);
        }
        // The same seed gives the same order.
        let (again, _, _) = drive(with_validation(seed, four_conditions()), false);
        let again: Vec<String> = again
            .summary()
            .unwrap()
            .validation
            .iter()
            .map(|v| v.label.clone())
            .collect();
        assert_eq!(again, labels);
        assert_eq!(validation_spans(&actions).len(), 4);
        orders.insert(labels.join(","));
    }
    assert!(
        orders.len() >= 3,
        "seeds should give different orders: {orders:?}"
    );
}

#[test]
fn each_validation_condition_runs_its_duration() {
    let (engine, _, actions) = drive(with_validation(3, four_conditions()), false);
    let summary = engine.summary().unwrap();
    for v in &summary.validation {
        let d = v.end_s - v.start_s;
        // Ends at the first breath at or after 60 s (breaths every 2-3 s).
        assert!((60.0..63.5).contains(&d), "{}: {d} s", v.label);
        assert_eq!(v.reason, Some(StopReason::Duration));
        assert!(v.breaths >= 15, "{}: {} breaths", v.label, v.breaths);
        let c = v.cost.unwrap();
        assert!(c.lower95 < c.mean && c.mean < c.upper95);
    }
    // Consecutive: each starts where the previous ended, none told.
    for w in summary.validation.windows(2) {
        assert!((w[1].start_s - w[0].end_s).abs() < 1e-9);
    }
    for (_, _, e) in validation_spans(&actions) {
        assert!(!e.told);
    }
    // The optimisation time excludes the validation phase.
    assert!(summary.optimisation_time_s < 2.0 * 60.0 + 70.0);
    assert!(summary.time_used_s > summary.optimisation_time_s + 4.0 * 60.0);
}

#[test]
fn off_gets_zero_assistance_and_the_others_their_setting() {
    let (engine, _, actions) = drive(with_validation(5, four_conditions()), false);
    let summary = engine.summary().unwrap();
    let best = summary.best_setting.clone().unwrap();
    for (start, end, e) in validation_spans(&actions) {
        let commands: Vec<&DeviceCommand> = actions[start.saturating_sub(1)..=end]
            .iter()
            .filter_map(|a| match a {
                Action::SetDevice { command } => Some(command),
                _ => None,
            })
            .collect();
        let v = summary
            .validation
            .iter()
            .find(|v| (v.start_s - e.start_s).abs() < 1e-9)
            .unwrap();
        assert!(!commands.is_empty(), "{}: a command at its start", v.label);
        match &v.condition {
            Condition::Zero => {
                assert!(v.setting.is_none());
                assert!(
                    commands
                        .iter()
                        .all(|c| matches!(c, DeviceCommand::ZeroAssistance)),
                    "OFF must only get zero assistance: {commands:?}"
                );
            }
            Condition::Best => {
                assert_eq!(v.setting.as_ref(), Some(&best));
                let p = ProfileParams::from_slice(&best).unwrap();
                assert_eq!(commands[0], &DeviceCommand::Assist(p));
            }
            Condition::Fixed(x) => {
                let p = ProfileParams::from_slice(x).unwrap();
                assert_eq!(commands[0], &DeviceCommand::Assist(p));
            }
        }
    }
}

#[test]
fn reductions_follow_the_delta_method() {
    let result = |condition: Condition, label: &str, mean: f64, var: f64| ValidationResult {
        condition,
        label: label.into(),
        order: 0,
        setting: None,
        start_s: 0.0,
        end_s: 0.0,
        breaths: 0,
        reason: Some(StopReason::Duration),
        estimate: Some(Estimate::new(mean, var).unwrap()),
        cost: None,
    };
    let opt = result(Condition::Best, "OPT", 300.0, 16.0);
    let off = result(Condition::Zero, "OFF", 400.0, 25.0);
    let fix = result(Condition::Fixed(vec![0.0; 6]), "FIX", 350.0, 9.0);
    let r = validation_reductions(&[off.clone(), fix.clone(), opt.clone()]);
    let pairs: Vec<(&str, &str)> = r
        .iter()
        .map(|x| (x.condition.as_str(), x.against.as_str()))
        .collect();
    assert_eq!(pairs, vec![("OPT", "OFF"), ("FIX", "OFF"), ("OPT", "FIX")]);
    // r = 100 (1 - a / b); sd = 100 / b sqrt(var_a + (a / b)^2 var_b).
    let want = 100.0 * (1.0 - 300.0 / 400.0);
    let sd = 100.0 / 400.0 * (16.0 + 0.75f64.powi(2) * 25.0).sqrt();
    assert!((r[0].reduction_pct - want).abs() < 1e-12);
    assert!((r[0].sd_pct - sd).abs() < 1e-12);
    assert!((r[0].lower95_pct - (want - 1.96 * sd)).abs() < 1e-12);
    // Against a seeded Monte Carlo of the ratio: the first-order sd is
    // within 2 % for these small coefficients of variation.
    use rand_distr::{Distribution, Normal};
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (na, nb) = (
        Normal::new(300.0, 4.0).unwrap(),
        Normal::new(400.0, 5.0).unwrap(),
    );
    let draws: Vec<f64> = (0..200_000)
        .map(|_| 100.0 * (1.0 - na.sample(&mut rng) / nb.sample(&mut rng)))
        .collect();
    let m = draws.iter().sum::<f64>() / draws.len() as f64;
    let s = (draws.iter().map(|d| (d - m).powi(2)).sum::<f64>() / draws.len() as f64).sqrt();
    assert!((m - want).abs() < 0.05, "{m} vs {want}");
    assert!((s / sd - 1.0).abs() < 0.02, "{s} vs {sd}");
    // A missing estimate is left out; no OFF: only OPT vs FIX.
    let mut none = off.clone();
    none.estimate = None;
    assert_eq!(
        validation_reductions(&[none, opt.clone(), fix.clone()]).len(),
        1
    );
}

#[test]
fn labels_number_repeated_conditions() {
    let l = validation_labels(&[
        Condition::Zero,
        Condition::Best,
        Condition::Fixed(vec![1.0]),
        Condition::Fixed(vec![2.0]),
    ]);
    assert_eq!(l, vec!["OFF", "OPT", "FIX 1", "FIX 2"]);
}
