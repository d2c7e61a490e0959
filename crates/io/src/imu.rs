//! IMU recordings: the dataset's wide CSV and OpenSense gyro/accelerometer `.sto` pairs.

use std::path::Path;

use crate::IoError;
use crate::sto::parse_vecn_sto;
use crate::table::{Table, read_csv_table, write_csv_table};
use crate::text::read_text;

/// Signals of one IMU, in its sensor frame. `NaN` = sample missing.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImuChannels {
    /// IMU name, e.g. `imu_upper` or `link1_imu`.
    pub name: String,
    /// Angular velocity (rad/s), one per sample.
    pub gyro_radps: Vec<[f64; 3]>,
    /// Specific force (accelerometer reading, m/s^2; +9.81 along "up" at rest), one per sample.
    pub accel_mps2: Vec<[f64; 3]>,
}

/// Several IMUs sampled on one time base.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImuRecording {
    /// Sample times (s).
    pub time_s: Vec<f64>,
    /// The IMUs, in file order.
    pub imus: Vec<ImuChannels>,
}

impl ImuRecording {
    /// Number of samples.
    pub fn n_samples(&self) -> usize {
        self.time_s.len()
    }

    /// The IMU called `name`.
    pub fn imu(&self, name: &str) -> Option<&ImuChannels> {
        self.imus.iter().find(|c| c.name == name)
    }

    /// Names of the IMUs, in order.
    pub fn names(&self) -> Vec<&str> {
        self.imus.iter().map(|c| c.name.as_str()).collect()
    }
}

const SUFFIXES: [&str; 6] = ["gx", "gy", "gz", "ax", "ay", "az"];

/// Reads the dataset's wide IMU CSV (`imu.csv`): `time_s`, then per IMU
/// `<imu>_gx, <imu>_gy, <imu>_gz` (rad/s) and `<imu>_ax, <imu>_ay, <imu>_az` (m/s^2).
/// IMU names are discovered from the `_gx` columns (in file order); each needs all six columns.
/// Other columns are ignored.
pub fn read_imu_csv(path: &Path) -> Result<ImuRecording, IoError> {
    imu_recording_from_table(&read_csv_table(path)?)
}

/// Interprets an already-read table as a wide IMU table (see [`read_imu_csv`]).
pub fn imu_recording_from_table(table: &Table) -> Result<ImuRecording, IoError> {
    let time_s = table.time()?.to_vec();
    let names: Vec<&str> = table.names.iter().filter_map(|n| n.strip_suffix("_gx")).filter(|n| !n.is_empty()).collect();
    if names.is_empty() {
        return Err(IoError::MissingColumn {
            path: table.source.clone(),
            line: Some(1),
            column: "<imu>_gx".to_string(),
            available: table.names.clone(),
        });
    }
    let mut imus = Vec::with_capacity(names.len());
    for name in names {
        let mut cols: Vec<&[f64]> = Vec::with_capacity(6);
        for s in SUFFIXES {
            cols.push(table.require(&format!("{name}_{s}")).map_err(|e| match e {
                IoError::MissingColumn { path, column, available, .. } => {
                    IoError::MissingColumn { path, line: Some(1), column, available }
                }
                other => other,
            })?);
        }
        let get = |c: usize, i: usize| cols.get(c).and_then(|col| col.get(i)).copied().unwrap_or(f64::NAN);
        let n = time_s.len();
        imus.push(ImuChannels {
            name: name.to_string(),
            gyro_radps: (0..n).map(|i| [get(0, i), get(1, i), get(2, i)]).collect(),
            accel_mps2: (0..n).map(|i| [get(3, i), get(4, i), get(5, i)]).collect(),
        });
    }
    Ok(ImuRecording { time_s, imus })
}

