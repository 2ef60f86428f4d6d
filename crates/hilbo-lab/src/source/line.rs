//! Transport-level parsing of breath lines: bytes to lines, lines to
//! [`SourceItem`]s.
//!
//! Two layers, both without IO so that the TCP server, the file replay and
//! the tests share them:
//!
//! - [`LineSplitter`] cuts a byte stream at `\n` (a trailing `\r` is
//!   removed), whatever the chunking, and caps the line length: a line longer
//!   than the limit is reported as [`RawLine::TooLong`] with its first bytes,
//!   the rest is discarded up to the next newline, and memory stays bounded
//!   however long the line;
//! - [`LineParser`] turns one line into a breath or a
//!   [`SourceItem::Malformed`] with a precise [`LineError`]. It keeps the
//!   line count and the column order of the last header line.
//!
//! # Accepted lines
//!
//! - CSV: `time_s,vo2_ml_min,vco2_ml_min[,marker]` (parsed by the `csv`
//!   crate, so a marker may be quoted and contain commas; fields are
//!   trimmed). A line whose fields are all non-numeric is a header: it is
//!   skipped and sets the column order for the lines after it. Header names
//!   (case-insensitive): `time_s`/`t`/`time`, `vo2_ml_min`/`vo2`,
//!   `vco2_ml_min`/`vco2`, `marker`. Without a header the order is the
//!   default one and a line has 3 or 4 columns; after a header, as many as
//!   the header (one fewer if the header's last column is `marker`).
//! - JSON: one object per line, `{"time_s": 12.5, "vo2_ml_min": 1010,
//!   "vco2_ml_min": 850, "marker": "walk"}`; the short keys `t`, `vo2`,
//!   `vco2` are accepted; other keys are ignored; numbers must be JSON
//!   numbers; `marker` may be a string, a number or `null`.
//! - Blank lines and lines starting with `#` carry no data and are skipped
//!   (they are counted in the line numbers).
//! - A line ends at `\n`; one `\r` right before it (a `\r\n` line end) is
//!   removed. Any other `\r` makes the line malformed
//!   ([`LineError::StrayCarriageReturn`]): the CSV reader would take it for a
//!   line end, so `30,1000,850\rgarbage` would otherwise become a breath and
//!   lose the rest of the line without a report.
//!
//! Every other line becomes [`SourceItem::Malformed`]; nothing is dropped
//! without a report and a bad line never ends the stream. Values are checked
//! only for being finite numbers: physiological plausibility, duplicates and
//! time order are the breath-quality filter's concern.
//!
//! # References
//!
//! - Y. Shafranovich (2005), *Common Format and MIME Type for Comma-Separated
//!   Values (CSV) Files*, RFC 4180 (quoting rules, as implemented by the
//!   `csv` crate).
//! - JSON Lines, <https://jsonlines.org> (one JSON value per line).

use std::fmt;

use super::SourceItem;

/// Default maximum line length in bytes.
pub const DEFAULT_MAX_LINE_BYTES: usize = 4096;

/// Bytes of an overlong line kept for the report.
const KEPT_PREFIX_BYTES: usize = 160;

/// The three numeric fields of a breath.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum Field {
    /// Time stamp (s).
    Time,
    /// Oxygen uptake (mL/min).
    Vo2,
    /// Carbon dioxide output (mL/min).
    Vco2,
    /// Free text marker.
    Marker,
}

impl Field {
    /// The canonical column name.
    pub fn name(self) -> &'static str {
        match self {
            Field::Time => "time_s",
            Field::Vo2 => "vo2_ml_min",
            Field::Vco2 => "vco2_ml_min",
            Field::Marker => "marker",
        }
    }

    fn from_header(name: &str) -> Option<Self> {
        match name.to_ascii_lowercase().as_str() {
            "time_s" | "t" | "time" => Some(Field::Time),
            "vo2_ml_min" | "vo2" => Some(Field::Vo2),
            "vco2_ml_min" | "vco2" => Some(Field::Vco2),
            "marker" => Some(Field::Marker),
            _ => None,
        }
    }

    fn json_keys(self) -> &'static [&'static str] {
        match self {
            Field::Time => &["time_s", "t"],
            Field::Vo2 => &["vo2_ml_min", "vo2"],
            Field::Vco2 => &["vco2_ml_min", "vco2"],
            Field::Marker => &["marker"],
        }
    }
}

