//! `hilbo estimate` end to end: the real binary on files written here.

use std::path::{Path, PathBuf};

#[path = "../../../hilbo-lab/tests/support/xlsx.rs"]
mod xlsx;

use crate::common::{hilbo, hilbo_in, json, small_experiment, stderr, write};
use hilbo_core::estimate::{SyntheticConfig, synthetic_breaths};
use hilbo_lab::journal::Journal;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Two synthetic conditions (300 W, then a step to `cost`), plus two bad
/// rows in the second: VO2 out of range and a duplicate time.
fn synthetic_file(dir: &Path, cost: f64, seed: u64) -> PathBuf {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let base = synthetic_breaths(
        &SyntheticConfig {
            start_cost: 300.0,
            cost: 300.0,
            time_offset_s: 30.0,
            marker: Some("baseline".into()),
            ..Default::default()
        },
        &mut rng,
    )
    .unwrap();
    let t1 = base.last().unwrap().time_s + 2.5;
    let step = synthetic_breaths(
        &SyntheticConfig {
            start_cost: 300.0,
            cost,
            time_offset_s: t1,
            duration_s: 240.0,
            marker: Some("A".into()),
            ..Default::default()
        },
        &mut rng,
    )
    .unwrap();
    let mut text = String::from("time_s,vo2_ml_min,vco2_ml_min,marker\n");
    for (i, b) in base.iter().chain(&step).enumerate() {
        text += &format!(
            "{},{},{},{}\n",
            b.time_s,
            b.vo2_ml_min,
            b.vco2_ml_min,
            b.marker.as_deref().unwrap_or("")
        );
        if i == base.len() + 10 {
            // out of range, then a repeat of this breath's time
            text += &format!("{},5000,850,\n", b.time_s + 0.5);
            text += &format!("{},900,800,\n", b.time_s);
        }
    }
    let p = dir.join("breaths.csv");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn json_output_has_the_documented_shape_and_finds_the_steady_state() {
    let dir = tempfile::tempdir().unwrap();
    let p = synthetic_file(dir.path(), 390.0, 7);
    let v = json(&hilbo(&["estimate", p.to_str().unwrap(), "--json"]));
    assert_eq!(v["condition"], 1);
    assert_eq!(v["marker"], "A");
    assert_eq!(v["estimator"], "ukf");
    assert_eq!(v["rejected"]["vo2_out_of_range"], 1);
    assert_eq!(v["rejected"]["duplicate_time"], 1);
    let mean = v["mean"].as_f64().unwrap();
    let sd = v["variance"].as_f64().unwrap().sqrt();
    assert!((mean - 390.0).abs() < 3.0 * sd + 5.0, "{mean} ± {sd}");
    assert!(sd < 20.0);
    let trace = v["trace"].as_array().unwrap();
    assert_eq!(trace.len() as u64, v["accepted"].as_u64().unwrap());
    assert_eq!(trace[0]["time_s"], 0.0);
    let last = trace.last().unwrap();
    assert_eq!(last["mean"], v["mean"]);
    assert!(last["variance"].as_f64().unwrap() < trace[0]["variance"].as_f64().unwrap());
}

#[test]
fn every_estimator_condition_selection_tuning_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let p = synthetic_file(dir.path(), 250.0, 9);
    let ps = p.to_str().unwrap();
    for name in ["kf", "least-squares", "window", "ukf"] {
        let v = json(&hilbo(&["estimate", ps, "--estimator", name, "--json"]));
        assert_eq!(v["estimator"], name);
        let mean = v["mean"].as_f64().unwrap();
        assert!((mean - 250.0).abs() < 40.0, "{name}: {mean}");
    }
    let v = json(&hilbo(&["estimate", ps, "--condition", "0", "--json"]));
    assert_eq!(v["marker"], "baseline");
    assert!((v["mean"].as_f64().unwrap() - 300.0).abs() < 30.0);
    let v = json(&hilbo(&[
        "estimate",
        ps,
        "--condition",
        "baseline",
        "--json",
    ]));
    assert_eq!(v["condition"], 0);

    let v = json(&hilbo(&["estimate", ps, "--tune", "--json"]));
    let cv = v["tuned"]["measurement_cv"].as_f64().unwrap();
    assert!((0.08..0.3).contains(&cv), "{cv}");

    let svg = dir.path().join("out.svg");
    let o = hilbo(&["estimate", ps, "--plot", svg.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.contains("<svg") && text.contains("variance of c"));
    let human = String::from_utf8_lossy(&o.stdout);
    assert!(human.contains("90 % interval"), "{human}");

    let v = json(&hilbo(&["estimate", ps, "--body-mass", "70", "--json"]));
    assert_eq!(v["unit"], "W/kg");
    assert!((v["mean"].as_f64().unwrap() - 250.0 / 70.0).abs() < 0.6);
}

#[test]
fn cosmed_fixture_is_read() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../hilbo-lab/tests/data/cosmed_ok.xlsx");
    let v = json(&hilbo(&["estimate", p.to_str().unwrap(), "--json"]));
    assert_eq!(v["marker"], "A");
    assert_eq!(v["accepted"], 4);
}

