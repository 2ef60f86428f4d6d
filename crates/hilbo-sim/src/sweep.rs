//! Sweeps: a grid of simulated configurations times trials, run in parallel,
//! resumable, and split into shards that run as independent jobs.
//!
//! A *run* is one trial of one configuration; its result is a pure function
//! of the configuration and the trial's seed ([`crate::simulate::trial_seed`]),
//! so the order in which runs finish, the number of threads and the sharding
//! cannot change any result file.
//!
//! # Folder layout
//!
//! ```text
//! DIR/grid.json                          the grid manifest (name, seed, trials, configurations)
//! DIR/runs/<config id>/trial_0007.csv    one file per finished run (simulate::trial_csv)
//! DIR/timings/shard-1-of-8.csv           per-run seconds and evaluations (appended by each invocation)
//! ```
//!
//! Run files are written to a temporary name in the same folder and renamed
//! into place, so a file that exists is complete: an interrupted sweep is
//! resumed by running the same command again (finished runs are skipped). A
//! folder whose manifest describes another grid is refused.
//!
//! # Grids
//!
//! - `appendix-d`: the thesis's grid, 4 functions x {sigma-offset, Gittins} x
//!   `T` in {0, 0.25, 0.5, adaptive} x 3 `P_w` (96 configurations), with
//!   `N = 45`, 8 exploration points and 1080 measurements, and the
//!   simulation's proposer settings: 512 acquisition candidates
//!   ([`crate::simulate::SIMULATION_CANDIDATES`]), 3 local searches
//!   ([`crate::simulate::SIMULATION_RESTARTS`]) and a hyperparameter refit
//!   after every 5th evaluation ([`crate::simulate::SIMULATION_REFIT_EVERY`],
//!   overridden by the `refit_every` argument of [`Grid::new`]).
//! - `followups`: the follow-ups the thesis suggests (3.5) and a baseline,
//!   at the same time budget of 1080 measurements: the fixed window and both
//!   rules at `T = 0.25` and adaptive, with 4 or 8 exploration points and
//!   `N` in {30, 45, 60}, `P_w` under and exact. The fixed window is the
//!   log-EI baseline: the optimiser's acquisition is log-EI for every rule,
//!   so the baseline differs from the rules only in never stopping early.
//!   A stronger baseline adds the fixed window with fully Bayesian
//!   proposals (`-mcmc`, thesis setting, `P_w` under and exact).
//! - `smoke`: a tiny grid for tests (Branin and Levy, `N = 5`, 3 exploration
//!   points, 40 measurements).
//!
//! # Shards
//!
//! Runs are ordered trial-major (all configurations of trial 0, then trial
//! 1, ...) and shard `K/S` (1-based) takes the runs of configuration `c`
//! and trial `t` with `(c + t) mod S = K - 1` ([`Shard::contains_run`]):
//! each configuration's trials are dealt round-robin over the shards, which
//! spreads the expensive configurations evenly over the shards for any `S`
//! (with `S <= trials`).

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use hilbo_core::stopping::{GittinsCache, RuleKind};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::functions::Benchmark;
use crate::simulate::{
    PwLevel, SimulationConfig, SimulationError, SimulationParams, Threshold, run_trial, trial_csv,
    trial_seed,
};

