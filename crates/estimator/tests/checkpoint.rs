//! A filter resumed from a checkpoint of another (the byte form in between) steps on bit for bit like the
//! filter it was taken from, with adaptive noise and the NIS reset running; bad checkpoints are errors.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use kinefuse_estimator::integrity::{Integrity, NisReset};
use kinefuse_estimator::*;
use kinefuse_model::{Data, Model, imu_reading};
use nalgebra::{DMatrix, DVector};

/// Readings of a swinging pendulum (kinematics only: q, q̇, q̈ prescribed), with a deterministic wobble
/// standing in for noise so that the adaptive scales move.
fn readings(model: &Model, sensors: &[SensorSpec], steps: usize, dt: f64) -> Vec<Vec<Observation>> {
    let mut data = Data::new(model);
    (1..=steps)
        .map(|k| {
            let t = k as f64 * dt;
            let q: Vec<f64> = (0..3).map(|j| 0.4 * (1.3 * t + j as f64).sin()).collect();
            let v: Vec<f64> = (0..3).map(|j| 0.52 * (1.3 * t + j as f64).cos()).collect();
            let a: Vec<f64> = (0..3).map(|j| -0.676 * (1.3 * t + j as f64).sin()).collect();
            kinefuse_model::forward_kinematics_acc(model, &mut data, &q, &v, &a).unwrap();
            let wobble = 0.02 * (37.0 * t).sin();
            sensors
                .iter()
                .enumerate()
                .map(|(i, s)| {
                    let r = match s.kind {
                        SensorKind::Gyroscope { frame } => imu_reading(model, &data, frame).unwrap().gyro_radps,
                        SensorKind::Accelerometer { frame } => {
                            imu_reading(model, &data, frame).unwrap().specific_force_mps2
                        }
                        _ => unreachable!(),
                    };
                    Observation::vec3(i, [r.x + wobble, r.y - wobble, r.z])
                })
                .collect()
        })
        .collect()
}

fn filter(model: Model, sensors: Vec<SensorSpec>, dt: f64) -> Iekf {
    let mut opts = FilterOptions::new(3, dt);
    opts.process_noise = DVector::from_vec(vec![0.0, 0.0, 0.0, 1e-6, 1e-6, 1e-6, 0.05, 0.05, 0.05]);
    opts.adaptive_noise = Some(AdaptiveNoise {
        window_steps: 20.0,
        max_ratio: 10.0,
        warmup_steps: 5,
        gyroscopes: true,
        accelerometers: true,
        markers: false,
        torque: true,
        velocity: false,
    });
    opts.integrity = Integrity {
        nis_reset: Some(NisReset { window_steps: 15, max_mean_nis_per_row: 30.0 }),
        ..Integrity::default()
    };
    let setup = Arc::new(FilterSetup::new(model, sensors, opts).unwrap());
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-2, 1e-2, 1e-2, 1e-1, 1e-1, 1e-1, 10.0, 10.0, 10.0]));
    Iekf::new(setup, &[0.1, -0.1, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], &p0, 0.0).unwrap()
}

fn bits(f: &Iekf) -> Vec<u64> {
    f.state().iter().chain(f.covariance().iter()).map(|v| v.to_bits()).collect()
}

#[test]
fn a_resumed_filter_steps_on_bit_for_bit() {
    let model = common::pendulum();
    let s = common::imu_sensors(&model, &common::PENDULUM_IMUS, 1e-4, 1e-2);
    let dt = 0.01;
    let obs = readings(&model, &s, 200, dt);
    let mut whole = filter(model.clone(), s.clone(), dt);
    let mut first = filter(model, s, dt);
    for (k, o) in obs.iter().enumerate().take(120) {
        whole.step((k + 1) as f64 * dt, o).unwrap();
        first.step((k + 1) as f64 * dt, o).unwrap();
    }
    let mut bytes = Vec::new();
    first.checkpoint().write_bytes(&mut bytes);
    let (c, used) = Checkpoint::read_bytes(&bytes).unwrap();
    assert_eq!(used, bytes.len());
    assert_eq!(c, first.checkpoint());
    assert!(c.nis_ring.len() == 15 && c.noise_updates.iter().all(|u| *u > 0), "the monitored state is exercised");
    let mut resumed = Iekf::resume(Arc::clone(first.setup()), &c).unwrap();
    drop(first);
    assert_eq!(resumed.steps(), 120);
    for (k, o) in obs.iter().enumerate().skip(120) {
        let t = (k + 1) as f64 * dt;
        let a = whole.step(t, o).unwrap();
        let b = resumed.step(t, o).unwrap();
        assert_eq!((a.status.0, a.nis.to_bits()), (b.status.0, b.nis.to_bits()), "step {k}");
        assert_eq!(bits(&whole), bits(&resumed), "step {k}");
    }
    assert_eq!(whole.noise_scale(0), resumed.noise_scale(0));
    assert_eq!(whole.torque_noise_scale(), resumed.torque_noise_scale());
}

