//! `[base-tilt]` on a synthetic KUKA iiwa 7 trial whose gravity is tilted 1.17° from the model's vertical
//! (a robot on a table that is not level; the real T2/T3 recordings show such a tilt). The robot hangs
//! from the ceiling (gravity +Y) so that open-loop sine torques give a bounded, rich motion. The
//! estimator gets the level model and must recover the tilt (< 0.05° per axis, truth inside 3σ), track
//! as well as a filter given the true gravity, keep the vertical first joint as the yaw gauge with a
//! static start, write the tilt with `kinefuse calibrate`, and reproduce the plain filter bit for bit when
//! switched off.
#![allow(clippy::unwrap_used)]

mod common;

use common::kuka::{G_LEVEL, Q0, config, trial};
use common::{TempDir, q_rmsd_after, same_bits, toml_path};
use kinefuse_batch::calibrate::{CalibrateOptions, calibrate};
use kinefuse_batch::run::{EstimateOptions, Outcome, estimate};
use kinefuse_config::AugmentKind;
use kinefuse_estimator::BaseTilt;
use kinefuse_estimator::so3::exp_so3;
use kinefuse_model::Vec3;

/// The true tilt about world X and Z, degrees.
const TILT_DEG: [f64; 2] = [1.0, -0.6];

fn tilted_gravity() -> Vec3 {
    let g0 = Vec3::from(G_LEVEL);
    let [ea, eb] = BaseTilt::axes_for(&g0).unwrap();
    exp_so3(&(ea * TILT_DEG[0].to_radians() + eb * TILT_DEG[1].to_radians())) * g0
}

fn known_q0() -> String {
    format!("q-rad = {Q0:?}\np0 = {{ q = 1e-4, qd = 1e-4, tau = 1.0 }}")
}

fn run(path: &std::path::Path) -> Outcome {
    estimate(path, &EstimateOptions::default(), &mut |_, _| {}).unwrap()
}

/// The final tilt estimate and its σ, degrees.
fn tilt_of(o: &Outcome) -> ([f64; 2], [f64; 2]) {
    let a = o.built.augmented.iter().find(|a| a.kind == AugmentKind::BaseTilt).unwrap();
    let (x, sd) = (o.result.x.last().unwrap(), o.result.sd.last().unwrap());
    ([x[a.state].to_degrees(), x[a.state + 1].to_degrees()], [sd[a.state].to_degrees(), sd[a.state + 1].to_degrees()])
}

#[test]
fn base_tilt_is_recovered_and_tracking_returns_to_the_true_gravity_filter() {
    let dir = TempDir::new("base_tilt");
    let truth = trial(&dir, tilted_gravity(), 0.0);
    let level = Vec3::from(G_LEVEL);
    let ideal = run(&config(&dir, "ideal.toml", tilted_gravity(), &known_q0(), ""));
    let plain = run(&config(&dir, "plain.toml", level, &known_q0(), ""));
    let tilt = run(&config(&dir, "tilt.toml", level, &known_q0(), "[base-tilt]\nsigma0-deg = 3"));
    let (est, sd) = tilt_of(&tilt);
    for i in 0..2 {
        let err = (est[i] - TILT_DEG[i]).abs();
        assert!(err < 0.05, "tilt axis {i}: {:.4}° vs true {}° (σ {:.4}°)", est[i], TILT_DEG[i], sd[i]);
        assert!(err < 3.0 * sd[i] + 0.005, "tilt axis {i}: error {err:.4}° outside 3σ = {:.4}°", 3.0 * sd[i]);
    }
    let (r_ideal, r_plain, r_tilt) =
        (q_rmsd_after(&ideal, &truth, 2.0), q_rmsd_after(&plain, &truth, 2.0), q_rmsd_after(&tilt, &truth, 2.0));
    let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    // The level model is measurably off; the estimated tilt brings every joint back to the ideal filter.
    assert!(worst(&r_plain) > 3.0 * worst(&r_ideal), "plain {r_plain:?} vs ideal {r_ideal:?}");
    for j in 0..6 {
        assert!(r_tilt[j] < 1.5 * r_ideal[j] + 0.01, "joint {j}: tilt {r_tilt:?} vs ideal {r_ideal:?}");
    }
}

