//! The estimate of one condition of a recording (thesis Figure 2.3): what
//! `hilbo estimate` computes, as a library.
//!
//! A recording is split into conditions at its markers
//! ([`super::split_conditions`]); each condition's breaths pass the breath
//! filter and become power samples `(t since the condition's first breath,
//! W)` by the energy equation ([`ConditionSamples`]). One estimator
//! ([`EstimatorChoice`]) runs over the chosen condition. When the chosen
//! condition is not the first, the same estimator first runs over the
//! previous condition, and its final estimate is the start value `c0` of
//! the chosen one, as in a live session. [`tune_on_others`] fits the UKF's
//! measurement and process noise to the other conditions first (by the
//! one-step predictive likelihood, [`hilbo_core::estimate::tune()`]), on at
//! most a bounded number of breaths ([`MAX_TUNE_BREATHS`] in `hilbo
//! estimate`; the conditions nearest the chosen one first), so that its time
//! is bounded whatever the recording's length.

use hilbo_core::Estimate;
use hilbo_core::estimate::tune::TuneResult;
use hilbo_core::estimate::{
    BreathFilter, BreathFilterConfig, EnergyEquation, EnergyPreset, Estimator, EstimatorError,
    FixedTauLeastSquares, LeastSquaresConfig, MetabolicUkf, MetabolicUkfConfig, QualityReport,
    Recording, ScalarKalman, ScalarKalmanConfig, TuneConfig, WindowMean, WindowMeanConfig, tune,
};
use std::path::Path;

use serde::Serialize;

use super::{BreathFormat, BreathsError, Condition, RejectedRow, read_breaths, split_conditions};

/// Why a condition could not be estimated.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ConditionError {
    /// A condition index or marker that is not in the recording.
    #[error("{0}")]
    NoSuchCondition(String),
    /// An estimator's configuration is invalid.
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
    /// The estimator failed on a sample.
    #[error("estimator failed at t = {time_s} s: {source}")]
    Failed {
        /// The sample's time (s since the condition's start).
        time_s: f64,
        /// The cause.
        source: EstimatorError,
    },
    /// Tuning failed, e.g. no other condition has enough usable breaths (the
    /// tuner's error, shown as is).
    #[error(transparent)]
    Tune(EstimatorError),
}

/// The accepted samples of a condition and the breath filter's report.
#[derive(Debug, Clone)]
pub struct ConditionSamples {
    /// `(t since the condition's first breath, power)` of each accepted
    /// breath.
    pub samples: Vec<(f64, f64)>,
    /// Accepted, rejected by reason, gaps.
    pub report: QualityReport,
}

impl ConditionSamples {
    /// Filter `condition`'s breaths and convert them to power.
    ///
    /// # Errors
    /// [`ConditionError::Estimator`] if the default breath filter is
    /// invalid (it is not).
    pub fn new(condition: &Condition, energy: &EnergyEquation) -> Result<Self, ConditionError> {
        let mut filter = BreathFilter::new(BreathFilterConfig::default())?;
        let mut samples = Vec::new();
        let mut origin = condition.start_s().filter(|t| t.is_finite());
        for b in &condition.breaths {
            if filter.check(b).is_accepted() {
                let t0 = *origin.get_or_insert(b.time_s);
                let t = (b.time_s - t0).max(0.0);
                samples.push((t, energy.power(b.vo2_ml_min, b.vco2_ml_min)));
            }
        }
        Ok(Self {
            samples,
            report: filter.report().clone(),
        })
    }
}

/// The condition a selector names: an index, a marker, or the last one.
///
/// # Errors
/// [`ConditionError::NoSuchCondition`] naming what exists.
pub fn select_condition(
    conditions: &[Condition],
    which: Option<&str>,
) -> Result<usize, ConditionError> {
    let n = conditions.len();
    if n == 0 {
        return Err(ConditionError::NoSuchCondition("no breaths".into()));
    }
    let Some(k) = which else {
        return Ok(n - 1);
    };
    if let Ok(i) = k.parse::<usize>() {
        if i < n {
            return Ok(i);
        }
        return Err(ConditionError::NoSuchCondition(format!(
            "condition {i} does not exist: the file has {n} condition(s), 0..={}",
            n - 1
        )));
    }
    conditions
        .iter()
        .position(|c| c.marker.as_deref() == Some(k))
        .ok_or_else(|| {
            let markers: Vec<String> = conditions
                .iter()
                .map(|c| c.marker.clone().unwrap_or_else(|| "(none)".into()))
                .collect();
            ConditionError::NoSuchCondition(format!(
                "no condition with marker `{k}` (markers: {})",
                markers.join(", ")
            ))
        })
}

