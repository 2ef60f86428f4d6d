//! `[optimiser]`: which optimiser proposes the settings of a session.
//!
//! ```toml
//! [optimiser]
//! kind = "cmaes"        # "gp" (default: the Gaussian process of [model]) or "cmaes"
//! population = 9        # lambda, in 2..=64 (default 4 + floor(3 ln d))
//! initial_step = 0.3    # sigma_0 as a fraction of each parameter's range, in [0.01, 1]
//! measurement_s = 120   # the fixed measurement of every condition (s), in [30, 1800]
//! seed = 1              # the CMA-ES draws (default: the session's seed)
//! ```
//!
//! `kind = "cmaes"` is the comparator protocol of Zhang et al. (2017) and
//! Slade et al. (2022), see [`hilbo_core::cmaes`]: every condition is
//! measured for `measurement_s` seconds, estimated by the fixed-tau (42 s)
//! least-squares fit ([`hilbo_core::estimate::FixedTauLeastSquares`]), and
//! a generation of `population` conditions is told at once. It has no
//! exploration phase and no break (the first generation is its
//! exploration), no stopping rule and no GP proposals, so a config that
//! asks for them is refused, naming the field: `[stopping]` other than the
//! default or `rule = "fixed"` (a `threshold`, `rule = "offset"`,
//! `adaptive = true`, `with_model = true`), `mcmc = true` and a `[prior]`.
//! The `[estimator]`, `[model]`, `[recommendation]`, `exploration`, `break_min`, `max_breaths`,
//! `max_seconds` and `min_breaths` settings are not used by the protocol
//! (a GP is still told every measured condition, for the dashboard and the
//! summary's cost estimate); the recommendation is the CMA-ES mean after
//! the last complete generation.

use serde::{Deserialize, Serialize};

use hilbo_core::cmaes::{CmaesConfig, default_population};
use hilbo_core::stopping::RuleKind;

use super::{ConfigError, ExperimentConfig, bad};

/// The optimiser of a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum OptimiserKind {
    /// The Gaussian process with the estimator stopping process (default).
    #[default]
    Gp,
    /// The CMA-ES protocol (fixed windows, least squares, generations).
    Cmaes,
}

/// `[optimiser]` as written (every field optional).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptimiserSpec {
    /// `gp` (default) or `cmaes`.
    pub kind: OptimiserKind,
    /// CMA-ES population size `lambda`, in 2..=64 (default
    /// `4 + floor(3 ln d)`, 9 for the six parameters).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub population: Option<usize>,
    /// CMA-ES initial step size as a fraction of each parameter's range,
    /// in [0.01, 1] (default 0.3).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub initial_step: Option<f64>,
    /// CMA-ES measurement of every condition (s), in [30, 1800] (default
    /// 120).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub measurement_s: Option<f64>,
    /// CMA-ES seed (default: the session's `seed`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

impl OptimiserSpec {
    /// Whether this is the default (the GP with no CMA-ES settings), which
    /// is not written to a journal's config.
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// The default CMA-ES measurement of a condition (s), as in Zhang et al.
/// (2017).
pub const DEFAULT_MEASUREMENT_S: f64 = 120.0;

/// The default CMA-ES initial step size (fraction of each range).
pub const DEFAULT_INITIAL_STEP: f64 = 0.3;

/// The checked CMA-ES protocol of a session.
#[derive(Debug, Clone, PartialEq)]
pub struct CmaesProtocol {
    config: CmaesConfig,
    measurement_s: f64,
}

impl CmaesProtocol {
    /// The CMA-ES settings (over the search space's unit cube).
    pub fn config(&self) -> &CmaesConfig {
        &self.config
    }