fn fails_with(args: &[&str], needles: &[&str]) {
    let o = hilbo(args);
    assert!(!o.status.success(), "expected failure for {args:?}");
    let e = stderr(&o);
    for n in needles {
        assert!(e.contains(n), "stderr lacks `{n}`: {e}");
    }
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let w = |name: &str, text: &[u8]| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_owned()
    };
    let missing = w("missing.csv", b"time_s,vo2_ml_min\n0,1000\n");
    fails_with(
        &["estimate", &missing],
        &["missing.csv", "line 1", "no vco2_ml_min column"],
    );

    let litres = w(
        "litres.csv",
        b"time_s,vo2_ml_min,vco2_ml_min\n0,1.0,0.85\n2.5,1.1,0.9\n5,1.0,0.86\n",
    );
    fails_with(
        &["estimate", &litres],
        &["litres.csv", "row 2", "vo2_ml_min", "L/min"],
    );

    let bad_header = w(
        "header.csv",
        b"time_s,vo2_l_min,vco2_ml_min\n0,1000,850\n2.5,1000,850\n",
    );
    fails_with(
        &["estimate", &bad_header],
        &["header.csv", "line 1", "column 2", "`vo2_l_min`"],
    );

    // every breath of condition B is rejected (RER 0.3)
    let empty = w(
        "empty.csv",
        b"time_s,vo2_ml_min,vco2_ml_min,marker\n0,1000,850,A\n2.5,1000,850,\n5,1000,300,B\n7.5,1000,300,\n",
    );
    fails_with(
        &["estimate", &empty],
        &[
            "empty.csv",
            "condition 1",
            "`B`",
            "no usable breaths",
            "rer_out_of_range",
        ],
    );
    fails_with(
        &["estimate", &empty, "--condition", "7"],
        &["condition 7 does not exist"],
    );
    fails_with(
        &["estimate", &empty, "--condition", "Z"],
        &["no condition with marker `Z`"],
    );

    let binary = w("data.bin", &[0u8, 159, 146, 150, 0, 1, 2]);
    fails_with(&["estimate", &binary], &["data.bin", "binary"]);
    let prose = w("notes.txt", b"hello, world\nthis is not a breath file\n");
    fails_with(&["estimate", &prose], &["notes.txt", "no supported layout"]);
    let fake_xlsx = w("fake.xlsx", b"PK\x03\x04garbage");
    fails_with(&["estimate", &fake_xlsx], &["fake.xlsx", "COSMED"]);
    fails_with(
        &["estimate", dir.path().join("nope.csv").to_str().unwrap()],
        &["nope.csv", "cannot read"],
    );
    fails_with(
        &["estimate", &empty, "--estimator", "kf", "--tune"],
        &["--tune", "ukf"],
    );
}

/// Breaths every 2.5 s at 1000 / 850 mL/min with small variation.
fn steady(n: usize, t0: f64) -> Vec<(f64, f64, f64)> {
    (0..n)
        .map(|i| {
            let v = 1000.0 + 30.0 * ((i as f64) * 0.7).sin();
            (t0 + 2.5 * i as f64, v, 0.85 * v)
        })
        .collect()
}

#[test]
fn an_unparsable_row_is_a_counted_rejection_in_estimate_and_in_run() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from("time_s,vo2_ml_min,vco2_ml_min\n");
    for (i, (t, v, c)) in steady(40, 0.0).into_iter().enumerate() {
        text += &format!("{t},{v},{c}\n");
        if i == 0 {
            text += "12,abc,800\n"; // row 3
        }
    }
    let p = write(dir.path(), "b.csv", &text);
    let ps = p.to_str().unwrap();
    let o = hilbo(&["estimate", ps, "--json"]);
    let v = json(&o);
    assert_eq!(v["malformed"], 1);
    assert_eq!(v["accepted"], 40);
    let row = &v["malformed_rows"][0];
    assert_eq!(row["row"], 3);
    assert_eq!(row["text"], "12,abc,800");
    let reason = row["reason"].as_str().unwrap().to_string();
    assert!(
        reason.contains("vo2_ml_min") && reason.contains("abc"),
        "{reason}"
    );
    assert!(stderr(&o).contains("row 3"), "{}", stderr(&o));
    let human = hilbo(&["estimate", ps]);
    assert!(human.status.success(), "{}", stderr(&human));
    let out = String::from_utf8_lossy(&human.stdout);
    assert!(out.contains("rows not read: 1 (first: row 3"), "{out}");

    // The same file replayed by `hilbo run`: the same row, the same reason.
    write(dir.path(), "exp.toml", &small_experiment(3, 10.0, ""));
    let o = hilbo_in(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--source",
            "file:b.csv",
            "--journal",
            "j.sqlite",
            "--json",
        ],
    );
    let summary = json(&o);
    assert_eq!(summary["malformed"], 1);
    let j = Journal::open_read_only(dir.path().join("j.sqlite")).unwrap();
    let malformed: Vec<serde_json::Value> = j
        .events::<serde_json::Value>()
        .unwrap()
        .into_iter()
        .filter(|e| e.kind == "malformed")
        .map(|e| e.event)
        .collect();
    assert_eq!(malformed.len(), 1);
    assert_eq!(
        malformed[0]["reason"].as_str().unwrap(),
        format!("line 3: {reason}")
    );
}

