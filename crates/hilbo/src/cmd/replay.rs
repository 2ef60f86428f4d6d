//! `hilbo replay JOURNAL [--rule fixed|offset|gittins [--threshold T]
//! [--adaptive]]`: re-run a session's stopping decisions on its recorded
//! breaths; with another rule, where it would have stopped each optimisation
//! evaluation and the time it would have saved.

use std::path::PathBuf;

use anyhow::Context;

use hilbo_core::stopping::RuleKind;
use hilbo_lab::journal::Journal;
use hilbo_lab::replay::{Outcome, ReplayReport, WhatIf, replay_journal};

use crate::output::print_json;

/// Arguments of `hilbo replay`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The session journal.
    journal: PathBuf,
    /// Another stopping rule for a what-if: `fixed`, `offset` or `gittins`.
    /// Without it, the session's own rule is replayed and must reproduce the
    /// journal.
    #[arg(long)]
    rule: Option<RuleKind>,
    /// The rule's threshold: Gittins `T` in [0, 1) (default 0.35), offset `K`
    /// (default 0.25).
    #[arg(long, requires = "rule")]
    threshold: Option<f64>,
    /// Per-step thresholds from the exploration traces (Algorithm 2).
    #[arg(long, requires = "rule")]
    adaptive: bool,
    /// Window of the adaptive thresholds (default: the session's).
    #[arg(long, requires = "adaptive")]
    adaptive_window: Option<usize>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

fn print_report(r: &ReplayReport) {
    println!("session rule   {}", r.session_rule);
    println!(
        "replayed rule  {}{}",
        r.what_if_rule,
        if r.is_what_if {
            " (what-if)"
        } else {
            " (the session's, after exploration)"
        }
    );
    if r.reproduced {
        println!(
            "reproduction   all {} journaled decisions reproduced exactly by a fresh engine",
            r.decisions_journaled
        );
    } else {
        println!(
            "reproduction   FAILED: {} of {} journaled decisions differ ({} replayed): {}",
            r.mismatches,
            r.decisions_journaled,
            r.decisions_replayed,
            r.first_mismatch.as_deref().unwrap_or("")
        );
    }
    if !r.finished {
        println!("note           the session did not finish; its running evaluation is left out");
    }
    println!(
        "\n  {:>3} {:>7} | {:>7} {:>8} {:<11} | {:>7} {:>8} {:<11} | {:>8}",
        "#", "start s", "breaths", "end s", "session", "breaths", "stop s", "replayed", "saved s"
    );
    for e in &r.evaluations {
        let (wb, wt, wr) = match &e.what_if {
            Some(w) => (
                w.breaths.to_string(),
                format!("{:.1}", w.time_s),
                w.reason.to_string(),
            ),
            None if e.outcome == Outcome::Same => {
                ("-".into(), "-".into(), format!("({})", e.session.reason))
            }
            None => (
                format!(">{}", e.session.breaths),
                format!(">{:.1}", e.session.time_s),
                "goes on".into(),
            ),
        };
        let saved = match (e.saved_s, e.extra_at_most_s) {
            (Some(s), _) => format!("{s:.1}"),
            (None, Some(x)) => format!("-{x:.0} max"),
            _ => "-".into(),
        };
        println!(
            "  {:>3} {:>7.1} | {:>7} {:>8.1} {:<11} | {:>7} {:>8} {:<11} | {:>8}",
            e.index,
            e.start_s,
            e.session.breaths,
            e.session.time_s,
            e.session.reason,
            wb,
            wt,
            wr,
            saved
        );
    }
    let t = &r.totals;
    println!(
        "\ntotals: {} optimisation evaluations, {:.1} min; the replayed rule stops {} at the same breath, {} earlier, {} later than the recorded breaths",
        t.evaluations,
        t.session_time_s / 60.0,
        t.same,
        t.earlier,
        t.censored
    );
    println!(
        "        time saved {:.1} min ({} of {} breaths){}",
        t.saved_s / 60.0,
        t.session_breaths.saturating_sub(t.what_if_breaths),
        t.session_breaths,
        if t.censored > 0 {
            format!(
                "; the {} later stops could cost up to {:.1} min more",
                t.censored,
                t.extra_at_most_s / 60.0
            )
        } else {
            String::new()
        }
    );
    if r.is_what_if {
        println!("\nnote: {}", r.note);
    }
}

/// Run `hilbo replay`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let journal = Journal::open_read_only(&args.journal)
        .with_context(|| format!("opening {}", args.journal.display()))?;
    let what_if = args.rule.map(|rule| WhatIf {
        rule,
        threshold: args.threshold,
        adaptive: args.adaptive,
        adaptive_window: args.adaptive_window,
    });
    let report = replay_journal(&journal, what_if.as_ref())
        .with_context(|| format!("replaying {}", args.journal.display()))?;
    if args.json {
        print_json(&report)?;
    } else {
        print_report(&report);
    }
    Ok(())
}
