//! Tests of [`super`].

use super::*;

#[test]
fn the_model_section_reaches_the_optimiser_and_is_checked() {
    let c = ExperimentConfig::from_toml(
        "seed = 7\n[model]\nkernel = \"se\"\nlengthscale_prior = \"dimension_scaled\"\nfresh_candidates = true\n",
    )
    .unwrap();
    let p = optimizer_params(&c).unwrap();
    assert_eq!(p.kernel, hilbo_core::kernel::KernelKind::SquaredExponential);
    assert!(p.fresh_candidates && p.incumbent_start);
    let b = ExperimentConfig::from_toml("[model]\nmean = \"bowl\"\n").unwrap();
    assert_eq!(
        optimizer_params(&b).unwrap().mean,
        hilbo_core::basis::MeanFunction::Bowl
    );
    assert_eq!(p.seed, 7);
    // The default is the thesis's model with the bowl mean function and
    // the lower confidence bound, with the seed as before; a journal of
    // protocol 4 or older proposes with log-EI, one of protocol 3 or older
    // and a session with MCMC proposals have the thesis's constant mean.
    let d = optimizer_params(&ExperimentConfig::default()).unwrap();
    assert_eq!(
        d,
        OptimizerParams {
            seed: 1,
            mean: MeanFunction::Bowl,
            acquisition: hilbo_core::acquisition::AcquisitionKind::LowerConfidenceBound {
                beta: DEFAULT_LCB_BETA
            },
            ..OptimizerParams::default()
        }
    );
    let four = optimizer_params_for(&ExperimentConfig::default(), 4).unwrap();
    assert_eq!(
        four,
        OptimizerParams {
            seed: 1,
            mean: MeanFunction::Bowl,
            ..OptimizerParams::default()
        }
    );
    let old = optimizer_params_for(&ExperimentConfig::default(), 3).unwrap();
    assert_eq!(old.mean, MeanFunction::Constant);
    assert_eq!(old.acquisition, OptimizerParams::default().acquisition);
    assert_eq!(
        optimizer_params(
            &ExperimentConfig::from_toml(
                "mcmc = true
"
            )
            .unwrap()
        )
        .unwrap()
        .acquisition,
        OptimizerParams::default().acquisition
    );
    let mcmc = ExperimentConfig::from_toml("mcmc = true\n").unwrap();
    assert_eq!(
        optimizer_params(&mcmc).unwrap().mean,
        MeanFunction::Constant
    );
    let shifted = ExperimentConfig::from_toml("[model]\nmean = \"shifted_bowl\"\n").unwrap();
    assert_eq!(
        optimizer_params(&shifted).unwrap().mean,
        MeanFunction::ShiftedBowl
    );
    let lcb = ExperimentConfig::from_toml(
        "[model]\nacquisition = { kind = \"lower_confidence_bound\", beta = 3.5 }\n",
    )
    .unwrap();
    assert_eq!(
        optimizer_params(&lcb).unwrap().acquisition,
        hilbo_core::acquisition::AcquisitionKind::LowerConfidenceBound { beta: 3.5 }
    );
    let ei = ExperimentConfig::from_toml(
        "[model]\nacquisition = { kind = \"expected_improvement\", xi = 0.5 }\n",
    )
    .unwrap();
    assert_eq!(
        optimizer_params(&ei).unwrap().acquisition,
        hilbo_core::acquisition::AcquisitionKind::ExpectedImprovement { xi: 0.5 }
    );
    let named = ExperimentConfig::from_toml("[model]\nmean = \"constant\"\n").unwrap();
    assert_eq!(
        optimizer_params(&named).unwrap().mean,
        MeanFunction::Constant
    );
    for (text, field) in [
        (
            "[model]\nsignal_prior_sigma = 0.0\n",
            "model.signal_prior_sigma",
        ),
        (
            "[model]\nacquisition = { kind = \"lower_confidence_bound\", beta = -1.0 }\n",
            "beta = -1",
        ),
        (
            "[model]\nacquisition = { kind = \"lcb\", beta = 1.0 }\n",
            "lcb",
        ),
        (
            "[model]\nacquisition = { kind = \"lower_confidence_bound\", beta = 2.0, xi = 1.0 }\n",
            "unknown field `xi`",
        ),
        (
            "[model]\nacquisition = { kind = \"lower_confidence_bound\" }\n",
            "missing field `beta`",
        ),
        ("[model]\nkernal = \"se\"\n", "kernal"),
        ("[model]\nkernel = \"rbf\"\n", "rbf"),
        ("[model]\nmean = \"round\"\n", "round"),
        ("mcmc = true\n[model]\nmean = \"bowl\"\n", "model.mean"),
        (
            "mcmc = true\n[model]\nmean = \"shifted_bowl\"\n",
            "shifted_bowl",
        ),
    ] {
        let msg = match ExperimentConfig::from_toml(text) {
            Ok(c) => c.check().err().map(|e| e.to_string()).unwrap_or_default(),
            Err(e) => e.to_string(),
        };
        assert!(msg.contains(field), "{text}: {msg}");
    }
}

