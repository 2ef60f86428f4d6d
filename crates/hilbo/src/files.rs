//! Readers for the files of `hilbo suggest` and `hilbo posterior`.
//!
//! - **Space** (TOML): `[[parameter]]` tables with `name`, `lower`, `upper`
//!   and an optional `unit`, deserialised into [`Space`] (which rejects an
//!   empty space, duplicate names, non-finite bounds and `lower >= upper`).
//! - **History** (CSV with a header): one column per parameter plus the
//!   columns `mean` and `variance` (the estimated cost of each evaluation and
//!   the variance of that estimate). Columns are matched **by name**, so
//!   their order is free; with a space, the parameter columns must be exactly
//!   the space's names and are reordered into the space's order. Without a
//!   space, the parameter columns are all columns other than `mean` and
//!   `variance`, in file order.
//! - **Points** (CSV with a header, the `--at` file): exactly the parameter
//!   columns, matched by name in the same way.
//! - **Hyperparameters** (JSON): [`Hyperparameters`], one lengthscale per
//!   parameter.
//!
//! Every value must be a finite number, every variance `>= 0`, and with a
//! space every coordinate inside its bounds. Duplicate points and zero
//! variances are valid. Errors name the file, the data row (1-based, the
//! header not counted), the file line and the column. Blank lines and lines
//! starting with `#` are skipped; cells are trimmed. The CSV parsing is the
//! `csv` crate's.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use hilbo_core::gp::Hyperparameters;
use hilbo_core::space::Space;

/// Evaluations read from a history file, in the parameter order of
/// [`History::names`].
#[derive(Debug, Clone)]
pub struct History {
    /// Parameter names, in the order of the coordinates of `x`.
    pub names: Vec<String>,
    /// The settings, one per evaluation.
    pub x: Vec<Vec<f64>>,
    /// Estimated cost of each evaluation.
    pub mean: Vec<f64>,
    /// Variance of each estimate (`>= 0`).
    pub variance: Vec<f64>,
}

/// One parsed CSV file: the header and the numeric rows with their line
/// numbers.
struct Table {
    path: PathBuf,
    header: Vec<String>,
    rows: Vec<Row>,
}

struct Row {
    /// 1-based data row.
    index: usize,
    /// 1-based line in the file.
    line: u64,
    values: Vec<f64>,
}

impl Table {
    fn at(&self, row: &Row, column: usize) -> String {
        format!(
            "{}: row {} (line {}), column {} `{}`",
            self.path.display(),
            row.index,
            row.line,
            column + 1,
            self.header[column]
        )
    }
}

fn read_table(path: &Path) -> anyhow::Result<Table> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(text.as_bytes());
    let header: Vec<String> = reader
        .headers()
        .with_context(|| format!("{}: cannot read the header line", path.display()))?
        .iter()
        .map(str::to_owned)
        .collect();
    if header.iter().all(String::is_empty) {
        bail!("{}: the file is empty (no header line)", path.display());
    }
    for (i, name) in header.iter().enumerate() {
        if name.is_empty() {
            bail!("{}: header column {} has no name", path.display(), i + 1);
        }
        if header[..i].contains(name) {
            bail!(
                "{}: header column {} `{name}` appears more than once",
                path.display(),
                i + 1
            );
        }
        if name.parse::<f64>().is_ok() {
            bail!(
                "{}: header column {} is the number `{name}`; the first line must name the columns",
                path.display(),
                i + 1
            );
        }
    }
    let mut rows = Vec::new();
    for (k, record) in reader.records().enumerate() {
        let index = k + 1;
        let record = record.with_context(|| format!("{}: row {index}", path.display()))?;
        let line = record.position().map_or(0, |p| p.line());
        if record.len() != header.len() {
            bail!(
                "{}: row {index} (line {line}) has {} columns, the header has {} ({})",
                path.display(),
                record.len(),
                header.len(),
                header.join(",")
            );
        }
        let mut values = Vec::with_capacity(header.len());
        for (c, cell) in record.iter().enumerate() {
            let at = || {
                format!(
                    "{}: row {index} (line {line}), column {} `{}`",
                    path.display(),
                    c + 1,
                    header[c]
                )
            };
            let v: f64 = match cell.parse() {
                Ok(v) => v,
                Err(_) => bail!("{}: `{cell}` is not a number", at()),
            };
            if !v.is_finite() {
                bail!("{}: value {cell} is not finite", at());
            }
            values.push(v);
        }
        rows.push(Row {
            index,
            line,
            values,
        });
    }
    Ok(Table {
        path: path.to_path_buf(),
        header,
        rows,
    })
}

