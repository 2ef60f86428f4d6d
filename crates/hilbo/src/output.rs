//! Output helpers shared by the subcommands.

use hilbo_lab::engine::Summary;
use serde::Serialize;

/// Print `value` as one JSON document on stdout.
pub fn print_json<T: Serialize>(value: &T) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(value)?;
    println!("{text}");
    Ok(())
}

/// A setting as `[v1, v2, ..]` with two decimals (`zero assistance` when empty).
pub fn fmt_setting(x: &[f64]) -> String {
    if x.is_empty() {
        return "zero assistance".into();
    }
    let v: Vec<String> = x.iter().map(|v| format!("{v:.2}")).collect();
    format!("[{}]", v.join(", "))
}

/// Print a session summary under `heading` (`hilbo run`, `hilbo export`).
pub fn print_session_summary(heading: &str, s: &Summary) {
    println!("\n{heading}");
    if let (Some(x), Some(c)) = (&s.best_setting, &s.best_cost) {
        println!("  best setting    {}", fmt_setting(x));
        println!(
            "  estimated cost  {:.1} {} (95 % interval {:.1} to {:.1})",
            c.mean, s.unit, c.lower95, c.upper95
        );
    }
    if let Some(r) = &s.recommendation {
        println!("  chosen by       {}", r.reason);
    }
    if let (Some(b), Some(r)) = (&s.baseline_cost, s.reduction_pct) {
        println!(
            "  reduction       {r:.1} % against the baseline ({:.1} {})",
            b.mean, s.unit
        );
    }
    println!(
        "  time used       {:.1} min ({:.1} min optimising)",
        s.time_used_s / 60.0,
        s.optimisation_time_s / 60.0
    );
    if s.optimisation_evaluations as f64 == s.fixed_window_evaluations {
        println!(
            "  evaluations     {} ({} optimising; the fixed window stops none early)",
            s.evaluations, s.optimisation_evaluations
        );
    } else {
        println!(
            "  evaluations     {} ({} optimising; a fixed window would have completed {:.1}: {:.1} saved by stopping)",
            s.evaluations,
            s.optimisation_evaluations,
            s.fixed_window_evaluations,
            s.evaluations_saved
        );
    }
    if s.invalid_evaluations > 0 {
        println!(
            "  invalid         {} evaluation(s) marked invalid by the operator (kept in the journal, not in the model)",
            s.invalid_evaluations
        );
    }
    println!(
        "  breaths         {} accepted, {} rejected, {} malformed lines; {} alarms",
        s.breaths_accepted, s.breaths_rejected, s.malformed, s.alarms
    );
    if let Some(t) = hilbo_lab::export::validation_table(s) {
        println!("\nvalidation (thesis Table 4.2)");
        print!("{t}");
    }
}
