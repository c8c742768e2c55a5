//! The one conversion from the engine's errors to Python exceptions: input errors (invalid
//! values, unreadable or malformed files) become `ValueError`, GPU failures `RuntimeError`,
//! both with the engine's one-line message.

use certipose::Error;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::PyErr;

/// `ValueError(message)`.
pub fn value_error(message: impl Into<String>) -> PyErr {
    PyValueError::new_err(message.into())
}

/// The Python exception of an engine error.
pub fn to_py(err: Error) -> PyErr {
    let message = err.to_string().replace('\n', " ");
    match err {
        Error::Io { .. } | Error::Parse { .. } | Error::Image { .. } | Error::Invalid { .. } => {
            PyValueError::new_err(message)
        }
        Error::NoAdapter(_) | Error::Limit { .. } | Error::Gpu(_) | Error::Shader { .. } => {
            PyRuntimeError::new_err(message)
        }
    }
}
