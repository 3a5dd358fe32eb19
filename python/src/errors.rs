//! Library errors as Python exceptions carrying the Rust message: bad values
//! and malformed files are `ValueError`, unreadable or unwritable files the
//! `OSError` subclass of their cause (`FileNotFoundError`,
//! `PermissionError`), everything else `RuntimeError`.

use std::error::Error;
use std::io::ErrorKind;

use navbridge::env::EnvError;
use navbridge::error::InputError;
use navbridge::policy::PolicyError;
use pyo3::exceptions::{
    PyFileNotFoundError, PyOSError, PyPermissionError, PyRuntimeError, PyValueError,
};
use pyo3::PyErr;

/// The Python exception for a library error (use with `map_err`).
pub fn py_err<E: Error + 'static>(err: E) -> PyErr {
    let msg = err.to_string();
    let e: &(dyn Error + 'static) = &err;
    if let Some(i) = e.downcast_ref::<InputError>() {
        return match i {
            InputError::Read { source, .. } | InputError::Write { source, .. } => {
                io_err(source.kind(), msg)
            }
            InputError::Parse { .. } | InputError::Invalid { .. } => PyValueError::new_err(msg),
        };
    }
    if let Some(p) = e.downcast_ref::<PolicyError>() {
        return match p {
            PolicyError::Io { source, .. } => io_err(source.kind(), msg),
            PolicyError::Tensor(_) => PyRuntimeError::new_err(msg),
            _ => PyValueError::new_err(msg),
        };
    }
    if let Some(EnvError::BadAction(_)) = e.downcast_ref::<EnvError>() {
        return PyValueError::new_err(msg);
    }
    PyRuntimeError::new_err(msg)
}

fn io_err(kind: ErrorKind, msg: String) -> PyErr {
    match kind {
        ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
        ErrorKind::PermissionDenied => PyPermissionError::new_err(msg),
        _ => PyOSError::new_err(msg),
    }
}

/// A `ValueError` naming the argument `what`.
pub fn bad_arg(what: &str, why: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("invalid {what}: {why}"))
}
