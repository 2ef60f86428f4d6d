//! The session model the dashboard shows: everything a page needs, built
//! from the runner's hooks (every event, replayed ones included), so that a
//! reload, a second browser or a resumed session shows the same state.

use serde::{Deserialize, Serialize};

use crate::device::DeviceCommand;
use crate::device::profile::ForceProfile;
use crate::engine::view::PosteriorSlices;
use crate::engine::{
    Action, AlarmRecord, Engine, EvaluationRecord, Event, OperatorCommand, Phase, Proposer, Summary,
};

/// Points per GP posterior slice.
pub const SLICE_POINTS: usize = 50;
/// Points of a sampled force profile (every whole percent of the gait cycle).
pub const PROFILE_POINTS: usize = 101;
/// Rejected breaths kept for the page (the newest).
pub const REJECTED_KEPT: usize = 50;

/// A parameter of the space, for the page's labels and the override form.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ParameterInfo {
    /// Name.
    pub name: String,
    /// Unit, if any.
    pub unit: Option<String>,
    /// Lower bound.
    pub lower: f64,
    /// Upper bound.
    pub upper: f64,
}

/// What does not change during a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionInfo {
    /// Unit of the costs (`W` or `W/kg`).
    pub unit: String,
    /// The stopping rule: `gittins`, `offset` or `fixed`.
    pub rule_kind: String,
    /// The stopping rule in words, with its threshold and which way it stops.
    pub rule: String,
    /// The parameters, in Table 4.1 order.
    pub parameters: Vec<ParameterInfo>,
    /// Maximum breaths per evaluation.
    pub max_breaths: usize,
    /// Breaths before a stop is allowed.
    pub min_breaths: usize,
    /// Maximum peak force (N) the device may receive.
    pub max_peak_force_n: f64,
    /// The seed.
    pub seed: u64,
}

/// The evaluation being measured, as columns for the charts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurrentView {
    /// Index.
    pub index: usize,
    /// Phase.
    pub phase: Phase,
    /// Setting (`None`: zero assistance).
    pub setting: Option<Vec<f64>>,
    /// Who chose it.
    pub proposer: Proposer,
    /// Start of the current measurement (s, session time).
    pub start_s: f64,
    /// Why it is held (`paused`, `cart_silent`, `device_fault`), if it is.
    pub held: Option<String>,
    /// The invalid evaluation it measures again, if it is a re-measure.
    #[serde(default)]
    pub remeasure_of: Option<usize>,
    /// Seconds since the parameter change, per accepted breath.
    pub elapsed_s: Vec<f64>,
    /// Measured power per breath.
    pub power: Vec<f64>,
    /// Estimated steady-state cost after each breath.
    pub mean: Vec<f64>,
    /// Its standard deviation.
    pub sd: Vec<f64>,
    /// The stopping statistic after each breath (`null` if undefined).
    pub statistic: Vec<f64>,
    /// The threshold it was compared with.
    pub threshold: Vec<f64>,
}

/// The incumbent the rule compares against.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IncumbentView {
    /// Setting.
    pub x: Vec<f64>,
    /// Posterior mean of its cost.
    pub mean: f64,
    /// Posterior standard deviation.
    pub sd: f64,
}

/// A force profile as sent (or to be sent) to the device.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProfileView {
    /// The six parameters (`None`: zero assistance).
    pub params: Option<Vec<f64>>,
    /// % gait cycle.
    pub percent: Vec<f64>,
    /// Force (N).
    pub force_n: Vec<f64>,
}

impl ProfileView {
    /// The sampled profile of `setting` (zero force for `None` or a setting
    /// the profile refuses).
    pub fn of(setting: Option<&[f64]>, max_peak_force_n: f64) -> Self {
        let percent: Vec<f64> = (0..PROFILE_POINTS)
            .map(|i| 100.0 * i as f64 / (PROFILE_POINTS - 1) as f64)
            .collect();
        let profile = setting.and_then(|x| {
            crate::device::ProfileParams::from_slice(x)
                .ok()
                .and_then(|p| ForceProfile::new(p, max_peak_force_n).ok())
        });
        let force_n = match &profile {
            Some(p) => percent.iter().map(|&t| p.force_at(t)).collect(),
            None => vec![0.0; percent.len()],
        };
        Self {
            params: profile.map(|p| p.params().to_array().to_vec()),
            percent,
            force_n,
        }
    }
}

