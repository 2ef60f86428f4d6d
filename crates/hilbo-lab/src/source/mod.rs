//! Breath sources: where the breaths of a session come from.
//!
//! ```text
//! --source virtual            the virtual subject (built by the session runner)
//! --source tcp://127.0.0.1:P  hilbo listens; a cart bridge connects and sends lines
//! --source file:PATH          replay of a CSV / JSON-lines recording
//! --source cosmed-live:DIR    COSMED Omnia's real-time output folder, followed as it grows
//! --source parvo-live:FILE    the CSV Parvo TrueOne writes as the test runs, followed
//! ```
//!
//! An external source yields [`SourceItem`]s: a breath as the cart reported
//! it, a line that did not parse (with the line, its number and a precise
//! [`LineError`]), for TCP the bridge connecting and disconnecting, and for
//! a live cart file the file changing under the reader ([`live`]). The
//! line format and the parsing rules are in [`line`](mod@line). A source checks only
//! the transport: text, columns, numbers. Whether a breath is plausible is
//! decided later by the breath-quality filter.
//!
//! The session time of an external source is the cart's clock, the breath
//! timestamps ([`crate::clock::CartClock`]). The wall clock enters only
//! through [`SourceActivity`]: the time since the last line and since the
//! last breath, which the runner turns into `Tick` events so that the
//! engine can raise a "cart silent" alarm.
//!
//! # References
//!
//! - C. Liu (2018), *Bayesian Optimization of a Wearable Assistive Device
//!   Using an Estimator Stopping Process*, Harvard, Section 4.1 (breath-by-
//!   breath respiratory measurements from a metabolic cart).

pub mod file;
mod follow;
pub mod line;
pub mod live;
pub mod tcp;

use std::fmt;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::str::FromStr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::time::Instant;

pub use file::{FileReplayConfig, FileSource, LineItems, check_header, read_items};
pub use line::{DEFAULT_MAX_LINE_BYTES, Field, LineError, LineParser, LineSplitter, RawLine};
pub use live::{LiveConfig, LiveFormat, LiveSource};
pub use tcp::{TcpSource, TcpSourceConfig};

use crate::clock::Speed;

/// One thing a breath source produced.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SourceItem {
    /// A breath, as the cart reported it (not yet checked for plausibility).
    Breath {
        /// Line number in the stream (1-based; per connection for TCP).
        line_number: u64,
        /// The cart's timestamp (s): the session time.
        time_s: f64,
        /// Oxygen uptake (mL/min).
        vo2_ml_min: f64,
        /// Carbon dioxide output (mL/min).
        vco2_ml_min: f64,
        /// Optional marker text.
        marker: Option<String>,
    },
    /// A line that is not a breath.
    Malformed {
        /// Line number in the stream (1-based; per connection for TCP).
        line_number: u64,
        /// The line (lossily decoded; an overlong line is cut and ends in `...`).
        line: String,
        /// Why it is not a breath.
        reason: LineError,
    },
    /// A bridge connected (TCP); line numbers restart at 1.
    Connected {
        /// The bridge's address.
        peer: SocketAddr,
    },
    /// The bridge disconnected (TCP).
    Disconnected {
        /// The bridge's address.
        peer: SocketAddr,
        /// Why, in words.
        reason: String,
    },
    /// A live cart file changed under the reader (replaced, truncated,
    /// rewritten, a newer file in the folder, a read error and its end);
    /// what happened and what the source did, in words.
    Changed {
        /// The report.
        message: String,
    },
}

/// Why a source address is malformed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum SourceSpecError {
    /// Not one of the known forms.
    #[error(
        "breath source `{0}` must be `virtual`, `tcp://HOST:PORT`, `file:PATH`, `cosmed-live:DIR` or `parvo-live:FILE`"
    )]
    Unknown(String),
    /// `tcp://` without `:PORT`.
    #[error("breath source `{0}` has no port (expected tcp://127.0.0.1:PORT)")]
    MissingPort(String),
    /// A port that is not a number in 0-65535.
    #[error("breath source `{url}`: port `{port}` must be a number in 0-65535 (0: any free port)")]
    BadPort {
        /// The address.
        url: String,
        /// The port text.
        port: String,
    },
    /// A host that is not an IP address or `localhost`.
    #[error(
        "breath source `{url}`: host `{host}` must be an IP address (127.0.0.1, [::1]) or `localhost`"
    )]
    BadHost {
        /// The address.
        url: String,
        /// The host text.
        host: String,
    },
    /// Something after the port (a path or query).
    #[error("breath source `{0}`: nothing may follow the port (expected tcp://HOST:PORT)")]
    Trailing(String),
    /// Listening on an address other people can reach, without permission.
    #[error(
        "refusing to listen for breaths on {addr}: it is not a loopback address, so anyone on the network could send breaths into the session; listen on 127.0.0.1 and forward, or allow it explicitly (allow_remote)"
    )]
    NonLoopback {
        /// The address.
        addr: SocketAddr,
    },
    /// `file:`, `cosmed-live:` or `parvo-live:` without a path.
    #[error(
        "breath source `{0}` has no path (expected file:PATH, cosmed-live:DIR or parvo-live:FILE)"
    )]
    EmptyPath(String),
}

