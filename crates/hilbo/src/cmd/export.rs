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
    /// Write evaluations.csv, proposals.csv, breaths.csv, malformed.csv,
    /// device_commands.csv, decisions.csv, summary.csv (and validation.csv)
    /// into this folder.
    #[arg(long, value_name = "DIR")]
    csv: Option<PathBuf>,
    /// First fold the write-ahead log (`JOURNAL-wal`, where the last events
    /// of a crashed session live) into the journal file, so that the
    /// `.sqlite` file alone holds the whole session. Refused for a journal
    /// that fails its integrity checks (it is then left unchanged).
    #[arg(long)]
    checkpoint: bool,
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
            opt(e.estimate.map(|x| x.mean()), 1),
            opt(e.estimate.map(|x| x.variance().sqrt()), 1),
            opt(e.statistic, 3),
            e.reason,
            if e.told { "yes" } else { "no" },
            fmt_setting(&e.setting)
        );
        if let Some(why) = &e.invalid {
            println!("      invalid: {why}");
        }
        if let Some(of) = e.remeasure_of {
            println!("      re-measure of #{of}");
        }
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
        "\nbreaths: {} journaled, {} used, {} accepted but not measured (break or hold), {} rejected, {} malformed lines; {} alarms",
        x.breaths.len(),
        x.breaths.iter().filter(|b| b.used).count(),
        unused,
        rejected,
        x.malformed.len(),
        x.alarms.len()
    );
    for b in x.breaths.iter().filter(|b| !b.accepted) {
        println!(
            "  rejected breath (event {}) at {} s, VO2 {}, VCO2 {}: {}",
            b.event_seq,
            opt(b.time_s, 1),
            opt(b.vo2_ml_min, 1),
            opt(b.vco2_ml_min, 1),
            b.reason.as_deref().unwrap_or("")
        );
    }
    for m in &x.malformed {
        println!(
            "  malformed {} (event {}): {} | {}",
            m.line_number
                .map(|n| format!("line {n}"))
                .unwrap_or_else(|| "line".into()),
            m.event_seq,
            m.reason,
            m.line
        );
    }
    let sent = x.device_commands.iter().filter(|c| c.sent).count();
    println!(
        "device commands: {sent} sent (taken by the link; UDP does not confirm arrival), {} failed",
        x.device_commands.len() - sent
    );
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
    if args.checkpoint {
        let mut journal = Journal::open(&args.journal)
            .with_context(|| format!("opening {} to fold in its log", args.journal.display()))?;
        let folded = journal.wal().frames_recovered + journal.checkpoint()?;
        let events = journal.event_count();
        journal.close()?;
        eprintln!(
            "hilbo export: {} frames of the write-ahead log folded into {}; the file alone holds all {events} events",
            folded,
            args.journal.display()
        );
    }
    let journal = Journal::open_read_only(&args.journal)
        .with_context(|| format!("opening {}", args.journal.display()))?;
    let wal = journal.wal();
    if !wal.damage.is_empty() {
        eprintln!(
            "warning: {}: committed events were lost from the write-ahead log: {}; {} events were recovered and are shown",
            args.journal.display(),
            wal.damage.join("; "),
            journal.event_count()
        );
    } else if wal.wal_bytes > 0 {
        eprintln!(
            "note: {} events, the last of them in the write-ahead log {}-wal (copy it with the journal, or run `hilbo export --checkpoint` first)",
            journal.event_count(),
            args.journal.display()
        );
    }
    if let Err(e) = journal.verify() {
        eprintln!("warning: {e}");
    }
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
