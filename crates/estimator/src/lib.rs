//! # kinefuse-estimator
//!
//! The tightly coupled iterated extended Kalman filter of kinefuse: state `x = (q, q̇, τ)` (rad, rad/s,
//! N m; 3·nv numbers) over a [`kinefuse_model::Model`], process model `q̈ = M⁻¹(τ − C − g)` integrated by
//! RK4 with τ held constant (τ a random walk), and stacked measurement models: gyroscope, accelerometer
//! (specific force, which depends on q̈ and therefore makes τ observable), marker positions, virtual zero
//! torque, encoders and joint-torque sensors. Only the rows present at a step are stacked.
//!
//! The crate does no I/O: callers (the offline CLI, the live estimator service) turn files or messages into
//! [`Observation`]s and call [`Iekf::step`] — the same code path for batch and live runs.

mod error;
mod exact;
mod iekf;
pub mod integrity;
mod jacobian;
pub mod linalg;
pub mod process;
pub mod process_noise;
mod sensor;
mod setup;
pub mod smoother;
pub mod so3;

pub use error::EstimatorError;
pub use iekf::BlockInnovation;
pub use iekf::{Checkpoint, History, HistoryStep, Iekf, Observation, StepReport, StepStatus};
pub use jacobian::Row;
pub use process_noise::TauWalk;
pub use sensor::{SensorKind, SensorSpec};
pub use setup::{
    AdaptiveNoise, BaseTilt, CovarianceUpdate, FilterOptions, FilterSetup, MeasurementJacobian, ProcessJacobian,
};
