//! The TCP line server: `--source tcp://127.0.0.1:PORT`.
//!
//! hilbo listens; a bridge next to the metabolic cart (for example
//! `bridges/lsl_bridge.py`) connects and sends one breath per line, CSV or
//! JSON (see [`super::line`]). The connection is one-way: hilbo never writes
//! to it.
//!
//! - **Loopback only by default.** A breath stream steers the device on a
//!   person, so the listener binds a loopback address (`127.0.0.1`, `[::1]`,
//!   `localhost`) unless the caller sets
//!   [`SourceOptions::allow_remote`](super::SourceOptions) (the command line
//!   exposes it as an explicit flag). Port 0 picks a free port;
//!   [`TcpSource::local_addr`] tells which.
//! - **One bridge at a time; reconnects accepted; no line lost.** A new
//!   connection *replaces* the current one: a bridge that crashed or lost
//!   its network may leave a half-open connection behind that would
//!   otherwise block its own restart. The old connection is first *drained*:
//!   it is read on until it closes or has sent nothing for [`DRAIN_QUIET`]
//!   (200 ms), so every line that reached hilbo's socket is read and
//!   delivered, and the bytes after its last newline are reported as
//!   [`LineError::Unterminated`](super::LineError::Unterminated). Then comes
//!   [`SourceItem::Disconnected`] for it (its reason says how many lines
//!   were read after the new connection arrived), then
//!   [`SourceItem::Connected`] for the new one, whose lines wait in its
//!   socket meanwhile (nothing of it is lost either). The items of the two
//!   connections never interleave. Each connection has its own line numbers
//!   and its own header state. An old connection that never pauses is read
//!   for at most [`DRAIN_MAX`] (30 s); the reason of its `Disconnected`
//!   then says that bytes it sent later were not read (the bridge sees its
//!   connection reset).
//! - **Lines.** At most [`SourceOptions::max_line_bytes`](super::SourceOptions)
//!   bytes; a longer line is reported as malformed and skipped up to its
//!   newline. Bytes after the last newline when a connection closes are
//!   reported as [`LineError::Unterminated`](super::LineError::Unterminated)
//!   and not used: a cut line could look like a valid breath with a wrong
//!   number.
//! - **Back-pressure.** Items wait in a bounded queue
//!   ([`QUEUE_CAPACITY`]); when the session falls behind, reading stops and
//!   TCP flow control slows the bridge down. Nothing is dropped.
//!
//! The listener and the connection readers are `tokio` tasks; dropping the
//! [`TcpSource`] stops them and closes the sockets.

use std::fmt;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::time::Duration;

use tokio::io::AsyncReadExt;
use tokio::net::{TcpListener, TcpStream};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinHandle;

use super::line::{LineParser, LineSplitter};
use super::{
    ActivityMonitor, SourceActivity, SourceError, SourceItem, SourceOptions, SourceSpecError,
};

/// Items buffered between the socket and the session.
pub const QUEUE_CAPACITY: usize = 1024;

/// A replaced connection is read until it has sent nothing for this long
/// (see the module documentation).
pub const DRAIN_QUIET: Duration = Duration::from_millis(200);

/// The longest a replaced connection that keeps sending is read on.
pub const DRAIN_MAX: Duration = Duration::from_secs(30);

/// A checked `tcp://` source address.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TcpSourceConfig {
    addr: SocketAddr,
    max_line_bytes: usize,
}

impl TcpSourceConfig {
    /// Parse `tcp://HOST:PORT` with default options (loopback only).
    ///
    /// # Errors
    /// [`SourceSpecError`] naming what is wrong.
    pub fn parse(url: &str) -> Result<Self, SourceSpecError> {
        Self::parse_with(url, &SourceOptions::default())
    }

