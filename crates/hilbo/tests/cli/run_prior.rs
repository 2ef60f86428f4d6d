//! `hilbo run --prior-from` and `hilbo suggest --prior-from` on the real
//! binary: earlier sessions' journals become a prior that the new journal
//! keeps, a resume needs no earlier file, a bad journal is named.

use crate::common::{fresh_run, hilbo_in as hilbo, json, resumed_run, small_experiment, stderr};

fn run_args<'a>(journal: &'a str, extra: &[&'a str]) -> Vec<&'a str> {
    let mut a = fresh_run("exp.toml", journal).to_vec();
    a.extend_from_slice(extra);
    a
}

#[test]
fn earlier_journals_inform_a_session_that_resumes_without_them() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (seed, name) in [(4, "a.sqlite"), (5, "b.sqlite")] {
        std::fs::write(d.join("exp.toml"), small_experiment(seed, 3.0, "")).unwrap();
        let out = hilbo(d, &run_args(name, &[]));
        assert!(out.status.success(), "{}", stderr(&out));
    }
    std::fs::write(d.join("exp.toml"), small_experiment(6, 3.0, "")).unwrap();
    let plain = json(&hilbo(d, &run_args("plain.sqlite", &[])));
    let out = hilbo(
        d,
        &run_args("new.sqlite", &["--prior-from", "a.sqlite", "b.sqlite"]),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let with = json(&out);
    let j = hilbo_lab::journal::Journal::open_read_only(d.join("new.sqlite")).unwrap();
    let config: hilbo_lab::config::ExperimentConfig = j.config().unwrap();
    drop(j);
    let prior = config.prior.expect("the journal keeps the prior");
    assert_eq!(prior.from, ["a.sqlite", "b.sqlite"]);
    let fitted = prior.fitted.expect("fitted");
    assert_eq!(fitted.sources.len(), 2);
    assert_eq!(fitted.sources[1].label, "b.sqlite");
    // Same person, same seed: the prior changes the session.
    assert_ne!(with["best_setting"], plain["best_setting"]);

    // The weight judged by its ranking: kept in the journal, and the
    // session replays exactly.
    std::fs::write(
        d.join("exp.toml"),
        small_experiment(6, 3.0, "[prior]\nweighting = \"ranking\""),
    )
    .unwrap();
    let out = hilbo(
        d,
        &run_args("ranked.sqlite", &["--prior-from", "a.sqlite", "b.sqlite"]),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let j = hilbo_lab::journal::Journal::open_read_only(d.join("ranked.sqlite")).unwrap();
    let config: hilbo_lab::config::ExperimentConfig = j.config().unwrap();
    drop(j);
    assert_eq!(
        config.prior.unwrap().fitted.unwrap().settings.weighting,
        hilbo_core::transfer::PriorWeighting::Ranking
    );
    let replay = json(&hilbo(d, &["replay", "ranked.sqlite", "--json"]));
    assert_eq!(replay["reproduced"], true, "{}", replay["first_mismatch"]);

    std::fs::remove_file(d.join("a.sqlite")).unwrap();
    std::fs::remove_file(d.join("b.sqlite")).unwrap();
    let again = hilbo(d, &resumed_run("new.sqlite"));
    assert!(again.status.success(), "{}", stderr(&again));
    assert_eq!(json(&again), with);
}

#[test]
fn a_missing_or_foreign_journal_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("exp.toml"), small_experiment(4, 3.0, "")).unwrap();
    let out = hilbo(d, &run_args("new.sqlite", &["--prior-from", "gone.sqlite"]));
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(
        e.contains("gone.sqlite") && e.contains("no such file"),
        "{e}"
    );
    assert!(
        !d.join("new.sqlite").exists(),
        "no journal for a refused prior"
    );

    // A session over another space (a lower force cap).
    std::fs::write(
        d.join("exp.toml"),
        small_experiment(4, 3.0, "max_peak_force_n = 200.0"),
    )
    .unwrap();
    assert!(hilbo(d, &run_args("capped.sqlite", &[])).status.success());
    std::fs::write(d.join("exp.toml"), small_experiment(4, 3.0, "")).unwrap();
    let out = hilbo(
        d,
        &run_args("new.sqlite", &["--prior-from", "capped.sqlite"]),
    );
    let e = stderr(&out);
    assert!(
        !out.status.success() && e.contains("capped.sqlite") && e.contains("parameter space"),
        "{e}"
    );
    // suggest names it too.
    std::fs::write(
        d.join("space.toml"),
        "[[parameter]]\nname = \"peak_force\"\nlower = 80.0\nupper = 300.0\n",
    )
    .unwrap();
    std::fs::write(
        d.join("h.csv"),
        "peak_force,mean,variance\n100,3,0.1\n200,2,0.1\n",
    )
    .unwrap();
    let out = hilbo(
        d,
        &[
            "suggest",
            "--history",
            "h.csv",
            "--space",
            "space.toml",
            "--prior-from",
            "capped.sqlite",
        ],
    );
    let e = stderr(&out);
    assert!(
        !out.status.success() && e.contains("capped.sqlite") && e.contains("parameter space"),
        "{e}"
    );
}
