//! `kill -9` of the real `hilbo run` at seeded random moments, `--resume`
//! each time: no journaled breath is lost, and the final journal's
//! decisions and evaluations equal those of an uninterrupted run with the
//! same seed.

use std::path::Path;
use std::time::Duration;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{hilbo_in, journal, json, small_experiment, spawn, write};

/// (breath event times, decision payloads, evaluation payloads).
type Record = (Vec<f64>, Vec<serde_json::Value>, Vec<serde_json::Value>);

fn record(path: &Path) -> Record {
    let j = journal(path);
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
        if !run.is_running() {
            break;
        }
        run.kill();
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

#[test]
fn a_killed_file_replay_resumes_at_the_next_line() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(13, 10.0, ""));
    let mut cart = String::from("time_s,vo2_ml_min,vco2_ml_min\n");
    for i in 0..120 {
        let vo2 = 1000.0 + 50.0 * (i as f64 * 0.41).sin();
        cart.push_str(&format!("{},{vo2:.1},{:.1}\n", 2.5 * i as f64, 0.85 * vo2));
        if i == 30 {
            cart.push_str("a bad line\n");
        }
    }
    write(dir.path(), "cart.csv", &cart);
    let reference = json(&hilbo_in(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--source",
            "file:cart.csv",
            "--journal",
            "ref.sqlite",
            "--json",
        ],
    ));
    // Paced at 200x the replay takes about 1.5 s; kill it in the middle.
    let mut run = spawn(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--source",
            "file:cart.csv",
            "--speed",
            "200",
            "--journal",
            "k.sqlite",
            "--json",
        ],
    );
    std::thread::sleep(Duration::from_millis(700));
    assert!(run.is_running(), "still replaying");
    run.kill();
    let journal = dir.path().join("k.sqlite");
    let (before, _, _) = record(&journal);
    assert!(
        !before.is_empty() && before.len() < 120,
        "{} breaths",
        before.len()
    );
    // The source is read from the journal; the rest is replayed at once.
    let resumed = json(&hilbo_in(
        dir.path(),
        &["run", "--resume", "k.sqlite", "--speed", "max", "--json"],
    ));
    assert_eq!(resumed, reference);
    let (rb, rd, re) = record(&dir.path().join("ref.sqlite"));
    let (kb, kd, ke) = record(&journal);
    assert_eq!(kb.len(), 120, "every line once: none lost, none twice");
    assert_eq!(kb, rb);
    assert_eq!(kd, rd);
    assert_eq!(ke, re);
}
