//! `hilbo suggest` end to end: the real binary on files written here.

use std::path::Path;
use std::process::Output;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{hilbo, json, s, stderr, write};

const SPACE: &str = "\
[[parameter]]
name = \"peak_force\"
lower = 100.0
upper = 300.0
unit = \"N\"

[[parameter]]
name = \"onset\"
lower = 0.0
upper = 40.0
unit = \"%\"
";

/// A bowl with its minimum 1.0 at (220 N, 10 %).
fn bowl(force: f64, onset: f64) -> f64 {
    1.0 + ((force - 220.0) / 100.0).powi(2) + ((onset - 10.0) / 20.0).powi(2)
}

/// `n` noisy evaluations of the bowl, columns in the space's order.
fn history(n: usize, seed: u64) -> Vec<(f64, f64, f64, f64)> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            let f = rng.random_range(100.0..300.0);
            let o = rng.random_range(0.0..40.0);
            let v = rng.random_range(0.001..0.01);
            (f, o, bowl(f, o) + 0.05 * (rng.random::<f64>() - 0.5), v)
        })
        .collect()
}

fn history_csv(rows: &[(f64, f64, f64, f64)]) -> String {
    let mut t = String::from("peak_force,onset,mean,variance\n");
    for (f, o, m, v) in rows {
        t += &format!("{f},{o},{m},{v}\n");
    }
    t
}

fn suggest(dir: &Path, history: &str, extra: &[&str]) -> Output {
    let h = write(dir, "history.csv", history);
    let sp = write(dir, "space.toml", SPACE);
    let mut args = vec!["suggest", "--history", s(&h), "--space", s(&sp)];
    args.extend_from_slice(extra);
    hilbo(&args)
}

#[test]
fn json_has_the_documented_shape_and_a_point_inside_the_space() {
    let dir = tempfile::tempdir().unwrap();
    let v = json(&suggest(
        dir.path(),
        &history_csv(&history(12, 1)),
        &["--json"],
    ));
    let x: Vec<f64> = v["x"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a.as_f64().unwrap())
        .collect();
    assert_eq!(x.len(), 2);
    assert!(
        (100.0..=300.0).contains(&x[0]) && (0.0..=40.0).contains(&x[1]),
        "{x:?}"
    );
    assert!(v["acquisition"].as_f64().unwrap().is_finite());
    assert!(v["mean"].as_f64().unwrap().is_finite());
    assert!(v["variance"].as_f64().unwrap() >= 0.0);
    assert_eq!(v["names"], serde_json::json!(["peak_force", "onset"]));
    assert_eq!(v["observations"], 12);
    // log-EI: EI = exp(acquisition) is an expected improvement, positive.
    assert!(v["acquisition"].as_f64().unwrap().exp() > 0.0);
}

#[test]
fn the_proposal_is_deterministic_and_independent_of_column_order() {
    let dir = tempfile::tempdir().unwrap();
    let rows = history(10, 2);
    let a = json(&suggest(dir.path(), &history_csv(&rows), &["--json"]));
    let b = json(&suggest(dir.path(), &history_csv(&rows), &["--json"]));
    assert_eq!(a, b);
    let mut shuffled = String::from("mean,onset,variance,peak_force\n");
    for (f, o, m, v) in &rows {
        shuffled += &format!("{m},{o},{v},{f}\n");
    }
    let c = json(&suggest(dir.path(), &shuffled, &["--json"]));
    assert_eq!(a, c);
}

#[test]
fn reported_posterior_matches_hilbo_posterior_at_the_proposal() {
    let dir = tempfile::tempdir().unwrap();
    let text = history_csv(&history(10, 3));
    // `hilbo posterior` is the constant-mean GP.
    let v = json(&suggest(
        dir.path(),
        &text,
        &["--json", "--seed", "5", "--mean", "constant"],
    ));
    assert_eq!(v["mean_function"], "constant");
    let x = v["x"].as_array().unwrap();
    let at = write(
        dir.path(),
        "at.csv",
        &format!("peak_force,onset\n{},{}\n", x[0], x[1]),
    );
    let h = write(dir.path(), "history.csv", &text);
    let sp = write(dir.path(), "space.toml", SPACE);
    let p = json(&hilbo(&[
        "posterior",
        "--history",
        s(&h),
        "--at",
        s(&at),
        "--space",
        s(&sp),
        "--seed",
        "5",
        "--json",
    ]));
    for key in ["mean", "variance"] {
        let (a, b) = (
            v[key].as_f64().unwrap(),
            p["points"][0][key].as_f64().unwrap(),
        );
        assert!((a - b).abs() <= 1e-6 * b.abs(), "{key}: {a} vs {b}");
    }
}

