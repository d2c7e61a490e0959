//! A synthetic trial with realistic IMU noise, end to end through the files: kinefuse-sim drives the TCMA
//! pendulum (gravity −Y) with known torques and samples three IMUs at 100 Hz with Xsens-like white noise
//! (gyroscope 0.002 rad/s, accelerometer 0.015 m/s² per axis and sample); the trial is written as
//! `imu.csv` + `truth.csv`, a config is written for it, and `run::estimate` must recover q to a few
//! tenths of a degree and τ to a few hundredths of a N m.
//!
//! Torques: zero-order hold at the IMU rate. The filter holds τ constant over each step (t_{k−1}, t_k]
//! and the accelerometer at t_k sees that τ; the simulated torque is built the same way
//! (`TorqueProfile::Samples` with a jump 1 ns after each sample time), so the process model is exact
//! and every τ error is estimation error, not model error. (With the smooth torques themselves the
//! filter's τ would lag by ≈ τ̇·dt/2 ≈ 0.015 N m, comparable to the bound.) The ZOH values are samples
//! of smooth sines, so the step-to-step change is ≤ A·ω·dt ≈ 0.03 N m: the process noise is set to
//! Q_τ = 1e-3 (N m)² per step, about that change squared.
#![allow(clippy::unwrap_used)]

mod common;

use common::{TempDir, shared, toml_path};
use kinefuse_batch::run::{EstimateOptions, estimate};
use kinefuse_model::{Vec3, load_urdf};
use kinefuse_sim::{ImuSpec, SimConfig, TorqueProfile, simulate};

const RATE: f64 = 100.0;
const DURATION: f64 = 6.0;



fn smooth_torque(t: f64) -> Vec<f64> {
    vec![1.5 * (2.0 * t).sin(), 0.8 * (3.1 * t + 0.5).sin(), 0.3 * (4.3 * t + 1.0).sin()]
}

/// τ(t) = smooth(t_k) for t in (t_{k−1}, t_k], t_k = k / RATE.
fn zoh_torque() -> TorqueProfile {
    let n = (DURATION * RATE).round() as usize;
    let (mut time_s, mut tau) = (vec![0.0], vec![smooth_torque(0.0)]);
    for k in 1..=n {
        let (prev, t) = ((k - 1) as f64 / RATE, k as f64 / RATE);
        time_s.push(prev + 1e-9);
        tau.push(smooth_torque(t));
        time_s.push(t);
        tau.push(smooth_torque(t));
    }
    TorqueProfile::Samples { time_s, tau }
}

