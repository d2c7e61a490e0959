//! `kinefuse convert <in> <out>`: file conversions chosen by the two extensions.
//!
//! | in | out | what |
//! |---|---|---|
//! | `.c3d` | `.trc` | the 3D points (units from `POINT:UNITS`, invalid points → empty cells) |
//! | `.trc` | `.trc` | a copy, e.g. to change the units with `--units mm` |
//! | `.trc` | `.c3d` | float C3D in mm |
//! | `.txt` (Xsens MT Manager export) | `.csv` | the wide IMU CSV (`time_s,<imu>_gx,…,<imu>_az`) |
//! | `.sto` (OpenSense `*gyro*.sto`, its `*accel*.sto` beside it) | `.csv` | the wide IMU CSV |

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, ValueEnum};
use kinefuse_io::MarkerTrial;

/// Arguments of `kinefuse convert`.
#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// Input file: .c3d, .trc, .txt (Xsens MT Manager export) or .sto (OpenSense `*gyro*.sto`).
    pub input: PathBuf,
    /// Output file: .trc, .c3d or .csv (wide IMU CSV).
    pub output: PathBuf,
    /// Length unit of a TRC output (default m).
    #[arg(long, value_enum)]
    pub units: Option<LengthUnit>,
    /// Name of the IMU of an MT Manager export in the CSV columns (default: the input file stem).
    #[arg(long, value_name = "NAME")]
    pub imu_name: Option<String>,
    /// The accelerometer .sto of an OpenSense input (default: the gyro file name with `gyro` → `accel`).
    #[arg(long, value_name = "accel.sto")]
    pub accel: Option<PathBuf>,
}

/// Length unit of a TRC file.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LengthUnit {
    /// Millimetres.
    Mm,
    /// Metres.
    M,
}

impl LengthUnit {
    fn per_metre(self) -> f64 {
        match self {
            LengthUnit::Mm => 1e3,
            LengthUnit::M => 1.0,
        }
    }

    fn text(self) -> &'static str {
        match self {
            LengthUnit::Mm => "mm",
            LengthUnit::M => "m",
        }
    }
}

const SUPPORTED: &str = ".c3d → .trc, .trc → .trc, .trc → .c3d, .txt (MT Manager) → .csv, .sto (OpenSense gyro) → .csv";

fn ext(p: &Path) -> String {
    p.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase()
}

/// Runs the conversion; returns a one-line summary.
pub fn run(a: &ConvertArgs) -> Result<String> {
    let (i, o) = (ext(&a.input), ext(&a.output));
    if a.units.is_some() && o != "trc" {
        bail!("--units applies to a TRC output only (the output is `.{o}`)");
    }
    if a.imu_name.is_some() && i != "txt" {
        bail!("--imu-name applies to an MT Manager (.txt) input only");
    }
    if a.accel.is_some() && i != "sto" {
        bail!("--accel applies to an OpenSense .sto input only");
    }
    if same_file(&a.input, &a.output) {
        bail!("{}: input and output are the same file", a.input.display());
    }
    match (i.as_str(), o.as_str()) {
        ("c3d" | "trc", "trc" | "c3d") => {
            let trial =
                if i == "c3d" { kinefuse_io::c3d::read_c3d(&a.input)? } else { kinefuse_io::read_trc(&a.input)? };
            if o == "trc" {
                let unit = a.units.unwrap_or(LengthUnit::M);
                write_trc_in(&a.output, &trial, unit)?;
            } else {
                kinefuse_io::c3d::write_c3d(&a.output, &trial)?;
            }
            Ok(format!(
                "{} frames × {} markers at {} Hz: {} -> {}",
                trial.n_frames(),
                trial.marker_names.len(),
                trial.data_rate_hz,
                a.input.display(),
                a.output.display()
            ))
        }
        ("txt", "csv") => {
            let rec = kinefuse_io::mtmanager::read_mtmanager_imu(&a.input, a.imu_name.as_deref())?;
            kinefuse_io::write_imu_csv(&a.output, &rec)?;
            Ok(imu_summary(&rec, a))
        }
        ("sto", "csv") => {
            let accel = match &a.accel {
                Some(p) => p.clone(),
                None => {
                    let name = a.input.file_name().and_then(|n| n.to_str()).unwrap_or("");
                    if !name.contains("gyro") {
                        bail!(
                            "{}: an OpenSense IMU input must be the gyroscope file (`*gyro*.sto`, its `*accel*.sto` \
                             beside it) or name the accelerometer file with --accel",
                            a.input.display()
                        );
                    }
                    a.input.with_file_name(name.replacen("gyro", "accel", 1))
                }
            };
            let rec = kinefuse_io::read_opensense_imu(&a.input, &accel)?;
            kinefuse_io::write_imu_csv(&a.output, &rec)?;
            Ok(imu_summary(&rec, a))
        }
        _ => bail!(
            "cannot convert `.{i}` to `.{o}` ({} -> {}); supported: {SUPPORTED}",
            a.input.display(),
            a.output.display()
        ),
    }
}

fn imu_summary(rec: &kinefuse_io::ImuRecording, a: &ConvertArgs) -> String {
    format!(
        "{} samples of IMU(s) {}: {} -> {}",
        rec.n_samples(),
        rec.names().join(", "),
        a.input.display(),
        a.output.display()
    )
}

fn same_file(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(x), Ok(y)) => x == y,
        _ => false,
    }
}

/// Writes a TRC in `unit`: [`kinefuse_io::write_trc`] of the scaled positions, then the header's
/// `Units` value is set.
fn write_trc_in(path: &Path, trial: &MarkerTrial, unit: LengthUnit) -> Result<()> {
    if unit == LengthUnit::M {
        return Ok(kinefuse_io::write_trc(path, trial)?);
    }
    let k = unit.per_metre();
    let mut scaled = trial.clone();
    for row in &mut scaled.positions_m {
        for p in row.iter_mut() {
            *p = p.map(|c| c * k);
        }
    }
    kinefuse_io::write_trc(path, &scaled)?;
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: reading back", path.display()))?;
    let mut lines: Vec<String> = text.split('\n').map(str::to_string).collect();
    let keys: Vec<&str> = lines.get(1).map(|l| l.split('\t').collect()).unwrap_or_default();
    let Some(j) = keys.iter().position(|key| key.trim() == "Units") else {
        bail!("{}: the TRC writer wrote no `Units` header entry", path.display());
    };
    if let Some(values) = lines.get_mut(2) {
        let mut v: Vec<String> = values.split('\t').map(str::to_string).collect();
        if let Some(slot) = v.get_mut(j) {
            *slot = unit.text().to_string();
        }
        *values = v.join("\t");
    }
    std::fs::write(path, lines.join("\n")).with_context(|| format!("{}: cannot write file", path.display()))?;
    Ok(())
}
