//! `hilbo estimate`: the metabolic cost estimator over recorded breaths
//! (thesis Figure 2.3).
//!
//! Reads a breath file (breaths CSV, COSMED Omnia xlsx or Parvo TrueOne CSV),
//! splits it into conditions at the markers, and runs one estimator over the
//! chosen condition (the last by default), with time measured from the
//! condition's first breath. Breaths that fail the quality checks are counted
//! by reason and skipped; they never stop the estimate. When the chosen
//! condition is not the first, the same estimator first runs over the
//! previous condition, and its final estimate is the start value `c0` of the
//! chosen one (as in a live session). `--tune` fits the UKF's measurement and
//! process noise to the other conditions of the file first, on at most
//! [`MAX_TUNE_BREATHS`] breaths (the conditions nearest the chosen one
//! first), so that its time is bounded whatever the file's length.
//!
//! The pipeline is [`hilbo_lab::breaths::estimate::estimate_file`] (the
//! tuning is its [`tune_on_others`](hilbo_lab::breaths::estimate::tune_on_others));
//! this module maps the arguments to its request, shows progress, prints and
//! plots.
//! The SVG plot (`plot`) stays here, not in the library: it is a front-end
//! concern. The file is read by [`hilbo_lab::breaths`], with the same
//! breath-line parser and rejection policy as `hilbo run --source file:`: a
//! row that cannot be read is skipped and reported (count, row number and
//! reason, on standard error, in the text output and in `--json` as
//! `malformed` and `malformed_rows`); a wrong header or missing column is an
//! error naming the file and the column.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::ValueEnum;
use hilbo_core::estimate::{EnergyPreset, MetabolicUkfConfig};
use hilbo_lab::breaths::estimate::{
    EstimateEvent, EstimateRequest, EstimatorChoice, MAX_TUNE_BREATHS, TracePoint, estimate_file,
};
use hilbo_lab::breaths::{BreathFormat, RejectedRow};
use serde::Serialize;

/// Which estimator to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EstimatorKind {
    /// The metabolic unscented Kalman filter (eq 2.1, 2.5).
    Ukf,
    /// The scalar Kalman filter (identity model, thesis 3.5).
    Kf,
    /// Fixed-tau least squares (Selinger & Donelan, 2014).
    LeastSquares,
    /// Mean of the last `--window` seconds.
    Window,
}

/// Input format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// Detect from the content.
    Auto,
    /// `time_s,vo2_ml_min,vco2_ml_min[,marker]`.
    Csv,
    /// COSMED Omnia xlsx export.
    Cosmed,
    /// Parvo TrueOne CSV export.
    Parvo,
    /// COSMED Omnia breath table as text (its real-time output).
    CosmedText,
}

/// Energy equation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum EnergyArg {
    /// Brockway (1987): 16.58 / 4.51 kJ/L.
    Brockway,
    /// Péronnet & Massicotte (1991): 16.89 / 4.84 kJ/L.
    PeronnetMassicotte,
    /// Weir (1949).
    Weir,
}

/// Arguments of `hilbo estimate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Breath file: breaths CSV (time_s,vo2_ml_min,vco2_ml_min[,marker]),
    /// COSMED Omnia xlsx or Parvo TrueOne CSV.
    pub breaths: PathBuf,
    /// Estimator.
    #[arg(long, value_enum, default_value_t = EstimatorKind::Ukf)]
    pub estimator: EstimatorKind,
    /// Condition to estimate: its 0-based index or its marker (default: the last).
    #[arg(long, value_name = "K")]
    pub condition: Option<String>,
    /// Fit the UKF's measurement and process noise to the other conditions
    /// of the file (one-step predictive likelihood) before estimating. It
    /// uses at most 10,000 accepted breaths, from the conditions nearest the
    /// chosen one, so it takes seconds whatever the file's length; a
    /// spinner on standard error shows it working.
    #[arg(long)]
    pub tune: bool,
    /// Write an SVG plot: breaths as power, the estimate with its 90 % band,
    /// and the variance.
    #[arg(long, value_name = "OUT.svg")]
    pub plot: Option<PathBuf>,
    /// Print one JSON document on stdout.
    #[arg(long)]
    pub json: bool,
    /// Input format.
    #[arg(long, value_enum, default_value_t = FormatArg::Auto)]
    pub format: FormatArg,
    /// Energy equation.
    #[arg(long, value_enum, default_value_t = EnergyArg::Brockway)]
    pub energy: EnergyArg,
    /// Normalise power by body mass (kg): the estimate is in W/kg.
    #[arg(long, value_name = "KG")]
    pub body_mass: Option<f64>,
    /// Fixed time constant of the least-squares baseline (s).
    #[arg(long, default_value_t = 42.0)]
    pub tau: f64,
    /// Window of the window-mean baseline (s).
    #[arg(long, default_value_t = 120.0)]
    pub window: f64,
}

