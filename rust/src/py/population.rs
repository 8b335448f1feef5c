//! `rsd._core.Population`: the PyO3 face of [`crate::population::Population`].
//!
//! Checkpoints go through `to_dict` / `from_dict`: a plain, JSON-serialisable dict tagged with
//! `"format": "rsd.Population"` and `"version": 2`, validated key by key on the way back in (a
//! version-1 snapshot, which has no `generator_means`, still reads).

use numpy::PyArray1;
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use super::Shared;
use pyo3::types::{PyDict, PyString, PyTuple};

use super::convert::{
    count_arg, float_matrix, float_vector, non_negative_int, to_numpy_2d, type_name, Matrix,
};
use crate::population::{
    check_snapshot_header, Population as Core, PopulationParts, SNAPSHOT_FORMAT, SNAPSHOT_KEYS,
    SNAPSHOT_VERSION,
};

/// The skill-generator population P_z: diagonal-Gaussian components with stable integer ids and
/// mixture weights (uniform after every add/remove, as the authors' `p_win`).
#[pyclass(module = "rsd._core", frozen)]
pub struct Population {
    inner: Shared<Core>,
}

/// The `clamp` argument: `None` (no clamping) or a `(low, high)` pair of floats.
struct ClampArg(Option<(f64, f64)>);

/// The authors clip every skill coordinate to [-1, 1] (RSD.py:451-454).
const UNIT_CLAMP: ClampArg = ClampArg(Some((-1.0, 1.0)));

impl<'a, 'py> FromPyObject<'a, 'py> for ClampArg {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        if obj.is_none() {
            return Ok(ClampArg(None));
        }
        let pair: Option<Vec<f64>> = if obj.is_instance_of::<PyString>() {
            None
        } else {
            obj.extract().ok()
        };
        match pair.as_deref() {
            Some(&[lo, hi]) => Ok(ClampArg(Some((lo, hi)))),
            Some(other) => Err(PyValueError::new_err(format!(
                "clamp: expected None or a (low, high) pair, got {} values",
                other.len()
            ))),
            None => Err(PyTypeError::new_err(format!(
                "clamp: expected None or a (low, high) pair of floats, got {}",
                type_name(&obj)
            ))),
        }
    }
}

/// `d[key]`, or a `ValueError` naming the missing key.
fn dict_item<'py>(d: &Bound<'py, PyDict>, key: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(key)?
        .ok_or_else(|| PyValueError::new_err(format!("from_dict: missing key '{key}'")))
}

/// `d[key]` converted to `T`, or a `ValueError` naming the key and what was expected.
fn dict_value<'py, T>(d: &Bound<'py, PyDict>, key: &str, expected: &str) -> PyResult<T>
where
    T: for<'a> FromPyObject<'a, 'py>,
{
    let item = dict_item(d, key)?;
    item.extract::<T>().map_err(|_| {
        let shown = item
            .repr()
            .map(|r| r.to_string())
            .unwrap_or_else(|_| "?".into());
        let shown: String = shown.chars().take(80).collect();
        PyValueError::new_err(format!("{key}: expected {expected}, got {shown}"))
    })
}

/// A `[K, dim]` list of rows flattened row-major, checking the row count and every row length.
fn dict_rows(d: &Bound<'_, PyDict>, key: &str, k: usize, dim: usize) -> PyResult<Vec<f64>> {
    let rows: Vec<Vec<f64>> = dict_value(d, key, "a list of rows of floats")?;
    if rows.len() != k {
        return Err(PyValueError::new_err(format!(
            "{key}: expected {k} rows (one per id), got {}",
            rows.len()
        )));
    }
    if let Some((i, row)) = rows.iter().enumerate().find(|(_, r)| r.len() != dim) {
        return Err(PyValueError::new_err(format!(
            "{key}: row {i} has {} values, expected dim={dim}",
            row.len()
        )));
    }
    Ok(rows.concat())
}

fn rows_to_lists(flat: &[f64], dim: usize) -> Vec<Vec<f64>> {
    flat.chunks_exact(dim).map(<[f64]>::to_vec).collect()
}

impl Population {
    fn z_matrix(core: &Core, z: &Bound<'_, PyAny>) -> PyResult<Matrix<f64>> {
        let expected = format!("[N, {}]", core.dim());
        float_matrix::<f64>(z, "z", Some(core.dim()), &expected)
    }

