//! The PyO3 layer: module `rsd._core`. One file per class; shared conversion in `convert`.

use pyo3::exceptions::{PyMemoryError, PyOSError, PyValueError};
use pyo3::prelude::*;

use crate::error::CoreError;

pub mod convert;

use std::sync::{RwLock, RwLockReadGuard, RwLockWriteGuard, TryLockError, TryLockResult};

/// The state of a Python-visible core object, shareable between Python threads: any number of read-only
/// calls run at once, a call that changes the object runs alone. A caller that has to wait releases the GIL
/// while it waits, so the thread it waits for can finish. (PyO3's default borrow flag would instead raise
/// `RuntimeError: Already borrowed` in the second thread.)
pub struct Shared<T>(RwLock<T>);

impl<T> Shared<T> {
    pub fn new(value: T) -> Self {
        Shared(RwLock::new(value))
    }

    /// Shared access for a read-only call.
    pub fn read(&self, py: Python<'_>) -> RwLockReadGuard<'_, T> {
        wait(py, || self.0.try_read())
    }

    /// Exclusive access for a call that changes the object.
    pub fn write(&self, py: Python<'_>) -> RwLockWriteGuard<'_, T> {
        wait(py, || self.0.try_write())
    }
}

/// Retry `try_lock` until it succeeds, releasing the GIL between tries so the holder can finish. A panic inside
/// the core while it held the lock poisons it; the value is still whole (every core operation validates before
/// it mutates), so it keeps being served.
fn wait<G>(py: Python<'_>, try_lock: impl Fn() -> TryLockResult<G>) -> G {
    loop {
        match try_lock() {
            Ok(guard) => return guard,
            Err(TryLockError::Poisoned(poisoned)) => return poisoned.into_inner(),
            Err(TryLockError::WouldBlock) => py.detach(std::thread::yield_now),
        }
    }
}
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
