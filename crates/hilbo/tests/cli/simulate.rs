//! `hilbo simulate`, `hilbo sweep` and `hilbo report` on the real binary.

use std::process::Output;

use crate::common::{hilbo, stderr};

fn ok(out: &Output) {
    assert!(out.status.success(), "stderr: {}", stderr(out));
}

fn fails_with(out: &Output, needle: &str) {
    assert!(!out.status.success(), "should fail");
    let e = stderr(out);
    assert!(e.contains(needle), "stderr {e:?} should contain {needle:?}");
}

const SMALL: [&str; 10] = [
    "--max-measurements",
    "5",
    "--exploration",
    "3",
    "--budget",
    "35",
    "--candidates",
    "128",
    "--trials",
    "2",
];

fn simulate(dir: &str, extra: &[&str]) -> Output {
    let mut args = vec!["simulate", "--function", "branin", "--out", dir];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(extra);
    hilbo(&args)
}

#[test]
fn simulate_json_is_deterministic_for_a_seed() {
    let tmp = tempfile::tempdir().unwrap();
    let d1 = tmp.path().join("a");
    let d2 = tmp.path().join("b");
    let extra = [
        "--rule",
        "offset",
        "--threshold",
        "0.25",
        "--pw",
        "under",
        "--seed",
        "4",
        "--json",
    ];
    let a = simulate(d1.to_str().unwrap(), &extra);
    let b = simulate(d2.to_str().unwrap(), &extra);
    ok(&a);
    ok(&b);
    assert_eq!(a.stdout, b.stdout);
    let doc: serde_json::Value = serde_json::from_slice(&a.stdout).unwrap();
    let trials = doc["trials"].as_array().unwrap();
    assert_eq!(trials.len(), 2);
    for t in trials {
        assert_eq!(t["measurements_used"].as_u64(), Some(35 - 15));
        let y = t["final_regret"].as_f64().unwrap();
        assert!(y >= 0.0, "{y}");
    }
    assert!(d1.join("trial_0001.csv").exists());
    assert!(d1.join("trials.csv").exists());
}

/// `--lcb BETA` proposes with the lower confidence bound: the run's id and
/// config say so, its trials differ from log-EI's on the same seed, and a
/// BETA that is not finite and positive is refused naming the flag.
#[test]
fn simulate_takes_the_lower_confidence_bound() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("ei"), tmp.path().join("lcb"));
    let rule = ["--rule", "offset", "--threshold", "0.25", "--pw", "exact"];
    let ei = simulate(a.to_str().unwrap(), &[&rule[..], &["--json"]].concat());
    let lcb = simulate(
        b.to_str().unwrap(),
        &[&rule[..], &["--json", "--lcb", "2"]].concat(),
    );
    ok(&ei);
    ok(&lcb);
    let (ei, lcb): (serde_json::Value, serde_json::Value) = (
        serde_json::from_slice(&ei.stdout).unwrap(),
        serde_json::from_slice(&lcb.stdout).unwrap(),
    );
    assert!(
        lcb["id"].as_str().unwrap().ends_with("-lcb2"),
        "{}",
        lcb["id"]
    );
    assert!(!ei["id"].as_str().unwrap().contains("lcb"), "{}", ei["id"]);
    assert_ne!(ei["trials"], lcb["trials"]);
    let config = std::fs::read_to_string(b.join("config.json")).unwrap();
    assert!(config.contains("lower_confidence_bound"), "{config}");
    for bad in ["--lcb=0", "--lcb=-1", "--lcb=inf"] {
        let out = simulate(
            tmp.path().join("x").to_str().unwrap(),
            &[&rule[..], &[bad]].concat(),
        );
        fails_with(&out, "--lcb");
    }
}

