//! `hilbo study` on the real binary: sessions through the engine on the
//! virtual population, paired across configurations.

use crate::common::{hilbo, json, s, small_experiment, stderr, write};

fn study(extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "study",
        "--limit",
        "2",
        "--budgets",
        "1,2",
        "--resamples",
        "200",
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = hilbo(&args);
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    json(&out)
}

/// Two labels of the same experiment meet the same subjects with the same
/// seeds: every session is identical, so every paired difference is 0;
/// a different rule gives other sessions. The split is by parity.
#[test]
fn identical_configs_pair_to_zero_and_subsets_follow_parity() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.toml", &small_experiment(1, 1.0, ""));
    let b = write(
        dir.path(),
        "b.toml",
        &small_experiment(1, 1.0, "[stopping]\nrule = \"gittins\""),
    );
    let a_arg = format!("same={}", s(&a));
    let r = study(&[
        "--subjects",
        "held-out",
        "--config",
        s(&a),
        "--config",
        &a_arg,
        "--config",
        s(&b),
    ]);
    assert_eq!(r["members"], serde_json::json!([1, 3]));
    assert_eq!(r["configs"], serde_json::json!(["a", "same", "b"]));
    let sessions = r["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 3 * 2 * 2);
    for sess in sessions {
        let share = sess["share"].as_f64().unwrap();
        assert!(share <= 1.0 + 1e-9, "{sess}");
        let twin = sessions
            .iter()
            .find(|t| {
                t["config"] == "same"
                    && t["subject"] == sess["subject"]
                    && t["budget_min"] == sess["budget_min"]
            })
            .unwrap();
        if sess["config"] == "a" {
            assert_eq!(sess["recommended"], twin["recommended"]);
            assert_eq!(sess["share"], twin["share"]);
        }
    }
    for cell in r["cells"].as_array().unwrap() {
        if cell["config"] == "same" {
            let d = &cell["versus_first"];
            assert_eq!(d["mean"].as_f64().unwrap(), 0.0, "{cell}");
            assert_eq!(d["positive"].as_u64().unwrap(), 0);
            assert_eq!(d["negative"].as_u64().unwrap(), 0);
        }
    }
    let differs = sessions.iter().any(|sess| {
        sess["config"] == "b"
            && sessions.iter().any(|t| {
                t["config"] == "a"
                    && t["subject"] == sess["subject"]
                    && t["budget_min"] == sess["budget_min"]
                    && t["optimisation_evaluations"] != sess["optimisation_evaluations"]
            })
    });
    assert!(differs, "the Gittins rule should change the sessions");
    let r = study(&["--subjects", "tuning", "--config", s(&a)]);
    assert_eq!(r["members"], serde_json::json!([0, 2]));
}

