use std::path::PathBuf;

use super::*;
use crate::config::{ExperimentConfig, ExplorationSpec};
use crate::engine::{Action, Engine, Event};
use crate::runner::{NoHooks, RunOptions, run_virtual};

/// A short session: 4 exploration points, 4 minutes of optimisation.
fn short(seed: u64) -> ExperimentConfig {
    ExperimentConfig {
        seed,
        exploration: Some(ExplorationSpec::Count(4)),
        budget_min: 4.0,
        break_min: 0.0,
        ..ExperimentConfig::default()
    }
}

/// Run `config` on its virtual subject into a new journal in `dir`.
fn session(dir: &Path, name: &str, config: ExperimentConfig) -> (PathBuf, crate::engine::Summary) {
    let path = dir.join(name);
    let options = RunOptions {
        journal: Some(path.clone()),
        ..crate::testing::options()
    };
    let summary = run_virtual(config, &options, None, &mut NoHooks).unwrap();
    (path, summary)
}

/// The told evaluations and proposals of a session, recorded by hooks.
#[derive(Default)]
struct Told(Vec<Vec<f64>>, Option<f64>);

impl crate::runner::SessionHooks for Told {
    fn observe(&mut self, engine: &Engine, _: &Event, actions: &[Action], _: bool) {
        for a in actions {
            if let Action::EvaluationFinished(r) = a {
                if r.told {
                    self.0.push(r.setting.clone());
                }
            }
        }
        self.1 = engine.optimizer().prior_weight();
    }
}

/// Earlier journals become a prior in the config; the session journals
/// the fitted prior, uses it (a weight, other proposals than without), and
/// a resume reproduces every decision after the earlier journals are gone.
#[test]
fn journals_become_a_prior_that_a_resume_reproduces() {
    let dir = tempfile::tempdir().unwrap();
    let earlier: Vec<String> = (0..3)
        .map(|k| {
            let (p, _) = session(dir.path(), &format!("p{k}.sqlite"), short(10 + k));
            p.file_name().unwrap().to_string_lossy().into_owned()
        })
        .collect();
    let mut config = short(20);
    let mut spec = PriorSpec {
        from: earlier.clone(),
        ..PriorSpec::default()
    };
    spec.load(&config, dir.path()).unwrap();
    let fitted = spec.fitted.clone().unwrap();
    assert_eq!(fitted.sources.len(), 3);
    assert!(fitted.sources.iter().all(|s| s.evaluations >= 4));
    assert_eq!(fitted.sources[0].label, "p0.sqlite");
    config.prior = Some(spec);

    let path = dir.path().join("new.sqlite");
    let options = RunOptions {
        journal: Some(path.clone()),
        ..crate::testing::options()
    };
    let mut with = Told::default();
    let a = run_virtual(config.clone(), &options, None, &mut with).unwrap();
    assert!(with.1.is_some(), "the optimiser has a prior weight");
    let mut without = Told::default();
    run_virtual(short(20), &crate::testing::options(), None, &mut without).unwrap();
    assert_eq!(with.0[..4], without.0[..4], "same exploration");
    assert_ne!(with.0, without.0, "the prior changes the proposals");

    // The journal keeps the fitted prior.
    let j = Journal::open_read_only(&path).unwrap();
    let journaled: ExperimentConfig = j.config().unwrap();
    assert_eq!(journaled.prior.unwrap().fitted.unwrap(), fitted);
    drop(j);

    for f in &earlier {
        std::fs::remove_file(dir.path().join(f)).unwrap();
    }
    let resume = RunOptions {
        journal: Some(path.clone()),
        resume: true,
        ..crate::testing::options()
    };
    let mut again = Told::default();
    let b = run_virtual(short(99), &resume, None, &mut again).unwrap();
    assert_eq!(a, b);
    assert_eq!(with.0, again.0);
}

