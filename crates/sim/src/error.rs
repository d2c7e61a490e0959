//! The crate's error type.

use std::path::PathBuf;

use kinefuse_io::IoError;
use kinefuse_model::ModelError;

/// Why a simulation was refused or failed. Every variant names the offending item.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    /// A sensor names a frame (URDF link) that the model does not have.
    #[error("{kind} '{sensor}': {source}")]
    UnknownFrame {
        /// `IMU` or `marker`.
        kind: &'static str,
        /// Sensor name.
        sensor: String,
        /// The model's error (names the frame and close candidates).
        #[source]
        source: ModelError,
    },
    /// A vector of the wrong length.
    #[error("{what}: expected {expected} values ({detail}), got {found}")]
    Length {
        /// Which vector, e.g. `q0` or `torque Sines.amplitude`.
        what: String,
        /// Required length.
        expected: usize,
        /// Given length.
        found: usize,
        /// What the values stand for, e.g. the joint names.
        detail: String,
    },
    /// A rate, step, duration that must be positive (and finite) is not.
    #[error("{what} must be positive and finite, got {value}")]
    NonPositive {
        /// Which parameter, e.g. `IMU 'imu1' rate_hz`.
        what: String,
        /// The value given.
        value: f64,
    },
    /// Any other invalid configuration value (NaN, negative noise, probability outside [0, 1], …).
    #[error("{what}: {message}")]
    Invalid {
        /// Which parameter.
        what: String,
        /// What is wrong with it.
        message: String,
    },
    /// The integration produced a non-finite number (the model blew up: too large a step or torque).
    #[error(
        "simulation produced a non-finite {what} at t = {time_s} s (try a smaller integration_dt_s or smaller torques)"
    )]
    NonFinite {
        /// Simulation time of the first non-finite value, s.
        time_s: f64,
        /// Which quantity (`q`, `q̇`, `q̈`, …), with the joint name.
        what: String,
    },
    /// A model algorithm refused its arguments (should not happen after validation).
    #[error("model: {0}")]
    Model(#[from] ModelError),
    /// Writing or re-reading a trial file failed.
    #[error(transparent)]
    Io(#[from] IoError),
    /// The output directory could not be created.
    #[error("{}: cannot create directory: {source}", path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}