#[test]
fn proposals_home_in_on_the_minimum_when_told_back() {
    let dir = tempfile::tempdir().unwrap();
    let mut rows = history(6, 4);
    for _ in 0..10 {
        let v = json(&suggest(dir.path(), &history_csv(&rows), &["--json"]));
        let (f, o) = (v["x"][0].as_f64().unwrap(), v["x"][1].as_f64().unwrap());
        rows.push((f, o, bowl(f, o), 0.001));
    }
    let best = rows
        .iter()
        .map(|r| bowl(r.0, r.1))
        .fold(f64::INFINITY, f64::min);
    assert!(best < 1.02, "best true value {best}");
}

#[test]
fn text_output_names_the_parameters_with_units() {
    let dir = tempfile::tempdir().unwrap();
    let o = suggest(dir.path(), &history_csv(&history(8, 5)), &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("peak_force = ") && out.contains(" N\n"),
        "{out}"
    );
    assert!(out.contains("onset = ") && out.contains(" %\n"), "{out}");
    assert!(out.contains("posterior there: mean"), "{out}");
}

#[test]
fn duplicate_points_and_zero_variances_work() {
    let dir = tempfile::tempdir().unwrap();
    let text = "peak_force,onset,mean,variance\n\
                200,20,2.0,0\n200,20,2.0,0\n200,20,2.0,0\n150,5,3.0,0\n280,35,2.5,0\n";
    let v = json(&suggest(dir.path(), text, &["--json"]));
    assert!(v["acquisition"].as_f64().unwrap().is_finite());
    let x0 = v["x"][0].as_f64().unwrap();
    assert!((100.0..=300.0).contains(&x0));
    // A single evaluation is enough to propose.
    let v = json(&suggest(
        dir.path(),
        "peak_force,onset,mean,variance\n200,20,2.0,0.01\n",
        &["--json"],
    ));
    assert!(v["x"].as_array().unwrap().len() == 2);
}

fn fails(history: &str, space: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let h = write(dir.path(), "history.csv", history);
    let sp = write(dir.path(), "space.toml", space);
    let o = hilbo(&["suggest", "--history", s(&h), "--space", s(&sp), "--json"]);
    assert!(!o.status.success(), "expected a failure, got {o:?}");
    assert!(o.stdout.is_empty());
    stderr(&o)
}

