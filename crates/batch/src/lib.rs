//! # kinefuse-batch
//!
//! Runs the estimator offline on recorded files, with exactly the code the live pipeline runs:
//! [`inputs`] reads the data a config names (or command-line overrides), [`epochs`] merges the streams
//! into time-ordered measurement epochs (the association rule of [`kinefuse_epochs`], which the live
//! estimator's assembler runs too), [`run`] starts the filter (from the truth, or with [`kinefuse_init`]
//! from a static window or from motion) and steps a [`kinefuse_estimator::Iekf`] through the epochs,
//! [`reference`] compares against ground truth (RMSD) and [`output`] writes `states.csv`, `states.mot`,
//! `tau.sto` and `summary.json`.

pub mod calibrate;
pub mod epochs;
pub mod excitation;
pub mod inputs;
pub mod output;
pub mod reference;
pub mod run;
pub mod timing;

use std::path::PathBuf;

/// A failure of an offline run, naming the file or element involved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BatchError {
    /// Reading a data file failed.
    #[error(transparent)]
    Io(#[from] kinefuse_io::IoError),
    /// The config is inconsistent with the data.
    #[error(transparent)]
    Config(#[from] kinefuse_config::ConfigError),
    /// The estimator refused a step or its setup.
    #[error("estimator: {0}")]
    Estimator(#[from] kinefuse_estimator::EstimatorError),
    /// Input data missing or inconsistent.
    #[error("{0}")]
    Data(String),
    /// `[initial.static]` found no static window (in time): the trial does not start at rest. With
    /// `[initial.motion]` configured the run falls back to it.
    #[error("{0}")]
    NotAtRest(String),
    /// Writing an output failed.
    #[error("{path}: {message}")]
    Output {
        /// File.
        path: PathBuf,
        /// Why.
        message: String,
    },
}

impl From<kinefuse_init::InitError> for BatchError {
    /// The same variant (and message) as before the initialisation had a crate of its own.
    fn from(e: kinefuse_init::InitError) -> Self {
        match e {
            kinefuse_init::InitError::Estimator(e) => BatchError::Estimator(e),
            kinefuse_init::InitError::NotAtRest(m) => BatchError::NotAtRest(m),
            kinefuse_init::InitError::Data(m) => BatchError::Data(m),
            other => BatchError::Data(other.to_string()),
        }
    }
}