    /// Parse `tcp://HOST:PORT`; HOST is an IP address (IPv6 in brackets) or
    /// `localhost`.
    ///
    /// # Errors
    /// [`SourceSpecError`] naming what is wrong; [`SourceSpecError::NonLoopback`]
    /// for a non-loopback address unless `options.allow_remote`.
    pub fn parse_with(url: &str, options: &SourceOptions) -> Result<Self, SourceSpecError> {
        let text = url.trim();
        let rest = text
            .strip_prefix("tcp://")
            .ok_or_else(|| SourceSpecError::Unknown(text.to_string()))?;
        if rest.contains(['/', '?']) {
            return Err(SourceSpecError::Trailing(text.to_string()));
        }
        let (host, port) = if let Some(v6) = rest.strip_prefix('[') {
            let (host, after) = v6
                .split_once(']')
                .ok_or_else(|| SourceSpecError::MissingPort(text.to_string()))?;
            let port = after
                .strip_prefix(':')
                .ok_or_else(|| SourceSpecError::MissingPort(text.to_string()))?;
            (host, port)
        } else {
            rest.rsplit_once(':')
                .ok_or_else(|| SourceSpecError::MissingPort(text.to_string()))?
        };
        if port.is_empty() {
            return Err(SourceSpecError::MissingPort(text.to_string()));
        }
        let port: u16 = port.parse().map_err(|_| SourceSpecError::BadPort {
            url: text.to_string(),
            port: port.to_string(),
        })?;
        let ip: IpAddr = if host.eq_ignore_ascii_case("localhost") {
            IpAddr::V4(Ipv4Addr::LOCALHOST)
        } else {
            host.parse().map_err(|_| SourceSpecError::BadHost {
                url: text.to_string(),
                host: host.to_string(),
            })?
        };
        let addr = SocketAddr::new(ip, port);
        if !ip.is_loopback() && !options.allow_remote {
            return Err(SourceSpecError::NonLoopback { addr });
        }
        Ok(Self {
            addr,
            max_line_bytes: options.max_line_bytes,
        })
    }

    /// The listening address.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// The line limit in bytes.
    pub fn max_line_bytes(&self) -> usize {
        self.max_line_bytes
    }
}

impl fmt::Display for TcpSourceConfig {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "tcp://{}", self.addr)
    }
}

/// A listening TCP breath source (see the module documentation).
#[derive(Debug)]
pub struct TcpSource {
    rx: mpsc::Receiver<SourceItem>,
    monitor: ActivityMonitor,
    local_addr: SocketAddr,
    acceptor: JoinHandle<()>,
}

impl TcpSource {
    /// Bind the listener and start accepting bridges.
    ///
    /// # Errors
    /// [`SourceError::Bind`] (address in use, not a local address, ...).
    pub async fn bind(config: &TcpSourceConfig) -> Result<Self, SourceError> {
        let bind_error = |source| SourceError::Bind {
            addr: config.addr,
            source,
        };
        let listener = TcpListener::bind(config.addr).await.map_err(bind_error)?;
        let local_addr = listener.local_addr().map_err(bind_error)?;
        let (tx, rx) = mpsc::channel(QUEUE_CAPACITY);
        let monitor = ActivityMonitor::new(false);
        let acceptor = tokio::spawn(accept_loop(
            listener,
            tx,
            monitor.clone(),
            config.max_line_bytes,
        ));
        Ok(Self {
            rx,
            monitor,
            local_addr,
            acceptor,
        })
    }

    /// The address the listener is bound to (with the real port if 0 was asked).
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The next item; waits until a bridge sends one. Cancel-safe.
    ///
    /// # Errors
    /// [`SourceError::ListenerStopped`] if the listener task ended (it ends
    /// only when the runtime shuts down).
    pub async fn next(&mut self) -> Result<SourceItem, SourceError> {
        self.rx.recv().await.ok_or(SourceError::ListenerStopped {
            addr: self.local_addr,
        })
    }

    /// What the source has received, on the wall clock.
    pub fn activity(&self) -> SourceActivity {
        self.monitor.snapshot()
    }
}

impl Drop for TcpSource {
    fn drop(&mut self) {
        // Dropping the acceptor's future drops the readers' stop senders,
        // which ends the readers and closes their sockets.
        self.acceptor.abort();
    }
}

struct Reader {
    stop: watch::Sender<bool>,
    handle: JoinHandle<()>,
}

