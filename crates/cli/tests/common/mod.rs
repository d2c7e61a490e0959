//! Helpers shared by the CLI's end-to-end tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The repository root.
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..").canonicalize().unwrap()
}

/// The `kinefuse` binary cargo built for the test, starting services as `kinefuse service <name>`
/// (`KINEFUSE_BIN_DIR` points at an empty folder, so no stale sibling binary runs).
pub fn kinefuse(dir: &Path) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_kinefuse"));
    let empty = dir.join("no-service-binaries");
    std::fs::create_dir_all(&empty).unwrap();
    c.env("KINEFUSE_BIN_DIR", empty);
    c
}

/// A temporary folder that removes itself when the test passes and stays (its path printed) when the
/// test panics, so a failure can be looked at and a green run leaves nothing behind in `/tmp`.
#[derive(Debug)]
pub struct TempDir(PathBuf);

impl std::ops::Deref for TempDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for TempDir {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        if std::thread::panicking() || std::env::var_os("KINEFUSE_KEEP_TEST_DIRS").is_some() {
            eprintln!("test folder kept: {}", self.0.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A fresh temporary folder unique to this process and `tag`.
pub fn temp_dir(tag: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("kinefuse-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    TempDir(d)
}

/// Two states tables (live recorder vs offline `kinefuse estimate`) equal bit for bit (NaN = NaN).
pub fn assert_tables_bitwise_equal(a: &kinefuse_io::Table, b: &kinefuse_io::Table) {
    assert_eq!(a.names, b.names, "columns differ");
    assert_eq!(a.n_rows(), b.n_rows(), "row counts differ");
    for (name, (ca, cb)) in a.names.iter().zip(a.columns.iter().zip(&b.columns)) {
        for (k, (x, y)) in ca.iter().zip(cb).enumerate() {
            assert!(
                x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
                "{name}[{k}]: live {x:e} vs offline {y:e}"
            );
        }
    }
}
