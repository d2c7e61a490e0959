//! # kinefuse-pipeline
//!
//! What every kinefuse service shares: the pipeline config file ([`config`]), the iceoryx2 setup of a
//! node and its topics with one set of quality-of-service settings ([`bus`]), and replay pacing
//! ([`pace`]). A service's `main` loads the config and calls its `run`; `run` uses a [`bus::Bus`].

pub mod bus;
pub mod config;
pub mod driver;
pub mod hosts;
pub mod log;
pub mod pace;
pub mod producer;
pub mod ready;

/// Errors of the shared plumbing.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The pipeline config is unreadable or wrong.
    #[error("{path}: {message}")]
    Config {
        /// File.
        path: std::path::PathBuf,
        /// What and where.
        message: String,
    },
    /// An iceoryx2 call failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
}

impl PipelineError {
    pub(crate) fn ipc(what: &str, e: impl std::fmt::Debug) -> Self {
        PipelineError::Ipc(format!("{what}: {e:?}"))
    }
}
