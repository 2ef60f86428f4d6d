//! Ticks and operator commands: cart silence (zero assistance and a held
//! evaluation until breaths return), the release of a hold (the evaluation
//! restarts its estimate), pause, resume, skip, stop and override.

use hilbo_core::stopping::StopReason;

use crate::device::{DeviceCommand, ProfileParams};

use super::{
    Action, AlarmKind, Engine, OperatorCommand, PROPOSAL_LATE_S, Phase, Proposer, guard_ok,
};

impl Engine {
    pub(super) fn on_tick(&mut self, out: &mut Vec<Action>) {
        if self.phase == Phase::Break && self.time_s >= self.break_end_s {
            self.start_optimisation(out);
            return;
        }
        if let Some((job, at, false)) = self.map_job {
            // During the break the proposal is not needed yet.
            if self.phase != Phase::Break && self.time_s - at >= PROPOSAL_LATE_S {
                self.map_job = Some((job, at, true));
                self.alarm(
                    AlarmKind::ProposalLate,
                    format!(
                        "the MAP proposal is not ready {:.0} s after the evaluation ended; the device keeps the last setting and no breath is attributed until it arrives",
                        self.time_s - at
                    ),
                    out,
                );
            }
        }
        let measuring = matches!(
            self.phase,
            Phase::Exploration | Phase::Optimisation | Phase::Validation
        );
        let silence = self.config.silence_s();
        let since = self
            .current
            .as_ref()
            .map(|c| c.start_s.max(self.last_breath_s))
            .unwrap_or(self.last_breath_s);
        if measuring && !self.silent && !self.paused && self.time_s - since > silence {
            self.silent = true;
            self.alarm(
                AlarmKind::CartSilent,
                format!(
                    "no breath for {:.0} s (limit {silence} s): zero assistance, evaluation held",
                    self.time_s - since
                ),
                out,
            );
            out.push(Action::SetDevice {
                command: DeviceCommand::ZeroAssistance,
            });
            if let Some(c) = self.current.as_mut() {
                c.held.get_or_insert_with(|| "cart_silent".into());
            }
        }
        if self.phase == Phase::Validation {
            // A validation condition also ends on time without breaths.
            let d = self.config.validation_duration_s();
            if self
                .current
                .as_ref()
                .is_some_and(|c| c.held.is_none() && self.time_s - c.start_s >= d + silence)
            {
                self.finish_current(StopReason::Duration, out);
                self.start_validation_condition(out);
            }
        }
    }

    /// A hold (pause, silence, device fault) ended: release the evaluation
    /// and restart its estimate once no other hold remains.
    pub(super) fn release_hold(&mut self, out: &mut Vec<Action>) {
        let other = self.paused || self.silent || self.device_fault;
        let Some(c) = self.current.as_mut() else {
            return;
        };
        if c.held.is_none() {
            return;
        }
        if other {
            c.held = Some(
                if self.paused {
                    "paused"
                } else if self.silent {
                    "cart_silent"
                } else {
                    "device_fault"
                }
                .into(),
            );
            return;
        }
        c.held = None;
        c.start_s = self.time_s;
        c.powers.clear();
        c.gases.clear();
        c.estimates.clear();
        c.statistics.clear();
        let command = match c
            .setting
            .as_ref()
            .and_then(|x| ProfileParams::from_slice(x).ok())
        {
            Some(p) => DeviceCommand::Assist(p),
            None => DeviceCommand::ZeroAssistance,
        };
        out.push(Action::SetDevice { command });
        let phase = c.phase;
        self.reset_measurement(phase);
    }

    pub(super) fn on_command(&mut self, command: &OperatorCommand, out: &mut Vec<Action>) {
        match command {
            OperatorCommand::Pause => {
                if !self.paused {
                    self.paused = true;
                    out.push(Action::SetDevice {
                        command: DeviceCommand::ZeroAssistance,
                    });
                    if let Some(c) = self.current.as_mut() {
                        c.held = Some("paused".into());
                    }
                }
            }
            OperatorCommand::Resume => {
                if self.paused {
                    self.paused = false;
                    self.release_hold(out);
                }
            }
            OperatorCommand::Skip => {
                if self.current.is_some() {
                    self.finish_current(StopReason::Skipped, out);
                    self.advance(out);
                }
            }
            OperatorCommand::Stop => self.finish_session(out),
            OperatorCommand::Invalidate { evaluation, reason } => {
                self.on_invalidate(*evaluation, reason, out)
            }
            OperatorCommand::Override { setting } => {
                if guard_ok(&self.config, setting) {
                    self.override_setting = Some(setting.clone());
                    out.push(Action::ProposalMade {
                        source: Proposer::Operator,
                        setting: setting.clone(),
                        data_age: 0,
                    });
                } else {
                    let why = self
                        .config
                        .space()
                        .check(setting)
                        .err()
                        .map(|e| e.to_string())
                        .or_else(|| {
                            ProfileParams::from_slice(setting)
                                .err()
                                .map(|e| e.to_string())
                        })
                        .or_else(|| {
                            ProfileParams::from_slice(setting).ok().and_then(|p| {
                                self.config
                                    .guard()
                                    .check(&DeviceCommand::Assist(p))
                                    .err()
                                    .map(|e| e.to_string())
                            })
                        })
                        .unwrap_or_default();
                    self.alarm(
                        AlarmKind::OverrideRefused,
                        format!("override {setting:?} refused: {why}"),
                        out,
                    );
                }
            }
        }
    }
}
