//! Helpers shared by the CLI integration tests: run the real binary (in the
//! foreground, or in the background and wait for it, kill it or bound its
//! run), talk to its dashboard, read its output and journal, write input
//! files.
// Each test module uses a subset of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output};
use std::time::{Duration, Instant};

use hilbo_lab::journal::{BreathVerdict, Journal};

/// Run `hilbo` with `args`.
pub fn hilbo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hilbo"))
        .args(args)
        .output()
        .expect("the hilbo binary runs")
}

/// Its standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Its standard output as one JSON document (asserting success).
pub fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "stderr: {}", stderr(o));
    serde_json::from_slice(&o.stdout).expect("one JSON document on stdout")
}

/// Write `text` to `dir/name`.
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// A path as `&str`.
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A `hilbo` process running in the background: its standard error lines
/// arrive on a channel, its standard output is collected.
pub struct Running {
    /// The process.
    pub child: std::process::Child,
    lines: std::sync::mpsc::Receiver<String>,
    stdout: Option<std::thread::JoinHandle<String>>,
    /// Standard error lines taken so far.
    pub stderr_seen: Vec<String>,
}

/// Start `hilbo` with `args` in `dir`.
pub fn spawn(dir: &Path, args: &[&str]) -> Running {
    use std::io::{BufRead, Read};
    use std::process::Stdio;
    let mut child = Command::new(env!("CARGO_BIN_EXE_hilbo"))
        .current_dir(dir)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("the hilbo binary starts");
    let err = child.stderr.take().expect("piped stderr");
    let (tx, lines) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(err).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let mut out = child.stdout.take().expect("piped stdout");
    let stdout = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    Running {
        child,
        lines,
        stdout: Some(stdout),
        stderr_seen: Vec::new(),
    }
}

impl Running {
    /// The first standard error line containing `needle` (waiting at most
    /// `timeout`).
    pub fn wait_line(&mut self, needle: &str, timeout: std::time::Duration) -> Option<String> {
        let end = std::time::Instant::now() + timeout;
        loop {
            let left = end.checked_duration_since(std::time::Instant::now())?;
            match self.lines.recv_timeout(left) {
                Ok(l) => {
                    self.stderr_seen.push(l.clone());
                    if l.contains(needle) {
                        return Some(l);
                    }
                }
                Err(_) => return None,
            }
        }
    }

    /// The TCP address the breath source listens on (from its stderr line).
    pub fn listen_addr(&mut self) -> std::net::SocketAddr {
        let line = self
            .wait_line(
                "listening for breaths on tcp://",
                std::time::Duration::from_secs(120),
            )
            .expect("the source prints its address");
        let addr = line
            .rsplit("tcp://")
            .next()
            .expect("an address after tcp://");
        addr.trim().parse().expect("a socket address")
    }

