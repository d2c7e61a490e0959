//! `kinefuse-estimator --pipeline <pipeline.toml>`: the live IEKF process (the same front-end as
//! `kinefuse service estimator`).

use std::process::ExitCode;

use clap::Parser as _;
use kinefuse_estimator_service::{Args, main_with};

fn main() -> ExitCode {
    main_with(Args::parse())
}
