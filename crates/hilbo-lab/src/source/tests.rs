use std::time::Duration;

use proptest::prelude::*;
use tokio::io::AsyncWriteExt;
use tokio::net::TcpStream;

use super::*;
use crate::clock::Speed;

/// The fields of a breath item, or a panic naming what came instead.
fn breath(item: Option<SourceItem>) -> (f64, f64, f64, Option<String>) {
    match item {
        Some(SourceItem::Breath {
            time_s,
            vo2_ml_min,
            vco2_ml_min,
            marker,
            ..
        }) => (time_s, vo2_ml_min, vco2_ml_min, marker),
        other => panic!("expected a breath, got {other:?}"),
    }
}

fn reason(item: Option<SourceItem>) -> LineError {
    match item {
        Some(SourceItem::Malformed { reason, .. }) => reason,
        other => panic!("expected a malformed line, got {other:?}"),
    }
}

fn parse_one(line: &str) -> Option<SourceItem> {
    LineParser::new().parse_line(line)
}

// ---------------------------------------------------------------- CSV lines

#[test]
fn csv_breaths_parse() {
    assert_eq!(
        breath(parse_one("12.5,1010.25,850")),
        (12.5, 1010.25, 850.0, None)
    );
    assert_eq!(
        breath(parse_one("  12.5 , 1010 , 850 , walk  \r")),
        (12.5, 1010.0, 850.0, Some("walk".into()))
    );
    assert_eq!(
        breath(parse_one("1,2,3,\"rest, standing\"")),
        (1.0, 2.0, 3.0, Some("rest, standing".into()))
    );
    // An empty marker is no marker.
    assert_eq!(breath(parse_one("1,2,3,")), (1.0, 2.0, 3.0, None));
    // Transport parsing leaves physiology alone: negative and zero pass.
    assert_eq!(breath(parse_one("-1,0,-5")), (-1.0, 0.0, -5.0, None));
    assert_eq!(
        breath(parse_one("1e3,9.5E2,7e+2")),
        (1000.0, 950.0, 700.0, None)
    );
}

#[test]
fn csv_wrong_column_counts() {
    for (line, found) in [("1,2", 2), ("1", 1), ("1,2,3,m,extra", 5)] {
        let r = reason(parse_one(line));
        assert_eq!(
            r,
            LineError::WrongColumnCount {
                found,
                expected: "3 or 4".into(),
                layout: "time_s,vo2_ml_min,vco2_ml_min[,marker]".into(),
            },
            "{line}"
        );
        assert!(r.to_string().contains(&format!("found {found}")));
    }
}

#[test]
fn csv_empty_fields_name_the_column() {
    let cases = [
        (",2,3", 1, Field::Time),
        ("1,,3", 2, Field::Vo2),
        ("1,2,", 3, Field::Vco2),
        ("1, ,3", 2, Field::Vo2),
    ];
    for (line, column, field) in cases {
        let r = reason(parse_one(line));
        assert_eq!(r, LineError::EmptyField { column, field }, "{line}");
    }
    assert_eq!(
        reason(parse_one("1,,3")).to_string(),
        "column 2 (vo2_ml_min) is empty"
    );
}

#[test]
fn csv_non_numbers_and_non_finite_values() {
    assert_eq!(
        reason(parse_one("1,abc,3")),
        LineError::NotANumber {
            column: 2,
            field: Field::Vo2,
            value: "abc".into()
        }
    );
    assert_eq!(
        reason(parse_one("12:00:01,900,700")),
        LineError::NotANumber {
            column: 1,
            field: Field::Time,
            value: "12:00:01".into()
        }
    );
    assert_eq!(
        reason(parse_one("1,2,3.4.5")).to_string(),
        "column 3 (vco2_ml_min) = `3.4.5` is not a number"
    );
    for (line, column, field, value) in [
        ("NaN,2,3", 1, Field::Time, "NaN"),
        ("1,nan,3", 2, Field::Vo2, "nan"),
        ("1,2,inf", 3, Field::Vco2, "inf"),
        ("1,-inf,3", 2, Field::Vo2, "-inf"),
        ("1,2,Infinity", 3, Field::Vco2, "Infinity"),
        ("1e400,2,3", 1, Field::Time, "1e400"),
    ] {
        assert_eq!(
            reason(parse_one(line)),
            LineError::NonFinite {
                column,
                field,
                value: value.into()
            },
            "{line}"
        );
    }
    assert_eq!(
        reason(parse_one("1,2,inf")).to_string(),
        "column 3 (vco2_ml_min) = `inf` is not a finite number"
    );
}

