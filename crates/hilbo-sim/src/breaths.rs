//! The virtual subject's breath stream: what a metabolic cart would report
//! while the virtual subject walks with the device.
//!
//! Breath `k` (0, 1, ...) is drawn from a ChaCha8 stream seeded by the seed
//! and positioned at stream `k`, so each breath's randomness is a pure
//! function of `(seed, k)`:
//!
//! ```text
//! t_k     = t_{k-1} + U(2, 3) s                                   breath times
//! m(t)    : dm/dt = (c(x(t), t) - m) / tau,  tau = 42 s           eq 2.1, first order
//!           m_k = c + (m_{k-1} - c) exp(-(t_k - t_{k-1}) / tau)   exact between breaths
//! c(x, t) = VirtualSubject::steady_state_cost(x, t)               the setting the device holds;
//!           zero assistance: F = 0, so c = C_0 D(t)                (no_assistance_cost with drift)
//! P_k     = max(m_k (1 + cv e_k), 0.05 m_k),  e_k ~ N(0, 1),  cv = 0.15   per-breath noise
//! RER_k   = clamp(0.85 + 0.02 e'_k, 0.7, 1.0);  (VO2, VCO2) = gases_for_power(P_k, RER_k)
//! ```
//!
//! Stream `k` draws `t_k`'s interval, then `e_k`, then `e'_k`; the breath
//! itself (noise, RER, gases) is drawn by the core's
//! [`hilbo_core::estimate::BreathDraw::breath_at`] with the Gaussian law
//! ([`BreathNoise::Gaussian`]; the module doc of
//! [`hilbo_core::estimate::synth`] says why the core's single-condition
//! generator keeps a log-normal law).
//!
//! The device command history enters through
//! [`BreathStream::set_setting`] (called by the session runner with each
//! command the device accepted, at its session time): the cost switches
//! there and `m` is integrated exactly across the switch. Replaying the same commands at the same times gives the
//! same breaths, bit for bit, which is how a resumed session meets the same
//! subject.
//!
//! # References
//! - C. Liu (2018), thesis, eq 2.1 (first-order response, tau about 42 s).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hilbo_core::estimate::{Breath, BreathDraw, BreathNoise, BreathStream, EnergyEquation};
use hilbo_core::space::Space;

use crate::subject::{SubjectError, VirtualSubject};

/// Settings of the virtual breath stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VirtualConfig {
    /// Seed of the subject and of the breaths.
    pub seed: u64,
    /// Respiratory time constant (s).
    pub tau_s: f64,
    /// Breath interval range (s).
    pub interval_s: (f64, f64),
    /// Multiplicative per-breath noise (coefficient of variation).
    pub noise_cv: f64,
    /// Mean respiratory exchange ratio.
    pub rer: f64,
}

impl VirtualConfig {
    /// Defaults: tau 42 s, breaths every 2-3 s, 15 % noise, RER 0.85.
    pub fn new(seed: u64) -> Self {
        Self {
            seed,
            tau_s: 42.0,
            interval_s: (2.0, 3.0),
            noise_cv: 0.15,
            rer: 0.85,
        }
    }
}

/// The stream.
#[derive(Debug, Clone)]
pub struct VirtualBreaths {
    config: VirtualConfig,
    subject: VirtualSubject,
    energy: EnergyEquation,
    setting: Option<Vec<f64>>,
    /// Time and value of the metabolic state `m`.
    state_t: f64,
    state_m: f64,
    next_index: u64,
    next_time: f64,
}

impl VirtualBreaths {
    /// A stream starting at session time 0 with zero assistance.
    ///
    /// # Errors
    /// [`SubjectError`] if the subject cannot be built on `space`.
    pub fn new(config: VirtualConfig, space: &Space) -> Result<Self, SubjectError> {
        Ok(Self::with_subject(
            config,
            VirtualSubject::new(config.seed, space)?,
        ))
    }

    /// A stream of `subject` (e.g. a member of
    /// [`crate::population::Population`]) starting at session time 0 with
    /// zero assistance; `config.seed` seeds the breaths.
    pub fn with_subject(config: VirtualConfig, subject: VirtualSubject) -> Self {
        let m0 = subject.no_assistance_cost();
        let mut s = Self {
            config,
            subject,
            energy: EnergyEquation::default(),
            setting: None,
            state_t: 0.0,
            state_m: m0,
            next_index: 0,
            next_time: 0.0,
        };
        s.next_time = s.interval(0);
        s
    }

    /// The subject.
    pub fn subject(&self) -> &VirtualSubject {
        &self.subject
    }

    fn rng(&self, k: u64) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ 0x4252_4541_5448);
        rng.set_stream(k);
        rng
    }

    fn interval(&self, k: u64) -> f64 {
        let (lo, hi) = self.config.interval_s;
        lo + (hi - lo) * self.rng(k).random::<f64>()
    }

    fn cost_at(&self, t: f64) -> f64 {
        let zero = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let x: &[f64] = match &self.setting {
            Some(x) => x,
            None => &zero[..self.subject.optimum().len().min(6)],
        };
        self.subject
            .steady_state_cost(x, t.max(0.0))
            .unwrap_or_else(|_| self.subject.no_assistance_cost())
    }

    fn integrate_to(&mut self, t: f64) {
        if t > self.state_t {
            let c = self.cost_at(t);
            self.state_m = c + (self.state_m - c) * (-(t - self.state_t) / self.config.tau_s).exp();
            self.state_t = t;
        }
    }
}

