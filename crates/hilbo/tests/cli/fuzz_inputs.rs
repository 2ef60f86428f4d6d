//! Bounded fuzzing of the experiment config reader, and the committed
//! corpus of tricky config, space and history files replayed on every run.
//!
//! - **Config** (in-process, [`ExperimentConfig::from_file`] then
//!   `check`): random TOML documents built from the config's own fields and
//!   unknown ones with values of every type (and NaN, infinities, huge
//!   numbers), plus random byte edits of the corpus files. No input may
//!   panic or take more than [`SLOW`]; every error names the file, and an
//!   error of the check (a document that parsed) names a config field; an
//!   accepted config has only exploration points the device accepts.
//! - **Corpus** (`tests/corpus/{config,space,history}/`): each config file
//!   in-process as above; each space file with the valid history and each
//!   history file with the valid space through the real `hilbo suggest`
//!   (and `hilbo posterior` for histories): exit 0 with one JSON document,
//!   or exit 1 with an error naming the file, never a panic (exit 101).
//!
//! The space and history readers are also fuzzed in-process by the unit
//! tests of `src/files.rs`.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use hilbo_lab::config::ExperimentConfig;
use proptest::prelude::*;

use crate::common::hilbo_in;

/// The longest one input may take.
const SLOW: Duration = Duration::from_secs(2);

/// Every field of the experiment config (an error of the check names one).
const FIELDS: [&str; 20] = [
    "seed",
    "parameter",
    "max_peak_force_n",
    "exploration",
    "max_breaths",
    "max_seconds",
    "min_breaths",
    "stopping",
    "estimator",
    "budget_min",
    "break_min",
    "silence_s",
    "mcmc",
    "mcmc_compute_s",
    "mcmc_samples",
    "mcmc_burn_in",
    "energy_equation",
    "body_mass_kg",
    "baseline",
    "validation",
];

static CONFIG_INPUTS: AtomicUsize = AtomicUsize::new(0);

fn corpus(kind: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/corpus")
        .join(kind);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    assert!(
        files.len() >= 20,
        "{} holds {} files",
        dir.display(),
        files.len()
    );
    files
}

/// Read, parse and check one config file; assert the properties of the
/// module documentation. Returns whether it was accepted.
fn check_config_file(path: &Path) -> Result<bool, String> {
    CONFIG_INPUTS.fetch_add(1, Ordering::Relaxed);
    let start = Instant::now();
    let name = path.display().to_string();
    let accepted = match ExperimentConfig::from_file(path) {
        Err(e) => {
            let msg = e.to_string();
            if !msg.contains(&name) {
                return Err(format!("parse error without the file name: {msg}"));
            }
            false
        }
        Ok(raw) => match raw.check() {
            Err(e) => {
                let msg = e.in_file(path).to_string();
                if !msg.contains(&name) || !FIELDS.iter().any(|f| msg.contains(f)) {
                    return Err(format!("check error without file or field: {msg}"));
                }
                if msg.contains("Spec {") || msg.contains("Some(") {
                    return Err(format!("debug output in: {msg}"));
                }
                false
            }
            Ok(c) => {
                for x in c.exploration() {
                    if !c.guard().accepts(x) {
                        return Err(format!("accepted config plans a refused setting {x:?}"));
                    }
                }
                true
            }
        },
    };
    if start.elapsed() > SLOW {
        return Err(format!("{name} took {:?}", start.elapsed()));
    }
    Ok(accepted)
}

fn toml_float(v: f64) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf".into() } else { "-inf".into() }
    } else {
        format!("{v:?}")
    }
}

fn value() -> impl Strategy<Value = String> {
    let scalar = prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        (-5i64..300).prop_map(|v| v.to_string()),
        any::<f64>().prop_map(toml_float),
        (-10.0..400.0f64).prop_map(toml_float),
        prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(-0.0), Just(1e308)]
            .prop_map(toml_float),
        any::<bool>().prop_map(|b| b.to_string()),
        "[a-z\"\\\\ ]{0,12}".prop_map(|s| format!("{s:?}")),
        Just("\"best\"".to_string()),
        Just("\"gittins\"".to_string()),
    ];
    prop_oneof![
        4 => scalar.clone(),
        1 => prop::collection::vec(scalar.clone(), 0..8).prop_map(|v| format!("[{}]", v.join(", "))),
        1 => prop::collection::vec(prop::collection::vec((-10.0..400.0f64).prop_map(toml_float), 0..8), 0..4)
            .prop_map(|v| format!("[{}]", v.iter().map(|p| format!("[{}]", p.join(", "))).collect::<Vec<_>>().join(", "))),
    ]
}

