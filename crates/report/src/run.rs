//! Reading a run folder: `states.csv` (required), `summary.json` and `innovations.csv` (optional).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use kinefuse_io::Table;
use serde::Deserialize;

use crate::ReportError;

/// A run folder as read.
#[derive(Clone, Debug)]
pub struct Run {
    /// The folder.
    pub dir: PathBuf,
    /// `states.csv`.
    pub states: States,
    /// `summary.json`, when present (an `estimate` run writes one; a pipeline recording does not).
    pub summary: Option<Summary>,
    /// `innovations.csv`, when present (`estimate --innovations` / `--report`).
    pub innovations: Option<Innovations>,
}

/// The estimates of `states.csv` (SI units: rad or m, rad/s or m/s, N m or N).
#[derive(Clone, Debug)]
pub struct States {
    /// Step times, s.
    pub t_s: Vec<f64>,
    /// Per joint, in state order.
    pub joints: Vec<JointStates>,
    /// Measurement rows per step (`rows` column; NaN when absent).
    pub rows: Vec<f64>,
    /// Step NIS (`nis` column; NaN when absent).
    pub nis: Vec<f64>,
    /// Status bits per step (`status` column; 0 when absent).
    pub status: Vec<u32>,
}

/// One joint's columns of `states.csv`.
#[derive(Clone, Debug)]
pub struct JointStates {
    /// Joint name.
    pub name: String,
    /// `q`, `q̇`, `τ`.
    pub q: Vec<f64>,
    /// Joint speed.
    pub qd: Vec<f64>,
    /// Joint torque (or force).
    pub tau: Vec<f64>,
    /// Standard deviations of the three.
    pub sd_q: Vec<f64>,
    /// Standard deviation of `q̇`.
    pub sd_qd: Vec<f64>,
    /// Standard deviation of `τ`.
    pub sd_tau: Vec<f64>,
}

/// The parts of `summary.json` the report shows (every field optional: older runs lack some).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default)]
pub struct Summary {
    /// Config file.
    pub config: Option<String>,
    /// Its description.
    pub description: Option<String>,
    /// IMU input.
    pub imu: Option<String>,
    /// Warnings of the run.
    pub warnings: Vec<String>,
    /// Filter steps.
    pub steps: Option<u64>,
    /// Estimated span, s.
    pub duration_s: Option<f64>,
    /// Wall time of the filter loop, s.
    pub wall_time_s: Option<f64>,
    /// Duration / wall time.
    pub real_time_factor: Option<f64>,
    /// Mean wall time per step, µs.
    pub mean_step_us: Option<f64>,
    /// Smoothed estimates.
    pub smoothed: Option<bool>,
    /// Steps per status flag.
    pub flags: BTreeMap<String, u64>,
    /// Zero-torque prior tightened from, s.
    pub zero_torque_tightened_from_s: Option<f64>,
    /// RMSD per joint.
    pub rmsd: Vec<RmsdRow>,
    /// RMSD of the filter alone when smoothed.
    pub filter_rmsd: Option<Vec<RmsdRow>>,
    /// Augmented states at the end.
    pub augmented: Vec<Augmented>,
    /// kinefuse version of the run.
    pub kinefuse_version: Option<String>,
    /// Reference files used.
    pub truth: Option<Vec<String>>,
    /// Joints with kinds.
    pub joints: Vec<JointInfo>,
    /// Sensors with kinds and units.
    pub sensors: Vec<SensorInfo>,
}

/// An RMSD row of `summary.json`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default)]
pub struct RmsdRow {
    /// Joint.
    pub joint: String,
    /// Angle RMSD (deg, or m: `q_unit`).
    pub q_deg: Option<f64>,
    /// Torque RMSD (N m, or N: `tau_unit`).
    pub tau_nm: Option<f64>,
    /// Unit of `q_deg`.
    pub q_unit: Option<String>,
    /// Unit of `tau_nm`.
    pub tau_unit: Option<String>,
}

/// An augmented state block of `summary.json`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default)]
pub struct Augmented {
    /// IMU.
    pub imu: String,
    /// Kind label.
    pub kind: String,
    /// Final value.
    pub value: Vec<f64>,
    /// Its standard deviation.
    pub sd: Vec<f64>,
}

/// A joint of `summary.json`'s `joints`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default)]
pub struct JointInfo {
    /// Joint name.
    pub name: String,
    /// `revolute` or `prismatic`.
    pub kind: String,
}