/// Why a source failed while opening or running.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SourceError {
    /// The TCP listener could not be bound.
    #[error("cannot listen for breaths on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The replay file could not be opened.
    #[error("cannot open the breath file {}: {source}", path.display())]
    Open {
        /// The path.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The replay file's header line (its first line with data, when that
    /// is a line of column names) names an unknown, repeated or missing
    /// column.
    #[error("the breath file {}, line {line}: {reason}", path.display())]
    Header {
        /// The path.
        path: PathBuf,
        /// The header's line number (1-based).
        line: u64,
        /// What is wrong, naming the column.
        reason: LineError,
    },
    /// Reading the replay file failed.
    #[error("reading the breath file {} failed after line {line}: {source}", path.display())]
    Read {
        /// The path.
        path: PathBuf,
        /// The last line read.
        line: u64,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The listener task ended.
    #[error("the breath listener on {addr} stopped")]
    ListenerStopped {
        /// The address.
        addr: SocketAddr,
    },
    /// [`ExternalSource::open`] was given [`SourceSpec::Virtual`].
    #[error("the virtual subject is not an external source; the session runner builds it")]
    NotExternal,
}

/// Options for reading a `--source` address.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SourceOptions {
    /// Allow a TCP source to listen on a non-loopback address.
    pub allow_remote: bool,
    /// Pacing of a file replay (`--speed`; [`Speed::Max`]: as fast as read).
    pub pacing: Speed,
    /// Longest accepted line in bytes.
    pub max_line_bytes: usize,
}

impl Default for SourceOptions {
    fn default() -> Self {
        Self {
            allow_remote: false,
            pacing: Speed::Max,
            max_line_bytes: DEFAULT_MAX_LINE_BYTES,
        }
    }
}

/// A checked `--source` address.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum SourceSpec {
    /// The virtual subject: the runner generates the breaths itself.
    Virtual,
    /// A TCP line server.
    Tcp(TcpSourceConfig),
    /// A file replay.
    File(FileReplayConfig),
    /// A live cart file (COSMED Omnia folder, Parvo CSV).
    Live(LiveConfig),
}

impl SourceSpec {
    /// Parse with default options (loopback only, file replay unpaced).
    ///
    /// # Errors
    /// [`SourceSpecError`] naming what is wrong.
    ///
    /// ```
    /// use hilbo_lab::source::SourceSpec;
    /// assert_eq!(SourceSpec::parse("virtual")?, SourceSpec::Virtual);
    /// let SourceSpec::Tcp(tcp) = SourceSpec::parse("tcp://127.0.0.1:5555")? else { unreachable!() };
    /// assert_eq!(tcp.addr().port(), 5555);
    /// assert!(SourceSpec::parse("tcp://0.0.0.0:5555").is_err()); // not loopback
    /// # Ok::<(), hilbo_lab::source::SourceSpecError>(())
    /// ```
    pub fn parse(text: &str) -> Result<Self, SourceSpecError> {
        Self::parse_with(text, &SourceOptions::default())
    }

    /// Parse with options.
    ///
    /// # Errors
    /// [`SourceSpecError`] naming what is wrong.
    pub fn parse_with(text: &str, options: &SourceOptions) -> Result<Self, SourceSpecError> {
        let t = text.trim();
        if t == "virtual" {
            return Ok(SourceSpec::Virtual);
        }
        if t.starts_with("tcp://") {
            return TcpSourceConfig::parse_with(t, options).map(SourceSpec::Tcp);
        }
        if let Some(rest) = t.strip_prefix("file:") {
            let path = rest.strip_prefix("//").unwrap_or(rest);
            if path.is_empty() {
                return Err(SourceSpecError::EmptyPath(t.to_string()));
            }
            return Ok(SourceSpec::File(
                FileReplayConfig::new(path)
                    .with_pacing(options.pacing)
                    .with_max_line_bytes(options.max_line_bytes),
            ));
        }
        for format in [LiveFormat::CosmedDir, LiveFormat::ParvoFile] {
            if let Some(rest) = t
                .strip_prefix(format.scheme())
                .and_then(|r| r.strip_prefix(':'))
            {
                let path = rest.strip_prefix("//").unwrap_or(rest);
                if path.is_empty() {
                    return Err(SourceSpecError::EmptyPath(t.to_string()));
                }
                return Ok(SourceSpec::Live(LiveConfig::new(
                    format,
                    path,
                    options.max_line_bytes,
                )));
            }
        }
        Err(SourceSpecError::Unknown(t.to_string()))
    }
}

impl SourceSpec {
    /// Check what can be checked before a session starts: a replay file
    /// exists and its header is right (see [`check_header`]). A TCP or
    /// virtual source has nothing to check here.
    ///
    /// # Errors
    /// [`SourceError::Open`], [`SourceError::Read`], [`SourceError::Header`].
    pub fn check_input(&self) -> Result<(), SourceError> {
        match self {
            SourceSpec::File(config) => file::check_file_header(config).map(|_| ()),
            SourceSpec::Live(config) => config.check(),
            _ => Ok(()),
        }
    }
}

