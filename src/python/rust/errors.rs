//! brickcast errors as Python exceptions: each carries the CLI's one-line
//! message and is an instance of `brickcast.Error` and of the built-in
//! exception that fits it (`ValueError` for bad settings and unknown
//! fields, `OSError` for files, `RuntimeError` for the rest). The classes
//! live in `brickcast/errors.py`, so Python code can catch them by name.

use brickcast::Error;
use pyo3::prelude::*;

/// The `brickcast.errors` class for `e`.
fn class_name(e: &Error) -> &'static str {
    match e {
        Error::Invalid(_) | Error::UnknownField { .. } => "InputError",
        Error::MissingFile { .. }
        | Error::Format { .. }
        | Error::Grid { .. }
        | Error::Read { .. }
        | Error::Io { .. } => "FileError",
        Error::Comm(_) | Error::Message(_) | Error::Interrupted => "RenderError",
    }
}

/// `e` as the Python exception of its kind.
pub fn to_py(e: Error) -> PyErr {
    Python::attach(|py| {
        let class = py.import("brickcast.errors").and_then(|m| m.getattr(class_name(&e)));
        match class {
            Ok(c) => match c.call1((e.to_string(),)) {
                Ok(inst) => PyErr::from_value(inst),
                Err(err) => err,
            },
            // The package is not importable (the module used on its own).
            Err(_) => pyo3::exceptions::PyRuntimeError::new_err(e.to_string()),
        }
    })
}

/// `Result` into `PyResult`.
pub trait IntoPy<T> {
    fn py_err(self) -> PyResult<T>;
}

impl<T> IntoPy<T> for brickcast::Result<T> {
    fn py_err(self) -> PyResult<T> {
        self.map_err(to_py)
    }
}

/// A bad argument, as `brickcast.InputError`.
pub fn invalid(msg: impl Into<String>) -> PyErr {
    to_py(Error::invalid(msg))
}
