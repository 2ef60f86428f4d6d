//! `hilbo study --variant earlier-studies-external --proposer CMD`: the
//! earlier studies' protocol with another program's proposals, on the
//! real binary.

use crate::common::{hilbo, json, stderr};

/// A proposer that asks for the centre of the box every time and
/// recommends the last setting it was told (the centre again), appending
/// each request's kind and its number of evaluations to `log`: the
/// protocol's wiring, not a model, is under test. It fails (no reply) if a
/// request lacks the exploration's eight evaluations.
fn centre(log: &std::path::Path) -> String {
    format!(
        r#"python3 -c "
import json, sys
for line in sys.stdin:
    r = json.loads(line)
    assert len(r['x']) == len(r['y']) == len(r['yvar']) >= 8, r
    assert all(v > 0 for v in r['yvar']), r
    with open('{}', 'a') as f:
        f.write('%s %d\n' % (r['request'], len(r['x'])))
    x = [(lo + hi) / 2 for lo, hi in r['bounds']] if r['request'] == 'next' else r['x'][-1]
    print(json.dumps({{'x': x}}), flush=True)
""#,
        log.display()
    )
}

#[test]
fn the_external_proposer_chooses_every_setting_and_the_recommendation() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("requests.log");
    let proposer = centre(&log);
    let out = hilbo(&[
        "study",
        "--subjects",
        "held-out",
        "--limit",
        "2",
        "--budgets",
        "5",
        "--resamples",
        "100",
        "--variant",
        "earlier-studies",
        "--variant",
        "earlier-studies-external",
        "--proposer",
        &proposer,
        "--json",
    ]);
    let r = json(&out);
    let sessions = r["sessions"].as_array().unwrap();
    let external: Vec<&serde_json::Value> = sessions
        .iter()
        .filter(|s| s["config"] == "earlier-studies-external")
        .collect();
    assert_eq!(external.len(), 2);
    let internal: Vec<&serde_json::Value> = sessions
        .iter()
        .filter(|s| s["config"] == "earlier-studies")
        .collect();
    for (e, i) in external.iter().zip(&internal) {
        // Two 2-minute windows fit in 5 minutes, whoever proposes.
        assert_eq!(e["optimisation_evaluations"], 2, "{e}");
        assert_eq!(i["optimisation_evaluations"], 2, "{i}");
        assert_eq!(e["subject"], i["subject"]);
        assert_eq!(e["recommended"].as_array().unwrap().len(), 6);
    }
    // Every proposal and the recommendation are the centre of the box, so
    // both members get the same recommendation, while hilbo's own proposals
    // differ between them (their own exploration designs and breaths).
    assert_eq!(external[0]["recommended"], external[1]["recommended"]);
    assert_ne!(internal[0]["recommended"], internal[1]["recommended"]);
    // Per session (one proposer each): two proposals after the 12
    // exploration evaluations (the default's two per parameter), then the
    // recommendation after all 14.
    let mut requests: Vec<String> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    requests.sort();
    assert_eq!(
        requests,
        [
            "best 14", "best 14", "next 12", "next 12", "next 13", "next 13"
        ]
    );
}

/// `hilbo study` on one held-out member, 5 minutes, the external variant
/// with `extra` arguments: its stderr, after checking it failed.
fn refused(extra: &[&str]) -> String {
    let mut args = vec![
        "study",
        "--subjects",
        "held-out",
        "--limit",
        "1",
        "--budgets",
        "5",
        "--variant",
        "earlier-studies-external",
    ];
    args.extend_from_slice(extra);
    let out = hilbo(&args);
    assert!(!out.status.success());
    stderr(&out)
}

#[test]
fn a_proposer_is_required_and_a_bad_one_names_itself() {
    let err = refused(&[]);
    assert!(err.contains("needs --proposer"), "{err}");
    // Out of the box: refused with the proposal and the bounds.
    let err = refused(&[
        "--proposer",
        r#"read l; echo '{"x": [1e6, 0, 0, 0, 0, 0]}'"#,
    ]);
    assert!(err.contains("outside the bounds"), "{err}");
}
