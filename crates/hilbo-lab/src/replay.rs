//! Re-running a session's stopping decisions on its recorded breaths
//! (`hilbo replay`): the session's own rule, which must reproduce the
//! journal exactly, or another rule (a what-if).
//!
//! # The session's own rule
//!
//! The journaled events are replayed into a fresh [`Engine`] built from the
//! journaled config. The engine is deterministic (no clock, seeded
//! randomness), so its decisions must equal the journaled ones bit for bit:
//! [`ReplayReport::reproduced`] says whether they do, and
//! [`ReplayReport::mismatches`] counts the decisions that differ.
//!
//! # Another rule
//!
//! For every optimisation evaluation, its accepted breaths `(t_k, P_k)`
//! (time since the parameter change and power, as journaled in the
//! decisions) are fed again to the estimator, the metabolic UKF of eq
//! 2.1-2.5 with the session's configuration *as tuned after exploration*
//! (`tune = true`), started from the previous evaluation's final estimate as
//! in the session. After each breath the other [`StoppingRule`] decides
//! against the incumbent `N(mu*, sigma*^2)` the session had when the
//! evaluation started (3.4-3.9); `max_seconds` applies as in the session.
//! The estimator and, with `adaptive`, the per-step thresholds of
//! Algorithm 2 are rebuilt by replaying the exploration phase into an
//! engine configured with the other rule, so they are exactly what a
//! session with that rule would have used.
//!
//! The previous evaluation's estimate is the what-if one, so an earlier stop
//! also changes the next evaluation's start value. Where the other rule
//! stops before the session did, the report gives the breath and session
//! time and the time saved. Where it would go on past the recorded breaths,
//! the outcome is *censored*: the breaths it would have needed were never
//! measured, and the extra time is bounded by the maximum window
//! (`max_breaths` at the evaluation's mean breath interval, at most
//! `max_seconds`).
//!
//! **A what-if cannot know what the optimiser would have proposed
//! differently**: different stops tell the GP different estimates and
//! change the later proposals, their breaths and the incumbents. The
//! settings and breaths stay those of the session; only the stopping times
//! change. The time saved is therefore the time the same evaluations would
//! have taken, not a different session.
//!
//! With no other rule given, the what-if columns are the session's own rule
//! through the same path, so they equal the journaled stops (a check of the
//! path itself).
//!
//! A CMA-ES session (`[optimiser] kind = "cmaes"`) measures fixed windows
//! with the least-squares estimate: its replay checks the reproduction
//! only (no evaluation rows), and a what-if with another rule is refused.
//!
//! # References
//! - C. Liu (2018), thesis, eq 2.1-2.5 (estimator), 3.4-3.9 (rules),
//!   Algorithm 2 (adaptive thresholds), Chapter 4 (the session).

use std::ops::ControlFlow;

use serde::{Deserialize, Serialize};

use hilbo_core::Estimate;
use hilbo_core::estimate::{Estimator, MetabolicUkf};
use hilbo_core::stopping::{
    CheckedRuleConfig, EvaluationProtocol, GittinsCache, RuleKind, StopReason, StoppingError,
    Window,
};

use crate::config::{ConfigError, ExperimentConfig, OptimiserKind, StoppingSpec};
use crate::engine::{Action, DecisionRecord, Engine, EngineError, Event, Phase};
use crate::journal::{Journal, JournalError};
use crate::journal_replay::{self, JournalReplayError, ReplayObserver, replay_events};

