//! `kinefuse-viewer --pipeline <toml> [--port N]`: the live page of a running pipeline (see the library
//! docs); the same as `kinefuse view` and `kinefuse service viewer`.

use std::process::ExitCode;

use clap::Parser as _;
use kinefuse_viewer::{Args, main_with};

fn main() -> ExitCode {
    main_with(Args::parse())
}
