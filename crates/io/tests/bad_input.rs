//! Malformed files: each is reported with the right error kind and line, and nothing panics.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::Path;

use common::{data, temp_dir, write};
use kinefuse_io::*;

const TRC_HEAD: &str = "PathFileType\t4\t(X/Y/Z)\tx.trc\n\
DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n\
100\t100\t2\t2\tm\t100\t1\t2\n\
Frame#\tTime\tA\t\t\tB\t\t\n\
\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n\n";

fn format_line(e: &IoError) -> Option<usize> {
    match e {
        IoError::Format { line, .. } => *line,
        other => panic!("expected a Format error, got {other:?}"),
    }
}

#[test]
fn csv_truncated_file() {
    let dir = temp_dir("csv_trunc");
    let p = write(&dir, "t.csv", "time_s,a,b\n0,1,2\n0.1,3");
    let e = read_csv_table(&p).unwrap_err();
    assert_eq!(format_line(&e), Some(3));
    let s = e.to_string();
    assert!(s.starts_with(&format!("{}:3: ", p.display())), "{s}");
    assert!(s.contains("truncated") && s.contains("expected 3 fields, found 2"), "{s}");
    // A truncated real file.
    let full = std::fs::read_to_string(data("tcma/trials/pendulum_T1/imu.csv")).unwrap();
    let cut = &full[..full.len() / 2];
    let p = write(&dir, "imu.csv", cut);
    let e = read_imu_csv(&p).unwrap_err();
    assert_eq!(format_line(&e), Some(cut.lines().count()));
}

#[test]
fn csv_wrong_column_count() {
    let dir = temp_dir("csv_count");
    let p = write(&dir, "t.csv", "time_s,a,b\n0,1,2\n0.1,3\n0.2,4,5\n");
    let e = read_csv_table(&p).unwrap_err();
    assert_eq!(format_line(&e), Some(3));
    assert!(e.to_string().contains("expected 3 fields, found 2 (no value for column `b`"), "{e}");
    let p = write(&dir, "u.csv", "time_s,a,b\n0,1,2,9\n");
    let e = read_csv_table(&p).unwrap_err();
    assert_eq!(format_line(&e), Some(2));
}

#[test]
fn csv_not_a_number() {
    let dir = temp_dir("csv_nan");
    let p = write(&dir, "t.csv", "time_s,a,b\n0,1,2\n0.1,3,4x\n");
    match read_csv_table(&p).unwrap_err() {
        IoError::Value { line, column, found, .. } => {
            assert_eq!((line, column.as_str(), found.as_str()), (Some(3), "b", "4x"));
        }
        other => panic!("{other:?}"),
    }
    // `nan`, `NaN` and empty are missing values, not errors.
    let p = write(&dir, "u.csv", "time_s,a,b\n0,nan,NaN\n0.1,,4\n");
    let t = read_csv_table(&p).unwrap();
    assert_eq!(t.require("a").unwrap().iter().filter(|v| v.is_nan()).count(), 2);
}

#[test]
fn missing_file_keeps_io_error() {
    let e = read_csv_table(Path::new("/nonexistent/kinefuse/x.csv")).unwrap_err();
    match &e {
        IoError::Io { source, line, .. } => {
            assert_eq!(source.kind(), std::io::ErrorKind::NotFound);
            assert_eq!(*line, None);
        }
        other => panic!("{other:?}"),
    }
    assert!(std::error::Error::source(&e).is_some());
    assert!(e.to_string().starts_with("/nonexistent/kinefuse/x.csv: cannot read file"));
    assert!(read_trc(Path::new("/nonexistent/x.trc")).is_err());
    assert!(read_sto(Path::new("/nonexistent/x.sto")).is_err());
}

#[test]
fn imu_csv_missing_channel() {
    let dir = temp_dir("imu_missing");
    let p = write(
        &dir,
        "imu.csv",
        "time_s,a_gx,a_gy,a_gz,a_ax,a_ay,a_az,b_gx,b_gy,b_gz,b_ax,b_ay\n0,0,0,0,0,0,9.8,0,0,0,0,0\n",
    );
    match read_imu_csv(&p).unwrap_err() {
        IoError::MissingColumn { column, available, .. } => {
            assert_eq!(column, "b_az");
            assert_eq!(available.len(), 12);
        }
        other => panic!("{other:?}"),
    }
    let p = write(&dir, "noimu.csv", "time_s,x\n0,1\n");
    assert!(matches!(read_imu_csv(&p), Err(IoError::MissingColumn { .. })));
    let p = write(&dir, "notime.csv", "a_gx,a_gy,a_gz,a_ax,a_ay,a_az\n0,0,0,0,0,0\n");
    assert!(matches!(read_imu_csv(&p), Err(IoError::MissingColumn { .. })));
}

