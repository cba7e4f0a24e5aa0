//! Library errors as Python exceptions, and warnings through `warnings`.
//!
//! The classes live in `handkin/_errors.py` (so that `InputError` can be a
//! `ValueError` too); they are looked up once and kept. Every message is the
//! command line's: what the CLI prints after `handkin: error: `, with a
//! "caused by" joined by `": "` as its batches print it.

use handkin::ErrorKind;
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;

/// The exception classes of `handkin._errors`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Class {
    /// A file could not be read or written, or is not what it should be.
    File,
    /// The protocol, or the markers it names, do not fit the trial.
    Protocol,
    /// An estimator refused the data.
    Fit,
    /// A bad argument: a value, an array's shape, its values.
    Input,
    /// An array of the wrong dtype (also a `TypeError`).
    Dtype,
}

impl Class {
    fn name(self) -> &'static str {
        match self {
            Self::File => "FileError",
            Self::Protocol => "ProtocolError",
            Self::Fit => "FitError",
            Self::Input => "InputError",
            Self::Dtype => "DtypeError",
        }
    }

    /// The class for a library error's kind, where nothing more is known.
    pub fn of(kind: ErrorKind) -> Self {
        match kind {
            ErrorKind::Read => Self::File,
            ErrorKind::UnknownMarker => Self::Protocol,
            ErrorKind::Fit => Self::Fit,
            _ => Self::Input,
        }
    }
}

static CLASSES: PyOnceLock<Py<PyModule>> = PyOnceLock::new();

fn errors_module(py: Python<'_>) -> PyResult<&Bound<'_, PyModule>> {
    CLASSES
        .get_or_try_init(py, || Ok(py.import("handkin._errors")?.unbind()))
        .map(|m| m.bind(py))
}

/// A Python exception of `class` with `message`.
pub fn error(py: Python<'_>, class: Class, message: impl Into<String>) -> PyErr {
    let message = message.into();
    match errors_module(py).and_then(|m| m.getattr(class.name())) {
        Ok(cls) => match cls.cast_into::<PyType>() {
            Ok(cls) => PyErr::from_type(cls, message),
            Err(_) => PyRuntimeError::new_err(message),
        },
        // The extension imported without its package: still an exception.
        Err(_) => PyRuntimeError::new_err(message),
    }
}

/// A library error, its class from its kind.
pub fn from_lib(py: Python<'_>, e: &handkin::Error) -> PyErr {
    error(py, Class::of(e.kind()), e.to_string())
}

/// A library error that the command line prints under `context` ("handkin
/// calibrate FILE", then "caused by: ..."): the two joined by `": "`.
pub fn with_context(py: Python<'_>, class: Class, context: &str, e: &handkin::Error) -> PyErr {
    error(py, class, format!("{context}: {e}"))
}

/// Issues each warning through `warnings.warn` as a `handkin.HandkinWarning`,
/// pointing at the caller's line.
pub fn warn_all(py: Python<'_>, warnings: &[String]) -> PyResult<()> {
    if warnings.is_empty() {
        return Ok(());
    }
    let category = errors_module(py)?.getattr("HandkinWarning")?;
    let warn = py.import("warnings")?.getattr("warn")?;
    for w in warnings {
        // With warnings turned into errors (`-W error`), the first one raises.
        warn.call1((w.as_str(), &category, 1))?;
    }
    Ok(())
}
