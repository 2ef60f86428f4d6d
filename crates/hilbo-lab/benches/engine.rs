//! Engine speed, against the targets of the session runner:
//!
//! - one breath through the engine (breath filter, power, UKF estimate,
//!   stopping decision against the incumbent) <= 50 µs;
//! - the next setting available <= 100 ms after a stop (tell the estimate,
//!   MAP fit and ask) at n = 60 observations, d = 6.
//!
//! Setup is outside the timed part: each engine is brought to the wanted
//! state once, then cloned per iteration (`iter_batched`). The n = 60 engine
//! gets its 59 observations from a 59-point exploration design of two
//! breaths each (no GP fit during exploration), so the setup costs one MAP
//! fit, not a session.
//!
//! `cargo bench -p hilbo-lab --bench engine`

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};

use hilbo_core::estimate::BreathStream;
use hilbo_lab::config::{EstimatorSpec, ExperimentConfig, ExplorationSpec, StoppingSpec};
use hilbo_lab::engine::{Action, Engine, Event, Phase, Proposer};
use hilbo_sim::breaths::{VirtualBreaths, VirtualConfig};

fn breath_event(stream: &mut VirtualBreaths) -> Event {
    let b = stream.next_breath();
    Event::Breath {
        time_s: b.time_s,
        vo2_ml_min: b.vo2_ml_min,
        vco2_ml_min: b.vco2_ml_min,
    }
}

/// Drive `engine` with the virtual subject until `until` holds; returns the
/// next breath (not yet handled).
fn drive_until(
    engine: &mut Engine,
    stream: &mut VirtualBreaths,
    mut until: impl FnMut(&Engine) -> bool,
) -> Event {
    engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: hilbo_lab::engine::PROTOCOL,
        map_beside: false,
    });
    loop {
        let ev = breath_event(stream);
        if until(engine) {
            return ev;
        }
        let t = ev.time_s().unwrap_or(0.0);
        for a in engine.handle(&ev) {
            if let Action::SetDevice { command } = a {
                stream.set_setting(t, command.setting().as_deref());
            }
        }
        assert!(
            engine.phase() != Phase::Done,
            "the bench session ended early"
        );
    }
}

/// An engine mid-evaluation in the optimisation phase (Gittins, N = 45, no
/// stop possible before breath 45) and its next breath.
fn engine_mid_evaluation() -> (Engine, Event) {
    let config = ExperimentConfig {
        exploration: Some(ExplorationSpec::Count(4)),
        max_breaths: 45,
        min_breaths: 45,
        max_seconds: 1800.0,
        break_min: 0.0,
        budget_min: 600.0,
        ..ExperimentConfig::default()
    }
    .check()
    .expect("valid bench config");
    let mut stream = VirtualBreaths::new(VirtualConfig::new(3), config.space()).expect("subject");
    let mut engine = Engine::new(config).expect("engine");
    let next = drive_until(&mut engine, &mut stream, |e| {
        let s = e.snapshot();
        s.phase == Phase::Optimisation && s.current.is_some_and(|c| c.estimates.len() >= 10)
    });
    (engine, next)
}

/// The 59-point session of the n = 60 cases.
fn config_n60() -> hilbo_lab::config::CheckedExperiment {
    ExperimentConfig {
        exploration: Some(ExplorationSpec::Count(59)),
        max_breaths: 4,
        min_breaths: 4,
        stopping: StoppingSpec {
            adaptive_window: 2,
            ..StoppingSpec::default()
        },
        max_seconds: 1800.0,
        break_min: 0.0,
        budget_min: 600.0,
        estimator: EstimatorSpec {
            tune: false,
            ..EstimatorSpec::default()
        },
        ..ExperimentConfig::default()
    }
    .check()
    .expect("valid bench config")
}

/// An engine at the last breath of its 59th (last) exploration point, and
/// that breath: handling it tells the 59th observation and makes the first
/// proposal, a cold MAP fit.
fn engine_before_first_proposal_n59() -> (Engine, Event) {
    let config = config_n60();
    let mut stream = VirtualBreaths::new(VirtualConfig::new(5), config.space()).expect("subject");
    let mut engine = Engine::new(config).expect("engine");
    let next = drive_until(&mut engine, &mut stream, |e| {
        let s = e.snapshot();
        s.phase == Phase::Exploration
            && s.current
                .is_some_and(|c| c.index == 58 && c.estimates.len() == 3)
    });
    let actions = engine.clone().handle(&next);
    assert!(
        actions.iter().any(|a| matches!(
            a,
            Action::ProposalMade {
                source: Proposer::Map,
                ..
            }
        )),
        "the breath must end exploration with a MAP proposal"
    );
    (engine, next)
}

/// An engine with 59 observations, at the last breath of an optimisation
/// evaluation (the one that stops it), and that breath: handling it tells
/// the 60th observation and makes the next proposal, a warm MAP refit.
fn engine_before_stop_n60() -> (Engine, Event) {
    let config = config_n60();
    let mut stream = VirtualBreaths::new(VirtualConfig::new(5), config.space()).expect("subject");
    let mut engine = Engine::new(config).expect("engine");
    let next = drive_until(&mut engine, &mut stream, |e| {
        let s = e.snapshot();
        s.phase == Phase::Optimisation && s.current.is_some_and(|c| c.estimates.len() == 3)
    });
    // Check that the breath stops the evaluation and proposes with n = 60.
    let actions = engine.clone().handle(&next);
    assert!(
        actions
            .iter()
            .any(|a| matches!(a, Action::ProposalMade { .. })),
        "the breath must stop the evaluation and make a proposal"
    );
    let told = engine
        .snapshot()
        .evaluations
        .iter()
        .filter(|e| e.told)
        .count();
    assert_eq!(told, 59, "59 observations before the stop");
    (engine, next)
}

/// Time `engine.handle(breath)` on a fresh clone per iteration (the clone
/// and the drop outside the timed part).
fn bench_handle(c: &mut Criterion, name: &str, engine: &Engine, breath: &Event) {
    c.bench_function(name, |b| {
        b.iter_batched(
            || engine.clone(),
            |mut e| {
                let actions = e.handle(breath);
                (e, actions)
            },
            BatchSize::SmallInput,
        )
    });
}

fn bench(c: &mut Criterion) {
    let (engine, breath) = engine_mid_evaluation();
    bench_handle(
        c,
        "engine: one breath (filter, power, UKF, Gittins decision)",
        &engine,
        &breath,
    );
    let (engine, breath) = engine_before_first_proposal_n59();
    bench_handle(
        c,
        "engine: end of exploration and first setting (tell + cold MAP fit + ask), n = 59, d = 6",
        &engine,
        &breath,
    );
    let (engine, breath) = engine_before_stop_n60();
    bench_handle(
        c,
        "engine: stop and next setting (tell + warm MAP refit + ask), n = 60, d = 6",
        &engine,
        &breath,
    );
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20);
    targets = bench
}
criterion_main!(benches);
