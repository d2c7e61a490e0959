//! Independent cross-check against OpenSim 4.6: the 3-link pendulum of
//! `data/opensim_pendulum/` (see its README.md), simulated there with accuracy 1e-10.
#![allow(clippy::unwrap_used)]

use kinefuse_test_support as common;

use std::path::PathBuf;

use kinefuse_io::{read_csv_table, read_opensense_imu};
use kinefuse_model::{Data, Model, Vec3, aba, forward_kinematics_acc, imu_reading, load_urdf};
use kinefuse_sim::{ImuSpec, SimConfig, TorqueProfile, Trial, simulate};

fn dir() -> PathBuf {
    common::data("opensim_pendulum")
}

fn model() -> Model {
    load_urdf(dir().join("pendulum3.urdf")).unwrap().with_gravity(Vec3::new(0.0, 0.0, -9.81))
}

const IMUS: [&str; 3] = ["link1_imu", "link2_imu", "link3_imu"];

fn config(dt: f64, duration: f64) -> SimConfig {
    SimConfig {
        integration_dt_s: dt,
        torque: TorqueProfile::Sines {
            amplitude: vec![1.5, 0.8, 0.3],
            omega_radps: vec![2.0, 3.1, 4.3],
            phase_rad: vec![0.0, 0.5, 1.0],
        },
        imus: IMUS.iter().map(|f| ImuSpec::ideal(f, f, 100.0)).collect(),
        ..SimConfig::new(duration, vec![0.6, -0.4, 0.8], vec![0.0, 1.0, -0.5])
    }
}

/// OpenSim truth: time, q[k], qd[k], qdd[k], tau[k].
struct Ref {
    t: Vec<f64>,
    q: Vec<[f64; 3]>,
    qd: Vec<[f64; 3]>,
    qdd: Vec<[f64; 3]>,
    tau: Vec<[f64; 3]>,
}

fn reference() -> Ref {
    let t = read_csv_table(&dir().join("truth.csv")).unwrap();
    let col = |p: &str| -> Vec<[f64; 3]> {
        let c: Vec<&[f64]> = (1..=3).map(|i| t.require(&format!("{p}{i}")).unwrap()).collect();
        (0..t.n_rows()).map(|k| [c[0][k], c[1][k], c[2][k]]).collect()
    };
    Ref { t: t.time().unwrap().to_vec(), q: col("q"), qd: col("qd"), qdd: col("qdd"), tau: col("tau") }
}

/// Max |ours − OpenSim| of q and q̇ over samples with t ≤ t_max.
fn max_err(trial: &Trial, r: &Ref, t_max: f64) -> (f64, f64) {
    let (mut eq, mut ev) = (0.0_f64, 0.0_f64);
    for k in 0..r.t.len() {
        if r.t[k] > t_max + 1e-9 {
            break;
        }
        assert!((trial.truth.time_s[k] - r.t[k]).abs() < 1e-12);
        for j in 0..3 {
            eq = eq.max((trial.truth.q[k][j] - r.q[k][j]).abs());
            ev = ev.max((trial.truth.qd[k][j] - r.qd[k][j]).abs());
        }
    }
    (eq, ev)
}

fn imu_ref() -> kinefuse_io::ImuRecording {
    let d = dir();
    let rec = read_opensense_imu(&d.join("imu_gyro.sto"), &d.join("imu_accel.sto")).unwrap();
    assert_eq!(rec.names(), IMUS);
    rec
}

fn max_abs3(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).flat_map(|(x, y)| (0..3).map(move |c| (x[c] - y[c]).abs())).fold(0.0, f64::max)
}

/// q, q̇ of our RK4 trajectory (dt = 1e-4) against OpenSim's (integrator accuracy 1e-10) over 5 s.
///
/// Measured: max |Δq| = 1.0e-10 (0.5 s), 2.3e-10 (1 s), 4.6e-10 (2 s), 4.9e-10 rad (5 s); max |Δq̇| = 1.1e-9,
/// 1.8e-9, 3.9e-9, 5.4e-9 rad/s. Our own discretisation error is far below that (dt 1e-4 and 5e-5 agree
/// to ~1e-13, checked below), and truth.csv's 12 significant digits contribute ≤ 5e-13, so the residual is
/// OpenSim's integration error; no chaotic divergence shows within 5 s. Bounds: 4× the measured values.
#[test]
fn trajectory_matches_opensim() {
    let m = model();
    let r = reference();
    assert_eq!(r.t.len(), 501);
    let tr = simulate(&m, &config(1e-4, 5.0)).unwrap();
    assert_eq!(tr.truth.n_samples(), 501);
    let mut report = String::new();
    for (t_max, bound_q, bound_qd) in [(1.0, 1e-9, 8e-9), (2.0, 2e-9, 1.6e-8), (5.0, 2e-9, 2.2e-8)] {
        let (eq, ev) = max_err(&tr, &r, t_max);
        report += &format!("[0, {t_max}] s: max|dq| {eq:.2e} rad, max|dqd| {ev:.2e} rad/s\n");
        assert!(
            eq < bound_q && ev < bound_qd,
            "over [0, {t_max}] s: |dq| {eq:e} (bound {bound_q:e}), |dqd| {ev:e} (bound {bound_qd:e})"
        );
    }
    println!("{report}");
    // Applied torque: τ(t) = A sin(ωt + φ) as OpenSim's PrescribedController (12 digits in the file).
    for k in 0..r.t.len() {
        for j in 0..3 {
            let (a, b) = (tr.truth.tau[k][j], r.tau[k][j]);
            assert!((a - b).abs() < 1e-11, "tau[{k}][{j}]: {a} vs {b}");
        }
    }
    // Self-convergence: halving dt changes q by ~1e-13 only.
    let fine = simulate(&m, &config(5e-5, 5.0)).unwrap();
    let mut d = 0.0_f64;
    for k in 0..501 {
        for j in 0..3 {
            d = d.max((fine.truth.q[k][j] - tr.truth.q[k][j]).abs());
        }
    }
    println!("dt 1e-4 vs 5e-5: max |dq| {d:.2e} rad");
    assert!(d < 1e-11, "dt 1e-4 vs 5e-5: {d:e}");
}

