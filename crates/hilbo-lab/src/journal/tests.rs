use serde::Deserialize;

use super::*;
use serde_json::{Value, json};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
enum TestEvent {
    Start { time_s: f64 },
    Breath { time_s: f64, vo2: f64, vco2: f64 },
    Tick { time_s: f64 },
}

fn meta() -> SessionMeta {
    SessionMeta {
        program: "hilbo test".into(),
        source: "virtual".into(),
        device: "sim".into(),
        seed: Some(42),
        note: None,
    }
}

fn new_journal(dir: &tempfile::TempDir) -> (PathBuf, Journal) {
    let path = dir.path().join("j.sqlite");
    let journal = Journal::create(&path, &json!({"seed": 42, "budget_min": 40}), &meta()).unwrap();
    (path, journal)
}

#[test]
fn events_round_trip_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut journal) = new_journal(&dir);
    let events = vec![
        TestEvent::Start { time_s: 0.0 },
        TestEvent::Breath {
            time_s: 2.1,
            vo2: 1010.5,
            vco2: 850.25,
        },
        TestEvent::Tick { time_s: 3.0 },
        TestEvent::Breath {
            time_s: 4.3,
            vo2: 0.1 + 0.2,
            vco2: 1e-300,
        },
    ];
    for (i, e) in events.iter().enumerate() {
        let t = match e {
            TestEvent::Start { time_s }
            | TestEvent::Breath { time_s, .. }
            | TestEvent::Tick { time_s } => *time_s,
        };
        let kind = match e {
            TestEvent::Start { .. } => "start",
            TestEvent::Breath { .. } => "breath",
            TestEvent::Tick { .. } => "tick",
        };
        assert_eq!(journal.append_event(t, kind, e).unwrap(), i as u64 + 1);
    }
    assert_eq!(journal.event_count(), 4);
    journal.close().unwrap();

    let journal = Journal::open(&path).unwrap();
    assert_eq!(journal.next_seq(), 5);
    assert_eq!(journal.info().meta, meta());
    assert_eq!(journal.config_json()["budget_min"], json!(40));
    let read = journal.events::<TestEvent>().unwrap();
    let got: Vec<TestEvent> = read.iter().map(|e| e.event.clone()).collect();
    // Bit-exact floats through JSON.
    assert_eq!(got, events);
    assert_eq!(
        read.iter().map(|e| e.seq).collect::<Vec<_>>(),
        vec![1, 2, 3, 4]
    );
    assert_eq!(read[2].kind, "tick");
    assert_eq!(read[1].session_time_s.to_bits(), 2.1_f64.to_bits());
    let after = journal.events_after::<Value>(2).unwrap();
    assert_eq!(after.iter().map(|e| e.seq).collect::<Vec<_>>(), vec![3, 4]);
    journal.verify().unwrap();
}

#[test]
fn resume_continues_the_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut journal) = new_journal(&dir);
    journal.append_event(0.0, "start", &json!({})).unwrap();
    drop(journal);
    let mut journal = Journal::open(&path).unwrap();
    assert_eq!(journal.append_event(1.0, "tick", &json!({})).unwrap(), 2);
    drop(journal);
    let journal = Journal::open(&path).unwrap();
    assert_eq!(journal.event_count(), 2);
}

#[test]
fn refuses_to_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut journal) = new_journal(&dir);
    journal.append_event(0.0, "start", &json!({})).unwrap();
    drop(journal);
    let err = Journal::create(&path, &json!({}), &meta()).unwrap_err();
    assert!(matches!(err, JournalError::AlreadyExists { .. }), "{err}");
    assert!(err.to_string().contains("already exists"), "{err}");
    // The existing journal is untouched.
    assert_eq!(Journal::open(&path).unwrap().event_count(), 1);

    // Any file counts, not only journals.
    let other = dir.path().join("notes.txt");
    std::fs::write(&other, "keep me").unwrap();
    assert!(matches!(
        Journal::create(&other, &json!({}), &meta()),
        Err(JournalError::AlreadyExists { .. })
    ));
    assert_eq!(std::fs::read_to_string(&other).unwrap(), "keep me");
}

