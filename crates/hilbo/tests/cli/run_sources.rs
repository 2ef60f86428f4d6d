//! `hilbo run` with external breath sources (a cart bridge over TCP, a file
//! replay) and the UDP device link, on the real binary.

use std::io::Write;
use std::net::{TcpStream, UdpSocket};
use std::path::Path;
use std::time::Duration;

use hilbo_lab::device::packet::{PacketMode, decode_framed, decode_values};
use hilbo_lab::device::{ProfileParams, default_space};
use hilbo_lab::journal::Journal;

use crate::common;
use crate::common::{
    Running, accepted_times, journal, rejected_breaths, small_experiment, spawn, write,
};

/// A simulated cart: breath `i` at `t0 + 2.5 i` s with a smooth, plausible
/// VO2 / VCO2 (RER 0.85).
fn breath(t: f64, i: usize) -> (f64, f64, f64) {
    let vo2 = 1000.0 + 40.0 * ((i as f64) * 0.37).sin();
    (t, vo2, 0.85 * vo2)
}

fn csv(b: (f64, f64, f64)) -> String {
    format!("{},{:.1},{:.1}\n", b.0, b.1, b.2)
}

fn json_line(b: (f64, f64, f64)) -> String {
    format!(
        "{{\"time_s\": {}, \"vo2_ml_min\": {:.1}, \"vco2_ml_min\": {:.1}}}\n",
        b.0, b.1, b.2
    )
}

/// Write `line`; `false` once the session has closed the connection.
fn send(conn: &mut TcpStream, line: &str) -> bool {
    conn.write_all(line.as_bytes()).is_ok()
}

fn event_kinds(j: &Journal) -> Vec<(String, serde_json::Value)> {
    j.events::<serde_json::Value>()
        .expect("events")
        .into_iter()
        .map(|e| (e.kind, e.event))
        .collect()
}

fn start_tcp(dir: &Path, extra_args: &[&str]) -> (Running, TcpStream) {
    let mut run = common::spawn_tcp(dir, extra_args);
    let addr = run.listen_addr();
    let conn = TcpStream::connect(addr).expect("the source accepts a bridge");
    (run, conn)
}

