//! What the producer services (`imu-acquisition`, `mocap-ingest`) share beyond the [`crate::driver`]
//! plumbing: one error type.

use std::path::PathBuf;
use std::time::Duration;

use crate::PipelineError;
use crate::driver::DriverError;

/// Errors of a producer service (IMU acquisition, mocap ingestion).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProducerError {
    /// The pipeline config does not describe a usable source.
    #[error("{}: {message}", path.display())]
    Config {
        /// The pipeline config file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The recording cannot be read (the message names the file and line).
    #[error(transparent)]
    Io(#[from] kinefuse_io::IoError),
    /// The recording was read but cannot be published as it is.
    #[error("{}: {message}", path.display())]
    Recording {
        /// The recording.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Opening the bus or a topic failed.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// Loaning or sending a sample failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// Lossless start-up: the subscribers did not come.
    #[error(
        "timed out after {:.1} s waiting for {wanted} subscriber(s) on `{service}` ({connected} connected); \
         start the consumers first or lower `wait-for-subscribers`",
        waited.as_secs_f64()
    )]
    NoSubscribers {
        /// The service waited on.
        service: String,
        /// `wait-for-subscribers`.
        wanted: usize,
        /// Subscribers connected at the timeout.
        connected: usize,
        /// How long it waited.
        waited: Duration,
    },
    /// A live source (a device driver, a mocap server client) failed.
    #[error("{device}: {message}")]
    Device {
        /// The device, server or stream.
        device: String,
        /// What went wrong.
        message: String,
    },
}

impl From<DriverError> for ProducerError {
    fn from(e: DriverError) -> Self {
        match e {
            DriverError::Config { path, message } => Self::Config { path, message },
            DriverError::NoSubscribers { service, wanted, connected, waited } => {
                Self::NoSubscribers { service, wanted, connected, waited }
            }
            DriverError::Pipeline(e) => Self::Pipeline(e),
        }
    }
}