/// Why a sweep could not be set up or run.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SweepError {
    /// A grid name that is not known.
    #[error("unknown grid `{0}` (allowed: appendix-d, followups, smoke)")]
    UnknownGrid(String),
    /// A shard spec that is not `K/S` with `1 <= K <= S`.
    #[error("shard must be K/S with 1 <= K <= S (1-based), got `{0}`")]
    BadShard(String),
    /// A zero trial count or thread count.
    #[error("`{field}` must be >= 1, got 0")]
    Zero {
        /// The field.
        field: &'static str,
    },
    /// The output folder holds the results of another grid.
    #[error(
        "{path} holds results of a different grid ({existing}); use another folder or the same grid options"
    )]
    GridMismatch {
        /// The manifest's path.
        path: PathBuf,
        /// A description of the grid found there.
        existing: String,
    },
    /// A folder without a grid manifest.
    #[error("{0} has no grid manifest (grid.json): not a sweep folder")]
    NoManifest(PathBuf),
    /// A manifest that cannot be read.
    #[error("cannot read the grid manifest {path}: {message}")]
    BadManifest {
        /// The path.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A configuration of the grid is invalid.
    #[error("configuration {id}: {source}")]
    Config {
        /// The configuration's id.
        id: String,
        /// Why.
        source: SimulationError,
    },
    /// Some runs failed (the others were written).
    #[error("{count} run(s) failed; first: {first}")]
    RunsFailed {
        /// How many.
        count: usize,
        /// The first failure.
        first: String,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// The thread pool could not be built.
    #[error("thread pool: {0}")]
    ThreadPool(String),
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SweepError + '_ {
    move |source| SweepError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The named grids.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GridName {
    /// The thesis's Appendix D grid.
    AppendixD,
    /// Fewer exploration points, other maximum durations, and the baseline.
    Followups,
    /// A tiny grid for tests.
    Smoke,
}

impl GridName {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            GridName::AppendixD => "appendix-d",
            GridName::Followups => "followups",
            GridName::Smoke => "smoke",
        }
    }

    /// The default number of trials (100 for the thesis's grids, 2 for the
    /// smoke grid).
    pub fn default_trials(self) -> usize {
        match self {
            GridName::Smoke => 2,
            _ => 100,
        }
    }
}

impl FromStr for GridName {
    type Err = SweepError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "appendix-d" => Ok(GridName::AppendixD),
            "followups" => Ok(GridName::Followups),
            "smoke" => Ok(GridName::Smoke),
            other => Err(SweepError::UnknownGrid(other.to_string())),
        }
    }
}

const THRESHOLDS: [Threshold; 4] = [
    Threshold::Value(0.0),
    Threshold::Value(0.25),
    Threshold::Value(0.5),
    Threshold::Adaptive,
];

/// A grid: named configurations, a trial count and a base seed. This is
/// also the manifest written to `DIR/grid.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Grid {
    /// The grid's name.
    pub name: GridName,
    /// Trials per configuration.
    pub trials: usize,
    /// Base seed of [`trial_seed`].
    pub seed: u64,
    /// The configurations.
    pub configs: Vec<SimulationParams>,
}

impl Grid {
    /// The named grid with `trials` trials per configuration, base seed
    /// `seed`, and GP refits after every `refit_every` evaluations.
    ///
    /// # Errors
    /// [`SweepError::Zero`] for zero trials or `refit_every = 0`.
    pub fn new(
        name: GridName,
        trials: usize,
        seed: u64,
        refit_every: usize,
    ) -> Result<Self, SweepError> {
        if trials == 0 {
            return Err(SweepError::Zero { field: "trials" });
        }
        if refit_every == 0 {
            return Err(SweepError::Zero {
                field: "refit_every",
            });
        }
        let mut configs = Vec::new();
        match name {
            GridName::AppendixD => {
                for f in Benchmark::ALL {
                    for rule in [RuleKind::Offset, RuleKind::Gittins] {
                        for pw in PwLevel::ALL {
                            for t in THRESHOLDS {
                                configs.push(SimulationParams::thesis(f, rule, t, pw));
                            }
                        }
                    }
                }
            }
            GridName::Followups => {
                for f in Benchmark::ALL {
                    for exploration in [4, 8] {
                        for n in [30, 45, 60] {
                            for pw in [PwLevel::Under, PwLevel::Exact] {
                                let mut push = |rule, t| {
                                    configs.push(SimulationParams {
                                        exploration,
                                        max_measurements: n,
                                        budget: Some(1080),
                                        ..SimulationParams::thesis(f, rule, t, pw)
                                    });
                                };
                                push(RuleKind::Fixed, Threshold::Value(0.0));
                                for rule in [RuleKind::Offset, RuleKind::Gittins] {
                                    push(rule, Threshold::Value(0.25));
                                    push(rule, Threshold::Adaptive);
                                }
                            }
                        }
                    }
                    // The stronger baseline: the thesis's fixed window with
                    // fully Bayesian log-EI proposals.
                    for pw in [PwLevel::Under, PwLevel::Exact] {
                        configs.push(SimulationParams {
                            fully_bayesian: true,
                            ..SimulationParams::thesis(
                                f,
                                RuleKind::Fixed,
                                Threshold::Value(0.0),
                                pw,
                            )
                        });
                    }
                }
            }
            GridName::Smoke => {
                for f in [Benchmark::Branin, Benchmark::Levy] {
                    for rule in [RuleKind::Offset, RuleKind::Gittins] {
                        for t in [Threshold::Value(0.25), Threshold::Adaptive] {
                            configs.push(SimulationParams {
                                max_measurements: 5,
                                exploration: 3,
                                budget: Some(40),
                                candidates: 128,
                                restarts: 2,
                                ..SimulationParams::thesis(f, rule, t, PwLevel::Exact)
                            });
                        }
                    }
                }
            }
        }
        for c in &mut configs {
            c.refit_every = refit_every;
        }
        Ok(Self {
            name,
            trials,
            seed,
            configs,
        })
    }