/// A sensor of `summary.json`'s `sensors`.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(default)]
pub struct SensorInfo {
    /// Sensor name.
    pub name: String,
    /// Kind (`gyroscope`, `accelerometer`, `marker`, `zero-torque`, `encoder`, `torque-sensor`).
    pub kind: String,
    /// Rows.
    pub dim: usize,
    /// Unit of reading and innovation.
    pub unit: String,
}

/// `innovations.csv`: per sensor, the prior innovations, their σ, the block NIS and the gate's verdict.
#[derive(Clone, Debug)]
pub struct Innovations {
    /// Step times, s.
    pub t_s: Vec<f64>,
    /// Per sensor, in the file's order.
    pub sensors: Vec<SensorInnovations>,
}

/// One sensor's columns of `innovations.csv` (NaN where the sensor had no rows).
#[derive(Clone, Debug)]
pub struct SensorInnovations {
    /// Sensor name.
    pub name: String,
    /// Kind (from `summary.json`, else from the name).
    pub kind: String,
    /// Unit of the innovation (SI).
    pub unit: String,
    /// Innovation per axis (1 or 3).
    pub nu: Vec<Vec<f64>>,
    /// `√S_ii` per axis.
    pub sd: Vec<Vec<f64>>,
    /// Block NIS.
    pub nis: Vec<f64>,
    /// 1 where gated.
    pub gated: Vec<f64>,
}

impl SensorInnovations {
    /// Rows of one reading.
    #[must_use]
    pub fn dim(&self) -> usize {
        self.nu.len()
    }
}

/// Reads the run folder `dir`. `states.csv` must exist; a missing `summary.json` or `innovations.csv`
/// only leaves their parts out, a malformed one is an error naming it.
pub fn load_run(dir: &Path) -> Result<Run, ReportError> {
    if !dir.is_dir() {
        return Err(ReportError::file(
            dir,
            "not a run folder (expected the directory `kinefuse estimate --out` wrote)",
        ));
    }
    let states_path = dir.join("states.csv");
    if !states_path.is_file() {
        return Err(ReportError::file(
            &states_path,
            "missing: a run folder holds the states.csv `kinefuse estimate` wrote",
        ));
    }
    let states = parse_states(&kinefuse_io::read_csv_table(&states_path)?)?;
    let summary_path = dir.join("summary.json");
    let summary = if summary_path.is_file() { Some(read_summary(&summary_path)?) } else { None };
    let innovations_path = dir.join("innovations.csv");
    let innovations = if innovations_path.is_file() {
        let table = kinefuse_io::read_csv_table(&innovations_path)?;
        Some(parse_innovations(&table, summary.as_ref())?)
    } else {
        None
    };
    Ok(Run { dir: dir.to_path_buf(), states, summary, innovations })
}

/// Parses `summary.json`.
pub fn read_summary(path: &Path) -> Result<Summary, ReportError> {
    let text = std::fs::read_to_string(path).map_err(|e| ReportError::file(path, format!("cannot read: {e}")))?;
    serde_json::from_str(&text).map_err(|e| ReportError::file(path, format!("not a kinefuse summary.json: {e}")))
}

/// The joints and columns of a `states.csv` table (columns after `status` are allowed and ignored).
pub fn parse_states(t: &Table) -> Result<States, ReportError> {
    let path = &t.source;
    if t.names.first().map(String::as_str) != Some("time_s") {
        return Err(ReportError::file(path, "the first column must be `time_s` (a kinefuse states.csv)"));
    }
    // Joint count: the `q_<joint>` columns before the first `qd_` one.
    let n = t.names.iter().skip(1).take_while(|c| c.starts_with("q_") && !c.starts_with("qd_")).count();
    if n == 0 {
        return Err(ReportError::file(path, "no `q_<joint>` columns after `time_s`"));
    }
    let names: Vec<String> = t.names[1..=n].iter().map(|c| c["q_".len()..].to_string()).collect();
    let col = |prefix: &str, block: usize, j: usize| -> Result<Vec<f64>, ReportError> {
        let idx = 1 + block * n + j;
        let want = format!("{prefix}_{}", names[j]);
        match t.names.get(idx) {
            Some(c) if *c == want => Ok(t.columns[idx].clone()),
            found => Err(ReportError::file(
                path,
                format!(
                    "column {} must be `{want}`, found {}",
                    idx + 1,
                    found.map_or("nothing".into(), |c| format!("`{c}`"))
                ),
            )),
        }
    };
    let mut joints = Vec::with_capacity(n);
    for (j, name) in names.iter().enumerate() {
        joints.push(JointStates {
            name: name.clone(),
            q: col("q", 0, j)?,
            qd: col("qd", 1, j)?,
            tau: col("tau", 2, j)?,
            sd_q: col("sd_q", 3, j)?,
            sd_qd: col("sd_qd", 4, j)?,
            sd_tau: col("sd_tau", 5, j)?,
        });
    }
    let rows = t.n_rows();
    let or_nan = |name: &str| t.column(name).map_or_else(|| vec![f64::NAN; rows], <[f64]>::to_vec);
    let status = t.column("status").map_or_else(
        || vec![0; rows],
        |c| c.iter().map(|v| if v.is_finite() && *v >= 0.0 { *v as u32 } else { 0 }).collect(),
    );
    Ok(States { t_s: t.columns[0].clone(), joints, rows: or_nan("rows"), nis: or_nan("nis"), status })
}