#[test]
fn bad_inputs_are_rejected_naming_file_row_and_column() {
    let head = "peak_force,onset,mean,variance\n";
    let inverted = SPACE.replace("upper = 40.0", "upper = -1.0");
    let cases: Vec<(String, &str, Vec<&str>)> = vec![
        (
            format!("{head}200,20,2.0,0.1\n150,nan,3.0,0.1\n"),
            SPACE,
            vec!["history.csv", "row 2", "line 3", "`onset`", "not finite"],
        ),
        (
            format!("{head}200,20,-inf,0.1\n"),
            SPACE,
            vec!["history.csv", "row 1", "`mean`", "not finite"],
        ),
        (
            format!("{head}200,20,2.0,0.1\n150,5,3.0,-1e-3\n"),
            SPACE,
            vec!["history.csv", "row 2", "`variance`", "negative"],
        ),
        (
            format!("{head}200,20,2.0,0.1\n150,45,3.0,0.1\n"),
            SPACE,
            vec!["history.csv", "row 2", "`onset`", "outside", "[0, 40]"],
        ),
        (
            format!("{head}200,20,2.0,0.1\n99.9,5,3.0,0.1\n"),
            SPACE,
            vec!["history.csv", "row 2", "`peak_force`", "outside"],
        ),
        (
            format!("{head}200,20,2.0\n"),
            SPACE,
            vec!["history.csv", "row 1", "3 columns", "header has 4"],
        ),
        (
            "peak_force,offset,mean,variance\n200,20,2.0,0.1\n".into(),
            SPACE,
            vec![
                "history.csv",
                "`offset`",
                "expected columns: peak_force, onset",
            ],
        ),
        (
            "peak_force,mean,variance\n200,2.0,0.1\n".into(),
            SPACE,
            vec!["history.csv", "no column for parameter `onset`"],
        ),
        (
            "peak_force,onset,mean\n200,20,2.0\n".into(),
            SPACE,
            vec!["history.csv", "no `variance` column"],
        ),
        (
            "peak_force,onset,mean,variance,extra\n200,20,2.0,0.1,1\n".into(),
            SPACE,
            vec!["history.csv", "`extra`"],
        ),
        (head.into(), SPACE, vec!["history.csv", "empty"]),
        (String::new(), SPACE, vec!["history.csv", "empty"]),
        (
            format!("{head}200,20,2.0,0.1\n"),
            &inverted,
            vec![
                "space.toml",
                "`onset`",
                "lower (0) must be less than upper (-1)",
            ],
        ),
        (
            format!("{head}200,20,2.0,0.1\n"),
            "[[parameter]]\nname = \"peak_force\"\nlower = 1\n",
            vec!["space.toml", "not a valid parameter space"],
        ),
        (
            format!("{head}200,20,2.0,0.1\n"),
            "parameter = []\n",
            vec!["space.toml", "at least one parameter"],
        ),
    ];
    for (history, space, expected) in &cases {
        let err = fails(history, space);
        for e in expected {
            assert!(err.contains(e), "missing `{e}` in: {err}");
        }
    }
}

#[test]
fn missing_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let sp = write(dir.path(), "space.toml", SPACE);
    let o = hilbo(&[
        "suggest",
        "--history",
        s(&dir.path().join("nope.csv")),
        "--space",
        s(&sp),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("nope.csv"), "{}", stderr(&o));
}

#[test]
fn mcmc_proposal_is_inside_the_space_and_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    let text = history_csv(&history(10, 3));
    let args = ["--json", "--mcmc", "--samples", "4", "--seed", "2"];
    let a = json(&suggest(dir.path(), &text, &args));
    assert_eq!(a["method"], "fully_bayesian");
    let x: Vec<f64> = a["x"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(
        (100.0..=300.0).contains(&x[0]) && (0.0..=40.0).contains(&x[1]),
        "{x:?}"
    );
    assert!(a["acquisition"].as_f64().unwrap().is_finite());
    let b = json(&suggest(dir.path(), &text, &args));
    assert_eq!(a, b);
    let map = json(&suggest(dir.path(), &text, &["--json"]));
    assert_eq!(map["method"], "map");
    let bad = suggest(dir.path(), &text, &["--mcmc", "--samples", "0"]);
    assert!(!bad.status.success());
    assert!(stderr(&bad).contains("samples"), "{}", stderr(&bad));
}

