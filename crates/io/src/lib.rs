//! Readers and writers for the recorded data files used by kinefuse.
//!
//! | format | read | write | Rust type |
//! |---|---|---|---|
//! | CSV table (header row, `,`) | [`read_csv_table`] | [`write_csv_table`], row by row [`CsvRowWriter`] | [`Table`] |
//! | wide IMU CSV (`imu.csv`) | [`read_imu_csv`] | [`write_imu_csv`] | [`ImuRecording`] |
//! | OpenSim `.mot` / `.sto` of numbers | [`read_sto`] | [`write_mot`], row by row [`MotRowWriter`] | [`Storage`] |
//! | OpenSense `Vec3` `.sto` (`imu_gyro.sto`, `imu_accel.sto`) | [`read_opensense_vec3_sto`], [`read_opensense_imu`] | - | [`Vec3Table`], [`ImuRecording`] |
//! | OpenSense `Quaternion` `.sto` (`imu_orientations.sto`) | [`read_opensense_quat_sto`] | - | [`QuatTable`] |
//! | OpenSim TRC v4 markers | [`read_trc`] | [`write_trc`] | [`MarkerTrial`] |
//!
//! # Units and conventions
//!
//! * SI units throughout: s, m, rad, rad/s, m/s^2, N m. Marker positions are converted to metres
//!   from the TRC `Units` (`mm`, `cm`, `m`; anything else is an error). `.mot`/`.sto` values are
//!   returned **as stored**: `ik.mot` is in degrees (`inDegrees=yes`, [`Storage::in_degrees`]);
//!   the flag applies to rotational coordinates only, translations stay in metres, so converting
//!   is left to the caller, who knows which columns are angles.
//! * IMU channels are in the sensor frame: `gyro` = angular velocity (rad/s), `accel` = specific
//!   force (m/s^2, reads +9.81 along the sensor axis pointing up at rest). Quaternions are
//!   `[w, x, y, z]`.
//! * Tables are column-major (`columns[j][i]`); marker positions are `[frame][marker]`.
//! * Missing data is `NaN`: an empty field in CSV/TRC/STO, or `nan`/`NaN` text. Writers write
//!   `NaN` as an empty field (CSV, TRC) or `NaN` (`.mot`).
//! * Time columns: [`Table::time`] takes the first of `time_s`, `time`, `t`.
//! * Writers use the shortest decimal form that reads back to the identical `f64`.
//!
//! # Errors
//!
//! Every function returns [`IoError`], which names the file and, where it applies, the 1-based
//! line and the column (`path:line: what was expected, what was found`). Malformed input never
//! panics and is never silently dropped: wrong field counts, non-numbers, a last line cut short
//! (truncated file), row counts that disagree with the header (`nRows`, `NumFrames`) are errors.

pub mod c3d;
mod error;
mod imu;
pub mod mtmanager;
mod sto;
mod stream;
mod table;
mod text;
mod trc;

pub use error::IoError;
pub use imu::{
    ImuChannels, ImuRecording, imu_recording_from_table, imu_recording_to_table, read_imu_csv, read_opensense_imu,
    write_imu_csv,
};
pub use sto::{QuatTable, Storage, Vec3Table, read_opensense_quat_sto, read_opensense_vec3_sto, read_sto, write_mot};
pub use stream::{CsvRowWriter, MotRowWriter};
pub use table::{TIME_COLUMN_NAMES, Table, read_csv_table, write_csv_table};
pub use trc::{MarkerTrial, read_trc, write_trc};

#[cfg(test)]
mod fuzz_tests {
    //! Every prefix and many single-byte corruptions of small valid files: the parsers return Ok
    //! or Err, never panic (in memory, so it stays fast).
    #![allow(clippy::unwrap_used)]
    use std::path::Path;

    const TRC: &str = "PathFileType\t4\t(X/Y/Z)\tx.trc\nDataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\n100\t100\t2\t2\tmm\nFrame#\tTime\tA\t\t\tB\t\t\n\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n\n1\t0\t1\t2\t3\t4\t5\t6\n2\t0.01\t1\t\t3\t4\t5\t6\n";
    const STO: &str =
        "Coordinates\nversion=1\nnRows=2\nnColumns=3\ninDegrees=yes\nendheader\ntime\tq1\tq2\n0\t1\t2\n0.1\t3\t4\n";
    const VEC3: &str = "DataType=Vec3\nendheader\ntime\ta\tb\n0\t1,2,3\t4,5,6\n0.1\t1,2,3\t\n";
    const QUAT: &str = "DataType=Quaternion\nendheader\ntime\ta\n0\t1,0,0,0\n0.1\t1,0,0,0\n";
    const CSV: &str = "time_s,a_gx,a_gy,a_gz,a_ax,a_ay,a_az\n0,1,2,3,4,5,6\n0.1,1,,3,4,5,6\n";

    type Parser = fn(&str) -> bool;

    fn parsers() -> Vec<(&'static str, Parser)> {
        vec![
            (TRC, |s| crate::trc::parse_trc(s, Path::new("f")).is_ok()),
            (STO, |s| crate::sto::parse_sto(s, Path::new("f")).is_ok()),
            (VEC3, |s| crate::sto::parse_vecn_sto::<3>(s, Path::new("f"), "Vec3", "v").is_ok()),
            (QUAT, |s| crate::sto::parse_vecn_sto::<4>(s, Path::new("f"), "Quaternion", "q").is_ok()),
            (CSV, |s| {
                crate::table::parse_csv_table(s, Path::new("f"))
                    .and_then(|t| crate::imu::imu_recording_from_table(&t))
                    .is_ok()
            }),
        ]
    }

    #[test]
    fn no_panic_on_corrupted_input() {
        let junk = ["\t", "\n", ",", "x", "=", "", "\t\t\t", "1e400", "-"];
        for (text, parse) in parsers() {
            assert!(parse(text), "valid input parses:\n{text}");
            for cut in 0..text.len() {
                let _ = parse(&text[..cut]);
            }
            for pos in 0..text.len() {
                for j in junk {
                    let s = format!("{}{j}{}", &text[..pos], &text[pos + 1..]);
                    let _ = parse(&s);
                }
            }
        }
    }
}
