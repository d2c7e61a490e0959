//! `kinefuse-mocap-ingest --pipeline <pipeline.toml>`: publishes the `[mocap]` source of a pipeline (the same
//! front-end as `kinefuse service mocap-ingest`).

use std::process::ExitCode;

use clap::Parser as _;
use kinefuse_mocap_ingest::{Args, main_with};

fn main() -> ExitCode {
    main_with(Args::parse())
}
