//! The front-end of `kinefuse-mocap-ingest` and `kinefuse service mocap-ingest`: one [`Args`], one [`main_with`].

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use kinefuse_pipeline::config::PipelineConfig;

use crate::{Options, run_with};

/// Publishes marker frames of the pipeline's `[mocap]` source on `<prefix>/mocap` (iceoryx2).
#[derive(Debug, clap::Parser)]
#[command(name = "kinefuse-mocap-ingest", version)]
pub struct Args {
    /// The pipeline config (its `prefix`, `mode`, `buffer` and `[mocap]` section).
    #[arg(long, value_name = "pipeline.toml")]
    pub pipeline: PathBuf,
    /// Longest wait for `wait-for-subscribers` subscribers, s.
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    pub wait_timeout_s: f64,
    /// Longest time to keep the ports open after END_OF_STREAM while subscribers remain, s.
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    pub linger_s: f64,
    /// Lossless start-up: longest wait for every subscriber to announce itself (READY) before the first
    /// sample, s.
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    pub ready_timeout_s: f64,
    /// Lossless start-up: time left to subscribers that did not announce themselves to connect, s.
    #[arg(long, value_name = "S", default_value_t = 0.2)]
    pub connect_grace_s: f64,
    #[command(flatten)]
    pub log: kinefuse_pipeline::log::LogArgs,
}

fn seconds(name: &str, s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s).with_context(|| format!("--{name}: expected a number of seconds ≥ 0, found {s}"))
}

fn run_args(args: &Args) -> anyhow::Result<()> {
    let opts = Options {
        subscriber_timeout: seconds("wait-timeout-s", args.wait_timeout_s)?,
        linger: seconds("linger-s", args.linger_s)?,
        connect_grace: seconds("connect-grace-s", args.connect_grace_s)?,
        ready_timeout: seconds("ready-timeout-s", args.ready_timeout_s)?,
    };
    let cfg = PipelineConfig::load(&args.pipeline)?;
    // SIGINT/SIGTERM are handled by iceoryx2 inside the run (reported through `node.wait`).
    let stats = run_with(&cfg, &opts, &|| false)?;
    tracing::info!("{stats}");
    Ok(())
}

/// `kinefuse-mocap-ingest` and `kinefuse service mocap-ingest`: logging (`kinefuse-mocap-ingest[<pid>]: …`), the run, its
/// statistics line ([`crate::RunStats`]'s `Display`); errors as one `error:` line and a failure exit.
pub fn main_with(args: Args) -> ExitCode {
    kinefuse_pipeline::log::init_service("kinefuse-mocap-ingest", args.log);
    match run_args(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}
