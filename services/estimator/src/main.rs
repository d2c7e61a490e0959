//! `kinefuse-estimator --pipeline <pipeline.toml>`: the live IEKF process.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;

#[derive(Parser)]
#[command(name = "kinefuse-estimator", version, about = "kinefuse live estimator (iceoryx2 subscriber/publisher)")]
struct Args {
    /// Pipeline config (TOML).
    #[arg(long)]
    pipeline: PathBuf,
    #[command(flatten)]
    log: kinefuse_pipeline::log::LogArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    kinefuse_pipeline::log::init_service("kinefuse-estimator", args.log);
    let run = || -> anyhow::Result<()> {
        let cfg = kinefuse_pipeline::config::PipelineConfig::load(&args.pipeline)?;
        let s = kinefuse_estimator_service::run(&cfg, &|| false)?;
        tracing::info!(
            "{} estimates from {} IMU samples, {} marker frames and {} joint rows, {} input gaps, \
             {:.0} µs/step; faults {:?}; {} gaps bridged ({} prediction steps), {} failed steps, {} dead nodes cleaned, late streams given up {} / caught up {}",
            s.estimates,
            s.imu_samples,
            s.marker_frames,
            s.joint_rows,
            s.input_gaps,
            s.mean_step_us,
            s.faults,
            s.bridged_gaps,
            s.bridge_steps,
            s.failed_steps,
            s.dead_nodes_cleaned,
            s.streams_given_up,
            s.streams_readmitted
        );
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}
