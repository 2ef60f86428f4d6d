//! `hilbo run`: a live session, by default the built-in experiment on the
//! virtual subject with the simulated device and a simulated clock.

use std::path::PathBuf;

use anyhow::Context;

use hilbo_lab::clock::Speed;
use hilbo_lab::config::ExperimentConfig;
use hilbo_lab::dashboard::{Dashboard, DashboardOptions};
use hilbo_lab::device::DeviceTarget;
use hilbo_lab::engine::{Action, Engine, Event};
use hilbo_lab::journal::{Journal, SessionMeta};
use hilbo_lab::mcmc_proposer::McmcProposer;
use hilbo_lab::runner::{
    BackgroundProposer, DEFAULT_JOURNAL, RunOptions, SessionHooks, SubjectFactory, run_external,
    run_virtual,
};
use hilbo_lab::source::{SourceOptions, SourceSpec};

use crate::output::{fmt_setting, print_json, print_session_summary};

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
    /// Breath source: `virtual` (the virtual subject), `tcp://127.0.0.1:PORT`
    /// (a cart bridge sends CSV or JSON lines; port 0: any free port, printed
    /// on stderr), `file:PATH` (a replay), `cosmed-live:DIR` (COSMED Omnia's
    /// real-time output folder, followed as it grows) or `parvo-live:FILE`
    /// (the CSV Parvo TrueOne writes as the test runs, followed). Default:
    /// `virtual`, or on `--resume` the journaled session's source.
    #[arg(long)]
    source: Option<String>,
    /// Device: `sim` or `udp://HOST:PORT[?mode=raw|framed]`.
    #[arg(long, default_value = "sim")]
    device: String,
    /// Speed: a factor (`60`, `1` = real time) or `max`. Virtual subject:
    /// the simulated clock (default 60). File replay: the pacing of the
    /// breaths (default `max`). TCP and live cart files: how much faster
    /// than real time the cart runs, for silence detection only (default 1).
    #[arg(long)]
    speed: Option<String>,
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
    /// Journals of earlier subjects' sessions: their evaluations inform
    /// this person's model through a population prior mean whose weight
    /// falls as this person's data disagree (`[prior]` of the config,
    /// `docs/priors.md`). Replaces the config's `prior.from`.
    #[arg(long, num_args = 1.., value_name = "JOURNAL", conflicts_with = "resume")]
    prior_from: Vec<PathBuf>,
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

