//! The COSMED Omnia breath table as delimited text (layout in the module
//! docs of [`super`]), read whole with the row decoder [`OmniaRows`] that
//! the live source `cosmed-live:` reads row by row.

use std::path::Path;

use super::rows::{OmniaRows, RowOutcome};
use super::{
    BreathFormat, BreathRecording, BreathsError, MAX_ROWS, RejectedRow, read_text, table_read,
};

const EXPECTED: &str = "COSMED Omnia text";

/// Lines searched for the header row when detecting the format.
const HEADER_SEARCH_LINES: usize = 200;

/// Whether `text` has an Omnia header row (`t`, `VO2`, `VCO2`) in its first
/// lines.
pub(super) fn has_header(text: &str) -> bool {
    text.lines()
        .take(HEADER_SEARCH_LINES)
        .any(OmniaRows::is_header)
}

/// Read a COSMED Omnia breath table written as text (tab, semicolon or
/// comma separated), as Omnia's real-time output folder holds it.
///
/// # Errors
/// [`BreathsError`] naming the file: unreadable, binary or too large, no
/// header row, no breaths. A data row that cannot be read is a
/// [`RejectedRow`], not an error.
pub fn read_cosmed_text(path: &Path) -> Result<BreathRecording, BreathsError> {
    let text = read_text(path, EXPECTED)?;
    parse_cosmed_text(&text, path)
}

/// Parse Omnia breath-table text; `path` is used in error messages.
///
/// ```
/// use std::path::Path;
/// use hilbo_lab::breaths::parse_cosmed_text;
/// let text = "t\tVO2\tVCO2\n\tmL/min\tmL/min\n0:00:02\t1010\t860\n0:00:05\tx\t850\n";
/// let r = parse_cosmed_text(text, Path::new("omnia.txt"))?;
/// assert_eq!(r.breaths.len(), 1);
/// assert_eq!(r.breaths[0].time_s, 2.0);
/// assert_eq!(r.rejected[0].row, 4);
/// # Ok::<(), hilbo_lab::breaths::BreathsError>(())
/// ```
///
/// # Errors
/// As [`read_cosmed_text`].
pub fn parse_cosmed_text(text: &str, path: &Path) -> Result<BreathRecording, BreathsError> {
    let mut decoder = OmniaRows::new();
    let mut breaths = Vec::new();
    let mut rejected = Vec::new();
    for (k, line) in text.lines().enumerate() {
        if breaths.len() + rejected.len() >= MAX_ROWS {
            return Err(BreathsError::TooLarge {
                path: path.to_path_buf(),
                what: "the number of rows".into(),
                limit: MAX_ROWS as u64,
                unit: "rows",
            });
        }
        match decoder.row(line) {
            RowOutcome::Breath(b) => breaths.push(b),
            RowOutcome::Rejected(reason) => rejected.push(RejectedRow {
                row: k as u64 + 1,
                text: line.to_owned(),
                reason: reason.to_string(),
            }),
            RowOutcome::Skip | RowOutcome::Header | RowOutcome::End => {}
        }
    }
    table_read(
        path,
        BreathFormat::CosmedText,
        decoder.has_header(),
        "t, VO2 and VCO2 (a header row)",
        breaths,
        rejected,
    )
}
