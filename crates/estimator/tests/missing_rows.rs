//! Missing data changes nothing but the rows used: an occluded (NaN) marker is the same as a marker that
//! was not observed at all, bit for bit, and only the report's `rows` and `DROPPED_NON_FINITE` tell them
//! apart. Also: the number of Jacobian threads does not change a step.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use kinefuse_estimator::{
    FilterOptions, FilterSetup, Iekf, Observation, SensorKind, SensorSpec, StepReport, StepStatus,
};
use kinefuse_model::Se3;
use nalgebra::{DMatrix, DVector};

const DT: f64 = 1.0 / 128.0;
/// The 16 markers of `config/tcma/pendulum-imu-markers.toml`.
const MARKERS: [&str; 16] = [
    "StaticO", "StaticX", "StaticY", "UpperO", "UpperX", "UpperY", "Upper4", "MiddleO", "MiddleX", "MiddleY",
    "Middle5", "LowerO", "LowerX", "LowerY", "Lower4", "Lower6",
];

/// IMUs, the markers (except `skip`), zero-torque rows: the TCMA IMU + markers setup.
fn setup_without(skip: Option<&str>, threads: usize) -> Arc<FilterSetup> {
    let model = common::pendulum();
    let mut s = common::imu_sensors(&model, &common::PENDULUM_IMUS, 3e-4, 3e-2);
    for m in MARKERS.iter().filter(|m| Some(**m) != skip) {
        let frame = model.frame_id(&format!("marker_{m}")).unwrap();
        s.push(SensorSpec::new(
            format!("marker.{m}"),
            SensorKind::Marker { frame, camera_m_world: Se3::IDENTITY },
            DMatrix::identity(3, 3) * 4e-5,
        ));
    }
    for j in 0..3 {
        s.push(SensorSpec::new(
            format!("zero_torque.q{}", j + 1),
            SensorKind::ZeroTorque { joint: j, from_s: f64::NEG_INFINITY },
            DMatrix::from_element(1, 1, 15.5),
        ));
    }
    let mut o = FilterOptions::new(3, DT);
    o.threads = threads;
    Arc::new(FilterSetup::new(model, s, o).unwrap())
}

/// A smooth "true" motion (not necessarily dynamically consistent: only equality is tested here).
fn x_true(t: f64) -> Vec<f64> {
    let (w1, w2, w3) = (2.0, 2.7, 3.3);
    vec![
        0.4 * (w1 * t).sin(),
        -0.3 * (w2 * t + 0.3).sin(),
        0.5 * (w3 * t + 0.6).sin(),
        0.4 * w1 * (w1 * t).cos(),
        -0.3 * w2 * (w2 * t + 0.3).cos(),
        0.5 * w3 * (w3 * t + 0.6).cos(),
        0.3 * (t).cos(),
        -0.2,
        0.05,
    ]
}

/// Noise-free readings of every observed sensor of `setup` at `t` (by name, so that the same readings go
/// to setups whose sensor indices differ).
fn readings(setup: &Arc<FilterSetup>, t: f64) -> Vec<(String, [f64; 3])> {
    let mut f = Iekf::new(Arc::clone(setup), &x_true(t), &DMatrix::identity(9, 9), t).unwrap();
    let idx: Vec<usize> = (0..setup.sensors.len()).filter(|&i| !setup.sensors[i].kind.is_virtual()).collect();
    let mut out = Vec::new();
    f.predict_readings(&idx, &mut out).unwrap();
    let mut off = 0;
    let mut r = Vec::new();
    for i in idx {
        let d = setup.sensors[i].kind.dim();
        let mut v = [0.0; 3];
        v[..d].copy_from_slice(&out[off..off + d]);
        off += d;
        r.push((setup.sensors[i].name.clone(), v));
    }
    r
}

fn to_obs(setup: &FilterSetup, r: &[(String, [f64; 3])]) -> Vec<Observation> {
    r.iter().filter_map(|(name, v)| setup.sensor_index(name).map(|i| Observation::vec3(i, *v))).collect()
}

