//! The default parameter space and force limit of the hip exosuit.
//!
//! | parameter | unit | lower | upper | why |
//! |---|---|---|---|---|
//! | `peak_force` | N | 80 | 300 | Table 4.2 reports optimised peaks of 174 and 223 N and fixed-profile peaks of 230 and 247 N; 300 N leaves 20 % above the largest, 80 N is the least force at which a soft exosuit's cable is reliably taut and the assistance felt |
//! | `onset_timing` | % gait cycle | 0 | 12 | hip-extension assistance starts around heel strike (0 %) and early loading response |
//! | `peak_timing` | % gait cycle | 15 | 35 | the peak of hip-extension assistance falls in early-to-mid stance |
//! | `offset_timing` | % gait cycle | 38 | 60 | the cable is released in mid-to-late stance, before hip flexion begins |
//! | `curvature1` | fraction of F | 0.1 | 0.9 | 0.5 is a near-linear rise; the ends give a late or an early rise without a degenerate flat segment |
//! | `curvature2` | fraction of F | 0.1 | 0.9 | likewise for the fall |
//!
//! The timing ranges do not overlap and leave gaps of at least 3 % of the
//! gait cycle, so every point of the box is a valid profile (`onset + g <=
//! peak` and `peak + g <= offset` with the guard's gap `g` of 1 % always hold)
//! and the projection onto the timing order is the identity. The maximum peak
//! force, [`DEFAULT_MAX_PEAK_FORCE_N`], equals the upper bound; a lower,
//! person-specific cap can be configured, and then becomes the optimiser's
//! upper force bound (see [`super::guard`]).
//!
//! The ranges bracket the hip-extension timings used with this family of soft
//! exosuits (Ding et al. 2016, 2018) and the forces of the thesis's trials.
//!
//! # References
//!
//! - C. Liu (2018), thesis Tables 4.1 and 4.2.
//! - Y. Ding et al. (2016), *Effect of timing of hip extension assistance
//!   during loaded walking with a soft exosuit*, JNER 13, 87.
//! - Y. Ding et al. (2018), *Human-in-the-loop optimization of hip assistance
//!   with a soft exosuit during walking*, Science Robotics 3(15).

use hilbo_core::space::{Parameter, Space};

use super::profile::PARAMETER_NAMES;

/// The default maximum peak force, N.
pub const DEFAULT_MAX_PEAK_FORCE_N: f64 = 300.0;

/// `(lower, upper, unit)` of the six parameters, Table 4.1 order.
pub const DEFAULT_BOUNDS: [(f64, f64, &str); 6] = [
    (80.0, 300.0, "N"),
    (0.0, 12.0, "% gait cycle"),
    (15.0, 35.0, "% gait cycle"),
    (38.0, 60.0, "% gait cycle"),
    (0.1, 0.9, "fraction of peak force"),
    (0.1, 0.9, "fraction of peak force"),
];

/// The default exosuit parameter space (the table above).
pub fn default_space() -> Space {
    let params = PARAMETER_NAMES
        .iter()
        .zip(DEFAULT_BOUNDS)
        .map(|(name, (lo, hi, unit))| {
            Parameter::new(*name, lo, hi)
                .map(|p| p.with_unit(unit))
                .expect("the default bounds are finite with lower < upper")
        })
        .collect();
    Space::new(params).expect("the default parameter names are unique")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_space_is_ordered_everywhere() {
        let s = default_space();
        assert_eq!(s.dim(), 6);
        let p = s.parameters();
        assert_eq!(p[0].name(), "peak_force");
        assert_eq!(p[0].unit(), Some("N"));
        // The whole box satisfies the timing order with the guard's gap.
        let g = super::super::guard::MIN_TIMING_GAP;
        assert!(p[1].upper() + g <= p[2].lower() && p[2].upper() + g <= p[3].lower());
        assert!(p[0].upper() <= DEFAULT_MAX_PEAK_FORCE_N);
        // Table 4.2's forces lie inside.
        for f in [174.0, 223.0, 230.0, 247.0] {
            assert!(f > p[0].lower() && f < p[0].upper());
        }
    }
}
