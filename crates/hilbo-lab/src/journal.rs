//! The crash-safe session journal: an SQLite event log plus derived tables.
//!
//! The journal is the session's event log. Every event the engine handles is
//! appended (and committed) *before* the engine applies it, so the engine's
//! state after the event with sequence number `n` is a pure function of the
//! configuration and events `1..=n`; resuming after a crash is replaying the
//! events into a fresh engine. What the engine decided (decisions,
//! evaluations, proposals, device commands, breath verdicts, alarms) is
//! written *after* handling, into derived tables that `hilbo export` and the
//! dashboard query; they can always be rebuilt from the events.
//!
//! ```text
//! event --append_event (commit)--> engine.handle --> actions --record_*--> derived tables
//!   seq 1, 2, 3, ... contiguous         (pure)                  keyed by (event_seq, ordinal)
//! ```
//!
//! # Storage
//!
//! One SQLite file (`rusqlite`, bundled SQLite, so no system library is
//! needed) in write-ahead-log mode. The file is marked with
//! `PRAGMA application_id` = [`APPLICATION_ID`] (`"HILB"`) and
//! `PRAGMA user_version` = [`SCHEMA_VERSION`]; [`Journal::open`] refuses a
//! file without the mark ([`JournalError::NotAJournal`]) or with a newer
//! schema ([`JournalError::SchemaVersion`]). Tables (all `STRICT`):
//!
//! | table | key | queryable columns | payload |
//! |---|---|---|---|
//! | `journal_info` | `key` | `value` | format, schema version, creation time, meta, config (JSON) |
//! | `events` | `seq` (1, 2, ...) | `session_time_s`, `wall_unix_ms`, `kind` | the event (JSON) |
//! | `breaths` | `(event_seq, ordinal)` | `session_time_s`, `evaluation`, `accepted`, `reason` | JSON |
//! | `decisions` | `(event_seq, ordinal)` | `session_time_s`, `evaluation`, `stop` | JSON |
//! | `evaluations` | `(event_seq, ordinal)` | `evaluation`, `start_s`, `end_s` | JSON |
//! | `proposals` | `(event_seq, ordinal)` | `session_time_s`, `evaluation`, `proposer` | JSON |
//! | `device_commands` | `(event_seq, ordinal)` | `session_time_s`, `delivered` (sent: the link took it; not a receipt) | JSON |
//! | `alarms` | `(event_seq, ordinal)` | `session_time_s`, `kind`, `message` | JSON |
//! | `session_summary` | one row | `event_seq` | JSON |
//!
//! Payloads are generic (`Serialize` / `DeserializeOwned`): the journal does
//! not know the engine's types, only the few columns an SQL query needs.
//!
//! # Durability
//!
//! Each [`Journal::append_event`] is one SQLite transaction, committed before
//! the call returns. SQLite commits atomically: a transaction is either
//! entirely in the file after a crash or entirely absent, and a torn write at
//! the end of the write-ahead log (the process killed in the middle of a
//! commit) is detected by the log's frame checksums and discarded on the next
//! open. Earlier events are never touched by a later write.
//!
//! - [`Durability::Normal`] (default) runs `synchronous = NORMAL`. In WAL mode
//!   a commit then `write()`s its frames to the log without `fsync`. Once
//!   `write()` has returned the data belongs to the operating system's page
//!   cache, so killing the process (`kill -9`, a panic, an abort) loses
//!   nothing that was committed. Only an operating-system crash or a power
//!   loss can lose the last commits since the last checkpoint; the database
//!   stays consistent (SQLite, "WAL mode", "synchronous").
//! - [`Durability::Paranoid`] runs `synchronous = FULL`: the log is
//!   `fsync`ed at every commit, so a committed event also survives a power
//!   loss, at the price of one `fsync` per event (milliseconds on most
//!   disks: still far below one breath every 2 s, but it caps replays).
//!
//! For replays and `--speed max` runs, where a lost tail is simply recomputed,
//! [`Journal::begin_batch`] / [`Journal::commit_batch`] group many writes in
//! one transaction; a crash then loses the whole open batch, never part of
//! it. The benchmark `crates/hilbo-lab/benches/journal.rs` measures both: on
//! a shared two-core development machine with an ext4 disk, about 40 000
//! single-event commits per second with `NORMAL` (11 000 breaths per second
//! when each breath also writes its breath and decision rows, three
//! commits), about 100 000 breaths per second in batches of 100, and about
//! 500 events per second with `FULL`. Per-event commits are therefore fast
//! enough for live sessions and ordinary replays; batches are for bulk work.
//!
//! # Creation
//!
//! [`Journal::create`] builds the journal under a hidden temporary name
//! beside it (`.NAME.partial-PID-TAG`), commits the schema and the header
//! there, closes it and only then gives it its name (a hard link, which
//! never replaces a file; a rename where the file system has no links). A
//! process killed at any moment of the creation therefore leaves either no
//! journal at the path or a complete one with no events, which `--resume`
//! continues as a fresh session. A kill between the link and the removal of
//! the temporary name leaves that hidden file behind; it is a copy of the
//! empty journal and may be deleted. A file at the path with no hilbo mark
//! and no table (an empty file, as older versions could leave) is reported
//! as [`JournalError::Incomplete`]; [`Journal::discard_incomplete`] replaces
//! it, and `hilbo run --journal` does so, saying it on standard error.
//!
//! # After a crash: the write-ahead log
//!
//! Commits go to the log `NAME-wal` first; SQLite folds the log into
//! `NAME` at checkpoints (every 1000 pages) and when the last connection
//! closes, which then removes the log and its index `NAME-shm`. After a
//! crash (`kill -9`, a power loss) the last events live only in `NAME-wal`:
//! a copy of `NAME` alone lacks them. [`Journal::checkpoint`] folds the log
//! in (`hilbo export --checkpoint`), and [`Journal::open`] (every resume)
//! does so once the journal has passed its checks.
//!
//! # Damaged journals
//!
//! Before [`Journal::open`] writes anything, it checks the journal on a
//! read-only connection: SQLite's `PRAGMA integrity_check`, the event
//! sequence (1..=n, no gaps), that no derived row names an event beyond the
//! last one, and the write-ahead log itself, read byte by byte before
//! SQLite's recovery: SQLite's frame checksums make a torn or damaged log look like a shorter
//! one, so a flipped bit or a truncation would otherwise silently cut the
//! session short. A log frame that is intact *after* the point where
//! SQLite's recovery stops, or a `-shm` index (left by a writer that did not
//! close) that counts more committed frames than can be read, shows that
//! committed events were lost. Any of these refuses the journal with
//! [`JournalError::Damaged`], naming each problem and how many events can
//! still be read; the `.sqlite`, `-wal` and `-shm` files are left byte for
//! byte as they were (readers open the index with `readonly_shm`, so that
//! even `hilbo export` before a resume does not erase what it says).
//! [`Journal::open_read_only`] reports the same log findings in
//! [`Journal::wal`] without refusing, so that `hilbo export` can show what
//! was recovered with a warning.
//!
//! # Derived rows on resume
//!
//! A derived row is keyed by the event whose handling produced it and an
//! ordinal that counts the rows of the same table recorded for that event, in
//! call order (the journal assigns it). Rows are written with
//! `INSERT OR REPLACE`, so a resumed run that replays its journal and records
//! the replayed actions again overwrites rows with identical ones instead of
//! duplicating them, and a row lost because the process died between an
//! event and its derived rows is filled in. Record each event's rows
//! together, after handling it.
//!
//! # Floating point
//!
//! JSON has no NaN or infinity and `serde_json` writes them as `null`, so
//! payloads must hold finite numbers. The session times and the queryable
//! numeric columns are checked ([`JournalError::NonFinite`]).
//!
//! # One writer
//!
//! Sequence numbers are assigned by the one process that has the journal
//! open for writing. A second writer is detected when its next sequence
//! number already exists ([`JournalError::ConcurrentWriter`]). Readers
//! ([`Journal::open_read_only`]) may run beside the writer.
//!
//! # References
//!
//! - SQLite, "Write-Ahead Logging", <https://www.sqlite.org/wal.html>;
//!   "PRAGMA synchronous", <https://www.sqlite.org/pragma.html#pragma_synchronous>;
//!   "Atomic Commit In SQLite", <https://www.sqlite.org/atomiccommit.html>.
//! - C. Liu (2018), *Bayesian Optimization of a Wearable Assistive Device
//!   Using an Estimator Stopping Process*, Harvard, Chapter 4 (the session
//!   whose record this is).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, ErrorCode, OpenFlags, OptionalExtension, params};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