#[test]
fn default_is_valid_and_thesis_like() {
    let c = ExperimentConfig::default().check().unwrap();
    // Two exploration points per parameter (`default_exploration`).
    assert_eq!(c.exploration().len(), 12);
    assert_eq!(c.space().dim(), 6);
    assert_eq!(c.rule().max_measurements(), 45);
    for x in c.exploration() {
        assert!(c.space().check(x).is_ok());
    }
}

#[test]
fn errors_name_the_field_and_range() {
    let c = ExperimentConfig {
        min_breaths: 50,
        ..ExperimentConfig::default()
    };
    let msg = c.check().unwrap_err().to_string();
    assert!(
        msg.contains("min_breaths") && msg.contains("1..=45"),
        "{msg}"
    );
    let c = ExperimentConfig {
        budget_min: -1.0,
        ..ExperimentConfig::default()
    };
    assert!(c.check().unwrap_err().to_string().contains("budget_min"));
    let c = ExperimentConfig {
        exploration: Some(ExplorationSpec::List(vec![vec![
            500.0, 5.0, 20.0, 50.0, 0.5, 0.5,
        ]])),
        ..ExperimentConfig::default()
    };
    let msg = c.check().unwrap_err().to_string();
    assert!(msg.contains("exploration[0]"), "{msg}");
    let c = ExperimentConfig {
        mcmc_samples: 0,
        ..ExperimentConfig::default()
    };
    let msg = c.check().unwrap_err().to_string();
    assert!(
        msg.contains("mcmc_samples") && msg.contains("1..=256"),
        "{msg}"
    );
    let c = ExperimentConfig {
        mcmc_burn_in: 5000,
        ..ExperimentConfig::default()
    };
    let msg = c.check().unwrap_err().to_string();
    assert!(msg.contains("mcmc_burn_in"), "{msg}");
}

#[test]
fn the_search_space_is_capped_and_the_design_feasible() {
    let c = ExperimentConfig {
        max_peak_force_n: 150.0,
        ..ExperimentConfig::default()
    }
    .check()
    .unwrap();
    assert_eq!(c.space().parameters()[0].upper(), 300.0);
    assert_eq!(c.search_space().parameters()[0].upper(), 150.0);
    assert_eq!(c.exploration().len(), 12);
    for x in c.exploration() {
        assert!(x[0] <= 150.0 && c.guard().accepts(x), "{x:?}");
    }
    // The default space is feasible everywhere: the design is the plain
    // Sobol design of the box, as before the force cap was a bound.
    let d = ExperimentConfig::default().check().unwrap();
    let plain: Vec<Vec<f64>> = sobol(12, 6, 1)
        .iter()
        .map(|u| d.space().from_unit(u).unwrap())
        .collect();
    assert_eq!(d.exploration(), plain.as_slice());
    // Overlapping timing bounds: every design point is ordered.
    let o = ExperimentConfig {
        parameter: Some(overlapping()),
        exploration: Some(ExplorationSpec::Count(17)),
        ..ExperimentConfig::default()
    }
    .check()
    .unwrap();
    assert_eq!(o.exploration().len(), 17);
    for x in o.exploration() {
        assert!(o.guard().accepts(x), "{x:?}");
    }
}