#[test]
fn a_wrong_header_is_an_error_naming_file_and_column_in_estimate_and_in_run() {
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from("time_s,vo2_ml_min,vco2,rer\n");
    for (t, v, c) in steady(10, 0.0) {
        text += &format!("{t},{v},{c},0.85\n");
    }
    let p = write(dir.path(), "h.csv", &text);
    fails_with(
        &["estimate", p.to_str().unwrap()],
        &["h.csv", "line 1", "column 4", "`rer`"],
    );
    write(dir.path(), "exp.toml", &small_experiment(3, 10.0, ""));
    let o = hilbo_in(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--source",
            "file:h.csv",
            "--journal",
            "j.sqlite",
        ],
    );
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("h.csv") && e.contains("line 1") && e.contains("`rer`"),
        "{e}"
    );
    assert!(
        !dir.path().join("j.sqlite").exists(),
        "refused before a journal is made"
    );
}

#[test]
fn an_xlsx_with_a_far_cell_is_read_sparse_in_bounded_time() {
    // The breath table plus one cell at ZZ100000: a dense read would make a
    // grid of 702 x 100,000 cells (2.2 GB).
    let breaths: Vec<(f64, f64, f64, Option<&str>)> = steady(12, 3.0)
        .into_iter()
        .enumerate()
        .map(|(i, (t, v, c))| (t, v, c, (i == 0).then_some("A")))
        .collect();
    let mut rows = xlsx::cosmed_rows(&breaths);
    rows.push_str(&format!(
        r#"<row r="100000">{}</row>"#,
        xlsx::cell(701, 100_000, "1")
    ));
    let book = xlsx::workbook(&[("Data", Some("A1:ZZ100000"), &rows)]);
    assert!(book.len() < 8_000, "{} bytes", book.len());
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("far.xlsx");
    std::fs::write(&p, &book).unwrap();
    let start = std::time::Instant::now();
    let v = json(&hilbo(&["estimate", p.to_str().unwrap(), "--json"]));
    let took = start.elapsed();
    assert_eq!(v["accepted"], 12);
    assert_eq!(v["marker"], "A");
    assert_eq!(v["malformed"], 0);
    assert!(took < std::time::Duration::from_secs(10), "{took:?}");
}

#[test]
fn tune_on_a_200k_row_file_is_bounded() {
    // 40 conditions of 5,000 breaths.
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from("time_s,vo2_ml_min,vco2_ml_min,marker\n");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut t = 0.0;
    for c in 0..40 {
        let cost = 280.0 + 5.0 * c as f64;
        let b = synthetic_breaths(
            &SyntheticConfig {
                start_cost: 300.0,
                cost,
                time_offset_s: t,
                duration_s: 5000.0 * 6.0,
                marker: Some(format!("c{c}")),
                ..Default::default()
            },
            &mut rng,
        )
        .unwrap();
        let b = &b[..5000];
        for x in b {
            text += &format!(
                "{},{},{},{}\n",
                x.time_s,
                x.vo2_ml_min,
                x.vco2_ml_min,
                x.marker.as_deref().unwrap_or("")
            );
        }
        t = b.last().unwrap().time_s + 2.5;
    }
    let rows = text.lines().count() - 1;
    assert!(rows >= 190_000, "{rows} rows");
    let p = write(dir.path(), "long.csv", &text);
    let start = std::time::Instant::now();
    let o = hilbo(&["estimate", p.to_str().unwrap(), "--tune", "--json"]);
    let took = start.elapsed();
    let v = json(&o);
    let m = v["tuned"]["measurements"].as_u64().unwrap();
    assert!((9_000..=10_000).contains(&m), "{m} measurements");
    assert!(stderr(&o).contains("tuned on"), "{}", stderr(&o));
    assert!(took < std::time::Duration::from_secs(120), "{took:?}");
    eprintln!("estimate --tune on {rows} rows: {took:?}, {m} measurements");
    let help = hilbo(&["estimate", "--help"]);
    assert!(String::from_utf8_lossy(&help.stdout).contains("at most 10,000"));
}
