//! The export's form of an [`EvaluationRecord`]: its fields with the
//! final estimate `N(mu_t, sigma_t^2)` written as `mean` and `variance`
//! (both empty when no breath was used).

use hilbo_core::Estimate;
use serde::de::Error as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{EvaluationRecord, Phase, Proposer, StopReason};

#[derive(Serialize, Deserialize)]
struct Flat {
    index: usize,
    phase: Phase,
    setting: Vec<f64>,
    proposer: Proposer,
    start_s: f64,
    end_s: f64,
    breaths: usize,
    mean: Option<f64>,
    variance: Option<f64>,
    statistic: Option<f64>,
    reason: StopReason,
    told: bool,
    #[serde(default)]
    invalid: Option<String>,
    #[serde(default)]
    remeasure_of: Option<usize>,
}

pub(super) fn serialize<S: Serializer>(
    records: &[EvaluationRecord],
    s: S,
) -> Result<S::Ok, S::Error> {
    s.collect_seq(records.iter().map(|e| Flat {
        index: e.index,
        phase: e.phase,
        setting: e.setting.clone(),
        proposer: e.proposer,
        start_s: e.start_s,
        end_s: e.end_s,
        breaths: e.breaths,
        mean: e.estimate.map(|x| x.mean()),
        variance: e.estimate.map(|x| x.variance()),
        statistic: e.statistic,
        reason: e.reason,
        told: e.told,
        invalid: e.invalid.clone(),
        remeasure_of: e.remeasure_of,
    }))
}

pub(super) fn deserialize<'de, D: Deserializer<'de>>(
    d: D,
) -> Result<Vec<EvaluationRecord>, D::Error> {
    Vec::<Flat>::deserialize(d)?
        .into_iter()
        .map(|f| {
            let estimate = match (f.mean, f.variance) {
                (Some(m), Some(v)) => Some(Estimate::new(m, v).map_err(D::Error::custom)?),
                (None, None) => None,
                _ => {
                    return Err(D::Error::custom(
                        "an evaluation's `mean` and `variance` are both given or both empty",
                    ));
                }
            };
            Ok(EvaluationRecord {
                index: f.index,
                phase: f.phase,
                setting: f.setting,
                proposer: f.proposer,
                start_s: f.start_s,
                end_s: f.end_s,
                breaths: f.breaths,
                estimate,
                statistic: f.statistic,
                reason: f.reason,
                told: f.told,
                invalid: f.invalid,
                remeasure_of: f.remeasure_of,
            })
        })
        .collect()
}