#[test]
fn refuses_a_stale_write_ahead_log() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("j.sqlite");
    std::fs::write(dir.path().join("j.sqlite-wal"), b"old log").unwrap();
    let err = Journal::create(&path, &json!({}), &meta()).unwrap_err();
    assert!(matches!(err, JournalError::StaleLog { .. }), "{err}");
    assert!(!path.exists());
}

#[test]
fn not_a_journal_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let text = dir.path().join("breaths.csv");
    std::fs::write(&text, "time_s,vo2_ml_min,vco2_ml_min\n1,2,3\n".repeat(100)).unwrap();
    let err = Journal::open(&text).unwrap_err();
    assert!(matches!(err, JournalError::NotAJournal { .. }), "{err}");
    assert!(err.to_string().contains("not an SQLite database"), "{err}");

    let empty = dir.path().join("empty.sqlite");
    std::fs::write(&empty, b"").unwrap();
    let err = Journal::open(&empty).unwrap_err();
    assert!(matches!(err, JournalError::Incomplete { .. }), "{err}");

    let other = dir.path().join("other.sqlite");
    let conn = Connection::open(&other).unwrap();
    conn.execute_batch("CREATE TABLE t (x INTEGER); INSERT INTO t VALUES (1);")
        .unwrap();
    drop(conn);
    let err = Journal::open(&other).unwrap_err();
    assert!(err.to_string().contains("application_id"), "{err}");

    let missing = dir.path().join("missing.sqlite");
    assert!(matches!(
        Journal::open(&missing),
        Err(JournalError::NotFound { .. })
    ));
    assert!(!missing.exists(), "open must not create a file");
}

#[test]
fn newer_schema_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (path, journal) = new_journal(&dir);
    drop(journal);
    let conn = Connection::open(&path).unwrap();
    conn.pragma_update(None, "user_version", 2).unwrap();
    drop(conn);
    let err = Journal::open(&path).unwrap_err();
    assert!(
        matches!(
            err,
            JournalError::SchemaVersion {
                found: 2,
                supported: 1,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn a_gap_in_the_sequence_is_corruption() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut journal) = new_journal(&dir);
    for i in 0..3 {
        journal
            .append_event(f64::from(i), "tick", &json!({}))
            .unwrap();
    }
    drop(journal);
    let conn = Connection::open(&path).unwrap();
    conn.execute("DELETE FROM events WHERE seq = 2", [])
        .unwrap();
    drop(conn);
    let err = Journal::open(&path).unwrap_err();
    assert!(matches!(err, JournalError::Corrupt { .. }), "{err}");
}

#[test]
fn bad_input_is_rejected_without_writing() {
    let dir = tempfile::tempdir().unwrap();
    let (_path, mut journal) = new_journal(&dir);
    assert!(matches!(
        journal.append_event(f64::NAN, "tick", &json!({})),
        Err(JournalError::NonFinite { .. })
    ));
    assert!(matches!(
        journal.append_event(1.0, " ", &json!({})),
        Err(JournalError::Empty { .. })
    ));
    assert_eq!(journal.event_count(), 0);
    let row = DecisionRow {
        event_seq: 1,
        session_time_s: 0.0,
        evaluation: 0,
        stop: false,
        payload: json!({}),
    };
    assert!(matches!(
        journal.record_decision(&row),
        Err(JournalError::UnknownEvent { last: 0, .. })
    ));
    journal.append_event(0.0, "start", &json!({})).unwrap();
    journal.record_decision(&row).unwrap();
    let bad = EvaluationRow {
        event_seq: 1,
        evaluation: 0,
        start_s: 0.0,
        end_s: f64::INFINITY,
        payload: json!({}),
    };
    assert!(matches!(
        journal.record_evaluation(&bad),
        Err(JournalError::NonFinite {
            field: "evaluation end_s",
            ..
        })
    ));
}

#[test]
fn second_writer_is_detected() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut first) = new_journal(&dir);
    first.append_event(0.0, "start", &json!({})).unwrap();
    let mut second = Journal::open(&path).unwrap();
    second.append_event(1.0, "tick", &json!({})).unwrap();
    let err = first.append_event(1.0, "tick", &json!({})).unwrap_err();
    assert!(
        matches!(err, JournalError::ConcurrentWriter { seq: 2, .. }),
        "{err}"
    );
}

