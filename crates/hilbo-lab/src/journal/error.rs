//! Why a journal operation failed ([`JournalError`]): one variant per
//! cause, each naming the file and what to do about it.

use std::path::PathBuf;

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
