//! Output files of an `estimate` job.
//!
//! * `states.csv` — `time_s`, `q_<joint>` (rad), `qd_<joint>` (rad/s), `tau_<joint>` (N m), then
//!   `sd_q_<joint>`, `sd_qd_<joint>`, `sd_tau_<joint>` (one standard deviation), then `rows` (measurement
//!   rows used), `nis` and `status` (bit flags of [`kinefuse_estimator::StepStatus`]). Joints in model order.
//! * `states.mot` — OpenSim motion: the joint angles in degrees (coordinate = joint name).
//! * `tau.sto` — OpenSim storage of the joint torques, `<joint>_moment` (N m; `<joint>_force` in N for prismatic
//!   joints), as Inverse Dynamics writes.
//! * `summary.json` — steps, wall time, real-time factor, RMSD per joint when a reference was given; the
//!   joints and sensors with their kinds and units, the reference files, the kinefuse version.
//! * `innovations.csv` (only when the run recorded them, `estimate --innovations` / `--report`) — per step
//!   and sensor the prior innovation `ν = y − h(x̌)` (`nu_<sensor>_<axis>`, the sensor's units), its
//!   `√S_ii` (`sd_nu_<sensor>_<axis>`), the block NIS `ν_bᵀ S_bb⁻¹ ν_b` (`nis_<sensor>`, χ² with the
//!   block's rows as degrees of freedom) and `gated_<sensor>` (1 when the innovation gate rejected it);
//!   empty cells where the sensor had no rows at that step. Axis suffixes `_x`, `_y`, `_z` for 3-row
//!   sensors, none for 1-row sensors.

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
    /// Angle RMSD after removing the mean error (the error's standard deviation), `q_unit`: the score of a
    /// joint whose absolute angle no sensor observes (a gauge, e.g. a vertical first joint with IMUs only),
    /// where only its changes are information.
    pub q_offset_removed_deg: Option<f64>,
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
    pub inputs: kinefuse_epochs::EpochStats,
    /// Tightened zero-torque prior from this time, s.
    pub zero_torque_tightened_from_s: Option<f64>,
    /// Initial state used.
    pub x0: Vec<f64>,
    /// q0 from a static window (`[initial.static]`), when used.
    pub static_init: Option<kinefuse_init::StaticInitReport>,
    /// The moving-start initialisation (`[initial.motion]`), when q0 came from it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub motion_init: Option<kinefuse_init::MotionInitReport>,
    /// Gyroscope excitation per estimated IMU rotation, and the directions held (`hold-unexcited-ratio`).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub registration_excitation: Vec<crate::excitation::Excitation>,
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
    /// Final factors on the configured q̇ process-noise variance per joint, when it adapts.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub velocity_noise_scale: Option<Vec<f64>>,
    /// Largest angle RMSD, degrees.
    pub max_q_rmsd_deg: Option<f64>,
    /// Largest torque RMSD, N m.
    pub max_tau_rmsd_nm: Option<f64>,
    /// Version of kinefuse that wrote this summary.
    pub kinefuse_version: &'static str,
    /// Reference files the RMSD was computed against (absolute paths).
    pub truth: Vec<String>,
    /// Joints in state order, with their kinds.
    pub joints: Vec<JointInfo>,
    /// Configured sensors in setup order (the order of `innovations.csv`), with their kinds and units.
    pub sensors: Vec<SensorInfo>,
}

/// A joint of `summary.json`'s `joints`.
#[derive(Debug, Serialize)]
pub struct JointInfo {
    /// Joint name (the `q_<joint>` … columns of `states.csv`).
    pub name: String,
    /// `"revolute"` (q in rad, τ in N m) or `"prismatic"` (q in m, τ in N).
    pub kind: &'static str,
}

