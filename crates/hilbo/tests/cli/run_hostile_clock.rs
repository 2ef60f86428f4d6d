//! `hilbo run` against a hostile cart clock, on the real binary: a
//! far-future timestamp, one implausible jump, a breath the filter rejects
//! far ahead, and a genuine jump of the cart's clock after a long silence.

use std::io::Write;
use std::net::TcpStream;
use std::path::Path;
use std::time::Duration;

use hilbo_lab::journal::Journal;

use crate::common;
use crate::common::{
    accepted_times, command, journal, rejected_breaths, small_experiment, spawn, write,
};

/// A plausible breath at `t` (RER 0.85).
fn csv(t: f64, i: usize) -> String {
    let vo2 = 1000.0 + 40.0 * ((i as f64) * 0.37).sin();
    format!("{t},{vo2:.1},{:.1}\n", 0.85 * vo2)
}

/// `(session time, reason)` of the rejected breaths, and the accepted
/// breaths' times.
fn verdicts(j: &Journal) -> (Vec<(f64, String)>, Vec<f64>) {
    (rejected_breaths(j), accepted_times(j))
}

fn alarm_kinds(j: &Journal) -> Vec<String> {
    j.alarms::<serde_json::Value>()
        .expect("alarms")
        .into_iter()
        .map(|a| a.kind)
        .collect()
}

#[test]
fn a_far_future_timestamp_in_a_file_ends_in_bounded_time() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "h.csv",
        "time_s,vo2_ml_min,vco2_ml_min\n10,1000,850\n12.5,1000,850\n1e17,1000,850\n",
    );
    let run = spawn(
        dir.path(),
        &[
            "run",
            "--source",
            "file:h.csv",
            "--no-dashboard",
            "--journal",
            "h.sqlite",
            "--json",
        ],
    );
    let (ok, stdout, stderr) = run.finish_within(Duration::from_secs(60));
    assert!(ok, "stderr: {stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout).expect("a JSON summary");
    assert_eq!(summary["breaths_accepted"], 2, "{summary}");
    assert_eq!(summary["breaths_rejected"], 1, "{summary}");
    assert_eq!(summary["time_used_s"], 12.5, "{summary}");
    let j = journal(dir.path().join("h.sqlite"));
    let (rejected, accepted) = verdicts(&j);
    assert_eq!(rejected, [(12.5, "time_out_of_range".to_string())]);
    assert_eq!(accepted, [10.0, 12.5]);
    // Start, three breaths, the stop at the end of the file: no flood of
    // ticks, and no event at the far-future time.
    let events = j.events::<serde_json::Value>().unwrap();
    assert!(events.len() <= 8, "{} events", events.len());
    assert!(events.iter().all(|e| e.session_time_s <= 12.5));
    assert!(!alarm_kinds(&j).contains(&"cart_silent".to_string()));
    // The device ends at zero assistance.
    let last = j.device_commands::<serde_json::Value>().unwrap();
    assert_eq!(
        last.last().map(|c| c.payload["command"].clone()),
        Some(serde_json::json!("zero_assistance"))
    );
}

