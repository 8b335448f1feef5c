//! The PyO3 layer: module `rsd._core`. One file per class; shared conversion in `convert`.

use pyo3::exceptions::{PyMemoryError, PyOSError, PyValueError};
use pyo3::prelude::*;

use crate::error::CoreError;

pub mod convert;
mod coverage;
mod population;
mod replay;
mod seen;

impl From<CoreError> for PyErr {
    fn from(e: CoreError) -> PyErr {
        match e {
            CoreError::Invalid(m) | CoreError::Format(m) => PyValueError::new_err(m),
            CoreError::OutOfMemory(m) => PyMemoryError::new_err(m),
            // OSError(errno, message) becomes the errno's subclass (FileNotFoundError, PermissionError, ...).
            CoreError::Io {
                message,
                errno: Some(errno),
            } => PyOSError::new_err((errno, message)),
            CoreError::Io {
                message,
                errno: None,
            } => PyOSError::new_err(message),
        }
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_class::<replay::TransitionBuffer>()?;
    m.add_class::<seen::SeenBuffer>()?;
    m.add_class::<population::Population>()?;
    m.add_class::<coverage::CoverageGrid>()?;
    Ok(())
}
