//! The session's final recommendation: which evaluated setting is reported
//! as the best, and why.
//!
//! Every evaluation told to the optimiser is a candidate `i` with the GP
//! posterior `N(m_i, s_i^2)` of the latent cost at its setting (the same
//! model the proposals use, so a briefly measured point near well-measured
//! neighbours is judged with their help). With `s_min = min_i s_i`:
//!
//! ```text
//! lowest-mean    i* = argmin_i m_i                                   (thesis 1.4, the incumbent)
//! well-measured  E  = { i : s_i <= rho s_min },  i* = argmin_{i in E} m_i
//!                unless the lowest-mean point L is outside E and the model is
//!                sure it is better: m_L + 1.96 s_L < m_{i*}  ->  i* = L
//! penalised      i* = argmin_i (m_i + k s_i)
//! ```
//!
//! The lowest posterior mean rewards luck: among many short, noisy
//! evaluations the one whose noise happened to be most negative has a low
//! mean and a large `s_i` (a 6-breath Gittins stop with +-108 W against a
//! 45-breath point with +-11 W). The other two rules ask for the estimate to
//! be about as certain as the best-measured candidates' before it is
//! recommended. The [`Recommendation`] names the rule, the chosen candidate
//! and the runner-up under the same rule, and the lowest-mean candidate when
//! it was passed over, with a sentence saying why.
//!
//! # References
//! - C. Liu (2018), thesis, 1.4 (the incumbent as the lowest posterior mean
//!   at an observed point).

use serde::{Deserialize, Serialize};

use hilbo_core::optimizer::Optimizer;

use super::{CostInterval, EvaluationRecord};
use crate::config::{RecommendationRule, RecommendationSpec};

/// One evaluated setting considered for the recommendation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    /// Index of the evaluation.
    pub evaluation: usize,
    /// The setting.
    pub setting: Vec<f64>,
    /// The GP posterior of the cost at the setting.
    pub posterior: CostInterval,
    /// The evaluation's own final estimate.
    pub measured: Option<CostInterval>,
    /// Accepted breaths of the evaluation.
    pub breaths: usize,
}

/// The final recommendation and the reason for it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Recommendation {
    /// The rule applied.
    pub rule: RecommendationRule,
    /// Why the chosen setting was chosen, in one sentence.
    pub reason: String,
    /// The chosen candidate.
    pub chosen: Candidate,
    /// The next best candidate under the same rule.
    pub runner_up: Option<Candidate>,
    /// The candidate of lowest posterior mean, when it is not the chosen one.
    pub lowest_mean: Option<Candidate>,
    /// Candidates the rule chose among (all evaluated ones except for
    /// `well-measured`).
    pub eligible: usize,
    /// Evaluated (told) settings.
    pub evaluated: usize,
}

fn fmt_cost(c: &CostInterval, unit: &str) -> String {
    format!("{:.1} ± {:.1} {unit}", c.mean, c.sd)
}

