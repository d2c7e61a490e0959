//! What to simulate: initial state, torques, sensors, noise.

use std::collections::HashSet;

use kinefuse_model::{FrameIndex, Model};

use crate::error::SimError;
use crate::torque::TorqueProfile;

/// One simulated trial.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    /// Length of the trial, s (sensor and truth samples are taken in `[0, duration_s]`).
    pub duration_s: f64,
    /// Fixed RK4 step, s (e.g. `1e-4`).
    pub integration_dt_s: f64,
    /// Initial configuration, one value per configuration variable (rad or m), model order.
    pub q0: Vec<f64>,
    /// Initial velocity, one value per velocity variable (rad/s or m/s), model order.
    pub qd0: Vec<f64>,
    /// Applied joint torques `τ(t)`.
    pub torque: TorqueProfile,
    /// IMUs to sample.
    pub imus: Vec<ImuSpec>,
    /// Markers to sample.
    pub markers: Vec<MarkerSpec>,
    /// Seed of every random draw (noise, dropouts).
    pub seed: u64,
    /// Apply the URDF viscous damping `τ_damping = −d ∘ q̇` ([`Model::damping`]) in addition to `torque`.
    pub joint_damping: bool,
}

impl Default for SimConfig {
    /// 1 s at `dt = 1e-4`, zero torque, no sensors, seed 0, no damping, and **empty** `q0`/`qd0` (set them).
    fn default() -> Self {
        Self {
            duration_s: 1.0,
            integration_dt_s: 1e-4,
            q0: Vec::new(),
            qd0: Vec::new(),
            torque: TorqueProfile::Zero,
            imus: Vec::new(),
            markers: Vec::new(),
            seed: 0,
            joint_damping: false,
        }
    }
}

impl SimConfig {
    /// A trial of `duration_s` from `(q0, qd0)`, other fields as in [`Default`].
    #[must_use]
    pub fn new(duration_s: f64, q0: Vec<f64>, qd0: Vec<f64>) -> Self {
        Self { duration_s, q0, qd0, ..Self::default() }
    }

    /// A trial of `duration_s` starting at rest at `q = 0`.
    #[must_use]
    pub fn at_rest(model: &Model, duration_s: f64) -> Self {
        Self::new(duration_s, vec![0.0; model.nq], vec![0.0; model.nv])
    }
}

/// A strapdown IMU (gyroscope + accelerometer) rigidly attached to a model frame, readings in that frame.
///
/// Sample `k` is stamped `k / rate_hz` (the sensor's clock) and measures the true state at
/// `k / rate_hz + time_offset_s` (so a positive offset means the readings are *late* relative to their
/// stamps); samples whose measuring time falls outside `[0, duration_s]` are not produced.
/// Recorded value = ideal + bias + white Gaussian noise (per-sample standard deviations, not densities).
/// With probability `dropout_probability` a whole sample (gyro and accel) is replaced by NaN.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct ImuSpec {
    /// IMU name (the `<name>_gx …` columns of `imu.csv`).
    pub name: String,
    /// Model frame (URDF link) the IMU is attached to.
    pub frame: String,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Gyroscope noise standard deviation per sample and axis, rad/s.
    pub gyro_noise_sd_radps: f64,
    /// Accelerometer noise standard deviation per sample and axis, m/s².
    pub accel_noise_sd_mps2: f64,
    /// Constant gyroscope bias, rad/s, sensor axes.
    pub gyro_bias_radps: [f64; 3],
    /// Constant accelerometer bias, m/s², sensor axes.
    pub accel_bias_mps2: [f64; 3],
    /// Measuring time minus stamp, s.
    pub time_offset_s: f64,
    /// Probability in `[0, 1]` that a sample is lost (NaN row).
    pub dropout_probability: f64,
}

impl ImuSpec {
    /// A perfect IMU: no noise, bias, offset or dropouts.
    #[must_use]
    pub fn ideal(name: &str, frame: &str, rate_hz: f64) -> Self {
        Self { name: name.to_string(), frame: frame.to_string(), rate_hz, ..Self::default() }
    }
}

/// A motion-capture marker at the origin of a model frame, position in world coordinates (m).
///
/// Sample `k` is at `t = k / rate_hz` (stamp = measuring time). Recorded value = true position + white
/// Gaussian noise (`noise_sd_m` per coordinate); NaN while the stamp lies in an occlusion interval
/// `[start, end]` (closed).
#[derive(Clone, Debug, PartialEq, Default)]
pub struct MarkerSpec {
    /// Marker name (TRC label).
    pub name: String,
    /// Model frame (URDF link) whose origin is the marker.
    pub frame: String,
    /// Sample rate, Hz.
    pub rate_hz: f64,
    /// Noise standard deviation per coordinate, m.
    pub noise_sd_m: f64,
    /// Occlusion intervals `(start_s, end_s)`, closed, during which the marker is NaN.
    pub occlusion: Vec<(f64, f64)>,
}

impl MarkerSpec {
    /// A noiseless, never occluded marker.
    #[must_use]
    pub fn ideal(name: &str, frame: &str, rate_hz: f64) -> Self {
        Self { name: name.to_string(), frame: frame.to_string(), rate_hz, ..Self::default() }
    }
}

