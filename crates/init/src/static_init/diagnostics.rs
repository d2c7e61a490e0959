//! What the static solver reports besides `q0` and its covariance: the result types ([`StaticInit`], its
//! per-IMU [`StaticImuResidual`]s and [`GyroBias`]es, the distinct [`StaticMinimum`]s) and the diagnostics
//! behind them: each IMU's fit at the solution, the gyro biases at rest, the ambiguity between two minima
//! of nearly equal cost, and the warnings that go with them.

use std::fmt::Write as _;

use kinefuse_model::{FrameIndex, Model, Vec3};
use nalgebra::DMatrix;

use super::*;

/// The fit of one IMU at the solution.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticImuResidual {
    /// Model frame of the IMU.
    pub frame: FrameIndex,
    /// Predicted specific force `R_world_imuᵀ (−g)` at `q0`, IMU axes, m/s².
    pub predicted_mps2: Vec3,
    /// Measured minus predicted specific force, IMU axes, m/s².
    pub residual_mps2: Vec3,
    /// Angle between the measured and the predicted specific force, rad.
    pub tilt_error_rad: f64,
    /// `‖f_meas‖ − ‖g‖`, m/s² (≠ 0: accelerometer scale/bias or residual motion).
    pub norm_error_mps2: f64,
    /// This IMU's weighted squared residual `eᵀ W e` (its share of the cost).
    pub chi2: f64,
}

/// Gyroscope bias estimate of one IMU: at rest the gyro reads its bias (Earth rate, 7.3e-5 rad/s, is
/// ignored).
#[derive(Clone, Debug, PartialEq)]
pub struct GyroBias {
    /// Model frame of the IMU.
    pub frame: FrameIndex,
    /// Bias in IMU axes, rad/s.
    pub bias_radps: Vec3,
    /// Standard deviation of the bias estimate per axis (sample std / √count), rad/s; `None` without a
    /// sample covariance.
    pub std_radps: Option<Vec3>,
}

/// A distinct local minimum found by the multi-start search.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticMinimum {
    /// Joint configuration, rad (revolute joints wrapped to within ±π of the prior).
    pub q_rad: Vec<f64>,
    /// Cost (χ²) at the minimum.
    pub cost: f64,
    /// Whether the configuration is within the model's position limits.
    pub within_limits: bool,
}

/// Result of [`solve_static_init`].
#[derive(Clone, Debug, PartialEq)]
pub struct StaticInit {
    /// Initial joint configuration, rad (m for prismatic joints), model configuration order.
    pub q0_rad: Vec<f64>,
    /// Covariance of `q0`, rad²: the inverse of the Gauss–Newton normal matrix (data + prior) at `q0` over
    /// the solved joints; joints held at their prior have the prior variance and no correlation.
    pub covariance_rad2: DMatrix<f64>,
    /// `√diag(covariance_rad2)`, rad.
    pub std_rad: Vec<f64>,
    /// Information the data add relative to the prior per joint at `q0`, `σ_prior² / σ_posterior² − 1` with
    /// every joint free (0: gravity says nothing about the joint).
    pub information_ratio: Vec<f64>,
    /// Per joint: observable by gravity, i.e. the information ratio at the first solution (all joints
    /// free, started from the prior) is at least [`StaticInitOptions::observable_information_ratio`].
    /// Unobservable joints keep their prior value and variance when
    /// [`StaticInitOptions::fix_unobservable_to_prior`] is set.
    pub observable_by_gravity: Vec<bool>,
    /// Per IMU (input order): the fit at `q0`.
    pub residuals: Vec<StaticImuResidual>,
    /// Per IMU (input order): the gyro bias estimate, `None` without a gyro mean.
    pub gyro_biases: Vec<Option<GyroBias>>,
    /// Cost (χ²) at `q0`.
    pub cost: f64,
    /// Levenberg–Marquardt iterations of the start that gave `q0`.
    pub iterations: usize,
    /// Every distinct minimum found, lowest cost first (the chosen one is among them).
    pub minima: Vec<StaticMinimum>,
    /// Set when a second distinct minimum is within [`StaticInitOptions::ambiguity_cost_delta`] of the
    /// chosen one; names both configurations.
    pub ambiguity: Option<String>,
    /// Other findings (IMUs that do not look static, large tilt residuals, joints far from their prior,
    /// non-converged starts, solution outside the limits).
    pub warnings: Vec<String>,
}

