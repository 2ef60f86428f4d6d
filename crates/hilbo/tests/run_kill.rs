//! `kill -9` of the real `hilbo run` at seeded random moments, `--resume`
//! each time: no journaled breath is lost, and the final journal's
//! decisions and evaluations equal those of an uninterrupted run with the
//! same seed.

mod common;

use std::path::Path;
use std::time::Duration;

use hilbo_lab::journal::Journal;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use common::{hilbo_in, json, small_experiment, spawn, write};

/// (breath event times, decision payloads, evaluation payloads).
type Record = (Vec<f64>, Vec<serde_json::Value>, Vec<serde_json::Value>);

fn record(path: &Path) -> Record {
    let j = Journal::open_read_only(path).expect("a journal");
    let breaths = j
        .events::<serde_json::Value>()
        .expect("events")
        .into_iter()
        .filter(|e| e.kind == "breath")
        .map(|e| e.session_time_s)
        .collect();
    let decisions = j
        .decisions::<serde_json::Value>()
        .expect("decisions")
        .into_iter()
        .map(|d| d.payload)
        .collect();
    let evaluations = j
        .evaluations::<serde_json::Value>()
        .expect("evaluations")
        .into_iter()
        .map(|e| e.payload)
        .collect();
    (breaths, decisions, evaluations)
}

#[test]
fn killed_and_resumed_sessions_equal_an_uninterrupted_one() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(11, 2.0, ""));
    let reference = json(&hilbo_in(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--journal",
            "ref.sqlite",
            "--json",
        ],
    ));
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let journal = dir.path().join("k.sqlite");
    let mut run = spawn(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "150",
            "--journal",
            "k.sqlite",
            "--json",
        ],
    );
    let mut kills = 0;
    let mut seen: Vec<f64> = Vec::new();
    while kills < 4 {
        std::thread::sleep(Duration::from_millis(rng.random_range(150..700)));
        if run.child.try_wait().expect("status").is_some() {
            break;
        }
        run.child.kill().expect("SIGKILL");
        let _ = run.child.wait();
        kills += 1;
        if journal.exists() {
            let (breaths, _, _) = record(&journal);
            assert!(
                breaths.len() >= seen.len() && breaths[..seen.len()] == seen[..],
                "kill {kills}: a journaled breath was lost"
            );
            seen = breaths;
        }
        let args: Vec<&str> = if journal.exists() {
            vec!["run", "--resume", "k.sqlite", "--speed", "150", "--json"]
        } else {
            vec![
                "run",
                "--config",
                "exp.toml",
                "--speed",
                "150",
                "--journal",
                "k.sqlite",
                "--json",
            ]
        };
        run = spawn(dir.path(), &args);
    }
    let (ok, stdout, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    assert!(kills >= 2, "only {kills} kills landed during the session");
    let resumed: serde_json::Value = serde_json::from_str(&stdout).expect("JSON summary");
    assert_eq!(resumed, reference, "the same summary");
    let (rb, rd, re) = record(&dir.path().join("ref.sqlite"));
    let (kb, kd, ke) = record(&journal);
    assert_eq!(kb[..seen.len()], seen[..], "no breath lost");
    assert_eq!(kb, rb, "the same breaths");
    assert_eq!(kd, rd, "the same decisions");
    assert_eq!(ke, re, "the same evaluations");
}
