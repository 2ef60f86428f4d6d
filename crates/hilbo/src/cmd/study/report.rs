//! The report of `hilbo study`: the per-cell summaries, the `--json`
//! document and its Markdown tables.

use serde::Serialize;

use hilbo_sim::study::Described;

use super::SessionResult;
use super::priors::Contrast;

/// Per configuration and budget: the shares described.
#[derive(Debug, Clone, Serialize)]
pub struct CellSummary {
    /// Configuration label.
    pub config: String,
    /// Budget (min).
    pub budget_min: f64,
    /// Share of the achievable reduction (fractions).
    pub share: Option<Described>,
    /// Sessions whose recommendation is on a bound.
    pub on_bound: usize,
    /// Mean optimisation evaluations.
    pub mean_evaluations: f64,
    /// Mean over sessions of the best share among the measured settings
    /// (NaN when not known, as for `earlier-studies`): the gap to the
    /// share is what the recommendation loses, the gap to 1 what the
    /// search did not find.
    pub best_measured: f64,
    /// Mean over sessions of the prior's final weight (with a prior only).
    pub mean_prior_weight: Option<f64>,
    /// Paired difference to the first configuration (fractions).
    pub versus_first: Option<Described>,
}

/// Everything `--json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct StudyReport {
    /// The subset.
    pub subjects: String,
    /// The population (`main` or `confirmation`).
    pub population: String,
    /// Member indices, in order.
    pub members: Vec<usize>,
    /// Configuration labels, the first is the reference.
    pub configs: Vec<String>,
    /// Budgets (min).
    pub budgets: Vec<f64>,
    /// Whether the budgets are minutes of walking (exploration and
    /// optimisation) rather than of optimisation.
    #[serde(default)]
    pub walking: bool,
    /// Sessions per member, configuration and budget (a member's share is
    /// their mean).
    pub replicates: usize,
    /// The factor on every member's breath noise (1: as drawn).
    pub noise_scale: f64,
    /// Per configuration and budget.
    pub cells: Vec<CellSummary>,
    /// The `--contrast` differences.
    pub contrasts: Vec<Contrast>,
    /// Every session.
    pub sessions: Vec<SessionResult>,
}

fn pct(v: f64) -> String {
    format!("{:.1}", 100.0 * v)
}

fn pp(v: f64) -> String {
    format!("{:+.1}", 100.0 * v)
}

/// The header of a table with a column per budget.
fn budget_header(budgets: &[f64]) -> String {
    let mut s = String::from("| configuration |");
    for b in budgets {
        s.push_str(&format!(" {b} min |"));
    }
    s.push_str("\n|---|");
    for _ in budgets {
        s.push_str("---|");
    }
    s.push('\n');
    s
}

/// A paired difference as `mean [CI] / median [CI], better/worse`, in
/// percentage points.
fn difference(d: &Described) -> String {
    format!(
        "{} [{}, {}] / {} [{}, {}], {}/{}",
        pp(d.mean),
        pp(d.mean_ci.0),
        pp(d.mean_ci.1),
        pp(d.median),
        pp(d.median_ci.0),
        pp(d.median_ci.1),
        d.positive,
        d.negative
    )
}

/// The Markdown tables of a report.
pub fn markdown(r: &StudyReport) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "Share of the achievable reduction reached by the recommended setting, {} subjects ({}){}{}, mean / median [95 % bootstrap interval of the mean]\n\n",
        r.members.len(),
        if r.population == "main" {
            r.subjects.clone()
        } else {
            format!("{}, {} population", r.subjects, r.population)
        },
        if r.replicates > 1 {
            format!(", each the mean of {} sessions", r.replicates)
        } else {
            String::new()
        },
        if r.noise_scale == 1.0 {
            String::new()
        } else {
            format!(", breath noise x {}", r.noise_scale)
        }
    ));
    if r.walking {
        s.push_str(
            "Budgets are minutes of walking: exploration and optimisation together, the break not counted.\n\n",
        );
    }
    s.push_str(&budget_header(&r.budgets));
    let cell = |c: &str, b: f64| r.cells.iter().find(|x| x.config == c && x.budget_min == b);
    for c in &r.configs {
        s.push_str(&format!("| {c} |"));
        for b in &r.budgets {
            match cell(c, *b).and_then(|x| x.share.map(|d| (d, x))) {
                Some((d, x)) => s.push_str(&format!(
                    " {} / {} [{}, {}]; {} on a bound, {:.1} evals{}{} |",
                    pct(d.mean),
                    pct(d.median),
                    pct(d.mean_ci.0),
                    pct(d.mean_ci.1),
                    x.on_bound,
                    x.mean_evaluations,
                    if x.best_measured.is_finite() {
                        format!(", best measured {}", pct(x.best_measured))
                    } else {
                        String::new()
                    },
                    x.mean_prior_weight
                        .map(|w| format!(", prior weight {w:.2}"))
                        .unwrap_or_default()
                )),
                None => s.push_str(" - |"),
            }
        }
        s.push('\n');
    }
    if !r.contrasts.is_empty() {
        s.push_str("\nPaired differences across budgets (percentage points), mean [95 % CI] / median [95 % CI], better / worse subjects\n\n| contrast | difference |\n|---|---|\n");
        for c in &r.contrasts {
            let d = match c.difference {
                Some(d) => difference(&d),
                None => "-".into(),
            };
            s.push_str(&format!(
                "| {} at {} min - {} at {} min | {d} |\n",
                c.a.0, c.a.1, c.b.0, c.b.1
            ));
        }
    }
    if r.configs.len() > 1 {
        s.push_str(&format!(
            "\nPaired difference to {} (percentage points), mean [95 % CI] / median [95 % CI], better / worse subjects\n\n",
            r.configs[0]
        ));
        s.push_str(&budget_header(&r.budgets));
        for c in &r.configs[1..] {
            s.push_str(&format!("| {c} |"));
            for b in &r.budgets {
                match cell(c, *b).and_then(|x| x.versus_first) {
                    Some(d) => s.push_str(&format!(" {} |", difference(&d))),
                    None => s.push_str(" - |"),
                }
            }
            s.push('\n');
        }
    }
    s
}