#[test]
fn a_tcp_bridge_with_good_and_bad_lines() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(5, 1.5, ""));
    let (run, mut conn) = start_tcp(dir.path(), &[]);
    let mut good = Vec::new();
    let mut t = 100.0;
    // (line, expected rejection reason or malformed)
    let mut i = 0;
    let mut bad_sent = Vec::new();
    while i < 400 {
        let b = breath(t, i);
        let line = if i % 2 == 0 { csv(b) } else { json_line(b) };
        if !send(&mut conn, &line) {
            break;
        }
        good.push(t);
        match i {
            3 => {
                // Malformed lines: text, a missing column, a NaN, bad JSON.
                for l in [
                    "hello cart\n",
                    "101.0,1000\n",
                    "NaN,1000,850\n",
                    "{\"t\": \n",
                ] {
                    send(&mut conn, l);
                }
                bad_sent.push("malformed");
            }
            5 => {
                send(&mut conn, &csv((t, 1000.0, 850.0))); // duplicate time
                send(&mut conn, &csv((t - 10.0, 1000.0, 850.0))); // backwards
                send(&mut conn, &csv((t + 0.5, 50000.0, 850.0))); // implausible VO2
                send(&mut conn, &json_line((t + 0.7, 1000.0, 40.0))); // implausible VCO2
            }
            _ => {}
        }
        t += 2.5;
        i += 1;
        std::thread::sleep(Duration::from_millis(4));
    }
    let (ok, stdout, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    assert!(stderr.contains("cart bridge connected"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout).expect("JSON summary");
    assert!(summary["optimisation_evaluations"].as_u64().unwrap() >= 1);
    assert_eq!(summary["malformed"], 4);
    assert_eq!(summary["breaths_rejected"], 4);
    let j = journal(dir.path().join("j.sqlite"));
    // The session starts at the first breath's time.
    let events = event_kinds(&j);
    assert_eq!(events[0].0, "start");
    assert_eq!(events[0].1["time_s"], 100.0);
    // Every good breath up to the end of the session is journaled, accepted.
    let end = summary["time_used_s"].as_f64().unwrap();
    let accepted = accepted_times(&j);
    let expected: Vec<f64> = good.iter().copied().filter(|&g| g <= end).collect();
    assert!(expected.len() > 40, "{} breaths", expected.len());
    assert_eq!(accepted, expected, "every accepted breath, in order");
    // Each rejection with its reason, at its position in the stream.
    let reasons: Vec<String> = rejected_breaths(&j).into_iter().map(|r| r.1).collect();
    assert_eq!(
        reasons,
        [
            "duplicate_time",
            "time_backwards",
            "vo2_out_of_range",
            "vco2_out_of_range"
        ]
    );
    let malformed: Vec<String> = events
        .iter()
        .filter(|e| e.0 == "malformed")
        .map(|e| e.1["reason"].as_str().unwrap_or_default().to_string())
        .collect();
    assert_eq!(malformed.len(), 4, "{malformed:?}");
    assert!(
        malformed.iter().all(|r| r.starts_with("line ")),
        "{malformed:?}"
    );
    assert!(
        malformed[2].contains("time"),
        "the NaN line names its field: {malformed:?}"
    );
    assert!(bad_sent.len() == 1);
}

#[test]
fn cart_silence_raises_an_alarm_zero_assistance_and_recovers() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "exp.toml",
        &small_experiment(6, 1.0, "silence_s = 5.0"),
    );
    // The simulated cart runs 10 times faster than real time.
    let (run, mut conn) = start_tcp(dir.path(), &["--speed", "10"]);
    let mut t = 0.0;
    for i in 0..400 {
        if i == 6 {
            // 2 s of wall silence: 20 s of cart time at 10x.
            std::thread::sleep(Duration::from_secs(2));
            t += 20.0;
        }
        if !send(&mut conn, &csv(breath(t, i))) {
            break;
        }
        t += 2.5;
        std::thread::sleep(Duration::from_millis(10));
    }
    let (ok, _stdout, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    let j = journal(dir.path().join("j.sqlite"));
    let alarms = j.alarms::<serde_json::Value>().expect("alarms");
    let silent = alarms
        .iter()
        .find(|a| a.kind == "cart_silent")
        .expect("a cart-silent alarm");
    let back = alarms
        .iter()
        .find(|a| a.kind == "cart_back")
        .expect("breaths come back");
    assert!(back.session_time_s > silent.session_time_s);
    // Silence is measured from the last breath, 12.5 s: the alarm comes on
    // the first tick more than 5 s later, before the cart's return at 35 s.
    assert!(silent.session_time_s > 17.5 && silent.session_time_s < 35.0);
    let commands = j.device_commands::<serde_json::Value>().expect("commands");
    let zero_at_alarm = commands.iter().any(|c| {
        c.event_seq == silent.event_seq && c.payload["command"] == "zero_assistance" && c.delivered
    });
    assert!(zero_at_alarm, "zero assistance sent with the alarm");
    // The evaluation restarts: decisions after the return.
    let decisions = j.decisions::<serde_json::Value>().expect("decisions");
    assert!(
        decisions
            .iter()
            .any(|d| d.session_time_s > back.session_time_s)
    );
    assert!(
        j.events::<serde_json::Value>()
            .unwrap()
            .iter()
            .any(|e| e.kind == "tick")
    );
}

/// A recorded session: `n` breaths every 2.5 s and two bad lines.
fn recording(n: usize) -> String {
    let mut s = String::from("time_s,vo2_ml_min,vco2_ml_min\n");
    for i in 0..n {
        s.push_str(&csv(breath(2.5 * i as f64, i)));
        if i == 10 {
            s.push_str("not a breath\n");
            s.push_str(&csv((2.5 * i as f64, 1000.0, 850.0)));
        }
    }
    s
}

