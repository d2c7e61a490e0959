//! Writers: what is written reads back identically (bit for bit, NaN positions kept).
#![allow(clippy::unwrap_used)]

mod common;

use common::{data, same, temp_dir};
use kinefuse_io::*;

fn assert_tables_same(a: &Table, b: &Table) {
    assert_eq!(a.names, b.names);
    assert_eq!(a.n_rows(), b.n_rows());
    for (j, (ca, cb)) in a.columns.iter().zip(&b.columns).enumerate() {
        for (i, (x, y)) in ca.iter().zip(cb).enumerate() {
            assert!(same(*x, *y), "column {} row {i}: {x} vs {y}", a.names[j]);
        }
    }
}

#[test]
fn csv_table_round_trip_edge_values() {
    let dir = temp_dir("csv_edge");
    let p = dir.join("t.csv");
    let vals = vec![
        0.0,
        -0.0,
        f64::NAN,
        1e-300,
        -6.00676259678275e-18,
        f64::MAX,
        f64::MIN_POSITIVE,
        f64::INFINITY,
        0.1 + 0.2,
        1.0 / 3.0,
    ];
    let t = Table::from_columns(
        vec!["time_s".into(), "x".into()],
        vec![(0..vals.len()).map(|i| i as f64 * 0.01).collect(), vals],
        &p,
    )
    .unwrap();
    write_csv_table(&p, &t).unwrap();
    let back = read_csv_table(&p).unwrap();
    assert_tables_same(&t, &back);
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.lines().nth(3).unwrap().ends_with(','), "NaN is an empty field");
}

#[test]
fn csv_table_round_trip_real() {
    let dir = temp_dir("csv_real");
    let src = read_csv_table(&data("tcma/trials/kuka_T2/encoders_100hz.csv")).unwrap();
    let p = dir.join("enc.csv");
    write_csv_table(&p, &src).unwrap();
    assert_tables_same(&src, &read_csv_table(&p).unwrap());
}

#[test]
fn mot_round_trip() {
    let dir = temp_dir("mot");
    let ik = read_sto(&data("tcma/trials/pendulum_T1/ik.mot")).unwrap();
    let p = dir.join("ik.mot");
    write_mot(&p, "Coordinates", &ik.table, true).unwrap();
    let back = read_sto(&p).unwrap();
    assert!(back.in_degrees);
    assert_eq!(back.name.as_deref(), Some("Coordinates"));
    assert_eq!(back.header_value("version"), Some("1"));
    assert_eq!(back.header_value("nRows"), Some("3201"));
    assert_eq!(back.header_value("nColumns"), Some("10"));
    assert_tables_same(&ik.table, &back.table);

    // A table whose time column is not first and called `time_s`, with NaN.
    let t = Table::from_columns(
        vec!["q1".into(), "time_s".into(), "q2".into()],
        vec![vec![1.0, f64::NAN], vec![0.0, 0.5], vec![-2.5, 1e-9]],
        "",
    )
    .unwrap();
    let p = dir.join("m.mot");
    write_mot(&p, "motion", &t, false).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(
        text.starts_with("motion\nversion=1\nnRows=2\nnColumns=3\ninDegrees=no\nendheader\ntime\tq1\tq2\n"),
        "{text}"
    );
    let back = read_sto(&p).unwrap();
    assert!(!back.in_degrees);
    assert_eq!(back.table.names, ["time", "q1", "q2"]);
    assert_eq!(back.table.time().unwrap(), [0.0, 0.5]);
    assert!(back.table.require("q1").unwrap()[1].is_nan());
    assert_eq!(back.table.require("q2").unwrap(), [-2.5, 1e-9]);
}

#[test]
fn trc_round_trip_real_with_missing_markers() {
    let dir = temp_dir("trc");
    for src in ["tcma/trials/pendulum_T1/markers.trc", "opensim_pendulum/markers.trc"] {
        let m = read_trc(&data(src)).unwrap();
        let p = dir.join("m.trc");
        write_trc(&p, &m).unwrap();
        let back = read_trc(&p).unwrap();
        assert_eq!(back.marker_names, m.marker_names);
        assert_eq!(back.frame, m.frame);
        assert_eq!(back.time_s, m.time_s);
        assert_eq!(back.data_rate_hz, m.data_rate_hz);
        assert_eq!(back.source, p);
        for (ra, rb) in m.positions_m.iter().zip(&back.positions_m) {
            for (pa, pb) in ra.iter().zip(rb) {
                for (a, b) in pa.iter().zip(pb) {
                    assert!(same(*a, *b));
                }
            }
        }
        assert_eq!(
            (0..m.marker_names.len()).map(|k| back.missing_frames(k)).collect::<Vec<_>>(),
            (0..m.marker_names.len()).map(|k| m.missing_frames(k)).collect::<Vec<_>>()
        );
    }
}