/// A breath the filter rejected.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RejectedBreath {
    /// Session time (s; `null` if the breath had none).
    pub time_s: f64,
    /// Why.
    pub reason: String,
}

/// An operator command as journaled.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CommandRecord {
    /// Session time (s).
    pub time_s: f64,
    /// The command.
    pub command: OperatorCommand,
}

/// Everything the page shows, sent whole to every browser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DashboardState {
    /// Increases with every observed event.
    pub version: u64,
    /// `true` while a session runs and takes commands; `false` in a static
    /// report and once the session is over.
    pub live: bool,
    /// The experiment (`None` before the first event).
    pub session: Option<SessionInfo>,
    /// Phase.
    pub phase: Phase,
    /// Session time (s).
    pub time_s: f64,
    /// Optimisation budget (s).
    pub budget_s: f64,
    /// Optimisation budget left (s).
    pub budget_left_s: f64,
    /// Operator pause in force.
    pub paused: bool,
    /// Accepted breaths.
    pub breaths_accepted: usize,
    /// Rejected breaths.
    pub breaths_rejected: usize,
    /// Malformed lines.
    pub malformed: usize,
    /// The current evaluation.
    pub current: Option<CurrentView>,
    /// The incumbent the stopping rule compares against.
    pub incumbent: Option<IncumbentView>,
    /// Finished evaluations.
    pub evaluations: Vec<EvaluationRecord>,
    /// Alarms, oldest first.
    pub alarms: Vec<AlarmRecord>,
    /// The newest rejected breaths, oldest first.
    pub rejected: Vec<RejectedBreath>,
    /// The profile last sent to the device.
    pub device_now: ProfileView,
    /// The next setting's profile, once chosen.
    pub device_next: Option<ProfileView>,
    /// GP posterior slices through the incumbent (after the first told
    /// evaluation).
    pub slices: Option<PosteriorSlices>,
    /// Operator commands, oldest first.
    pub commands: Vec<CommandRecord>,
    /// The summary, once the session is done.
    pub summary: Option<Summary>,
}

impl Default for DashboardState {
    fn default() -> Self {
        Self {
            version: 0,
            live: false,
            session: None,
            phase: Phase::Idle,
            time_s: 0.0,
            budget_s: 0.0,
            budget_left_s: 0.0,
            paused: false,
            breaths_accepted: 0,
            breaths_rejected: 0,
            malformed: 0,
            current: None,
            incumbent: None,
            evaluations: Vec::new(),
            alarms: Vec::new(),
            rejected: Vec::new(),
            device_now: ProfileView::of(None, 0.0),
            device_next: None,
            slices: None,
            commands: Vec::new(),
            summary: None,
        }
    }
}

/// Builds a [`DashboardState`] from the engine and the events it handled.
#[derive(Debug, Clone, Default)]
pub struct SessionModel {
    state: DashboardState,
    slices_due: bool,
}

impl SessionModel {
    /// An empty model.
    pub fn new() -> Self {
        Self::default()
    }

    /// The state to show.
    pub fn state(&self) -> &DashboardState {
        &self.state
    }

    /// Mark the state as served by a running session (or not).
    pub fn set_live(&mut self, live: bool) {
        self.state.live = live;
    }

