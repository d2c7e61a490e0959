//! Smoke runs of the shipped TCMA configs on the real recordings, over ~2 s each (debug build): every
//! estimate finite, no skipped update, RMSDs finite and below loose bounds.
//!
//! Bounds. Full-trial numbers of the release binary (`target/release/kinefuse estimate …`) and of the
//! same ~2 s windows, max over joints (q in °, τ in N m):
//!
//! | config (trial)                 | full q | full τ | 2 s q | 2 s τ |
//! |--------------------------------|--------|--------|-------|-------|
//! | pendulum-imu (T1)              | 2.66   | 0.77   | 3.13  | 0.57  |
//! | pendulum-imu-markers (T1)      | 2.15   | 0.57   | 1.99  | 0.14  |
//! | kuka-imu (T1 via overrides)    | 2.25   | 3.63   | 4.95  | 1.74  |
//!
//! Each bound is about twice the larger of the two numbers: loose enough for harmless numeric changes,
//! tight enough to catch a filter that diverges, loses a sensor or flips a sign (those give tens of
//! degrees or N m). With markers the first two pendulum joints are far better than with IMUs alone
//! (0.01°/0.24° vs 1.8°/1.0° over this window), which is checked separately.
#![allow(clippy::unwrap_used)]

mod common;

use common::{data, repo};
use kinefuse_batch::run::{EstimateOptions, Outcome, estimate};
use kinefuse_epochs::Window;
use kinefuse_estimator::StepStatus;

fn run(config: &str, opts: &EstimateOptions) -> Outcome {
    let o = estimate(&repo(config), opts, &mut |_, _| {}).unwrap();
    let r = &o.result;
    assert!(!r.t_s.is_empty());
    for (k, (x, sd)) in r.x.iter().zip(&r.sd).enumerate() {
        assert!(x.iter().chain(sd).all(|v| v.is_finite()), "{config}: non-finite estimate at step {k}: {x:?} {sd:?}");
    }
    for rep in &r.reports {
        assert!(!rep.status.has(StepStatus::UPDATE_SKIPPED), "{config}: update skipped at t = {} s", rep.t_s);
        assert!(!rep.status.has(StepStatus::PREDICT_ONLY), "{config}: step without rows at t = {} s", rep.t_s);
        assert!(rep.nis.is_finite());
    }
    o
}

/// Per-joint RMSDs; all must exist and be finite.
fn rmsd(o: &Outcome) -> (Vec<f64>, Vec<f64>) {
    let m = o.rmsd.as_ref().expect("reference files give an RMSD");
    let q: Vec<f64> = m.q_deg.iter().map(|v| v.expect("every joint has an angle reference")).collect();
    let t: Vec<f64> = m.tau_nm.iter().map(|v| v.expect("every joint has a torque reference")).collect();
    assert!(q.iter().chain(&t).all(|v| v.is_finite()));
    println!("{}: q RMSD {q:.3?}°, τ RMSD {t:.3?} N m", o.config.source.display());
    (q, t)
}

fn window_to(end_s: f64) -> EstimateOptions {
    EstimateOptions { window: Window { start_s: None, end_s: Some(end_s) }, ..EstimateOptions::default() }
}

fn pendulum_files() {
    for f in ["imu.csv", "markers.trc", "ik.mot", "id.sto"] {
        repo(&format!("data/tcma/trials/pendulum_T1/{f}"));
    }
}

#[test]
fn pendulum_imu_and_imu_markers() {
    pendulum_files();
    // start-s = 0.1 from the config, end 2.1 s: 256 IMU epochs at 128 Hz.
    let imu = run("config/tcma/pendulum-imu.toml", &window_to(2.1));
    assert_eq!(imu.stats.imu_rows, 256);
    assert_eq!(imu.result.t_s.len(), 256);
    assert!(imu.result.reports.iter().all(|r| r.rows == 18 + 3), "3 IMUs + 3 zero-torque rows");
    let (q, t) = rmsd(&imu);
    assert!(q.iter().all(|&v| v < 6.0), "pendulum-imu q RMSD {q:?}°");
    assert!(t.iter().all(|&v| v < 1.5), "pendulum-imu τ RMSD {t:?} N m");

    let mk = run("config/tcma/pendulum-imu-markers.toml", &window_to(2.1));
    let s = &mk.stats;
    // The 400 Hz markers: the nearest frame is fused at every IMU epoch, the others are not used, and the
    // frames before the first IMU sample of the window (> dt/2 away from it) get epochs of their own.
    assert_eq!(s.imu_rows, 256);
    assert_eq!(s.marker_frames_fused, 256, "{s:?}");
    assert!(s.marker_frames_unused > 2 * 256, "{s:?}");
    assert_eq!(mk.result.t_s.len(), s.imu_rows + s.marker_frames_own_epoch);
    let with_markers = mk.result.reports.iter().filter(|r| r.rows == 18 + 16 * 3 + 3).count();
    assert_eq!(with_markers, 256, "IMU epochs stack 18 IMU + 48 marker + 3 zero-torque rows");
    assert!(mk.result.reports.iter().all(|r| r.rows == 69 || r.rows == 48 + 3));
    let (qm, tm) = rmsd(&mk);
    assert!(qm.iter().all(|&v| v < 4.5), "pendulum-imu-markers q RMSD {qm:?}°");
    assert!(tm.iter().all(|&v| v < 1.2), "pendulum-imu-markers τ RMSD {tm:?} N m");
    // The markers are really used: the upper two joints become much more accurate.
    assert!(qm[0] < 0.5 * q[0] && qm[1] < 0.5 * q[1], "markers did not help: {qm:?} vs {q:?}");
}