/// Kind and unit of a sensor by its name, as `kinefuse-config` names them (for runs without a
/// `sensors` list in their summary).
fn kind_from_name(name: &str) -> (&'static str, &'static str) {
    if name.ends_with(".gyro") {
        ("gyroscope", "rad/s")
    } else if name.ends_with(".accel") {
        ("accelerometer", "m/s^2")
    } else if name.starts_with("marker.") {
        ("marker", "m")
    } else if name.starts_with("zero_torque.") {
        ("zero-torque", "N m")
    } else if name.starts_with("encoder.") {
        ("encoder", "rad")
    } else if name.starts_with("torque.") {
        ("torque-sensor", "N m")
    } else {
        ("sensor", "")
    }
}

/// The sensors of an `innovations.csv` table (found by their `nis_<sensor>` columns).
pub fn parse_innovations(t: &Table, summary: Option<&Summary>) -> Result<Innovations, ReportError> {
    let path = &t.source;
    let time = t.column("time_s").ok_or_else(|| ReportError::file(path, "no `time_s` column"))?.to_vec();
    let mut sensors = Vec::new();
    for c in &t.names {
        let Some(name) = c.strip_prefix("nis_") else { continue };
        let need = |col: String| -> Result<Vec<f64>, ReportError> {
            t.column(&col)
                .map(<[f64]>::to_vec)
                .ok_or_else(|| ReportError::file(path, format!("no `{col}` column for `{c}`")))
        };
        let axes: Vec<&str> =
            if t.column(&format!("nu_{name}_x")).is_some() { vec!["_x", "_y", "_z"] } else { vec![""] };
        let nu = axes.iter().map(|a| need(format!("nu_{name}{a}"))).collect::<Result<Vec<_>, _>>()?;
        let sd = axes.iter().map(|a| need(format!("sd_nu_{name}{a}"))).collect::<Result<Vec<_>, _>>()?;
        let info = summary.and_then(|s| s.sensors.iter().find(|i| i.name == name));
        let (kind, unit) = match info {
            Some(i) => (i.kind.clone(), i.unit.clone()),
            None => {
                let (k, u) = kind_from_name(name);
                (k.to_string(), u.to_string())
            }
        };
        sensors.push(SensorInnovations {
            name: name.to_string(),
            kind,
            unit,
            nu,
            sd,
            nis: need(c.clone())?,
            gated: need(format!("gated_{name}"))?,
        });
    }
    Ok(Innovations { t_s: time, sensors })
}

/// A joint's kind as the report treats it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Angles (shown in degrees), torques in N m.
    Revolute,
    /// Translations in m, forces in N.
    Prismatic,
}

impl Run {
    /// The kind of joint `name`: from `summary.json`'s `joints`, else its RMSD unit, else revolute
    /// (`known` = false).
    #[must_use]
    pub fn joint_kind(&self, name: &str) -> (JointKind, bool) {
        let Some(s) = &self.summary else { return (JointKind::Revolute, false) };
        if let Some(j) = s.joints.iter().find(|j| j.name == name) {
            return (if j.kind == "prismatic" { JointKind::Prismatic } else { JointKind::Revolute }, true);
        }
        match s.rmsd.iter().find(|r| r.joint == name).and_then(|r| r.q_unit.as_deref()) {
            Some("m") => (JointKind::Prismatic, true),
            Some(_) => (JointKind::Revolute, true),
            None => (JointKind::Revolute, false),
        }
    }
}
