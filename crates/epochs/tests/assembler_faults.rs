//! Faulty input streams fed to the live epoch assembly: duplicated and out-of-order samples, NaN time
//! stamps, ±∞ values, a clock jump, a dropout and a burst. Every fault is counted, nothing panics, the
//! released epochs stay strictly increasing in time with finite stamps, and a filter stepped on them keeps
//! a finite state.
#![allow(clippy::unwrap_used)]

use std::path::PathBuf;
use std::sync::Arc;

use kinefuse_epochs::{Assembler, Epoch, Window};

fn built() -> (kinefuse_config::Built, f64) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let cfg = kinefuse_config::load(root.join("config/pipeline/pendulum-estimator.toml")).unwrap();
    let b = kinefuse_config::build(&cfg, None).unwrap();
    (b, cfg.filter.dt_s)
}

const IMUS: [&str; 3] = ["imu_upper", "imu_middle", "imu_lower"];
const REST: [f64; 3] = [0.0, 9.81, 0.0];

fn push_row(a: &mut Assembler, row: u64, t: f64, gyro: [f64; 3], out: &mut Vec<Epoch>) {
    for n in IMUS {
        a.push_imu(row, t, n, gyro, REST);
        out.extend(a.pop_ready());
    }
}

fn check(epochs: &[Epoch]) {
    for w in epochs.windows(2) {
        assert!(w[1].t_s > w[0].t_s, "epochs not increasing: {} then {}", w[0].t_s, w[1].t_s);
    }
    assert!(epochs.iter().all(|e| e.t_s.is_finite()));
}

#[test]
fn imu_faults_are_counted_and_dropped() {
    let (b, dt) = built();
    let mut a = Assembler::new(&b, Window::default(), 0.5 * dt, false, false);
    let mut out = Vec::new();
    let mut row = 0u64;
    let mut t = 0.0;
    for _ in 0..20 {
        push_row(&mut a, row, t, [0.0; 3], &mut out);
        row += 1;
        t += dt;
    }
    // Duplicate of the last row (same id) and of an old one.
    push_row(&mut a, row - 1, t - dt, [0.0; 3], &mut out);
    push_row(&mut a, 3, 3.0 * dt, [0.0; 3], &mut out);
    // A new row id with an earlier time (out of order) and one with the same time as the last (duplicate).
    push_row(&mut a, row, t - 5.0 * dt, [0.0; 3], &mut out);
    push_row(&mut a, row + 1, t - dt, [0.0; 3], &mut out);
    // NaN time stamp.
    push_row(&mut a, row + 2, f64::NAN, [0.0; 3], &mut out);
    row += 3;
    // ±∞ values (kept as missing data).
    push_row(&mut a, row, t, [f64::INFINITY, 0.0, 0.0], &mut out);
    row += 1;
    t += dt;
    // A dropout of 30 rows, then a clock jump of 5 s, then a burst of 50 rows at once.
    row += 30;
    t += 30.0 * dt;
    push_row(&mut a, row, t, [0.0; 3], &mut out);
    row += 1;
    t += 5.0;
    for _ in 0..50 {
        push_row(&mut a, row, t, [0.0; 3], &mut out);
        row += 1;
        t += dt;
    }
    a.end_imu();
    out.extend(a.pop_ready());
    assert!(a.is_drained());
    check(&out);
    let f = *a.faults();
    assert_eq!(f.non_finite_time, 3, "{f:?}");
    assert_eq!(f.duplicate, 3 * 3, "{f:?}");
    assert_eq!(f.out_of_order, 3, "{f:?}");
    assert_eq!(f.non_finite_values, 3, "{f:?}");
    assert_eq!(f.clock_jumps, 1, "{f:?}");
    assert_eq!(out.len(), 20 + 1 + 1 + 50);

    // A filter stepped on the epochs (predicting through the gaps) stays finite.
    let setup = Arc::new(b.setup.clone());
    let mut f = kinefuse_estimator::Iekf::new(setup, b.initial.x0.as_slice(), &b.initial.p0, out[0].t_s - dt).unwrap();
    for e in &out {
        let _ = f.step(e.t_s, &e.obs);
        assert!(f.state().iter().all(|v| v.is_finite()), "state became non-finite at t = {}", e.t_s);
    }
}