/// Why a journal could not be replayed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReplayError {
    /// The journal could not be read.
    #[error("journal: {0}")]
    Journal(#[from] JournalError),
    /// The journaled config, or the what-if rule applied to it, is invalid.
    #[error("config: {0}")]
    Config(#[from] ConfigError),
    /// The engine could not be built.
    #[error("engine: {0}")]
    Engine(#[from] EngineError),
    /// The what-if rule could not be built.
    #[error("stopping rule: {0}")]
    Rule(#[from] StoppingError),
}

impl From<JournalReplayError> for ReplayError {
    fn from(e: JournalReplayError) -> Self {
        match e {
            JournalReplayError::Journal(e) => ReplayError::Journal(e),
            JournalReplayError::Config(e) => ReplayError::Config(e),
            JournalReplayError::Engine(e) => ReplayError::Engine(e),
        }
    }
}

/// The other rule of a what-if. Unset fields keep the session's
/// (`threshold` then takes a session's default:
/// [`hilbo_core::stopping::SESSION_SUCCESS_THRESHOLD`] for Gittins,
/// [`hilbo_core::stopping::SESSION_OFFSET`] for the offset).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WhatIf {
    /// The rule.
    pub rule: RuleKind,
    /// Gittins `T` in `[0, 1)` or offset `K`.
    pub threshold: Option<f64>,
    /// Per-step thresholds from the exploration traces (Algorithm 2).
    pub adaptive: bool,
    /// Window `W` of the adaptive thresholds (default: the session's).
    pub adaptive_window: Option<usize>,
}

/// Where an evaluation stopped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StopPoint {
    /// Breaths used (the breath index of the stop, 1-based, within the
    /// evaluation's last restart).
    pub breaths: usize,
    /// Session time of the stop (s).
    pub time_s: f64,
    /// Why: the rule's (`threshold`, `max_breaths`), `max_seconds`, or the
    /// session's `budget`, `skipped`, `stopped`.
    pub reason: StopReason,
    /// The estimate at the stop.
    pub estimate: Option<Estimate>,
    /// The rule's statistic at the stop.
    pub statistic: Option<f64>,
}

/// How the other rule compares on one evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Stops at the same breath (or, for an evaluation the budget or the
    /// operator ended, not earlier).
    Same,
    /// Stops earlier.
    Earlier,
    /// Would go on past the recorded breaths (the session stopped first).
    Censored,
}

/// One optimisation evaluation, replayed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationReplay {
    /// Index.
    pub index: usize,
    /// The setting (the session's).
    pub setting: Vec<f64>,
    /// Start (s).
    pub start_s: f64,
    /// The incumbent the session compared with.
    pub incumbent: Option<Estimate>,
    /// Where the session stopped.
    pub session: StopPoint,
    /// Where the other rule stops within the recorded breaths (`None`:
    /// censored).
    pub what_if: Option<StopPoint>,
    /// Same, earlier or censored.
    pub outcome: Outcome,
    /// Session time saved (s; `end - what-if stop`), 0 when the same;
    /// `None` when censored.
    pub saved_s: Option<f64>,
    /// For a censored evaluation: the most time the other rule could have
    /// added (s).
    pub extra_at_most_s: Option<f64>,
}

/// Totals over the optimisation evaluations.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayTotals {
    /// Optimisation evaluations replayed.
    pub evaluations: usize,
    /// Stopped at the same breath.
    pub same: usize,
    /// Stopped earlier.
    pub earlier: usize,
    /// Censored (would have gone on).
    pub censored: usize,
    /// Session time of the replayed evaluations (s).
    pub session_time_s: f64,
    /// Time saved on the evaluations that stopped earlier (s).
    pub saved_s: f64,
    /// The most time the censored evaluations could have added (s).
    pub extra_at_most_s: f64,
    /// Breaths the session used.
    pub session_breaths: usize,
    /// Breaths the other rule used (censored: the recorded ones, a lower
    /// bound).
    pub what_if_breaths: usize,
}

/// The result of a replay.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplayReport {
    /// The session's rule (as configured).
    pub session_rule: String,
    /// The rule replayed (the session's when no what-if was given).
    pub what_if_rule: String,
    /// Whether a what-if rule was given.
    pub is_what_if: bool,
    /// Whether the replayed engine reproduced every journaled decision.
    pub reproduced: bool,
    /// Journaled decisions.
    pub decisions_journaled: usize,
    /// Decisions of the replayed engine.
    pub decisions_replayed: usize,
    /// Decisions that differ (journaled vs replayed, in order; a decision
    /// present on one side only counts).
    pub mismatches: usize,
    /// The first difference, in words.
    pub first_mismatch: Option<String>,
    /// Whether the session finished.
    pub finished: bool,
    /// Per optimisation evaluation.
    pub evaluations: Vec<EvaluationReplay>,
    /// Totals.
    pub totals: ReplayTotals,
    /// What a what-if can and cannot say.
    pub note: String,
}

