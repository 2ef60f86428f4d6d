//! Priors from earlier subjects: `[prior]` of the experiment config, and
//! reading earlier sessions' journals into a [`PopulationPrior`]
//! ([`hilbo_core::transfer`] has the model).
//!
//! ```toml
//! [prior]
//! from = ["p01.sqlite", "p02.sqlite", "p03.sqlite"]
//! weight_mean = 1.0   # prior mean of the weight s, in [0, 3]
//! weight_sd = 0.5     # its prior sd, in (0, 10]
//! guided = 0          # exploration points placed by the prior, in 0..exploration
//! lengthscales = "own" # or "population": centre the lengthscales on the earlier people's
//! ```
//!
//! `guided = K` replaces the last `K` of the `exploration = n` Sobol points
//! by settings the population prior rates best ([`guided_points`]): the
//! feasible point of lowest prior mean `p(u)` among 4096 scrambled Sobol
//! candidates of the session's seed, then greedily the next lowest at a
//! unit-cube distance of at least [`GUIDED_SEPARATION`] from every point
//! already chosen, so they sample the population's valley rather than one
//! spot. The first `n - K` points stay a space-filling design, so a person
//! unlike the population is still measured across the box. The design is a
//! function of the journaled prior and the seed: a resume and a replay
//! plan the same exploration.
//!
//! Every evaluation an earlier session told its optimiser (exploration and
//! optimisation, with an estimate) enters the prior, as its setting in the
//! unit cube of the search space, its estimate and its variance. A
//! journal that cannot be opened, that is not a hilbo journal, whose
//! search space (the parameters' names and bounds with the force cap)
//! differs from the new session's or that
//! has fewer than two such evaluations is refused naming the file.
//!
//! The journals are read once, when the session is created
//! ([`PriorSpec::load`], `hilbo run`): the fitted prior (the pooled data and
//! the pooled model's hyperparameters) is stored in `prior.fitted` of the
//! config, which the session's journal keeps, so a resume and a replay
//! rebuild the same prior without the earlier files and reproduce every
//! decision.

use std::path::Path;

use serde::{Deserialize, Serialize};

use hilbo_core::space::Space;
use hilbo_core::transfer::{
    PopulationPrior, PriorLengthscales, PriorSettings, PriorSubject, PriorWeighting,
};

use crate::config::{ConfigError, ExperimentConfig};
use crate::engine::EvaluationRecord;
use crate::journal::Journal;

/// `[prior]`: priors from earlier subjects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PriorSpec {
    /// Journals of earlier subjects' sessions.
    pub from: Vec<String>,
    /// Prior mean of the prior's weight `s`, in `[0, 3]` (default 1).
    pub weight_mean: f64,
    /// Prior sd of the weight, in `(0, 10]` (default 0.5).
    pub weight_sd: f64,
    /// Exploration points placed by the prior, in `0..n` for `exploration =
    /// n` (default 0: a Sobol design).
    pub guided: usize,
    /// Where the new person's lengthscales are drawn towards: `own` (the
    /// session's lengthscale prior, the default) or `population` (that
    /// prior centred, parameter by parameter, on the pooled model's
    /// lengthscales; [`PriorLengthscales`]).
    pub lengthscales: PriorLengthscales,
    /// How the weight is judged at every refit: `posterior` (its posterior
    /// mode, the default) or `ranking` (that mode times the probability
    /// that the prior ranks the person's own evaluations better than the
    /// person's own model does out of sample, after RGPE;
    /// [`PriorWeighting`]). Not written when `posterior`.
    #[serde(skip_serializing_if = "PriorWeighting::is_posterior")]
    pub weighting: PriorWeighting,
    /// The prior fitted from `from` when the session was created (written
    /// by [`PriorSpec::load`]; kept in the journal's config).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fitted: Option<PopulationPrior>,
}

impl Default for PriorSpec {
    fn default() -> Self {
        let d = PriorSettings::default();
        Self {
            from: Vec::new(),
            weight_mean: d.weight_mean,
            weight_sd: d.weight_sd,
            guided: 0,
            lengthscales: d.lengthscales,
            weighting: d.weighting,
            fitted: None,
        }
    }
}