#[test]
fn simulate_bad_inputs_are_clear_errors() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().to_str().unwrap();
    let run = |f: &str, rule: &str, t: &str, pw: &str| {
        hilbo(&[
            "simulate",
            "--function",
            f,
            "--rule",
            rule,
            "--threshold",
            t,
            "--pw",
            pw,
            "--out",
            dir,
        ])
    };
    fails_with(&run("rosenbrock", "offset", "0", "exact"), "rosenbrock");
    fails_with(&run("branin", "sometimes", "0", "exact"), "sometimes");
    fails_with(&run("branin", "gittins", "1.5", "exact"), "[0, 1)");
    fails_with(&run("branin", "gittins", "-0.1", "exact"), "[0, 1)");
    fails_with(&run("branin", "offset", "lots", "exact"), "lots");
    fails_with(&run("branin", "offset", "0", "sideways"), "sideways");
}

#[test]
fn sweep_shards_merge_to_the_unsharded_result_and_report() {
    let tmp = tempfile::tempdir().unwrap();
    let whole = tmp.path().join("whole");
    let parts = tmp.path().join("parts");
    let w = whole.to_str().unwrap();
    let p = parts.to_str().unwrap();
    ok(&hilbo(&[
        "sweep", "--grid", "smoke", "--out", w, "--jobs", "2", "--quiet",
    ]));
    for k in ["1/2", "2/2"] {
        ok(&hilbo(&[
            "sweep", "--grid", "smoke", "--out", p, "--shard", k, "--quiet",
        ]));
    }
    let rw = hilbo(&["report", w, "--no-png", "--json"]);
    let rp = hilbo(&["report", p, "--no-png", "--json"]);
    ok(&rw);
    ok(&rp);
    let a = std::fs::read_to_string(whole.join("report/summary.csv")).unwrap();
    let b = std::fs::read_to_string(parts.join("report/summary.csv")).unwrap();
    assert_eq!(a, b);
    let a = std::fs::read_to_string(whole.join("report/curves.csv")).unwrap();
    let b = std::fs::read_to_string(parts.join("report/curves.csv")).unwrap();
    assert_eq!(a, b);
    assert!(
        whole
            .join("report/regret_branin-e3-n5-b40-c128-l2.svg")
            .exists()
    );
    assert!(whole.join("report/summary.md").exists());

    // A different grid in the same folder, bad shards, unknown grids.
    fails_with(
        &hilbo(&[
            "sweep", "--grid", "smoke", "--out", w, "--trials", "3", "--quiet",
        ]),
        "different grid",
    );
    for bad in ["0/4", "5/4", "x"] {
        fails_with(
            &hilbo(&["sweep", "--grid", "smoke", "--out", w, "--shard", bad]),
            "shard",
        );
    }
    fails_with(
        &hilbo(&["sweep", "--grid", "appendix-z", "--out", w]),
        "appendix-z",
    );
    fails_with(
        &hilbo(&["report", tmp.path().to_str().unwrap()]),
        "not a sweep folder",
    );
}

#[test]
fn simulate_runs_the_cmaes_protocol_and_refuses_its_settings_without_it() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().join("c");
    let out = simulate(
        d.to_str().unwrap(),
        &[
            "--rule",
            "fixed",
            "--optimiser",
            "cmaes",
            "--population",
            "4",
            "--json",
        ],
    );
    ok(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["id"], "branin-fixed-0-exact-e3-n5-b35-c128-cmaes-p4");
    assert_eq!(v["config"]["cmaes"]["population"], 4);
    for t in v["trials"].as_array().unwrap() {
        // 35 measurements of 5 after 15 of exploration's worth: 4 windows.
        assert_eq!(t["measurements_used"], 20);
        assert_eq!(t["evaluations"], 4);
    }
    let e = tmp.path().join("e");
    fails_with(
        &simulate(
            e.to_str().unwrap(),
            &["--rule", "fixed", "--population", "4"],
        ),
        "--population is a CMA-ES setting",
    );
    fails_with(
        &simulate(
            e.to_str().unwrap(),
            &["--rule", "fixed", "--optimiser", "nelder"],
        ),
        "--optimiser must be gp or cmaes",
    );
    fails_with(
        &simulate(
            e.to_str().unwrap(),
            &[
                "--rule",
                "fixed",
                "--optimiser",
                "cmaes",
                "--initial-step",
                "2",
            ],
        ),
        "cmaes.initial_step",
    );
}
