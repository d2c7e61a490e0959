//! Helpers shared by the integration tests (paths and temporary folders come from kinefuse-test-support).
#![allow(dead_code, unused_imports, clippy::unwrap_used)]

use std::path::PathBuf;

pub use kinefuse_test_support::bits::same_or_nan as same;
pub use kinefuse_test_support::{data, data_dir, temp_dir};

/// Writes `content` to `dir/name` and returns the path.
pub fn write(dir: &std::path::Path, name: &str, content: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, content).unwrap();
    p
}

/// Relative/absolute closeness for values printed with fewer digits.
pub fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1.0)
}
