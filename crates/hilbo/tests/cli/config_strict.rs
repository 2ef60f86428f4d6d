//! Strict inputs on the real binary: unknown fields are errors naming the
//! file and the field, errors blame the right field without Rust debug
//! output, and numeric options have checked ranges.

use std::path::Path;
use std::process::Output;

use crate::common::{hilbo_in, stderr, write};

const NAMES: [&str; 6] = [
    "peak_force",
    "onset_timing",
    "peak_timing",
    "offset_timing",
    "curvature1",
    "curvature2",
];

/// The default exosuit bounds as `[[parameter]]` tables, with `extra`
/// lines inside the first table.
fn tables(bounds: [(f64, f64); 6], extra: &str) -> String {
    let mut t = String::new();
    for (i, (n, (lo, hi))) in NAMES.iter().zip(bounds).enumerate() {
        t += &format!("[[parameter]]\nname = \"{n}\"\nlower = {lo:?}\nupper = {hi:?}\n");
        if i == 0 {
            t += extra;
        }
    }
    t
}

const DEFAULT_BOUNDS: [(f64, f64); 6] = [
    (80.0, 300.0),
    (0.0, 12.0),
    (15.0, 35.0),
    (38.0, 60.0),
    (0.1, 0.9),
    (0.1, 0.9),
];

/// `hilbo run` on `config` written to `exp.toml`, without a session for a
/// bad config (the config is checked before anything starts).
fn run(dir: &Path, config: &str) -> Output {
    write(dir, "exp.toml", config);
    hilbo_in(
        dir,
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--no-dashboard",
            "--journal",
            "j.sqlite",
            "--json",
        ],
    )
}

fn refused(dir: &Path, config: &str) -> String {
    let out = run(dir, config);
    assert!(!out.status.success(), "accepted: {config}");
    let err = stderr(&out);
    assert!(err.contains("exp.toml"), "the file is not named: {err}");
    assert!(
        !err.contains(" { ") && !err.contains("Spec"),
        "debug output: {err}"
    );
    err
}