    /// Check every configuration.
    ///
    /// # Errors
    /// [`SweepError::Config`] for the first invalid one.
    pub fn check(&self) -> Result<Vec<SimulationConfig>, SweepError> {
        self.configs
            .iter()
            .map(|c| {
                c.check()
                    .map_err(|source| SweepError::Config { id: c.id(), source })
            })
            .collect()
    }

    /// All runs, trial-major.
    pub fn runs(&self) -> Vec<RunKey> {
        (0..self.trials)
            .flat_map(|trial| (0..self.configs.len()).map(move |config| RunKey { config, trial }))
            .collect()
    }

    /// A one-line description: name, trials, seed, configuration count.
    pub fn describe(&self) -> String {
        format!(
            "grid {} with {} configurations x {} trials, seed {}",
            self.name.name(),
            self.configs.len(),
            self.trials,
            self.seed
        )
    }
}

/// One run: a configuration (index into [`Grid::configs`]) and a trial.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct RunKey {
    /// Index of the configuration.
    pub config: usize,
    /// The trial.
    pub trial: usize,
}

/// Shard `K` of `S` (1-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    index: usize,
    count: usize,
}

impl Shard {
    /// The whole grid.
    pub const ALL: Shard = Shard { index: 1, count: 1 };

    /// Shard `index` of `count`.
    ///
    /// # Errors
    /// [`SweepError::BadShard`] unless `1 <= index <= count`.
    pub fn new(index: usize, count: usize) -> Result<Self, SweepError> {
        if index >= 1 && index <= count {
            Ok(Self { index, count })
        } else {
            Err(SweepError::BadShard(format!("{index}/{count}")))
        }
    }

    /// `K`.
    pub fn index(&self) -> usize {
        self.index
    }

    /// `S`.
    pub fn count(&self) -> usize {
        self.count
    }

    /// Whether run number `position` (in [`Grid::runs`] order) is in this
    /// shard by position alone (`position mod S = K - 1`). Sweeps use
    /// [`Shard::contains_run`], which stays balanced when `S` shares a
    /// factor with the number of configurations.
    pub fn contains(&self, position: usize) -> bool {
        position % self.count == self.index - 1
    }

    /// Whether `run` is in this shard: `(config + trial) mod S = K - 1`.
    /// Every configuration's trials are dealt round-robin over the shards,
    /// whatever `S` is, so the shards get the same mix of cheap and
    /// expensive configurations (by position alone, a shard count dividing
    /// the number of configurations would give each shard a few whole
    /// configurations).
    pub fn contains_run(&self, run: RunKey) -> bool {
        (run.config + run.trial) % self.count == self.index - 1
    }
}

impl FromStr for Shard {
    type Err = SweepError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || SweepError::BadShard(s.to_string());
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k: usize = k.trim().parse().map_err(|_| bad())?;
        let n: usize = n.trim().parse().map_err(|_| bad())?;
        Shard::new(k, n).map_err(|_| bad())
    }
}

/// The manifest's path in `dir`.
pub fn manifest_path(dir: &Path) -> PathBuf {
    dir.join("grid.json")
}

/// The result file of a run.
pub fn run_path(dir: &Path, grid: &Grid, key: RunKey) -> PathBuf {
    dir.join("runs")
        .join(grid.configs[key.config].id())
        .join(format!("trial_{:04}.csv", key.trial))
}