#[test]
fn header_is_skipped_and_sets_the_order() {
    let mut p = LineParser::new();
    assert_eq!(p.parse_line("time_s,vo2_ml_min,vco2_ml_min,marker"), None);
    assert_eq!(breath(p.parse_line("1,900,700")), (1.0, 900.0, 700.0, None));
    assert_eq!(
        breath(p.parse_line("2,900,700,x")),
        (2.0, 900.0, 700.0, Some("x".into()))
    );
    // Short names, another order, any case.
    assert_eq!(p.parse_line("VCO2,t,vo2"), None);
    assert_eq!(breath(p.parse_line("700,3,900")), (3.0, 900.0, 700.0, None));
    // This layout has no marker: exactly three columns.
    assert_eq!(
        reason(p.parse_line("700,3,900,m")),
        LineError::WrongColumnCount {
            found: 4,
            expected: "3".into(),
            layout: "vco2_ml_min,time_s,vo2_ml_min".into()
        }
    );
    assert_eq!(p.line_number(), 6);
}

#[test]
fn bad_headers_are_reported() {
    assert_eq!(
        reason(parse_one("time_s,vo2,flow")),
        LineError::UnknownHeaderColumn {
            column: 3,
            name: "flow".into()
        }
    );
    assert_eq!(
        reason(parse_one("t,vo2,vco2,time")),
        LineError::RepeatedHeaderColumn {
            field: Field::Time,
            first: 1,
            second: 4
        }
    );
    assert_eq!(
        reason(parse_one("time_s,vo2_ml_min,marker")),
        LineError::IncompleteHeader { field: Field::Vco2 }
    );
    // A bad header leaves the layout in force unchanged.
    let mut p = LineParser::new();
    let _ = p.parse_line("t,vo2,flow");
    assert_eq!(breath(p.parse_line("1,2,3")), (1.0, 2.0, 3.0, None));
}

#[test]
fn blank_and_comment_lines_are_skipped_but_counted() {
    let mut p = LineParser::new();
    assert_eq!(p.parse_line(""), None);
    assert_eq!(p.parse_line("   \r"), None);
    assert_eq!(p.parse_line("# cart: Cosmed K5"), None);
    match p.parse_line("1,x,3") {
        Some(SourceItem::Malformed {
            line_number, line, ..
        }) => {
            assert_eq!(line_number, 4);
            assert_eq!(line, "1,x,3");
        }
        other => panic!("{other:?}"),
    }
}

// --------------------------------------------------------------- JSON lines