#[test]
fn unknown_fields_in_parameter_tables_name_the_file_and_the_field() {
    let dir = tempfile::tempdir().unwrap();
    for (extra, field) in [("lowr = 5.0\n", "lowr"), ("units = \"N\"\n", "units")] {
        let err = refused(dir.path(), &tables(DEFAULT_BOUNDS, extra));
        assert!(err.contains(field), "{field}: {err}");
    }
    // The documented `unit` is fine.
    let ok = format!(
        "exploration = 2\nmax_breaths = 6\nmin_breaths = 3\nbreak_min = 0.0\nbudget_min = 1.0\n{}",
        tables(DEFAULT_BOUNDS, "unit = \"N\"\n")
    );
    let out = run(dir.path(), &ok);
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn max_breaths_2_is_not_blamed_on_the_adaptive_window() {
    let dir = tempfile::tempdir().unwrap();
    // min_breaths (default 6) is the field that is out of range.
    let err = refused(dir.path(), "max_breaths = 2\n");
    assert!(!err.contains("adaptive_window"), "{err}");
    assert!(
        err.contains("min_breaths") && err.contains("1..=2"),
        "{err}"
    );
    // With a consistent min_breaths it runs.
    let out = run(
        dir.path(),
        "max_breaths = 2\nmin_breaths = 2\nexploration = 2\nbreak_min = 0.0\nbudget_min = 1.0\n",
    );
    assert!(out.status.success(), "{}", stderr(&out));
    // With adaptive on, the window is checked and named.
    let dir = tempfile::tempdir().unwrap();
    let err = refused(
        dir.path(),
        "max_breaths = 2\nmin_breaths = 2\n[stopping]\nadaptive = true\n",
    );
    assert!(err.contains("stopping.adaptive_window"), "{err}");
}

#[test]
fn errors_blame_the_right_field_without_debug_output() {
    let dir = tempfile::tempdir().unwrap();
    let err = refused(dir.path(), "[stopping]\nthreshold = 1.5\n");
    assert!(err.contains("stopping.threshold = 1.5"), "{err}");
    assert!(
        !err.contains("StoppingSpec") && !err.contains("RuleKind"),
        "{err}"
    );
    // Timing bounds that leave no ordered setting blame the timing fields.
    let mut b = DEFAULT_BOUNDS;
    b[1] = (30.0, 40.0);
    b[2] = (10.0, 30.0);
    let err = refused(dir.path(), &tables(b, ""));
    assert!(
        err.contains("onset_timing")
            && err.contains("peak_timing")
            && err.contains("offset_timing"),
        "{err}"
    );
    assert!(!err.contains("max_peak_force_n"), "{err}");
    // A force cap that leaves nothing names both fields.
    let err = refused(dir.path(), "max_peak_force_n = 60.0\n");
    assert!(
        err.contains("max_peak_force_n") && err.contains("peak_force.lower"),
        "{err}"
    );
    // An exploration point above the cap names the point and the cap.
    let err = refused(
        dir.path(),
        "max_peak_force_n = 150.0\nexploration = [[200.0, 5.0, 25.0, 45.0, 0.5, 0.5]]\n",
    );
    assert!(
        err.contains("exploration[0] = [200, 5, 25, 45, 0.5, 0.5]") && err.contains("150"),
        "{err}"
    );
    // A parse error names the file and the line.
    let err = refused(dir.path(), "seed = \n");
    assert!(err.contains("line 1"), "{err}");
}

const SPACE2: &str = "[[parameter]]\nname = \"a\"\nlower = 0.0\nupper = 1.0\n\n[[parameter]]\nname = \"b\"\nlower = 0.0\nupper = 1.0\n";
const HISTORY2: &str = "a,b,mean,variance\n0.1,0.2,1.0,0.01\n0.5,0.9,0.7,0.01\n0.8,0.3,0.9,0.01\n";

#[test]
fn unknown_fields_in_a_space_file_name_the_file_and_the_field() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "h.csv", HISTORY2);
    for (text, field) in [
        (
            SPACE2.replace("upper = 1.0\n\n", "upper = 1.0\nstep = 5\n\n"),
            "step",
        ),
        (format!("dims = 2\n{SPACE2}"), "dims"),
        (SPACE2.replacen("lower", "lowr", 1), "lowr"),
    ] {
        write(dir.path(), "space.toml", &text);
        let out = hilbo_in(
            dir.path(),
            &[
                "suggest",
                "--space",
                "space.toml",
                "--history",
                "h.csv",
                "--json",
            ],
        );
        assert!(!out.status.success(), "accepted: {text}");
        let err = stderr(&out);
        assert!(
            err.contains("space.toml") && err.contains(field),
            "{field}: {err}"
        );
    }
    write(dir.path(), "space.toml", SPACE2);
    let out = hilbo_in(
        dir.path(),
        &[
            "suggest",
            "--space",
            "space.toml",
            "--history",
            "h.csv",
            "--json",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn mcmc_samples_have_the_configs_upper_bound() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "h.csv", HISTORY2);
    write(dir.path(), "space.toml", SPACE2);
    for n in ["100000000", "257", "0"] {
        let out = hilbo_in(
            dir.path(),
            &[
                "suggest",
                "--space",
                "space.toml",
                "--history",
                "h.csv",
                "--mcmc",
                "--samples",
                n,
            ],
        );
        assert!(!out.status.success(), "--samples {n} accepted");
        let err = stderr(&out);
        assert!(
            err.contains("--samples") && err.contains("1..=256"),
            "{err}"
        );
    }
}

#[test]
fn posterior_with_tiny_lengthscales_is_an_error_not_null() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "h.csv", HISTORY2);
    write(dir.path(), "at.csv", "a,b\n0.3,0.3\n0.5,0.9\n");
    for l in ["1e-300", "1e-101"] {
        write(
            dir.path(),
            "hp.json",
            &format!(
                r#"{{"kernel": "matern52", "lengthscales": [{l}, 0.5], "signal_variance": 1.0, "mean": 0.0, "noise_variance": 0.0}}"#
            ),
        );
        let out = hilbo_in(
            dir.path(),
            &[
                "posterior",
                "--history",
                "h.csv",
                "--at",
                "at.csv",
                "--hyperparameters",
                "hp.json",
                "--json",
            ],
        );
        assert!(
            !out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stdout)
        );
        let err = stderr(&out);
        assert!(
            err.contains("hp.json") && err.contains("lengthscales[0]") && err.contains("1e-100"),
            "{err}"
        );
        assert!(!String::from_utf8_lossy(&out.stdout).contains("null"));
    }
    // Small but usable lengthscales give finite numbers.
    write(
        dir.path(),
        "hp.json",
        r#"{"kernel": "matern52", "lengthscales": [1e-90, 0.5], "signal_variance": 1.0, "mean": 0.0, "noise_variance": 0.0}"#,
    );
    let out = hilbo_in(
        dir.path(),
        &[
            "posterior",
            "--history",
            "h.csv",
            "--at",
            "at.csv",
            "--hyperparameters",
            "hp.json",
            "--json",
        ],
    );
    if out.status.success() {
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        for p in v["points"].as_array().unwrap() {
            assert!(p["mean"].as_f64().is_some_and(f64::is_finite), "{p}");
        }
    } else {
        let err = stderr(&out);
        assert!(
            err.contains("not finite") || err.contains("log marginal"),
            "{err}"
        );
    }
}
