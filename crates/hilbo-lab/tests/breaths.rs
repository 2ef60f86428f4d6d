//! The breath readers on files the tests write (CSV, Parvo) or ship
//! (`tests/data/*.xlsx`, made by `tests/data/make_cosmed_fixtures.py`).

use std::path::{Path, PathBuf};

use hilbo_lab::breaths::{
    BreathFormat, BreathsError, detect_format, read_breaths, read_cosmed_xlsx, read_csv,
    read_parvo_csv, split_conditions,
};
use hilbo_lab::source::{Field, LineError};

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

#[test]
fn csv_reads_columns_in_any_order_with_markers() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "b.csv",
        "marker,VCO2_ml_min,time_s,vo2_ml_min\nA,850,0,1000\n,860,2.5,1010\n\nB,700,5,800\n",
    );
    let r = read_csv(&p).unwrap();
    assert!(r.rejected.is_empty());
    let b = r.breaths;
    assert_eq!(b.len(), 3);
    assert_eq!(b[1].time_s, 2.5);
    assert_eq!(b[1].vo2_ml_min, 1010.0);
    assert_eq!(b[1].vco2_ml_min, 860.0);
    assert_eq!(b[0].marker.as_deref(), Some("A"));
    assert_eq!(b[1].marker, None);
    let c = split_conditions(&b);
    assert_eq!(c.len(), 2);
    assert_eq!(c[1].marker.as_deref(), Some("B"));
    assert_eq!(detect_format(&p).unwrap(), BreathFormat::Csv);
}

#[test]
fn csv_errors_name_file_row_and_column() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "m.csv", "time_s,vo2_ml_min\n0,1000\n");
    let e = read_csv(&p).unwrap_err();
    assert!(
        matches!(
            e,
            BreathsError::Header {
                line: 1,
                reason: LineError::IncompleteHeader { field: Field::Vco2 },
                ..
            }
        ),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("m.csv") && msg.contains("vco2_ml_min"),
        "{msg}"
    );
    // An unknown column is an error naming it.
    let p = write(
        dir.path(),
        "x.csv",
        "time_s,vo2_ml_min,vco2_ml_min,extra\n0,1000,850,x\n",
    );
    let msg = read_csv(&p).unwrap_err().to_string();
    assert!(
        msg.contains("x.csv") && msg.contains("column 4") && msg.contains("`extra`"),
        "{msg}"
    );

    // A row that is not a breath is a counted rejection with its row.
    let p = write(
        dir.path(),
        "v.csv",
        "time_s,vo2_ml_min,vco2_ml_min\n0,1000,850\n2,abc,850\n4,1010,860\n",
    );
    let r = read_csv(&p).unwrap();
    assert_eq!(r.breaths.len(), 2);
    assert_eq!(r.rejected.len(), 1);
    assert_eq!(r.rejected[0].row, 3);
    assert_eq!(r.rejected[0].text, "2,abc,850");
    assert!(
        r.rejected[0].reason.contains("vo2_ml_min") && r.rejected[0].reason.contains("abc"),
        "{:?}",
        r.rejected
    );

    let p = write(
        dir.path(),
        "l.csv",
        "time_s,vo2_ml_min,vco2_ml_min\n0,1.0,0.85\n2,1.1,0.9\n4,1.05,0.88\n",
    );
    let e = read_csv(&p).unwrap_err();
    assert!(
        matches!(e, BreathsError::LikelyLitresPerMinute { row: 2, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("L/min"));

    let p = write(dir.path(), "e.csv", "time_s,vo2_ml_min,vco2_ml_min\n");
    assert!(matches!(
        read_csv(&p).unwrap_err(),
        BreathsError::Empty { .. }
    ));

    let p = dir.path().join("bin.csv");
    std::fs::write(&p, [0x00u8, 0xff, 0x10, 0x00]).unwrap();
    assert!(matches!(
        read_csv(&p).unwrap_err(),
        BreathsError::NotThisFormat { .. }
    ));
    assert!(matches!(
        read_csv(&dir.path().join("missing.csv")).unwrap_err(),
        BreathsError::Io { .. }
    ));
}

const PARVO: &str = "\
Parvo Medics TrueOne 2400,,,,,
Date,2024,Month,5,Day,3
Name,Doe,Jane,,,
Age,31,Sex,F,,
Insp. temp,22.1,Baro. pressure,760,,
,,,,,
TIME,VO2,VO2/kg,VCO2,RER,HR
,STPD,STPD,STPD,,
min,L/min,ml/kg/m,L/min,,bpm
,,,,,
0.05,1.00,14.3,0.85,0.85,100
0.10,1.02,14.6,0.86,0.84,101
0:09,1.10,15.7,0.93,0.85,102
0.20,1.15,16.4,0.98,0.85,103
,,,,,
Events,,,,,
0.08,condition A,,,,
";

#[test]
fn parvo_reads_litres_minutes_and_events() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "parvo.csv", PARVO);
    assert_eq!(detect_format(&p).unwrap(), BreathFormat::ParvoCsv);
    let r = read_breaths(&p, None).unwrap();
    assert!(r.rejected.is_empty());
    let b = r.breaths;
    assert_eq!(b.len(), 4);
    assert!((b[0].time_s - 3.0).abs() < 1e-9);
    assert!((b[2].time_s - 9.0).abs() < 1e-9);
    assert!((b[0].vo2_ml_min - 1000.0).abs() < 1e-9);
    assert!((b[3].vco2_ml_min - 980.0).abs() < 1e-9);
    // event at 0.08 min = 4.8 s marks the breath at 6 s
    assert_eq!(b[1].marker.as_deref(), Some("condition A"));
    assert_eq!(b[0].marker, None);

    let bad = PARVO.replace("0.10,1.02", "0.10,x.02");
    let p = write(dir.path(), "bad.csv", &bad);
    let r = read_parvo_csv(&p).unwrap();
    assert_eq!(r.breaths.len(), 3);
    assert_eq!(r.rejected.len(), 1);
    assert_eq!(r.rejected[0].row, 12);
    assert!(
        r.rejected[0].reason.contains("VO2") && r.rejected[0].reason.contains("x.02"),
        "{:?}",
        r.rejected
    );

    let p = write(dir.path(), "nohdr.csv", "Parvo,,\nfoo,bar,baz\n");
    assert!(matches!(
        read_parvo_csv(&p).unwrap_err(),
        BreathsError::MissingColumn { .. }
    ));
    assert!(detect_format(&p).is_err());
}