#[derive(Debug, Serialize)]
struct Tuned {
    measurement_cv: f64,
    drift_cv_per_min: f64,
    log_likelihood: f64,
    default_log_likelihood: f64,
    recordings: usize,
    measurements: usize,
}

#[derive(Debug, Serialize)]
struct Output {
    file: String,
    condition: usize,
    marker: Option<String>,
    conditions: usize,
    estimator: &'static str,
    unit: &'static str,
    mean: f64,
    variance: f64,
    accepted: usize,
    rejected: std::collections::BTreeMap<String, usize>,
    gaps: usize,
    /// Rows of the file that could not be read as breaths (all conditions).
    malformed: usize,
    /// The first of them, with row number and reason.
    malformed_rows: Vec<RejectedRow>,
    #[serde(skip_serializing_if = "Option::is_none")]
    tuned: Option<Tuned>,
    trace: Vec<TracePoint>,
}

impl EstimatorKind {
    fn choice(self, args: &Args, ukf: MetabolicUkfConfig) -> EstimatorChoice {
        match self {
            EstimatorKind::Ukf => EstimatorChoice::Ukf(ukf),
            EstimatorKind::Kf => EstimatorChoice::Kf,
            EstimatorKind::LeastSquares => EstimatorChoice::LeastSquares { tau_s: args.tau },
            EstimatorKind::Window => EstimatorChoice::Window {
                window_s: args.window,
            },
        }
    }
}

