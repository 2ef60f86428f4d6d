//! Marking evaluations invalid in a real `hilbo run` through its dashboard,
//! `kill -9` while a re-measure runs and `--resume`: the invalidations
//! and the re-measures survive, `hilbo replay` reproduces the session and
//! `hilbo export` shows the invalid evaluations with their reasons.

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use hilbo_lab::journal::Journal;

use crate::common::{
    command, dashboard_address, hilbo_in, json, resumed_run, small_experiment, spawn, write,
};

/// The dashboard's state (`GET /api/state`), or `Null` if it cannot be read.
fn state(host: &str) -> serde_json::Value {
    let Ok(mut conn) = TcpStream::connect(host) else {
        return serde_json::Value::Null;
    };
    let _ = write!(
        conn,
        "GET /api/state HTTP/1.1\r\nHost: {host}\r\nConnection: close\r\n\r\n"
    );
    let mut reply = String::new();
    let _ = conn.read_to_string(&mut reply);
    reply
        .split_once("\r\n\r\n")
        .and_then(|(_, body)| serde_json::from_str(body).ok())
        .unwrap_or(serde_json::Value::Null)
}

fn wait_state(
    host: &str,
    what: &str,
    ok: impl Fn(&serde_json::Value) -> bool,
) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        let s = state(host);
        if ok(&s) {
            return s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(120),
            "timed out waiting for {what}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn breaths_now(s: &serde_json::Value) -> usize {
    s["current"]["mean"].as_array().map_or(0, Vec::len)
}

#[test]
fn invalidations_survive_kill_and_resume_and_replay_exactly() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "exp.toml",
        &small_experiment(21, 3.0, "[quality]\nremeasure_invalid = 1\n"),
    );
    let mut run = spawn(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "15",
            "--journal",
            "k.sqlite",
            "--dashboard",
            "127.0.0.1:0",
            "--json",
        ],
    );
    let (host, token) = dashboard_address(&mut run);
    let token = token.as_deref();
    wait_state(&host, "an optimisation evaluation under way", |s| {
        s["phase"] == "optimisation"
            && s["evaluations"].as_array().is_some_and(|e| e.len() >= 3)
            && breaths_now(s) >= 2
    });
    // Without a reason, or of an evaluation that does not exist: refused
    // before the session sees them.
    assert_eq!(
        command(&host, token, r#"{"command":"invalidate","reason":"  "}"#),
        400
    );
    assert_eq!(
        command(
            &host,
            token,
            r#"{"command":"invalidate","evaluation":99,"reason":"x"}"#
        ),
        400
    );
    // A finished exploration point, then the evaluation being measured.
    assert_eq!(
        command(
            &host,
            token,
            r#"{"command":"invalidate","evaluation":1,"reason":"mask leak"}"#
        ),
        202
    );
    assert_eq!(
        command(
            &host,
            token,
            r#"{"command":"invalidate","reason":"stumbled"}"#
        ),
        202
    );
    // Killed while the re-measure of evaluation 1 runs (the second one
    // is still queued).
    wait_state(&host, "the re-measure of evaluation 1", |s| {
        s["current"]["remeasure_of"] == 1 && breaths_now(s) >= 1
    });
    run.kill();

    let resumed = spawn(dir.path(), &resumed_run("k.sqlite"));
    let (ok, stdout, stderr) = resumed.finish();
    assert!(ok, "stderr: {stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout).expect("a JSON summary");
    assert_eq!(summary["invalid_evaluations"], 2, "{summary}");

    // The journal: two commands, two invalid evaluations, two re-measures.
    let j = Journal::open_read_only(dir.path().join("k.sqlite")).unwrap();
    let commands: Vec<serde_json::Value> = j
        .events::<serde_json::Value>()
        .unwrap()
        .into_iter()
        .filter(|e| e.kind == "command")
        .map(|e| e.event["command"].clone())
        .collect();
    assert_eq!(commands.len(), 2, "{commands:?}");
    assert!(commands.iter().all(|c| c["command"] == "invalidate"));
    drop(j);

    let replay = json(&hilbo_in(dir.path(), &["replay", "k.sqlite", "--json"]));
    assert_eq!(replay["reproduced"], true, "{}", replay["first_mismatch"]);

    let x = json(&hilbo_in(dir.path(), &["export", "k.sqlite", "--json"]));
    let evals = x["evaluations"].as_array().unwrap();
    let invalid: Vec<&serde_json::Value> =
        evals.iter().filter(|e| !e["invalid"].is_null()).collect();
    assert_eq!(invalid.len(), 2, "{invalid:?}");
    assert_eq!(invalid[0]["index"], 1);
    assert_eq!(invalid[0]["invalid"], "mask leak");
    assert_eq!(invalid[0]["phase"], "exploration");
    assert_eq!(invalid[1]["invalid"], "stumbled");
    assert_eq!(invalid[1]["phase"], "optimisation");
    // Each invalid setting was measured again, after the invalidation.
    for bad in &invalid {
        let i = bad["index"].as_u64().unwrap();
        let again: Vec<&serde_json::Value> = evals
            .iter()
            .filter(|e| e["remeasure_of"].as_u64() == Some(i))
            .collect();
        assert_eq!(again.len(), 1, "evaluation {i}");
        assert_eq!(again[0]["proposer"], "remeasure");
        assert_eq!(again[0]["setting"], bad["setting"]);
        assert!(again[0]["invalid"].is_null());
    }
    // Every evaluation once, in its final state.
    let idx: Vec<u64> = evals.iter().map(|e| e["index"].as_u64().unwrap()).collect();
    let expected: Vec<u64> = (0..idx.len() as u64).collect();
    assert_eq!(idx, expected);
    // The CSV has the columns.
    let out = dir.path().join("csv");
    let o = hilbo_in(
        dir.path(),
        &["export", "k.sqlite", "--csv", out.to_str().unwrap()],
    );
    assert!(o.status.success());
    let csv = std::fs::read_to_string(out.join("evaluations.csv")).unwrap();
    let head = csv.lines().next().unwrap();
    assert!(
        head.ends_with("told,valid,invalid_reason,remeasure_of"),
        "{head}"
    );
    assert!(
        csv.lines().any(|l| l.contains(",false,mask leak,")),
        "{csv}"
    );
}