fn key(known: &'static [&'static str]) -> impl Strategy<Value = String> {
    prop_oneof![
        4 => prop::sample::select(known).prop_map(str::to_string),
        1 => "[a-z_]{1,14}",
    ]
}

const STOPPING: &[&str] = &["rule", "threshold", "adaptive", "adaptive_window"];
const ESTIMATOR: &[&str] = &["tune", "measurement_cv", "drift_cv_per_min", "tau_s"];
const VALIDATION: &[&str] = &["conditions", "duration_s"];
const PARAMETER: &[&str] = &["name", "lower", "upper", "unit"];
const PARAMETER_NAMES: &[&str] = &[
    "peak_force",
    "onset_timing",
    "peak_timing",
    "offset_timing",
    "curvature1",
    "curvature2",
];
const TOP: &[&str] = &[
    "seed",
    "max_peak_force_n",
    "exploration",
    "max_breaths",
    "max_seconds",
    "min_breaths",
    "budget_min",
    "break_min",
    "silence_s",
    "mcmc",
    "mcmc_compute_s",
    "mcmc_samples",
    "mcmc_burn_in",
    "energy_equation",
    "body_mass_kg",
    "baseline",
];

fn lines(known: &'static [&'static str], n: usize) -> impl Strategy<Value = String> {
    prop::collection::vec((key(known), value()), 0..n).prop_map(|kv| {
        kv.into_iter()
            .map(|(k, v)| format!("{k} = {v}\n"))
            .collect()
    })
}

/// A parameter table: mostly plausible bounds (so that whole configs get
/// past the parser and into the check), sometimes random fields.
fn parameter_table() -> impl Strategy<Value = String> {
    (
        prop::sample::select(PARAMETER_NAMES),
        -20.0..320.0f64,
        0.0..200.0f64,
        lines(PARAMETER, 2),
        any::<bool>(),
    )
        .prop_map(|(n, lo, w, extra, plain)| {
            if plain {
                format!(
                    "[[parameter]]\nname = \"{n}\"\nlower = {}\nupper = {}\n",
                    toml_float(lo),
                    toml_float(lo + w)
                )
            } else {
                format!("[[parameter]]\nname = \"{n}\"\n{extra}")
            }
        })
}

fn document() -> impl Strategy<Value = String> {
    (
        lines(TOP, 6),
        prop::option::of(lines(STOPPING, 4)),
        prop::option::of(lines(ESTIMATOR, 4)),
        prop::option::of(lines(VALIDATION, 3)),
        prop::collection::vec(parameter_table(), 0..7),
    )
        .prop_map(|(top, s, e, v, p)| {
            let mut t = top;
            for (name, body) in [("stopping", s), ("estimator", e), ("validation", v)] {
                if let Some(b) = body {
                    t += &format!("[{name}]\n{b}");
                }
            }
            for table in p {
                t += &table;
            }
            t
        })
}

/// Random byte edits: (position fraction, kind, byte).
fn edits() -> impl Strategy<Value = Vec<(f64, u8, u8)>> {
    prop::collection::vec((0.0..1.0f64, 0u8..3, any::<u8>()), 1..6)
}

fn mutate(mut bytes: Vec<u8>, edits: &[(f64, u8, u8)]) -> Vec<u8> {
    for &(at, kind, b) in edits {
        let i = ((at * bytes.len() as f64) as usize).min(bytes.len());
        match kind {
            0 => bytes.insert(i, b),
            1 if i < bytes.len() => {
                bytes.remove(i);
            }
            _ if i < bytes.len() => bytes[i] = b,
            _ => bytes.push(b),
        }
    }
    bytes
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1500, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn fuzz_experiment_config_documents(doc in document()) {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("fuzz.toml");
        std::fs::write(&p, &doc).unwrap();
        if let Err(e) = check_config_file(&p) {
            return Err(TestCaseError::fail(format!("{e}\n--- input ---\n{doc}")));
        }
    }

    #[test]
    fn fuzz_experiment_config_mutations(which in any::<prop::sample::Index>(), e in edits()) {
        let files = corpus("config");
        let src = which.get(&files);
        let bytes = mutate(std::fs::read(src).unwrap(), &e);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("mutated.toml");
        std::fs::write(&p, &bytes).unwrap();
        if let Err(msg) = check_config_file(&p) {
            return Err(TestCaseError::fail(format!("{msg}\n--- from {} ---\n{}", src.display(), String::from_utf8_lossy(&bytes))));
        }
    }
}

