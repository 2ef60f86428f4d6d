//! The fully Bayesian background proposer of a live session (thesis 1.4).
//!
//! At the start of every optimisation evaluation the engine asks for a
//! proposal computed on the optimiser's state at that moment
//! ([`crate::engine::Action::StartBackgroundProposal`]). [`McmcProposer`]
//! answers with [`hilbo_core::mcmc::compute_fully_bayesian`]: slice-sampled
//! GP hyperparameters `θ_s ~ p(θ | D)` and the acquisition averaged over
//! the samples,
//!
//! ```text
//! a(x) = (1/S) Σ_s a(x | θ_s, D),   x_next = argmax_x a(x)
//! ```
//!
//! instead of the single MAP `θ̂` of the fallback. If the proposal is ready
//! when the evaluation stops it is used (its data are one evaluation old);
//! otherwise the engine takes the MAP proposal on all data.
//!
//! The chain is seeded from the experiment's seed and the number of
//! observations in the state, so a proposal is a pure function of the
//! experiment and the state, and a session with `mcmc = true` is
//! reproducible from its seed.
//!
//! # References
//! - C. Liu (2018), thesis, 1.4 (fully Bayesian treatment of the
//!   hyperparameters, computed in the background).
//! - J. Snoek, H. Larochelle, R. P. Adams (2012), *Practical Bayesian
//!   Optimization of Machine Learning Algorithms*, NeurIPS (integrated
//!   acquisition over slice-sampled hyperparameters).

use hilbo_core::mcmc::{McmcConfig, McmcParams, compute_fully_bayesian};
use hilbo_core::optimizer::{OptimizerState, Proposal};

use crate::config::CheckedExperiment;
use crate::runner::BackgroundProposer;

/// Mixes the observation count into the chain seed.
const SEED_MIX: u64 = 0x9E37_79B9_7F4A_7C15;

/// A [`BackgroundProposer`] that runs the fully Bayesian proposal.
#[derive(Debug, Clone)]
pub struct McmcProposer {
    config: McmcConfig,
    computed: usize,
    last_error: Option<String>,
}

impl McmcProposer {
    /// A proposer with these chain settings; the chain seed of a state with
    /// `n` observations is `seed ^ (n * 0x9E3779B97F4A7C15)`.
    pub fn new(config: McmcConfig) -> Self {
        Self {
            config,
            computed: 0,
            last_error: None,
        }
    }

    /// The chain of the experiment: its `mcmc_samples` and `mcmc_burn_in`
    /// (checked with the experiment), the other settings of
    /// [`McmcParams::default`] (thinning 2), seeded from its seed.
    pub fn from_experiment(experiment: &CheckedExperiment) -> Self {
        Self::new(experiment.mcmc_chain().clone())
    }

    /// The chain settings.
    pub fn params(&self) -> &McmcParams {
        self.config.params()
    }

    /// Proposals computed so far.
    pub fn computed(&self) -> usize {
        self.computed
    }

    /// Why the last proposal failed, if it did.
    pub fn last_error(&self) -> Option<&str> {
        self.last_error.as_deref()
    }
}

impl BackgroundProposer for McmcProposer {
    fn propose(&mut self, state: &OptimizerState) -> Option<Proposal> {
        let n = state.observations.len() as u64;
        let seed = self.config.params().seed ^ n.wrapping_mul(SEED_MIX);
        let config = self.config.clone().with_seed(seed);
        match compute_fully_bayesian(state, &config) {
            Ok(p) => {
                self.computed += 1;
                self.last_error = None;
                Some(p)
            }
            Err(e) => {
                self.last_error = Some(e.to_string());
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hilbo_core::optimizer::ProposalSource;

    use crate::testing::optimizer_state as state;

    #[test]
    fn proposals_are_fully_bayesian_inside_the_space_and_reproducible() {
        let cfg = McmcParams {
            burn_in: 4,
            samples: 3,
            thinning: 1,
            ..McmcParams::default()
        }
        .check()
        .expect("valid");
        let s = state(6);
        let mut a = McmcProposer::new(cfg.clone().with_seed(3));
        let mut b = McmcProposer::new(cfg.with_seed(3));
        let pa = a.propose(&s).expect("a proposal");
        let pb = b.propose(&s).expect("a proposal");
        assert_eq!(pa.x, pb.x, "same seed and state, same proposal");
        assert!(matches!(
            pa.source,
            ProposalSource::FullyBayesian { samples: 3 }
        ));
        assert!(s.space.check(&pa.x).is_ok());
        assert_eq!(pa.observations, 6);
        assert_eq!(a.computed(), 1);
    }

    #[test]
    fn the_experiment_sets_the_chain() {
        let raw = crate::config::ExperimentConfig {
            seed: 11,
            mcmc_samples: 5,
            mcmc_burn_in: 7,
            ..Default::default()
        };
        let p = McmcProposer::from_experiment(&raw.check().expect("valid"));
        assert_eq!(p.params().samples, 5);
        assert_eq!(p.params().burn_in, 7);
        assert_eq!(p.params().seed, 11);
        assert_eq!(p.params().thinning, McmcParams::default().thinning);
    }

    #[test]
    fn no_data_is_no_proposal_with_a_reason() {
        let mut p = McmcProposer::new(McmcConfig::default());
        assert!(p.propose(&state(0)).is_none());
        assert!(p.last_error().is_some());
    }
}