#[test]
fn a_file_replay_is_exact_and_reproducible_and_its_end_stops_the_session() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(7, 10.0, ""));
    write(dir.path(), "cart.csv", &recording(120));
    let run = |j: &str| {
        common::hilbo_in(
            dir.path(),
            &[
                "run",
                "--config",
                "exp.toml",
                "--source",
                "file:cart.csv",
                "--journal",
                j,
                "--json",
            ],
        )
    };
    let a = common::json(&run("a.sqlite"));
    let b = common::json(&run("b.sqlite"));
    assert_eq!(a, b, "the same file, the same session");
    let ja = journal(dir.path().join("a.sqlite"));
    let jb = journal(dir.path().join("b.sqlite"));
    let ea = event_kinds(&ja);
    assert_eq!(ea, event_kinds(&jb), "the same events");
    assert_eq!(accepted_times(&ja).len(), 120);
    assert_eq!(
        rejected_breaths(&ja),
        [(25.0, "duplicate_time".to_string())]
    );
    assert_eq!(a["malformed"], 1);
    // The file ends before the 10-minute budget: a stop at the last breath.
    let last = ea.last().expect("events");
    assert_eq!(last.0, "command");
    assert_eq!(last.1["command"]["command"], "stop");
    assert_eq!(a["time_used_s"], 2.5 * 119.0);
    // Ticks on the 5 s grid from the first breath.
    let ticks: Vec<f64> = ea
        .iter()
        .filter(|e| e.0 == "tick")
        .map(|e| e.1["time_s"].as_f64().unwrap())
        .collect();
    assert!(!ticks.is_empty());
    assert!(
        ticks
            .iter()
            .all(|t| (t / 5.0 - (t / 5.0).round()).abs() < 1e-9)
    );
}

fn udp_session(mode: &str) {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(8, 1.0, ""));
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.set_read_timeout(Some(Duration::from_millis(300)))
        .unwrap();
    let port = sock.local_addr().unwrap().port();
    let device = format!("udp://127.0.0.1:{port}?mode={mode}");
    let receiver = std::thread::spawn(move || {
        let mut packets = Vec::new();
        let mut buf = [0u8; 256];
        let mut idle = 0;
        while idle < 40 {
            match sock.recv(&mut buf) {
                Ok(n) => {
                    packets.push(buf[..n].to_vec());
                    idle = 0;
                }
                Err(_) => idle += 1,
            }
        }
        packets
    });
    let out = common::hilbo_in(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--device",
            &device,
            "--journal",
            "j.sqlite",
            "--json",
        ],
    );
    let summary = common::json(&out);
    assert_eq!(summary["alarms"], 0);
    let packets = receiver.join().unwrap();
    let j = journal(dir.path().join("j.sqlite"));
    let sent: Vec<serde_json::Value> = j
        .device_commands::<serde_json::Value>()
        .unwrap()
        .into_iter()
        .filter(|c| c.delivered)
        .map(|c| c.payload["command"].clone())
        .collect();
    assert!(sent.len() >= 5);
    assert_eq!(
        packets.len(),
        sent.len(),
        "one packet per delivered command"
    );
    let packet_mode = if mode == "raw" {
        PacketMode::Raw
    } else {
        PacketMode::Framed
    };
    let space = default_space();
    for (k, (p, cmd)) in packets.iter().zip(&sent).enumerate() {
        assert_eq!(p.len(), packet_mode.packet_len());
        let values = decode_values(packet_mode, p).expect("a valid packet");
        if packet_mode == PacketMode::Framed {
            let frame = decode_framed(p).expect("a valid frame");
            assert_eq!(frame.sequence, k as u32, "sequence numbers count packets");
            assert_eq!(frame.zero_assistance, cmd == "zero_assistance");
        }
        if cmd == "zero_assistance" {
            assert_eq!(values[0], 0.0, "zero assistance: no force");
        } else {
            let params: ProfileParams =
                serde_json::from_value(cmd["assist"].clone()).expect("assist params");
            assert_eq!(
                values,
                params.to_array(),
                "packet {k} is the journaled command"
            );
            assert!(space.check(&values).is_ok(), "{values:?} inside the bounds");
            assert!(values[0] <= 300.0);
        }
    }
    assert_eq!(
        sent.last().unwrap(),
        "zero_assistance",
        "the session ends unassisted"
    );
}

