//! The engine's tests, driving the whole state machine through events; the
//! small experiments and the virtual-subject drivers defined at its top are
//! shared with `tests_validation.rs`, `tests_invalid.rs` and
//! `cmaes_tests.rs`.

use hilbo_core::stopping::StopReason;

use super::*;
use crate::config::{ExperimentConfig, ExplorationSpec};
use hilbo_core::estimate::BreathStream;
use hilbo_sim::breaths::{VirtualBreaths, VirtualConfig};

pub(super) fn small() -> ExperimentConfig {
    ExperimentConfig {
        exploration: Some(ExplorationSpec::Count(3)),
        max_breaths: 12,
        min_breaths: 3,
        max_seconds: 60.0,
        budget_min: 3.0,
        break_min: 1.0,
        ..ExperimentConfig::default()
    }
}

/// Drive an engine with the virtual subject; returns events and actions.
pub(super) fn drive(config: ExperimentConfig, faults: bool) -> (Engine, Vec<Event>, Vec<Action>) {
    drive_with(config, faults, false)
}

/// [`drive`], with MAP proposals computed beside the loop when `beside`
/// (answered as the next event, as a runner without a worker does).
fn drive_with(
    config: ExperimentConfig,
    faults: bool,
    beside: bool,
) -> (Engine, Vec<Event>, Vec<Action>) {
    drive_commanded(config, faults, beside, |_| None)
}

/// [`drive_with`], where after every handled event `command` may send an
/// operator command (handled next, at the engine's time).
pub(super) fn drive_commanded(
    config: ExperimentConfig,
    faults: bool,
    beside: bool,
    mut command: impl FnMut(&Engine) -> Option<OperatorCommand>,
) -> (Engine, Vec<Event>, Vec<Action>) {
    let checked = config.check().unwrap();
    let mut stream = VirtualBreaths::new(VirtualConfig::new(7), checked.space()).unwrap();
    let mut engine = Engine::new(checked).unwrap();
    let mut events = vec![Event::Start {
        time_s: 0.0,
        protocol: PROTOCOL,
        map_beside: beside,
    }];
    let mut actions = Vec::new();
    let mut next_tick = 5.0;
    let mut i = 0;
    let mut k = 0u64;
    while engine.phase() != Phase::Done && i < 20_000 {
        if i >= events.len() {
            let tb = stream.peek_time();
            if tb <= next_tick {
                let b = stream.next_breath();
                k += 1;
                let mut ev = Event::Breath {
                    time_s: b.time_s,
                    vo2_ml_min: b.vo2_ml_min,
                    vco2_ml_min: b.vco2_ml_min,
                };
                if faults {
                    match k % 17 {
                        3 => {
                            ev = Event::Breath {
                                time_s: b.time_s,
                                vo2_ml_min: f64::NAN,
                                vco2_ml_min: 1.0,
                            }
                        }
                        5 => events.push(Event::Breath {
                            time_s: b.time_s - 10.0,
                            vo2_ml_min: 900.0,
                            vco2_ml_min: 800.0,
                        }),
                        7 => events.push(Event::Malformed {
                            line: "x,y".into(),
                            reason: "bad".into(),
                        }),
                        11 => events.push(Event::Breath {
                            time_s: b.time_s - 0.5,
                            vo2_ml_min: -3.0,
                            vco2_ml_min: 1e9,
                        }),
                        13 => events.push(Event::DeviceFault {
                            time_s: b.time_s - 0.1,
                            message: "unreachable".into(),
                        }),
                        14 => events.push(Event::DeviceAck {
                            time_s: b.time_s - 0.1,
                        }),
                        _ => {}
                    }
                }
                events.push(ev);
            } else {
                events.push(Event::Tick { time_s: next_tick });
                next_tick += 5.0;
            }
        }
        let acts = engine.handle(&events[i]);
        for a in &acts {
            if let Action::SetDevice { command } = a {
                let t = events[i].time_s().unwrap_or(engine.now_s());
                stream.set_setting(t, command.setting().as_deref());
            }
            if let Action::RequestMapProposal { job, state } = a {
                let outcome = MapOutcome::compute(state.clone());
                events.insert(i + 1, Event::MapProposal { job: *job, outcome });
            }
        }
        actions.extend(acts);
        if let Some(c) = command(&engine) {
            events.insert(
                i + 1,
                Event::Command {
                    time_s: engine.now_s(),
                    command: c,
                },
            );
        }
        i += 1;
    }
    events.truncate(i);
    (engine, events, actions)
}

/// What a session decided: each evaluation (setting, breaths, estimate,
/// reason) and each proposal.
pub(super) fn decided(actions: &[Action]) -> Vec<String> {
    actions
        .iter()
        .filter(|a| {
            matches!(
                a,
                Action::EvaluationFinished(_) | Action::ProposalMade { .. } | Action::Decision(_)
            )
        })
        .map(|a| serde_json::to_string(a).unwrap())
        .collect()
}