fn overlapping() -> Vec<Parameter> {
    crate::device::profile::PARAMETER_NAMES
        .iter()
        .zip([
            (80.0, 300.0),
            (0.0, 40.0),
            (10.0, 50.0),
            (20.0, 60.0),
            (0.1, 0.9),
            (0.1, 0.9),
        ])
        .map(|(n, (lo, hi))| Parameter::new(*n, lo, hi).unwrap())
        .collect()
}

#[test]
fn empty_feasible_sets_and_unordered_bounds_name_the_right_fields() {
    let c = ExperimentConfig {
        max_peak_force_n: 80.0,
        ..ExperimentConfig::default()
    };
    let msg = c.check().unwrap_err().to_string();
    assert!(
        msg.contains("max_peak_force_n") && msg.contains("peak_force.lower"),
        "{msg}"
    );
    let mut p = overlapping();
    p[1] = Parameter::new("onset_timing", 50.0, 60.0).unwrap();
    p[2] = Parameter::new("peak_timing", 10.0, 40.0).unwrap();
    let msg = ExperimentConfig {
        parameter: Some(p),
        ..ExperimentConfig::default()
    }
    .check()
    .unwrap_err()
    .to_string();
    assert!(
        msg.contains("onset_timing")
            && msg.contains("peak_timing")
            && msg.contains("offset_timing"),
        "{msg}"
    );
    assert!(!msg.contains("max_peak_force_n"), "{msg}");
    // Unordered centres but an ordered setting exists: accepted, and zero
    // assistance is ordered.
    let mut p = overlapping();
    p[1] = Parameter::new("onset_timing", 0.0, 90.0).unwrap();
    p[2] = Parameter::new("peak_timing", 10.0, 40.0).unwrap();
    let c = ExperimentConfig {
        parameter: Some(p),
        ..ExperimentConfig::default()
    }
    .check()
    .unwrap();
    let z = c.guard().zero_assistance().values();
    assert!(z[1] < z[2] && z[2] < z[3], "{z:?}");
}

#[test]
fn no_debug_output_and_the_window_only_with_adaptive() {
    let c = ExperimentConfig {
        max_breaths: 2,
        min_breaths: 2,
        ..ExperimentConfig::default()
    };
    assert!(c.check().is_ok());
    let c = ExperimentConfig {
        max_breaths: 2,
        min_breaths: 2,
        stopping: StoppingSpec {
            adaptive: true,
            ..StoppingSpec::default()
        },
        ..ExperimentConfig::default()
    };
    let msg = c.check().unwrap_err().to_string();
    assert!(msg.contains("stopping.adaptive_window"), "{msg}");
    let c = ExperimentConfig {
        stopping: StoppingSpec {
            rule: RuleKind::Gittins,
            threshold: Some(1.5),
            ..StoppingSpec::default()
        },
        ..ExperimentConfig::default()
    };
    let msg = c.check().unwrap_err().to_string();
    assert!(msg.starts_with("stopping.threshold = 1.5"), "{msg}");
    assert!(!msg.contains("StoppingSpec") && !msg.contains('{'), "{msg}");
    let c = ExperimentConfig {
        exploration: Some(ExplorationSpec::List(vec![vec![
            200.0, 5.0, 25.0, 45.0, 0.5, 0.5,
        ]])),
        max_peak_force_n: 150.0,
        ..ExperimentConfig::default()
    };
    let msg = c.check().unwrap_err().to_string();
    assert!(
        msg.contains("exploration[0] = [200, 5, 25, 45, 0.5, 0.5]") && msg.contains("150"),
        "{msg}"
    );
}