#[test]
fn trc_millimetres_are_converted() {
    let dir = temp_dir("trc_mm");
    let m = MarkerTrial {
        marker_names: vec!["A".into(), "B".into()],
        frame: vec![1, 2],
        time_s: vec![0.0, 0.01],
        positions_m: vec![vec![[1.0, 2.0, 3.0], [f64::NAN; 3]], vec![[0.5, -0.25, 1e-7], [4.0, 5.0, 6.0]]],
        data_rate_hz: 100.0,
        source: Default::default(),
    };
    let p = dir.join("m.trc");
    write_trc(&p, &m).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains("\tm\t"), "written in metres");
    let mm = text.replace("\tm\t", "\tmm\t").replace("\t1\t2\t3\t", "\t1000\t2000\t3000\t");
    let pm = dir.join("mm.trc");
    std::fs::write(&pm, mm).unwrap();
    let back = read_trc(&pm).unwrap();
    assert_eq!(back.positions_m[0][0], [1.0, 2.0, 3.0]);
    assert!((back.positions_m[1][1][2] - 0.006).abs() < 1e-15);
    assert!(back.positions_m[0][1][0].is_nan());
}

#[test]
fn imu_csv_round_trip() {
    let dir = temp_dir("imu");
    let rec = read_imu_csv(&data("tcma/trials/pendulum_T2/imu.csv")).unwrap();
    let p = dir.join("imu.csv");
    write_imu_csv(&p, &rec).unwrap();
    assert_eq!(read_imu_csv(&p).unwrap(), rec);
    // Written columns are the dataset's.
    let orig = read_csv_table(&data("tcma/trials/pendulum_T2/imu.csv")).unwrap();
    assert_eq!(read_csv_table(&p).unwrap().names, orig.names);

    // OpenSense pair -> wide CSV -> same recording.
    let os =
        read_opensense_imu(&data("opensim_pendulum/imu_gyro.sto"), &data("opensim_pendulum/imu_accel.sto")).unwrap();
    let p = dir.join("os.csv");
    write_imu_csv(&p, &os).unwrap();
    assert_eq!(read_imu_csv(&p).unwrap(), os);
}

#[test]
fn writers_reject_bad_input() {
    let dir = temp_dir("writers_bad");
    let p = dir.join("x.csv");
    let ragged = Table {
        names: vec!["a".into(), "b".into()],
        columns: vec![vec![1.0, 2.0], vec![1.0]],
        source: Default::default(),
    };
    assert!(matches!(write_csv_table(&p, &ragged), Err(IoError::InvalidInput { .. })));
    let comma = Table::from_columns(vec!["a,b".into()], vec![vec![1.0]], "").unwrap();
    assert!(matches!(write_csv_table(&p, &comma), Err(IoError::InvalidInput { .. })));
    let no_time = Table::from_columns(vec!["q".into()], vec![vec![1.0]], "").unwrap();
    assert!(matches!(write_mot(&p, "m", &no_time, false), Err(IoError::InvalidInput { .. })));
    assert!(!p.exists(), "nothing written");
    let mut m = MarkerTrial {
        marker_names: vec!["A".into()],
        frame: vec![1],
        time_s: vec![0.0],
        positions_m: vec![vec![]],
        data_rate_hz: 100.0,
        source: Default::default(),
    };
    assert!(matches!(write_trc(&p, &m), Err(IoError::InvalidInput { .. })));
    m.positions_m = vec![vec![[0.0; 3]]];
    m.marker_names = vec!["A\tB".into()];
    assert!(matches!(write_trc(&p, &m), Err(IoError::InvalidInput { .. })));
    let rec = ImuRecording {
        time_s: vec![0.0, 1.0],
        imus: vec![ImuChannels { name: "i".into(), gyro_radps: vec![[0.0; 3]], accel_mps2: vec![[0.0; 3]; 2] }],
    };
    assert!(matches!(write_imu_csv(&p, &rec), Err(IoError::InvalidInput { .. })));
    // Unwritable destination keeps the io::Error.
    let e = write_csv_table(&dir.join("no/such/dir/x.csv"), &no_time).unwrap_err();
    assert!(matches!(e, IoError::Io { .. }));
    assert!(std::error::Error::source(&e).is_some());
}
