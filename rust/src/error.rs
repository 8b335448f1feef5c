//! The one error type of the pure core. The PyO3 layer maps it to `ValueError`;
//! type problems (wrong dtype, not an array) are caught at the boundary and become `TypeError`.

use std::fmt;

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CoreError(pub String);

impl fmt::Display for CoreError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for CoreError {}

impl From<std::io::Error> for CoreError {
    fn from(e: std::io::Error) -> Self {
        CoreError(e.to_string())
    }
}

pub type CoreResult<T> = Result<T, CoreError>;

/// `Err(CoreError(format!(...)))` in one line.
#[macro_export]
macro_rules! core_err {
    ($($arg:tt)*) => { Err($crate::error::CoreError(format!($($arg)*))) };
}
