//! What a session journal holds, as typed rows: the evaluations, the
//! proposals, every breath (accepted or rejected, with the reason), every
//! stopping decision, the alarms and the summary (`hilbo export`).
//!
//! [`SessionExport::from_journal`] reads the journal's derived tables
//! ([`crate::journal`]): the engine's [`EvaluationRecord`]s,
//! [`DecisionRecord`]s and proposals as the runner recorded them, joined
//! with the journaled breath events so that a breath the filter accepted but
//! no evaluation used (during the break, or while an evaluation was held) is
//! listed too. An evaluation's `mean` and `variance` are its final estimate
//! `N(mu_t, sigma_t^2)` (the value told to the optimiser, eq 1.11), its
//! `statistic` the stopping rule's last statistic (Gittins index, `z` of
//! eq 3.4-3.5, or the breath count).
//!
//! # Unfinished journals
//!
//! A journal whose session did not finish (the process was killed, or the
//! session is still running) has no summary row. Its events are then
//! replayed ([`crate::journal_replay`]) into a fresh [`Engine`] built from
//! the journaled config (the
//! engine is deterministic, so this is the state the session had at its last
//! event): [`SessionExport::partial_summary`] is the summary so far and
//! [`SessionExport::in_progress`] the evaluation being measured;
//! [`SessionExport::summary`] stays `None` and
//! [`SessionExport::finished`] `false`.
//!
//! # Proposals and evaluations
//!
//! A proposal row does not name the evaluation that used it (an override or
//! the end of the budget may leave it unused). It is matched to the first
//! later evaluation not yet matched with the same setting (bit for bit) and
//! proposer (or, in an unfinished session, the evaluation in progress);
//! `evaluation` is `None` when there is none.
//!
//! # CSV
//!
//! [`SessionExport::write_csv`] writes `evaluations.csv`, `proposals.csv`,
//! `breaths.csv` (every breath, a rejected one with its reason),
//! `malformed.csv` (every source line that was not a breath, with its line
//! number and reason), `device_commands.csv` (every command, `sent` meaning
//! the link took it, not that it arrived), `decisions.csv`, `summary.csv`
//! (`key,value` rows of the
//! summary flattened to dotted keys) and, with a validation phase,
//! `validation.csv`. Settings are one column per parameter, named after the
//! space's parameters; a missing number is an empty field.
//!
//! # References
//! - C. Liu (2018), thesis, Chapter 4 (the session), 4.2 and Table 4.2 (the
//!   validation conditions and reductions).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use hilbo_core::stopping::StopReason;

use crate::config::{ConfigError, ExperimentConfig};
use crate::engine::{
    Action, CurrentEvaluation, DecisionRecord, Engine, EngineError, EvaluationRecord, Event, Phase,
    Proposer, Summary,
};
use crate::journal::{BreathVerdict, Journal, JournalError, JournalInfo, WalState};
use crate::journal_replay::{Unobserved, replay_events};

/// Why a journal could not be exported.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ExportError {
    /// The journal could not be read.
    #[error("journal: {0}")]
    Journal(#[from] JournalError),
    /// The journaled config is not a valid experiment.
    #[error("the journaled config: {0}")]
    Config(#[from] ConfigError),
    /// The engine could not be rebuilt from the journaled config.
    #[error("rebuilding the engine: {0}")]
    Engine(#[from] EngineError),
    /// A CSV file could not be written.
    #[error("writing {path}: {source}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// The error.
        source: csv::Error,
    },
    /// The output folder could not be created.
    #[error("creating {path}: {source}")]
    Io {
        /// The folder.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
}

/// The journal's header and counts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExportHeader {
    /// The journal file.
    pub path: PathBuf,
    /// What the journal says about the session.
    pub info: JournalInfo,
    /// Events journaled.
    pub events: u64,
    /// Session time of the last event (s).
    pub last_time_s: Option<f64>,
    /// The parameter names (the setting columns).
    pub parameters: Vec<String>,
    /// Unit of the costs (`W` or `W/kg`).
    pub unit: String,
    /// What the write-ahead log held when the journal was read (after a
    /// crash the last events live there; `damage` lists signs that some
    /// were lost).
    pub wal: WalState,
}

/// A proposal of the next setting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExportProposal {
    /// The event whose handling produced it.
    pub event_seq: u64,
    /// Session time (s).
    pub time_s: f64,
    /// Who proposed it.
    pub source: Proposer,
    /// The setting.
    pub setting: Vec<f64>,
    /// Observations the optimiser had then minus those the proposal was
    /// computed on (0: all data).
    pub data_age: usize,
    /// The evaluation that measured it, if one did.
    pub evaluation: Option<usize>,
}

