//! Reading recorded breaths from metabolic-cart exports.
//!
//! Four formats are read into [`Breath`]s (time in s, VO2 and VCO2 in
//! mL/min, an optional marker):
//!
//! - **breaths CSV** ([`read_csv`]): the line format of a live session
//!   ([`crate::source::line`]), read with the file policy of
//!   [`crate::source::file`], the same reader as `hilbo run --source file:`:
//!   an optional header row naming `time_s` (`t`, `time`), `vo2_ml_min`
//!   (`vo2`), `vco2_ml_min` (`vco2`) and optionally `marker` (any order,
//!   case insensitive; an unknown or repeated column is an error naming it),
//!   one breath per row (CSV or a JSON object);
//! - **COSMED Omnia xlsx** ([`read_cosmed_xlsx`]): the sheet `Data` of the
//!   Omnia export. Its breath table starts right of the subject columns: a
//!   header row (within the first 10 rows) with the cells `t`, `VO2`, `VCO2`
//!   and optionally `Marker`, a units row, then one breath per row; `t` is a
//!   time of day as a fraction of a day (the Excel time serial, also accepted
//!   as `h:mm:ss` text), VO2 and VCO2 in mL/min;
//! - **Parvo Medics TrueOne 2400 CSV** ([`read_parvo_csv`]): free-form
//!   metadata lines, then a header row with the cells `TIME`, `VO2` and
//!   `VCO2` (cells compared after dropping characters other than letters,
//!   digits and `.`), qualifier and unit rows (`STPD`, `min`, `L/min`, ...),
//!   then the data rows with `TIME` in decimal minutes (or `mm:ss`) and VO2,
//!   VCO2 in L/min (STPD), converted here to mL/min; the table ends at the
//!   first row without a time. An optional `Events` section after it
//!   (rows of time in minutes and text) becomes markers: an event marks the
//!   first breath at or after its time. (This is the layout of the TrueOne
//!   2400 export as read by public analysis code; files whose VO2 is already
//!   above 100 are taken as mL/min.)
//!
//! - **COSMED Omnia text** ([`read_cosmed_text`]): the same breath table as
//!   delimited text, as Omnia's real-time output writes it (see
//!   [`rows::OmniaRows`] for the layout assumed).
//!
//! The cart tables are decoded row by row by [`rows`], the same decoders
//! the live sources `parvo-live:` and `cosmed-live:` use as the cart
//! writes the file.
//!
//! [`read_breaths`] picks the reader from the file's content (a zip
//! signature is an xlsx workbook; a text file whose first line names
//! `time_s` is a breaths CSV; one with a `TIME` header row is a Parvo
//! export; one with a `t`, `VO2`, `VCO2` header row is Omnia text).
//!
//! # One rejection policy
//!
//! In every format a data row that cannot be read (a cell that is not a
//! number, a wrong number of columns, a stray carriage return, ...) is a
//! [`RejectedRow`]: counted, with its row number (1-based, as a spreadsheet
//! shows it) and its reason, and skipped; it never stops the reading. What
//! makes the whole file unusable is an error naming the file and the
//! column: a missing or wrong header, a sheet that is not there, values
//! that look like L/min where mL/min is expected (a median VO2 below 10,
//! rather than rejecting every breath), no breath at all.
//!
//! # Bounds
//!
//! A text file larger than [`MAX_FILE_BYTES`] is refused before it is read.
//! An xlsx sheet is read cell by cell, keeping only the cells of the breath
//! table, so its memory follows the cells present, not the sheet's extent
//! (one cell at `ZZ100000` does not make a 702 x 100,000 grid); a sheet
//! with more than [`MAX_XLSX_CELLS`] cells, or a breath table with more
//! than [`MAX_ROWS`] rows, is refused with an error naming the file and
//! the limit.
//!
//! [`split_conditions`] cuts a recording into conditions at every breath
//! with a marker.

mod cosmed;
mod cosmed_text;
mod csv_format;
pub mod estimate;
mod parvo;
pub mod rows;

use std::path::{Path, PathBuf};

use hilbo_core::estimate::Breath;

pub use cosmed::{MAX_XLSX_CELLS, read_cosmed_xlsx};
pub use cosmed_text::{parse_cosmed_text, read_cosmed_text};
pub use csv_format::{parse_csv, read_csv};
pub use parvo::{parse_parvo_csv, read_parvo_csv};

/// The largest text breath file read (bytes).
pub const MAX_FILE_BYTES: u64 = 256 * 1024 * 1024;

/// The most rows a breath table may have (rejected rows included).
pub const MAX_ROWS: usize = 2_000_000;

