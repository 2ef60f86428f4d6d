//! Ingestion under load, on the real binary (ignored by default: it runs
//! for about a minute and prints figures rather than asserting a machine's
//! speed):
//!
//! ```sh
//! cargo test --release -p hilbo --test cli run_load:: -- --ignored --nocapture
//! HILBO_LOAD_RATE=2000 HILBO_LOAD_SECS=40 cargo test ... # the defaults
//! HILBO_LOAD_EXTRA='min_breaths = 3\nmax_breaths = 8' cargo test ... # a GP of hundreds of points
//! ```
//!
//! A loopback cart sends plausible breaths 2.5 s apart on its clock at
//! `HILBO_LOAD_RATE` lines per wall second into the full default protocol
//! (8 exploration points, the break, Gittins stops, 600 min budget) for
//! `HILBO_LOAD_SECS` wall seconds, then the dashboard stops the session.
//! The rate at which breaths reach the journal is read back from the
//! events' wall-clock stamps: overall, in the first and last 5 s, the
//! slowest 1-s window, and the longest pause between two journaled breaths.

use std::io::Write;
use std::net::TcpStream;
use std::time::{Duration, Instant};

use hilbo_lab::journal::Journal;

use crate::common;
use crate::common::{try_command, write};

fn env_or(name: &str, default: f64) -> f64 {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[test]
#[ignore = "a load measurement of about a minute; run with --ignored --nocapture"]
fn breaths_are_journaled_at_the_rate_they_arrive() {
    let rate = env_or("HILBO_LOAD_RATE", 2000.0).clamp(1.0, 20_000.0);
    let secs = env_or("HILBO_LOAD_SECS", 40.0).clamp(1.0, 600.0);
    let dir = tempfile::tempdir().unwrap();
    // HILBO_LOAD_EXTRA: more experiment TOML (e.g. short evaluations, so
    // the GP grows to hundreds of points).
    let extra = std::env::var("HILBO_LOAD_EXTRA").unwrap_or_default();
    write(
        dir.path(),
        "exp.toml",
        &format!(
            "seed = 4\nbudget_min = 600.0\n{}\n",
            extra.replace("\\n", "\n")
        ),
    );
    let mut run = common::spawn_tcp_with_dashboard(dir.path());
    let (host, token) = common::dashboard_address(&mut run);
    let addr = run.listen_addr();
    let mut conn = TcpStream::connect(addr).expect("the source accepts");
    conn.set_nodelay(true).ok();
    let start = Instant::now();
    let mut sent = 0usize;
    let mut t = 0.0;
    while start.elapsed().as_secs_f64() < secs {
        let due = (start.elapsed().as_secs_f64() * rate) as usize;
        let mut batch = String::new();
        while sent < due {
            let vo2 = 1000.0 + 60.0 * ((sent as f64) * 0.37).sin();
            batch.push_str(&format!("{t:.1},{vo2:.1},{:.1}\n", 0.85 * vo2));
            t += 2.5;
            sent += 1;
        }
        if conn.write_all(batch.as_bytes()).is_err() {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let feed_s = start.elapsed().as_secs_f64();
    std::thread::sleep(Duration::from_millis(500));
    // The session may have ended by itself already.
    let _ = try_command(&host, token.as_deref(), r#"{"command":"stop"}"#);
    let (ok, stdout, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout).expect("a summary");
    let j = Journal::open_read_only(dir.path().join("j.sqlite")).unwrap();
    let walls: Vec<i64> = j
        .events::<serde_json::Value>()
        .unwrap()
        .into_iter()
        .filter(|e| e.kind == "breath")
        .map(|e| e.wall_unix_ms)
        .collect();
    assert!(walls.len() > 10, "{} breaths journaled", walls.len());
    let w0 = walls[0];
    let span_s = (walls[walls.len() - 1] - w0) as f64 / 1000.0;
    let per_second = {
        let n = (span_s.ceil() as usize).max(1);
        let mut v = vec![0usize; n + 1];
        for w in &walls {
            v[((w - w0) / 1000) as usize] += 1;
        }
        v.truncate(n);
        v
    };
    let window = |from: f64, to: f64| {
        walls
            .iter()
            .filter(|&&w| {
                let s = (w - w0) as f64 / 1000.0;
                s >= from && s < to
            })
            .count() as f64
            / (to - from)
    };
    let longest_pause_ms = walls.windows(2).map(|p| p[1] - p[0]).max().unwrap_or(0);
    println!(
        "load: offered {rate} lines/s for {feed_s:.1} s ({sent} lines written); journaled {} breaths in {span_s:.1} s",
        walls.len()
    );
    println!(
        "load: overall {:.0} lines/s; first 5 s {:.0}; last 5 s {:.0}; slowest full 1-s window {}; longest pause {} ms",
        walls.len() as f64 / span_s.max(1e-3),
        window(0.0, 5.0),
        window((span_s - 5.0).max(0.0), span_s.max(5.0)),
        per_second.iter().min().copied().unwrap_or(0),
        longest_pause_ms
    );
    println!(
        "load: {} evaluations ({} optimisation), {} breaths accepted",
        summary["evaluations"], summary["optimisation_evaluations"], summary["breaths_accepted"]
    );
}