fn x0_p0() -> (Vec<f64>, DMatrix<f64>) {
    let mut x0 = x_true(0.0);
    x0[0] += 0.02;
    x0[6..9].fill(0.0);
    let p0 = DMatrix::from_diagonal(&DVector::from_vec(vec![1e-2, 1e-2, 1e-2, 0.1, 0.1, 0.1, 1.0, 1.0, 1.0]));
    (x0, p0)
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn assert_same_filter(a: &Iekf, b: &Iekf, what: &str) {
    assert!(
        same_bits(a.state().as_slice(), b.state().as_slice()),
        "{what}: states differ\n{}\n{}",
        a.state(),
        b.state()
    );
    assert!(same_bits(a.covariance().as_slice(), b.covariance().as_slice()), "{what}: covariances differ");
    assert_eq!(a.time_s().to_bits(), b.time_s().to_bits());
}

fn assert_same_report(a: &StepReport, b: &StepReport, what: &str) {
    assert_eq!(
        (a.t_s.to_bits(), a.rows, a.iterations, a.nis.to_bits()),
        (b.t_s.to_bits(), b.rows, b.iterations, b.nis.to_bits()),
        "{what}: {a:?} vs {b:?}"
    );
}

const STEPS: usize = 40;
const GAP: std::ops::Range<usize> = 10..14;

/// Runs `STEPS` steps of three filters on the same readings:
/// `full` sees every marker; `nan` gets `bad(values)` for marker `name` during `GAP`; `omit` gets no
/// observation of it during `GAP`. `nan` and `omit` must agree bit for bit at every step.
fn run_gap(name: &str, bad: fn([f64; 3]) -> [f64; 3]) {
    let setup = setup_without(None, 1);
    let (x0, p0) = x0_p0();
    let mut full = Iekf::new(Arc::clone(&setup), &x0, &p0, 0.0).unwrap();
    let mut nan = Iekf::new(Arc::clone(&setup), &x0, &p0, 0.0).unwrap();
    let mut omit = Iekf::new(Arc::clone(&setup), &x0, &p0, 0.0).unwrap();
    let all_rows = 18 + 3 * MARKERS.len() + 3;
    let key = format!("marker.{name}");
    for k in 1..=STEPS {
        let t = k as f64 * DT;
        let r = readings(&setup, t);
        let obs = to_obs(&setup, &r);
        let rf = full.step(t, &obs).unwrap();
        assert_eq!((rf.rows, rf.status), (all_rows, StepStatus(0)), "step {k}");
        let in_gap = GAP.contains(&k);
        let i = setup.sensor_index(&key).unwrap();
        let obs_nan: Vec<Observation> = obs
            .iter()
            .map(|o| if in_gap && o.sensor == i { Observation::vec3(i, bad(o.values)) } else { *o })
            .collect();
        let obs_omit: Vec<Observation> = obs.iter().filter(|o| !(in_gap && o.sensor == i)).copied().collect();
        let rn = nan.step(t, &obs_nan).unwrap();
        let ro = omit.step(t, &obs_omit).unwrap();
        let what = format!("{name}, step {k}");
        assert_same_report(&rn, &ro, &what);
        assert_same_filter(&nan, &omit, &what);
        if in_gap {
            assert_eq!(rn.rows, all_rows - 3, "{what}");
            assert!(rn.status.has(StepStatus::DROPPED_NON_FINITE), "{what}: {:?}", rn.status);
            assert_eq!(rn.status.0 & !StepStatus::DROPPED_NON_FINITE, 0, "{what}: {:?}", rn.status);
            assert_eq!(ro.status, StepStatus(0), "{what}: nothing was dropped from the omitted list");
        } else {
            assert_eq!((rn.rows, rn.status), (all_rows, StepStatus(0)), "{what}");
        }
    }
    // The marker mattered: without it the estimate is different (else the comparison proves nothing).
    let d = (full.state() - nan.state()).amax();
    assert!(d > 1e-9, "{name}: leaving the marker out changed nothing ({d:e})");
}

#[test]
fn nan_marker_equals_omitted_marker() {
    run_gap("UpperX", |_| [f64::NAN; 3]);
    // One NaN coordinate drops the whole block.
    run_gap("Lower6", |v| [v[0], f64::NAN, v[2]]);
    // Infinity is non-finite as well.
    run_gap("MiddleO", |v| [v[0], v[1], f64::INFINITY]);
}

#[test]
fn nan_marker_equals_a_setup_without_that_marker() {
    // The same comparison against a setup that does not have the marker at all (other sensor indices,
    // smaller workspace). Bitwise: the stacked rows, R and every product are the same numbers in the same
    // order; only the leading dimensions of the scratch matrices differ, which changes no arithmetic.
    let with = setup_without(None, 1);
    let without = setup_without(Some("UpperY"), 1);
    let (x0, p0) = x0_p0();
    let mut a = Iekf::new(Arc::clone(&with), &x0, &p0, 0.0).unwrap();
    let mut b = Iekf::new(Arc::clone(&without), &x0, &p0, 0.0).unwrap();
    let i = with.sensor_index("marker.UpperY").unwrap();
    for k in 1..=20 {
        let t = k as f64 * DT;
        let r = readings(&with, t);
        let obs_a: Vec<Observation> = to_obs(&with, &r)
            .into_iter()
            .map(|o| if o.sensor == i { Observation::vec3(i, [f64::NAN; 3]) } else { o })
            .collect();
        let obs_b = to_obs(&without, &r);
        assert_eq!(obs_b.len(), obs_a.len() - 1);
        let ra = a.step(t, &obs_a).unwrap();
        let rb = b.step(t, &obs_b).unwrap();
        assert_same_report(&ra, &rb, &format!("step {k}"));
        assert!(ra.status.has(StepStatus::DROPPED_NON_FINITE) && rb.status == StepStatus(0));
        assert_eq!(ra.rows, 18 + 45 + 3);
        assert_same_filter(&a, &b, &format!("step {k}"));
    }
}

#[test]
fn all_observations_missing_leaves_only_virtual_rows() {
    // Every real block NaN: only the 3 zero-torque rows remain — the same as a step with no observations.
    let setup = setup_without(None, 1);
    let (x0, p0) = x0_p0();
    let mut a = Iekf::new(Arc::clone(&setup), &x0, &p0, 0.0).unwrap();
    let mut b = Iekf::new(Arc::clone(&setup), &x0, &p0, 0.0).unwrap();
    let obs: Vec<Observation> =
        to_obs(&setup, &readings(&setup, DT)).into_iter().map(|o| Observation::vec3(o.sensor, [f64::NAN; 3])).collect();
    let ra = a.step(DT, &obs).unwrap();
    let rb = b.step(DT, &[]).unwrap();
    assert_eq!(ra.rows, 3);
    assert!(ra.status.has(StepStatus::DROPPED_NON_FINITE) && !ra.status.has(StepStatus::PREDICT_ONLY));
    assert_same_report(&ra, &rb, "all NaN");
    assert_same_filter(&a, &b, "all NaN");
}

#[test]
fn jacobian_threads_do_not_change_results() {
    // docs/config.md: "Results do not depend on it" (`threads`). Each column is computed by the same code
    // whichever thread runs it, so the steps must agree bit for bit.
    let one = setup_without(None, 1);
    let two = setup_without(None, 2);
    let (x0, p0) = x0_p0();
    let mut a = Iekf::new(Arc::clone(&one), &x0, &p0, 0.0).unwrap();
    let mut b = Iekf::new(Arc::clone(&two), &x0, &p0, 0.0).unwrap();
    for k in 1..=15 {
        let t = k as f64 * DT;
        let obs = to_obs(&one, &readings(&one, t));
        let ra = a.step(t, &obs).unwrap();
        let rb = b.step(t, &obs).unwrap();
        assert_same_report(&ra, &rb, &format!("step {k}"));
        assert_same_filter(&a, &b, &format!("threads, step {k}"));
    }
}

/// Regression: two observations of the same sensor in one step overflow the workspace sized by
/// `FilterSetup::max_rows`; the workspace used to be regrown mid-step, losing the prediction (x = 0,
/// P = 0). It now grows before predicting. Expected: the same as two identical sensors observed once.
#[test]
fn repeated_sensor_in_one_step_equals_two_identical_sensors() {
    let model = common::pendulum();
    let frame = model.frame_id("imu_lower").unwrap();
    let gyro = |n: &str| SensorSpec::new(n, SensorKind::Gyroscope { frame }, DMatrix::identity(3, 3) * 3e-4);
    let o = FilterOptions::new(3, DT);
    let single = Arc::new(FilterSetup::new(model.clone(), vec![gyro("g")], o.clone()).unwrap());
    let double = Arc::new(FilterSetup::new(model, vec![gyro("g"), gyro("g2")], o).unwrap());
    let (x0, p0) = x0_p0();
    let mut a = Iekf::new(single, &x0, &p0, 0.0).unwrap();
    let mut b = Iekf::new(double, &x0, &p0, 0.0).unwrap();
    let v = [0.1, -0.2, 0.3];
    let ra = a.step(DT, &[Observation::vec3(0, v), Observation::vec3(0, v)]).unwrap();
    let rb = b.step(DT, &[Observation::vec3(0, v), Observation::vec3(1, v)]).unwrap();
    assert_eq!(ra.rows, 6);
    assert!(a.state().amax() > 0.1, "state reset to {:?}, P max {}", a.state().as_slice(), a.covariance().amax());
    let d = (a.state() - b.state()).amax();
    assert!(d < 1e-12, "repeated observation: {} vs {} ({rb:?})", a.state(), b.state());
}