impl BreathStream for VirtualBreaths {
    fn set_setting(&mut self, time_s: f64, setting: Option<&[f64]>) {
        self.integrate_to(time_s);
        self.setting = setting.map(<[f64]>::to_vec);
    }

    fn peek_time(&self) -> f64 {
        self.next_time
    }

    fn next_breath(&mut self) -> Breath {
        let k = self.next_index;
        let t = self.next_time;
        self.integrate_to(t);
        let mut rng = self.rng(k);
        // The stream's first draw is this breath's interval (see
        // `interval`), already taken.
        let _interval_draw: f64 = rng.random();
        let draw = BreathDraw {
            noise: BreathNoise::Gaussian {
                cv: self.config.noise_cv,
            },
            rer: self.config.rer,
            rer_sd: 0.02,
            rer_max: 1.0,
            energy: self.energy,
        };
        let breath = draw.breath_at(t, self.state_m, &mut rng);
        self.next_index += 1;
        self.next_time = t + self.interval(self.next_index);
        breath
    }
}

/// The virtual subject of `hilbo run`: the person and the breaths seeded
/// by `seed` with the defaults of [`VirtualConfig::new`], boxed for the
/// session runner (`hilbo_lab::runner::SubjectFactory::new(default_stream)`).
///
/// # Errors
/// The [`SubjectError`]'s message if the subject cannot be built on
/// `space`.
pub fn default_stream(seed: u64, space: &Space) -> Result<Box<dyn BreathStream>, String> {
    VirtualBreaths::new(VirtualConfig::new(seed), space)
        .map(|s| Box::new(s) as Box<dyn BreathStream>)
        .map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `(time, power, VO2, VCO2)` of the first breaths of seed 5, the
    /// optimum set at 10 s, as the stream has always drawn them (Gaussian
    /// noise held above 5 %, RER clamped at 1.0): the time exactly, the rest
    /// to a relative 1e-12 (`exp` and `ln` may differ in the last bit
    /// between platforms).
    #[test]
    fn the_first_breaths_of_a_seed_are_pinned() {
        let space = crate::subject::tests::space();
        let mut s = VirtualBreaths::new(VirtualConfig::new(5), &space).unwrap();
        let x = s.subject().optimum().to_vec();
        s.set_setting(10.0, Some(&x));
        let e = EnergyEquation::default();
        let rows: Vec<[f64; 4]> = (0..PINNED.len())
            .map(|_| {
                let b = s.next_breath();
                let p = e.power(b.vo2_ml_min, b.vco2_ml_min);
                [b.time_s, p, b.vo2_ml_min, b.vco2_ml_min]
            })
            .collect();
        for (row, w) in rows.iter().zip(&PINNED) {
            assert_eq!(row[0], w[0], "time {row:?} {w:?}");
            for (a, b) in row[1..].iter().zip(&w[1..]) {
                assert!((a - b).abs() <= 1e-12 * b.abs(), "{row:?} {w:?}");
            }
        }
    }

    const PINNED: [[f64; 4]; 6] = [
        [
            2.215763538962937,
            276.46151047365146,
            814.0382940506178,
            685.3515993480815,
        ],
        [
            4.961871066804925,
            303.6173453320777,
            891.0882079333265,
            763.369896317097,
        ],
        [
            7.3367860758080425,
            352.72281248186505,
            1033.7961387336584,
            892.0241172301214,
        ],
        [
            10.26200359524231,
            290.4223349870756,
            853.3297746553172,
            726.6369036450945,
        ],
        [
            13.25353274370407,
            317.9012503177021,
            939.9000251333104,
            773.954013825242,
        ],
        [
            15.773853835704347,
            383.6006735874651,
            1135.4222539541656,
            929.2105198864399,
        ],
    ];

    #[test]
    fn deterministic_and_first_order() {
        let space = crate::subject::tests::space();
        let mut a = VirtualBreaths::new(VirtualConfig::new(5), &space).unwrap();
        let mut b = VirtualBreaths::new(VirtualConfig::new(5), &space).unwrap();
        let x = a.subject().optimum().to_vec();
        a.set_setting(10.0, Some(&x));
        b.set_setting(10.0, Some(&x));
        let mut last = None;
        for _ in 0..200 {
            let (ba, bb) = (a.next_breath(), b.next_breath());
            assert_eq!(ba, bb);
            let dt = ba.time_s - last.unwrap_or(0.0);
            assert!((2.0..=3.0).contains(&dt), "{dt}");
            last = Some(ba.time_s);
        }
        // After ~500 s (12 tau) the response sits at the optimum's cost.
        let c = a.subject().steady_state_cost(&x, a.state_t).unwrap();
        assert!((a.state_m - c).abs() / c < 1e-3);
        assert!(c < a.subject().no_assistance_cost());
        // Zero assistance from 600 s: the response climbs back towards the
        // no-assistance cost.
        a.set_setting(600.0, None);
        while a.peek_time() < 1200.0 {
            a.next_breath();
        }
        let c0 = a.cost_at(a.state_t);
        assert!((a.state_m - c0).abs() / c0 < 1e-3);
        assert!(c0 > c);
    }
}