/// The caveat printed with every what-if.
pub const WHAT_IF_NOTE: &str = "a what-if keeps the session's settings and breaths: it cannot know what the optimiser would have proposed after different stops; only the stopping times change";

/// One optimisation evaluation as the session measured it.
#[derive(Debug, Clone)]
struct Measured {
    index: usize,
    setting: Vec<f64>,
    start_s: f64,
    incumbent: Option<Estimate>,
    /// The model's prediction at the setting the session's rule decided
    /// with (`stopping.with_model`), if any.
    model: Option<Estimate>,
    /// Decisions, split at every restart of the estimate (after a hold).
    segments: Vec<Vec<DecisionRecord>>,
    end: Option<StopPoint>,
}

fn rule_name(c: &CheckedRuleConfig) -> String {
    serde_json::to_string(&c.to_config()).unwrap_or_else(|_| c.kind().name().to_string())
}

fn same_decision(a: &DecisionRecord, b: &DecisionRecord) -> bool {
    // Exact reproduction is the claim: compare the encoded records, which
    // round-trip every f64 exactly.
    serde_json::to_string(a).ok() == serde_json::to_string(b).ok()
}

/// The session as replayed through a fresh engine.
struct Session {
    decisions: Vec<DecisionRecord>,
    evaluations: Vec<Measured>,
    /// Final estimate of the last evaluation before optimisation.
    previous_at_optimisation: Option<Estimate>,
    rule: CheckedRuleConfig,
    estimator: MetabolicUkf,
    finished: bool,
}

/// Replay `events` into a fresh engine for `config` (the one journal
/// replay, [`crate::journal_replay`]), collecting the decisions, the
/// optimisation evaluations and the rule after exploration.
fn replay_session(
    config: ExperimentConfig,
    events: &[(u64, Event)],
) -> Result<Session, ReplayError> {
    let mut engine = Engine::new(config.check()?)?;
    let mut decisions = Vec::new();
    let mut evaluations: Vec<Measured> = Vec::new();
    let mut previous = None;
    let mut previous_at_optimisation = None;
    let mut rule = None;
    let mut observe = |engine: &Engine, _: &Event, actions: &[Action]| {
        for a in actions {
            match a {
                Action::EvaluationStarted {
                    index,
                    phase: Phase::Optimisation,
                    setting,
                    time_s,
                } => {
                    if evaluations.is_empty() {
                        previous_at_optimisation = previous;
                    }
                    evaluations.push(Measured {
                        index: *index,
                        setting: setting.clone().unwrap_or_default(),
                        start_s: *time_s,
                        incumbent: engine.snapshot().incumbent.map(|i| i.estimate),
                        model: engine.model_at_setting(),
                        segments: Vec::new(),
                        end: None,
                    });
                }
                Action::Decision(d) => {
                    decisions.push(d.clone());
                    if let Some(m) = evaluations.iter_mut().find(|m| m.index == d.evaluation) {
                        if d.step == 1 || m.segments.is_empty() {
                            m.segments.push(Vec::new());
                        }
                        if let Some(s) = m.segments.last_mut() {
                            s.push(d.clone());
                        }
                    }
                }
                Action::EvaluationFinished(e) => {
                    if e.estimate.is_some() {
                        previous = e.estimate;
                    }
                    if let Some(m) = evaluations.iter_mut().find(|m| m.index == e.index) {
                        let last = m.segments.last().and_then(|s| s.last());
                        m.end = Some(StopPoint {
                            breaths: e.breaths,
                            time_s: e.end_s,
                            reason: e.reason,
                            estimate: e.estimate,
                            statistic: last.map(|d| d.statistic),
                        });
                    }
                }
                _ => {}
            }
        }
        if rule.is_none() && matches!(engine.phase(), Phase::Break | Phase::Optimisation) {
            rule = Some((engine.rule_config().clone(), engine.estimator().clone()));
        }
    };
    replay_events(
        &mut engine,
        events.iter().map(|(s, e)| (*s, e)),
        &mut observe,
    );
    let (rule, estimator) = match rule {
        Some(r) => r,
        None => (engine.rule_config().clone(), engine.estimator().clone()),
    };
    Ok(Session {
        decisions,
        evaluations,
        previous_at_optimisation,
        rule,
        estimator,
        finished: engine.phase() == Phase::Done,
    })
}

