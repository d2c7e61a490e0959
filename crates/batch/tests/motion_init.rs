//! `[initial.motion]`: q0 from the first seconds of motion, on a synthetic KUKA iiwa 7 that moves from its
//! first sample (no static window anywhere). From a prior 20° off on every joint gravity observes, the
//! smoothed start must land within a fraction of a degree, and the run must then track as a filter given
//! the true q0 does; the vertical joint 1 (the yaw gauge) stays at its prior. With `[initial.static]` as
//! well, the run falls back to the moving start and says so.
#![allow(clippy::unwrap_used)]

mod common;

use common::kuka::{G_LEVEL, Q0, config, trial};
use common::{TempDir, q_rmsd_after};
use kinefuse_batch::run::{EstimateOptions, Outcome, estimate};
use kinefuse_model::Vec3;

const OFFSET_DEG: f64 = 20.0;

fn run(path: &std::path::Path) -> Outcome {
    estimate(path, &EstimateOptions::default(), &mut |_, _| {}).unwrap()
}

/// `[initial]` with q-rad 20° off the truth on joints 2–6 (joint 1, the yaw reference, exact), τ unknown.
fn wrong_prior(extra: &str) -> String {
    let q: Vec<f64> =
        Q0.iter().enumerate().map(|(j, q)| if j == 0 { *q } else { q + OFFSET_DEG.to_radians() }).collect();
    format!("q-rad = {q:?}\np0 = {{ q = 1e-4, qd = 1.0, tau = 100.0 }}\n{extra}")
}

#[test]
fn moving_start_converges_from_a_20_degree_wrong_prior() {
    let dir = TempDir::new("motion_init");
    let truth = trial(&dir, Vec3::from(G_LEVEL), 0.0);
    let g = Vec3::from(G_LEVEL);
    let known = format!("q-rad = {Q0:?}\np0 = {{ q = 1e-4, qd = 1.0, tau = 100.0 }}");
    let ideal = run(&config(&dir, "ideal.toml", g, &known, ""));
    let wrong = run(&config(&dir, "wrong.toml", g, &wrong_prior(""), ""));
    let moving = run(&config(&dir, "moving.toml", g, &wrong_prior("[initial.motion]\nwindow-s = 2.0"), ""));
    let rep = moving.motion_init.as_ref().expect("q0 from [initial.motion]");
    assert_eq!(rep.gauge_joints, ["Rotation0_1"], "{rep:?}");
    // The smoothed start, against the simulated q at the filter's t0 (truth sample 0).
    for j in 0..6 {
        let err = (rep.q0_rad[j] - truth.truth.q[0][j]).to_degrees().abs();
        assert!(err < 0.5, "joint {j}: q0 {:.3}° off (report {rep:?})", err);
    }
    assert!(rep.max_change_rad.last().unwrap().to_degrees() < 0.1, "not converged: {rep:?}");
    let (r_ideal, r_wrong, r_moving) =
        (q_rmsd_after(&ideal, &truth, 0.0), q_rmsd_after(&wrong, &truth, 0.0), q_rmsd_after(&moving, &truth, 0.0));
    let worst = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    // The confident wrong prior starts far off (and, gravity being strong, is pulled in within a second);
    // the moving start tracks from its first step as the filter that knew q0.
    let first_err =
        |o: &Outcome| (0..6).map(|j| (o.result.x[0][j] - truth.truth.q[1][j]).to_degrees().abs()).fold(0.0, f64::max);
    assert!(first_err(&wrong) > 5.0, "wrong prior at its first step: {:.2}°", first_err(&wrong));
    assert!(first_err(&moving) < 0.5, "moving start at its first step: {:.2}°", first_err(&moving));
    assert!(worst(&r_wrong) > worst(&r_moving), "wrong prior {r_wrong:?} vs moving start {r_moving:?}");
    for j in 0..6 {
        assert!(r_moving[j] < 1.5 * r_ideal[j] + 0.05, "joint {j}: moving {r_moving:?} vs ideal {r_ideal:?}");
    }
}

#[test]
fn static_rule_falls_back_to_the_moving_start_when_the_trial_does_not_start_at_rest() {
    let dir = TempDir::new("motion_init_fallback");
    let truth = trial(&dir, Vec3::from(G_LEVEL), 0.0);
    let g = Vec3::from(G_LEVEL);
    let both = "[initial.static]\ngyro-threshold-radps = 0.03\nlatest-start-s = 0.5\n[initial.motion]";
    let static_only = config(&dir, "static.toml", g, &wrong_prior("[initial.static]\nlatest-start-s = 0.5"), "");
    let e = estimate(&static_only, &EstimateOptions::default(), &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("[initial.static]") && e.contains("no static window"), "{e}");
    let o = run(&config(&dir, "both.toml", g, &wrong_prior(both), ""));
    assert!(o.static_init.is_none() && o.motion_init.is_some());
    assert!(o.warnings.iter().any(|w| w.contains("q0 from the first seconds of motion")), "{:?}", o.warnings);
    let r = q_rmsd_after(&o, &truth, 0.0);
    assert!(r[1..].iter().all(|v| *v < 0.5), "{r:?}");
}

#[test]
fn a_window_too_short_is_a_clear_error() {
    let dir = TempDir::new("motion_init_short");
    trial(&dir, Vec3::from(G_LEVEL), 0.0);
    let p = config(&dir, "short.toml", Vec3::from(G_LEVEL), &wrong_prior("[initial.motion]\nwindow-s = 0.05"), "");
    let e = estimate(&p, &EstimateOptions::default(), &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("[initial.motion]") && e.contains("window-s = 0.05"), "{e}");
}
