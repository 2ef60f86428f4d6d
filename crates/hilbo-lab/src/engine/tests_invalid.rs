//! Invalid evaluations through the whole state machine: the current one
//! ended and re-measured, a finished one taken out of the model and the
//! incumbent, the re-measure limit, refused commands, and the replay of the
//! event stream with the commands in it.

use hilbo_core::stopping::StopReason;

use super::*;
use crate::config::{ExperimentConfig, ExplorationSpec, QualitySpec};

fn small(remeasure: usize) -> ExperimentConfig {
    ExperimentConfig {
        exploration: Some(ExplorationSpec::Count(3)),
        max_breaths: 12,
        min_breaths: 3,
        max_seconds: 60.0,
        budget_min: 4.0,
        break_min: 1.0,
        quality: QualitySpec {
            remeasure_invalid: remeasure,
            ..QualitySpec::default()
        },
        ..ExperimentConfig::default()
    }
}

/// The engine tests' driver (no faults), with operator commands.
fn drive(
    config: ExperimentConfig,
    beside: bool,
    command: impl FnMut(&Engine) -> Option<OperatorCommand>,
) -> (Engine, Vec<Event>, Vec<Action>) {
    super::tests::drive_commanded(config, false, beside, command)
}

fn invalidate(evaluation: Option<usize>, reason: &str) -> OperatorCommand {
    OperatorCommand::Invalidate {
        evaluation,
        reason: reason.into(),
    }
}

fn finished(actions: &[Action]) -> Vec<EvaluationRecord> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::EvaluationFinished(r) => Some(r.clone()),
            _ => None,
        })
        .collect()
}

fn alarms(actions: &[Action], kind: AlarmKind) -> Vec<String> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Alarm(r) if r.kind == kind => Some(r.message.clone()),
            _ => None,
        })
        .collect()
}

/// What a session decided, as JSON lines (evaluations, invalidations,
/// proposals, decisions, alarms).
fn decided(actions: &[Action]) -> Vec<String> {
    actions
        .iter()
        .filter(|a| {
            matches!(
                a,
                Action::EvaluationFinished(_)
                    | Action::EvaluationInvalidated(_)
                    | Action::ProposalMade { .. }
                    | Action::Decision(_)
                    | Action::Alarm(_)
            )
        })
        .map(|a| serde_json::to_string(a).unwrap())
        .collect()
}