#[test]
fn json_breaths_parse() {
    assert_eq!(
        breath(parse_one(
            r#"{"time_s": 12.5, "vo2_ml_min": 1010, "vco2_ml_min": 850.5}"#
        )),
        (12.5, 1010.0, 850.5, None)
    );
    assert_eq!(
        breath(parse_one(
            r#"{"t": 1, "vo2": 2, "vco2": 3, "marker": "walk", "rer": 0.8}"#
        )),
        (1.0, 2.0, 3.0, Some("walk".into()))
    );
    assert_eq!(
        breath(parse_one(r#"{"t":1,"vo2":2,"vco2":3,"marker":7}"#)),
        (1.0, 2.0, 3.0, Some("7".into()))
    );
    assert_eq!(
        breath(parse_one(r#"{"t":1,"vo2":2,"vco2":3,"marker":null}"#)),
        (1.0, 2.0, 3.0, None)
    );
    // The exact decimal value survives (float_roundtrip).
    let (t, ..) = breath(parse_one(r#"{"t":1.4333333333333333,"vo2":2,"vco2":3}"#));
    assert_eq!(t.to_bits(), 1.4333333333333333_f64.to_bits());
}

#[test]
fn json_malformed_cases() {
    assert_eq!(
        reason(parse_one(r#"{"t": 1, "vco2": 3}"#)),
        LineError::MissingKey { field: Field::Vo2 }
    );
    assert_eq!(
        reason(parse_one(r#"{"t": 1, "vco2": 3}"#)).to_string(),
        "JSON key `vo2_ml_min` (or `vo2`) is missing"
    );
    assert_eq!(
        reason(parse_one(r#"{"t": 1, "time_s": 1, "vo2": 2, "vco2": 3}"#)),
        LineError::DuplicateKey {
            field: Field::Time,
            first: "time_s",
            second: "t"
        }
    );
    assert_eq!(
        reason(parse_one(r#"{"t": 1, "vo2": "900", "vco2": 3}"#)),
        LineError::JsonNotANumber {
            key: "vo2",
            value: "\"900\"".into()
        }
    );
    assert_eq!(
        reason(parse_one(r#"{"t": 1, "vo2": 2, "vco2": null}"#)),
        LineError::JsonNotANumber {
            key: "vco2",
            value: "null".into()
        }
    );
    assert_eq!(
        reason(parse_one(r#"{"t": 1, "vo2": 2, "vco2": 3, "marker": [1]}"#)),
        LineError::BadMarker {
            value: "[1]".into()
        }
    );
    assert_eq!(
        reason(parse_one("[1, 2, 3]")),
        LineError::JsonNotObject { found: "an array" }
    );
    assert!(matches!(
        reason(parse_one(r#"{"t": 1, "vo2": 2"#)),
        LineError::InvalidJson { .. }
    ));
    match reason(parse_one(r#"{"t": 1, "vo2": NaN, "vco2": 3}"#)) {
        LineError::InvalidJson { message } => {
            assert!(
                message.contains("NaN and Infinity are not JSON numbers"),
                "{message}"
            );
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        reason(parse_one(r#"{"t": 1e400, "vo2": 2, "vco2": 3}"#)),
        LineError::InvalidJson { .. }
    ));
}

// ------------------------------------------------------- raw lines, splitter

#[test]
fn raw_lines_report_transport_faults() {
    let mut p = LineParser::new().with_max_len(64);
    let item = p.parse_raw(
        RawLine::TooLong {
            prefix: b"1,2,3".to_vec(),
            len: 5000,
        },
        false,
    );
    match item {
        Some(SourceItem::Malformed { line, reason, .. }) => {
            assert_eq!(line, "1,2,3...");
            assert_eq!(reason, LineError::TooLong { len: 5000, max: 64 });
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        reason(p.parse_raw(RawLine::Complete(b"1,2,\xff3".to_vec()), false)),
        LineError::InvalidUtf8 { offset: 4 }
    );
    assert_eq!(
        reason(p.parse_raw(RawLine::Unterminated(b"1,2,3".to_vec()), false)),
        LineError::Unterminated
    );
    // A file's last line without a newline is complete.
    assert_eq!(
        breath(p.parse_raw(RawLine::Unterminated(b"1,2,3".to_vec()), true)),
        (1.0, 2.0, 3.0, None)
    );
    assert_eq!(p.line_number(), 4);
}

#[test]
fn splitter_caps_memory_on_an_endless_line() {
    let mut s = LineSplitter::new(100);
    let mut out = Vec::new();
    for _ in 0..1000 {
        s.push(&[b'7'; 1000], &mut out);
        assert!(s.buffered() <= 160);
    }
    assert!(out.is_empty());
    s.push(b"\n1,2,3\n", &mut out);
    assert_eq!(out.len(), 2);
    assert!(matches!(&out[0], RawLine::TooLong { len: 1_000_000, prefix } if prefix.len() == 160));
    assert_eq!(out[1], RawLine::Complete(b"1,2,3".to_vec()));
    assert_eq!(s.finish(), None);
}

#[test]
fn splitter_limit_is_inclusive_and_ignores_cr() {
    let mut s = LineSplitter::new(5);
    let mut out = Vec::new();
    s.push(b"12345\r\n123456\n", &mut out);
    assert_eq!(out[0], RawLine::Complete(b"12345".to_vec()));
    assert!(matches!(out[1], RawLine::TooLong { len: 6, .. }));
}

#[test]
fn a_stray_carriage_return_is_malformed_but_crlf_is_not() {
    let mut p = LineParser::new();
    match p.parse_line("30,1000,850\rgarbage") {
        Some(SourceItem::Malformed { line, reason, .. }) => {
            assert_eq!(line, "30,1000,850\rgarbage");
            assert_eq!(reason, LineError::StrayCarriageReturn { offset: 11 });
            assert!(reason.to_string().contains("carriage return"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    // JSON would take the CR for whitespace.
    assert_eq!(
        reason(p.parse_line("{\"t\":1,\"vo2\":900,\"vco2\":700}\r ")),
        LineError::StrayCarriageReturn { offset: 28 }
    );
    // A CRLF line end (the CR before the newline) is removed by the splitter.
    let mut s = LineSplitter::new(64);
    let mut out = Vec::new();
    s.push(b"30,1000,850\r\n31,1000,850\r\r\n", &mut out);
    assert_eq!(
        breath(p.parse_raw(out.remove(0), false)),
        (30.0, 1000.0, 850.0, None)
    );
    assert_eq!(
        reason(p.parse_raw(out.remove(0), false)),
        LineError::StrayCarriageReturn { offset: 11 }
    );
    // A byte-order mark before the first line is not part of the header.
    let mut p = LineParser::new();
    assert_eq!(p.parse_line("\u{feff}vco2,t,vo2"), None);
    assert_eq!(
        breath(p.parse_line("850,1,1000")),
        (1.0, 1000.0, 850.0, None)
    );
}

#[test]
fn header_errors_are_told_apart() {
    assert!(reason(parse_one("time_s,vo2_l_min,vco2")).is_header_error());
    assert!(reason(parse_one("time_s,vo2,vo2")).is_header_error());
    assert!(reason(parse_one("time_s,vo2")).is_header_error());
    assert!(!reason(parse_one("12,abc,800")).is_header_error());
    assert!(!reason(parse_one("1,2")).is_header_error());
}

proptest! {
    /// Whatever the chunking, the splitter returns the same lines.
    #[test]
    fn splitter_is_chunking_invariant(
        lines in proptest::collection::vec("[0-9a-z,.{}\": ]{0,40}", 0..20),
        cuts in proptest::collection::vec(0usize..2000, 0..10),
    ) {
        let text = lines.iter().map(|l| format!("{l}\n")).collect::<String>();
        let bytes = text.as_bytes();
        let mut cuts: Vec<usize> = cuts.into_iter().map(|c| c.min(bytes.len())).collect();
        cuts.sort_unstable();
        let mut s = LineSplitter::new(64);
        let mut out = Vec::new();
        let mut start = 0;
        for c in cuts.into_iter().chain([bytes.len()]) {
            s.push(&bytes[start..c], &mut out);
            start = c;
        }
        prop_assert_eq!(s.finish(), None);
        let expected: Vec<RawLine> = lines.iter().map(|l| RawLine::Complete(l.as_bytes().to_vec())).collect();
        prop_assert_eq!(out, expected);
    }

    /// Any finite breath written with `{}` (shortest round-trip) parses back exactly.
    #[test]
    fn csv_round_trip(t in -1e9f64..1e9, vo2 in -1e5f64..1e5, vco2 in -1e5f64..1e5) {
        let (a, b, c, m) = breath(parse_one(&format!("{t},{vo2},{vco2}")));
        prop_assert_eq!((a.to_bits(), b.to_bits(), c.to_bits(), m), (t.to_bits(), vo2.to_bits(), vco2.to_bits(), None));
    }
}

// ---------------------------------------------------------------- SourceSpec

#[test]
fn source_spec_parses() {
    assert_eq!(SourceSpec::parse("virtual"), Ok(SourceSpec::Virtual));
    let SourceSpec::Tcp(tcp) = SourceSpec::parse("tcp://127.0.0.1:5555").unwrap() else {
        panic!()
    };
    assert_eq!(tcp.addr(), "127.0.0.1:5555".parse().unwrap());
    let SourceSpec::Tcp(tcp) = SourceSpec::parse("tcp://localhost:0").unwrap() else {
        panic!()
    };
    assert_eq!(tcp.addr(), "127.0.0.1:0".parse().unwrap());
    let SourceSpec::Tcp(tcp) = SourceSpec::parse("tcp://[::1]:7000").unwrap() else {
        panic!()
    };
    assert_eq!(tcp.to_string(), "tcp://[::1]:7000");
    let SourceSpec::File(file) = SourceSpec::parse("file:data/breaths.csv").unwrap() else {
        panic!()
    };
    assert_eq!(file.path(), Path::new("data/breaths.csv"));
    assert_eq!(file.pacing(), Speed::Max);
    let SourceSpec::File(file) = SourceSpec::parse("file:///tmp/x:y.csv").unwrap() else {
        panic!()
    };
    assert_eq!(file.path(), Path::new("/tmp/x:y.csv"));
    let options = SourceOptions {
        pacing: Speed::DEFAULT,
        ..SourceOptions::default()
    };
    let SourceSpec::File(file) = SourceSpec::parse_with("file:a.csv", &options).unwrap() else {
        panic!()
    };
    assert_eq!(file.pacing(), Speed::DEFAULT);
    assert_eq!(
        SourceSpec::parse("file:a.csv").unwrap().to_string(),
        "file:a.csv"
    );
}

use std::path::Path;

#[test]
fn source_spec_errors() {
    use SourceSpecError as E;
    assert_eq!(SourceSpec::parse("cart"), Err(E::Unknown("cart".into())));
    assert_eq!(
        SourceSpec::parse("udp://127.0.0.1:5"),
        Err(E::Unknown("udp://127.0.0.1:5".into()))
    );
    assert_eq!(
        SourceSpec::parse("tcp://127.0.0.1"),
        Err(E::MissingPort("tcp://127.0.0.1".into()))
    );
    assert_eq!(
        SourceSpec::parse("tcp://127.0.0.1:"),
        Err(E::MissingPort("tcp://127.0.0.1:".into()))
    );
    assert!(matches!(
        SourceSpec::parse("tcp://127.0.0.1:99999"),
        Err(E::BadPort { .. })
    ));
    assert!(matches!(
        SourceSpec::parse("tcp://cart.lab:5000"),
        Err(E::BadHost { .. })
    ));
    assert!(matches!(
        SourceSpec::parse("tcp://127.0.0.1:5000/x"),
        Err(E::Trailing(_))
    ));
    assert_eq!(
        SourceSpec::parse("file:"),
        Err(E::EmptyPath("file:".into()))
    );
    let err = SourceSpec::parse("tcp://0.0.0.0:5000").unwrap_err();
    assert!(matches!(err, E::NonLoopback { .. }));
    assert!(err.to_string().contains("not a loopback address"), "{err}");
    assert!(SourceSpec::parse("tcp://192.168.1.20:5000").is_err());
    let allow = SourceOptions {
        allow_remote: true,
        ..SourceOptions::default()
    };
    assert!(SourceSpec::parse_with("tcp://0.0.0.0:5000", &allow).is_ok());
}

// ----------------------------------------------------------------- TCP source

async fn next(source: &mut TcpSource) -> SourceItem {
    // A guard against a hang, not a timing assertion.
    tokio::time::timeout(Duration::from_secs(10), source.next())
        .await
        .expect("the source produced no item within 10 s")
        .expect("listener stopped")
}

#[tokio::test]
async fn tcp_source_end_to_end_with_reconnects() {
    let config = TcpSourceConfig::parse("tcp://127.0.0.1:0").unwrap();
    let mut source = TcpSource::bind(&config).await.unwrap();
    let addr = source.local_addr();
    assert_ne!(addr.port(), 0);
    assert!(!source.activity().connected);

    // First bridge: a header, good and bad lines, cut at awkward places.
    let mut bridge = TcpStream::connect(addr).await.unwrap();
    let local = bridge.local_addr().unwrap();
    assert_eq!(
        next(&mut source).await,
        SourceItem::Connected { peer: local }
    );
    for chunk in [
        "time_s,vo2_ml_min,vco2_ml_min\n10.0,9",
        "00,700\r\n11.0,NaN,700\n{\"t\":12,\"vo2\":910,",
        "\"vco2\":710}\n13.0,920\n",
    ] {
        bridge.write_all(chunk.as_bytes()).await.unwrap();
    }
    assert_eq!(
        breath(Some(next(&mut source).await)),
        (10.0, 900.0, 700.0, None)
    );
    match next(&mut source).await {
        SourceItem::Malformed {
            line_number,
            line,
            reason,
        } => {
            assert_eq!(line_number, 3);
            assert_eq!(line, "11.0,NaN,700");
            assert!(matches!(reason, LineError::NonFinite { column: 2, .. }));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        breath(Some(next(&mut source).await)),
        (12.0, 910.0, 710.0, None)
    );
    assert!(matches!(
        next(&mut source).await,
        SourceItem::Malformed {
            reason: LineError::WrongColumnCount { found: 2, .. },
            ..
        }
    ));
    // Closing in the middle of a line: the fragment is not used.
    bridge.write_all(b"14.0,930,72").await.unwrap();
    drop(bridge);
    assert_eq!(
        reason(Some(next(&mut source).await)),
        LineError::Unterminated
    );
    assert!(matches!(
        next(&mut source).await,
        SourceItem::Disconnected { peer, ref reason } if peer == local && reason == "closed by the bridge"
    ));
    let activity = source.activity();
    assert_eq!((activity.breaths, activity.malformed), (2, 3));
    assert!(!activity.connected);

    // The bridge reconnects: new line numbers, default layout again.
    let mut second = TcpStream::connect(addr).await.unwrap();
    let second_addr = second.local_addr().unwrap();
    assert_eq!(
        next(&mut source).await,
        SourceItem::Connected { peer: second_addr }
    );
    second.write_all(b"15.0,940,730,walk\n").await.unwrap();
    match next(&mut source).await {
        SourceItem::Breath {
            line_number,
            marker,
            ..
        } => {
            assert_eq!(line_number, 1);
            assert_eq!(marker.as_deref(), Some("walk"));
        }
        other => panic!("{other:?}"),
    }
    assert!(source.activity().connected);

    // A third connection replaces the (possibly half-open) second one.
    let mut third = TcpStream::connect(addr).await.unwrap();
    let third_addr = third.local_addr().unwrap();
    assert!(matches!(
        next(&mut source).await,
        SourceItem::Disconnected { peer, ref reason } if peer == second_addr && reason.contains("replaced")
    ));
    assert_eq!(
        next(&mut source).await,
        SourceItem::Connected { peer: third_addr }
    );
    third.write_all(b"16.0,950,740\n").await.unwrap();
    assert_eq!(
        breath(Some(next(&mut source).await)),
        (16.0, 950.0, 740.0, None)
    );
    let activity = source.activity();
    assert_eq!(activity.connections, 3);
    assert_eq!(activity.breaths, 4);
    assert!(activity.connected);
}

#[tokio::test]
async fn a_replaced_connection_is_read_to_its_end_first() {
    let config = TcpSourceConfig::parse("tcp://127.0.0.1:0").unwrap();
    let mut source = TcpSource::bind(&config).await.unwrap();
    let addr = source.local_addr();
    let mut a = TcpStream::connect(addr).await.unwrap();
    let a_addr = a.local_addr().unwrap();
    assert_eq!(
        next(&mut source).await,
        SourceItem::Connected { peer: a_addr }
    );
    // More lines than the queue holds, so that most of them are still in
    // the socket when B arrives; the last one without its newline.
    let n = 3 * super::tcp::QUEUE_CAPACITY;
    let mut text: String = (0..n).map(|i| format!("{i},1000,850\n")).collect();
    text.push_str("99999,10");
    a.write_all(text.as_bytes()).await.unwrap();
    let mut b = TcpStream::connect(addr).await.unwrap();
    let b_addr = b.local_addr().unwrap();
    b.write_all(b"100000,1000,850\n").await.unwrap();
    // Every line of A, in order, before anything of B.
    for i in 0..n {
        match next(&mut source).await {
            SourceItem::Breath {
                line_number,
                time_s,
                ..
            } => {
                assert_eq!(line_number, i as u64 + 1);
                assert_eq!(time_s, i as f64);
            }
            other => panic!("line {i} of A: {other:?}"),
        }
    }
    // A's unfinished line is reported, not used and not lost silently.
    assert_eq!(
        reason(Some(next(&mut source).await)),
        LineError::Unterminated
    );
    match next(&mut source).await {
        SourceItem::Disconnected { peer, reason } => {
            assert_eq!(peer, a_addr);
            assert!(reason.contains("replaced by a new connection"), "{reason}");
            assert!(reason.contains("line(s) read after"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        next(&mut source).await,
        SourceItem::Connected { peer: b_addr }
    );
    assert_eq!(
        breath(Some(next(&mut source).await)),
        (100000.0, 1000.0, 850.0, None)
    );
    let activity = source.activity();
    assert_eq!(activity.breaths, n as u64 + 1);
    assert_eq!(activity.malformed, 1);
    drop(a);
}

#[tokio::test]
async fn tcp_overlong_line_is_reported_and_stream_continues() {
    let options = SourceOptions {
        max_line_bytes: 64,
        ..SourceOptions::default()
    };
    let config = TcpSourceConfig::parse_with("tcp://127.0.0.1:0", &options).unwrap();
    let mut source = TcpSource::bind(&config).await.unwrap();
    let mut bridge = TcpStream::connect(source.local_addr()).await.unwrap();
    assert!(matches!(
        next(&mut source).await,
        SourceItem::Connected { .. }
    ));
    let long = "9".repeat(100_000);
    bridge
        .write_all(format!("{long}\n1,2,3\n").as_bytes())
        .await
        .unwrap();
    assert_eq!(
        reason(Some(next(&mut source).await)),
        LineError::TooLong {
            len: 100_000,
            max: 64
        }
    );
    assert_eq!(breath(Some(next(&mut source).await)), (1.0, 2.0, 3.0, None));
}

#[tokio::test]
async fn tcp_bind_error_names_the_address() {
    let config = TcpSourceConfig::parse("tcp://127.0.0.1:0").unwrap();
    let first = TcpSource::bind(&config).await.unwrap();
    let taken = TcpSourceConfig::parse(&format!("tcp://{}", first.local_addr())).unwrap();
    let err = TcpSource::bind(&taken).await.unwrap_err();
    assert!(matches!(err, SourceError::Bind { .. }));
    assert!(
        err.to_string().contains(&first.local_addr().to_string()),
        "{err}"
    );
}

// --------------------------------------------------------------- file replay

fn write_file(dir: &tempfile::TempDir, text: &str) -> std::path::PathBuf {
    let path = dir.path().join("breaths.csv");
    std::fs::write(&path, text).unwrap();
    path
}

#[tokio::test]
async fn file_replay_reads_everything_then_ends() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(
        &dir,
        "time_s,vo2_ml_min,vco2_ml_min,marker\n0,900,700,start\n2.5,bad,700\n\n{\"t\":5,\"vo2\":910,\"vco2\":720}\n7.5,920,730",
    );
    let spec = SourceSpec::parse(&format!("file:{}", path.display())).unwrap();
    let mut source = ExternalSource::open(&spec).await.unwrap();
    assert_eq!(
        breath(source.next().await.unwrap()),
        (0.0, 900.0, 700.0, Some("start".into()))
    );
    match source.next().await.unwrap() {
        Some(SourceItem::Malformed { line_number, .. }) => assert_eq!(line_number, 3),
        other => panic!("{other:?}"),
    }
    assert_eq!(
        breath(source.next().await.unwrap()),
        (5.0, 910.0, 720.0, None)
    );
    // The last line has no newline: a file is complete, so it counts.
    assert_eq!(
        breath(source.next().await.unwrap()),
        (7.5, 920.0, 730.0, None)
    );
    assert_eq!(source.next().await.unwrap(), None);
    assert_eq!(source.next().await.unwrap(), None);
    let activity = source.activity();
    assert_eq!((activity.breaths, activity.malformed), (3, 1));
}

#[tokio::test]
async fn file_replay_missing_file() {
    let err = ExternalSource::open(&SourceSpec::parse("file:/nonexistent/b.csv").unwrap())
        .await
        .unwrap_err();
    assert!(matches!(err, SourceError::Open { .. }));
    assert!(err.to_string().contains("/nonexistent/b.csv"), "{err}");
    assert!(matches!(
        ExternalSource::open(&SourceSpec::Virtual).await,
        Err(SourceError::NotExternal)
    ));
}

#[tokio::test(start_paused = true)]
async fn file_replay_is_paced_by_the_timestamps() {
    let dir = tempfile::tempdir().unwrap();
    // A backwards timestamp and a malformed line are released at once.
    let path = write_file(&dir, "100,1,1\n110,1,1\n105,1,1\nx\n160,1,1\n");
    let config = FileReplayConfig::new(&path).with_pacing(Speed::factor(10.0).unwrap());
    let mut source = FileSource::open(&config).unwrap();
    let start = tokio::time::Instant::now();
    let mut released = Vec::new();
    while let Some(item) = source.next().await.unwrap() {
        released.push(((tokio::time::Instant::now() - start), item));
    }
    let wall: Vec<Duration> = released.iter().map(|(d, _)| *d).collect();
    assert_eq!(
        wall,
        vec![
            Duration::ZERO,
            Duration::from_secs(1),
            Duration::from_secs(1),
            Duration::from_secs(1),
            Duration::from_secs(6)
        ]
    );
}

#[tokio::test(start_paused = true)]
async fn file_replay_next_is_cancel_safe() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, "0,1,1\n60,2,2\n");
    let config = FileReplayConfig::new(&path).with_pacing(Speed::REAL_TIME);
    let mut source = FileSource::open(&config).unwrap();
    assert_eq!(breath(source.next().await.unwrap()).0, 0.0);
    // Give up waiting after 1 s: the pending breath is kept, not lost.
    let gave_up = tokio::time::timeout(Duration::from_secs(1), source.next()).await;
    assert!(gave_up.is_err());
    let start = tokio::time::Instant::now();
    assert_eq!(breath(source.next().await.unwrap()), (60.0, 2.0, 2.0, None));
    assert_eq!(tokio::time::Instant::now() - start, Duration::from_secs(59));
}

#[tokio::test(start_paused = true)]
async fn silence_is_measured_on_the_wall_clock() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_file(&dir, "0,1,1\nbad\n");
    let mut source = FileSource::open(&FileReplayConfig::new(&path)).unwrap();
    tokio::time::advance(Duration::from_secs(3)).await;
    // Nothing yet: measured from the opening.
    assert_eq!(source.activity().since_last_breath, Duration::from_secs(3));
    source.next().await.unwrap();
    tokio::time::advance(Duration::from_secs(5)).await;
    source.next().await.unwrap();
    tokio::time::advance(Duration::from_secs(2)).await;
    let a = source.activity();
    assert_eq!(a.since_last_breath, Duration::from_secs(7));
    assert_eq!(a.since_last_line, Duration::from_secs(2));
    assert_eq!((a.lines, a.breaths, a.malformed), (2, 1, 1));
}

#[test]
fn read_items_reports_io_errors() {
    struct Failing(usize);
    impl std::io::Read for Failing {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            if self.0 == 0 {
                self.0 = 1;
                let text = b"1,2,3\n4,5";
                buf[..text.len()].copy_from_slice(text);
                Ok(text.len())
            } else {
                Err(std::io::Error::other("disk gone"))
            }
        }
    }
    let mut items = read_items(std::io::BufReader::new(Failing(0)));
    assert_eq!(
        breath(items.next().map(|r| r.unwrap())),
        (1.0, 2.0, 3.0, None)
    );
    assert!(items.next().unwrap().is_err());
    assert!(items.next().is_none());
}
