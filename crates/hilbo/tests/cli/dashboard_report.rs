//! `hilbo report JOURNAL --html OUT.html` on the real binary: the static
//! page of a finished session carries the same state the live dashboard
//! would show, summary included.

use crate::common::{hilbo_in as hilbo, json};

const SMALL: &str = r#"
seed = 9
exploration = 3
max_breaths = 12
min_breaths = 3
max_seconds = 60.0
break_min = 0.5
budget_min = 3.0
[estimator]
tune = false
"#;

/// The state inlined in a static page.
fn inlined_state(html: &str) -> serde_json::Value {
    let start = html
        .find("window.HILBO_STATIC = ")
        .expect("the state is inlined")
        + "window.HILBO_STATIC = ".len();
    let end = start + html[start..].find(";</script>").expect("the script ends");
    serde_json::from_str(&html[start..end]).expect("the inlined state is JSON")
}

#[test]
fn a_journal_becomes_a_static_page_with_the_same_summary() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("exp.toml"), SMALL).unwrap();
    let run = json(&hilbo(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--json",
            "--no-dashboard",
            "--journal",
            "s.sqlite",
        ],
    ));
    let report = json(&hilbo(
        dir.path(),
        &["report", "s.sqlite", "--html", "s.html", "--json"],
    ));
    assert_eq!(report["phase"], "done");
    assert_eq!(report["summary"], run, "the replayed summary is the run's");
    assert_eq!(
        report["evaluations"].as_u64(),
        run["evaluations"].as_u64(),
        "every evaluation is in the page"
    );
    let html = std::fs::read_to_string(dir.path().join("s.html")).unwrap();
    assert!(html.contains("uPlot"), "uPlot is inlined");
    assert!(!html.contains("src=\"http"), "nothing is fetched");
    let state = inlined_state(&html);
    assert_eq!(state["summary"], run);
    assert_eq!(state["live"], false);
    assert_eq!(
        state["slices"]["slices"].as_array().map(|s| s.len()),
        Some(6)
    );
    assert_eq!(
        state["slices"]["incumbent"], run["best_setting"],
        "the slices pass through the best setting"
    );
    // Without --html the page goes beside the journal.
    json(&hilbo(dir.path(), &["report", "s.sqlite", "--json"]));
    assert!(dir.path().join("s.html").exists());
    // --html on something that is not a journal.
    std::fs::write(dir.path().join("not.sqlite"), "hello").unwrap();
    let bad = hilbo(dir.path(), &["report", "not.sqlite", "--html", "x.html"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not a session journal"));
}

#[test]
fn the_dashboard_flags() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("exp.toml"), SMALL).unwrap();
    // An explicit address: printed (on stderr under --json), and the run
    // exits by itself without a terminal on stdin.
    let out = hilbo(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--json",
            "--dashboard",
            "127.0.0.1:0",
            "--journal",
            "a.sqlite",
        ],
    );
    json(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("dashboard: http://127.0.0.1:"), "{err}");
    assert!(!err.contains("token"), "no token on loopback: {err}");
    // Progress mode prints the address on stdout, off loopback with a token.
    let out = hilbo(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--dashboard",
            "0.0.0.0:0",
            "--journal",
            "b.sqlite",
        ],
    );
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .find(|l| l.starts_with("dashboard: http://"))
        .expect("the address is printed");
    let token = line.split("?token=").nth(1).expect("a token off loopback");
    assert_eq!(token.len(), 32);
    assert!(text.contains(&format!("needs the token {token}")));
    // Both flags at once is an error.
    let both = hilbo(
        dir.path(),
        &["run", "--no-dashboard", "--dashboard", "127.0.0.1:0"],
    );
    assert!(!both.status.success());
}
