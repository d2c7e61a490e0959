//! `kinefuse-viewer --pipeline <toml> [--port N]`: the live page of a running pipeline (see the library
//! docs); the same as `kinefuse view`.

use std::process::ExitCode;

use clap::Parser;

/// A live page of a running kinefuse pipeline on a loopback address.
#[derive(Debug, Parser)]
#[command(name = "kinefuse-viewer", version)]
struct Cli {
    #[command(flatten)]
    args: kinefuse_viewer::ViewArgs,
    #[command(flatten)]
    log: kinefuse_pipeline::log::LogArgs,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    kinefuse_pipeline::log::init_service("kinefuse-viewer", cli.log);
    match kinefuse_viewer::main_with(&cli.args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}