/// The estimator to run over a condition.
#[derive(Debug, Clone, Copy, PartialEq)]
#[non_exhaustive]
pub enum EstimatorChoice {
    /// The metabolic unscented Kalman filter (eq 2.1, 2.5).
    Ukf(MetabolicUkfConfig),
    /// The scalar Kalman filter of the simulations (thesis 3.5), scaled to
    /// the level of the data.
    Kf,
    /// Fixed-tau least squares (Selinger & Donelan, 2014).
    LeastSquares {
        /// The time constant (s).
        tau_s: f64,
    },
    /// Mean of the last `window_s` seconds.
    Window {
        /// The window (s).
        window_s: f64,
    },
}

impl EstimatorChoice {
    /// The estimator, with the scale-dependent defaults of the scalar KF
    /// following the level `level` (W).
    ///
    /// # Errors
    /// [`ConditionError::Estimator`] for an invalid configuration.
    pub fn build(&self, level: f64) -> Result<Box<dyn Estimator>, ConditionError> {
        Ok(match *self {
            EstimatorChoice::Ukf(config) => Box::new(MetabolicUkf::new(config)?),
            EstimatorChoice::Kf => {
                // The simulations' setting (thesis 3.5) with the function's
                // (mean, variance) replaced by the level and (30 % of it)^2,
                // and P_w the breath noise (15 % of the level)^2.
                let var = (0.3 * level).powi(2);
                Box::new(ScalarKalman::new(ScalarKalmanConfig {
                    prior_mean: level,
                    prior_variance: var,
                    measurement_variance: (0.15 * level).powi(2),
                    process_variance: var / 100.0,
                })?)
            }
            EstimatorChoice::LeastSquares { tau_s } => {
                Box::new(FixedTauLeastSquares::new(LeastSquaresConfig { tau_s })?)
            }
            EstimatorChoice::Window { window_s } => {
                Box::new(WindowMean::new(WindowMeanConfig { window_s })?)
            }
        })
    }
}

/// One estimate of the trace.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TracePoint {
    /// Time since the condition's start (s).
    pub time_s: f64,
    /// The estimate's mean (W).
    pub mean: f64,
    /// Its variance (W²).
    pub variance: f64,
}

/// Run `est` over `samples` from `previous` (or its prior); the trace of
/// estimates (samples before the estimator has enough data give none).
///
/// # Errors
/// [`ConditionError::Failed`] with the sample's time.
pub fn run_over(
    est: &mut dyn Estimator,
    samples: &[(f64, f64)],
    previous: Option<Estimate>,
) -> Result<Vec<TracePoint>, ConditionError> {
    match previous {
        Some(p) => est.reset_from(p),
        None => est.reset(),
    }
    let mut trace = Vec::with_capacity(samples.len());
    for &(t, z) in samples {
        match est.update(t, z) {
            Ok(e) => trace.push(TracePoint {
                time_s: t,
                mean: e.mean(),
                variance: e.variance(),
            }),
            Err(EstimatorError::NotEnoughData { .. }) => {}
            Err(source) => return Err(ConditionError::Failed { time_s: t, source }),
        }
    }
    Ok(trace)
}

/// The recordings tuning fits to: the conditions other than `k`, nearest
/// first (`k - 1`, `k + 1`, `k - 2`, ...), until `max` breaths; the last
/// one taken is cut to fit (its first breaths, the transient after the
/// change). A condition the tuner would skip does not count.
pub fn tuning_recordings(all: &[ConditionSamples], k: usize, max: usize) -> Vec<Recording> {
    let mut order: Vec<usize> = (0..all.len()).filter(|&i| i != k).collect();
    order.sort_by_key(|&i| (i.abs_diff(k), i));
    let mut out = Vec::new();
    let mut left = max;
    for i in order {
        if left == 0 {
            break;
        }
        let samples = &all[i].samples;
        let n = samples.len().min(left);
        if n < TuneConfig::default().min_samples {
            continue;
        }
        left -= n;
        out.push(Recording {
            samples: samples[..n].to_vec(),
            previous: None,
        });
    }
    out
}

