use std::io::{Read, Write};

use super::*;
use crate::config::{ExperimentConfig, ExplorationSpec};
use crate::engine::Phase;
use hilbo_core::estimate::BreathStream;
use hilbo_sim::breaths::{VirtualBreaths, VirtualConfig};

fn small() -> ExperimentConfig {
    ExperimentConfig {
        exploration: Some(ExplorationSpec::Count(3)),
        max_breaths: 12,
        min_breaths: 3,
        max_seconds: 60.0,
        budget_min: 3.0,
        break_min: 0.5,
        ..ExperimentConfig::default()
    }
}

/// Drive a session on the virtual subject; `command_at(i)` may inject an
/// operator command before event `i`. Returns the engine, the events and
/// the live model after every event.
fn drive(
    mut command_at: impl FnMut(usize, &Engine) -> Option<OperatorCommand>,
    mut check: impl FnMut(&Engine, &Event, &SessionModel),
) -> (Engine, Vec<Event>, SessionModel) {
    let checked = small().check().unwrap();
    let mut stream = VirtualBreaths::new(VirtualConfig::new(3), checked.space()).unwrap();
    let mut engine = Engine::new(checked).unwrap();
    let mut model = SessionModel::new();
    model.set_live(true);
    let mut events = Vec::new();
    let mut next_tick = 5.0;
    let mut now = 0.0;
    let mut i = 0;
    while engine.phase() != Phase::Done && i < 20_000 {
        let ev = if i == 0 {
            Event::Start {
                time_s: 0.0,
                protocol: crate::engine::PROTOCOL,
                map_beside: false,
            }
        } else if let Some(command) = command_at(i, &engine) {
            Event::Command {
                time_s: now,
                command,
            }
        } else if stream.peek_time() <= next_tick {
            let b = stream.next_breath();
            Event::Breath {
                time_s: b.time_s,
                vo2_ml_min: b.vo2_ml_min,
                vco2_ml_min: b.vco2_ml_min,
            }
        } else {
            next_tick += 5.0;
            Event::Tick {
                time_s: next_tick - 5.0,
            }
        };
        if let Some(t) = ev.time_s() {
            now = f64::max(now, t);
        }
        let actions = engine.handle(&ev);
        for a in &actions {
            if let Action::SetDevice { command } = a {
                stream.set_setting(now, command.setting().as_deref());
            }
        }
        model.observe(&engine, &ev, &actions, true);
        check(&engine, &ev, &model);
        events.push(ev);
        i += 1;
    }
    (engine, events, model)
}

