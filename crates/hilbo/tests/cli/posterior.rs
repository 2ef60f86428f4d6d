//! `hilbo posterior` end to end: the real binary on files written here.

use std::path::Path;

use crate::common::{hilbo, json, s, stderr, write};

/// Eight evaluations in raw units (a force in N, a timing in % gait cycle).
const HISTORY: &str = "\
x1,x2,mean,variance
120,5,11.2,0.1
150,30,9.8,0.2
180,12.5,10.5,0.05
210,38,12.9,0.3
240,20,8.7,0.1
270,2,11.9,0.15
290,27.5,10.1,0.25
165,22,9.3,0.08
";

const AT: &str = "x1,x2\n135,10\n200,25\n260,15\n300,40\n";

const SPACE: &str = "\
[[parameter]]
name = \"x1\"
lower = 100.0
upper = 300.0
unit = \"N\"

[[parameter]]
name = \"x2\"
lower = 0.0
upper = 40.0
";

fn hp(kernel: &str, noise: f64) -> String {
    format!(
        r#"{{"kernel": "{kernel}", "lengthscales": [60.0, 12.0], "signal_variance": 4.0, "mean": 10.0, "noise_variance": {noise}}}"#
    )
}

struct Reference {
    kernel: &'static str,
    noise: f64,
    lml: f64,
    means: [f64; 4],
    variances: [f64; 4],
}

/// scikit-learn 1.x, computed once:
/// `GaussianProcessRegressor(kernel=ConstantKernel(4.0, "fixed") * K,
/// alpha=variance + noise_variance, optimizer=None)` fitted on `mean - 10`
/// (K = `RBF([60, 12])` or `Matern([60, 12], nu)`), `predict(AT,
/// return_std=True)` plus 10 for the means and std^2 for the variances, and
/// `log_marginal_likelihood_value_`.
const REFERENCES: [Reference; 4] = [
    Reference {
        kernel: "se",
        noise: 0.0,
        lml: -14.537387261505998,
        means: [
            10.997350708548934,
            9.37041560723151,
            9.38004316944301,
            11.256886860598565,
        ],
        variances: [
            0.32472623446631665,
            0.4083322759603795,
            0.5538628793821156,
            2.389428321817718,
        ],
    },
    Reference {
        kernel: "matern12",
        noise: 0.0,
        lml: -14.946280264720452,
        means: [
            10.656734004709826,
            9.825648918612314,
            9.791922099410499,
            10.445055863541812,
        ],
        variances: [
            2.1503756934178657,
            2.3142415228803284,
            2.4080518571449185,
            3.4509746689871306,
        ],
    },
    Reference {
        kernel: "matern32",
        noise: 0.05,
        lml: -14.816062456477164,
        means: [
            10.858176520844586,
            9.5920518386495,
            9.563472903738791,
            10.658650679403065,
        ],
        variances: [
            1.09309276639163,
            1.349010271729406,
            1.443164302139572,
            3.100573071507224,
        ],
    },
    Reference {
        kernel: "matern52",
        noise: 0.0,
        lml: -14.700633024964747,
        means: [
            10.930684422800276,
            9.491668410222438,
            9.480056641170862,
            10.795666338365757,
        ],
        variances: [
            0.7545156589738302,
            0.975822593360716,
            1.0898919078684253,
            2.9153882597713965,
        ],
    },
];

fn rel_close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1e-300)
}

