//! Row decoders of the cart exports: one row in, a breath, a rejected row
//! or nothing out.
//!
//! A cart's text export is a table after a free-form preamble. The same
//! decoder reads it whole ([`super::read_parvo_csv`],
//! [`super::read_cosmed_text`], for `hilbo estimate`) and row by row as the
//! cart writes it (the live sources `parvo-live:` and `cosmed-live:`), so a
//! row gives the same breath, or is rejected for the same reason, in both.
//!
//! The decoders hold the state of a table: the header (which column is
//! which), the unit of the gas volumes (from a units row under the header,
//! or decided at the first breath when there is none) and whether the
//! table has started and ended. They never look ahead: a live file has no
//! rows after the one being read.
//!
//! # Units
//!
//! A units row under the header (before the first breath) whose VO2 cell
//! reads `L/min` makes every volume litres per minute (times 1000 here);
//! `mL/min` keeps them as they are. Without a units row the first breath
//! decides, once for the whole table: a VO2 below 100 is L/min (a person
//! walking uses 0.3-4 L/min, i.e. 300-4000 mL/min). A later value in the
//! other unit is not rescaled: the breath-quality filter rejects it as
//! implausible, and the journal keeps it with that reason.

use hilbo_core::estimate::Breath;

use super::parse_clock;
use crate::source::LineError;

/// What one row of a cart table is.
#[derive(Debug, Clone, PartialEq)]
pub enum RowOutcome {
    /// Not part of the breath table (preamble, the header, a units or
    /// qualifier row, a blank row before the first breath, anything after
    /// the table ended).
    Skip,
    /// The header row: the table's columns are now known.
    Header,
    /// A breath (VO2 and VCO2 in mL/min, time in s).
    Breath(Breath),
    /// A data row that is not a breath, and why (naming the column).
    Rejected(LineError),
    /// The row that ends the table (Parvo: the first row without a time
    /// after the breaths).
    End,
}

/// Letters, digits and `.` only: `"VO2 "` and `"VO2"` compare equal, `"VO2/kg"`
/// becomes `"VO2kg"`.
pub(super) fn squish(cell: &str) -> String {
    cell.chars()
        .filter(|c| c.is_ascii_alphanumeric() || *c == '.')
        .collect()
}

/// The unit factor a units cell names: `L/min` 1000, `mL/min` 1.
fn unit_factor(cell: &str) -> Option<f64> {
    match squish(cell).to_ascii_lowercase().as_str() {
        "lmin" => Some(1000.0),
        "mlmin" => Some(1.0),
        _ => None,
    }
}

/// The factor the first breath decides when no units row named one.
fn factor_from_first(vo2: f64) -> f64 {
    if vo2 < 100.0 { 1000.0 } else { 1.0 }
}

fn cell_error(column: &str, value: &str, expected: &'static str) -> LineError {
    LineError::Cell {
        column: column.to_owned(),
        value: value.to_owned(),
        expected,
    }
}