/// `PRAGMA application_id` of a hilbo journal: the bytes `"HILB"`.
pub const APPLICATION_ID: i32 = 0x4849_4C42;

/// The schema version this code writes and reads (`PRAGMA user_version`).
pub const SCHEMA_VERSION: u32 = 1;

/// The `format` entry of `journal_info`.
pub const FORMAT_NAME: &str = "hilbo-journal";

const SCHEMA: &str = "
CREATE TABLE journal_info (
    key   TEXT PRIMARY KEY NOT NULL,
    value TEXT NOT NULL
) STRICT;
CREATE TABLE events (
    seq            INTEGER PRIMARY KEY NOT NULL,
    session_time_s REAL NOT NULL,
    wall_unix_ms   INTEGER NOT NULL,
    kind           TEXT NOT NULL,
    payload        TEXT NOT NULL
) STRICT;
CREATE TABLE breaths (
    event_seq      INTEGER NOT NULL,
    ordinal        INTEGER NOT NULL,
    session_time_s REAL NOT NULL,
    evaluation     INTEGER,
    accepted       INTEGER NOT NULL,
    reason         TEXT,
    payload        TEXT NOT NULL,
    PRIMARY KEY (event_seq, ordinal)
) STRICT;
CREATE TABLE decisions (
    event_seq      INTEGER NOT NULL,
    ordinal        INTEGER NOT NULL,
    session_time_s REAL NOT NULL,
    evaluation     INTEGER NOT NULL,
    stop           INTEGER NOT NULL,
    payload        TEXT NOT NULL,
    PRIMARY KEY (event_seq, ordinal)
) STRICT;
CREATE INDEX decisions_by_evaluation ON decisions (evaluation);
CREATE TABLE evaluations (
    event_seq  INTEGER NOT NULL,
    ordinal    INTEGER NOT NULL,
    evaluation INTEGER NOT NULL,
    start_s    REAL NOT NULL,
    end_s      REAL NOT NULL,
    payload    TEXT NOT NULL,
    PRIMARY KEY (event_seq, ordinal)
) STRICT;
CREATE INDEX evaluations_by_index ON evaluations (evaluation);
CREATE TABLE proposals (
    event_seq      INTEGER NOT NULL,
    ordinal        INTEGER NOT NULL,
    session_time_s REAL NOT NULL,
    evaluation     INTEGER,
    proposer       TEXT NOT NULL,
    payload        TEXT NOT NULL,
    PRIMARY KEY (event_seq, ordinal)
) STRICT;
CREATE TABLE device_commands (
    event_seq      INTEGER NOT NULL,
    ordinal        INTEGER NOT NULL,
    session_time_s REAL NOT NULL,
    delivered      INTEGER NOT NULL,
    payload        TEXT NOT NULL,
    PRIMARY KEY (event_seq, ordinal)
) STRICT;
CREATE TABLE alarms (
    event_seq      INTEGER NOT NULL,
    ordinal        INTEGER NOT NULL,
    session_time_s REAL NOT NULL,
    kind           TEXT NOT NULL,
    message        TEXT NOT NULL,
    payload        TEXT NOT NULL,
    PRIMARY KEY (event_seq, ordinal)
) STRICT;
CREATE TABLE session_summary (
    id        INTEGER PRIMARY KEY NOT NULL CHECK (id = 1),
    event_seq INTEGER NOT NULL,
    payload   TEXT NOT NULL
) STRICT;
";

const TABLES: [&str; 9] = [
    "journal_info",
    "events",
    "breaths",
    "decisions",
    "evaluations",
    "proposals",
    "device_commands",
    "alarms",
    "session_summary",
];

/// Why a journal operation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum JournalError {
    /// [`Journal::create`] found a file at the path.
    #[error(
        "refusing to create the journal {}: the file already exists (resume it, or choose another journal path)",
        path.display()
    )]
    AlreadyExists {
        /// The journal path.
        path: PathBuf,
    },
    /// [`Journal::create`] found a write-ahead log without its database.
    #[error(
        "refusing to create the journal {}: a write-ahead log {} from an earlier database is in the way (remove it, or choose another journal path)",
        path.display(),
        wal.display()
    )]
    StaleLog {
        /// The journal path.
        path: PathBuf,
        /// The `-wal` file.
        wal: PathBuf,
    },
    /// [`Journal::open`] found no file.
    #[error("no journal at {}: the file does not exist", path.display())]
    NotFound {
        /// The journal path.
        path: PathBuf,
    },
    /// The file is not a hilbo journal.
    #[error("{} is not a hilbo journal: {detail}", path.display())]
    NotAJournal {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// The journal was written with another schema version.
    #[error(
        "the journal {} has schema version {found}; this hilbo reads version {supported}",
        path.display()
    )]
    SchemaVersion {
        /// The path.
        path: PathBuf,
        /// The version in the file.
        found: i64,
        /// The version this code reads.
        supported: u32,
    },
    /// The journal's contents break an invariant (gaps in the sequence,
    /// unreadable metadata, a failed integrity check).
    #[error("the journal {} is damaged: {detail}", path.display())]
    Corrupt {
        /// The path.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// Creating the file failed.
    #[error("cannot create the journal {}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// SQLite failed.
    #[error("journal {}: {context}: {source}", path.display())]
    Sqlite {
        /// The path.
        path: PathBuf,
        /// What the journal was doing.
        context: &'static str,
        /// The underlying error.
        #[source]
        source: rusqlite::Error,
    },
    /// A time or a queryable number is NaN or infinite.
    #[error("{field} = {value} is not a finite number")]
    NonFinite {
        /// Which value.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// An event kind, alarm kind or proposer name is empty.
    #[error("{field} must not be empty")]
    Empty {
        /// Which text.
        field: &'static str,
    },
    /// A payload could not be written as JSON.
    #[error("cannot encode the {what} as JSON: {source}")]
    Encode {
        /// What was encoded.
        what: &'static str,
        /// The underlying error.
        #[source]
        source: serde_json::Error,
    },
    /// A stored payload does not decode into the requested type.
    #[error("cannot decode {table} row for event {seq} as the requested type: {source}")]
    Decode {
        /// The table.
        table: &'static str,
        /// The event sequence number of the row.
        seq: u64,
        /// The underlying error.
        #[source]
        source: serde_json::Error,
    },
    /// Another process appended to the journal: the next sequence number is taken.
    #[error(
        "journal {}: event {seq} already exists; another process is writing this journal",
        path.display()
    )]
    ConcurrentWriter {
        /// The path.
        path: PathBuf,
        /// The sequence number that was taken.
        seq: u64,
    },
    /// A derived row names an event that is not in the journal.
    #[error("a {table} row refers to event {event_seq}, but the journal holds events 1..={last}")]
    UnknownEvent {
        /// The table.
        table: &'static str,
        /// The event named.
        event_seq: u64,
        /// The last event in the journal (0: none).
        last: u64,
    },
    /// The journal was opened read-only.
    #[error("journal {} is open read-only", path.display())]
    ReadOnly {
        /// The path.
        path: PathBuf,
    },
    /// [`Journal::open`] found damage and refused to write into the journal
    /// (it was not modified).
    #[error(
        "refusing to write into the journal {}: {}; {events_readable} events can still be read (`hilbo export` shows them); the file was left unchanged",
        path.display(),
        problems.join("; ")
    )]
    Damaged {
        /// The path.
        path: PathBuf,
        /// What is wrong, each in words.
        problems: Vec<String>,
        /// Events that can be read.
        events_readable: u64,
    },
    /// The file at the path is an SQLite shell whose creation never
    /// committed its header (the process was killed while creating it).
    #[error(
        "{} has no complete journal header: it was being created when its process ended, and holds nothing; start afresh with `hilbo run --journal {}` (the empty file is replaced)",
        path.display(),
        path.display()
    )]
    Incomplete {
        /// The path.
        path: PathBuf,
    },
    /// A checkpoint could not fold the whole log in (another connection
    /// holds the journal).
    #[error("journal {}: the write-ahead log could not be folded in (another process has the journal open)", path.display())]
    CheckpointBusy {
        /// The path.
        path: PathBuf,
    },
}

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
    fn pragma_value(self) -> &'static str {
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

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Table {
    Breaths,
    Decisions,
    Evaluations,
    Proposals,
    DeviceCommands,
    Alarms,
}