/// Read the manifest of a sweep folder.
///
/// # Errors
/// [`SweepError::NoManifest`] or [`SweepError::BadManifest`].
pub fn read_manifest(dir: &Path) -> Result<Grid, SweepError> {
    let path = manifest_path(dir);
    if !path.exists() {
        return Err(SweepError::NoManifest(dir.to_path_buf()));
    }
    let text = fs::read_to_string(&path).map_err(io(&path))?;
    serde_json::from_str(&text).map_err(|e| SweepError::BadManifest {
        path,
        message: e.to_string(),
    })
}

/// Write `contents` to `path` atomically (a temporary file in the same
/// folder, then a rename).
///
/// # Errors
/// [`SweepError::Io`].
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<(), SweepError> {
    let parent = path.parent().unwrap_or(Path::new("."));
    fs::create_dir_all(parent).map_err(io(parent))?;
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let tmp = parent.join(format!(".{name}.{}.tmp", std::process::id()));
    {
        let mut file = fs::File::create(&tmp).map_err(io(&tmp))?;
        file.write_all(contents).map_err(io(&tmp))?;
        file.sync_all().map_err(io(&tmp))?;
    }
    fs::rename(&tmp, path).map_err(io(path))
}

/// Create `dir` for `grid`: write the manifest, or check that an existing
/// one describes the same grid.
///
/// # Errors
/// [`SweepError::GridMismatch`], [`SweepError::BadManifest`] or
/// [`SweepError::Io`].
pub fn prepare(dir: &Path, grid: &Grid) -> Result<(), SweepError> {
    fs::create_dir_all(dir).map_err(io(dir))?;
    let path = manifest_path(dir);
    if path.exists() {
        let existing = read_manifest(dir)?;
        if &existing != grid {
            return Err(SweepError::GridMismatch {
                path,
                existing: existing.describe(),
            });
        }
        return Ok(());
    }
    let text = serde_json::to_string_pretty(grid).map_err(|e| SweepError::BadManifest {
        path: path.clone(),
        message: e.to_string(),
    })?;
    write_atomic(&path, text.as_bytes())
}

/// The runs of `shard` that have no result file yet.
pub fn pending(dir: &Path, grid: &Grid, shard: Shard) -> Vec<RunKey> {
    grid.runs()
        .into_iter()
        .filter(|k| shard.contains_run(*k))
        .filter(|k| !run_path(dir, grid, *k).exists())
        .collect()
}

/// What a sweep did.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepSummary {
    /// Runs in the shard.
    pub in_shard: usize,
    /// Runs skipped because their result existed.
    pub skipped: usize,
    /// Runs done now.
    pub done: usize,
    /// Wall time of the runs done now.
    pub elapsed: Duration,
    /// Sum of the per-run times (CPU-side view of the work).
    pub run_time: Duration,
}

/// The timing log of a shard: `DIR/timings/shard-K-of-S.csv`.
pub fn timings_path(dir: &Path, shard: Shard) -> PathBuf {
    dir.join("timings")
        .join(format!("shard-{}-of-{}.csv", shard.index(), shard.count()))
}

/// Append one row per finished run, `config,trial,seconds,evaluations`
/// (`seconds`: the run's time on its worker thread), to the shard's timing
/// log, writing the header first when the log is new. The log is the only
/// file of a sweep that depends on the machine; results never read it.
fn append_timings(
    dir: &Path,
    grid: &Grid,
    shard: Shard,
    keys: &[RunKey],
    results: &[Result<(Duration, usize), String>],
) -> Result<(), SweepError> {
    let path = timings_path(dir, shard);
    if let Some(parent) = path.parent() {
        fs::create_dir_all(parent).map_err(io(parent))?;
    }
    let new = !path.exists();
    // Built in memory and appended with one write. Quoting only when a
    // field needs it: the ids and numbers here never do.
    let mut w = csv::WriterBuilder::new()
        .quote_style(csv::QuoteStyle::Necessary)
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    let csv_io = |e: csv::Error| io(&path)(e.into());
    if new {
        w.write_record(["config", "trial", "seconds", "evaluations"])
            .map_err(csv_io)?;
    }
    for (key, r) in keys.iter().zip(results) {
        if let Ok((t, evaluations)) = r {
            w.write_record([
                grid.configs[key.config].id(),
                key.trial.to_string(),
                format!("{:.4}", t.as_secs_f64()),
                evaluations.to_string(),
            ])
            .map_err(csv_io)?;
        }
    }
    let text = w.into_inner().map_err(|e| io(&path)(e.into_error()))?;
    let mut file = fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(io(&path))?;
    file.write_all(&text).map_err(io(&path))
}