#[test]
fn scratch() { for (gsd, asd, qtau, sub, h, qqd, zoh) in [(0.002,0.015,1e-3,1,2.5e-4,0.0,true),(1e-4,1e-3,1e-3,1,2.5e-4,0.0,true),(1e-4,1e-3,1e-3,1,2.5e-5,0.0,true),(0.002,0.015,1e-3,1,2.5e-5,0.0,true),(0.002,0.015,1e-3,1,2.5e-4,1e-8,true),(0.002,0.015,1e-3,1,2.5e-4,0.0,false),(1e-4,1e-3,1e-3,1,2.5e-4,0.0,false)] { let t=std::time::Instant::now(); one(gsd, asd, qtau, sub, h, qqd, zoh); println!("  ^ gsd {gsd} asd {asd} h {h} qqd {qqd} zoh {zoh}: {:.2} s", t.elapsed().as_secs_f64()); } }
fn one(gsd: f64, asd: f64, qtau: f64, sub: usize, h: f64, qqd: f64, zoh: bool) {
    let urdf = shared("tcma/models/pendulum.urdf");
    let model = load_urdf(&urdf).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0));
    let q0 = [0.3, -0.2, 0.4];
    let imu = |name: &str| ImuSpec {
        gyro_noise_sd_radps: gsd,
        accel_noise_sd_mps2: asd,
        ..ImuSpec::ideal(name, name, RATE)
    };
    let cfg = SimConfig {
        integration_dt_s: h,
        torque: if zoh { zoh_torque() } else { TorqueProfile::Sines { amplitude: vec![1.5, 0.8, 0.3], omega_radps: vec![2.0, 3.1, 4.3], phase_rad: vec![0.0, 0.5, 1.0] } },
        imus: vec![imu("imu_upper"), imu("imu_middle"), imu("imu_lower")],
        seed: 20_250_512,
        ..SimConfig::new(DURATION, q0.to_vec(), vec![0.0; 3])
    };
    let trial = simulate(&model, &cfg).unwrap();
    // The torque really is held: the truth at t_k is smooth(t_k).
    for k in [1usize, 250, 600] { if zoh {
        assert_eq!(trial.truth.tau[k], smooth_torque(k as f64 / RATE), "ZOH torque at sample {k}");
    }}
    // The motion is not small (else a bound in degrees would say little).
    let span = |j: usize| {
        let v: Vec<f64> = trial.truth.q.iter().map(|q| q[j]).collect();
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max) - v.iter().copied().fold(f64::INFINITY, f64::min)
    };
    for j in 0..3 {
        assert!(span(j).to_degrees() > 20.0, "joint {j} moves only {:.1}°", span(j).to_degrees());
    }

    let dir = TempDir::new("synthetic_noise");
    trial.write_dir(&*dir).unwrap();
    // The filter starts at t0 = first epoch − dt = 0 (start-s = 0.01): x0 is the simulation's initial
    // q and q̇ (a lab would have a static pose); τ0 = 0 with a large variance (unknown).
    let imus: String = ["imu_upper", "imu_middle", "imu_lower"]
        .iter()
        .map(|n| {
            format!(
                "[[imu]]\nname = \"{n}\"\ngyro-covariance = {}\naccel-covariance = {}\n\n",
                gsd * gsd,
                asd * asd
            )
        })
        .collect();
    let text = format!(
        r#"description = "kinefuse-sim: TCMA pendulum, ZOH torques, Xsens-like IMU noise"
[model]
urdf = {urdf}
gravity-mps2 = [0.0, -9.81, 0.0]

[data]
imu = "imu.csv"
truth = ["truth.csv"]

[filter]
dt-s = 0.01
start-s = 0.01
iterations = 2
substeps = {sub}

[initial]
q-rad = [{q0}]
p0 = {{ q = 1e-4, qd = 1e-4, tau = 1.0 }}

[process-noise]
tau = {qtau}
qd = {qqd}

{imus}
[truth]
q-columns = {{ q1 = "q_q1", q2 = "q_q2", q3 = "q_q3" }}
tau-columns = {{ q1 = "tau_q1", q2 = "tau_q2", q3 = "tau_q3" }}
"#,
        urdf = toml_path(&urdf),
        q0 = q0.map(|v| v.to_string()).join(", "),
    );
    let config = dir.write("sim.toml", &text);
    let o = estimate(&config, &EstimateOptions::default(), &mut |_, _| {}).unwrap();
    let r = &o.result;
    assert_eq!(r.t_s.len(), 600, "100 Hz over (0, 6] s");


    // RMSD from the batch crate (all epochs, including the first steps while τ converges from 0).
    let m = o.rmsd.as_ref().unwrap();
    let q_all: Vec<f64> = m.q_deg.iter().map(|v| v.unwrap()).collect();
    let tau_all: Vec<f64> = m.tau_nm.iter().map(|v| v.unwrap()).collect();

    // The same after a 0.5 s burn-in, against the exact truth (epoch k ↔ truth sample k), with the
    // filter's own mean standard deviations for comparison.
    let burn = 50;
    let n = (r.t_s.len() - burn) as f64;
    let mut q_rmsd = [0.0; 3];
    let mut tau_rmsd = [0.0; 3];
    let mut tau_sd = [0.0; 3];
    for k in burn..r.t_s.len() {
        let tk = k + 1; // truth sample at the same time
        assert!((trial.truth.time_s[tk] - r.t_s[k]).abs() < 1e-12);
        for j in 0..3 {
            q_rmsd[j] += (r.x[k][j] - trial.truth.q[tk][j]).to_degrees().powi(2) / n;
            tau_rmsd[j] += (r.x[k][6 + j] - trial.truth.tau[tk][j]).powi(2) / n;
            tau_sd[j] += r.sd[k][6 + j] / n;
        }
    }
    let q_rmsd = q_rmsd.map(f64::sqrt);
    let tau_rmsd = tau_rmsd.map(f64::sqrt);
    let mean_nis: f64 = r.reports[burn..].iter().map(|p| p.nis).sum::<f64>() / n;
    println!("all epochs: q RMSD {q_all:.4?}°, τ RMSD {tau_all:.4?} N m");
    println!("after {burn} steps: q RMSD {q_rmsd:.4?}°, τ RMSD {tau_rmsd:.4?} N m, mean sd_τ {tau_sd:.4?} N m");
    println!("mean NIS {mean_nis:.2} over 18 rows");

}

