//! A bounded fuzz harness for the breath input readers, run by `cargo test`:
//! the line parser (bytes cut into lines, lines into breaths), the breaths
//! CSV file reader, the COSMED xlsx reader and the Parvo CSV reader.
//!
//! Each reader gets generated inputs (random bytes, and inputs built from the
//! tokens that broke or could break a reader: stray `\r`, quotes, `NaN`,
//! byte-order marks, huge numbers, overlong lines, far cell references), and
//! every file of the committed corpus `tests/corpus/breaths/` is replayed on
//! every run. For each input the harness asserts that the reader returns
//! (no panic), within [`TIME_LIMIT`], and that what it returns is
//! consistent: every breath is finite, and breaths plus rejected rows never
//! outnumber the input's lines.
//!
//! `HILBO_FUZZ_CASES=N` sets the number of generated inputs per reader
//! (default: [`DEFAULT_CASES`]); each test prints how many inputs it ran.

#[path = "support/xlsx.rs"]
mod xlsx;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hilbo_lab::breaths::{BreathRecording, parse_csv, parse_parvo_csv, read_cosmed_xlsx};
use hilbo_lab::source::{LineParser, LineSplitter, RawLine, SourceItem};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};

/// The longest one input may take (a bound on a hang, far above the
/// milliseconds each takes).
const TIME_LIMIT: Duration = Duration::from_secs(5);

/// Generated inputs per reader by default.
const DEFAULT_CASES: u32 = 600;

fn cases(scale: u32) -> u32 {
    let base = std::env::var("HILBO_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(DEFAULT_CASES);
    (base / scale).max(1)
}

fn runner(cases: u32, seed: u8) -> TestRunner {
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    // A fixed seed: the same inputs on every run (new ones come from
    // HILBO_FUZZ_CASES and the corpus).
    TestRunner::new_with_rng(
        config,
        proptest::test_runner::TestRng::from_seed(
            proptest::test_runner::RngAlgorithm::ChaCha,
            &[seed; 32],
        ),
    )
}

fn corpus_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus/breaths")
}

/// The corpus files whose name ends in `suffix`, sorted.
fn corpus(suffix: &str) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(corpus_dir())
        .expect("the corpus directory")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.ends_with(suffix))
        })
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no corpus files *{suffix}");
    files
}

fn timed<T>(what: &str, f: impl FnOnce() -> T) -> T {
    let start = Instant::now();
    let out = f();
    let took = start.elapsed();
    assert!(took < TIME_LIMIT, "{what} took {took:?}");
    out
}

// ------------------------------------------------------------- line parser

/// Bytes through the splitter (cut at `cuts`) and the parser; checks the
/// items. Returns the number of items.
fn check_lines(bytes: &[u8], cuts: &[usize], max_len: usize) -> usize {
    let mut splitter = LineSplitter::new(max_len);
    let mut parser = LineParser::new().with_max_len(max_len);
    let mut raw = Vec::new();
    let mut start = 0;
    let mut cuts: Vec<usize> = cuts.iter().map(|&c| c.min(bytes.len())).collect();
    cuts.sort_unstable();
    for c in cuts.into_iter().chain([bytes.len()]) {
        splitter.push(&bytes[start..c], &mut raw);
        assert!(
            splitter.buffered() <= (max_len + 1).max(160),
            "the splitter's memory is bounded"
        );
        start = c;
    }
    raw.extend(splitter.finish());
    let newlines = bytes.iter().filter(|&&b| b == b'\n').count();
    assert!(raw.len() <= newlines + 1);
    let mut items = 0;
    let mut last_line = 0;
    for line in raw {
        if let RawLine::TooLong { prefix, .. } = &line {
            assert!(prefix.len() <= 160);
        }
        let item = parser.parse_raw(line, true);
        assert_eq!(
            parser.line_number(),
            last_line + 1,
            "one line number per line"
        );
        last_line = parser.line_number();
        match item {
            Some(SourceItem::Breath {
                line_number,
                time_s,
                vo2_ml_min,
                vco2_ml_min,
                ..
            }) => {
                assert_eq!(line_number, last_line);
                assert!(time_s.is_finite() && vo2_ml_min.is_finite() && vco2_ml_min.is_finite());
                items += 1;
            }
            Some(SourceItem::Malformed {
                line_number, line, ..
            }) => {
                assert_eq!(line_number, last_line);
                assert!(
                    line.len() <= max_len.max(160) * 3 + 3,
                    "a report is bounded"
                );
                items += 1;
            }
            Some(other) => panic!("a line parser made {other:?}"),
            None => {}
        }
    }
    items
}

