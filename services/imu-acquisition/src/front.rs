//! The front-end of `kinefuse-imu-acquisition` and `kinefuse service imu-acquisition`: one [`Args`], one [`main_with`] (the
//! producers' shared ones, [`kinefuse_pipeline::producer`]).

use std::process::ExitCode;

use kinefuse_pipeline::producer::ProducerArgs;

use crate::run_with;

/// Publishes IMU samples of the pipeline's `[imu]` source on `<prefix>/imu` (iceoryx2).
#[derive(Debug, clap::Parser)]
#[command(name = "kinefuse-imu-acquisition", version)]
pub struct Args {
    #[command(flatten)]
    pub common: ProducerArgs,
}

/// `kinefuse-imu-acquisition` and `kinefuse service imu-acquisition`: logging (`kinefuse-imu-acquisition[<pid>]: …`), the run, its statistics line
/// ([`crate::RunStats`]'s `Display`); errors as one `error:` line and a failure exit.
pub fn main_with(args: Args) -> ExitCode {
    kinefuse_pipeline::producer::main_with("kinefuse-imu-acquisition", args.common, |cfg, opts| {
        run_with(cfg, opts, &|| false)
    })
}
