//! Live cart files: `--source cosmed-live:DIR` and `--source parvo-live:FILE`.
//!
//! The cart's own software writes the breaths to a file as they are
//! measured; hilbo follows the file ([`super::follow`]) and decodes each new
//! row with the decoder `hilbo estimate` uses for the same export
//! ([`crate::breaths::rows`]), so a row is the same breath, or is rejected
//! for the same reason, live and afterwards. The session time is the
//! cart's clock (the rows' times), as for a TCP bridge.
//!
//! - **`cosmed-live:DIR`**: COSMED Omnia's real-time output folder. The
//!   newest text file in `DIR` (by modification time; `.txt`, `.csv`,
//!   `.tsv`, `.dat`, `.xls` text; hidden and `~$` lock files ignored) is
//!   followed, decoded by [`crate::breaths::rows::OmniaRows`]. When a new
//!   file appears (Omnia starts a new test), hilbo follows it from its
//!   start and says so in the journal; a file that was already there when
//!   the source opened is never switched to, even if it is saved again.
//! - **`parvo-live:FILE`**: the CSV that Parvo Medics TrueOne writes as the
//!   test runs, decoded by [`crate::breaths::rows::ParvoRows`]. The rows after
//!   the breath table (the `Events` section Parvo writes at the end) are not
//!   breaths.
//!
//! # Where reading starts
//!
//! A file that exists when the session opens is followed from its end: its
//! header is read, but its breaths were measured before the session and
//! before the device was sent anything, so they are not the session's (the
//! runner prints how many were passed over). A file created after the
//! source opened is read from its start. On `--resume` the same holds: the
//! breaths written while hilbo was not running are passed over, as a TCP
//! bridge would not have delivered them either.
//!
//! # A file that changes under the reader
//!
//! Replaced, truncated or rewritten files are detected by
//! [`super::follow::Follower`], reported as [`SourceItem::Changed`] (the
//! runner journals it as an alarm) and never read twice: a file saved again
//! with the same first bytes goes on after them; a file with other content
//! is decoded again from its start, and its breaths up to the last breath
//! already read (on the cart's clock) are passed over, counted in the
//! report. A read error (a file locked by the writer, a network share that
//! went away) is reported once and retried at every poll; it does not end
//! the session.

use std::collections::VecDeque;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{Duration, SystemTime};

use super::follow::{FollowItem, Follower};
use super::{ActivityMonitor, LineError, SourceActivity, SourceError, SourceItem};
use crate::breaths::rows::{OmniaRows, ParvoRows, RowOutcome, csv_cells};

/// How often a live file is polled.
pub const POLL_INTERVAL: Duration = Duration::from_millis(100);

/// Which cart writes the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum LiveFormat {
    /// COSMED Omnia real-time output folder.
    CosmedDir,
    /// Parvo Medics TrueOne CSV written as the test runs.
    ParvoFile,
}

impl LiveFormat {
    /// The `--source` scheme.
    pub fn scheme(self) -> &'static str {
        match self {
            LiveFormat::CosmedDir => "cosmed-live",
            LiveFormat::ParvoFile => "parvo-live",
        }
    }
}

/// A live cart file's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    format: LiveFormat,
    path: PathBuf,
    max_line_bytes: usize,
    poll: Duration,
}

impl LiveConfig {
    /// Follow `path` (a folder for [`LiveFormat::CosmedDir`], a file for
    /// [`LiveFormat::ParvoFile`]).
    pub fn new(format: LiveFormat, path: impl Into<PathBuf>, max_line_bytes: usize) -> Self {
        Self {
            format,
            path: path.into(),
            max_line_bytes,
            poll: POLL_INTERVAL,
        }
    }

    /// Poll every `poll` (at least 1 ms).
    pub fn with_poll_interval(mut self, poll: Duration) -> Self {
        self.poll = poll.max(Duration::from_millis(1));
        self
    }

    /// The cart.
    pub fn format(&self) -> LiveFormat {
        self.format
    }

