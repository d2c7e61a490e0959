//! `kinefuse-imu-acquisition --pipeline <pipeline.toml>`: publishes the `[imu]` source of a pipeline (the same
//! front-end as `kinefuse service imu-acquisition`).

use std::process::ExitCode;

use clap::Parser as _;
use kinefuse_imu_acquisition::{Args, main_with};

fn main() -> ExitCode {
    main_with(Args::parse())
}
