//! The operator dashboard: a small web server inside `hilbo run` that shows
//! the session live and takes operator commands.
//!
//! ```text
//! runner --SessionHooks::observe--> SessionModel (Mutex) --every 200 ms if changed--> watch<json>
//!                                                                                      |
//! browser <--------------------- SSE `state` events (full state) ---------------------+
//! browser --POST /api/command--> check (host, origin, JSON, token, bounds) --> channel --poll_command--> runner
//!                                                       --> Event::Command (journaled) --> engine
//! ```
//!
//! # What it serves
//!
//! | route | gives |
//! |---|---|
//! | `GET /` | the page (HTML with its script, its style and uPlot inlined) |
//! | `GET /api/state` | the [`DashboardState`] as JSON |
//! | `GET /api/events` | server-sent events: one `state` event with the full state on connect, then the full state again whenever it changed, at most five times a second |
//! | `POST /api/command` | an [`OperatorCommand`] as JSON (`{"command":"pause"}`, `{"command":"override","setting":[..]}`, `{"command":"invalidate","evaluation":3,"reason":"mask leak"}`) |
//!
//! Sending the full state rather than deltas keeps every browser, a reload
//! and a resumed session trivially identical; the state of a 40-minute
//! session is a few tens of kB, well within what a loopback or lab network
//! carries at 5 Hz. The model is built from every event the runner
//! observes, replayed ones included, so after `hilbo run --resume` the page
//! shows the whole history.
//!
//! # Access
//!
//! Every session makes a random 128-bit token. Bound to a loopback address,
//! reading (the page, the state, the events) needs no token; bound to any
//! other address, every request needs it (printed at start, in the printed
//! address): `Authorization: Bearer TOKEN` or `?token=TOKEN`. A command
//! (`POST`) always needs it, in the `Authorization` header, sent as
//! `Content-Type: application/json` from the same origin; the page carries
//! the token in its HTML. Every request must name the server by an address
//! it is served under (`Host`), which defeats DNS rebinding. A request
//! without a token gets 401, a wrong token 403, a foreign `Host` 421, a
//! cross-origin command 403 and a command not sent as JSON 415. The rules
//! and the names accepted for each bind address are in [`auth`].
//!
//! # Commands
//!
//! A command goes through a channel to [`SessionHooks::poll_command`]; the
//! runner journals it as an [`crate::engine::Event::Command`] and the engine
//! applies it. An override is checked first with the engine's own checks
//! ([`crate::engine::view::check_setting`]: the space's bounds, the profile
//! constraints, the safety guard) and refused with the message the page
//! shows; the engine checks it again. An invalidation is checked the same
//! way: its reason ([`crate::engine::check_invalid_reason`]), and that the
//! evaluation is the current one or a finished, still valid one.
//!
//! The server runs on its own small tokio runtime, so the runner stays
//! synchronous. The charts are uPlot (MIT, vendored under
//! `crates/hilbo-lab/assets/vendor/`, pinned by `assets/package.json`),
//! compiled into the binary.
//!
//! # References
//! - C. Liu (2018), thesis, Chapter 4 (the protocol the operator follows).
//! - uPlot, <https://github.com/leeoniya/uPlot>.

pub mod auth;
pub mod model;
pub mod page;
mod server;

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, mpsc};

pub use model::{DashboardState, SessionModel};

use crate::config::{CheckedExperiment, ConfigError};
use crate::engine::{Action, Engine, EngineError, Event, OperatorCommand};
use crate::journal::{Journal, JournalError};
use crate::journal_replay::{self, JournalReplayError};
use crate::runner::SessionHooks;

/// The default address: loopback, a port picked for hilbo.
pub const DEFAULT_ADDR: &str = "127.0.0.1:8470";

/// Why the dashboard could not start or a journal could not be shown.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DashboardError {
    /// The address could not be bound.
    #[error("dashboard: cannot listen on {addr}: {source}")]
    Bind {
        /// The address.
        addr: SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// The server's runtime could not start.
    #[error("dashboard: cannot start the server runtime: {0}")]
    Runtime(std::io::Error),
    /// The journal could not be read.
    #[error("journal {path}: {source}")]
    Journal {
        /// The journal.
        path: PathBuf,
        /// Why.
        source: Box<JournalError>,
    },
    /// The journal's config does not check.
    #[error("journal {path}: its config: {source}")]
    Config {
        /// The journal.
        path: PathBuf,
        /// Why.
        source: Box<ConfigError>,
    },
    /// The journal's engine could not be built.
    #[error("journal {path}: {source}")]
    Engine {
        /// The journal.
        path: PathBuf,
        /// Why.
        source: Box<EngineError>,
    },
}

/// Where the dashboard listens.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DashboardOptions {
    /// The address to bind.
    pub addr: SocketAddr,
    /// If the address's port is taken, listen on a free port of the same
    /// address instead (for the default address; an explicit one fails).
    pub fall_back: bool,
}

impl Default for DashboardOptions {
    fn default() -> Self {
        Self {
            addr: SocketAddr::from(([127, 0, 0, 1], 8470)),
            fall_back: true,
        }
    }
}

