//! The dashboard end to end: the real `hilbo run` on the virtual subject, a
//! real headless Chromium driven through chromedriver (WebDriver).
//!
//! Needs Debian's `chromium` and `chromium-driver` (`.ci/run` installs them).
//! The test fails when they are missing; `HILBO_SKIP_BROWSER=1` skips it with
//! a message. `HILBO_DASHBOARD_SCREENSHOT=FILE.png` saves a screenshot of the
//! page mid-session (how `docs/dashboard.png` is made).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use fantoccini::{ClientBuilder, Locator};

use crate::common::{Reap, wait_exit};

fn which(names: &[&str]) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let mut dirs: Vec<PathBuf> = std::env::split_paths(&path).collect();
    dirs.push("/usr/bin".into());
    dirs.push("/usr/lib/chromium".into());
    names
        .iter()
        .flat_map(|n| dirs.iter().map(move |d| d.join(n)))
        .find(|p| p.is_file())
}

/// The journal session: exploration of 3 points, a short break, 4 minutes
/// of optimisation, paced at 10x real time.
const CONFIG: &str = r#"
seed = 5
exploration = 3
max_breaths = 14
min_breaths = 4
max_seconds = 60.0
break_min = 0.5
budget_min = 4.0
[estimator]
tune = false
"#;

fn http(port: u16, path: &str, auth: Option<&str>) -> u16 {
    http_as(port, &format!("127.0.0.1:{port}"), path, auth)
}

fn http_as(port: u16, host: &str, path: &str, auth: Option<&str>) -> u16 {
    let mut s = TcpStream::connect(SocketAddr::from(([127, 0, 0, 1], port))).unwrap();
    let auth = auth
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    write!(
        s,
        "GET {path} HTTP/1.1\r\nHost: {host}\r\n{auth}Connection: close\r\n\r\n"
    )
    .unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    out.split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0)
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