#[test]
fn map_proposals_beside_the_loop_decide_exactly_as_inline_ones() {
    for faults in [false, true] {
        let (mut e1, _, a1) = drive_with(small(), faults, false);
        let (mut e2, events, a2) = drive_with(small(), faults, true);
        let requests = a2
            .iter()
            .filter(|a| matches!(a, Action::RequestMapProposal { .. }))
            .count();
        assert!(requests >= 2, "{requests} MAP requests");
        assert!(
            !a1.iter()
                .any(|a| matches!(a, Action::RequestMapProposal { .. }))
        );
        assert_eq!(decided(&a1), decided(&a2));
        assert_eq!(
            serde_json::to_string(&e1.summary_so_far()).unwrap(),
            serde_json::to_string(&e2.summary_so_far()).unwrap()
        );
        // The journaled events (with the proposals) replay to the same
        // decisions without computing a proposal.
        let mut fresh = Engine::new(small().check().unwrap()).unwrap();
        let mut a3 = Vec::new();
        for ev in &events {
            let json = serde_json::to_string(ev).unwrap();
            a3.extend(fresh.handle(&serde_json::from_str(&json).unwrap()));
        }
        assert_eq!(decided(&a2), decided(&a3));
    }
}

#[test]
fn while_a_map_proposal_is_awaited_breaths_are_not_attributed_and_a_late_one_alarms() {
    let checked = small().check().unwrap();
    let mut stream = VirtualBreaths::new(VirtualConfig::new(7), checked.space()).unwrap();
    let mut engine = Engine::new(checked).unwrap();
    let mut pending = None;
    let mut t = 0.0;
    let mut acts = engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: PROTOCOL,
        map_beside: true,
    });
    let mut next_tick = 5.0;
    // Run until the first MAP request; hold it back.
    while pending.is_none() {
        for a in &acts {
            if let Action::SetDevice { command } = a {
                stream.set_setting(t, command.setting().as_deref());
            }
            if let Action::RequestMapProposal { job, state } = a {
                pending = Some((*job, state.clone()));
            }
        }
        let ev = if stream.peek_time() <= next_tick {
            let b = stream.next_breath();
            t = b.time_s;
            Event::Breath {
                time_s: b.time_s,
                vo2_ml_min: b.vo2_ml_min,
                vco2_ml_min: b.vco2_ml_min,
            }
        } else {
            t = next_tick;
            next_tick += 5.0;
            Event::Tick { time_s: t }
        };
        acts = engine.handle(&ev);
    }
    assert!(engine.awaiting_proposal());
    // The first proposal is requested at the start of the break. Through
    // the break and 20 s after it, breaths and ticks while waiting: nothing
    // attributed, one late alarm (after the break, not during it).
    assert_eq!(engine.phase(), Phase::Break);
    let mut t_opt = None;
    let mut late = 0;
    while t_opt.is_none_or(|t0| t < t0 + 20.0) {
        if t_opt.is_none() && engine.phase() == Phase::Optimisation {
            t_opt = Some(t);
        }
        let b = stream.next_breath();
        t = b.time_s;
        for ev in [
            Event::Breath {
                time_s: b.time_s,
                vo2_ml_min: b.vo2_ml_min,
                vco2_ml_min: b.vco2_ml_min,
            },
            Event::Tick { time_s: b.time_s },
        ] {
            for a in engine.handle(&ev) {
                match a {
                    Action::Decision(_)
                    | Action::EvaluationStarted { .. }
                    | Action::EvaluationFinished(_) => {
                        panic!("{a:?} while waiting for the proposal")
                    }
                    Action::Alarm(r) if r.kind == AlarmKind::ProposalLate => {
                        assert_eq!(engine.phase(), Phase::Optimisation);
                        late += 1
                    }
                    _ => {}
                }
            }
        }
    }
    assert_eq!(late, 1);
    // A stale answer is ignored; the awaited one starts the evaluation.
    let (job, state) = pending.unwrap();
    let stale = engine.handle(&Event::MapProposal {
        job: job + 100,
        outcome: MapOutcome::compute(state.clone()),
    });
    assert!(stale.is_empty() && engine.awaiting_proposal());
    let acts = engine.handle(&Event::MapProposal {
        job,
        outcome: MapOutcome::compute(state),
    });
    assert!(!engine.awaiting_proposal());
    assert!(
        acts.iter()
            .any(|a| matches!(a, Action::EvaluationStarted { .. })),
        "{acts:?}"
    );
}

/// The evaluations `actions` finished, in order.
pub(super) fn finished_evaluations(actions: &[Action]) -> Vec<&EvaluationRecord> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::EvaluationFinished(e) => Some(e),
            _ => None,
        })
        .collect()
}

