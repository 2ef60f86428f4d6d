//! The export writes the engine's evaluation records in its own flat form
//! (`mean` and `variance` instead of an `estimate`), and reads it back to
//! the same records.

use hilbo_lab::config::{ExperimentConfig, ExplorationSpec};
use hilbo_lab::export::SessionExport;
use hilbo_lab::journal::Journal;
use hilbo_lab::runner::{NoHooks, RunOptions, SubjectFactory, run_virtual};

#[test]
fn evaluations_are_written_flat_and_read_back_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("x.sqlite");
    let config = ExperimentConfig {
        exploration: Some(ExplorationSpec::Count(3)),
        max_breaths: 12,
        min_breaths: 3,
        max_seconds: 60.0,
        break_min: 0.5,
        budget_min: 4.0,
        ..ExperimentConfig::default()
    };
    let options = RunOptions {
        journal: Some(path.clone()),
        subject: Some(SubjectFactory::new(hilbo_sim::breaths::default_stream)),
        ..RunOptions::default()
    };
    run_virtual(config, &options, None, &mut NoHooks).unwrap();
    let export = SessionExport::from_journal(&Journal::open_read_only(&path).unwrap()).unwrap();
    assert!(export.evaluations.len() > 3);
    let text = serde_json::to_string(&export).unwrap();
    let value: serde_json::Value = serde_json::from_str(&text).unwrap();
    for (e, record) in value["evaluations"]
        .as_array()
        .unwrap()
        .iter()
        .zip(&export.evaluations)
    {
        let mut keys: Vec<&str> = e.as_object().unwrap().keys().map(|k| k.as_str()).collect();
        keys.sort_unstable();
        assert_eq!(
            keys,
            [
                "breaths",
                "end_s",
                "index",
                "invalid",
                "mean",
                "phase",
                "proposer",
                "reason",
                "remeasure_of",
                "setting",
                "start_s",
                "statistic",
                "told",
                "variance"
            ]
        );
        let estimate = record.estimate.expect("every evaluation used breaths");
        assert_eq!(e["mean"].as_f64(), Some(estimate.mean()));
        assert_eq!(e["variance"].as_f64(), Some(estimate.variance()));
    }
    // In the field order of the export's earlier evaluation type.
    assert!(
        text.contains(r#""evaluations":[{"index":0,"phase":"exploration","setting":["#),
        "{}",
        &text[..text.len().min(400)]
    );
    let back: SessionExport = serde_json::from_str(&text).unwrap();
    assert_eq!(back.evaluations, export.evaluations);
    // Half an estimate is refused.
    let broken = text.replacen(r#","variance":"#, r#","varianc":"#, 1);
    assert!(serde_json::from_str::<SessionExport>(&broken).is_err());
}
