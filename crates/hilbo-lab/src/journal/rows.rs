//! The journal's plain data: file states and options, the session's
//! metadata, journaled events, and the rows of the derived tables (breaths,
//! decisions, evaluations, proposals, device commands, alarms) with their
//! summary.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// What a path holds, as far as creating or resuming a journal is
/// concerned ([`Journal::probe`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum JournalFile {
    /// Nothing is at the path.
    Missing,
    /// An empty file, or an SQLite file with no table and no hilbo mark: a
    /// creation that was killed before its header was committed. Nothing was
    /// recorded in it; it is safe to replace.
    Incomplete,
    /// Anything else (a journal, a damaged journal, another file).
    Present,
}

/// What was found in the journal's write-ahead log (`-wal`) when it was
/// opened (see the module documentation, "After a crash").
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct WalState {
    /// Bytes in the `-wal` file at opening (0: none; all data is in the
    /// `.sqlite` file).
    pub wal_bytes: u64,
    /// Frames of the log SQLite reads (the pages of committed transactions
    /// not yet folded into the `.sqlite` file).
    pub frames_recovered: u64,
    /// Complete frames in the `-wal` file (more than `frames_recovered`
    /// after a kill in the middle of a commit, or with frames of an earlier
    /// generation of the log).
    pub frames_in_file: u64,
    /// Signs that committed data was lost from the log (empty: none).
    pub damage: Vec<String>,
}

/// How hard a commit pushes data to the disk (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[non_exhaustive]
pub enum Durability {
    /// `synchronous = NORMAL`: survives process kills; a power loss may lose
    /// the last commits (never corrupts).
    #[default]
    Normal,
    /// `synchronous = FULL`: every commit is `fsync`ed; survives power loss.
    Paranoid,
}

impl Durability {
    pub(super) fn pragma_value(self) -> &'static str {
        match self {
            Durability::Normal => "NORMAL",
            Durability::Paranoid => "FULL",
        }
    }
}

/// Options for opening or creating a journal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct JournalOptions {
    /// Commit durability.
    pub durability: Durability,
}

/// What the journal records about the session besides its configuration.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct SessionMeta {
    /// The program that wrote the journal, e.g. `"hilbo 0.1.0"`.
    pub program: String,
    /// The breath source as given (`virtual`, `tcp://...`, `file:...`).
    pub source: String,
    /// The device as given (`sim`, `udp://...`).
    pub device: String,
    /// The session's seed, if any.
    pub seed: Option<u64>,
    /// Free text from the operator.
    pub note: Option<String>,
}

/// The journal's header: what [`Journal::create`] wrote.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JournalInfo {
    /// Schema version of the file.
    pub schema_version: u32,
    /// Wall-clock creation time, milliseconds since the Unix epoch.
    pub created_unix_ms: i64,
    /// The session metadata.
    pub meta: SessionMeta,
}

/// One journaled event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JournalEvent<E> {
    /// Sequence number, 1, 2, 3, ... without gaps.
    pub seq: u64,
    /// Session time of the event (s).
    pub session_time_s: f64,
    /// Wall-clock time the event was written, ms since the Unix epoch
    /// (for the record only; replay never reads it).
    pub wall_unix_ms: i64,
    /// The event kind as given to [`Journal::append_event`].
    pub kind: String,
    /// The event.
    pub event: E,
}

/// The filter's verdict on a breath.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "verdict")]
pub enum BreathVerdict {
    /// The breath was used.
    Accepted,
    /// The breath was rejected.
    Rejected {
        /// Why, in words.
        reason: String,
    },
}

/// A breath as the session handled it (table `breaths`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BreathRow<P> {
    /// The event that carried the breath.
    pub event_seq: u64,
    /// Session time (s).
    pub session_time_s: f64,
    /// The evaluation it belongs to, if one was running.
    pub evaluation: Option<u64>,
    /// Accepted or rejected with a reason.
    pub verdict: BreathVerdict,
    /// The breath as the engine sees it.
    pub payload: P,
}

/// A stopping decision after an accepted breath (table `decisions`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DecisionRow<P> {
    /// The event whose handling produced it.
    pub event_seq: u64,
    /// Session time (s).
    pub session_time_s: f64,
    /// The evaluation index.
    pub evaluation: u64,
    /// Whether the rule stopped the evaluation.
    pub stop: bool,
    /// Estimate, statistic, threshold, ...
    pub payload: P,
}

/// A finished evaluation (table `evaluations`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvaluationRow<P> {
    /// The event whose handling finished it.
    pub event_seq: u64,
    /// The evaluation index (0, 1, ...).
    pub evaluation: u64,
    /// Session time of its start (s).
    pub start_s: f64,
    /// Session time of its end (s).
    pub end_s: f64,
    /// Setting, breaths, estimate, statistic, reason, ...
    pub payload: P,
}

/// A proposal of the next setting (table `proposals`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProposalRow<P> {
    /// The event whose handling produced or used it.
    pub event_seq: u64,
    /// Session time (s).
    pub session_time_s: f64,
    /// The evaluation it is for, if known.
    pub evaluation: Option<u64>,
    /// Which proposer (`"mcmc"`, `"map"`, `"exploration"`, `"operator"`, ...).
    pub proposer: String,
    /// The setting, the age of its data, ...
    pub payload: P,
}

/// A command sent (or refused) to the device (table `device_commands`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DeviceCommandRow<P> {
    /// The event whose handling produced it.
    pub event_seq: u64,
    /// Session time (s).
    pub session_time_s: f64,
    /// Whether the link took it for sending (false: refused or failed). It
    /// is stored in the `delivered` column and shown as "sent": it does not
    /// confirm arrival (UDP has no receipt).
    pub delivered: bool,
    /// The command, the acknowledgement or the error, ...
    pub payload: P,
}

/// An alarm (table `alarms`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AlarmRow<P> {
    /// The event whose handling raised it.
    pub event_seq: u64,
    /// Session time (s).
    pub session_time_s: f64,
    /// A short machine-readable kind (`"cart_silent"`, `"device_fault"`, ...).
    pub kind: String,
    /// The message for the operator.
    pub message: String,
    /// Details.
    pub payload: P,
}

/// Counts over a journal, for `hilbo export` and the dashboard.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JournalSummary {
    /// The header.
    pub info: JournalInfo,
    /// Number of events.
    pub events: u64,
    /// Events per kind.
    pub events_by_kind: BTreeMap<String, u64>,
    /// Session time of the first event (s).
    pub first_time_s: Option<f64>,
    /// Session time of the last event (s).
    pub last_time_s: Option<f64>,
    /// Accepted breaths.
    pub breaths_accepted: u64,
    /// Rejected breaths.
    pub breaths_rejected: u64,
    /// Rejected breaths per reason.
    pub rejected_by_reason: BTreeMap<String, u64>,
    /// Decisions.
    pub decisions: u64,
    /// Finished evaluations.
    pub evaluations: u64,
    /// Proposals per proposer.
    pub proposals_by_proposer: BTreeMap<String, u64>,
    /// Device commands sent: the link took them (the `delivered` column).
    /// Not a confirmation of arrival: UDP has none.
    #[serde(alias = "device_commands_delivered")]
    pub device_commands_sent: u64,
    /// Device commands refused or failed.
    pub device_commands_failed: u64,
    /// Alarms per kind.
    pub alarms_by_kind: BTreeMap<String, u64>,
    /// The session's own summary, if [`Journal::record_session_summary`] wrote one.
    pub session: Option<serde_json::Value>,
}