impl fmt::Display for Field {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a line is not a breath.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum LineError {
    /// A CSV line with the wrong number of columns.
    #[error("expected {expected} comma-separated columns ({layout}), found {found}")]
    WrongColumnCount {
        /// Columns found.
        found: usize,
        /// Columns allowed, e.g. `"3 or 4"`.
        expected: String,
        /// The column layout in force.
        layout: String,
    },
    /// A required CSV field is empty.
    #[error("column {column} ({field}) is empty")]
    EmptyField {
        /// 1-based column.
        column: usize,
        /// The field.
        field: Field,
    },
    /// A CSV field is not a number.
    #[error("column {column} ({field}) = `{value}` is not a number")]
    NotANumber {
        /// 1-based column.
        column: usize,
        /// The field.
        field: Field,
        /// The text.
        value: String,
    },
    /// A CSV field is NaN or infinite.
    #[error("column {column} ({field}) = `{value}` is not a finite number")]
    NonFinite {
        /// 1-based column.
        column: usize,
        /// The field.
        field: Field,
        /// The text.
        value: String,
    },
    /// A cell of a cart export's table that is not what its column holds.
    #[error("column {column} = `{value}` is not {expected}")]
    Cell {
        /// The column, as the cart's header names it (`VO2`, `TIME`, `t`).
        column: String,
        /// The cell's text.
        value: String,
        /// What was expected (`a finite number`, `a time in minutes`).
        expected: &'static str,
    },
    /// The `csv` crate could not read the line.
    #[error("unreadable CSV: {message}")]
    Csv {
        /// The parser's message.
        message: String,
    },
    /// A header column with an unknown name.
    #[error(
        "header column {column} `{name}` is not one of time_s (t, time), vo2_ml_min (vo2), vco2_ml_min (vco2), marker"
    )]
    UnknownHeaderColumn {
        /// 1-based column.
        column: usize,
        /// The name.
        name: String,
    },
    /// A header that names a field twice.
    #[error("header names {field} twice (columns {first} and {second})")]
    RepeatedHeaderColumn {
        /// The field.
        field: Field,
        /// 1-based first column.
        first: usize,
        /// 1-based second column.
        second: usize,
    },
    /// A header without a required field.
    #[error("header has no {field} column")]
    IncompleteHeader {
        /// The missing field.
        field: Field,
    },
    /// A line starting with `{` or `[` that is not valid JSON.
    #[error("invalid JSON: {message}")]
    InvalidJson {
        /// The parser's message.
        message: String,
    },
    /// Valid JSON, but not an object.
    #[error("a JSON line must be an object {{...}}, found {found}")]
    JsonNotObject {
        /// What was found (`"an array"`, ...).
        found: &'static str,
    },
    /// A required JSON key is missing.
    #[error("JSON key `{key}` (or `{alias}`) is missing", key = field.json_keys()[0], alias = field.json_keys()[1])]
    MissingKey {
        /// The field.
        field: Field,
    },
    /// A field given under two keys.
    #[error("JSON keys `{first}` and `{second}` both give {field}")]
    DuplicateKey {
        /// The field.
        field: Field,
        /// One key.
        first: &'static str,
        /// The other key.
        second: &'static str,
    },
    /// A JSON value that is not a number.
    #[error("JSON key `{key}` = {value} is not a number")]
    JsonNotANumber {
        /// The key.
        key: &'static str,
        /// The JSON text of the value.
        value: String,
    },
    /// A JSON number outside the range of `f64`.
    #[error("JSON key `{key}` = {value} is not a finite number")]
    JsonNonFinite {
        /// The key.
        key: &'static str,
        /// The JSON text of the value.
        value: String,
    },
    /// A marker that is neither text, a number nor null.
    #[error("JSON key `marker` = {value} must be a string, a number or null")]
    BadMarker {
        /// The JSON text of the value.
        value: String,
    },
    /// A line longer than the limit.
    #[error("line of {len} bytes exceeds the limit of {max} bytes")]
    TooLong {
        /// The line's length.
        len: usize,
        /// The limit.
        max: usize,
    },
    /// Bytes that are not UTF-8.
    #[error("not UTF-8 text (invalid byte at offset {offset})")]
    InvalidUtf8 {
        /// Offset of the first bad byte.
        offset: usize,
    },
    /// The connection closed before the line's newline arrived.
    #[error("the connection closed before this line ended (no newline): it may be cut short")]
    Unterminated,
    /// A carriage return inside the line (not the `\r` of a `\r\n` line end).
    #[error(
        "a carriage return (\\r) at byte {offset} inside the line: a line ends only at \\n (or \\r\\n)"
    )]
    StrayCarriageReturn {
        /// Byte offset of the first `\r`.
        offset: usize,
    },
}

