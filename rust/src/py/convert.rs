//! Checked conversion of Python input into plain Rust buffers, and of results back into numpy.
//!
//! Every check names the argument and says what was expected, so a user sees
//! `obs: expected a float array of shape [T, 29], got shape (300, 28)` instead of a panic.
//! Wrong kinds of object or dtype raise `TypeError`; wrong shapes, NaN/inf raise `ValueError`.

use numpy::{
    PyArray1, PyArrayDescrMethods, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArray,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyOverflowError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyBool;

/// A row-major matrix copied out of a numpy array.
pub struct Matrix<T> {
    pub data: Vec<T>,
    pub rows: usize,
}

/// Element types we convert float input into.
pub trait FromFloat: Copy + Send + Sync + 'static {
    fn from_f32(v: f32) -> Self;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
}
impl FromFloat for f32 {
    fn from_f32(v: f32) -> Self {
        v
    }
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        self as f64
    }
}
impl FromFloat for f64 {
    fn from_f32(v: f32) -> Self {
        v as f64
    }
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
}

pub fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .name()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "object".into())
}

fn shape_str(shape: &[usize]) -> String {
    let parts: Vec<String> = shape.iter().map(|s| s.to_string()).collect();
    if parts.len() == 1 {
        format!("({},)", parts[0])
    } else {
        format!("({})", parts.join(", "))
    }
}

fn dtype_name(arr: &Bound<'_, PyUntypedArray>) -> String {
    arr.dtype()
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// `name` must be a numpy float array (float32 or float64; bool too when `allow_bool`), finite
/// everywhere. Returns the values row-major (C order) and the shape; the caller checks the shape.
/// `expected` describes the wanted shape for messages, e.g. `"[T, 29]"`.
pub fn float_array<T: FromFloat>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    expected: &str,
    allow_bool: bool,
) -> PyResult<(Vec<T>, Vec<usize>)> {
    let arr = obj.cast::<PyUntypedArray>().map_err(|_| {
        PyTypeError::new_err(format!(
            "{name}: expected a numpy float array of shape {expected}, got {}",
            type_name(obj)
        ))
    })?;
    let shape = arr.shape().to_vec();
    let dt = arr.dtype();
    let py = obj.py();
    let data: Vec<T> = if dt.is_equiv_to(&numpy::dtype::<f32>(py)) {
        let ro: PyReadonlyArrayDyn<'_, f32> = obj.extract()?;
        match ro.as_slice() {
            Ok(s) => s.iter().map(|&v| T::from_f32(v)).collect(),
            Err(_) => ro.as_array().iter().map(|&v| T::from_f32(v)).collect(),
        }
    } else if dt.is_equiv_to(&numpy::dtype::<f64>(py)) {
        let ro: PyReadonlyArrayDyn<'_, f64> = obj.extract()?;
        match ro.as_slice() {
            Ok(s) => s.iter().map(|&v| T::from_f64(v)).collect(),
            Err(_) => ro.as_array().iter().map(|&v| T::from_f64(v)).collect(),
        }
    } else if allow_bool && dt.is_equiv_to(&numpy::dtype::<bool>(py)) {
        let ro: PyReadonlyArrayDyn<'_, bool> = obj.extract()?;
        ro.as_array()
            .iter()
            .map(|&v| T::from_f32(if v { 1.0 } else { 0.0 }))
            .collect()
    } else {
        let kinds = if allow_bool {
            "float32, float64 or bool"
        } else {
            "float32 or float64"
        };
        return Err(PyTypeError::new_err(format!(
            "{name}: expected a {kinds} array of shape {expected}, got dtype {}",
            dtype_name(arr)
        )));
    };
    let cols = if shape.len() >= 2 {
        shape[1..].iter().product::<usize>().max(1)
    } else {
        1
    };
    check_finite_f(&data, cols, name)?;
    Ok((data, shape))
}

/// Raise `ValueError` unless `shape` matches `want` (`None` = any size on that axis).
pub fn check_shape(
    name: &str,
    shape: &[usize],
    want: &[Option<usize>],
    expected: &str,
) -> PyResult<()> {
    let ok = shape.len() == want.len()
        && shape
            .iter()
            .zip(want)
            .all(|(s, w)| w.is_none_or(|w| *s == w));
    if ok {
        Ok(())
    } else {
        Err(PyValueError::new_err(format!(
            "{name}: expected a float array of shape {expected}, got shape {}",
            shape_str(shape)
        )))
    }
}

/// `name` must be a 2-D numpy float array (float32 or float64) with `cols` columns when given,
/// finite everywhere. `expected` describes the shape for messages, e.g. `"[T, 29]"`.
pub fn float_matrix<T: FromFloat>(
    obj: &Bound<'_, PyAny>,
    name: &str,
    cols: Option<usize>,
    expected: &str,
) -> PyResult<Matrix<T>> {
    // Check the shape before converting, so a wrong shape is reported as such even for huge input.
    if let Ok(arr) = obj.cast::<PyUntypedArray>() {
        check_shape(name, arr.shape(), &[None, cols], expected)?;
    }
    let (data, shape) = float_array::<T>(obj, name, expected, false)?;
    Ok(Matrix {
        data,
        rows: shape[0],
    })
}

