//! The Parvo Medics TrueOne 2400 CSV export (layout in the module docs of
//! [`super`]), read whole with the row decoder [`ParvoRows`] that the live
//! source `parvo-live:` reads row by row.

use std::path::Path;

use hilbo_core::estimate::Breath;

use super::rows::{ParvoRows, RowOutcome, parvo_minutes, squish};
use super::{
    BreathFormat, BreathRecording, BreathsError, MAX_ROWS, RejectedRow, read_text, table_read,
};

const EXPECTED: &str = "Parvo TrueOne CSV";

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

/// Rows searched for the header row when detecting the format.
const HEADER_SEARCH_ROWS: usize = 200;

/// Whether `text` has a Parvo header row (`TIME`, `VO2`, `VCO2`) in its
/// first rows.
pub(super) fn has_header(text: &str) -> bool {
    let mut decoder = ParvoRows::new();
    rows(text)
        .iter()
        .take(HEADER_SEARCH_ROWS)
        .filter_map(|(_, cells)| cells.as_ref().ok())
        .any(|cells| decoder.row(cells) == RowOutcome::Header)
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
    let mut decoder = ParvoRows::new();
    let mut breaths = Vec::new();
    let mut rejected = Vec::new();
    let mut end = rows.len();
    for (k, (line, cells)) in rows.iter().enumerate() {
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
                if !breaths.is_empty() || !rejected.is_empty() {
                    rejected.push(RejectedRow {
                        row: *line as u64,
                        text: String::new(),
                        reason: format!("unreadable CSV: {message}"),
                    });
                }
                continue;
            }
        };
        match decoder.row(cells) {
            RowOutcome::Breath(b) => breaths.push(b),
            RowOutcome::Rejected(reason) => rejected.push(RejectedRow {
                row: *line as u64,
                text: cells.join(","),
                reason: reason.to_string(),
            }),
            RowOutcome::End => {
                end = k;
                break;
            }
            RowOutcome::Skip | RowOutcome::Header => {}
        }
    }
    let mut recording = table_read(
        path,
        BreathFormat::ParvoCsv,
        decoder.has_header(),
        "TIME, VO2 and VCO2 (a header row)",
        breaths,
        rejected,
    )?;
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
            if let (Some(t), Some(text)) = (parvo_minutes(first), cells.get(1)) {
                if !text.is_empty() {
                    events.push((t, text.clone()));
                }
            }
        }
    }
    mark_events(&mut recording.breaths, events);
    Ok(recording)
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