/// `exploration_breaths` ends every exploration evaluation at its own
/// window, while optimisation keeps `max_breaths`.
#[test]
fn exploration_has_its_own_window() {
    let config = ExperimentConfig {
        exploration_breaths: Some(5),
        stopping: crate::config::StoppingSpec {
            rule: hilbo_core::stopping::RuleKind::Fixed,
            ..Default::default()
        },
        ..small()
    };
    let (_engine, _events, actions) = drive(config, false);
    let finished = finished_evaluations(&actions);
    let explo: Vec<_> = finished
        .iter()
        .filter(|e| e.phase == Phase::Exploration)
        .collect();
    assert_eq!(explo.len(), 3);
    assert!(explo.iter().all(|e| e.breaths == 5), "{explo:?}");
    assert!(
        finished
            .iter()
            .any(|e| e.phase == Phase::Optimisation && e.breaths == 12),
        "{finished:?}"
    );
}

#[test]
fn phases_in_order_and_summary() {
    let (engine, _events, actions) = drive(small(), false);
    let phases: Vec<Phase> = actions
        .iter()
        .filter_map(|a| match a {
            Action::PhaseChanged { to, .. } => Some(*to),
            _ => None,
        })
        .collect();
    assert_eq!(
        phases,
        vec![
            Phase::Exploration,
            Phase::Break,
            Phase::Optimisation,
            Phase::Done
        ]
    );
    let finished = finished_evaluations(&actions);
    // Exploration points measured for the full window.
    let explo: Vec<_> = finished
        .iter()
        .filter(|e| e.phase == Phase::Exploration)
        .collect();
    assert_eq!(explo.len(), 3);
    assert!(
        explo
            .iter()
            .all(|e| e.breaths == 12 || e.reason == StopReason::MaximumDuration)
    );
    assert!(finished.iter().any(|e| e.phase == Phase::Optimisation));
    // Every optimisation evaluation has at least min_breaths unless ended by budget.
    for e in finished.iter().filter(|e| e.phase == Phase::Optimisation) {
        assert!(e.breaths >= 3 || e.reason == StopReason::Budget, "{e:?}");
    }
    let s = engine.summary().unwrap();
    assert!(s.best_setting.is_some());
    assert!(s.time_used_s >= 3.0 * 60.0 + 60.0);
    assert!(matches!(actions.last(), Some(Action::SessionFinished(_))));
    // The break holds zero assistance right after exploration.
    let i = actions
        .iter()
        .position(|a| {
            matches!(
                a,
                Action::PhaseChanged {
                    to: Phase::Break,
                    ..
                }
            )
        })
        .unwrap();
    assert!(matches!(
        actions[i + 1],
        Action::SetDevice {
            command: DeviceCommand::ZeroAssistance
        }
    ));
}

#[test]
fn deterministic_and_replayable() {
    let (e1, events, a1) = drive(small(), true);
    let (_e2, _, a2) = drive(small(), true);
    assert_eq!(a1, a2);
    // Replay the recorded events (through JSON, as the journal does).
    let mut fresh = Engine::new(small().check().unwrap()).unwrap();
    let mut a3 = Vec::new();
    for ev in &events {
        let json = serde_json::to_string(ev).unwrap();
        let back: Event = serde_json::from_str(&json).unwrap();
        a3.extend(fresh.handle(&back));
    }
    assert_eq!(
        serde_json::to_string(&a1).unwrap(),
        serde_json::to_string(&a3).unwrap()
    );
    assert_eq!(
        serde_json::to_string(&e1.snapshot()).unwrap(),
        serde_json::to_string(&fresh.snapshot()).unwrap()
    );
}

#[test]
fn faults_keep_the_session_running() {
    let (engine, _, actions) = drive(small(), true);
    assert_eq!(engine.phase(), Phase::Done);
    let rejected: Vec<&str> = actions
        .iter()
        .filter_map(|a| match a {
            Action::BreathRejected { reason, .. } => Some(reason.as_str()),
            _ => None,
        })
        .collect();
    assert!(rejected.contains(&"non_finite"));
    assert!(rejected.contains(&"time_backwards"));
    assert!(actions.iter().any(|a| matches!(
        a,
        Action::Alarm(AlarmRecord {
            kind: AlarmKind::DeviceFault,
            ..
        })
    )));
    let s = engine.summary().unwrap();
    assert!(s.malformed > 0 && s.breaths_rejected > 0);
}

