//! A synthetic trial with realistic IMU noise, end to end through the files: kinefuse-sim drives the TCMA
//! pendulum (gravity −Y) with known torques and samples three IMUs at 100 Hz with Xsens-like white noise
//! (gyroscope 0.002 rad/s, accelerometer 0.015 m/s² per axis and sample); the trial is written as
//! `imu.csv` + `truth.csv`, a config is written for it, and `run::estimate` must recover q to a few
//! tenths of a degree and τ to a few hundredths of a N m.
//!
//! Torques: zero-order hold at the IMU rate, τ(t) = τ_k on [t_k, t_{k+1}), built with
//! `TorqueProfile::Samples` (the jump 1 ns before each sample time). That is the filter's own model: the
//! prediction from t_{k−1} to t_k integrates with the previous posterior τ (the state's τ is the torque
//! of the interval that starts at its time), the random walk is added at t_k, and the accelerometer at
//! t_k sees the new τ_k. With this ZOH the process model is exact up to the simulator's RK4 meeting
//! the jump at the last stage of a grid step (≈ h/6·M⁻¹Δτ ≈ 1e-4 rad/s per sample at h = 2.5e-4 s, 20×
//! below the gyroscope noise) and the filter is consistent (τ RMSD ≈ its own sd, NIS ≈ rows). Measured
//! alternatives: the smooth sines themselves give q 0.06–0.09° and τ 0.03 N m (the τ-constant
//! assumption costs ≈ τ̇·dt/2); a ZOH held backwards, τ = τ_k on (t_{k−1}, t_k], is a half-sample
//! mismatch and gives q 0.12–0.17°, τ 0.05 N m, NIS ≈ 40 (an overconfident filter).
//! The ZOH values are samples of smooth sines, so the step-to-step change is ≤ A·ω·dt ≈ 0.03 N m: the
//! process noise is Q_τ = 1e-3 (N m)² per step, about that change squared.
#![allow(clippy::unwrap_used)]

mod common;

use common::kuka::{imu_sections, noisy_imu};
use common::{SIM_DATA_AND_FILTER, TempDir, data, toml_path};
use kinefuse_batch::run::{EstimateOptions, estimate};
use kinefuse_model::{Vec3, load_urdf};
use kinefuse_sim::{SimConfig, TorqueProfile, simulate};

const RATE: f64 = 100.0;
const DURATION: f64 = 6.0;

fn smooth_torque(t: f64) -> Vec<f64> {
    common::pendulum_torque(t)
}

fn zoh_torque() -> TorqueProfile {
    common::zoh_torque(DURATION, RATE)
}

#[test]
fn noisy_imus_recover_q_and_tau() {
    let urdf = data("tcma/models/pendulum.urdf");
    let model = load_urdf(&urdf).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0));
    let q0 = [0.3, -0.2, 0.4];
    let imu = |name: &str| noisy_imu(name, RATE);
    let cfg = SimConfig {
        integration_dt_s: 2.5e-4,
        torque: zoh_torque(),
        imus: vec![imu("imu_upper"), imu("imu_middle"), imu("imu_lower")],
        seed: 20_250_512,
        ..SimConfig::new(DURATION, q0.to_vec(), vec![0.0; 3])
    };
    let trial = simulate(&model, &cfg).unwrap();
    // The torque really is held: the truth at t_k is smooth(t_k).
    for k in [1usize, 250, 600] {
        assert_eq!(trial.truth.tau[k], smooth_torque(k as f64 / RATE), "ZOH torque at sample {k}");
    }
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
    let imus = imu_sections(&["imu_upper", "imu_middle", "imu_lower"], 1.0);
    let text = format!(
        r#"description = "kinefuse-sim: TCMA pendulum, ZOH torques, Xsens-like IMU noise"
[model]
urdf = {urdf}
gravity-mps2 = [0.0, -9.81, 0.0]

{SIM_DATA_AND_FILTER}iterations = 2

[initial]
q-rad = [{q0}]
p0 = {{ q = 1e-4, qd = 1e-4, tau = 1.0 }}

[process-noise]
tau = 1e-3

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
    assert!(r.reports.iter().all(|p| p.rows == 18 && p.status.0 == 0));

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

    // q: the brief's bound (a few tenths of a degree), on every epoch; and a regression bound. Observed
    // 0.012–0.021°; 0.1° is 5× that and still below the 0.06–0.17° of the mismatched torque models above.
    for j in 0..3 {
        assert!(q_all[j] < 0.5, "joint {j}: q RMSD {}°", q_all[j]);
        assert!(q_all[j] < 0.1, "joint {j}: q RMSD {}° (was ≈ 0.02°)", q_all[j]);
    }
    // τ bound. One accelerometer axis with 0.015 m/s² noise on a lever of ≈ 0.5 m gives q̈ to ≈ 0.03
    // rad/s², i.e. τ = M q̈ + … to ≈ 0.03·(0.1…0.9 kg m²) ≈ 0.003–0.03 N m per sample, before the
    // random-walk smoothing over a few samples; the filter's own mean sd (from R = the true noise and Q_τ)
    // is 0.023 / 0.012 / 0.004 N m and the observed RMSD equals it. 0.05 N m is about twice the largest,
    // after the burn-in and on every epoch (the first steps from τ0 = 0 add little).
    for j in 0..3 {
        assert!(tau_rmsd[j] < 0.05, "joint {j}: τ RMSD {} N m after the burn-in", tau_rmsd[j]);
        assert!(tau_all[j] < 0.05, "joint {j}: τ RMSD {} N m over all epochs", tau_all[j]);
        // Consistency: the filter's own uncertainty describes its error (within a factor of 2 both ways;
        // a consistent filter gives RMSD ≈ sd).
        assert!(
            tau_rmsd[j] < 2.0 * tau_sd[j] && tau_rmsd[j] > 0.5 * tau_sd[j],
            "joint {j}: τ RMSD {} vs mean sd {}",
            tau_rmsd[j],
            tau_sd[j]
        );
    }
    // With R equal to the true noise, the NIS averages ≈ rows = 18 (χ²₁₈; observed 16.6). Q_τ is a
    // modelling choice, so a band of 1.5× either way (the backward-held ZOH gives ≈ 40).
    assert!((12.0..27.0).contains(&mean_nis), "mean NIS {mean_nis} for 18 rows");
}