fn progress(engine: &Engine, event: &Event, actions: &[Action]) {
    if let Event::Malformed { reason, .. } = event {
        println!(
            "[{:>7.1} min] malformed {reason}",
            engine.snapshot().time_s / 60.0
        );
    }
    for a in actions {
        match a {
            Action::BreathRejected { time_s, reason } => {
                println!(
                    "[{:>7.1} min] breath at {time_s} s rejected: {reason}",
                    engine.snapshot().time_s / 60.0
                )
            }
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
                if let Some(why) = &e.invalid {
                    println!("            #{} is invalid: {why}", e.index);
                }
            }
            Action::EvaluationInvalidated(e) => {
                println!(
                    "[{:>7.1} min] #{} marked invalid: {}",
                    engine.snapshot().time_s / 60.0,
                    e.index,
                    e.invalid.as_deref().unwrap_or_default()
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

/// What `hilbo run` shows: progress lines on stdout (none with `--json`),
/// transport notices on stderr.
struct Console {
    json: bool,
}

impl SessionHooks for Console {
    fn observe(&mut self, engine: &Engine, event: &Event, actions: &[Action], live: bool) {
        if live && !self.json {
            progress(engine, event, actions)
        }
    }

    fn notice(&mut self, message: &str) {
        eprintln!("hilbo run: {message}");
    }
}

/// The hooks of a session (progress lines, operator input).
fn build_hooks(args: &Args) -> Box<dyn SessionHooks> {
    Box::new(Console { json: args.json })
}

/// The source, config and proposer of a session.
struct Plan {
    source_text: String,
    source: SourceSpec,
    speed: Speed,
    speed_text: String,
    config: ExperimentConfig,
    journal: PathBuf,
    resume: bool,
}

fn plan(args: &Args) -> anyhow::Result<Plan> {
    let (journal, resume) = match &args.resume {
        Some(p) => (p.clone(), true),
        None => (args.journal.clone(), false),
    };
    let (config, journaled_source) = if resume {
        // Opened for writing, so that a damaged journal is refused here,
        // before anything reads it, and an intact one has its log folded in.
        let j =
            Journal::open(&journal).with_context(|| format!("opening {}", journal.display()))?;
        let config: ExperimentConfig = j
            .config()
            .with_context(|| format!("reading the config of {}", journal.display()))?;
        let source = Some(j.info().meta.source.clone()).filter(|s| !s.is_empty());
        if j.wal().wal_bytes > 0 {
            eprintln!(
                "hilbo run: {} events recovered from {} and its write-ahead log ({} frames, folded into the file)",
                j.event_count(),
                journal.display(),
                j.wal().frames_recovered
            );
        }
        (config, source)
    } else {
        let mut config = match &args.config {
            Some(path) => ExperimentConfig::from_file(path)?,
            None => ExperimentConfig::default(),
        };
        if let Some(seed) = args.seed {
            config.seed = seed;
        }
        if let Some(b) = args.budget_min {
            config.budget_min = b;
        }
        let config_dir = args
            .config
            .as_deref()
            .and_then(|p| p.parent())
            .map(PathBuf::from)
            .unwrap_or_default();
        hilbo_lab::prior::prepare(&mut config, &args.prior_from, &config_dir)?;
        (config, None)
    };
    let source_text = args
        .source
        .clone()
        .or(journaled_source)
        .unwrap_or_else(|| "virtual".into());
    let live = ["tcp://", "cosmed-live:", "parvo-live:"];
    let default_speed = if live.iter().any(|p| source_text.starts_with(p)) {
        "1"
    } else if source_text.starts_with("file:") {
        "max"
    } else {
        "60"
    };
    let speed_text = args.speed.clone().unwrap_or_else(|| default_speed.into());
    let speed = Speed::parse(&speed_text).with_context(|| format!("--speed {speed_text}"))?;
    let source = SourceSpec::parse_with(
        &source_text,
        &SourceOptions {
            pacing: speed,
            ..SourceOptions::default()
        },
    )
    .with_context(|| format!("--source {source_text}"))?;
    // A bad config or source is reported as such, before the journal.
    config.clone().check().map_err(|e| match &args.config {
        Some(path) if !resume => e.in_file(path),
        _ => e,
    })?;
    if !resume {
        config.check_new_session().map_err(|e| match &args.config {
            Some(path) => e.in_file(path),
            None => e,
        })?;
    }
    source.check_input()?;
    if !resume
        && Journal::discard_incomplete(&journal)
            .with_context(|| format!("replacing {}", journal.display()))?
    {
        eprintln!(
            "hilbo run: {} had no complete journal header (its creation was killed before anything was recorded); starting afresh",
            journal.display()
        );
    }
    if !resume && journal.exists() {
        anyhow::bail!(
            "the journal {} exists already: pass --resume {} to continue it, or another --journal",
            journal.display(),
            journal.display()
        );
    }
    Ok(Plan {
        source_text,
        source,
        speed,
        speed_text,
        config,
        journal,
        resume,
    })
}

/// Run `hilbo run`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device =
        DeviceTarget::parse(&args.device).with_context(|| format!("--device {}", args.device))?;
    // Checked before touching the journal, so a bad config leaves no file.
    let plan = plan(&args)?;
    let checked = plan.config.clone().check()?;
    let mut mcmc = checked
        .mcmc()
        .then(|| McmcProposer::from_experiment(&checked));
    let proposer = mcmc.as_mut().map(|p| p as &mut dyn BackgroundProposer);
    let options = RunOptions {
        speed: plan.speed,
        journal: Some(plan.journal.clone()),
        resume: plan.resume,
        device,
        meta: SessionMeta {
            program: format!("hilbo {}", env!("CARGO_PKG_VERSION")),
            source: plan.source_text.clone(),
            device: args.device.clone(),
            seed: Some(plan.config.seed),
            note: None,
        },
        subject: Some(SubjectFactory::new(hilbo_sim::breaths::default_stream)),
        ..RunOptions::default()
    };
    if !args.json {
        let who = match plan.source {
            SourceSpec::Virtual => format!("virtual subject (seed {})", plan.config.seed),
            _ => format!("source {} (seed {})", plan.source_text, plan.config.seed),
        };
        println!(
            "hilbo run: {who}, device {}, speed {}, MCMC {}, journal {}",
            args.device,
            plan.speed_text,
            if checked.mcmc() { "on" } else { "off" },
            plan.journal.display()
        );
        if !plan.resume {
            println!("hilbo run: {}", protocol_line(&checked));
        }
        if let Some(p) = checked.prior() {
            let labels: Vec<&str> = p.sources.iter().map(|s| s.label.as_str()).collect();
            println!(
                "hilbo run: prior from {} earlier subjects ({} evaluations: {}), weight prior N({}, {}^2)",
                p.sources.len(),
                p.y.len(),
                labels.join(", "),
                p.settings.weight_mean,
                p.settings.weight_sd
            );
            eprintln!(
                "hilbo run: note: on the virtual population of docs/study.md a prior from earlier \
                 subjects has lowered the share of the achievable reduction reached by the \
                 default session (docs/priors.md)"
            );
        }
    }
    let mut console = build_hooks(&args);
    let dashboard = start_dashboard(&args)?;
    let mut with_dashboard;
    let hooks: &mut dyn SessionHooks = match &dashboard {
        Some(d) => {
            with_dashboard = d.hooks(console.as_mut());
            &mut with_dashboard
        }
        None => console.as_mut(),
    };
    let summary = match &plan.source {
        SourceSpec::Virtual => run_virtual(plan.config, &options, proposer, hooks)?,
        spec => run_external(plan.config, &options, spec, proposer, hooks)?,
    };
    if args.json {
        print_json(&summary)?;
    } else {
        print_session_summary("session summary", &summary);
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

/// How a new session proposes and measures, for the operator: the
/// acquisition (or CMA-ES) and the measurement rule. (A resumed journal of
/// an older engine protocol proposes as it was run, so this is printed for
/// new sessions only.)
fn protocol_line(checked: &hilbo_lab::config::CheckedExperiment) -> String {
    use hilbo_core::acquisition::AcquisitionKind;
    use hilbo_core::stopping::RuleKind;
    if checked.cmaes().is_some() {
        return "proposals by CMA-ES, fixed measurement windows".into();
    }
    let acquisition = match checked.optimizer_params().acquisition {
        AcquisitionKind::LowerConfidenceBound { beta } => {
            format!("the lower confidence bound (mean - {beta} sd)")
        }
        AcquisitionKind::LogExpectedImprovement { xi } => {
            format!("log expected improvement (xi {xi})")
        }
        AcquisitionKind::ExpectedImprovement { xi } => format!("expected improvement (xi {xi})"),
        AcquisitionKind::ProbabilityOfImprovement { xi } => {
            format!("probability of improvement (xi {xi})")
        }
    };
    let rule = checked.rule();
    let measuring = match (rule.kind(), rule.threshold()) {
        (RuleKind::Fixed, _) | (_, None) => {
            format!(
                "every setting measured for {} breaths",
                checked.max_breaths()
            )
        }
        (kind, Some(t)) => format!(
            "settings measured up to {} breaths, stopped early by the {} rule (threshold {t})",
            checked.max_breaths(),
            kind.name()
        ),
    };
    format!("proposals by {acquisition}; {measuring}")
}
