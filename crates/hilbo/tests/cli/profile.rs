//! `hilbo profile` on the real binary.

use std::process::Output;

use crate::common::{hilbo, stderr};

fn samples(out: &Output) -> (Vec<f64>, Vec<f64>) {
    assert!(out.status.success(), "stderr: {}", stderr(out));
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).expect("stdout is JSON");
    let col = |k: &str| -> Vec<f64> {
        doc[k]
            .as_array()
            .unwrap_or_else(|| panic!("no array {k}"))
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect()
    };
    (col("percent_gait"), col("force_n"))
}

#[test]
fn json_profile_has_the_stated_shape() {
    let out = hilbo(&["profile", "--params", "200,5,25,45,0.3,0.7", "--json"]);
    let (t, f) = samples(&out);
    assert_eq!((t.len(), f.len()), (101, 101));
    assert_eq!((t[0], t[100]), (0.0, 100.0));
    // Knots: (5, 0), (15, 60), (25, 200), (35, 140), (45, 0).
    assert_eq!(f[5], 0.0);
    assert!((f[15] - 60.0).abs() < 1e-9);
    assert_eq!(f[25], 200.0);
    assert!((f[35] - 140.0).abs() < 1e-9);
    // Hand-computed PCHIP value at 10 % (see the library test): 22 N.
    assert!((f[10] - 22.0).abs() < 1e-9, "{}", f[10]);
    assert!(f.iter().all(|&v| (0.0..=200.0).contains(&v)));
    assert!(f[..5].iter().chain(&f[46..]).all(|&v| v == 0.0));
    assert!(f[5..=25].windows(2).all(|w| w[1] >= w[0]));
    assert!(f[25..=45].windows(2).all(|w| w[1] <= w[0]));
}

#[test]
fn points_option() {
    let out = hilbo(&[
        "profile",
        "--params",
        "200,5,25,45,0.5,0.5",
        "--points",
        "11",
        "--json",
    ]);
    let (t, f) = samples(&out);
    assert_eq!(
        t,
        vec![
            0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0
        ]
    );
    assert_eq!(f.len(), 11);
    let out = hilbo(&[
        "profile",
        "--params",
        "200,5,25,45,0.5,0.5",
        "--points",
        "1",
    ]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("at least 2 points"),
        "{}",
        stderr(&out)
    );
}

#[test]
fn plain_output_lists_knots_and_samples() {
    let out = hilbo(&["profile", "--params", "200,5,25,45,0.3,0.7"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("(25.000, 200.000)"), "{text}");
    assert!(text.contains("25.00\t200.000"), "{text}");
}

#[test]
fn svg_plot_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("profile.svg");
    let out = hilbo(&[
        "profile",
        "--params",
        "223,2,27,48,0.3,0.6",
        "--plot",
        path.to_str().unwrap(),
        "--json",
    ]);
    let (_, f) = samples(&out);
    assert_eq!(f.iter().cloned().fold(0.0, f64::max), 223.0);
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(svg.starts_with("<svg"), "{}", &svg[..40.min(svg.len())]);
    assert!(svg.contains("<polyline") || svg.contains("<path"));
    assert!(svg.contains("gait cycle (%)") && svg.contains("force (N)"));
    assert!(svg.trim_end().ends_with("</svg>"));
}

#[test]
fn plot_must_be_svg() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("profile.png");
    let out = hilbo(&[
        "profile",
        "--params",
        "200,5,25,45,0.5,0.5",
        "--plot",
        path.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("only SVG"), "{}", stderr(&out));
    assert!(!path.exists());
}

#[test]
fn invalid_params_name_the_constraint() {
    let cases: [(&str, &str); 7] = [
        ("200,30,25,45,0.5,0.5", "onset < peak < offset"),
        ("200,5,25,25,0.5,0.5", "onset < peak < offset"),
        (
            "200,5,25,45,1.5,0.5",
            "curvature1 is 1.5, it must lie in [0, 1]",
        ),
        ("200,5,25,45,0.5,-0.2", "curvature2 is -0.2"),
        (
            "350,5,25,45,0.5,0.5",
            "peak_force is 350 N, it must lie in [0, 300] N",
        ),
        ("-10,5,25,45,0.5,0.5", "peak_force is -10 N"),
        (
            "200,5,25,120,0.5,0.5",
            "offset_timing is 120 % of the gait cycle",
        ),
    ];
    for (params, want) in cases {
        let out = hilbo(&["profile", "--params", params]);
        assert!(!out.status.success(), "{params} accepted");
        assert!(stderr(&out).contains(want), "{params}: {}", stderr(&out));
        assert!(out.stdout.is_empty());
    }
}

#[test]
fn max_force_option_and_input_errors() {
    let out = hilbo(&[
        "profile",
        "--params",
        "250,5,25,45,0.5,0.5",
        "--max-force",
        "240",
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("[0, 240] N"), "{}", stderr(&out));
    let out = hilbo(&[
        "profile",
        "--params",
        "250,5,25,45,0.5,0.5",
        "--max-force",
        "400",
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));

    let out = hilbo(&["profile", "--params", "200,5,25,45,0.5"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("6 parameters"), "{}", stderr(&out));
    let out = hilbo(&["profile", "--params", "200,5,x,45,0.5,0.5"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("value 3 (`x`) is not a number"),
        "{}",
        stderr(&out)
    );
}