#[test]
fn bad_checkpoints_are_errors() {
    let model = common::pendulum();
    let s = common::imu_sensors(&model, &common::PENDULUM_IMUS, 1e-4, 1e-2);
    let f = filter(model.clone(), s.clone(), 0.01);
    let mut bytes = Vec::new();
    f.checkpoint().write_bytes(&mut bytes);
    for cut in [0, 7, 8, 40, bytes.len() - 1] {
        let e = Checkpoint::read_bytes(&bytes[..cut]).unwrap_err().to_string();
        assert!(e.contains("checkpoint"), "{e}");
    }
    let mut wrong = bytes.clone();
    wrong[0] = b'X';
    assert!(Checkpoint::read_bytes(&wrong).unwrap_err().to_string().contains("not a kinefuse filter checkpoint"));
    // Another filter shape (two sensors fewer).
    let smaller = filter(model, s[..4].to_vec(), 0.01);
    let e = Iekf::resume(Arc::clone(smaller.setup()), &f.checkpoint()).unwrap_err().to_string();
    assert!(e.contains("6 sensors, this filter 9 and 4"), "{e}");
    let mut c = f.checkpoint();
    c.p[0] = f64::NAN;
    assert!(Iekf::resume(Arc::clone(f.setup()), &c).is_err());
}

#[test]
fn coasting_extrapolates_at_constant_speed_and_propagates_the_covariance() {
    let model = common::pendulum();
    let s = common::imu_sensors(&model, &common::PENDULUM_IMUS, 1e-4, 1e-2);
    let obs = readings(&model, &s, 30, 0.01);
    let mut f = filter(model, s, 0.01);
    for (k, o) in obs.iter().enumerate() {
        f.step((k + 1) as f64 * 0.01, o).unwrap();
    }
    let (x, p, t) = (f.state().clone(), f.covariance().clone(), f.time_s());
    let gap = 0.25;
    f.coast(t + gap).unwrap();
    let mut fm = DMatrix::<f64>::identity(9, 9);
    for j in 0..3 {
        fm[(j, 3 + j)] = gap;
    }
    let mut want = &fm * &p * fm.transpose();
    let q = [0.0, 0.0, 0.0, 1e-6, 1e-6, 1e-6, 0.05, 0.05, 0.05];
    let tau_scale = f.torque_noise_scale();
    for i in 0..9 {
        let adapt = if i >= 6 { tau_scale[i - 6] } else { 1.0 };
        want[(i, i)] += q[i] * gap / 0.01 * adapt;
    }
    for j in 0..3 {
        assert!((f.state()[j] - (x[j] + gap * x[3 + j])).abs() < 1e-15);
        assert_eq!(f.state()[3 + j], x[3 + j]);
        assert_eq!(f.state()[6 + j], x[6 + j]);
    }
    assert!((f.covariance() - &want).amax() < 1e-9 * want.amax(), "{}", (f.covariance() - &want).amax());
    assert!((f.time_s() - (t + gap)).abs() < 1e-15);
    // Not later: nothing happens; a NaN time is an error.
    let before = f.state().clone();
    f.coast(t).unwrap();
    assert_eq!(f.state(), &before);
    assert!(f.coast(f64::NAN).is_err());
}
