//! `hilbo sweep`: a grid of simulated configurations (Appendix D), in
//! parallel, resumable, in shards.
//!
//! `hilbo sweep --grid appendix-d|followups|smoke --out DIR [--trials N]
//! [--jobs J] [--shard K/S] [--seed S] [--refit-every K]`. Finished runs are
//! skipped, so the same command resumes an interrupted sweep; shards write
//! into the same folder (or separate ones) and `hilbo report DIR` merges
//! them. A folder holding another grid is refused.

use std::path::PathBuf;

use hilbo_sim::sweep::{Grid, GridName, Shard, run_sweep};
use indicatif::{ProgressBar, ProgressStyle};

/// Arguments of `hilbo sweep`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The grid: appendix-d (the thesis's, 96 configurations), followups
    /// (fewer exploration points, other N, the fixed-window baseline) or
    /// smoke (tiny, for tests).
    #[arg(long)]
    grid: String,
    /// Output folder (holds grid.json and runs/).
    #[arg(long)]
    out: PathBuf,
    /// Trials per configuration (default: 100; smoke: 2).
    #[arg(long)]
    trials: Option<usize>,
    /// Worker threads.
    #[arg(long, default_value_t = 1)]
    jobs: usize,
    /// Run only shard K of S (1-based), e.g. `--shard 3/8`.
    #[arg(long, default_value = "1/1")]
    shard: String,
    /// Base seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Refit the GP hyperparameters after every K evaluations (warm
    /// started; in between the posterior is extended by one row per
    /// evaluation).
    #[arg(long, default_value_t = hilbo_sim::simulate::SIMULATION_REFIT_EVERY)]
    refit_every: usize,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
}

/// Run `hilbo sweep`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let name: GridName = args.grid.parse()?;
    let shard: Shard = args.shard.parse()?;
    let trials = args.trials.unwrap_or(name.default_trials());
    let grid = Grid::new(name, trials, args.seed, args.refit_every)?;
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new(0)
    };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} runs (eta {eta})")?
            .progress_chars("=> "),
    );
    let summary = run_sweep(&args.out, &grid, shard, args.jobs, &|done, total| {
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    })?;
    bar.finish_and_clear();
    let per_run = if summary.done > 0 {
        summary.run_time.as_secs_f64() / summary.done as f64
    } else {
        0.0
    };
    eprintln!(
        "{}; shard {}/{}: {} runs, {} skipped (already done), {} run in {:.1} s wall ({per_run:.2} s per run on one thread)",
        grid.describe(),
        shard.index(),
        shard.count(),
        summary.in_shard,
        summary.skipped,
        summary.done,
        summary.elapsed.as_secs_f64()
    );
    Ok(())
}
