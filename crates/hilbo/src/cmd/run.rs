//! `hilbo run`: a live session, by default the built-in experiment on the
//! virtual subject with the simulated device and a simulated clock.

use std::path::PathBuf;

use anyhow::Context;

use hilbo_lab::clock::Speed;
use hilbo_lab::config::ExperimentConfig;
use hilbo_lab::dashboard::{Dashboard, DashboardOptions};
use hilbo_lab::device::DeviceTarget;
use hilbo_lab::engine::{Action, Engine, Event, Summary};
use hilbo_lab::journal::SessionMeta;
use hilbo_lab::runner::{DEFAULT_JOURNAL, RunOptions, run_virtual};

use crate::output::print_json;

/// Arguments of `hilbo run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Experiment config (TOML); default: the built-in experiment.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed (overrides the config's).
    #[arg(long)]
    seed: Option<u64>,
    /// Journal file (created; must not exist).
    #[arg(long, default_value = DEFAULT_JOURNAL)]
    journal: PathBuf,
    /// Resume the session in this journal.
    #[arg(long, conflicts_with_all = ["config", "seed", "budget_min"])]
    resume: Option<PathBuf>,
    /// Breath source: `virtual` (the virtual subject).
    #[arg(long, default_value = "virtual")]
    source: String,
    /// Device: `sim` or `udp://HOST:PORT[?mode=raw|framed]`.
    #[arg(long, default_value = "sim")]
    device: String,
    /// Simulated clock speed: a factor (`60`, `1` = real time) or `max`.
    #[arg(long, default_value = "60")]
    speed: String,
    /// Optimisation budget in minutes (overrides the config's).
    #[arg(long)]
    budget_min: Option<f64>,
    /// Print the summary as JSON (no progress lines).
    #[arg(long)]
    json: bool,
    /// Serve the dashboard on this address (default 127.0.0.1:8470, or a
    /// free port if that one is taken). Off loopback it needs the printed token.
    #[arg(long, value_name = "IP:PORT", conflicts_with = "no_dashboard")]
    dashboard: Option<std::net::SocketAddr>,
    /// Do not serve the dashboard.
    #[arg(long)]
    no_dashboard: bool,
}

/// Start the dashboard and say where it is (on stderr under `--json`).
fn start_dashboard(args: &Args) -> anyhow::Result<Option<Dashboard>> {
    if args.no_dashboard {
        return Ok(None);
    }
    let options = match args.dashboard {
        Some(addr) => DashboardOptions {
            addr,
            fall_back: false,
        },
        None => DashboardOptions::default(),
    };
    let d = Dashboard::start(&options)?;
    let say = |line: String| {
        if args.json {
            eprintln!("{line}")
        } else {
            println!("{line}")
        }
    };
    if let Some(taken) = d.fell_back_from() {
        say(format!(
            "dashboard: {taken} is taken, listening on {} instead",
            d.local_addr()
        ));
    }
    say(format!("dashboard: {}", d.url()));
    if let Some(t) = d.token() {
        say(format!(
            "dashboard: listening on {}; every request needs the token {t}",
            d.local_addr()
        ));
    }
    Ok(Some(d))
}

fn fmt_setting(x: &[f64]) -> String {
    let v: Vec<String> = x.iter().map(|v| format!("{v:.2}")).collect();
    format!("[{}]", v.join(", "))
}

fn progress(engine: &Engine, _event: &Event, actions: &[Action]) {
    for a in actions {
        match a {
            Action::PhaseChanged { to, time_s, .. } => {
                println!("[{:>7.1} min] phase -> {to:?}", time_s / 60.0)
            }
            Action::EvaluationFinished(e) => {
                let snap = engine.snapshot();
                let est = e
                    .estimate
                    .map(|e| format!("{:.1} ± {:.1}", e.mean(), e.std_dev()))
                    .unwrap_or_else(|| "-".into());
                println!(
                    "[{:>7.1} min] {:?} #{} {} ({:?}): {} breaths, estimate {est} {}, ended by {}, {:.1} min left",
                    e.end_s / 60.0,
                    e.phase,
                    e.index,
                    fmt_setting(&e.setting),
                    e.proposer,
                    e.breaths,
                    engine.config().energy().unit(),
                    e.reason,
                    snap.budget_left_s / 60.0
                );
            }
            Action::Alarm(al) => {
                println!(
                    "[{:>7.1} min] ALARM {}: {}",
                    al.time_s / 60.0,
                    al.kind.as_str(),
                    al.message
                )
            }
            _ => {}
        }
    }
}

