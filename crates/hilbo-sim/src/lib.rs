//! # hilbo-sim
//!
//! Benchmark functions (Hartmann-6, Ackley, Levy, Branin; thesis Table 3.2),
//! the virtual subject used for dry runs, and the time-budgeted simulations of
//! the estimator stopping loop (thesis 3.5, Appendix D).
#![warn(missing_docs)]

pub mod breaths;
pub mod functions;
pub mod population;
pub mod report;
pub mod simulate;
pub mod study;
pub mod subject;
pub mod sweep;
