//! The front-end of `kinefuse-mocap-ingest` and `kinefuse service mocap-ingest`: one [`Args`], one [`main_with`] (the
//! producers' shared ones, [`kinefuse_pipeline::producer`]).

use std::process::ExitCode;

use kinefuse_pipeline::producer::ProducerArgs;

use crate::run_with;

/// Publishes marker frames of the pipeline's `[mocap]` source on `<prefix>/mocap` (iceoryx2).
#[derive(Debug, clap::Parser)]
#[command(name = "kinefuse-mocap-ingest", version)]
pub struct Args {
    #[command(flatten)]
    pub common: ProducerArgs,
}

/// `kinefuse-mocap-ingest` and `kinefuse service mocap-ingest`: logging (`kinefuse-mocap-ingest[<pid>]: …`), the run, its statistics line
/// ([`crate::RunStats`]'s `Display`); errors as one `error:` line and a failure exit.
pub fn main_with(args: Args) -> ExitCode {
    kinefuse_pipeline::producer::main_with("kinefuse-mocap-ingest", args.common, |cfg, opts| {
        run_with(cfg, opts, &|| false)
    })
}