/// How long [`Dashboard::finish`] leaves open pages to receive the final
/// state.
pub const FINAL_STATE_GRACE: std::time::Duration = std::time::Duration::from_millis(500);

/// What the server and the hooks share.
pub(crate) struct Shared {
    model: Mutex<SessionModel>,
    dirty: AtomicBool,
    config: Mutex<Option<CheckedExperiment>>,
    commands: Mutex<mpsc::Sender<OperatorCommand>>,
    /// The session token: every command needs it; reads too when
    /// `reads_need_token`.
    token: String,
    /// Bound off loopback: every request needs the token.
    reads_need_token: bool,
    tx: tokio::sync::watch::Sender<Arc<str>>,
}

/// `{"error":"MESSAGE"}`, escaped as JSON (the body sent when the state
/// cannot be serialised).
fn error_json(message: &str) -> String {
    serde_json::json!({ "error": message }).to_string()
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

impl Shared {
    fn state_json(&self) -> String {
        let m = lock(&self.model);
        serde_json::to_string(m.state()).unwrap_or_else(|e| error_json(&e.to_string()))
    }

    fn publish(&self) {
        self.dirty.store(false, Ordering::SeqCst);
        let json: Arc<str> = Arc::from(self.state_json());
        self.tx.send_replace(json);
    }
}

/// A running dashboard server. Dropping it stops the server.
pub struct Dashboard {
    runtime: Option<tokio::runtime::Runtime>,
    shared: Arc<Shared>,
    commands: mpsc::Receiver<OperatorCommand>,
    local_addr: SocketAddr,
    fell_back_from: Option<SocketAddr>,
}

impl std::fmt::Debug for Dashboard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Dashboard")
            .field("local_addr", &self.local_addr)
            .field("reads_need_token", &self.shared.reads_need_token)
            .finish()
    }
}

impl Dashboard {
    /// Bind and start serving in the background.
    ///
    /// # Errors
    /// [`DashboardError::Bind`] if the address (and, with `fall_back`, a
    /// free port on it) cannot be bound; [`DashboardError::Runtime`].
    pub fn start(options: &DashboardOptions) -> Result<Self, DashboardError> {
        let bind = |addr: SocketAddr| {
            std::net::TcpListener::bind(addr)
                .map_err(|source| DashboardError::Bind { addr, source })
        };
        let (listener, fell_back_from) = match bind(options.addr) {
            Ok(l) => (l, None),
            Err(DashboardError::Bind { source, .. })
                if options.fall_back
                    && options.addr.port() != 0
                    && source.kind() == std::io::ErrorKind::AddrInUse =>
            {
                (
                    bind(SocketAddr::new(options.addr.ip(), 0))?,
                    Some(options.addr),
                )
            }
            Err(e) => return Err(e),
        };
        let local_addr = listener
            .local_addr()
            .map_err(|source| DashboardError::Bind {
                addr: options.addr,
                source,
            })?;
        listener
            .set_nonblocking(true)
            .map_err(|source| DashboardError::Bind {
                addr: local_addr,
                source,
            })?;
        let token = auth::new_token();
        let reads_need_token = !options.addr.ip().is_loopback();
        let (ctx, crx) = mpsc::channel();
        let mut model = SessionModel::new();
        model.set_live(true);
        let initial: Arc<str> = Arc::from(serde_json::to_string(model.state()).unwrap_or_default());
        let (tx, _) = tokio::sync::watch::channel(initial);
        let shared = Arc::new(Shared {
            model: Mutex::new(model),
            dirty: AtomicBool::new(false),
            config: Mutex::new(None),
            commands: Mutex::new(ctx),
            token,
            reads_need_token,
            tx,
        });
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("hilbo-dashboard")
            .enable_all()
            .build()
            .map_err(DashboardError::Runtime)?;
        let listener = {
            let _guard = runtime.enter();
            tokio::net::TcpListener::from_std(listener).map_err(|source| DashboardError::Bind {
                addr: local_addr,
                source,
            })?
        };
        runtime.spawn(server::serve(listener, shared.clone()));
        runtime.spawn(server::publisher(shared.clone()));
        Ok(Self {
            runtime: Some(runtime),
            shared,
            commands: crx,
            local_addr,
            fell_back_from,
        })
    }

    /// The address the server listens on.
    pub fn local_addr(&self) -> SocketAddr {
        self.local_addr
    }

    /// The requested address, if it was taken and a free port was used.
    pub fn fell_back_from(&self) -> Option<SocketAddr> {
        self.fell_back_from
    }

    /// The token needed to open the page (`None` on loopback, where reading
    /// needs none).
    pub fn token(&self) -> Option<&str> {
        self.shared
            .reads_need_token
            .then_some(self.shared.token.as_str())
    }

    /// The session token every command needs (`Authorization: Bearer
    /// TOKEN`), on loopback too; the served page carries it.
    pub fn control_token(&self) -> &str {
        &self.shared.token
    }

