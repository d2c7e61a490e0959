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
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match kinefuse_viewer::main_with(&cli.args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kinefuse-viewer: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