/// Tokens that make breath lines, good and bad.
fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        4 => "-?[0-9]{1,6}(\\.[0-9]{1,4})?".prop_map(String::from),
        1 => Just(",".to_string()),
        3 => Just(",".to_string()),
        2 => Just("\n".to_string()),
        1 => Just("\r\n".to_string()),
        1 => Just("\r".to_string()),
        1 => prop_oneof![
            Just("NaN"), Just("inf"), Just("-Infinity"), Just("1e308"), Just("1e309"),
            Just("-0"), Just("0x10"), Just("1_000"), Just(""), Just(" "), Just("\t"),
        ].prop_map(String::from),
        1 => prop_oneof![
            Just("time_s"), Just("vo2_ml_min"), Just("vco2_ml_min"), Just("marker"), Just("t"),
            Just("VO2"), Just("vco2"), Just("extra"), Just("time_s,vo2_ml_min,vco2_ml_min\n"),
            Just("vco2,t,vo2,marker\n"), Just("time_s,time_s,vo2\n"),
        ].prop_map(String::from),
        1 => prop_oneof![
            Just("\""), Just("\"walk, fast\""), Just("\"\"\""), Just("#"), Just("\u{feff}"),
            Just("\u{0}"), Just("é"), Just("{"), Just("}"), Just("[1,2,3]"),
            Just("{\"t\":1,\"vo2\":900,\"vco2\":700}"), Just("{\"t\":1,\"t\":2}"),
            Just("{\"time_s\":1e999,\"vo2\":1,\"vco2\":1}"), Just("{\"t\":\"1\",\"vo2\":[],\"vco2\":{}}"),
        ].prop_map(String::from),
        1 => (1usize..6000).prop_map(|n| "9".repeat(n)),
    ]
}

fn line_text() -> impl Strategy<Value = String> {
    proptest::collection::vec(token(), 0..120).prop_map(|t| t.concat())
}

#[test]
fn fuzz_line_parser() {
    let mut ran = 0_u64;
    let n = cases(1);
    let mut r = runner(n, 1);
    r.run(
        &(
            proptest::collection::vec(any::<u8>(), 0..600),
            proptest::collection::vec(0usize..700, 0..8),
            prop_oneof![Just(64usize), Just(4096usize)],
        ),
        |(bytes, cuts, max)| {
            timed("line parser on random bytes", || {
                check_lines(&bytes, &cuts, max)
            });
            Ok(())
        },
    )
    .expect("random bytes");
    ran += u64::from(n);
    let mut r = runner(n, 2);
    r.run(
        &(line_text(), proptest::collection::vec(0usize..5000, 0..8)),
        |(text, cuts)| {
            timed("line parser on breath-like text", || {
                check_lines(text.as_bytes(), &cuts, 4096)
            });
            Ok(())
        },
    )
    .expect("breath-like text");
    ran += u64::from(n);
    for path in corpus(".lines") {
        let bytes = std::fs::read(&path).unwrap();
        for cuts in [
            vec![],
            vec![1, 7, 100],
            (0..bytes.len()).collect::<Vec<_>>(),
        ] {
            timed(&path.display().to_string(), || {
                check_lines(&bytes, &cuts, 4096)
            });
            ran += 1;
        }
    }
    eprintln!("fuzz_line_parser: {ran} inputs, no panic, each under {TIME_LIMIT:?}");
}

