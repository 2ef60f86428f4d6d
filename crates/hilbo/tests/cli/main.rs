//! The command-line tests, one binary: each module runs the real `hilbo`
//! binary the way a user would. One binary rather than one per file keeps
//! the link (and the disk it takes) to one copy of the dependency tree.

mod common;
mod config_strict;
mod dashboard;
mod dashboard_access;
mod dashboard_report;
mod estimate;
mod export;
mod function;
mod fuzz_inputs;
mod gittins;
mod journal_damage;
mod posterior;
mod profile;
mod replay;
mod run;
mod run_cmaes;
mod run_early_kill;
mod run_feasible;
mod run_hostile_clock;
mod run_invalidate;
mod run_kill;
mod run_live;
mod run_load;
mod run_mcmc;
mod run_prior;
mod run_sources;
mod simulate;
mod study;
mod study_external;
mod suggest;
mod validation;