#[test]
fn cart_silence_alarms_zeroes_and_restarts() {
    let mut engine = Engine::new(small().check().unwrap()).unwrap();
    engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    });
    for k in 1..=4 {
        engine.handle(&Event::Breath {
            time_s: 2.5 * k as f64,
            vo2_ml_min: 1000.0,
            vco2_ml_min: 850.0,
        });
    }
    let a = engine.handle(&Event::Tick { time_s: 40.0 });
    assert!(a.iter().any(|a| matches!(
        a,
        Action::Alarm(AlarmRecord {
            kind: AlarmKind::CartSilent,
            ..
        })
    )));
    assert!(a.iter().any(|a| matches!(
        a,
        Action::SetDevice {
            command: DeviceCommand::ZeroAssistance
        }
    )));
    assert_eq!(
        engine.snapshot().current.unwrap().held.as_deref(),
        Some("cart_silent")
    );
    let a = engine.handle(&Event::Breath {
        time_s: 42.0,
        vo2_ml_min: 1000.0,
        vco2_ml_min: 850.0,
    });
    assert!(a.iter().any(|a| matches!(
        a,
        Action::SetDevice {
            command: DeviceCommand::Assist(_)
        }
    )));
    let cur = engine.snapshot().current.unwrap();
    assert!(cur.held.is_none());
    assert_eq!(cur.start_s, 42.0);
    // The breath that ended the silence was measured without assistance:
    // not counted; the next one is.
    assert_eq!(cur.estimates.len(), 0);
    let a = engine.handle(&Event::Breath {
        time_s: 44.5,
        vo2_ml_min: 1000.0,
        vco2_ml_min: 850.0,
    });
    assert!(
        a.iter()
            .any(|a| matches!(a, Action::Decision(d) if d.step == 1 && d.elapsed_s == 2.5))
    );
}

#[test]
fn pause_resume_and_override() {
    let mut engine = Engine::new(small().check().unwrap()).unwrap();
    engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    });
    let a = engine.handle(&Event::Command {
        time_s: 1.0,
        command: OperatorCommand::Pause,
    });
    assert!(matches!(
        a[0],
        Action::SetDevice {
            command: DeviceCommand::ZeroAssistance
        }
    ));
    let a = engine.handle(&Event::Breath {
        time_s: 3.0,
        vo2_ml_min: 1000.0,
        vco2_ml_min: 850.0,
    });
    assert!(!a.iter().any(|a| matches!(a, Action::Decision(_))));
    engine.handle(&Event::Command {
        time_s: 4.0,
        command: OperatorCommand::Resume,
    });
    // The breath at 5 s began before the resume at 4 s: not counted.
    let a = engine.handle(&Event::Breath {
        time_s: 5.0,
        vo2_ml_min: 1000.0,
        vco2_ml_min: 850.0,
    });
    assert!(!a.iter().any(|a| matches!(a, Action::Decision(_))));
    let a = engine.handle(&Event::Breath {
        time_s: 5.5,
        vo2_ml_min: 1000.0,
        vco2_ml_min: 850.0,
    });
    assert!(
        a.iter()
            .any(|a| matches!(a, Action::Decision(d) if d.step == 1 && d.elapsed_s == 1.5))
    );
    let a = engine.handle(&Event::Command {
        time_s: 6.0,
        command: OperatorCommand::Override {
            setting: vec![999.0, 5.0, 20.0, 50.0, 0.5, 0.5],
        },
    });
    assert!(a.iter().any(|a| matches!(
        a,
        Action::Alarm(AlarmRecord {
            kind: AlarmKind::OverrideRefused,
            ..
        })
    )));
    let a = engine.handle(&Event::Command {
        time_s: 7.0,
        command: OperatorCommand::Stop,
    });
    assert!(matches!(a.last(), Some(Action::SessionFinished(_))));
    assert_eq!(engine.phase(), Phase::Done);
}

mod props {
    use super::*;
    use proptest::prelude::*;

    fn arb_event() -> impl Strategy<Value = (u8, f64, Vec<f64>)> {
        (
            0u8..10,
            0.0f64..5.0,
            proptest::collection::vec(-500.0f64..500.0, 6),
        )
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn set_device_is_always_in_bounds(script in proptest::collection::vec(arb_event(), 1..150)) {
            let config = ExperimentConfig {
                exploration: Some(ExplorationSpec::Count(2)),
                max_breaths: 6,
                min_breaths: 2,
                budget_min: 2.0,
                break_min: 0.0,
                ..ExperimentConfig::default()
            };
            let checked = config.check().unwrap();
            let guard = checked.guard().clone();
            let space = checked.space().clone();
            let mut engine = Engine::new(checked).unwrap();
            let mut t = 0.0;
            let mut all = engine.handle(&Event::Start { time_s: 0.0, protocol: crate::engine::PROTOCOL, map_beside: false });
            for (kind, dt, x) in script {
                t += dt;
                let ev = match kind {
                    0..=4 => Event::Breath { time_s: t, vo2_ml_min: 900.0 + x[0], vco2_ml_min: 780.0 + x[1] / 2.0 },
                    5 => Event::Tick { time_s: t },
                    6 => Event::Command { time_s: t, command: OperatorCommand::Override { setting: x.clone() } },
                    7 => Event::Command { time_s: t, command: if x[0] > 0.0 { OperatorCommand::Pause } else { OperatorCommand::Resume } },
                    8 => Event::Command { time_s: t, command: OperatorCommand::Skip },
                    _ => Event::DeviceFault { time_s: t, message: "x".into() },
                };
                all.extend(engine.handle(&ev));
            }
            for a in &all {
                if let Action::SetDevice { command } = a {
                    prop_assert!(guard.check(command).is_ok(), "{command:?}");
                    if let DeviceCommand::Assist(p) = command {
                        prop_assert!(space.check(&p.to_array()).is_ok());
                    }
                }
            }
        }
    }
}

