//! Python face of [`crate::seen::SeenBuffer`]: numpy in, numpy out, the GIL released around
//! tree building and queries.

use numpy::PyArray1;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use super::Shared;

use super::convert::{float_matrix, to_numpy_2d, Matrix};
use crate::seen;

/// Points in representation space with exact nearest-neighbour and max-Gaussian-density queries.
#[pyclass(module = "rsd._core", frozen)]
pub struct SeenBuffer {
    inner: Shared<seen::SeenBuffer>,
}

/// `nearest`'s result: (indices int64 [M], distances float64 [M]).
type IndicesAndDistances<'py> = (Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<f64>>);

fn to_i64(indices: Vec<usize>) -> Vec<i64> {
    // Buffer indices are bounded by the allocation size, far below i64::MAX.
    indices.into_iter().map(|i| i as i64).collect()
}

fn non_negative(value: i64, name: &str) -> PyResult<usize> {
    usize::try_from(value)
        .map_err(|_| PyValueError::new_err(format!("{name}: must be > 0, got {value}")))
}

impl SeenBuffer {
    /// `means` and `stds` as [M, dim] float matrices of the same shape, and `chunks` as a count.
    fn gaussians(
        dim: usize,
        means: &Bound<'_, PyAny>,
        stds: &Bound<'_, PyAny>,
        chunks: Option<i64>,
    ) -> PyResult<(Matrix<f64>, Matrix<f64>, Option<usize>)> {
        let means = float_matrix::<f64>(means, "means", Some(dim), &format!("[M, {dim}]"))?;
        let expected = format!("[{}, {dim}] (the shape of means)", means.rows);
        let stds = float_matrix::<f64>(stds, "stds", Some(dim), &expected)?;
        if stds.rows != means.rows {
            return Err(PyValueError::new_err(format!(
                "stds: expected a float array of shape {expected}, got shape ({}, {dim})",
                stds.rows
            )));
        }
        let chunks = chunks.map(|k| non_negative(k, "chunks")).transpose()?;
        Ok((means, stds, chunks))
    }

    /// One row per Gaussian, or [M, k] with `chunks = k`.
    fn shaped<'py, T: numpy::Element>(
        py: Python<'py>,
        values: Vec<T>,
        rows: usize,
        chunks: Option<usize>,
    ) -> PyResult<Bound<'py, PyAny>> {
        match chunks {
            None => Ok(PyArray1::from_vec(py, values).into_any()),
            Some(k) => to_numpy_2d(py, values, rows, k),
        }
    }
}

#[pymethods]
impl SeenBuffer {
    #[new]
    fn new(dim: i64) -> PyResult<Self> {
        let dim = non_negative(dim, "dim")?;
        Ok(SeenBuffer {
            inner: Shared::new(seen::SeenBuffer::new(dim)?),
        })
    }

    /// Append points of shape [N, dim] (float32 or float64, finite); N = 0 is a no-op.
    fn extend(&self, py: Python<'_>, points: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut inner = self.inner.write(py);
        let dim = inner.dim();
        let points = float_matrix::<f64>(points, "points", Some(dim), &format!("[N, {dim}]"))?;
        Ok(inner.extend(&points.data)?)
    }

    /// Remove all points.
    fn clear(&self, py: Python<'_>) {
        let mut inner = self.inner.write(py);
        inner.clear();
    }

    fn __len__(&self, py: Python<'_>) -> usize {
        let inner = self.inner.read(py);
        inner.len()
    }

    /// Dimension of the points.
    #[getter]
    fn dim(&self, py: Python<'_>) -> usize {
        let inner = self.inner.read(py);
        inner.dim()
    }

    /// A float64 copy of all points, shape [N, dim], in insertion order.
    fn points<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let inner = self.inner.read(py);
        let data = inner.points().to_vec();
        to_numpy_2d(py, data, inner.len(), inner.dim())
    }

    /// For each query row: (index of the nearest point, Euclidean distance).
    fn nearest<'py>(
        &self,
        py: Python<'py>,
        queries: &Bound<'py, PyAny>,
    ) -> PyResult<IndicesAndDistances<'py>> {
        let mut inner = self.inner.write(py);
        let dim = inner.dim();
        let queries = float_matrix::<f64>(queries, "queries", Some(dim), &format!("[M, {dim}]"))?;
        let inner = &mut *inner;
        let (indices, distances) = py.detach(|| inner.nearest(&queries.data))?;
        Ok((
            PyArray1::from_vec(py, to_i64(indices)),
            PyArray1::from_vec(py, distances),
        ))
    }

    /// Index of the point of highest density under each diagonal Gaussian (means, stds: [M, dim]);
    /// with `chunks = k`, one per (Gaussian, chunk) of the authors' chunked maximum, shape [M, k].
    #[pyo3(signature = (means, stds, chunks = None))]
    fn argmax_log_prob<'py>(
        &self,
        py: Python<'py>,
        means: &Bound<'py, PyAny>,
        stds: &Bound<'py, PyAny>,
        chunks: Option<i64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut inner = self.inner.write(py);
        let (means, stds, chunks) = Self::gaussians(inner.dim(), means, stds, chunks)?;
        let inner = &mut *inner;
        let indices = py.detach(|| inner.argmax_log_prob(&means.data, &stds.data, chunks))?;
        Self::shaped(py, to_i64(indices), means.rows, chunks)
    }

    /// The maximum over points of log N(x; mean, diag(std²)) for each Gaussian; with `chunks = k`,
    /// one per (Gaussian, chunk), shape [M, k].
    #[pyo3(signature = (means, stds, chunks = None))]
    fn max_log_prob<'py>(
        &self,
        py: Python<'py>,
        means: &Bound<'py, PyAny>,
        stds: &Bound<'py, PyAny>,
        chunks: Option<i64>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let mut inner = self.inner.write(py);
        let (means, stds, chunks) = Self::gaussians(inner.dim(), means, stds, chunks)?;
        let inner = &mut *inner;
        let values = py.detach(|| inner.max_log_prob(&means.data, &stds.data, chunks))?;
        Self::shaped(py, values, means.rows, chunks)
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let inner = self.inner.read(py);
        format!("SeenBuffer(dim={}, len={})", inner.dim(), inner.len())
    }
}
