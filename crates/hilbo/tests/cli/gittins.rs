//! `hilbo gittins` through the real binary.

use std::process::Output;

use crate::common::{hilbo_in, json, stderr};

/// Run `hilbo gittins` with `args` in a fresh directory.
fn hilbo(args: &[&str]) -> Output {
    let dir = tempfile::tempdir().expect("temp dir");
    let args: Vec<&str> = std::iter::once("gittins")
        .chain(args.iter().copied())
        .collect();
    hilbo_in(dir.path(), &args)
}

fn stdout(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[test]
fn one_index_json_matches_published_values() {
    // Gittins and Jones (1979), discount 0.9, uniform prior.
    for (a, b, nu) in [("1", "1", 0.7029), ("2", "1", 0.8001), ("1", "3", 0.3796)] {
        let v = json(&hilbo(&[
            "--discount",
            "0.9",
            "--alpha",
            a,
            "--beta",
            b,
            "--json",
        ]));
        let index = v["index"].as_f64().expect("index");
        assert!((index - nu).abs() < 1e-4, "({a}, {b}): {index}");
        assert_eq!(v.as_object().map(|o| o.len()), Some(1), "{v}");
    }
    let v = json(&hilbo(&["--discount", "0.99", "--json"]));
    assert!((v["index"].as_f64().unwrap() - 0.8699).abs() < 1e-4);
}

#[test]
fn one_index_independent_value_and_tolerance() {
    // Discount 0.95, Beta(4, 7): 0.4528231040 by an independent computation.
    let v = json(&hilbo(&[
        "--discount",
        "0.95",
        "--alpha",
        "4",
        "--beta",
        "7",
        "--tolerance",
        "1e-9",
        "--json",
    ]));
    let index = v["index"].as_f64().unwrap();
    assert!(
        (0.4528231040 - 1.1e-9..=0.4528231040 + 1e-10).contains(&index),
        "{index}"
    );
}

#[test]
fn one_index_human_line() {
    let out = hilbo(&["--discount", "0.9", "--alpha", "1", "--beta", "1"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    assert!(text.contains("Beta(1, 1)"), "{text}");
    assert!(text.contains("0.9"), "{text}");
    assert!(text.contains("0.702889"), "{text}");
}

#[test]
fn table_csv_has_every_state() {
    let out = hilbo(&["--table", "--discount", "0.9", "--horizon", "4", "--csv"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = stdout(&out);
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("successes,failures,alpha,beta,index"));
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    // 1 + 2 + 3 + 4 + 5 states.
    assert_eq!(rows.len(), 15);
    let find = |s: &str, f: &str| -> f64 {
        rows.iter()
            .find(|r| r[0] == s && r[1] == f)
            .map(|r| r[4].parse().unwrap())
            .unwrap()
    };
    assert!((find("0", "0") - 0.7028891938).abs() < 2e-6);
    assert!((find("1", "0") - 0.8000562828).abs() < 2e-6);
    assert!((find("2", "2") - 0.6009986684).abs() < 2e-6);
    assert!((find("0", "2") - 0.3796283381).abs() < 2e-6);
}

#[test]
fn table_json_and_human() {
    let v = json(&hilbo(&[
        "--table",
        "--discount",
        "0.95",
        "--horizon",
        "11",
        "--json",
    ]));
    let states = v["states"].as_array().unwrap();
    assert_eq!(states.len(), 78);
    assert_eq!(v["horizon"], 11);
    assert!(v["truncation_depth"].as_u64().unwrap() > 100);
    let s = states
        .iter()
        .find(|s| s["successes"] == 9 && s["failures"] == 1)
        .unwrap();
    assert!((s["index"].as_f64().unwrap() - 0.8838089569).abs() < 1e-6);
    assert_eq!(s["alpha"], 10.0);

    // A non-uniform prior.
    let v = json(&hilbo(&[
        "--table",
        "--discount",
        "0.8",
        "--horizon",
        "1",
        "--alpha",
        "2.5",
        "--beta",
        "1.5",
        "--json",
    ]));
    let first = &v["states"][0];
    assert!((first["index"].as_f64().unwrap() - 0.7068108235).abs() < 1e-6);

    let out = hilbo(&["--table", "--discount", "0.9", "--horizon", "2"]);
    assert!(out.status.success());
    let text = stdout(&out);
    assert!(text.contains("6 states"), "{text}");
    assert_eq!(text.lines().count(), 2 + 6);
}

fn assert_fails(args: &[&str], needles: &[&str]) {
    let out = hilbo(args);
    assert!(!out.status.success(), "{args:?} should fail");
    let err = stderr(&out);
    for n in needles {
        assert!(err.contains(n), "{args:?}: `{n}` not in: {err}");
    }
    assert!(
        stdout(&out).is_empty(),
        "{args:?}: printed {}",
        stdout(&out)
    );
}

#[test]
fn bad_input_is_named_with_its_range() {
    assert_fails(&["--discount", "1.5"], &["discount", "(0, 1)", "1.5"]);
    assert_fails(&["--discount", "1"], &["discount", "(0, 1)"]);
    assert_fails(&["--discount", "0"], &["discount", "(0, 1)"]);
    assert_fails(&["--discount", "-0.5"], &["discount", "-0.5"]);
    assert_fails(&["--discount", "nan"], &["discount", "NaN"]);
    assert_fails(
        &["--discount", "0.9", "--alpha", "0"],
        &["alpha", "> 0", "0"],
    );
    assert_fails(
        &["--discount", "0.9", "--beta", "-2"],
        &["beta", "> 0", "-2"],
    );
    assert_fails(
        &["--discount", "0.9", "--tolerance", "0.5"],
        &["tolerance", "1e-10", "0.5"],
    );
    assert_fails(
        &["--table", "--discount", "0.9", "--horizon", "0"],
        &["horizon", "at least 1"],
    );
    assert_fails(&["--discount", "0.99999"], &["discount", "depth"]);
    // Usage errors from the argument parser.
    assert_fails(&["--discount", "0.9", "--horizon", "3"], &["--table"]);
    assert_fails(&["--table", "--discount", "0.9"], &["--horizon"]);
    assert_fails(
        &[
            "--table",
            "--discount",
            "0.9",
            "--horizon",
            "2",
            "--csv",
            "--json",
        ],
        &["--json"],
    );
    assert_fails(&["--alpha", "1"], &["--discount"]);
}
