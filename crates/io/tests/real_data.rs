//! Reads every real file of the bundled datasets (`data/`) and checks facts stated in their READMEs.
#![allow(clippy::unwrap_used)]

mod common;

use common::{close, data};
use kinefuse_io::*;

fn median_dt(t: &[f64]) -> f64 {
    let mut d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

#[test]
fn tcma_pendulum_imu_csv() {
    for trial in ["pendulum_T1", "pendulum_T2", "pendulum_T3"] {
        let rec = read_imu_csv(&data(&format!("tcma/trials/{trial}/imu.csv"))).unwrap();
        assert_eq!(rec.n_samples(), 1024, "{trial}");
        assert_eq!(rec.names(), ["imu_upper", "imu_middle", "imu_lower", "imu_static"]);
        assert!((median_dt(&rec.time_s) - 1.0 / 128.0).abs() < 1e-6, "{trial}: 128 Hz");
        // IMU clock starts a few ms after mocap t = 0.
        assert!(rec.time_s[0] > 0.0 && rec.time_s[0] < 0.02, "{trial}");
        for imu in &rec.imus {
            assert_eq!(imu.gyro_radps.len(), 1024);
            assert!(imu.gyro_radps.iter().chain(&imu.accel_mps2).flatten().all(|v| v.is_finite()));
            // At rest at the start: specific force magnitude ~ g.
            let a = imu.accel_mps2[0];
            let norm = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
            assert!((9.3..10.3).contains(&norm), "{trial} {}: |acc| = {norm}", imu.name);
        }
    }
    // Exact values of the first row of T1.
    let rec = read_imu_csv(&data("tcma/trials/pendulum_T1/imu.csv")).unwrap();
    assert_eq!(rec.time_s[0], 0.0074576254);
    let up = rec.imu("imu_upper").unwrap();
    assert_eq!(up.gyro_radps[0], [-0.0053407392, 0.0, -0.0032044435]);
    assert_eq!(up.accel_mps2[0], [-9.7903376, 0.061037015, -0.085451826]);
    assert_eq!(rec.imu("imu_static").unwrap().accel_mps2[0][2], 9.8049864);
}

#[test]
fn tcma_kuka_imu_and_encoders() {
    for (trial, rows) in [("kuka_T1", 2000), ("kuka_T2", 5541), ("kuka_T3", 6001)] {
        let rec = read_imu_csv(&data(&format!("tcma/trials/{trial}/imu.csv"))).unwrap();
        assert_eq!(rec.n_samples(), rows, "{trial}");
        let names: Vec<String> = (1..=6).map(|k| format!("imu_link_{k}")).collect();
        assert_eq!(rec.names(), names);
        assert!((median_dt(&rec.time_s) - 0.01).abs() < 1e-9, "{trial}: 100 Hz");
        assert_eq!(rec.time_s[0], 0.0);
    }

    let enc = read_csv_table(&data("tcma/trials/kuka_T1/encoders.csv")).unwrap();
    assert_eq!(enc.n_rows(), 2000);
    assert_eq!(enc.n_columns(), 22);
    for c in ["q1", "q6", "tau6", "q7", "tau7", "qd1", "qd7"] {
        assert!(enc.require(c).unwrap().iter().all(|v| v.is_finite()), "{c}");
    }
    assert_eq!(enc.require("q1").unwrap()[0], 1.7162305);

    for (trial, rows_200, rows_100, imu_rows) in [("kuka_T2", 12068, 6034, 5541), ("kuka_T3", 12116, 6058, 6001)] {
        let enc = read_csv_table(&data(&format!("tcma/trials/{trial}/encoders.csv"))).unwrap();
        assert_eq!(enc.n_rows(), rows_200, "{trial}");
        assert!(enc.column("qd1").is_none(), "T2-T5 have no robot velocities");
        let t = enc.time().unwrap();
        assert!((median_dt(t) - 0.005).abs() < 1e-9, "{trial}: raw 200 Hz");

        let e100 = read_csv_table(&data(&format!("tcma/trials/{trial}/encoders_100hz.csv"))).unwrap();
        assert_eq!(e100.n_rows(), rows_100, "{trial}");
        assert_eq!(e100.names.len(), 21);
        // u empty beyond the IMU length: exactly the trailing rows, in every u column.
        for j in 1..=6 {
            let u = e100.require(&format!("u{j}")).unwrap();
            assert!(u[..imu_rows].iter().all(|v| v.is_finite()), "{trial} u{j}");
            assert!(u[imu_rows..].iter().all(|v| v.is_nan()), "{trial} u{j}");
        }
        assert!(e100.require("q7").unwrap().iter().all(|v| v.is_finite()));
    }
}

fn missing_counts(m: &MarkerTrial) -> Vec<(String, usize)> {
    (0..m.marker_names.len())
        .map(|k| (m.marker_names[k].clone(), m.missing_frames(k)))
        .filter(|(_, n)| *n > 0)
        .collect()
}

#[test]
fn tcma_pendulum_markers() {
    let expected_missing = [
        ("pendulum_T1", vec![("Lower5".to_string(), 2259)]),
        ("pendulum_T2", vec![("Middle5".to_string(), 150)]),
        ("pendulum_T3", vec![]),
    ];
    for (trial, missing) in expected_missing {
        let m = read_trc(&data(&format!("tcma/trials/{trial}/markers.trc"))).unwrap();
        assert_eq!(m.data_rate_hz, 400.0, "{trial}");
        assert_eq!(m.n_frames(), 3201, "{trial}");
        assert_eq!(m.marker_names.len(), 22, "{trial}");
        assert_eq!(m.marker_names[0], "StaticO");
        assert_eq!(m.marker_names[21], "Lower6");
        assert_eq!(m.frame[0], 1);
        assert_eq!(*m.frame.last().unwrap(), 3201);
        assert_eq!(*m.time_s.last().unwrap(), 8.0);
        assert_eq!(missing_counts(&m), missing, "{trial}");
        // Missing markers are missing entirely (all three coordinates).
        for row in &m.positions_m {
            for p in row {
                assert!(p.iter().all(|c| c.is_nan()) || p.iter().all(|c| c.is_finite()));
            }
        }
        // Model ground frame, Y up: every marker is 0.85-2.15 m above the ground.
        for row in &m.positions_m {
            for p in row.iter().filter(|p| p[1].is_finite()) {
                assert!((0.85..2.15).contains(&p[1]), "{trial}: y = {}", p[1]);
            }
        }
    }
    let m = read_trc(&data("tcma/trials/pendulum_T1/markers.trc")).unwrap();
    assert_eq!(m.positions_m[0][0], [-0.122056, 2.127902, 2.630243]);
    assert!(m.trajectory("Lower5").unwrap().iter().filter(|p| p[0].is_nan()).count() == 2259);
}

#[test]
fn tcma_kuka_markers() {
    let m = read_trc(&data("tcma/trials/kuka_T1/markers.trc")).unwrap();
    assert_eq!(m.data_rate_hz, 100.0);
    assert_eq!(m.n_frames(), 2000);
    assert_eq!(m.marker_names.len(), 28);
    let mut names: Vec<String> = Vec::new();
    for k in 1..=6 {
        for j in 1..=4 {
            names.push(format!("IMUF{k}M{j}"));
        }
    }
    for j in 1..=4 {
        names.push(format!("Kuka_Base_Marker{j}"));
    }
    assert_eq!(m.marker_names, names);
    let mut missing = missing_counts(&m);
    missing.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let expected: Vec<(String, usize)> = [
        ("IMUF3M4", 661),
        ("IMUF5M1", 409),
        ("IMUF5M2", 307),
        ("IMUF3M3", 293),
        ("IMUF3M1", 192),
        ("IMUF3M2", 35),
        ("IMUF6M1", 26),
        ("IMUF2M2", 6),
        ("IMUF5M4", 4),
        ("IMUF6M3", 4),
        ("IMUF2M3", 2),
        ("IMUF6M2", 2),
    ]
    .iter()
    .map(|(n, c)| (n.to_string(), *c))
    .collect();
    assert_eq!(missing, expected);
    assert_eq!(m.positions_m[0][0], [-0.059361, 0.215947, 0.111403]);
}

#[test]
fn tcma_ik_and_id() {
    for trial in ["pendulum_T1", "pendulum_T2", "pendulum_T3"] {
        let ik = read_sto(&data(&format!("tcma/trials/{trial}/ik.mot"))).unwrap();
        assert!(ik.in_degrees, "{trial}: ik.mot is in degrees");
        assert_eq!(ik.name.as_deref(), Some("Coordinates"));
        assert_eq!(ik.header_value("version"), Some("1"));
        assert_eq!(ik.table.n_rows(), 3201);
        assert_eq!(
            ik.table.names,
            [
                "time",
                "_xRotation",
                "_yRotation",
                "_zRotation",
                "_xTranslation",
                "_yTranslation",
                "_zTranslation",
                "q1",
                "q2",
                "q3"
            ]
        );
        let t = ik.table.time().unwrap();
        assert_eq!((t[0], t[3200]), (0.0, 8.0));
        assert!((median_dt(t) - 0.0025).abs() < 1e-9);
        // Locked base translation (metres even though inDegrees=yes).
        assert!(ik.table.require("_yTranslation").unwrap().iter().all(|&y| y == 2.045));

        let id = read_sto(&data(&format!("tcma/trials/{trial}/id.sto"))).unwrap();
        assert!(!id.in_degrees);
        assert_eq!(id.name.as_deref(), Some("Inverse Dynamics Generalized Forces"));
        assert_eq!(id.table.n_rows(), 3201);
        for c in ["q1_moment", "q2_moment", "q3_moment", "_yTranslation_force"] {
            assert!(id.table.require(c).unwrap().iter().all(|v| v.is_finite()), "{c}");
        }
    }
    let ik = read_sto(&data("tcma/trials/pendulum_T1/ik.mot")).unwrap();
    assert_eq!(ik.table.require("q3").unwrap()[0], 4.46858853);

    let ik = read_sto(&data("tcma/trials/kuka_T1/ik.mot")).unwrap();
    assert!(ik.in_degrees);
    assert_eq!(ik.table.n_rows(), 2000);
    assert_eq!(ik.table.names.len(), 8);
    assert_eq!(ik.table.names[1], "Rotation0_1");
    assert!(ik.table.require("Rotation6_7").unwrap().iter().all(|&v| v == 0.0), "joint 7 locked");
    // IK agrees with the encoders to a few degrees.
    let enc = read_csv_table(&data("tcma/trials/kuka_T1/encoders.csv")).unwrap();
    let q1_deg = enc.require("q1").unwrap()[0].to_degrees();
    assert!((ik.table.require("Rotation0_1").unwrap()[0] - q1_deg).abs() < 5.0);
}

#[test]
fn opensim_pendulum_files() {
    let flat = read_csv_table(&data("opensim_pendulum/imu_markers.csv")).unwrap();
    assert_eq!(flat.n_rows(), 501);
    let truth = read_csv_table(&data("opensim_pendulum/truth.csv")).unwrap();
    assert_eq!(truth.n_rows(), 501);
    assert_eq!(truth.names.len(), 13);
    assert_eq!(truth.time().unwrap()[500], 5.0);

    let coords = read_sto(&data("opensim_pendulum/coordinates.mot")).unwrap();
    assert!(!coords.in_degrees);
    assert_eq!(coords.name, None, "version-3 header has no name line");
    assert_eq!(coords.header_value("DataType"), Some("double"));
    assert_eq!(coords.table.n_rows(), 501);
    for q in ["q1", "q2", "q3"] {
        let a = coords.table.require(q).unwrap();
        let b = truth.require(q).unwrap();
        assert!(a.iter().zip(b).all(|(x, y)| close(*x, *y, 1e-11)), "{q}");
    }

    let names = ["link1_imu", "link2_imu", "link3_imu"];
    let gyro = read_opensense_vec3_sto(&data("opensim_pendulum/imu_gyro.sto")).unwrap();
    let accel = read_opensense_vec3_sto(&data("opensim_pendulum/imu_accel.sto")).unwrap();
    let quat = read_opensense_quat_sto(&data("opensim_pendulum/imu_orientations.sto")).unwrap();
    for (tab_names, tab_time) in
        [(&gyro.names, &gyro.time_s), (&accel.names, &accel.time_s), (&quat.names, &quat.time_s)]
    {
        assert_eq!(tab_names, &names);
        assert_eq!(tab_time.len(), 501);
        assert!((tab_time[500] - 5.0).abs() < 1e-12);
    }
    let flat_time = flat.time().unwrap();
    for (j, name) in names.iter().enumerate() {
        for (i, &t) in flat_time.iter().enumerate() {
            assert!(close(gyro.time_s[i], t, 1e-12));
            for c in 0..3 {
                let axis = ["x", "y", "z"][c];
                let g = flat.require(&format!("{name}_gyro_{axis}")).unwrap()[i];
                let a = flat.require(&format!("{name}_accel_{axis}")).unwrap()[i];
                assert!(close(gyro.data[j][i][c], g, 1e-10), "{name} gyro {axis} row {i}");
                assert!(close(accel.data[j][i][c], a, 1e-10), "{name} accel {axis} row {i}");
            }
            let q = quat.data[j][i];
            for (c, comp) in ["w", "x", "y", "z"].iter().enumerate() {
                let f = flat.require(&format!("{name}_quat_{comp}")).unwrap()[i];
                assert!(close(q[c], f, 1e-10), "{name} quat {comp} row {i}");
            }
            let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!((norm - 1.0).abs() < 1e-9);
        }
    }
    assert_eq!(gyro.column("link1_imu").unwrap()[0], [0.0, 0.0, 0.0]);

    let rec =
        read_opensense_imu(&data("opensim_pendulum/imu_gyro.sto"), &data("opensim_pendulum/imu_accel.sto")).unwrap();
    assert_eq!(rec.n_samples(), 501);
    assert_eq!(rec.names(), names);
    assert_eq!(rec.imus[2].gyro_radps, gyro.data[2]);
    assert_eq!(rec.imus[1].accel_mps2, accel.data[1]);

    let m = read_trc(&data("opensim_pendulum/markers.trc")).unwrap();
    assert_eq!(m.data_rate_hz, 100.0);
    assert_eq!(m.n_frames(), 501);
    assert_eq!(m.marker_names, ["link1_m1", "link1_m2", "link2_m1", "link2_m2", "link3_m1", "link3_m2"]);
    assert!(m.positions_m.iter().flatten().flatten().all(|v| v.is_finite()));
    for (k, name) in m.marker_names.iter().enumerate() {
        for (c, axis) in ["x", "y", "z"].iter().enumerate() {
            let col = flat.require(&format!("{name}_{axis}")).unwrap();
            assert_eq!(col.len(), m.n_frames());
            for (i, (row, v)) in m.positions_m.iter().zip(col).enumerate() {
                assert!((row[k][c] - v).abs() < 1e-11, "{name} {axis} frame {i}");
            }
        }
    }
}
