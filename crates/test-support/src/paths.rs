//! The repository root and the bundled datasets (data/README.md).

use std::path::{Path, PathBuf};

/// The repository root (`config/`, `data/`, `crates/`), as an absolute path.
pub fn repo_root() -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    root.canonicalize().unwrap_or(root)
}

/// A file or folder of the repository, `<repo>/<rel>` (e.g. `config/tcma/pendulum-imu.toml`). Panics (a
/// test failure, never a skip) when it is missing.
pub fn repo(rel: &str) -> PathBuf {
    let p = repo_root().join(rel);
    assert!(p.exists(), "repository file {} is missing", p.display());
    p
}

/// The bundled datasets: `<repo>/data`, or the folder named by `KINEFUSE_DATA_DIR` (another copy of the
/// same layout, data/README.md).
pub fn data_dir() -> PathBuf {
    std::env::var_os("KINEFUSE_DATA_DIR").map(PathBuf::from).unwrap_or_else(|| repo_root().join("data"))
}

/// A file of the bundled datasets, `data_dir()/<rel>` (e.g. `tcma/models/pendulum.urdf`). Panics (a test
/// failure, never a skip) when it is missing.
pub fn data(rel: &str) -> PathBuf {
    let p = data_dir().join(rel);
    assert!(p.exists(), "data file {} is missing (see data/README.md)", p.display());
    p
}

/// A bundled TCMA model, `data/tcma/models/<name>` (e.g. `pendulum.urdf`, `iiwa7.urdf`).
pub fn tcma_model(name: &str) -> PathBuf {
    data(&format!("tcma/models/{name}"))
}

/// A file of a bundled TCMA trial, `data/tcma/trials/<trial>/<name>` (e.g. `pendulum_T1`, `imu.csv`).
pub fn tcma_trial(trial: &str, name: &str) -> PathBuf {
    data(&format!("tcma/trials/{trial}/{name}"))
}

/// A TOML string literal of a path (forward slashes are fine on every platform we run on).
pub fn toml_path(p: &Path) -> String {
    format!("{:?}", p.display().to_string())
}

/// A config's text with its repository-relative data paths (`"../../data/…"`, as in `config/pipeline/`)
/// made absolute (`"<repo>/data/…"`), so that a copy elsewhere still finds the data.
pub fn absolute_data_paths(text: &str) -> String {
    text.replace("\"../../data/", &format!("\"{}/", repo_root().join("data").display()))
}
