//! Helpers shared by the workspace's integration tests (issue #15), so that each crate's `tests/` does not
//! write them again. A dev-dependency only: no library or binary of the workspace depends on it.
//!
//! Without features it depends on no other crate (not even the workspace's), so every crate can
//! dev-depend on it without a cycle; the feature `probe` adds the pipeline's bus (kinefuse-pipeline,
//! kinefuse-msgs, iceoryx2) for the producer tests' `probe`. Crate-specific helpers (anything that needs
//! a crate's types) stay in that crate's `tests/common/`.
//!
//! - [`paths`]: the repository root and the bundled data under `data/` (`KINEFUSE_DATA_DIR`);
//! - [`temp`]: temporary folders that remove themselves when the test passes and stay when it panics, and
//!   files cut in the middle of a line;
//! - [`prefix`]: iceoryx2 pipeline prefixes unique to a process and test;
//! - [`pipeline`]: the text of pipeline configs (`pipeline.toml`);
//! - [`models`]: small URDF models written inline by the tests;
//! - [`bits`]: bitwise float comparisons (NaN = NaN where said);
//! - [`wait`]: polling a condition with a timeout, a child's exit, a binary's failure on bad input;
//!   [`rotation`]: textbook rotation formulas;
//! - `probe` (feature `probe`): subscribers that answer the start-up handshake and collect one producer's
//!   stream until END_OF_STREAM, from a producer's `run_with` run on a thread.
#![allow(clippy::unwrap_used)]

pub mod bits;
pub mod models;
pub mod paths;
pub mod pipeline;
pub mod prefix;
#[cfg(feature = "probe")]
pub mod probe;
pub mod rotation;
pub mod temp;
pub mod wait;

pub use paths::{data, data_dir, repo, repo_root};
pub use prefix::prefix;
pub use temp::{TempDir, temp_dir};