#[test]
fn read_only_refuses_writes_and_reads_beside_a_writer() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut writer) = new_journal(&dir);
    writer.append_event(0.0, "start", &json!({})).unwrap();
    let reader = Journal::open_read_only(&path).unwrap();
    writer.append_event(1.0, "tick", &json!({})).unwrap();
    assert_eq!(reader.events::<Value>().unwrap().len(), 2);
    let mut reader = reader;
    assert!(matches!(
        reader.append_event(2.0, "tick", &json!({})),
        Err(JournalError::ReadOnly { .. })
    ));
}

#[test]
fn derived_tables_round_trip_and_replace_on_replay() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut journal) = new_journal(&dir);
    let start = journal.append_event(0.0, "start", &json!({})).unwrap();
    journal
        .record_device_command(&DeviceCommandRow {
            event_seq: start,
            session_time_s: 0.0,
            delivered: true,
            payload: json!({"assist": [0.5, 25.0, 50.0, 60.0, 0.5, 0.5]}),
        })
        .unwrap();
    journal
        .record_proposal(&ProposalRow {
            event_seq: start,
            session_time_s: 0.0,
            evaluation: Some(0),
            proposer: "exploration".into(),
            payload: json!({"setting": [0.5]}),
        })
        .unwrap();
    let mut breath_seqs = Vec::new();
    for i in 0..4 {
        let t = 2.0 * f64::from(i + 1);
        let seq = journal.append_event(t, "breath", &json!({"t": t})).unwrap();
        breath_seqs.push(seq);
        let verdict = if i == 2 {
            BreathVerdict::Rejected {
                reason: "RER 1.6 outside 0.6-1.3".into(),
            }
        } else {
            BreathVerdict::Accepted
        };
        journal
            .record_breath(&BreathRow {
                event_seq: seq,
                session_time_s: t,
                evaluation: Some(0),
                verdict: verdict.clone(),
                payload: json!({"power_w": 300.0 + t}),
            })
            .unwrap();
        if verdict == BreathVerdict::Accepted {
            journal
                .record_decision(&DecisionRow {
                    event_seq: seq,
                    session_time_s: t,
                    evaluation: 0,
                    stop: i == 3,
                    payload: json!({"mean": 310.0, "statistic": 0.1 * t}),
                })
                .unwrap();
        }
    }
    let last = *breath_seqs.last().unwrap();
    journal
        .record_evaluation(&EvaluationRow {
            event_seq: last,
            evaluation: 0,
            start_s: 0.0,
            end_s: 8.0,
            payload: json!({"setting": [0.5], "breaths": 3, "reason": "stopped"}),
        })
        .unwrap();
    journal
        .record_alarm(&AlarmRow {
            event_seq: last,
            session_time_s: 8.0,
            kind: "cart_silent".into(),
            message: "no breath for 30 s".into(),
            payload: Value::Null,
        })
        .unwrap();
    journal
        .record_alarm(&AlarmRow {
            event_seq: last,
            session_time_s: 8.0,
            kind: "device_fault".into(),
            message: "unreachable".into(),
            payload: Value::Null,
        })
        .unwrap();
    journal
        .record_session_summary(last, &json!({"best": [0.5]}))
        .unwrap();
    journal.close().unwrap();

    // A resumed run replays the journal and records the same rows again:
    // nothing is duplicated.
    let mut journal = Journal::open(&path).unwrap();
    journal
        .record_alarm(&AlarmRow {
            event_seq: last,
            session_time_s: 8.0,
            kind: "cart_silent".into(),
            message: "no breath for 30 s".into(),
            payload: Value::Null,
        })
        .unwrap();
    journal
        .record_decision(&DecisionRow {
            event_seq: breath_seqs[0],
            session_time_s: 2.0,
            evaluation: 0,
            stop: false,
            payload: json!({"mean": 310.0, "statistic": 0.2}),
        })
        .unwrap();

    let breaths = journal.breaths::<Value>().unwrap();
    assert_eq!(breaths.len(), 4);
    assert_eq!(
        breaths[2].verdict,
        BreathVerdict::Rejected {
            reason: "RER 1.6 outside 0.6-1.3".into()
        }
    );
    assert_eq!(breaths[3].payload["power_w"], json!(308.0));
    let decisions = journal.decisions::<Value>().unwrap();
    assert_eq!(decisions.len(), 3);
    assert!(decisions[2].stop && !decisions[0].stop);
    let evaluations = journal.evaluations::<Value>().unwrap();
    assert_eq!(evaluations.len(), 1);
    assert_eq!(evaluations[0].end_s, 8.0);
    assert_eq!(evaluations[0].payload["reason"], json!("stopped"));
    let proposals = journal.proposals::<Value>().unwrap();
    assert_eq!(proposals[0].proposer, "exploration");
    assert_eq!(proposals[0].evaluation, Some(0));
    let commands = journal.device_commands::<Value>().unwrap();
    assert_eq!(commands.len(), 1);
    assert!(commands[0].delivered);
    let alarms = journal.alarms::<Value>().unwrap();
    assert_eq!(
        alarms.iter().map(|a| a.kind.as_str()).collect::<Vec<_>>(),
        vec!["cart_silent", "device_fault"]
    );

    let summary = journal.summary().unwrap();
    assert_eq!(summary.events, 5);
    assert_eq!(summary.events_by_kind["breath"], 4);
    assert_eq!(summary.first_time_s, Some(0.0));
    assert_eq!(summary.last_time_s, Some(8.0));
    assert_eq!(summary.breaths_accepted, 3);
    assert_eq!(summary.breaths_rejected, 1);
    assert_eq!(summary.rejected_by_reason["RER 1.6 outside 0.6-1.3"], 1);
    assert_eq!(summary.decisions, 3);
    assert_eq!(summary.evaluations, 1);
    assert_eq!(summary.proposals_by_proposer["exploration"], 1);
    assert_eq!(summary.device_commands_sent, 1);
    assert_eq!(summary.device_commands_failed, 0);
    assert_eq!(summary.alarms_by_kind.len(), 2);
    assert_eq!(summary.session, Some(json!({"best": [0.5]})));
    // The summary serialises for `hilbo export --json`.
    assert!(
        serde_json::to_string(&summary)
            .unwrap()
            .contains("cart_silent")
    );
}

