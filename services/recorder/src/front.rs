//! The front-end of `kinefuse-recorder` and `kinefuse service recorder`: one [`Args`], one [`main_with`].

use std::fmt;
use std::path::PathBuf;
use std::process::ExitCode;

use kinefuse_pipeline::config::PipelineConfig;

use crate::RecorderStats;

/// Records the topics of a kinefuse pipeline into an MCAP log plus states.csv/.mot and recorder.json.
#[derive(Debug, clap::Parser)]
#[command(name = "kinefuse-recorder", version)]
pub struct Args {
    /// The pipeline config (TOML).
    #[arg(long, value_name = "TOML")]
    pub pipeline: PathBuf,
    /// Output folder (overrides `[recorder] out`).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[command(flatten)]
    pub log: kinefuse_pipeline::log::LogArgs,
}

/// The summary line: `recorded into <dir> (ended by <reason>, <wall time> s)`.
impl fmt::Display for RecorderStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "recorded into {} (ended by {:?}, {:.2} s)", self.out_dir, self.ended_by, self.wall_time_s)
    }
}

fn run_args(args: &Args) -> anyhow::Result<()> {
    let cfg = PipelineConfig::load(&args.pipeline)?;
    let out = crate::out_dir(&cfg, args.out.as_deref());
    let stats = crate::run(&cfg, &out, &|| false)?;
    for (name, t) in &stats.topics {
        if !t.recorded {
            continue;
        }
        let gaps = if t.gaps.missing > 0 {
            format!(
                ", {} missing in {} gap(s) ({}..={})",
                t.gaps.missing,
                t.gaps.jumps,
                t.gaps.first_missing.unwrap_or(0),
                t.gaps.last_missing.unwrap_or(0)
            )
        } else {
            String::new()
        };
        tracing::info!("{name}: {} messages{gaps}", t.count);
    }
    for w in &stats.warnings {
        tracing::warn!("{w}");
    }
    tracing::info!("{stats}");
    Ok(())
}

/// `kinefuse-recorder` and `kinefuse service recorder`: logging (`kinefuse-recorder[<pid>]: …`), the
/// recording, a line per recorded topic, the warnings, the summary line ([`RecorderStats`]'s `Display`);
/// errors as one `error:` line and a failure exit.
pub fn main_with(args: Args) -> ExitCode {
    kinefuse_pipeline::log::service_main("kinefuse-recorder", args.log, || run_args(&args))
}