#[test]
fn base_tilt_switched_off_reproduces_the_plain_filter_bit_for_bit() {
    let dir = TempDir::new("base_tilt_off");
    trial(&dir, tilted_gravity(), 0.0);
    let level = Vec3::from(G_LEVEL);
    let plain = run(&config(&dir, "plain.toml", level, &known_q0(), ""));
    let off = run(&config(&dir, "off.toml", level, &known_q0(), "[base-tilt]\nestimate = false\nsigma0-deg = 3"));
    assert_eq!(plain.result.x.len(), off.result.x.len());
    for (a, b) in plain.result.x.iter().zip(&off.result.x) {
        assert!(same_bits(a.as_slice(), b.as_slice()));
    }
    assert!(off.built.augmented.is_empty());
}

/// From a static start with q0 from gravity, the vertical joint 1 is the yaw gauge: without holding it the
/// tilt azimuth and q1 drift together; held, q1 stays at its prior while the tilt is found.
#[test]
fn static_start_holds_the_vertical_joint_as_the_yaw_gauge() {
    let dir = TempDir::new("base_tilt_static");
    let truth = trial(&dir, tilted_gravity(), 1.0);
    let level = Vec3::from(G_LEVEL);
    // The static prior: q1 = 0 is the truth (the yaw reference), the others from gravity.
    let init = "q-rad = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\np0 = { q = 1e-4, qd = 1e-4, tau = 100.0 }\n\
                [initial.static]\ngyro-threshold-radps = 0.03\nlatest-start-s = 0.5";
    let o = run(&config(&dir, "static.toml", level, init, "[base-tilt]\nsigma0-deg = 3"));
    let rep = o.static_init.as_ref().unwrap();
    assert!(!rep.observable_by_gravity[0], "joint 1 is vertical: {rep:?}");
    assert!(o.warnings.iter().any(|w| w.contains("fixes the yaw")), "{:?}", o.warnings);
    let (est, _) = tilt_of(&o);
    for i in 0..2 {
        assert!((est[i] - TILT_DEG[i]).abs() < 0.1, "tilt {est:?} vs {TILT_DEG:?}");
    }
    let r = q_rmsd_after(&o, &truth, 3.0);
    assert!(r[0] < 0.2, "q1 held by its prior, got {r:?}");
    assert!(r.iter().all(|v| *v < 0.5), "{r:?}");
}

#[test]
fn calibrate_writes_the_base_tilt_and_the_estimator_applies_it() {
    let dir = TempDir::new("base_tilt_calibrate");
    let truth = trial(&dir, tilted_gravity(), 0.0);
    let level = Vec3::from(G_LEVEL);
    // Only the tilt: `[registration] imus = []` keeps calibrate from estimating the (exact) IMU mountings.
    let cfg_path =
        config(&dir, "cal.toml", level, &known_q0(), "[registration]\nimus = []\n[base-tilt]\nsigma0-deg = 3");
    let cfg = kinefuse_config::load(&cfg_path).unwrap();
    let passes = calibrate(
        &cfg,
        &CalibrateOptions { estimate: EstimateOptions::default(), passes: 2, time_offset: None },
        &dir.join("scratch"),
        &mut |_, _, _| {},
    )
    .unwrap()
    .passes;
    let last = &passes.last().unwrap().registration;
    let t = last.base_tilt.as_ref().expect("calibrate must write the base tilt");
    let g = exp_so3(&Vec3::from(t.rotation_vector_rad)) * level;
    let angle = g.angle(&tilted_gravity()).to_degrees();
    assert!(angle < 0.05, "calibrated gravity {g:?} is {angle:.4}° from the truth");
    assert!((t.angle_deg - TILT_DEG[0].hypot(TILT_DEG[1])).abs() < 0.05, "{t:?}");
    // Loaded with [registration] file (and no tilt state) it tracks as the true-gravity filter does.
    let file = dir.join("registration.toml");
    kinefuse_batch::calibrate::write_registration(&file, last).unwrap();
    let loaded =
        run(&config(&dir, "loaded.toml", level, &known_q0(), &format!("[registration]\nfile = {}", toml_path(&file))));
    assert_eq!(loaded.built.base_tilt_applied, Some(t.rotation_vector_rad));
    let ideal = run(&config(&dir, "ideal.toml", tilted_gravity(), &known_q0(), ""));
    let (a, b) = (q_rmsd_after(&loaded, &truth, 2.0), q_rmsd_after(&ideal, &truth, 2.0));
    for j in 0..6 {
        assert!(a[j] < 1.2 * b[j] + 0.005, "joint {j}: loaded {a:?} vs ideal {b:?}");
    }
}
