//! `hilbo run` with device limits tighter than the parameter bounds: every
//! evaluation is recorded at the setting the device received.
//!
//! The sessions run on the virtual subject at `--speed max`; the journal's
//! device commands are compared with the evaluations of `hilbo export
//! --json`.

use std::path::Path;

use hilbo_lab::device::{DeviceCommand, SafetyGuard};
use hilbo_lab::journal::Journal;

use crate::common::{fresh_run, hilbo_in, json, stderr};

const NAMES: [&str; 6] = [
    "peak_force",
    "onset_timing",
    "peak_timing",
    "offset_timing",
    "curvature1",
    "curvature2",
];

fn parameters(bounds: [(f64, f64); 6]) -> String {
    NAMES
        .iter()
        .zip(bounds)
        .map(|(n, (lo, hi))| {
            format!("[[parameter]]\nname = \"{n}\"\nlower = {lo:?}\nupper = {hi:?}\n")
        })
        .collect()
}

fn experiment(seed: u64, max_force: f64, exploration: usize, tables: &str) -> String {
    format!(
        "seed = {seed}\nmax_peak_force_n = {max_force:?}\nexploration = {exploration}\nmax_breaths = 10\nmin_breaths = 3\nmax_seconds = 40.0\nbreak_min = 0.0\nbudget_min = 3.0\n[estimator]\ntune = false\n{tables}"
    )
}

/// Run a session; (evaluations of the export, delivered device commands as
/// `(session time, Some(values) | None for zero assistance)`, alarm kinds).
#[allow(clippy::type_complexity)]
fn session(
    dir: &Path,
    config: &str,
) -> (
    Vec<serde_json::Value>,
    Vec<(f64, Option<[f64; 6]>)>,
    Vec<String>,
) {
    std::fs::write(dir.join("exp.toml"), config).unwrap();
    let out = hilbo_in(dir, &fresh_run("exp.toml", "j.sqlite"));
    assert!(out.status.success(), "stderr: {}", stderr(&out));
    let export = json(&hilbo_in(dir, &["export", "j.sqlite", "--json"]));
    let evaluations = export["evaluations"].as_array().unwrap().clone();
    let alarms = export["alarms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| a["kind"].as_str().unwrap().to_string())
        .collect();
    let j = Journal::open_read_only(dir.join("j.sqlite")).unwrap();
    let commands = j
        .device_commands::<serde_json::Value>()
        .unwrap()
        .into_iter()
        .map(|row| {
            assert!(
                row.delivered,
                "a command was not delivered: {:?}",
                row.payload
            );
            assert!(row.payload["error"].is_null(), "{:?}", row.payload);
            let c: DeviceCommand = serde_json::from_value(row.payload["command"].clone()).unwrap();
            let values = match c {
                DeviceCommand::Assist(p) => Some(p.to_array()),
                _ => None,
            };
            (row.session_time_s, values)
        })
        .collect();
    (evaluations, commands, alarms)
}

/// Every evaluation with a setting was preceded, at its start time, by an
/// assistance command with exactly that setting, and the guard accepts it.
/// Returns the number of evaluations checked.
fn assert_recorded_as_received(
    evaluations: &[serde_json::Value],
    commands: &[(f64, Option<[f64; 6]>)],
    alarms: &[String],
    guard: &SafetyGuard,
) -> usize {
    assert!(
        !alarms.iter().any(|k| k == "setting_refused"),
        "alarms: {alarms:?}"
    );
    let mut checked = 0;
    for e in evaluations {
        let setting: Vec<f64> = e["setting"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let start = e["start_s"].as_f64().unwrap();
        if setting.is_empty() {
            continue;
        }
        // The last command sent at or before the start.
        let sent = commands
            .iter()
            .rev()
            .find(|(t, _)| *t <= start)
            .map(|(_, v)| *v)
            .unwrap_or(None);
        assert_eq!(
            sent.map(|v| v.to_vec()),
            Some(setting.clone()),
            "evaluation {} recorded at {setting:?} but the device received {sent:?}",
            e["index"]
        );
        assert!(guard.accepts(&setting), "{setting:?}");
        checked += 1;
    }
    checked
}

#[test]
fn a_force_cap_of_150_n_records_only_settings_the_device_received() {
    let dir = tempfile::tempdir().unwrap();
    let (evaluations, commands, alarms) = session(dir.path(), &experiment(3, 150.0, 8, ""));
    let guard = SafetyGuard::new(hilbo_lab::device::default_space(), 150.0).unwrap();
    let n = assert_recorded_as_received(&evaluations, &commands, &alarms, &guard);
    assert!(n >= 9, "8 exploration points and at least one more: {n}");
    let forces: Vec<f64> = evaluations
        .iter()
        .filter_map(|e| e["setting"][0].as_f64())
        .collect();
    assert!(
        forces.iter().all(|&f| (80.0..=150.0).contains(&f)),
        "{forces:?}"
    );
    // Exploration and optimisation were both told: no measurement was lost
    // to a refusal.
    let told = evaluations.iter().filter(|e| e["told"] == true).count();
    assert!(told >= 9, "{told} told");
}

#[test]
fn a_cap_of_80_n_is_refused_with_the_default_bounds_and_kept_with_lower_ones() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("exp.toml"), experiment(3, 80.0, 4, "")).unwrap();
    let out = hilbo_in(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--no-dashboard",
            "--journal",
            "j.sqlite",
        ],
    );
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(
        err.contains("exp.toml") && err.contains("max_peak_force_n") && err.contains("peak_force"),
        "{err}"
    );
    assert!(!dir.path().join("j.sqlite").exists());

    let bounds = [
        (40.0, 300.0),
        (0.0, 12.0),
        (15.0, 35.0),
        (38.0, 60.0),
        (0.1, 0.9),
        (0.1, 0.9),
    ];
    let (evaluations, commands, alarms) =
        session(dir.path(), &experiment(5, 80.0, 6, &parameters(bounds)));
    let space: hilbo_core::space::Space = toml::from_str(&parameters(bounds)).unwrap();
    let guard = SafetyGuard::new(space, 80.0).unwrap();
    let n = assert_recorded_as_received(&evaluations, &commands, &alarms, &guard);
    assert!(n >= 7, "{n}");
    assert!(
        evaluations
            .iter()
            .filter_map(|e| e["setting"][0].as_f64())
            .all(|f| (40.0..=80.0).contains(&f))
    );
}

#[test]
fn overlapping_timing_bounds_record_only_ordered_settings_the_device_received() {
    let dir = tempfile::tempdir().unwrap();
    let bounds = [
        (80.0, 300.0),
        (0.0, 40.0),
        (10.0, 50.0),
        (20.0, 60.0),
        (0.1, 0.9),
        (0.1, 0.9),
    ];
    let (evaluations, commands, alarms) =
        session(dir.path(), &experiment(2, 300.0, 17, &parameters(bounds)));
    let space: hilbo_core::space::Space = toml::from_str(&parameters(bounds)).unwrap();
    let guard = SafetyGuard::new(space, 300.0).unwrap();
    let n = assert_recorded_as_received(&evaluations, &commands, &alarms, &guard);
    assert!(n >= 18, "17 exploration points and at least one more: {n}");
    for e in &evaluations {
        let s = &e["setting"];
        if let (Some(on), Some(pk), Some(off)) = (s[1].as_f64(), s[2].as_f64(), s[3].as_f64()) {
            assert!(on < pk && pk < off, "{s}");
        }
    }
}