    /// The folder or file followed.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Check what can be checked before the session: the folder exists
    /// (Omnia), the file's folder exists (Parvo; the file itself may come
    /// later).
    ///
    /// # Errors
    /// [`SourceError::Open`] naming the path.
    pub fn check(&self) -> Result<(), SourceError> {
        let open = |source| SourceError::Open {
            path: self.path.clone(),
            source,
        };
        match self.format {
            LiveFormat::CosmedDir => {
                let meta = std::fs::metadata(&self.path).map_err(open)?;
                if !meta.is_dir() {
                    return Err(open(std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        "cosmed-live: needs the folder Omnia writes its real-time output to, not a file",
                    )));
                }
            }
            LiveFormat::ParvoFile => {
                if std::fs::metadata(&self.path).is_ok_and(|m| m.is_dir()) {
                    return Err(open(std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        "parvo-live: needs the CSV file TrueOne writes, not a folder",
                    )));
                }
                let parent = match self.path.parent() {
                    Some(p) if !p.as_os_str().is_empty() => p,
                    _ => Path::new("."),
                };
                if !std::fs::metadata(parent).is_ok_and(|m| m.is_dir()) {
                    return Err(open(std::io::Error::new(
                        std::io::ErrorKind::NotFound,
                        format!(
                            "its folder {} does not exist (the file itself may come later, its folder may not)",
                            parent.display()
                        ),
                    )));
                }
            }
        }
        Ok(())
    }
}

impl fmt::Display for LiveConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.format.scheme(), self.path.display())
    }
}

#[derive(Debug)]
enum Decoder {
    Omnia(OmniaRows),
    Parvo(ParvoRows),
}

impl Decoder {
    fn new(format: LiveFormat) -> Self {
        match format {
            LiveFormat::CosmedDir => Decoder::Omnia(OmniaRows::new()),
            LiveFormat::ParvoFile => Decoder::Parvo(ParvoRows::new()),
        }
    }

    fn row(&mut self, line: &str) -> RowOutcome {
        match self {
            Decoder::Omnia(d) => d.row(line),
            Decoder::Parvo(d) => match csv_cells(line) {
                Ok(cells) => d.row(&cells),
                Err(e) if d.has_header() && !d.ended() => RowOutcome::Rejected(e),
                Err(_) => RowOutcome::Skip,
            },
        }
    }
}

/// An opened live cart file.
#[derive(Debug)]
pub struct LiveSource {
    config: LiveConfig,
    follower: Option<Follower>,
    decoder: Decoder,
    pending: VecDeque<SourceItem>,
    activity: ActivityMonitor,
    /// The latest breath time handed out (cart clock).
    last_time_s: Option<f64>,
    /// After a restart with other content: pass over breaths up to this time.
    pass_until_s: Option<f64>,
    passed: u64,
    /// The breaths already in the file(s) when the source opened.
    backlog: u64,
    /// A read error has been reported and not yet cleared.
    failing: bool,
    /// Whether the followed file existed when the source opened.
    existed: bool,
    /// The Omnia folder's files seen so far: only a file not among them
    /// is a new test (an old file saved again is not).
    known: std::collections::HashSet<PathBuf>,
}

/// Whether a folder entry may be Omnia's real-time output.
fn is_candidate(path: &Path) -> bool {
    let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
        return false;
    };
    if name.starts_with('.') || name.starts_with("~$") {
        return false;
    }
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    matches!(ext.as_deref(), Some("txt" | "csv" | "tsv" | "dat" | "xls"))
}

/// The candidate files of `dir` with their modification times.
fn candidates(dir: &Path) -> std::io::Result<Vec<(PathBuf, SystemTime)>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir)? {
        let Ok(entry) = entry else { continue };
        let path = entry.path();
        if !is_candidate(&path) {
            continue;
        }
        let Ok(meta) = entry.metadata() else { continue };
        if !meta.is_file() {
            continue;
        }
        let Ok(modified) = meta.modified() else {
            continue;
        };
        out.push((path, modified));
    }
    Ok(out)
}

