//! File replay: `--source file:PATH`.
//!
//! A recording in the line format of [`super::line`] (CSV with or without a
//! header, or JSON lines) is replayed as a source. The last line may lack
//! its newline (a file is complete when it is read).
//!
//! Pacing ([`FileReplayConfig::with_pacing`]):
//!
//! - [`Speed::Max`] (default): items are returned as fast as they are asked
//!   for; the session time still comes from the timestamps, so a replay is
//!   exact whatever the speed;
//! - [`Speed::Factor`] `s`: breath `i` is released at wall time
//!   `w₀ + (tᵢ − t₀) / s`, where `t₀` is the first breath's timestamp and `w₀`
//!   the wall time it was released. The schedule follows the largest
//!   timestamp seen, so a timestamp going backwards is released at once (and
//!   judged by the breath filter). Malformed lines are released at once. A
//!   gap in the recording is a real gap in the replay, so the silence
//!   detection sees it.
//!
//! [`read_items`] is the synchronous form: an iterator over any
//! `std::io::BufRead`, for `hilbo replay`, the breaths CSV reader of
//! `hilbo estimate` ([`crate::breaths::read_csv`]) and the tests.
//!
//! # The file policy
//!
//! A file is read with the line rules of [`super::line`], and one more rule
//! that a stream does not have: the first line that carries data, when it
//! is a line of column names, must be a right header ([`check_header`]).
//! A header with an unknown, repeated or missing column is an error that
//! names the file, the line and the column ([`SourceError::Header`]), found
//! before the session starts. Every other line that is not a breath is a
//! [`SourceItem::Malformed`] with its line number and reason: counted and
//! reported, never the end of the file. `hilbo run --source file:` and
//! `hilbo estimate` read breaths CSV files with this same policy.

use std::fs::File;
use std::io::{BufRead, BufReader, Seek};
use std::path::{Path, PathBuf};

use tokio::time::Instant;

use super::line::{LineParser, LineSplitter, RawLine};
use super::{ActivityMonitor, DEFAULT_MAX_LINE_BYTES, SourceActivity, SourceError, SourceItem};
use crate::clock::Speed;

/// A file replay's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct FileReplayConfig {
    path: PathBuf,
    pacing: Speed,
    max_line_bytes: usize,
}

impl FileReplayConfig {
    /// Replay `path` as fast as read.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self {
            path: path.into(),
            pacing: Speed::Max,
            max_line_bytes: DEFAULT_MAX_LINE_BYTES,
        }
    }

    /// Pace the replay at `speed`.
    pub fn with_pacing(mut self, speed: Speed) -> Self {
        self.pacing = speed;
        self
    }

    /// Set the line limit in bytes.
    pub fn with_max_line_bytes(mut self, max: usize) -> Self {
        self.max_line_bytes = max;
        self
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The pacing.
    pub fn pacing(&self) -> Speed {
        self.pacing
    }
}

/// Synchronous reader of items from lines (see [`read_items`]).
#[derive(Debug)]
pub struct LineItems<R> {
    reader: R,
    splitter: LineSplitter,
    parser: LineParser,
    pending: std::collections::VecDeque<RawLine>,
    scratch: Vec<RawLine>,
    done: bool,
}

/// Items from a line-oriented reader, synchronously. Yields
/// `Err(std::io::Error)` once if reading fails, then ends.
///
/// ```
/// use hilbo_lab::source::{read_items, SourceItem};
/// let text = "time_s,vo2_ml_min,vco2_ml_min\n1.0,900,700\n2.0,abc,700\n";
/// let items: Vec<SourceItem> = read_items(text.as_bytes()).collect::<Result<_, _>>()?;
/// assert_eq!(items.len(), 2);
/// assert!(matches!(items[1], SourceItem::Malformed { line_number: 3, .. }));
/// # Ok::<(), std::io::Error>(())
/// ```
pub fn read_items<R: BufRead>(reader: R) -> LineItems<R> {
    LineItems::new(reader, DEFAULT_MAX_LINE_BYTES)
}

impl<R: BufRead> LineItems<R> {
    /// A reader with a line limit.
    pub fn new(reader: R, max_line_bytes: usize) -> Self {
        Self {
            reader,
            splitter: LineSplitter::new(max_line_bytes),
            parser: LineParser::new().with_max_len(max_line_bytes),
            pending: std::collections::VecDeque::new(),
            scratch: Vec::new(),
            done: false,
        }
    }

    /// Lines read so far.
    pub fn line_number(&self) -> u64 {
        self.parser.line_number()
    }

    /// The next item with the raw-line bookkeeping: `Ok(None)` at the end.
    fn next_item(&mut self) -> std::io::Result<Option<SourceItem>> {
        loop {
            while let Some(raw) = self.pending.pop_front() {
                let item = self.parser.parse_raw(raw, true);
                if item.is_some() {
                    return Ok(item);
                }
            }
            if self.done {
                return Ok(None);
            }
            let chunk = match self.reader.fill_buf() {
                Ok(chunk) => chunk,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(e) => {
                    self.done = true;
                    return Err(e);
                }
            };
            if chunk.is_empty() {
                self.done = true;
                if let Some(rest) = self.splitter.finish() {
                    self.pending.push_back(rest);
                }
                continue;
            }
            let n = chunk.len();
            self.splitter.push(chunk, &mut self.scratch);
            self.reader.consume(n);
            self.pending.extend(self.scratch.drain(..));
        }
    }
}

