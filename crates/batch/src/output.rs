//! Output files of an `estimate` job.
//!
//! * `states.csv` — `time_s`, `q_<joint>` (rad), `qd_<joint>` (rad/s), `tau_<joint>` (N m), then
//!   `sd_q_<joint>`, `sd_qd_<joint>`, `sd_tau_<joint>` (one standard deviation), then `rows` (measurement
//!   rows used), `nis` and `status` (bit flags of [`kinefuse_estimator::StepStatus`]). Joints in model order.
//! * `states.mot` — OpenSim motion: the joint angles in degrees (coordinate = joint name).
//! * `tau.sto` — OpenSim storage of the joint torques, `<joint>_moment` (N m; `<joint>_force` in N for prismatic
//!   joints), as Inverse Dynamics writes.
//! * `summary.json` — steps, wall time, real-time factor, RMSD per joint when a reference was given.

use std::path::Path;

use kinefuse_io::Table;
use serde::Serialize;

use crate::BatchError;
use crate::run::Outcome;

/// Per-joint RMSD entry of the summary.
#[derive(Debug, Serialize)]
pub struct JointRmsd {
    /// Joint name.
    pub joint: String,
    /// Angle RMSD, degrees; for a prismatic joint (e.g. an OpenSim pelvis translation) metres (`q_unit`).
    pub q_deg: Option<f64>,
    /// Torque RMSD, N m; for a prismatic joint the force in N (`tau_unit`).
    pub tau_nm: Option<f64>,
    /// Unit of `q_deg`: `"deg"` (revolute) or `"m"` (prismatic).
    pub q_unit: &'static str,
    /// Unit of `tau_nm`: `"N m"` (revolute) or `"N"` (prismatic).
    pub tau_unit: &'static str,
}

/// `summary.json`.
#[derive(Debug, Serialize)]
pub struct Summary {
    /// Config file.
    pub config: String,
    /// The config's description.
    pub description: String,
    /// Warnings of the run.
    pub warnings: Vec<String>,
    /// IMU input.
    pub imu: String,
    /// Filter steps.
    pub steps: usize,
    /// Estimated time span, s.
    pub duration_s: f64,
    /// Wall time of the filter loop, s.
    pub wall_time_s: f64,
    /// Duration / wall time.
    pub real_time_factor: f64,
    /// Mean wall time per step, µs.
    pub mean_step_us: f64,
    /// Steps with each status flag.
    pub flags: FlagCounts,
    /// Input bookkeeping.
    pub inputs: crate::epochs::EpochStats,
    /// Tightened zero-torque prior from this time, s.
    pub zero_torque_tightened_from_s: Option<f64>,
    /// Initial state used.
    pub x0: Vec<f64>,
    /// q0 from a static window (`[initial.static]`), when used.
    pub static_init: Option<crate::init::StaticInitReport>,
    /// Whether the estimates are smoothed (`--smooth`).
    pub smoothed: bool,
    /// RMSD against the reference.
    pub rmsd: Vec<JointRmsd>,
    /// RMSD of the filter alone, when the written estimates are smoothed.
    pub filter_rmsd: Option<Vec<JointRmsd>>,
    /// Augmented states (registration corrections, biases) at the end of the run.
    pub augmented: Vec<AugmentedSummary>,
    /// Final factors on the configured τ random-walk variance per joint, when it adapts.
    pub torque_noise_scale: Option<Vec<f64>>,
    /// Largest angle RMSD, degrees.
    pub max_q_rmsd_deg: Option<f64>,
    /// Largest torque RMSD, N m.
    pub max_tau_rmsd_nm: Option<f64>,
}

/// An augmented state block at the end of a run.
#[derive(Debug, Serialize)]
pub struct AugmentedSummary {
    /// `[[imu]]` name.
    pub imu: String,
    /// `rotation` (rad), `gyro_bias` (rad/s), `accel_bias` (m/s²) or `base_tilt` (rad about the two
    /// horizontal world axes, `imu` = `base`).
    pub kind: String,
    /// Final estimate (3 values; 2 for the base tilt).
    pub value: Vec<f64>,
    /// Its standard deviation.
    pub sd: Vec<f64>,
}

/// Counts of steps per status flag.
#[derive(Debug, Default, Serialize)]
pub struct FlagCounts {
    /// Steps without measurements.
    pub predict_only: usize,
    /// Steps where non-finite observations were left out.
    pub dropped_non_finite: usize,
    /// Steps whose update was skipped (innovation covariance not positive definite).
    pub update_skipped: usize,
}

fn out_err(path: &Path, e: impl std::fmt::Display) -> BatchError {
    BatchError::Output { path: path.to_path_buf(), message: e.to_string() }
}