/// The newest of `files` (modification time, then name).
fn newest(files: impl IntoIterator<Item = (PathBuf, SystemTime)>) -> Option<PathBuf> {
    files
        .into_iter()
        .max_by(|a, b| (a.1, &a.0).cmp(&(b.1, &b.0)))
        .map(|(p, _)| p)
}

impl LiveSource {
    /// Open the source: the folder or file is checked, and the file that
    /// exists now is followed from its end (its header read).
    ///
    /// # Errors
    /// [`SourceError::Open`] naming the path.
    pub fn open(config: &LiveConfig) -> Result<Self, SourceError> {
        config.check()?;
        let mut source = Self {
            config: config.clone(),
            follower: None,
            decoder: Decoder::new(config.format),
            pending: VecDeque::new(),
            activity: ActivityMonitor::new(true),
            last_time_s: None,
            pass_until_s: None,
            passed: 0,
            backlog: 0,
            failing: false,
            existed: false,
            known: std::collections::HashSet::new(),
        };
        let open = |source| SourceError::Open {
            path: config.path.clone(),
            source,
        };
        let existing = match config.format {
            LiveFormat::CosmedDir => {
                let files = candidates(&config.path).map_err(open)?;
                source.known = files.iter().map(|f| f.0.clone()).collect();
                newest(files)
            }
            LiveFormat::ParvoFile => Some(config.path.clone()),
        };
        if let Some(path) = existing {
            source.existed = path.is_file();
            let follower = Follower::new(&path, true, config.max_line_bytes).map_err(|source| {
                SourceError::Open {
                    path: path.clone(),
                    source,
                }
            })?;
            let before = follower
                .lines_before()
                .map_err(|source| SourceError::Open {
                    path: path.clone(),
                    source,
                })?;
            for line in before {
                if let RowOutcome::Breath(b) = source.decoder.row(&line) {
                    source.backlog += 1;
                    source.last_time_s = Some(b.time_s);
                }
            }
            source.follower = Some(follower);
        }
        Ok(source)
    }

    /// The breaths already in the file when the source opened (not the
    /// session's).
    pub fn backlog(&self) -> u64 {
        self.backlog
    }

    /// The file followed now, if any.
    pub fn current_file(&self) -> Option<&Path> {
        self.follower.as_ref().map(Follower::path)
    }

    /// The file that existed when the source opened and is followed from
    /// its end; `None` when the source waits for the cart to create one.
    pub fn followed_at_open(&self) -> Option<&Path> {
        self.current_file().filter(|_| self.existed)
    }

    /// What the source has received, on the wall clock.
    pub fn activity(&self) -> SourceActivity {
        self.activity.snapshot()
    }

    /// The next item. A live file does not end: this waits for the cart.
    ///
    /// Cancel-safe: items are queued before any wait.
    ///
    /// # Errors
    /// None today (read errors are reported as [`SourceItem::Changed`] and
    /// retried); the signature matches the other sources.
    pub async fn next(&mut self) -> Result<Option<SourceItem>, SourceError> {
        loop {
            if let Some(item) = self.pending.pop_front() {
                if !matches!(item, SourceItem::Changed { .. }) {
                    self.activity.line(Some(&item));
                }
                return Ok(Some(item));
            }
            self.poll();
            if self.pending.is_empty() {
                tokio::time::sleep(self.config.poll).await;
            }
        }
    }

    fn changed(&mut self, message: String) {
        self.pending.push_back(SourceItem::Changed { message });
    }

    /// Follow `path`, a file that appeared in the Omnia folder after the
    /// source opened, from its start.
    fn follow_new(&mut self, path: PathBuf) {
        if let Some(old) = self.current_file() {
            let message = format!(
                "a new file {} appeared in {} (a new test?): following it from its start instead of {}",
                path.display(),
                self.config.path.display(),
                old.display()
            );
            self.changed(message);
        }
        match Follower::new(&path, false, self.config.max_line_bytes) {
            Ok(f) => {
                self.follower = Some(f);
                self.decoder = Decoder::new(self.config.format);
            }
            Err(e) => self.read_failed(&path, &e),
        }
    }

