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

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use rusqlite::{Connection, ErrorCode, params};
use serde::Serialize;
use serde::de::DeserializeOwned;

mod error;
mod open;
mod rows;
mod tables;
mod wal;

pub use error::JournalError;
pub use rows::{
    AlarmRow, BreathRow, BreathVerdict, DecisionRow, DeviceCommandRow, Durability, EvaluationRow,
    JournalEvent, JournalFile, JournalInfo, JournalOptions, JournalSummary, ProposalRow,
    SessionMeta, WalState,
};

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

impl Journal {
    /// What the write-ahead log held when the journal was opened.
    pub fn wal(&self) -> &WalState {
        &self.wal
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

#[cfg(test)]
mod tests;