// --------------------------------------------------------- breath files

/// A reader's result is consistent with its input of `lines` lines.
fn check_recording(r: &BreathRecording, lines: usize) {
    assert!(r.breaths.len() + r.rejected.len() <= lines.max(1));
    for b in &r.breaths {
        assert!(b.time_s.is_finite() && b.vo2_ml_min.is_finite() && b.vco2_ml_min.is_finite());
    }
    let rows: Vec<u64> = r.rejected.iter().map(|x| x.row).collect();
    assert!(
        rows.windows(2).all(|w| w[0] <= w[1]),
        "rows in order: {rows:?}"
    );
}

fn check_csv(text: &str) {
    let lines = text.split('\n').count();
    if let Ok(r) = timed("breaths CSV", || parse_csv(text, Path::new("fuzz.csv"))) {
        check_recording(&r, lines);
    }
}

fn check_parvo(text: &str) {
    let lines = text.split('\n').count() + text.matches('\r').count();
    if let Ok(r) = timed("Parvo CSV", || parse_parvo_csv(text, Path::new("fuzz.csv"))) {
        check_recording(&r, lines);
    }
}

#[test]
fn fuzz_csv_breath_file() {
    let n = cases(1);
    let mut ran = 0_u64;
    let header = prop_oneof![
        Just(String::new()),
        Just("time_s,vo2_ml_min,vco2_ml_min,marker\n".to_string()),
        Just("time_s,vo2_ml_min,vco2_ml_min\n".to_string()),
        Just("\u{feff}t,vo2,vco2\n".to_string()),
    ];
    let mut r = runner(n, 3);
    r.run(&(header, line_text()), |(h, body)| {
        check_csv(&format!("{h}{body}"));
        Ok(())
    })
    .expect("breath-like files");
    ran += u64::from(n);
    let mut r = runner(n / 2, 4);
    r.run(&proptest::collection::vec(any::<u8>(), 0..800), |bytes| {
        check_csv(&String::from_utf8_lossy(&bytes));
        Ok(())
    })
    .expect("random files");
    ran += u64::from((n / 2).max(1));
    for path in corpus(".csv") {
        let text = String::from_utf8_lossy(&std::fs::read(&path).unwrap()).into_owned();
        check_csv(&text);
        ran += 1;
    }
    eprintln!("fuzz_csv_breath_file: {ran} inputs, no panic, each under {TIME_LIMIT:?}");
}

fn parvo_text() -> impl Strategy<Value = String> {
    let row = prop_oneof![
        3 => proptest::collection::vec(
            prop_oneof![
                "[0-9]{1,2}\\.[0-9]{1,3}".prop_map(String::from),
                "[0-9]{1,2}:[0-9]{2}".prop_map(String::from),
                Just(String::new()),
                Just("x.02".to_string()),
                Just("NaN".to_string()),
                Just("\"".to_string()),
            ],
            1..7,
        )
        .prop_map(|c| c.join(",")),
        1 => Just("TIME,VO2,VO2/kg,VCO2,RER,HR".to_string()),
        1 => Just(",STPD,STPD,STPD,,".to_string()),
        1 => Just("min,L/min,ml/kg/m,L/min,,bpm".to_string()),
        1 => Just(",,,,,".to_string()),
        1 => Just("Events,,,,,".to_string()),
        1 => "[0-9]\\.[0-9]{2},condition [A-C]".prop_map(String::from),
        1 => Just("Parvo Medics TrueOne 2400,,,,,".to_string()),
    ];
    proptest::collection::vec(row, 0..60).prop_map(|rows| rows.join("\n"))
}

#[test]
fn fuzz_parvo_reader() {
    let n = cases(1);
    let mut ran = 0_u64;
    let mut r = runner(n, 5);
    r.run(&parvo_text(), |text| {
        check_parvo(&text);
        Ok(())
    })
    .expect("Parvo-like files");
    ran += u64::from(n);
    for path in corpus(".parvo") {
        let text = String::from_utf8_lossy(&std::fs::read(&path).unwrap()).into_owned();
        check_parvo(&text);
        ran += 1;
    }
    eprintln!("fuzz_parvo_reader: {ran} inputs, no panic, each under {TIME_LIMIT:?}");
}