#[test]
fn a_clone_continues_exactly_like_the_original() {
    let (_, events, _) = drive(small(), false);
    let cut = events.len() / 2;
    let checked = small().check().unwrap();
    let mut a = Engine::new(checked).unwrap();
    for e in &events[..cut] {
        a.handle(e);
    }
    let mut b = a.clone();
    for e in &events[cut..] {
        let (x, y) = (a.handle(e), b.handle(e));
        assert_eq!(
            serde_json::to_string(&x).unwrap(),
            serde_json::to_string(&y).unwrap()
        );
    }
    assert_eq!(a.summary(), b.summary());
}

fn decisions(actions: &[Action]) -> Vec<&DecisionRecord> {
    actions
        .iter()
        .filter_map(|a| match a {
            Action::Decision(d) => Some(d),
            _ => None,
        })
        .collect()
}

fn rejection(actions: &[Action]) -> Option<&str> {
    actions.iter().find_map(|a| match a {
        Action::BreathRejected { reason, .. } => Some(reason.as_str()),
        _ => None,
    })
}

/// Handle a breath and check that [`Engine::admission`] foretold the verdict.
fn breathe(engine: &mut Engine, t: f64, vo2: f64, vco2: f64) -> Vec<Action> {
    let before = engine.admission(t, vo2, vco2);
    let actions = engine.handle(&Event::Breath {
        time_s: t,
        vo2_ml_min: vo2,
        vco2_ml_min: vco2,
    });
    match &before {
        Admission::Rejected { reason } => {
            assert_eq!(rejection(&actions), Some(reason.as_str()), "at {t}")
        }
        _ => assert_eq!(rejection(&actions), None, "at {t}: {before:?}"),
    }
    let reanchored = actions.iter().any(|a| {
        matches!(
            a,
            Action::Alarm(AlarmRecord {
                kind: AlarmKind::ClockJump,
                ..
            })
        )
    });
    assert_eq!(
        reanchored,
        matches!(before, Admission::Reanchor { .. }),
        "at {t}"
    );
    actions
}

#[test]
fn the_first_breath_of_the_session_is_not_counted_for_the_first_setting() {
    let mut engine = Engine::new(small().check().unwrap()).unwrap();
    // An external cart: the session starts at the first breath's time, and
    // that breath was measured before the first setting was sent.
    let start = engine.handle(&Event::Start {
        time_s: 10.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    });
    assert!(start.iter().any(|a| matches!(
        a,
        Action::EvaluationStarted { index: 0, time_s, .. } if *time_s == 10.0
    )));
    let first = breathe(&mut engine, 10.0, 1000.0, 850.0);
    assert!(decisions(&first).is_empty(), "{first:?}");
    assert_eq!(engine.snapshot().breaths_accepted, 1);
    let second = breathe(&mut engine, 12.5, 1000.0, 850.0);
    let d = decisions(&second);
    assert_eq!(d.len(), 1);
    assert_eq!((d[0].evaluation, d[0].step), (0, 1));
    assert_eq!(d[0].elapsed_s, 2.5);
    // The virtual subject starts at 0 and breathes after it: its first
    // breath counts.
    let mut v = Engine::new(small().check().unwrap()).unwrap();
    v.handle(&Event::Start {
        time_s: 0.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    });
    assert_eq!(decisions(&breathe(&mut v, 2.5, 1000.0, 850.0)).len(), 1);
}

