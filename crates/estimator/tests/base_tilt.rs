//! The base-tilt states (`FilterOptions::base_tilt_state`): their axes, the yaw-gauge joints, the
//! measurement and process models against a model built with the tilted gravity, and setup errors.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use kinefuse_estimator::so3::exp_so3;
use kinefuse_estimator::{BaseTilt, FilterOptions, FilterSetup, Iekf, Observation, SensorKind, SensorSpec};
use kinefuse_model::{Model, Vec3, load_urdf};
use nalgebra::{DMatrix, DVector};

fn kuka() -> Model {
    load_urdf(common::data("tcma/models/iiwa7.urdf")).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0))
}

fn imus(model: &Model) -> Vec<SensorSpec> {
    let mut s = Vec::new();
    for k in 1..=6 {
        let frame = model.frame_id(&format!("imu_link_{k}")).unwrap();
        s.push(SensorSpec::new(format!("g{k}"), SensorKind::Gyroscope { frame }, DMatrix::identity(3, 3) * 1e-5));
        s.push(SensorSpec::new(format!("a{k}"), SensorKind::Accelerometer { frame }, DMatrix::identity(3, 3) * 1e-3));
    }
    s
}

#[test]
fn tilt_axes_are_the_horizontal_world_axes() {
    let close = |a: Vec3, b: [f64; 3]| (a - Vec3::from(b)).norm() < 1e-15;
    let [a, b] = BaseTilt::axes_for(&Vec3::new(0.0, -9.81, 0.0)).unwrap();
    assert!(close(a, [1.0, 0.0, 0.0]) && close(b, [0.0, 0.0, 1.0]), "Y up: {a:?} {b:?}");
    let [a, b] = BaseTilt::axes_for(&Vec3::new(0.0, 0.0, -9.81)).unwrap();
    assert!(close(a, [1.0, 0.0, 0.0]) && close(b, [0.0, 1.0, 0.0]), "Z up: {a:?} {b:?}");
    let g = Vec3::new(0.3, -9.7, 1.1);
    let [a, b] = BaseTilt::axes_for(&g).unwrap();
    for (u, v) in [(a, g), (b, g), (a, b)] {
        assert!(u.dot(&v).abs() < 1e-12 * v.norm(), "not orthogonal: {u:?} {v:?}");
    }
    assert!((a.norm() - 1.0).abs() < 1e-15 && (b.norm() - 1.0).abs() < 1e-15);
    assert!(BaseTilt::axes_for(&Vec3::zeros()).is_none());
}

#[test]
fn the_vertical_first_joint_is_the_yaw_gauge() {
    assert_eq!(BaseTilt::yaw_gauge_joints(&kuka(), 0.087), vec![0]);
    // The pendulum's joints are horizontal: no yaw gauge (the tilt about a horizontal first joint's axis is
    // held in the config instead, see kinefuse-config's base_tilt test).
    let pendulum =
        load_urdf(common::data("tcma/models/pendulum.urdf")).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0));
    assert!(BaseTilt::yaw_gauge_joints(&pendulum, 0.087).is_empty());
}