/// Why a prior could not be built.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PriorError {
    /// A journal could not be read or does not fit the session.
    #[error("prior from {path}: {reason}")]
    Journal {
        /// The journal.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A `[prior]` field is out of range, or the new session's config is
    /// bad.
    #[error("{0}")]
    Config(#[from] ConfigError),
    /// The pooled model could not be fitted.
    #[error("prior: {0}")]
    Fit(#[from] hilbo_core::transfer::TransferError),
}

/// The smallest unit-cube distance between two guided exploration points.
pub const GUIDED_SEPARATION: f64 = 0.25;

/// Candidates searched for the guided exploration points.
const GUIDED_CANDIDATES: usize = 4096;

/// `k` settings of `space` (the search space) that `prior` rates best,
/// each accepted by `accepts` (the device guard) and at least
/// [`GUIDED_SEPARATION`] apart in the unit cube (see the module
/// documentation); fewer if the candidates run out.
///
/// # Errors
/// A prior that cannot be evaluated, or a candidate outside the space.
pub fn guided_points(
    prior: &PopulationPrior,
    space: &Space,
    k: usize,
    seed: u64,
    accepts: impl Fn(&[f64]) -> bool,
) -> Result<Vec<Vec<f64>>, PriorError> {
    let mean = hilbo_core::transfer::PriorMean::new(prior.clone())?;
    let mut rated = Vec::with_capacity(GUIDED_CANDIDATES);
    for u in hilbo_core::design::sobol(GUIDED_CANDIDATES, space.dim(), seed ^ GUIDED_SEED_MIX) {
        let x = space.from_unit(&u).map_err(|e| {
            PriorError::Config(ConfigError::Field {
                field: "prior.guided".into(),
                value: format!("{u:?}"),
                allowed: e.to_string(),
            })
        })?;
        if accepts(&x) {
            let v = mean
                .value(&u)
                .map_err(hilbo_core::transfer::TransferError::Gp)?;
            rated.push((v, u, x));
        }
    }
    rated.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut chosen: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(k);
    for (_, u, x) in rated {
        if chosen.len() == k {
            break;
        }
        let far = chosen.iter().all(|(c, _)| {
            c.iter()
                .zip(&u)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f64>()
                .sqrt()
                >= GUIDED_SEPARATION
        });
        if far {
            chosen.push((u, x));
        }
    }
    Ok(chosen.into_iter().map(|(_, x)| x).collect())
}

/// Mixed into the seed of the guided points' candidates, so they are not
/// the exploration design's own Sobol points.
const GUIDED_SEED_MIX: u64 = 0x4755_4944_4544_0001;

impl PriorSpec {
    /// The weight prior and the fit's seed.
    ///
    /// # Errors
    /// [`ConfigError::Field`] naming `prior.weight_mean` or
    /// `prior.weight_sd` and its range.
    pub fn settings(&self, seed: u64) -> Result<PriorSettings, ConfigError> {
        let s = PriorSettings {
            weight_mean: self.weight_mean,
            weight_sd: self.weight_sd,
            lengthscales: self.lengthscales,
            weighting: self.weighting,
            seed,
        };
        s.check().map_err(|e| match e {
            hilbo_core::transfer::TransferError::BadConfig {
                field,
                value,
                allowed,
            } => ConfigError::Field {
                field: format!("prior.{field}"),
                value: value.to_string(),
                allowed: allowed.to_string(),
            },
            other => ConfigError::Field {
                field: "prior".into(),
                value: String::new(),
                allowed: other.to_string(),
            },
        })?;
        Ok(s)
    }

    /// Read the journals of `from` (relative paths against `base`) and fit
    /// the prior in the space of `config`, into `fitted`.
    ///
    /// # Errors
    /// [`PriorError::Journal`] naming the file, [`PriorError::Config`] for
    /// a bad `[prior]` or config, [`PriorError::Fit`].
    pub fn load(&mut self, config: &ExperimentConfig, base: &Path) -> Result<(), PriorError> {
        if self.from.is_empty() {
            return Err(ConfigError::Field {
                field: "prior.from".into(),
                value: "[]".into(),
                allowed: "at least one journal of an earlier session".into(),
            }
            .into());
        }
        let mut plain = config.clone();
        plain.prior = None;
        let space = plain.check()?.search_space().clone();
        let settings = self.settings(config.seed)?;
        let mut subjects = Vec::new();
        for f in &self.from {
            let path = base.join(f);
            subjects.push(read_journal(&path, &space)?);
        }
        self.fitted = Some(PopulationPrior::fit(&subjects, space.dim(), settings)?);
        Ok(())
    }
}

/// Fit the prior of a new session: from `cli` (the `--prior-from`
/// journals, relative to the working directory; they replace
/// `prior.from`), else from the config's own `prior.from` (relative to
/// `config_dir`, the config file's directory) unless it is fitted already.
/// Without either, nothing changes.
///
/// # Errors
/// As [`PriorSpec::load`].
pub fn prepare(
    config: &mut ExperimentConfig,
    cli: &[std::path::PathBuf],
    config_dir: &Path,
) -> Result<(), PriorError> {
    let (mut spec, base) = match config.prior.take() {
        Some(mut spec) if !cli.is_empty() => {
            spec.from = cli.iter().map(|p| p.display().to_string()).collect();
            spec.fitted = None;
            (spec, Path::new("."))
        }
        None if !cli.is_empty() => (
            PriorSpec {
                from: cli.iter().map(|p| p.display().to_string()).collect(),
                ..PriorSpec::default()
            },
            Path::new("."),
        ),
        Some(spec) if spec.fitted.is_none() => (spec, config_dir),
        other => {
            config.prior = other;
            return Ok(());
        }
    };
    spec.load(config, base)?;
    config.prior = Some(spec);
    Ok(())
}

/// The told evaluations of an earlier session as a prior subject: the
/// settings in the unit cube of `space`, the estimates and variances.
/// Records of the same evaluation index (a resumed session writes its rows
/// again) count once, the last one.
///
/// # Errors
/// A message when a told setting is outside `space`.
pub fn subject_from_records(
    label: &str,
    records: &[EvaluationRecord],
    space: &Space,
) -> Result<PriorSubject, String> {
    let mut by_index = std::collections::BTreeMap::new();
    for r in records {
        if let (true, Some(e)) = (r.told, r.estimate) {
            by_index.insert(r.index, (r.setting.clone(), e));
        }
    }
    let mut s = PriorSubject {
        label: label.to_string(),
        x: Vec::new(),
        mean: Vec::new(),
        variance: Vec::new(),
    };
    for (i, (x, e)) in by_index {
        let u = space
            .to_unit(&x)
            .map_err(|err| format!("evaluation {i}: {err}"))?;
        s.x.push(u);
        s.mean.push(e.mean());
        s.variance.push(e.variance());
    }
    Ok(s)
}

/// An earlier session's journal as a prior subject, in the unit cube of
/// `space`, the search space of the new session (the parameter space with
/// the force cap as its upper force bound).
///
/// # Errors
/// [`PriorError::Journal`] naming the file: it cannot be opened, it is not
/// a hilbo journal, its parameter space differs from `space`, or it has
/// fewer than two told evaluations.
pub fn read_journal(path: &Path, space: &Space) -> Result<PriorSubject, PriorError> {
    let fail = |reason: String| PriorError::Journal {
        path: path.display().to_string(),
        reason,
    };
    if !path.exists() {
        return Err(fail("no such file".into()));
    }
    let j = Journal::open_read_only(path).map_err(|e| fail(e.to_string()))?;
    let config: ExperimentConfig = j
        .config()
        .map_err(|e| fail(format!("its config cannot be read: {e}")))?;
    let mut plain = config;
    plain.prior = None;
    let theirs = plain
        .check()
        .map_err(|e| fail(format!("its config is refused: {e}")))?
        .search_space()
        .clone();
    if &theirs != space {
        return Err(fail(format!(
            "its parameter space ({}) is not this session's ({})",
            describe(&theirs),
            describe(space)
        )));
    }
    let rows = j
        .evaluations::<EvaluationRecord>()
        .map_err(|e| fail(e.to_string()))?;
    // Evaluations marked invalid are no part of the subject's data.
    let records: Vec<EvaluationRecord> =
        crate::export::final_records(rows.into_iter().map(|r| r.payload))
            .into_iter()
            .filter(|e| e.invalid.is_none())
            .collect();
    let label = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    let s = subject_from_records(&label, &records, space).map_err(fail)?;
    if s.mean.len() < 2 {
        return Err(fail(format!(
            "{} told evaluation(s); a prior needs at least 2",
            s.mean.len()
        )));
    }
    Ok(s)
}

fn describe(space: &Space) -> String {
    space
        .parameters()
        .iter()
        .map(|p| format!("{} {}..{}", p.name(), p.lower(), p.upper()))
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests;
