//! `kinefuse convert`: TRC → C3D → TRC (mm) on the bundled pendulum markers, MT Manager .txt and
//! OpenSense .sto → wide IMU CSV, and clear errors for unsupported pairs and broken inputs.
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

use crate::common;
use common::{failed, ok};
use kinefuse_test_support::{repo_root as repo, temp_dir};

fn convert(args: &[&Path], extra: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kinefuse")).arg("convert").args(args).args(extra).output().unwrap()
}

#[test]
fn trc_to_c3d_to_trc_in_mm() {
    let dir = temp_dir("markers");
    let trc = repo().join("data/tcma/trials/pendulum_T1/markers.trc");
    let c3d = dir.join("markers.c3d");
    let back = dir.join("back_mm.trc");
    let s = ok(&convert(&[&trc, &c3d], &[]));
    assert!(s.contains("3201 frames × 22 markers at 400 Hz"), "{s}");
    ok(&convert(&[&c3d, &back], &["--units", "mm"]));
    let text = std::fs::read_to_string(&back).unwrap();
    assert!(text.lines().nth(2).unwrap().split('\t').any(|f| f == "mm"), "{}", text.lines().nth(2).unwrap());
    let a = kinefuse_io::read_trc(&trc).unwrap();
    let b = kinefuse_io::read_trc(&back).unwrap();
    assert_eq!((a.marker_names.clone(), a.frame.clone()), (b.marker_names.clone(), b.frame.clone()));
    for (ra, rb) in a.positions_m.iter().zip(&b.positions_m) {
        for (pa, pb) in ra.iter().zip(rb) {
            for (x, y) in pa.iter().zip(pb) {
                assert!(x.is_nan() && y.is_nan() || (x - y).abs() < 1e-6, "{x} vs {y}");
            }
        }
    }
    for (x, y) in a.time_s.iter().zip(&b.time_s) {
        assert!((x - y).abs() < 1e-9);
    }
    // TRC → TRC in metres is exact.
    let m = dir.join("copy.trc");
    ok(&convert(&[&trc, &m], &["--units", "m"]));
    let c = kinefuse_io::read_trc(&m).unwrap();
    assert_eq!(format!("{:?}", c.positions_m), format!("{:?}", a.positions_m));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn imu_exports_to_wide_csv() {
    let dir = temp_dir("imu");
    let txt = dir.join("MT_00B421E6.txt");
    let mut s = String::from(
        "// Update Rate: 100.0Hz\nPacketCounter\tSampleTimeFine\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\tMat[1][1]\n",
    );
    for i in 0..10 {
        s.push_str(&format!("{:05}\t{}\t0.5\t-0.5\t9.81\t0.1\t0.2\t{}\t1\n", 7 + i, 500 + 100 * i, i));
    }
    std::fs::write(&txt, s).unwrap();
    let csv = dir.join("imu.csv");
    let out = ok(&convert(&[&txt, &csv], &["--imu-name", "pelvis_imu"]));
    assert!(out.contains("10 samples of IMU(s) pelvis_imu"), "{out}");
    let rec = kinefuse_io::read_imu_csv(&csv).unwrap();
    assert_eq!(rec.names(), ["pelvis_imu"]);
    assert!((rec.time_s[9] - 0.09).abs() < 1e-12);
    assert_eq!(rec.imus[0].gyro_radps[4], [0.1, 0.2, 4.0]);

    let gyro = repo().join("data/opensim_pendulum/imu_gyro.sto");
    let csv2 = dir.join("opensense.csv");
    ok(&convert(&[&gyro, &csv2], &[]));
    let a = kinefuse_io::read_opensense_imu(&gyro, &gyro.with_file_name("imu_accel.sto")).unwrap();
    let b = kinefuse_io::read_imu_csv(&csv2).unwrap();
    assert_eq!(a.names(), b.names());
    assert_eq!(format!("{:?}", a.imus), format!("{:?}", b.imus));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unsupported_pairs_and_broken_inputs_are_clear_errors() {
    let dir = temp_dir("errors");
    let trc = repo().join("data/tcma/trials/pendulum_T1/markers.trc");
    let e = failed(&convert(&[&trc, &dir.join("x.csv")], &[]));
    assert!(e.contains("cannot convert `.trc` to `.csv`") && e.contains("supported:"), "{e}");
    let e = failed(&convert(&[&trc, &dir.join("x.c3d")], &["--units", "mm"]));
    assert!(e.contains("--units applies to a TRC output only"), "{e}");
    let bad = dir.join("bad.c3d");
    std::fs::write(&bad, [1u8; 700]).unwrap();
    let e = failed(&convert(&[&bad, &dir.join("y.trc")], &[]));
    assert!(e.contains(&bad.display().to_string()), "{e}");
    let txt = dir.join("bad.txt");
    std::fs::write(&txt, "PacketCounter\tAcc_X\n").unwrap();
    let e = failed(&convert(&[&txt, &dir.join("z.csv")], &[]));
    assert!(e.contains("bad.txt:1: missing column `Acc_Y`"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