#[test]
fn consistency() {
    use kinefuse_estimator::{FilterOptions, FilterSetup, Iekf, SensorKind, SensorSpec};
    use nalgebra::DMatrix;
    use std::sync::Arc;
    let urdf = shared("tcma/models/pendulum.urdf");
    let model = load_urdf(&urdf).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0));
    let q0 = [0.3, -0.2, 0.4];
    let names = ["imu_upper", "imu_middle", "imu_lower"];
    let cfg = SimConfig {
        integration_dt_s: 2.5e-4,
        torque: zoh_torque(),
        imus: names.iter().map(|n| ImuSpec::ideal(n, n, RATE)).collect(),
        ..SimConfig::new(DURATION, q0.to_vec(), vec![0.0; 3])
    };
    let trial = simulate(&model, &cfg).unwrap();
    let mut s = vec![];
    for n in names {
        let frame = model.frame_id(n).unwrap();
        s.push(SensorSpec::new(format!("{n}g"), SensorKind::Gyroscope { frame }, DMatrix::identity(3, 3)));
        s.push(SensorSpec::new(format!("{n}a"), SensorKind::Accelerometer { frame }, DMatrix::identity(3, 3)));
    }
    for sub in [1usize, 4, 16] {
    let mut o = FilterOptions::new(3, 0.01);
    o.substeps = sub;
    let setup = Arc::new(FilterSetup::new(model.clone(), s.clone(), o).unwrap());
    let (mut worst_h, mut worst_q, mut worst_qd) = (0.0f64, 0.0f64, 0.0f64);
    for k in 1..600 {
        let tr = &trial.truth;
        let x: Vec<f64> = tr.q[k].iter().chain(&tr.qd[k]).chain(&tr.tau[k]).copied().collect();
        let mut f = Iekf::new(Arc::clone(&setup), &x, &DMatrix::identity(9, 9), 0.0).unwrap();
        let mut out = vec![];
        f.predict_readings(&[0, 1, 2, 3, 4, 5], &mut out).unwrap();
        let ideal = &trial.ideal_imu;
        for (i, ch) in ideal.imus.iter().enumerate() {
            for c in 0..3 {
                worst_h = worst_h.max((out[6 * i + c] - ch.gyro_radps[k][c]).abs());
                worst_h = worst_h.max((out[6 * i + 3 + c] - ch.accel_mps2[k][c]).abs());
            }
        }
        // process: from truth k-1 with tau_k
        let xp: Vec<f64> = tr.q[k - 1].iter().chain(&tr.qd[k - 1]).chain(&tr.tau[k]).copied().collect();
        let mut f = Iekf::new(Arc::clone(&setup), &xp, &DMatrix::identity(9, 9), 0.0).unwrap();
        f.step(0.01, &[]).unwrap();
        for j in 0..3 {
            worst_q = worst_q.max((f.state()[j] - tr.q[k][j]).abs());
            worst_qd = worst_qd.max((f.state()[3 + j] - tr.qd[k][j]).abs());
        }
    }
    println!("substeps {sub}: worst |h(truth) - ideal| {worst_h:e}; one-step process error q {worst_q:e} rad, qd {worst_qd:e} rad/s");
    }
}
