//! A KUKA iiwa 7 hanging from the ceiling (gravity +Y), driven by open-loop sine torques about a stable
//! pose: a bounded, rich synthetic trial with six IMUs, and the estimator config for it.
#![allow(dead_code, clippy::unwrap_used)]

use super::{SIM_DATA_AND_FILTER, TempDir, data, toml_path};
use kinefuse_model::{Vec3, load_urdf};
use kinefuse_sim::{ImuSpec, SimConfig, TorqueProfile, simulate};

pub const RATE: f64 = 100.0;
pub const DURATION: f64 = 8.0;
/// Xsens-like white noise per axis and sample (the pendulum trials of beyond_paper.rs and
/// synthetic_noise.rs use it too): gyroscope rad/s, accelerometer m/s².
pub const GYRO_SD: f64 = 0.002;
pub const ACCEL_SD: f64 = 0.015;
/// Level model gravity: the robot hangs from the ceiling, world Y up.
pub const G_LEVEL: [f64; 3] = [0.0, 9.81, 0.0];
/// A stable hanging pose (∂g/∂q positive definite): the sines swing about it instead of toppling.
pub const Q0: [f64; 6] = [0.0, 0.5, 0.0, 0.6, 0.0, 0.5];

/// An IMU at frame `name` sampled at `rate_hz` with the white noise [`GYRO_SD`], [`ACCEL_SD`].
pub fn noisy_imu(name: &str, rate_hz: f64) -> ImuSpec {
    ImuSpec { gyro_noise_sd_radps: GYRO_SD, accel_noise_sd_mps2: ACCEL_SD, ..ImuSpec::ideal(name, name, rate_hz) }
}

/// The `[[imu]]` sections of an estimator config for the IMUs `names`, their covariances `factor` × the
/// simulated noise variances.
pub fn imu_sections<S: AsRef<str>>(names: &[S], factor: f64) -> String {
    names
        .iter()
        .map(|n| {
            format!(
                "[[imu]]\nname = \"{}\"\ngyro-covariance = {}\naccel-covariance = {}\n\n",
                n.as_ref(),
                GYRO_SD.powi(2) * factor,
                ACCEL_SD.powi(2) * factor
            )
        })
        .collect()
}

/// Simulates the robot under `gravity` (optionally at rest for the first `rest_s`) and writes the trial.
pub fn trial(dir: &TempDir, gravity: Vec3, rest_s: f64) -> kinefuse_sim::Trial {
    let mut model = load_urdf(data("tcma/models/iiwa7.urdf")).unwrap().with_gravity(gravity);
    // Light viscous friction keeps the undamped arm from pumping energy into the light wrist joints
    // (which otherwise spin up within seconds); the estimator does not model it, its τ states absorb it.
    model.damping = vec![0.5, 0.5, 0.2, 0.2, 0.05, 0.05];
    let imus = (1..=6).map(|k| noisy_imu(&format!("imu_link_{k}"), RATE)).collect();
    // Static holding torque g(q0) plus sines switched on after `rest_s` (a zero-order hold at the IMU rate,
    // the filter's own process model).
    let mut d = kinefuse_model::Data::new(&model);
    let hold = kinefuse_model::generalized_gravity(&model, &mut d, &Q0).unwrap().clone();
    // Amplitudes M_jj(q0) · 0.1 rad · ω_j², cosines (zero mean velocity): each joint swings ≈ 0.1 rad.
    let m = kinefuse_model::crba(&model, &mut d, &Q0).unwrap().clone();
    let w = [1.3, 1.9, 2.7, 2.2, 3.4, 4.1];
    let amp: Vec<f64> = (0..6).map(|j| m[(j, j)] * 0.1 * w[j] * w[j]).collect();
    let n = (DURATION * RATE).round() as usize;
    let (mut time_s, mut tau) = (Vec::new(), Vec::new());
    for k in 0..=n {
        let t = k as f64 / RATE;
        let on = if t < rest_s { 0.0 } else { 1.0 };
        let v: Vec<f64> = (0..6).map(|j| hold[j] + on * amp[j] * (w[j] * (t - rest_s)).cos()).collect();
        time_s.extend([t, t + 1.0 / RATE - 1e-9]);
        tau.extend([v.clone(), v]);
    }
    let cfg = SimConfig {
        integration_dt_s: 2.5e-4,
        torque: TorqueProfile::Samples { time_s, tau },
        imus,
        seed: 11_000_011,
        joint_damping: true,
        ..SimConfig::new(DURATION, Q0.to_vec(), vec![0.0; 6])
    };
    let t = simulate(&model, &cfg).unwrap();
    t.write_dir(&**dir).unwrap();
    t
}

/// The estimator config for the trial in `dir`: gravity `g`, q0 = `q0` (or the static start), `extra`.
pub fn config(dir: &TempDir, name: &str, g: Vec3, initial: &str, extra: &str) -> std::path::PathBuf {
    let names: Vec<String> = (1..=6).map(|k| format!("imu_link_{k}")).collect();
    let imus = imu_sections(&names, 1.0);
    let q: Vec<String> = (1..=6).map(|j| format!("Rotation{}_{j} = \"q_Rotation{}_{j}\"", j - 1, j - 1)).collect();
    let tau: Vec<String> = (1..=6).map(|j| format!("Rotation{}_{j} = \"tau_Rotation{}_{j}\"", j - 1, j - 1)).collect();
    let text = format!(
        r#"[model]
urdf = {urdf}
gravity-mps2 = [{gx:?}, {gy:?}, {gz:?}]
{SIM_DATA_AND_FILTER}[initial]
{initial}
[process-noise]
tau = 1e-2
{imus}
[truth]
q-columns = {{ {q} }}
tau-columns = {{ {tau} }}
{extra}
"#,
        urdf = toml_path(&data("tcma/models/iiwa7.urdf")),
        gx = g.x,
        gy = g.y,
        gz = g.z,
        q = q.join(", "),
        tau = tau.join(", "),
    );
    dir.write(name, &text)
}