#[test]
fn the_break_ends_on_a_tick_and_the_breath_spanning_it_is_not_counted() {
    let mut engine = Engine::new(small().check().unwrap()).unwrap();
    engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    });
    // Breaths every 2.5 s; ticks on the grid 1 + 5 k, each before the first
    // breath after it (as a runner orders them).
    let mut t = 0.0;
    let mut next_tick = 1.0;
    let mut break_start = None;
    let step = |engine: &mut Engine, t: f64, next_tick: &mut f64| {
        while *next_tick < t {
            engine.handle(&Event::Tick { time_s: *next_tick });
            *next_tick += 5.0;
        }
        breathe(engine, t, 1000.0, 850.0)
    };
    while break_start.is_none() {
        t += 2.5;
        for a in step(&mut engine, t, &mut next_tick) {
            if let Action::PhaseChanged {
                to: Phase::Break,
                time_s,
                ..
            } = a
            {
                break_start = Some(time_s);
            }
        }
        assert!(t < 2000.0, "exploration never ended");
    }
    let break_end = break_start.unwrap() + 60.0;
    // Breaths in the break up to its end: none counted, and a breath at or
    // after the end does not end it.
    while t < break_end {
        t += 2.5;
        let a = step(&mut engine, t, &mut next_tick);
        assert!(decisions(&a).is_empty());
    }
    assert_eq!(engine.phase(), Phase::Break);
    // The break ends on the session clock: the first tick at or after its end.
    let tick = next_tick;
    assert!(tick >= break_end && tick > t, "{tick} {t} {break_end}");
    let actions = engine.handle(&Event::Tick { time_s: tick });
    assert_eq!(engine.phase(), Phase::Optimisation);
    assert!(actions.iter().any(|a| matches!(
        a,
        Action::EvaluationStarted { phase: Phase::Optimisation, time_s, .. } if *time_s == tick
    )));
    let index = engine.snapshot().current.unwrap().index;
    // The breath after the tick began before it (its predecessor is older
    // than the setting): journaled, not counted.
    let spanning = breathe(&mut engine, t + 2.5, 1000.0, 850.0);
    assert!(decisions(&spanning).is_empty(), "{spanning:?}");
    let next = breathe(&mut engine, t + 5.0, 1000.0, 850.0);
    let d = decisions(&next);
    assert_eq!(d.len(), 1);
    assert_eq!((d[0].evaluation, d[0].step), (index, 1));
    assert_eq!(d[0].elapsed_s, t + 5.0 - tick);
}

#[test]
fn an_implausible_breath_moves_no_clock() {
    let mut engine = Engine::new(small().check().unwrap()).unwrap();
    engine.handle(&Event::Start {
        time_s: 10.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    });
    breathe(&mut engine, 10.0, 1000.0, 850.0);
    breathe(&mut engine, 12.5, 1000.0, 850.0);
    for (t, vo2, vco2, reason) in [
        (1e17, 1000.0, 850.0, "time_out_of_range"),
        (1e6, 1000.0, 850.0, "time_jump"),
        (1e6, 5.0, 5.0, "vo2_out_of_range"),
        (73.0, 1000.0, 850.0, "time_jump"),
    ] {
        let a = breathe(&mut engine, t, vo2, vco2);
        assert_eq!(rejection(&a), Some(reason), "{t}");
        assert_eq!(engine.now_s(), 12.5, "{t} moved the clock");
        assert!(!a.iter().any(|a| matches!(a, Action::Alarm(_))), "{a:?}");
    }
    // The later good breaths are accepted and counted.
    for (k, t) in [15.0, 17.5, 72.5].into_iter().enumerate() {
        let a = breathe(&mut engine, t, 1000.0, 850.0);
        assert_eq!(decisions(&a)[0].step, k + 2, "{t}");
        assert_eq!(engine.now_s(), t);
    }
    let s = engine.snapshot();
    assert_eq!((s.breaths_accepted, s.breaths_rejected), (5, 4));
    engine.handle(&Event::Command {
        time_s: engine.now_s(),
        command: OperatorCommand::Stop,
    });
    let summary = engine.summary().unwrap();
    assert_eq!(summary.time_used_s, 72.5);
    assert_eq!(summary.breaths_rejected, 4);
}

#[test]
fn five_agreeing_breaths_re_anchor_the_clock_and_one_never_does() {
    let config = ExperimentConfig {
        exploration: Some(ExplorationSpec::Count(3)),
        max_breaths: 40,
        max_seconds: 600.0,
        ..small()
    };
    let mut engine = Engine::new(config.check().unwrap()).unwrap();
    engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    });
    let mut t = 0.0;
    for _ in 0..8 {
        t += 2.5;
        breathe(&mut engine, t, 1000.0, 850.0);
    }
    // Scattered far-ahead timestamps between good breaths never re-anchor.
    for k in 0..12 {
        let a = breathe(&mut engine, 500.0 + 2.5 * f64::from(k), 1000.0, 850.0);
        assert_eq!(rejection(&a), Some("time_jump"));
        t += 2.5;
        assert_eq!(decisions(&breathe(&mut engine, t, 1000.0, 850.0)).len(), 1);
    }
    // Four ahead, then an implausible one (no vote), then one more that
    // agrees: the fifth vote re-anchors.
    let gap_end = t + 120.0;
    for k in 0..4 {
        let tk = gap_end + 2.5 * f64::from(k);
        assert_eq!(
            engine.admission(tk, 1000.0, 850.0),
            Admission::Rejected {
                reason: "time_jump".into()
            }
        );
        breathe(&mut engine, tk, 1000.0, 850.0);
        assert_eq!(engine.now_s(), t);
    }
    let a = breathe(&mut engine, gap_end + 9.0, 5.0, 5.0);
    assert_eq!(rejection(&a), Some("vo2_out_of_range"));
    let fifth = gap_end + 10.0;
    match engine.admission(fifth, 1000.0, 850.0) {
        Admission::Reanchor { jump_s } => assert_eq!(jump_s, fifth - t),
        other => panic!("{other:?}"),
    }
    let a = breathe(&mut engine, fifth, 1000.0, 850.0);
    assert_eq!(engine.now_s(), fifth);
    assert!(
        decisions(&a).is_empty(),
        "the re-anchoring breath is not counted"
    );
    let current = engine.snapshot().current.unwrap();
    assert_eq!(current.start_s, fifth, "the evaluation restarts");
    assert!(current.estimates.is_empty() && current.held.is_none());
    assert!(a.iter().any(|a| matches!(
        a,
        Action::SetDevice {
            command: DeviceCommand::Assist(_)
        }
    )));
    let next = breathe(&mut engine, fifth + 2.5, 1000.0, 850.0);
    let d = decisions(&next);
    assert_eq!((d[0].step, d[0].elapsed_s), (1, 2.5));
    // The old clock is now behind.
    let a = breathe(&mut engine, t + 2.5, 1000.0, 850.0);
    assert_eq!(rejection(&a), Some("time_backwards"));
    let alarms = engine.snapshot().alarms;
    assert_eq!(
        alarms
            .iter()
            .filter(|a| a.kind == AlarmKind::ClockJump)
            .count(),
        1
    );
}