/// A breath as the session handled it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExportBreath {
    /// The event that carried it.
    pub event_seq: u64,
    /// Cart time (s); `None` if it was not a finite number.
    pub time_s: Option<f64>,
    /// VO2 (mL/min); `None` if not finite.
    pub vo2_ml_min: Option<f64>,
    /// VCO2 (mL/min); `None` if not finite.
    pub vco2_ml_min: Option<f64>,
    /// Whether the breath filter accepted it.
    pub accepted: bool,
    /// Whether an evaluation used it (false during the break or a hold).
    pub used: bool,
    /// The evaluation that used it.
    pub evaluation: Option<usize>,
    /// The power computed from it (W or W/kg), if used.
    pub power: Option<f64>,
    /// Why it was rejected (or `not_measured` for an accepted, unused
    /// breath).
    pub reason: Option<String>,
}

/// A stopping decision after an accepted breath.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExportDecision {
    /// The event whose handling produced it.
    pub event_seq: u64,
    /// The decision as the engine made it.
    #[serde(flatten)]
    pub record: DecisionRecord,
}

/// A line of the breath source that was not a breath.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExportMalformed {
    /// The event that journaled it.
    pub event_seq: u64,
    /// Session time of the event (s).
    pub time_s: f64,
    /// Its line number in the source (1-based; per connection for TCP),
    /// when the journal names it.
    pub line_number: Option<u64>,
    /// The line (an overlong line is cut and ends in `...`).
    pub line: String,
    /// Why it is not a breath.
    pub reason: String,
}

impl ExportMalformed {
    /// Split a journaled reason `line N: why` into its line number and why.
    fn split(reason: &str) -> (Option<u64>, String) {
        reason
            .strip_prefix("line ")
            .and_then(|r| r.split_once(": "))
            .and_then(|(n, why)| n.parse().ok().map(|n| (Some(n), why.to_string())))
            .unwrap_or_else(|| (None, reason.to_string()))
    }
}

/// A command sent to the device (or that failed).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExportDeviceCommand {
    /// The event whose handling sent it.
    pub event_seq: u64,
    /// Session time (s).
    pub time_s: f64,
    /// Whether the link took the command for sending. This is not a
    /// confirmation of arrival: UDP has none, so a command sent to a closed
    /// port counts as sent.
    pub sent: bool,
    /// The command (`"zero_assistance"` or `{"assist": ...}`).
    pub command: serde_json::Value,
    /// The link's error, when it failed.
    pub error: Option<String>,
}

/// An alarm.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExportAlarm {
    /// Session time (s).
    pub time_s: f64,
    /// Kind (`cart_silent`, `device_fault`, ...).
    pub kind: String,
    /// Message.
    pub message: String,
}

/// Everything `hilbo export` shows about a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionExport {
    /// The journal's header.
    pub journal: ExportHeader,
    /// Whether the session finished (a summary was journaled).
    pub finished: bool,
    /// The finished evaluations, in order: the engine's records, written
    /// with the final estimate as `mean` and `variance` (`index`, `phase`,
    /// `setting`, `proposer`, `start_s`, `end_s`, `breaths`, `mean`,
    /// `variance`, `statistic`, `reason`, `told`, and, when set,
    /// `invalid`, the reason it was marked invalid, and `remeasure_of`).
    /// An evaluation marked invalid after it finished appears once, in its
    /// final state ([`final_records`]).
    #[serde(with = "flat_evaluations")]
    pub evaluations: Vec<EvaluationRecord>,
    /// The proposals, in order.
    pub proposals: Vec<ExportProposal>,
    /// The final summary (`None` for an unfinished session).
    pub summary: Option<Summary>,
    /// For an unfinished session: the summary of the session so far.
    pub partial_summary: Option<Summary>,
    /// For an unfinished session: the evaluation being measured at its last
    /// event.
    pub in_progress: Option<CurrentEvaluation>,
    /// Every breath, accepted or rejected (with the reason).
    pub breaths: Vec<ExportBreath>,
    /// Every line of the source that was not a breath, with its line number
    /// and reason.
    pub malformed: Vec<ExportMalformed>,
    /// Every command sent (or failed) to the device.
    pub device_commands: Vec<ExportDeviceCommand>,
    /// Every stopping decision.
    pub decisions: Vec<ExportDecision>,
    /// The alarms.
    pub alarms: Vec<ExportAlarm>,
    /// The journaled experiment config.
    pub config: ExperimentConfig,
}