/// Converts a recording to the wide table layout of [`read_imu_csv`] (checks lengths).
pub fn imu_recording_to_table(rec: &ImuRecording, path: &Path) -> Result<Table, IoError> {
    let n = rec.time_s.len();
    let mut names = vec!["time_s".to_string()];
    let mut columns = vec![rec.time_s.clone()];
    for imu in &rec.imus {
        if imu.gyro_radps.len() != n || imu.accel_mps2.len() != n {
            return Err(IoError::invalid_input(
                path,
                format!(
                    "IMU `{}` has {} gyro and {} accel samples, expected {n} (one per time)",
                    imu.name,
                    imu.gyro_radps.len(),
                    imu.accel_mps2.len()
                ),
            ));
        }
        if imu.name.is_empty() {
            return Err(IoError::invalid_input(path, "IMU with an empty name"));
        }
        for (k, s) in SUFFIXES.iter().enumerate() {
            names.push(format!("{}_{s}", imu.name));
            let src = if k < 3 { &imu.gyro_radps } else { &imu.accel_mps2 };
            columns.push(src.iter().map(|v| v.get(k % 3).copied().unwrap_or(f64::NAN)).collect());
        }
    }
    Table::from_columns(names, columns, path)
}

/// Writes a recording as the wide IMU CSV read by [`read_imu_csv`].
pub fn write_imu_csv(path: &Path, rec: &ImuRecording) -> Result<(), IoError> {
    let table = imu_recording_to_table(rec, path)?;
    write_csv_table(path, &table)
}

/// Reads an OpenSense gyroscope/accelerometer pair (`imu_gyro.sto`, `imu_accel.sto`). The IMU
/// names are the column labels (e.g. `link1_imu`), in the gyro file's order; both files must have
/// the same labels and the same times (to 1e-9 relative).
pub fn read_opensense_imu(gyro_sto: &Path, accel_sto: &Path) -> Result<ImuRecording, IoError> {
    let g = parse_vecn_sto::<3>(&read_text(gyro_sto)?, gyro_sto, "Vec3", "3 comma-separated numbers `x,y,z`")?;
    let a = parse_vecn_sto::<3>(&read_text(accel_sto)?, accel_sto, "Vec3", "3 comma-separated numbers `x,y,z`")?;
    if g.time_s.len() != a.time_s.len() {
        return Err(IoError::Mismatch {
            path: accel_sto.to_path_buf(),
            line: None,
            message: format!(
                "expected {} rows like the gyro file {}, found {}",
                g.time_s.len(),
                gyro_sto.display(),
                a.time_s.len()
            ),
        });
    }
    for (i, (tg, ta)) in g.time_s.iter().zip(&a.time_s).enumerate() {
        let same = tg == ta || (tg - ta).abs() <= 1e-9 * tg.abs().max(1.0);
        if !same {
            return Err(IoError::Mismatch {
                path: accel_sto.to_path_buf(),
                line: a.row_lines.get(i).copied(),
                message: format!(
                    "expected time {tg} like the gyro file {} (line {}), found {ta}",
                    gyro_sto.display(),
                    g.row_lines.get(i).copied().unwrap_or(0)
                ),
            });
        }
    }
    if let Some(extra) = a.names.iter().find(|n| !g.names.contains(n)) {
        return Err(IoError::MissingColumn {
            path: gyro_sto.to_path_buf(),
            line: None,
            column: extra.clone(),
            available: g.names.clone(),
        });
    }
    let mut imus = Vec::with_capacity(g.names.len());
    for (name, gyro) in g.names.iter().zip(g.data) {
        let accel = a.names.iter().position(|n| n == name).and_then(|j| a.data.get(j)).ok_or_else(|| {
            IoError::MissingColumn {
                path: accel_sto.to_path_buf(),
                line: None,
                column: name.clone(),
                available: a.names.clone(),
            }
        })?;
        imus.push(ImuChannels { name: name.clone(), gyro_radps: gyro, accel_mps2: accel.clone() });
    }
    Ok(ImuRecording { time_s: g.time_s, imus })
}