#[test]
fn fixed_hyperparameters_match_scikit_learn() {
    let dir = tempfile::tempdir().unwrap();
    let h = write(dir.path(), "h.csv", HISTORY);
    let at = write(dir.path(), "at.csv", AT);
    for r in &REFERENCES {
        let hpf = write(dir.path(), "hp.json", &hp(r.kernel, r.noise));
        let v = json(&hilbo(&[
            "posterior",
            "--history",
            s(&h),
            "--at",
            s(&at),
            "--hyperparameters",
            s(&hpf),
            "--json",
        ]));
        let lml = v["log_marginal_likelihood"].as_f64().unwrap();
        assert!(
            rel_close(lml, r.lml, 1e-6),
            "{}: lml {lml} vs {}",
            r.kernel,
            r.lml
        );
        let points = v["points"].as_array().unwrap();
        assert_eq!(points.len(), 4);
        for (i, p) in points.iter().enumerate() {
            let (m, var) = (p["mean"].as_f64().unwrap(), p["variance"].as_f64().unwrap());
            assert!(
                rel_close(m, r.means[i], 1e-6),
                "{} point {i}: mean {m} vs {}",
                r.kernel,
                r.means[i]
            );
            assert!(
                rel_close(var, r.variances[i], 1e-6),
                "{} point {i}: variance {var} vs {}",
                r.kernel,
                r.variances[i]
            );
        }
        assert_eq!(points[1]["x"], serde_json::json!([200.0, 25.0]));
        assert_eq!(v["fitted"], false);
        assert_eq!(v["jitter"].as_f64(), Some(0.0));
    }
}

#[test]
fn a_space_checks_points_but_does_not_rescale_given_hyperparameters() {
    let dir = tempfile::tempdir().unwrap();
    let h = write(dir.path(), "h.csv", HISTORY);
    let at = write(dir.path(), "at.csv", AT);
    let sp = write(dir.path(), "s.toml", SPACE);
    let hpf = write(dir.path(), "hp.json", &hp("se", 0.0));
    let v = json(&hilbo(&[
        "posterior",
        "--history",
        s(&h),
        "--at",
        s(&at),
        "--space",
        s(&sp),
        "--hyperparameters",
        s(&hpf),
        "--json",
    ]));
    let r = &REFERENCES[0];
    assert!(rel_close(
        v["log_marginal_likelihood"].as_f64().unwrap(),
        r.lml,
        1e-6
    ));
    assert!(rel_close(
        v["points"][3]["variance"].as_f64().unwrap(),
        r.variances[3],
        1e-6
    ));
}

#[test]
fn columns_are_matched_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let h = write(dir.path(), "h.csv", HISTORY);
    let at = write(dir.path(), "at.csv", AT);
    let hpf = write(dir.path(), "hp.json", &hp("matern52", 0.0));
    // Same data, columns permuted in both files.
    let mut shuffled = String::from("variance,x2,mean,x1\n");
    for line in HISTORY.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        shuffled += &format!("{},{},{},{}\n", c[3], c[1], c[2], c[0]);
    }
    let h2 = write(dir.path(), "h2.csv", &shuffled);
    let at2 = write(
        dir.path(),
        "at2.csv",
        "x2,x1\n10,135\n25,200\n15,260\n40,300\n",
    );
    let sp = write(dir.path(), "s.toml", SPACE);
    let run = |h: &Path, at: &Path, space: bool| {
        let mut args = vec![
            "posterior",
            "--history",
            s(h),
            "--at",
            s(at),
            "--hyperparameters",
            s(&hpf),
            "--json",
        ];
        if space {
            args.extend(["--space", s(&sp)]);
        }
        json(&hilbo(&args))
    };
    // The at-file follows the history's names, whatever its column order.
    assert_eq!(run(&h, &at, false), run(&h, &at2, false));
    // With a space, the history is reordered into the space's order too.
    assert_eq!(run(&h, &at, true), run(&h2, &at2, true));
    // Without one, the parameters are taken in the history's column order,
    // so the lengthscales [60, 12] then belong to (x2, x1).
    let swapped = run(&h2, &at2, false);
    assert_eq!(swapped["points"][0]["x"], serde_json::json!([10.0, 135.0]));
    assert_ne!(
        swapped["log_marginal_likelihood"],
        run(&h, &at, false)["log_marginal_likelihood"]
    );
}

