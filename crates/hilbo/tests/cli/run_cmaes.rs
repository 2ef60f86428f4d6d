//! The CMA-ES protocol (`[optimiser] kind = "cmaes"`) through the real
//! `hilbo run`: a session on the virtual subject runs end to end, its
//! journal replays to the same decisions, its static dashboard names the
//! proposer, and a session killed with `kill -9` and resumed ends exactly
//! as an uninterrupted one.

use std::path::Path;
use std::time::Duration;

use crate::common::{hilbo_in, journal, json, spawn, write};

const CMAES: &str = r#"
seed = 21
budget_min = 9.0
[optimiser]
kind = "cmaes"
population = 4
measurement_s = 40.0
"#;

fn run_args<'a>(journal: &'a str, speed: &'a str) -> Vec<&'a str> {
    vec![
        "run",
        "--config",
        "exp.toml",
        "--speed",
        speed,
        "--journal",
        journal,
        "--json",
        "--no-dashboard",
    ]
}

fn evaluations(path: &Path) -> Vec<serde_json::Value> {
    journal(path)
        .evaluations::<serde_json::Value>()
        .expect("evaluations")
        .into_iter()
        .map(|e| e.payload)
        .collect()
}

#[test]
fn a_cmaes_session_runs_replays_and_shows_its_proposer() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", CMAES);
    let summary = json(&hilbo_in(dir.path(), &run_args("s.sqlite", "max")));
    let best = summary["best_setting"]
        .as_array()
        .expect("a recommendation");
    assert_eq!(best.len(), 6);
    assert!(
        summary["recommendation"].is_null(),
        "the CMA-ES mean, not a GP rule"
    );
    let evals = evaluations(&dir.path().join("s.sqlite"));
    // 9 minutes of 40 s windows, no exploration.
    assert!(evals.len() >= 12, "{}", evals.len());
    for e in &evals {
        assert_eq!(e["phase"], "optimisation", "{e}");
        assert_eq!(e["proposer"], "cmaes", "{e}");
    }
    assert!(
        evals[..evals.len() - 1]
            .iter()
            .all(|e| e["reason"] == "duration")
    );
    let r = json(&hilbo_in(dir.path(), &["replay", "s.sqlite", "--json"]));
    assert_eq!(r["reproduced"], true, "{}", r["first_mismatch"]);
    assert_eq!(r["mismatches"], 0);
    let what_if = hilbo_in(dir.path(), &["replay", "s.sqlite", "--rule", "gittins"]);
    assert!(!what_if.status.success());
    let err = String::from_utf8_lossy(&what_if.stderr);
    assert!(
        err.contains("optimiser.kind") && err.contains("fixed windows"),
        "{err}"
    );
    let report = json(&hilbo_in(
        dir.path(),
        &["report", "s.sqlite", "--html", "s.html", "--json"],
    ));
    assert_eq!(
        report["summary"], summary,
        "the replayed summary is the run's"
    );
    let html = std::fs::read_to_string(dir.path().join("s.html")).unwrap();
    assert!(
        html.contains("\"proposer\":\"cmaes\""),
        "the page names the proposer"
    );
}

#[test]
fn a_killed_cmaes_session_resumes_to_the_uninterrupted_result() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", CMAES);
    let reference = json(&hilbo_in(dir.path(), &run_args("ref.sqlite", "max")));
    let journal = dir.path().join("k.sqlite");
    let mut run = spawn(dir.path(), &run_args("k.sqlite", "200"));
    let mut kills = 0;
    for wait_ms in [700, 900, 600] {
        std::thread::sleep(Duration::from_millis(wait_ms));
        if !run.is_running() {
            break;
        }
        run.kill();
        kills += 1;
        let args: Vec<&str> = if journal.exists() {
            vec![
                "run",
                "--resume",
                "k.sqlite",
                "--speed",
                "200",
                "--json",
                "--no-dashboard",
            ]
        } else {
            run_args("k.sqlite", "200")
        };
        run = spawn(dir.path(), &args);
    }
    let (ok, stdout, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    assert!(kills >= 2, "only {kills} kills landed during the session");
    let resumed: serde_json::Value = serde_json::from_str(&stdout).expect("JSON summary");
    assert_eq!(resumed, reference, "the same summary, the same CMA-ES mean");
    assert_eq!(
        evaluations(&journal),
        evaluations(&dir.path().join("ref.sqlite")),
        "the same evaluations"
    );
}
