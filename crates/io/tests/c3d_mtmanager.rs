//! C3D: TRC → C3D → read back (the bundled pendulum trial); MT Manager: a small export written here.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::PathBuf;

use kinefuse_io::c3d::{read_c3d, write_c3d};
use kinefuse_io::mtmanager::read_mtmanager_imu;
use kinefuse_io::{read_imu_csv, read_trc, write_imu_csv};

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kinefuse-io-c3d-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn trc_to_c3d_round_trip_on_the_bundled_trial() {
    let trc = common::data("tcma/trials/pendulum_T1/markers.trc");
    let mut trial = read_trc(&trc).unwrap();
    // Occlude one observation so the invalid-point path is exercised.
    trial.positions_m[5][3] = [f64::NAN; 3];
    let dir = scratch("round-trip");
    let c3d = dir.join("markers.c3d");
    write_c3d(&c3d, &trial).unwrap();
    let back = read_c3d(&c3d).unwrap();
    assert_eq!(back.marker_names, trial.marker_names);
    assert_eq!(back.frame, trial.frame);
    assert_eq!(back.data_rate_hz, trial.data_rate_hz);
    assert_eq!(back.source, c3d);
    for (a, b) in back.time_s.iter().zip(&trial.time_s) {
        assert!((a - b).abs() < 1e-9, "time {a} vs {b}");
    }
    let mut worst = 0.0f64;
    for (ra, rb) in back.positions_m.iter().zip(&trial.positions_m) {
        for (pa, pb) in ra.iter().zip(rb) {
            for (a, b) in pa.iter().zip(pb) {
                assert_eq!(a.is_nan(), b.is_nan());
                if !a.is_nan() {
                    worst = worst.max((a - b).abs());
                }
            }
        }
    }
    // f32 millimetres: a few 1e-7 m for coordinates of a few metres.
    assert!(worst < 1e-6, "largest difference {worst} m");
    assert!(back.positions_m[5][3][0].is_nan());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unreadable_c3d_names_the_file() {
    let dir = scratch("bad");
    let p = dir.join("junk.c3d");
    std::fs::write(&p, vec![7u8; 3000]).unwrap();
    let e = read_c3d(&p).unwrap_err().to_string();
    assert!(e.starts_with(&p.display().to_string()), "{e}");
    let e = read_c3d(&dir.join("absent.c3d")).unwrap_err().to_string();
    assert!(e.contains("absent.c3d") && e.contains("cannot read file"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn mtmanager_export_to_imu_csv() {
    let dir = scratch("mt");
    let p = dir.join("MT_012005D6_009-001_00B421E6.txt");
    let mut s = String::from(
        "// Start Time: Unknown\n// Update Rate: 100.0Hz\n// Filter Profile: human (46.1)\n\
         PacketCounter\tSampleTimeFine\tAcc_X\tAcc_Y\tAcc_Z\tGyr_X\tGyr_Y\tGyr_Z\n",
    );
    for i in 0..50u64 {
        s.push_str(&format!("{:05}\t{}\t0.1\t{}\t9.81\t0.5\t\t-0.25\n", 470 + i, 1_000_000 + 100 * i, i as f64 * 0.01));
    }
    std::fs::write(&p, s).unwrap();
    let rec = read_mtmanager_imu(&p, None).unwrap();
    assert_eq!(rec.imus[0].name, "MT_012005D6_009-001_00B421E6");
    assert_eq!(rec.n_samples(), 50);
    assert!((rec.time_s[49] - 0.49).abs() < 1e-12);
    assert!(rec.imus[0].gyro_radps[3][1].is_nan());
    let rec = read_mtmanager_imu(&p, Some("pelvis_imu")).unwrap();
    let csv = dir.join("imu.csv");
    write_imu_csv(&csv, &rec).unwrap();
    let back = read_imu_csv(&csv).unwrap();
    assert_eq!(back.names(), ["pelvis_imu"]);
    assert_eq!(back.time_s, rec.time_s);
    assert_eq!(back.imus[0].accel_mps2, rec.imus[0].accel_mps2);
    let _ = std::fs::remove_dir_all(&dir);
}
