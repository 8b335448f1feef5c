//! `rsd_core`: the data structures of `rsd` that are hot or subtle enough to live in Rust.
//!
//! The pure core (`replay`, `seen`, `population`, `coverage`) has no Python dependency and is what
//! `cargo test` and `cargo bench` build. The `python` feature adds the thin PyO3 layer in `py/`,
//! which validates numpy input, converts it, releases the GIL around real work and maps
//! [`error::CoreError`] to `ValueError`.

pub mod coverage;
pub mod error;
pub mod population;
pub mod replay;
pub mod rng;
pub mod seen;

#[cfg(feature = "python")]
mod py;