#[test]
fn bad_arguments_are_refused() {
    let out = hilbo(&["study", "--subjects", "half"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("tuning, held-out or all"),
        "{}",
        stderr(&out)
    );
    let out = hilbo(&["study", "--subjects", "all", "--variant", "nope"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("unknown --variant"),
        "{}",
        stderr(&out)
    );
    let out = hilbo(&["study", "--subjects", "all", "--budgets", "-1"]);
    assert!(!out.status.success());
}

/// Replicates: replicate 0 is the member's own session, the others meet
/// other breath noise, and a member's share is the mean of its replicates.
#[test]
fn replicates_average_within_a_member() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.toml", &small_experiment(1, 1.0, ""));
    let one = study(&["--subjects", "held-out", "--config", s(&a)]);
    let three = study(&[
        "--subjects",
        "held-out",
        "--config",
        s(&a),
        "--replicates",
        "3",
    ]);
    assert_eq!(three["replicates"], 3);
    let sessions = three["sessions"].as_array().unwrap();
    assert_eq!(sessions.len(), 2 * 2 * 3);
    for own in one["sessions"].as_array().unwrap() {
        let same: Vec<&serde_json::Value> = sessions
            .iter()
            .filter(|t| t["subject"] == own["subject"] && t["budget_min"] == own["budget_min"])
            .collect();
        assert_eq!(same.len(), 3);
        let r0 = same.iter().find(|t| t["replicate"] == 0).unwrap();
        assert_eq!(r0["share"], own["share"], "replicate 0 is the member's own");
        let cell = three["cells"]
            .as_array()
            .unwrap()
            .iter()
            .find(|c| c["budget_min"] == own["budget_min"])
            .unwrap();
        // The cell's mean is the mean of the members' replicate means.
        let members: Vec<f64> = [1u64, 3]
            .iter()
            .map(|m| {
                let v: Vec<f64> = sessions
                    .iter()
                    .filter(|t| t["subject"] == *m && t["budget_min"] == own["budget_min"])
                    .map(|t| t["share"].as_f64().unwrap())
                    .collect();
                v.iter().sum::<f64>() / v.len() as f64
            })
            .collect();
        let cell_mean = cell["share"]["mean"].as_f64().unwrap();
        assert!((cell_mean - (members[0] + members[1]) / 2.0).abs() < 1e-12);
    }
    let out = hilbo(&["study", "--subjects", "all", "--replicates", "0"]);
    assert!(!out.status.success());
}

/// Every engine session reports its evaluations against the truth: the
/// recommended setting is one of the told settings, so its share is one of
/// theirs and at most the best measured share, which is the largest of
/// them. `--noise-scale` changes the breath noise and is reported; a scale
/// out of range is refused.
#[test]
fn sessions_report_their_evaluations_against_the_truth() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.toml", &small_experiment(1, 1.0, ""));
    let plain = study(&["--subjects", "tuning", "--config", s(&a)]);
    let quiet = study(&[
        "--subjects",
        "tuning",
        "--config",
        s(&a),
        "--noise-scale",
        "0.5",
    ]);
    assert_eq!(plain["noise_scale"], 1.0);
    assert_eq!(quiet["noise_scale"], 0.5);
    for sess in quiet["sessions"].as_array().unwrap() {
        let evals = sess["evaluations"].as_array().unwrap();
        assert!(!evals.is_empty(), "{sess}");
        let told: Vec<f64> = evals
            .iter()
            .filter(|e| e["told"] == true)
            .map(|e| e["share"].as_f64().unwrap())
            .collect();
        assert!(told.iter().all(|v| *v <= 1.0 + 1e-9), "{sess}");
        let best = told.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(sess["best_measured_share"].as_f64().unwrap(), best);
        let share = sess["share"].as_f64().unwrap();
        assert!(share <= best + 1e-12, "{sess}");
        assert!(
            told.iter().any(|v| (v - share).abs() < 1e-12),
            "the recommendation is a told setting: {sess}"
        );
        for e in evals.iter().filter(|e| e["told"] == true) {
            assert!(e["sd"].as_f64().unwrap() > 0.0, "{e}");
            assert!(e["true_cost"].as_f64().unwrap() > 0.0, "{e}");
        }
        assert!(sess["model_minimum_share"].as_f64().unwrap() <= 1.0 + 1e-9);
    }
    let p = plain["sessions"].as_array().unwrap();
    let q = quiet["sessions"].as_array().unwrap();
    assert!(
        p.iter()
            .zip(q)
            .any(|(a, b)| a["evaluations"] != b["evaluations"]),
        "halving the breath noise changes the sessions"
    );
    let out = hilbo(&["study", "--subjects", "all", "--noise-scale", "0"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--noise-scale"), "{}", stderr(&out));
}

/// A configuration with `[prior]` meets every member with a prior from
/// earlier members of the other half (a final weight is reported), the
/// mismatched and inverted priors are other sessions, and a contrast
/// across budgets pairs the members; a bad contrast or label is refused
/// before any session.
#[test]
fn priors_come_from_the_other_half_and_contrasts_pair_across_budgets() {
    let dir = tempfile::tempdir().unwrap();
    let plain = write(dir.path(), "plain.toml", &small_experiment(1, 1.0, ""));
    let prior = write(
        dir.path(),
        "prior.toml",
        &format!("{}\n[prior]\n", small_experiment(1, 1.0, "")),
    );
    let p = |label: &str| format!("{label}={}", s(&prior));
    let (a, b, c) = (p("prior"), p("mismatched"), p("inverted"));
    let r = study(&[
        "--subjects",
        "held-out",
        "--config",
        s(&plain),
        "--config",
        &a,
        "--config",
        &b,
        "--config",
        &c,
        "--mismatched-prior",
        "mismatched",
        "--inverted-prior",
        "inverted",
        "--prior-subjects",
        "2",
        "--prior-budget",
        "2",
        "--contrast",
        "prior@1-plain@2",
    ]);
    let sessions = r["sessions"].as_array().unwrap();
    let find = |config: &str, subject: u64, budget: f64| {
        sessions
            .iter()
            .find(|t| t["config"] == config && t["subject"] == subject && t["budget_min"] == budget)
            .unwrap()
            .clone()
    };
    for sess in sessions {
        let with_prior = sess["config"] != "plain";
        assert_eq!(!sess["prior_weight"].is_null(), with_prior, "{sess}");
    }
    let recommended = |c: &str| find(c, 1, 2.0)["recommended"].clone();
    assert_ne!(recommended("prior"), recommended("inverted"));
    let contrast = &r["contrasts"][0];
    assert_eq!(contrast["a"], serde_json::json!(["prior", 1.0]));
    assert_eq!(contrast["difference"]["n"], 2);
    let by_hand: f64 = [1u64, 3]
        .iter()
        .map(|m| {
            find("prior", *m, 1.0)["share"].as_f64().unwrap()
                - find("plain", *m, 2.0)["share"].as_f64().unwrap()
        })
        .sum::<f64>()
        / 2.0;
    assert!((contrast["difference"]["mean"].as_f64().unwrap() - by_hand).abs() < 1e-12);

    for bad in [
        vec!["--contrast", "prior@3-plain@2"],
        vec!["--contrast", "prior-plain"],
        vec!["--mismatched-prior", "plain"],
    ] {
        let mut args = vec![
            "study",
            "--subjects",
            "held-out",
            "--limit",
            "1",
            "--budgets",
            "1,2",
            "--config",
            s(&plain),
            "--config",
            &a,
        ];
        args.extend_from_slice(&bad);
        let out = hilbo(&args);
        assert!(!out.status.success(), "{bad:?}");
        let e = stderr(&out);
        assert!(e.contains(bad[0]), "{bad:?}: {e}");
    }
}

/// `--variant cmaes`: the CMA-ES protocol through the engine, with no
/// exploration (every evaluation is an optimisation one, 2-minute windows)
/// and before its first generation the centre of the box recommended.
#[test]
fn the_cmaes_variant_runs_the_protocol_through_the_engine() {
    let r = study(&[
        "--subjects",
        "held-out",
        "--variant",
        "default",
        "--variant",
        "cmaes",
    ]);
    assert_eq!(r["configs"], serde_json::json!(["default", "cmaes"]));
    let sessions = r["sessions"].as_array().unwrap();
    let cmaes: Vec<&serde_json::Value> =
        sessions.iter().filter(|s| s["config"] == "cmaes").collect();
    assert_eq!(cmaes.len(), 2 * 2);
    for sess in &cmaes {
        let evals = sess["evaluations"].as_array().unwrap();
        assert!(!evals.is_empty());
        assert!(evals.iter().all(|e| e["phase"] == "optimisation"), "{sess}");
        assert_eq!(sess["on_bound"], false);
    }
    // 1 or 2 minutes complete no generation of 9: every member's
    // recommendation is the starting mean, the centre of the box, whatever
    // its seed and breaths.
    assert!(
        cmaes
            .iter()
            .all(|s| s["recommended"] == cmaes[0]["recommended"])
    );
    assert_eq!(cmaes[0]["recommended"].as_array().unwrap().len(), 6);
    let default: Vec<&serde_json::Value> = sessions
        .iter()
        .filter(|s| s["config"] == "default")
        .collect();
    assert!(
        default
            .iter()
            .any(|s| s["recommended"] != cmaes[0]["recommended"])
    );
}

/// `--population confirmation` meets other people, drawn alike: the same
/// member indices and split, other sessions; the report names the
/// population.
#[test]
fn the_confirmation_population_is_other_people() {
    let main = study(&["--subjects", "all", "--variant", "default"]);
    let fresh = study(&[
        "--subjects",
        "all",
        "--variant",
        "default",
        "--population",
        "confirmation",
    ]);
    assert_eq!(main["population"], "main");
    assert_eq!(fresh["population"], "confirmation");
    assert_eq!(main["members"], fresh["members"]);
    let settings = |r: &serde_json::Value| -> Vec<serde_json::Value> {
        r["sessions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["recommended"].clone())
            .collect()
    };
    assert_eq!(settings(&main).len(), settings(&fresh).len());
    assert_ne!(settings(&main), settings(&fresh));
    let out = hilbo(&["study", "--subjects", "all", "--population", "other"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("confirmation"), "{}", stderr(&out));
}

/// With `--walking` a budget is walking time: the exploration's share of
/// it is not optimised, so every session optimises less than at the same
/// optimisation budget, and the earlier studies' 2-minute exploration
/// windows leave nothing of a 2-minute walk.
#[test]
fn walking_budgets_include_the_exploration() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.toml", &small_experiment(1, 1.0, ""));
    let args = [
        "--subjects",
        "tuning",
        "--config",
        s(&a),
        "--variant",
        "earlier-studies",
    ];
    let optimised = study(&args);
    let mut with = args.to_vec();
    with.push("--walking");
    let walked = study(&with);
    assert_eq!(optimised["walking"], false);
    assert_eq!(walked["walking"], true);
    let evals = |r: &serde_json::Value, config: &str| -> Vec<u64> {
        r["sessions"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|x| x["config"] == config)
            .map(|x| x["optimisation_evaluations"].as_u64().unwrap())
            .collect()
    };
    let (o, w) = (evals(&optimised, "a"), evals(&walked, "a"));
    assert_eq!(o.len(), w.len());
    assert!(o.iter().zip(&w).all(|(o, w)| w <= o), "{o:?} {w:?}");
    assert!(w.iter().sum::<u64>() < o.iter().sum::<u64>(), "{o:?} {w:?}");
    assert!(evals(&walked, "earlier-studies").iter().all(|&n| n == 0));
    assert!(evals(&optimised, "earlier-studies").iter().any(|&n| n > 0));
}