/// Split one line of CSV into trimmed cells (quotes as the `csv` crate
/// reads them).
///
/// # Errors
/// The CSV layer's message for a line it cannot read.
pub fn csv_cells(line: &str) -> Result<Vec<String>, LineError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .from_reader(line.as_bytes());
    let mut record = csv::StringRecord::new();
    match reader.read_record(&mut record) {
        Ok(true) => Ok(record.iter().map(|c| c.trim().to_owned()).collect()),
        Ok(false) => Ok(Vec::new()),
        Err(e) => Err(LineError::Csv {
            message: e.to_string(),
        }),
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct ParvoColumns {
    time: usize,
    vo2: usize,
    vco2: usize,
}

/// The Parvo Medics TrueOne 2400 CSV table, row by row: the header row
/// names `TIME`, `VO2` and `VCO2` (compared after [`squish`]); rows
/// without a time before the first breath are qualifier and unit rows;
/// `TIME` is in decimal minutes (or `mm:ss`); the table ends at the first
/// row without a time after a breath.
#[derive(Debug, Clone, Default)]
pub struct ParvoRows {
    columns: Option<ParvoColumns>,
    factor: Option<f64>,
    started: bool,
    ended: bool,
}

/// A Parvo `TIME` cell in seconds: decimal minutes or `mm:ss`.
pub(super) fn parvo_minutes(cell: &str) -> Option<f64> {
    if cell.contains(':') {
        return parse_clock(cell);
    }
    cell.parse::<f64>().ok().map(|m| m * 60.0)
}

impl ParvoRows {
    /// A decoder before the header.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether the header row has been read.
    pub fn has_header(&self) -> bool {
        self.columns.is_some()
    }

    /// Whether the breath table has ended.
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// Decode one row of cells.
    pub fn row(&mut self, cells: &[String]) -> RowOutcome {
        if self.ended {
            return RowOutcome::Skip;
        }
        let Some(cols) = self.columns else {
            let sq: Vec<String> = cells.iter().map(|c| squish(c)).collect();
            let pos = |name: &str| sq.iter().position(|c| c == name);
            if let (Some(time), Some(vo2), Some(vco2)) = (pos("TIME"), pos("VO2"), pos("VCO2")) {
                self.columns = Some(ParvoColumns { time, vo2, vco2 });
                return RowOutcome::Header;
            }
            return RowOutcome::Skip;
        };
        let cell = |i: usize| cells.get(i).map(String::as_str).unwrap_or("");
        let tcell = cell(cols.time);
        if tcell.is_empty() {
            if self.started {
                self.ended = true;
                return RowOutcome::End;
            }
            return RowOutcome::Skip;
        }
        let Some(t) = parvo_minutes(tcell).filter(|t| t.is_finite()) else {
            if self.started {
                return RowOutcome::Rejected(cell_error("TIME", tcell, "a time in minutes"));
            }
            // Before the first breath: a qualifier or units row.
            if self.factor.is_none() {
                self.factor = unit_factor(cell(cols.vo2));
            }
            return RowOutcome::Skip;
        };
        self.started = true;
        let num = |i: usize| cell(i).parse::<f64>().ok().filter(|v| v.is_finite());
        match (num(cols.vo2), num(cols.vco2)) {
            (Some(vo2), Some(vco2)) => {
                let f = *self.factor.get_or_insert_with(|| factor_from_first(vo2));
                RowOutcome::Breath(Breath::new(t, vo2 * f, vco2 * f))
            }
            (None, _) => RowOutcome::Rejected(cell_error("VO2", cell(cols.vo2), "a finite number")),
            (_, None) => {
                RowOutcome::Rejected(cell_error("VCO2", cell(cols.vco2), "a finite number"))
            }
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct OmniaColumns {
    delimiter: u8,
    t: usize,
    vo2: usize,
    vco2: usize,
    marker: Option<usize>,
}

/// The COSMED Omnia breath table as delimited text, row by row: the
/// header row names `t`, `VO2` and `VCO2` (and optionally `Marker`),
/// exactly as the Omnia xlsx export's `Data` sheet does, separated by tabs,
/// semicolons or commas (the first of these that gives all three names);
/// an optional units row follows; then one breath per row with `t` as
/// `h:mm:ss(.s)`, `mm:ss(.s)` or seconds, VO2 and VCO2 as numbers (a
/// decimal comma is accepted when the separator is not a comma). Columns
/// left of `t` (Omnia's subject columns) are ignored.
#[derive(Debug, Clone, Default)]
pub struct OmniaRows {
    columns: Option<OmniaColumns>,
    factor: Option<f64>,
    started: bool,
}

/// The delimiters an Omnia text table may use, in the order tried.
const OMNIA_DELIMITERS: [u8; 3] = [b'\t', b';', b','];

fn split(line: &str, delimiter: u8) -> Vec<String> {
    line.split(delimiter as char)
        .map(|c| c.trim().trim_matches('"').trim().to_owned())
        .collect()
}

/// An Omnia `t` cell in seconds.
fn omnia_seconds(cell: &str) -> Option<f64> {
    if cell.contains(':') {
        return parse_clock(cell);
    }
    cell.parse::<f64>().ok().filter(|t| *t >= 0.0)
}

impl OmniaRows {
    /// A decoder before the header.
    pub fn new() -> Self {
        Self::default()
    }

    /// Whether the header row has been read.
    pub fn has_header(&self) -> bool {
        self.columns.is_some()
    }

    /// Whether `line` is an Omnia header row (any of the delimiters).
    pub fn is_header(line: &str) -> bool {
        Self::header(line).is_some()
    }

    fn header(line: &str) -> Option<OmniaColumns> {
        OMNIA_DELIMITERS.iter().find_map(|&d| {
            let cells = split(line, d);
            let pos = |name: &str| cells.iter().position(|c| c == name);
            Some(OmniaColumns {
                delimiter: d,
                t: pos("t")?,
                vo2: pos("VO2")?,
                vco2: pos("VCO2")?,
                marker: pos("Marker"),
            })
        })
    }

    /// Decode one line of text.
    pub fn row(&mut self, line: &str) -> RowOutcome {
        let Some(cols) = self.columns else {
            if let Some(cols) = Self::header(line) {
                self.columns = Some(cols);
                return RowOutcome::Header;
            }
            return RowOutcome::Skip;
        };
        let cells = split(line, cols.delimiter);
        if cells.iter().all(String::is_empty) {
            return RowOutcome::Skip;
        }
        let cell = |i: usize| cells.get(i).map(String::as_str).unwrap_or("");
        let tcell = cell(cols.t);
        let Some(t) = omnia_seconds(tcell).filter(|t| t.is_finite()) else {
            if self.started {
                return RowOutcome::Rejected(cell_error("t", tcell, "a time (h:mm:ss or seconds)"));
            }
            if self.factor.is_none() {
                self.factor = unit_factor(cell(cols.vo2));
            }
            return RowOutcome::Skip;
        };
        self.started = true;
        let comma = cols.delimiter != b',';
        let num = |i: usize| {
            let c = cell(i);
            let c = if comma {
                std::borrow::Cow::Owned(c.replace(',', "."))
            } else {
                std::borrow::Cow::Borrowed(c)
            };
            c.parse::<f64>().ok().filter(|v| v.is_finite())
        };
        match (num(cols.vo2), num(cols.vco2)) {
            (Some(vo2), Some(vco2)) => {
                let f = *self.factor.get_or_insert_with(|| factor_from_first(vo2));
                let mut b = Breath::new(t, vo2 * f, vco2 * f);
                b.marker = cols
                    .marker
                    .map(cell)
                    .filter(|m| !m.is_empty())
                    .map(str::to_owned);
                RowOutcome::Breath(b)
            }
            (None, _) => RowOutcome::Rejected(cell_error("VO2", cell(cols.vo2), "a finite number")),
            (_, None) => {
                RowOutcome::Rejected(cell_error("VCO2", cell(cols.vco2), "a finite number"))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(line: &str) -> Vec<String> {
        csv_cells(line).unwrap()
    }

    #[test]
    fn parvo_rows_take_units_from_the_units_row() {
        let mut d = ParvoRows::new();
        assert_eq!(
            d.row(&cells("Parvo Medics TrueOne 2400,,")),
            RowOutcome::Skip
        );
        assert_eq!(d.row(&cells("TIME,VO2,VCO2")), RowOutcome::Header);
        assert_eq!(d.row(&cells("min,mL/min,mL/min")), RowOutcome::Skip);
        let RowOutcome::Breath(b) = d.row(&cells("0.5,50,40")) else {
            panic!()
        };
        // mL/min named by the units row: a small value is not rescaled.
        assert_eq!((b.time_s, b.vo2_ml_min, b.vco2_ml_min), (30.0, 50.0, 40.0));
        assert!(matches!(
            d.row(&cells("0.6,abc,40")),
            RowOutcome::Rejected(LineError::Cell { ref column, .. }) if column == "VO2"
        ));
        assert_eq!(d.row(&cells(",,")), RowOutcome::End);
        assert!(d.ended());
        assert_eq!(d.row(&cells("0.7,1.0,0.8")), RowOutcome::Skip);
    }

    #[test]
    fn parvo_rows_without_units_decide_at_the_first_breath() {
        let mut d = ParvoRows::new();
        d.row(&cells("TIME,VO2,VCO2"));
        let RowOutcome::Breath(b) = d.row(&cells("0:30,1.25,1.0")) else {
            panic!()
        };
        assert_eq!(
            (b.time_s, b.vo2_ml_min, b.vco2_ml_min),
            (30.0, 1250.0, 1000.0)
        );
        // The unit stays: a later mL/min value is not rescaled back.
        let RowOutcome::Breath(b) = d.row(&cells("0:33,1200,1000")) else {
            panic!()
        };
        assert_eq!(b.vo2_ml_min, 1_200_000.0);
    }

    #[test]
    fn omnia_rows_detect_the_separator_and_read_decimal_commas() {
        let mut d = OmniaRows::new();
        assert_eq!(d.row("ID\tSubject 1"), RowOutcome::Skip);
        assert!(!d.has_header());
        assert_eq!(d.row("Name\tt\tRf\tVO2\tVCO2\tMarker"), RowOutcome::Header);
        assert_eq!(
            d.row("\th:mm:ss\t1/min\tmL/min\tmL/min\t"),
            RowOutcome::Skip
        );
        let RowOutcome::Breath(b) = d.row("\t0:00:03\t14\t1012,5\t860\t") else {
            panic!()
        };
        assert_eq!(
            (b.time_s, b.vo2_ml_min, b.vco2_ml_min),
            (3.0, 1012.5, 860.0)
        );
        assert_eq!(b.marker, None);
        let RowOutcome::Breath(b) = d.row("\t0:00:05.5\t14\t1000\t850\tcondition 2") else {
            panic!()
        };
        assert_eq!(b.time_s, 5.5);
        assert_eq!(b.marker.as_deref(), Some("condition 2"));
        let RowOutcome::Rejected(e) = d.row("\tsoon\t14\t1000\t850\t") else {
            panic!()
        };
        assert!(e.to_string().contains("column t"), "{e}");
        assert_eq!(d.row("\t\t\t\t\t"), RowOutcome::Skip);

        let mut d = OmniaRows::new();
        assert_eq!(d.row("t;VO2;VCO2"), RowOutcome::Header);
        assert_eq!(d.row(";L/min;L/min"), RowOutcome::Skip);
        let RowOutcome::Breath(b) = d.row("12;1,1;0,9") else {
            panic!()
        };
        assert_eq!((b.time_s, b.vo2_ml_min), (12.0, 1100.0));

        let mut d = OmniaRows::new();
        assert_eq!(d.row("t,VO2,VCO2"), RowOutcome::Header);
        // With a comma separator a decimal comma splits the cell.
        assert!(matches!(d.row("1,1000,5,850"), RowOutcome::Breath(_)));
        assert!(OmniaRows::is_header("t,VO2,VCO2,Marker"));
        assert!(!OmniaRows::is_header("time,VO2,VCO2"));
    }
}