/// Ends a replay once the exploration is over.
struct UntilExplored;

impl ReplayObserver for UntilExplored {
    fn after(&mut self, engine: &Engine, _: u64, _: &Event, _: &[Action]) -> ControlFlow<()> {
        if matches!(engine.phase(), Phase::Break | Phase::Optimisation) {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    }
}

/// The rule and the estimator a session with `what_if` would have used
/// after exploration: the exploration phase replayed into an engine
/// configured with the other rule.
fn what_if_rule(
    config: &ExperimentConfig,
    what_if: &WhatIf,
    events: &[(u64, Event)],
) -> Result<(CheckedRuleConfig, MetabolicUkf), ReplayError> {
    let mut c = config.clone();
    c.stopping = StoppingSpec {
        rule: what_if.rule,
        threshold: what_if.threshold,
        adaptive: what_if.adaptive,
        adaptive_window: what_if
            .adaptive_window
            .unwrap_or(config.stopping.adaptive_window),
        with_model: config.stopping.with_model,
    };
    let mut engine = Engine::new(c.check()?)?;
    engine.force_inline_proposals();
    replay_events(
        &mut engine,
        events.iter().map(|(s, e)| (*s, e)),
        &mut UntilExplored,
    );
    Ok((engine.rule_config().clone(), engine.estimator().clone()))
}

/// Run the rule over one evaluation's breaths; returns the stop (if within
/// the recorded breaths) and the final estimate.
fn run_rule(
    m: &Measured,
    protocol: &mut EvaluationProtocol,
    estimator: &MetabolicUkf,
    previous: Option<Estimate>,
    max_seconds: f64,
) -> Result<(Option<StopPoint>, Option<Estimate>), ReplayError> {
    let mut last = None;
    for seg in &m.segments {
        let mut ukf = estimator.clone();
        match previous {
            Some(p) => ukf.reset_from(p),
            None => ukf.reset(),
        }
        protocol.begin(Window::Rule { max_seconds });
        for d in seg {
            // As the engine: a breath the estimator cannot take is not a
            // step of the rule.
            let Ok(e) = ukf.update(d.elapsed_s, d.power) else {
                continue;
            };
            last = Some(e);
            let dec =
                protocol.breath_with_model(&e, m.incumbent.as_ref(), m.model.as_ref(), d.elapsed_s);
            let step = protocol.step();
            // As the engine: a rule error ends the evaluation.
            let (reason, statistic) = (dec.stop, Some(dec.statistic).filter(|s| s.is_finite()));
            if let Some(r) = reason {
                return Ok((
                    Some(StopPoint {
                        breaths: step,
                        time_s: d.time_s,
                        reason: r,
                        estimate: Some(e),
                        statistic,
                    }),
                    Some(e),
                ));
            }
        }
    }
    Ok((None, last))
}

/// Replay a journal: check that the engine reproduces it, and where
/// `what_if` (or, with `None`, the session's own rule) stops each
/// optimisation evaluation.
///
/// # Errors
/// [`ReplayError`] when the journal cannot be read, the config or the rule
/// is invalid.
pub fn replay_journal(
    journal: &Journal,
    what_if: Option<&WhatIf>,
) -> Result<ReplayReport, ReplayError> {
    let (config, events) = journal_replay::read(journal).map_err(ReplayError::from)?;
    let journaled: Vec<DecisionRecord> = journal
        .decisions::<DecisionRecord>()?
        .into_iter()
        .map(|r| r.payload)
        .collect();
    let session = replay_session(config.clone(), &events)?;
    let mut mismatches = journaled.len().abs_diff(session.decisions.len());
    let mut first_mismatch = None;
    for (k, (a, b)) in journaled.iter().zip(&session.decisions).enumerate() {
        if !same_decision(a, b) {
            mismatches += 1;
            first_mismatch.get_or_insert_with(|| {
                format!(
                    "decision {k} (evaluation {}, breath {}): journaled stop={} statistic={}, replayed stop={} statistic={}",
                    a.evaluation, a.step, a.stop, a.statistic, b.stop, b.statistic
                )
            });
        }
    }
    if first_mismatch.is_none() && mismatches > 0 {
        first_mismatch = Some(format!(
            "{} decisions journaled, {} replayed",
            journaled.len(),
            session.decisions.len()
        ));
    }
    let session_rule = {
        let c = config.clone().check()?;
        rule_name(c.rule())
    };
    // A CMA-ES session measures fixed windows with the least-squares fit:
    // its replay checks the reproduction only, and a what-if is refused.
    let cmaes = config.optimiser.kind == OptimiserKind::Cmaes;
    if cmaes && what_if.is_some() {
        return Err(ReplayError::Config(ConfigError::Field {
            field: "optimiser.kind".into(),
            value: "\"cmaes\"".into(),
            allowed: "\"gp\" for a what-if with another stopping rule (a CMA-ES session measures fixed windows)".into(),
        }));
    }
    let (rule_config, estimator) = match what_if {
        Some(w) => what_if_rule(&config, w, &events)?,
        None => (session.rule.clone(), session.estimator.clone()),
    };
    let cache = GittinsCache::new();
    let n_max = rule_config.max_measurements();
    let mut protocol = EvaluationProtocol::new(rule_config.clone(), &cache)?;
    let max_seconds = config.max_seconds;
    let mut previous = session.previous_at_optimisation;
    let mut out = Vec::new();
    let mut totals = ReplayTotals {
        evaluations: 0,
        same: 0,
        earlier: 0,
        censored: 0,
        session_time_s: 0.0,
        saved_s: 0.0,
        extra_at_most_s: 0.0,
        session_breaths: 0,
        what_if_breaths: 0,
    };
    let replayed = if cmaes {
        &[][..]
    } else {
        &session.evaluations[..]
    };
    for m in replayed {
        let Some(end) = m.end.clone() else {
            continue; // still running at the journal's end
        };
        let (stop, final_estimate) = run_rule(m, &mut protocol, &estimator, previous, max_seconds)?;
        if final_estimate.is_some() {
            previous = final_estimate;
        }
        let recorded: usize = m.segments.last().map_or(0, |s| s.len());
        // Ended by the budget, the operator or the session's end: a rule
        // that does not stop earlier runs until the same moment.
        let external = end.reason.is_external();
        let (outcome, saved_s, extra) = match &stop {
            Some(s) if s.breaths == end.breaths && s.time_s.to_bits() == end.time_s.to_bits() => {
                (Outcome::Same, Some(0.0), None)
            }
            Some(s) => (Outcome::Earlier, Some(end.time_s - s.time_s), None),
            None if external => (Outcome::Same, Some(0.0), None),
            None => {
                let seg = m.segments.last();
                let elapsed = seg.and_then(|s| s.last()).map_or(0.0, |d| d.elapsed_s);
                let interval = if recorded > 0 {
                    elapsed / recorded as f64
                } else {
                    0.0
                };
                let by_breaths = n_max.saturating_sub(recorded) as f64 * interval;
                let by_seconds = (max_seconds - elapsed).max(0.0);
                (Outcome::Censored, None, Some(by_breaths.min(by_seconds)))
            }
        };
        totals.evaluations += 1;
        totals.session_time_s += end.time_s - m.start_s;
        totals.session_breaths += end.breaths;
        match outcome {
            Outcome::Same => totals.same += 1,
            Outcome::Earlier => totals.earlier += 1,
            Outcome::Censored => totals.censored += 1,
        }
        totals.saved_s += saved_s.unwrap_or(0.0);
        totals.extra_at_most_s += extra.unwrap_or(0.0);
        totals.what_if_breaths += stop.as_ref().map_or(recorded, |s| s.breaths);
        out.push(EvaluationReplay {
            index: m.index,
            setting: m.setting.clone(),
            start_s: m.start_s,
            incumbent: m.incumbent,
            session: end,
            what_if: stop,
            outcome,
            saved_s,
            extra_at_most_s: extra,
        });
    }
    Ok(ReplayReport {
        session_rule,
        what_if_rule: rule_name(&rule_config),
        is_what_if: what_if.is_some(),
        reproduced: mismatches == 0,
        decisions_journaled: journaled.len(),
        decisions_replayed: session.decisions.len(),
        mismatches,
        first_mismatch,
        finished: session.finished,
        evaluations: out,
        totals,
        note: WHAT_IF_NOTE.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::OperatorCommand;
    use crate::runner::{RunOptions, SessionHooks, run_virtual};

    /// Pauses and resumes the session at given event counts.
    struct Operator {
        events: usize,
        script: Vec<(usize, OperatorCommand)>,
    }

    impl SessionHooks for Operator {
        fn observe(&mut self, _: &Engine, _: &Event, _: &[Action], _: bool) {
            self.events += 1;
        }
        fn poll_command(&mut self) -> Option<OperatorCommand> {
            let k = self.script.iter().position(|(at, _)| *at <= self.events)?;
            Some(self.script.remove(k).1)
        }
    }

    fn journal_with_pauses(dir: &std::path::Path) -> Journal {
        let config = ExperimentConfig {
            exploration: Some(crate::config::ExplorationSpec::Count(3)),
            max_breaths: 12,
            min_breaths: 3,
            max_seconds: 60.0,
            break_min: 0.5,
            budget_min: 5.0,
            stopping: crate::config::StoppingSpec {
                rule: RuleKind::Gittins,
                ..Default::default()
            },
            ..ExperimentConfig::default()
        };
        let path = dir.join("p.sqlite");
        let options = RunOptions {
            journal: Some(path.clone()),
            ..crate::testing::options()
        };
        let mut op = Operator {
            events: 0,
            script: vec![
                (110, OperatorCommand::Pause),
                (118, OperatorCommand::Resume),
                (160, OperatorCommand::Pause),
                (175, OperatorCommand::Resume),
            ],
        };
        run_virtual(config, &options, None, &mut op).unwrap();
        Journal::open_read_only(&path).unwrap()
    }

    #[test]
    fn restarted_evaluations_replay_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let j = journal_with_pauses(dir.path());
        let r = replay_journal(&j, None).unwrap();
        assert!(r.reproduced, "{:?}", r.first_mismatch);
        assert!(r.decisions_journaled > 50);
        // Some evaluation was restarted after a pause: its decisions have
        // two segments, and the rule path still gives the session's stop.
        let decisions: Vec<DecisionRecord> = j
            .decisions::<DecisionRecord>()
            .unwrap()
            .into_iter()
            .map(|d| d.payload)
            .collect();
        let restarted = decisions
            .windows(2)
            .any(|w| w[0].evaluation == w[1].evaluation && w[1].step == 1);
        assert!(restarted, "the pauses restarted an evaluation");
        for e in &r.evaluations {
            assert_eq!(e.outcome, Outcome::Same, "{e:?}");
        }
        // The explicit session rule is the same replay.
        let w = WhatIf {
            rule: RuleKind::Gittins,
            threshold: Some(0.35),
            adaptive: false,
            adaptive_window: None,
        };
        let r2 = replay_journal(&j, Some(&w)).unwrap();
        assert_eq!(r2.totals.same, r.totals.evaluations);
    }

    #[test]
    fn an_eager_rule_saves_what_it_says() {
        let dir = tempfile::tempdir().unwrap();
        let j = journal_with_pauses(dir.path());
        let w = WhatIf {
            rule: RuleKind::Offset,
            threshold: Some(0.0),
            adaptive: false,
            adaptive_window: None,
        };
        let r = replay_journal(&j, Some(&w)).unwrap();
        let mut saved = 0.0;
        for e in &r.evaluations {
            match (&e.what_if, e.outcome) {
                (Some(s), Outcome::Earlier) => {
                    assert!(s.time_s < e.session.time_s);
                    assert!(s.breaths >= 3, "not before min_breaths");
                    saved += e.session.time_s - s.time_s;
                }
                (Some(s), Outcome::Same) => assert_eq!(s.breaths, e.session.breaths),
                (None, Outcome::Censored) => assert!(e.extra_at_most_s.is_some()),
                (None, Outcome::Same) => assert!(e.session.reason == StopReason::Budget),
                other => panic!("inconsistent {other:?}"),
            }
        }
        assert!((r.totals.saved_s - saved).abs() < 1e-9);
        assert!(r.totals.earlier > 0);
        assert_eq!(r.note, WHAT_IF_NOTE);
    }
}
