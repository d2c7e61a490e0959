//! Helpers shared by the batch integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

/// The repository root (`config/`, `data/`).
pub fn repo(rel: &str) -> PathBuf {
    let p = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join(rel);
    assert!(p.exists(), "repository file {} is missing", p.display());
    p
}

/// A file under the shared data folder (`../shared/data` beside the checkout). Panics (a test failure,
/// never a skip) when the folder or the file is missing.
pub fn shared(rel: &str) -> PathBuf {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data"));
    assert!(root.is_dir(), "shared data folder {} is missing: these tests need the real recordings", root.display());
    let p = root.join(rel);
    assert!(p.is_file(), "shared data file {} is missing", p.display());
    p
}

/// A fresh, empty temporary folder unique to this process and test, removed when dropped.
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl TempDir {
    pub fn new(test: &str) -> Self {
        let d = std::env::temp_dir().join(format!("kinefuse-batch-{}-{test}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        TempDir(d)
    }

    /// Writes `text` to `name` inside the folder and returns its path.
    pub fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A TOML string literal of a path (forward slashes are fine on every platform we run on).
pub fn toml_path(p: &Path) -> String {
    format!("{:?}", p.display().to_string())
}

/// Bitwise equality of two float slices.
pub fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}