impl Table {
    const ALL: usize = 6;
    fn name(self) -> &'static str {
        match self {
            Table::Breaths => "breaths",
            Table::Decisions => "decisions",
            Table::Evaluations => "evaluations",
            Table::Proposals => "proposals",
            Table::DeviceCommands => "device_commands",
            Table::Alarms => "alarms",
        }
    }
}

/// An open session journal.
///
/// ```
/// use hilbo_lab::journal::{Journal, SessionMeta};
/// let dir = tempfile::tempdir()?;
/// let path = dir.path().join("session.sqlite");
/// let mut journal = Journal::create(&path, &serde_json::json!({"seed": 7}), &SessionMeta::default())?;
/// let seq = journal.append_event(0.0, "start", &serde_json::json!({"time_s": 0.0}))?;
/// assert_eq!(seq, 1);
/// drop(journal);
/// let journal = Journal::open(&path)?;
/// let events = journal.events::<serde_json::Value>()?;
/// assert_eq!(events[0].kind, "start");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug)]
pub struct Journal {
    conn: Connection,
    path: PathBuf,
    info: JournalInfo,
    config: serde_json::Value,
    next_seq: u64,
    in_batch: bool,
    read_only: bool,
    cursors: [(u64, u64); Table::ALL],
    wal: WalState,
}

fn now_unix_ms() -> i64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| i64::try_from(d.as_millis()).unwrap_or(i64::MAX))
        .unwrap_or(0)
}

fn finite(field: &'static str, value: f64) -> Result<f64, JournalError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(JournalError::NonFinite { field, value })
    }
}

fn non_empty<'a>(field: &'static str, text: &'a str) -> Result<&'a str, JournalError> {
    if text.trim().is_empty() {
        Err(JournalError::Empty { field })
    } else {
        Ok(text)
    }
}

fn to_i64(value: u64) -> i64 {
    i64::try_from(value).unwrap_or(i64::MAX)
}

fn from_i64(value: i64) -> u64 {
    u64::try_from(value).unwrap_or(0)
}

fn encode<T: Serialize + ?Sized>(what: &'static str, value: &T) -> Result<String, JournalError> {
    serde_json::to_string(value).map_err(|source| JournalError::Encode { what, source })
}

fn wal_path(path: &Path) -> PathBuf {
    sibling(path, "-wal")
}

fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.as_os_str().to_os_string();
    name.push(suffix);
    PathBuf::from(name)
}

/// `file:PATH?QUERY`, the path percent-encoded (SQLite, "URI Filenames").
fn sqlite_uri(path: &Path, query: &str) -> String {
    let absolute = std::path::absolute(path).unwrap_or_else(|_| path.to_path_buf());
    let mut uri = String::from("file:");
    for b in absolute.as_os_str().as_encoded_bytes() {
        match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'/' | b'-' | b'_' | b'.' | b'~' => {
                uri.push(char::from(*b))
            }
            _ => uri.push_str(&format!("%{b:02X}")),
        }
    }
    uri.push('?');
    uri.push_str(query);
    uri
}

/// The temporary name a journal is built under: a hidden file beside it,
/// unique to the process and the call.
fn partial_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "journal".into());
    let tag: u32 = rand::random();
    path.with_file_name(format!(".{name}.partial-{}-{tag:08x}", std::process::id()))
}