/// A data row that could not be read as a breath, skipped.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct RejectedRow {
    /// 1-based row (line) number, as a spreadsheet or editor shows it.
    pub row: u64,
    /// The row's text (cells joined by commas for a spreadsheet; an
    /// overlong line is cut and ends in `...`).
    pub text: String,
    /// Why it is not a breath, naming the column.
    pub reason: String,
}

/// The breaths of a file and the rows that were not breaths.
#[derive(Debug, Clone, PartialEq)]
pub struct BreathRecording {
    /// The format read.
    pub format: BreathFormat,
    /// The breaths, in file order.
    pub breaths: Vec<Breath>,
    /// The data rows that could not be read, in file order.
    pub rejected: Vec<RejectedRow>,
}

/// Why a breath file could not be read.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BreathsError {
    /// The file could not be opened or read.
    #[error("{path}: cannot read the file: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not of the format it was read as.
    #[error("{path}: not a {expected} file: {detail}")]
    NotThisFormat {
        /// The file.
        path: PathBuf,
        /// The expected format.
        expected: &'static str,
        /// What was found instead.
        detail: String,
    },
    /// A required column is missing.
    #[error("{path}: missing column `{column}` (found: {found})")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column expected.
        column: &'static str,
        /// The columns found, comma separated.
        found: String,
    },
    /// A required sheet is missing.
    #[error("{path}: no sheet named `{sheet}` (found: {found})")]
    MissingSheet {
        /// The file.
        path: PathBuf,
        /// The sheet expected.
        sheet: &'static str,
        /// The sheets found, comma separated.
        found: String,
    },
    /// A cell is not a number (or not a time).
    #[error("{path}, row {row}, column {column}: `{value}` is not {expected}")]
    BadValue {
        /// The file.
        path: PathBuf,
        /// 1-based row.
        row: usize,
        /// The column (name, or letter and name).
        column: String,
        /// The cell's text.
        value: String,
        /// What was expected (`a number`, `a time`).
        expected: &'static str,
    },
    /// Gas volumes that look like L/min where mL/min is expected.
    #[error(
        "{path}, row {row}, column {column}: {value} looks like L/min, but this format expects mL/min \
         (median {median:.3}; mL/min values are above 100): multiply by 1000"
    )]
    LikelyLitresPerMinute {
        /// The file.
        path: PathBuf,
        /// 1-based row of the first such value.
        row: usize,
        /// The column.
        column: String,
        /// The first such value.
        value: f64,
        /// The median of the column.
        median: f64,
    },
    /// The CSV layer failed (malformed quoting, inconsistent rows).
    #[error("{path}, row {row}: {message}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based row.
        row: usize,
        /// What is wrong.
        message: String,
    },
    /// The header line names an unknown, repeated or missing column.
    #[error("{path}, line {line}: {reason}")]
    Header {
        /// The file.
        path: PathBuf,
        /// 1-based line of the header.
        line: u64,
        /// What is wrong, naming the column.
        reason: crate::source::LineError,
    },
    /// The file is larger than a bound of the readers.
    #[error("{path}: {what} exceeds the limit of {limit} {unit}")]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// What is too large, with its size.
        what: String,
        /// The limit.
        limit: u64,
        /// The limit's unit.
        unit: &'static str,
    },
    /// The file holds no breaths.
    #[error("{path}: no breaths found{detail}")]
    Empty {
        /// The file.
        path: PathBuf,
        /// The rows that were rejected, if any (`; 3 rows rejected, the
        /// first: row 2: ...`), or empty.
        detail: String,
    },
}

/// The end of a whole-file table read: an error when the header never
/// came (`column` names what it must hold) or no row was a breath.
pub(crate) fn table_read(
    path: &Path,
    format: BreathFormat,
    has_header: bool,
    column: &'static str,
    breaths: Vec<Breath>,
    rejected: Vec<RejectedRow>,
) -> Result<BreathRecording, BreathsError> {
    if !has_header {
        return Err(BreathsError::MissingColumn {
            path: path.to_path_buf(),
            column,
            found: "no row with all three".into(),
        });
    }
    if breaths.is_empty() {
        return Err(BreathsError::empty(path, &rejected));
    }
    Ok(BreathRecording {
        format,
        breaths,
        rejected,
    })
}

impl BreathsError {
    /// [`BreathsError::Empty`] with the first rejected row, if any.
    pub(crate) fn empty(path: &Path, rejected: &[RejectedRow]) -> Self {
        let detail = match rejected.first() {
            None => String::new(),
            Some(r) => format!(
                "; {} row(s) rejected, the first: row {}: {}",
                rejected.len(),
                r.row,
                r.reason
            ),
        };
        BreathsError::Empty {
            path: path.to_path_buf(),
            detail,
        }
    }
}

