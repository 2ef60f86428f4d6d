//! `kill -9` of the real `hilbo run` in its first 100 ms, while the journal
//! is being created: whatever moment the kill lands on, the next step needs
//! no manual deletion. If a journal is at the path, `--resume` continues it
//! to the end; if none is, a fresh `run --journal` with the same path
//! starts and finishes.

use std::path::Path;
use std::time::Duration;

use hilbo_lab::journal::Journal;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{fresh_run, hilbo_in, resumed_run, small_experiment, spawn, stderr, write};

fn finished(path: &Path) -> bool {
    Journal::open_read_only(path)
        .and_then(|j| j.session_summary::<serde_json::Value>())
        .map(|s| s.is_some())
        .unwrap_or(false)
}

#[test]
fn a_kill_in_the_first_100_ms_never_blocks_resume_or_a_fresh_run() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(3, 0.5, ""));
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let (mut resumed, mut fresh) = (0, 0);
    for i in 0..50 {
        let name = format!("k{i}.sqlite");
        let journal = dir.path().join(&name);
        let fresh_args = fresh_run("exp.toml", name.as_str());
        let mut run = spawn(dir.path(), &fresh_args);
        let delay = rng.random_range(1..=100);
        std::thread::sleep(Duration::from_millis(delay));
        run.kill();
        let next = if journal.exists() {
            resumed += 1;
            hilbo_in(dir.path(), &resumed_run(name.as_str()))
        } else {
            fresh += 1;
            hilbo_in(dir.path(), &fresh_args)
        };
        assert!(
            next.status.success(),
            "kill {i} at {delay} ms (journal there: {}): {}",
            journal.exists(),
            stderr(&next)
        );
        assert!(
            finished(&journal),
            "kill {i} at {delay} ms: the session ends"
        );
    }
    let litter = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(Result::ok)
        .filter(|e| e.file_name().to_string_lossy().contains(".partial-"))
        .count();
    eprintln!(
        "50 kills at 1-100 ms: {resumed} resumed, {fresh} started afresh; {litter} temporary files left"
    );
    assert_eq!(resumed + fresh, 50);
    // The temporary file of a killed creation is removed by the next
    // creation or resume of the same journal (its process is gone).
    assert_eq!(litter, 0, "temporary files left");
}

#[test]
fn an_empty_shell_left_by_an_older_version_is_replaced_with_a_notice() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "exp.toml", &small_experiment(3, 0.5, ""));
    std::fs::write(dir.path().join("e.sqlite"), b"").unwrap();
    // --resume cannot continue it (it holds no config) and says what to do.
    let o = hilbo_in(dir.path(), &resumed_run("e.sqlite"));
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("no complete journal header"),
        "{}",
        stderr(&o)
    );
    let o = hilbo_in(dir.path(), &fresh_run("exp.toml", "e.sqlite"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("starting afresh"), "{}", stderr(&o));
    assert!(finished(&dir.path().join("e.sqlite")));
    // A real journal is never replaced.
    let o = hilbo_in(dir.path(), &fresh_run("exp.toml", "e.sqlite"));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("exists already"), "{}", stderr(&o));
}