/// A sensor of `summary.json`'s `sensors`.
#[derive(Debug, Serialize)]
pub struct SensorInfo {
    /// Sensor name (e.g. `imu_upper.gyro`, `marker.<name>`, `zero_torque.<joint>`, `encoder.<joint>`).
    pub name: String,
    /// `gyroscope`, `accelerometer`, `marker`, `zero-torque`, `encoder` or `torque-sensor`.
    pub kind: &'static str,
    /// Rows per reading (3 or 1).
    pub dim: usize,
    /// Unit of the reading and of its innovation: `rad/s`, `m/s^2`, `m`, `N m`, `N`, `rad`.
    pub unit: &'static str,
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

/// The joints of a setup with their kinds.
#[must_use]
pub fn joint_infos(built: &kinefuse_config::Built) -> Vec<JointInfo> {
    let model = &built.setup.model;
    let prismatic = |j: usize| matches!(model.joints.get(j + 1), Some(kinefuse_model::JointModel::Prismatic { .. }));
    built
        .joint_names
        .iter()
        .enumerate()
        .map(|(j, name)| JointInfo { name: name.clone(), kind: if prismatic(j) { "prismatic" } else { "revolute" } })
        .collect()
}

/// The sensors of a setup with their kinds and units.
#[must_use]
pub fn sensor_infos(setup: &kinefuse_estimator::FilterSetup) -> Vec<SensorInfo> {
    use kinefuse_estimator::SensorKind;
    let prismatic =
        |j: usize| matches!(setup.model.joints.get(j + 1), Some(kinefuse_model::JointModel::Prismatic { .. }));
    setup
        .sensors
        .iter()
        .map(|s| {
            let (kind, unit) = match s.kind {
                SensorKind::Gyroscope { .. } => ("gyroscope", "rad/s"),
                SensorKind::Accelerometer { .. } => ("accelerometer", "m/s^2"),
                SensorKind::Marker { .. } => ("marker", "m"),
                SensorKind::ZeroTorque { joint, .. } => ("zero-torque", if prismatic(joint) { "N" } else { "N m" }),
                SensorKind::Encoder { joint } => ("encoder", if prismatic(joint) { "m" } else { "rad" }),
                SensorKind::TorqueSensor { joint, .. } => ("torque-sensor", if prismatic(joint) { "N" } else { "N m" }),
            };
            SensorInfo { name: s.name.clone(), kind, dim: s.kind.dim(), unit }
        })
        .collect()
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
                    q_offset_removed_deg: m.q_offset_removed_deg.get(j).copied().flatten(),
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
        motion_init: o.motion_init.clone(),
        registration_excitation: o.excitation.clone(),
        max_q_rmsd_deg: max(&|j| j.q_deg),
        max_tau_rmsd_nm: max(&|j| j.tau_nm),
        smoothed: r.filtered.is_some(),
        rmsd,
        filter_rmsd: o.filter_rmsd.as_ref().map(table),
        augmented,
        torque_noise_scale: r.torque_noise_scale.clone(),
        velocity_noise_scale: r.velocity_noise_scale.clone(),
        kinefuse_version: env!("CARGO_PKG_VERSION"),
        truth: o
            .inputs
            .truth
            .iter()
            .map(|f| {
                std::path::absolute(&f.table.source).unwrap_or_else(|_| f.table.source.clone()).display().to_string()
            })
            .collect(),
        joints: joint_infos(&o.built),
        sensors: sensor_infos(&o.built.setup),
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

/// The `innovations.csv` table (see the module docs), `None` unless the run recorded innovations.
#[must_use]
pub fn innovations_table(o: &Outcome, path: &Path) -> Option<Table> {
    let steps = o.result.innovations.as_ref()?;
    let sensors = &o.built.setup.sensors;
    let mut names = vec!["time_s".to_string()];
    let mut columns = vec![o.result.t_s.clone()];
    // Column index of each sensor's first column.
    let mut first = Vec::with_capacity(sensors.len());
    for s in sensors {
        first.push(names.len());
        let d = s.kind.dim().min(3);
        let axes: &[&str] = if d == 1 { &[""] } else { &["_x", "_y", "_z"][..d] };
        for prefix in ["nu", "sd_nu"] {
            names.extend(axes.iter().map(|a| format!("{prefix}_{}{a}", s.name)));
        }
        names.push(format!("nis_{}", s.name));
        names.push(format!("gated_{}", s.name));
    }
    columns.resize(names.len(), vec![f64::NAN; steps.len()]);
    for (k, blocks) in steps.iter().enumerate() {
        for b in blocks {
            let (Some(&c), Some(s)) = (first.get(b.sensor), sensors.get(b.sensor)) else { continue };
            let d = s.kind.dim().min(3).min(b.dim);
            for i in 0..d {
                columns[c + i][k] = b.nu[i];
                columns[c + d + i][k] = b.sd[i];
            }
            columns[c + 2 * d][k] = b.nis;
            columns[c + 2 * d + 1][k] = f64::from(u8::from(b.gated));
        }
    }
    Some(Table { names, columns, source: path.to_path_buf() })
}

/// Writes `states.csv`, `states.mot`, `tau.sto` and `summary.json` into `dir` (created if needed), and
/// `innovations.csv` when the run recorded innovations.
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
    let innovations = dir.join("innovations.csv");
    if let Some(t) = innovations_table(o, &innovations) {
        kinefuse_io::write_csv_table(&innovations, &t)?;
    }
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