#[test]
fn marker_faults_are_counted_and_dropped() {
    let (b, dt) = built();
    let mut a = Assembler::new(&b, Window::default(), 0.5 * dt, true, false);
    let names: Vec<String> = b.markers.iter().map(|(n, _)| n.clone()).collect();
    let frame = |a: &mut Assembler, t: f64, v: f64| a.push_markers(t, names.iter().map(|n| (n.as_str(), [v; 3])));
    let mut out = Vec::new();
    for k in 0..10 {
        let t = k as f64 * dt;
        frame(&mut a, t, 0.1);
        push_row(&mut a, k, t, [0.0; 3], &mut out);
    }
    frame(&mut a, 9.0 * dt, 0.1); // duplicate
    frame(&mut a, 2.0 * dt, 0.1); // out of order
    frame(&mut a, f64::NAN, 0.1); // NaN time
    frame(&mut a, 10.0 * dt, f64::NEG_INFINITY); // kept, missing data
    for k in 10..20 {
        let t = k as f64 * dt;
        frame(&mut a, t + 1e-4, f64::NAN);
        push_row(&mut a, k, t, [0.0; 3], &mut out);
    }
    a.end_imu();
    a.end_markers();
    out.extend(a.pop_ready());
    check(&out);
    let f = *a.faults();
    assert_eq!((f.duplicate, f.out_of_order, f.non_finite_time), (1, 1, 1), "{f:?}");
    assert!(a.is_drained());
}

#[test]
fn a_silent_imu_does_not_make_the_markers_late() {
    let (b, dt) = built();
    let mut a = Assembler::new(&b, Window::default(), 0.5 * dt, true, false);
    let names: Vec<String> = b.markers.iter().map(|(n, _)| n.clone()).collect();
    let mut out = Vec::new();
    // Markers flow, no IMU yet: nothing is blocked by the markers.
    for k in 0..5 {
        a.push_markers(k as f64 * dt, names.iter().map(|n| (n.as_str(), [0.1; 3])));
    }
    assert!(!a.blocked_by_secondary());
    // IMU rows run ahead of the markers: the markers hold the epochs back.
    for k in 0..20 {
        push_row(&mut a, k, k as f64 * dt, [0.0; 3], &mut out);
    }
    assert!(a.blocked_by_secondary());
}

fn push_marker(a: &mut Assembler, t: f64, out: &mut Vec<Epoch>) {
    a.push_markers(t, [("StaticO", [0.0, 0.0, 0.5])]);
    out.extend(a.pop_ready());
}

/// A live run gives up on a marker stream later than its wait bound: the epochs go on without it, its
/// frames for released epochs are counted as late, and once it is waited for again (`readmit`, which the
/// estimator does when the stream's lag is small again) the epochs wait for its frames.
#[test]
fn a_given_up_marker_stream_can_be_waited_for_again() {
    let (b, dt) = built();
    let mut a = Assembler::new(&b, Window::default(), 0.5 * dt, true, false);
    let mut out = Vec::new();
    for row in 0..50u64 {
        let t = row as f64 * dt;
        push_row(&mut a, row, t, [0.0; 3], &mut out);
        if row < 10 {
            push_marker(&mut a, t, &mut out);
        }
    }
    let released = out.len();
    assert!((8..=10).contains(&released), "{released} epochs released before the markers stopped");
    assert!(a.blocked_by(true) && a.blocked_by_secondary() && !a.blocked_by(false));
    assert!(!a.readmit(true), "not given up yet");
    a.give_up_on(true);
    assert!(!a.waits_for(true) && !a.blocked_by(true));
    out.extend(a.pop_ready());
    assert!(out.len() >= 47, "given up: {} epochs released", out.len());
    // A frame of an epoch already released: too late, dropped and counted; its lag is what the estimator
    // watches.
    push_marker(&mut a, 45.0 * dt, &mut out);
    assert_eq!(a.faults().late, 1);
    assert!((a.lag_s(true).unwrap() - 4.0 * dt).abs() < 1e-12, "lag {:?}", a.lag_s(true));
    assert!(a.readmit(true) && a.waits_for(true) && a.readmitted() == 1);
    // Waited for again: the IMU epochs after its last frame wait for the next one.
    let before = out.len();
    for row in 50..60u64 {
        push_row(&mut a, row, row as f64 * dt, [0.0; 3], &mut out);
    }
    assert_eq!(out.len(), before, "epochs released without waiting for the readmitted stream");
    push_marker(&mut a, 55.0 * dt, &mut out);
    push_marker(&mut a, 58.0 * dt, &mut out);
    let t_released = out.last().unwrap().t_s;
    assert!((t_released - 57.0 * dt).abs() < 1e-9, "released up to {t_released} s, not to the frame at 58 dt");
    let with_marker: Vec<f64> =
        out[before..].iter().filter(|e| e.obs.iter().any(|o| o.values == [0.0, 0.0, 0.5])).map(|e| e.t_s).collect();
    assert_eq!(with_marker.len(), 1, "the frame at 55 dt fused once: {with_marker:?}");
    assert!((with_marker[0] - 55.0 * dt).abs() < 1e-9);
    check(&out);
    // A real end of a given-up stream is final.
    a.give_up_on(true);
    a.end_markers();
    assert!(!a.readmit(true));
}
