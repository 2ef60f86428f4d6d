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
pub mod virtual_source;