/// Our ideal IMU along our trajectory against OpenSim's IMU signals along its trajectory (both at full
/// precision): differences are the trajectory differences propagated (measured max over the 3 IMUs and
/// 5 s: gyro 4.8e-9 rad/s, accel 1.7e-8 m/s², both at link3_imu). Bounds: 4× the measured values.
#[test]
fn simulated_imu_matches_opensim() {
    let m = model();
    let rec = imu_ref();
    let tr = simulate(&m, &config(1e-4, 5.0)).unwrap();
    assert_eq!(tr.ideal_imu.time_s.len(), rec.time_s.len());
    for (a, b) in tr.ideal_imu.time_s.iter().zip(&rec.time_s) {
        assert!((a - b).abs() < 1e-12);
    }
    let mut report = String::new();
    for name in IMUS {
        let (ours, theirs) = (tr.ideal_imu.imu(name).unwrap(), rec.imu(name).unwrap());
        let eg = max_abs3(&ours.gyro_radps, &theirs.gyro_radps);
        let ea = max_abs3(&ours.accel_mps2, &theirs.accel_mps2);
        report += &format!("{name}: max|dgyro| {eg:.2e} rad/s, max|daccel| {ea:.2e} m/s^2\n");
        assert!(eg < 2e-8 && ea < 7e-8, "{name}: gyro {eg:e}, accel {ea:e}");
        // The noisy recording of an ideal spec is the ideal one.
        assert_eq!(tr.imu.imu(name), tr.ideal_imu.imu(name));
    }
    println!("{report}");
}

/// The model evaluated at OpenSim's own states (truth.csv, 12 significant digits): `aba(q, q̇, τ)` =
/// OpenSim's q̈ and the IMU readings at `(q, q̇, q̈)` = OpenSim's IMU signals (16 digits). Residuals are
/// the 12-digit rounding of truth.csv propagated (measured: q̈ 2.0e-10 rad/s², gyro 9.8e-12 rad/s,
/// accel 4.6e-11 m/s² with OpenSim's q̈, 3.8e-11 with ours). Bounds: ~5× the measured values.
#[test]
fn model_at_opensim_states_reproduces_its_signals() {
    let m = model();
    let r = reference();
    let rec = imu_ref();
    let mut data = Data::new(&m);
    let frames: Vec<usize> = IMUS.iter().map(|f| m.frame_id(f).unwrap()).collect();
    let (mut e_qdd, mut e_g, mut e_a, mut e_a_aba) = (0.0_f64, 0.0_f64, 0.0_f64, 0.0_f64);
    for k in 0..r.t.len() {
        let qdd = aba(&m, &mut data, &r.q[k], &r.qd[k], &r.tau[k]).unwrap().clone();
        for j in 0..3 {
            e_qdd = e_qdd.max((qdd[j] - r.qdd[k][j]).abs());
        }
        for (s, &f) in frames.iter().enumerate() {
            let a = imu_reading(&m, &data, f).unwrap().specific_force_mps2;
            e_a_aba = e_a_aba.max((0..3).map(|c| (a[c] - rec.imus[s].accel_mps2[k][c]).abs()).fold(0.0, f64::max));
        }
        forward_kinematics_acc(&m, &mut data, &r.q[k], &r.qd[k], &r.qdd[k]).unwrap();
        for (s, &f) in frames.iter().enumerate() {
            let x = imu_reading(&m, &data, f).unwrap();
            for c in 0..3 {
                e_g = e_g.max((x.gyro_radps[c] - rec.imus[s].gyro_radps[k][c]).abs());
                e_a = e_a.max((x.specific_force_mps2[c] - rec.imus[s].accel_mps2[k][c]).abs());
            }
        }
    }
    println!("at OpenSim states: max|dqdd| {e_qdd:.2e}, gyro {e_g:.2e}, accel {e_a:.2e} (with aba qdd: {e_a_aba:.2e})");
    assert!(e_qdd < 1e-9, "qdd {e_qdd:e}");
    assert!(e_g < 5e-11, "gyro {e_g:e}");
    assert!(e_a < 2.5e-10, "accel {e_a:e}");
    assert!(e_a_aba < 2.5e-10, "accel with aba q̈ {e_a_aba:e}");
}