    /// Look for a new Omnia file; read what the followed file gained.
    fn poll(&mut self) {
        if self.config.format == LiveFormat::CosmedDir {
            match candidates(&self.config.path) {
                Ok(files) => {
                    let fresh: Vec<_> = files
                        .into_iter()
                        .filter(|f| !self.known.contains(&f.0))
                        .collect();
                    self.known.extend(fresh.iter().map(|f| f.0.clone()));
                    if let Some(path) = newest(fresh) {
                        self.follow_new(path);
                    }
                }
                Err(e) => {
                    let dir = self.config.path.clone();
                    self.read_failed(&dir, &e);
                }
            }
        }
        let Some(follower) = self.follower.as_mut() else {
            return;
        };
        let mut items = Vec::new();
        if let Err(e) = follower.poll(&mut items) {
            let path = follower.path().to_path_buf();
            self.read_failed(&path, &e);
        } else if self.failing {
            self.failing = false;
            let path = follower.path().display().to_string();
            self.changed(format!("{path} can be read again"));
        }
        for item in items {
            self.decode(item);
        }
    }

    fn read_failed(&mut self, path: &Path, e: &std::io::Error) {
        if !self.failing {
            self.failing = true;
            self.changed(format!(
                "cannot read {}: {e}; retrying every {} ms",
                path.display(),
                self.config.poll.as_millis()
            ));
        }
    }

