//! `hilbo run` on the real binary, in temporary folders.

use std::process::Output;

use crate::common::hilbo_in as hilbo;

const SMALL: &str = r#"
seed = 4
exploration = 3
max_breaths = 12
min_breaths = 3
max_seconds = 60.0
break_min = 0.5
[estimator]
tune = false
"#;

fn summary_of(out: &Output) -> serde_json::Value {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is JSON")
}

#[test]
fn a_small_session_runs_to_completion_and_is_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("exp.toml"), SMALL).unwrap();
    let args = |j: &'static str| {
        vec![
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--budget-min",
            "3",
            "--json",
            "--journal",
            j,
        ]
    };
    let a = summary_of(&hilbo(dir.path(), &args("a.sqlite")));
    assert!(dir.path().join("a.sqlite").exists());
    assert_eq!(a["best_setting"].as_array().map(|v| v.len()), Some(6));
    assert!(a["optimisation_evaluations"].as_u64().unwrap() >= 1);
    assert!(a["optimisation_time_s"].as_f64().unwrap() >= 180.0);
    assert!(
        a["best_cost"]["lower95"].as_f64().unwrap() < a["best_cost"]["upper95"].as_f64().unwrap()
    );
    let b = summary_of(&hilbo(dir.path(), &args("b.sqlite")));
    assert_eq!(a, b, "same seed, same session");
    // The journal is never overwritten.
    let again = hilbo(dir.path(), &args("a.sqlite"));
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    // Resuming a finished session replays it and reports the same summary.
    let r = summary_of(&hilbo(
        dir.path(),
        &["run", "--resume", "a.sqlite", "--speed", "max", "--json"],
    ));
    assert_eq!(r, a);
}

#[test]
fn progress_lines_and_bad_config() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("exp.toml"), SMALL).unwrap();
    let out = hilbo(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--budget-min",
            "2",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("phase -> Optimisation"), "{text}");
    assert!(text.contains("session summary"), "{text}");
    // The default rule is the fixed window, which stops nothing early
    // (the budget's cut of the last evaluation is not a stop).
    assert!(text.contains("the fixed window stops none early"), "{text}");
    assert!(
        text.contains(
            "proposals by the lower confidence bound (mean - 2 sd); every setting measured for 12 breaths"
        ),
        "{text}"
    );
    assert!(!text.contains("saved by stopping"), "{text}");
    std::fs::write(
        dir.path().join("gittins.toml"),
        format!("{SMALL}[stopping]\nrule = \"gittins\"\n"),
    )
    .unwrap();
    let out = hilbo(
        dir.path(),
        &[
            "run",
            "--config",
            "gittins.toml",
            "--speed",
            "max",
            "--budget-min",
            "2",
            "--no-dashboard",
            "--journal",
            "g.sqlite",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("saved by stopping"), "{text}");
    assert!(
        text.contains("stopped early by the gittins rule (threshold 0.35)"),
        "{text}"
    );
    std::fs::write(dir.path().join("bad.toml"), "max_breaths = 1\n").unwrap();
    let out = hilbo(
        dir.path(),
        &["run", "--config", "bad.toml", "--journal", "x.sqlite"],
    );
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("max_breaths") && err.contains("2..=200"),
        "{err}"
    );
    assert!(!dir.path().join("x.sqlite").exists());
    // Beside an existing journal, a bad config or source is still named as
    // such; a good one is refused for the journal.
    std::fs::write(dir.path().join("x.sqlite"), "").unwrap();
    for (args, needle) in [
        (
            vec!["run", "--config", "bad.toml", "--journal", "x.sqlite"],
            "max_breaths",
        ),
        (
            vec![
                "run",
                "--source",
                "tcp://0.0.0.0:5555",
                "--journal",
                "x.sqlite",
            ],
            "loopback",
        ),
    ] {
        let out = hilbo(dir.path(), &args);
        assert!(!out.status.success());
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    // A complete journal is never overwritten (an empty file, as a run
    // killed while creating it could leave before journals were created
    // atomically, is replaced: see run_early_kill.rs).
    std::fs::remove_file(dir.path().join("x.sqlite")).unwrap();
    let meta = hilbo_lab::journal::SessionMeta {
        program: "test".into(),
        source: "virtual".into(),
        device: "sim".into(),
        seed: None,
        note: None,
    };
    hilbo_lab::journal::Journal::create(
        dir.path().join("x.sqlite"),
        &hilbo_lab::config::ExperimentConfig::default(),
        &meta,
    )
    .unwrap();
    let out = hilbo(dir.path(), &["run", "--journal", "x.sqlite"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("exists already"), "{err}");
}
