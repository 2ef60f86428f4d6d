//! `hilbo export JOURNAL [--json | --csv DIR]`: the evaluations, the
//! proposals and the summary of a session journal (finished or not).

use std::path::PathBuf;

use anyhow::Context;

use hilbo_lab::export::SessionExport;
use hilbo_lab::journal::Journal;

use crate::output::{fmt_setting, print_json, print_session_summary};

/// Arguments of `hilbo export`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The session journal (`hilbo-session.sqlite`).
    journal: PathBuf,
    /// Print everything as one JSON document: `evaluations`, `proposals`,
    /// `summary` (null for an unfinished session), `partial_summary`,
    /// `in_progress`, `breaths`, `decisions`, `alarms`, `journal`, `config`.
    #[arg(long, conflicts_with = "csv")]
    json: bool,
    /// Write evaluations.csv, proposals.csv, breaths.csv, decisions.csv,
    /// summary.csv (and validation.csv) into this folder.
    #[arg(long, value_name = "DIR")]
    csv: Option<PathBuf>,
}

fn opt(x: Option<f64>, prec: usize) -> String {
    x.map(|v| format!("{v:.prec$}"))
        .unwrap_or_else(|| "-".into())
}

fn snake<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_value(v)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

fn print_table(x: &SessionExport) {
    let h = &x.journal;
    println!(
        "journal {} ({}, source {}, device {}, seed {}): {} events, last at {:.1} min",
        h.path.display(),
        h.info.meta.program,
        h.info.meta.source,
        h.info.meta.device,
        h.info
            .meta
            .seed
            .map(|s| s.to_string())
            .unwrap_or_else(|| "-".into()),
        h.events,
        h.last_time_s.unwrap_or(0.0) / 60.0
    );
    println!("parameters: {}", h.parameters.join(", "));
    println!("\nevaluations");
    println!(
        "  {:>3} {:<12} {:<11} {:>7} {:>7} {:>7} {:>9} {:>7} {:>9} {:<11} {:<5} setting",
        "#",
        "phase",
        "proposer",
        "start s",
        "end s",
        "breaths",
        format!("mean {}", h.unit),
        "sd",
        "statistic",
        "reason",
        "told"
    );
    for e in &x.evaluations {
        println!(
            "  {:>3} {:<12} {:<11} {:>7.1} {:>7.1} {:>7} {:>9} {:>7} {:>9} {:<11} {:<5} {}",
            e.index,
            snake(&e.phase),
            snake(&e.proposer),
            e.start_s,
            e.end_s,
            e.breaths,
            opt(e.mean, 1),
            opt(e.variance.map(f64::sqrt), 1),
            opt(e.statistic, 3),
            e.reason,
            if e.told { "yes" } else { "no" },
            fmt_setting(&e.setting)
        );
    }
    if let Some(c) = &x.in_progress {
        let last = c.estimates.last();
        println!(
            "  {:>3} {:<12} {:<11} {:>7.1} {:>7} {:>7} {:>9} {:>7} {:>9} {:<11} {:<5} {}",
            c.index,
            snake(&c.phase),
            snake(&c.proposer),
            c.start_s,
            "-",
            c.estimates.len(),
            opt(last.map(|e| e.mean()), 1),
            opt(last.map(|e| e.std_dev()), 1),
            "-",
            "in progress",
            "-",
            fmt_setting(c.setting.as_deref().unwrap_or(&[]))
        );
    }
    println!("\nproposals");
    println!(
        "  {:>7} {:<11} {:>8} {:>10} setting",
        "time s", "source", "data age", "evaluation"
    );
    for p in &x.proposals {
        println!(
            "  {:>7.1} {:<11} {:>8} {:>10} {}",
            p.time_s,
            snake(&p.source),
            p.data_age,
            p.evaluation
                .map(|v| v.to_string())
                .unwrap_or_else(|| "unused".into()),
            fmt_setting(&p.setting)
        );
    }
    let rejected = x.breaths.iter().filter(|b| !b.accepted).count();
    let unused = x.breaths.iter().filter(|b| b.accepted && !b.used).count();
    println!(
        "\nbreaths: {} journaled, {} used, {} accepted but not measured (break or hold), {} rejected; {} alarms",
        x.breaths.len(),
        x.breaths.iter().filter(|b| b.used).count(),
        unused,
        rejected,
        x.alarms.len()
    );
    let mut reasons = std::collections::BTreeMap::<&str, usize>::new();
    for b in x.breaths.iter().filter(|b| !b.accepted) {
        *reasons
            .entry(b.reason.as_deref().unwrap_or(""))
            .or_default() += 1;
    }
    for (r, n) in reasons {
        println!("  rejected {r}: {n}");
    }
    for a in &x.alarms {
        println!(
            "  alarm at {:.1} min {}: {}",
            a.time_s / 60.0,
            a.kind,
            a.message
        );
    }
    let Some(s) = x.best_summary() else {
        return;
    };
    if x.finished {
        print_session_summary("summary", s);
    } else {
        print_session_summary(
            "summary SO FAR: the session did not finish (no summary journaled; this is the state at its last event)",
            s,
        );
    }
}

/// Run `hilbo export`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let journal = Journal::open_read_only(&args.journal)
        .with_context(|| format!("opening {}", args.journal.display()))?;
    let export = SessionExport::from_journal(&journal)
        .with_context(|| format!("reading {}", args.journal.display()))?;
    if args.json {
        return print_json(&export);
    }
    if let Some(dir) = &args.csv {
        let files = export.write_csv(dir)?;
        for f in files {
            println!("{}", f.display());
        }
        if !export.finished {
            eprintln!(
                "note: the session did not finish; summary.csv holds the summary so far (summary_kind = partial)"
            );
        }
        return Ok(());
    }
    print_table(&export);
    Ok(())
}