#[test]
fn udp_raw_packets_match_the_journaled_commands() {
    udp_session("raw");
}

#[test]
fn udp_framed_packets_match_the_journaled_commands() {
    udp_session("framed");
}

#[test]
fn an_unreachable_device_is_an_alarm_with_retries_and_the_session_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(9, 1.0, ""));
    // A port nobody listens on yet: the kernel answers "port unreachable".
    let port = UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let device = format!("udp://127.0.0.1:{port}?mode=framed");
    let run = spawn(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "100",
            "--device",
            &device,
            "--journal",
            "j.sqlite",
            "--json",
        ],
    );
    // The device comes up a little later (about a simulated minute).
    std::thread::sleep(Duration::from_millis(600));
    let sock = UdpSocket::bind(("127.0.0.1", port)).expect("the port is still free");
    sock.set_read_timeout(Some(Duration::from_millis(50)))
        .unwrap();
    let (ok, stdout, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    assert!(stderr.contains("device retry failed"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout).expect("JSON summary");
    assert!(summary["alarms"].as_u64().unwrap() >= 1);
    let j = journal(dir.path().join("j.sqlite"));
    let alarms = j.alarms::<serde_json::Value>().unwrap();
    let fault = alarms
        .iter()
        .find(|a| a.kind == "device_fault")
        .expect("a device fault alarm");
    assert!(fault.message.contains("refused"), "{}", fault.message);
    let commands = j.device_commands::<serde_json::Value>().unwrap();
    assert!(commands.iter().any(|c| !c.delivered));
    // After the fault: zero assistance is what is sent (and retried) first.
    let after: Vec<_> = commands
        .iter()
        .filter(|c| c.event_seq >= fault.event_seq)
        .collect();
    assert_eq!(after[0].payload["command"], "zero_assistance");
    // Retries: undelivered zero-assistance commands on ticks, then the
    // device acknowledged and assistance resumed.
    let events = j.events::<serde_json::Value>().unwrap();
    assert!(events.iter().any(|e| e.kind == "device_ack"));
    let last_fault = alarms
        .iter()
        .filter(|a| a.kind == "device_fault")
        .map(|a| a.event_seq)
        .max()
        .unwrap();
    assert!(commands.iter().any(|c| c.event_seq > last_fault
        && c.delivered
        && c.payload["command"] != "zero_assistance"));
    assert!(
        summary["optimisation_evaluations"].as_u64().unwrap() >= 1,
        "the session went on"
    );
    let mut buf = [0u8; 128];
    let n = sock.recv(&mut buf).expect("packets reached the device");
    assert!(decode_framed(&buf[..n]).is_ok());
    // A name that does not resolve is a clear error before anything runs.
    let out = common::hilbo_in(
        dir.path(),
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "max",
            "--device",
            "udp://no-such-host.invalid:9?mode=raw",
            "--journal",
            "k.sqlite",
        ],
    );
    assert!(!out.status.success());
    assert!(
        common::stderr(&out).contains("no-such-host.invalid"),
        "{}",
        common::stderr(&out)
    );
}