/// The acquisition is a live session's: the lower confidence bound with
/// `beta = 2` for MAP proposals, log-EI for the fully Bayesian one; each can
/// be chosen, and `--beta` without the bound is refused.
#[test]
fn the_acquisition_is_the_live_sessions_and_can_be_chosen() {
    let dir = tempfile::tempdir().unwrap();
    let text = history_csv(&history(10, 3));
    let default = json(&suggest(dir.path(), &text, &["--json"]));
    assert_eq!(default["acquisition_function"], "lcb");
    assert_eq!(default["beta"], 2.0);
    // The value maximised is beta sd - mean at the proposal.
    let (m, v) = (
        default["mean"].as_f64().unwrap(),
        default["variance"].as_f64().unwrap(),
    );
    let a = default["acquisition"].as_f64().unwrap();
    assert!(
        (a - (2.0 * v.sqrt() - m)).abs() <= 1e-6 * m.abs(),
        "{a} vs {m}, {v}"
    );
    let named = json(&suggest(
        dir.path(),
        &text,
        &["--json", "--acquisition", "lcb", "--beta", "2"],
    ));
    assert_eq!(named, default);
    let wide = json(&suggest(dir.path(), &text, &["--json", "--beta", "6"]));
    assert_eq!(wide["beta"], 6.0);
    assert_ne!(wide["x"], default["x"]);
    let ei = json(&suggest(
        dir.path(),
        &text,
        &["--json", "--acquisition", "log-ei"],
    ));
    assert_eq!(ei["acquisition_function"], "log_ei");
    assert!(ei.get("beta").is_none());
    assert_ne!(ei["x"], default["x"]);
    let mcmc = json(&suggest(
        dir.path(),
        &text,
        &["--json", "--mcmc", "--samples", "4"],
    ));
    assert_eq!(mcmc["acquisition_function"], "log_ei");
    for (extra, needle) in [
        (&["--beta", "0"][..], "--beta 0"),
        (&["--beta", "nan"][..], "--beta NaN"),
        (
            &["--acquisition", "log-ei", "--beta", "2"][..],
            "--acquisition lcb",
        ),
        (&["--mcmc", "--beta", "2"][..], "--acquisition lcb"),
    ] {
        let out = suggest(dir.path(), &text, extra);
        assert!(!out.status.success(), "{extra:?}");
        let err = stderr(&out);
        assert!(err.contains(needle), "{extra:?}: {err}");
    }
    let text_out = String::from_utf8_lossy(&suggest(dir.path(), &text, &[]).stdout).into_owned();
    assert!(
        text_out.contains("lower confidence bound there: mean - 2 sd"),
        "{text_out}"
    );
}

#[test]
fn the_mean_function_is_the_live_sessions_and_can_be_chosen() {
    let dir = tempfile::tempdir().unwrap();
    let text = history_csv(&history(10, 3));
    let default = json(&suggest(dir.path(), &text, &["--json"]));
    let bowl = json(&suggest(dir.path(), &text, &["--json", "--mean", "bowl"]));
    let constant = json(&suggest(
        dir.path(),
        &text,
        &["--json", "--mean", "constant"],
    ));
    assert_eq!(default["mean_function"], "bowl");
    assert_eq!(default, bowl);
    assert_eq!(constant["mean_function"], "constant");
    // The history is a bowl, so the fitted curvature is not 0 and the
    // models propose differently.
    assert_ne!(default["x"], constant["x"]);
    let text_out = suggest(dir.path(), &text, &[]);
    assert!(
        String::from_utf8_lossy(&text_out.stdout).contains("mean function: bowl"),
        "{}",
        String::from_utf8_lossy(&text_out.stdout)
    );
    // The fully Bayesian proposal has a constant mean.
    let mcmc = json(&suggest(
        dir.path(),
        &text,
        &["--json", "--mcmc", "--samples", "4"],
    ));
    assert_eq!(mcmc["mean_function"], "constant");
    let refused = suggest(dir.path(), &text, &["--mcmc", "--mean", "bowl"]);
    assert!(!refused.status.success());
    let err = stderr(&refused);
    assert!(
        err.contains("--mean bowl") && err.contains("--mcmc"),
        "{err}"
    );
    // The history's minimum is off the box's centre: the shifted bowl is
    // its own model, proposes elsewhere, and needs MAP proposals too.
    let shifted = json(&suggest(
        dir.path(),
        &text,
        &["--json", "--mean", "shifted-bowl"],
    ));
    assert_eq!(shifted["mean_function"], "shifted_bowl");
    let spelled = json(&suggest(
        dir.path(),
        &text,
        &["--json", "--mean", "shifted_bowl"],
    ));
    assert_eq!(spelled, shifted);
    assert_ne!(shifted["x"], default["x"]);
    let refused = suggest(dir.path(), &text, &["--mcmc", "--mean", "shifted-bowl"]);
    assert!(!refused.status.success());
    let err = stderr(&refused);
    assert!(
        err.contains("--mean shifted-bowl") && err.contains("--mcmc"),
        "{err}"
    );
    let unknown = suggest(dir.path(), &text, &["--mean", "Bowl"]);
    assert!(!unknown.status.success());
    let err = stderr(&unknown);
    assert!(err.contains("constant") && err.contains("bowl"), "{err}");
}