/// Column index of each of `names` in `table`, failing on missing names and
/// on columns that are neither in `names` nor in `extra`.
fn match_columns(table: &Table, names: &[String], extra: &[&str]) -> anyhow::Result<Vec<usize>> {
    let path = table.path.display();
    for (c, h) in table.header.iter().enumerate() {
        if !names.contains(h) && !extra.contains(&h.as_str()) {
            let mut allowed: Vec<&str> = names.iter().map(String::as_str).collect();
            allowed.extend_from_slice(extra);
            bail!(
                "{path}: column {} `{h}` is not expected here (expected columns: {})",
                c + 1,
                allowed.join(", ")
            );
        }
    }
    names
        .iter()
        .map(|n| {
            table
                .header
                .iter()
                .position(|h| h == n)
                .with_context(|| format!("{path}: no column for parameter `{n}`"))
        })
        .collect()
}

fn check_bounds(
    table: &Table,
    row: &Row,
    column: usize,
    space: &Space,
    j: usize,
) -> anyhow::Result<()> {
    let p = &space.parameters()[j];
    let v = row.values[column];
    if !(p.lower() <= v && v <= p.upper()) {
        bail!(
            "{}: value {v} is outside the space's bounds [{}, {}]",
            table.at(row, column),
            p.lower(),
            p.upper()
        );
    }
    Ok(())
}

/// Read a space TOML file.
///
/// # Errors
/// When the file cannot be read or is not a valid space; the message names
/// the file.
pub fn read_space(path: &Path) -> anyhow::Result<Space> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    toml::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "{}: not a valid parameter space: {}",
            path.display(),
            e.to_string().trim_end()
        )
    })
}

/// Read a history file; with a `space`, its parameter columns must be the
/// space's names and every point inside the space.
///
/// # Errors
/// See the module docs; also an empty history (no rows).
pub fn read_history(path: &Path, space: Option<&Space>) -> anyhow::Result<History> {
    let table = read_table(path)?;
    let display = table.path.display();
    for required in ["mean", "variance"] {
        if !table.header.iter().any(|h| h == required) {
            bail!(
                "{display}: no `{required}` column (the header has: {})",
                table.header.join(",")
            );
        }
    }
    let names: Vec<String> = match space {
        Some(s) => s.parameters().iter().map(|p| p.name().to_owned()).collect(),
        None => table
            .header
            .iter()
            .filter(|h| *h != "mean" && *h != "variance")
            .cloned()
            .collect(),
    };
    if names.is_empty() {
        bail!("{display}: no parameter columns besides `mean` and `variance`");
    }
    let columns = match_columns(&table, &names, &["mean", "variance"])?;
    let mean_col = table.header.iter().position(|h| h == "mean");
    let var_col = table.header.iter().position(|h| h == "variance");
    let (Some(mean_col), Some(var_col)) = (mean_col, var_col) else {
        bail!("{display}: needs `mean` and `variance` columns");
    };
    if table.rows.is_empty() {
        bail!("{display}: the history is empty (a header but no evaluations)");
    }
    let mut history = History {
        names,
        x: Vec::with_capacity(table.rows.len()),
        mean: Vec::with_capacity(table.rows.len()),
        variance: Vec::with_capacity(table.rows.len()),
    };
    for row in &table.rows {
        if let Some(s) = space {
            for (j, &c) in columns.iter().enumerate() {
                check_bounds(&table, row, c, s, j)?;
            }
        }
        let v = row.values[var_col];
        if v < 0.0 {
            bail!(
                "{}: variance {v} is negative (must be >= 0)",
                table.at(row, var_col)
            );
        }
        history
            .x
            .push(columns.iter().map(|&c| row.values[c]).collect());
        history.mean.push(row.values[mean_col]);
        history.variance.push(v);
    }
    Ok(history)
}

/// Read a file of points with exactly the columns `names` (any order),
/// returned in the order of `names`; with a `space`, every point must be
/// inside it.
///
/// # Errors
/// See the module docs; also a file with no points.
pub fn read_points(
    path: &Path,
    names: &[String],
    space: Option<&Space>,
) -> anyhow::Result<Vec<Vec<f64>>> {
    let table = read_table(path)?;
    let columns = match_columns(&table, names, &[])?;
    if table.rows.is_empty() {
        bail!("{}: no points (a header but no rows)", table.path.display());
    }
    let mut points = Vec::with_capacity(table.rows.len());
    for row in &table.rows {
        if let Some(s) = space {
            for (j, &c) in columns.iter().enumerate() {
                check_bounds(&table, row, c, s, j)?;
            }
        }
        points.push(columns.iter().map(|&c| row.values[c]).collect());
    }
    Ok(points)
}

