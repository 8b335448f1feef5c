use pyo3::prelude::*;

#[pyclass(module = "rsd._core")]
pub struct Population {}
