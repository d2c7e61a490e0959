//! Helpers shared by the integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::PathBuf;

/// Path of a file under the shared data folder (`/work/shared/data` next to the repo). Panics
/// (test failure, never a skip) when the folder or the file is missing.
pub fn data(rel: &str) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data");
    assert!(root.is_dir(), "shared data folder {} is missing: these tests need the real recordings", root.display());
    let p = root.join(rel);
    assert!(p.is_file(), "shared data file {} is missing", p.display());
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
