//! `hilbo run` following a cart's live files (`cosmed-live:DIR`,
//! `parvo-live:FILE`) while the test appends to them, against the same
//! breaths sent over TCP.

use std::io::Write;
use std::net::TcpStream;
use std::path::Path;
use std::time::{Duration, Instant};

use hilbo_lab::journal::BreathVerdict;

use crate::common::{Running, journal, small_experiment, spawn, write};

/// One breath as each transport writes it, and the numbers hilbo reads.
struct Row {
    omnia: String,
    parvo: String,
    tcp: String,
}

/// Breath `i` at about `100 + 2.5 i` s with a plausible VO2 / VCO2, written
/// as the Omnia text (h:mm:ss.s, decimal comma), the Parvo CSV (decimal
/// minutes, L/min) and the TCP line format. The TCP line carries the value
/// each cart format reads back, so the three give the same numbers.
fn rows(n: usize) -> Vec<(Row, Row)> {
    (0..n)
        .map(|i| {
            let t = 100.0 + 2.5 * i as f64;
            let vo2 = 1000.0 + 40.0 * ((i as f64) * 0.37).sin();
            let vo2 = (vo2 * 10.0).round() / 10.0;
            let vco2 = (0.85 * vo2 * 10.0).round() / 10.0;
            let h = (t / 3600.0).floor();
            let m = ((t - 3600.0 * h) / 60.0).floor();
            let sec = t - 3600.0 * h - 60.0 * m;
            let omnia = format!("\t{h}:{m:02}:{sec:04.1}\t15\t{vo2:.1}\t{vco2:.1}\t\n")
                .replace('.', ",")
                .replacen(',', ".", 1);
            let minutes = format!("{:.5}", t / 60.0);
            let litres = (
                format!("{:.5}", vo2 / 1000.0),
                format!("{:.5}", vco2 / 1000.0),
            );
            let parvo = format!("{minutes},{},{},0.85,110\n", litres.0, litres.1);
            let pt = minutes.parse::<f64>().unwrap() * 60.0;
            let pv = litres.0.parse::<f64>().unwrap() * 1000.0;
            let pc = litres.1.parse::<f64>().unwrap() * 1000.0;
            let o = Row {
                omnia,
                parvo: String::new(),
                tcp: format!("{t},{vo2},{vco2}\n"),
            };
            let p = Row {
                omnia: String::new(),
                parvo,
                tcp: format!("{pt},{pv},{pc}\n"),
            };
            (o, p)
        })
        .collect()
}

const OMNIA_HEAD: &str = "ID\tS-017\n\
Test\tTreadmill HILO\n\
\n\
Name\tt\tRf\tVO2\tVCO2\tMarker\n\
\th:mm:ss\t1/min\tmL/min\tmL/min\t\n";

const PARVO_HEAD: &str = "Parvo Medics TrueOne 2400,,,,\n\
Name,Doe,Jane,,\n\
,,,,\n\
TIME,VO2,VCO2,RER,HR\n\
,STPD,STPD,,\n\
min,L/min,L/min,,bpm\n";

/// The bad row of each transport, sent after breath 5.
const OMNIA_BAD: &str = "\t0:02:00.0\t15\tn/a\t850\t\n";
const PARVO_BAD: &str = "2.0,x,0.85,0.85,110\n";
const TCP_BAD: &str = "120,n/a,850\n";

fn append(path: &Path, text: &str) {
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .expect("the cart file exists");
    f.write_all(text.as_bytes()).expect("append");
}

fn args(source: &str) -> Vec<&str> {
    vec![
        "run",
        "--config",
        "exp.toml",
        "--source",
        source,
        "--journal",
        "j.sqlite",
        "--json",
    ]
}

/// Feed `lines` (the bad line after the sixth) with `put` until the
/// session ends, a breath every 150 ms: slower than the live sources' poll
/// (100 ms), as a cart's 2-3 s between breaths is, so that both transports
/// deliver breaths one at a time and the proposals computed beside the
/// loop are ready at the same breaths.
fn feed(run: &mut Running, lines: &[String], bad: &str, mut put: impl FnMut(&str) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(240);
    for (i, line) in lines.iter().enumerate() {
        if !run.is_running() || Instant::now() > deadline || !put(line) {
            break;
        }
        if i == 5 {
            put(bad);
        }
        std::thread::sleep(Duration::from_millis(150));
    }
}

/// What the journal holds of the breaths: each breath's time, VO2, VCO2 and
/// verdict, the evaluations' bounds and the malformed count.
type Digest = (Vec<(f64, String, String)>, Vec<(u64, f64, f64)>, usize);