    fn draw<'py>(
        &self,
        py: Python<'py>,
        n: &Bound<'py, PyAny>,
        seed: &Bound<'py, PyAny>,
        clamp: ClampArg,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyArray1<i64>>)> {
        let n = count_arg(n, "n")?;
        let seed = non_negative_int(seed, "seed")?;
        let inner = self.inner.read(py);
        let core = &*inner;
        let (points, comps) = py.detach(|| core.sample_with_components(n, seed, clamp.0))?;
        let comps = comps.into_iter().map(|c| c as i64).collect();
        Ok((
            to_numpy_2d(py, points, n, core.dim())?,
            PyArray1::from_vec(py, comps),
        ))
    }

    fn scores_vector(core: &Core, obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
        float_vector(obj, name, Some(core.len()))
    }

    /// The checked arguments of both entropy queries, then `query` without the GIL.
    fn entropy_query(
        &self,
        py: Python<'_>,
        n_samples: &Bound<'_, PyAny>,
        seed: &Bound<'_, PyAny>,
        query: fn(&Core, usize, u64) -> crate::error::CoreResult<f64>,
    ) -> PyResult<f64> {
        let inner = self.inner.read(py);
        let n = count_arg(n_samples, "n_samples")?;
        let seed = non_negative_int(seed, "seed")?;
        let core = &*inner;
        Ok(py.detach(|| query(core, n, seed))?)
    }
}

#[pymethods]
impl Population {
    #[new]
    #[pyo3(signature = (dim, max_size, dedup_threshold = 0.1, min_weight_factor = 0.1))]
    fn new(
        dim: &Bound<'_, PyAny>,
        max_size: &Bound<'_, PyAny>,
        dedup_threshold: f64,
        min_weight_factor: f64,
    ) -> PyResult<Self> {
        let dim = count_arg(dim, "dim")?;
        let max_size = count_arg(max_size, "max_size")?;
        Ok(Population {
            inner: Shared::new(Core::new(
                dim,
                max_size,
                dedup_threshold,
                min_weight_factor,
            )?),
        })
    }

    /// Add a component with mean `mean` and std `std` (length `dim` each). Returns its new id, or
    /// `None` when a member's mean lies closer than `dedup_threshold` (the candidate is discarded).
    /// `generator_mean`: the mean, before its squashing, of the generator that proposed the member
    /// (default: `mean`), kept with it (`generator_means()`). Raises `ValueError` when the population
    /// is full. Weights become uniform.
    #[pyo3(signature = (mean, std, generator_mean = None))]
    fn add(
        &self,
        py: Python<'_>,
        mean: &Bound<'_, PyAny>,
        std: &Bound<'_, PyAny>,
        generator_mean: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<Option<u64>> {
        let mut inner = self.inner.write(py);
        let dim = inner.dim();
        let mean = float_vector(mean, "mean", Some(dim))?;
        let std = float_vector(std, "std", Some(dim))?;
        let generator_mean = match generator_mean {
            Some(g) => float_vector(g, "generator_mean", Some(dim))?,
            None => mean.clone(),
        };
        Ok(inner.add_from_generator(&mean, &std, &generator_mean)?)
    }

    /// Remove the member with this id. Weights become uniform.
    fn remove(&self, py: Python<'_>, id: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut inner = self.inner.write(py);
        let id = non_negative_int(id, "id")?;
        Ok(inner.remove(id)?)
    }

    /// Remove and return the id of the member with the lowest score (`scores` aligned with `ids()`;
    /// ties go to the earliest member). Weights become uniform.
    fn remove_lowest(&self, py: Python<'_>, scores: &Bound<'_, PyAny>) -> PyResult<u64> {
        let mut inner = self.inner.write(py);
        let scores = Self::scores_vector(&inner, scores, "scores")?;
        Ok(inner.remove_lowest(&scores)?)
    }

    /// Weights `p = softmax(scores)`, floored at `min_weight_factor / max_size`, renormalised.
    fn set_weights_from_scores(&self, py: Python<'_>, scores: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut inner = self.inner.write(py);
        let scores = Self::scores_vector(&inner, scores, "scores")?;
        Ok(inner.set_weights_from_scores(&scores)?)
    }

    /// Set the mixture weights directly (non-negative, not all zero); they are renormalised.
    fn set_weights(&self, py: Python<'_>, weights: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut inner = self.inner.write(py);
        let weights = Self::scores_vector(&inner, weights, "weights")?;
        Ok(inner.set_weights(&weights)?)
    }

    /// Component means, float64 `[K, dim]`.
    fn means<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let inner = self.inner.read(py);
        to_numpy_2d(py, inner.means().to_vec(), inner.len(), inner.dim())
    }