/// Builds the summary.
#[must_use]
pub fn summary(o: &Outcome) -> Summary {
    use kinefuse_estimator::StepStatus;
    let r = &o.result;
    let steps = r.t_s.len();
    let duration = match (r.t_s.first(), r.t_s.last()) {
        (Some(a), Some(b)) => b - a + o.config.filter.dt_s,
        _ => 0.0,
    };
    let mut flags = FlagCounts::default();
    for rep in &r.reports {
        flags.predict_only += usize::from(rep.status.has(StepStatus::PREDICT_ONLY));
        flags.dropped_non_finite += usize::from(rep.status.has(StepStatus::DROPPED_NON_FINITE));
        flags.update_skipped += usize::from(rep.status.has(StepStatus::UPDATE_SKIPPED));
    }
    let table = |m: &crate::reference::Rmsd| -> Vec<JointRmsd> {
        o.built
            .joint_names
            .iter()
            .enumerate()
            .map(|(j, name)| {
                let prismatic =
                    matches!(o.built.setup.model.joints.get(j + 1), Some(kinefuse_model::JointModel::Prismatic { .. }));
                JointRmsd {
                    joint: name.clone(),
                    q_deg: m.q_deg[j],
                    tau_nm: m.tau_nm[j],
                    q_unit: if prismatic { "m" } else { "deg" },
                    tau_unit: if prismatic { "N" } else { "N m" },
                }
            })
            .collect()
    };
    let rmsd: Vec<JointRmsd> = o.rmsd.as_ref().map(table).unwrap_or_default();
    let augmented = match (r.x.last(), r.sd.last()) {
        (Some(x), Some(sd)) => o
            .built
            .augmented
            .iter()
            .map(|a| AugmentedSummary {
                imu: a.imu.clone(),
                kind: a.kind.label().to_string(),
                value: x[a.state..a.state + a.kind.states()].to_vec(),
                sd: sd[a.state..a.state + a.kind.states()].to_vec(),
            })
            .collect(),
        _ => Vec::new(),
    };
    let max = |f: &dyn Fn(&JointRmsd) -> Option<f64>| rmsd.iter().filter_map(f).reduce(f64::max);
    Summary {
        config: o.config.source.display().to_string(),
        description: o.config.description.clone(),
        warnings: o.warnings.clone(),
        imu: o.inputs.imu_path.display().to_string(),
        steps,
        duration_s: duration,
        wall_time_s: r.wall_s,
        real_time_factor: if r.wall_s > 0.0 { duration / r.wall_s } else { f64::INFINITY },
        mean_step_us: if steps > 0 { r.wall_s / steps as f64 * 1e6 } else { 0.0 },
        flags,
        inputs: o.stats.clone(),
        zero_torque_tightened_from_s: o.release_s,
        x0: o.x0.clone(),
        static_init: o.static_init.clone(),
        max_q_rmsd_deg: max(&|j| j.q_deg),
        max_tau_rmsd_nm: max(&|j| j.tau_nm),
        smoothed: r.filtered.is_some(),
        rmsd,
        filter_rmsd: o.filter_rmsd.as_ref().map(table),
        augmented,
        torque_noise_scale: r.torque_noise_scale.clone(),
    }
}

/// One row of `states.csv`: time, state `(q, q̇, τ)`, standard deviations, rows used, NIS, status bits.
#[derive(Clone, Copy, Debug)]
pub struct StateRow<'a> {
    /// Time, s.
    pub t_s: f64,
    /// `(q, q̇, τ)`, 3n values.
    pub x: &'a [f64],
    /// Standard deviations, 3n values.
    pub sd: &'a [f64],
    /// Measurement rows used.
    pub rows: usize,
    /// Normalised innovation squared.
    pub nis: f64,
    /// Status bits.
    pub status: u32,
}