/// With the tilt states at θ, the predicted readings and the prediction step are those of a model built
/// with gravity `Exp(θ_a e_a + θ_b e_b) g₀`, bit for bit; the tilt changes the accelerometers (and q̈),
/// never the gyroscopes at the same state.
#[test]
fn tilt_state_equals_a_model_with_the_tilted_gravity() {
    let model = kuka();
    let n = model.nv;
    let mut opts = FilterOptions::new(n, 0.01);
    opts.base_tilt_state = Some(3 * n);
    opts.process_noise = DVector::from_vec([opts.process_noise.as_slice(), &[0.0, 0.0]].concat());
    let tilted = Arc::new(FilterSetup::new(model.clone(), imus(&model), opts).unwrap());
    let t = tilted.base_tilt.clone().unwrap();
    let theta = [0.02, -0.015];
    let g = exp_so3(&(t.axes[0] * theta[0] + t.axes[1] * theta[1])) * model.gravity;
    let reference_model = model.clone().with_gravity(g);
    let reference = Arc::new(
        FilterSetup::new(reference_model.clone(), imus(&reference_model), FilterOptions::new(n, 0.01)).unwrap(),
    );
    let level = Arc::new(FilterSetup::new(model.clone(), imus(&model), FilterOptions::new(n, 0.01)).unwrap());

    let xj = [0.3, -0.4, 0.2, 0.9, -0.5, 0.7, 0.2, -0.1, 0.3, 0.4, -0.2, 0.1, 1.0, -20.0, 3.0, 5.0, 0.2, -0.1];
    let x_tilt = [&xj[..], &theta].concat();
    let p = |d: usize| DMatrix::identity(d, d) * 1e-3;
    let mut f_tilt = Iekf::new(Arc::clone(&tilted), &x_tilt, &p(3 * n + 2), 0.0).unwrap();
    let mut f_ref = Iekf::new(Arc::clone(&reference), &xj, &p(3 * n), 0.0).unwrap();
    let mut f_level = Iekf::new(Arc::clone(&level), &xj, &p(3 * n), 0.0).unwrap();
    let all: Vec<usize> = (0..12).collect();
    let (mut h_tilt, mut h_ref, mut h_level) = (Vec::new(), Vec::new(), Vec::new());
    f_tilt.predict_readings(&all, &mut h_tilt).unwrap();
    f_ref.predict_readings(&all, &mut h_ref).unwrap();
    f_level.predict_readings(&all, &mut h_level).unwrap();
    assert_eq!(h_tilt, h_ref);
    for k in 0..6 {
        let (g, a) = (6 * k..6 * k + 3, 6 * k + 3..6 * k + 6);
        assert_eq!(h_tilt[g.clone()], h_level[g]);
        let d: f64 = h_tilt[a.clone()].iter().zip(&h_level[a]).map(|(u, v)| (u - v).abs()).sum();
        // Partly cancelled: the tilted gravity also changes q̈ at the same τ.
        assert!(d > 0.01, "accelerometer {k} must see the tilt: {d}");
    }
    // One prediction step (no measurements): the joint states evolve as under the tilted model.
    f_tilt.step(0.01, &[] as &[Observation]).unwrap();
    f_ref.step(0.01, &[] as &[Observation]).unwrap();
    assert_eq!(&f_tilt.state().as_slice()[..3 * n], f_ref.state().as_slice());
    assert_eq!(&f_tilt.state().as_slice()[3 * n..], &theta);
    // The tilt drives q̈, so the predicted covariance couples it to the joint velocities, on both process
    // Jacobian paths, and the two agree to the order of the linearisation.
    let coupling = |f: &Iekf| -> Vec<f64> {
        let pc = f.covariance();
        (n..2 * n).flat_map(|i| [pc[(i, 3 * n)], pc[(i, 3 * n + 1)]]).collect()
    };
    let flow = coupling(&f_tilt);
    assert!(flow.iter().map(|v| v.abs()).sum::<f64>() > 1e-8, "P(qd, tilt) = {flow:?}");
    let mut opts = tilted.options.clone();
    opts.process_jacobian = kinefuse_estimator::ProcessJacobian::Linearised;
    let lin_setup = Arc::new(FilterSetup::new(model.clone(), imus(&model), opts).unwrap());
    let mut f_lin = Iekf::new(lin_setup, &x_tilt, &p(3 * n + 2), 0.0).unwrap();
    f_lin.step(0.01, &[] as &[Observation]).unwrap();
    let lin = coupling(&f_lin);
    // (Observed: within 1.5 % of the largest entry at these velocities; without the tilt columns in the
    // linearised path its coupling would be 0.)
    let scale = flow.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (a, b) in flow.iter().zip(&lin) {
        assert!((a - b).abs() < 0.02 * scale, "Flow {flow:?} vs Linearised {lin:?}");
    }
}

#[test]
fn tilt_state_index_must_follow_the_sensor_blocks() {
    let model = kuka();
    let n = model.nv;
    let mut opts = FilterOptions::new(n, 0.01);
    opts.base_tilt_state = Some(3 * n + 1);
    opts.process_noise = DVector::zeros(3 * n + 2);
    let e = FilterSetup::new(model.clone(), imus(&model), opts).unwrap_err().to_string();
    assert!(e.contains("base-tilt states must follow"), "{e}");
    let mut opts = FilterOptions::new(n, 0.01);
    opts.base_tilt_state = Some(3 * n);
    let e = FilterSetup::new(model.clone(), imus(&model), opts).unwrap_err().to_string();
    assert!(e.contains("process noise must have 20"), "{e}");
}
