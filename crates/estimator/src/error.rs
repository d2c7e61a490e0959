//! Estimator errors.

use kinefuse_model::ModelError;

/// Why the filter could not be set up or could not take a step.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EstimatorError {
    /// A model call failed (wrong sizes, unknown frame, …).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// A setup value is wrong; the message names it.
    #[error("invalid filter setup: {0}")]
    Setup(String),
    /// An observation names a sensor index the setup does not have.
    #[error("observation for sensor #{index}, but the setup has {count} sensors")]
    UnknownSensor {
        /// Given index.
        index: usize,
        /// Number of sensors.
        count: usize,
    },
    /// Time went backwards.
    #[error("measurement time {t_s} s is before the filter time {filter_t_s} s")]
    TimeWentBackwards {
        /// Measurement time.
        t_s: f64,
        /// Current filter time.
        filter_t_s: f64,
    },
    /// The prediction produced a non-finite state (the estimate was left at the previous step).
    #[error("prediction to t = {t_s} s produced a non-finite state")]
    NonFiniteState {
        /// Time of the failed step.
        t_s: f64,
    },
    /// The smoother could not run over the recorded history; the message names the step.
    #[error("smoother: {0}")]
    Smoother(String),
}