/// Run `hilbo estimate`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let path = &args.breaths;
    let request = EstimateRequest {
        format: match args.format {
            FormatArg::Auto => None,
            FormatArg::Csv => Some(BreathFormat::Csv),
            FormatArg::Cosmed => Some(BreathFormat::CosmedXlsx),
            FormatArg::Parvo => Some(BreathFormat::ParvoCsv),
            FormatArg::CosmedText => Some(BreathFormat::CosmedText),
        },
        energy: match args.energy {
            EnergyArg::Brockway => EnergyPreset::Brockway,
            EnergyArg::PeronnetMassicotte => EnergyPreset::PeronnetMassicotte,
            EnergyArg::Weir => EnergyPreset::Weir,
        },
        body_mass_kg: args.body_mass,
        condition: args.condition.clone(),
        estimator: args.estimator.choice(&args, MetabolicUkfConfig::default()),
        tune_max_breaths: args.tune.then_some(MAX_TUNE_BREATHS),
    };
    let spinner = args.tune.then(indicatif::ProgressBar::new_spinner);
    let mut started = None;
    let outcome = estimate_file(path, &request, |event| match event {
        EstimateEvent::Read { malformed, rows } if malformed > 0 => {
            let first: Vec<String> = rows
                .iter()
                .take(3)
                .map(|r| format!("row {}: {}", r.row, r.reason))
                .collect();
            eprintln!(
                "hilbo estimate: {} row(s) of {} could not be read and were skipped ({}{})",
                malformed,
                path.display(),
                first.join("; "),
                if malformed > first.len() { "; ..." } else { "" }
            );
        }
        EstimateEvent::Read { .. } => {}
        EstimateEvent::TuneStart(plan) => {
            let Some(spinner) = &spinner else { return };
            spinner.set_message(format!(
                "tuning the UKF noise on {} breath(s) of {} condition(s){}",
                plan.breaths,
                plan.conditions,
                if plan.breaths < plan.available {
                    format!(
                        " (of {}; at most {} are used)",
                        plan.available, plan.max_breaths
                    )
                } else {
                    String::new()
                }
            ));
            spinner.enable_steady_tick(std::time::Duration::from_millis(120));
            started = Some(std::time::Instant::now());
        }
        EstimateEvent::Tuned(t) => {
            if let Some(spinner) = &spinner {
                spinner.finish_and_clear();
            }
            eprintln!(
                "hilbo estimate: tuned on {} breath(s) of {} condition(s) in {:.1} s",
                t.plan.breaths,
                t.result.recordings,
                started.map_or(0.0, |s| s.elapsed().as_secs_f64())
            );
        }
        _ => {}
    });
    if let Some(spinner) = &spinner {
        spinner.finish_and_clear();
    }
    let outcome = outcome?;
    let label = &outcome.label;
    let chosen = &outcome.samples;
    let last = *outcome.trace.last().expect("the trace is not empty");

    let out = Output {
        file: path.display().to_string(),
        condition: outcome.condition,
        marker: outcome.marker.clone(),
        conditions: outcome.conditions,
        estimator: outcome.estimator,
        unit: outcome.unit,
        mean: last.mean,
        variance: last.variance,
        accepted: chosen.report.accepted,
        rejected: chosen
            .report
            .rejected
            .iter()
            .map(|(r, n)| (r.as_str().to_owned(), *n))
            .collect(),
        gaps: chosen.report.gaps.len(),
        malformed: outcome.malformed,
        malformed_rows: outcome.malformed_rows.clone(),
        tuned: outcome.tuned.as_ref().map(|t| &t.result).map(|r| Tuned {
            measurement_cv: r.config.measurement_cv,
            drift_cv_per_min: r.config.drift_cv_per_min,
            log_likelihood: r.log_likelihood,
            default_log_likelihood: r.base_log_likelihood,
            recordings: r.recordings,
            measurements: r.measurements,
        }),
        trace: outcome.trace.clone(),
    };

    if let Some(plot) = &args.plot {
        plot::write_svg(
            plot,
            &chosen.samples,
            &out_trace(&out),
            &out_title(&out),
            out.unit,
        )
        .with_context(|| format!("writing the plot {}", plot.display()))?;
    }

    if args.json {
        crate::output::print_json(&out)?;
    } else {
        let sd = out.variance.sqrt();
        println!(
            "{}: {label} of {}, estimator {}",
            out.file, out.conditions, out.estimator
        );
        println!(
            "breaths: {} accepted, {} rejected{}",
            out.accepted,
            out.rejected.values().sum::<usize>(),
            if out.rejected.is_empty() {
                String::new()
            } else {
                format!(
                    " ({})",
                    out.rejected
                        .iter()
                        .map(|(r, n)| format!("{r}: {n}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            }
        );
        if out.gaps > 0 {
            println!("gaps longer than 30 s: {}", out.gaps);
        }
        if let Some(first) = out.malformed_rows.first() {
            println!(
                "rows not read: {} (first: row {}: {})",
                out.malformed, first.row, first.reason
            );
        }
        if let Some(t) = &out.tuned {
            println!(
                "tuned on {} condition(s): measurement_cv = {:.3}, drift_cv_per_min = {:.4}",
                t.recordings, t.measurement_cv, t.drift_cv_per_min
            );
        }
        println!(
            "estimate: {:.2} {u} (sd {:.2}, 90 % interval {:.2} .. {:.2} {u})",
            out.mean,
            sd,
            out.mean - 1.645 * sd,
            out.mean + 1.645 * sd,
            u = out.unit
        );
        if let Some(p) = &args.plot {
            println!("plot: {}", p.display());
        }
    }
    Ok(())
}

fn out_trace(out: &Output) -> Vec<(f64, f64, f64)> {
    out.trace
        .iter()
        .map(|p| (p.time_s, p.mean, p.variance))
        .collect()
}

fn out_title(out: &Output) -> String {
    let m = out
        .marker
        .as_deref()
        .map(|m| format!(" `{m}`"))
        .unwrap_or_default();
    format!(
        "{} - condition {}{m} - {} ({})",
        Path::new(&out.file)
            .file_name()
            .map(|f| f.to_string_lossy().into_owned())
            .unwrap_or_default(),
        out.condition,
        out.estimator,
        out.unit
    )
}

mod plot {
    //! The Figure 2.3 plot: breaths as power with the estimate and its 90 %
    //! band (top), the variance of the estimate on a log scale (bottom).

    use std::path::Path;

    use plotters::prelude::*;

    fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
        let (lo, hi) = values
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        if !lo.is_finite() {
            return (0.0, 1.0);
        }
        let pad = ((hi - lo) * 0.08).max(hi.abs() * 0.02).max(1e-9);
        (lo - pad, hi + pad)
    }

    /// Write the plot of `samples` `(t, power)` and `trace` `(t, mean,
    /// variance)` to `path`.
    pub fn write_svg(
        path: &Path,
        samples: &[(f64, f64)],
        trace: &[(f64, f64, f64)],
        title: &str,
        unit: &str,
    ) -> anyhow::Result<()> {
        let draw = |e: String| anyhow::anyhow!("plotting failed: {e}");
        let root = SVGBackend::new(path, (960, 720)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| draw(e.to_string()))?;
        let (top, bottom) = root.split_vertically(470);
        let t_max = samples
            .iter()
            .map(|s| s.0)
            .chain(trace.iter().map(|p| p.0))
            .fold(1.0_f64, f64::max);
        let (y0, y1) = range(samples.iter().map(|s| s.1).chain(trace.iter().map(|p| p.1)));
        let mut chart = ChartBuilder::on(&top)
            .caption(title, ("sans-serif", 20))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..t_max, y0..y1)
            .map_err(|e| draw(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("time since the parameter change (s)")
            .y_desc(format!("power ({unit})"))
            .draw()
            .map_err(|e| draw(e.to_string()))?;
        if !trace.is_empty() {
            let band: Vec<(f64, f64)> = trace
                .iter()
                .map(|p| (p.0, (p.1 + 1.645 * p.2.sqrt()).clamp(y0, y1)))
                .chain(
                    trace
                        .iter()
                        .rev()
                        .map(|p| (p.0, (p.1 - 1.645 * p.2.sqrt()).clamp(y0, y1))),
                )
                .collect();
            chart
                .draw_series(std::iter::once(Polygon::new(band, BLUE.mix(0.15).filled())))
                .map_err(|e| draw(e.to_string()))?
                .label("90 % interval")
                .legend(|(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 16, y + 5)], BLUE.mix(0.15).filled())
                });
        }
        chart
            .draw_series(
                samples
                    .iter()
                    .map(|&(t, p)| Circle::new((t, p), 3, BLACK.mix(0.45).filled())),
            )
            .map_err(|e| draw(e.to_string()))?
            .label("breaths")
            .legend(|(x, y)| Circle::new((x + 8, y), 3, BLACK.mix(0.45).filled()));
        chart
            .draw_series(LineSeries::new(
                trace.iter().map(|p| (p.0, p.1.clamp(y0, y1))),
                BLUE.stroke_width(2),
            ))
            .map_err(|e| draw(e.to_string()))?
            .label("estimate of c")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLUE.stroke_width(2)));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .draw()
            .map_err(|e| draw(e.to_string()))?;

        let vs: Vec<f64> = trace.iter().map(|p| p.2.max(1e-12)).collect();
        let v_lo = vs.iter().copied().fold(f64::INFINITY, f64::min);
        let v_hi = vs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (v_lo, v_hi) = if v_lo.is_finite() && v_hi > v_lo {
            (v_lo / 1.5, v_hi * 1.5)
        } else if v_lo.is_finite() {
            (v_lo / 2.0, v_lo * 2.0)
        } else {
            (1e-3, 1.0)
        };
        let mut vchart = ChartBuilder::on(&bottom)
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(64)
            .build_cartesian_2d(0.0..t_max, (v_lo..v_hi).log_scale())
            .map_err(|e| draw(e.to_string()))?;
        vchart
            .configure_mesh()
            .x_desc("time since the parameter change (s)")
            .y_desc("variance of c")
            .draw()
            .map_err(|e| draw(e.to_string()))?;
        vchart
            .draw_series(LineSeries::new(
                trace.iter().zip(&vs).map(|(p, v)| (p.0, *v)),
                RED.stroke_width(2),
            ))
            .map_err(|e| draw(e.to_string()))?;
        root.present().map_err(|e| draw(e.to_string()))?;
        Ok(())
    }
}