    /// Whether the process is still running.
    pub fn is_running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    /// `kill -9` the process (if it has not exited already) and reap it.
    pub fn kill(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// [`Running::finish`], killing the process (and failing) if it has
    /// not exited within `limit`.
    pub fn finish_within(mut self, limit: Duration) -> (bool, String, String) {
        if exited_within(&mut self.child, limit).is_some() {
            return self.finish();
        }
        let _ = self.child.kill();
        let (_, out, err) = self.finish();
        panic!("hilbo run did not end within {limit:?}\nstdout: {out}\nstderr: {err}");
    }

    /// Wait for the exit; (success, stdout, all stderr).
    pub fn finish(mut self) -> (bool, String, String) {
        let status = self.child.wait().expect("the process ends");
        let out = self
            .stdout
            .take()
            .map(|h| h.join().unwrap_or_default())
            .unwrap_or_default();
        while let Ok(l) = self.lines.recv_timeout(std::time::Duration::from_secs(5)) {
            self.stderr_seen.push(l);
        }
        (status.success(), out, self.stderr_seen.join("\n"))
    }
}

/// A child process killed and reaped when dropped, so that a failing test
/// leaves no session running.
pub struct Reap(pub Child);

impl Drop for Reap {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The exit status of `child` once it has exited, polling every 50 ms;
/// `None` if it is still running after `limit`.
pub fn exited_within(child: &mut Child, limit: Duration) -> Option<ExitStatus> {
    let end = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().expect("the process status") {
            return Some(status);
        }
        if Instant::now() >= end {
            return None;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The exit status of `child`, failing with `what` if it has not exited
/// within `limit`.
pub fn wait_exit(child: &mut Child, limit: Duration, what: &str) -> ExitStatus {
    exited_within(child, limit).unwrap_or_else(|| panic!("{what} within {limit:?}"))
}

/// POST the operator command `body` (JSON) to the dashboard at `host`
/// (`ip:port`), with the session token if there is one: the HTTP status
/// (0 for an answer without one), or `None` if the dashboard does not
/// accept the connection.
pub fn try_command(host: &str, token: Option<&str>, body: &str) -> Option<u16> {
    use std::io::{Read, Write};
    let mut conn = std::net::TcpStream::connect(host).ok()?;
    let auth = token
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    write!(
        conn,
        "POST /api/command HTTP/1.1\r\nHost: {host}\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    )
    .ok()?;
    let mut reply = String::new();
    let _ = conn.read_to_string(&mut reply);
    Some(
        reply
            .split_whitespace()
            .nth(1)
            .and_then(|c| c.parse().ok())
            .unwrap_or(0),
    )
}

/// [`try_command`] to a dashboard that is up.
pub fn command(host: &str, token: Option<&str>, body: &str) -> u16 {
    try_command(host, token, body).expect("the dashboard accepts")
}

/// The journal at `path`, read only.
pub fn journal(path: impl AsRef<Path>) -> Journal {
    Journal::open_read_only(path).expect("a journal")
}

/// `(session time, reason)` of the journal's rejected breaths.
pub fn rejected_breaths(j: &Journal) -> Vec<(f64, String)> {
    j.breaths::<serde_json::Value>()
        .expect("breaths")
        .into_iter()
        .filter_map(|b| match b.verdict {
            BreathVerdict::Rejected { reason } => Some((b.session_time_s, reason)),
            BreathVerdict::Accepted => None,
        })
        .collect()
}

/// The session times of the journal's accepted breaths.
pub fn accepted_times(j: &Journal) -> Vec<f64> {
    j.breaths::<serde_json::Value>()
        .expect("breaths")
        .into_iter()
        .filter(|b| matches!(b.verdict, BreathVerdict::Accepted))
        .map(|b| b.session_time_s)
        .collect()
}

/// A small, quick experiment for session tests (about 2.5 min of
/// exploration and break, then `budget_min` of optimisation).
pub fn small_experiment(seed: u64, budget_min: f64, extra: &str) -> String {
    format!(
        "seed = {seed}\nexploration = 2\nmax_breaths = 12\nmin_breaths = 3\nmax_seconds = 60.0\nbreak_min = 0.5\nbudget_min = {budget_min}\n{extra}\n[estimator]\ntune = false\n"
    )
}

/// The arguments of a fresh `hilbo run` on `config` into `journal`, at full
/// speed, without the dashboard, the summary as JSON.
pub fn fresh_run<'a>(config: &'a str, journal: &'a str) -> [&'a str; 9] {
    [
        "run",
        "--config",
        config,
        "--speed",
        "max",
        "--no-dashboard",
        "--json",
        "--journal",
        journal,
    ]
}

/// The arguments of `hilbo run --resume journal`, at full speed, without
/// the dashboard, the summary as JSON.
pub fn resumed_run(journal: &str) -> [&str; 7] {
    [
        "run",
        "--resume",
        journal,
        "--speed",
        "max",
        "--no-dashboard",
        "--json",
    ]
}

/// Run `hilbo` with `args` in `dir`.
pub fn hilbo_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_hilbo"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("the hilbo binary runs")
}

/// `hilbo run` in `dir` on `exp.toml` with a TCP source on a free port of
/// loopback and the journal `j.sqlite`, printing the summary as JSON, with
/// `extra` arguments.
pub fn spawn_tcp(dir: &Path, extra: &[&str]) -> Running {
    let mut args = vec![
        "run",
        "--config",
        "exp.toml",
        "--source",
        "tcp://127.0.0.1:0",
        "--journal",
        "j.sqlite",
        "--json",
    ];
    args.extend_from_slice(extra);
    spawn(dir, &args)
}

/// [`spawn_tcp`] with a dashboard on a free port of loopback, at `--speed
/// max` (no wall-clock ticks: the session clock is the cart's alone).
pub fn spawn_tcp_with_dashboard(dir: &Path) -> Running {
    spawn_tcp(dir, &["--dashboard", "127.0.0.1:0", "--speed", "max"])
}

/// The dashboard's `ip:port` and session token, from the `dashboard: URL`
/// line `run` prints: the token of the printed address, or (on loopback,
/// where the address has none) the one the page carries; a command needs it
/// either way.
#[allow(dead_code)]
pub fn dashboard_address(run: &mut Running) -> (String, Option<String>) {
    let line = run
        .wait_line("dashboard: http://", std::time::Duration::from_secs(60))
        .expect("the dashboard prints its address");
    let url = line.rsplit("http://").next().expect("a URL").trim();
    let (host, rest) = url.split_once('/').unwrap_or((url, ""));
    let token = rest
        .split_once("token=")
        .map(|(_, t)| t.split('&').next().unwrap_or_default().to_string())
        .or_else(|| page_token(host));
    (host.to_string(), token)
}

/// The session token the dashboard page at `host` (`ip:port`) carries.
#[allow(dead_code)]
pub fn page_token(host: &str) -> Option<String> {
    use std::io::{Read, Write};
    let mut conn = std::net::TcpStream::connect(host).ok()?;
    write!(
        conn,
        "GET / HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    )
    .ok()?;
    let mut page = String::new();
    conn.read_to_string(&mut page).ok()?;
    page.split("window.HILBO_TOKEN = \"")
        .nth(1)
        .and_then(|r| r.split('"').next())
        .map(str::to_string)
}
