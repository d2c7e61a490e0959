//! The `kinefuse` tests that start pipelines (`kinefuse run`, services, echo, view, report --follow) in one
//! test binary. Each integration-test binary links the whole CLI (≈ 27 s of wall time on a 2-core VM), so
//! these share one; every test runs its processes in its own temporary folder on its own iceoryx2 prefix,
//! so they may run concurrently (two at a time on the CI's two cores, as within one file before).
//!
//! Three stay binaries of their own, because they compare timings that a concurrent pipeline would
//! disturb: `pipeline_slow_consumer` (its two tests already run one at a time), `pipeline_restart` (kills
//! and waits on services) and `view` (a run with the viewer against one without).
#![allow(clippy::unwrap_used)]

#[path = "../common/mod.rs"]
mod common;

mod access;
mod hosts;
mod logging;
mod observers_ready;
mod pipeline_candump_fifo;
mod pipeline_human;
mod pipeline_imu_names;
mod pipeline_joints;
mod pipeline_replay;
mod pipeline_static_init;
mod report_live;
