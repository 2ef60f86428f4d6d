//! `hilbo estimate` end to end: the real binary on files written here.

use std::path::{Path, PathBuf};

mod common;

use common::{hilbo, json, stderr};
use hilbo_core::estimate::{SyntheticConfig, synthetic_breaths};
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
        &["missing.csv", "missing column `vco2_ml_min`"],
    );

    let litres = w(
        "litres.csv",
        b"time_s,vo2_ml_min,vco2_ml_min\n0,1.0,0.85\n2.5,1.1,0.9\n5,1.0,0.86\n",
    );
    fails_with(
        &["estimate", &litres],
        &["litres.csv", "row 2", "vo2_ml_min", "L/min"],
    );

    let bad_cell = w(
        "cell.csv",
        b"time_s,vo2_ml_min,vco2_ml_min\n0,1000,850\n2.5,1000,oops\n",
    );
    fails_with(
        &["estimate", &bad_cell],
        &["cell.csv", "row 3", "vco2_ml_min", "oops"],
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
