//! Every setting the session proposes is one the device accepts.
//!
//! Property tests over random experiment configs (parameter bounds with
//! overlapping timing ranges, force caps below, inside and above the force
//! bounds) and random histories:
//!
//! - the config either checks, or its error names the fields whose bounds
//!   and limits leave no setting (and then no setting exists);
//! - every exploration point, and every proposal of the optimiser on a random
//!   history after [`CheckedExperiment::feasible`], passes the safety guard;
//! - an engine driven through a whole session by synthetic breaths sends
//!   only commands the guard accepts, raises no `setting_refused` alarm,
//!   and records every evaluation at the setting the device was sent.

use hilbo_core::optimizer::{Optimizer, OptimizerParams};
use hilbo_core::space::Parameter;
use hilbo_lab::config::{CheckedExperiment, ExperimentConfig, ExplorationSpec};
use hilbo_lab::device::profile::PARAMETER_NAMES;
use hilbo_lab::device::{DeviceCommand, GuardError, SafetyGuard};
use hilbo_lab::engine::{Action, AlarmKind, Engine, Event, Phase};
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Random bounds `(lower, upper)` of the six parameters (inside the
/// physical ranges) and a force cap.
fn bounds_and_cap() -> impl Strategy<Value = ([(f64, f64); 6], f64)> {
    let range = |lo: f64, hi: f64, min_width: f64| {
        (lo..hi - min_width, 0.0..1.0f64).prop_map(move |(a, t)| {
            let b = a + min_width + t * (hi - a - min_width);
            (a, b)
        })
    };
    (
        range(0.0, 400.0, 1.0),
        range(0.0, 100.0, 0.5),
        range(0.0, 100.0, 0.5),
        range(0.0, 100.0, 0.5),
        range(0.0, 1.0, 0.01),
        range(0.0, 1.0, 0.01),
        0.0..1.3f64,
    )
        .prop_map(|(f, on, pk, off, c1, c2, cap)| {
            let max = f.0 + cap * (f.1 - f.0) - 0.1 * (f.1 - f.0);
            ([f, on, pk, off, c1, c2], max)
        })
}

fn config(bounds: [(f64, f64); 6], max: f64, seed: u64, exploration: usize) -> ExperimentConfig {
    ExperimentConfig {
        seed,
        parameter: Some(
            PARAMETER_NAMES
                .iter()
                .zip(bounds)
                .map(|(n, (lo, hi))| Parameter::new(*n, lo, hi).unwrap())
                .collect(),
        ),
        max_peak_force_n: max,
        exploration: Some(ExplorationSpec::Count(exploration)),
        max_breaths: 4,
        min_breaths: 2,
        max_seconds: 20.0,
        budget_min: 1.0,
        break_min: 0.0,
        ..ExperimentConfig::default()
    }
}

/// Whether any setting satisfies the bounds, the cap and the timing order
/// with gap `g`, decided independently of the guard's code: the smallest
/// admissible onset, then peak, then offset.
fn feasible_exists(b: &[(f64, f64); 6], max: f64, g: f64) -> bool {
    let force = max > b[0].0;
    let onset = b[1].0;
    let peak = b[2].0.max(onset + g);
    let offset = b[3].0.max(peak + g);
    force && peak <= b[2].1 && offset <= b[3].1
}

fn accepted(guard: &SafetyGuard, x: &[f64]) -> Result<(), String> {
    let c = DeviceCommand::assist(x.try_into().map_err(|_| format!("{} values", x.len()))?);
    guard.check(&c).map(|_| ()).map_err(|e| e.to_string())
}

/// Check the config; `None` when it is refused (after asserting the refusal
/// is right and names the fields).
fn checked_or_refused(
    bounds: [(f64, f64); 6],
    max: f64,
    c: ExperimentConfig,
) -> Option<CheckedExperiment> {
    let exists = feasible_exists(&bounds, max, hilbo_lab::device::guard::MIN_TIMING_GAP);
    match c.check() {
        Ok(c) => {
            assert!(
                exists,
                "a config with no feasible setting was accepted: {bounds:?}, max {max}"
            );
            Some(c)
        }
        Err(e) => {
            let msg = e.to_string();
            assert!(!exists, "refused though feasible settings exist: {msg}");
            if max <= bounds[0].0 {
                assert!(
                    msg.contains("max_peak_force_n") && msg.contains("peak_force"),
                    "{msg}"
                );
            } else {
                assert!(
                    msg.contains("onset_timing")
                        && msg.contains("peak_timing")
                        && msg.contains("offset_timing")
                        && !msg.contains("max_peak_force_n"),
                    "{msg}"
                );
            }
            None
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Random configs and random histories: the exploration design and the
    /// optimiser's (projected) proposals all pass the guard.
    #[test]
    fn every_proposal_of_a_random_history_is_accepted(
        (bounds, max) in bounds_and_cap(),
        seed in 0u64..1000,
        n_explore in 1usize..12,
        n_history in 1usize..7,
    ) {
        let Some(checked) = checked_or_refused(bounds, max, config(bounds, max, seed, n_explore)) else {
            return Ok(());
        };
        let guard = checked.guard();
        prop_assert_eq!(checked.exploration().len(), n_explore);
        for x in checked.exploration() {
            prop_assert!(accepted(guard, x).is_ok(), "exploration {:?}: {:?}", x, accepted(guard, x));
            prop_assert!(checked.space().check(x).is_ok());
        }
        // The search box is the configured one with the force capped.
        let s = checked.search_space().parameters();
        prop_assert_eq!(s[0].upper(), bounds[0].1.min(max));
        prop_assert_eq!(s[0].lower(), bounds[0].0);
        // A random history of the search box (projected, as the session
        // would have measured it), then a proposal.
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut opt = Optimizer::new(
            checked.search_space().clone(),
            OptimizerParams { seed, candidates: 256, restarts: 3, ..OptimizerParams::default() }
                .check()
                .unwrap(),
        );
        for _ in 0..n_history {
            let u: Vec<f64> = (0..6).map(|_| rng.random::<f64>()).collect();
            let x = checked.search_space().from_unit(&u).unwrap();
            let x = checked.feasible(&x).expect("a projection");
            prop_assert!(accepted(guard, &x).is_ok());
            opt.tell(&x, 400.0 + 100.0 * rng.random::<f64>(), 25.0).unwrap();
        }
        let p = opt.ask().unwrap();
        let x = checked.feasible(&p.x).expect("a projection");
        prop_assert!(accepted(guard, &x).is_ok(), "proposal {:?} -> {:?}: {:?}", p.x, x, accepted(guard, &x));
        // The projection is the identity on accepted settings.
        prop_assert_eq!(checked.feasible(&x), Some(x.clone()));
    }

    /// Whole sessions on random configs: the device receives every setting
    /// the engine records, and the guard refuses none.
    #[test]
    fn a_session_records_only_settings_the_device_received(
        (bounds, max) in bounds_and_cap(),
        seed in 0u64..1000,
    ) {
        let Some(checked) = checked_or_refused(bounds, max, config(bounds, max, seed, 3)) else {
            return Ok(());
        };
        let guard = checked.guard().clone();
        let mut engine = Engine::new(checked).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xb0);
        let mut actions = engine.handle(&Event::Start { time_s: 0.0, protocol: hilbo_lab::engine::PROTOCOL, map_beside: false });
        let mut all = actions.clone();
        let mut force = 0.0;
        let mut t = 0.0;
        while engine.phase() != Phase::Done && t < 3600.0 {
            for a in &actions {
                if let Action::SetDevice { command } = a {
                    let s = guard.check(command);
                    prop_assert!(s.is_ok(), "{:?} refused: {:?}", command, s);
                    force = s.unwrap().values()[0];
                }
            }
            t += 2.5;
            let vo2 = 1100.0 - 0.4 * force + 30.0 * rng.random::<f64>();
            actions = engine.handle(&Event::Breath { time_s: t, vo2_ml_min: vo2, vco2_ml_min: 0.85 * vo2 });
            actions.extend(engine.handle(&Event::Tick { time_s: t }));
            all.extend(actions.iter().cloned());
        }
        prop_assert_eq!(engine.phase(), Phase::Done);
        // Each evaluation's setting is the Assist command sent right before
        // its start; none was refused.
        let mut last_assist: Option<Vec<f64>> = None;
        let mut optimisation = 0;
        for a in &all {
            match a {
                Action::SetDevice { command: DeviceCommand::Assist(p) } => {
                    last_assist = Some(p.to_array().to_vec());
                }
                Action::SetDevice { .. } => last_assist = None,
                Action::EvaluationStarted { setting, phase, .. } => {
                    prop_assert_eq!(setting, &last_assist, "evaluation started at a setting not sent");
                    if *phase == Phase::Optimisation {
                        optimisation += 1;
                    }
                }
                Action::Alarm(r) => prop_assert!(r.kind != AlarmKind::SettingRefused, "{}", r.message),
                Action::EvaluationFinished(r) if !r.setting.is_empty() => {
                    prop_assert!(accepted(&guard, &r.setting).is_ok());
                }
                _ => {}
            }
        }
        prop_assert!(optimisation >= 1);
    }
}

#[test]
fn an_override_above_the_cap_is_refused_with_an_alarm() {
    let c = ExperimentConfig {
        max_peak_force_n: 150.0,
        ..ExperimentConfig::default()
    }
    .check()
    .unwrap();
    let mut engine = Engine::new(c).unwrap();
    let _ = engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: hilbo_lab::engine::PROTOCOL,
        map_beside: false,
    });
    let out = engine.handle(&Event::Command {
        time_s: 1.0,
        command: hilbo_lab::engine::OperatorCommand::Override {
            setting: vec![200.0, 5.0, 25.0, 45.0, 0.5, 0.5],
        },
    });
    assert!(
        out.iter()
            .any(|a| matches!(a, Action::Alarm(r) if r.kind == AlarmKind::OverrideRefused && r.message.contains("150"))),
        "{out:?}"
    );
    assert!(
        !out.iter().any(|a| matches!(a, Action::ProposalMade { .. })),
        "{out:?}"
    );
}

#[test]
fn empty_feasible_sets_name_both_fields() {
    let e = SafetyGuard::new(hilbo_lab::device::default_space(), 80.0).unwrap_err();
    assert!(matches!(e, GuardError::NoForceRange { .. }), "{e}");
    let c = ExperimentConfig {
        max_peak_force_n: 80.0,
        ..ExperimentConfig::default()
    };
    let msg = c.check().unwrap_err().to_string();
    assert!(
        msg.contains("max_peak_force_n") && msg.contains("peak_force") && msg.contains("80"),
        "{msg}"
    );
}