impl LineError {
    /// Whether the line was read as a header (a line of names) and the
    /// header is wrong: an unknown, repeated or missing column.
    pub fn is_header_error(&self) -> bool {
        matches!(
            self,
            LineError::UnknownHeaderColumn { .. }
                | LineError::RepeatedHeaderColumn { .. }
                | LineError::IncompleteHeader { .. }
        )
    }
}

/// A line cut from a byte stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RawLine {
    /// A complete line, without its terminator.
    Complete(Vec<u8>),
    /// A line longer than the limit: its first bytes and its full length.
    TooLong {
        /// The first bytes.
        prefix: Vec<u8>,
        /// The full length in bytes.
        len: usize,
    },
    /// The bytes after the last newline when the stream ended.
    Unterminated(Vec<u8>),
}

/// Cuts a byte stream into lines (see the module documentation).
#[derive(Debug, Clone)]
pub struct LineSplitter {
    buf: Vec<u8>,
    max_len: usize,
    /// `Some(total length)` while discarding the rest of an overlong line.
    discarding: Option<usize>,
}

impl LineSplitter {
    /// A splitter with a line limit of `max_len` bytes (at least 1).
    pub fn new(max_len: usize) -> Self {
        Self {
            buf: Vec::new(),
            max_len: max_len.max(1),
            discarding: None,
        }
    }

    /// The line limit.
    pub fn max_len(&self) -> usize {
        self.max_len
    }

    /// Bytes held for the line in progress (at most the limit + 1, or the
    /// kept prefix of an overlong line).
    pub fn buffered(&self) -> usize {
        self.buf.len()
    }

    /// Feed bytes; complete lines are appended to `out`.
    pub fn push(&mut self, mut bytes: &[u8], out: &mut Vec<RawLine>) {
        while !bytes.is_empty() {
            let newline = bytes.iter().position(|&b| b == b'\n');
            let (chunk, rest, ends) = match newline {
                Some(i) => (&bytes[..i], &bytes[i + 1..], true),
                None => (bytes, &bytes[bytes.len()..], false),
            };
            bytes = rest;
            if let Some(total) = self.discarding.as_mut() {
                *total += chunk.len();
            } else if self.buf.len() + chunk.len() > self.max_len + 1 {
                // `+ 1` leaves room for a `\r` before the newline.
                let total = self.buf.len() + chunk.len();
                self.buf.truncate(KEPT_PREFIX_BYTES);
                let keep = KEPT_PREFIX_BYTES
                    .saturating_sub(self.buf.len())
                    .min(chunk.len());
                self.buf.extend_from_slice(&chunk[..keep]);
                self.discarding = Some(total);
            } else {
                self.buf.extend_from_slice(chunk);
            }
            if ends {
                out.push(self.take_line());
            }
        }
    }

    fn take_line(&mut self) -> RawLine {
        let mut line = std::mem::take(&mut self.buf);
        match self.discarding.take() {
            Some(total) => RawLine::TooLong {
                prefix: line,
                len: total,
            },
            None => {
                if line.last() == Some(&b'\r') {
                    line.pop();
                }
                if line.len() > self.max_len {
                    let len = line.len();
                    line.truncate(KEPT_PREFIX_BYTES);
                    RawLine::TooLong { prefix: line, len }
                } else {
                    RawLine::Complete(line)
                }
            }
        }
    }

    /// End of stream: the bytes after the last newline, if any.
    pub fn finish(&mut self) -> Option<RawLine> {
        if self.buf.is_empty() && self.discarding.is_none() {
            return None;
        }
        Some(match self.take_line() {
            RawLine::Complete(bytes) => RawLine::Unterminated(bytes),
            other => other,
        })
    }
}