#[test]
fn the_config_corpus_replays() {
    let files = corpus("config");
    let mut accepted = 0;
    for f in &files {
        match check_config_file(f) {
            Ok(true) => accepted += 1,
            Ok(false) => {}
            Err(e) => panic!("{}: {e}", f.display()),
        }
    }
    // The corpus holds both kinds; the named ones must go the named way.
    let verdict = |n: &str| {
        check_config_file(
            &Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/corpus/config")
                .join(n),
        )
        .unwrap()
    };
    assert!(verdict("example_experiment.toml") && verdict("empty.toml") && verdict("cap_150.toml"));
    assert!(verdict("parameter_timing_overlapping.toml") && verdict("max_breaths_2_min_2.toml"));
    for refused in [
        "parameter_lowr.toml",
        "parameter_units.toml",
        "parameter_step.toml",
        "cap_80.toml",
        "parameter_timing_unordered.toml",
        "max_breaths_2.toml",
        "mcmc_samples_huge.toml",
        "binary_junk.toml",
    ] {
        assert!(!verdict(refused), "{refused} accepted");
    }
    eprintln!(
        "config corpus: {} files, {accepted} accepted; config inputs run in this process: {}",
        files.len(),
        CONFIG_INPUTS.load(Ordering::Relaxed)
    );
}

/// Run `hilbo` on a corpus file; assert exit 0 with JSON, or exit 1 naming
/// one of the input files. Returns whether it succeeded.
fn replay(dir: &Path, args: &[&str], inputs: &[&Path]) -> bool {
    let start = Instant::now();
    let out = hilbo_in(dir, args);
    assert!(
        start.elapsed() < Duration::from_secs(30),
        "{args:?} took {:?}",
        start.elapsed()
    );
    let err = String::from_utf8_lossy(&out.stderr);
    match out.status.code() {
        Some(0) => {
            serde_json::from_slice::<serde_json::Value>(&out.stdout)
                .unwrap_or_else(|e| panic!("{args:?}: stdout is not JSON: {e}"));
            true
        }
        Some(1) => {
            assert!(
                inputs
                    .iter()
                    .any(|f| err.contains(&f.display().to_string())),
                "{args:?}: the error does not name an input file: {err}"
            );
            assert!(!err.contains("panicked"), "{err}");
            false
        }
        c => panic!("{args:?}: exit {c:?}: {err}"),
    }
}

const SPACE: &str = "[[parameter]]\nname = \"a\"\nlower = 0.0\nupper = 1.0\n\n[[parameter]]\nname = \"b\"\nlower = 0.0\nupper = 1.0\n";
const HISTORY: &str = "a,b,mean,variance\n0.1,0.2,1.0,0.01\n0.5,0.9,0.7,0.01\n0.8,0.3,0.9,0.01\n";

#[test]
fn the_space_and_history_corpus_replays_through_the_binary() {
    let dir = tempfile::tempdir().unwrap();
    let space = dir.path().join("space.toml");
    let history = dir.path().join("history.csv");
    let at = dir.path().join("at.csv");
    std::fs::write(&space, SPACE).unwrap();
    std::fs::write(&history, HISTORY).unwrap();
    std::fs::write(&at, "a,b\n0.5,0.5\n").unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let mut runs = 0;
    let mut ok = Vec::new();
    for f in corpus("space") {
        let owned = [
            "suggest".to_string(),
            "--space".into(),
            s(&f),
            "--history".into(),
            s(&history),
            "--json".into(),
        ];
        let args: Vec<&str> = owned.iter().map(String::as_str).collect();
        if replay(dir.path(), &args, &[&f, &history]) {
            ok.push(f.file_name().unwrap().to_string_lossy().into_owned());
        }
        runs += 1;
    }
    for f in corpus("history") {
        for args in [
            vec![
                "suggest".to_string(),
                "--space".into(),
                s(&space),
                "--history".into(),
                s(&f),
                "--json".into(),
            ],
            vec![
                "posterior".to_string(),
                "--history".into(),
                s(&f),
                "--at".into(),
                s(&at),
                "--json".into(),
            ],
        ] {
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            if replay(dir.path(), &args, &[&f, &space, &at]) {
                ok.push(format!(
                    "{} ({})",
                    f.file_name().unwrap().to_string_lossy(),
                    args[0]
                ));
            }
            runs += 1;
        }
    }
    for must in [
        "valid.toml",
        "valid_units.toml",
        "valid.csv (suggest)",
        "reordered.csv (suggest)",
    ] {
        assert!(
            ok.iter().any(|o| o == must),
            "{must} refused; accepted: {ok:?}"
        );
    }
    for never in ["step.toml", "dims.toml", "lowr.toml", "units.toml"] {
        assert!(!ok.iter().any(|o| o == never), "{never} accepted");
    }
    eprintln!(
        "space/history corpus: {runs} binary runs, {} succeeded",
        ok.len()
    );
}
