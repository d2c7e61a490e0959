//! `kinefuse-recorder --pipeline <toml> [--out DIR]`: records a running pipeline (see the library docs).

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Parser;
use kinefuse_pipeline::config::PipelineConfig;

/// Records the topics of a kinefuse pipeline into an MCAP log plus states.csv/.mot and recorder.json.
#[derive(Debug, Parser)]
#[command(name = "kinefuse-recorder", version)]
struct Args {
    /// The pipeline config (TOML).
    #[arg(long, value_name = "TOML")]
    pipeline: PathBuf,
    /// Output folder (overrides `[recorder] out`).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    #[command(flatten)]
    log: kinefuse_pipeline::log::LogArgs,
}

fn main() -> ExitCode {
    let args = Args::parse();
    kinefuse_pipeline::log::init_service("kinefuse-recorder", args.log);
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    let cfg = PipelineConfig::load(&args.pipeline)?;
    let out = kinefuse_recorder::out_dir(&cfg, args.out.as_deref());
    let stats = kinefuse_recorder::run(&cfg, &out, &|| false)?;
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
    tracing::info!("recorded into {} (ended by {:?}, {:.2} s)", out.display(), stats.ended_by, stats.wall_time_s);
    Ok(())
}
