//! The report of a sweep folder: merged results, the Appendix D figures and
//! a summary table.
//!
//! All run files of the folder (from any number of shards written into it)
//! are read and merged per configuration:
//!
//! - the regret curve: the mean of `y_t` (eq 3.10) over trials after each
//!   measurement after exploration, with its standard error
//!   `s / sqrt(n)`;
//! - per configuration: the final regret, the number of evaluations
//!   completed after exploration and the mean evaluation length, each as a
//!   mean with a 95 % confidence interval `mean +- t_{0.975, n-1} s / sqrt(n)`
//!   (Student's t from statrs).
//!
//! The figures follow Appendix D: one per function (and per variant, for
//! grids that vary exploration or `N`), a panel per `P_w` (rows) and rule
//! (columns), one line per threshold with a standard-error band, drawn with
//! plotters as SVG and PNG.
//!
//! # References
//! - C. Liu (2018), thesis, 3.5 and Appendix D.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;
use serde::Serialize;
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::simulate::{PwLevel, SimulationParams, Threshold};
use crate::sweep::{Grid, RunKey, SweepError, read_manifest, run_path, write_atomic};

/// Why a report could not be made.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ReportError {
    /// The folder is not a usable sweep folder.
    #[error(transparent)]
    Sweep(#[from] SweepError),
    /// A run file that cannot be parsed.
    #[error("{path}, line {line}: {message}")]
    BadRunFile {
        /// The file.
        path: PathBuf,
        /// The line (1-based).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// No run has finished yet.
    #[error("{0} holds no finished runs yet")]
    NoRuns(PathBuf),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A figure could not be drawn.
    #[error("figure {path}: {message}")]
    Plot {
        /// The figure's path.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

/// The summary of one run file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// `y_t` after each measurement after exploration.
    pub regret: Vec<f64>,
    /// Evaluations after exploration (including one cut off by the budget).
    pub evaluations: usize,
    /// Evaluations that ended by the rule or at `N` (not cut off).
    pub completed: usize,
}

impl RunSummary {
    /// `y_t` at the end of the budget.
    pub fn final_regret(&self) -> f64 {
        self.regret.last().copied().unwrap_or(f64::NAN)
    }

    /// Mean evaluation length after exploration.
    pub fn mean_length(&self) -> f64 {
        self.regret.len() as f64 / self.evaluations.max(1) as f64
    }
}

/// Parse a run file written by [`crate::simulate::trial_csv`].
///
/// # Errors
/// [`ReportError::Io`] or [`ReportError::BadRunFile`].
pub fn read_run(path: &Path) -> Result<RunSummary, ReportError> {
    let text = fs::read_to_string(path).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    parse_run(&text).map_err(|(line, message)| ReportError::BadRunFile {
        path: path.to_path_buf(),
        line,
        message,
    })
}

/// The header of a run file.
const RUN_HEADER: [&str; 5] = ["measurement", "y", "evaluation", "step", "end"];

fn parse_run(text: &str) -> Result<RunSummary, (usize, String)> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text.as_bytes());
    let mut records = reader.records();
    // The line a record starts on (1-based), or `after` for an error
    // without a position.
    let line_of = |p: Option<&csv::Position>, after: usize| p.map_or(after, |p| p.line() as usize);
    let bad = |e: csv::Error, after: usize| (line_of(e.position(), after), e.to_string());
    match records.next() {
        Some(Ok(h)) if h.iter().eq(RUN_HEADER) => {}
        Some(Ok(h)) => {
            return Err((
                line_of(h.position(), 1),
                format!(
                    "unexpected header {:?}, expected {:?}",
                    h.iter().collect::<Vec<_>>().join(","),
                    RUN_HEADER.join(",")
                ),
            ));
        }
        Some(Err(e)) => return Err(bad(e, 1)),
        None => {
            return Err((
                1,
                format!("empty file, expected header {:?}", RUN_HEADER.join(",")),
            ));
        }
    }
    let mut regret = Vec::new();
    let (mut evaluations, mut completed) = (0, 0);
    let mut last = 1;
    for record in records {
        let fields = record.map_err(|e| bad(e, last + 1))?;
        let line = line_of(fields.position(), last + 1);
        last = line;
        if fields.len() != 5 {
            return Err((line, format!("expected 5 fields, got {}", fields.len())));
        }
        let y: f64 = fields[1]
            .parse()
            .map_err(|_| (line, format!("y = `{}` is not a number", &fields[1])))?;
        let e: usize = fields[2].parse().map_err(|_| {
            (
                line,
                format!("evaluation = `{}` is not a count", &fields[2]),
            )
        })?;
        regret.push(y);
        evaluations = evaluations.max(e);
        if matches!(&fields[4], "rule" | "full") {
            completed += 1;
        }
    }
    Ok(RunSummary {
        regret,
        evaluations,
        completed,
    })
}