impl Default for LineSplitter {
    fn default() -> Self {
        Self::new(DEFAULT_MAX_LINE_BYTES)
    }
}

/// Column positions for CSV lines.
#[derive(Debug, Clone, PartialEq, Eq)]
struct Layout {
    /// Field of each column, in order.
    columns: Vec<Field>,
    /// Whether the layout came from a header line.
    from_header: bool,
}

impl Layout {
    fn default_layout() -> Self {
        Self {
            columns: vec![Field::Time, Field::Vo2, Field::Vco2, Field::Marker],
            from_header: false,
        }
    }

    fn describe(&self) -> String {
        let names: Vec<&str> = self.columns.iter().map(|f| f.name()).collect();
        if !self.from_header && self.columns.last() == Some(&Field::Marker) {
            format!("{}[,marker]", names[..names.len() - 1].join(","))
        } else {
            names.join(",")
        }
    }

    fn allowed(&self, n: usize) -> bool {
        let full = self.columns.len();
        n == full || (n + 1 == full && self.columns.last() == Some(&Field::Marker))
    }

    fn expected(&self) -> String {
        let full = self.columns.len();
        if self.columns.last() == Some(&Field::Marker) {
            format!("{} or {}", full - 1, full)
        } else {
            full.to_string()
        }
    }
}

/// What one line is.
enum Parsed {
    Skip,
    Breath {
        time_s: f64,
        vo2_ml_min: f64,
        vco2_ml_min: f64,
        marker: Option<String>,
    },
}

/// Turns lines into [`SourceItem`]s (see the module documentation).
///
/// ```
/// use hilbo_lab::source::{LineParser, SourceItem};
/// let mut parser = LineParser::new();
/// assert!(parser.parse_line("time_s,vo2_ml_min,vco2_ml_min").is_none());
/// match parser.parse_line("12.5,1010,850") {
///     Some(SourceItem::Breath { time_s, line_number, .. }) => {
///         assert_eq!(line_number, 2);
///         assert!((time_s - 12.5).abs() < 1e-12);
///     }
///     other => panic!("{other:?}"),
/// }
/// assert!(matches!(parser.parse_line("13.0,NaN,850"), Some(SourceItem::Malformed { .. })));
/// ```
#[derive(Debug, Clone)]
pub struct LineParser {
    layout: Layout,
    line_number: u64,
    max_len: usize,
}

impl Default for LineParser {
    fn default() -> Self {
        Self::new()
    }
}

impl LineParser {
    /// A parser with the default column order and no lines seen.
    pub fn new() -> Self {
        Self {
            layout: Layout::default_layout(),
            line_number: 0,
            max_len: DEFAULT_MAX_LINE_BYTES,
        }
    }

    /// Report [`LineError::TooLong`] against this limit (the splitter's).
    pub fn with_max_len(mut self, max_len: usize) -> Self {
        self.max_len = max_len;
        self
    }

    /// Lines seen so far (the number of the last line).
    pub fn line_number(&self) -> u64 {
        self.line_number
    }

    /// Parse one line of text (without its terminator; one `\r` at its
    /// end, left from a `\r\n` terminator, is removed). `None` for a blank,
    /// comment or header line.
    pub fn parse_line(&mut self, line: &str) -> Option<SourceItem> {
        self.parse_unterminated(line.strip_suffix('\r').unwrap_or(line))
    }

    /// [`Self::parse_line`] for a line whose terminator is already removed
    /// (by the splitter): every `\r` left in it is a stray one.
    fn parse_unterminated(&mut self, line: &str) -> Option<SourceItem> {
        self.line_number += 1;
        // A byte-order mark before the first line (spreadsheet exports).
        let line = if self.line_number == 1 {
            line.strip_prefix('\u{feff}').unwrap_or(line)
        } else {
            line
        };
        match self.parse_text(line) {
            Ok(Parsed::Skip) => None,
            Ok(Parsed::Breath {
                time_s,
                vo2_ml_min,
                vco2_ml_min,
                marker,
            }) => Some(SourceItem::Breath {
                line_number: self.line_number,
                time_s,
                vo2_ml_min,
                vco2_ml_min,
                marker,
            }),
            Err(reason) => Some(self.malformed_here(line.to_string(), reason)),
        }
    }

