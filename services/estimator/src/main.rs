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
}

fn main() -> ExitCode {
    let args = Args::parse();
    let run = || -> anyhow::Result<()> {
        let cfg = kinefuse_pipeline::config::PipelineConfig::load(&args.pipeline)?;
        let s = kinefuse_estimator_service::run(&cfg, &|| false)?;
        eprintln!(
            "kinefuse-estimator: {} estimates from {} IMU samples and {} marker frames, {} input gaps, {:.0} µs/step",
            s.estimates, s.imu_samples, s.marker_frames, s.input_gaps, s.mean_step_us
        );
        Ok(())
    };
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("kinefuse-estimator: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