/// The `states.csv` table from rows (shared by `kinefuse estimate` and the pipeline recorder, so both
/// write the same columns).
#[must_use]
pub fn states_table_from_rows(joint_names: &[String], rows: &[StateRow<'_>], path: &Path) -> Table {
    let n = joint_names.len();
    let mut cols = vec!["time_s".to_string()];
    let mut data = vec![rows.iter().map(|r| r.t_s).collect::<Vec<f64>>()];
    for (prefix, off, sd) in [
        ("q", 0, false),
        ("qd", n, false),
        ("tau", 2 * n, false),
        ("sd_q", 0, true),
        ("sd_qd", n, true),
        ("sd_tau", 2 * n, true),
    ] {
        for (j, name) in joint_names.iter().enumerate() {
            cols.push(format!("{prefix}_{name}"));
            data.push(rows.iter().map(|r| if sd { r.sd[off + j] } else { r.x[off + j] }).collect());
        }
    }
    cols.push("rows".into());
    data.push(rows.iter().map(|r| r.rows as f64).collect());
    cols.push("nis".into());
    data.push(rows.iter().map(|r| r.nis).collect());
    cols.push("status".into());
    data.push(rows.iter().map(|r| f64::from(r.status)).collect());
    Table { names: cols, columns: data, source: path.to_path_buf() }
}

/// The `states.csv` column names for `joint_names` (those of [`states_table_from_rows`], taken from it), for
/// writers that write the table row by row.
#[must_use]
pub fn states_columns(joint_names: &[String]) -> Vec<String> {
    states_table_from_rows(joint_names, &[], Path::new("")).names
}

/// One `states.csv` row as its values, in [`states_columns`] order (the row of [`states_table_from_rows`]),
/// into `out` (cleared first; no allocation once `out` has the capacity). `n_joints` = the joint count.
pub fn state_row_values(n_joints: usize, r: &StateRow<'_>, out: &mut Vec<f64>) {
    out.clear();
    out.push(r.t_s);
    out.extend_from_slice(&r.x[..3 * n_joints]);
    out.extend_from_slice(&r.sd[..3 * n_joints]);
    out.push(r.rows as f64);
    out.push(r.nis);
    out.push(f64::from(r.status));
}

/// The `states.csv` table of an `estimate` job.
#[must_use]
pub fn states_table(o: &Outcome, path: &Path) -> Table {
    let r = &o.result;
    let rows: Vec<StateRow<'_>> = (0..r.t_s.len())
        .map(|k| StateRow {
            t_s: r.t_s[k],
            x: &r.x[k],
            sd: &r.sd[k],
            rows: r.reports[k].rows,
            nis: r.reports[k].nis,
            status: r.reports[k].status.0,
        })
        .collect();
    states_table_from_rows(&o.built.joint_names, &rows, path)
}

/// Writes `states.csv`, `states.mot`, `tau.sto` and `summary.json` into `dir` (created if needed).
pub fn write(dir: &Path, o: &Outcome) -> Result<Summary, BatchError> {
    std::fs::create_dir_all(dir).map_err(|e| out_err(dir, e))?;
    let states = dir.join("states.csv");
    kinefuse_io::write_csv_table(&states, &states_table(o, &states))?;
    let r = &o.result;
    let names = &o.built.joint_names;
    let n = names.len();
    let model = &o.built.setup.model;
    let mut cols = vec!["time".to_string()];
    let mut data = vec![r.t_s.clone()];
    for (j, name) in names.iter().enumerate() {
        let revolute = matches!(model.joints.get(j + 1), Some(kinefuse_model::JointModel::Revolute { .. }));
        cols.push(name.clone());
        data.push(r.x.iter().map(|x| if revolute { x[j].to_degrees() } else { x[j] }).collect());
    }
    let mot = dir.join("states.mot");
    kinefuse_io::write_mot(
        &mot,
        "kinefuse estimate",
        &Table { names: cols, columns: data, source: mot.clone() },
        true,
    )?;
    let mut cols = vec!["time".to_string()];
    let mut data = vec![r.t_s.clone()];
    for (j, name) in names.iter().enumerate() {
        let revolute = matches!(model.joints.get(j + 1), Some(kinefuse_model::JointModel::Revolute { .. }));
        cols.push(format!("{name}_{}", if revolute { "moment" } else { "force" }));
        data.push(r.x.iter().map(|x| x[2 * n + j]).collect());
    }
    let sto = dir.join("tau.sto");
    kinefuse_io::write_mot(
        &sto,
        "kinefuse joint torques",
        &Table { names: cols, columns: data, source: sto.clone() },
        false,
    )?;
    let s = summary(o);
    let json = dir.join("summary.json");
    let text = serde_json::to_string_pretty(&s).map_err(|e| out_err(&json, e))?;
    std::fs::write(&json, text + "\n").map_err(|e| out_err(&json, e))?;
    Ok(s)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn row_values_are_the_table_rows() {
        let names: Vec<String> = ["a", "b"].iter().map(|s| s.to_string()).collect();
        let x: Vec<Vec<f64>> = (0..3).map(|k| (0..6).map(|i| (k * 10 + i) as f64 + 0.5).collect()).collect();
        let sd: Vec<Vec<f64>> = (0..3).map(|k| (0..6).map(|i| -((k * 10 + i) as f64) - 0.25).collect()).collect();
        let rows: Vec<StateRow<'_>> = (0..3)
            .map(|k| StateRow { t_s: k as f64 * 0.01, x: &x[k], sd: &sd[k], rows: 4 + k, nis: 1.5, status: 3 })
            .collect();
        let t = states_table_from_rows(&names, &rows, Path::new("s.csv"));
        assert_eq!(states_columns(&names), t.names);
        let mut v = Vec::new();
        for (i, r) in rows.iter().enumerate() {
            state_row_values(names.len(), r, &mut v);
            let want: Vec<f64> = t.columns.iter().map(|c| c[i]).collect();
            assert_eq!(
                v.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
                want.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
            );
        }
    }
}
