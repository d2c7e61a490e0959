//! The front-end of `kinefuse-tunnel` and `kinefuse service tunnel` (which is how `kinefuse run --host`
//! starts it when the binary is not installed): one [`Args`], one [`main_with`].

use std::fmt;
use std::path::PathBuf;
use std::process::ExitCode;

use kinefuse_pipeline::config::PipelineConfig;

use crate::TunnelSummary;

/// Joins this host's part of a pipeline split across hosts to the others over Zenoh.
#[derive(Debug, clap::Parser)]
#[command(name = "kinefuse-tunnel", version)]
pub struct Args {
    /// Pipeline config (TOML).
    #[arg(long)]
    pub pipeline: PathBuf,
    /// The tunnel's host (`[hosts.<name>]`).
    #[arg(long)]
    pub host: Option<String>,
    #[command(flatten)]
    pub log: kinefuse_pipeline::log::LogArgs,
}

/// One line per peer: `clock of '<peer>' +0.012 ms (round trip 0.250 ms, 42 probes)`, then the frames
/// dropped by full receive buffers when there were any.
impl fmt::Display for TunnelSummary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for (peer, c) in &self.peers {
            if !first {
                writeln!(f)?;
            }
            first = false;
            write!(
                f,
                "clock of '{peer}' {:+.3} ms (round trip {:.3} ms, {} probes)",
                c.offset_ns as f64 * 1e-6,
                c.rtt_ns as f64 * 1e-6,
                c.answered
            )?;
        }
        if self.dropped_frames > 0 {
            if !first {
                writeln!(f)?;
            }
            write!(f, "{} frames dropped by full receive buffers", self.dropped_frames)?;
        }
        Ok(())
    }
}

fn run_args(args: &Args) -> Result<(String, TunnelSummary), String> {
    let cfg = PipelineConfig::load(&args.pipeline).map_err(|e| format!("{e:#}"))?;
    let Some(host) = args.host.as_deref() else {
        return Err("kinefuse service tunnel needs --host <name> (one of the pipeline's [hosts.<name>])".into());
    };
    let summary = crate::run(&cfg, host, &|| false).map_err(|e| e.to_string())?;
    Ok((host.to_string(), summary))
}

/// The `main` of `kinefuse-tunnel` and `kinefuse service tunnel`: logging (`kinefuse-tunnel[<pid>]: …`),
/// the run, `[<host>] stopped; <summary>` per line; an error as one `error:` line and a failure exit.
pub fn main_with(args: Args) -> ExitCode {
    kinefuse_pipeline::log::init_service("kinefuse-tunnel", args.log);
    match run_args(&args) {
        Ok((host, summary)) => {
            let text = summary.to_string();
            if text.is_empty() {
                tracing::info!("[{host}] stopped");
            }
            for line in text.lines() {
                tracing::info!("[{host}] stopped; {line}");
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::FAILURE
        }
    }
}
