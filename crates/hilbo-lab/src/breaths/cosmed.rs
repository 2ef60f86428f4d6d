//! The COSMED Omnia xlsx export (layout in the module docs of [`super`]).

use std::collections::BTreeMap;
use std::path::Path;

use calamine::{Data, Reader, Xlsx, open_workbook};
use hilbo_core::estimate::Breath;

use super::{
    BreathFormat, BreathRecording, BreathsError, MAX_ROWS, RejectedRow, check_ml_per_min,
    parse_clock,
};

const EXPECTED: &str = "COSMED Omnia xlsx";
const SHEET: &str = "Data";
const SECONDS_PER_DAY: f64 = 86_400.0;

fn column_letter(mut col: usize) -> String {
    let mut s = Vec::new();
    loop {
        s.push(b'A' + (col % 26) as u8);
        if col < 26 {
            break;
        }
        col = col / 26 - 1;
    }
    s.reverse();
    String::from_utf8(s).unwrap_or_default()
}

fn text(cell: &Data) -> String {
    match cell {
        Data::Empty => String::new(),
        other => other.to_string().trim().to_owned(),
    }
}

fn number(cell: &Data) -> Option<f64> {
    match cell {
        Data::Float(f) => Some(*f),
        Data::Int(i) => Some(*i as f64),
        Data::String(s) => s.trim().parse().ok(),
        _ => None,
    }
}

/// `t`: a fraction of a day (number or Excel time) or `h:mm:ss` text.
fn seconds(cell: &Data) -> Option<f64> {
    match cell {
        Data::Float(f) => Some(f * SECONDS_PER_DAY),
        Data::Int(i) => Some(*i as f64 * SECONDS_PER_DAY),
        Data::DateTime(d) => Some(d.as_f64() * SECONDS_PER_DAY),
        Data::String(s) => {
            parse_clock(s).or_else(|| s.trim().parse::<f64>().ok().map(|f| f * SECONDS_PER_DAY))
        }
        _ => None,
    }
}

/// The most cells of the `Data` sheet read (empty cells included).
pub const MAX_XLSX_CELLS: usize = 20_000_000;

/// Rows from the sheet's first row in which the header row is looked for.
const HEADER_ROWS: u32 = 10;

/// The columns of the breath table (0-based, absolute) and the header row.
#[derive(Debug, Clone, Copy)]
struct Header {
    row: u32,
    t: u32,
    vo2: u32,
    vco2: u32,
    marker: Option<u32>,
}

impl Header {
    fn slot(&self, col: u32) -> Option<usize> {
        if col == self.t {
            Some(0)
        } else if col == self.vo2 {
            Some(1)
        } else if col == self.vco2 {
            Some(2)
        } else if Some(col) == self.marker {
            Some(3)
        } else {
            None
        }
    }
}

/// The first row of `head` (cells of the first rows) with `t`, `VO2` and
/// `VCO2`.
fn find_header(head: &[(u32, u32, Data)]) -> Option<Header> {
    let mut rows: Vec<u32> = head.iter().map(|c| c.0).collect();
    rows.sort_unstable();
    rows.dedup();
    rows.into_iter().find_map(|row| {
        let pos = |name: &str| {
            head.iter()
                .filter(|c| c.0 == row && text(&c.2) == name)
                .map(|c| c.1)
                .min()
        };
        Some(Header {
            row,
            t: pos("t")?,
            vo2: pos("VO2")?,
            vco2: pos("VCO2")?,
            marker: pos("Marker"),
        })
    })
}

fn format_error(path: &Path, e: impl std::fmt::Display) -> BreathsError {
    BreathsError::NotThisFormat {
        path: path.to_path_buf(),
        expected: EXPECTED,
        detail: e.to_string(),
    }
}

