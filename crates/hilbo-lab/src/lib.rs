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
    use crate::runner::{RunOptions, SubjectFactory};

    /// [`RunOptions::default`] with `hilbo_sim`'s virtual subject.
    pub(crate) fn options() -> RunOptions {
        RunOptions {
            subject: Some(SubjectFactory::new(hilbo_sim::breaths::default_stream)),
            ..RunOptions::default()
        }
    }
}