    /// Parse a line as cut by a [`LineSplitter`]: decodes UTF-8, reports
    /// overlong and unterminated lines. `accept_unterminated` treats the
    /// stream's last line without a newline as complete (a file), otherwise
    /// it is [`LineError::Unterminated`] (a closed connection).
    pub fn parse_raw(&mut self, raw: RawLine, accept_unterminated: bool) -> Option<SourceItem> {
        let bytes = match raw {
            RawLine::Complete(bytes) => bytes,
            RawLine::Unterminated(bytes) if accept_unterminated => bytes,
            RawLine::Unterminated(bytes) => {
                self.line_number += 1;
                let text = String::from_utf8_lossy(&bytes).into_owned();
                return Some(self.malformed_here(text, LineError::Unterminated));
            }
            RawLine::TooLong { prefix, len } => {
                self.line_number += 1;
                let mut text = String::from_utf8_lossy(&prefix).into_owned();
                text.push_str("...");
                let max = self.max_len;
                return Some(self.malformed_here(text, LineError::TooLong { len, max }));
            }
        };
        match String::from_utf8(bytes) {
            Ok(text) => self.parse_unterminated(&text),
            Err(e) => {
                self.line_number += 1;
                let offset = e.utf8_error().valid_up_to();
                let text = String::from_utf8_lossy(e.as_bytes()).into_owned();
                Some(self.malformed_here(text, LineError::InvalidUtf8 { offset }))
            }
        }
    }

    fn malformed_here(&self, line: String, reason: LineError) -> SourceItem {
        SourceItem::Malformed {
            line_number: self.line_number,
            line,
            reason,
        }
    }

    fn parse_text(&mut self, line: &str) -> Result<Parsed, LineError> {
        // The CSV reader (and JSON's whitespace rule) would take a `\r` for a
        // line end and drop what follows it unreported.
        if let Some(offset) = line.find('\r') {
            return Err(LineError::StrayCarriageReturn { offset });
        }
        let text = line.trim();
        if text.is_empty() || text.starts_with('#') {
            return Ok(Parsed::Skip);
        }
        if text.starts_with('{') || text.starts_with('[') {
            return parse_json(text);
        }
        self.parse_csv(text)
    }

    fn parse_csv(&mut self, text: &str) -> Result<Parsed, LineError> {
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .from_reader(text.as_bytes());
        let mut record = csv::StringRecord::new();
        match reader.read_record(&mut record) {
            Ok(true) => {}
            Ok(false) => return Ok(Parsed::Skip),
            Err(e) => {
                return Err(LineError::Csv {
                    message: e.to_string(),
                });
            }
        }
        let fields: Vec<&str> = record.iter().collect();
        if is_header(&fields) {
            self.layout = header_layout(&fields)?;
            return Ok(Parsed::Skip);
        }
        if !self.layout.allowed(fields.len()) {
            return Err(LineError::WrongColumnCount {
                found: fields.len(),
                expected: self.layout.expected(),
                layout: self.layout.describe(),
            });
        }
        let (mut time_s, mut vo2, mut vco2, mut marker) = (None, None, None, None);
        for (index, (field, value)) in self.layout.columns.iter().zip(&fields).enumerate() {
            let column = index + 1;
            match field {
                Field::Marker => {
                    if !value.is_empty() {
                        marker = Some((*value).to_string());
                    }
                }
                numeric => {
                    let v = csv_number(column, *numeric, value)?;
                    match numeric {
                        Field::Time => time_s = Some(v),
                        Field::Vo2 => vo2 = Some(v),
                        _ => vco2 = Some(v),
                    }
                }
            }
        }
        match (time_s, vo2, vco2) {
            (Some(time_s), Some(vo2_ml_min), Some(vco2_ml_min)) => Ok(Parsed::Breath {
                time_s,
                vo2_ml_min,
                vco2_ml_min,
                marker,
            }),
            // A header layout always holds the three fields (checked when it
            // was read), so this arm is not reached; report it rather than panic.
            (None, _, _) => Err(LineError::IncompleteHeader { field: Field::Time }),
            (_, None, _) => Err(LineError::IncompleteHeader { field: Field::Vo2 }),
            (_, _, None) => Err(LineError::IncompleteHeader { field: Field::Vco2 }),
        }
    }
}

