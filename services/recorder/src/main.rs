//! `kinefuse-recorder --pipeline <toml> [--out DIR]`: records a running pipeline (see the library docs;
//! the same front-end as `kinefuse service recorder`).

use std::process::ExitCode;

use clap::Parser as _;
use kinefuse_recorder::{Args, main_with};

fn main() -> ExitCode {
    main_with(Args::parse())
}
