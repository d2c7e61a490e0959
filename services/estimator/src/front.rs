//! The front-end of `kinefuse-estimator` and `kinefuse service estimator`: one [`Args`], one [`main_with`].

use std::fmt;
use std::path::PathBuf;
use std::process::ExitCode;

use crate::EstimatorStats;

#[derive(Debug, clap::Parser)]
#[command(name = "kinefuse-estimator", version, about = "kinefuse live estimator (iceoryx2 subscriber/publisher)")]
pub struct Args {
    /// Pipeline config (TOML).
    #[arg(long)]
    pub pipeline: PathBuf,
    #[command(flatten)]
    pub log: kinefuse_pipeline::log::LogArgs,
}

/// The summary line of a run.
impl fmt::Display for EstimatorStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} estimates from {} IMU samples, {} marker frames and {} joint rows, {} input gaps, \
             {:.0} µs/step; faults {:?}; {} gaps bridged ({} prediction steps), {} failed steps ({} re-initialisations), \
             {} dead nodes cleaned, late streams given up {} / caught up {}",
            self.estimates,
            self.imu_samples,
            self.marker_frames,
            self.joint_rows,
            self.input_gaps,
            self.mean_step_us,
            self.faults,
            self.bridged_gaps,
            self.bridge_steps,
            self.failed_steps,
            self.reinitialised,
            self.dead_nodes_cleaned,
            self.streams_given_up,
            self.streams_readmitted
        )
    }
}

fn run_args(args: &Args) -> anyhow::Result<()> {
    let cfg = kinefuse_pipeline::config::PipelineConfig::load(&args.pipeline)?;
    let stats = crate::run(&cfg, &|| false)?;
    tracing::info!("{stats}");
    Ok(())
}

/// `kinefuse-estimator` and `kinefuse service estimator`: logging (`kinefuse-estimator[<pid>]: …`), the
/// run, its summary line ([`EstimatorStats`]'s `Display`); errors as one `error:` line and a failure exit.
pub fn main_with(args: Args) -> ExitCode {
    kinefuse_pipeline::log::service_main("kinefuse-estimator", args.log, || run_args(&args))
}