    fn decode(&mut self, item: FollowItem) {
        match item {
            FollowItem::Changed(message) => self.changed(message),
            FollowItem::Restarted => {
                self.decoder = Decoder::new(self.config.format);
                self.pass_until_s = self.last_time_s;
                self.passed = 0;
            }
            FollowItem::TooLong { number, start, len } => {
                self.pending.push_back(SourceItem::Malformed {
                    line_number: number,
                    line: start,
                    reason: LineError::TooLong {
                        len,
                        max: self.config.max_line_bytes,
                    },
                });
            }
            FollowItem::Line { number, text } => match self.decoder.row(&text) {
                RowOutcome::Breath(b) => {
                    if let Some(until) = self.pass_until_s {
                        if b.time_s <= until {
                            self.passed += 1;
                            return;
                        }
                        self.pass_until_s = None;
                        let message = format!(
                            "{} breath(s) up to t = {until} s were passed over: they had been read before the file changed",
                            self.passed
                        );
                        self.changed(message);
                    }
                    self.last_time_s = Some(self.last_time_s.map_or(b.time_s, |t| t.max(b.time_s)));
                    self.pending.push_back(SourceItem::Breath {
                        line_number: number,
                        time_s: b.time_s,
                        vo2_ml_min: b.vo2_ml_min,
                        vco2_ml_min: b.vco2_ml_min,
                        marker: b.marker,
                    });
                }
                RowOutcome::Rejected(reason) => {
                    if self.pass_until_s.is_none() {
                        self.pending.push_back(SourceItem::Malformed {
                            line_number: number,
                            line: text,
                            reason,
                        });
                    }
                }
                RowOutcome::Skip | RowOutcome::Header | RowOutcome::End => {}
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::source::{DEFAULT_MAX_LINE_BYTES, SourceSpec, SourceSpecError};

    fn config(format: LiveFormat, path: &Path) -> LiveConfig {
        LiveConfig::new(format, path, DEFAULT_MAX_LINE_BYTES)
            .with_poll_interval(Duration::from_millis(5))
    }

    async fn next(s: &mut LiveSource) -> SourceItem {
        tokio::time::timeout(Duration::from_secs(10), s.next())
            .await
            .expect("an item in time")
            .expect("no error")
            .expect("a live source does not end")
    }

    #[test]
    fn addresses_parse_and_are_checked() {
        let SourceSpec::Live(c) = SourceSpec::parse("cosmed-live:/data/omnia").unwrap() else {
            panic!()
        };
        assert_eq!(c.format(), LiveFormat::CosmedDir);
        assert_eq!(c.to_string(), "cosmed-live:/data/omnia");
        assert!(matches!(
            SourceSpec::parse("parvo-live:"),
            Err(SourceSpecError::EmptyPath(_))
        ));
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("x.csv");
        std::fs::write(&file, "").unwrap();
        let e = config(LiveFormat::CosmedDir, &file).check().unwrap_err();
        assert!(e.to_string().contains("not a file"), "{e}");
        let e = config(LiveFormat::ParvoFile, dir.path())
            .check()
            .unwrap_err();
        assert!(e.to_string().contains("not a folder"), "{e}");
        let missing = dir.path().join("no/such/parvo.csv");
        let e = config(LiveFormat::ParvoFile, &missing).check().unwrap_err();
        assert!(e.to_string().contains("its folder"), "{e}");
        assert!(
            config(LiveFormat::CosmedDir, &dir.path().join("none"))
                .check()
                .is_err()
        );
    }

    #[tokio::test]
    async fn a_new_omnia_file_is_followed_from_its_start_and_an_old_one_never() {
        let dir = tempfile::tempdir().unwrap();
        let first = dir.path().join("a.txt");
        std::fs::write(&first, "t\tVO2\tVCO2\n0:00:01\t1000\t850\n").unwrap();
        std::fs::write(dir.path().join("~$lock.txt"), "t\tVO2\tVCO2\n").unwrap();
        let mut s = LiveSource::open(&config(LiveFormat::CosmedDir, dir.path())).unwrap();
        assert_eq!(s.backlog(), 1);
        assert_eq!(s.followed_at_open(), Some(first.as_path()));
        std::fs::OpenOptions::new()
            .append(true)
            .open(&first)
            .and_then(|mut f| std::io::Write::write_all(&mut f, b"0:00:03\t1010\tx\n"))
            .unwrap();
        let SourceItem::Malformed {
            line_number,
            reason,
            ..
        } = next(&mut s).await
        else {
            panic!()
        };
        assert_eq!(line_number, 3);
        assert!(reason.to_string().contains("VCO2"), "{reason}");
        // An old file saved again is not a new test: nothing is read from it.
        let old = dir.path().join("0.txt");
        std::thread::sleep(Duration::from_millis(20));
        std::fs::write(&old, "t\tVO2\tVCO2\n0:00:09\t900\t800\n").unwrap();
        // (0.txt is new to the source, so make it known first.)
        s.poll();
        let SourceItem::Changed { message } = next(&mut s).await else {
            panic!()
        };
        assert!(message.contains("0.txt"), "{message}");
        assert!(matches!(next(&mut s).await, SourceItem::Breath { time_s, .. } if time_s == 9.0));
        std::thread::sleep(Duration::from_millis(20));
        std::fs::write(
            &first,
            "t\tVO2\tVCO2\n0:00:01\t1000\t850\n0:00:02\t1000\t850\n",
        )
        .unwrap();
        s.poll();
        assert!(s.pending.is_empty(), "{:?}", s.pending);
        assert_eq!(s.current_file(), Some(old.as_path()));
        // A new test: a new file, read from its first row.
        std::thread::sleep(Duration::from_millis(20));
        let second = dir.path().join("b.txt");
        std::fs::write(&second, "t;VO2;VCO2\n0:00:02;1,2;1,0\n").unwrap();
        let SourceItem::Changed { message } = next(&mut s).await else {
            panic!()
        };
        assert!(message.contains("b.txt"), "{message}");
        let SourceItem::Breath {
            line_number,
            time_s,
            vo2_ml_min,
            ..
        } = next(&mut s).await
        else {
            panic!()
        };
        assert_eq!((line_number, time_s, vo2_ml_min), (2, 2.0, 1200.0));
        assert_eq!(s.current_file(), Some(second.as_path()));
        assert_eq!(s.activity().breaths, 2);
    }
}