// ------------------------------------------------------------------ xlsx

fn check_xlsx_bytes(dir: &Path, bytes: &[u8]) {
    let p = dir.join("fuzz.xlsx");
    std::fs::write(&p, bytes).unwrap();
    if let Ok(r) = timed("COSMED xlsx", || read_cosmed_xlsx(&p)) {
        check_recording(&r, usize::MAX);
    }
}

fn sheet_cells() -> impl Strategy<Value = String> {
    let value = prop_oneof![
        Just("t".to_string()),
        Just("VO2".to_string()),
        Just("VCO2".to_string()),
        Just("Marker".to_string()),
        Just("hh:mm:ss".to_string()),
        "0\\.000[0-9]{1,3}".prop_map(String::from),
        "[0-9]{3,4}".prop_map(String::from),
        Just("abc".to_string()),
        Just("0:01:30".to_string()),
        Just("1e308".to_string()),
    ];
    // Rows and columns near the table, and far ones (ZZ100000, XFD1048576).
    let col = prop_oneof![8 => 0usize..8, 1 => Just(701usize), 1 => Just(16_383usize)];
    let row = prop_oneof![8 => 1usize..30, 1 => Just(100_000usize), 1 => Just(1_048_576usize)];
    proptest::collection::vec((row, col, value), 0..60).prop_map(|mut cells| {
        cells.sort_by_key(|c| (c.0, c.1));
        cells.dedup_by_key(|c| (c.0, c.1));
        let mut xml = String::new();
        let mut current = None;
        for (r, c, v) in cells {
            if current != Some(r) {
                if current.is_some() {
                    xml.push_str("</row>");
                }
                xml.push_str(&format!(r#"<row r="{r}">"#));
                current = Some(r);
            }
            xml.push_str(&xlsx::cell(c, r, &v));
        }
        if current.is_some() {
            xml.push_str("</row>");
        }
        xml
    })
}

#[test]
fn fuzz_cosmed_reader() {
    let dir = tempfile::tempdir().unwrap();
    let n = cases(4);
    let mut ran = 0_u64;
    let mut r = runner(n, 6);
    r.run(&sheet_cells(), |cells| {
        let book = xlsx::workbook(&[("Data", Some("A1:XFD1048576"), &cells)]);
        check_xlsx_bytes(dir.path(), &book);
        Ok(())
    })
    .expect("generated sheets");
    ran += u64::from(n);
    // Byte flips in a valid workbook (the zip and XML layers).
    let good = xlsx::workbook(&[(
        "Data",
        None,
        &xlsx::cosmed_rows(&[(3.0, 900.0, 760.0, Some("A")), (5.5, 910.0, 770.0, None)]),
    )]);
    let mut r = runner(n, 7);
    r.run(
        &proptest::collection::vec((0..good.len(), any::<u8>()), 1..6),
        |flips| {
            let mut bytes = good.clone();
            for (i, b) in flips {
                bytes[i] = b;
            }
            check_xlsx_bytes(dir.path(), &bytes);
            Ok(())
        },
    )
    .expect("flipped workbooks");
    ran += u64::from(n);
    for path in corpus(".sheet.xml") {
        let cells = std::fs::read_to_string(&path).unwrap();
        let book = xlsx::workbook(&[("Data", None, cells.trim())]);
        check_xlsx_bytes(dir.path(), &book);
        ran += 1;
    }
    for path in corpus(".xlsx") {
        check_xlsx_bytes(dir.path(), &std::fs::read(&path).unwrap());
        ran += 1;
    }
    eprintln!("fuzz_cosmed_reader: {ran} inputs, no panic, each under {TIME_LIMIT:?}");
}
