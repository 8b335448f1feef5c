//! Python class `CoverageGrid` over [`crate::coverage::CoverageGrid`].

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use super::convert::{float_matrix, to_numpy_2d};
use crate::coverage;

/// The CoverCoords metric: distinct cells `(floor(x / bin_size), floor(y / bin_size))` visited.
#[pyclass(module = "rsd._core")]
pub struct CoverageGrid {
    inner: coverage::CoverageGrid,
}

#[pymethods]
impl CoverageGrid {
    #[new]
    #[pyo3(signature = (bin_size = 1.0))]
    fn new(bin_size: f64) -> PyResult<Self> {
        Ok(CoverageGrid {
            inner: coverage::CoverageGrid::new(bin_size)?,
        })
    }

    #[getter]
    fn bin_size(&self) -> f64 {
        self.inner.bin_size()
    }

    /// Mark the cells of `xy` (float array [N, 2]); returns the number of newly covered cells.
    fn add(&mut self, py: Python<'_>, xy: &Bound<'_, PyAny>) -> PyResult<usize> {
        let m = float_matrix::<f64>(xy, "xy", Some(2), "[N, 2]")?;
        let inner = &mut self.inner;
        Ok(py.detach(|| inner.add(&m.data))?)
    }

    fn count(&self) -> usize {
        self.inner.count()
    }

    fn __len__(&self) -> usize {
        self.inner.count()
    }

    /// The visited cells as int64 [K, 2], sorted lexicographically.
    fn cells<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let cells = self.inner.cells();
        let k = cells.len();
        let flat: Vec<i64> = cells.into_iter().flat_map(|(x, y)| [x, y]).collect();
        to_numpy_2d(py, flat, k, 2)
    }

    fn clear(&mut self) {
        self.inner.clear();
    }

    /// Add every cell of `other` (same bin size required).
    fn union(&mut self, other: &Bound<'_, PyAny>) -> PyResult<()> {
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
        let other_inner = other.try_borrow().map(|o| o.inner.clone());
        match other_inner {
            Ok(o) => Ok(self.inner.union(&o)?),
            // Borrow fails only for `g.union(g)`, which is a no-op.
            Err(_) => Ok(()),
        }
    }

    fn copy(&self) -> CoverageGrid {
        CoverageGrid {
            inner: self.inner.clone(),
        }
    }

    /// JSON-serialisable state: `{"format": "rsd.CoverageGrid", "version": 1, "bin_size": …, "cells": [[x, y], …]}`.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("format", "rsd.CoverageGrid")?;
        d.set_item("version", 1)?;
        d.set_item("bin_size", self.inner.bin_size())?;
        let cells: Vec<[i64; 2]> = self
            .inner
            .cells()
            .into_iter()
            .map(|(x, y)| [x, y])
            .collect();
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
            inner: coverage::CoverageGrid::from_cells(bin_size, &cells)?,
        })
    }

    fn __repr__(&self) -> String {
        format!(
            "CoverageGrid(bin_size={}, count={})",
            self.inner.bin_size(),
            self.inner.count()
        )
    }
}