fn wait_until(what: &str, deadline: Duration, mut ok: impl FnMut() -> bool) {
    let t0 = Instant::now();
    while !ok() {
        assert!(t0.elapsed() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

async fn body_attr(c: &fantoccini::Client, name: &str) -> String {
    c.execute(
        &format!("return document.body.dataset.{name} || ''"),
        vec![],
    )
    .await
    .ok()
    .and_then(|v| v.as_str().map(str::to_string))
    .unwrap_or_default()
}

async fn text(c: &fantoccini::Client, id: &str) -> String {
    match c.find(Locator::Id(id)).await {
        Ok(e) => e.text().await.unwrap_or_default(),
        Err(_) => String::new(),
    }
}

async fn wait_page(
    c: &fantoccini::Client,
    what: &str,
    mut ok: impl AsyncFnMut(&fantoccini::Client) -> bool,
) {
    let t0 = Instant::now();
    while !ok(c).await {
        if t0.elapsed() > Duration::from_secs(90) {
            let seen = c
                .execute(
                    "return JSON.stringify({data: document.body.dataset, conn: document.getElementById('conn').textContent, \
                     breaths: document.getElementById('cur-breaths').textContent, errors: window.__errors || []})",
                    vec![],
                )
                .await
                .map(|v| v.to_string())
                .unwrap_or_default();
            panic!("timed out waiting for the page: {what}; the page shows {seen}");
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Click the element `css` finds, again if the page replaced it meanwhile.
async fn click_css(c: &fantoccini::Client, css: &str) {
    for _ in 0..20 {
        if let Ok(e) = c.find(Locator::Css(css)).await {
            if e.click().await.is_ok() {
                return;
            }
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("cannot click {css}");
}

fn number(s: &str) -> u64 {
    s.split_whitespace()
        .next()
        .and_then(|w| w.parse().ok())
        .unwrap_or(0)
}

#[test]
fn the_dashboard_in_a_real_browser() {
    if std::env::var("HILBO_SKIP_BROWSER").as_deref() == Ok("1") {
        eprintln!("HILBO_SKIP_BROWSER=1: the browser test is skipped");
        return;
    }
    let chromium = which(&["chromium", "chromium-browser", "google-chrome"]).expect(
        "no chromium: install Debian's `chromium` and `chromium-driver` (as .ci/run does), or set HILBO_SKIP_BROWSER=1",
    );
    let chromedriver = which(&["chromedriver"]).expect(
        "no chromedriver: install Debian's `chromium-driver` (as .ci/run does), or set HILBO_SKIP_BROWSER=1",
    );
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("exp.toml"), CONFIG).unwrap();
    let journal = dir.path().join("session.sqlite");

    // The session, bound off loopback so the token is required.
    let mut child = Command::new(env!("CARGO_BIN_EXE_hilbo"))
        .current_dir(dir.path())
        .args([
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "10",
            "--journal",
            "session.sqlite",
            "--dashboard",
            "0.0.0.0:0",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("the hilbo binary starts");
    let stdout = child.stdout.take().unwrap();
    let mut session = Reap(child);
    let (tx, rx) = mpsc::channel::<String>();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let url = loop {
        let line = rx
            .recv_timeout(Duration::from_secs(60))
            .expect("hilbo prints the dashboard's address");
        if let Some(u) = line.strip_prefix("dashboard: http://") {
            break format!("http://{u}");
        }
    };
    let token = url.split("token=").nth(1).expect("a token off loopback");
    let port: u16 = url
        .trim_start_matches("http://")
        .split(['/', ':'])
        .nth(1)
        .and_then(|p| p.parse().ok())
        .expect("a port in the address");

    // Off loopback, no token: 401; a wrong one: 403; the right one: 200.
    assert_eq!(http(port, "/api/state", None), 401);
    assert_eq!(http(port, "/", None), 401);
    assert_eq!(http(port, "/api/state", Some("not-the-token")), 403);
    assert_eq!(http(port, "/api/events?token=0123", None), 403);
    assert_eq!(http(port, "/api/state", Some(token)), 200);
    // A rebound name is refused even with the token.
    assert_eq!(
        http_as(
            port,
            &format!("evil.example:{port}"),
            "/api/state",
            Some(token)
        ),
        421
    );
    assert_eq!(
        http_as(
            port,
            &format!("localhost:{port}"),
            "/api/state",
            Some(token)
        ),
        200
    );

    // The browser.
    let wd_port = free_port();
    let driver = Reap(
        Command::new(&chromedriver)
            .arg(format!("--port={wd_port}"))
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts"),
    );
    wait_until("chromedriver", Duration::from_secs(30), || {
        TcpStream::connect(SocketAddr::from(([127, 0, 0, 1], wd_port))).is_ok()
    });
    let profile = tempfile::tempdir().unwrap();
    let mut caps = serde_json::Map::new();
    caps.insert(
        "goog:chromeOptions".into(),
        serde_json::json!({
            "binary": chromium,
            "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", "--window-size=1440,2300",
                format!("--user-data-dir={}", profile.path().display()),
            ],
        }),
    );
    let screenshot = std::env::var_os("HILBO_DASHBOARD_SCREENSHOT").map(PathBuf::from);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let c = ClientBuilder::new(hyper_util::client::legacy::connect::HttpConnector::new())
            .capabilities(caps)
            .connect(&format!("http://127.0.0.1:{wd_port}"))
            .await
            .expect("a WebDriver session with chromium");
        c.goto(&url).await.unwrap();
        c.execute(
            "window.__errors = []; window.addEventListener('error', (e) => window.__errors.push(String(e.message)));",
            vec![],
        )
        .await
        .unwrap();
        wait_page(&c, "the live connection", async |c| text(c, "conn").await == "live").await;
        // The numbers update as breaths arrive.
        wait_page(&c, "a first breath", async |c| {
            number(&text(c, "breaths-accepted").await) > 0
        })
        .await;
        let first = number(&text(&c, "breaths-accepted").await);
        wait_page(&c, "more breaths", async |c| {
            number(&text(c, "breaths-accepted").await) > first + 2
        })
        .await;
        // Into the optimisation: two of its evaluations finished, a few
        // breaths into the next.
        wait_page(&c, "the optimisation phase", async |c| {
            body_attr(c, "phase").await == "optimisation"
                && number(&body_attr(c, "evaluations").await) >= 5
                && number(&text(c, "cur-breaths").await) >= 3
        })
        .await;
        assert!(text(&c, "phase").await.eq_ignore_ascii_case("optimisation"));
        let slices = c.find_all(Locator::Css("#slices .slice canvas")).await.unwrap();
        assert_eq!(slices.len(), 6, "one posterior slice per parameter");
        if let Some(path) = &screenshot {
            let png = c.screenshot().await.unwrap();
            std::fs::write(path, png).unwrap();
        }
        // Requests the page's own code did not make are refused: a
        // cross-origin stop (a page served under another name, here
        // `localhost`, sending what a form or `no-cors` fetch can send), a
        // same-origin one as text/plain, one without the token. The journal
        // check below shows none of them reached the session.
        let refused = c
            .execute_async(
                r#"const done = arguments[arguments.length - 1];
                   const body = JSON.stringify({ command: "stop" });
                   const other = "http://localhost:" + location.port + "/api/command";
                   Promise.all([
                     fetch(other, { method: "POST", mode: "no-cors", headers: { "Content-Type": "text/plain" }, body }).then(r => r.type),
                     fetch("/api/command", { method: "POST", headers: { "Content-Type": "text/plain", "Authorization": "Bearer " + window.HILBO_TOKEN }, body }).then(r => r.status),
                     fetch("/api/command", { method: "POST", headers: { "Content-Type": "application/json" }, body }).then(r => r.status),
                   ]).then(done, (e) => done(String(e)));"#,
                vec![],
            )
            .await
            .unwrap();
        assert_eq!(refused, serde_json::json!(["opaque", 415, 401]), "{refused}");
        // Pause: the page shows it once the engine has it.
        c.find(Locator::Id("btn-pause")).await.unwrap().click().await.unwrap();
        wait_page(&c, "the pause", async |c| body_attr(c, "paused").await == "true").await;
        assert_eq!(text(&c, "status").await, "PAUSED");
        let held = number(&text(&c, "cur-breaths").await);
        // A bad override is refused with the reason, in the page.
        let field = c.find(Locator::Id("override-5")).await.unwrap();
        c.find(Locator::Id("btn-fill-next")).await.unwrap().click().await.unwrap();
        field.clear().await.unwrap();
        field.send_keys("7").await.unwrap();
        c.find(Locator::Id("btn-override")).await.unwrap().click().await.unwrap();
        wait_page(&c, "the override refusal", async |c| {
            text(c, "message").await.contains("override refused")
        })
        .await;
        // Resume.
        c.find(Locator::Id("btn-resume")).await.unwrap().click().await.unwrap();
        wait_page(&c, "the resume", async |c| body_attr(c, "paused").await == "false").await;
        assert!(held <= 14);
        // Mark the current evaluation invalid: without a reason the page
        // refuses; with one, the evaluation ends invalid and its setting is
        // measured again at once.
        wait_page(&c, "an evaluation under way", async |c| {
            !body_attr(c, "current").await.is_empty()
        })
        .await;
        c.find(Locator::Id("btn-invalidate")).await.unwrap().click().await.unwrap();
        wait_page(&c, "the missing reason", async |c| {
            text(c, "message").await.contains("reason is required")
        })
        .await;
        c.find(Locator::Id("invalid-reason"))
            .await
            .unwrap()
            .send_keys("mask leak")
            .await
            .unwrap();
        c.find(Locator::Id("btn-invalidate")).await.unwrap().click().await.unwrap();
        wait_page(&c, "the invalid evaluation and its re-measure", async |c| {
            body_attr(c, "invalid").await == "1" && !body_attr(c, "remeasuring").await.is_empty()
        })
        .await;
        let bad = body_attr(&c, "remeasuring").await;
        let row = text(&c, &format!("eval-row-{bad}")).await;
        assert!(row.contains("invalid: mask leak"), "{row}");
        assert!(text(&c, "cur-title").await.contains(&format!("remeasure of #{bad}")));
        // A finished evaluation, from its row of the table.
        click_css(&c, "#eval-row-0 button.mark-invalid").await;
        wait_page(&c, "the second invalid evaluation", async |c| {
            body_attr(c, "invalid").await == "2"
        })
        .await;
        let row = text(&c, "eval-row-0").await;
        assert!(row.contains("invalid: mask leak"), "{row}");
        // The table is below the sticky header's controls: back to the top.
        c.execute("window.scrollTo(0, 0)", vec![]).await.unwrap();
        // Stop (confirmed in a dialog); the page shows the end.
        c.find(Locator::Id("btn-stop")).await.unwrap().click().await.unwrap();
        c.accept_alert().await.unwrap();
        // The final state reaches the open page before the process exits.
        wait_page(&c, "the end", async |c| body_attr(c, "phase").await == "done").await;
        assert!(text(&c, "status").await.contains("session over"));
        c.close().await.unwrap();
    });
    drop(driver);
    // `hilbo run` exits by itself after the session (no terminal on stdin).
    let status = wait_exit(&mut session.0, Duration::from_secs(60), "hilbo run exits");
    assert!(status.success());
    check_journal(&journal);
}

/// The clicks are operator commands in the journal, and the pause zeroed
/// the device.
fn check_journal(path: &Path) {
    use hilbo_lab::journal::Journal;
    let j = Journal::open_read_only(path).unwrap();
    let events = j.events::<serde_json::Value>().unwrap();
    let commands: Vec<(u64, String)> = events
        .iter()
        .filter(|e| e.kind == "command")
        .map(|e| {
            (
                e.seq,
                e.event["command"]["command"]
                    .as_str()
                    .unwrap_or("")
                    .to_string(),
            )
        })
        .collect();
    let names: Vec<&str> = commands.iter().map(|c| c.1.as_str()).collect();
    assert_eq!(
        names,
        ["pause", "resume", "invalidate", "invalidate", "stop"],
        "{commands:?}"
    );
    check_invalid(&j);
    let devices = j.device_commands::<serde_json::Value>().unwrap();
    let after = |seq: u64| {
        devices
            .iter()
            .find(|d| d.event_seq == seq)
            .map(|d| d.payload["command"].clone())
    };
    assert_eq!(
        after(commands[0].0),
        Some(serde_json::json!("zero_assistance")),
        "the pause zeroes the device"
    );
    let resumed = after(commands[1].0).expect("resume sends the setting again");
    assert!(resumed.get("assist").is_some(), "{resumed}");
    assert_eq!(
        after(commands[4].0),
        Some(serde_json::json!("zero_assistance")),
        "the stop zeroes the device"
    );
}

/// The page's invalidations in the journal: the current evaluation ended
/// invalid and a re-measure of its setting followed at once; evaluation 0
/// was marked afterwards; the summary counts both.
fn check_invalid(j: &hilbo_lab::journal::Journal) {
    use hilbo_lab::engine::{EvaluationRecord, Proposer};
    let evals = hilbo_lab::export::final_records(
        j.evaluations::<EvaluationRecord>()
            .unwrap()
            .into_iter()
            .map(|r| r.payload),
    );
    let invalid: Vec<&EvaluationRecord> = evals.iter().filter(|e| e.invalid.is_some()).collect();
    assert_eq!(invalid.len(), 2, "{invalid:?}");
    assert_eq!(invalid[0].index, 0);
    let current = invalid[1];
    assert_eq!(current.invalid.as_deref(), Some("mask leak"));
    assert_eq!(current.reason.as_str(), "skipped");
    let next = evals
        .iter()
        .find(|e| e.index == current.index + 1)
        .expect("the re-measure finished (at the latest by the stop)");
    assert_eq!(next.proposer, Proposer::Remeasure);
    assert_eq!(next.remeasure_of, Some(current.index));
    assert_eq!(next.setting, current.setting);
    let summary: serde_json::Value = j.session_summary().unwrap().expect("a summary");
    assert_eq!(summary["invalid_evaluations"], 2);
}
