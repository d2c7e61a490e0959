//! Initial joint angles from a static window, without ground truth (issue #7, item 5).
//!
//! At rest every accelerometer reads the specific force `f = R_world_imuᵀ · (−g)` (+|g| along the sensor
//! axis pointing up) and every gyroscope reads its bias. [`solve_static_init`] finds the joint angles `q0`
//! (rad, model configuration order) that explain the mean specific forces of a static window by
//! Levenberg–Marquardt on
//!
//! ```text
//! cost(q) = Σ_imu eᵀ W e + Σ_j ((q_j − q_prior_j) / σ_prior_j)²,   e = f_meas_mps2 − f_pred_mps2(q)
//! ```
//!
//! where `W` is the inverse covariance of the mean specific force (sample covariance / count, plus a
//! model-error floor, see [`StaticInitOptions::force_floor_std_mps2`]). Gravity only fixes each IMU's tilt:
//! rotations about the vertical are unobservable (e.g. a vertical first joint of a robot arm), and such
//! joints keep their prior; the prior is also the first starting point, and further starts at ±π on the
//! observable joints catch flipped minima. The result carries the covariance of `q0` from the Gauss–Newton
//! normal matrix, per-IMU residuals, a per-joint "observable by gravity" flag, the gyroscope bias
//! estimates (mean gyro at rest) and an ambiguity warning when two distinct minima have nearly equal cost.
//!
//! [`detect_static_window`] finds the first window of samples in which the IMUs are at rest.
//!
//! Frames and units: world axes as in the model (`Model::gravity`, world frame, m/s²); IMU quantities in
//! the IMU frame's axes (a model frame, usually a fixed child link); angles in rad, angular rates in rad/s,
//! specific forces in m/s², times in s.
//!
//! The module's parts: [`window`] (window detection), [`solve`] (the solver: inputs, settings, its starts
//! and minima, covariance and observability) and [`diagnostics`] (the result types and what the solver
//! reports besides q0: residuals, gyro biases, ambiguity, warnings). The Cholesky factorisation is the
//! estimator's ([`kinefuse_estimator::linalg::Cholesky`], faer). Tests: on the public API in
//! `crates/init/tests/static_init.rs`; the gradient check of the private problem in `tests.rs`.

use kinefuse_model::ModelError;

mod diagnostics;
mod solve;
#[cfg(test)]
mod tests;
mod window;

pub use diagnostics::*;
pub use solve::*;
use window::describe_candidate;
pub use window::{WindowCandidate, detect_static_window, detect_static_window_with_band};

/// Accelerometer-norm band used by [`detect_static_window`]: within a static window each IMU's
/// `max ‖a‖ − min ‖a‖` must not exceed this, m/s².
pub const DEFAULT_ACCEL_BAND_MPS2: f64 = 0.3;

/// Why a static window could not be found or the static initialisation could not be solved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StaticInitError {
    /// A model call failed (unknown frame, wrong sizes, …).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// An argument is wrong; the message names it.
    #[error("static initialisation: invalid input: {0}")]
    InvalidInput(String),
    /// No window satisfied the static rule of [`detect_static_window_with_band`].
    #[error(
        "no static window of at least {min_duration_s} s with every gyro norm below {threshold_radps} rad/s and \
         every accelerometer-norm spread within {accel_band_mps2} m/s^2; {}",
        describe_candidate(.best, .quietest_sample)
    )]
    NoStaticWindow {
        /// Gyro-norm threshold used, rad/s.
        threshold_radps: f64,
        /// Accelerometer-norm band used, m/s².
        accel_band_mps2: f64,
        /// Required duration, s.
        min_duration_s: f64,
        /// The longest window that satisfied the rule (too short), if any sample did.
        best: Option<WindowCandidate>,
        /// The smallest "largest gyro norm over the IMUs" of any sample, rad/s, and its sample index: the
        /// threshold would have to exceed this for even one sample to count as static.
        quietest_sample: Option<(usize, f64)>,
    },
    /// The normal matrix was not positive definite (non-finite data or prior).
    #[error("static initialisation: the normal matrix is not positive definite (non-finite inputs?)")]
    Singular,
}
