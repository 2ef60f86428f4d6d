//! Who may drive the dashboard of a real `hilbo run`: raw HTTP requests
//! against the running binary. A web page in another tab (another origin,
//! a `text/plain` or form body, no token) or a rebound host name must not
//! pause, stop or override the session; the page's own requests must.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use hilbo_lab::journal::Journal;

use crate::common::{Reap, wait_exit};

const CONFIG: &str = r#"
seed = 8
exploration = 3
max_breaths = 14
min_breaths = 4
max_seconds = 60.0
break_min = 0.5
budget_min = 4.0
[estimator]
tune = false
"#;

/// One request; (status, body).
fn request(port: u16, raw: &str) -> (u16, String) {
    let mut s = TcpStream::connect(SocketAddr::from(([127, 0, 0, 1], port))).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    s.write_all(raw.as_bytes()).unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    let status = out
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = out.split("\r\n\r\n").nth(1).unwrap_or("").to_string();
    (status, body)
}

fn get(port: u16, host: &str, path: &str) -> (u16, String) {
    request(
        port,
        &format!("GET {path} HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"),
    )
}

/// A POST of `body` with the given extra header lines.
fn post(port: u16, host: &str, headers: &[String], body: &str) -> (u16, String) {
    let extra: String = headers.iter().map(|h| format!("{h}\r\n")).collect();
    request(
        port,
        &format!(
            "POST /api/command HTTP/1.1\r\nHost: {host}\r\n{extra}Content-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        ),
    )
}

#[test]
fn only_the_pages_own_requests_control_the_session() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("exp.toml"), CONFIG).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_hilbo"))
        .current_dir(dir.path())
        .args([
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "5",
            "--journal",
            "s.sqlite",
            "--dashboard",
            "127.0.0.1:0",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("the hilbo binary starts");
    let mut session = Reap(child);
    let stdout = session.0.stdout.take().unwrap();
    let mut lines = BufReader::new(stdout).lines();
    let url = loop {
        let line = lines
            .next()
            .expect("hilbo prints the dashboard's address")
            .unwrap();
        if let Some(u) = line.strip_prefix("dashboard: ") {
            break u.to_string();
        }
    };
    std::thread::spawn(move || for _ in lines {});
    let port: u16 = url
        .trim_start_matches("http://127.0.0.1:")
        .trim_end_matches('/')
        .parse()
        .expect("a loopback address with a port");
    let host = format!("127.0.0.1:{port}");

    // The page, by the names it is served under; not by a rebound name.
    let (status, page) = get(port, &host, "/");
    assert_eq!(status, 200);
    assert_eq!(get(port, &format!("localhost:{port}"), "/").0, 200);
    assert_eq!(get(port, &format!("[::1]:{port}"), "/api/state").0, 200);
    assert_eq!(get(port, "evil.example", "/").0, 421, "DNS rebinding");
    assert_eq!(get(port, &format!("evil.example:{port}"), "/").0, 421);
    assert_eq!(
        get(port, &format!("evil.example:{port}"), "/api/state").0,
        421
    );
    assert_eq!(
        get(port, "127.0.0.1:1", "/api/state").0,
        421,
        "another port"
    );
    // The page carries the session token.
    let token = page
        .split("window.HILBO_TOKEN = \"")
        .nth(1)
        .and_then(|r| r.split('"').next())
        .expect("the page carries the token")
        .to_string();
    assert_eq!(token.len(), 32);

    let json = "Content-Type: application/json".to_string();
    let bearer = format!("Authorization: Bearer {token}");
    let ours = format!("Origin: http://{host}");
    let stop = r#"{"command":"stop"}"#;
    let pause = r#"{"command":"pause"}"#;
    let bad_override = r#"{"command":"override","setting":[300,12,35,60,0.9,0.9]}"#;
    // The issue's request: another origin, text/plain, no token.
    let evil = "Origin: http://evil.example".to_string();
    let plain = "Content-Type: text/plain".to_string();
    for body in [stop, pause, bad_override] {
        let (status, text) = post(port, &host, &[evil.clone(), plain.clone()], body);
        assert_eq!(status, 403, "{body}: {text}");
        assert!(text.contains("evil.example"), "{text}");
    }
    // Another origin, even with JSON and the token.
    let (status, _) = post(
        port,
        &host,
        &[evil.clone(), json.clone(), bearer.clone()],
        stop,
    );
    assert_eq!(status, 403, "evil Origin");
    let (status, _) = post(
        port,
        &host,
        &[
            "Sec-Fetch-Site: cross-site".into(),
            json.clone(),
            bearer.clone(),
        ],
        stop,
    );
    assert_eq!(status, 403, "cross-site fetch");
    let (status, _) = post(
        port,
        &host,
        &["Origin: null".into(), json.clone(), bearer.clone()],
        stop,
    );
    assert_eq!(status, 403, "opaque origin");
    // Not JSON, even from the page's origin with the token.
    for ct in [
        "text/plain",
        "application/x-www-form-urlencoded",
        "multipart/form-data; boundary=b",
    ] {
        let (status, _) = post(
            port,
            &host,
            &[ours.clone(), format!("Content-Type: {ct}"), bearer.clone()],
            stop,
        );
        assert_eq!(status, 415, "{ct}");
    }
    let (status, _) = post(port, &host, &[ours.clone(), bearer.clone()], stop);
    assert_eq!(status, 415, "no content type");
    // No token, a wrong token, a token in the address: refused on loopback.
    let (status, _) = post(port, &host, &[ours.clone(), json.clone()], stop);
    assert_eq!(status, 401, "no token");
    let (status, _) = post(
        port,
        &host,
        &[
            ours.clone(),
            json.clone(),
            "Authorization: Bearer 00000000000000000000000000000000".into(),
        ],
        stop,
    );
    assert_eq!(status, 403, "wrong token");
    let (status, _) = request(
        port,
        &format!(
            "POST /api/command?token={token} HTTP/1.1\r\nHost: {host}\r\n{json}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{stop}",
            stop.len()
        ),
    );
    assert_eq!(
        status, 401,
        "a token in the address does not count for a command"
    );
    // A rebound name with everything else right.
    let (status, _) = post(
        port,
        &format!("evil.example:{port}"),
        &[
            format!("Origin: http://evil.example:{port}"),
            json.clone(),
            bearer.clone(),
        ],
        stop,
    );
    assert_eq!(status, 421, "foreign Host");

    // The page's own request (what dashboard.js sends), then a stop by a
    // client that is not a browser (no Origin), with the token.
    let same = "Sec-Fetch-Site: same-origin".to_string();
    let (status, text) = post(
        port,
        &host,
        &[ours.clone(), same, json.clone(), bearer.clone()],
        pause,
    );
    assert_eq!(status, 202, "{text}");
    let t0 = Instant::now();
    while !Journal::open_read_only(dir.path().join("s.sqlite"))
        .and_then(|j| j.events::<serde_json::Value>())
        .map(|e| e.iter().any(|e| e.kind == "command"))
        .unwrap_or(false)
    {
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "the pause is journaled"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let (status, text) = post(port, &host, &[json.clone(), bearer.clone()], stop);
    assert_eq!(status, 202, "{text}");

    let status = wait_exit(&mut session.0, Duration::from_secs(60), "hilbo run stops");
    assert!(status.success());
    // Only the two accepted commands reached the session.
    let j = Journal::open_read_only(dir.path().join("s.sqlite")).unwrap();
    let commands: Vec<String> = j
        .events::<serde_json::Value>()
        .unwrap()
        .iter()
        .filter(|e| e.kind == "command")
        .map(|e| {
            e.event["command"]["command"]
                .as_str()
                .unwrap_or("")
                .to_string()
        })
        .collect();
    assert_eq!(commands, ["pause", "stop"]);
    assert!(
        !j.events::<serde_json::Value>()
            .unwrap()
            .iter()
            .any(|e| e.event["command"]["command"] == "override"),
        "no override reached the session"
    );
}
