//! What the producer services (`imu-acquisition`, `mocap-ingest`) share: one runtime ([`runtime`]: the
//! [`Producer`] trait, a source and its message encoding, and the one publish loop, [`publish`], on top of
//! the [`crate::driver`] pieces), one error type ([`ProducerError`]), one set of command-line options
//! ([`ProducerArgs`]) and one `main` ([`main_with`]).

pub mod runtime;

pub use runtime::{
    Producer, Report, Step, Stream, Tally, outcome, publish, rate, write_last_sequence, write_resumed,
    write_short_deliveries,
};

use std::fmt::Display;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use crate::PipelineError;
use crate::config::PipelineConfig;
use crate::driver::Options;

/// The options of every producer service (`kinefuse-<name>` and `kinefuse service <name>`), flattened
/// into each service's own `Args`.
#[derive(Debug, clap::Args)]
pub struct ProducerArgs {
    /// The pipeline config (its `prefix`, `mode`, `buffer` and this service's source section).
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
    pub log: crate::log::LogArgs,
}

impl ProducerArgs {
    /// The driver options of these arguments; a negative or non-finite number of seconds is an error
    /// naming the flag.
    pub fn options(&self) -> Result<Options, String> {
        let seconds = |name: &str, s: f64| {
            Duration::try_from_secs_f64(s).map_err(|_| format!("--{name}: expected a number of seconds ≥ 0, found {s}"))
        };
        Ok(Options {
            subscriber_timeout: seconds("wait-timeout-s", self.wait_timeout_s)?,
            linger: seconds("linger-s", self.linger_s)?,
            connect_grace: seconds("connect-grace-s", self.connect_grace_s)?,
            ready_timeout: seconds("ready-timeout-s", self.ready_timeout_s)?,
        })
    }
}

/// The `main` of a producer service `name` (`kinefuse-<…>` and `kinefuse service <…>`): logging
/// (`name[<pid>]: …`), the options, the pipeline config, `run` (SIGINT/SIGTERM are handled inside it by
/// iceoryx2), its statistics line through `Display`; errors as one `error:` line and a failure exit.
pub fn main_with<S: Display>(
    name: &str,
    args: ProducerArgs,
    run: impl FnOnce(&PipelineConfig, &Options) -> Result<S, ProducerError>,
) -> ExitCode {
    crate::log::service_main(name, args.log, || -> Result<(), String> {
        let opts = args.options()?;
        let cfg = PipelineConfig::load(&args.pipeline).map_err(|e| chain(&e).to_string())?;
        let stats = run(&cfg, &opts).map_err(|e| chain(&e).to_string())?;
        tracing::info!("{stats}");
        Ok(())
    })
}

/// `e` and its sources, `: `-separated (as anyhow's `{:#}` prints them).
fn chain(e: &dyn std::error::Error) -> impl Display + '_ {
    struct Chain<'a>(&'a dyn std::error::Error);
    impl Display for Chain<'_> {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            write!(f, "{}", self.0)?;
            let mut src = self.0.source();
            while let Some(s) = src {
                write!(f, ": {s}")?;
                src = s.source();
            }
            Ok(())
        }
    }
    Chain(e)
}

/// Errors of a producer service (IMU acquisition, mocap ingestion).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ProducerError {
    /// The pipeline config does not describe a usable source.
    #[error("{}: {message}", path.display())]
    Config {
        /// The pipeline config file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The recording cannot be read (the message names the file and line).
    #[error(transparent)]
    Io(#[from] kinefuse_io::IoError),
    /// The recording was read but cannot be published as it is.
    #[error("{}: {message}", path.display())]
    Recording {
        /// The recording.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// Opening the bus or a topic failed.
    #[error(transparent)]
    Pipeline(#[from] PipelineError),
    /// Loaning or sending a sample failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// Lossless start-up: the subscribers did not come.
    #[error(
        "timed out after {:.1} s waiting for {wanted} subscriber(s) on `{service}` ({connected} connected); \
         start the consumers first or lower `wait-for-subscribers`",
        waited.as_secs_f64()
    )]
    NoSubscribers {
        /// The service waited on.
        service: String,
        /// `wait-for-subscribers`.
        wanted: usize,
        /// Subscribers connected at the timeout.
        connected: usize,
        /// How long it waited.
        waited: Duration,
    },
    /// A live source (a device driver, a mocap server client) failed.
    #[error("{device}: {message}")]
    Device {
        /// The device, server or stream.
        device: String,
        /// What went wrong.
        message: String,
    },
}
