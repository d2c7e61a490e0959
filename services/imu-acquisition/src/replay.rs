//! File replay: a recorded IMU file as a [`Source`].

use std::path::{Path, PathBuf};

use kinefuse_io::{ImuRecording, read_imu_csv, read_opensense_imu};
use kinefuse_msgs::{MAX_JOINTS, NAME_LEN, Name};

use crate::Error;
use crate::source::{Epoch, Next, Reading, Source, seconds_to_ns};

/// Reads an IMU recording with kinefuse-io: a wide `.csv` table ([`read_imu_csv`]) or an OpenSense
/// `*gyro*.sto` together with its `*accel*.sto` sibling in the same folder ([`read_opensense_imu`]).
pub fn read_recording(path: &Path) -> Result<ImuRecording, Error> {
    let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
    match ext.as_deref() {
        Some("csv") => Ok(read_imu_csv(path)?),
        Some("sto") => {
            let accel = accel_sibling(path)?;
            Ok(read_opensense_imu(path, &accel)?)
        }
        _ => Err(Error::Recording {
            path: path.to_path_buf(),
            message: "expected a wide IMU table `*.csv` or an OpenSense gyroscope file `*gyro*.sto`".into(),
        }),
    }
}

/// The accelerometer file next to an OpenSense gyroscope file: the last `gyro` of the file name
/// replaced by `accel` (`imu_gyro.sto` → `imu_accel.sto`).
pub fn accel_sibling(gyro_sto: &Path) -> Result<PathBuf, Error> {
    let name = gyro_sto.file_name().and_then(|n| n.to_str()).unwrap_or("");
    match name.rfind("gyro") {
        Some(i) => {
            let sibling = format!("{}accel{}", &name[..i], &name[i + "gyro".len()..]);
            Ok(gyro_sto.with_file_name(sibling))
        }
        None => Err(Error::Recording {
            path: gyro_sto.to_path_buf(),
            message: "an OpenSense replay names the gyroscope file (`*gyro*.sto`); its accelerometer \
                      sibling `*accel*.sto` is found from that name"
                .into(),
        }),
    }
}

/// A recording replayed row by row: each row is one [`Epoch`] (index = row, `time_s` = the file's
/// time value bit for bit, `device_time_ns` = `round(time_s · 1e9)`), with one [`Reading`] per IMU in
/// file order and the values exactly as read (NaN passes through and sets the invalid bits).
#[derive(Debug)]
pub struct ReplaySource {
    path: PathBuf,
    recording: ImuRecording,
    names: Vec<Name>,
    row: usize,
}

impl ReplaySource {
    /// Reads `path` (see [`read_recording`]).
    pub fn open(path: &Path) -> Result<Self, Error> {
        Self::from_recording(read_recording(path)?, path)
    }

    /// Replays an already-read recording (`path` names it in errors and logs). Sensor names must fit
    /// a [`Name`] and every channel must have one value per time.
    pub fn from_recording(recording: ImuRecording, path: &Path) -> Result<Self, Error> {
        let n = recording.time_s.len();
        let mut names = Vec::with_capacity(recording.imus.len());
        for imu in &recording.imus {
            let name = Name::new(&imu.name).ok_or_else(|| Error::Recording {
                path: path.to_path_buf(),
                message: format!("IMU name `{}` is longer than {NAME_LEN} bytes (or contains NUL)", imu.name),
            })?;
            if imu.gyro_radps.len() != n || imu.accel_mps2.len() != n {
                return Err(Error::Recording {
                    path: path.to_path_buf(),
                    message: format!(
                        "IMU `{}` has {} gyro and {} accel samples for {n} times",
                        imu.name,
                        imu.gyro_radps.len(),
                        imu.accel_mps2.len()
                    ),
                });
            }
            names.push(name);
        }
        if names.is_empty() {
            return Err(Error::Recording { path: path.to_path_buf(), message: "the recording has no IMU".into() });
        }
        Ok(Self { path: path.to_path_buf(), recording, names, row: 0 })
    }

    /// The recording being replayed.
    #[must_use]
    pub fn recording(&self) -> &ImuRecording {
        &self.recording
    }

