//! One module per subcommand: `Args` (clap) and `run(args)`.

pub mod estimate;
pub mod export;
pub mod function;
pub mod gittins;
pub mod posterior;
pub mod profile;
pub mod replay;
pub mod report;
pub mod run;
pub mod simulate;
pub mod study;
pub mod suggest;
pub mod sweep;