async fn accept_loop(
    listener: TcpListener,
    tx: mpsc::Sender<SourceItem>,
    monitor: ActivityMonitor,
    max_line_bytes: usize,
) {
    let mut current: Option<Reader> = None;
    loop {
        let (stream, peer) = match listener.accept().await {
            Ok(pair) => pair,
            Err(_) => {
                // Transient (out of file descriptors, a connection reset
                // before accept): wait a moment and keep listening.
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        if let Some(old) = current.take() {
            // Ask the old reader to stop after the line it is delivering,
            // and wait so that its items and its Disconnected come first.
            let _ = old.stop.send(true);
            let _ = old.handle.await;
        }
        if tx.is_closed() {
            return;
        }
        monitor.connected(true);
        if tx.send(SourceItem::Connected { peer }).await.is_err() {
            return;
        }
        let (stop, stop_rx) = watch::channel(false);
        let handle = tokio::spawn(read_connection(
            stream,
            peer,
            tx.clone(),
            stop_rx,
            monitor.clone(),
            max_line_bytes,
        ));
        current = Some(Reader { stop, handle });
    }
}

async fn read_connection(
    mut stream: TcpStream,
    peer: SocketAddr,
    tx: mpsc::Sender<SourceItem>,
    mut stop: watch::Receiver<bool>,
    monitor: ActivityMonitor,
    max_line_bytes: usize,
) {
    let mut splitter = LineSplitter::new(max_line_bytes);
    let mut parser = LineParser::new().with_max_len(max_line_bytes);
    let mut buf = vec![0_u8; 8192];
    let mut lines = Vec::new();
    let reason = loop {
        let read = tokio::select! {
            biased;
            changed = stop.changed() => {
                match changed {
                    Ok(()) => {
                        match drain(&mut stream, &mut splitter, &mut parser, &tx, &monitor, &mut buf).await {
                            Some(reason) => break reason,
                            None => return,
                        }
                    }
                    // The source was dropped.
                    Err(_) => return,
                }
            }
            read = stream.read(&mut buf) => read,
        };
        match read {
            Ok(0) => {
                if !finish(&mut splitter, &mut parser, &tx, &monitor).await {
                    return;
                }
                break "closed by the bridge".to_string();
            }
            Ok(n) => {
                splitter.push(&buf[..n], &mut lines);
                if !deliver(&mut lines, &mut parser, &tx, &monitor).await {
                    return;
                }
            }
            Err(e) => break format!("read error: {e}"),
        }
    };
    monitor.connected(false);
    let _ = tx.send(SourceItem::Disconnected { peer, reason }).await;
}

/// Read a replaced connection to its end: until it closes, or it has sent
/// nothing for [`DRAIN_QUIET`], or [`DRAIN_MAX`] has passed. Every line read
/// is delivered, and the bytes after its last newline are reported as
/// [`LineError::Unterminated`](super::LineError::Unterminated). Returns the
/// reason for the `Disconnected` item; `None` when the session has gone.
async fn drain(
    stream: &mut TcpStream,
    splitter: &mut LineSplitter,
    parser: &mut LineParser,
    tx: &mpsc::Sender<SourceItem>,
    monitor: &ActivityMonitor,
    buf: &mut [u8],
) -> Option<String> {
    let start = tokio::time::Instant::now();
    let deadline = start + DRAIN_MAX;
    let lines_before = parser.line_number();
    let mut lines = Vec::new();
    let outcome = loop {
        let now = tokio::time::Instant::now();
        if now >= deadline {
            break format!(
                "replaced by a new connection; still sending after {} s of draining, so bytes sent later were not read",
                DRAIN_MAX.as_secs()
            );
        }
        let wait = DRAIN_QUIET.min(deadline - now);
        match tokio::time::timeout(wait, stream.read(buf)).await {
            Err(_) if wait == DRAIN_QUIET => {
                break "replaced by a new connection (read to its end first)".to_string();
            }
            Err(_) => continue,
            Ok(Ok(0)) => {
                break "replaced by a new connection, then closed by the bridge (read to its end first)"
                    .to_string();
            }
            Ok(Ok(n)) => {
                splitter.push(&buf[..n], &mut lines);
                if !deliver(&mut lines, parser, tx, monitor).await {
                    return None;
                }
            }
            Ok(Err(e)) => break format!("replaced by a new connection; read error: {e}"),
        }
    };
    if !finish(splitter, parser, tx, monitor).await {
        return None;
    }
    let drained = parser.line_number() - lines_before;
    Some(format!(
        "{outcome}; {drained} line(s) read after the new connection arrived"
    ))
}

/// End of a connection: the bytes after the last newline, reported.
async fn finish(
    splitter: &mut LineSplitter,
    parser: &mut LineParser,
    tx: &mpsc::Sender<SourceItem>,
    monitor: &ActivityMonitor,
) -> bool {
    let mut lines: Vec<super::RawLine> = splitter.finish().into_iter().collect();
    deliver(&mut lines, parser, tx, monitor).await
}

/// Parse and send the cut lines; `false` when the session has gone.
async fn deliver(
    lines: &mut Vec<super::RawLine>,
    parser: &mut LineParser,
    tx: &mpsc::Sender<SourceItem>,
    monitor: &ActivityMonitor,
) -> bool {
    for raw in lines.drain(..) {
        let item = parser.parse_raw(raw, false);
        monitor.line(item.as_ref());
        if let Some(item) = item {
            if tx.send(item).await.is_err() {
                return false;
            }
        }
    }
    true
}