#[test]
fn bad_journals_and_fields_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let config = short(1);
    let load = |from: &[&str], config: &ExperimentConfig| {
        let mut spec = PriorSpec {
            from: from.iter().map(|s| s.to_string()).collect(),
            ..PriorSpec::default()
        };
        spec.load(config, dir.path()).map(|_| spec)
    };
    let e = load(&["missing.sqlite"], &config).unwrap_err().to_string();
    assert!(
        e.contains("missing.sqlite") && e.contains("no such file"),
        "{e}"
    );
    std::fs::write(dir.path().join("text.sqlite"), "not a journal").unwrap();
    let e = load(&["text.sqlite"], &config).unwrap_err().to_string();
    assert!(e.contains("text.sqlite"), "{e}");
    let e = load(&[], &config).unwrap_err().to_string();
    assert!(e.contains("prior.from"), "{e}");

    // A journal over another parameter space.
    let mut other = short(2);
    other.max_peak_force_n = 200.0;
    session(dir.path(), "other.sqlite", other);
    let e = load(&["other.sqlite"], &config).unwrap_err().to_string();
    assert!(
        e.contains("other.sqlite") && e.contains("parameter space"),
        "{e}"
    );

    // A [prior] that was not loaded, a bad weight prior, MCMC.
    let mut c = short(1);
    c.prior = Some(PriorSpec {
        from: vec!["x.sqlite".into()],
        ..PriorSpec::default()
    });
    let e = c.clone().check().unwrap_err().to_string();
    assert!(e.contains("prior.fitted"), "{e}");
    session(dir.path(), "good.sqlite", short(3));
    let mut spec = load(&["good.sqlite"], &config).unwrap();
    spec.weight_sd = 0.0;
    let mut c = short(1);
    c.prior = Some(spec.clone());
    let e = c.check().unwrap_err().to_string();
    assert!(
        e.contains("prior.weight_sd") && e.contains("(0, 10]"),
        "{e}"
    );
    spec.weight_sd = 0.5;
    // A prior fitted for one choice of lengthscales is refused for the other.
    let mut other_ls = spec.clone();
    other_ls.lengthscales = PriorLengthscales::Population;
    let mut c = short(1);
    c.prior = Some(other_ls);
    let e = c.check().unwrap_err().to_string();
    assert!(e.contains("prior.lengthscales"), "{e}");
    // And one fitted for the posterior weight is refused for the ranking.
    let mut ranked = spec.clone();
    ranked.weighting = hilbo_core::transfer::PriorWeighting::Ranking;
    let mut c = short(1);
    c.prior = Some(ranked);
    let e = c.check().unwrap_err().to_string();
    assert!(e.contains("prior.weighting"), "{e}");
    let e = ExperimentConfig::from_toml("[prior]\nweighting = \"rank\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("rank") && e.contains("ranking"), "{e}");
    let toml = ExperimentConfig::from_toml("[prior]\nweighting = \"ranking\"\n").unwrap();
    assert_eq!(
        toml.prior.unwrap().settings(0).unwrap().weighting,
        hilbo_core::transfer::PriorWeighting::Ranking
    );
    let mut c = short(1);
    c.prior = Some(spec);
    c.clone().check().unwrap();
    c.mcmc = true;
    let e = c.check().unwrap_err().to_string();
    assert!(e.contains("mcmc"), "{e}");
}

/// A prior from two earlier people whose costs are one bowl around
/// `u = 0.7` in every unit-cube coordinate of the search space.
fn bowl_prior(dim: usize) -> PopulationPrior {
    let subjects: Vec<PriorSubject> = (0..2u64)
        .map(|k| {
            let x = hilbo_core::design::sobol(40, dim, 100 + k);
            let mean = x
                .iter()
                .map(|u| 300.0 + 400.0 * u.iter().map(|v| (v - 0.7).powi(2)).sum::<f64>())
                .collect();
            PriorSubject {
                label: format!("p{k}"),
                variance: vec![4.0; x.len()],
                x,
                mean,
            }
        })
        .collect();
    PopulationPrior::fit(&subjects, dim, PriorSettings::default()).unwrap()
}

/// `guided = K` replaces the last K Sobol points by the prior's best
/// settings, apart from each other and accepted by the guard; K must leave
/// a Sobol point and needs `exploration = n`.
#[test]
fn guided_exploration_points_come_from_the_prior() {
    let plain = short(5).check().unwrap();
    let space = plain.search_space().clone();
    let fitted = bowl_prior(space.dim());
    let with = |guided: usize, exploration: ExplorationSpec| {
        let mut c = short(5);
        c.exploration = Some(exploration);
        c.prior = Some(PriorSpec {
            guided,
            fitted: Some(fitted.clone()),
            ..PriorSpec::default()
        });
        c.check()
    };
    let guided = with(2, ExplorationSpec::Count(4)).unwrap();
    let (a, b) = (plain.exploration(), guided.exploration());
    assert_eq!(a.len(), 4);
    assert_eq!(b.len(), 4);
    assert_eq!(a[..2], b[..2], "the first points stay the Sobol design");
    let unit: Vec<Vec<f64>> = b[2..].iter().map(|x| space.to_unit(x).unwrap()).collect();
    let dist = |u: &[f64]| u.iter().map(|v| (v - 0.7).powi(2)).sum::<f64>().sqrt();
    for (x, u) in b[2..].iter().zip(&unit) {
        assert!(guided.guard().accepts(x), "{x:?}");
        // Nearer the bowl's bottom than any of the design's own points.
        assert!(
            a.iter().all(|y| dist(u) < dist(&space.to_unit(y).unwrap())),
            "{u:?}"
        );
    }
    let apart = unit[0]
        .iter()
        .zip(&unit[1])
        .map(|(p, q)| (p - q).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(apart >= crate::prior::GUIDED_SEPARATION, "{apart}");
    // The same config plans the same exploration (a resume, a replay).
    assert_eq!(with(2, ExplorationSpec::Count(4)).unwrap().exploration(), b);

    let e = with(4, ExplorationSpec::Count(4)).unwrap_err().to_string();
    assert!(e.contains("prior.guided") && e.contains("0..4"), "{e}");
    let list = ExplorationSpec::List(a.to_vec());
    let e = with(1, list.clone()).unwrap_err().to_string();
    assert!(e.contains("prior.guided") && e.contains("explicit"), "{e}");
    with(0, list).unwrap();
}