/// A mean with a 95 % confidence interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Interval {
    /// The mean.
    pub mean: f64,
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

/// Mean and standard error of `x` (standard error 0 for one value).
pub fn mean_se(x: &[f64]) -> (f64, f64) {
    let n = x.len() as f64;
    if x.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let mean = x.iter().sum::<f64>() / n;
    if x.len() < 2 {
        return (mean, 0.0);
    }
    let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// The mean of `x` with a 95 % Student-t interval (zero width for one
/// value).
pub fn interval(x: &[f64]) -> Interval {
    let (mean, se) = mean_se(x);
    let t = if x.len() >= 2 {
        StudentsT::new(0.0, 1.0, (x.len() - 1) as f64)
            .map(|d| d.inverse_cdf(0.975))
            .unwrap_or(1.96)
    } else {
        0.0
    };
    Interval {
        mean,
        lo: mean - t * se,
        hi: mean + t * se,
    }
}

/// The merged results of one configuration.
#[derive(Debug, Clone, Serialize)]
pub struct ConfigReport {
    /// The configuration's id.
    pub id: String,
    /// Its settings.
    pub params: SimulationParams,
    /// Trials found.
    pub trials: usize,
    /// Mean `y_t` per measurement after exploration.
    pub curve_mean: Vec<f64>,
    /// Its standard error.
    pub curve_se: Vec<f64>,
    /// Final regret.
    pub final_regret: Interval,
    /// Evaluations completed after exploration (not cut off by the budget).
    pub evaluations: Interval,
    /// Mean evaluation length.
    pub mean_length: Interval,
}

/// The merged results of a sweep folder.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// The grid's manifest.
    pub grid: Grid,
    /// Runs found.
    pub runs_found: usize,
    /// Runs of the grid.
    pub runs_expected: usize,
    /// Per configuration with at least one finished run, in grid order.
    pub configs: Vec<ConfigReport>,
}

/// Read and merge all finished runs of the sweep folder `dir`.
///
/// # Errors
/// [`ReportError::Sweep`] (no or bad manifest), [`ReportError::NoRuns`],
/// or a run file that cannot be read.
pub fn load(dir: &Path) -> Result<Report, ReportError> {
    let grid = read_manifest(dir)?;
    let mut configs = Vec::new();
    let mut found = 0;
    for (ci, params) in grid.configs.iter().enumerate() {
        let mut runs = Vec::new();
        for trial in 0..grid.trials {
            let path = run_path(dir, &grid, RunKey { config: ci, trial });
            if path.exists() {
                runs.push(read_run(&path)?);
            }
        }
        if runs.is_empty() {
            continue;
        }
        found += runs.len();
        let len = runs.iter().map(|r| r.regret.len()).min().unwrap_or(0);
        let mut curve_mean = Vec::with_capacity(len);
        let mut curve_se = Vec::with_capacity(len);
        let mut column = Vec::with_capacity(runs.len());
        for k in 0..len {
            column.clear();
            column.extend(runs.iter().map(|r| r.regret[k]));
            let (m, se) = mean_se(&column);
            curve_mean.push(m);
            curve_se.push(se);
        }
        let finals: Vec<f64> = runs.iter().map(RunSummary::final_regret).collect();
        let evals: Vec<f64> = runs.iter().map(|r| r.completed as f64).collect();
        let lengths: Vec<f64> = runs.iter().map(RunSummary::mean_length).collect();
        configs.push(ConfigReport {
            id: params.id(),
            params: params.clone(),
            trials: runs.len(),
            curve_mean,
            curve_se,
            final_regret: interval(&finals),
            evaluations: interval(&evals),
            mean_length: interval(&lengths),
        });
    }
    if found == 0 {
        return Err(ReportError::NoRuns(dir.to_path_buf()));
    }
    Ok(Report {
        runs_expected: grid.runs().len(),
        grid,
        runs_found: found,
        configs,
    })
}

