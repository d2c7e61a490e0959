//! The `kinefuse` commands that start no pipeline — `check`, `convert`, `decode`, `report` and the
//! service front-ends — in one test binary. Each integration-test binary links the whole CLI (≈ 27 s of
//! wall time on a 2-core VM), so these share one; every test here runs subprocesses in its own
//! temporary folder (and, for the front-ends, on its own iceoryx2 prefix), so they may run concurrently.
#![allow(clippy::unwrap_used)]

#[path = "../common/mod.rs"]
mod common;

mod check;
mod convert;
mod decode;
mod report;
mod service_frontends;
