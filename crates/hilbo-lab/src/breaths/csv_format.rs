//! The breaths CSV: `time_s,vo2_ml_min,vco2_ml_min[,marker]`, read by the
//! reader of a live session's file replay.
//!
//! There is one parser for breath lines, [`crate::source::line`], and one
//! policy for a file of them, [`crate::source::file`] (its header rule is
//! [`check_header`]); `hilbo run --source file:` and `hilbo estimate` both
//! read with them, so a file gives the same breaths and the same rejected
//! rows in both. This module only turns the items into [`Breath`]s and
//! [`RejectedRow`]s and adds the checks of a whole recording (L/min values,
//! no breath at all).

use std::path::Path;

use hilbo_core::estimate::Breath;

use super::{
    BreathFormat, BreathRecording, BreathsError, RejectedRow, check_ml_per_min, read_text,
};
use crate::source::{
    DEFAULT_MAX_LINE_BYTES, LineError, LineItems, LineParser, SourceItem, check_header,
};

const EXPECTED: &str = "breaths CSV (time_s,vo2_ml_min,vco2_ml_min[,marker])";

/// Read a breaths CSV file.
///
/// # Errors
/// [`BreathsError`] naming the file: unreadable, too large or binary file,
/// a wrong header (naming the line and the column), L/min values, no
/// breaths. A row that is not a breath is a [`RejectedRow`], not an error.
pub fn read_csv(path: &Path) -> Result<BreathRecording, BreathsError> {
    let text = read_text(path, EXPECTED)?;
    parse_csv(&text, path)
}

/// Parse breaths CSV text; `path` is used in error messages.
///
/// ```
/// use std::path::Path;
/// use hilbo_lab::breaths::parse_csv;
/// let text = "time_s,vo2_ml_min,vco2_ml_min\n0,1000,850\n12,abc,800\n2.5,1010,860\n";
/// let r = parse_csv(text, Path::new("b.csv"))?;
/// assert_eq!(r.breaths.len(), 2);
/// assert_eq!(r.rejected.len(), 1);
/// assert_eq!(r.rejected[0].row, 3);
/// assert!(r.rejected[0].reason.contains("vo2_ml_min"));
/// # Ok::<(), hilbo_lab::breaths::BreathsError>(())
/// ```
///
/// # Errors
/// As [`read_csv`].
pub fn parse_csv(text: &str, path: &Path) -> Result<BreathRecording, BreathsError> {
    let io = |source| BreathsError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some((line, reason)) =
        check_header(text.as_bytes(), DEFAULT_MAX_LINE_BYTES).map_err(io)?
    {
        return Err(BreathsError::Header {
            path: path.to_path_buf(),
            line,
            reason,
        });
    }
    let mut breaths = Vec::new();
    let mut rejected = Vec::new();
    let mut vo2s = Vec::new();
    let mut vco2s = Vec::new();
    for item in LineItems::new(text.as_bytes(), DEFAULT_MAX_LINE_BYTES) {
        match item.map_err(io)? {
            SourceItem::Breath {
                line_number,
                time_s,
                vo2_ml_min,
                vco2_ml_min,
                marker,
            } => {
                if breaths.len() + rejected.len() >= super::MAX_ROWS {
                    return Err(too_many_rows(path));
                }
                let row = line_number as usize;
                vo2s.push((row, vo2_ml_min));
                vco2s.push((row, vco2_ml_min));
                breaths.push(Breath {
                    time_s,
                    vo2_ml_min,
                    vco2_ml_min,
                    marker,
                });
            }
            SourceItem::Malformed {
                line_number,
                line,
                reason,
            } => {
                if breaths.len() + rejected.len() >= super::MAX_ROWS {
                    return Err(too_many_rows(path));
                }
                rejected.push(RejectedRow {
                    row: line_number,
                    text: line,
                    reason: reason.to_string(),
                });
            }
            _ => {}
        }
    }
    if breaths.is_empty() {
        return Err(BreathsError::empty(path, &rejected));
    }
    check_ml_per_min(path, "vo2_ml_min", &vo2s)?;
    check_ml_per_min(path, "vco2_ml_min", &vco2s)?;
    Ok(BreathRecording {
        format: BreathFormat::Csv,
        breaths,
        rejected,
    })
}

fn too_many_rows(path: &Path) -> BreathsError {
    BreathsError::TooLarge {
        path: path.to_path_buf(),
        what: "the number of rows".into(),
        limit: super::MAX_ROWS as u64,
        unit: "rows",
    }
}

/// Whether the first line that carries data is a breath line or a header
/// of the line format (for [`super::detect_format`]).
pub(super) fn looks_like_lines(text: &str) -> bool {
    let mut parser = LineParser::new();
    for line in text.lines().take(1000) {
        let t = line.trim();
        if t.is_empty() || t.starts_with('#') {
            parser.parse_line(line);
            continue;
        }
        return match parser.parse_line(line) {
            None | Some(SourceItem::Breath { .. }) => true,
            // A header of known names that misses or repeats one; a line of
            // unknown names is prose, not a breath file.
            Some(SourceItem::Malformed { reason, .. }) => matches!(
                reason,
                LineError::IncompleteHeader { .. } | LineError::RepeatedHeaderColumn { .. }
            ),
            Some(_) => false,
        };
    }
    false
}