fn print_summary(s: &Summary) {
    println!("\nsession summary");
    if let (Some(x), Some(c)) = (&s.best_setting, &s.best_cost) {
        println!("  best setting    {}", fmt_setting(x));
        println!(
            "  estimated cost  {:.1} {} (95 % interval {:.1} to {:.1})",
            c.mean, s.unit, c.lower95, c.upper95
        );
    }
    if let (Some(b), Some(r)) = (&s.baseline_cost, s.reduction_pct) {
        println!(
            "  reduction       {r:.1} % against the baseline ({:.1} {})",
            b.mean, s.unit
        );
    }
    println!(
        "  time used       {:.1} min ({:.1} min optimising)",
        s.time_used_s / 60.0,
        s.optimisation_time_s / 60.0
    );
    println!(
        "  evaluations     {} ({} optimising; a fixed window would have completed {:.1}: {:.1} saved by stopping)",
        s.evaluations, s.optimisation_evaluations, s.fixed_window_evaluations, s.evaluations_saved
    );
    println!(
        "  breaths         {} accepted, {} rejected, {} malformed lines; {} alarms",
        s.breaths_accepted, s.breaths_rejected, s.malformed, s.alarms
    );
    if let Some(t) = hilbo_lab::export::validation_table(s) {
        println!("\nvalidation (thesis Table 4.2)");
        print!("{t}");
    }
}

/// Run `hilbo run`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.source != "virtual" {
        anyhow::bail!(
            "--source {}: only the virtual subject (`virtual`) is wired into `hilbo run` in this build",
            args.source
        );
    }
    let speed = Speed::parse(&args.speed).with_context(|| format!("--speed {}", args.speed))?;
    let device =
        DeviceTarget::parse(&args.device).with_context(|| format!("--device {}", args.device))?;
    let mut config = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            ExperimentConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?
        }
        None => ExperimentConfig::default(),
    };
    if let Some(seed) = args.seed {
        config.seed = seed;
    }
    if let Some(b) = args.budget_min {
        config.budget_min = b;
    }
    // Check before touching the journal, so a bad config leaves no file.
    config.clone().check()?;
    let (journal, resume) = match &args.resume {
        Some(p) => (p.clone(), true),
        None => {
            if args.journal.exists() {
                anyhow::bail!(
                    "the journal {} exists already: pass --resume {} to continue it, or another --journal",
                    args.journal.display(),
                    args.journal.display()
                );
            }
            (args.journal.clone(), false)
        }
    };
    let options = RunOptions {
        speed,
        journal: Some(journal.clone()),
        resume,
        device,
        meta: SessionMeta {
            program: format!("hilbo {}", env!("CARGO_PKG_VERSION")),
            source: args.source.clone(),
            device: args.device.clone(),
            seed: Some(config.seed),
            note: None,
        },
        ..RunOptions::default()
    };
    if !args.json {
        println!(
            "hilbo run: virtual subject (seed {}), device {}, speed {}, journal {}",
            config.seed,
            args.device,
            args.speed,
            journal.display()
        );
    }
    let json = args.json;
    let mut observer = |e: &Engine, ev: &Event, a: &[Action]| {
        if !json {
            progress(e, ev, a)
        }
    };
    let dashboard = start_dashboard(&args)?;
    let summary = match &dashboard {
        Some(d) => run_virtual(config, &options, None, &mut d.hooks(&mut observer))?,
        None => run_virtual(config, &options, None, &mut observer)?,
    };
    if json {
        print_json(&summary)?;
    } else {
        print_summary(&summary);
    }
    if let Some(d) = &dashboard {
        // The page shows the final state; an operator at a terminal keeps it
        // until Ctrl-C, a script or a test (no terminal on stdin) exits now.
        d.finish();
        if std::io::IsTerminal::is_terminal(&std::io::stdin()) {
            eprintln!(
                "the session is over; the dashboard stays at {} until Ctrl-C",
                d.url()
            );
            d.serve_until_ctrl_c()?;
        }
    }
    Ok(())
}