#[test]
fn decode_error_names_the_event() {
    let dir = tempfile::tempdir().unwrap();
    let (_path, mut journal) = new_journal(&dir);
    journal
        .append_event(0.0, "start", &json!({"type": "start", "time_s": 0.0}))
        .unwrap();
    journal
        .append_event(1.0, "odd", &json!({"type": "unknown"}))
        .unwrap();
    let err = journal.events::<TestEvent>().unwrap_err();
    assert!(
        matches!(
            err,
            JournalError::Decode {
                table: "events",
                seq: 2,
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn batch_commits_together() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut journal) = new_journal(&dir);
    journal.begin_batch().unwrap();
    assert!(journal.in_batch());
    for i in 0..100 {
        journal
            .append_event(f64::from(i), "tick", &json!({}))
            .unwrap();
    }
    // Another connection does not see an uncommitted batch.
    let reader = Journal::open_read_only(&path).unwrap();
    assert_eq!(reader.events::<Value>().unwrap().len(), 0);
    journal.commit_batch().unwrap();
    assert!(!journal.in_batch());
    assert_eq!(reader.events::<Value>().unwrap().len(), 100);
    // A batch left open is committed on drop.
    journal.begin_batch().unwrap();
    journal.append_event(100.0, "tick", &json!({})).unwrap();
    drop(journal);
    assert_eq!(Journal::open(&path).unwrap().event_count(), 101);
}

#[test]
fn paranoid_durability_sets_full_sync() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.sqlite");
    let options = JournalOptions {
        durability: Durability::Paranoid,
    };
    let journal = Journal::create_with(&path, &json!({}), &meta(), options).unwrap();
    let sync: i64 = journal
        .conn
        .pragma_query_value(None, "synchronous", |r| r.get(0))
        .unwrap();
    assert_eq!(sync, 2, "FULL");
    let mode: String = journal
        .conn
        .pragma_query_value(None, "journal_mode", |r| r.get(0))
        .unwrap();
    assert_eq!(mode, "wal");
    drop(journal);
    let journal = Journal::open(&path).unwrap();
    let sync: i64 = journal
        .conn
        .pragma_query_value(None, "synchronous", |r| r.get(0))
        .unwrap();
    assert_eq!(sync, 1, "NORMAL");
}

#[test]
fn typed_config_round_trip() {
    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct Config {
        seed: u64,
        budget_min: f64,
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("c.sqlite");
    let config = Config {
        seed: u64::MAX,
        budget_min: 40.0,
    };
    Journal::create(&path, &config, &meta()).unwrap();
    let journal = Journal::open(&path).unwrap();
    assert_eq!(journal.config::<Config>().unwrap(), config);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// Replays must be bit-exact: every finite f64 survives the journal
    /// (this needs serde_json's `float_roundtrip` feature).
    #[test]
    fn floats_round_trip_bit_exactly(values in proptest::collection::vec(proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO, 1..50)) {
        let dir = tempfile::tempdir().unwrap();
        let (_path, mut journal) = new_journal(&dir);
        journal.append_event(values[0], "values", &values).unwrap();
        let back = journal.events::<Vec<f64>>().unwrap();
        proptest::prop_assert_eq!(back[0].session_time_s.to_bits(), values[0].to_bits());
        let bits: Vec<u64> = back[0].event.iter().map(|v| v.to_bits()).collect();
        let expected: Vec<u64> = values.iter().map(|v| v.to_bits()).collect();
        proptest::prop_assert_eq!(bits, expected);
    }
}

fn files(path: &std::path::Path) -> Vec<Vec<u8>> {
    ["", "-wal", "-shm"]
        .iter()
        .map(|sfx| {
            let mut p = path.as_os_str().to_os_string();
            p.push(sfx);
            std::fs::read(PathBuf::from(p)).unwrap_or_default()
        })
        .collect()
}

fn entries(dir: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn creation_publishes_a_complete_journal_and_leaves_nothing_else() {
    let dir = tempfile::tempdir().unwrap();
    let (path, journal) = new_journal(&dir);
    // Complete from the moment it has its name: a reader sees the header.
    let reader = Journal::open_read_only(&path).unwrap();
    assert_eq!(reader.info().meta, meta());
    assert_eq!(reader.event_count(), 0);
    drop(reader);
    drop(journal);
    assert_eq!(entries(dir.path()), ["j.sqlite"]);
    // A refused creation leaves no temporary file either.
    let err = Journal::create(&path, &json!({}), &meta()).unwrap_err();
    assert!(matches!(err, JournalError::AlreadyExists { .. }), "{err}");
    assert_eq!(entries(dir.path()), ["j.sqlite"]);
    assert_eq!(Journal::probe(&path), JournalFile::Present);
    assert_eq!(
        Journal::probe(dir.path().join("none.sqlite")),
        JournalFile::Missing
    );
}

#[test]
fn an_empty_shell_is_incomplete_and_may_be_replaced() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("e.sqlite");
    std::fs::write(&empty, b"").unwrap();
    assert_eq!(Journal::probe(&empty), JournalFile::Incomplete);
    // An SQLite file whose creation stopped after WAL mode was set.
    let shell = dir.path().join("s.sqlite");
    let conn = Connection::open(&shell).unwrap();
    let _: String = conn
        .pragma_update_and_check(None, "journal_mode", "WAL", |r| r.get(0))
        .unwrap();
    drop(conn);
    assert_eq!(Journal::probe(&shell), JournalFile::Incomplete);
    assert!(Journal::discard_incomplete(&shell).unwrap());
    assert!(!shell.exists());
    Journal::create(&shell, &json!({}), &meta()).unwrap();
    // Never a journal, nor another SQLite file.
    let (path, journal) = new_journal(&dir);
    drop(journal);
    assert!(!Journal::discard_incomplete(&path).unwrap());
    assert!(path.exists());
    let other = dir.path().join("o.sqlite");
    let conn = Connection::open(&other).unwrap();
    conn.execute_batch("CREATE TABLE t (x INTEGER);").unwrap();
    drop(conn);
    assert!(!Journal::discard_incomplete(&other).unwrap());
    assert!(other.exists());
}

/// A journal whose writer died with events in its log: the writer's
/// connection is leaked (so nothing is folded in or removed) and its three
/// files are copied elsewhere, where no connection has them open.
fn crashed_writer(dir: &tempfile::TempDir, events: u32) -> PathBuf {
    let (_, mut journal) = new_journal(dir);
    for i in 0..events {
        let seq = journal
            .append_event(f64::from(i), "tick", &json!({"pad": "x".repeat(600)}))
            .unwrap();
        journal
            .record_alarm(&AlarmRow {
                event_seq: seq,
                session_time_s: f64::from(i),
                kind: "k".into(),
                message: "m".into(),
                payload: json!({}),
            })
            .unwrap();
    }
    std::mem::forget(journal);
    let copy = dir.path().join("copy");
    std::fs::create_dir(&copy).unwrap();
    for sfx in ["", "-wal", "-shm"] {
        let name = format!("j.sqlite{sfx}");
        std::fs::copy(dir.path().join(&name), copy.join(&name)).unwrap();
    }
    copy.join("j.sqlite")
}

#[test]
fn a_flipped_bit_in_the_log_is_refused_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let path = crashed_writer(&dir, 40);
    let mut wal_name = path.as_os_str().to_os_string();
    wal_name.push("-wal");
    let mut wal = std::fs::read(&wal_name).unwrap();
    let ps = u32::from_be_bytes([wal[8], wal[9], wal[10], wal[11]]) as usize;
    let frames = (wal.len() - 32) / (24 + ps);
    assert!(frames > 10, "{frames} frames");
    wal[32 + (frames / 3) * (24 + ps) + 24 + 17] ^= 1;
    std::fs::write(&wal_name, &wal).unwrap();
    let before = files(&path);
    // A reader sees the damage and a shorter log.
    let reader = Journal::open_read_only(&path).unwrap();
    let damage = &reader.wal().damage;
    assert!(!damage.is_empty(), "{:?}", reader.wal());
    assert!(damage[0].contains("is damaged"), "{damage:?}");
    // The writer's index was left as it was: it tells the same.
    assert!(
        damage.iter().any(|d| d.contains("had committed")),
        "{damage:?}"
    );
    let readable = reader.event_count();
    assert!(readable < 40, "{readable}");
    drop(reader);
    assert_eq!(files(&path), before, "reading changed nothing");
    let err = Journal::open(&path).unwrap_err();
    match &err {
        JournalError::Damaged {
            events_readable, ..
        } => assert_eq!(*events_readable, readable),
        other => panic!("{other}"),
    }
    assert!(err.to_string().contains("left unchanged"), "{err}");
    assert_eq!(files(&path), before, "the refused journal was not modified");
}

#[test]
fn a_clean_crash_resumes_and_folds_the_log_in() {
    let dir = tempfile::tempdir().unwrap();
    let path = crashed_writer(&dir, 30);
    let reader = Journal::open_read_only(&path).unwrap();
    assert!(reader.wal().damage.is_empty(), "{:?}", reader.wal());
    assert!(reader.wal().frames_recovered > 0);
    drop(reader);
    let mut journal = Journal::open(&path).unwrap();
    assert_eq!(journal.event_count(), 30);
    let mut wal_name = path.as_os_str().to_os_string();
    wal_name.push("-wal");
    assert_eq!(
        std::fs::metadata(&wal_name).map(|m| m.len()).unwrap_or(0),
        0
    );
    journal.append_event(31.0, "tick", &json!({})).unwrap();
    assert!(std::fs::metadata(&wal_name).unwrap().len() > 0);
    journal.checkpoint().unwrap();
    assert_eq!(std::fs::metadata(&wal_name).unwrap().len(), 0);
}

#[test]
fn rows_of_missing_events_are_damage() {
    let dir = tempfile::tempdir().unwrap();
    let (path, mut journal) = new_journal(&dir);
    journal.append_event(0.0, "start", &json!({})).unwrap();
    drop(journal);
    let conn = Connection::open(&path).unwrap();
    conn.execute(
        "INSERT INTO alarms (event_seq, ordinal, session_time_s, kind, message, payload) VALUES (9, 0, 1.0, 'k', 'm', '{}')",
        [],
    )
    .unwrap();
    drop(conn);
    let before = files(&path);
    let err = Journal::open(&path).unwrap_err();
    assert!(
        matches!(
            err,
            JournalError::Damaged {
                events_readable: 1,
                ..
            }
        ),
        "{err}"
    );
    assert!(
        err.to_string().contains("`alarms` has rows of event 9"),
        "{err}"
    );
    assert_eq!(files(&path), before);
}