/// The most accepted breaths `hilbo estimate --tune` fits the noise to:
/// it then takes seconds whatever the file's length.
pub const MAX_TUNE_BREATHS: usize = 10_000;

/// What [`tune_on_others`] fits to, known before the fit starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TunePlan {
    /// Accepted breaths fitted to.
    pub breaths: usize,
    /// Conditions they come from.
    pub conditions: usize,
    /// Accepted breaths of all the conditions other than the chosen one;
    /// more than `breaths` when the bound cut them.
    pub available: usize,
    /// The bound on `breaths`.
    pub max_breaths: usize,
}

/// The outcome of [`tune_on_others`].
#[derive(Debug, Clone, PartialEq)]
pub struct TunedOnOthers {
    /// What was fitted to.
    pub plan: TunePlan,
    /// The fit (its `config` is the base with the fitted noise).
    pub result: TuneResult,
}

/// Fit the UKF's noise to the conditions other than `k` (at most `max`
/// breaths, [`tuning_recordings`]), from `base` with the default
/// [`TuneConfig`]. `on_start` is called with the [`TunePlan`] just before
/// the fit (e.g. to show progress).
///
/// # Errors
/// [`ConditionError::Tune`] when there is not enough to fit to.
pub fn tune_on_others(
    base: &MetabolicUkfConfig,
    all: &[ConditionSamples],
    k: usize,
    max: usize,
    on_start: impl FnOnce(&TunePlan),
) -> Result<TunedOnOthers, ConditionError> {
    let recordings = tuning_recordings(all, k, max);
    let plan = TunePlan {
        breaths: recordings.iter().map(|r| r.samples.len()).sum(),
        conditions: recordings.len(),
        available: all
            .iter()
            .enumerate()
            .filter(|&(i, _)| i != k)
            .map(|(_, s)| s.samples.len())
            .sum(),
        max_breaths: max,
    };
    on_start(&plan);
    let result = tune(base, &recordings, &TuneConfig::default()).map_err(ConditionError::Tune)?;
    Ok(TunedOnOthers { plan, result })
}

/// The estimate of condition `k`: the trace over its samples, started from
/// the previous condition's final estimate when there is one (`None` when
/// the estimator never had enough data).
///
/// # Errors
/// [`ConditionError`] from the estimator.
pub fn estimate_condition(
    all: &[ConditionSamples],
    k: usize,
    choice: &EstimatorChoice,
) -> Result<(Box<dyn Estimator>, Vec<TracePoint>), ConditionError> {
    let chosen = &all[k];
    let first_power = chosen.samples.first().map_or(0.0, |s| s.1);
    let mut previous: Option<Estimate> = None;
    if k > 0 && !all[k - 1].samples.is_empty() {
        let prev = &all[k - 1];
        let mut est = choice.build(prev.samples[0].1)?;
        run_over(est.as_mut(), &prev.samples, None)?;
        previous = est.estimate();
    }
    let level = previous.map(|p| p.mean()).unwrap_or(first_power);
    let mut est = choice.build(level)?;
    let trace = run_over(est.as_mut(), &chosen.samples, previous)?;
    Ok((est, trace))
}

/// The most malformed rows an [`EstimateOutcome`] lists (all are counted).
pub const MAX_LISTED_ROWS: usize = 100;

/// What [`estimate_file`] estimates: the file's format, the energy
/// equation, the condition, the estimator and the tuning.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateRequest {
    /// The file's format, or `None` to detect it.
    pub format: Option<BreathFormat>,
    /// The energy equation.
    pub energy: EnergyPreset,
    /// Normalise power by this body mass (kg): the estimate is in W/kg.
    pub body_mass_kg: Option<f64>,
    /// The condition: its 0-based index or its marker (`None`: the last).
    pub condition: Option<String>,
    /// The estimator; with `tune_max_breaths`, a UKF whose configuration is
    /// the base of the fit and is replaced by the fitted one.
    pub estimator: EstimatorChoice,
    /// Fit the UKF's noise to the other conditions first, on at most this
    /// many breaths ([`tune_on_others`]).
    pub tune_max_breaths: Option<usize>,
}