/// The supported formats.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum BreathFormat {
    /// `time_s,vo2_ml_min,vco2_ml_min[,marker]`.
    Csv,
    /// COSMED Omnia xlsx export.
    CosmedXlsx,
    /// Parvo Medics TrueOne 2400 CSV export.
    ParvoCsv,
    /// COSMED Omnia breath table as delimited text (its real-time output).
    CosmedText,
}

impl BreathFormat {
    /// A human-readable name.
    pub fn name(self) -> &'static str {
        match self {
            BreathFormat::Csv => "breaths CSV (time_s,vo2_ml_min,vco2_ml_min[,marker])",
            BreathFormat::CosmedXlsx => "COSMED Omnia xlsx",
            BreathFormat::ParvoCsv => "Parvo TrueOne CSV",
            BreathFormat::CosmedText => "COSMED Omnia text",
        }
    }
}

fn io_err(path: &Path, source: std::io::Error) -> BreathsError {
    BreathsError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Read `path` whole, refusing a file larger than [`MAX_FILE_BYTES`].
fn read_bounded(path: &Path) -> Result<Vec<u8>, BreathsError> {
    use std::io::Read;
    let file = std::fs::File::open(path).map_err(|e| io_err(path, e))?;
    let mut bytes = Vec::new();
    // One byte more than the limit tells a file at the limit from a larger one.
    file.take(MAX_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| io_err(path, e))?;
    if bytes.len() as u64 > MAX_FILE_BYTES {
        return Err(BreathsError::TooLarge {
            path: path.to_path_buf(),
            what: "the file's size".into(),
            limit: MAX_FILE_BYTES,
            unit: "bytes",
        });
    }
    Ok(bytes)
}

/// Read `path` as text, rejecting binary content.
fn read_text(path: &Path, expected: &'static str) -> Result<String, BreathsError> {
    let bytes = read_bounded(path)?;
    text_from_bytes(path, bytes, expected)
}

fn text_from_bytes(
    path: &Path,
    bytes: Vec<u8>,
    expected: &'static str,
) -> Result<String, BreathsError> {
    if bytes.starts_with(b"PK\x03\x04") {
        return Err(BreathsError::NotThisFormat {
            path: path.to_path_buf(),
            expected,
            detail: "it is a zip archive (an xlsx workbook?)".into(),
        });
    }
    if bytes.contains(&0) {
        return Err(BreathsError::NotThisFormat {
            path: path.to_path_buf(),
            expected,
            detail: "it contains binary data".into(),
        });
    }
    let mut text = String::from_utf8(bytes).map_err(|e| BreathsError::NotThisFormat {
        path: path.to_path_buf(),
        expected,
        detail: format!("it is not UTF-8 text ({e})"),
    })?;
    if text.starts_with('\u{feff}') {
        text.remove(0);
    }
    Ok(text)
}

/// Detect the format of a file from its content.
///
/// # Errors
/// [`BreathsError::Io`], or [`BreathsError::NotThisFormat`] when no
/// supported layout is recognised.
pub fn detect_format(path: &Path) -> Result<BreathFormat, BreathsError> {
    let mut head = Vec::new();
    {
        use std::io::Read;
        let file = std::fs::File::open(path).map_err(|e| io_err(path, e))?;
        file.take(4)
            .read_to_end(&mut head)
            .map_err(|e| io_err(path, e))?;
    }
    if head.starts_with(b"PK\x03\x04") {
        return Ok(BreathFormat::CosmedXlsx);
    }
    let text = read_text(path, "breath")?;
    let first = text.lines().next().unwrap_or("").to_ascii_lowercase();
    if first
        .split(',')
        .any(|c| c.trim().trim_matches('"') == "time_s")
    {
        return Ok(BreathFormat::Csv);
    }
    if parvo::has_header(&text) {
        return Ok(BreathFormat::ParvoCsv);
    }
    if cosmed_text::has_header(&text) {
        return Ok(BreathFormat::CosmedText);
    }
    if csv_format::looks_like_lines(&text) {
        return Ok(BreathFormat::Csv);
    }
    Err(BreathsError::NotThisFormat {
        path: path.to_path_buf(),
        expected: "breath",
        detail: format!(
            "no supported layout recognised: expected a {}, a {}, a {} or a {}",
            BreathFormat::Csv.name(),
            BreathFormat::CosmedXlsx.name(),
            BreathFormat::ParvoCsv.name(),
            BreathFormat::CosmedText.name()
        ),
    })
}

/// Read breaths from `path` in the given format, or the detected one.
///
/// # Errors
/// Any [`BreathsError`], naming the file, row and column.
pub fn read_breaths(
    path: &Path,
    format: Option<BreathFormat>,
) -> Result<BreathRecording, BreathsError> {
    let format = match format {
        Some(f) => f,
        None => detect_format(path)?,
    };
    match format {
        BreathFormat::Csv => read_csv(path),
        BreathFormat::CosmedXlsx => read_cosmed_xlsx(path),
        BreathFormat::ParvoCsv => read_parvo_csv(path),
        BreathFormat::CosmedText => read_cosmed_text(path),
    }
}

/// One condition: the breaths from one marker to the next.
#[derive(Debug, Clone, PartialEq)]
pub struct Condition {
    /// 0-based position in the recording.
    pub index: usize,
    /// The marker that starts it (`None` for breaths before the first marker).
    pub marker: Option<String>,
    /// Its breaths, times as recorded.
    pub breaths: Vec<Breath>,
}

impl Condition {
    /// Time of its first breath (the origin of "time since the parameter
    /// change"), if it has breaths.
    pub fn start_s(&self) -> Option<f64> {
        self.breaths.first().map(|b| b.time_s)
    }
}

/// Split a recording into conditions: a new condition starts at every breath
/// whose marker is set and not blank. Breaths before the first marker form a
/// condition without a marker. An empty recording gives no conditions.
pub fn split_conditions(breaths: &[Breath]) -> Vec<Condition> {
    let mut out: Vec<Condition> = Vec::new();
    for b in breaths {
        let marker = b.marker.as_deref().map(str::trim).filter(|m| !m.is_empty());
        if marker.is_some() || out.is_empty() {
            out.push(Condition {
                index: out.len(),
                marker: marker.map(str::to_owned),
                breaths: Vec::new(),
            });
        }
        if let Some(last) = out.last_mut() {
            last.breaths.push(b.clone());
        }
    }
    out
}

/// Median of finite values (`None` when there are none).
pub(crate) fn median(values: impl Iterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// A column of `(row, value)` pairs that must be in mL/min.
pub(crate) fn check_ml_per_min(
    path: &Path,
    column: &str,
    values: &[(usize, f64)],
) -> Result<(), BreathsError> {
    if let Some(m) = median(values.iter().map(|v| v.1)) {
        if m < 10.0 {
            if let Some(&(row, value)) = values.iter().find(|v| v.1 < 10.0) {
                return Err(BreathsError::LikelyLitresPerMinute {
                    path: path.to_path_buf(),
                    row,
                    column: column.to_owned(),
                    value,
                    median: m,
                });
            }
        }
    }
    Ok(())
}

/// Parse a time written `h:mm:ss(.s)` or `mm:ss(.s)` into seconds.
pub(crate) fn parse_clock(s: &str) -> Option<f64> {
    let parts: Vec<&str> = s.trim().split(':').collect();
    if parts.len() < 2 || parts.len() > 3 {
        return None;
    }
    let mut total = 0.0;
    for p in &parts {
        let v: f64 = p.trim().parse().ok()?;
        if !v.is_finite() || v < 0.0 {
            return None;
        }
        total = total * 60.0 + v;
    }
    Some(total)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splits_at_markers() {
        let b = |t: f64, m: Option<&str>| Breath {
            time_s: t,
            vo2_ml_min: 1000.0,
            vco2_ml_min: 850.0,
            marker: m.map(String::from),
        };
        let rec = vec![
            b(0.0, None),
            b(2.0, Some("A")),
            b(4.0, Some("  ")),
            b(6.0, Some("B")),
            b(8.0, None),
        ];
        let c = split_conditions(&rec);
        assert_eq!(c.len(), 3);
        assert_eq!(c[0].marker, None);
        assert_eq!(c[1].marker.as_deref(), Some("A"));
        assert_eq!(c[1].breaths.len(), 2);
        assert_eq!(c[2].marker.as_deref(), Some("B"));
        assert_eq!(c[2].start_s(), Some(6.0));
        assert!(split_conditions(&[]).is_empty());
    }

    #[test]
    fn clock_times() {
        assert_eq!(parse_clock("1:02:03"), Some(3723.0));
        assert_eq!(parse_clock("02:30.5"), Some(150.5));
        assert_eq!(parse_clock("abc"), None);
        assert_eq!(parse_clock("12"), None);
    }
}