mod flat_evaluations;

/// The final state of every evaluation from the journal's evaluation rows:
/// an evaluation marked invalid after it finished has a second row
/// ([`Action::EvaluationInvalidated`]); the last row of each index is kept,
/// in the order the evaluations first appear.
pub fn final_records(rows: impl IntoIterator<Item = EvaluationRecord>) -> Vec<EvaluationRecord> {
    let mut out: Vec<EvaluationRecord> = Vec::new();
    let mut at: HashMap<usize, usize> = HashMap::new();
    for r in rows {
        match at.get(&r.index) {
            Some(&k) => out[k] = r,
            None => {
                at.insert(r.index, out.len());
                out.push(r);
            }
        }
    }
    out
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

impl SessionExport {
    /// Read everything from `journal` (see the module docs for unfinished
    /// sessions).
    ///
    /// # Errors
    /// [`ExportError::Journal`] when a table cannot be read or decoded,
    /// [`ExportError::Config`] / [`ExportError::Engine`] when the journaled
    /// config does not build an engine (unfinished sessions only replay).
    pub fn from_journal(journal: &Journal) -> Result<Self, ExportError> {
        let raw: ExperimentConfig = journal.config()?;
        let checked = raw.clone().check()?;
        let counts = journal.summary()?;
        let header = ExportHeader {
            path: journal.path().to_path_buf(),
            info: journal.info().clone(),
            events: counts.events,
            last_time_s: counts.last_time_s,
            parameters: checked
                .space()
                .parameters()
                .iter()
                .map(|p| p.name().to_string())
                .collect(),
            unit: checked.energy().unit().to_string(),
            wal: journal.wal().clone(),
        };
        let records = final_records(
            journal
                .evaluations::<EvaluationRecord>()?
                .into_iter()
                .map(|r| r.payload),
        );
        let mut proposals = match_proposals(
            journal
                .proposals::<Action>()?
                .into_iter()
                .filter_map(|r| match r.payload {
                    Action::ProposalMade {
                        source,
                        setting,
                        data_age,
                    } => Some(ExportProposal {
                        event_seq: r.event_seq,
                        time_s: r.session_time_s,
                        source,
                        setting,
                        data_age,
                        evaluation: None,
                    }),
                    _ => None,
                })
                .collect(),
            &records,
        );
        let decisions: Vec<ExportDecision> = journal
            .decisions::<DecisionRecord>()?
            .into_iter()
            .map(|r| ExportDecision {
                event_seq: r.event_seq,
                record: r.payload,
            })
            .collect();
        let events = journal.events::<Event>()?;
        let rows: HashMap<u64, crate::journal::BreathRow<serde_json::Value>> = journal
            .breaths::<serde_json::Value>()?
            .into_iter()
            .map(|r| (r.event_seq, r))
            .collect();
        let breaths = events
            .iter()
            .filter_map(|e| match &e.event {
                Event::Breath {
                    time_s,
                    vo2_ml_min,
                    vco2_ml_min,
                } => {
                    let row = rows.get(&e.seq);
                    // An accepted breath no evaluation used has a row
                    // without an evaluation (or, in older journals, none).
                    let used = row.is_some_and(|r| {
                        matches!(r.verdict, BreathVerdict::Accepted) && r.evaluation.is_some()
                    });
                    let (accepted, reason) = match row.map(|r| &r.verdict) {
                        Some(BreathVerdict::Rejected { reason }) => (false, Some(reason.clone())),
                        Some(BreathVerdict::Accepted) if used => (true, None),
                        _ => (true, Some("not_measured".to_string())),
                    };
                    Some(ExportBreath {
                        event_seq: e.seq,
                        time_s: finite(*time_s),
                        vo2_ml_min: finite(*vo2_ml_min),
                        vco2_ml_min: finite(*vco2_ml_min),
                        accepted,
                        used,
                        evaluation: row
                            .filter(|_| used)
                            .and_then(|r| r.evaluation)
                            .map(|v| v as usize),
                        power: row
                            .filter(|_| used)
                            .and_then(|r| r.payload.get("power"))
                            .and_then(|p| p.as_f64()),
                        reason,
                    })
                }
                _ => None,
            })
            .collect();
        let malformed = events
            .iter()
            .filter_map(|e| match &e.event {
                Event::Malformed { line, reason } => {
                    let (line_number, reason) = ExportMalformed::split(reason);
                    Some(ExportMalformed {
                        event_seq: e.seq,
                        time_s: e.session_time_s,
                        line_number,
                        line: line.clone(),
                        reason,
                    })
                }
                _ => None,
            })
            .collect();
        let device_commands = journal
            .device_commands::<serde_json::Value>()?
            .into_iter()
            .map(|r| ExportDeviceCommand {
                event_seq: r.event_seq,
                time_s: r.session_time_s,
                sent: r.delivered,
                command: r
                    .payload
                    .get("command")
                    .cloned()
                    .unwrap_or(serde_json::Value::Null),
                error: r
                    .payload
                    .get("error")
                    .and_then(|e| e.as_str())
                    .map(str::to_string),
            })
            .collect();
        let alarms = journal
            .alarms::<serde_json::Value>()?
            .into_iter()
            .map(|a| ExportAlarm {
                time_s: a.session_time_s,
                kind: a.kind,
                message: a.message,
            })
            .collect();
        let summary: Option<Summary> = journal.session_summary()?;
        let (partial_summary, in_progress) = if summary.is_some() {
            (None, None)
        } else {
            let mut engine = Engine::new(checked)?;
            replay_events(
                &mut engine,
                events.iter().map(|e| (e.seq, &e.event)),
                &mut Unobserved,
            );
            let current = engine.snapshot().current;
            (Some(engine.summary_so_far()), current)
        };
        if let Some(c) = &in_progress {
            // The running evaluation's proposal: the last unmatched one with
            // its setting.
            let x = c.setting.clone().unwrap_or_default();
            if let Some(p) = proposals.iter_mut().rev().find(|p| {
                p.evaluation.is_none()
                    && p.time_s <= c.start_s
                    && p.setting.len() == x.len()
                    && p.setting
                        .iter()
                        .zip(&x)
                        .all(|(a, b)| a.to_bits() == b.to_bits())
            }) {
                p.evaluation = Some(c.index);
            }
        }
        Ok(Self {
            journal: header,
            finished: summary.is_some(),
            evaluations: records,
            proposals,
            summary,
            partial_summary,
            in_progress,
            breaths,
            malformed,
            device_commands,
            decisions,
            alarms,
            config: raw,
        })
    }

    /// The final summary, or for an unfinished session the summary so far.
    pub fn best_summary(&self) -> Option<&Summary> {
        self.summary.as_ref().or(self.partial_summary.as_ref())
    }

    /// Write the CSV files into `dir` (created if needed); returns their
    /// paths.
    ///
    /// # Errors
    /// [`ExportError::Io`] when `dir` cannot be created, [`ExportError::Csv`]
    /// when a file cannot be written.
    pub fn write_csv(&self, dir: &Path) -> Result<Vec<PathBuf>, ExportError> {
        std::fs::create_dir_all(dir).map_err(|source| ExportError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let names = &self.journal.parameters;
        let num = |x: Option<f64>| x.map(|v| v.to_string()).unwrap_or_default();
        let setting_cols = |x: &[f64]| -> Vec<String> {
            (0..names.len())
                .map(|i| x.get(i).map(|v| v.to_string()).unwrap_or_default())
                .collect()
        };
        let mut written = Vec::new();

        let mut head: Vec<String> = ["index", "phase", "proposer"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        head.extend(names.iter().cloned());
        head.extend(
            [
                "start_s",
                "end_s",
                "breaths",
                "mean",
                "variance",
                "statistic",
                "reason",
                "told",
                "valid",
                "invalid_reason",
                "remeasure_of",
            ]
            .iter()
            .map(|s| s.to_string()),
        );
        let rows = self.evaluations.iter().map(|e| {
            let mut r = vec![e.index.to_string(), snake(&e.phase), snake(&e.proposer)];
            r.extend(setting_cols(&e.setting));
            r.extend([
                e.start_s.to_string(),
                e.end_s.to_string(),
                e.breaths.to_string(),
                num(e.estimate.map(|x| x.mean())),
                num(e.estimate.map(|x| x.variance())),
                num(e.statistic),
                e.reason.to_string(),
                e.told.to_string(),
                e.invalid.is_none().to_string(),
                e.invalid.clone().unwrap_or_default(),
                e.remeasure_of.map(|i| i.to_string()).unwrap_or_default(),
            ]);
            r
        });
        written.push(write_table(dir, "evaluations.csv", &head, rows)?);

        let mut head: Vec<String> = ["event_seq", "time_s", "source"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        head.extend(names.iter().cloned());
        head.extend(["data_age".to_string(), "evaluation".to_string()]);
        let rows = self.proposals.iter().map(|p| {
            let mut r = vec![
                p.event_seq.to_string(),
                p.time_s.to_string(),
                snake(&p.source),
            ];
            r.extend(setting_cols(&p.setting));
            r.extend([
                p.data_age.to_string(),
                p.evaluation.map(|v| v.to_string()).unwrap_or_default(),
            ]);
            r
        });
        written.push(write_table(dir, "proposals.csv", &head, rows)?);

        let head: Vec<String> = [
            "event_seq",
            "time_s",
            "vo2_ml_min",
            "vco2_ml_min",
            "accepted",
            "used",
            "evaluation",
            "power",
            "reason",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let rows = self.breaths.iter().map(|b| {
            vec![
                b.event_seq.to_string(),
                num(b.time_s),
                num(b.vo2_ml_min),
                num(b.vco2_ml_min),
                b.accepted.to_string(),
                b.used.to_string(),
                b.evaluation.map(|v| v.to_string()).unwrap_or_default(),
                num(b.power),
                b.reason.clone().unwrap_or_default(),
            ]
        });
        written.push(write_table(dir, "breaths.csv", &head, rows)?);

        let head: Vec<String> = ["event_seq", "time_s", "line_number", "reason", "line"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let rows = self.malformed.iter().map(|m| {
            vec![
                m.event_seq.to_string(),
                m.time_s.to_string(),
                m.line_number.map(|n| n.to_string()).unwrap_or_default(),
                m.reason.clone(),
                m.line.clone(),
            ]
        });
        written.push(write_table(dir, "malformed.csv", &head, rows)?);

        let head: Vec<String> = ["event_seq", "time_s", "sent", "command", "error"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        let rows = self.device_commands.iter().map(|c| {
            vec![
                c.event_seq.to_string(),
                c.time_s.to_string(),
                c.sent.to_string(),
                match &c.command {
                    serde_json::Value::String(s) => s.clone(),
                    other => other.to_string(),
                },
                c.error.clone().unwrap_or_default(),
            ]
        });
        written.push(write_table(dir, "device_commands.csv", &head, rows)?);

        let head: Vec<String> = [
            "event_seq",
            "evaluation",
            "step",
            "time_s",
            "elapsed_s",
            "power",
            "mean",
            "variance",
            "statistic",
            "threshold",
            "stop",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let rows = self.decisions.iter().map(|d| {
            let r = &d.record;
            vec![
                d.event_seq.to_string(),
                r.evaluation.to_string(),
                r.step.to_string(),
                r.time_s.to_string(),
                r.elapsed_s.to_string(),
                r.power.to_string(),
                r.estimate.mean().to_string(),
                r.estimate.variance().to_string(),
                r.statistic.to_string(),
                r.threshold.to_string(),
                r.stop.to_string(),
            ]
        });
        written.push(write_table(dir, "decisions.csv", &head, rows)?);

        let mut pairs = vec![
            ("finished".to_string(), self.finished.to_string()),
            (
                "summary_kind".to_string(),
                if self.finished { "final" } else { "partial" }.to_string(),
            ),
        ];
        if let Some(s) = self.best_summary() {
            if let Ok(v) = serde_json::to_value(s) {
                flatten("", &v, &mut pairs);
            }
        }
        let head = vec!["key".to_string(), "value".to_string()];
        written.push(write_table(
            dir,
            "summary.csv",
            &head,
            pairs.into_iter().map(|(k, v)| vec![k, v]),
        )?);

        if let Some(s) = self.best_summary().filter(|s| !s.validation.is_empty()) {
            let mut head: Vec<String> = ["order", "label"].iter().map(|s| s.to_string()).collect();
            head.extend(names.iter().cloned());
            head.extend(
                [
                    "start_s", "end_s", "breaths", "mean", "sd", "lower95", "upper95", "reason",
                ]
                .iter()
                .map(|s| s.to_string()),
            );
            let rows = s.validation.iter().map(|v| {
                let mut r = vec![v.order.to_string(), v.label.clone()];
                r.extend(setting_cols(v.setting.as_deref().unwrap_or(&[])));
                let c = v.estimate.map(crate::engine::CostInterval::from);
                r.extend([
                    v.start_s.to_string(),
                    v.end_s.to_string(),
                    v.breaths.to_string(),
                    num(c.map(|c| c.mean)),
                    num(c.map(|c| c.sd)),
                    num(c.map(|c| c.lower95)),
                    num(c.map(|c| c.upper95)),
                    v.reason.map_or_else(String::new, |r| r.to_string()),
                ]);
                r
            });
            written.push(write_table(dir, "validation.csv", &head, rows)?);
        }
        Ok(written)
    }
}

/// The snake_case serde name of a unit enum (`Phase`, `Proposer`).
fn snake<T: Serialize>(v: &T) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

fn flatten(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
    let key = |k: &str| {
        if prefix.is_empty() {
            k.to_string()
        } else {
            format!("{prefix}.{k}")
        }
    };
    match v {
        serde_json::Value::Object(m) => {
            for (k, x) in m {
                flatten(&key(k), x, out);
            }
        }
        serde_json::Value::Array(a) if a.iter().all(|x| x.is_number()) && !a.is_empty() => {
            let s: Vec<String> = a.iter().map(|x| x.to_string()).collect();
            out.push((prefix.to_string(), s.join(" ")));
        }
        serde_json::Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                flatten(&key(&i.to_string()), x, out);
            }
        }
        serde_json::Value::Null => out.push((prefix.to_string(), String::new())),
        serde_json::Value::String(s) => out.push((prefix.to_string(), s.clone())),
        other => out.push((prefix.to_string(), other.to_string())),
    }
}

fn write_table(
    dir: &Path,
    name: &str,
    head: &[String],
    rows: impl Iterator<Item = Vec<String>>,
) -> Result<PathBuf, ExportError> {
    let path = dir.join(name);
    let err = |source: csv::Error| ExportError::Csv {
        path: path.clone(),
        source,
    };
    let mut w = csv::Writer::from_path(&path).map_err(err)?;
    w.write_record(head).map_err(err)?;
    for r in rows {
        w.write_record(&r).map_err(err)?;
    }
    w.flush().map_err(|e| err(e.into()))?;
    Ok(path)
}

/// Match each proposal to the first later, unmatched evaluation with the
/// same setting (bit for bit) and proposer.
fn match_proposals(
    mut proposals: Vec<ExportProposal>,
    evaluations: &[EvaluationRecord],
) -> Vec<ExportProposal> {
    let mut taken = vec![false; evaluations.len()];
    let same = |a: &[f64], b: &[f64]| {
        a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
    };
    for p in &mut proposals {
        let hit = evaluations.iter().enumerate().find(|(i, e)| {
            !taken[*i]
                && e.start_s >= p.time_s
                && e.proposer == p.source
                && same(&e.setting, &p.setting)
        });
        if let Some((i, e)) = hit {
            taken[i] = true;
            p.evaluation = Some(e.index);
        }
    }
    proposals
}

/// The validation table of a summary (thesis Table 4.2): each condition in
/// the measured order with its cost and 95 % interval, then the reductions
/// with their delta-method intervals. `None` without a validation phase.
pub fn validation_table(summary: &Summary) -> Option<String> {
    use std::fmt::Write;
    if summary.validation.is_empty() {
        return None;
    }
    let u = &summary.unit;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "  {:<6} {:>5}  {:>9}  {:>21}  {:>7}  {:>7}  setting",
        "cond",
        "order",
        format!("cost {u}"),
        "95 % interval",
        "breaths",
        "min"
    );
    for v in &summary.validation {
        let (cost, ci) = match v.estimate.map(crate::engine::CostInterval::from) {
            Some(c) => (
                format!("{:.1}", c.mean),
                format!("{:.1} to {:.1}", c.lower95, c.upper95),
            ),
            None => ("-".into(), "-".into()),
        };
        let setting = match &v.setting {
            Some(x) => {
                let p: Vec<String> = x.iter().map(|v| format!("{v:.2}")).collect();
                format!("[{}]", p.join(", "))
            }
            None => "zero assistance".into(),
        };
        let _ = writeln!(
            s,
            "  {:<6} {:>5}  {:>9}  {:>21}  {:>7}  {:>7.1}  {setting}{}",
            v.label,
            v.order + 1,
            cost,
            ci,
            v.breaths,
            (v.end_s - v.start_s) / 60.0,
            match v.reason {
                None | Some(StopReason::Duration) => String::new(),
                Some(r) => format!(" (ended: {r})"),
            }
        );
    }
    for r in &summary.validation_reductions {
        let _ = writeln!(
            s,
            "  reduction {} vs {}: {:.1} % (95 % interval {:.1} to {:.1} %)",
            r.condition, r.against, r.reduction_pct, r.lower95_pct, r.upper95_pct
        );
    }
    Some(s)
}