fn f4(x: f64) -> String {
    format!("{x:.4}")
}

/// `rows` as CSV: comma-separated, `\n`-terminated, a field quoted only
/// when it holds a comma, quote or line break (none of the fields written
/// here do, so the output is the plain join of the fields).
fn to_csv(rows: impl IntoIterator<Item = Vec<String>>) -> String {
    let mut w = csv::WriterBuilder::new()
        .quote_style(csv::QuoteStyle::Necessary)
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    for row in rows {
        w.write_record(&row)
            .expect("writing CSV into memory cannot fail");
    }
    let bytes = w
        .into_inner()
        .expect("flushing CSV into memory cannot fail");
    String::from_utf8(bytes).expect("CSV of strings is UTF-8")
}

fn header(names: &[&str]) -> Vec<String> {
    names.iter().map(|n| n.to_string()).collect()
}

/// The summary table as CSV, one row per configuration.
pub fn summary_csv(report: &Report) -> String {
    let head = header(&[
        "id",
        "function",
        "rule",
        "threshold",
        "pw",
        "exploration",
        "max_measurements",
        "trials",
        "final_regret_mean",
        "final_regret_lo",
        "final_regret_hi",
        "evaluations_mean",
        "evaluations_lo",
        "evaluations_hi",
        "eval_length_mean",
        "eval_length_lo",
        "eval_length_hi",
    ]);
    let rows = report.configs.iter().map(|c| {
        let p = &c.params;
        vec![
            c.id.clone(),
            p.function.name().to_string(),
            p.rule.name().to_string(),
            p.threshold.label(),
            p.pw.name().to_string(),
            p.exploration.to_string(),
            p.max_measurements.to_string(),
            c.trials.to_string(),
            f4(c.final_regret.mean),
            f4(c.final_regret.lo),
            f4(c.final_regret.hi),
            f4(c.evaluations.mean),
            f4(c.evaluations.lo),
            f4(c.evaluations.hi),
            f4(c.mean_length.mean),
            f4(c.mean_length.lo),
            f4(c.mean_length.hi),
        ]
    });
    to_csv(std::iter::once(head).chain(rows))
}

/// The merged mean curves as CSV: `id,measurement,mean,se`.
pub fn curves_csv(report: &Report) -> String {
    let head = header(&["id", "measurement", "mean", "se"]);
    let rows = report.configs.iter().flat_map(|c| {
        c.curve_mean
            .iter()
            .zip(&c.curve_se)
            .enumerate()
            .map(|(k, (m, s))| {
                vec![
                    c.id.clone(),
                    (k + 1).to_string(),
                    format!("{m:?}"),
                    format!("{s:?}"),
                ]
            })
    });
    to_csv(std::iter::once(head).chain(rows))
}

/// The summary table as Markdown, a section per function and variant.
pub fn summary_markdown(report: &Report) -> String {
    let mut out = format!(
        "# Simulation summary\n\n{} ({} of {} runs found). Final regret `y_T` (eq 3.10), \
evaluations completed after exploration and mean evaluation length (measurements), \
each as the mean [95 % interval] over trials.\n",
        report.grid.describe(),
        report.runs_found,
        report.runs_expected
    );
    for (group, members) in groups(report) {
        let _ = write!(
            out,
            "\n## {group}\n\n| rule | T | P_w | trials | final regret | evaluations | eval length |\n|---|---|---|---|---|---|---|\n"
        );
        for c in members {
            let iv =
                |i: &Interval, d: usize| format!("{:.d$} [{:.d$}, {:.d$}]", i.mean, i.lo, i.hi);
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} | {} |",
                c.params.rule.name(),
                c.params.threshold.label(),
                c.params.pw.name(),
                c.trials,
                iv(&c.final_regret, 3),
                iv(&c.evaluations, 1),
                iv(&c.mean_length, 1),
            );
        }
    }
    out
}

/// Configurations grouped by function and variant (one figure each), in
/// grid order.
fn groups(report: &Report) -> Vec<(String, Vec<&ConfigReport>)> {
    let mut order: Vec<String> = Vec::new();
    let mut map: BTreeMap<String, Vec<&ConfigReport>> = BTreeMap::new();
    for c in &report.configs {
        let key = format!("{}{}", c.params.function.name(), c.params.variant());
        if !map.contains_key(&key) {
            order.push(key.clone());
        }
        map.entry(key).or_default().push(c);
    }
    order
        .into_iter()
        .map(|k| {
            let v = map.remove(&k).unwrap_or_default();
            (k, v)
        })
        .collect()
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

fn pw_label(pw: PwLevel) -> &'static str {
    match pw {
        PwLevel::Under => "P_w = var/10",
        PwLevel::Exact => "P_w = var",
        PwLevel::Over => "P_w = 10 var",
    }
}

