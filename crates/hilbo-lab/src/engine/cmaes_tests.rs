//! A CMA-ES session through the engine: generation by generation, fixed
//! windows, the least-squares estimate, the mean recommended, replayed
//! exactly.

use hilbo_core::cmaes::CmaesSession;
use hilbo_core::stopping::{RuleKind, StopReason};

use super::super::tests::{decided, drive, finished_evaluations};
use super::super::*;
use crate::config::{ExperimentConfig, OptimiserKind, OptimiserSpec};

fn cmaes_session(seed: u64) -> ExperimentConfig {
    ExperimentConfig {
        seed,
        budget_min: 13.0,
        optimiser: OptimiserSpec {
            kind: OptimiserKind::Cmaes,
            population: Some(4),
            measurement_s: Some(60.0),
            ..OptimiserSpec::default()
        },
        ..ExperimentConfig::default()
    }
}

#[test]
fn a_cmaes_session_runs_generations_of_fixed_windows_and_recommends_the_mean() {
    let config = cmaes_session(3);
    let checked = config.clone().check().unwrap();
    let (mut engine, _, actions) = drive(config, false);
    assert_eq!(engine.phase(), Phase::Done);
    // No exploration and no break: straight from idle to optimisation.
    let phases: Vec<(Phase, Phase)> = actions
        .iter()
        .filter_map(|a| match a {
            Action::PhaseChanged { from, to, .. } => Some((*from, *to)),
            _ => None,
        })
        .collect();
    assert_eq!(
        phases,
        [
            (Phase::Idle, Phase::Optimisation),
            (Phase::Optimisation, Phase::Done)
        ]
    );
    assert_eq!(engine.snapshot().rule.kind, RuleKind::Fixed);
    // Every decision's threshold is the 60 s window.
    for d in actions.iter().filter_map(|a| match a {
        Action::Decision(d) => Some(d),
        _ => None,
    }) {
        assert_eq!(d.threshold, 60.0);
        assert_eq!(d.stop, d.elapsed_s >= 60.0);
    }
    let evals = finished_evaluations(&actions);
    // 13 minutes of 60 s windows (plus the breath that crosses each one).
    assert!((11..=13).contains(&evals.len()), "{}", evals.len());
    // Its windows are fixed already: stopping saved nothing.
    let summary = engine.summary().unwrap();
    assert_eq!(summary.evaluations_saved, 0.0);
    assert_eq!(
        summary.fixed_window_evaluations,
        summary.optimisation_evaluations as f64
    );
    let (full, cut) = evals.split_at(evals.len() - 1);
    assert_eq!(cut[0].reason, StopReason::Budget);
    for e in full {
        assert_eq!(e.proposer, Proposer::Cmaes);
        assert_eq!(e.reason, StopReason::Duration);
        let length = e.end_s - e.start_s;
        assert!((60.0..70.0).contains(&length), "{length}");
    }
    // The same strategy, told the same full windows, asked the same
    // candidates and ended at the recommended mean.
    let space = checked.search_space();
    let mut reference = CmaesSession::new(checked.cmaes().unwrap().config()).unwrap();
    let proposals: Vec<&Vec<f64>> = actions
        .iter()
        .filter_map(|a| match a {
            Action::ProposalMade {
                source, setting, ..
            } => {
                assert_eq!(*source, Proposer::Cmaes);
                Some(setting)
            }
            _ => None,
        })
        .collect();
    for (k, e) in full.iter().enumerate() {
        let asked = space.from_unit(&reference.candidate()).unwrap();
        assert_eq!(proposals[k], &asked, "proposal {k}");
        assert_eq!(e.setting, asked);
        let u = space.to_unit(&e.setting).unwrap();
        reference.report(&u, e.estimate.unwrap().mean()).unwrap();
    }
    let generations = full.len() / 4;
    assert!(generations >= 2);
    assert_eq!(engine.cmaes_generations(), Some(generations));
    assert_eq!(reference.strategy().generation(), generations);
    let mean = space.from_unit(reference.mean()).unwrap();
    let summary = engine.summary_so_far();
    assert_eq!(summary.best_setting, Some(mean));
    assert!(summary.recommendation.is_none());
    assert!(summary.best_cost.is_some(), "the GP's cost at the mean");
    assert_ne!(
        summary.best_setting.as_deref(),
        Some(&space.from_unit(&[0.5; 6]).unwrap()[..]),
        "the mean moved"
    );
}

#[test]
fn each_window_is_estimated_by_the_fixed_tau_least_squares_fit() {
    // Breaths whose power is exactly a first-order response with tau = 42 s
    // towards 300 W: the least-squares fit recovers 300 W (a UKF would not,
    // it weighs its prior); its first two breaths have no fit.
    let checked = cmaes_session(4).check().unwrap();
    let energy = *checked.energy();
    let mut engine = Engine::new(checked).unwrap();
    engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: PROTOCOL,
        map_beside: false,
    });
    let unit = energy.power(1000.0, 850.0) / 1000.0;
    let mut decisions = Vec::new();
    let mut finished = Vec::new();
    for k in 1..=20 {
        let t = 3.0 * k as f64;
        let power = 300.0 + 100.0 * (-t / 42.0).exp();
        let vo2 = power / unit;
        for a in engine.handle(&Event::Breath {
            time_s: t,
            vo2_ml_min: vo2,
            vco2_ml_min: 0.85 * vo2,
        }) {
            match a {
                Action::Decision(d) => decisions.push(d),
                Action::EvaluationFinished(e) => finished.push(e),
                _ => {}
            }
        }
    }
    assert_eq!(decisions.len(), 18, "breaths 3..=20 of the window");
    let last = decisions.last().unwrap();
    assert!(
        (last.estimate.mean() - 300.0).abs() < 1e-6,
        "{:?}",
        last.estimate
    );
    assert_eq!(finished.len(), 1);
    assert_eq!(finished[0].reason, StopReason::Duration);
    assert_eq!(finished[0].end_s, 60.0);
    assert_eq!(finished[0].estimate, Some(last.estimate));
}