#[test]
fn kuka_imu_on_trial_1() {
    let t1 = "tcma/trials/kuka_T1";
    let mut opts = window_to(2.0);
    opts.overrides.imu = Some(data(&format!("{t1}/imu.csv")));
    opts.overrides.truth = vec![data(&format!("{t1}/encoders.csv"))];
    let o = run("config/tcma/kuka-imu.toml", &opts);
    assert!(o.inputs.imu_path.ends_with("kuka_T1/imu.csv"), "the override replaced the config's T2");
    assert_eq!(o.result.t_s.len(), 201, "100 Hz, 0 … 2 s");
    assert!(o.result.reports.iter().all(|r| r.rows == 36), "6 IMUs × 6 rows");
    // q-from-truth: q0 is the first encoder sample (kuka_T1/encoders.csv).
    let enc = kinefuse_io::read_csv_table(&data(&format!("{t1}/encoders.csv"))).unwrap();
    for j in 0..6 {
        let first = enc.require(&format!("q{}", j + 1)).unwrap()[0];
        assert!((o.x0[j] - first).abs() < 1e-12, "joint {j}: x0 {} vs first encoder sample {first}", o.x0[j]);
    }
    let (q, t) = rmsd(&o);
    assert!(q.iter().all(|&v| v < 10.0), "kuka-imu q RMSD {q:?}°");
    assert!(t.iter().all(|&v| v < 7.5), "kuka-imu τ RMSD {t:?} N m");
}

/// Issue #7 on the real KUKA T2 recording, whole trial, from the IMUs alone: q0 from the static start, the
/// IMU registration and the base tilt estimated online (`config/tcma/kuka-imu-selfcal.toml`); the encoders
/// only score. Release numbers (docs/results.md): worst joint 1.22° filtered, 0.81° smoothed, against
/// 15.6° with the published registration and the paper's 1.52–3.01°; the tilt comes out at 1.19° (T3 of
/// the same installation: 1.20°). Bounds: 1.6° filtered, 1.1° smoothed, tilt 0.9–1.5°.
#[test]
fn kuka_t2_self_calibrating_from_the_imus_alone() {
    let opts = EstimateOptions {
        overrides: kinefuse_batch::inputs::Overrides {
            imu: Some(data("tcma/trials/kuka_T2/imu.csv")),
            truth: vec![data("tcma/trials/kuka_T2/encoders.csv")],
            ..Default::default()
        },
        smooth: true,
        ..EstimateOptions::default()
    };
    let o = run("config/tcma/kuka-imu-selfcal.toml", &opts);
    assert!(!o.built.initial.q_from_truth && o.static_init.is_some(), "q0 must come from the static window");
    let (q, _) = rmsd(&o);
    let filtered: Vec<f64> = o.filter_rmsd.as_ref().unwrap().q_deg.iter().map(|v| v.unwrap()).collect();
    println!("filtered q RMSD {filtered:.3?}°, smoothed {q:.3?}°");
    assert!(filtered.iter().all(|v| *v < 1.6), "filtered {filtered:?}");
    assert!(q.iter().all(|v| *v < 1.1), "smoothed {q:?}");
    let a = o.built.augmented.iter().find(|a| a.kind == kinefuse_config::AugmentKind::BaseTilt).unwrap();
    let x = o.result.x.last().unwrap();
    let tilt_deg = x[a.state].hypot(x[a.state + 1]).to_degrees();
    assert!((0.9..1.5).contains(&tilt_deg), "base tilt {tilt_deg}°");
}
