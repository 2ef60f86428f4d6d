//! Creating and opening a journal: a new journal is built under a
//! temporary name and published without ever replacing a file; an existing
//! one is checked for its format, schema version, damage and a second
//! writer before it is used. The file helpers that do this safely live here.

use std::path::{Path, PathBuf};

use rusqlite::{Connection, ErrorCode, OpenFlags, OptionalExtension, params};
use serde::Serialize;

use super::{
    APPLICATION_ID, Durability, FORMAT_NAME, Journal, JournalError, JournalFile, JournalInfo,
    JournalOptions, SCHEMA, SCHEMA_VERSION, SessionMeta, TABLES, Table, WalState, encode, from_i64,
    now_unix_ms, wal,
};

pub(super) fn wal_path(path: &Path) -> PathBuf {
    sibling(path, "-wal")
}

pub(super) fn sibling(path: &Path, suffix: &str) -> PathBuf {
    let mut name = path.as_os_str().to_os_string();
    name.push(suffix);
    PathBuf::from(name)
}

/// `file:PATH?QUERY`, the path percent-encoded (SQLite, "URI Filenames").
pub(super) fn sqlite_uri(path: &Path, query: &str) -> String {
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
pub(super) fn partial_path(path: &Path) -> PathBuf {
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
pub(super) fn remove_stale_partials(path: &Path) {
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

pub(super) fn remove_with_log(path: &Path) {
    let _ = std::fs::remove_file(path);
    let _ = std::fs::remove_file(wal_path(path));
    let _ = std::fs::remove_file(sibling(path, "-shm"));
}

/// Give the built file `temp` the name `path`, never replacing a file
/// there: a hard link (atomic, fails if the name is taken), or on a file
/// system without hard links a rename after checking the name is free.
pub(super) fn publish(temp: &Path, path: &Path) -> Result<(), JournalError> {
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
pub(super) fn sync_parent(path: &Path) -> std::io::Result<()> {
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
    pub(super) fn build(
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

    pub(super) fn configure(conn: &Connection, options: JournalOptions) -> rusqlite::Result<()> {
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

    pub(super) fn open_inner(
        path: &Path,
        options: Option<JournalOptions>,
    ) -> Result<Self, JournalError> {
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
    pub(super) fn refuse_if_damaged(&self) -> Result<(), JournalError> {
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
    pub(super) fn integrity_problems(&self) -> rusqlite::Result<Vec<String>> {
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

    pub(super) fn open_connection(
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
    pub(super) fn check_sequence(&self) -> Result<u64, JournalError> {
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
}