/// Joint values in degrees, for messages: `[a, b, …] deg`.
pub(super) fn fmt_deg(q: &[f64]) -> String {
    let v: Vec<String> = q.iter().map(|x| format!("{:.2}", x.to_degrees())).collect();
    format!("[{}] deg", v.join(", "))
}

/// The warning for an alternative minimum `alt` close in cost to the chosen one.
pub(super) fn describe_ambiguity(
    model: &Model,
    best: &StaticMinimum,
    alt: &StaticMinimum,
    options: &StaticInitOptions,
) -> String {
    let n = model.nq;
    let differ: Vec<String> = (0..n)
        .filter(|&j| wrap_pi(alt.q_rad[j] - best.q_rad[j]).abs() > 1e-3)
        .map(|j| model.velocity_names().get(j).cloned().unwrap_or_else(|| format!("#{j}")))
        .collect();
    format!(
        "ambiguous static initialisation: two minima within Δcost {:.3} (< {}): chosen q = {} (cost {:.4}), \
         alternative q = {} (cost {:.4}); joints that differ: {}",
        alt.cost - best.cost,
        options.ambiguity_cost_delta,
        fmt_deg(&best.q_rad),
        best.cost,
        fmt_deg(&alt.q_rad),
        alt.cost,
        differ.join(", ")
    )
}

/// Each IMU's residual at the solution (`pred`: the predicted specific forces), with warnings for a
/// specific force whose norm is off |g| by more than 5 % or whose direction is off by more than 5°.
pub(super) fn residuals(
    model: &Model,
    imus: &[StaticImu],
    pred: &[Vec3],
    prepared: &[Prepared],
    g_norm: f64,
    warnings: &mut Vec<String>,
) -> Vec<StaticImuResidual> {
    let mut residuals = Vec::with_capacity(imus.len());
    for ((imu, p), prep) in imus.iter().zip(pred).zip(prepared) {
        let e = imu.specific_force_mean_mps2 - p;
        let fm = imu.specific_force_mean_mps2;
        let tilt = fm.cross(p).norm().atan2(fm.dot(p));
        let norm_error = fm.norm() - g_norm;
        let frame_name = &model.frames[imu.frame].name;
        if norm_error.abs() > 0.05 * g_norm {
            warnings.push(format!(
                "IMU '{frame_name}': |f| = {:.3} m/s^2 differs from |g| = {g_norm:.3} m/s^2 by more than 5 %: not \
                 static, or accelerometer scale/bias error",
                fm.norm()
            ));
        }
        if tilt > 5f64.to_radians() {
            warnings.push(format!(
                "IMU '{frame_name}': measured and predicted specific force differ by {:.2} deg at the solution \
                 (IMU registration or model error?)",
                tilt.to_degrees()
            ));
        }
        residuals.push(StaticImuResidual {
            frame: imu.frame,
            predicted_mps2: *p,
            residual_mps2: e,
            tilt_error_rad: tilt,
            norm_error_mps2: norm_error,
            chi2: e.dot(&(prep.w * e)),
        });
    }
    residuals
}

/// Each IMU's gyro bias (its mean gyro over the window), with a warning for one above 0.05 rad/s.
pub(super) fn gyro_biases(model: &Model, imus: &[StaticImu], warnings: &mut Vec<String>) -> Vec<Option<GyroBias>> {
    imus.iter()
        .map(|imu| {
            imu.gyro_mean_radps.map(|b| {
                if b.norm() > 0.05 {
                    let name = &model.frames[imu.frame].name;
                    let mut s = String::new();
                    let _ = write!(s, "IMU '{name}': mean gyro {:.4} rad/s is large for a bias: not static?", b.norm());
                    warnings.push(s);
                }
                GyroBias {
                    frame: imu.frame,
                    bias_radps: b,
                    std_radps: imu
                        .gyro_sample_cov_radps2sq
                        .map(|c| c.diagonal().map(|v| (v.max(0.0) / imu.gyro_sample_count.max(1) as f64).sqrt())),
                }
            })
        })
        .collect()
}