    /// Take in one handled event: the engine after it and its actions.
    /// The posterior slices are recomputed only when the model changed (an
    /// evaluation finished) and only for a live event or at the session's
    /// end, so a long replay computes them once.
    pub fn observe(&mut self, engine: &Engine, event: &Event, actions: &[Action], live: bool) {
        let max_force = engine.config().guard().max_peak_force_n();
        if self.state.session.is_none() {
            self.state.session = Some(session_info(engine));
        }
        for a in actions {
            match a {
                Action::SetDevice { command } => {
                    let x = match command {
                        DeviceCommand::Assist(p) => Some(p.to_array().to_vec()),
                        _ => None,
                    };
                    self.state.device_now = ProfileView::of(x.as_deref(), max_force);
                }
                Action::BreathRejected { time_s, reason } => {
                    self.state.rejected.push(RejectedBreath {
                        time_s: *time_s,
                        reason: reason.clone(),
                    });
                    let n = self.state.rejected.len();
                    if n > REJECTED_KEPT {
                        self.state.rejected.drain(..n - REJECTED_KEPT);
                    }
                }
                Action::EvaluationFinished(_) | Action::EvaluationInvalidated(_) => {
                    self.slices_due = true
                }
                Action::SessionFinished(s) => {
                    self.state.summary = Some(s.clone());
                    self.slices_due = true;
                }
                _ => {}
            }
        }
        if let Event::Command { time_s, command } = event {
            self.state.commands.push(CommandRecord {
                time_s: *time_s,
                command: command.clone(),
            });
        }
        let snap = engine.snapshot();
        self.state.phase = snap.phase;
        self.state.time_s = snap.time_s;
        self.state.budget_s = snap.budget_s;
        self.state.budget_left_s = snap.budget_left_s;
        self.state.paused = snap.paused;
        self.state.breaths_accepted = snap.breaths_accepted;
        self.state.breaths_rejected = snap.breaths_rejected;
        self.state.malformed = snap.malformed;
        self.state.alarms = snap.alarms;
        self.state.evaluations = snap.evaluations;
        self.state.incumbent = snap.incumbent.map(|i| IncumbentView {
            x: i.x,
            mean: i.estimate.mean(),
            sd: i.estimate.std_dev(),
        });
        self.state.current = snap.current.map(|c| CurrentView {
            index: c.index,
            phase: c.phase,
            setting: c.setting,
            proposer: c.proposer,
            start_s: c.start_s,
            held: c.held,
            remeasure_of: c.remeasure_of,
            elapsed_s: c.powers.iter().map(|p| p.0).collect(),
            power: c.powers.iter().map(|p| p.1).collect(),
            mean: c.estimates.iter().map(|e| e.mean()).collect(),
            sd: c.estimates.iter().map(|e| e.std_dev()).collect(),
            statistic: c.statistics.iter().map(|s| s.0).collect(),
            threshold: c.statistics.iter().map(|s| s.1).collect(),
        });
        self.state.device_next = snap
            .next_setting
            .as_deref()
            .map(|x| ProfileView::of(Some(x), max_force));
        if self.slices_due && (live || snap.phase == Phase::Done) {
            self.refresh_slices(engine);
        }
        self.state.version += 1;
    }

    /// Recompute the posterior slices now (after a replay, for a report).
    pub fn refresh_slices(&mut self, engine: &Engine) {
        self.slices_due = false;
        if let Ok(s) = engine.posterior_slices(SLICE_POINTS) {
            self.state.slices = Some(s);
        }
    }

    /// Whether slices are due (an evaluation finished since the last
    /// computation).
    pub fn slices_due(&self) -> bool {
        self.slices_due
    }
}

/// The rule in words: which statistic, its threshold, which way it stops.
fn describe_rule(config: &crate::config::CheckedExperiment) -> String {
    use hilbo_core::stopping::RuleKind;
    let adaptive = if config.adaptive() {
        ", per-step thresholds adapted after exploration (Algorithm 2)"
    } else {
        ""
    };
    let rule = config.rule();
    let threshold = rule
        .threshold()
        .map_or_else(|| "per step".to_string(), |t| t.to_string());
    match rule.kind() {
        RuleKind::Gittins => format!(
            "Gittins index, success threshold T = {threshold}{adaptive}: continues while the index is above its threshold V"
        ),
        RuleKind::Offset => format!(
            "sigma-offset, K = {threshold}{adaptive}: stops when z = (mu_t - mu*) / sigma rises above K"
        ),
        RuleKind::Fixed => format!("fixed window of {} breaths", rule.max_measurements()),
    }
}

fn session_info(engine: &Engine) -> SessionInfo {
    let config = engine.config();
    SessionInfo {
        unit: config.energy().unit().to_string(),
        rule_kind: config.rule().kind().name().to_string(),
        rule: describe_rule(config),
        parameters: config
            .space()
            .parameters()
            .iter()
            .map(|p| ParameterInfo {
                name: p.name().to_string(),
                unit: p.unit().map(str::to_string),
                lower: p.lower(),
                upper: p.upper(),
            })
            .collect(),
        max_breaths: config.max_breaths(),
        min_breaths: config.min_breaths(),
        max_peak_force_n: config.guard().max_peak_force_n(),
        seed: config.seed(),
    }
}