#[test]
fn max_breath_gap_s_is_checked() {
    for bad in [1.0, 4.9, 3601.0, f64::NAN] {
        let e = ExperimentConfig {
            max_breath_gap_s: bad,
            ..ExperimentConfig::default()
        }
        .check()
        .unwrap_err();
        assert!(e.to_string().contains("max_breath_gap_s"), "{e}");
    }
    let c = ExperimentConfig::from_toml("max_breath_gap_s = 120.0").unwrap();
    assert_eq!(c.check().unwrap().max_breath_gap_s(), 120.0);
    assert_eq!(ExperimentConfig::default().max_breath_gap_s, 60.0);
}

/// The optimiser's settings of an engine on `config` once a session of
/// engine protocol `protocol` has started.
fn params_after_start(
    config: ExperimentConfig,
    protocol: u32,
) -> hilbo_core::optimizer::OptimizerParams {
    let mut engine = Engine::new(config.check().unwrap()).unwrap();
    engine.handle(&Event::Start {
        time_s: 0.0,
        protocol,
        map_beside: false,
    });
    engine.optimizer().config().params().clone()
}

/// A new session's GP has the bowl mean function; a journal of engine
/// protocol 3 or older starts with the constant mean it was run with, and
/// a config that names its mean function keeps it under every protocol.
#[test]
fn the_mean_function_follows_the_session_s_protocol() {
    use hilbo_core::basis::MeanFunction;
    let mean_after_start =
        |config: ExperimentConfig, protocol: u32| params_after_start(config, protocol).mean;
    assert_eq!(
        mean_after_start(ExperimentConfig::default(), PROTOCOL),
        MeanFunction::Bowl
    );
    assert_eq!(
        mean_after_start(ExperimentConfig::default(), 3),
        MeanFunction::Constant
    );
    assert_eq!(
        mean_after_start(ExperimentConfig::default(), 0),
        MeanFunction::Constant
    );
    let named = ExperimentConfig::from_toml("[model]\nmean = \"bowl\"\n").unwrap();
    assert_eq!(mean_after_start(named, 3), MeanFunction::Bowl);
    let constant = ExperimentConfig::from_toml("[model]\nmean = \"constant\"\n").unwrap();
    assert_eq!(mean_after_start(constant, PROTOCOL), MeanFunction::Constant);
}

/// A new session proposes with the lower confidence bound; a journal of
/// engine protocol 4 or older starts with the log-EI it was run with (and
/// its own mean function), and a config that names its acquisition keeps
/// it under every protocol.
#[test]
fn the_acquisition_follows_the_session_s_protocol() {
    use hilbo_core::acquisition::AcquisitionKind;
    use hilbo_core::basis::MeanFunction;
    let params_after_start = |config: ExperimentConfig, protocol: u32| {
        let p = params_after_start(config, protocol);
        (p.acquisition, p.mean)
    };
    let lcb = AcquisitionKind::LowerConfidenceBound {
        beta: crate::config::DEFAULT_LCB_BETA,
    };
    let log_ei = AcquisitionKind::default();
    assert_eq!(
        params_after_start(ExperimentConfig::default(), PROTOCOL),
        (lcb, MeanFunction::Bowl)
    );
    assert_eq!(
        params_after_start(ExperimentConfig::default(), 4),
        (log_ei, MeanFunction::Bowl)
    );
    assert_eq!(
        params_after_start(ExperimentConfig::default(), 3),
        (log_ei, MeanFunction::Constant)
    );
    let named = ExperimentConfig::from_toml(
        "[model]\nacquisition = { kind = \"lower_confidence_bound\", beta = 3.0 }\n",
    )
    .unwrap();
    assert_eq!(
        params_after_start(named.clone(), 4).0,
        AcquisitionKind::LowerConfidenceBound { beta: 3.0 }
    );
    assert_eq!(
        params_after_start(named, PROTOCOL).0,
        AcquisitionKind::LowerConfidenceBound { beta: 3.0 }
    );
    let thesis = ExperimentConfig::from_toml(
        "[model]\nacquisition = { kind = \"log_expected_improvement\", xi = 0.0 }\n",
    )
    .unwrap();
    assert_eq!(params_after_start(thesis, PROTOCOL).0, log_ei);
}

