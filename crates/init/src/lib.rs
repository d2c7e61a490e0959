//! # kinefuse-init
//!
//! The filter's initial state (x₀, P₀) without ground truth, computed the same way by offline runs and by
//! the live estimator: [`static_init`] (the static solver, split into window detection, the
//! Levenberg–Marquardt solver and its diagnostics), [`static_window`] (`[initial.static]`: q0 from the
//! first static window of the IMU data, with that solver; and, for a recording that is still growing,
//! whether that window is decided yet) and [`motion`] (`[initial.motion]`: q0 from the first seconds of
//! motion, filtered and smoothed back to the start).

pub mod motion;
pub mod static_init;
pub mod static_window;

pub use motion::{MotionInitReport, apply_motion_init};
pub use static_window::{StaticInitReport, StaticWindowState, apply_static_init_recording, static_window_state};

/// Why no initial state could be found.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum InitError {
    /// The estimator refused a step or its setup.
    #[error("estimator: {0}")]
    Estimator(#[from] kinefuse_estimator::EstimatorError),
    /// Input data missing or inconsistent.
    #[error("{0}")]
    Data(String),
    /// `[initial.static]` found no static window (in time): the trial does not start at rest. With
    /// `[initial.motion]` configured the callers fall back to it.
    #[error("{0}")]
    NotAtRest(String),
}
