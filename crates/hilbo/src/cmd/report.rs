//! `hilbo report PATH`: the report of a sweep folder (the Appendix D
//! figures, a summary table, the merged curves).
//!
//! `hilbo report DIR [--out OUT] [--no-png] [--json]`: `DIR` must hold a
//! grid manifest (`grid.json`, written by `hilbo sweep`); all run files in it
//! (from any number of shards) are merged. Writes `summary.md`,
//! `summary.csv`, `curves.csv` and `regret_<function>.svg/.png` into `OUT`
//! (default `DIR/report`). Other kinds of input are dispatched on the path.
//!
//! `hilbo report JOURNAL [--html OUT.html] [--json]`: `JOURNAL` is a session
//! journal (`hilbo run`); its events are replayed into a fresh engine and
//! the dashboard's views are written as one self-contained HTML page (data
//! and uPlot inlined; default `JOURNAL` with the extension `.html`).

use std::path::{Path, PathBuf};

use hilbo_sim::report::{Formats, load, write_report};
use hilbo_sim::sweep::manifest_path;
use serde::Serialize;

use crate::output::print_json;

/// Arguments of `hilbo report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// A sweep folder (holding grid.json) or a session journal.
    path: PathBuf,
    /// For a journal: the HTML page to write (default: JOURNAL.html).
    #[arg(long, value_name = "OUT.html")]
    html: Option<PathBuf>,
    /// Where to write the report (default: PATH/report).
    #[arg(long)]
    out: Option<PathBuf>,
    /// SVG figures only.
    #[arg(long)]
    no_png: bool,
    /// Print the summary (per configuration) as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Serialize)]
struct ConfigLine<'a> {
    id: &'a str,
    trials: usize,
    final_regret: hilbo_sim::report::Interval,
    evaluations: hilbo_sim::report::Interval,
    mean_length: hilbo_sim::report::Interval,
}

#[derive(Serialize)]
struct Output<'a> {
    runs_found: usize,
    runs_expected: usize,
    written: &'a hilbo_sim::report::Written,
    configs: Vec<ConfigLine<'a>>,
}

fn is_sweep_folder(path: &Path) -> bool {
    path.is_dir() && manifest_path(path).exists()
}

#[derive(Serialize)]
struct SessionReport<'a> {
    journal: &'a Path,
    html: &'a Path,
    phase: hilbo_lab::engine::Phase,
    evaluations: usize,
    summary: Option<&'a hilbo_lab::engine::Summary>,
}

/// The journal branch: one static HTML page of the session.
fn session_report(args: &Args) -> anyhow::Result<()> {
    use anyhow::Context;
    let state = hilbo_lab::dashboard::replay_journal(&args.path)?;
    let out = args
        .html
        .clone()
        .unwrap_or_else(|| args.path.with_extension("html"));
    std::fs::write(&out, hilbo_lab::dashboard::page::static_page(&state))
        .with_context(|| format!("writing {}", out.display()))?;
    if args.json {
        print_json(&SessionReport {
            journal: &args.path,
            html: &out,
            phase: state.phase,
            evaluations: state.evaluations.len(),
            summary: state.summary.as_ref(),
        })
    } else {
        println!(
            "session report ({} evaluations, phase {:?}) written to {}",
            state.evaluations.len(),
            state.phase,
            out.display()
        );
        Ok(())
    }
}

/// Run `hilbo report`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !args.path.exists() {
        anyhow::bail!("{} does not exist", args.path.display());
    }
    if args.path.is_file() && hilbo_lab::dashboard::is_journal(&args.path) {
        return session_report(&args);
    }
    if args.html.is_some() {
        anyhow::bail!(
            "--html needs a session journal (written by `hilbo run`): {} is not a session journal",
            args.path.display()
        );
    }
    if !is_sweep_folder(&args.path) {
        anyhow::bail!(
            "{} is not a sweep folder (no grid.json) and not a session journal; `hilbo report` reads the folders written by `hilbo sweep` and the journals written by `hilbo run`",
            args.path.display()
        );
    }
    let report = load(&args.path)?;
    let out = args.out.clone().unwrap_or_else(|| args.path.join("report"));
    let written = write_report(
        &report,
        &out,
        Formats {
            svg: true,
            png: !args.no_png,
        },
    )?;
    if args.json {
        print_json(&Output {
            runs_found: report.runs_found,
            runs_expected: report.runs_expected,
            written: &written,
            configs: report
                .configs
                .iter()
                .map(|c| ConfigLine {
                    id: &c.id,
                    trials: c.trials,
                    final_regret: c.final_regret,
                    evaluations: c.evaluations,
                    mean_length: c.mean_length,
                })
                .collect(),
        })
    } else {
        println!(
            "{} of {} runs merged; report in {} ({} figures)",
            report.runs_found,
            report.runs_expected,
            out.display(),
            written.figures.len()
        );
        Ok(())
    }
}