/// What [`estimate_file`] reports while it works.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub enum EstimateEvent<'a> {
    /// The file was read: `malformed` rows could not be read, the first of
    /// them are `rows` (at most [`MAX_LISTED_ROWS`]).
    Read {
        /// Rows that could not be read as breaths.
        malformed: usize,
        /// The first of them.
        rows: &'a [RejectedRow],
    },
    /// The tuning is about to start.
    TuneStart(&'a TunePlan),
    /// The tuning has succeeded.
    Tuned(&'a TunedOnOthers),
}

/// The outcome of [`estimate_file`].
#[derive(Debug, Clone)]
pub struct EstimateOutcome {
    /// The chosen condition's index.
    pub condition: usize,
    /// Its marker.
    pub marker: Option<String>,
    /// `condition k (marker `m`)` or `condition k (before the first marker)`.
    pub label: String,
    /// The number of conditions of the file.
    pub conditions: usize,
    /// The estimator's name.
    pub estimator: &'static str,
    /// The unit of power.
    pub unit: &'static str,
    /// The chosen condition's samples and the breath filter's report.
    pub samples: ConditionSamples,
    /// The estimates over the chosen condition (not empty).
    pub trace: Vec<TracePoint>,
    /// Rows of the file that could not be read as breaths (all conditions).
    pub malformed: usize,
    /// The first of them (at most [`MAX_LISTED_ROWS`]).
    pub malformed_rows: Vec<RejectedRow>,
    /// The tuning, when asked for.
    pub tuned: Option<TunedOnOthers>,
}

/// Why [`estimate_file`] failed; each message names the file.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EstimateFileError {
    /// The file could not be read.
    #[error(transparent)]
    Read(#[from] BreathsError),
    /// An invalid body mass or estimator configuration.
    #[error(transparent)]
    Estimator(#[from] EstimatorError),
    /// The file has no breaths.
    #[error("{path}: no breaths")]
    NoBreaths {
        /// The file.
        path: String,
    },
    /// The condition asked for is not in the file.
    #[error("{path}")]
    Condition {
        /// The file.
        path: String,
        /// The cause.
        source: ConditionError,
    },
    /// Tuning asked for with an estimator other than the UKF.
    #[error("--tune fits the UKF's noise; it needs --estimator ukf")]
    TuneNeedsUkf,
    /// The chosen condition has no accepted breath.
    #[error("{path}: {label} has no usable breaths ({breaths} breath(s), rejected: {rejected})")]
    NoUsableBreaths {
        /// The file.
        path: String,
        /// The condition's label.
        label: String,
        /// Its breaths.
        breaths: usize,
        /// The rejections, `n reason, ...` or `none`.
        rejected: String,
    },
    /// Tuning failed.
    #[error("{path}: --tune needs other conditions with at least 5 usable breaths")]
    Tune {
        /// The file.
        path: String,
        /// The cause.
        source: ConditionError,
    },
    /// The estimator failed.
    #[error(transparent)]
    Failed(#[from] ConditionError),
    /// The estimator never had enough data.
    #[error(
        "{path}: {label}: {usable} usable breath(s) are not enough for the {estimator} estimator"
    )]
    NotEnough {
        /// The file.
        path: String,
        /// The condition's label.
        label: String,
        /// Its accepted breaths.
        usable: usize,
        /// The estimator's name.
        estimator: &'static str,
    },
}

/// `hilbo estimate` as a library: read `path`, split it into conditions,
/// filter each condition's breaths into power, optionally tune the UKF on
/// the other conditions, and estimate the chosen one (from the previous
/// condition's final estimate). `on_event` is told of the file's malformed
/// rows and of the tuning as they happen.
///
/// # Errors
/// [`EstimateFileError`], naming the file.
pub fn estimate_file(
    path: &Path,
    request: &EstimateRequest,
    mut on_event: impl FnMut(EstimateEvent<'_>),
) -> Result<EstimateOutcome, EstimateFileError> {
    let file = path.display().to_string();
    let recording = read_breaths(path, request.format)?;
    let breaths = recording.breaths;
    let malformed = recording.rejected.len();
    let mut malformed_rows = recording.rejected;
    malformed_rows.truncate(MAX_LISTED_ROWS);
    on_event(EstimateEvent::Read {
        malformed,
        rows: &malformed_rows,
    });
    let mut energy = EnergyEquation::preset(request.energy);
    if let Some(kg) = request.body_mass_kg {
        energy = energy.with_body_mass(kg)?;
    }
    let conditions = split_conditions(&breaths);
    if conditions.is_empty() {
        return Err(EstimateFileError::NoBreaths { path: file });
    }
    let k = select_condition(&conditions, request.condition.as_deref()).map_err(|source| {
        EstimateFileError::Condition {
            path: file.clone(),
            source,
        }
    })?;
    let base = match (request.tune_max_breaths, &request.estimator) {
        (Some(_), EstimatorChoice::Ukf(config)) => Some(*config),
        (Some(_), _) => return Err(EstimateFileError::TuneNeedsUkf),
        (None, _) => None,
    };
    let all: Vec<ConditionSamples> = conditions
        .iter()
        .map(|c| ConditionSamples::new(c, &energy))
        .collect::<Result<_, _>>()?;
    let cond = &conditions[k];
    let label = match &cond.marker {
        Some(m) => format!("condition {k} (marker `{m}`)"),
        None => format!("condition {k} (before the first marker)"),
    };
    if all[k].samples.is_empty() {
        let reasons: Vec<String> = all[k]
            .report
            .rejected
            .iter()
            .map(|(r, n)| format!("{n} {r}"))
            .collect();
        return Err(EstimateFileError::NoUsableBreaths {
            path: file,
            label,
            breaths: cond.breaths.len(),
            rejected: if reasons.is_empty() {
                "none".into()
            } else {
                reasons.join(", ")
            },
        });
    }

    let mut choice = request.estimator;
    let mut tuned = None;
    if let (Some(max), Some(base)) = (request.tune_max_breaths, base) {
        let t = tune_on_others(&base, &all, k, max, |plan| {
            on_event(EstimateEvent::TuneStart(plan));
        })
        .map_err(|source| EstimateFileError::Tune {
            path: file.clone(),
            source,
        })?;
        on_event(EstimateEvent::Tuned(&t));
        choice = EstimatorChoice::Ukf(t.result.config);
        tuned = Some(t);
    }

    // The previous condition's final estimate is the start value of this one.
    let (est, trace) = estimate_condition(&all, k, &choice)?;
    if trace.is_empty() {
        return Err(EstimateFileError::NotEnough {
            path: file,
            label,
            usable: all[k].samples.len(),
            estimator: est.name(),
        });
    }
    let n_conditions = conditions.len();
    let marker = cond.marker.clone();
    Ok(EstimateOutcome {
        condition: k,
        marker,
        label,
        conditions: n_conditions,
        estimator: est.name(),
        unit: energy.unit(),
        samples: all.into_iter().nth(k).expect("k is a condition"),
        trace,
        malformed,
        malformed_rows,
        tuned,
    })
}

#[cfg(test)]
mod tests {
    use hilbo_core::estimate::Breath;

    use super::*;

    fn recording() -> Vec<Breath> {
        let mut out = Vec::new();
        for c in 0..3 {
            for i in 0..60 {
                let t = 200.0 * c as f64 + 2.5 * i as f64;
                let mut b = Breath::new(t, 1000.0 + 100.0 * c as f64, 850.0);
                if i == 0 {
                    b.marker = Some(format!("c{c}"));
                }
                out.push(b);
            }
        }
        out
    }

    #[test]
    fn conditions_are_selected_by_index_marker_or_last() {
        let conditions = split_conditions(&recording());
        assert_eq!(select_condition(&conditions, None).unwrap(), 2);
        assert_eq!(select_condition(&conditions, Some("1")).unwrap(), 1);
        assert_eq!(select_condition(&conditions, Some("c0")).unwrap(), 0);
        let e = select_condition(&conditions, Some("9")).unwrap_err();
        assert!(e.to_string().contains("0..=2"), "{e}");
        let e = select_condition(&conditions, Some("x")).unwrap_err();
        assert!(e.to_string().contains("c0, c1, c2"), "{e}");
    }

    #[test]
    fn a_constant_condition_is_estimated_at_its_level_from_the_previous_one() {
        let conditions = split_conditions(&recording());
        let energy = EnergyEquation::default();
        let all: Vec<ConditionSamples> = conditions
            .iter()
            .map(|c| ConditionSamples::new(c, &energy).unwrap())
            .collect();
        assert_eq!(all[1].samples[0].0, 0.0, "time from the condition's start");
        let truth = energy.power(1200.0, 850.0);
        for choice in [
            EstimatorChoice::Ukf(MetabolicUkfConfig::default()),
            EstimatorChoice::Kf,
            EstimatorChoice::LeastSquares { tau_s: 42.0 },
            EstimatorChoice::Window { window_s: 120.0 },
        ] {
            let (_, trace) = estimate_condition(&all, 2, &choice).unwrap();
            let last = trace.last().unwrap();
            assert!(
                (last.mean - truth).abs() < 0.05 * truth,
                "{choice:?}: {} vs {truth}",
                last.mean
            );
            assert!(last.variance >= 0.0);
        }
        let recs = tuning_recordings(&all, 2, 70);
        assert_eq!(recs.len(), 2);
        assert_eq!(recs[0].samples.len(), 60, "the nearest condition first");
        assert_eq!(recs[1].samples.len(), 10, "the last one cut to fit");
    }

    #[test]
    fn tuning_on_the_others_reports_its_plan_first() {
        let conditions = split_conditions(&recording());
        let energy = EnergyEquation::default();
        let mut all: Vec<ConditionSamples> = conditions
            .iter()
            .map(|c| ConditionSamples::new(c, &energy).unwrap())
            .collect();
        let base = MetabolicUkfConfig::default();
        let mut seen = None;
        let t = tune_on_others(&base, &all, 2, 70, |p| seen = Some(*p)).unwrap();
        let plan = TunePlan {
            breaths: 70,
            conditions: 2,
            available: 120,
            max_breaths: 70,
        };
        assert_eq!(seen, Some(plan));
        assert_eq!(t.plan, plan);
        assert_eq!((t.result.recordings, t.result.measurements), (2, 70));

        for c in &mut all[..2] {
            c.samples.truncate(3);
        }
        let e = tune_on_others(&base, &all, 2, 70, |_| {}).unwrap_err();
        assert!(matches!(e, ConditionError::Tune(_)), "{e}");
    }

    /// The whole pipeline on a file: the malformed row is reported first and
    /// skipped, the last condition is estimated from the previous one's
    /// level, a tuning reports its plan and result in order, and bad
    /// requests are errors naming the file.
    #[test]
    fn a_file_goes_through_the_whole_pipeline() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.csv");
        let mut text = String::from("time_s,vo2_ml_min,vco2_ml_min,marker\n");
        for (i, b) in recording().iter().enumerate() {
            if i == 5 {
                text.push_str("12.5,not a number,850\n");
            }
            let m = b.marker.clone().unwrap_or_default();
            text.push_str(&format!(
                "{},{},{},{m}\n",
                b.time_s, b.vo2_ml_min, b.vco2_ml_min
            ));
        }
        std::fs::write(&path, text).unwrap();
        let request = EstimateRequest {
            format: None,
            energy: EnergyPreset::Brockway,
            body_mass_kg: None,
            condition: None,
            estimator: EstimatorChoice::Ukf(MetabolicUkfConfig::default()),
            tune_max_breaths: Some(70),
        };
        let mut events = Vec::new();
        let out = estimate_file(&path, &request, |e| {
            events.push(match e {
                EstimateEvent::Read { malformed, .. } => format!("read {malformed}"),
                EstimateEvent::TuneStart(p) => format!("tune {}", p.breaths),
                EstimateEvent::Tuned(t) => format!("tuned {}", t.result.recordings),
            })
        })
        .unwrap();
        assert_eq!(events, ["read 1", "tune 70", "tuned 2"]);
        assert_eq!((out.condition, out.conditions), (2, 3));
        assert_eq!(out.marker.as_deref(), Some("c2"));
        assert_eq!((out.malformed, out.malformed_rows.len()), (1, 1));
        assert!(out.tuned.is_some());
        let truth = EnergyEquation::preset(EnergyPreset::Brockway).power(1200.0, 850.0);
        let last = out.trace.last().unwrap();
        assert!(
            (last.mean - truth).abs() < 0.05 * truth,
            "{} vs {truth}",
            last.mean
        );

        let kf = EstimateRequest {
            estimator: EstimatorChoice::Kf,
            ..request.clone()
        };
        assert!(matches!(
            estimate_file(&path, &kf, |_| {}),
            Err(EstimateFileError::TuneNeedsUkf)
        ));
        let missing = EstimateRequest {
            condition: Some("c9".into()),
            tune_max_breaths: None,
            ..request
        };
        let e = estimate_file(&path, &missing, |_| {}).unwrap_err();
        assert!(e.to_string().contains("b.csv"), "{e}");
    }
}
