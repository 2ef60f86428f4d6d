//! Damaged journals of a real crashed `hilbo run`: a flipped bit or a
//! truncation in the write-ahead log, a damaged database page. `--resume`
//! refuses each, names the damage and how many events are readable, and
//! leaves every file byte for byte as it was; `hilbo export` shows what was
//! recovered with a warning; `hilbo export --checkpoint` folds an intact log
//! into the file so that the `.sqlite` alone holds the session.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hilbo_lab::journal::Journal;

use crate::common::{hilbo_in, resumed_run, small_experiment, spawn, stderr, write};

const FILES: [&str; 3] = ["j.sqlite", "j.sqlite-wal", "j.sqlite-shm"];

/// A session killed with `kill -9` mid-way: its last events are in the log.
fn crashed(dir: &Path) -> PathBuf {
    write(dir, "exp.toml", &small_experiment(21, 3.0, ""));
    let mut run = spawn(
        dir,
        &[
            "run",
            "--config",
            "exp.toml",
            "--speed",
            "300",
            "--no-dashboard",
            "--json",
            "--journal",
            "j.sqlite",
        ],
    );
    let journal = dir.join("j.sqlite");
    let t0 = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(100));
        let n = Journal::open_read_only(&journal)
            .map(|j| j.event_count())
            .unwrap_or(0);
        if n >= 120 {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(60), "the session runs");
    }
    run.child.kill().unwrap();
    let _ = run.child.wait();
    for f in FILES {
        assert!(dir.join(f).is_file(), "{f} is left by the crash");
    }
    journal
}

/// A copy of the crashed journal's three files in `dir/name/`.
fn copy(from: &Path, name: &str) -> PathBuf {
    let to = from.join(name);
    std::fs::create_dir(&to).unwrap();
    std::fs::copy(from.join("exp.toml"), to.join("exp.toml")).unwrap();
    for f in FILES {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
    to
}

fn bytes(dir: &Path) -> Vec<Vec<u8>> {
    FILES
        .iter()
        .map(|f| std::fs::read(dir.join(f)).unwrap_or_default())
        .collect()
}

fn page_size(wal: &[u8]) -> usize {
    u32::from_be_bytes([wal[8], wal[9], wal[10], wal[11]]) as usize
}

fn frames(wal: &[u8]) -> usize {
    (wal.len() - 32) / (24 + page_size(wal))
}

fn resume(dir: &Path) -> std::process::Output {
    hilbo_in(dir, &resumed_run("j.sqlite"))
}

/// `--resume` refuses `dir`'s journal and changes none of its files; so
/// does an export before it.
fn refused_unchanged(dir: &Path, what: &str) -> String {
    let before = bytes(dir);
    let x = hilbo_in(dir, &["export", "j.sqlite", "--json"]);
    assert_eq!(bytes(dir), before, "{what}: export changed the files");
    let o = resume(dir);
    let err = stderr(&o);
    assert!(!o.status.success(), "{what}: resumed anyway");
    assert_eq!(
        bytes(dir),
        before,
        "{what}: the refused journal was modified"
    );
    let c = hilbo_in(dir, &["export", "j.sqlite", "--checkpoint"]);
    assert!(!c.status.success(), "{what}: --checkpoint wrote into it");
    assert_eq!(bytes(dir), before, "{what}: --checkpoint modified it");
    eprintln!("{what}: {err}");
    format!("{err}\n{}", stderr(&x))
}

#[test]
fn damaged_journals_are_refused_unchanged() {
    let dir = tempfile::tempdir().unwrap();
    let original = crashed(dir.path());
    let events = Journal::open_read_only(&original).unwrap().event_count();
    let wal = std::fs::read(dir.path().join("j.sqlite-wal")).unwrap();
    let (ps, n) = (page_size(&wal), frames(&wal));
    assert!(n >= 8, "{n} frames in the log");

    // A flipped bit in a frame in the middle of the log.
    let d = copy(dir.path(), "flip");
    let mut w = wal.clone();
    w[32 + (n / 2) * (24 + ps) + 24 + ps / 2] ^= 0x20;
    std::fs::write(d.join("j.sqlite-wal"), &w).unwrap();
    let err = refused_unchanged(&d, "bit flip");
    assert!(err.contains("refusing to write"), "{err}");
    assert!(err.contains("is damaged"), "{err}");
    assert!(err.contains("events can still be read"), "{err}");
    assert!(err.contains("events were recovered"), "export warns: {err}");

    // The log cut in the middle of a frame (its index kept).
    let d = copy(dir.path(), "cut");
    std::fs::write(
        d.join("j.sqlite-wal"),
        &wal[..32 + (n / 2) * (24 + ps) + 100],
    )
    .unwrap();
    let err = refused_unchanged(&d, "truncated log");
    assert!(err.contains("only"), "{err}");
    assert!(err.contains("events can still be read"), "{err}");

    // A damaged page of the database file itself (the log folded in first).
    let d = copy(dir.path(), "page");
    let o = hilbo_in(&d, &["export", "j.sqlite", "--checkpoint"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut db = std::fs::read(d.join("j.sqlite")).unwrap();
    let db_ps = usize::from(u16::from_be_bytes([db[16], db[17]]));
    let pages = db.len() / db_ps;
    assert!(pages >= 6, "{pages} pages");
    for p in [pages / 2, pages / 2 + 1, pages - 2] {
        for b in &mut db[p * db_ps + 8..p * db_ps + 40] {
            *b = 0xA5;
        }
    }
    std::fs::write(d.join("j.sqlite"), &db).unwrap();
    refused_unchanged(&d, "damaged page");

    // The intact copy resumes and finishes, with every event of the crash.
    let d = copy(dir.path(), "intact");
    let o = resume(&d);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("{events} events recovered")),
        "{}",
        stderr(&o)
    );
    let j = Journal::open_read_only(d.join("j.sqlite")).unwrap();
    assert!(j.event_count() > events);
    assert!(j.session_summary::<serde_json::Value>().unwrap().is_some());
}

#[test]
fn export_checkpoint_folds_the_log_into_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let original = crashed(dir.path());
    let events = Journal::open_read_only(&original).unwrap().event_count();
    // The file alone lacks the events that live in the log.
    let alone = dir.path().join("alone");
    std::fs::create_dir(&alone).unwrap();
    std::fs::copy(&original, alone.join("j.sqlite")).unwrap();
    let short = Journal::open_read_only(alone.join("j.sqlite"))
        .map(|j| j.event_count())
        .unwrap_or(0);
    assert!(short < events, "{short} of {events} events without the log");
    // Export tells where the data lives.
    let o = hilbo_in(dir.path(), &["export", "j.sqlite"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("write-ahead log"), "{}", stderr(&o));
    // After --checkpoint the file alone holds every event.
    let o = hilbo_in(
        dir.path(),
        &["export", "j.sqlite", "--checkpoint", "--json"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stderr(&o).contains(&format!("all {events} events")),
        "{}",
        stderr(&o)
    );
    let x: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(x["journal"]["events"].as_u64(), Some(events));
    let log = std::fs::metadata(dir.path().join("j.sqlite-wal"))
        .map(|m| m.len())
        .unwrap_or(0);
    assert_eq!(log, 0, "the log is empty");
    for f in ["j.sqlite-wal", "j.sqlite-shm"] {
        let _ = std::fs::remove_file(alone.join(f));
    }
    std::fs::copy(&original, alone.join("j.sqlite")).unwrap();
    let j = Journal::open_read_only(alone.join("j.sqlite")).unwrap();
    assert_eq!(j.event_count(), events);
    // And the checkpointed journal resumes to the end.
    let o = resume(dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
}