/// Run the pending runs of `shard` of `grid` into `dir` on `jobs` threads,
/// calling `progress(done, total)` after each run.
///
/// # Errors
/// [`SweepError::Zero`] for `jobs = 0`, the errors of [`prepare`], and
/// [`SweepError::RunsFailed`] when some runs failed (all others are
/// written).
pub fn run_sweep(
    dir: &Path,
    grid: &Grid,
    shard: Shard,
    jobs: usize,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<SweepSummary, SweepError> {
    if jobs == 0 {
        return Err(SweepError::Zero { field: "jobs" });
    }
    let configs = grid.check()?;
    prepare(dir, grid)?;
    let in_shard = grid
        .runs()
        .into_iter()
        .filter(|k| shard.contains_run(*k))
        .count();
    let todo = pending(dir, grid, shard);
    let total = todo.len();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| SweepError::ThreadPool(e.to_string()))?;
    let cache = GittinsCache::new();
    let done = AtomicUsize::new(0);
    let start = Instant::now();
    let results: Vec<Result<(Duration, usize), String>> = pool.install(|| {
        todo.par_iter()
            .map(|key| {
                let t0 = Instant::now();
                let config = &configs[key.config];
                let r = run_trial(config, key.trial, trial_seed(grid.seed, key.trial), &cache)
                    .map_err(|e| {
                        format!("{} trial {}: {e}", grid.configs[key.config].id(), key.trial)
                    })
                    .and_then(|result| {
                        write_atomic(&run_path(dir, grid, *key), trial_csv(&result).as_bytes())
                            .map_err(|e| e.to_string())
                            .map(|()| result.evaluations_count())
                    });
                let d = done.fetch_add(1, Ordering::Relaxed) + 1;
                progress(d, total);
                r.map(|evaluations| (t0.elapsed(), evaluations))
            })
            .collect()
    });
    let elapsed = start.elapsed();
    append_timings(dir, grid, shard, &todo, &results)?;
    let mut failures = results.iter().filter_map(|r| r.as_ref().err());
    if let Some(first) = failures.next() {
        return Err(SweepError::RunsFailed {
            count: 1 + failures.count(),
            first: first.clone(),
        });
    }
    let run_time = results
        .iter()
        .filter_map(|r| r.as_ref().ok())
        .map(|(t, _)| *t)
        .sum();
    Ok(SweepSummary {
        in_shard,
        skipped: in_shard - total,
        done: total,
        elapsed,
        run_time,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn appendix_d_has_the_thesis_size() {
        let g = Grid::new(GridName::AppendixD, 100, 0, 1).unwrap();
        assert_eq!(g.configs.len(), 96);
        assert_eq!(g.runs().len(), 9600);
        let ids: std::collections::HashSet<_> = g.configs.iter().map(|c| c.id()).collect();
        assert_eq!(ids.len(), 96);
        assert!(g.check().is_ok());
        let f = Grid::new(GridName::Followups, 1, 0, 1).unwrap();
        let ids: std::collections::HashSet<_> = f.configs.iter().map(|c| c.id()).collect();
        assert_eq!(ids.len(), f.configs.len());
        assert!(f.check().is_ok());
        let mcmc: Vec<_> = f.configs.iter().filter(|c| c.fully_bayesian).collect();
        assert_eq!(mcmc.len(), 8);
        assert!(
            mcmc.iter()
                .all(|c| c.rule == RuleKind::Fixed && c.id().ends_with("-mcmc"))
        );
        assert!(!g.configs.iter().any(|c| c.fully_bayesian));
    }

    #[test]
    fn shards_partition_the_runs() {
        let g = Grid::new(GridName::Smoke, 3, 0, 1).unwrap();
        let n = g.runs().len();
        let mut seen = vec![0; n];
        for k in 1..=4 {
            let s = Shard::new(k, 4).unwrap();
            for (i, slot) in seen.iter_mut().enumerate() {
                if s.contains(i) {
                    *slot += 1;
                }
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
        // By run: a partition too, and balanced per configuration even when
        // the shard count divides the number of configurations.
        let g = Grid::new(GridName::AppendixD, 100, 0, 1).unwrap();
        let mut per_shard = vec![vec![0usize; g.configs.len()]; 32];
        for key in g.runs() {
            let owners: Vec<usize> = (1..=32)
                .filter(|&k| Shard::new(k, 32).unwrap().contains_run(key))
                .collect();
            assert_eq!(owners.len(), 1, "{key:?}");
            per_shard[owners[0] - 1][key.config] += 1;
        }
        assert!(per_shard.iter().flatten().all(|&c| c == 3 || c == 4));
        for bad in ["0/4", "5/4", "1/0", "a/b", "3"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
        assert_eq!("2/4".parse::<Shard>().unwrap(), Shard::new(2, 4).unwrap());
    }

    #[test]
    fn sharded_and_unsharded_sweeps_agree_and_resume() {
        let grid = Grid::new(GridName::Smoke, 2, 11, 1).unwrap();
        let whole = tempfile::tempdir().unwrap();
        let parts = tempfile::tempdir().unwrap();
        let s = run_sweep(whole.path(), &grid, Shard::ALL, 2, &|_, _| {}).unwrap();
        assert_eq!(s.done, grid.runs().len());
        for k in 1..=3 {
            run_sweep(
                parts.path(),
                &grid,
                Shard::new(k, 3).unwrap(),
                1,
                &|_, _| {},
            )
            .unwrap();
        }
        for key in grid.runs() {
            let a = fs::read(run_path(whole.path(), &grid, key)).unwrap();
            let b = fs::read(run_path(parts.path(), &grid, key)).unwrap();
            assert_eq!(a, b);
        }
        // Resume: nothing left to do.
        let again = run_sweep(whole.path(), &grid, Shard::ALL, 1, &|_, _| {}).unwrap();
        assert_eq!((again.done, again.skipped), (0, grid.runs().len()));
        // Another grid in the same folder is refused.
        let other = Grid::new(GridName::Smoke, 3, 11, 1).unwrap();
        assert!(matches!(
            run_sweep(whole.path(), &other, Shard::ALL, 1, &|_, _| {}),
            Err(SweepError::GridMismatch { .. })
        ));
    }

    /// The exact bytes of the timing log: the header once, then one row
    /// per finished run, appended by each call.
    #[test]
    fn timing_log_bytes() {
        let grid = Grid::new(GridName::Smoke, 2, 0, 1).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let shard = Shard::new(2, 3).unwrap();
        let keys = [
            RunKey {
                config: 0,
                trial: 1,
            },
            RunKey {
                config: 1,
                trial: 0,
            },
            RunKey {
                config: 1,
                trial: 1,
            },
        ];
        let results = [
            Ok((Duration::from_micros(1_234_567), 7)),
            Err("failed".to_string()),
            Ok((Duration::from_secs(2), 0)),
        ];
        append_timings(dir.path(), &grid, shard, &keys, &results).unwrap();
        append_timings(dir.path(), &grid, shard, &keys[..1], &results[..1]).unwrap();
        let (a, b) = (grid.configs[0].id(), grid.configs[1].id());
        let text = fs::read_to_string(timings_path(dir.path(), shard)).unwrap();
        assert_eq!(
            text,
            format!(
                "config,trial,seconds,evaluations\n{a},1,1.2346,7\n{b},1,2.0000,0\n{a},1,1.2346,7\n"
            )
        );
        // Nothing finished: a new log holds only the header.
        let empty = Shard::new(3, 3).unwrap();
        append_timings(dir.path(), &grid, empty, &keys[1..2], &results[1..2]).unwrap();
        assert_eq!(
            fs::read_to_string(timings_path(dir.path(), empty)).unwrap(),
            "config,trial,seconds,evaluations\n"
        );
    }
}
