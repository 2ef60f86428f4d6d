//! Conversions at the boundary: NumPy arrays and sequences to Rust vectors,
//! keyword arguments to the JSON the Rust configs deserialise from, and the
//! mapping of Rust errors to Python exceptions.
//!
//! Every config of the Rust crates is a serde struct. The bindings overlay
//! the keyword arguments a Python caller gives on the struct's defaults and
//! deserialise the result, so a field added to a Rust config is a keyword
//! argument in Python without a change here, and an unknown or ill-typed
//! argument is a `ValueError` that names it.

use std::fmt::Display;

use numpy::{AllowTypeChange, PyArrayLike1, PyArrayLike2, PyUntypedArrayMethods};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyDict, PyInt, PyString};
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::{Map, Value};

/// A `ValueError` with `message`.
pub fn value_error(message: impl Display) -> PyErr {
    PyValueError::new_err(message.to_string())
}

/// A `RuntimeError` with `message`.
pub fn runtime_error(message: impl Display) -> PyErr {
    PyRuntimeError::new_err(message.to_string())
}

/// A one-dimensional array of floats (a NumPy array of any real dtype, or a
/// sequence of numbers), read straight from its memory when it is a
/// contiguous `float64` array already.
pub fn vector(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let array: PyArrayLike1<'_, f64, AllowTypeChange> = obj.extract().map_err(|e: PyErr| {
        PyTypeError::new_err(format!(
            "{name}: expected a one-dimensional array of numbers: {e}"
        ))
    })?;
    Ok(match array.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => array.as_array().iter().copied().collect(),
    })
}

/// Points as rows: a two-dimensional `(n, dim)` array, or one point as a
/// one-dimensional array of length `dim`. Returns the rows, row-major.
pub fn matrix(obj: &Bound<'_, PyAny>, name: &str, dim: usize) -> PyResult<(Vec<f64>, usize)> {
    if let Ok(array) = obj.extract::<PyArrayLike2<'_, f64, AllowTypeChange>>() {
        let shape = array.shape();
        if shape[1] != dim {
            return Err(value_error(format!(
                "{name}: expected {dim} columns (one per parameter), got an array of shape ({}, {})",
                shape[0], shape[1]
            )));
        }
        // `as_slice` is the memory order, which is the row order only for a
        // C-contiguous array.
        let flat = match array.as_slice() {
            Ok(s) if array.is_c_contiguous() => s.to_vec(),
            _ => array.as_array().iter().copied().collect(),
        };
        return Ok((flat, shape[0]));
    }
    let row = vector(obj, name).map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected an (n, {dim}) array of points or one point of {dim} numbers"
        ))
    })?;
    if row.len() != dim {
        return Err(value_error(format!(
            "{name}: expected {dim} numbers (one per parameter), got {}",
            row.len()
        )));
    }
    Ok((row, 1))
}

/// A Python value as JSON: `None`, `bool`, `int`, `float` (finite only),
/// `str`, mappings with string keys and sequences (lists, tuples, NumPy
/// arrays) of these.
pub fn to_json(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Value> {
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    if obj.is_instance_of::<PyInt>() {
        if let Ok(i) = obj.extract::<i64>() {
            return Ok(Value::from(i));
        }
        if let Ok(u) = obj.extract::<u64>() {
            return Ok(Value::from(u));
        }
        return Err(value_error(format!(
            "{name}: integer {obj} is out of range"
        )));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(Value::String(s.to_cow()?.into_owned()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        return Ok(Value::Object(object(d, name)?));
    }
    if let Ok(x) = obj.extract::<f64>() {
        return serde_json::Number::from_f64(x)
            .map(Value::Number)
            .ok_or_else(|| value_error(format!("{name}: must be a finite number, got {x}")));
    }
    if let Ok(iter) = obj.try_iter() {
        let mut out = Vec::new();
        for (i, item) in iter.enumerate() {
            out.push(to_json(&item?, &format!("{name}[{i}]"))?);
        }
        return Ok(Value::Array(out));
    }
    Err(PyTypeError::new_err(format!(
        "{name}: unsupported value {obj} of type {}",
        obj.get_type().name()?
    )))
}

/// A dict of keyword arguments as a JSON object.
pub fn object(dict: &Bound<'_, PyDict>, name: &str) -> PyResult<Map<String, Value>> {
    let mut out = Map::new();
    for (k, v) in dict.iter() {
        let key: String = k
            .extract()
            .map_err(|_| PyTypeError::new_err(format!("{name}: keys must be strings, got {k}")))?;
        let value = to_json(&v, &key)?;
        out.insert(key, value);
    }
    Ok(out)
}

/// `base` with the fields in `overrides` replaced, deserialised again.
///
/// # Errors
/// `ValueError` naming the argument when it is not a field of `T` (with the
/// list of fields) or when its value does not deserialise.
pub fn overlay<T: Serialize + DeserializeOwned>(
    base: &T,
    overrides: &Map<String, Value>,
    what: &str,
) -> PyResult<T> {
    let Value::Object(mut fields) = serde_json::to_value(base).map_err(runtime_error)? else {
        return Err(runtime_error(format!("{what}: settings are not a table")));
    };
    for (key, value) in overrides {
        if !fields.contains_key(key) {
            let names: Vec<&str> = fields.keys().map(String::as_str).collect();
            return Err(value_error(format!(
                "{what}: unknown argument `{key}`; expected one of: {}",
                names.join(", ")
            )));
        }
        // One field at a time, so that an error names its argument.
        let mut trial = fields.clone();
        trial.insert(key.clone(), value.clone());
        serde_json::from_value::<T>(Value::Object(trial))
            .map_err(|e| value_error(format!("{what}: `{key}` = {value}: {e}")))?;
        fields.insert(key.clone(), value.clone());
    }
    serde_json::from_value(Value::Object(fields)).map_err(|e| value_error(format!("{what}: {e}")))
}

/// A serialisable Rust value as a Python object (through `json.loads`).
pub fn to_python<'py, T: Serialize>(py: Python<'py>, value: &T) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(value).map_err(runtime_error)?;
    py.import("json")?.call_method1("loads", (text,))
}