#[test]
fn map_fit_reports_hyperparameters_that_reproduce_it() {
    let dir = tempfile::tempdir().unwrap();
    let h = write(dir.path(), "h.csv", HISTORY);
    let at = write(dir.path(), "at.csv", AT);
    let sp = write(dir.path(), "s.toml", SPACE);
    let fitted = json(&hilbo(&[
        "posterior",
        "--history",
        s(&h),
        "--at",
        s(&at),
        "--space",
        s(&sp),
        "--json",
    ]));
    assert_eq!(fitted["fitted"], true);
    assert_eq!(fitted["hyperparameters"]["kernel"], "matern52");
    let hpf = write(
        dir.path(),
        "hp.json",
        &serde_json::to_string(&fitted["hyperparameters"]).unwrap(),
    );
    let fixed = json(&hilbo(&[
        "posterior",
        "--history",
        s(&h),
        "--at",
        s(&at),
        "--hyperparameters",
        s(&hpf),
        "--json",
    ]));
    let (a, b) = (
        fitted["log_marginal_likelihood"].as_f64().unwrap(),
        fixed["log_marginal_likelihood"].as_f64().unwrap(),
    );
    assert!(a.is_finite() && rel_close(a, b, 1e-12), "{a} vs {b}");
    for i in 0..4 {
        for key in ["mean", "variance"] {
            let (a, b) = (
                fitted["points"][i][key].as_f64().unwrap(),
                fixed["points"][i][key].as_f64().unwrap(),
            );
            assert!(rel_close(a, b, 1e-12), "point {i} {key}: {a} vs {b}");
        }
    }
    // The MAP fit with the history's own box: a finite answer too.
    let nospace = json(&hilbo(&[
        "posterior",
        "--history",
        s(&h),
        "--at",
        s(&at),
        "--json",
    ]));
    assert!(
        nospace["log_marginal_likelihood"]
            .as_f64()
            .unwrap()
            .is_finite()
    );
}

#[test]
fn duplicate_points_and_zero_variances_work() {
    let dir = tempfile::tempdir().unwrap();
    let h = write(
        dir.path(),
        "h.csv",
        "x1,x2,mean,variance\n150,10,5.0,0\n150,10,5.0,0\n150,10,5.0,0\n250,30,7.0,0\n200,20,6.5,0.1\n",
    );
    let at = write(dir.path(), "at.csv", "x1,x2\n150,10\n250,30\n220,5\n");
    for extra in [None, Some(hp("se", 0.0))] {
        let mut args = vec![
            "posterior".to_string(),
            "--history".into(),
            s(&h).into(),
            "--at".into(),
            s(&at).into(),
            "--json".into(),
        ];
        if let Some(text) = &extra {
            let hpf = write(dir.path(), "hp.json", text);
            args.push("--hyperparameters".into());
            args.push(s(&hpf).into());
        }
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let v = json(&hilbo(&args));
        assert!(v["log_marginal_likelihood"].as_f64().unwrap().is_finite());
        // Noise-free observations are interpolated.
        let p0 = &v["points"][0];
        assert!((p0["mean"].as_f64().unwrap() - 5.0).abs() < 1e-3, "{v}");
        assert!(p0["variance"].as_f64().unwrap() < 1e-3, "{v}");
        assert!((v["points"][1]["mean"].as_f64().unwrap() - 7.0).abs() < 1e-3);
        for p in v["points"].as_array().unwrap() {
            assert!(p["variance"].as_f64().unwrap() >= 0.0);
        }
    }
}