#[test]
fn with_a_live_cart_mcmc_runs_on_a_worker_and_its_proposals_are_journaled() {
    let dir = tempfile::tempdir().unwrap();
    write(
        dir.path(),
        "exp.toml",
        &small_experiment(10, 1.0, "mcmc = true"),
    );
    let (run, mut conn) = start_tcp(dir.path(), &[]);
    let mut t = 0.0;
    for i in 0..400 {
        if !send(&mut conn, &csv(breath(t, i))) {
            break;
        }
        t += 2.5;
        // Slow enough that a proposal is done before its evaluation stops.
        std::thread::sleep(Duration::from_millis(40));
    }
    let (ok, _stdout, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    let j = journal(dir.path().join("j.sqlite"));
    let events = j.events::<serde_json::Value>().unwrap();
    let delivered: Vec<_> = events
        .iter()
        .filter(|e| e.kind == "background_proposal")
        .collect();
    assert!(!delivered.is_empty(), "a background proposal was delivered");
    for e in &delivered {
        assert_eq!(e.event["proposal"]["source"]["kind"], "fully_bayesian");
    }
    let proposals = j.proposals::<serde_json::Value>().unwrap();
    assert!(
        proposals.iter().any(|p| p.proposer == "mcmc"),
        "{proposals:?}"
    );
}

/// An experiment whose evaluations take 60 breaths each, so that hundreds
/// of breaths make only a few evaluations.
fn long_evaluations(seed: u64, budget_min: f64) -> String {
    format!(
        "seed = {seed}\nexploration = 2\nmax_breaths = 60\nmin_breaths = 60\nmax_seconds = 60.0\nbreak_min = 0.5\nbudget_min = {budget_min}\n\n[estimator]\ntune = false\n"
    )
}

#[test]
fn a_second_connection_loses_none_of_the_first_ones_lines() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &long_evaluations(11, 10.0));
    let (run, mut a) = start_tcp(dir.path(), &[]);
    // Connection A: 5,000 lines at once (about 60 KB, more than the session
    // reads before B arrives), then it stays open: a breath every 10th line,
    // the others malformed (`12,abc,800`), each journaled either way.
    let n_a = 5000;
    let mut a_times = Vec::new();
    let mut text = String::new();
    for i in 0..n_a {
        if i % 10 == 0 {
            let t = 0.5 * a_times.len() as f64;
            a_times.push(t);
            text += &csv(breath(t, i));
        } else {
            text += &format!("{i},abc,800\n");
        }
    }
    a.write_all(text.as_bytes()).expect("A writes its lines");
    a.flush().unwrap();
    // Connection B arrives while A's lines are still being read.
    let addr = a.peer_addr().unwrap();
    let mut b = TcpStream::connect(addr).expect("a second bridge connects");
    let mut t = a_times.last().unwrap() + 2.5;
    let mut cr_time = None;
    for i in 0..2000 {
        let line = if i == 3 {
            // A bare CR inside a line: malformed, not a breath at `t`.
            cr_time = Some(t);
            format!("{t},1000,850\rgarbage\n")
        } else {
            csv(breath(t, i))
        };
        if !send(&mut b, &line) {
            break;
        }
        t += 2.5;
        std::thread::sleep(Duration::from_millis(2));
    }
    let (ok, stdout, stderr) = run.finish();
    drop(a);
    assert!(ok, "stderr: {stderr}");
    assert!(stderr.contains("replaced by a new connection"), "{stderr}");
    let summary: serde_json::Value = serde_json::from_str(&stdout).expect("JSON summary");
    let j = journal(dir.path().join("j.sqlite"));
    let breaths = j.breaths::<serde_json::Value>().expect("breaths");
    let last_a = *a_times.last().unwrap();
    let from_a: Vec<f64> = breaths
        .iter()
        .map(|b| b.session_time_s)
        .filter(|&t| t <= last_a + 1e-9)
        .collect();
    assert_eq!(from_a, a_times, "every breath of A, in the order sent");
    assert_eq!(
        accepted_times(&j)
            .into_iter()
            .filter(|&t| t <= last_a + 1e-9)
            .count(),
        a_times.len()
    );
    // The CR line is one malformed line with its reason, not a breath.
    let cr_time = cr_time.expect("the CR line was sent");
    assert!(
        breaths
            .iter()
            .all(|b| (b.session_time_s - cr_time).abs() > 1e-9),
        "the line with a CR is not a breath"
    );
    let malformed: Vec<String> = event_kinds(&j)
        .into_iter()
        .filter(|e| e.0 == "malformed")
        .map(|e| e.1["reason"].as_str().unwrap_or_default().to_string())
        .collect();
    // Every malformed line of A is journaled too, and B's CR line once.
    let from_a_malformed = n_a - a_times.len();
    assert_eq!(malformed.len(), from_a_malformed + 1);
    assert_eq!(
        malformed
            .iter()
            .filter(|r| r.contains("`abc` is not a number"))
            .count(),
        from_a_malformed
    );
    assert_eq!(
        malformed
            .iter()
            .filter(|r| r.contains("carriage return"))
            .count(),
        1
    );
    assert_eq!(summary["malformed"], from_a_malformed as u64 + 1);
}