/// The session time at which exploration ended, from the phase changes.
fn exploration_end_s(actions: &[Action]) -> f64 {
    actions
        .iter()
        .find_map(|a| match a {
            Action::PhaseChanged {
                to: Phase::Break,
                time_s,
                ..
            } => Some(*time_s),
            _ => None,
        })
        .unwrap()
}

#[test]
fn a_walking_limit_ends_the_optimisation_early_and_never_cuts_exploration() {
    // Without a limit: the 3-minute budget.
    let (free, _, _) = drive(small(), false);
    let budget = free.summary().unwrap().optimisation_time_s;
    assert!((budget - 180.0).abs() < 5.0, "{budget}");
    // A limit of 2.5 minutes of walking leaves 2.5 min - exploration.
    let limited = ExperimentConfig {
        walking_limit_min: Some(2.5),
        ..small()
    };
    let (engine, _, actions) = drive(limited, false);
    let explored = exploration_end_s(&actions);
    assert!(explored > 60.0 && explored < 150.0, "{explored}");
    let s = engine.summary().unwrap();
    let expected = 150.0 - explored;
    assert!(
        (s.optimisation_time_s - expected).abs() < 5.0,
        "optimised {} s, expected {expected}",
        s.optimisation_time_s
    );
    assert!(s.optimisation_evaluations >= 1);
    // A limit shorter than the exploration: every exploration point is
    // measured in full, then no optimisation evaluation is told.
    let short = ExperimentConfig {
        walking_limit_min: Some(0.5),
        ..small()
    };
    let (engine, _, actions) = drive(short, false);
    assert_eq!(engine.phase(), Phase::Done);
    let finished = finished_evaluations(&actions);
    assert_eq!(
        finished
            .iter()
            .filter(|e| e.phase == Phase::Exploration && e.told)
            .count(),
        3
    );
    assert!(
        finished
            .iter()
            .filter(|e| e.phase == Phase::Optimisation)
            .all(|e| !e.told && e.reason == StopReason::Budget),
        "{finished:?}"
    );
    assert!(engine.summary().unwrap().best_setting.is_some());
}

#[test]
fn with_the_model_the_rule_decides_on_the_fused_estimate_and_replays() {
    use hilbo_core::stopping::{RuleKind, standardized_difference};
    use std::collections::BTreeMap;
    let mut config = small();
    config.budget_min = 6.0;
    config.stopping.rule = RuleKind::Offset;
    config.stopping.with_model = true;
    // Per optimisation evaluation: the model's prediction at its setting
    // and the incumbent, as the engine held them during it.
    let mut seen: BTreeMap<usize, (Option<Estimate>, Option<Estimate>)> = BTreeMap::new();
    let (_, events, actions) = drive_commanded(config.clone(), false, false, |e| {
        let snap = e.snapshot();
        match snap.current.as_ref() {
            Some(c) if c.phase == Phase::Optimisation => {
                let pair = (e.model_at_setting(), snap.incumbent.map(|i| i.estimate));
                assert!(
                    pair.0.is_some(),
                    "an optimisation evaluation has the prediction"
                );
                let old = seen.insert(c.index, pair);
                assert!(
                    old.is_none() || old == Some(pair),
                    "constant during the evaluation"
                );
            }
            _ => assert!(e.model_at_setting().is_none()),
        }
        None
    });
    let mut checked = 0;
    for d in decisions(&actions) {
        let Some((Some(model), Some(inc))) = seen.get(&d.evaluation) else {
            continue;
        };
        let z = standardized_difference(&d.estimate.fused(model), inc);
        assert!((d.statistic - z).abs() < 1e-9, "{} vs {z}", d.statistic);
        checked += 1;
    }
    assert!(checked > 20, "{checked} decisions checked");
    // The same rule without the model decides otherwise on some breath.
    let mut plain = config.clone();
    plain.stopping.with_model = false;
    let (_, _, without) = drive(plain, false);
    assert_ne!(decided(&actions), decided(&without));
    // A replay of the events decides exactly as the session did.
    let mut fresh = Engine::new(config.check().unwrap()).unwrap();
    let mut again = Vec::new();
    for ev in &events {
        again.extend(fresh.handle(ev));
    }
    assert_eq!(
        serde_json::to_string(&actions).unwrap(),
        serde_json::to_string(&again).unwrap()
    );
}