#[test]
fn text_output_lists_every_point() {
    let dir = tempfile::tempdir().unwrap();
    let h = write(dir.path(), "h.csv", HISTORY);
    let at = write(dir.path(), "at.csv", AT);
    let hpf = write(dir.path(), "hp.json", &hp("se", 0.0));
    let o = hilbo(&[
        "posterior",
        "--history",
        s(&h),
        "--at",
        s(&at),
        "--hyperparameters",
        s(&hpf),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("log marginal likelihood -14.53738726"),
        "{out}"
    );
    assert!(out.contains("x1,x2,mean,variance"), "{out}");
    assert!(out.contains("\n300,40,11.25688686"), "{out}");
}

/// Runs `posterior` on the given history and at-file texts (and optional
/// space and hyperparameters) and returns stderr, asserting failure.
fn fails(history: &str, at: &str, space: Option<&str>, hyper: Option<&str>) -> String {
    let dir = tempfile::tempdir().unwrap();
    let h = write(dir.path(), "history.csv", history);
    let a = write(dir.path(), "at.csv", at);
    let mut args = vec![
        "posterior".to_string(),
        "--history".into(),
        s(&h).into(),
        "--at".into(),
        s(&a).into(),
        "--json".into(),
    ];
    if let Some(text) = space {
        let p = write(dir.path(), "space.toml", text);
        args.push("--space".into());
        args.push(s(&p).into());
    }
    if let Some(text) = hyper {
        let p = write(dir.path(), "hp.json", text);
        args.push("--hyperparameters".into());
        args.push(s(&p).into());
    }
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let o = hilbo(&args);
    assert!(!o.status.success(), "expected a failure, got {:?}", o);
    assert!(o.stdout.is_empty(), "nothing on stdout on failure");
    stderr(&o)
}

#[test]
fn bad_histories_are_rejected_with_file_row_and_column() {
    let cases: [(&str, &[&str]); 8] = [
        (
            "x1,x2,mean,variance\n120,5,11.2,0.1\n150,30,NaN,0.2\n",
            &["history.csv", "row 2", "line 3", "`mean`", "not finite"],
        ),
        (
            "x1,x2,mean,variance\n120,inf,11.2,0.1\n",
            &["history.csv", "row 1", "`x2`", "not finite"],
        ),
        (
            "x1,x2,mean,variance\n120,5,11.2,0.1\n150,30,9.8,-0.2\n",
            &["history.csv", "row 2", "`variance`", "negative"],
        ),
        (
            "x1,x2,mean,variance\n120,5,11.2,0.1\n150,30,9.8\n",
            &["history.csv", "row 2", "3 columns", "header has 4"],
        ),
        (
            "x1,x2,mean,variance\n120,5,11.2,0.1\n150,30,9.8,0.2,7\n",
            &["history.csv", "row 2", "5 columns"],
        ),
        ("x1,x2,mean,variance\n", &["history.csv", "empty"]),
        ("", &["history.csv", "empty"]),
        (
            "x1,x2,mean,variance\n120,5,eleven,0.1\n",
            &["history.csv", "row 1", "`mean`", "not a number"],
        ),
    ];
    for (history, expected) in cases {
        let err = fails(history, AT, None, Some(&hp("se", 0.0)));
        for e in expected {
            assert!(err.contains(e), "missing `{e}` in: {err}");
        }
    }
}

#[test]
fn wrong_column_names_are_rejected() {
    let hpj = hp("se", 0.0);
    let err = fails("x1,x2,mean\n120,5,11.2\n", AT, None, Some(&hpj));
    assert!(
        err.contains("history.csv") && err.contains("`variance`"),
        "{err}"
    );
    let err = fails(
        "x1,x3,mean,variance\n120,5,11.2,0.1\n",
        AT,
        Some(SPACE),
        None,
    );
    assert!(
        err.contains("history.csv") && err.contains("`x3`") && err.contains("x1, x2"),
        "{err}"
    );
    let err = fails("x1,mean,variance\n120,11.2,0.1\n", AT, Some(SPACE), None);
    assert!(err.contains("no column for parameter `x2`"), "{err}");
    let err = fails(
        "x1,x1,mean,variance\n120,5,11.2,0.1\n",
        AT,
        None,
        Some(&hpj),
    );
    assert!(err.contains("more than once"), "{err}");
    let err = fails(HISTORY, "x1,x3\n135,10\n", None, Some(&hpj));
    assert!(err.contains("at.csv") && err.contains("`x3`"), "{err}");
    let err = fails(HISTORY, "x1\n135\n", None, Some(&hpj));
    assert!(err.contains("at.csv") && err.contains("`x2`"), "{err}");
    let err = fails(HISTORY, "135,10\n200,25\n", None, Some(&hpj));
    assert!(
        err.contains("at.csv") && err.contains("name the columns"),
        "{err}"
    );
}

#[test]
fn points_outside_the_space_are_rejected() {
    let err = fails(
        "x1,x2,mean,variance\n120,5,11.2,0.1\n350,30,9.8,0.2\n",
        AT,
        Some(SPACE),
        None,
    );
    for e in ["history.csv", "row 2", "`x1`", "outside", "[100, 300]"] {
        assert!(err.contains(e), "missing `{e}` in: {err}");
    }
    let err = fails(HISTORY, "x1,x2\n135,10\n200,-1\n", Some(SPACE), None);
    for e in ["at.csv", "row 2", "`x2`", "outside", "[0, 40]"] {
        assert!(err.contains(e), "missing `{e}` in: {err}");
    }
    let err = fails(HISTORY, "x1,x2\n", Some(SPACE), None);
    assert!(err.contains("at.csv") && err.contains("no points"), "{err}");
}

#[test]
fn bad_spaces_and_hyperparameters_are_rejected() {
    let bad_space = SPACE.replace("upper = 40.0", "upper = 0.0");
    let err = fails(HISTORY, AT, Some(&bad_space), None);
    assert!(
        err.contains("space.toml") && err.contains("lower (0) must be less than upper (0)"),
        "{err}"
    );
    let err = fails(HISTORY, AT, Some("[[parameter]]\nname = \"x1\"\n"), None);
    assert!(err.contains("space.toml"), "{err}");
    let err = fails(
        HISTORY,
        AT,
        None,
        Some(
            r#"{"kernel": "se", "lengthscales": [1.0], "signal_variance": 1.0, "mean": 0.0, "noise_variance": 0.0}"#,
        ),
    );
    assert!(
        err.contains("hp.json") && err.contains("1 lengthscales"),
        "{err}"
    );
    let err = fails(
        HISTORY,
        AT,
        None,
        Some(
            r#"{"kernel": "se", "lengthscales": [1.0, -2.0], "signal_variance": 1.0, "mean": 0.0, "noise_variance": 0.0}"#,
        ),
    );
    assert!(
        err.contains("hp.json") && err.contains("lengthscale 1"),
        "{err}"
    );
    let err = fails(
        HISTORY,
        AT,
        None,
        Some(
            r#"{"kernel": "rq", "lengthscales": [1.0, 2.0], "signal_variance": 1.0, "mean": 0.0, "noise_variance": 0.0}"#,
        ),
    );
    assert!(err.contains("hp.json"), "{err}");
}

#[test]
fn student_t_discounts_a_gross_outlier() {
    // A line y = x / 10 on 1-D inputs with one gross outlier.
    let dir = tempfile::tempdir().unwrap();
    let mut text = String::from("x1,mean,variance\n");
    for i in 0..16 {
        let x = i as f64;
        let y = if i == 7 { x / 10.0 + 8.0 } else { x / 10.0 };
        text.push_str(&format!("{x},{y},0.0001\n"));
    }
    let h = write(dir.path(), "h.csv", &text);
    let at = write(dir.path(), "at.csv", "x1\n7\n");
    let run = |extra: &[&str]| {
        let mut args = vec!["posterior", "--history", s(&h), "--at", s(&at), "--json"];
        args.extend_from_slice(extra);
        let o = hilbo(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        json(&o)
    };
    let gauss = run(&[]);
    let student = run(&["--likelihood", "student-t"]);
    let mean = |v: &serde_json::Value| v["points"][0]["mean"].as_f64().unwrap();
    assert!((mean(&student) - 0.7).abs() < 0.3, "{}", mean(&student));
    assert!((mean(&student) - 0.7).abs() < (mean(&gauss) - 0.7).abs());
    let v = student["outlier_variances"].as_array().unwrap();
    assert_eq!(v.len(), 16);
    assert!(v[7].as_f64().unwrap() > 10.0 * v[3].as_f64().unwrap());
    // Hyperparameters are sampled, not given.
    let hp = write(
        dir.path(),
        "hp.json",
        r#"{"kernel": "matern52", "lengthscales": [3.0], "signal_variance": 1.0, "mean": 0.0, "noise_variance": 0.0}"#,
    );
    let o = hilbo(&[
        "posterior",
        "--history",
        s(&h),
        "--at",
        s(&at),
        "--likelihood",
        "student-t",
        "--hyperparameters",
        s(&hp),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--hyperparameters"), "{}", stderr(&o));
}