/// Frame indices resolved by [`validate`].
#[derive(Debug)]
pub(crate) struct Resolved {
    pub imu_frames: Vec<FrameIndex>,
    pub marker_frames: Vec<FrameIndex>,
}

fn positive(what: impl FnOnce() -> String, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v > 0.0 { Ok(()) } else { Err(SimError::NonPositive { what: what(), value: v }) }
}

fn finite(what: impl FnOnce() -> String, v: f64) -> Result<(), SimError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(SimError::Invalid { what: what(), message: format!("must be finite, got {v}") })
    }
}

fn non_negative(what: impl FnOnce() -> String, v: f64) -> Result<(), SimError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(SimError::Invalid { what: what(), message: format!("must be finite and ≥ 0, got {v}") })
    }
}

/// `v` has `n` values (one per joint; `names` are the joint names used in messages), all finite.
pub(crate) fn state_vec(what: &str, v: &[f64], n: usize, names: &[String]) -> Result<(), SimError> {
    if v.len() != n {
        return Err(SimError::Length {
            what: what.to_string(),
            expected: n,
            found: v.len(),
            detail: format!("one per joint: {}", names.join(", ")),
        });
    }
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(SimError::Invalid {
            what: format!("{what}[{i}] (joint {})", names.get(i).map_or("?", String::as_str)),
            message: format!("must be finite, got {}", v[i]),
        });
    }
    Ok(())
}

fn sensor_name(kind: &str, name: &str, seen: &mut HashSet<String>) -> Result<(), SimError> {
    if name.trim().is_empty() || name.trim() != name {
        return Err(SimError::Invalid {
            what: format!("{kind} name '{name}'"),
            message: "must be non-empty without surrounding spaces".into(),
        });
    }
    if !seen.insert(name.to_string()) {
        return Err(SimError::Invalid { what: format!("{kind} name '{name}'"), message: "used twice".into() });
    }
    Ok(())
}

/// Checks every field of `cfg` against `model` and resolves the sensor frames.
pub(crate) fn validate(model: &Model, cfg: &SimConfig) -> Result<Resolved, SimError> {
    let names = model.velocity_names();
    if model.nq != model.nv {
        return Err(SimError::Invalid {
            what: format!("model '{}'", model.name),
            message: format!("nq = {} ≠ nv = {}: only 1-DoF joints are supported", model.nq, model.nv),
        });
    }
    positive(|| "duration_s".into(), cfg.duration_s)?;
    positive(|| "integration_dt_s".into(), cfg.integration_dt_s)?;
    state_vec("q0", &cfg.q0, model.nq, &names)?;
    state_vec("qd0", &cfg.qd0, model.nv, &names)?;
    cfg.torque.validate(&names)?;
    if cfg.joint_damping {
        state_vec("model damping", &model.damping, model.nv, &names)?;
    }
    let mut seen = HashSet::new();
    let mut imu_frames = Vec::with_capacity(cfg.imus.len());
    for imu in &cfg.imus {
        let n = &imu.name;
        sensor_name("IMU", n, &mut seen)?;
        let fid = model.frame_id(&imu.frame).map_err(|source| SimError::UnknownFrame {
            kind: "IMU",
            sensor: n.clone(),
            source,
        })?;
        positive(|| format!("IMU '{n}' rate_hz"), imu.rate_hz)?;
        non_negative(|| format!("IMU '{n}' gyro_noise_sd_radps"), imu.gyro_noise_sd_radps)?;
        non_negative(|| format!("IMU '{n}' accel_noise_sd_mps2"), imu.accel_noise_sd_mps2)?;
        for (i, b) in imu.gyro_bias_radps.iter().enumerate() {
            finite(|| format!("IMU '{n}' gyro_bias_radps[{i}]"), *b)?;
        }
        for (i, b) in imu.accel_bias_mps2.iter().enumerate() {
            finite(|| format!("IMU '{n}' accel_bias_mps2[{i}]"), *b)?;
        }
        finite(|| format!("IMU '{n}' time_offset_s"), imu.time_offset_s)?;
        let p = imu.dropout_probability;
        if !(0.0..=1.0).contains(&p) {
            return Err(SimError::Invalid {
                what: format!("IMU '{n}' dropout_probability"),
                message: format!("must be in [0, 1], got {p}"),
            });
        }
        imu_frames.push(fid);
    }
    let mut seen = HashSet::new();
    let mut marker_frames = Vec::with_capacity(cfg.markers.len());
    for m in &cfg.markers {
        let n = &m.name;
        sensor_name("marker", n, &mut seen)?;
        let fid = model.frame_id(&m.frame).map_err(|source| SimError::UnknownFrame {
            kind: "marker",
            sensor: n.clone(),
            source,
        })?;
        positive(|| format!("marker '{n}' rate_hz"), m.rate_hz)?;
        non_negative(|| format!("marker '{n}' noise_sd_m"), m.noise_sd_m)?;
        for (i, &(a, b)) in m.occlusion.iter().enumerate() {
            if !(a.is_finite() && b.is_finite() && a <= b) {
                return Err(SimError::Invalid {
                    what: format!("marker '{n}' occlusion[{i}]"),
                    message: format!("must be finite with start ≤ end, got ({a}, {b})"),
                });
            }
        }
        marker_frames.push(fid);
    }
    Ok(Resolved { imu_frames, marker_frames })
}
