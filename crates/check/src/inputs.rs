//! Reading the data a config names (or the command line gives) with the project's loaders, turning every
//! failure into a finding instead of stopping.

use std::path::{Path, PathBuf};

use kinefuse_batch::inputs::{Overrides, TruthFile};
use kinefuse_config::Config;
use kinefuse_io::{ImuRecording, MarkerTrial, Table};

use crate::report::{Finding, Report, Severity, display_path};
use crate::series::Rows;

/// The six wide-CSV columns of an IMU, in reader order.
pub(crate) const IMU_SUFFIXES: [&str; 6] = ["gx", "gy", "gz", "ax", "ay", "az"];

/// Streams whose data is not read: a live pipeline source (devices, a mocap server), or a stream the
/// pipeline does not have.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Skip {
    /// IMU samples.
    pub imu: bool,
    /// Marker frames.
    pub markers: bool,
}

/// An IMU recording and how to name its rows.
#[derive(Debug)]
pub(crate) struct ImuData {
    /// The file (the gyroscope `.sto` for an OpenSense pair).
    pub path: PathBuf,
    /// The configured IMUs that could be read (all six channels present).
    pub rec: ImuRecording,
    /// Wide CSV (line numbers known) or `.sto`.
    pub csv: bool,
}

impl ImuData {
    pub fn rows(&self) -> Rows<'static> {
        if self.csv { Rows::Csv } else { Rows::Plain }
    }
}

/// Everything that could be read.
#[derive(Debug, Default)]
pub(crate) struct Loaded {
    pub imu: Option<ImuData>,
    pub markers: Option<MarkerTrial>,
    pub encoders: Option<Table>,
    pub truth: Vec<TruthFile>,
}

fn read_failed(report: &mut Report, what: &str, path: &Path, e: impl std::fmt::Display) {
    // The loaders' messages start with the path, which is the finding's place already.
    let full = e.to_string();
    let e = match full.strip_prefix(&path.display().to_string()).and_then(|r| r.strip_prefix(':')) {
        Some(r) => match r.split_once(':') {
            Some((line, rest)) if !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit()) => {
                format!("line {line}:{rest}")
            }
            _ => r.trim_start().to_string(),
        },
        None => full.clone(),
    };
    report.push(
        Finding::new(Severity::Error, "read", display_path(path), format!("cannot read the {what}: {e}"))
            .symptom("no estimates: `kinefuse estimate` (and the live replay) stop with this error")
            .fix("fix the file or the path (relative paths in a config resolve against the config's folder)"),
    );
}

/// Reads every input of `cfg` (command-line `ov` first, as `kinefuse estimate` does).
pub(crate) fn load(report: &mut Report, cfg: &Config, ov: &Overrides, skip: Skip) -> Loaded {
    Loaded {
        imu: if skip.imu { None } else { load_imu(report, cfg, ov) },
        markers: if skip.markers { None } else { load_markers(report, cfg, ov) },
        encoders: load_encoders(report, cfg, ov),
        truth: load_truth(report, cfg, ov),
    }
}

fn load_imu(report: &mut Report, cfg: &Config, ov: &Overrides) -> Option<ImuData> {
    let d = &cfg.data;
    let (path, accel) = match (&ov.imu, &d.imu, &d.imu_gyro_sto) {
        (Some(p), _, _) => (p.clone(), None),
        (None, Some(p), _) => (cfg.resolve(p), None),
        (None, None, Some(g)) => (cfg.resolve(g), d.imu_accel_sto.as_ref().map(|a| cfg.resolve(a))),
        (None, None, None) => {
            report.push(
                Finding::new(
                    Severity::Error,
                    "no-imu-data",
                    display_path(&cfg.source),
                    "no IMU file: [data] has no `imu` (or `imu-gyro-sto`) and none was given",
                )
                .symptom("no estimates: `kinefuse estimate` stops with \"no IMU data\"")
                .fix("set [data] imu = \"…/imu.csv\", or pass the IMU file: `kinefuse check <config> imu.csv`"),
            );
            return None;
        }
    };
    let csv = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let rec = if csv {
        let table = match kinefuse_io::read_csv_table(&path) {
            Ok(t) => t,
            Err(e) => {
                read_failed(report, "IMU file", &path, e);
                return None;
            }
        };
        imu_from_csv(report, cfg, &path, &table)?
    } else {
        match kinefuse_batch::inputs::read_imu(&path, accel.as_deref()) {
            Ok(r) => {
                for imu in &cfg.imus {
                    if r.imu(&imu.name).is_none() {
                        missing_imu(report, &path, &imu.name, &r.names());
                    }
                }
                r
            }
            Err(e) => {
                read_failed(report, "IMU file", &path, e);
                return None;
            }
        }
    };
    report.input("imu", format!("{} ({} IMUs, {} samples)", display_path(&path), rec.imus.len(), rec.n_samples()));
    if rec.n_samples() < 2 {
        report.push(
            Finding::new(
                Severity::Error,
                "no-samples",
                display_path(&path),
                format!("{} sample{} of data", rec.n_samples(), if rec.n_samples() == 1 { "" } else { "s" }),
            )
            .symptom("no estimates (nothing to step on)")
            .fix("check the export: the file has a header but (almost) no rows"),
        );
        return None;
    }
    missing_samples(report, &path, &rec);
    Some(ImuData { path, rec, csv })
}