/// The recommendation under `spec` (its rule as a session of engine
/// protocol `protocol` applies it, [`RecommendationSpec::rule_for`]) among
/// the told `evaluations` (in the order told, matching the optimiser's
/// observations). `None` before the first told evaluation or if the model
/// cannot predict.
pub fn recommend(
    optimizer: &mut Optimizer,
    evaluations: &[EvaluationRecord],
    spec: &RecommendationSpec,
    protocol: u32,
    unit: &str,
) -> Option<Recommendation> {
    let rule = spec.rule_for(protocol);
    // The optimiser holds the told evaluations not marked invalid.
    let told: Vec<&EvaluationRecord> = evaluations
        .iter()
        .filter(|e| e.told && e.invalid.is_none())
        .collect();
    let observed: Vec<Vec<f64>> = optimizer
        .observations()
        .iter()
        .map(|o| o.x.clone())
        .collect();
    if observed.is_empty() {
        return None;
    }
    let mut cands = Vec::with_capacity(observed.len());
    for (i, x) in observed.iter().enumerate() {
        let p = optimizer.predict(x).ok()?;
        let e = told.get(i).filter(|e| e.setting == *x);
        cands.push(Candidate {
            evaluation: e.map_or(i, |e| e.index),
            setting: x.clone(),
            posterior: CostInterval::from(p),
            measured: e.and_then(|e| e.estimate).map(CostInterval::from),
            breaths: e.map_or(0, |e| e.breaths),
        });
    }
    let sd_min = cands
        .iter()
        .map(|c| c.posterior.sd)
        .fold(f64::INFINITY, f64::min);
    let by_mean = |a: &&Candidate, b: &&Candidate| a.posterior.mean.total_cmp(&b.posterior.mean);
    let lowest = cands.iter().min_by(by_mean)?.clone();
    let n = cands.len();
    let (mut ranked, rule_text): (Vec<&Candidate>, String) = match rule {
        RecommendationRule::LowestMean => (
            cands.iter().collect(),
            "lowest posterior mean among the evaluated settings".into(),
        ),
        RecommendationRule::WellMeasured => {
            let limit = spec.sd_ratio * sd_min;
            (
                cands.iter().filter(|c| c.posterior.sd <= limit).collect(),
                format!(
                    "lowest posterior mean among the settings whose posterior sd is at most {} × the smallest ({:.1} {unit})",
                    spec.sd_ratio, sd_min
                ),
            )
        }
        RecommendationRule::Penalised => (
            cands.iter().collect(),
            format!(
                "lowest posterior mean + {} sd among the evaluated settings",
                spec.penalty
            ),
        ),
    };
    let score = |c: &Candidate| match rule {
        RecommendationRule::Penalised => c.posterior.mean + spec.penalty * c.posterior.sd,
        _ => c.posterior.mean,
    };
    ranked.sort_by(|a, b| score(a).total_cmp(&score(b)));
    let eligible = ranked.len();
    let mut chosen = (*ranked.first()?).clone();
    let mut runner_up = ranked.get(1).map(|c| (*c).clone());
    let mut reason = format!(
        "{}: {} ({}, {} breaths, evaluation {})",
        match rule {
            RecommendationRule::LowestMean => "lowest-mean",
            RecommendationRule::WellMeasured => "well-measured",
            RecommendationRule::Penalised => "penalised",
        },
        rule_text,
        fmt_cost(&chosen.posterior, unit),
        chosen.breaths,
        chosen.evaluation
    );
    if rule == RecommendationRule::WellMeasured
        && lowest.evaluation != chosen.evaluation
        && lowest.posterior.upper95 < chosen.posterior.mean
    {
        reason = format!(
            "well-measured, overridden: the lowest posterior mean, evaluation {} ({}, {} breaths), is less certain than the best-measured settings but its 95 % upper bound is below the mean of the best well-measured one, evaluation {} ({})",
            lowest.evaluation,
            fmt_cost(&lowest.posterior, unit),
            lowest.breaths,
            chosen.evaluation,
            fmt_cost(&chosen.posterior, unit)
        );
        runner_up = Some(chosen);
        chosen = lowest.clone();
    } else if lowest.evaluation != chosen.evaluation {
        reason.push_str(&format!(
            "; passed over the lowest posterior mean, evaluation {} ({}, {} breaths), as less certain",
            lowest.evaluation,
            fmt_cost(&lowest.posterior, unit),
            lowest.breaths
        ));
    }
    if let Some(r) = &runner_up {
        reason.push_str(&format!(
            "; runner-up evaluation {} ({}, {} breaths)",
            r.evaluation,
            fmt_cost(&r.posterior, unit),
            r.breaths
        ));
    }
    Some(Recommendation {
        rule,
        reason,
        lowest_mean: (lowest.evaluation != chosen.evaluation).then_some(lowest),
        chosen,
        runner_up,
        eligible,
        evaluated: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::{PROTOCOL, Phase, Proposer};
    use hilbo_core::Estimate;
    use hilbo_core::optimizer::OptimizerConfig;
    use hilbo_core::space::Space;

    fn record(index: usize, x: &[f64], mean: f64, sd: f64, breaths: usize) -> EvaluationRecord {
        EvaluationRecord {
            index,
            phase: Phase::Optimisation,
            setting: x.to_vec(),
            proposer: Proposer::Map,
            start_s: 0.0,
            end_s: 1.0,
            breaths,
            estimate: Some(Estimate::new(mean, sd * sd).unwrap()),
            statistic: None,
            reason: hilbo_core::stopping::StopReason::ThresholdCrossed,
            told: true,
            invalid: None,
            remeasure_of: None,
        }
    }

    /// Well-measured points around 300 W and one short, noisy evaluation
    /// whose estimate is lucky (270 +- 15 W) far from the others.
    fn setup() -> (Optimizer, Vec<EvaluationRecord>) {
        let space = Space::from_bounds(&[(0.0, 1.0), (0.0, 1.0)]).unwrap();
        let mut opt = Optimizer::new(space, OptimizerConfig::default());
        let mut evals = Vec::new();
        let pts = [
            ([0.1, 0.1], 310.0, 3.0, 45),
            ([0.3, 0.2], 300.0, 3.0, 45),
            ([0.5, 0.4], 295.0, 3.0, 45),
            ([0.2, 0.6], 305.0, 3.0, 45),
            ([0.4, 0.8], 302.0, 3.0, 45),
            ([0.6, 0.1], 298.0, 3.0, 45),
            ([0.95, 0.95], 270.0, 15.0, 6),
        ];
        for (i, (x, m, sd, b)) in pts.iter().enumerate() {
            opt.tell(x, *m, sd * sd).unwrap();
            evals.push(record(i, x, *m, *sd, *b));
        }
        (opt, evals)
    }

    #[test]
    fn lowest_mean_is_the_optimisers_incumbent() {
        let (mut opt, evals) = setup();
        let spec = RecommendationSpec {
            rule: Some(RecommendationRule::LowestMean),
            ..RecommendationSpec::default()
        };
        let r = recommend(&mut opt, &evals, &spec, PROTOCOL, "W").unwrap();
        let inc = opt.incumbent().unwrap();
        assert_eq!(r.chosen.setting, inc.x);
        assert!((r.chosen.posterior.mean - inc.estimate.mean()).abs() < 1e-9);
        assert_eq!(r.evaluated, 7);
        assert!(r.lowest_mean.is_none());
    }

    #[test]
    fn well_measured_passes_over_a_lucky_short_evaluation() {
        let (mut opt, evals) = setup();
        // Without a rule configured, a journal of protocol 2 recommends
        // the lowest posterior mean, as it was run.
        let lowest = recommend(&mut opt, &evals, &RecommendationSpec::default(), 2, "W").unwrap();
        assert_eq!(lowest.rule, RecommendationRule::LowestMean);
        assert_eq!(lowest.chosen.evaluation, 6, "{}", lowest.reason);
        // A new session's default passes over it.
        let default = recommend(
            &mut opt,
            &evals,
            &RecommendationSpec::default(),
            PROTOCOL,
            "W",
        )
        .unwrap();
        assert_eq!(default.rule, RecommendationRule::WellMeasured);
        assert_ne!(default.chosen.evaluation, 6, "{}", default.reason);
        let spec = RecommendationSpec {
            rule: Some(RecommendationRule::WellMeasured),
            ..RecommendationSpec::default()
        };
        let r = recommend(&mut opt, &evals, &spec, PROTOCOL, "W").unwrap();
        assert_ne!(r.chosen.evaluation, 6, "{}", r.reason);
        assert_eq!(r.chosen.breaths, 45);
        assert_eq!(r.lowest_mean.as_ref().unwrap().evaluation, 6);
        assert!(r.eligible < r.evaluated);
        // The chosen one is the lowest posterior mean among the eligible.
        let sd_min = (0..7)
            .map(|i| opt.predict(&evals[i].setting).unwrap().std_dev())
            .fold(f64::INFINITY, f64::min);
        for e in &evals {
            let p = opt.predict(&e.setting).unwrap();
            if p.std_dev() <= 2.0 * sd_min {
                assert!(p.mean() >= r.chosen.posterior.mean - 1e-9);
            }
        }
        assert!(r.reason.contains("passed over") && r.reason.contains("runner-up"));
        // Penalised with a large weight also avoids it.
        let spec = RecommendationSpec {
            rule: Some(RecommendationRule::Penalised),
            penalty: 2.0,
            ..RecommendationSpec::default()
        };
        let r = recommend(&mut opt, &evals, &spec, PROTOCOL, "W").unwrap();
        assert_ne!(r.chosen.evaluation, 6, "{}", r.reason);
    }

    #[test]
    fn a_clearly_better_uncertain_point_is_kept_with_its_reason() {
        let space = Space::from_bounds(&[(0.0, 1.0)]).unwrap();
        let mut opt = Optimizer::new(space, OptimizerConfig::default());
        let mut evals = Vec::new();
        let pts = [
            ([0.1], 300.0, 2.0),
            ([0.2], 301.0, 2.0),
            ([0.3], 299.0, 2.0),
            ([0.9], 150.0, 8.0),
        ];
        for (i, (x, m, sd)) in pts.iter().enumerate() {
            opt.tell(x, *m, sd * sd).unwrap();
            evals.push(record(i, x, *m, *sd, 10));
        }
        let spec = RecommendationSpec {
            rule: Some(RecommendationRule::WellMeasured),
            sd_ratio: 1.2,
            ..RecommendationSpec::default()
        };
        let r = recommend(&mut opt, &evals, &spec, PROTOCOL, "W").unwrap();
        let p = opt.predict(&[0.9]).unwrap();
        let sd_min = (0..3)
            .map(|i| opt.predict(&evals[i].setting).unwrap().std_dev())
            .fold(f64::INFINITY, f64::min);
        if p.std_dev() > 1.2 * sd_min {
            assert!(r.reason.contains("overridden"), "{}", r.reason);
        }
        assert_eq!(r.chosen.evaluation, 3, "{}", r.reason);
    }

    #[test]
    fn nothing_told_gives_none() {
        let space = Space::from_bounds(&[(0.0, 1.0)]).unwrap();
        let mut opt = Optimizer::new(space, OptimizerConfig::default());
        assert!(recommend(&mut opt, &[], &RecommendationSpec::default(), PROTOCOL, "W").is_none());
    }
}