fn same_setting(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// Invalidate the first optimisation evaluation and every re-measure of
/// it, each after 2 of its breaths. (The proposer, whose data did not
/// change, may propose the same setting again; that is a new proposal, not
/// a re-measure, and is left alone.)
fn invalidate_one_setting(limit: usize) -> (Engine, Vec<Event>, Vec<Action>) {
    let mut target: Option<Vec<f64>> = None;
    let mut sent = std::collections::BTreeSet::new();
    drive(small(limit), false, move |e| {
        let c = e.snapshot().current?;
        if c.phase != Phase::Optimisation || c.estimates.len() < 2 || sent.contains(&c.index) {
            return None;
        }
        let x = c.setting.clone()?;
        let first = target.is_none();
        let t = target.get_or_insert_with(|| x.clone());
        if !(first || (c.proposer == Proposer::Remeasure && same_setting(t, &x))) {
            return None;
        }
        sent.insert(c.index);
        Some(invalidate(None, "  mask leak "))
    })
}

#[test]
fn the_current_evaluation_ends_invalid_and_its_setting_is_measured_again_up_to_the_limit() {
    for limit in [0, 1, 2] {
        let (mut engine, _, actions) = invalidate_one_setting(limit);
        let evals = finished(&actions);
        let invalid: Vec<&EvaluationRecord> =
            evals.iter().filter(|e| e.invalid.is_some()).collect();
        assert_eq!(invalid.len(), limit + 1, "limit {limit}");
        let first = invalid[0];
        for (k, e) in invalid.iter().enumerate() {
            assert_eq!(e.invalid.as_deref(), Some("mask leak"), "trimmed reason");
            assert_eq!(e.reason, StopReason::Skipped);
            assert!(!e.told);
            assert_eq!(e.breaths, 2);
            assert!(same_setting(&e.setting, &first.setting));
            // Each re-measure follows at once and names the one before.
            if k > 0 {
                assert_eq!(e.proposer, Proposer::Remeasure);
                assert_eq!(e.remeasure_of, Some(invalid[k - 1].index));
                assert_eq!(e.index, invalid[k - 1].index + 1);
            }
        }
        // Exactly `limit` re-measures, and the one after the last invalid
        // evaluation is a proposal.
        let remeasures = evals
            .iter()
            .filter(|e| e.proposer == Proposer::Remeasure)
            .count();
        assert_eq!(remeasures, limit);
        let after = evals
            .iter()
            .find(|e| e.index == invalid[limit].index + 1)
            .expect("the session goes on");
        assert_eq!(after.proposer, Proposer::Map);
        assert!(after.remeasure_of.is_none());
        // None of them is in the model: the observations are the valid
        // told evaluations, setting by setting.
        let valid_told: Vec<&EvaluationRecord> = evals
            .iter()
            .filter(|e| e.told && e.invalid.is_none())
            .collect();
        let obs = engine.optimizer().observations();
        assert_eq!(obs.len(), valid_told.len());
        for (o, e) in obs.iter().zip(&valid_told) {
            assert!(same_setting(&o.x, &e.setting));
        }
        let s = engine.summary_so_far();
        assert_eq!(s.invalid_evaluations, limit + 1);
        let r = s.recommendation.expect("a recommendation");
        assert!(invalid.iter().all(|e| e.index != r.chosen.evaluation));
    }
}

#[test]
fn a_finished_evaluation_marked_invalid_leaves_the_model_and_the_incumbent() {
    // Once optimisation runs, invalidate the incumbent (an exploration
    // point, the best so far).
    let mut sent = false;
    let mut target: Option<(usize, Vec<f64>)> = None;
    let mut after: Option<Option<Vec<f64>>> = None;
    let mut observations = (0, 0);
    let (engine, events, actions) = drive(small(1), false, |e| {
        let snap = e.snapshot();
        if sent {
            if after.is_none() {
                after = Some(snap.incumbent.map(|i| i.x));
                observations.1 = e.optimizer().observations().len();
            }
            return None;
        }
        let c = snap.current.as_ref()?;
        if c.phase != Phase::Optimisation || c.estimates.len() < 2 {
            return None;
        }
        let inc = snap.incumbent?;
        let ev = snap
            .evaluations
            .iter()
            .find(|v| v.told && same_setting(&v.setting, &inc.x))?;
        sent = true;
        target = Some((ev.index, ev.setting.clone()));
        observations.0 = e.optimizer().observations().len();
        Some(invalidate(Some(ev.index), "held the rails"))
    });
    let (index, x) = target.expect("an incumbent was invalidated");
    let marked: Vec<&EvaluationRecord> = actions
        .iter()
        .filter_map(|a| match a {
            Action::EvaluationInvalidated(r) => Some(r),
            _ => None,
        })
        .collect();
    assert_eq!(marked.len(), 1);
    assert_eq!(marked[0].index, index);
    assert_eq!(marked[0].invalid.as_deref(), Some("held the rails"));
    assert!(marked[0].told, "it was told; it is now out of the model");
    assert_eq!(observations.1, observations.0 - 1);
    let new_incumbent = after.expect("the engine went on").expect("an incumbent");
    assert!(!same_setting(&new_incumbent, &x), "the incumbent moved");
    // The setting is measured again right after the running evaluation.
    let evals = finished(&actions);
    let pos = evals
        .iter()
        .position(|e| e.proposer == Proposer::Remeasure)
        .expect("a re-measure");
    let re = &evals[pos];
    assert_eq!(re.remeasure_of, Some(index));
    assert!(same_setting(&re.setting, &x));
    assert!(re.invalid.is_none() && re.told);
    let invalidated_at = events
        .iter()
        .position(|e| matches!(e, Event::Command { .. }))
        .unwrap();
    let t_cmd = events[invalidated_at].time_s().unwrap();
    assert!(
        evals[..pos].iter().filter(|e| e.end_s >= t_cmd).count() <= 1,
        "at most the running evaluation finished before the re-measure"
    );
    // The final state: the record invalid, counted, out of the model once.
    let snap = engine.snapshot();
    let rec = snap.evaluations.iter().find(|e| e.index == index).unwrap();
    assert_eq!(rec.invalid.as_deref(), Some("held the rails"));
    let n_same = engine
        .optimizer()
        .observations()
        .iter()
        .filter(|o| same_setting(&o.x, &x))
        .count();
    assert_eq!(n_same, 1, "only the re-measure is in the model");
    let mut engine = engine;
    let s = engine.summary_so_far();
    assert_eq!(s.invalid_evaluations, 1);
    if let Some(r) = s.recommendation {
        assert_ne!(r.chosen.evaluation, index);
        assert!(r.runner_up.is_none_or(|c| c.evaluation != index));
    }
}

#[test]
fn bad_invalidations_are_refused_and_change_nothing() {
    assert!(check_invalid_reason("").is_err());
    assert!(check_invalid_reason(" \t ").is_err());
    assert_eq!(check_invalid_reason(" stumbled ").unwrap(), "stumbled");
    let long = "x".repeat(MAX_INVALID_REASON_CHARS + 1);
    let e = check_invalid_reason(&long).unwrap_err();
    assert!(e.contains("200"), "{e}");
    assert!(check_invalid_reason(&"é".repeat(MAX_INVALID_REASON_CHARS)).is_ok());

    let mut step = 0;
    let (_, _, actions) = drive(small(1), false, |e| {
        let snap = e.snapshot();
        let c = snap.current.as_ref()?;
        if c.phase != Phase::Optimisation || c.estimates.len() < 2 {
            return None;
        }
        step += 1;
        match step {
            1 => Some(invalidate(None, "")),
            2 => Some(invalidate(Some(c.index), &long)),
            3 => Some(invalidate(Some(999), "stumbled")),
            4 => Some(invalidate(Some(0), "stumbled")),
            5 => Some(invalidate(Some(0), "again")),
            _ => None,
        }
    });
    let refused = alarms(&actions, AlarmKind::InvalidateRefused);
    assert_eq!(refused.len(), 4, "{refused:?}");
    assert!(refused[0].contains("reason is required"), "{}", refused[0]);
    assert!(refused[1].contains("at most 200"), "{}", refused[1]);
    assert!(
        refused[2].contains("no finished evaluation 999"),
        "{}",
        refused[2]
    );
    assert!(refused[3].contains("already invalid"), "{}", refused[3]);
    let evals = finished(&actions);
    let invalid: Vec<usize> = actions
        .iter()
        .filter_map(|a| match a {
            Action::EvaluationInvalidated(r) => Some(r.index),
            _ => None,
        })
        .collect();
    assert_eq!(invalid, [0], "only the valid command took effect");
    assert!(evals.iter().all(|e| e.invalid.is_none()));
}

#[test]
fn the_event_stream_with_invalidations_replays_to_the_same_decisions() {
    for beside in [false, true] {
        let mut seen = std::collections::BTreeSet::new();
        let mut optimising = 0;
        let (mut e1, events, a1) = drive(small(1), beside, |e| {
            let snap = e.snapshot();
            let c = snap.current.as_ref()?;
            if c.estimates.len() != 2 || !seen.insert(c.index) {
                return None;
            }
            match c.phase {
                // The first exploration point while it runs; once
                // optimising, a finished exploration point, then the third
                // optimisation evaluation while it runs.
                Phase::Exploration if c.index == 0 => Some(invalidate(None, "stumbled")),
                Phase::Optimisation => {
                    optimising += 1;
                    match optimising {
                        1 => Some(invalidate(Some(2), "mask leak")),
                        3 => Some(invalidate(None, "held the rails")),
                        _ => None,
                    }
                }
                _ => None,
            }
        });
        let commands = events
            .iter()
            .filter(|e| matches!(e, Event::Command { .. }))
            .count();
        assert_eq!(commands, 3);
        assert!(
            a1.iter()
                .filter(|a| matches!(a, Action::EvaluationInvalidated(_)))
                .count()
                >= 1
        );
        let mut fresh = Engine::new(small(1).check().unwrap()).unwrap();
        let mut a2 = Vec::new();
        for ev in &events {
            let json = serde_json::to_string(ev).unwrap();
            a2.extend(fresh.handle(&serde_json::from_str(&json).unwrap()));
        }
        assert_eq!(decided(&a1), decided(&a2), "beside {beside}");
        assert_eq!(
            serde_json::to_string(&e1.summary_so_far()).unwrap(),
            serde_json::to_string(&fresh.summary_so_far()).unwrap()
        );
        assert_eq!(e1.summary_so_far().invalid_evaluations, 3);
    }
}

#[test]
fn an_invalid_exploration_point_is_measured_again_while_exploring() {
    let mut sent = false;
    let (_, _, actions) = drive(small(1), false, |e| {
        let c = e.snapshot().current?;
        if sent || c.phase != Phase::Exploration || c.index != 1 || c.estimates.len() < 4 {
            return None;
        }
        sent = true;
        Some(invalidate(None, "stumbled"))
    });
    let evals = finished(&actions);
    assert_eq!(evals[1].invalid.as_deref(), Some("stumbled"));
    assert_eq!(evals[2].phase, Phase::Exploration);
    assert_eq!(evals[2].proposer, Proposer::Remeasure);
    assert_eq!(evals[2].remeasure_of, Some(1));
    assert!(same_setting(&evals[2].setting, &evals[1].setting));
    // The three exploration points are all measured (4 exploration
    // evaluations in all).
    let expl = evals
        .iter()
        .filter(|e| e.phase == Phase::Exploration)
        .count();
    assert_eq!(expl, 4);
}

#[test]
fn an_invalid_validation_condition_is_measured_again_and_left_out_of_the_results() {
    use crate::config::{ConditionSpec, ValidationSpec};
    let config = ExperimentConfig {
        budget_min: 2.0,
        validation: Some(ValidationSpec {
            conditions: vec![
                ConditionSpec::Named("best".into()),
                ConditionSpec::Named("zero".into()),
            ],
            duration_s: 30.0,
        }),
        ..small(1)
    };
    let mut sent = false;
    let (mut engine, _, actions) = drive(config, false, |e| {
        let c = e.snapshot().current?;
        if sent || c.phase != Phase::Validation || c.estimates.len() < 2 {
            return None;
        }
        sent = true;
        Some(invalidate(None, "held the rails"))
    });
    let evals: Vec<EvaluationRecord> = finished(&actions)
        .into_iter()
        .filter(|e| e.phase == Phase::Validation)
        .collect();
    assert_eq!(evals.len(), 3, "{evals:?}");
    assert_eq!(evals[0].invalid.as_deref(), Some("held the rails"));
    assert_eq!(evals[1].proposer, Proposer::Remeasure);
    assert_eq!(evals[1].remeasure_of, Some(evals[0].index));
    assert_eq!(evals[1].setting, evals[0].setting, "the same condition");
    assert!(evals[1].invalid.is_none() && evals[2].invalid.is_none());
    let s = engine.summary_so_far();
    assert_eq!(s.invalid_evaluations, 1);
    assert_eq!(s.validation.len(), 2, "one result per condition");
    let mut labels: Vec<&str> = s.validation.iter().map(|v| v.label.as_str()).collect();
    labels.sort_unstable();
    assert_eq!(labels, ["OFF", "OPT"]);
    // The re-measure's result is the one kept, in the order it was measured.
    assert!(
        s.validation
            .iter()
            .any(|v| v.start_s.to_bits() == evals[1].start_s.to_bits())
    );
    assert!(s.validation.iter().all(|v| v.start_s != evals[0].start_s));
    assert_eq!(s.validation_reductions.len(), 1, "OPT vs OFF");
}

#[test]
fn an_implausible_evaluation_raises_an_alarm_since_protocol_2_only() {
    // Exploration evaluation 0 with a leak at its 6th breath (RER 0.85 ->
    // 1.3 for one breath); nothing else changes.
    let run = |protocol: u32| {
        let mut engine = Engine::new(small(1).check().unwrap()).unwrap();
        let mut actions = engine.handle(&Event::Start {
            time_s: 0.0,
            protocol,
            map_beside: false,
        });
        for k in 1..=14 {
            let rer = if k == 6 { 1.3 } else { 0.85 };
            actions.extend(engine.handle(&Event::Breath {
                time_s: 2.5 * k as f64,
                vo2_ml_min: 1000.0,
                vco2_ml_min: 1000.0 * rer,
            }));
        }
        actions
    };
    let now = run(PROTOCOL);
    assert_eq!(finished(&now).len(), 1, "evaluation 0 ended");
    assert!(finished(&now)[0].invalid.is_none(), "not invalidated");
    let flagged = alarms(&now, AlarmKind::ImplausibleEvaluation);
    assert_eq!(flagged.len(), 1, "{flagged:?}");
    assert!(
        flagged[0].starts_with("evaluation 0 looks implausible")
            && flagged[0].contains("RER changed by 0.45"),
        "{}",
        flagged[0]
    );
    let before = run(1);
    assert!(alarms(&before, AlarmKind::ImplausibleEvaluation).is_empty());
    assert_eq!(finished(&before), finished(&now), "the same evaluation");
}