#[test]
fn trc_extra_columns_and_garbage() {
    let dir = temp_dir("trc_extra");
    let p = write(&dir, "x.trc", &format!("{TRC_HEAD}1\t0\t1\t2\t3\t4\t5\t6\t7\t8\n2\t0.01\n"));
    let e = read_trc(&p).unwrap_err();
    assert_eq!(format_line(&e), Some(7));
    assert_eq!(e.to_string(), format!("{}:7: expected 8 fields, found 10", p.display()));

    let p = write(&dir, "y.trc", &format!("{TRC_HEAD}1\t0\t1\t2\t3\n2\t0.01\t1\t2\t3\t4\tfoo\t6\n"));
    match read_trc(&p).unwrap_err() {
        IoError::Value { line, column, .. } => assert_eq!((line, column.as_str()), (Some(8), "B Y")),
        other => panic!("{other:?}"),
    }
    // Short rows (trailing markers missing) and a trailing tab are fine.
    let p = write(&dir, "ok.trc", &format!("{TRC_HEAD}1\t0\t1\t2\t3\n2\t0.01\t1\t2\t3\t4\t5\t6\t\n"));
    let m = read_trc(&p).unwrap();
    assert!(m.positions_m[0][1][0].is_nan());
    assert_eq!(m.positions_m[1][1], [4.0, 5.0, 6.0]);
    // Fewer rows than NumFrames.
    let p = write(&dir, "few.trc", &format!("{TRC_HEAD}1\t0\t1\t2\t3\n"));
    assert_eq!(format_line(&read_trc(&p).unwrap_err()), Some(3));
}

#[test]
fn trc_unknown_units() {
    let dir = temp_dir("trc_units");
    let p = write(&dir, "x.trc", &TRC_HEAD.replace("\tm\t", "\tinch\t"));
    match read_trc(&p).unwrap_err() {
        IoError::Value { line, column, found, .. } => {
            assert_eq!((line, column.as_str(), found.as_str()), (Some(3), "Units", "inch"));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn trc_truncated_real_file() {
    let dir = temp_dir("trc_trunc");
    let full = std::fs::read_to_string(data("tcma/trials/kuka_T1/markers.trc")).unwrap();
    // Cut in the middle of a line: the short last line is reported.
    let cut = &full[..full.len() * 2 / 3];
    let p = write(&dir, "cut.trc", cut);
    let e = read_trc(&p).unwrap_err();
    assert!(e.to_string().contains("truncated"), "{e}");
    // Cut at a line end: the row count no longer matches NumFrames.
    let at_line = &cut[..cut.rfind('\n').unwrap() + 1];
    let p = write(&dir, "cut2.trc", at_line);
    let e = read_trc(&p).unwrap_err();
    assert_eq!(format_line(&e), Some(3));
    assert!(e.to_string().contains("NumFrames=2000"), "{e}");
}

#[test]
fn sto_missing_endheader() {
    let dir = temp_dir("sto_endheader");
    let p = write(&dir, "x.mot", "Coordinates\nversion=1\nnRows=1\nnColumns=2\ninDegrees=yes\ntime\tq1\n0\t1\n");
    let e = read_sto(&p).unwrap_err();
    assert_eq!(format_line(&e), Some(6));
    assert!(e.to_string().contains("endheader"));
    let p = write(&dir, "y.mot", "Coordinates\nversion=1\n");
    assert_eq!(format_line(&read_sto(&p).unwrap_err()), Some(2));
    assert!(read_opensense_vec3_sto(&p).is_err());
}

#[test]
fn sto_truncated_and_bad_cells() {
    let dir = temp_dir("sto_bad");
    // Cut at a line end: nRows no longer matches.
    let full = std::fs::read_to_string(data("tcma/trials/pendulum_T1/ik.mot")).unwrap();
    let cut = &full[..full.len() / 2];
    let at_line = &cut[..cut.rfind('\n').unwrap() + 1];
    let p = write(&dir, "ik.mot", at_line);
    let e = read_sto(&p).unwrap_err();
    assert_eq!(format_line(&e), Some(3), "line of nRows=");
    // Cut mid-line.
    let p = write(&dir, "ik2.mot", cut);
    assert!(read_sto(&p).unwrap_err().to_string().contains("ik2.mot:"));

    let p = write(&dir, "v.sto", "DataType=Vec3\nendheader\ntime\ta\tb\n0\t1,2,3\t4,5\n");
    match read_opensense_vec3_sto(&p).unwrap_err() {
        IoError::Value { line, column, .. } => assert_eq!((line, column.as_str()), (Some(4), "b")),
        other => panic!("{other:?}"),
    }
    // A Vec3 file is not a table of numbers, and vice versa.
    let p = data("opensim_pendulum/imu_gyro.sto");
    match read_sto(&p).unwrap_err() {
        IoError::Value { line, column, .. } => assert_eq!((line, column.as_str()), (Some(2), "DataType")),
        other => panic!("{other:?}"),
    }
    assert!(read_opensense_vec3_sto(&data("opensim_pendulum/coordinates.mot")).is_err());
    assert!(read_opensense_quat_sto(&data("opensim_pendulum/imu_gyro.sto")).is_err());
}

#[test]
fn opensense_pair_mismatch() {
    let dir = temp_dir("os_pair");
    let g = write(&dir, "g.sto", "DataType=Vec3\nendheader\ntime\ta\n0\t1,2,3\n0.01\t1,2,3\n");
    let a = write(&dir, "a.sto", "DataType=Vec3\nendheader\ntime\ta\n0\t1,2,3\n0.02\t1,2,3\n");
    match read_opensense_imu(&g, &a).unwrap_err() {
        IoError::Mismatch { path, line, .. } => assert_eq!((path, line), (a.clone(), Some(5))),
        other => panic!("{other:?}"),
    }
    let b = write(&dir, "b.sto", "DataType=Vec3\nendheader\ntime\tz\n0\t1,2,3\n0.01\t1,2,3\n");
    assert!(matches!(read_opensense_imu(&g, &b), Err(IoError::MissingColumn { .. })));
    let c = write(&dir, "c.sto", "DataType=Vec3\nendheader\ntime\ta\n0\t1,2,3\n");
    assert!(matches!(read_opensense_imu(&g, &c), Err(IoError::Mismatch { .. })));
}