fn threshold_order(t: &Threshold) -> f64 {
    match t {
        Threshold::Value(v) => *v,
        Threshold::Adaptive => f64::INFINITY,
    }
}

fn draw_group<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    title: &str,
    members: &[&ConfigReport],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut pws: Vec<PwLevel> = members.iter().map(|c| c.params.pw).collect();
    pws.sort_by_key(|p| PwLevel::ALL.iter().position(|q| q == p));
    pws.dedup();
    let mut rules: Vec<_> = members.iter().map(|c| c.params.rule).collect();
    rules.sort_by_key(|r| r.name());
    rules.dedup();
    let mut thresholds: Vec<Threshold> = members.iter().map(|c| c.params.threshold).collect();
    thresholds.sort_by(|a, b| threshold_order(a).total_cmp(&threshold_order(b)));
    thresholds.dedup();
    let root = root
        .titled(title, ("sans-serif", 22))
        .map_err(|e| e.to_string())?;
    let panels = root.split_evenly((pws.len(), rules.len()));
    for (pi, pw) in pws.iter().enumerate() {
        for (ri, rule) in rules.iter().enumerate() {
            let area = &panels[pi * rules.len() + ri];
            let in_panel: Vec<&&ConfigReport> = members
                .iter()
                .filter(|c| c.params.pw == *pw && c.params.rule == *rule)
                .collect();
            let xmax = in_panel
                .iter()
                .map(|c| c.curve_mean.len())
                .max()
                .unwrap_or(1)
                .max(1) as f64;
            let ymax = in_panel
                .iter()
                .flat_map(|c| c.curve_mean.iter().zip(&c.curve_se).map(|(m, s)| m + s))
                .filter(|v| v.is_finite())
                .fold(1.0f64, f64::max)
                * 1.05;
            let mut chart = ChartBuilder::on(area)
                .caption(
                    format!("{} | {}", rule.name(), pw_label(*pw)),
                    ("sans-serif", 15),
                )
                .margin(8)
                .x_label_area_size(32)
                .y_label_area_size(44)
                .build_cartesian_2d(0f64..xmax, 0f64..ymax)
                .map_err(|e| e.to_string())?;
            chart
                .configure_mesh()
                .x_desc("measurements after exploration")
                .y_desc("y_t")
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(|e| e.to_string())?;
            for c in in_panel {
                let ti = thresholds
                    .iter()
                    .position(|t| *t == c.params.threshold)
                    .unwrap_or(0);
                let color = PALETTE[ti % PALETTE.len()];
                let upper = c
                    .curve_mean
                    .iter()
                    .zip(&c.curve_se)
                    .enumerate()
                    .map(|(k, (m, s))| ((k + 1) as f64, m + s));
                let lower: Vec<(f64, f64)> = c
                    .curve_mean
                    .iter()
                    .zip(&c.curve_se)
                    .enumerate()
                    .map(|(k, (m, s))| ((k + 1) as f64, (m - s).max(0.0)))
                    .collect();
                let band: Vec<(f64, f64)> = upper.chain(lower.into_iter().rev()).collect();
                chart
                    .draw_series(std::iter::once(Polygon::new(band, color.mix(0.18))))
                    .map_err(|e| e.to_string())?;
                let label = match c.params.rule {
                    hilbo_core::stopping::RuleKind::Fixed => "fixed window".to_string(),
                    _ => format!("T = {}", c.params.threshold.label()),
                };
                chart
                    .draw_series(LineSeries::new(
                        c.curve_mean
                            .iter()
                            .enumerate()
                            .map(|(k, m)| ((k + 1) as f64, *m)),
                        color.stroke_width(2),
                    ))
                    .map_err(|e| e.to_string())?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .label_font(("sans-serif", 12))
                .border_style(BLACK)
                .background_style(WHITE.mix(0.85))
                .draw()
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}

/// Which image formats to draw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Formats {
    /// SVG figures.
    pub svg: bool,
    /// PNG figures (need the system's fonts).
    pub png: bool,
}

/// The files a report wrote.
#[derive(Debug, Clone, Serialize)]
pub struct Written {
    /// `summary.md`.
    pub summary_markdown: PathBuf,
    /// `summary.csv`.
    pub summary_csv: PathBuf,
    /// `curves.csv`.
    pub curves_csv: PathBuf,
    /// The figures.
    pub figures: Vec<PathBuf>,
}

/// Write the report of `report` into `out`: `summary.md`, `summary.csv`,
/// `curves.csv` and one figure per function and variant,
/// `regret_<group>.svg` / `.png`.
///
/// # Errors
/// [`ReportError::Io`] or [`ReportError::Plot`].
pub fn write_report(report: &Report, out: &Path, formats: Formats) -> Result<Written, ReportError> {
    let w = |name: &str, text: String| -> Result<PathBuf, ReportError> {
        let path = out.join(name);
        write_atomic(&path, text.as_bytes())?;
        Ok(path)
    };
    let written_md = w("summary.md", summary_markdown(report))?;
    let written_csv = w("summary.csv", summary_csv(report))?;
    let written_curves = w("curves.csv", curves_csv(report))?;
    let mut figures = Vec::new();
    for (group, members) in groups(report) {
        let mut rules: Vec<_> = members.iter().map(|c| c.params.rule).collect();
        rules.dedup();
        let mut pws: Vec<_> = members.iter().map(|c| c.params.pw).collect();
        pws.sort_by_key(|p| p.name());
        pws.dedup();
        let cols = rules.len().clamp(1, 3) as u32;
        let size = (520 * cols, 60 + 340 * pws.len().max(1) as u32);
        let title = format!("{group}: y_t (mean +- s.e.)");
        if formats.svg {
            let path = out.join(format!("regret_{group}.svg"));
            let root = SVGBackend::new(&path, size).into_drawing_area();
            draw_group(root, &title, &members).map_err(|message| ReportError::Plot {
                path: path.clone(),
                message,
            })?;
            figures.push(path);
        }
        if formats.png {
            let path = out.join(format!("regret_{group}.png"));
            let root = BitMapBackend::new(&path, size).into_drawing_area();
            draw_group(root, &title, &members).map_err(|message| ReportError::Plot {
                path: path.clone(),
                message,
            })?;
            figures.push(path);
        }
    }
    Ok(Written {
        summary_markdown: written_md,
        summary_csv: written_csv,
        curves_csv: written_curves,
        figures,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_by_hand() {
        let (m, se) = mean_se(&[1.0, 2.0, 3.0]);
        assert!((m - 2.0).abs() < 1e-12);
        assert!((se - (1.0f64 / 3.0).sqrt()).abs() < 1e-12);
        // t_{0.975, 2} = 4.302653.
        let i = interval(&[1.0, 2.0, 3.0]);
        assert!((i.hi - 2.0 - 4.302_653 * se).abs() < 1e-5);
        let one = interval(&[0.5]);
        assert_eq!((one.lo, one.hi), (0.5, 0.5));
    }

    #[test]
    fn parses_run_files() {
        let text =
            "measurement,y,evaluation,step,end\n1,1.0,1,1,\n2,0.5,1,2,rule\n3,0.5,2,1,budget\n";
        let r = parse_run(text).unwrap();
        assert_eq!(r.regret, vec![1.0, 0.5, 0.5]);
        assert_eq!((r.evaluations, r.completed), (2, 1));
        assert!((r.mean_length() - 1.5).abs() < 1e-12);
        assert!(parse_run("nope\n").is_err());
        assert!(parse_run("measurement,y,evaluation,step,end\n1,x,1,1,\n").is_err());
    }

    #[test]
    fn run_file_errors_name_the_line() {
        let head = "measurement,y,evaluation,step,end\n";
        let (line, m) = parse_run(&format!("{head}1,1.0,1,1,\n2,0.5,1\n")).unwrap_err();
        assert_eq!(line, 3, "{m}");
        assert!(m.contains("expected 5 fields, got 3"), "{m}");
        let (line, m) = parse_run(&format!("{head}1,1.0,x,1,\n")).unwrap_err();
        assert_eq!(line, 2, "{m}");
        assert!(m.contains("evaluation = `x`"), "{m}");
        let (line, m) = parse_run("").unwrap_err();
        assert_eq!(line, 1, "{m}");
        let (line, m) = parse_run("measurement,y,evaluation,step\n").unwrap_err();
        assert_eq!(line, 1, "{m}");
        assert!(m.contains("unexpected header"), "{m}");
        // An unclosed quote swallows the rest of the file into one field.
        let (line, m) = parse_run(&format!("{head}1,\"1.0,1,1,\n2,0.5,1,2,\n")).unwrap_err();
        assert_eq!(line, 2, "{m}");
    }

    /// The exact bytes of [`crate::simulate::trial_csv`], and that they
    /// parse back.
    #[test]
    fn trial_csv_bytes() {
        use crate::simulate::{EvaluationRecord, TrialResult, trial_csv};
        use hilbo_core::stopping::StopReason;
        let ev = |length, end| EvaluationRecord {
            x: vec![0.0],
            length,
            end,
            mean: 0.0,
            variance: 1.0,
        };
        let r = TrialResult {
            trial: 0,
            regret: vec![1.0, 0.5, 0.1 + 0.2, 1e-7],
            evaluations: vec![
                ev(2, StopReason::ThresholdCrossed),
                ev(1, StopReason::MaximumLength),
                ev(2, StopReason::Budget),
            ],
            initial_gap: 1.0,
            adaptive_thresholds: None,
        };
        let text = trial_csv(&r);
        assert_eq!(
            text,
            "measurement,y,evaluation,step,end\n1,1.0,1,1,\n2,0.5,1,2,rule\n\
3,0.30000000000000004,2,1,full\n4,1e-7,3,1,\n5,NaN,3,2,budget\n"
        );
        let back = parse_run(&text).unwrap();
        assert_eq!((back.evaluations, back.completed), (3, 2));
        assert_eq!(back.regret.len(), 5);
        assert_eq!(
            trial_csv(&TrialResult {
                evaluations: vec![],
                ..r
            }),
            "measurement,y,evaluation,step,end\n"
        );
    }

    fn small_report() -> Report {
        use crate::sweep::GridName;
        let grid = Grid::new(GridName::Smoke, 2, 0, 1).unwrap();
        let iv = |mean: f64, lo: f64, hi: f64| Interval { mean, lo, hi };
        let configs = grid.configs[..2]
            .iter()
            .enumerate()
            .map(|(i, p)| ConfigReport {
                id: p.id(),
                params: p.clone(),
                trials: i + 1,
                curve_mean: vec![1.0, 0.1 + 0.2, 1e-7][i..].to_vec(),
                curve_se: vec![0.0, 0.125, f64::NAN][i..].to_vec(),
                final_regret: iv(0.123_456, 0.1, 2.0 / 3.0),
                evaluations: iv(12.0, f64::NAN, -1.5),
                mean_length: iv(3.333_33, 3.0, 1e6),
            })
            .collect();
        Report {
            runs_found: 3,
            runs_expected: grid.runs().len(),
            grid,
            configs,
        }
    }

    /// The exact bytes of [`summary_csv`] and [`curves_csv`].
    #[test]
    fn report_csv_bytes() {
        let r = small_report();
        let (a, b) = (&r.configs[0].params, &r.configs[1].params);
        let row = |id: &str, p: &SimulationParams, trials: usize| {
            format!(
                "{id},{},{},{},{},{},{},{trials},0.1235,0.1000,0.6667,12.0000,NaN,-1.5000,3.3333,3.0000,1000000.0000\n",
                p.function.name(),
                p.rule.name(),
                p.threshold.label(),
                p.pw.name(),
                p.exploration,
                p.max_measurements,
            )
        };
        assert_eq!(
            summary_csv(&r),
            format!(
                "id,function,rule,threshold,pw,exploration,max_measurements,trials,\
final_regret_mean,final_regret_lo,final_regret_hi,\
evaluations_mean,evaluations_lo,evaluations_hi,\
eval_length_mean,eval_length_lo,eval_length_hi\n{}{}",
                row(&a.id(), a, 1),
                row(&b.id(), b, 2)
            )
        );
        let (ia, ib) = (a.id(), b.id());
        assert_eq!(
            curves_csv(&r),
            format!(
                "id,measurement,mean,se\n{ia},1,1.0,0.0\n{ia},2,0.30000000000000004,0.125\n\
{ia},3,1e-7,NaN\n{ib},1,0.30000000000000004,0.125\n{ib},2,1e-7,NaN\n"
            )
        );
    }
}
