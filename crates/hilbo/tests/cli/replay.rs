//! `hilbo replay` on journals of real sessions: the session's own rule
//! reproduces every journaled decision; what-ifs stop only where the
//! recorded breaths allow.

use std::path::Path;

use crate::common::{hilbo, json, s, stderr, write};

const SMALL: &str = r#"
seed = 4
exploration = 3
max_breaths = 12
min_breaths = 3
max_seconds = 60.0
break_min = 0.5
budget_min = 5.0
[stopping]
rule = "gittins"
"#;

/// A session of [`SMALL`] (the Gittins rule) with `extra` lines of its
/// `[stopping]` table.
fn session(dir: &Path, extra: &str) -> std::path::PathBuf {
    let cfg = write(dir, "exp.toml", &format!("{SMALL}{extra}"));
    let j = dir.join("s.sqlite");
    json(&hilbo(&[
        "run",
        "--config",
        s(&cfg),
        "--speed",
        "max",
        "--json",
        "--journal",
        s(&j),
    ]));
    j
}

fn evaluations(r: &serde_json::Value) -> &Vec<serde_json::Value> {
    r["evaluations"].as_array().unwrap()
}

#[test]
fn the_sessions_rule_reproduces_the_journal_exactly() {
    let dir = tempfile::tempdir().unwrap();
    // tune = true (the default): the replay must use the tuned estimator.
    let j = session(dir.path(), "");
    let r = json(&hilbo(&["replay", s(&j), "--json"]));
    assert_eq!(r["reproduced"], true, "{}", r["first_mismatch"]);
    assert_eq!(r["mismatches"], 0);
    let journaled = json(&hilbo(&["export", s(&j), "--json"]));
    let n = journaled["decisions"].as_array().unwrap().len() as u64;
    assert!(n > 50);
    assert_eq!(r["decisions_journaled"].as_u64(), Some(n));
    assert_eq!(r["decisions_replayed"].as_u64(), Some(n));
    // Re-running the estimator and the rule evaluation by evaluation gives
    // the session's stops.
    let ev = evaluations(&r);
    assert!(ev.len() >= 5);
    for e in ev {
        assert_eq!(e["outcome"], "same", "{e}");
        assert_eq!(e["saved_s"].as_f64(), Some(0.0));
    }
    assert!(
        ev.iter().any(|e| e["session"]["reason"] == "threshold"),
        "some evaluation stopped on its threshold"
    );
    // The same rule given explicitly is the same replay.
    let again = json(&hilbo(&[
        "replay",
        s(&j),
        "--rule",
        "gittins",
        "--threshold",
        "0.35",
        "--json",
    ]));
    assert_eq!(again["is_what_if"], true);
    assert_eq!(again["totals"]["same"], r["totals"]["evaluations"]);
    assert_eq!(again["totals"]["saved_s"].as_f64(), Some(0.0));
}

