//! # hilbo-lab
//!
//! The live session: experiment configuration, the sans-IO session engine,
//! breath sources (metabolic cart bridges, file replay, the virtual subject),
//! the device link, the crash-safe journal and the operator dashboard
//! (thesis Chapter 4).
#![warn(missing_docs)]

pub mod breaths;
pub mod clock;
pub mod config;
pub mod dashboard;
pub mod device;
pub mod engine;
pub mod export;
pub mod journal;
pub mod journal_replay;
pub mod mcmc_proposer;
pub mod prior;
pub mod replay;
pub mod runner;
pub mod source;

/// What the crate's tests share: a session on `hilbo_sim`'s virtual subject.
#[cfg(test)]
pub(crate) mod testing {
    use hilbo_core::optimizer::{Optimizer, OptimizerParams, OptimizerState};

    use crate::runner::{RunOptions, SubjectFactory};

    /// [`RunOptions::default`] with `hilbo_sim`'s virtual subject.
    pub(crate) fn options() -> RunOptions {
        RunOptions {
            subject: Some(SubjectFactory::new(hilbo_sim::breaths::default_stream)),
            ..RunOptions::default()
        }
    }

    /// The state of a default optimiser on the device space told `n`
    /// evaluations of a bowl (deterministic points spread over the cube).
    pub(crate) fn optimizer_state(n: usize) -> OptimizerState {
        let space = crate::device::default_space();
        let mut opt = Optimizer::new(
            space.clone(),
            OptimizerParams::default().check().expect("default params"),
        );
        for i in 0..n {
            let u: Vec<f64> = (0..space.dim())
                .map(|d| ((i * 7 + d * 3) % 11) as f64 / 10.0)
                .collect();
            let x = space.from_unit(&u).expect("in the cube");
            let y = 300.0 + u.iter().map(|v| (v - 0.4) * (v - 0.4)).sum::<f64>() * 50.0;
            opt.tell(&x, y, 4.0).expect("told");
        }
        opt.state()
    }
}
