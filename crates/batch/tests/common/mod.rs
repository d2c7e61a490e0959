//! Helpers shared by the batch integration tests.
#![allow(dead_code, clippy::unwrap_used)]

use std::path::{Path, PathBuf};

pub mod kuka;

/// The repository root (`config/`, `data/`).
pub fn repo(rel: &str) -> PathBuf {
    let p = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../..")).join(rel);
    assert!(p.exists(), "repository file {} is missing", p.display());
    p
}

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

/// Smooth joint torques for the TCMA pendulum's three joints, N m.
pub fn pendulum_torque(t: f64) -> Vec<f64> {
    vec![1.5 * (2.0 * t).sin(), 0.8 * (3.1 * t + 0.5).sin(), 0.3 * (4.3 * t + 1.0).sin()]
}

/// τ(t) = pendulum_torque(t_k) for t in [t_k, t_{k+1}), t_k = k / rate (the jump 1 ns before each sample
/// time): a zero-order hold at the IMU rate, which is the filter's own process model.
pub fn zoh_torque(duration_s: f64, rate_hz: f64) -> kinefuse_sim::TorqueProfile {
    let n = (duration_s * rate_hz).round() as usize;
    let (mut time_s, mut tau) = (Vec::new(), Vec::new());
    for k in 0..n {
        let (t, next) = (k as f64 / rate_hz, (k + 1) as f64 / rate_hz);
        time_s.extend([t, next - 1e-9]);
        tau.extend([pendulum_torque(t), pendulum_torque(t)]);
    }
    time_s.push(n as f64 / rate_hz);
    tau.push(pendulum_torque(n as f64 / rate_hz));
    kinefuse_sim::TorqueProfile::Samples { time_s, tau }
}

/// q RMSD (degrees) per joint of `o` against a simulated truth after `from_s` (epoch k ↔ truth sample k + 1).
pub fn q_rmsd_after(o: &kinefuse_batch::run::Outcome, truth: &kinefuse_sim::Trial, from_s: f64) -> Vec<f64> {
    let r = &o.result;
    let ks: Vec<usize> = (0..r.t_s.len()).filter(|&k| r.t_s[k] >= from_s).collect();
    (0..truth.truth.q[0].len())
        .map(|j| {
            let ss: f64 = ks.iter().map(|&k| (r.x[k][j] - truth.truth.q[k + 1][j]).to_degrees().powi(2)).sum();
            (ss / ks.len() as f64).sqrt()
        })
        .collect()
}