#[test]
fn a_far_future_timestamp_over_tcp_is_rejected_and_a_dashboard_stop_is_executed() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(3, 5.0, ""));
    let mut run = common::spawn_tcp_with_dashboard(dir.path());
    let (host, token) = common::dashboard_address(&mut run);
    let addr = run.listen_addr();
    let mut conn = TcpStream::connect(addr).expect("the source accepts a bridge");
    let mut t = 10.0;
    for i in 0..8 {
        conn.write_all(csv(t, i).as_bytes()).unwrap();
        t += 2.5;
    }
    conn.write_all(b"1e17,1000,850\n").unwrap();
    // Good breaths after it are still taken.
    for i in 8..16 {
        conn.write_all(csv(t, i).as_bytes()).unwrap();
        t += 2.5;
    }
    conn.flush().unwrap();
    run.wait_line("cart bridge connected", Duration::from_secs(30));
    std::thread::sleep(Duration::from_millis(500));
    let status = command(&host, token.as_deref(), r#"{"command":"stop"}"#);
    assert!((200..300).contains(&status), "stop answered {status}");
    let (ok, stdout, stderr) = run.finish_within(Duration::from_secs(60));
    assert!(ok, "stderr: {stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout).expect("a JSON summary");
    assert_eq!(summary["breaths_rejected"], 1, "{summary}");
    assert_eq!(summary["breaths_accepted"], 16, "{summary}");
    let last_good = t - 2.5;
    assert_eq!(summary["time_used_s"], last_good, "{summary}");
    let j = journal(dir.path().join("j.sqlite"));
    let (rejected, accepted) = verdicts(&j);
    assert_eq!(rejected.len(), 1);
    assert_eq!(rejected[0].1, "time_out_of_range");
    assert_eq!(accepted.len(), 16);
    let events = j.events::<serde_json::Value>().unwrap();
    let stop = events
        .iter()
        .find(|e| e.kind == "command")
        .expect("the stop is journaled");
    assert_eq!(stop.event["command"]["command"], "stop");
    assert!(events.iter().all(|e| e.session_time_s <= last_good));
    let commands = j.device_commands::<serde_json::Value>().unwrap();
    assert_eq!(
        commands.last().map(|c| c.payload["command"].clone()),
        Some(serde_json::json!("zero_assistance")),
        "the device is zeroed at the stop"
    );
}

/// Run a file replay of `lines` with the small experiment; the summary and
/// the journal.
fn replay(dir: &Path, budget_min: f64, extra: &str, lines: &str) -> (serde_json::Value, Journal) {
    write(dir, "exp.toml", &small_experiment(11, budget_min, extra));
    write(dir, "cart.csv", lines);
    let run = spawn(
        dir,
        &[
            "run",
            "--config",
            "exp.toml",
            "--source",
            "file:cart.csv",
            "--no-dashboard",
            "--journal",
            "j.sqlite",
            "--json",
        ],
    );
    let (ok, stdout, stderr) = run.finish_within(Duration::from_secs(240));
    assert!(ok, "stderr: {stderr}");
    let summary = serde_json::from_str(&stdout).expect("a JSON summary");
    (summary, journal(dir.join("j.sqlite")))
}

#[test]
fn after_one_implausible_jump_the_later_good_breaths_are_accepted() {
    let dir = tempfile::tempdir().unwrap();
    let mut lines = String::from("time_s,vo2_ml_min,vco2_ml_min\n");
    let mut good = Vec::new();
    for i in 0..400 {
        let t = 2.5 * i as f64;
        if i == 100 {
            // One accepted-looking jump, and one the filter rejects far ahead.
            lines.push_str("1000000,1000,850\n");
            lines.push_str("1000000,5,5\n");
        }
        lines.push_str(&csv(t, i));
        good.push(t);
    }
    // Exploration and break take about 2 min; 10 min of optimisation end
    // the session by its budget before the file does.
    let (summary, j) = replay(dir.path(), 10.0, "", &lines);
    assert_eq!(summary["breaths_rejected"], 2, "{summary}");
    let end = summary["time_used_s"].as_f64().unwrap();
    assert!(end > 600.0 && end < 997.5, "time used {end} s");
    let (rejected, accepted) = verdicts(&j);
    let reasons: Vec<&str> = rejected.iter().map(|r| r.1.as_str()).collect();
    assert_eq!(reasons, ["time_jump", "vo2_out_of_range"]);
    // Neither moved the session clock: both are journaled at the time of
    // the breath before them.
    assert!(rejected.iter().all(|r| r.0 == 247.5), "{rejected:?}");
    let expected: Vec<f64> = good.iter().copied().filter(|&t| t <= end).collect();
    let taken: Vec<f64> = accepted.iter().copied().filter(|&t| t <= end).collect();
    assert_eq!(taken, expected, "every good breath, in order");
    assert!(accepted.len() <= expected.len() + 1);
    assert!(summary["optimisation_evaluations"].as_u64().unwrap() >= 2);
    let alarms = alarm_kinds(&j);
    assert!(
        !alarms
            .iter()
            .any(|a| a == "cart_silent" || a == "clock_jump"),
        "{alarms:?}"
    );
}

#[test]
fn a_genuine_clock_jump_after_a_long_silence_re_anchors_after_five_breaths() {
    let dir = tempfile::tempdir().unwrap();
    let mut lines = String::from("time_s,vo2_ml_min,vco2_ml_min\n");
    let mut times = Vec::new();
    let mut t = 0.0;
    for i in 0..300 {
        if i == 60 {
            // The cart is off for two minutes; its clock runs on.
            t += 120.0;
        }
        lines.push_str(&csv(t, i));
        times.push(t);
        t += 2.5;
    }
    let (summary, j) = replay(dir.path(), 6.0, "", &lines);
    let (rejected, accepted) = verdicts(&j);
    let after_gap = times[60];
    // The first four breaths on the new clock are rejected; the fifth
    // re-anchors, and every later one is accepted.
    let reasons: Vec<&str> = rejected.iter().map(|r| r.1.as_str()).collect();
    assert_eq!(reasons, ["time_jump"; 4], "{rejected:?}");
    let end = summary["time_used_s"].as_f64().unwrap();
    let expected: Vec<f64> = times
        .iter()
        .copied()
        .enumerate()
        .filter(|&(i, t)| !(60..64).contains(&i) && t <= end)
        .map(|(_, t)| t)
        .collect();
    let taken: Vec<f64> = accepted.iter().copied().filter(|&t| t <= end).collect();
    assert_eq!(taken, expected);
    // The gap counts as session time; the budget then ends the session.
    assert!(end > after_gap + 120.0, "the session went on: {end}");
    let alarms = j.alarms::<serde_json::Value>().unwrap();
    let jumps: Vec<_> = alarms.iter().filter(|a| a.kind == "clock_jump").collect();
    assert_eq!(jumps.len(), 1, "{alarms:?}");
    assert_eq!(jumps[0].session_time_s, times[64]);
    // Evaluations were measured on the new clock.
    let decisions = j.decisions::<serde_json::Value>().unwrap();
    assert!(decisions.iter().any(|d| d.session_time_s > times[66]));
    assert!(summary["optimisation_evaluations"].as_u64().unwrap() >= 1);
}

#[test]
fn max_breath_gap_s_out_of_range_is_an_error_naming_the_field() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "exp.toml",
        &small_experiment(1, 1.0, "max_breath_gap_s = 2.0"),
    );
    let o = common::hilbo_in(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--no-dashboard",
            "--journal",
            "j.sqlite",
            "--speed",
            "max",
        ],
    );
    assert!(!o.status.success());
    let err = common::stderr(&o);
    assert!(
        err.contains("max_breath_gap_s") && err.contains("[5, 3600]"),
        "{err}"
    );
}
