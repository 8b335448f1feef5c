//! The PyO3 layer: module `rsd._core`. One file per class; shared conversion in `convert`.

use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::error::CoreError;

pub mod convert;
mod coverage;
mod population;
mod replay;
mod seen;

impl From<CoreError> for PyErr {
    fn from(e: CoreError) -> PyErr {
        PyValueError::new_err(e.0)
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
