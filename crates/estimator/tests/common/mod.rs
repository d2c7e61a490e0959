//! Helpers shared by the estimator integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// The bundled datasets: `<repo>/data`, or the folder named by `KINEFUSE_DATA_DIR` (another copy of the
/// same layout, data/README.md).
pub fn data_dir() -> PathBuf {
    std::env::var_os("KINEFUSE_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../data")).to_path_buf())
}

/// A file of the bundled datasets, `data_dir()/<rel>` (e.g. `tcma/models/pendulum.urdf`). Panics (a test
/// failure, never a skip) when it is missing.
pub fn data(rel: &str) -> PathBuf {
    let p = data_dir().join(rel);
    assert!(p.exists(), "data file {} is missing (see data/README.md)", p.display());
    p
}