#[test]
fn a_setting_the_guard_refuses_is_an_alarm_and_not_a_measurement() {
    use crate::engine::{Action, AlarmKind, Engine, Event};
    let x = vec![200.0, 5.0, 25.0, 45.0, 0.5, 0.5];
    let c = ExperimentConfig {
        exploration: Some(ExplorationSpec::List(vec![x.clone()])),
        max_breaths: 3,
        min_breaths: 2,
        ..ExperimentConfig::default()
    }
    .check()
    .unwrap();
    // The device's limits tightened after the plan was checked.
    let tighter = SafetyGuard::new(default_space(), 150.0).unwrap();
    let mut engine = Engine::new(c.with_guard(tighter)).unwrap();
    let mut out = engine.handle(&Event::Start {
        time_s: 0.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    });
    for i in 1..=3 {
        out.extend(engine.handle(&Event::Breath {
            time_s: 2.5 * f64::from(i),
            vo2_ml_min: 1000.0,
            vco2_ml_min: 850.0,
        }));
    }
    assert!(
        out.iter()
            .any(|a| matches!(a, Action::Alarm(r) if r.kind == AlarmKind::SettingRefused)),
        "{out:?}"
    );
    assert!(!out.iter().any(|a| matches!(
        a,
        Action::SetDevice {
            command: crate::device::DeviceCommand::Assist(_)
        }
    )));
    let started = out
        .iter()
        .find_map(|a| match a {
            Action::EvaluationStarted { setting, .. } => Some(setting.clone()),
            _ => None,
        })
        .unwrap();
    assert_eq!(started, None, "recorded as zero assistance, not at {x:?}");
    let finished = out
        .iter()
        .find_map(|a| match a {
            Action::EvaluationFinished(r) => Some(r.clone()),
            _ => None,
        })
        .unwrap();
    assert!(
        finished.setting.is_empty() && !finished.told,
        "{finished:?}"
    );
}

#[test]
fn errors_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("exp.toml");
    std::fs::write(
        &p,
        "[[parameter]]\nname = \"peak_force\"\nlowr = 5.0\nupper = 9.0\n",
    )
    .unwrap();
    let msg = ExperimentConfig::from_file(&p).unwrap_err().to_string();
    assert!(msg.contains("exp.toml") && msg.contains("lowr"), "{msg}");
    let msg = ExperimentConfig::from_file(&dir.path().join("none.toml"))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("none.toml"), "{msg}");
}

#[test]
fn exploration_breaths_is_checked_and_defaults_to_the_window() {
    let c = ExperimentConfig::default().check().unwrap();
    assert_eq!(c.exploration_breaths(), c.max_breaths());
    let c = ExperimentConfig::from_toml("max_breaths = 90\nexploration_breaths = 45\n")
        .unwrap()
        .check()
        .unwrap();
    assert_eq!((c.exploration_breaths(), c.max_breaths()), (45, 90));
    for (text, needle) in [
        ("exploration_breaths = 1\n", "in 2..=200"),
        ("exploration_breaths = 201\n", "in 2..=200"),
        (
            "max_breaths = 90\nexploration_breaths = 45\n[stopping]\nadaptive = true\n",
            "full-length exploration traces",
        ),
    ] {
        let e = ExperimentConfig::from_toml(text)
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("exploration_breaths") && e.contains(needle),
            "{e}"
        );
    }
}

