//! `hilbo export` on journals of real sessions (finished and crashed).

use std::path::Path;

use crate::common::{hilbo, json, s, stderr, write};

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
    use hilbo_lab::runner::{RunOptions, SubjectFactory, run_virtual};
    let dir = tempfile::tempdir().unwrap();
    let j = dir.path().join("crashed.sqlite");
    let config = ExperimentConfig::from_toml(SMALL).unwrap();
    let options = RunOptions {
        journal: Some(j.clone()),
        subject: Some(SubjectFactory::new(hilbo_sim::breaths::default_stream)),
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

/// A journal written before malformed lines and device commands were
/// exported (schema 1, by the previous release): it still exports, and the
/// export now lists each malformed line with its line number and reason,
/// each rejected breath with its reason, and each device command as sent.
#[test]
fn an_older_journal_exports_its_malformed_lines_and_rejections() {
    let dir = tempfile::tempdir().unwrap();
    let fixture =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/journal-schema1.sqlite");
    let j = dir.path().join("old.sqlite");
    std::fs::copy(&fixture, &j).unwrap();
    let x = json(&hilbo(&["export", s(&j), "--json"]));
    assert_eq!(x["finished"], true);
    assert_eq!(x["evaluations"].as_array().unwrap().len(), 12);
    assert_eq!(x["summary"]["malformed"], 2);
    let malformed = x["malformed"].as_array().unwrap();
    let lines: Vec<(u64, &str, &str)> = malformed
        .iter()
        .map(|m| {
            (
                m["line_number"].as_u64().unwrap(),
                m["line"].as_str().unwrap(),
                m["reason"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(lines.len(), 2);
    assert_eq!(lines[0].0, 12);
    assert_eq!(lines[0].1, "garbage line here");
    assert!(lines[0].2.starts_with("header column 1"), "{}", lines[0].2);
    assert_eq!(
        lines[1],
        (
            23,
            "52.5,abc,800",
            "column 2 (vo2_ml_min) = `abc` is not a number"
        )
    );
    // The lines are those of the replayed file.
    let csv = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/journal-schema1-breaths.csv"),
    )
    .unwrap();
    let file: Vec<&str> = csv.lines().collect();
    for (n, line, _) in &lines {
        assert_eq!(file[*n as usize - 1], *line);
    }
    let rejected: Vec<(&str, f64)> = x["breaths"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|b| b["accepted"] == false)
        .map(|b| (b["reason"].as_str().unwrap(), b["time_s"].as_f64().unwrap()))
        .collect();
    assert_eq!(
        rejected,
        [("vo2_out_of_range", 77.5), ("time_backwards", 92.5)]
    );
    let commands = x["device_commands"].as_array().unwrap();
    assert!(!commands.is_empty());
    assert!(
        commands
            .iter()
            .all(|c| c["sent"] == true && c["error"].is_null())
    );
    assert!(
        x.to_string().find("delivered").is_none(),
        "no `delivered` in the export"
    );
    // The table lists them; the CSV files hold them.
    let o = hilbo(&["export", s(&j)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("malformed line 12 (event"), "{text}");
    assert!(text.contains("malformed line 23 (event"), "{text}");
    assert!(text.contains(": vo2_out_of_range"), "{text}");
    assert!(text.contains(": time_backwards"), "{text}");
    assert!(text.contains(" sent (taken by the link"), "{text}");
    let out = dir.path().join("csv");
    let o = hilbo(&["export", s(&j), "--csv", s(&out)]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = std::fs::read_to_string(out.join("malformed.csv")).unwrap();
    let rows: Vec<&str> = m.lines().collect();
    assert_eq!(rows[0], "event_seq,time_s,line_number,reason,line");
    assert_eq!(rows.len(), 3);
    assert!(rows[2].contains(",23,"), "{m}");
    assert!(rows[2].ends_with(",\"52.5,abc,800\""), "{m}");
    let d = std::fs::read_to_string(out.join("device_commands.csv")).unwrap();
    assert!(
        d.starts_with("event_seq,time_s,sent,command,error\n"),
        "{d}"
    );
    assert_eq!(d.lines().count(), commands.len() + 1);
}