fn csv_number(column: usize, field: Field, value: &str) -> Result<f64, LineError> {
    if value.is_empty() {
        return Err(LineError::EmptyField { column, field });
    }
    let v: f64 = value.parse().map_err(|_| LineError::NotANumber {
        column,
        field,
        value: value.to_string(),
    })?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(LineError::NonFinite {
            column,
            field,
            value: value.to_string(),
        })
    }
}

/// A header: every field non-empty, starting with a letter, not a number
/// (`nan`, `inf` parse as numbers and make a data line).
fn is_header(fields: &[&str]) -> bool {
    fields.iter().all(|f| {
        f.chars().next().is_some_and(|c| c.is_ascii_alphabetic()) && f.parse::<f64>().is_err()
    })
}

fn header_layout(fields: &[&str]) -> Result<Layout, LineError> {
    let mut columns = Vec::with_capacity(fields.len());
    for (index, name) in fields.iter().enumerate() {
        let field = Field::from_header(name).ok_or_else(|| LineError::UnknownHeaderColumn {
            column: index + 1,
            name: (*name).to_string(),
        })?;
        if let Some(first) = columns.iter().position(|f| *f == field) {
            return Err(LineError::RepeatedHeaderColumn {
                field,
                first: first + 1,
                second: index + 1,
            });
        }
        columns.push(field);
    }
    for field in [Field::Time, Field::Vo2, Field::Vco2] {
        if !columns.contains(&field) {
            return Err(LineError::IncompleteHeader { field });
        }
    }
    Ok(Layout {
        columns,
        from_header: true,
    })
}

fn json_kind(value: &serde_json::Value) -> &'static str {
    match value {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "a boolean",
        serde_json::Value::Number(_) => "a number",
        serde_json::Value::String(_) => "a string",
        serde_json::Value::Array(_) => "an array",
        serde_json::Value::Object(_) => "an object",
    }
}

fn parse_json(text: &str) -> Result<Parsed, LineError> {
    let value: serde_json::Value = serde_json::from_str(text).map_err(|e| {
        let mut message = e.to_string();
        if text.contains("NaN") || text.contains("Infinity") {
            message.push_str(" (NaN and Infinity are not JSON numbers)");
        }
        LineError::InvalidJson { message }
    })?;
    let object = match &value {
        serde_json::Value::Object(map) => map,
        other => {
            return Err(LineError::JsonNotObject {
                found: json_kind(other),
            });
        }
    };
    let lookup = |field: Field| -> Result<Option<(&'static str, &serde_json::Value)>, LineError> {
        let mut found: Option<(&'static str, &serde_json::Value)> = None;
        for key in field.json_keys() {
            if let Some(v) = object.get(*key) {
                if let Some((first, _)) = found {
                    return Err(LineError::DuplicateKey {
                        field,
                        first,
                        second: key,
                    });
                }
                found = Some((key, v));
            }
        }
        Ok(found)
    };
    let number = |field: Field| -> Result<f64, LineError> {
        let (key, v) = lookup(field)?.ok_or(LineError::MissingKey { field })?;
        let x = v.as_f64().ok_or_else(|| LineError::JsonNotANumber {
            key,
            value: v.to_string(),
        })?;
        if x.is_finite() {
            Ok(x)
        } else {
            Err(LineError::JsonNonFinite {
                key,
                value: v.to_string(),
            })
        }
    };
    let time_s = number(Field::Time)?;
    let vo2_ml_min = number(Field::Vo2)?;
    let vco2_ml_min = number(Field::Vco2)?;
    let marker = match lookup(Field::Marker)? {
        None | Some((_, serde_json::Value::Null)) => None,
        Some((_, serde_json::Value::String(s))) if s.trim().is_empty() => None,
        Some((_, serde_json::Value::String(s))) => Some(s.trim().to_string()),
        Some((_, serde_json::Value::Number(n))) => Some(n.to_string()),
        Some((_, other)) => {
            return Err(LineError::BadMarker {
                value: other.to_string(),
            });
        }
    };
    Ok(Parsed::Breath {
        time_s,
        vo2_ml_min,
        vco2_ml_min,
        marker,
    })
}