    /// The file.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of rows (epochs).
    #[must_use]
    pub fn rows(&self) -> usize {
        self.recording.time_s.len()
    }
}

impl Source for ReplaySource {
    fn describe(&self) -> String {
        self.path.display().to_string()
    }

    fn is_replay(&self) -> bool {
        true
    }

    fn sensor_count(&self) -> Option<usize> {
        Some(self.names.len())
    }

    fn next_epoch(&mut self, epoch: &mut Epoch) -> Result<Next, Error> {
        let i = self.row;
        let Some(&time_s) = self.recording.time_s.get(i) else { return Ok(Next::End) };
        self.row += 1;
        epoch.index = i as u64;
        epoch.time_s = time_s;
        epoch.device_time_ns = seconds_to_ns(time_s);
        epoch.host_receive_ns = None;
        epoch.replay_time_s = None;
        epoch.readings.clear();
        for (imu, &name) in self.recording.imus.iter().zip(&self.names) {
            let gyro = imu.gyro_radps.get(i).copied().unwrap_or([f64::NAN; 3]);
            let accel = imu.accel_mps2.get(i).copied().unwrap_or([f64::NAN; 3]);
            epoch.readings.push(Reading::new(name, gyro, accel));
        }
        Ok(Next::Epoch)
    }
}

/// An encoders CSV (`time_s` + one column per encoder / torque sensor, e.g. `q1..q6, tau1..tau6`)
/// replayed row by row as [`kinefuse_msgs::JointSample`]s: every non-time column in file order, values
/// exactly as read (NaN = missing), `time_s` bit for bit.
#[derive(Debug)]
pub struct JointReplay {
    path: PathBuf,
    names: Vec<Name>,
    time: Vec<f64>,
    columns: Vec<Vec<f64>>,
    row: usize,
}

impl JointReplay {
    /// Reads `path` ([`kinefuse_io::read_csv_table`]: errors name the file and line).
    pub fn open(path: &Path) -> Result<Self, Error> {
        Self::from_table(kinefuse_io::read_csv_table(path)?, path)
    }

    /// Replays an already-read table. At most [`MAX_JOINTS`] value columns, names fitting a [`Name`].
    pub fn from_table(table: kinefuse_io::Table, path: &Path) -> Result<Self, Error> {
        let time = table.time()?.to_vec();
        // The column `Table::time` picked (the first of its accepted names present).
        let time_col = kinefuse_io::TIME_COLUMN_NAMES.iter().find_map(|n| table.names.iter().position(|c| c == n));
        let mut names = Vec::new();
        let mut columns = Vec::new();
        for (i, (name, col)) in table.names.iter().zip(&table.columns).enumerate() {
            if Some(i) == time_col {
                continue;
            }
            let n = Name::new(name).ok_or_else(|| Error::Recording {
                path: path.to_path_buf(),
                message: format!("column name `{name}` is longer than {NAME_LEN} bytes (or contains NUL)"),
            })?;
            names.push(n);
            columns.push(col.clone());
        }
        if names.is_empty() {
            return Err(Error::Recording {
                path: path.to_path_buf(),
                message: "no joint columns besides the time".into(),
            });
        }
        if names.len() > MAX_JOINTS {
            return Err(Error::Recording {
                path: path.to_path_buf(),
                message: format!("{} joint columns; a JointSample holds at most {MAX_JOINTS}", names.len()),
            });
        }
        Ok(Self { path: path.to_path_buf(), names, time, columns, row: 0 })
    }

    /// The file.
    #[must_use]
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Number of rows.
    #[must_use]
    pub fn rows(&self) -> usize {
        self.time.len()
    }

    /// Column names, in publication order.
    #[must_use]
    pub fn names(&self) -> &[Name] {
        &self.names
    }

    /// Time of the next row (`None` at the end).
    #[must_use]
    pub fn peek_time(&self) -> Option<f64> {
        self.time.get(self.row).copied()
    }