#[test]
fn a_fixed_window_never_stops_earlier_and_an_eager_offset_saves_time() {
    let dir = tempfile::tempdir().unwrap();
    let j = session(dir.path(), "");
    let fixed = json(&hilbo(&["replay", s(&j), "--rule", "fixed", "--json"]));
    let ev = evaluations(&fixed);
    for e in ev {
        assert_ne!(e["outcome"], "earlier", "{e}");
        let reason = e["session"]["reason"].as_str().unwrap();
        if reason == "threshold" && e["session"]["breaths"].as_u64() < Some(12) {
            // Stopped early by Gittins: a fixed window goes on, at most to
            // 12 breaths / 60 s.
            assert_eq!(e["outcome"], "censored");
            let extra = e["extra_at_most_s"].as_f64().unwrap();
            assert!(extra > 0.0 && extra <= 60.0, "{extra}");
        }
    }
    assert_eq!(fixed["totals"]["saved_s"].as_f64(), Some(0.0));
    assert!(fixed["totals"]["censored"].as_u64().unwrap() >= 1);
    // A small offset K stops as soon as allowed when the estimate is worse
    // than the incumbent: never later than the recorded breaths in these
    // evaluations, and it saves time overall.
    let offset = json(&hilbo(&[
        "replay",
        s(&j),
        "--rule",
        "offset",
        "--threshold",
        "0.0",
        "--json",
    ]));
    let mut saved = 0.0;
    for e in evaluations(&offset) {
        if let Some(w) = e["what_if"].as_object() {
            assert!(w["breaths"].as_u64() <= e["session"]["breaths"].as_u64());
            assert!(w["time_s"].as_f64() <= e["session"]["time_s"].as_f64());
            let d = e["session"]["time_s"].as_f64().unwrap() - w["time_s"].as_f64().unwrap();
            assert!((e["saved_s"].as_f64().unwrap() - d).abs() < 1e-9);
            saved += d;
        }
    }
    let total = offset["totals"]["saved_s"].as_f64().unwrap();
    assert!((total - saved).abs() < 1e-9);
    assert!(total > 0.0, "an eager rule saves time: {offset}");
    // The text output says what a what-if cannot know.
    let o = hilbo(&["replay", s(&j), "--rule", "offset", "--threshold", "0.0"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("cannot know what the optimiser would have proposed"));
}

#[test]
fn a_bad_rule_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let j = session(dir.path(), "");
    let o = hilbo(&["replay", s(&j), "--rule", "gittins", "--threshold", "1.5"]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("stopping"), "{}", stderr(&o));
    let o = hilbo(&["replay", s(&j), "--rule", "sometimes"]);
    assert!(!o.status.success());
}

#[test]
fn adaptive_thresholds_replay_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let j = session(dir.path(), "adaptive = true\nadaptive_window = 3\n");
    let r = json(&hilbo(&["replay", s(&j), "--json"]));
    assert_eq!(r["reproduced"], true, "{}", r["first_mismatch"]);
    assert!(
        r["session_rule"] != r["what_if_rule"],
        "the adapted rule is replayed"
    );
    for e in evaluations(&r) {
        assert_eq!(e["outcome"], "same", "{e}");
    }
    // A what-if with adaptive offsets builds its thresholds from the same
    // exploration traces.
    let w = json(&hilbo(&[
        "replay",
        s(&j),
        "--rule",
        "offset",
        "--adaptive",
        "--json",
    ]));
    assert!(w["what_if_rule"].as_str().unwrap().contains("offset"));
    assert_eq!(
        w["totals"]["evaluations"], r["totals"]["evaluations"],
        "the same evaluations are replayed"
    );
}

/// A journal written by an earlier release (`tests/fixtures/README.md`)
/// replays with the rules it was run with: every journaled decision is
/// reproduced, though today's sessions count breaths differently.
#[test]
fn a_journal_from_an_earlier_release_replays_exactly() {
    replays_exactly("journal-schema1.sqlite");
}

/// Replay a copy of the fixture `name`: every journaled decision is
/// reproduced. Returns the copy's directory and path.
fn replays_exactly(name: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join(name);
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name),
        &j,
    )
    .unwrap();
    let r = json(&hilbo(&["replay", s(&j), "--json"]));
    assert_eq!(r["reproduced"], true, "{}", r["first_mismatch"]);
    assert_eq!(r["mismatches"], 0);
    assert!(r["decisions_journaled"].as_u64().unwrap() > 100);
    (dir, j)
}

/// A journal written by the main of the day the session loop and the
/// journal replay became one (`tests/fixtures/README.md`, with proposals
/// computed beside the loop) replays to the same decisions and exports.
#[test]
fn a_journal_from_the_one_session_loop_replays_exactly_and_exports() {
    let (_dir, j) = replays_exactly("journal-5d3b933.sqlite");
    let e = json(&hilbo(&["export", s(&j), "--json"]));
    assert_eq!(e["evaluations"].as_array().map(Vec::len), Some(16), "{e}");
}
