//! `hilbo export` on journals of real sessions (finished and crashed).

mod common;

use std::path::Path;

use common::{hilbo, json, s, stderr, write};

const SMALL: &str = r#"
seed = 4
exploration = 3
max_breaths = 12
min_breaths = 3
max_seconds = 60.0
break_min = 0.5
budget_min = 3.0
[estimator]
tune = false
"#;

fn session(dir: &Path, name: &str) -> (std::path::PathBuf, serde_json::Value) {
    let cfg = write(dir, "exp.toml", SMALL);
    let j = dir.join(name);
    let summary = json(&hilbo(&[
        "run",
        "--config",
        s(&cfg),
        "--speed",
        "max",
        "--json",
        "--journal",
        s(&j),
    ]));
    (j, summary)
}

#[test]
fn json_has_the_issue_fields_and_matches_the_session() {
    let dir = tempfile::tempdir().unwrap();
    let (j, summary) = session(dir.path(), "a.sqlite");
    let x = json(&hilbo(&["export", s(&j), "--json"]));
    assert_eq!(x["finished"], true);
    assert_eq!(x["summary"], summary, "the journaled summary is the run's");
    assert!(x["partial_summary"].is_null());
    let evals = x["evaluations"].as_array().unwrap();
    assert_eq!(evals.len() as u64, summary["evaluations"].as_u64().unwrap());
    let decisions = x["decisions"].as_array().unwrap();
    for (i, e) in evals.iter().enumerate() {
        for key in [
            "setting",
            "start_s",
            "end_s",
            "breaths",
            "mean",
            "variance",
            "statistic",
            "reason",
        ] {
            assert!(e.get(key).is_some(), "evaluation {i} lacks {key}: {e}");
        }
        assert_eq!(e["index"].as_u64(), Some(i as u64));
        assert_eq!(e["setting"].as_array().unwrap().len(), 6);
        assert!(e["end_s"].as_f64().unwrap() > e["start_s"].as_f64().unwrap());
        // Its breath count and final estimate are those of its last
        // decision.
        let mine: Vec<&serde_json::Value> = decisions
            .iter()
            .filter(|d| d["evaluation"].as_u64() == Some(i as u64))
            .collect();
        let last = mine.last().unwrap();
        assert_eq!(last["step"], e["breaths"]);
        assert_eq!(last["estimate"]["mean"], e["mean"]);
        assert_eq!(last["estimate"]["variance"], e["variance"]);
        assert_eq!(last["stop"].as_bool(), Some(e["reason"] != "budget"));
    }
    // Every proposal that was measured names its evaluation, with the same
    // setting.
    let props = x["proposals"].as_array().unwrap();
    assert!(props.len() >= evals.len());
    for p in props {
        if let Some(k) = p["evaluation"].as_u64() {
            assert_eq!(p["setting"], evals[k as usize]["setting"]);
        }
    }
    // Every evaluation was proposed once.
    let used: std::collections::BTreeSet<u64> = props
        .iter()
        .filter_map(|p| p["evaluation"].as_u64())
        .collect();
    assert_eq!(used.len(), evals.len());
    // Breaths: used ones carry the evaluation; counts add up.
    let breaths = x["breaths"].as_array().unwrap();
    let used = breaths.iter().filter(|b| b["used"] == true).count();
    assert_eq!(used, decisions.len());
    assert_eq!(
        breaths.iter().filter(|b| b["accepted"] == true).count() as u64,
        summary["breaths_accepted"].as_u64().unwrap()
    );
}

#[test]
fn csv_files_have_one_row_per_record() {
    let dir = tempfile::tempdir().unwrap();
    let (j, summary) = session(dir.path(), "a.sqlite");
    let out = dir.path().join("csv");
    let o = hilbo(&["export", s(&j), "--csv", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let x = json(&hilbo(&["export", s(&j), "--json"]));
    let rows = |name: &str| -> Vec<csv::StringRecord> {
        let mut r = csv::Reader::from_path(out.join(name)).unwrap();
        r.records().map(|r| r.unwrap()).collect()
    };
    let header = |name: &str| -> Vec<String> {
        let mut r = csv::Reader::from_path(out.join(name)).unwrap();
        r.headers().unwrap().iter().map(str::to_string).collect()
    };
    assert_eq!(
        rows("evaluations.csv").len(),
        x["evaluations"].as_array().unwrap().len()
    );
    assert_eq!(
        rows("proposals.csv").len(),
        x["proposals"].as_array().unwrap().len()
    );
    assert_eq!(
        rows("breaths.csv").len(),
        x["breaths"].as_array().unwrap().len()
    );
    assert_eq!(
        rows("decisions.csv").len(),
        x["decisions"].as_array().unwrap().len()
    );
    let h = header("evaluations.csv");
    assert!(h.contains(&"peak_force".to_string()) && h.contains(&"reason".to_string()));
    let summary_rows = rows("summary.csv");
    let get = |k: &str| {
        summary_rows
            .iter()
            .find(|r| &r[0] == k)
            .map(|r| r[1].to_string())
    };
    assert_eq!(get("finished").as_deref(), Some("true"));
    assert_eq!(
        get("evaluations").unwrap(),
        summary["evaluations"].to_string()
    );
    assert!(get("best_cost.mean").is_some());
    // The table: every evaluation line.
    let o = hilbo(&["export", s(&j)]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("evaluations") && text.contains("summary"),
        "{text}"
    );
    assert!(!text.contains("SO FAR"));
}

#[test]
fn an_unfinished_journal_exports_a_partial_summary() {
    use hilbo_lab::config::ExperimentConfig;
    use hilbo_lab::engine::{Action, Engine, Event};
    use hilbo_lab::runner::{RunOptions, run_virtual};
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("crashed.sqlite");
    let config = ExperimentConfig::from_toml(SMALL).unwrap();
    let options = RunOptions {
        journal: Some(j.clone()),
        ..RunOptions::default()
    };
    // The process "dies" in the middle of the optimisation phase.
    let mut events = 0;
    let mut hook = |_: &Engine, _: &Event, _: &[Action]| {
        events += 1;
        if events == 150 {
            panic!("simulated crash");
        }
    };
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        run_virtual(config, &options, None, &mut hook)
    }));
    assert!(r.is_err(), "the session must have crashed");
    let x = json(&hilbo(&["export", s(&j), "--json"]));
    assert_eq!(x["finished"], false);
    assert!(x["summary"].is_null());
    let p = &x["partial_summary"];
    assert!(p.is_object());
    let finished = x["evaluations"].as_array().unwrap().len() as u64;
    assert!(finished >= 3, "some evaluations finished before the crash");
    assert_eq!(p["evaluations"].as_u64(), Some(finished));
    assert!(x["in_progress"]["estimates"].as_array().is_some());
    assert_eq!(x["journal"]["events"].as_u64(), Some(150));
    let o = hilbo(&["export", s(&j)]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("did not finish"), "{text}");
    assert!(text.contains("in progress"), "{text}");
}
