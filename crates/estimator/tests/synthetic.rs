//! Noise-free synthetic trials: the filter recovers q and τ from ideal IMU signals.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use kinefuse_estimator::*;
use kinefuse_model::{Data, Model, aba, imu_reading};
use nalgebra::{DMatrix, DVector};

/// Ideal gyro + accelerometer of the three pendulum IMUs along a trajectory driven by smooth torques.
struct Truth {
    t: Vec<f64>,
    x: Vec<Vec<f64>>,
    obs: Vec<Vec<Observation>>,
}

fn torque(t: f64) -> [f64; 3] {
    [1.5 * (2.0 * t).sin(), 0.8 * (3.1 * t + 0.5).sin(), 0.3 * (4.3 * t + 1.0).sin()]
}

fn simulate(model: &Model, sensors: &[SensorSpec], dt: f64, steps: usize) -> Truth {
    let n = model.nv;
    let mut data = Data::new(model);
    let mut rk = process::Rk4Scratch::new(n);
    let mut x = vec![0.3, -0.2, 0.4, 0.0, 0.5, -0.3, 0.0, 0.0, 0.0];
    let mut out = Truth { t: vec![], x: vec![], obs: vec![] };
    let sub = 50;
    for k in 0..=steps {
        let t = k as f64 * dt;
        let tau = torque(t);
        x[6..9].copy_from_slice(&tau);
        if k > 0 {
            // Torque held over each sample interval (zero-order hold, as actuators driven at the sample
            // rate are); integrate the interval finely.
            let mut xs = out.x[k - 1].clone();
            for _ in 0..sub {
                let mut next = xs.clone();
                let step = process::Integration { dt_s: dt / sub as f64, substeps: 1, damping: None };
                process::propagate(model, &mut data, &mut rk, step, &xs, &mut next);
                xs = next;
            }
            x[..6].copy_from_slice(&xs[..6]);
        }
        let _ = aba(model, &mut data, &x[..3], &x[3..6], &x[6..9]).unwrap();
        let mut obs = vec![];
        for (i, s) in sensors.iter().enumerate() {
            let r = match s.kind {
                SensorKind::Gyroscope { frame } => imu_reading(model, &data, frame).unwrap().gyro_radps,
                SensorKind::Accelerometer { frame } => imu_reading(model, &data, frame).unwrap().specific_force_mps2,
                _ => continue,
            };
            obs.push(Observation::vec3(i, [r.x, r.y, r.z]));
        }
        out.t.push(t);
        out.x.push(x.clone());
        out.obs.push(obs);
    }
    out
}

#[test]
fn noise_free_imu_trial_recovers_q_and_tau() {
    let model = common::pendulum();
    let sensors = common::imu_sensors(&model, &common::PENDULUM_IMUS, 1e-3f64.powi(2), 1e-2f64.powi(2));
    let dt = 0.01;
    let truth = simulate(&model, &sensors, dt, 300);
    let mut opts = FilterOptions::new(3, dt);
    opts.process_noise = DVector::from_vec(vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.05, 0.05, 0.05]);
    opts.substeps = 4;
    let setup = Arc::new(FilterSetup::new(model, sensors, opts).unwrap());
    let mut x0 = truth.x[0].clone();
    x0[6..9].fill(0.0); // torque unknown at start
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-4, 1e-4, 1e-4, 1e-2, 1e-2, 1e-2, 10.0, 10.0, 10.0]));
    let mut f = Iekf::new(setup, &x0, &p0, 0.0).unwrap();
    let (mut max_q, mut max_tau) = (0.0f64, 0.0f64);
    for k in 1..truth.t.len() {
        let r = f.step(truth.t[k], &truth.obs[k]).unwrap();
        assert_eq!(r.rows, 18);
        if truth.t[k] > 1.0 {
            let x = f.state();
            for j in 0..3 {
                max_q = max_q.max((x[j] - truth.x[k][j]).abs().to_degrees());
                max_tau = max_tau.max((x[6 + j] - truth.x[k][6 + j]).abs());
            }
        }
    }
    println!("max |q err| {max_q:.2e} deg, max |tau err| {max_tau:.2e} N m");
    assert!(max_q < 0.01, "q error {max_q} deg");
    assert!(max_tau < 1e-3, "tau error {max_tau} N m");
}

/// `tolerance_sigma`: the iterations stop once the step's largest component is below that many prior
/// standard deviations. Huge: every update stops after one iteration (the same bits as `max_iterations =
/// 1`); small: Gauss–Newton's fast convergence stops most updates before the maximum, within a hair of the
/// estimate that always runs it.
#[test]
fn tolerance_sigma_stops_the_iterations_once_the_step_is_small() {
    let model = common::pendulum();
    let sensors = common::imu_sensors(&model, &common::PENDULUM_IMUS, 1e-3f64.powi(2), 1e-2f64.powi(2));
    let dt = 0.01;
    let truth = simulate(&model, &sensors, dt, 150);
    let run = |iterations: usize, tolerance_sigma: f64| {
        let mut opts = FilterOptions::new(3, dt);
        opts.process_noise = DVector::from_vec(vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.05, 0.05, 0.05]);
        opts.max_iterations = iterations;
        opts.tolerance_sigma = tolerance_sigma;
        let setup = Arc::new(FilterSetup::new(model.clone(), sensors.clone(), opts).unwrap());
        let mut x0 = truth.x[0].clone();
        x0[6..9].fill(0.0);
        let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 10.0, 10.0, 10.0]));
        let mut f = Iekf::new(setup, &x0, &p0, 0.0).unwrap();
        let mut iterations_run = vec![];
        for k in 1..truth.t.len() {
            let r = f.step(truth.t[k], &truth.obs[k]).unwrap();
            assert_eq!(r.status.has(StepStatus::CONVERGED_EARLY), r.iterations < iterations);
            iterations_run.push(r.iterations);
        }
        (f.state().clone(), iterations_run)
    };
    let (one, _) = run(1, 0.0);
    let (huge, its) = run(4, 1e9);
    assert_eq!(huge, one);
    assert!(its.iter().all(|&i| i == 1));
    let (full, _) = run(4, 0.0);
    let (small, its) = run(4, 1e-3);
    let early = its.iter().filter(|&&i| i < 4).count();
    assert!(early * 10 >= its.len() * 9, "{early} of {} updates stopped early", its.len());
    let diff = (&small - &full).amax();
    assert!(diff < 1e-6, "stopping early moved the estimate by {diff}");
}