/// The lengthscales accepted from a hyperparameter file, in the inputs'
/// units: below `1e-100` the scaled distance `r^2 = d^2 / l^2` of inputs a
/// unit apart overflows towards infinity and the kernel's value becomes
/// `inf * 0`.
pub const LENGTHSCALE_RANGE: (f64, f64) = (1e-100, 1e100);

/// Read a hyperparameter JSON file for inputs of dimension `dim`.
///
/// # Errors
/// When the file cannot be read, is not valid [`Hyperparameters`] JSON, has
/// other than `dim` lengthscales, or a lengthscale outside
/// [`LENGTHSCALE_RANGE`] (the message names `lengthscales[k]` and the range).
pub fn read_hyperparameters(path: &Path, dim: usize) -> anyhow::Result<Hyperparameters> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let h: Hyperparameters = serde_json::from_str(&text)
        .map_err(|e| anyhow::anyhow!("{}: not valid hyperparameters: {e}", path.display()))?;
    if h.dim() != dim {
        bail!(
            "{}: {} lengthscales given, the data have {dim} parameters",
            path.display(),
            h.dim()
        );
    }
    for (k, &l) in h.lengthscales().iter().enumerate() {
        if !(LENGTHSCALE_RANGE.0..=LENGTHSCALE_RANGE.1).contains(&l) {
            bail!(
                "{}: lengthscales[{k}] = {l} is outside [{:e}, {:e}] (the range in which the kernel is computed without overflow)",
                path.display(),
                LENGTHSCALE_RANGE.0,
                LENGTHSCALE_RANGE.1
            );
        }
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    //! Bounded fuzzing of the readers (a few seconds under `cargo test`),
    //! and the committed corpus `tests/corpus/{space,history}/` replayed
    //! in-process: no panic, no input slower than [`SLOW`], every error
    //! names the file.

    use super::*;
    use proptest::prelude::*;
    use std::time::{Duration, Instant};

    const SLOW: Duration = Duration::from_secs(2);

    fn space2() -> Space {
        toml::from_str(
            "[[parameter]]\nname = \"a\"\nlower = 0.0\nupper = 1.0\n[[parameter]]\nname = \"b\"\nlower = 0.0\nupper = 1.0\n",
        )
        .unwrap()
    }

    /// Every reader on `path`: Ok, or an error naming the file.
    fn all_readers(path: &Path) -> Result<(), String> {
        let start = Instant::now();
        let name = path.display().to_string();
        let names = vec!["a".to_string(), "b".to_string()];
        let s = space2();
        let errors = [
            read_space(path).err(),
            read_history(path, Some(&s)).err(),
            read_history(path, None).err(),
            read_points(path, &names, Some(&s)).err(),
            read_hyperparameters(path, 2).err(),
        ];
        for e in errors.into_iter().flatten() {
            let msg = format!("{e:#}");
            if !msg.contains(&name) {
                return Err(format!("error without the file name: {msg}"));
            }
        }
        if start.elapsed() > SLOW {
            return Err(format!("took {:?}", start.elapsed()));
        }
        Ok(())
    }

    fn corpus(kind: &str) -> Vec<PathBuf> {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/corpus")
            .join(kind);
        let mut v: Vec<PathBuf> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn the_corpus_replays_in_process() {
        let mut n = 0;
        for f in corpus("space").into_iter().chain(corpus("history")) {
            all_readers(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            n += 1;
        }
        assert!(n >= 50, "{n} corpus files");
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/corpus");
        for (file, field) in [
            ("space/step.toml", "step"),
            ("space/dims.toml", "dims"),
            ("space/lowr.toml", "lowr"),
            ("space/units.toml", "units"),
        ] {
            let msg = format!("{:#}", read_space(&dir.join(file)).unwrap_err());
            assert!(msg.contains(file) && msg.contains(field), "{msg}");
        }
        assert!(read_space(&dir.join("space/valid_units.toml")).is_ok());
        assert_eq!(
            read_history(&dir.join("history/valid.csv"), Some(&space2()))
                .unwrap()
                .x
                .len(),
            3
        );
        for bad in [
            "history/text_cell.csv",
            "history/negative_variance.csv",
            "history/ragged.csv",
        ] {
            let msg = format!(
                "{:#}",
                read_history(&dir.join(bad), Some(&space2())).unwrap_err()
            );
            assert!(msg.contains("row 1"), "{bad}: {msg}");
        }
    }

    fn cell() -> impl Strategy<Value = String> {
        prop_oneof![
            4 => (-2.0..2.0f64).prop_map(|v| v.to_string()),
            1 => any::<f64>().prop_map(|v| v.to_string()),
            1 => prop::sample::select(&["nan", "inf", "-inf", "1e400", "", " ", "abc", "0x1", "\"1\"", "1,5", "１"][..])
                .prop_map(str::to_string),
            1 => "[ -~]{0,8}",
        ]
    }

    fn csv_text() -> impl Strategy<Value = String> {
        let column = prop_oneof![
            4 => prop::sample::select(&["a", "b", "mean", "variance"][..]).prop_map(str::to_string),
            1 => "[ -~]{0,6}",
        ];
        (
            prop::collection::vec(column, 0..6),
            prop::collection::vec(prop::collection::vec(cell(), 0..7), 0..8),
            prop::sample::select(&["\n", "\r\n", "\r"][..]),
            any::<bool>(),
        )
            .prop_map(|(header, rows, eol, comment)| {
                let mut t = String::new();
                if comment {
                    t += "# comment";
                    t += eol;
                }
                t += &header.join(",");
                t += eol;
                for r in rows {
                    t += &r.join(",");
                    t += eol;
                }
                t
            })
    }

    fn space_text() -> impl Strategy<Value = String> {
        let field = prop_oneof![
            4 => prop::sample::select(&["name", "lower", "upper", "unit"][..]).prop_map(str::to_string),
            1 => "[a-z]{1,6}",
        ];
        let value = prop_oneof![
            any::<f64>().prop_map(|v| if v.is_finite() {
                format!("{v:?}")
            } else {
                "nan".into()
            }),
            (-5.0..5.0f64).prop_map(|v| format!("{v:?}")),
            "[a-z]{0,5}".prop_map(|s| format!("{s:?}")),
            Just("[1, 2]".to_string()),
            Just("inf".to_string()),
        ];
        (
            prop::option::of(("[a-z]{1,5}", any::<i32>())),
            prop::collection::vec(prop::collection::vec((field, value), 0..6), 0..5),
        )
            .prop_map(|(top, tables)| {
                let mut t = top.map(|(k, v)| format!("{k} = {v}\n")).unwrap_or_default();
                for table in tables {
                    t += "[[parameter]]\n";
                    for (k, v) in table {
                        t += &format!("{k} = {v}\n");
                    }
                }
                t
            })
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 1500, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn fuzz_history_and_points_files(text in csv_text()) {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("fuzz.csv");
            std::fs::write(&p, &text).unwrap();
            prop_assert!(all_readers(&p).is_ok(), "{:?}\n{}", all_readers(&p), text);
        }

        #[test]
        fn fuzz_space_files(text in space_text()) {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("fuzz.toml");
            std::fs::write(&p, &text).unwrap();
            prop_assert!(all_readers(&p).is_ok(), "{:?}\n{}", all_readers(&p), text);
            // An accepted space has only known fields: re-serialised, it
            // parses to itself.
            if let Ok(s) = read_space(&p) {
                let back: Space = toml::from_str(&toml::to_string(&s).unwrap()).unwrap();
                prop_assert_eq!(back, s);
            }
        }

        #[test]
        fn fuzz_byte_mutations_of_the_corpus(which in any::<prop::sample::Index>(), edits in prop::collection::vec((0.0..1.0f64, 0u8..3, any::<u8>()), 1..6)) {
            let files: Vec<PathBuf> = corpus("space").into_iter().chain(corpus("history")).collect();
            let src = which.get(&files);
            let mut bytes = std::fs::read(src).unwrap();
            for (at, kind, b) in edits {
                let i = ((at * bytes.len() as f64) as usize).min(bytes.len());
                match kind {
                    0 => bytes.insert(i, b),
                    1 if i < bytes.len() => { bytes.remove(i); }
                    _ if i < bytes.len() => bytes[i] = b,
                    _ => bytes.push(b),
                }
            }
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("mutated");
            std::fs::write(&p, &bytes).unwrap();
            prop_assert!(all_readers(&p).is_ok(), "{:?} from {}", all_readers(&p), src.display());
        }
    }
}
