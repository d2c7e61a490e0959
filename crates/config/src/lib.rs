//! # kinefuse-config
//!
//! The estimator configuration file (TOML, kebab-case keys, unknown keys rejected) and its conversion into
//! a validated [`kinefuse_estimator::FilterSetup`]. Every key is documented in `docs/config.md`.
//! Paths inside a config resolve relative to the config file's folder.

mod build;
mod schema;

pub use build::{
    AugmentKind, AugmentedState, Built, InitialState, ReleaseDetect, build, load_model, read_registration_file,
};
pub use schema::*;

use std::path::{Path, PathBuf};

/// A config file that could not be read, parsed or applied. The message names the file and the element.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct ConfigError {
    /// The config file.
    pub path: PathBuf,
    /// What is wrong and where.
    pub message: String,
}

impl ConfigError {
    pub(crate) fn new(path: &Path, message: impl Into<String>) -> Self {
        Self { path: path.to_path_buf(), message: message.into() }
    }
}

/// Reads and parses a config file.
pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::new(path, format!("cannot read: {e}")))?;
    parse(&text, path)
}

/// Parses config text; `path` is used for messages and as the base of relative paths.
pub fn parse(text: &str, path: &Path) -> Result<Config, ConfigError> {
    let mut cfg: Config = toml::from_str(text).map_err(|e| ConfigError::new(path, e.to_string()))?;
    cfg.source = path.to_path_buf();
    cfg.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
    Ok(cfg)
}