/// A 1-D float vector of length `len` (when given): a numpy float array or a sequence of numbers.
pub fn float_vector(obj: &Bound<'_, PyAny>, name: &str, len: Option<usize>) -> PyResult<Vec<f64>> {
    let expected = match len {
        Some(n) => format!("[{n}]"),
        None => "[n]".to_string(),
    };
    let values: Vec<f64> = if let Ok(arr) = obj.cast::<PyUntypedArray>() {
        let shape = arr.shape().to_vec();
        if shape.len() != 1 {
            return Err(PyValueError::new_err(format!(
                "{name}: expected a 1-D float array of shape {expected}, got shape {}",
                shape_str(&shape)
            )));
        }
        let kind = arr.dtype().kind();
        if kind != b'f' && kind != b'i' && kind != b'u' {
            return Err(PyTypeError::new_err(format!(
                "{name}: expected a float array of shape {expected}, got dtype {}",
                dtype_name(arr)
            )));
        }
        let as_f64 = arr.call_method1("astype", ("float64",))?;
        let ro: numpy::PyReadonlyArray1<'_, f64> = as_f64.extract()?;
        ro.as_array().to_vec()
    } else if obj.is_instance_of::<pyo3::types::PyString>() {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected a sequence of {expected} floats, got str"
        )));
    } else {
        obj.extract::<Vec<f64>>().map_err(|_| {
            PyTypeError::new_err(format!(
                "{name}: expected a sequence of {expected} floats, got {}",
                type_name(obj)
            ))
        })?
    };
    if let Some(n) = len {
        if values.len() != n {
            return Err(PyValueError::new_err(format!(
                "{name}: expected {n} values, got {}",
                values.len()
            )));
        }
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}: contains NaN or inf (element {i})"
        )));
    }
    Ok(values)
}

/// Raise `ValueError` naming the first non-finite value's row.
pub fn check_finite_f<T: FromFloat>(data: &[T], cols: usize, name: &str) -> PyResult<()> {
    let bad = data.iter().position(|&v| !v.to_f64().is_finite());
    match bad {
        Some(i) => Err(PyValueError::new_err(format!(
            "{name}: contains NaN or inf (row {}, column {})",
            i / cols,
            i % cols
        ))),
        None => Ok(()),
    }
}

/// A row-major `Vec` as a numpy array of shape `[rows, cols]`, without copying.
pub fn to_numpy_2d<'py, T: numpy::Element>(
    py: Python<'py>,
    data: Vec<T>,
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyAny>> {
    let flat = PyArray1::from_vec(py, data);
    Ok(flat.reshape([rows, cols])?.into_any())
}

/// A non-negative Python int that fits `u64`, with a message naming `name` otherwise (instead of
/// PyO3's bare `OverflowError`).
pub fn non_negative_int(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<u64> {
    let value = int_arg(obj, name)?;
    value.and_then(|v| u64::try_from(v).ok()).ok_or_else(|| {
        PyValueError::new_err(format!(
            "{name}: must be an integer in [0, 2**64), got {}",
            obj.repr().map(|r| r.to_string()).unwrap_or_default()
        ))
    })
}

/// An int (Python's, numpy's, anything with `__index__`; not a bool or a float) as i128, None when it is
/// too large for one; TypeError naming `name` for anything else.
fn int_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Option<i128>> {
    if obj.is_instance_of::<PyBool>() {
        return Err(PyTypeError::new_err(format!(
            "{name}: expected an int, got bool"
        )));
    }
    match obj.extract::<i128>() {
        Ok(v) => Ok(Some(v)),
        Err(e) if e.is_instance_of::<PyOverflowError>(obj.py()) => Ok(None),
        Err(_) => Err(PyTypeError::new_err(format!(
            "{name}: expected an int, got {}",
            type_name(obj)
        ))),
    }
}

pub fn count_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<usize> {
    let value = non_negative_int(obj, name)?;
    usize::try_from(value)
        .map_err(|_| PyValueError::new_err(format!("{name}: too large, got {value}")))
}

/// A Python int >= 1 that fits `usize`, named in every message (also for ints too large for C).
pub fn positive_arg(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<usize> {
    let too_large = || {
        let shown = obj.repr().map(|r| r.to_string()).unwrap_or_default();
        PyValueError::new_err(format!("{name}: {shown} is too large"))
    };
    let value = int_arg(obj, name)?.ok_or_else(too_large)?;
    if value <= 0 {
        return Err(PyValueError::new_err(format!(
            "{name}: must be > 0, got {value}"
        )));
    }
    usize::try_from(value).map_err(|_| too_large())
}

/// Require `0 <= value < 2**64` for a seed.
pub fn seed(value: i128, name: &str) -> PyResult<u64> {
    u64::try_from(value)
        .map_err(|_| PyValueError::new_err(format!("{name}: must be in [0, 2**64), got {value}")))
}
