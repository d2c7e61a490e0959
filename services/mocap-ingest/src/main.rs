//! `kinefuse-mocap-ingest --pipeline <pipeline.toml>`: publishes the `[mocap]` source of a pipeline.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use anyhow::Context as _;
use clap::Parser;
use kinefuse_mocap_ingest::{Options, run_with};
use kinefuse_pipeline::config::PipelineConfig;

/// Publishes marker frames of the pipeline's `[mocap]` source on `<prefix>/mocap` (iceoryx2).
#[derive(Debug, Parser)]
#[command(name = "kinefuse-mocap-ingest", version)]
struct Args {
    /// The pipeline config (its `prefix`, `mode`, `buffer` and `[mocap]` section).
    #[arg(long, value_name = "pipeline.toml")]
    pipeline: PathBuf,
    /// Longest wait for `wait-for-subscribers` subscribers, s.
    #[arg(long, value_name = "S", default_value_t = 30.0)]
    wait_timeout_s: f64,
    /// Longest time to keep the ports open after END_OF_STREAM while subscribers remain, s.
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    linger_s: f64,
    /// Lossless start-up: longest wait for every subscriber to announce itself (READY) before the first
    /// sample, s.
    #[arg(long, value_name = "S", default_value_t = 2.0)]
    ready_timeout_s: f64,
    /// Lossless start-up: time left to subscribers that did not announce themselves to connect, s.
    #[arg(long, value_name = "S", default_value_t = 0.2)]
    connect_grace_s: f64,
    #[command(flatten)]
    log: kinefuse_pipeline::log::LogArgs,
}

fn seconds(name: &str, s: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(s).with_context(|| format!("--{name}: expected a number of seconds ≥ 0, found {s}"))
}

fn main_inner(args: &Args) -> anyhow::Result<()> {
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

fn main() -> ExitCode {
    let args = Args::parse();
    kinefuse_pipeline::log::init_service("kinefuse-mocap-ingest", args.log);
    match main_inner(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}