/// IMUs whose readings are mostly or entirely missing (empty fields, NaN).
fn missing_samples(report: &mut Report, path: &Path, rec: &ImuRecording) {
    let n = rec.n_samples();
    for ch in &rec.imus {
        let bad =
            (0..n).filter(|&i| !(ch.gyro_radps[i].iter().chain(&ch.accel_mps2[i]).all(|x| x.is_finite()))).count();
        let place = format!("{}, IMU '{}'", display_path(path), ch.name);
        if bad == n {
            report.push(
                Finding::new(Severity::Error, "imu-empty", place, "no sample has all six readings (every row has an empty or NaN field)")
                    .symptom("that IMU never enters the filter: its segment is estimated from the dynamics and the other sensors alone")
                    .fix("check the columns of this IMU in the export"),
            );
        } else if 2 * bad > n {
            report.push(
                Finding::new(
                    Severity::Warning,
                    "imu-empty",
                    place,
                    format!(
                        "{:.0} % of the samples miss a reading (empty or NaN field)",
                        100.0 * bad as f64 / n as f64
                    ),
                )
                .symptom("the IMU's rows are dropped wherever a reading is missing: its segment drifts there")
                .fix("check the device's connection / the export"),
            );
        }
    }
}

fn missing_imu(report: &mut Report, path: &Path, name: &str, available: &[&str]) {
    report.push(
        Finding::new(
            Severity::Error,
            "imu-missing",
            format!("{}, [[imu]] '{name}'", display_path(path)),
            format!("the file has no IMU '{name}' (its IMUs: {})", available.join(", ")),
        )
        .symptom("no estimates: `kinefuse estimate` stops with \"no IMU '…' (the config's [[imu]] name)\"")
        .fix("make the [[imu]] name equal the file's column prefix (`<name>_gx`) or .sto label"),
    );
}

/// The wide CSV's IMUs: every IMU of the file (found by its `_gx` column) and every configured one must
/// have all six columns (the reader refuses the file otherwise); returns the configured, complete IMUs.
fn imu_from_csv(report: &mut Report, cfg: &Config, path: &Path, table: &Table) -> Option<ImuRecording> {
    let in_file: Vec<&str> =
        table.names.iter().filter_map(|n| n.strip_suffix("_gx")).filter(|n| !n.is_empty()).collect();
    let configured: Vec<&str> = cfg.imus.iter().map(|i| i.name.as_str()).collect();
    let time = match table.time() {
        Ok(t) => t.to_vec(),
        Err(e) => {
            read_failed(report, "IMU file", path, e);
            return None;
        }
    };
    let mut names = vec!["time_s".to_string()];
    let mut columns = vec![time];
    let mut seen: Vec<&str> = Vec::new();
    for name in configured.iter().chain(&in_file) {
        if seen.contains(name) {
            continue;
        }
        seen.push(name);
        let cols: Vec<String> = IMU_SUFFIXES.iter().map(|s| format!("{name}_{s}")).collect();
        let missing: Vec<&String> = cols.iter().filter(|c| table.column(c).is_none()).collect();
        let used = configured.contains(name);
        if missing.len() == cols.len() {
            missing_imu(report, path, name, &in_file);
            continue;
        }
        if !missing.is_empty() {
            let list: Vec<&str> = missing.iter().map(|s| s.as_str()).collect();
            report.push(
                Finding::new(
                    Severity::Error,
                    "imu-column-missing",
                    format!("{}, IMU '{name}'", display_path(path)),
                    format!("missing column{} {}{}", if list.len() == 1 { "" } else { "s" }, list.join(", "),
                        if used { "" } else { " (an IMU the config does not use, but the reader needs all six columns of every `<imu>_gx` it finds)" }),
                )
                .symptom("no estimates: the IMU file cannot be read (\"missing column …\")")
                .fix(format!("write all six columns {name}_gx, _gy, _gz (rad/s) and {name}_ax, _ay, _az (m/s²); a missing sample is an empty field")),
            );
            continue;
        }
        if used {
            for c in cols {
                columns.push(table.column(&c).map(<[f64]>::to_vec).unwrap_or_default());
                names.push(c);
            }
        }
    }
    let sub = Table::from_columns(names, columns, path).ok()?;
    kinefuse_io::imu_recording_from_table(&sub).ok()
}