impl FromStr for SourceSpec {
    type Err = SourceSpecError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

impl fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SourceSpec::Virtual => f.write_str("virtual"),
            SourceSpec::Tcp(c) => write!(f, "{c}"),
            SourceSpec::File(c) => write!(f, "file:{}", c.path().display()),
            SourceSpec::Live(c) => write!(f, "{c}"),
        }
    }
}

/// What a source has received, measured on the wall clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SourceActivity {
    /// Wall time since the last line of any kind (since the source opened,
    /// if none yet).
    pub since_last_line: Duration,
    /// Wall time since the last breath (since the source opened, if none yet).
    pub since_last_breath: Duration,
    /// Lines received (breaths, malformed and skipped lines).
    pub lines: u64,
    /// Breaths received.
    pub breaths: u64,
    /// Malformed lines received.
    pub malformed: u64,
    /// Whether a bridge is connected (always `true` for a file).
    pub connected: bool,
    /// Connections accepted so far (TCP).
    pub connections: u64,
}

#[derive(Debug)]
struct ActivityState {
    opened: Instant,
    last_line: Option<Instant>,
    last_breath: Option<Instant>,
    lines: u64,
    breaths: u64,
    malformed: u64,
    connected: bool,
    connections: u64,
}

/// Shared, thread-safe activity counters of a source.
#[derive(Debug, Clone)]
pub(crate) struct ActivityMonitor(Arc<Mutex<ActivityState>>);

impl ActivityMonitor {
    pub(crate) fn new(connected: bool) -> Self {
        Self(Arc::new(Mutex::new(ActivityState {
            opened: Instant::now(),
            last_line: None,
            last_breath: None,
            lines: 0,
            breaths: 0,
            malformed: 0,
            connected,
            connections: 0,
        })))
    }

    fn with<R>(&self, f: impl FnOnce(&mut ActivityState) -> R) -> R {
        let mut guard = self
            .0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        f(&mut guard)
    }

    pub(crate) fn line(&self, item: Option<&SourceItem>) {
        let now = Instant::now();
        self.with(|s| {
            s.lines += 1;
            s.last_line = Some(now);
            match item {
                Some(SourceItem::Breath { .. }) => {
                    s.breaths += 1;
                    s.last_breath = Some(now);
                }
                Some(SourceItem::Malformed { .. }) => s.malformed += 1,
                _ => {}
            }
        });
    }

    pub(crate) fn connected(&self, connected: bool) {
        self.with(|s| {
            s.connected = connected;
            if connected {
                s.connections += 1;
            }
        });
    }

    pub(crate) fn snapshot(&self) -> SourceActivity {
        let now = Instant::now();
        self.with(|s| SourceActivity {
            since_last_line: now - s.last_line.unwrap_or(s.opened),
            since_last_breath: now - s.last_breath.unwrap_or(s.opened),
            lines: s.lines,
            breaths: s.breaths,
            malformed: s.malformed,
            connected: s.connected,
            connections: s.connections,
        })
    }
}

/// An opened external source.
#[derive(Debug)]
#[non_exhaustive]
pub enum ExternalSource {
    /// A TCP line server.
    Tcp(TcpSource),
    /// A file replay.
    File(Box<FileSource>),
    /// A live cart file.
    Live(Box<LiveSource>),
}

impl ExternalSource {
    /// Open the source a spec names.
    ///
    /// # Errors
    /// [`SourceError::NotExternal`] for [`SourceSpec::Virtual`];
    /// [`SourceError::Bind`], [`SourceError::Open`].
    pub async fn open(spec: &SourceSpec) -> Result<Self, SourceError> {
        match spec {
            SourceSpec::Virtual => Err(SourceError::NotExternal),
            SourceSpec::Tcp(config) => TcpSource::bind(config).await.map(ExternalSource::Tcp),
            SourceSpec::File(config) => {
                FileSource::open(config).map(|f| ExternalSource::File(Box::new(f)))
            }
            SourceSpec::Live(config) => {
                LiveSource::open(config).map(|f| ExternalSource::Live(Box::new(f)))
            }
        }
    }

    /// The next item: `Ok(None)` when the source has ended (the end of a
    /// file; a TCP source does not end).
    ///
    /// Cancel-safe: dropping the future (in `tokio::select!`) loses no item.
    ///
    /// # Errors
    /// [`SourceError::Read`] (file), [`SourceError::ListenerStopped`] (TCP).
    pub async fn next(&mut self) -> Result<Option<SourceItem>, SourceError> {
        match self {
            ExternalSource::Tcp(s) => s.next().await.map(Some),
            ExternalSource::File(s) => s.next().await,
            ExternalSource::Live(s) => s.next().await,
        }
    }

    /// What the source has received, on the wall clock.
    pub fn activity(&self) -> SourceActivity {
        match self {
            ExternalSource::Tcp(s) => s.activity(),
            ExternalSource::File(s) => s.activity(),
            ExternalSource::Live(s) => s.activity(),
        }
    }
}

#[cfg(test)]
mod tests;
