//! What `Iekf::step` promises besides the estimate: refused steps leave the filter untouched, and a
//! step at the filter's own time predicts nothing.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use kinefuse_estimator::{EstimatorError, FilterOptions, FilterSetup, Iekf, Observation, StepStatus};
use nalgebra::{DMatrix, DVector};

const DT: f64 = 1.0 / 128.0;

fn setup() -> Arc<FilterSetup> {
    let model = common::pendulum();
    let s = common::imu_sensors(&model, &["imu_upper", "imu_lower"], 3e-4, 3e-2);
    Arc::new(FilterSetup::new(model, s, FilterOptions::new(3, DT)).unwrap())
}

fn filter(setup: &Arc<FilterSetup>) -> Iekf {
    let x0 = [0.2, -0.1, 0.3, 0.5, 0.0, -0.4, 0.1, 0.0, 0.0];
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-3, 1e-3, 1e-3, 1e-2, 1e-2, 1e-2, 1.0, 1.0, 1.0]));
    Iekf::new(Arc::clone(setup), &x0, &p0, 0.0).unwrap()
}

fn obs() -> Vec<Observation> {
    vec![
        Observation::vec3(0, [0.0, 0.0, 0.5]),
        Observation::vec3(1, [1.0, 9.7, 0.0]),
        Observation::vec3(2, [0.0, 0.0, 0.1]),
        Observation::vec3(3, [-2.0, 9.5, 0.1]),
    ]
}

fn snapshot(f: &Iekf) -> (Vec<u64>, Vec<u64>, u64, u64) {
    (
        f.state().iter().map(|v| v.to_bits()).collect(),
        f.covariance().iter().map(|v| v.to_bits()).collect(),
        f.time_s().to_bits(),
        f.steps(),
    )
}

#[test]
fn refused_steps_leave_the_filter_untouched() {
    let setup = setup();
    let mut a = filter(&setup);
    let mut b = filter(&setup);
    a.step(DT, &obs()).unwrap();
    b.step(DT, &obs()).unwrap();
    let before = snapshot(&a);

    // Time going backwards (and a non-finite time).
    match a.step(0.5 * DT, &obs()) {
        Err(EstimatorError::TimeWentBackwards { t_s, filter_t_s }) => assert_eq!((t_s, filter_t_s), (0.5 * DT, DT)),
        other => panic!("expected TimeWentBackwards, got {other:?}"),
    }
    assert_eq!(snapshot(&a), before);
    assert!(a.step(f64::NAN, &obs()).is_err());
    assert_eq!(snapshot(&a), before);
    // An observation for a sensor the setup does not have (after a valid one: nothing is half applied).
    let mut bad = obs();
    bad.push(Observation::vec3(7, [0.0; 3]));
    match a.step(2.0 * DT, &bad) {
        Err(EstimatorError::UnknownSensor { index, count }) => assert_eq!((index, count), (7, 4)),
        other => panic!("expected UnknownSensor, got {other:?}"),
    }
    assert_eq!(snapshot(&a), before, "a refused step changed the filter");

    // And the next valid step is the one an untouched filter takes.
    let ra = a.step(2.0 * DT, &obs()).unwrap();
    let rb = b.step(2.0 * DT, &obs()).unwrap();
    assert_eq!(snapshot(&a), snapshot(&b));
    assert_eq!((ra.rows, ra.nis.to_bits(), ra.status), (rb.rows, rb.nis.to_bits(), rb.status));
}

#[test]
fn a_step_at_the_same_time_predicts_nothing() {
    // dt = 0 (a second measurement at the same time): no prediction and no process noise, so a step
    // without rows leaves x and P exactly as they are.
    let setup = setup();
    let mut f = filter(&setup);
    f.step(DT, &obs()).unwrap();
    let (x, p, t, n) = snapshot(&f);
    let r = f.step(DT, &[]).unwrap();
    assert!(r.status.has(StepStatus::PREDICT_ONLY) && r.rows == 0);
    assert_eq!(snapshot(&f), (x, p, t, n + 1));
    // With rows it is a plain update of the current estimate: P shrinks, nothing is added.
    let tr_before = f.covariance().trace();
    f.step(DT, &obs()).unwrap();
    assert!(f.covariance().trace() < tr_before);
    // A step forward without rows adds Q·dt/dt_nominal to the propagated P. τ is carried over unchanged
    // (its rows of G are exactly e_τ), so with P0 diagonal its block is P0_ττ + Q·dt/dt_nominal exactly
    // (to rounding): here a half step, 1 + 0.5·1.
    let mut g = filter(&setup);
    let p0 = g.covariance().clone();
    g.step(0.5 * DT, &[]).unwrap();
    for j in 6..9 {
        let want = p0[(j, j)] + setup.options.process_noise[j] * 0.5;
        let v = g.covariance()[(j, j)];
        assert!((v - want).abs() < 1e-12, "τ variance {v}, expected {want}");
    }
}
