//! `hilbo.read_journal`: a session journal read by `hilbo_lab::export`, the
//! same code and the same rows as `hilbo export --json`. The Python side
//! (`hilbo/__init__.py`) turns the document into lists of dicts and, on
//! request, pandas DataFrames.

use std::path::PathBuf;

use hilbo_lab::export::{ExportError, SessionExport};
use hilbo_lab::journal::{Journal, JournalError};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError};
use pyo3::prelude::*;

use crate::convert::{runtime_error, value_error};

enum ReadError {
    Open(PathBuf, Box<JournalError>),
    Export(PathBuf, Box<ExportError>),
    Json(serde_json::Error),
}

impl From<ReadError> for PyErr {
    fn from(e: ReadError) -> PyErr {
        match e {
            ReadError::Open(path, e) if matches!(*e, JournalError::NotFound { .. }) => {
                PyFileNotFoundError::new_err(format!("opening {}: {e}", path.display()))
            }
            ReadError::Open(path, e) => {
                PyOSError::new_err(format!("opening {}: {e}", path.display()))
            }
            ReadError::Export(path, e) if matches!(*e, ExportError::Journal(_)) => {
                PyOSError::new_err(format!("reading {}: {e}", path.display()))
            }
            ReadError::Export(path, e) => value_error(format!("reading {}: {e}", path.display())),
            ReadError::Json(e) => runtime_error(e),
        }
    }
}

/// The export of the journal at `path` as one JSON document (the document
/// of `hilbo export --json`), and the warnings `hilbo export` prints.
#[pyfunction]
pub fn _read_journal_json(py: Python<'_>, path: PathBuf) -> PyResult<(String, Vec<String>)> {
    let result = py.detach(|| -> Result<(String, Vec<String>), ReadError> {
        let journal =
            Journal::open_read_only(&path).map_err(|e| ReadError::Open(path.clone(), Box::new(e)))?;
        let mut warnings = Vec::new();
        let wal = journal.wal();
        if !wal.damage.is_empty() {
            warnings.push(format!(
                "{}: committed events were lost from the write-ahead log: {}; {} events were recovered and are shown",
                path.display(),
                wal.damage.join("; "),
                journal.event_count()
            ));
        }
        if let Err(e) = journal.verify() {
            warnings.push(e.to_string());
        }
        let export =
            SessionExport::from_journal(&journal).map_err(|e| ReadError::Export(path.clone(), Box::new(e)))?;
        let text = serde_json::to_string(&export).map_err(ReadError::Json)?;
        Ok((text, warnings))
    })?;
    Ok(result)
}