#[test]
fn the_model_follows_the_engine_and_a_pause() {
    let mut paused_at = None;
    let mut resumed = false;
    let mut saw_growth = false;
    let (engine, _events, model) = drive(
        |i, e| {
            if paused_at.is_none() && e.phase() == Phase::Optimisation && i > 10 {
                paused_at = Some(i);
                return Some(OperatorCommand::Pause);
            }
            if !resumed && paused_at.is_some_and(|p| i == p + 20) {
                resumed = true;
                return Some(OperatorCommand::Resume);
            }
            None
        },
        |engine, ev, model| {
            let s = model.state();
            let snap = engine.snapshot();
            assert_eq!(s.phase, snap.phase);
            assert_eq!(s.breaths_accepted, snap.breaths_accepted);
            assert_eq!(s.evaluations.len(), snap.evaluations.len());
            let n = s.current.as_ref().map(|c| c.mean.len()).unwrap_or(0);
            assert_eq!(
                n,
                snap.current
                    .as_ref()
                    .map(|c| c.estimates.len())
                    .unwrap_or(0)
            );
            if let Some(c) = &s.current {
                assert_eq!(c.power.len(), n);
                assert_eq!(c.elapsed_s.len(), n);
                assert_eq!(c.statistic.len(), n);
                assert!(c.sd.iter().all(|v| *v >= 0.0));
                saw_growth |= n >= 3;
            }
            if let Event::Command {
                command: OperatorCommand::Pause,
                ..
            } = ev
            {
                assert!(s.paused);
                assert!(s.device_now.params.is_none(), "pause zeroes the device");
                assert!(s.device_now.force_n.iter().all(|f| f.abs() < 1e-12));
                assert_eq!(
                    s.commands.last().map(|c| &c.command),
                    Some(&OperatorCommand::Pause)
                );
                assert_eq!(
                    s.current.as_ref().and_then(|c| c.held.as_deref()),
                    Some("paused")
                );
            }
            if let Event::Command {
                command: OperatorCommand::Resume,
                ..
            } = ev
            {
                assert!(!s.paused);
                assert!(s.device_now.params.is_some(), "resume assists again");
                let peak = s.device_now.force_n.iter().cloned().fold(0.0, f64::max);
                assert!(peak > 1.0);
            }
            // Slices appear once an evaluation was told, and stay.
            if s.evaluations.iter().any(|e| e.told) {
                assert!(s.slices.is_some());
            }
        },
    );
    assert!(saw_growth && resumed);
    let s = model.state();
    assert_eq!(s.phase, Phase::Done);
    assert_eq!(s.commands.len(), 2);
    let summary = s.summary.as_ref().expect("a summary");
    let slices = s.slices.as_ref().expect("slices");
    assert_eq!(slices.slices.len(), 6);
    for (j, sl) in slices.slices.iter().enumerate() {
        let p = &s.session.as_ref().unwrap().parameters[j];
        assert_eq!(sl.x.len(), model::SLICE_POINTS);
        assert!((sl.x[0] - p.lower).abs() < 1e-9);
        assert!((sl.x[model::SLICE_POINTS - 1] - p.upper).abs() < 1e-9);
        assert!(sl.x.windows(2).all(|w| w[0] < w[1]));
        assert!(sl.sd.iter().all(|v| v.is_finite() && *v >= 0.0));
        assert!((sl.incumbent - slices.incumbent[j]).abs() < 1e-12);
    }
    // The slices pass through the summary's best setting and cost.
    let best = summary.best_cost.expect("best cost");
    assert!((slices.incumbent_mean - best.mean).abs() < 1e-9);
    assert_eq!(summary.best_setting.as_ref(), Some(&slices.incumbent));
    assert_eq!(engine.summary(), Some(summary));
}

#[test]
fn a_replayed_model_equals_the_live_one() {
    let (_, events, live) = drive(|_, _| None, |_, _, _| {});
    // Replay as `--resume` or `hilbo report` do: not live, slices at the end.
    let mut engine = Engine::new(small().check().unwrap()).unwrap();
    let mut replayed = SessionModel::new();
    for ev in &events {
        let actions = engine.handle(ev);
        replayed.observe(&engine, ev, &actions, false);
    }
    replayed.set_live(true);
    assert_eq!(replayed.state(), live.state());
}

#[test]
fn slices_are_not_recomputed_per_breath_and_wait_for_a_live_event() {
    let checked = small().check().unwrap();
    let mut engine = Engine::new(checked).unwrap();
    let mut m = SessionModel::new();
    let start = Event::Start {
        time_s: 0.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    };
    let a = engine.handle(&start);
    m.observe(&engine, &start, &a, false);
    assert!(!m.slices_due());
    let fake = Action::EvaluationFinished(crate::engine::EvaluationRecord {
        index: 0,
        phase: Phase::Exploration,
        setting: vec![],
        proposer: crate::engine::Proposer::Exploration,
        start_s: 0.0,
        end_s: 1.0,
        breaths: 0,
        estimate: None,
        statistic: None,
        reason: hilbo_core::stopping::StopReason::Skipped,
        told: false,
        invalid: None,
        remeasure_of: None,
    });
    let tick = Event::Tick { time_s: 1.0 };
    m.observe(&engine, &tick, std::slice::from_ref(&fake), false);
    assert!(m.slices_due(), "replayed: deferred");
    m.observe(&engine, &tick, &[], true);
    assert!(!m.slices_due(), "computed at the first live event");
    // No data told yet: no slices, and the view says why.
    assert!(m.state().slices.is_none());
    assert!(engine.posterior_slices(50).is_err());
    assert!(matches!(
        engine.posterior_slices(1),
        Err(crate::engine::view::ViewError::TooFewPoints(1))
    ));
}

