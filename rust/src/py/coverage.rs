//! Python class `CoverageGrid` over [`crate::coverage::CoverageGrid`].

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use super::Shared;
use pyo3::types::PyDict;

use super::convert::{float_matrix, to_numpy_2d};
use crate::coverage;

/// The CoverCoords metric: distinct cells `(floor(x / bin_size), floor(y / bin_size))` visited.
#[pyclass(module = "rsd._core", frozen)]
pub struct CoverageGrid {
    inner: Shared<coverage::CoverageGrid>,
}

#[pymethods]
impl CoverageGrid {
    #[new]
    #[pyo3(signature = (bin_size = 1.0))]
    fn new(bin_size: f64) -> PyResult<Self> {
        Ok(CoverageGrid {
            inner: Shared::new(coverage::CoverageGrid::new(bin_size)?),
        })
    }

    #[getter]
    fn bin_size(&self, py: Python<'_>) -> f64 {
        let inner = self.inner.read(py);
        inner.bin_size()
    }

    /// Mark the cells of `xy` (float array [N, 2]); returns the number of newly covered cells.
    fn add(&self, py: Python<'_>, xy: &Bound<'_, PyAny>) -> PyResult<usize> {
        let mut inner = self.inner.write(py);
        let m = float_matrix::<f64>(xy, "xy", Some(2), "[N, 2]")?;
        let inner = &mut *inner;
        Ok(py.detach(|| inner.add(&m.data))?)
    }

    fn count(&self, py: Python<'_>) -> usize {
        let inner = self.inner.read(py);
        inner.count()
    }

    fn __len__(&self, py: Python<'_>) -> usize {
        let inner = self.inner.read(py);
        inner.count()
    }

    /// The visited cells as int64 [K, 2], sorted lexicographically.
    fn cells<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let inner = self.inner.read(py);
        let cells = inner.cells();
        let k = cells.len();
        let flat: Vec<i64> = cells.into_iter().flat_map(|(x, y)| [x, y]).collect();
        to_numpy_2d(py, flat, k, 2)
    }

    fn clear(&self, py: Python<'_>) {
        let mut inner = self.inner.write(py);
        inner.clear();
    }

    /// Add every cell of `other` (same bin size required).
    fn union(&self, py: Python<'_>, other: &Bound<'_, PyAny>) -> PyResult<()> {
        let other = other.cast::<CoverageGrid>().map_err(|_| {
            PyTypeError::new_err(format!(
                "other: expected a CoverageGrid, got {}",
                other
                    .get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            ))
        })?;
        if std::ptr::eq(other.get(), self) {
            return Ok(()); // `g.union(g)` adds nothing (and must not wait for its own lock)
        }
        // Copy the other grid's cells first, so the two locks are never held together.
        let cells = other.get().inner.read(py).clone();
        Ok(self.inner.write(py).union(&cells)?)
    }

    fn copy(&self, py: Python<'_>) -> CoverageGrid {
        let inner = self.inner.read(py);
        CoverageGrid {
            inner: Shared::new(inner.clone()),
        }
    }

    /// JSON-serialisable state: `{"format": "rsd.CoverageGrid", "version": 1, "bin_size": …, "cells": [[x, y], …]}`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let inner = self.inner.read(py);
        let d = PyDict::new(py);
        d.set_item("format", "rsd.CoverageGrid")?;
        d.set_item("version", 1)?;
        d.set_item("bin_size", inner.bin_size())?;
        let cells: Vec<[i64; 2]> = inner.cells().into_iter().map(|(x, y)| [x, y]).collect();
        d.set_item("cells", cells)?;
        Ok(d)
    }

    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyDict>) -> PyResult<CoverageGrid> {
        let get = |key: &str| -> PyResult<Bound<'_, PyAny>> {
            d.get_item(key)?
                .ok_or_else(|| PyValueError::new_err(format!("d: missing key {key:?}")))
        };
        let format: String = get("format")?.extract().map_err(|_| {
            PyValueError::new_err("d[\"format\"]: expected the string \"rsd.CoverageGrid\"")
        })?;
        if format != "rsd.CoverageGrid" {
            return Err(PyValueError::new_err(format!(
                "d[\"format\"]: expected \"rsd.CoverageGrid\", got {format:?}"
            )));
        }
        let version: i64 = get("version")?.extract()?;
        if version != 1 {
            return Err(PyValueError::new_err(format!(
                "d[\"version\"]: unsupported version {version} (this build reads version 1)"
            )));
        }
        let bin_size: f64 = get("bin_size")?
            .extract()
            .map_err(|_| PyValueError::new_err("d[\"bin_size\"]: expected a float"))?;
        let bad_cells =
            || PyValueError::new_err("d[\"cells\"]: expected a list of [x, y] integer pairs");
        let rows: Vec<Vec<i64>> = get("cells")?.extract().map_err(|_| bad_cells())?;
        let cells = rows
            .iter()
            .map(|r| match r.as_slice() {
                [x, y] => Ok((*x, *y)),
                _ => Err(bad_cells()),
            })
            .collect::<PyResult<Vec<(i64, i64)>>>()?;
        Ok(CoverageGrid {
            inner: Shared::new(coverage::CoverageGrid::from_cells(bin_size, &cells)?),
        })
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let inner = self.inner.read(py);
        format!(
            "CoverageGrid(bin_size={}, count={})",
            inner.bin_size(),
            inner.count()
        )
    }
}