    /// Component standard deviations, float64 `[K, dim]`.
    fn stds<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let inner = self.inner.read(py);
        to_numpy_2d(py, inner.stds().to_vec(), inner.len(), inner.dim())
    }

    /// The members' generator means (see `add`), float64 `[K, dim]`.
    fn generator_means<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let inner = self.inner.read(py);
        to_numpy_2d(
            py,
            inner.generator_means().to_vec(),
            inner.len(),
            inner.dim(),
        )
    }

    /// Mixture weights, float64 `[K]`, summing to 1.
    fn weights<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let inner = self.inner.read(py);
        PyArray1::from_vec(py, inner.weights().to_vec())
    }

    /// Member ids in row order, int64 `[K]`.
    fn ids<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<i64>> {
        let inner = self.inner.read(py);
        PyArray1::from_vec(py, inner.ids().iter().map(|&i| i as i64).collect())
    }

    fn __len__(&self, py: Python<'_>) -> usize {
        let inner = self.inner.read(py);
        inner.len()
    }

    #[getter]
    fn dim(&self, py: Python<'_>) -> usize {
        let inner = self.inner.read(py);
        inner.dim()
    }

    #[getter]
    fn max_size(&self, py: Python<'_>) -> usize {
        let inner = self.inner.read(py);
        inner.max_size()
    }

    #[getter]
    fn dedup_threshold(&self, py: Python<'_>) -> f64 {
        let inner = self.inner.read(py);
        inner.dedup_threshold()
    }

    #[getter]
    fn min_weight_factor(&self, py: Python<'_>) -> f64 {
        let inner = self.inner.read(py);
        inner.min_weight_factor()
    }

    /// The id the next successful `add` will return (ids are never reused).
    #[getter]
    fn next_id(&self, py: Python<'_>) -> u64 {
        let inner = self.inner.read(py);
        inner.next_id()
    }

    /// Log-density of the weighted mixture at `z` (float32/float64 `[N, dim]`), float64 `[N]`.
    fn log_prob<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let inner = self.inner.read(py);
        let z = Self::z_matrix(&inner, z)?;
        let out = py.detach(|| inner.log_prob(&z.data))?;
        Ok(PyArray1::from_vec(py, out))
    }

    /// Unweighted component log-densities `log N_j(z_i)`, float64 `[N, K]`.
    fn component_log_prob<'py>(
        &self,
        py: Python<'py>,
        z: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let inner = self.inner.read(py);
        let z = Self::z_matrix(&inner, z)?;
        let out = py.detach(|| inner.component_log_prob(&z.data))?;
        to_numpy_2d(py, out, z.rows, inner.len())
    }

    /// `n` points from the mixture, float64 `[n, dim]`, every coordinate clipped to `clamp`
    /// (default `(-1.0, 1.0)`, as the authors; `None` disables). Same seed → same points.
    #[pyo3(signature = (n, seed, clamp = UNIT_CLAMP), text_signature = "(self, /, n, seed, clamp=(-1.0, 1.0))")]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        n: &Bound<'py, PyAny>,
        seed: &Bound<'py, PyAny>,
        clamp: ClampArg,
    ) -> PyResult<Bound<'py, PyAny>> {
        Ok(self.draw(py, n, seed, clamp)?.0)
    }

    /// Like `sample` (the same points for the same arguments), plus the row index in `ids()` of the
    /// component each point came from, int64 `[n]`.
    #[pyo3(signature = (n, seed, clamp = UNIT_CLAMP), text_signature = "(self, /, n, seed, clamp=(-1.0, 1.0))")]
    fn sample_with_components<'py>(
        &self,
        py: Python<'py>,
        n: &Bound<'py, PyAny>,
        seed: &Bound<'py, PyAny>,
        clamp: ClampArg,
    ) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyArray1<i64>>)> {
        self.draw(py, n, seed, clamp)
    }

    /// Monte-Carlo entropy `-mean log p(z)` over `n_samples` unclamped mixture samples.
    fn entropy(
        &self,
        py: Python<'_>,
        n_samples: &Bound<'_, PyAny>,
        seed: &Bound<'_, PyAny>,
    ) -> PyResult<f64> {
        self.entropy_query(py, n_samples, seed, Core::entropy)
    }

    /// `entropy` of the mixture with equal weights; the population's own weights are left as they are.
    fn uniform_entropy(
        &self,
        py: Python<'_>,
        n_samples: &Bound<'_, PyAny>,
        seed: &Bound<'_, PyAny>,
    ) -> PyResult<f64> {
        self.entropy_query(py, n_samples, seed, Core::uniform_entropy)
    }

    /// A JSON-serialisable snapshot (plain lists, floats and ints) for checkpoints.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let inner = self.inner.read(py);
        let p = &*inner;
        let d = PyDict::new(py);
        d.set_item("format", SNAPSHOT_FORMAT)?;
        d.set_item("version", SNAPSHOT_VERSION)?;
        d.set_item("dim", p.dim())?;
        d.set_item("max_size", p.max_size())?;
        d.set_item("dedup_threshold", p.dedup_threshold())?;
        d.set_item("min_weight_factor", p.min_weight_factor())?;
        d.set_item("means", rows_to_lists(p.means(), p.dim()))?;
        d.set_item("stds", rows_to_lists(p.stds(), p.dim()))?;
        d.set_item(
            "generator_means",
            rows_to_lists(p.generator_means(), p.dim()),
        )?;
        d.set_item("weights", p.weights().to_vec())?;
        d.set_item("ids", p.ids().to_vec())?;
        d.set_item("next_id", p.next_id())?;
        Ok(d)
    }

    /// Rebuild a population from `to_dict()` output; `ValueError` naming the bad key otherwise.
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyAny>) -> PyResult<Self> {
        let d = d.cast::<PyDict>().map_err(|_| {
            PyTypeError::new_err(format!(
                "d: expected a dict from Population.to_dict(), got {}",
                d.get_type()
                    .name()
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            ))
        })?;
        for key in d.keys() {
            let known = key
                .extract::<String>()
                .is_ok_and(|k| SNAPSHOT_KEYS.contains(&k.as_str()));
            if !known {
                return Err(PyValueError::new_err(format!(
                    "from_dict: unknown key {} (expected the keys of Population.to_dict())",
                    key.repr()?
                )));
            }
        }
        let format: String = dict_value(d, "format", &format!("'{SNAPSHOT_FORMAT}'"))?;
        let version: i64 = dict_value(d, "version", "an int")?;
        check_snapshot_header(&format, version)?;
        let dim: usize = dict_value(d, "dim", "a positive int")?;
        let ids: Vec<u64> = dict_value(d, "ids", "a list of non-negative ints")?;
        let k = ids.len();
        // Version 1 had no generator means; from version 2 on they are part of every snapshot.
        let generator_means = match (version, d.contains("generator_means")?) {
            (1, false) => None,
            (1, true) => {
                return Err(PyValueError::new_err(
                    "generator_means: not part of a version-1 snapshot (give \"version\": 2)",
                ))
            }
            _ => Some(dict_rows(d, "generator_means", k, dim)?),
        };
        let parts = PopulationParts {
            dim,
            max_size: dict_value(d, "max_size", "a positive int")?,
            dedup_threshold: dict_value(d, "dedup_threshold", "a float")?,
            min_weight_factor: dict_value(d, "min_weight_factor", "a float")?,
            means: dict_rows(d, "means", k, dim)?,
            stds: dict_rows(d, "stds", k, dim)?,
            generator_means,
            weights: dict_value(d, "weights", "a list of floats")?,
            ids,
            next_id: dict_value(d, "next_id", "a non-negative int")?,
        };
        Ok(Population {
            inner: Shared::new(Core::from_parts(parts)?),
        })
    }

    /// Pickle / copy support through `to_dict` and `from_dict`.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let from_dict = py.get_type::<Population>().getattr("from_dict")?;
        let state = slf.borrow().to_dict(py)?;
        PyTuple::new(
            py,
            [from_dict.into_any(), PyTuple::new(py, [state])?.into_any()],
        )
    }

    fn __repr__(&self, py: Python<'_>) -> String {
        let inner = self.inner.read(py);
        let p = &*inner;
        format!(
            "Population(dim={}, max_size={}, len={}, ids={:?})",
            p.dim(),
            p.max_size(),
            p.len(),
            p.ids()
        )
    }
}
