//! Helpers shared by the batch integration tests (paths, temporary folders and bitwise comparisons come
//! from kinefuse-test-support).
#![allow(dead_code, unused_imports, clippy::unwrap_used)]

pub mod kuka;

pub use kinefuse_test_support::bits::same_bits;
pub use kinefuse_test_support::paths::toml_path;
pub use kinefuse_test_support::{TempDir, data, data_dir, repo};

/// The `[data]` and `[filter]` sections of an estimator config for a simulated trial written by
/// `Trial::write_dir` (`imu.csv`, `truth.csv`) at 100 Hz, starting at the first epoch; ends inside
/// `[filter]`, so more filter keys may follow.
pub const SIM_DATA_AND_FILTER: &str =
    "[data]\nimu = \"imu.csv\"\ntruth = [\"truth.csv\"]\n[filter]\ndt-s = 0.01\nstart-s = 0.01\n";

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
