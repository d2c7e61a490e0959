//! The estimator's checkpoint file: what is written is read back, a torn or foreign file is a clear error,
//! and the config hash tells configs apart.
#![allow(clippy::unwrap_used)]

use std::sync::Arc;

use kinefuse_estimator::{FilterOptions, FilterSetup, Iekf, Observation, SensorKind, SensorSpec};
use kinefuse_estimator_service::checkpoint::{Writer, config_hash, read};
use kinefuse_model::{Vec3, parse_urdf};
use kinefuse_test_support::models::slider_urdf;
use nalgebra::{DMatrix, DVector};

fn filter() -> Iekf {
    let model = parse_urdf(&slider_urdf(2.0, -0.5, 0.5)).unwrap().with_gravity(Vec3::new(0.0, 0.0, -9.81));
    let sensors = vec![SensorSpec::new("enc", SensorKind::Encoder { joint: 0 }, DMatrix::from_element(1, 1, 1e-6))];
    let mut opts = FilterOptions::new(1, 0.01);
    opts.process_noise = DVector::from_vec(vec![1e-8, 1e-6, 0.01]);
    let setup = Arc::new(FilterSetup::new(model, sensors, opts).unwrap());
    Iekf::new(setup, &[0.0; 3], &DMatrix::identity(3, 3), 0.0).unwrap()
}

#[test]
fn written_checkpoints_read_back_and_bad_files_are_errors() {
    let dir = std::env::temp_dir().join(format!("kinefuse-ckpt-{}", std::process::id()));
    let path = dir.join("sub/estimator.checkpoint");
    assert!(read(&path).unwrap().is_none(), "no file: nothing to resume");
    let mut f = filter();
    let mut w = Writer::new(&path, 42, 0.05).unwrap();
    for k in 1..=10 {
        f.step(k as f64 * 0.01, &[Observation::scalar(0, 0.001 * k as f64)]).unwrap();
        w.maybe_write(&f, k).unwrap();
    }
    // Every 0.05 s of stream time: at 0.01, 0.06 s (and not in between).
    assert_eq!(w.written, 2);
    let saved = read(&path).unwrap().unwrap();
    assert_eq!((saved.config_hash, saved.estimates), (42, 6));
    assert!((saved.filter.t_s - 0.06).abs() < 1e-12);
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
    let e = format!("{:#}", read(&path).unwrap_err());
    assert!(e.contains("estimator.checkpoint") && e.contains("truncated"), "{e}");
    std::fs::write(&path, b"hello").unwrap();
    let e = format!("{:#}", read(&path).unwrap_err());
    assert!(e.contains("not an estimator checkpoint"), "{e}");
    assert!(Writer::new(&path, 1, -1.0).is_err());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_config_hash_tells_configs_and_shapes_apart() {
    let a = config_hash(b"[filter]\ndt-s = 0.01\n", 21, 12);
    assert_eq!(a, config_hash(b"[filter]\ndt-s = 0.01\n", 21, 12));
    assert_ne!(a, config_hash(b"[filter]\ndt-s = 0.02\n", 21, 12));
    assert_ne!(a, config_hash(b"[filter]\ndt-s = 0.01\n", 24, 12));
}
