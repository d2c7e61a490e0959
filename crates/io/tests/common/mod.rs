//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::PathBuf;

/// The bundled datasets: `<repo>/data`, or the folder named by `KINEFUSE_DATA_DIR` (another copy of the
/// same layout, data/README.md).
pub fn data_dir() -> PathBuf {
    std::env::var_os("KINEFUSE_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data"))
}

/// A file of the bundled datasets, `data_dir()/<rel>` (e.g. `tcma/trials/kuka_T1/imu.csv`). Panics (a
/// test failure, never a skip) when it is missing.
pub fn data(rel: &str) -> PathBuf {
    let p = data_dir().join(rel);
    assert!(p.is_file(), "data file {} is missing (see data/README.md)", p.display());
    p
}

/// A fresh, empty, per-test temporary folder, removed when dropped.
pub fn temp_dir(test: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("kinefuse-io-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

/// See [`temp_dir`].
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Writes `content` to `dir/name` and returns the path.
pub fn write(dir: &std::path::Path, name: &str, content: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    p
}

/// Equal values, or both NaN.
pub fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

/// Relative/absolute closeness for values printed with fewer digits.
pub fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}