#[test]
fn unknown_fields_are_refused() {
    for (text, field) in [
        (
            "[[parameter]]\nname = \"a\"\nlower = 0.0\nupper = 1.0\nunits = \"N\"\n",
            "units",
        ),
        (
            "[[parameter]]\nname = \"a\"\nlowr = 5.0\nlower = 0.0\nupper = 1.0\n",
            "lowr",
        ),
    ] {
        let e = ExperimentConfig::from_toml(text).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
    let e = ExperimentConfig::from_toml("budget_mins = 3").unwrap_err();
    assert!(e.to_string().contains("budget_mins"), "{e}");
    let c = ExperimentConfig::from_toml(
        "seed = 3\nexploration = 4\n[stopping]\nrule = \"offset\"\nthreshold = 0.5\n",
    )
    .unwrap();
    assert_eq!(c.check().unwrap().exploration().len(), 4);
}

#[test]
fn the_default_exploration_is_two_points_per_parameter_and_is_written_out() {
    assert_eq!(default_exploration(6), 12);
    assert_eq!(default_exploration(2), 5);
    assert_eq!(default_exploration(1), 5);
    assert_eq!(default_exploration(10), 20);
    // The count follows the configured parameters.
    let two = ExperimentConfig::from_toml(
        "[[parameter]]\nname = \"peak_timing\"\nlower = 15.0\nupper = 35.0\n\n\
         [[parameter]]\nname = \"offset_timing\"\nlower = 38.0\nupper = 60.0\n",
    )
    .unwrap();
    assert_eq!(two.exploration_spec(), ExplorationSpec::Count(5));
    // A named count or list is kept, and written out as it was.
    let eight = ExperimentConfig::from_toml("exploration = 8\n").unwrap();
    assert_eq!(eight.exploration, Some(ExplorationSpec::Count(8)));
    assert_eq!(eight.clone().check().unwrap().exploration().len(), 8);
    assert_eq!(eight.clone().with_resolved_defaults(), eight);
    // The default is written out for a journal, so that a later release's
    // default does not change how a session is resumed or replayed.
    let resolved = ExperimentConfig::default().with_resolved_defaults();
    assert_eq!(resolved.exploration, Some(ExplorationSpec::Count(12)));
    let json = serde_json::to_value(&resolved).unwrap();
    assert_eq!(json["exploration"], 12);
    // A journal's config of before this default (an explicit 8) reads back
    // as 8.
    let mut old = serde_json::to_value(ExperimentConfig::default()).unwrap();
    assert!(old.get("exploration").is_none());
    old["exploration"] = serde_json::json!(8);
    let back: ExperimentConfig = serde_json::from_value(old).unwrap();
    assert_eq!(back.check().unwrap().exploration().len(), 8);
}

#[test]
fn the_documented_example_is_the_defaults() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/experiment.toml");
    let example = ExperimentConfig::from_file(&path).unwrap();
    let mut defaults = ExperimentConfig::default().with_resolved_defaults();
    // The example names the values that a config without them gets from
    // the engine protocol: the recommendation rule, the mean function and
    // the acquisition.
    defaults.recommendation.rule = Some(RecommendationRule::WellMeasured);
    defaults.model.mean = Some(hilbo_core::basis::MeanFunction::Bowl);
    defaults.model.acquisition = Some(
        hilbo_core::acquisition::AcquisitionKind::LowerConfidenceBound {
            beta: DEFAULT_LCB_BETA,
        },
    );
    assert_eq!(example, defaults);
}

#[test]
fn the_walking_limit_is_checked_and_optional() {
    for bad in [0.0, -1.0, 600.5, f64::NAN, f64::INFINITY] {
        let c = ExperimentConfig {
            walking_limit_min: Some(bad),
            ..ExperimentConfig::default()
        };
        let msg = c.check().unwrap_err().to_string();
        assert!(msg.contains("walking_limit_min"), "{bad}: {msg}");
    }
    let c = ExperimentConfig::from_toml("walking_limit_min = 40\n").unwrap();
    assert_eq!(c.check().unwrap().walking_limit_s(), Some(2400.0));
    // Absent by default and not written out, so earlier journals' configs
    // read back unchanged.
    assert_eq!(
        ExperimentConfig::default()
            .check()
            .unwrap()
            .walking_limit_s(),
        None
    );
    let json = serde_json::to_value(ExperimentConfig::default()).unwrap();
    assert!(json.get("walking_limit_min").is_none());
}

