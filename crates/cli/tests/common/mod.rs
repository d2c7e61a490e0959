//! Helpers shared by the CLI's end-to-end tests (paths, temporary folders, prefixes and pipeline-config
//! text come from kinefuse-test-support).
#![allow(dead_code, unused_imports, clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

pub use kinefuse_test_support::paths::absolute_data_paths;
pub use kinefuse_test_support::pipeline::PipelineToml;
pub use kinefuse_test_support::repo_root as repo;
pub use kinefuse_test_support::{TempDir, prefix, temp_dir};

/// A file of the bundled TCMA pendulum trial 1, `<repo>/data/tcma/trials/pendulum_T1/<name>`.
pub fn pendulum_trial(name: &str) -> PathBuf {
    repo().join("data/tcma/trials/pendulum_T1").join(name)
}

/// The pendulum's pipeline estimator config, `config/pipeline/pendulum-estimator.toml`.
pub fn pendulum_estimator() -> PathBuf {
    repo().join("config/pipeline/pendulum-estimator.toml")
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

/// The stdout of a command that succeeded (its stderr in the failure message).
pub fn ok(out: &std::process::Output) -> String {
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The stderr of a command that failed with exit status 1, without a panic.
pub fn failed(out: &std::process::Output) -> String {
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!stderr.contains("panicked"), "{stderr}");
    stderr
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