/// Remove a half-built file and its log and index.
/// Remove the temporary files of journals at `path` that earlier processes
/// were killed while building (`partial_path`): those whose process is gone
/// (on Linux, no `/proc/PID`; elsewhere, older than an hour). A journal is
/// built in milliseconds, so a live process's file is never touched.
fn remove_stale_partials(path: &Path) {
    let Some(name) = path.file_name().map(|n| n.to_string_lossy().into_owned()) else {
        return;
    };
    let prefix = format!(".{name}.partial-");
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    let proc_fs = Path::new("/proc/self").exists();
    for entry in entries.flatten() {
        let file = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = file.strip_prefix(&prefix) else {
            continue;
        };
        // `PID-TAG`, possibly followed by SQLite's `-wal` / `-shm`.
        let Some(pid) = rest.split('-').next().and_then(|p| p.parse::<u32>().ok()) else {
            continue;
        };
        if pid == std::process::id() {
            continue;
        }
        let gone = if proc_fs {
            !Path::new("/proc").join(pid.to_string()).exists()
        } else {
            entry
                .metadata()
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.elapsed().ok())
                .is_some_and(|age| age.as_secs() > 3600)
        };
        if gone {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

fn remove_with_log(path: &Path) {
    let _ = std::fs::remove_file(path);
    let _ = std::fs::remove_file(wal_path(path));
    let _ = std::fs::remove_file(sibling(path, "-shm"));
}

/// Give the built file `temp` the name `path`, never replacing a file
/// there: a hard link (atomic, fails if the name is taken), or on a file
/// system without hard links a rename after checking the name is free.
fn publish(temp: &Path, path: &Path) -> Result<(), JournalError> {
    match std::fs::hard_link(temp, path) {
        Ok(()) => {
            let _ = std::fs::remove_file(temp);
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
            Err(JournalError::AlreadyExists {
                path: path.to_path_buf(),
            })
        }
        Err(_) if std::fs::symlink_metadata(path).is_ok() => Err(JournalError::AlreadyExists {
            path: path.to_path_buf(),
        }),
        Err(_) => std::fs::rename(temp, path).map_err(|source| JournalError::Io {
            path: path.to_path_buf(),
            source,
        }),
    }
}

/// `fsync` the folder holding `path`, so that its new name survives a power
/// loss.
fn sync_parent(path: &Path) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    std::fs::File::open(dir)?.sync_all()
}

impl Journal {
    /// Create a new journal at `path` holding `config` and `meta`, with
    /// default options.
    ///
    /// # Errors
    /// [`JournalError::AlreadyExists`] if a file is at `path` (a journal is
    /// never overwritten), [`JournalError::StaleLog`] if `path-wal` exists,
    /// [`JournalError::Io`] / [`JournalError::Sqlite`] if the file cannot be
    /// written, [`JournalError::Encode`] if `config` is not serialisable.
    pub fn create<C: Serialize + ?Sized>(
        path: impl AsRef<Path>,
        config: &C,
        meta: &SessionMeta,
    ) -> Result<Self, JournalError> {
        Self::create_with(path, config, meta, JournalOptions::default())
    }

    /// [`Journal::create`] with options.
    ///
    /// # Errors
    /// As [`Journal::create`].
    pub fn create_with<C: Serialize + ?Sized>(
        path: impl AsRef<Path>,
        config: &C,
        meta: &SessionMeta,
        options: JournalOptions,
    ) -> Result<Self, JournalError> {
        let path = path.as_ref().to_path_buf();
        let config_json = serde_json::to_value(config).map_err(|source| JournalError::Encode {
            what: "configuration",
            source,
        })?;
        let wal = wal_path(&path);
        if wal.exists() {
            return Err(JournalError::StaleLog { path, wal });
        }
        if std::fs::symlink_metadata(&path).is_ok() {
            return Err(JournalError::AlreadyExists { path });
        }
        // Build the journal under a temporary name and publish it whole: the
        // path never holds a journal without its header, whenever the
        // process dies.
        remove_stale_partials(&path);
        let temp = partial_path(&path);
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&temp)
        {
            Ok(_) => {}
            Err(source) => return Err(JournalError::Io { path, source }),
        }
        let info = JournalInfo {
            schema_version: SCHEMA_VERSION,
            created_unix_ms: now_unix_ms(),
            meta: meta.clone(),
        };
        let built =
            Self::build(&temp, &config_json, &info, options).and_then(|()| publish(&temp, &path));
        if let Err(e) = built {
            // Removal errors leave the original error visible.
            remove_with_log(&temp);
            return Err(e);
        }
        if options.durability == Durability::Paranoid {
            sync_parent(&path).map_err(|source| JournalError::Io {
                path: path.clone(),
                source,
            })?;
        }
        let sql = |context: &'static str| {
            let path = path.clone();
            move |source| JournalError::Sqlite {
                path,
                context,
                source,
            }
        };
        let conn = Connection::open_with_flags(
            &path,
            OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sql("opening the new journal"))?;
        Self::configure(&conn, options).map_err(sql("setting WAL mode"))?;
        Ok(Self {
            conn,
            path,
            info,
            config: config_json,
            next_seq: 1,
            in_batch: false,
            read_only: false,
            cursors: [(0, 0); Table::ALL],
            wal: WalState::default(),
        })
    }

    /// Write the schema and the header into the empty file `path` and close
    /// it (which folds the log into the file and removes it).
    fn build(
        path: &Path,
        config: &serde_json::Value,
        info: &JournalInfo,
        options: JournalOptions,
    ) -> Result<(), JournalError> {
        let sql = |context: &'static str| {
            let path = path.to_path_buf();
            move |source| JournalError::Sqlite {
                path,
                context,
                source,
            }
        };
        let mut conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sql("opening the new file"))?;
        Self::configure(&conn, options).map_err(sql("setting WAL mode"))?;
        let tx = conn
            .transaction()
            .map_err(sql("starting the schema transaction"))?;
        tx.execute_batch(SCHEMA)
            .map_err(sql("creating the tables"))?;
        tx.pragma_update(None, "application_id", APPLICATION_ID)
            .map_err(sql("marking the file"))?;
        tx.pragma_update(None, "user_version", SCHEMA_VERSION)
            .map_err(sql("writing the schema version"))?;
        {
            let mut insert = tx
                .prepare("INSERT INTO journal_info (key, value) VALUES (?1, ?2)")
                .map_err(sql("writing the header"))?;
            let entries = [
                ("format", FORMAT_NAME.to_string()),
                ("schema_version", SCHEMA_VERSION.to_string()),
                ("created_unix_ms", info.created_unix_ms.to_string()),
                ("meta", encode("session metadata", &info.meta)?),
                ("config", encode("configuration", config)?),
            ];
            for (key, value) in entries {
                insert
                    .execute(params![key, value])
                    .map_err(sql("writing the header"))?;
            }
        }
        tx.commit().map_err(sql("committing the schema"))?;
        conn.close()
            .map_err(|(_, source)| sql("closing the new file")(source))
    }

    fn configure(conn: &Connection, options: JournalOptions) -> rusqlite::Result<()> {
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        let mode: String =
            conn.pragma_update_and_check(None, "journal_mode", "WAL", |r| r.get(0))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(rusqlite::Error::InvalidParameterName(format!(
                "journal_mode stayed {mode}"
            )));
        }
        conn.pragma_update(None, "synchronous", options.durability.pragma_value())?;
        Ok(())
    }

    /// Open an existing journal for resuming (reading and appending), with
    /// default options.
    ///
    /// # Errors
    /// [`JournalError::NotFound`], [`JournalError::NotAJournal`] (not SQLite,
    /// or SQLite without the hilbo mark), [`JournalError::SchemaVersion`],
    /// [`JournalError::Corrupt`] (gaps in the sequence, unreadable header).
    pub fn open(path: impl AsRef<Path>) -> Result<Self, JournalError> {
        Self::open_with(path, JournalOptions::default())
    }

    /// [`Journal::open`] with options.
    ///
    /// # Errors
    /// As [`Journal::open`].
    pub fn open_with(
        path: impl AsRef<Path>,
        options: JournalOptions,
    ) -> Result<Self, JournalError> {
        let j = Self::open_inner(path.as_ref(), Some(options))?;
        remove_stale_partials(path.as_ref());
        Ok(j)
    }

    /// Open an existing journal for reading only (`hilbo export`, `hilbo
    /// replay`, the dashboard beside a running session).
    ///
    /// # Errors
    /// As [`Journal::open`].
    pub fn open_read_only(path: impl AsRef<Path>) -> Result<Self, JournalError> {
        Self::open_inner(path.as_ref(), None)
    }

    /// What `path` holds: nothing, the empty shell of a creation that was
    /// killed before its header was committed (safe to replace: nothing was
    /// recorded), or anything else. Reads only.
    pub fn probe(path: impl AsRef<Path>) -> JournalFile {
        let path = path.as_ref();
        if std::fs::symlink_metadata(path).is_err() {
            return JournalFile::Missing;
        }
        match Self::open_read_only(path) {
            Err(JournalError::Incomplete { .. }) => JournalFile::Incomplete,
            _ => JournalFile::Present,
        }
    }

    /// Remove the empty shell left at `path` by a creation that was killed
    /// before its header was committed, with its log and index; refuses
    /// (returns `Ok(false)`) for anything [`Journal::probe`] does not call
    /// [`JournalFile::Incomplete`].
    ///
    /// # Errors
    /// [`JournalError::Io`] if the files cannot be removed.
    pub fn discard_incomplete(path: impl AsRef<Path>) -> Result<bool, JournalError> {
        let path = path.as_ref();
        if Self::probe(path) != JournalFile::Incomplete {
            return Ok(false);
        }
        std::fs::remove_file(path).map_err(|source| JournalError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let _ = std::fs::remove_file(wal_path(path));
        let _ = std::fs::remove_file(sibling(path, "-shm"));
        Ok(true)
    }

    fn open_inner(path: &Path, options: Option<JournalOptions>) -> Result<Self, JournalError> {
        if !path.is_file() {
            return Err(JournalError::NotFound {
                path: path.to_path_buf(),
            });
        }
        // Read the log and its index before SQLite's first connection
        // rebuilds the index.
        let wal = WalState::from(wal::inspect(path));
        let Some(options) = options else {
            return Self::open_connection(path, None, wal);
        };
        // Every check on a read-only connection first: a damaged journal is
        // never opened for writing.
        Self::open_connection(path, None, wal.clone())?.refuse_if_damaged()?;
        let mut journal = Self::open_connection(path, Some(options), wal)?;
        match journal.checkpoint() {
            Ok(_) | Err(JournalError::CheckpointBusy { .. }) => Ok(journal),
            Err(e) => Err(e),
        }
    }

    /// The checks [`Journal::open`] makes before writing: the log's damage
    /// signs, SQLite's integrity check, derived rows that name events the
    /// journal lacks.
    fn refuse_if_damaged(&self) -> Result<(), JournalError> {
        let mut problems = self.wal.damage.clone();
        match self.integrity_problems() {
            Ok(rows) => problems.extend(rows),
            Err(e) => problems.push(format!("SQLite's integrity check failed: {e}")),
        }
        let last = self.event_count();
        for table in [
            "breaths",
            "decisions",
            "evaluations",
            "proposals",
            "device_commands",
            "alarms",
            "session_summary",
        ] {
            let sql = format!("SELECT max(event_seq) FROM {table}");
            match self
                .conn
                .query_row(&sql, [], |r| r.get::<_, Option<i64>>(0))
            {
                Ok(Some(seq)) if from_i64(seq) > last => problems.push(format!(
                    "table `{table}` has rows of event {seq}, but the events end at {last} (events were lost)"
                )),
                Ok(_) => {}
                Err(e) => problems.push(format!("table `{table}` cannot be read: {e}")),
            }
        }
        if problems.is_empty() {
            Ok(())
        } else {
            Err(JournalError::Damaged {
                path: self.path.clone(),
                problems,
                events_readable: last,
            })
        }
    }

    /// SQLite's integrity check: its complaints (empty: `ok`).
    fn integrity_problems(&self) -> rusqlite::Result<Vec<String>> {
        let mut stmt = self.conn.prepare("PRAGMA integrity_check(20)")?;
        let rows = stmt.query_map([], |r| r.get::<_, String>(0))?;
        let mut out = Vec::new();
        for row in rows {
            let row = row?;
            if row != "ok" {
                out.push(format!("SQLite's integrity check: {row}"));
            }
        }
        Ok(out)
    }

    /// Fold the write-ahead log into the `.sqlite` file and empty it
    /// (`PRAGMA wal_checkpoint(TRUNCATE)`), so that the file alone holds
    /// every committed event. Returns the frames folded in.
    ///
    /// # Errors
    /// [`JournalError::ReadOnly`], [`JournalError::CheckpointBusy`] if
    /// another connection kept part of the log in use,
    /// [`JournalError::Sqlite`].
    pub fn checkpoint(&mut self) -> Result<u64, JournalError> {
        self.writable()?;
        self.commit_batch()?;
        let (busy, _log, folded): (i64, i64, i64) = self
            .conn
            .query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?))
            })
            .map_err(self.sql("folding in the write-ahead log"))?;
        if busy != 0 {
            return Err(JournalError::CheckpointBusy {
                path: self.path.clone(),
            });
        }
        Ok(from_i64(folded.max(0)))
    }

    /// What the write-ahead log held when the journal was opened.
    pub fn wal(&self) -> &WalState {
        &self.wal
    }

    fn open_connection(
        path: &Path,
        options: Option<JournalOptions>,
        wal: WalState,
    ) -> Result<Self, JournalError> {
        let owned = path.to_path_buf();
        let not_journal = |detail: String| JournalError::NotAJournal {
            path: path.to_path_buf(),
            detail,
        };
        let opened = match options {
            Some(_) => Connection::open_with_flags(
                path,
                OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
            ),
            // A reader leaves the log's index as a crashed writer left it
            // (`readonly_shm`: SQLite then reads the log into its own
            // memory), so that a later resume still sees what it says.
            None if sibling(path, "-shm").is_file() => Connection::open_with_flags(
                sqlite_uri(path, "readonly_shm=1"),
                OpenFlags::SQLITE_OPEN_READ_ONLY
                    | OpenFlags::SQLITE_OPEN_URI
                    | OpenFlags::SQLITE_OPEN_NO_MUTEX,
            ),
            // No log and no index: nothing to recover, no writer (a writer
            // in WAL mode always has its log). Read the file as it is,
            // creating nothing beside it.
            None if !wal_path(path).exists() => Connection::open_with_flags(
                sqlite_uri(path, "immutable=1"),
                OpenFlags::SQLITE_OPEN_READ_ONLY
                    | OpenFlags::SQLITE_OPEN_URI
                    | OpenFlags::SQLITE_OPEN_NO_MUTEX,
            ),
            None => Connection::open_with_flags(
                path,
                OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
            ),
        };
        let mut conn = opened.map_err(|source| JournalError::Sqlite {
            path: owned.clone(),
            context: "opening the file",
            source,
        })?;
        if options.is_none()
            && conn
                .pragma_query_value(None, "application_id", |r| r.get::<_, i32>(0))
                .is_err()
        {
            // SQLite cannot read this log without rebuilding its index (a
            // writer killed as it opened the log): an ordinary reader does.
            // What the index said was read above.
            conn = Connection::open_with_flags(
                path,
                OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
            )
            .map_err(|source| JournalError::Sqlite {
                path: owned.clone(),
                context: "opening the file",
                source,
            })?;
        }
        // The first read of the header tells SQLite files from other files.
        let application_id: i32 =
            match conn.pragma_query_value(None, "application_id", |r| r.get(0)) {
                Ok(id) => id,
                Err(rusqlite::Error::SqliteFailure(e, _)) if e.code == ErrorCode::NotADatabase => {
                    return Err(not_journal("the file is not an SQLite database".into()));
                }
                Err(source) => {
                    return Err(JournalError::Sqlite {
                        path: owned,
                        context: "reading the file header",
                        source,
                    });
                }
            };
        if application_id == 0 {
            let tables: i64 = conn
                .query_row("SELECT count(*) FROM sqlite_master", [], |r| r.get(0))
                .map_err(|source| JournalError::Sqlite {
                    path: owned.clone(),
                    context: "reading the schema",
                    source,
                })?;
            if tables == 0 {
                return Err(JournalError::Incomplete { path: owned });
            }
        }
        if application_id != APPLICATION_ID {
            return Err(not_journal(format!(
                "SQLite database with application_id {application_id:#010x}, expected {APPLICATION_ID:#010x} (\"HILB\")"
            )));
        }
        let version: i64 = conn
            .pragma_query_value(None, "user_version", |r| r.get(0))
            .map_err(|source| JournalError::Sqlite {
                path: owned.clone(),
                context: "reading the schema version",
                source,
            })?;
        if version != i64::from(SCHEMA_VERSION) {
            return Err(JournalError::SchemaVersion {
                path: owned,
                found: version,
                supported: SCHEMA_VERSION,
            });
        }
        if let Some(options) = options {
            Self::configure(&conn, options).map_err(|source| JournalError::Sqlite {
                path: owned.clone(),
                context: "setting WAL mode",
                source,
            })?;
        } else {
            conn.busy_timeout(std::time::Duration::from_secs(5))
                .map_err(|source| JournalError::Sqlite {
                    path: owned.clone(),
                    context: "setting the busy timeout",
                    source,
                })?;
            // A reader never folds the log in when it closes.
            conn.set_db_config(
                rusqlite::config::DbConfig::SQLITE_DBCONFIG_NO_CKPT_ON_CLOSE,
                true,
            )
            .map_err(|source| JournalError::Sqlite {
                path: owned.clone(),
                context: "configuring the reader",
                source,
            })?;
        }
        for table in TABLES {
            let present: Option<i64> = conn
                .query_row(
                    "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?1",
                    [table],
                    |r| r.get(0),
                )
                .optional()
                .map_err(|source| JournalError::Sqlite {
                    path: owned.clone(),
                    context: "reading the schema",
                    source,
                })?;
            if present.is_none() {
                return Err(JournalError::Corrupt {
                    path: owned,
                    detail: format!("table `{table}` is missing"),
                });
            }
        }
        let header = |key: &str| -> Result<String, JournalError> {
            conn.query_row(
                "SELECT value FROM journal_info WHERE key = ?1",
                [key],
                |r| r.get::<_, String>(0),
            )
            .optional()
            .map_err(|source| JournalError::Sqlite {
                path: path.to_path_buf(),
                context: "reading the header",
                source,
            })?
            .ok_or_else(|| JournalError::Corrupt {
                path: path.to_path_buf(),
                detail: format!("header entry `{key}` is missing"),
            })
        };
        let corrupt = |detail: String| JournalError::Corrupt {
            path: path.to_path_buf(),
            detail,
        };
        let format = header("format")?;
        if format != FORMAT_NAME {
            return Err(not_journal(format!(
                "format entry is `{format}`, expected `{FORMAT_NAME}`"
            )));
        }
        let created_unix_ms: i64 = header("created_unix_ms")?
            .parse()
            .map_err(|e| corrupt(format!("header entry `created_unix_ms`: {e}")))?;
        let meta: SessionMeta = serde_json::from_str(&header("meta")?)
            .map_err(|e| corrupt(format!("header entry `meta`: {e}")))?;
        let config: serde_json::Value = serde_json::from_str(&header("config")?)
            .map_err(|e| corrupt(format!("header entry `config`: {e}")))?;
        let mut journal = Self {
            conn,
            path: owned,
            info: JournalInfo {
                schema_version: SCHEMA_VERSION,
                created_unix_ms,
                meta,
            },
            config,
            next_seq: 1,
            in_batch: false,
            read_only: options.is_none(),
            cursors: [(0, 0); Table::ALL],
            wal,
        };
        journal.next_seq = journal.check_sequence()? + 1;
        Ok(journal)
    }

    /// Check that the events are numbered 1..=n without gaps; returns n.
    fn check_sequence(&self) -> Result<u64, JournalError> {
        let (count, min, max): (i64, Option<i64>, Option<i64>) = self
            .conn
            .query_row("SELECT count(*), min(seq), max(seq) FROM events", [], |r| {
                Ok((r.get(0)?, r.get(1)?, r.get(2)?))
            })
            .map_err(self.sql("counting the events"))?;
        match (min, max) {
            (None, None) => Ok(0),
            (Some(1), Some(max)) if max == count => Ok(from_i64(max)),
            (min, max) => Err(JournalError::Corrupt {
                path: self.path.clone(),
                detail: format!(
                    "{count} events numbered {}..={}: the sequence must run 1..={count} without gaps",
                    min.unwrap_or(0),
                    max.unwrap_or(0)
                ),
            }),
        }
    }

    fn sql(&self, context: &'static str) -> impl FnOnce(rusqlite::Error) -> JournalError + use<> {
        let path = self.path.clone();
        move |source| JournalError::Sqlite {
            path,
            context,
            source,
        }
    }

    fn writable(&self) -> Result<(), JournalError> {
        if self.read_only {
            Err(JournalError::ReadOnly {
                path: self.path.clone(),
            })
        } else {
            Ok(())
        }
    }

    /// The journal's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The header written at creation.
    pub fn info(&self) -> &JournalInfo {
        &self.info
    }

    /// The configuration, as JSON.
    pub fn config_json(&self) -> &serde_json::Value {
        &self.config
    }

    /// The configuration, decoded.
    ///
    /// # Errors
    /// [`JournalError::Decode`] if it does not decode as `C`.
    pub fn config<C: DeserializeOwned>(&self) -> Result<C, JournalError> {
        C::deserialize(&self.config).map_err(|source| JournalError::Decode {
            table: "journal_info",
            seq: 0,
            source,
        })
    }

    /// Number of events in the journal (the last sequence number).
    pub fn event_count(&self) -> u64 {
        self.next_seq - 1
    }

    /// The sequence number the next appended event gets.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// Append an event and commit it (unless a batch is open, see
    /// [`Journal::begin_batch`]); returns its sequence number (1, 2, ...).
    ///
    /// When this returns `Ok` outside a batch the event is in the file and
    /// survives the process being killed (and with
    /// [`Durability::Paranoid`], a power loss).
    ///
    /// # Errors
    /// [`JournalError::NonFinite`] for a NaN or infinite time,
    /// [`JournalError::Empty`] for an empty kind, [`JournalError::Encode`],
    /// [`JournalError::ConcurrentWriter`], [`JournalError::ReadOnly`],
    /// [`JournalError::Sqlite`] (disk full, I/O error).
    pub fn append_event<E: Serialize + ?Sized>(
        &mut self,
        session_time_s: f64,
        kind: &str,
        event: &E,
    ) -> Result<u64, JournalError> {
        self.writable()?;
        finite("event session_time_s", session_time_s)?;
        non_empty("event kind", kind)?;
        let payload = encode("event", event)?;
        let seq = self.next_seq;
        let result = self
            .conn
            .prepare_cached(
                "INSERT INTO events (seq, session_time_s, wall_unix_ms, kind, payload) VALUES (?1, ?2, ?3, ?4, ?5)",
            )
            .and_then(|mut stmt| {
                stmt.execute(params![to_i64(seq), session_time_s, now_unix_ms(), kind, payload])
            });
        match result {
            Ok(_) => {
                self.next_seq += 1;
                Ok(seq)
            }
            Err(rusqlite::Error::SqliteFailure(e, _))
                if e.code == ErrorCode::ConstraintViolation =>
            {
                Err(JournalError::ConcurrentWriter {
                    path: self.path.clone(),
                    seq,
                })
            }
            Err(source) => Err(JournalError::Sqlite {
                path: self.path.clone(),
                context: "appending an event",
                source,
            }),
        }
    }

    /// Open a batch: later writes are committed together by
    /// [`Journal::commit_batch`] (or when the journal is closed or dropped).
    /// A crash loses the whole open batch and nothing before it. Use only
    /// where a lost tail is recomputed (replays, `--speed max`). Opening a
    /// batch while one is open does nothing.
    ///
    /// # Errors
    /// [`JournalError::Sqlite`], [`JournalError::ReadOnly`].
    pub fn begin_batch(&mut self) -> Result<(), JournalError> {
        self.writable()?;
        if !self.in_batch {
            self.conn
                .execute_batch("BEGIN IMMEDIATE")
                .map_err(self.sql("opening a batch"))?;
            self.in_batch = true;
        }
        Ok(())
    }

    /// Commit the open batch; does nothing without one.
    ///
    /// # Errors
    /// [`JournalError::Sqlite`].
    pub fn commit_batch(&mut self) -> Result<(), JournalError> {
        if self.in_batch {
            self.conn
                .execute_batch("COMMIT")
                .map_err(self.sql("committing a batch"))?;
            self.in_batch = false;
        }
        Ok(())
    }

    /// Whether a batch is open.
    pub fn in_batch(&self) -> bool {
        self.in_batch
    }

    /// Commit any open batch and close the file, reporting errors that a
    /// drop would swallow.
    ///
    /// # Errors
    /// [`JournalError::Sqlite`].
    pub fn close(mut self) -> Result<(), JournalError> {
        self.commit_batch()?;
        let path = self.path.clone();
        let placeholder = Connection::open_in_memory().map_err(self.sql("closing"))?;
        let conn = std::mem::replace(&mut self.conn, placeholder);
        conn.close().map_err(|(_, source)| JournalError::Sqlite {
            path,
            context: "closing",
            source,
        })
    }

    /// All events in sequence order, payloads decoded as `E` (use
    /// `serde_json::Value` to read any journal).
    ///
    /// # Errors
    /// [`JournalError::Decode`] naming the first event that does not decode,
    /// [`JournalError::Sqlite`].
    pub fn events<E: DeserializeOwned>(&self) -> Result<Vec<JournalEvent<E>>, JournalError> {
        self.events_after(0)
    }

    /// The events with sequence numbers greater than `seq`, in order.
    ///
    /// # Errors
    /// As [`Journal::events`].
    pub fn events_after<E: DeserializeOwned>(
        &self,
        seq: u64,
    ) -> Result<Vec<JournalEvent<E>>, JournalError> {
        let mut stmt = self
            .conn
            .prepare_cached(
                "SELECT seq, session_time_s, wall_unix_ms, kind, payload FROM events WHERE seq > ?1 ORDER BY seq",
            )
            .map_err(self.sql("reading the events"))?;
        let rows = stmt
            .query_map([to_i64(seq)], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, f64>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, String>(3)?,
                    r.get::<_, String>(4)?,
                ))
            })
            .map_err(self.sql("reading the events"))?;
        let mut out = Vec::new();
        for row in rows {
            let (seq, session_time_s, wall_unix_ms, kind, payload) =
                row.map_err(self.sql("reading the events"))?;
            let seq = from_i64(seq);
            let event = serde_json::from_str(&payload).map_err(|source| JournalError::Decode {
                table: "events",
                seq,
                source,
            })?;
            out.push(JournalEvent {
                seq,
                session_time_s,
                wall_unix_ms,
                kind,
                event,
            });
        }
        Ok(out)
    }

    /// Run SQLite's integrity check and the sequence check.
    ///
    /// # Errors
    /// [`JournalError::Corrupt`] with SQLite's first complaint.
    pub fn verify(&self) -> Result<(), JournalError> {
        let result: String = self
            .conn
            .query_row("PRAGMA integrity_check", [], |r| r.get(0))
            .map_err(self.sql("checking integrity"))?;
        if result != "ok" {
            return Err(JournalError::Corrupt {
                path: self.path.clone(),
                detail: result,
            });
        }
        self.check_sequence().map(|_| ())
    }

    fn ordinal(&mut self, table: Table, event_seq: u64) -> Result<u64, JournalError> {
        self.writable()?;
        let last = self.next_seq - 1;
        if event_seq == 0 || event_seq > last {
            return Err(JournalError::UnknownEvent {
                table: table.name(),
                event_seq,
                last,
            });
        }
        let cursor = &mut self.cursors[table as usize];
        if cursor.0 == event_seq {
            cursor.1 += 1;
        } else {
            *cursor = (event_seq, 0);
        }
        Ok(cursor.1)
    }

    fn insert(
        &self,
        sql: &'static str,
        params: impl rusqlite::Params,
        context: &'static str,
    ) -> Result<(), JournalError> {
        self.conn
            .prepare_cached(sql)
            .and_then(|mut stmt| stmt.execute(params))
            .map(|_| ())
            .map_err(self.sql(context))
    }

    /// Record how a breath was handled.
    ///
    /// # Errors
    /// [`JournalError::UnknownEvent`], [`JournalError::NonFinite`],
    /// [`JournalError::Encode`], [`JournalError::Sqlite`].
    pub fn record_breath<P: Serialize>(&mut self, row: &BreathRow<P>) -> Result<(), JournalError> {
        finite("breath session_time_s", row.session_time_s)?;
        let payload = encode("breath", &row.payload)?;
        let ordinal = self.ordinal(Table::Breaths, row.event_seq)?;
        let (accepted, reason) = match &row.verdict {
            BreathVerdict::Accepted => (true, None),
            BreathVerdict::Rejected { reason } => (false, Some(reason.as_str())),
        };
        self.insert(
            "INSERT OR REPLACE INTO breaths (event_seq, ordinal, session_time_s, evaluation, accepted, reason, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                row.evaluation.map(to_i64),
                accepted,
                reason,
                payload
            ],
            "recording a breath",
        )
    }

    /// Record a stopping decision.
    ///
    /// # Errors
    /// As [`Journal::record_breath`].
    pub fn record_decision<P: Serialize>(
        &mut self,
        row: &DecisionRow<P>,
    ) -> Result<(), JournalError> {
        finite("decision session_time_s", row.session_time_s)?;
        let payload = encode("decision", &row.payload)?;
        let ordinal = self.ordinal(Table::Decisions, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO decisions (event_seq, ordinal, session_time_s, evaluation, stop, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                to_i64(row.evaluation),
                row.stop,
                payload
            ],
            "recording a decision",
        )
    }

    /// Record a finished evaluation.
    ///
    /// # Errors
    /// As [`Journal::record_breath`].
    pub fn record_evaluation<P: Serialize>(
        &mut self,
        row: &EvaluationRow<P>,
    ) -> Result<(), JournalError> {
        finite("evaluation start_s", row.start_s)?;
        finite("evaluation end_s", row.end_s)?;
        let payload = encode("evaluation", &row.payload)?;
        let ordinal = self.ordinal(Table::Evaluations, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO evaluations (event_seq, ordinal, evaluation, start_s, end_s, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                to_i64(row.evaluation),
                row.start_s,
                row.end_s,
                payload
            ],
            "recording an evaluation",
        )
    }

    /// Record a proposal.
    ///
    /// # Errors
    /// As [`Journal::record_breath`]; [`JournalError::Empty`] for an empty proposer.
    pub fn record_proposal<P: Serialize>(
        &mut self,
        row: &ProposalRow<P>,
    ) -> Result<(), JournalError> {
        finite("proposal session_time_s", row.session_time_s)?;
        non_empty("proposer", &row.proposer)?;
        let payload = encode("proposal", &row.payload)?;
        let ordinal = self.ordinal(Table::Proposals, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO proposals (event_seq, ordinal, session_time_s, evaluation, proposer, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                row.evaluation.map(to_i64),
                row.proposer,
                payload
            ],
            "recording a proposal",
        )
    }

    /// Record a device command and its outcome.
    ///
    /// # Errors
    /// As [`Journal::record_breath`].
    pub fn record_device_command<P: Serialize>(
        &mut self,
        row: &DeviceCommandRow<P>,
    ) -> Result<(), JournalError> {
        finite("device command session_time_s", row.session_time_s)?;
        let payload = encode("device command", &row.payload)?;
        let ordinal = self.ordinal(Table::DeviceCommands, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO device_commands (event_seq, ordinal, session_time_s, delivered, payload) VALUES (?1, ?2, ?3, ?4, ?5)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                row.delivered,
                payload
            ],
            "recording a device command",
        )
    }

    /// Record an alarm.
    ///
    /// # Errors
    /// As [`Journal::record_breath`]; [`JournalError::Empty`] for an empty kind.
    pub fn record_alarm<P: Serialize>(&mut self, row: &AlarmRow<P>) -> Result<(), JournalError> {
        finite("alarm session_time_s", row.session_time_s)?;
        non_empty("alarm kind", &row.kind)?;
        let payload = encode("alarm", &row.payload)?;
        let ordinal = self.ordinal(Table::Alarms, row.event_seq)?;
        self.insert(
            "INSERT OR REPLACE INTO alarms (event_seq, ordinal, session_time_s, kind, message, payload) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                to_i64(row.event_seq),
                to_i64(ordinal),
                row.session_time_s,
                row.kind,
                row.message,
                payload
            ],
            "recording an alarm",
        )
    }

    /// Record (or replace) the session's final summary.
    ///
    /// # Errors
    /// [`JournalError::UnknownEvent`], [`JournalError::Encode`], [`JournalError::Sqlite`].
    pub fn record_session_summary<S: Serialize + ?Sized>(
        &mut self,
        event_seq: u64,
        summary: &S,
    ) -> Result<(), JournalError> {
        self.writable()?;
        let last = self.next_seq - 1;
        if event_seq == 0 || event_seq > last {
            return Err(JournalError::UnknownEvent {
                table: "session_summary",
                event_seq,
                last,
            });
        }
        let payload = encode("session summary", summary)?;
        self.insert(
            "INSERT OR REPLACE INTO session_summary (id, event_seq, payload) VALUES (1, ?1, ?2)",
            params![to_i64(event_seq), payload],
            "recording the session summary",
        )
    }

    /// The session's final summary, if one was recorded.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn session_summary<S: DeserializeOwned>(&self) -> Result<Option<S>, JournalError> {
        let row: Option<(i64, String)> = self
            .conn
            .query_row(
                "SELECT event_seq, payload FROM session_summary WHERE id = 1",
                [],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .optional()
            .map_err(self.sql("reading the session summary"))?;
        row.map(|(seq, payload)| {
            serde_json::from_str(&payload).map_err(|source| JournalError::Decode {
                table: "session_summary",
                seq: from_i64(seq),
                source,
            })
        })
        .transpose()
    }

    fn read_rows<T, P: DeserializeOwned>(
        &self,
        table: &'static str,
        sql: &'static str,
        build: impl Fn(&rusqlite::Row<'_>) -> rusqlite::Result<(u64, String, Box<dyn FnOnce(P) -> T>)>,
    ) -> Result<Vec<T>, JournalError> {
        let mut stmt = self
            .conn
            .prepare_cached(sql)
            .map_err(self.sql("reading rows"))?;
        let mut rows = stmt.query([]).map_err(self.sql("reading rows"))?;
        let mut out = Vec::new();
        while let Some(row) = rows.next().map_err(self.sql("reading rows"))? {
            let (seq, payload, make) = build(row).map_err(self.sql("reading rows"))?;
            let payload: P = serde_json::from_str(&payload)
                .map_err(|source| JournalError::Decode { table, seq, source })?;
            out.push(make(payload));
        }
        Ok(out)
    }

    /// All breath rows in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn breaths<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<BreathRow<P>>, JournalError> {
        self.read_rows(
            "breaths",
            "SELECT event_seq, session_time_s, evaluation, accepted, reason, payload FROM breaths ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let evaluation = r.get::<_, Option<i64>>(2)?.map(from_i64);
                let accepted: bool = r.get(3)?;
                let reason: Option<String> = r.get(4)?;
                let verdict = if accepted {
                    BreathVerdict::Accepted
                } else {
                    BreathVerdict::Rejected {
                        reason: reason.unwrap_or_default(),
                    }
                };
                Ok((
                    event_seq,
                    r.get(5)?,
                    Box::new(move |payload| BreathRow {
                        event_seq,
                        session_time_s,
                        evaluation,
                        verdict,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All decisions in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn decisions<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<DecisionRow<P>>, JournalError> {
        self.read_rows(
            "decisions",
            "SELECT event_seq, session_time_s, evaluation, stop, payload FROM decisions ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let evaluation = from_i64(r.get(2)?);
                let stop: bool = r.get(3)?;
                Ok((
                    event_seq,
                    r.get(4)?,
                    Box::new(move |payload| DecisionRow {
                        event_seq,
                        session_time_s,
                        evaluation,
                        stop,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All finished evaluations, ordered by evaluation index.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn evaluations<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<EvaluationRow<P>>, JournalError> {
        self.read_rows(
            "evaluations",
            "SELECT event_seq, evaluation, start_s, end_s, payload FROM evaluations ORDER BY evaluation, event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let evaluation = from_i64(r.get(1)?);
                let start_s: f64 = r.get(2)?;
                let end_s: f64 = r.get(3)?;
                Ok((
                    event_seq,
                    r.get(4)?,
                    Box::new(move |payload| EvaluationRow {
                        event_seq,
                        evaluation,
                        start_s,
                        end_s,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All proposals in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn proposals<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<ProposalRow<P>>, JournalError> {
        self.read_rows(
            "proposals",
            "SELECT event_seq, session_time_s, evaluation, proposer, payload FROM proposals ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let evaluation = r.get::<_, Option<i64>>(2)?.map(from_i64);
                let proposer: String = r.get(3)?;
                Ok((
                    event_seq,
                    r.get(4)?,
                    Box::new(move |payload| ProposalRow {
                        event_seq,
                        session_time_s,
                        evaluation,
                        proposer,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All device commands in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn device_commands<P: DeserializeOwned + 'static>(
        &self,
    ) -> Result<Vec<DeviceCommandRow<P>>, JournalError> {
        self.read_rows(
            "device_commands",
            "SELECT event_seq, session_time_s, delivered, payload FROM device_commands ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let delivered: bool = r.get(2)?;
                Ok((
                    event_seq,
                    r.get(3)?,
                    Box::new(move |payload| DeviceCommandRow {
                        event_seq,
                        session_time_s,
                        delivered,
                        payload,
                    }),
                ))
            },
        )
    }

    /// All alarms in event order.
    ///
    /// # Errors
    /// [`JournalError::Decode`], [`JournalError::Sqlite`].
    pub fn alarms<P: DeserializeOwned + 'static>(&self) -> Result<Vec<AlarmRow<P>>, JournalError> {
        self.read_rows(
            "alarms",
            "SELECT event_seq, session_time_s, kind, message, payload FROM alarms ORDER BY event_seq, ordinal",
            |r| {
                let event_seq = from_i64(r.get(0)?);
                let session_time_s: f64 = r.get(1)?;
                let kind: String = r.get(2)?;
                let message: String = r.get(3)?;
                Ok((
                    event_seq,
                    r.get(4)?,
                    Box::new(move |payload| AlarmRow {
                        event_seq,
                        session_time_s,
                        kind,
                        message,
                        payload,
                    }),
                ))
            },
        )
    }

    fn grouped(&self, sql: &'static str) -> Result<BTreeMap<String, u64>, JournalError> {
        let mut stmt = self
            .conn
            .prepare_cached(sql)
            .map_err(self.sql("summarising"))?;
        let rows = stmt
            .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)?)))
            .map_err(self.sql("summarising"))?;
        let mut out = BTreeMap::new();
        for row in rows {
            let (key, count) = row.map_err(self.sql("summarising"))?;
            out.insert(key, from_i64(count));
        }
        Ok(out)
    }

    fn count(&self, sql: &'static str) -> Result<u64, JournalError> {
        self.conn
            .query_row(sql, [], |r| r.get::<_, i64>(0))
            .map(from_i64)
            .map_err(self.sql("summarising"))
    }

    /// Counts over the whole journal.
    ///
    /// # Errors
    /// [`JournalError::Sqlite`], [`JournalError::Decode`] (session summary).
    pub fn summary(&self) -> Result<JournalSummary, JournalError> {
        let (first_time_s, last_time_s): (Option<f64>, Option<f64>) = self
            .conn
            .query_row(
                "SELECT (SELECT session_time_s FROM events ORDER BY seq ASC LIMIT 1), (SELECT session_time_s FROM events ORDER BY seq DESC LIMIT 1)",
                [],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .map_err(self.sql("summarising"))?;
        Ok(JournalSummary {
            info: self.info.clone(),
            events: self.count("SELECT count(*) FROM events")?,
            events_by_kind: self.grouped("SELECT kind, count(*) FROM events GROUP BY kind")?,
            first_time_s,
            last_time_s,
            breaths_accepted: self.count("SELECT count(*) FROM breaths WHERE accepted")?,
            breaths_rejected: self.count("SELECT count(*) FROM breaths WHERE NOT accepted")?,
            rejected_by_reason: self.grouped(
                "SELECT coalesce(reason, ''), count(*) FROM breaths WHERE NOT accepted GROUP BY reason",
            )?,
            decisions: self.count("SELECT count(*) FROM decisions")?,
            evaluations: self.count("SELECT count(*) FROM evaluations")?,
            proposals_by_proposer: self
                .grouped("SELECT proposer, count(*) FROM proposals GROUP BY proposer")?,
            device_commands_sent: self
                .count("SELECT count(*) FROM device_commands WHERE delivered")?,
            device_commands_failed: self
                .count("SELECT count(*) FROM device_commands WHERE NOT delivered")?,
            alarms_by_kind: self.grouped("SELECT kind, count(*) FROM alarms GROUP BY kind")?,
            session: self.session_summary()?,
        })
    }
}

impl Drop for Journal {
    fn drop(&mut self) {
        if self.in_batch {
            // Best effort: `close` reports this error; a drop cannot.
            let _ = self.conn.execute_batch("COMMIT");
        }
    }
}

impl From<wal::WalReport> for WalState {
    fn from(r: wal::WalReport) -> Self {
        Self {
            wal_bytes: r.wal_bytes,
            frames_recovered: r.recovered_frames,
            frames_in_file: r.frames_in_file,
            damage: r.damage,
        }
    }
}

mod wal;

#[cfg(test)]
mod tests;
