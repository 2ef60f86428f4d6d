//! `hilbo run` with `mcmc = true`: fully Bayesian proposals on the virtual
//! subject, delivered in simulated time, reproducible from the seed.

use hilbo_lab::journal::Journal;

use crate::common::{hilbo_in, journal, json, small_experiment, write};

fn proposals(path: &std::path::Path) -> Vec<(String, serde_json::Value)> {
    journal(path)
        .proposals::<serde_json::Value>()
        .expect("proposals")
        .into_iter()
        .map(|p| (p.proposer, p.payload))
        .collect()
}

#[test]
fn an_mcmc_session_uses_fully_bayesian_proposals_and_is_reproducible() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "exp.toml",
        &small_experiment(12, 2.0, "mcmc = true\nmcmc_compute_s = 5.0"),
    );
    let run = |j: &str| {
        json(&hilbo_in(
            dir.path(),
            &[
                "run",
                "--config",
                "exp.toml",
                "--speed",
                "max",
                "--journal",
                j,
                "--json",
            ],
        ))
    };
    let a = run("a.sqlite");
    let b = run("b.sqlite");
    assert_eq!(a, b, "same seed, same session");
    let pa = proposals(&dir.path().join("a.sqlite"));
    assert_eq!(pa, proposals(&dir.path().join("b.sqlite")));
    let mcmc: Vec<_> = pa.iter().filter(|p| p.0 == "mcmc").collect();
    assert!(!mcmc.is_empty(), "{pa:?}");
    // An MCMC proposal is computed at the start of the evaluation before,
    // so its data are one evaluation old.
    assert!(mcmc.iter().all(|p| p.1["data_age"] == 1), "{mcmc:?}");
    let events = Journal::open_read_only(dir.path().join("a.sqlite"))
        .unwrap()
        .events::<serde_json::Value>()
        .unwrap();
    let delivered: Vec<_> = events
        .iter()
        .filter(|e| e.kind == "background_proposal")
        .collect();
    assert!(delivered.len() >= mcmc.len());
    for e in &delivered {
        let source = &e.event["proposal"]["source"];
        assert_eq!(source["kind"], "fully_bayesian", "{source}");
        assert_eq!(source["samples"], 32, "{source}");
    }
    // Without MCMC the same seed uses MAP only.
    write(dir.path(), "map.toml", &small_experiment(12, 2.0, ""));
    json(&hilbo_in(
        dir.path(),
        &[
            "run",
            "--config",
            "map.toml",
            "--speed",
            "max",
            "--journal",
            "c.sqlite",
            "--json",
        ],
    ));
    assert!(
        proposals(&dir.path().join("c.sqlite"))
            .iter()
            .all(|p| p.0 != "mcmc")
    );
}
