//! The simulation output and its files.

use std::path::Path;

use kinefuse_io::{ImuRecording, MarkerTrial, Table, write_csv_table, write_imu_csv, write_trc};

use crate::error::SimError;

/// Exact ground truth sampled at `time_s`. Every per-sample field is indexed `[sample][joint]`
/// (joints in model order, [`Truth::joint_names`]), so `truth.q[k]` is a configuration vector.
///
/// Consistency: `rnea(q[k], qd[k], qdd[k]) = tau[k] + tau_damping[k]` and `qdd[k]` is what `aba` gives
/// for that state and torque.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Truth {
    /// Joint (velocity variable) names, model order.
    pub joint_names: Vec<String>,
    /// Sample times, s.
    pub time_s: Vec<f64>,
    /// Joint positions, rad (or m).
    pub q: Vec<Vec<f64>>,
    /// Joint velocities, rad/s (or m/s).
    pub qd: Vec<Vec<f64>>,
    /// Joint accelerations, rad/s² (or m/s²).
    pub qdd: Vec<Vec<f64>>,
    /// Applied input torque `τ(t)` from the [`TorqueProfile`](crate::TorqueProfile), N m (or N).
    pub tau: Vec<Vec<f64>>,
    /// Passive damping torque `−d ∘ q̇` (all zero unless [`SimConfig::joint_damping`](crate::SimConfig)).
    pub tau_damping: Vec<Vec<f64>>,
}

const KINDS: [&str; 5] = ["q", "qd", "qdd", "tau", "tau_damping"];

impl Truth {
    /// Number of samples.
    #[must_use]
    pub fn n_samples(&self) -> usize {
        self.time_s.len()
    }

    /// Velocity index of the joint called `name`.
    #[must_use]
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joint_names.iter().position(|n| n == name)
    }

    fn field(&self, kind: usize) -> &[Vec<f64>] {
        match kind {
            0 => &self.q,
            1 => &self.qd,
            2 => &self.qdd,
            3 => &self.tau,
            _ => &self.tau_damping,
        }
    }

    /// The table written to `truth.csv`: `time_s`, then `q_<joint>` for every joint, then `qd_<joint>`,
    /// `qdd_<joint>`, `tau_<joint>` (each group in model joint order); `tau_damping_<joint>` columns follow
    /// only when some damping torque is non-zero.
    pub fn to_table(&self) -> Result<Table, SimError> {
        let with_damping = self.tau_damping.iter().flatten().any(|&x| x != 0.0);
        let mut names = vec!["time_s".to_string()];
        let mut columns = vec![self.time_s.clone()];
        for (kind, prefix) in KINDS.iter().enumerate() {
            if kind == 4 && !with_damping {
                break;
            }
            for (j, joint) in self.joint_names.iter().enumerate() {
                names.push(format!("{prefix}_{joint}"));
                columns.push(self.field(kind).iter().map(|row| row.get(j).copied().unwrap_or(f64::NAN)).collect());
            }
        }
        Ok(Table::from_columns(names, columns, "truth.csv")?)
    }

    /// Reads back a table in the layout of [`Truth::to_table`]; joint names come from the `q_` columns
    /// (missing `tau_damping_` columns mean zero damping torque).
    pub fn from_table(table: &Table) -> Result<Truth, SimError> {
        let time_s = table.require("time_s")?.to_vec();
        let joint_names: Vec<String> =
            table.names.iter().filter_map(|n| n.strip_prefix("q_")).map(str::to_string).collect();
        let n = time_s.len();
        let mut fields: Vec<Vec<Vec<f64>>> = vec![vec![Vec::with_capacity(joint_names.len()); n]; KINDS.len()];
        for (kind, prefix) in KINDS.iter().enumerate() {
            for joint in &joint_names {
                let name = format!("{prefix}_{joint}");
                let col = match (kind, table.column(&name)) {
                    (_, Some(c)) => c.to_vec(),
                    (4, None) => vec![0.0; n],
                    (_, None) => table.require(&name)?.to_vec(),
                };
                for (row, v) in fields[kind].iter_mut().zip(col) {
                    row.push(v);
                }
            }
        }
        let mut it = fields.into_iter();
        let mut next = || it.next().unwrap_or_default();
        Ok(Truth { joint_names, time_s, q: next(), qd: next(), qdd: next(), tau: next(), tau_damping: next() })
    }
}

/// A simulated trial: ground truth, noisy and ideal sensor recordings.
///
/// IMUs with different rates (or stamps) cannot share one table without gaps: [`Trial::imu`] is on the
/// sorted union of all IMU stamps, with NaN rows where a sensor has no sample (or dropped it);
/// [`Trial::imu_per_sensor`] has one single-IMU recording per sensor on its own stamps. The `ideal_*`
/// fields are the same without noise, bias and dropouts.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Trial {
    /// Ground truth at the truth rate.
    pub truth: Truth,
    /// All IMUs (in configuration order) on the union of their stamps; NaN = no sample or dropout.
    pub imu: ImuRecording,
    /// The same without noise, bias and dropouts (NaN only where a sensor has no sample).
    pub ideal_imu: ImuRecording,
    /// One recording per IMU on its own stamps (noise, bias, dropouts as in `imu`).
    pub imu_per_sensor: Vec<ImuRecording>,
    /// One ideal recording per IMU on its own stamps.
    pub ideal_imu_per_sensor: Vec<ImuRecording>,
    /// All markers on the union of their stamps (noise, occlusions); `None` without markers.
    pub markers: Option<MarkerTrial>,
    /// The same without noise and occlusions.
    pub ideal_markers: Option<MarkerTrial>,
}

impl Trial {
    /// Writes `imu.csv` ([`Trial::imu`], only when there are IMUs), `markers.trc` ([`Trial::markers`],
    /// only when there are markers) and `truth.csv` ([`Truth::to_table`]) into `dir` (created if needed)
    /// with the kinefuse-io writers (full `f64` precision, NaN as empty fields).
    pub fn write_dir(&self, dir: impl AsRef<Path>) -> Result<(), SimError> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| SimError::CreateDir { path: dir.to_path_buf(), source })?;
        if !self.imu.imus.is_empty() {
            write_imu_csv(&dir.join("imu.csv"), &self.imu)?;
        }
        if let Some(m) = &self.markers {
            write_trc(&dir.join("markers.trc"), m)?;
        }
        let mut table = self.truth.to_table()?;
        let path = dir.join("truth.csv");
        table.source = path.clone();
        write_csv_table(&path, &table)?;
        Ok(())
    }
}
