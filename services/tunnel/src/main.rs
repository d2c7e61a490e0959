//! `kinefuse-tunnel --pipeline <toml> --host <name>`: joins this host's part of a split pipeline to the
//! other hosts' (see the library docs; the same front-end as `kinefuse service tunnel`).

use std::process::ExitCode;

use clap::Parser as _;
use kinefuse_tunnel::{Args, main_with};

fn main() -> ExitCode {
    main_with(Args::parse())
}
