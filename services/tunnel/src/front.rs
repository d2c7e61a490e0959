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
        let mut sep = "";
        for (peer, c) in &self.peers {
            let (offset_ms, rtt_ms) = (c.offset_ns as f64 * 1e-6, c.rtt_ns as f64 * 1e-6);
            write!(f, "{sep}clock of '{peer}' {offset_ms:+.3} ms (round trip {rtt_ms:.3} ms, {} probes)", c.answered)?;
            sep = "\n";
        }
        if self.dropped_frames > 0 {
            write!(f, "{sep}{} frames dropped by full receive buffers", self.dropped_frames)?;
        }
        Ok(())
    }
}

/// The run, then `[<host>] stopped; <summary>` per line of the summary (`[<host>] stopped` without one).
fn run_args(args: &Args) -> anyhow::Result<()> {
    let cfg = PipelineConfig::load(&args.pipeline)?;
    let Some(host) = args.host.as_deref() else {
        anyhow::bail!("kinefuse service tunnel needs --host <name> (one of the pipeline's [hosts.<name>])");
    };
    let text = crate::run(&cfg, host, &|| false)?.to_string();
    if text.is_empty() {
        tracing::info!("[{host}] stopped");
    }
    for line in text.lines() {
        tracing::info!("[{host}] stopped; {line}");
    }
    Ok(())
}

/// The `main` of `kinefuse-tunnel` and `kinefuse service tunnel`: logging (`kinefuse-tunnel[<pid>]: …`),
/// [`run_args`]; an error (with its causes) as one `error:` line and a failure exit.
pub fn main_with(args: Args) -> ExitCode {
    kinefuse_pipeline::log::service_main("kinefuse-tunnel", args.log, || run_args(&args))
}