    /// The next row as `(time, values in column order)`; `None` at the end.
    pub fn next_row(&mut self, values: &mut [f64; MAX_JOINTS]) -> Option<f64> {
        let t = self.peek_time()?;
        for (v, c) in values.iter_mut().zip(&self.columns) {
            *v = c.get(self.row).copied().unwrap_or(f64::NAN);
        }
        for v in values.iter_mut().skip(self.columns.len()) {
            *v = f64::NAN;
        }
        self.row += 1;
        Some(t)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn accel_sibling_replaces_the_last_gyro() {
        assert_eq!(accel_sibling(Path::new("/d/imu_gyro.sto")).unwrap(), Path::new("/d/imu_accel.sto"));
        assert_eq!(accel_sibling(Path::new("gyro/x_gyro_1.sto")).unwrap(), Path::new("gyro/x_accel_1.sto"));
        let e = accel_sibling(Path::new("/d/imu_orientations.sto")).unwrap_err().to_string();
        assert!(e.starts_with("/d/imu_orientations.sto: "), "{e}");
    }

    #[test]
    fn unknown_extension_is_an_error_naming_the_file() {
        let e = read_recording(Path::new("/nowhere/imu.c3d")).unwrap_err().to_string();
        assert!(e.starts_with("/nowhere/imu.c3d: "), "{e}");
    }

    #[test]
    fn overlong_names_are_rejected() {
        let rec = ImuRecording {
            time_s: vec![0.0],
            imus: vec![kinefuse_io::ImuChannels {
                name: "x".repeat(NAME_LEN + 1),
                gyro_radps: vec![[0.0; 3]],
                accel_mps2: vec![[0.0; 3]],
            }],
        };
        let e = ReplaySource::from_recording(rec, Path::new("f.csv")).unwrap_err().to_string();
        assert!(e.contains("longer than 32 bytes"), "{e}");
    }

    #[test]
    fn joint_rows_in_column_order() {
        let t = kinefuse_io::Table::from_columns(
            vec!["time_s".into(), "q1".into(), "tau1".into()],
            vec![vec![0.0, 0.01], vec![1.0, f64::NAN], vec![2.0, 3.0]],
            Path::new("e.csv"),
        )
        .unwrap();
        let mut j = JointReplay::from_table(t, Path::new("e.csv")).unwrap();
        assert_eq!(j.names().iter().map(|n| n.as_str()).collect::<Vec<_>>(), ["q1", "tau1"]);
        let mut v = [0.0; MAX_JOINTS];
        assert_eq!(j.next_row(&mut v), Some(0.0));
        assert_eq!(&v[..2], &[1.0, 2.0]);
        assert!(v[2].is_nan());
        assert_eq!(j.peek_time(), Some(0.01));
        assert_eq!(j.next_row(&mut v), Some(0.01));
        assert!(v[0].is_nan() && v[1] == 3.0);
        assert_eq!(j.next_row(&mut v), None);
    }

    #[test]
    fn rows_become_epochs_in_file_order() {
        let rec = ImuRecording {
            time_s: vec![0.1, 0.2],
            imus: ["a", "b"]
                .iter()
                .map(|n| kinefuse_io::ImuChannels {
                    name: n.to_string(),
                    gyro_radps: vec![[1.0, 2.0, 3.0], [f64::NAN; 3]],
                    accel_mps2: vec![[4.0, 5.0, 6.0], [7.0, 8.0, 9.0]],
                })
                .collect(),
        };
        let mut src = ReplaySource::from_recording(rec, Path::new("f.csv")).unwrap();
        let mut e = Epoch::default();
        assert_eq!(src.next_epoch(&mut e).unwrap(), Next::Epoch);
        assert_eq!((e.index, e.time_s, e.device_time_ns, e.readings.len()), (0, 0.1, 100_000_000, 2));
        assert_eq!(e.readings[1].sensor.as_str(), "b");
        assert_eq!(src.next_epoch(&mut e).unwrap(), Next::Epoch);
        assert_eq!(e.index, 1);
        assert_eq!(e.readings[0].status, kinefuse_msgs::imu_status::GYRO_INVALID);
        assert_eq!(src.next_epoch(&mut e).unwrap(), Next::End);
    }
}