fn load_markers(report: &mut Report, cfg: &Config, ov: &Overrides) -> Option<MarkerTrial> {
    let path = match (&ov.markers, &cfg.data.markers) {
        (Some(p), _) => p.clone(),
        (None, Some(p)) => cfg.resolve(p),
        (None, None) => {
            if cfg.markers.is_some() {
                report.push(
                    Finding::new(Severity::Warning, "no-marker-data", display_path(&cfg.source), "[markers] is configured but no marker file is named ([data] markers) or given")
                        .symptom("the run is IMU-only: the marker rows never enter the filter, so nothing corrects the drift of the unobservable directions")
                        .fix("set [data] markers = \"…/markers.trc\" or pass the TRC: `kinefuse check <config> markers.trc`"),
                );
            }
            return None;
        }
    };
    if cfg.markers.is_none() {
        report.push(
            Finding::new(Severity::Error, "markers-unused", display_path(&path), "a marker file is given but the config has no [markers] section (noise, names)")
                .symptom("no estimates: `kinefuse estimate` stops (\"marker data given but the config has no [markers] section\")")
                .fix("add a [markers] section, or leave the marker file out"),
        );
        return None;
    }
    let c3d = path.extension().is_some_and(|e| e.eq_ignore_ascii_case("c3d"));
    let read = if c3d { kinefuse_io::c3d::read_c3d(&path) } else { kinefuse_io::read_trc(&path) };
    match read {
        Ok(t) => {
            report.input(
                "markers",
                format!("{} ({} markers, {} frames)", display_path(&path), t.marker_names.len(), t.n_frames()),
            );
            Some(t)
        }
        Err(e) => {
            read_failed(report, "marker file", &path, e);
            None
        }
    }
}

fn load_encoders(report: &mut Report, cfg: &Config, ov: &Overrides) -> Option<Table> {
    let needs = !cfg.encoders.is_empty() || !cfg.torque_sensors.is_empty();
    let path = match (&ov.encoders, &cfg.data.encoders) {
        (Some(p), _) => p.clone(),
        (None, Some(p)) if needs => cfg.resolve(p),
        _ if needs => {
            report.push(
                Finding::new(
                    Severity::Error,
                    "no-encoder-data",
                    display_path(&cfg.source),
                    "[[encoder]] / [[torque-sensor]] entries but no encoders file ([data] encoders) is named or given",
                )
                .symptom("no estimates: `kinefuse estimate` stops (\"configured but no encoders file\")")
                .fix("set [data] encoders = \"…/encoders.csv\" or pass it with --encoders"),
            );
            return None;
        }
        _ => return None,
    };
    let table = match kinefuse_io::read_csv_table(&path) {
        Ok(t) => t,
        Err(e) => {
            read_failed(report, "encoders file", &path, e);
            return None;
        }
    };
    for s in cfg.encoders.iter().chain(&cfg.torque_sensors) {
        if table.column(&s.column).is_none() {
            report.push(
                Finding::new(
                    Severity::Error,
                    "encoder-column-missing",
                    format!("{}, column {}", display_path(&path), s.column),
                    format!(
                        "no column '{}' for joint '{}' (the file has: {})",
                        s.column,
                        s.joint,
                        table.names.join(", ")
                    ),
                )
                .symptom("no estimates: `kinefuse estimate` stops with \"missing column\"")
                .fix("set the entry's `column` to a column of the encoders file"),
            );
        }
    }
    report
        .input("encoders", format!("{} ({} columns, {} rows)", display_path(&path), table.n_columns(), table.n_rows()));
    Some(table)
}

fn load_truth(report: &mut Report, cfg: &Config, ov: &Overrides) -> Vec<TruthFile> {
    let paths: Vec<PathBuf> =
        if ov.truth.is_empty() { cfg.data.truth.iter().map(|p| cfg.resolve(p)).collect() } else { ov.truth.clone() };
    let mut out = Vec::new();
    for p in paths {
        match kinefuse_batch::inputs::read_truth(&p) {
            Ok(t) => {
                let deg = if t.in_degrees { ", inDegrees=yes" } else { "" };
                report.input(
                    "truth",
                    format!("{} ({} columns, {} rows{deg})", display_path(&p), t.table.n_columns(), t.table.n_rows()),
                );
                out.push(t);
            }
            Err(e) => read_failed(report, "reference file", &p, e),
        }
    }
    out
}