    /// The address to open in a browser (with the token, if one is needed).
    /// An unspecified bind address (`0.0.0.0`, `::`) is shown as loopback;
    /// from another machine use this machine's address.
    pub fn url(&self) -> String {
        let ip = match self.local_addr.ip() {
            std::net::IpAddr::V4(v) if v.is_unspecified() => "127.0.0.1".to_string(),
            std::net::IpAddr::V6(v) if v.is_unspecified() => "[::1]".to_string(),
            std::net::IpAddr::V6(v) => format!("[{v}]"),
            std::net::IpAddr::V4(v) => v.to_string(),
        };
        match self.token() {
            Some(t) => format!("http://{ip}:{}/?token={t}", self.local_addr.port()),
            None => format!("http://{ip}:{}/", self.local_addr.port()),
        }
    }

    /// The hooks to give the runner: they feed the session model, take the
    /// page's commands, and pass everything on to `inner` (progress lines).
    pub fn hooks<'a>(&'a self, inner: &'a mut dyn SessionHooks) -> DashboardHooks<'a> {
        DashboardHooks {
            shared: &self.shared,
            commands: &self.commands,
            inner,
        }
    }

    /// The state now.
    pub fn state(&self) -> DashboardState {
        lock(&self.shared.model).state().clone()
    }

    /// The session is over: mark the state as no longer live (the controls
    /// are disabled) and send it to every browser now. With pages open, wait
    /// [`FINAL_STATE_GRACE`] so they receive it before the process may exit.
    pub fn finish(&self) {
        lock(&self.shared.model).set_live(false);
        self.shared.publish();
        if self.shared.tx.receiver_count() > 0 {
            std::thread::sleep(FINAL_STATE_GRACE);
        }
    }

    /// Keep serving until Ctrl-C (for an operator still looking at the page
    /// after the session ended).
    ///
    /// # Errors
    /// [`DashboardError::Runtime`] if the signal cannot be listened for.
    pub fn serve_until_ctrl_c(&self) -> Result<(), DashboardError> {
        match &self.runtime {
            Some(rt) => rt
                .block_on(tokio::signal::ctrl_c())
                .map_err(DashboardError::Runtime),
            None => Ok(()),
        }
    }
}

impl Drop for Dashboard {
    fn drop(&mut self) {
        if let Some(rt) = self.runtime.take() {
            rt.shutdown_background();
        }
    }
}

/// The runner's hooks with a dashboard attached: see [`Dashboard::hooks`].
pub struct DashboardHooks<'a> {
    shared: &'a Shared,
    commands: &'a mpsc::Receiver<OperatorCommand>,
    inner: &'a mut dyn SessionHooks,
}

impl SessionHooks for DashboardHooks<'_> {
    fn observe(&mut self, engine: &Engine, event: &Event, actions: &[Action], live: bool) {
        self.inner.observe(engine, event, actions, live);
        {
            let mut config = lock(&self.shared.config);
            if config.is_none() {
                *config = Some(engine.config().clone());
            }
        }
        lock(&self.shared.model).observe(engine, event, actions, live);
        self.shared.dirty.store(true, Ordering::SeqCst);
    }

    fn poll_command(&mut self) -> Option<OperatorCommand> {
        self.commands
            .try_recv()
            .ok()
            .or_else(|| self.inner.poll_command())
    }

    fn notice(&mut self, message: &str) {
        self.inner.notice(message);
    }
}

/// The dashboard state of a finished (or interrupted) session: its journal
/// replayed into a fresh engine, as `hilbo run --resume` does.
///
/// # Errors
/// [`DashboardError::Journal`], [`DashboardError::Config`] or
/// [`DashboardError::Engine`].
pub fn replay_journal(path: &Path) -> Result<DashboardState, DashboardError> {
    let journal = Journal::open_read_only(path).map_err(|source| DashboardError::Journal {
        path: path.to_path_buf(),
        source: Box::new(source),
    })?;
    let mut model = SessionModel::new();
    let mut observe = |engine: &Engine, event: &Event, actions: &[Action]| {
        model.observe(engine, event, actions, false)
    };
    let engine = journal_replay::replay(&journal, &mut observe).map_err(|e| {
        let path = path.to_path_buf();
        match e {
            JournalReplayError::Config(source) => DashboardError::Config {
                path,
                source: Box::new(source),
            },
            JournalReplayError::Engine(source) => DashboardError::Engine {
                path,
                source: Box::new(source),
            },
            JournalReplayError::Journal(source) => DashboardError::Journal {
                path,
                source: Box::new(source),
            },
        }
    })?;
    if model.slices_due() || model.state().slices.is_none() {
        model.refresh_slices(&engine);
    }
    model.set_live(false);
    Ok(model.state().clone())
}

/// Whether `path` is a hilbo journal (an SQLite file that opens as one).
pub fn is_journal(path: &Path) -> bool {
    let mut magic = [0u8; 16];
    let is_sqlite = std::fs::File::open(path)
        .and_then(|mut f| std::io::Read::read_exact(&mut f, &mut magic))
        .is_ok()
        && &magic == b"SQLite format 3\0";
    is_sqlite && Journal::open_read_only(path).is_ok()
}

#[cfg(test)]
mod tests;
