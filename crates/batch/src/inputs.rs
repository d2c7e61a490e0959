//! Reading the recorded inputs a config (or the command line) names.

use std::path::{Path, PathBuf};

use kinefuse_config::Config;
use kinefuse_io::{ImuRecording, MarkerTrial, Table};

use crate::BatchError;

/// Paths given on the command line; each replaces the config's `[data]` entry.
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    /// IMU file: a wide CSV, or an OpenSense `*gyro*.sto` (its `*accel*.sto` sibling is found by name).
    pub imu: Option<PathBuf>,
    /// Marker TRC.
    pub markers: Option<PathBuf>,
    /// Encoders CSV.
    pub encoders: Option<PathBuf>,
    /// Reference files (replace the config's list when non-empty).
    pub truth: Vec<PathBuf>,
}

/// One reference file.
#[derive(Clone, Debug)]
pub struct TruthFile {
    /// Table (time + columns).
    pub table: Table,
    /// OpenSim `inDegrees=yes`: rotational columns are in degrees.
    pub in_degrees: bool,
}

/// Everything read.
#[derive(Clone, Debug)]
pub struct Inputs {
    /// IMU samples.
    pub imu: ImuRecording,
    /// Where the IMU data came from.
    pub imu_path: PathBuf,
    /// Marker trajectories.
    pub markers: Option<MarkerTrial>,
    /// Encoder / torque-sensor table.
    pub encoders: Option<Table>,
    /// Reference files.
    pub truth: Vec<TruthFile>,
    /// Things the user should know about where the data came from.
    pub warnings: Vec<String>,
}

/// Reads an IMU file by its kind (`.csv` wide table, `.sto` OpenSense pair).
pub fn read_imu(path: &Path, accel_sto: Option<&Path>) -> Result<ImuRecording, BatchError> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "csv" => Ok(kinefuse_io::read_imu_csv(path)?),
        "sto" => {
            let accel = match accel_sto {
                Some(a) => a.to_path_buf(),
                None => {
                    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
                    if !name.contains("gyro") {
                        return Err(BatchError::Data(format!(
                            "{}: an OpenSense IMU input must be the gyroscope file (`*gyro*.sto`); its `*accel*.sto` sibling is found by name",
                            path.display()
                        )));
                    }
                    path.with_file_name(name.replacen("gyro", "accel", 1))
                }
            };
            Ok(kinefuse_io::read_opensense_imu(path, &accel)?)
        }
        _ => Err(BatchError::Data(format!(
            "{}: unknown IMU file type (expected .csv, or an OpenSense gyro .sto)",
            path.display()
        ))),
    }
}

/// Reads a reference file (`.mot`/`.sto` OpenSim storage, or CSV).
pub fn read_truth(path: &Path) -> Result<TruthFile, BatchError> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if ext == "mot" || ext == "sto" {
        let s = kinefuse_io::read_sto(path)?;
        Ok(TruthFile { table: s.table, in_degrees: s.in_degrees })
    } else {
        Ok(TruthFile { table: kinefuse_io::read_csv_table(path)?, in_degrees: false })
    }
}

/// Reads the inputs of `cfg`, with `ov` taking precedence.
pub fn load(cfg: &Config, ov: &Overrides) -> Result<Inputs, BatchError> {
    let d = &cfg.data;
    let (imu, imu_path) = match (&ov.imu, &d.imu, &d.imu_gyro_sto) {
        (Some(p), _, _) => (read_imu(p, None)?, p.clone()),
        (None, Some(p), _) => {
            let p = cfg.resolve(p);
            (read_imu(&p, None)?, p)
        }
        (None, None, Some(g)) => {
            let g = cfg.resolve(g);
            let a = d.imu_accel_sto.as_ref().map(|a| cfg.resolve(a));
            (read_imu(&g, a.as_deref())?, g)
        }
        (None, None, None) => {
            return Err(BatchError::Data(format!(
                "{}: no IMU data: give --imu or set [data] imu (or imu-gyro-sto + imu-accel-sto)",
                cfg.source.display()
            )));
        }
    };
    let markers = match (&ov.markers, &d.markers, &cfg.markers) {
        (Some(p), _, _) => Some(kinefuse_io::read_trc(p)?),
        (None, Some(p), Some(_)) => Some(kinefuse_io::read_trc(&cfg.resolve(p))?),
        (None, Some(_), None) => {
            return Err(BatchError::Data(format!(
                "{}: [data] markers is set but the config has no [markers] section (noise, names)",
                cfg.source.display()
            )));
        }
        _ => None,
    };
    if markers.is_some() && cfg.markers.is_none() {
        return Err(BatchError::Data(format!(
            "{}: marker data given but the config has no [markers] section (noise, names)",
            cfg.source.display()
        )));
    }
    let needs_encoders = !cfg.encoders.is_empty() || !cfg.torque_sensors.is_empty();
    let encoders = match (&ov.encoders, &d.encoders) {
        (Some(p), _) => Some(kinefuse_io::read_csv_table(p)?),
        (None, Some(p)) if needs_encoders => Some(kinefuse_io::read_csv_table(&cfg.resolve(p))?),
        _ => None,
    };
    if needs_encoders && encoders.is_none() {
        return Err(BatchError::Data(format!(
            "{}: [[encoder]]/[[torque-sensor]] configured but no encoders file (--encoders or [data] encoders)",
            cfg.source.display()
        )));
    }
    let truth_paths: Vec<PathBuf> =
        if ov.truth.is_empty() { d.truth.iter().map(|p| cfg.resolve(p)).collect() } else { ov.truth.clone() };
    let truth = truth_paths.iter().map(|p| read_truth(p)).collect::<Result<Vec<_>, _>>()?;
    // An IMU file from the command line beside another stream still taken from the config's [data], in a
    // different folder, is most likely another trial's: fused (or scored) against this IMU it would be
    // silently wrong.
    let mut warnings = Vec::new();
    if let Some(imu_file) = &ov.imu {
        // Canonical (the files were just read): `config/tcma/../../data/x` and `data/x` are one folder.
        let folder = |p: &Path| {
            p.canonicalize().or_else(|_| std::path::absolute(p)).ok().and_then(|a| a.parent().map(Path::to_path_buf))
        };
        let mut from_config: Vec<(&str, PathBuf)> = Vec::new();
        if ov.markers.is_none()
            && markers.is_some()
            && let Some(p) = &d.markers
        {
            from_config.push(("markers", cfg.resolve(p)));
        }
        if ov.encoders.is_none()
            && encoders.is_some()
            && let Some(p) = &d.encoders
        {
            from_config.push(("encoders", cfg.resolve(p)));
        }
        if ov.truth.is_empty() {
            from_config.extend(d.truth.iter().map(|p| ("truth", cfg.resolve(p))));
        }
        for (what, p) in from_config {
            if folder(&p) != folder(imu_file) {
                warnings.push(format!(
                    "the {what} file {} comes from the config's [data], but the IMU file is {}: another trial? Give --{what} to choose",
                    p.display(),
                    imu_file.display()
                ));
            }
        }
    }
    Ok(Inputs { imu, imu_path, markers, encoders, truth, warnings })
}