#[test]
fn a_cmaes_session_is_deterministic_and_replays_exactly() {
    let (e1, events, a1) = drive(cmaes_session(5), true);
    let (_, _, a2) = drive(cmaes_session(5), true);
    assert_eq!(decided(&a1), decided(&a2));
    let (_, _, other) = drive(cmaes_session(6), false);
    assert_ne!(decided(&a1), decided(&other));
    let mut fresh = Engine::new(cmaes_session(5).check().unwrap()).unwrap();
    let mut a3 = Vec::new();
    for ev in &events {
        let back: Event = serde_json::from_str(&serde_json::to_string(ev).unwrap()).unwrap();
        a3.extend(fresh.handle(&back));
    }
    assert_eq!(
        serde_json::to_string(&a1).unwrap(),
        serde_json::to_string(&a3).unwrap()
    );
    assert_eq!(e1.cmaes_generations(), fresh.cmaes_generations());
}

#[test]
fn a_skipped_candidate_is_measured_again() {
    let checked = cmaes_session(7).check().unwrap();
    let mut engine = Engine::new(checked).unwrap();
    let start = engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: PROTOCOL,
        map_beside: false,
    });
    let first = start
        .iter()
        .find_map(|a| match a {
            Action::ProposalMade { setting, .. } => Some(setting.clone()),
            _ => None,
        })
        .unwrap();
    let acts = engine.handle(&Event::Command {
        time_s: 5.0,
        command: OperatorCommand::Skip,
    });
    let again = acts
        .iter()
        .find_map(|a| match a {
            Action::ProposalMade { setting, .. } => Some(setting.clone()),
            _ => None,
        })
        .unwrap();
    assert_eq!(again, first, "the skipped candidate is asked again");
    assert_eq!(engine.cmaes_generations(), Some(0));
}

#[test]
fn an_invalid_candidate_is_asked_again_by_cmaes_and_a_told_one_cannot_be_taken_back() {
    let checked = cmaes_session(7).check().unwrap();
    let mut engine = Engine::new(checked).unwrap();
    let proposal = |acts: &[Action]| {
        acts.iter().find_map(|a| match a {
            Action::ProposalMade {
                setting, source, ..
            } => Some((setting.clone(), *source)),
            _ => None,
        })
    };
    let start = engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: PROTOCOL,
        map_beside: false,
    });
    let (first, _) = proposal(&start).unwrap();
    let acts = engine.handle(&Event::Command {
        time_s: 5.0,
        command: OperatorCommand::Invalidate {
            evaluation: None,
            reason: "mask leak".into(),
        },
    });
    // CMA-ES asks for the candidate again (it was not told); the re-measure
    // queue does not add a second copy.
    assert_eq!(proposal(&acts), Some((first, Proposer::Cmaes)));
    assert_eq!(engine.cmaes_generations(), Some(0));

    // A full window told to CMA-ES cannot be marked invalid afterwards.
    let mut t = 5.0;
    let told = loop {
        t += 2.5;
        let acts = engine.handle(&Event::Breath {
            time_s: t,
            vo2_ml_min: 1000.0,
            vco2_ml_min: 850.0,
        });
        let done = acts.iter().find_map(|a| match a {
            Action::EvaluationFinished(e) if e.reason == StopReason::Duration => Some(e.index),
            _ => None,
        });
        if let Some(i) = done {
            break i;
        }
        assert!(t < 600.0, "no full window finished");
    };
    let acts = engine.handle(&Event::Command {
        time_s: engine.now_s(),
        command: OperatorCommand::Invalidate {
            evaluation: Some(told),
            reason: "stumbled".into(),
        },
    });
    assert!(acts.iter().any(|a| matches!(
        a,
        Action::Alarm(r) if r.kind == AlarmKind::InvalidateRefused && r.message.contains("told to CMA-ES")
    )));
    assert!(
        !acts
            .iter()
            .any(|a| matches!(a, Action::EvaluationInvalidated(_)))
    );
}

#[test]
fn a_walking_limit_shortens_a_cmaes_session_too() {
    // CMA-ES has no exploration: the limit is its optimisation time.
    let config = ExperimentConfig {
        walking_limit_min: Some(5.0),
        ..cmaes_session(3)
    };
    let (engine, _, _) = drive(config, false);
    assert_eq!(engine.phase(), Phase::Done);
    let s = engine.summary().unwrap();
    assert!(
        (s.optimisation_time_s - 300.0).abs() < 5.0,
        "{}",
        s.optimisation_time_s
    );
    let (free, _, _) = drive(cmaes_session(3), false);
    assert!(free.summary().unwrap().optimisation_time_s > 700.0);
}
