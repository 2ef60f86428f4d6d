//! The `hilbo` command line.
//!
//! Raw arguments are parsed by clap into one `Args` struct per subcommand
//! (in `cmd/`), each of which turns them into checked library configs before
//! anything runs. `main` prints the error chain on failure and exits non-zero.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;
mod files;
mod output;

/// Human-in-the-loop Bayesian optimisation with an estimator stopping process.
#[derive(Debug, Parser)]
#[command(name = "hilbo", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run a live session (default: the built-in virtual subject).
    Run(cmd::run::Args),
    /// A session journal's evaluations, proposals and summary (table, JSON, CSV).
    Export(cmd::export::Args),
    /// Re-run a journal's stopping decisions, or what-if with another rule.
    Replay(cmd::replay::Args),
    /// Propose the next setting from a history of evaluations.
    Suggest(cmd::suggest::Args),
    /// Gaussian-process posterior and log marginal likelihood.
    Posterior(cmd::posterior::Args),
    /// Run the metabolic cost estimator over recorded breaths.
    Estimate(cmd::estimate::Args),
    /// Gittins index of a Beta state, or the whole table.
    Gittins(cmd::gittins::Args),
    /// Value of a benchmark function.
    Function(cmd::function::Args),
    /// The assistance force profile of a parameter setting.
    Profile(cmd::profile::Args),
    /// One configuration of the time-budgeted simulation, many trials.
    Simulate(cmd::simulate::Args),
    /// The live protocol on the virtual population, paired across configurations.
    Study(cmd::study::Args),
    /// A grid of simulated configurations (Appendix D), resumable, in shards.
    Sweep(cmd::sweep::Args),
    /// Report of a sweep folder: merged results, figures, summary table.
    Report(cmd::report::Args),
}

/// Die quietly, as other command-line tools do, when the reader of standard
/// output goes away (`hilbo export j.sqlite | head`): Rust ignores SIGPIPE,
/// which turns every later `println!` into a panic with a backtrace.
fn default_sigpipe() {
    #[cfg(unix)]
    // SAFETY: called in `main` before any thread exists; restoring a
    // signal's default disposition has no other effect on the process.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // A live session keeps running (and zeroes the device at its end)
    // whatever happens to its standard output.
    if !matches!(cli.command, Command::Run(_)) {
        default_sigpipe();
    }
    let result = match cli.command {
        Command::Run(a) => cmd::run::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::Replay(a) => cmd::replay::run(a),
        Command::Suggest(a) => cmd::suggest::run(a),
        Command::Posterior(a) => cmd::posterior::run(a),
        Command::Estimate(a) => cmd::estimate::run(a),
        Command::Gittins(a) => cmd::gittins::run(a),
        Command::Function(a) => cmd::function::run(a),
        Command::Profile(a) => cmd::profile::run(a),
        Command::Simulate(a) => cmd::simulate::run(a),
        Command::Study(a) => cmd::study::run(a),
        Command::Sweep(a) => cmd::sweep::run(a),
        Command::Report(a) => cmd::report::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err}");
            for cause in err.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::FAILURE
        }
    }
}
