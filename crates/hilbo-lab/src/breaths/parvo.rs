//! The Parvo Medics TrueOne 2400 CSV export (layout in the module docs of
//! [`super`]).

use std::path::Path;

use hilbo_core::estimate::Breath;

use super::{
    BreathFormat, BreathRecording, BreathsError, MAX_ROWS, RejectedRow, median, parse_clock,
    read_text,
};

const EXPECTED: &str = "Parvo TrueOne CSV";

/// Letters, digits and `.` only: `"VO2 "` and `"VO2"` compare equal, `"VO2/kg"`
/// becomes `"VO2kg"`.
fn squish(cell: &str) -> String {
    cell.chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '.')
        .collect()
}

/// A row: its 1-based line and its trimmed cells, or the CSV layer's
/// message for a row it could not read.
type Row = (usize, Result<Vec<String>, String>);

fn rows(text: &str) -> Vec<Row> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(text.as_bytes());
    let mut out = Vec::new();
    let mut record = csv::StringRecord::new();
    loop {
        match reader.read_record(&mut record) {
            Ok(false) => break,
            Ok(true) => {
                let line = record.position().map(|p| p.line() as usize).unwrap_or(0);
                out.push((
                    line,
                    Ok(record.iter().map(|c| c.trim().to_owned()).collect()),
                ));
            }
            Err(e) => {
                let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
                let fatal = matches!(e.kind(), csv::ErrorKind::Io(_));
                out.push((line, Err(e.to_string())));
                if fatal {
                    break;
                }
            }
        }
    }
    out
}

/// The header row: its position among the rows and the columns of `TIME`,
/// `VO2`, `VCO2`.
pub(super) fn find_header(text: &str) -> Option<(usize, usize, usize, usize)> {
    header_in(&rows(text))
}

fn header_in(rows: &[Row]) -> Option<(usize, usize, usize, usize)> {
    for (k, (_, cells)) in rows.iter().enumerate().take(200) {
        let Ok(cells) = cells else { continue };
        let sq: Vec<String> = cells.iter().map(|c| squish(c)).collect();
        let pos = |name: &str| sq.iter().position(|c| c == name);
        if let (Some(t), Some(o), Some(c)) = (pos("TIME"), pos("VO2"), pos("VCO2")) {
            return Some((k, t, o, c));
        }
    }
    None
}

fn parse_minutes(cell: &str) -> Option<f64> {
    if cell.contains(':') {
        return parse_clock(cell);
    }
    cell.parse::<f64>().ok().map(|m| m * 60.0)
}

/// Read a Parvo TrueOne CSV export.
///
/// # Errors
/// [`BreathsError`] naming the file (and the column): no header row, no
/// breaths, too large. A data row that cannot be read is a
/// [`RejectedRow`], not an error.
pub fn read_parvo_csv(path: &Path) -> Result<BreathRecording, BreathsError> {
    let text = read_text(path, EXPECTED)?;
    parse_parvo_csv(&text, path)
}

/// Parse Parvo TrueOne CSV text; `path` is used in error messages.
///
/// # Errors
/// As [`read_parvo_csv`].
pub fn parse_parvo_csv(text: &str, path: &Path) -> Result<BreathRecording, BreathsError> {
    let rows = rows(text);
    let Some((hk, it, io2, ico2)) = header_in(&rows) else {
        return Err(BreathsError::MissingColumn {
            path: path.to_path_buf(),
            column: "TIME, VO2 and VCO2 (a header row)",
            found: "no row with all three".into(),
        });
    };
    let mut breaths = Vec::new();
    let mut rejected = Vec::new();
    let mut started = false;
    let mut end = rows.len();
    for (k, (line, cells)) in rows.iter().enumerate().skip(hk + 1) {
        if breaths.len() + rejected.len() >= MAX_ROWS {
            return Err(BreathsError::TooLarge {
                path: path.to_path_buf(),
                what: "the number of rows".into(),
                limit: MAX_ROWS as u64,
                unit: "rows",
            });
        }
        let cells = match cells {
            Ok(cells) => cells,
            Err(message) => {
                if started {
                    rejected.push(RejectedRow {
                        row: *line as u64,
                        text: String::new(),
                        reason: format!("unreadable CSV: {message}"),
                    });
                }
                continue;
            }
        };
        let cell = |i: usize| cells.get(i).map(String::as_str).unwrap_or("");
        let reject = |column: &str, value: &str, expected: &str| RejectedRow {
            row: *line as u64,
            text: cells.join(","),
            reason: format!("column {column}: `{value}` is not {expected}"),
        };
        let tcell = cell(it);
        if tcell.is_empty() {
            if started {
                end = k;
                break;
            }
            continue;
        }
        let Some(t) = parse_minutes(tcell).filter(|t| t.is_finite()) else {
            if started {
                rejected.push(reject("TIME", tcell, "a time in minutes"));
            }
            continue; // before the first breath: qualifier or unit rows
        };
        started = true;
        let num = |i: usize| cell(i).parse::<f64>().ok().filter(|v| v.is_finite());
        match (num(io2), num(ico2)) {
            (Some(vo2), Some(vco2)) => breaths.push(Breath::new(t, vo2, vco2)),
            (None, _) => rejected.push(reject("VO2", cell(io2), "a finite number")),
            (_, None) => rejected.push(reject("VCO2", cell(ico2), "a finite number")),
        }
    }
    if breaths.is_empty() {
        return Err(BreathsError::empty(path, &rejected));
    }
    // VO2 in L/min (STPD) unless the values are already in mL/min.
    let m = median(breaths.iter().map(|b| b.vo2_ml_min)).unwrap_or(0.0);
    if m < 100.0 {
        for b in &mut breaths {
            b.vo2_ml_min *= 1000.0;
            b.vco2_ml_min *= 1000.0;
        }
    }
    // Events after the table become markers.
    let mut events: Vec<(f64, String)> = Vec::new();
    let mut in_events = false;
    for (_, cells) in rows.iter().skip(end) {
        let Ok(cells) = cells else { continue };
        let first = cells.first().map(String::as_str).unwrap_or("");
        if squish(first).eq_ignore_ascii_case("events") {
            in_events = true;
            continue;
        }
        if in_events {
            if let (Some(t), Some(text)) = (parse_minutes(first), cells.get(1)) {
                if !text.is_empty() {
                    events.push((t, text.clone()));
                }
            }
        }
    }
    mark_events(&mut breaths, events);
    Ok(BreathRecording {
        format: BreathFormat::ParvoCsv,
        breaths,
        rejected,
    })
}

/// Each event marks the first breath (in time) at or after its time that
/// has no marker yet; events are taken in time order. One pass over the
/// breaths sorted by time, so a file with many events stays linear.
fn mark_events(breaths: &mut [Breath], mut events: Vec<(f64, String)>) {
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut order: Vec<usize> = (0..breaths.len()).collect();
    order.sort_by(|&a, &b| breaths[a].time_s.total_cmp(&breaths[b].time_s));
    let mut next = 0;
    for (t, text) in events {
        while next < order.len()
            && (breaths[order[next]].time_s < t - 1e-9 || breaths[order[next]].marker.is_some())
        {
            next += 1;
        }
        let Some(&i) = order.get(next) else { break };
        breaths[i].marker = Some(text);
        next += 1;
    }
}
