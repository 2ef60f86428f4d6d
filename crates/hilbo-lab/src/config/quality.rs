//! `[quality]`: what happens to a measurement that went wrong. The operator
//! marks an evaluation invalid (`OperatorCommand::Invalidate`) and its
//! setting is measured again up to `remeasure_invalid` times; at the end of
//! every evaluation its breaths are checked as a whole and an implausible
//! one raises an alarm for the operator to confirm (see
//! `engine::quality`).
//!
//! ```toml
//! [quality]
//! remeasure_invalid = 1        # 0..=3
//! max_rer_step = 0.3           # [0.05, 2]
//! max_rer_shift = 0.15         # [0.02, 1]
//! max_breath_interval_s = 15   # [2, 600]
//! ```

use serde::{Deserialize, Serialize};

use super::{ConfigError, bad, in_range};

/// The largest `remeasure_invalid`.
pub const MAX_REMEASURE: usize = 3;

/// The quality settings of a session (`[quality]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct QualitySpec {
    /// How many times the setting of an evaluation marked invalid is
    /// measured again, in 0..=3 (default 1; 0: never). The count is per
    /// setting: a re-measure marked invalid in its turn is measured again
    /// only while the setting's count is below this.
    pub remeasure_invalid: usize,
    /// The largest change of the respiratory exchange ratio (VCO2 / VO2)
    /// between two consecutive breaths of an evaluation before it is
    /// flagged implausible, in [0.05, 2] (default 0.3).
    pub max_rer_step: f64,
    /// The largest difference between the mean RER of the first and the
    /// second half of an evaluation's breaths (at least 3 in each half)
    /// before it is flagged implausible, in [0.02, 1] (default 0.15).
    pub max_rer_shift: f64,
    /// The longest interval (s) between two consecutive breaths of an
    /// evaluation before it is flagged implausible, in [2, 600] (default
    /// 15). Above `silence_s` it never fires: a silence that long holds the
    /// evaluation and restarts its measurement.
    pub max_breath_interval_s: f64,
}

impl Default for QualitySpec {
    fn default() -> Self {
        Self {
            remeasure_invalid: 1,
            max_rer_step: 0.3,
            max_rer_shift: 0.15,
            max_breath_interval_s: 15.0,
        }
    }
}

impl QualitySpec {
    /// Check every field.
    ///
    /// # Errors
    /// [`ConfigError::Field`] naming `quality.<field>` and its range.
    pub fn check(&self) -> Result<(), ConfigError> {
        if self.remeasure_invalid > MAX_REMEASURE {
            return Err(bad(
                "quality.remeasure_invalid",
                self.remeasure_invalid,
                format!("in 0..={MAX_REMEASURE}"),
            ));
        }
        in_range("quality.max_rer_step", self.max_rer_step, 0.05, 2.0)?;
        in_range("quality.max_rer_shift", self.max_rer_shift, 0.02, 1.0)?;
        in_range(
            "quality.max_breath_interval_s",
            self.max_breath_interval_s,
            2.0,
            600.0,
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExperimentConfig;

    #[test]
    fn defaults_check_and_bad_values_name_the_field_and_range() {
        assert!(QualitySpec::default().check().is_ok());
        let c = ExperimentConfig::from_toml("[quality]\nremeasure_invalid = 4\n")
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(
            c.contains("quality.remeasure_invalid") && c.contains("0..=3"),
            "{c}"
        );
        let c = ExperimentConfig::from_toml("[quality]\nmax_rer_shift = 0.0\n")
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(
            c.contains("quality.max_rer_shift") && c.contains("[0.02, 1]"),
            "{c}"
        );
        let c = ExperimentConfig::from_toml("[quality]\nmax_breath_interval_s = 1.0\n")
            .unwrap()
            .check()
            .unwrap_err()
            .to_string();
        assert!(c.contains("quality.max_breath_interval_s"), "{c}");
        let ok = ExperimentConfig::from_toml("[quality]\nremeasure_invalid = 0\n")
            .unwrap()
            .check()
            .unwrap();
        assert_eq!(ok.quality().remeasure_invalid, 0);
        assert!(ExperimentConfig::from_toml("[quality]\nremeasure = 1\n").is_err());
    }
}