impl<R: BufRead> Iterator for LineItems<R> {
    type Item = std::io::Result<SourceItem>;
    fn next(&mut self) -> Option<Self::Item> {
        self.next_item().transpose()
    }
}

/// The file policy's header rule (see the module documentation): the line
/// number and the reason when the first line that carries data is a header
/// with an unknown, repeated or missing column; `None` when it is a right
/// header, a breath, a malformed data line, or there is none.
///
/// ```
/// use hilbo_lab::source::{check_header, LineError};
/// let bad = "# cart export\ntime_s,vo2_l_min,vco2_ml_min\n1,900,700\n";
/// let (line, reason) = check_header(bad.as_bytes(), 4096)?.expect("a header error");
/// assert_eq!(line, 2);
/// assert!(matches!(reason, LineError::UnknownHeaderColumn { column: 2, .. }));
/// assert!(check_header("time_s,vo2,vco2\n1,900,700\n".as_bytes(), 4096)?.is_none());
/// assert!(check_header("1,900,700\n".as_bytes(), 4096)?.is_none());
/// # Ok::<(), std::io::Error>(())
/// ```
///
/// # Errors
/// The reader's IO error.
pub fn check_header<R: BufRead>(
    reader: R,
    max_line_bytes: usize,
) -> std::io::Result<Option<(u64, super::LineError)>> {
    match LineItems::new(reader, max_line_bytes).next() {
        Some(Ok(SourceItem::Malformed {
            line_number,
            reason,
            ..
        })) if reason.is_header_error() => Ok(Some((line_number, reason))),
        Some(Err(e)) => Err(e),
        _ => Ok(None),
    }
}

/// Open a replay file and apply [`check_header`]; the file, rewound.
pub(crate) fn check_file_header(config: &FileReplayConfig) -> Result<File, SourceError> {
    let open_error = |source| SourceError::Open {
        path: config.path.clone(),
        source,
    };
    let mut file = File::open(&config.path).map_err(open_error)?;
    let read_error = |source| SourceError::Read {
        path: config.path.clone(),
        line: 0,
        source,
    };
    if let Some((line, reason)) =
        check_header(BufReader::new(&mut file), config.max_line_bytes).map_err(read_error)?
    {
        return Err(SourceError::Header {
            path: config.path.clone(),
            line,
            reason,
        });
    }
    file.rewind().map_err(read_error)?;
    Ok(file)
}

/// A file replay source (see the module documentation).
#[derive(Debug)]
pub struct FileSource {
    path: PathBuf,
    items: LineItems<BufReader<File>>,
    pacing: Speed,
    monitor: ActivityMonitor,
    /// (first breath time, its wall release, largest time so far).
    schedule: Option<(f64, Instant, f64)>,
    /// An item read but not yet released (kept across cancellation).
    pending: Option<(SourceItem, Option<Instant>)>,
}

impl FileSource {
    /// Open the file and check its header ([`check_header`]).
    ///
    /// # Errors
    /// [`SourceError::Open`], [`SourceError::Header`], [`SourceError::Read`].
    pub fn open(config: &FileReplayConfig) -> Result<Self, SourceError> {
        let file = check_file_header(config)?;
        Ok(Self {
            path: config.path.clone(),
            items: LineItems::new(BufReader::new(file), config.max_line_bytes),
            pacing: config.pacing,
            monitor: ActivityMonitor::new(true),
            schedule: None,
            pending: None,
        })
    }

    /// The file being replayed.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The next item, released on the pacing schedule; `Ok(None)` at the end
    /// of the file. Cancel-safe. Reading uses blocking file IO in small
    /// buffered steps (a local file).
    ///
    /// # Errors
    /// [`SourceError::Read`].
    pub async fn next(&mut self) -> Result<Option<SourceItem>, SourceError> {
        if self.pending.is_none() {
            let item = match self.items.next_item() {
                Ok(Some(item)) => item,
                Ok(None) => return Ok(None),
                Err(source) => {
                    return Err(SourceError::Read {
                        path: self.path.clone(),
                        line: self.items.line_number(),
                        source,
                    });
                }
            };
            let release = self.release_time(&item);
            self.pending = Some((item, release));
        }
        if let Some((_, Some(at))) = &self.pending {
            tokio::time::sleep_until(*at).await;
        }
        let item = self.pending.take().map(|(item, _)| item);
        self.monitor.line(item.as_ref());
        Ok(item)
    }

    fn release_time(&mut self, item: &SourceItem) -> Option<Instant> {
        let SourceItem::Breath { time_s, .. } = item else {
            return None;
        };
        let time_s = *time_s;
        let Speed::Factor(_) = self.pacing else {
            return None;
        };
        match &mut self.schedule {
            None => {
                self.schedule = Some((time_s, Instant::now(), time_s));
                None
            }
            Some((t0, w0, latest)) => {
                if time_s <= *latest {
                    return None;
                }
                *latest = time_s;
                self.pacing
                    .wall_for(time_s - *t0)
                    .and_then(|d| w0.checked_add(d))
            }
        }
    }

    /// What the source has released, on the wall clock.
    pub fn activity(&self) -> SourceActivity {
        self.monitor.snapshot()
    }
}
