//! The Python module `handkin` (issue 16): the same Rust code as the
//! command line, with numpy arrays in and out.
//!
//! The extension module is `handkin._handkin`; the pure-Python package
//! `handkin` (in `python/handkin/`) re-exports it and defines the exception
//! and warning classes. Every function here releases the GIL while the
//! library works ([`Python::detach`]), checks its arguments before any work,
//! and turns every library error into a `handkin.HandkinError` subclass with
//! the command line's message (module `errors`); nothing may panic into the
//! interpreter (a panic that escaped would surface as pyo3's `PanicException`).

use pyo3::prelude::*;

mod arrays;
mod errors;
mod model;
mod ops;
mod trial;

/// The extension module `handkin._handkin`; import `handkin` instead.
#[pymodule]
fn _handkin(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<trial::Trial>()?;
    m.add_class::<model::Model>()?;
    m.add_function(wrap_pyfunction!(ops::read, m)?)?;
    m.add_function(wrap_pyfunction!(ops::calibrate, m)?)?;
    m.add_function(wrap_pyfunction!(ops::angles, m)?)?;
    m.add_function(wrap_pyfunction!(ops::center, m)?)?;
    m.add_function(wrap_pyfunction!(ops::axis, m)?)?;
    m.add_function(wrap_pyfunction!(ops::simulate, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("DEFAULT_SEED", handkin_fit::DEFAULT_SEED)?;
    m.add(
        "DEFAULT_BOOTSTRAP",
        handkin::uncertainty::DEFAULT_REPLICATES,
    )?;
    Ok(())
}