    /// The fixed measurement of every condition (s).
    pub fn measurement_s(&self) -> f64 {
        self.measurement_s
    }
}

/// Check `[optimiser]` against the rest of the config: `None` for the GP,
/// the CMA-ES protocol over `dim` parameters otherwise.
///
/// # Errors
/// [`ConfigError::Field`] naming the `optimiser.*` field out of range, or
/// the setting the CMA-ES protocol cannot honour.
pub(super) fn check(
    config: &ExperimentConfig,
    dim: usize,
) -> Result<Option<CmaesProtocol>, ConfigError> {
    let o = &config.optimiser;
    if o.kind == OptimiserKind::Gp {
        let set = [
            ("population", o.population.is_some()),
            ("initial_step", o.initial_step.is_some()),
            ("measurement_s", o.measurement_s.is_some()),
            ("seed", o.seed.is_some()),
        ];
        if let Some((field, _)) = set.iter().find(|(_, s)| *s) {
            return Err(bad(
                format!("optimiser.{field}"),
                "set",
                "only with optimiser.kind = \"cmaes\"",
            ));
        }
        return Ok(None);
    }
    let population = o.population.unwrap_or_else(|| default_population(dim));
    if !(2..=64).contains(&population) {
        return Err(bad("optimiser.population", population, "in 2..=64"));
    }
    let step = o.initial_step.unwrap_or(DEFAULT_INITIAL_STEP);
    if !(step.is_finite() && (0.01..=1.0).contains(&step)) {
        return Err(bad("optimiser.initial_step", step, "in [0.01, 1]"));
    }
    let measurement_s = o.measurement_s.unwrap_or(DEFAULT_MEASUREMENT_S);
    if !(measurement_s.is_finite() && (30.0..=1800.0).contains(&measurement_s)) {
        return Err(bad(
            "optimiser.measurement_s",
            measurement_s,
            "in [30, 1800]",
        ));
    }
    let why = "the default or rule = \"fixed\" with optimiser.kind = \"cmaes\" (every condition is measured for optimiser.measurement_s)";
    let s = &config.stopping;
    if s.rule == RuleKind::Offset {
        return Err(bad("stopping.rule", "\"offset\"", why));
    }
    if let Some(t) = s.threshold {
        return Err(bad("stopping.threshold", t, why));
    }
    if s.adaptive {
        return Err(bad("stopping.adaptive", true, why));
    }
    if s.with_model {
        return Err(bad("stopping.with_model", true, why));
    }
    if config.mcmc {
        return Err(bad(
            "mcmc",
            true,
            "false with optimiser.kind = \"cmaes\" (CMA-ES proposes every setting)",
        ));
    }
    if config.prior.is_some() {
        return Err(bad(
            "prior",
            "a [prior] table",
            "none with optimiser.kind = \"cmaes\" (CMA-ES does not use a GP prior)",
        ));
    }
    Ok(Some(CmaesProtocol {
        config: CmaesConfig {
            dim,
            population,
            initial_step: step,
            initial_mean: None,
            seed: o.seed.unwrap_or(config.seed),
        },
        measurement_s,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_toml(text: &str) -> Result<Option<CmaesProtocol>, String> {
        let c = ExperimentConfig::from_toml(text).map_err(|e| e.to_string())?;
        let checked = c.check().map_err(|e| e.to_string())?;
        Ok(checked.cmaes().cloned())
    }

    #[test]
    fn the_gp_is_the_default_and_cmaes_has_the_protocols_defaults() {
        assert_eq!(check_toml("").unwrap(), None);
        let p = check_toml("seed = 5\n[optimiser]\nkind = \"cmaes\"")
            .unwrap()
            .unwrap();
        assert_eq!(p.config().dim, 6);
        assert_eq!(p.config().population, 9);
        assert_eq!(p.config().initial_step, 0.3);
        assert_eq!(p.config().seed, 5);
        assert_eq!(p.measurement_s(), 120.0);
        let p = check_toml(
            "[optimiser]\nkind = \"cmaes\"\npopulation = 6\ninitial_step = 0.2\nmeasurement_s = 90\nseed = 18446744073709551615",
        )
        .unwrap()
        .unwrap();
        assert_eq!(p.config().population, 6);
        assert_eq!(p.config().initial_step, 0.2);
        assert_eq!(p.measurement_s(), 90.0);
        assert_eq!(p.config().seed, u64::MAX);
        // The checked rule is the fixed window.
        let c = ExperimentConfig::from_toml(
            "[optimiser]\nkind = \"cmaes\"\n[stopping]\nrule = \"fixed\"",
        )
        .unwrap()
        .check()
        .unwrap();
        assert_eq!(c.rule().kind(), RuleKind::Fixed);
        let c = ExperimentConfig::from_toml("[optimiser]\nkind = \"cmaes\"")
            .unwrap()
            .check()
            .unwrap();
        assert_eq!(c.rule().kind(), RuleKind::Fixed);
    }

    #[test]
    fn bad_values_name_the_field_and_the_allowed_values() {
        let e = check_toml("[optimiser]\nkind = \"cma\"").unwrap_err();
        assert!(
            e.contains("kind") && e.contains("`gp`") && e.contains("`cmaes`"),
            "{e}"
        );
        let cases = [
            (
                "population = 1",
                "optimiser.population = 1 is not allowed: must be in 2..=64",
            ),
            ("population = 65", "optimiser.population = 65"),
            (
                "initial_step = 0.005",
                "optimiser.initial_step = 0.005 is not allowed: must be in [0.01, 1]",
            ),
            ("initial_step = 1.5", "optimiser.initial_step = 1.5"),
            (
                "measurement_s = 10",
                "optimiser.measurement_s = 10 is not allowed: must be in [30, 1800]",
            ),
        ];
        for (line, want) in cases {
            let e = check_toml(&format!("[optimiser]\nkind = \"cmaes\"\n{line}")).unwrap_err();
            assert!(e.contains(want), "{line}: {e}");
        }
        let e = check_toml("[optimiser]\npopulation = 8").unwrap_err();
        assert!(
            e.contains("optimiser.population")
                && e.contains("only with optimiser.kind = \"cmaes\""),
            "{e}"
        );
        let e = check_toml("[optimiser]\nkind = \"cmaes\"\nlambda = 8").unwrap_err();
        assert!(e.contains("lambda"), "{e}");
    }

    #[test]
    fn a_stopping_rule_or_gp_proposals_with_cmaes_are_refused_naming_the_field() {
        let cmaes = "[optimiser]\nkind = \"cmaes\"\n";
        let cases = [
            ("[stopping]\nrule = \"offset\"", "stopping.rule"),
            ("[stopping]\nthreshold = 0.2", "stopping.threshold = 0.2"),
            ("[stopping]\nadaptive = true", "stopping.adaptive"),
            ("[stopping]\nwith_model = true", "stopping.with_model"),
        ];
        for (extra, want) in cases {
            let e = check_toml(&format!("{cmaes}{extra}")).unwrap_err();
            assert!(
                e.contains(want) && e.contains("rule = \"fixed\""),
                "{extra}: {e}"
            );
        }
        let e = check_toml(&format!("mcmc = true\n{cmaes}")).unwrap_err();
        assert!(e.starts_with("mcmc = true") && e.contains("cmaes"), "{e}");
    }

    #[test]
    fn the_default_is_not_written_and_cmaes_round_trips() {
        let text = toml::to_string(&ExperimentConfig::default()).unwrap();
        assert!(!text.contains("optimiser"), "{text}");
        let c =
            ExperimentConfig::from_toml("[optimiser]\nkind = \"cmaes\"\npopulation = 6").unwrap();
        let text = toml::to_string(&c).unwrap();
        assert_eq!(ExperimentConfig::from_toml(&text).unwrap(), c);
    }
}
