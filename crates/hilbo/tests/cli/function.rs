//! `hilbo function` on the real binary.

use std::process::Output;

use crate::common::{hilbo, stderr};

fn json_value(out: &Output) -> f64 {
    assert!(
        out.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    doc["value"].as_f64().expect("a number under \"value\"")
}

#[test]
fn branin_minimum_as_json() {
    let out = hilbo(&[
        "function",
        "branin",
        "--at",
        "-3.141592653589793,12.275",
        "--json",
    ]);
    let v = json_value(&out);
    assert!((v - 0.397887).abs() < 1e-6, "{v}");
}

#[test]
fn hartmann6_minimum_and_other_point() {
    let out = hilbo(&[
        "function",
        "hartmann6",
        "--at",
        "0.20169,0.150011,0.476874,0.275332,0.311652,0.6573",
        "--json",
    ]);
    assert!((json_value(&out) - -3.32237).abs() < 5e-6);
    let out = hilbo(&[
        "function",
        "hartmann6",
        "--at",
        "0.1,0.2,0.3,0.4,0.5,0.6",
        "--json",
    ]);
    assert!((json_value(&out) - -1.406_910_576_138_529_7).abs() < 1e-12);
}

#[test]
fn plain_output_is_the_number() {
    let out = hilbo(&["function", "levy", "--at", "1,1,1,1"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: f64 = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
    assert!(v.abs() < 1e-12);
    let out = hilbo(&["function", "ackley", "--at", "1,2,3,4"]);
    let v: f64 = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
    assert!((v - 8.434_694_444_437_465).abs() < 1e-12);
}

#[test]
fn unknown_name_lists_known_ones() {
    let out = hilbo(&["function", "rosenbrock", "--at", "0,0"]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("rosenbrock") && err.contains("hartmann6, ackley, levy, branin"),
        "{err}"
    );
}

#[test]
fn wrong_count_is_an_error() {
    let out = hilbo(&["function", "branin", "--at", "1,2,3"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("takes 2 coordinates, got 3"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn non_numbers_are_errors() {
    let out = hilbo(&["function", "branin", "--at", "1,abc"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("value 2 (`abc`) is not a number"),
        "{}",
        stderr(&out)
    );
    let out = hilbo(&["function", "branin", "--at", "1,NaN"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("not finite"), "{}", stderr(&out));
}

#[test]
fn points_outside_the_domain_name_the_coordinate() {
    let out = hilbo(&["function", "branin", "--at", "-5.5,3"]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("coordinate 1") && err.contains("[-5, 10]"),
        "{err}"
    );
    let out = hilbo(&["function", "ackley", "--at", "0,0,0,40", "--json"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("coordinate 4"), "{}", stderr(&out));
    assert!(out.stdout.is_empty());
}