#[test]
fn cosmed_xlsx_reads_the_data_sheet() {
    let p = fixture("cosmed_ok.xlsx");
    assert_eq!(detect_format(&p).unwrap(), BreathFormat::CosmedXlsx);
    let r = read_cosmed_xlsx(&p).unwrap();
    assert!(r.rejected.is_empty());
    let b = r.breaths;
    assert_eq!(b.len(), 7);
    let times = [3.0, 5.5, 8.0, 10.5, 13.0, 15.5, 18.0];
    for (br, t) in b.iter().zip(times) {
        assert!((br.time_s - t).abs() < 1e-3, "{} vs {t}", br.time_s);
    }
    assert_eq!(b[0].vo2_ml_min, 900.0);
    assert_eq!(b[3].vco2_ml_min, 850.0);
    let c = split_conditions(&b);
    assert_eq!(c.len(), 2);
    assert_eq!(c[0].marker.as_deref(), Some("baseline"));
    assert_eq!(c[1].marker.as_deref(), Some("A"));
    assert_eq!(c[1].breaths.len(), 4);
}

#[test]
fn cosmed_xlsx_errors() {
    let e = read_cosmed_xlsx(&fixture("cosmed_litres.xlsx")).unwrap_err();
    let msg = e.to_string();
    assert!(
        matches!(e, BreathsError::LikelyLitresPerMinute { row: 4, .. }),
        "{msg}"
    );
    assert!(msg.contains("M (VO2)") && msg.contains("L/min"), "{msg}");

    let r = read_cosmed_xlsx(&fixture("cosmed_bad_cell.xlsx")).unwrap();
    assert_eq!(r.rejected.len(), 1, "{:?}", r.rejected);
    assert_eq!(r.rejected[0].row, 6);
    let reason = &r.rejected[0].reason;
    assert!(
        reason.contains("M (VO2)") && reason.contains("abc"),
        "{reason}"
    );

    let e = read_cosmed_xlsx(&fixture("cosmed_no_data_sheet.xlsx")).unwrap_err();
    assert!(matches!(e, BreathsError::MissingSheet { .. }), "{e}");
    assert!(e.to_string().contains("Results"));

    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "fake.xlsx", "time_s,vo2_ml_min\n");
    assert!(matches!(
        read_cosmed_xlsx(&p).unwrap_err(),
        BreathsError::NotThisFormat { .. }
    ));
}

#[test]
fn omnia_text_is_detected_and_read_like_the_live_source_reads_it() {
    let dir = tempfile::tempdir().unwrap();
    let text = "ID\tS-017\nName\tt\tVO2\tVCO2\tMarker\n\th:mm:ss\tL/min\tL/min\t\n\
                \t0:00:02\t1,01\t0,86\t\n\t0:00:04.5\t1,02\t0,87\tA\n\t0:00:07\t?\t0,87\t\n";
    let p = write(dir.path(), "omnia.txt", text);
    assert_eq!(detect_format(&p).unwrap(), BreathFormat::CosmedText);
    let r = read_breaths(&p, None).unwrap();
    assert_eq!(r.format, BreathFormat::CosmedText);
    let b = &r.breaths;
    assert_eq!(b.len(), 2);
    assert_eq!(
        (b[0].time_s, b[0].vo2_ml_min, b[0].vco2_ml_min),
        (2.0, 1010.0, 860.0)
    );
    assert_eq!((b[1].time_s, b[1].marker.as_deref()), (4.5, Some("A")));
    assert_eq!(r.rejected.len(), 1);
    assert_eq!(r.rejected[0].row, 6);
    assert!(r.rejected[0].reason.contains("VO2"), "{:?}", r.rejected);
    let p = write(dir.path(), "none.txt", "t\tVO2\tVCO2\n");
    assert!(matches!(
        read_breaths(&p, Some(BreathFormat::CosmedText)).unwrap_err(),
        BreathsError::Empty { .. }
    ));
}
