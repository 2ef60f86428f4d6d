//! The one session loop: proposals in session time, the virtual subject's
//! determinism through the shared loop, and a file replay on the same loop.

use std::collections::HashMap;

use hilbo_core::optimizer::{Optimizer, OptimizerState, Proposal};

use super::*;
use crate::config::ExplorationSpec;
use crate::journal::Journal;

/// The MAP proposal of the state, counted (a cheap stand-in for MCMC).
struct MapAsBackground(usize);

impl BackgroundProposer for MapAsBackground {
    fn propose(&mut self, state: &OptimizerState) -> Option<Proposal> {
        self.0 += 1;
        Optimizer::from_state(state.clone()).ok()?.ask().ok()
    }
}

/// The modelled MCMC compute time (s of session time).
const COMPUTE_S: f64 = 30.0;

fn config() -> ExperimentConfig {
    ExperimentConfig {
        exploration: Some(ExplorationSpec::Count(3)),
        max_breaths: 12,
        min_breaths: 3,
        max_seconds: 60.0,
        break_min: 0.5,
        budget_min: 6.0,
        mcmc: true,
        mcmc_compute_s: COMPUTE_S,
        ..ExperimentConfig::default()
    }
}

/// Every event with the session time reached when it was handled, and
/// every action.
#[derive(Default)]
struct Trace {
    now: f64,
    /// (event kind, session time before it, its own time).
    events: Vec<(String, f64, Option<f64>)>,
    /// Background job -> session time it was requested at.
    requested: HashMap<u64, f64>,
    /// Background job -> index in `events` of its answer.
    answered: HashMap<u64, usize>,
    decisions: Vec<(u64, bool, u64)>,
}

impl SessionHooks for Trace {
    fn observe(&mut self, _: &Engine, event: &Event, actions: &[Action], live: bool) {
        assert!(live);
        let before = self.now;
        if let Some(t) = event.time_s().filter(|t| t.is_finite()) {
            self.now = self.now.max(t);
        }
        if let Event::BackgroundProposal { job, .. } = event {
            self.answered.insert(*job, self.events.len());
        }
        self.events
            .push((event.kind().to_string(), before, event.time_s()));
        for a in actions {
            match a {
                Action::StartBackgroundProposal { job, .. } => {
                    self.requested.insert(*job, self.now);
                }
                Action::Decision(d) => {
                    self.decisions
                        .push((d.evaluation as u64, d.stop, d.statistic.to_bits()))
                }
                _ => {}
            }
        }
    }
}

fn run(dir: &Path, name: &str) -> (Trace, Summary, usize) {
    let options = RunOptions {
        journal: Some(dir.join(name)),
        ..crate::testing::options()
    };
    let mut proposer = MapAsBackground(0);
    let mut trace = Trace::default();
    let summary = run_virtual(config(), &options, Some(&mut proposer), &mut trace).unwrap();
    (trace, summary, proposer.0)
}

#[test]
fn a_background_proposal_arrives_in_session_time_and_the_run_is_a_function_of_its_seed() {
    let dir = tempfile::tempdir().unwrap();
    let (a, summary_a, computed_a) = run(dir.path(), "a.sqlite");
    let (b, summary_b, computed_b) = run(dir.path(), "b.sqlite");
    assert!(!a.requested.is_empty(), "optimisation evaluations ran");
    assert!(!a.answered.is_empty(), "some proposal was delivered");
    for (job, &k) in &a.answered {
        let due = a.requested[job] + COMPUTE_S;
        let (_, before, _) = &a.events[k];
        // Delivered before the first event at or after its due time, and
        // not earlier: the event before it was earlier than the due time.
        assert!(
            *before < due,
            "job {job}: delivered late ({before} >= {due})"
        );
        let next = a.events[k + 1..]
            .iter()
            .find_map(|(_, _, t)| *t)
            .expect("an event after the proposal");
        assert!(next >= due, "job {job}: delivered early ({next} < {due})");
    }
    // A request whose evaluation stopped before its due time was never
    // computed (cancelled), so fewer proposals than requests are computed.
    assert_eq!(computed_a, a.answered.len());
    assert!(
        computed_a < a.requested.len(),
        "some stop came before its proposal"
    );
    // The same seed: the same events, decisions and summary, bit for bit.
    assert_eq!(a.events, b.events);
    assert_eq!(a.decisions, b.decisions);
    assert_eq!(computed_a, computed_b);
    assert_eq!(summary_a, summary_b);
}

#[test]
fn a_recorded_session_replayed_from_its_file_on_the_same_loop_makes_the_same_decisions() {
    // The virtual subject's breaths, written as a file and replayed on the
    // cart's clock through the same loop: the replay is exact (twice the
    // same events and decisions) and the end of the file stops it.
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("v.sqlite");
    let options = RunOptions {
        journal: Some(j.clone()),
        ..crate::testing::options()
    };
    let mut cfg = config();
    cfg.mcmc = false;
    run_virtual(cfg.clone(), &options, None, &mut NoHooks).unwrap();
    let journal = Journal::open_read_only(&j).unwrap();
    let mut csv = String::from("time_s,vo2_ml_min,vco2_ml_min\n");
    let mut n = 0;
    for e in journal.events::<Event>().unwrap() {
        if let Event::Breath {
            time_s,
            vo2_ml_min,
            vco2_ml_min,
        } = e.event
        {
            csv.push_str(&format!("{time_s},{vo2_ml_min},{vco2_ml_min}\n"));
            n += 1;
        }
        if n == 100 {
            break;
        }
    }
    let file = dir.path().join("breaths.csv");
    std::fs::write(&file, csv).unwrap();
    let spec = SourceSpec::parse(&format!("file:{}", file.display())).unwrap();
    let replay = |name: &str| {
        let options = RunOptions {
            journal: Some(dir.path().join(name)),
            ..crate::testing::options()
        };
        let mut trace = Trace::default();
        run_external(cfg.clone(), &options, &spec, None, &mut trace).unwrap();
        trace
    };
    let x = replay("x.sqlite");
    let y = replay("y.sqlite");
    assert_eq!(x.events, y.events);
    assert_eq!(x.decisions, y.decisions);
    assert!(!x.decisions.is_empty());
    let breaths = x.events.iter().filter(|e| e.0 == "breath").count();
    assert_eq!(breaths, 100, "every line of the file, then the end");
    assert!(
        x.events.iter().any(|e| e.0 == "command"),
        "the end of the file stops the session"
    );
}

#[test]
fn a_virtual_session_without_a_subject_is_refused_and_writes_no_journal() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("j.sqlite");
    let options = RunOptions {
        journal: Some(path.clone()),
        ..RunOptions::default()
    };
    let err = run_virtual(config(), &options, None, &mut NoHooks).unwrap_err();
    assert!(
        matches!(&err, RunError::Subject(m) if m.contains("no virtual subject")),
        "{err}"
    );
    assert!(!path.exists(), "a refused session leaves no journal");
}