/// Read the breath table of a COSMED Omnia xlsx export.
///
/// The sheet is read cell by cell ([`MAX_XLSX_CELLS`] at most), keeping the
/// cells of the first rows (to find the header) and then only those of the
/// `t`, `VO2`, `VCO2` and `Marker` columns: memory follows the breath
/// table, not the sheet's extent.
///
/// # Errors
/// [`BreathsError`]: not an xlsx workbook, no `Data` sheet, no header row
/// with `t`, `VO2` and `VCO2`, more cells or rows than the limits, L/min
/// values, no breaths. A row with a bad cell is a [`RejectedRow`] naming
/// the row and the column letter.
pub fn read_cosmed_xlsx(path: &Path) -> Result<BreathRecording, BreathsError> {
    let mut wb: Xlsx<_> = open_workbook(path).map_err(|e| match e {
        calamine::XlsxError::Io(source) => BreathsError::Io {
            path: path.to_path_buf(),
            source,
        },
        other => format_error(path, other),
    })?;
    let names = wb.sheet_names();
    if !names.iter().any(|n| n == SHEET) {
        return Err(BreathsError::MissingSheet {
            path: path.to_path_buf(),
            sheet: SHEET,
            found: names.join(", "),
        });
    }
    let mut reader = wb
        .worksheet_cells_reader(SHEET)
        .map_err(|e| format_error(path, e))?;

    let mut head: Vec<(u32, u32, Data)> = Vec::new();
    let mut first_row: Option<u32> = None;
    let mut header: Option<Header> = None;
    let mut table: BTreeMap<u32, [Data; 4]> = BTreeMap::new();
    let put = |table: &mut BTreeMap<u32, [Data; 4]>, h: &Header, row: u32, col: u32, v: Data| {
        if row <= h.row {
            return Ok(());
        }
        if let Some(slot) = h.slot(col) {
            if !table.contains_key(&row) && table.len() >= MAX_ROWS {
                return Err(BreathsError::TooLarge {
                    path: path.to_path_buf(),
                    what: "the breath table's number of rows".into(),
                    limit: MAX_ROWS as u64,
                    unit: "rows",
                });
            }
            table.entry(row).or_default()[slot] = v;
        }
        Ok(())
    };
    let mut cells = 0_usize;
    while let Some(cell) = reader.next_cell().map_err(|e| format_error(path, e))? {
        cells += 1;
        if cells > MAX_XLSX_CELLS {
            return Err(BreathsError::TooLarge {
                path: path.to_path_buf(),
                what: format!("sheet `{SHEET}`'s number of cells"),
                limit: MAX_XLSX_CELLS as u64,
                unit: "cells",
            });
        }
        let (row, col) = cell.get_position();
        let value = Data::from(cell.get_value().clone());
        if matches!(value, Data::Empty) {
            continue;
        }
        let r0 = *first_row.get_or_insert(row);
        match &header {
            Some(h) => put(&mut table, h, row, col, value)?,
            None if row < r0.saturating_add(HEADER_ROWS) => head.push((row, col, value)),
            None => {
                let Some(h) = find_header(&head) else { break };
                for (r, c, v) in head.drain(..) {
                    put(&mut table, &h, r, c, v)?;
                }
                put(&mut table, &h, row, col, value)?;
                header = Some(h);
            }
        }
    }
    if header.is_none() {
        if let Some(h) = find_header(&head) {
            for (r, c, v) in head.drain(..) {
                put(&mut table, &h, r, c, v)?;
            }
            header = Some(h);
        }
    }
    let Some(h) = header else {
        let mut first: Vec<&(u32, u32, Data)> =
            head.iter().filter(|c| Some(c.0) == first_row).collect();
        first.sort_by_key(|c| c.1);
        let found = first
            .iter()
            .map(|c| text(&c.2))
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join(", ");
        return Err(BreathsError::MissingColumn {
            path: path.to_path_buf(),
            column: "t, VO2 and VCO2 (a header row in sheet Data)",
            found,
        });
    };
    let col_name = |col: u32, name: &str| format!("{} ({name})", column_letter(col as usize));

    let mut out = Vec::new();
    let mut rejected = Vec::new();
    let mut vo2s = Vec::new();
    let mut vco2s = Vec::new();
    let mut started = false;
    let mut expected_row = h.row + 1;
    for (&r, cells) in &table {
        let row = r as usize + 1;
        let [tcell, vo2cell, vco2cell, markcell] = cells;
        // A row without a time, or a missing (empty) row, ends the table.
        let gap = r != expected_row;
        expected_row = r.saturating_add(1);
        if matches!(tcell, Data::Empty) || gap {
            if started {
                break;
            }
            if matches!(tcell, Data::Empty) {
                continue;
            }
        }
        let joined = || cells.iter().map(text).collect::<Vec<_>>().join(",");
        let Some(t) = seconds(tcell).filter(|t| t.is_finite()) else {
            if started {
                rejected.push(RejectedRow {
                    row: row as u64,
                    text: joined(),
                    reason: format!(
                        "column {}: `{}` is not a time (fraction of a day or h:mm:ss)",
                        col_name(h.t, "t"),
                        text(tcell)
                    ),
                });
            }
            continue; // the units row
        };
        started = true;
        let num = |cell: &Data, col: u32, name: &str| {
            number(cell).filter(|v| v.is_finite()).ok_or_else(|| {
                format!(
                    "column {}: `{}` is not a number",
                    col_name(col, name),
                    text(cell)
                )
            })
        };
        match (num(vo2cell, h.vo2, "VO2"), num(vco2cell, h.vco2, "VCO2")) {
            (Ok(vo2), Ok(vco2)) => {
                vo2s.push((row, vo2));
                vco2s.push((row, vco2));
                out.push(Breath {
                    time_s: t,
                    vo2_ml_min: vo2,
                    vco2_ml_min: vco2,
                    marker: Some(text(markcell)).filter(|m| !m.is_empty()),
                });
            }
            (Err(reason), _) | (_, Err(reason)) => rejected.push(RejectedRow {
                row: row as u64,
                text: joined(),
                reason,
            }),
        }
    }
    if out.is_empty() {
        return Err(BreathsError::empty(path, &rejected));
    }
    check_ml_per_min(path, &col_name(h.vo2, "VO2"), &vo2s)?;
    check_ml_per_min(path, &col_name(h.vco2, "VCO2"), &vco2s)?;
    Ok(BreathRecording {
        format: BreathFormat::CosmedXlsx,
        breaths: out,
        rejected,
    })
}

#[cfg(test)]
mod tests {
    use super::column_letter;

    #[test]
    fn column_letters() {
        assert_eq!(column_letter(0), "A");
        assert_eq!(column_letter(9), "J");
        assert_eq!(column_letter(25), "Z");
        assert_eq!(column_letter(26), "AA");
        assert_eq!(column_letter(27), "AB");
    }
}