#[test]
fn exploration_margin_keeps_the_design_inside_the_inner_box_and_is_checked() {
    let full = ExperimentConfig::default().check().unwrap();
    // 0, and no margin, are the whole box: the design of before.
    let zero = ExperimentConfig::from_toml("exploration_margin = 0.0\n")
        .unwrap()
        .check()
        .unwrap();
    assert_eq!(zero.exploration(), full.exploration());
    let inner = ExperimentConfig::from_toml("exploration_margin = 0.2\n")
        .unwrap()
        .check()
        .unwrap();
    assert_eq!(inner.exploration().len(), full.exploration().len());
    let space = inner.space();
    for (x, y) in inner.exploration().iter().zip(full.exploration()) {
        let u = space.to_unit(x).unwrap();
        assert!(
            u.iter().all(|v| (0.2 - 1e-9..=0.8 + 1e-9).contains(v)),
            "{u:?}"
        );
        // The same Sobol point, shrunk towards the centre.
        let w = space.to_unit(y).unwrap();
        for (a, b) in u.iter().zip(&w) {
            assert!((a - (0.2 + 0.6 * b)).abs() < 1e-9);
        }
    }
    // Not written when unset; written, and read back, when set.
    let json = serde_json::to_value(ExperimentConfig::default()).unwrap();
    assert!(json.get("exploration_margin").is_none());
    let json = serde_json::to_value(inner.raw()).unwrap();
    assert_eq!(json["exploration_margin"], 0.2);
    let back: ExperimentConfig = serde_json::from_value(json).unwrap();
    assert_eq!(back.check().unwrap().exploration(), inner.exploration());
    for bad in ["-0.1", "0.46", "nan", "1.0"] {
        let e = ExperimentConfig::from_toml(&format!("exploration_margin = {bad}\n"))
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("exploration_margin") && e.contains("in [0, 0.45]"),
            "{bad}: {e}"
        );
    }
    let e = ExperimentConfig::from_toml(
        "exploration_margin = 0.2\nexploration = [[150.0, 5.0, 25.0, 48.0, 0.5, 0.5]]\n",
    )
    .unwrap()
    .check()
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("exploration_margin") && e.contains("list"),
        "{e}"
    );
    assert!(
        ExperimentConfig::from_toml("exploration_margin = 0.45\n")
            .unwrap()
            .check()
            .is_ok()
    );
}

#[test]
fn stopping_with_the_model_needs_a_rule_that_stops() {
    let e = ExperimentConfig::from_toml("[stopping]\nrule = \"fixed\"\nwith_model = true\n")
        .unwrap()
        .check()
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("stopping.with_model") && e.contains("fixed"),
        "{e}"
    );
    for rule in ["gittins", "offset"] {
        let c = ExperimentConfig::from_toml(&format!(
            "[stopping]\nrule = \"{rule}\"\nwith_model = true\n"
        ))
        .unwrap()
        .check()
        .unwrap();
        assert!(c.stop_with_model());
    }
}

/// The fixed window is the default rule and has no threshold: a new
/// session refuses one with it (a config written for the Gittins default
/// of before would otherwise run without its rule), names the field and
/// the way out, and accepts it with a rule that has one; `check` alone,
/// which resumes and replays journals, still accepts both.
#[test]
fn a_new_session_refuses_a_threshold_or_adaptive_thresholds_without_a_rule() {
    let c = ExperimentConfig::from_toml("[stopping]\nthreshold = 0.2\n").unwrap();
    assert_eq!(c.stopping.rule, RuleKind::Fixed);
    let msg = c.check_new_session().unwrap_err().to_string();
    assert!(msg.starts_with("stopping.threshold = 0.2"), "{msg}");
    assert!(msg.contains("rule = \"gittins\""), "{msg}");
    assert!(c.clone().check().is_ok());
    for rule in ["gittins", "offset"] {
        let c = ExperimentConfig::from_toml(&format!(
            "[stopping]\nrule = \"{rule}\"\nthreshold = 0.2\n"
        ))
        .unwrap();
        assert!(c.check_new_session().is_ok(), "{rule}");
        assert!(c.check().is_ok(), "{rule}");
    }
    assert!(ExperimentConfig::default().check_new_session().is_ok());
    let adaptive = ExperimentConfig::from_toml("[stopping]\nadaptive = true\n").unwrap();
    let msg = adaptive.check_new_session().unwrap_err().to_string();
    assert!(msg.starts_with("stopping.adaptive = true"), "{msg}");
    assert!(adaptive.check().is_ok());
    let gittins =
        ExperimentConfig::from_toml("[stopping]\nrule = \"gittins\"\nadaptive = true\n").unwrap();
    assert!(gittins.check_new_session().is_ok());
}
