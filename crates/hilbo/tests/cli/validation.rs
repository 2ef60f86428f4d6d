//! The validation phase end to end: `hilbo run --config` with a
//! `[validation]` section on the virtual subject.

use crate::common::{hilbo, json, s, write};

const CONFIG: &str = r#"
seed = 4
exploration = 3
max_breaths = 12
min_breaths = 3
max_seconds = 60.0
break_min = 0.5
budget_min = 6.0
[estimator]
tune = false
[validation]
conditions = ["best", "zero", [240.0, 5.0, 25.0, 50.0, 0.5, 0.5]]
duration_s = 240.0
"#;

#[test]
fn opt_beats_off_and_the_table_is_reported() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = write(dir.path(), "exp.toml", CONFIG);
    let j = dir.path().join("v.sqlite");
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
    let v = summary["validation"].as_array().unwrap();
    assert_eq!(v.len(), 3);
    let mut labels: Vec<&str> = v.iter().map(|x| x["label"].as_str().unwrap()).collect();
    labels.sort();
    assert_eq!(labels, vec!["FIX", "OFF", "OPT"]);
    let by = |l: &str| v.iter().find(|x| x["label"] == l).unwrap();
    for x in v {
        let d = x["end_s"].as_f64().unwrap() - x["start_s"].as_f64().unwrap();
        assert!((240.0..244.0).contains(&d), "{d}");
        assert_eq!(x["reason"], "duration");
        let c = &x["cost"];
        assert!(c["lower95"].as_f64() < c["mean"].as_f64());
        assert!(c["mean"].as_f64() < c["upper95"].as_f64());
    }
    assert!(by("OFF")["setting"].is_null());
    assert_eq!(by("OPT")["setting"], summary["best_setting"]);
    let opt = by("OPT")["cost"]["mean"].as_f64().unwrap();
    let off = by("OFF")["cost"]["mean"].as_f64().unwrap();
    assert!(opt < off, "OPT {opt} should beat OFF {off}");
    let red = summary["validation_reductions"].as_array().unwrap();
    let r = red
        .iter()
        .find(|r| r["condition"] == "OPT" && r["against"] == "OFF")
        .unwrap();
    let pct = r["reduction_pct"].as_f64().unwrap();
    assert!((pct - 100.0 * (1.0 - opt / off)).abs() < 1e-9);
    assert!(pct > 0.0);
    assert!(r["lower95_pct"].as_f64().unwrap() < pct && pct < r["upper95_pct"].as_f64().unwrap());
    assert!(
        red.iter()
            .any(|r| r["condition"] == "OPT" && r["against"] == "FIX")
    );
    assert!(
        red.iter()
            .any(|r| r["condition"] == "FIX" && r["against"] == "OFF")
    );
    // The validation evaluations are not told to the optimiser, and the
    // optimisation time is the budget, not the validation.
    assert!(summary["optimisation_time_s"].as_f64().unwrap() < 6.0 * 60.0 + 61.0);
    // hilbo export shows the same table.
    let o = hilbo(&["export", s(&j)]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("validation (thesis Table 4.2)"), "{text}");
    assert!(text.contains("reduction OPT vs OFF"), "{text}");
    let x = json(&hilbo(&["export", s(&j), "--json"]));
    assert_eq!(x["summary"]["validation"], summary["validation"]);
    // A bad condition is refused with the field named.
    let bad = write(
        dir.path(),
        "bad.toml",
        "[validation]\nconditions = [\"best\", \"nothing\"]\n",
    );
    let o = hilbo(&[
        "run",
        "--config",
        s(&bad),
        "--speed",
        "max",
        "--journal",
        s(&dir.path().join("bad.sqlite")),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("validation.conditions[1]"), "{err}");
}