#[test]
fn the_static_page_inlines_the_state_safely() {
    let mut state = DashboardState::default();
    state.alarms.push(crate::engine::AlarmRecord {
        time_s: 1.0,
        kind: crate::engine::AlarmKind::DeviceFault,
        message: "</script><script>alert(1)</script> /*BOOT*/ & /*SCRIPT*/".into(),
    });
    let page = page::static_page(&state);
    let live = page::live_page("00ff");
    // Only the page's own script elements close.
    assert_eq!(
        page.matches("</script>").count(),
        live.matches("</script>").count()
    );
    assert!(page.contains("\\u003c/script\\u003e\\u003cscript\\u003ealert(1)"));
    assert!(page.contains("/*BOOT*/ \\u0026 /*SCRIPT*/"));
    assert!(page.contains("uPlot"));
    assert!(live.contains("window.HILBO_STATIC = null;"));
    assert!(live.contains("window.HILBO_TOKEN = \"00ff\";"));
    assert!(!page.contains("HILBO_TOKEN ="), "a report carries no token");
}

#[test]
fn the_fallback_error_body_is_valid_json() {
    let message = "bad \"value\" at C:\\path\nline two\t\u{1} </script>";
    let body = error_json(message);
    let parsed: serde_json::Value = serde_json::from_str(&body).unwrap();
    assert_eq!(parsed, serde_json::json!({ "error": message }));
    assert_eq!(parsed["error"].as_str(), Some(message));
    // A plain message gives the same bytes as before.
    assert_eq!(error_json("oops"), r#"{"error":"oops"}"#);
}

fn http(addr: SocketAddr, request: &str) -> (u16, String) {
    let addr = SocketAddr::from(([127, 0, 0, 1], addr.port()));
    let mut s = std::net::TcpStream::connect(addr).unwrap();
    s.write_all(request.as_bytes()).unwrap();
    let mut out = String::new();
    s.read_to_string(&mut out).unwrap();
    let status = out
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or(0);
    let body = out.split("\r\n\r\n").nth(1).unwrap_or("").to_string();
    (status, body)
}

fn get(addr: SocketAddr, path: &str, auth: Option<&str>) -> (u16, String) {
    let auth = auth
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    http(
        addr,
        &format!(
            "GET {path} HTTP/1.1\r\nHost: 127.0.0.1:{}\r\n{auth}Connection: close\r\n\r\n",
            addr.port()
        ),
    )
}

fn post(addr: SocketAddr, body: &str, auth: Option<&str>) -> (u16, String) {
    let auth = auth
        .map(|t| format!("Authorization: Bearer {t}\r\n"))
        .unwrap_or_default();
    http(
        addr,
        &format!(
            "POST /api/command HTTP/1.1\r\nHost: 127.0.0.1:{}\r\n{auth}Content-Type: application/json\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            addr.port(),
            body.len()
        ),
    )
}

#[test]
fn off_loopback_every_request_needs_the_token() {
    let d = Dashboard::start(&DashboardOptions {
        addr: "0.0.0.0:0".parse().unwrap(),
        fall_back: false,
    })
    .unwrap();
    let token = d.token().expect("a token off loopback").to_string();
    assert!(d.url().ends_with(&format!("/?token={token}")));
    let addr = d.local_addr();
    for path in ["/", "/api/state", "/api/events"] {
        assert_eq!(get(addr, path, None).0, 401, "{path} without a token");
        assert_eq!(
            get(addr, path, Some("0000")).0,
            403,
            "{path} with a wrong token"
        );
        assert_eq!(
            get(addr, &format!("{path}?token=beef"), None).0,
            403,
            "{path} with a wrong query token"
        );
    }
    assert_eq!(post(addr, r#"{"command":"pause"}"#, None).0, 401);
    assert_eq!(post(addr, r#"{"command":"pause"}"#, Some("nope")).0, 403);
    let (status, body) = get(addr, "/api/state", Some(&token));
    assert_eq!(status, 200);
    assert!(body.contains("\"phase\":\"idle\""));
    assert_eq!(get(addr, &format!("/?token={token}"), None).0, 200);
    // Accepted with the token, and it reaches the hooks.
    assert_eq!(post(addr, r#"{"command":"pause"}"#, Some(&token)).0, 202);
    let mut inner = crate::runner::NoHooks;
    let mut hooks = d.hooks(&mut inner);
    assert_eq!(hooks.poll_command(), Some(OperatorCommand::Pause));
    assert_eq!(hooks.poll_command(), None);
}

#[test]
fn loopback_needs_no_token_and_commands_are_vetted() {
    let d = Dashboard::start(&DashboardOptions {
        addr: "127.0.0.1:0".parse().unwrap(),
        fall_back: false,
    })
    .unwrap();
    assert!(d.token().is_none());
    let addr = d.local_addr();
    let (status, page) = get(addr, "/", None);
    assert_eq!(status, 200);
    let t = d.control_token().to_string();
    assert!(page.contains(&format!("window.HILBO_TOKEN = \"{t}\";")));
    // Commands need the token on loopback too.
    assert_eq!(post(addr, r#"{"command":"pause"}"#, None).0, 401);
    assert_eq!(post(addr, r#"{"command":"pause"}"#, Some("beef")).0, 403);
    let token = Some(t.as_str());
    let (status, body) = post(addr, "{\"command\":\"dance\"}", token);
    assert_eq!(status, 400);
    assert!(body.contains("not a command"), "{body}");
    // Before the first event the bounds are unknown: an override waits.
    let x = r#"{"command":"override","setting":[150,10,25,45,0.5,0.5]}"#;
    assert_eq!(post(addr, x, token).0, 503);
    // Feed the start of a session through the hooks.
    let mut engine = Engine::new(small().check().unwrap()).unwrap();
    let start = Event::Start {
        time_s: 0.0,
        protocol: crate::engine::PROTOCOL,
        map_beside: false,
    };
    let actions = engine.handle(&start);
    let mut inner = crate::runner::NoHooks;
    d.hooks(&mut inner).observe(&engine, &start, &actions, true);
    let (status, body) = post(
        addr,
        r#"{"command":"override","setting":[150,10,25,45,0.5,7]}"#,
        token,
    );
    assert_eq!(status, 400);
    assert!(body.contains("override refused"), "{body}");
    let want = engine.check_setting(&[150.0, 10.0, 25.0, 45.0, 0.5, 7.0]);
    assert!(want.is_err());
    assert!(
        body.contains(&want.unwrap_err().replace('"', "\\\"")),
        "{body}"
    );
    let good = engine.snapshot().current.unwrap().setting.unwrap();
    let body = serde_json::json!({"command": "override", "setting": good}).to_string();
    assert_eq!(post(addr, &body, token).0, 202);
    // An invalidation needs a reason and an evaluation that exists.
    let (status, body) = post(addr, r#"{"command":"invalidate","reason":" "}"#, token);
    assert_eq!(status, 400);
    assert!(body.contains("reason is required"), "{body}");
    let long = serde_json::json!({"command": "invalidate", "reason": "x".repeat(201)});
    let (status, body) = post(addr, &long.to_string(), token);
    assert_eq!(status, 400);
    assert!(body.contains("at most 200"), "{body}");
    let (status, body) = post(
        addr,
        r#"{"command":"invalidate","evaluation":4,"reason":"mask leak"}"#,
        token,
    );
    assert_eq!(status, 400);
    assert!(body.contains("no evaluation 4"), "{body}");
    // The current one (evaluation 0 is being measured).
    let (status, body) = post(
        addr,
        r#"{"command":"invalidate","reason":"mask leak"}"#,
        token,
    );
    assert_eq!(status, 202, "{body}");
    let (status, _) = post(
        addr,
        r#"{"command":"invalidate","evaluation":0,"reason":"mask leak"}"#,
        token,
    );
    assert_eq!(status, 202);
    // After the end, commands are refused.
    d.finish();
    assert_eq!(post(addr, r#"{"command":"skip"}"#, token).0, 409);
}

#[test]
fn a_taken_default_port_falls_back_to_a_free_one() {
    let first = Dashboard::start(&DashboardOptions {
        addr: "127.0.0.1:0".parse().unwrap(),
        fall_back: false,
    })
    .unwrap();
    let taken = first.local_addr();
    let second = Dashboard::start(&DashboardOptions {
        addr: taken,
        fall_back: true,
    })
    .unwrap();
    assert_eq!(second.fell_back_from(), Some(taken));
    assert_ne!(second.local_addr().port(), taken.port());
    let strict = Dashboard::start(&DashboardOptions {
        addr: taken,
        fall_back: false,
    });
    assert!(matches!(strict, Err(DashboardError::Bind { .. })));
}