fn digest(dir: &Path) -> Digest {
    let j = journal(dir.join("j.sqlite"));
    let breaths = j
        .breaths::<serde_json::Value>()
        .expect("breaths")
        .into_iter()
        .map(|b| {
            let verdict = match b.verdict {
                BreathVerdict::Accepted => "accepted".to_string(),
                BreathVerdict::Rejected { reason } => reason,
            };
            (b.session_time_s, b.payload.to_string(), verdict)
        })
        .collect();
    let evaluations = j
        .evaluations::<serde_json::Value>()
        .expect("evaluations")
        .into_iter()
        .map(|e| (e.evaluation, e.start_s, e.end_s))
        .collect();
    let malformed = j
        .events::<serde_json::Value>()
        .expect("events")
        .into_iter()
        .filter(|e| e.kind == "malformed")
        .count();
    (breaths, evaluations, malformed)
}

fn over_tcp(dir: &Path, lines: &[String]) -> Digest {
    write(dir, "exp.toml", &small_experiment(5, 1.0, ""));
    let mut run = spawn(dir, &args("tcp://127.0.0.1:0"));
    let addr = run.listen_addr();
    let mut conn = TcpStream::connect(addr).expect("the source accepts a bridge");
    feed(&mut run, lines, TCP_BAD, |l| {
        conn.write_all(l.as_bytes()).is_ok()
    });
    let (ok, _, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    digest(dir)
}

/// The live session's journal against a TCP session fed `tcp`.
fn same_as_tcp(run: Running, live_dir: &Path, tcp: &[String]) {
    let (ok, _, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    let live = digest(live_dir);
    let tcp_dir = tempfile::tempdir().unwrap();
    let tcp = over_tcp(tcp_dir.path(), tcp);
    assert_same(&live, &tcp);
}

fn assert_same(live: &Digest, tcp: &Digest) {
    assert!(live.0.len() > 60, "{} breaths journaled", live.0.len());
    assert_eq!(live.0, tcp.0, "the same breaths with the same verdicts");
    assert_eq!(live.1, tcp.1, "the same evaluations");
    assert_eq!(
        (live.2, tcp.2),
        (1, 1),
        "the bad row is journaled as malformed"
    );
}

#[test]
fn an_omnia_folder_written_while_hilbo_runs_gives_the_journal_of_tcp() {
    let all = rows(400);
    let omnia: Vec<String> = all.iter().map(|r| r.0.omnia.clone()).collect();
    let tcp: Vec<String> = all.iter().map(|r| r.0.tcp.clone()).collect();

    let live_dir = tempfile::tempdir().unwrap();
    write(live_dir.path(), "exp.toml", &small_experiment(5, 1.0, ""));
    let folder = live_dir.path().join("omnia");
    std::fs::create_dir(&folder).unwrap();
    // An older test in the folder, and the current one with breaths
    // measured before the session: neither is the session's.
    let old = folder.join("S-016.txt");
    std::fs::write(
        &old,
        format!("{OMNIA_HEAD}\t0:00:01.0\t15\t900,0\t800,0\t\n"),
    )
    .unwrap();
    std::thread::sleep(Duration::from_millis(20));
    let file = folder.join("S-017.txt");
    std::fs::write(
        &file,
        format!("{OMNIA_HEAD}\t0:00:50.0\t15\t990,0\t840,0\t\n"),
    )
    .unwrap();
    let mut run = spawn(live_dir.path(), &args("cosmed-live:omnia"));
    let line = run
        .wait_line("following", Duration::from_secs(120))
        .expect("the source says what it follows");
    assert!(
        line.contains("S-017.txt") && line.contains("1 breath(s) already in it"),
        "{line}"
    );
    feed(&mut run, &omnia, OMNIA_BAD, |l| {
        append(&file, l);
        true
    });
    same_as_tcp(run, live_dir.path(), &tcp);
}

#[test]
fn a_growing_parvo_file_gives_the_journal_of_tcp() {
    let all = rows(400);
    let parvo: Vec<String> = all.iter().map(|r| r.1.parvo.clone()).collect();
    let tcp: Vec<String> = all.iter().map(|r| r.1.tcp.clone()).collect();

    let live_dir = tempfile::tempdir().unwrap();
    write(live_dir.path(), "exp.toml", &small_experiment(5, 1.0, ""));
    // The file does not exist yet when the session opens: TrueOne creates
    // it when the test starts, and it is read from its start.
    let file = live_dir.path().join("parvo.csv");
    let mut run = spawn(live_dir.path(), &args("parvo-live:parvo.csv"));
    run.wait_line("waiting for the cart", Duration::from_secs(120))
        .expect("the source waits for the file");
    std::fs::write(&file, PARVO_HEAD).unwrap();
    feed(&mut run, &parvo, PARVO_BAD, |l| {
        append(&file, l);
        true
    });
    same_as_tcp(run, live_dir.path(), &tcp);
}

#[test]
fn a_parvo_file_saved_again_or_rewritten_is_never_read_twice() {
    let all = rows(400);
    let parvo: Vec<String> = all.iter().map(|r| r.1.parvo.clone()).collect();
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(5, 1.0, ""));
    let file = dir.path().join("parvo.csv");
    std::fs::write(&file, PARVO_HEAD).unwrap();
    let mut run = spawn(dir.path(), &args("parvo-live:parvo.csv"));
    run.wait_line("following", Duration::from_secs(120))
        .expect("the source follows the file");
    let mut written = PARVO_HEAD.to_string();
    let deadline = Instant::now() + Duration::from_secs(240);
    for (i, line) in parvo.iter().enumerate() {
        if !run.is_running() || Instant::now() > deadline {
            break;
        }
        written.push_str(line);
        match i {
            // Saved again under the same name (a new file, the same bytes
            // and one row more).
            30 => {
                let tmp = dir.path().join("parvo.tmp");
                std::fs::write(&tmp, &written).unwrap();
                std::fs::rename(&tmp, &file).unwrap();
            }
            // Rewritten with other content, once every row written so far
            // has been read: the header again, the last ten breaths with
            // other numbers, then the new row.
            60 => {
                std::thread::sleep(Duration::from_millis(500));
                let mut other = PARVO_HEAD.to_string();
                for l in &parvo[i - 10..i] {
                    other.push_str(&l.replacen(",1.", ",2.", 1));
                }
                other.push_str(line);
                std::fs::write(&file, &other).unwrap();
                written = other;
            }
            _ => append(&file, line),
        }
        std::thread::sleep(Duration::from_millis(15));
    }
    let (ok, _, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    let j = journal(dir.path().join("j.sqlite"));
    let alarms: Vec<String> = j
        .alarms::<serde_json::Value>()
        .expect("alarms")
        .into_iter()
        .filter(|a| a.kind == "source_changed")
        .map(|a| a.message)
        .collect();
    assert!(
        alarms.iter().any(|m| m.contains("already read")),
        "{alarms:?}"
    );
    assert!(
        alarms.iter().any(|m| m.contains("other content")),
        "{alarms:?}"
    );
    assert!(
        alarms.iter().any(|m| m.contains("passed over")),
        "{alarms:?}"
    );
    // Every breath once, in order: none read twice, none lost.
    let times: Vec<f64> = j
        .breaths::<serde_json::Value>()
        .expect("breaths")
        .into_iter()
        .map(|b| b.session_time_s)
        .collect();
    assert!(times.len() > 60, "{} breaths", times.len());
    assert!(
        times.windows(2).all(|w| w[1] > w[0]),
        "every breath once, in order: {times:?}"
    );
    let expected: Vec<f64> = all
        .iter()
        .take(times.len())
        .map(|r| r.1.tcp.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert_eq!(times, expected);
}

#[test]
fn a_live_session_killed_and_resumed_passes_over_what_the_cart_wrote_meanwhile() {
    let all = rows(400);
    let parvo: Vec<String> = all.iter().map(|r| r.1.parvo.clone()).collect();
    let times: Vec<f64> = all
        .iter()
        .map(|r| r.1.tcp.split(',').next().unwrap().parse().unwrap())
        .collect();
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(5, 1.0, ""));
    let file = dir.path().join("parvo.csv");
    std::fs::write(&file, PARVO_HEAD).unwrap();
    let mut run = spawn(dir.path(), &args("parvo-live:parvo.csv"));
    run.wait_line("following", Duration::from_secs(120))
        .expect("the source follows the file");
    for line in &parvo[..40] {
        append(&file, line);
        std::thread::sleep(Duration::from_millis(150));
    }
    run.child.kill().expect("kill -9");
    let _ = run.finish();
    // The cart goes on writing while hilbo is down.
    for line in &parvo[40..45] {
        append(&file, line);
    }
    let mut run = spawn(
        dir.path(),
        &["run", "--resume", "j.sqlite", "--json", "--no-dashboard"],
    );
    let line = run
        .wait_line("following", Duration::from_secs(120))
        .expect("the resumed source follows the file");
    assert!(line.contains("45 breath(s) already in it"), "{line}");
    feed(&mut run, &parvo[45..], PARVO_BAD, |l| {
        append(&file, l);
        true
    });
    let (ok, stdout, stderr) = run.finish();
    assert!(ok, "stderr: {stderr}");
    assert!(stdout.contains("best_setting"), "{stdout}");
    let j = journal(dir.path().join("j.sqlite"));
    let journaled: Vec<f64> = j
        .breaths::<serde_json::Value>()
        .expect("breaths")
        .into_iter()
        .map(|b| b.session_time_s)
        .collect();
    // Every breath read before the kill is kept; those written while hilbo
    // was down are passed over; the session goes on with the new ones.
    let before = journaled.iter().filter(|&&t| t <= times[39]).count();
    assert!(before >= 38, "{before} breaths kept from before the kill");
    assert!(
        journaled.iter().all(|t| !times[40..45].contains(t)),
        "no breath written while hilbo was down: {journaled:?}"
    );
    assert!(journaled.iter().any(|&t| t >= times[45]));
    assert!(journaled.windows(2).all(|w| w[1] > w[0]), "{journaled:?}");
}
