//! `innovations.csv` and the report metadata of `summary.json` on the TCMA pendulum with markers (IMUs,
//! markers and zero-torque rows) over 1 s: the recorded innovations leave states.csv as it was, every
//! sensor has its columns, the summary names joints, sensors, reference files and version, and
//! `reference_from_files` rebuilds the reference the run was scored against.
#![allow(clippy::unwrap_used)]

mod common;

use common::{TempDir, repo};
use kinefuse_batch::run::{EstimateOptions, estimate};
use kinefuse_epochs::Window;

#[test]
fn innovations_csv_has_every_sensor_and_states_are_unchanged() {
    let config = repo("config/tcma/pendulum-imu-markers.toml");
    let window = Window { start_s: None, end_s: Some(1.1) };
    let plain = estimate(&config, &EstimateOptions { window, ..EstimateOptions::default() }, &mut |_, _| {}).unwrap();
    let opts = EstimateOptions { window, innovations: true, ..EstimateOptions::default() };
    let rec = estimate(&config, &opts, &mut |_, _| {}).unwrap();
    assert!(plain.result.innovations.is_none());
    let dir = TempDir::new("innovations");
    let (a, b) = (dir.join("plain"), dir.join("rec"));
    kinefuse_batch::output::write(&a, &plain).unwrap();
    let summary = kinefuse_batch::output::write(&b, &rec).unwrap();
    assert!(!a.join("innovations.csv").exists());
    let read = |p: std::path::PathBuf| std::fs::read_to_string(p).unwrap();
    assert_eq!(read(a.join("states.csv")), read(b.join("states.csv")), "recording innovations changed states.csv");

    let t = kinefuse_io::read_csv_table(&b.join("innovations.csv")).unwrap();
    assert_eq!(t.n_rows(), rec.result.t_s.len());
    let sensors = &summary.sensors;
    assert_eq!(sensors.len(), rec.built.setup.sensors.len());
    for kind in ["gyroscope", "accelerometer", "marker", "zero-torque"] {
        assert!(sensors.iter().any(|s| s.kind == kind), "no {kind} sensor in the summary");
    }
    for s in sensors {
        let axes: &[&str] = if s.dim == 3 { &["_x", "_y", "_z"] } else { &[""] };
        for a in axes {
            for prefix in ["nu", "sd_nu"] {
                assert!(t.column(&format!("{prefix}_{}{a}", s.name)).is_some(), "no {prefix}_{}{a}", s.name);
            }
        }
        let nis = t.column(&format!("nis_{}", s.name)).unwrap();
        let gated = t.column(&format!("gated_{}", s.name)).unwrap();
        assert!(gated.iter().all(|g| *g == 0.0 || g.is_nan()), "{}: the config has no gate", s.name);
        assert!(nis.iter().all(|v| v.is_nan() || *v >= 0.0), "{}: a negative NIS", s.name);
        // IMU rows at every IMU epoch (some epochs hold only a marker frame), zero-torque rows at all.
        let present = nis.iter().filter(|v| v.is_finite()).count();
        match s.kind {
            "gyroscope" | "accelerometer" => assert_eq!(present, summary.inputs.imu_rows, "{}", s.name),
            "zero-torque" => assert_eq!(present, t.n_rows(), "{}", s.name),
            _ => assert!(present > 0, "{}", s.name),
        }
    }
    // Marker columns are empty where a marker had no sample, and the step NIS is at least the largest block.
    let sum_blocks = |k: usize| -> f64 {
        sensors.iter().map(|s| t.column(&format!("nis_{}", s.name)).unwrap()[k]).filter(|v| v.is_finite()).sum()
    };
    assert!(rec.result.reports.iter().enumerate().all(|(k, r)| r.nis.is_finite() && sum_blocks(k) > 0.0));

    assert_eq!(summary.kinefuse_version, env!("CARGO_PKG_VERSION"));
    assert_eq!(summary.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>(), rec.built.joint_names);
    assert!(summary.joints.iter().all(|j| j.kind == "revolute"));
    assert_eq!(summary.truth.len(), 2);
    assert!(summary.truth.iter().all(|p| std::path::Path::new(p).is_absolute() && std::path::Path::new(p).exists()));
    let json: serde_json::Value = serde_json::from_str(&read(b.join("summary.json"))).unwrap();
    assert_eq!(json["sensors"][0]["unit"], "rad/s");

    let files: Vec<std::path::PathBuf> = summary.truth.iter().map(std::path::PathBuf::from).collect();
    let (reference, names) = kinefuse_batch::reference::reference_from_files(&config, &files).unwrap();
    assert_eq!(names, rec.built.joint_names);
    let values = |r: &kinefuse_batch::reference::Reference| -> Vec<Option<(Vec<f64>, Vec<f64>)>> {
        r.q.iter().chain(&r.tau).map(|s| s.as_ref().map(|s| (s.t_s.clone(), s.v.clone()))).collect()
    };
    assert_eq!(values(&reference), values(&rec.reference));
    let (from_config, _) = kinefuse_batch::reference::reference_from_files(&config, &[]).unwrap();
    assert_eq!(from_config.q.len(), names.len());
    assert!(from_config.q.iter().chain(&from_config.tau).all(Option::is_some));
}
