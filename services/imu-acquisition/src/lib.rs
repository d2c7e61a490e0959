//! # kinefuse-imu-acquisition
//!
//! The service that publishes IMU samples on `<prefix>/imu` ([`kinefuse_msgs::ImuSample`], one per IMU
//! and epoch) and signals `<prefix>/notify` after each epoch. Readings come from a [`Source`]: today
//! the replay of a recorded file ([`ReplaySource`]: wide `.csv` or OpenSense `*gyro*.sto` +
//! `*accel*.sto`), later serial and CAN drivers.
//!
//! A run ([`run`], [`run_with`], [`run_source`]):
//! 1. reads the recording (errors name the file and line) and opens the bus;
//! 2. waits until `wait-for-subscribers` subscribers are connected to `<prefix>/imu` (bounded by
//!    [`Options::subscriber_timeout`]), because samples sent before a subscriber attaches are lost;
//! 3. publishes epoch after epoch, paced by `timing` (`as-fast-as-possible`, `realtime`,
//!    `{ speed = f }`; sleeping, never spinning), `sequence` consecutive from 0 across all samples; in
//!    `lossless` mode the bus back-pressures, so nothing is lost and the output is deterministic;
//! 4. publishes [`kinefuse_msgs::StreamEvent`] `END_OF_STREAM` (`stream = "imu"`) on `<prefix>/events`,
//!    notifies, and keeps its ports open until the `imu` subscribers have gone (at most
//!    [`Options::linger`]) so that no subscriber loses the tail of the stream.
//!
//! A stop request (the `stop` callback, or SIGINT/SIGTERM, which iceoryx2 reports through
//! `node.wait`) ends the run cleanly between epochs: the epochs already published stay complete and
//! `END_OF_STREAM` is still sent, with the `count` and `last_sequence` of what was actually published,
//! so consumers finish instead of waiting forever; [`RunStats::stopped`] tells the caller.
//!
//! Consumers should open their `<prefix>/events` subscriber no later than their `<prefix>/imu`
//! subscriber: only the latter is waited for.

mod replay;
mod source;

use std::path::PathBuf;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use kinefuse_msgs::{ImuSample, Name, SCHEMA_VERSION, StreamEvent, monotonic_ns, stream_event, topic};
use kinefuse_pipeline::PipelineError;
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::config::{PipelineConfig, SourceSection, Timing};

pub use replay::{ReplaySource, accel_sibling, read_recording};
pub use source::{Epoch, Next, Reading, Source, seconds_to_ns};

use kinefuse_pipeline::driver::{Control, DriverError, Pace, check_timing};

/// The iceoryx2 node name of the service.
pub const NODE_NAME: &str = "kinefuse-imu-acquisition";

/// Errors of the IMU acquisition service.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The pipeline config does not describe a usable IMU source.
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
    /// A live source (device driver) failed.
    #[error("{device}: {message}")]
    Device {
        /// The device (port, interface).
        device: String,
        /// What went wrong.
        message: String,
    },
}

pub use kinefuse_pipeline::driver::{Options, Plan};

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunStats {
    /// The source ([`Source::describe`]).
    pub source: String,
    /// Epochs (rows) published.
    pub rows: u64,
    /// Samples published (`last_sequence + 1`).
    pub samples: u64,
    /// IMUs per epoch, when the source knows.
    pub sensors: Option<usize>,
    /// Subscribers of `<prefix>/imu` when publication started.
    pub subscribers: usize,
    /// Time spent waiting for subscribers.
    pub waited: Duration,
    /// From the first sample to `END_OF_STREAM`.
    pub duration: Duration,
    /// The run was stopped (stop callback, SIGINT, SIGTERM) before the source ended.
    pub stopped: bool,
    /// Samples that reached fewer subscribers than were connected when publication started (a
    /// subscriber left, or had not connected when its buffer filled): 0 in a healthy lossless run.
    pub short_deliveries: u64,
}

impl RunStats {
    /// Samples per second of publication (0 when nothing was published).
    #[must_use]
    pub fn sample_rate_hz(&self) -> f64 {
        rate(self.samples, self.duration)
    }

    /// Epochs per second of publication.
    #[must_use]
    pub fn row_rate_hz(&self) -> f64 {
        rate(self.rows, self.duration)
    }
}

fn rate(n: u64, d: Duration) -> f64 {
    let s = d.as_secs_f64();
    if n == 0 || s <= 0.0 { 0.0 } else { n as f64 / s }
}

impl std::fmt::Display for RunStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let per = self.sensors.map(|k| format!(" × {k} IMUs")).unwrap_or_default();
        write!(
            f,
            "imu-acquisition: {} {} samples ({} rows{per}) from {} in {:.3} s ({:.0} samples/s, {:.1} rows/s); \
             waited {:.3} s for {} subscriber(s); END_OF_STREAM sent",
            if self.stopped { "stopped on request after" } else { "published" },
            self.samples,
            self.rows,
            self.source,
            self.duration.as_secs_f64(),
            self.sample_rate_hz(),
            self.row_rate_hz(),
            self.waited.as_secs_f64(),
            self.subscribers,
        )?;
        if self.samples > 0 {
            write!(f, " (last sequence {})", self.samples - 1)?;
        }
        if self.short_deliveries > 0 {
            write!(
                f,
                "; WARNING: {} samples reached fewer than the {} subscriber(s) present at the start",
                self.short_deliveries, self.subscribers
            )?;
        }
        Ok(())
    }
}

/// Runs the `[imu]` section of `cfg` with default [`Options`] until the source ends or `stop()`
/// returns true.
pub fn run(cfg: &PipelineConfig, stop: &dyn Fn() -> bool) -> Result<RunStats, Error> {
    run_with(cfg, &Options::default(), stop)
}

/// [`run`] with explicit options.
pub fn run_with(cfg: &PipelineConfig, opts: &Options, stop: &dyn Fn() -> bool) -> Result<RunStats, Error> {
    let (mut source, plan) = open_source(cfg)?;
    run_source(cfg, &mut source, &plan, opts, stop)
}

/// The source and plan the `[imu]` section of `cfg` describes (reads the recording).
pub fn open_source(cfg: &PipelineConfig) -> Result<(ReplaySource, Plan), Error> {
    let section = cfg.imu.as_ref().ok_or_else(|| Error::Config {
        path: cfg.source.clone(),
        message: "no [imu] section: nothing for imu-acquisition to publish".into(),
    })?;
    match section {
        SourceSection::Replay(r) => {
            check_timing(r.timing, &cfg.source, "imu")?;
            let source = ReplaySource::open(&cfg.resolve(&r.file))?;
            Ok((source, Plan { timing: r.timing, wait_for_subscribers: r.wait_for_subscribers }))
        }
    }
}

/// Publishes `source` on the pipeline of `cfg` (prefix, mode, buffer) following `plan`.
pub fn run_source(
    cfg: &PipelineConfig,
    source: &mut dyn Source,
    plan: &Plan,
    opts: &Options,
    stop: &dyn Fn() -> bool,
) -> Result<RunStats, Error> {
    let bus = Bus::open(NODE_NAME, &cfg.prefix, cfg.mode, cfg.buffer)?;
    let mut ctl = Control::new(&bus, stop);
    let publisher = bus.publisher::<ImuSample>(topic::IMU)?;
    let events = bus.publisher::<StreamEvent>(topic::EVENTS)?;
    let service = topic::service_name(&cfg.prefix, topic::IMU);
    let count = || bus.subscriber_count::<ImuSample>(topic::IMU);
    // Consumers waiting on `<prefix>/notify` wake up and, draining their subscribers, connect to the new
    // publisher.
    bus.notify();

    let mut stats = RunStats { source: source.describe(), sensors: source.sensor_count(), ..RunStats::default() };
    if opts.verbose && plan.wait_for_subscribers > 0 {
        eprintln!("imu-acquisition: waiting for {} subscriber(s) on {service}", plan.wait_for_subscribers);
    }
    let wait_start = Instant::now();
    let mut ready = ctl.wait_for_subscribers(&service, plan.wait_for_subscribers, opts.subscriber_timeout, &count)?;
    if ready && plan.wait_for_subscribers > 0 {
        bus.notify();
        ready = ctl.sleep(opts.connect_grace);
    }
    stats.waited = wait_start.elapsed();
    stats.subscribers = count();
    if opts.verbose && ready {
        eprintln!("imu-acquisition: publishing {} on {service} ({} subscriber(s))", stats.source, stats.subscribers);
    }

    let start = Instant::now();
    stats.stopped = !ready;
    let mut sequence = 0u64;
    let published = if ready {
        let mut pace = Pace::new(if source.is_replay() { plan.timing } else { Timing::AsFastAsPossible });
        publish_epochs(source, &publisher, &bus, &mut ctl, &mut pace, opts, &service, &mut sequence, &mut stats)
    } else {
        Ok(())
    };
    stats.samples = sequence;

    // END_OF_STREAM also after a stop request or a failing source, so consumers do not wait forever.
    let end = StreamEvent {
        schema_version: SCHEMA_VERSION,
        kind: stream_event::END_OF_STREAM,
        stream: Name::new(topic::IMU).unwrap_or(Name::EMPTY),
        last_sequence: sequence.saturating_sub(1),
        count: sequence,
    };
    let sent = events.send_copy(end);
    bus.notify();
    stats.duration = start.elapsed();
    published?;
    sent.map_err(|e| {
        Error::Ipc(format!("send END_OF_STREAM on {}: {e:?}", topic::service_name(&cfg.prefix, topic::EVENTS)))
    })?;
    ctl.linger(opts.linger, &count);
    Ok(stats)
}

/// Publishes epochs until the source ends (`Ok`, `stats.stopped` set on a stop request).
fn publish_epochs(
    source: &mut dyn Source,
    publisher: &Publisher<Ipc, ImuSample, ()>,
    bus: &Bus,
    ctl: &mut Control<'_>,
    pace: &mut Pace,
    opts: &Options,
    service: &str,
    sequence: &mut u64,
    stats: &mut RunStats,
) -> Result<(), Error> {
    let mut epoch = Epoch::default();
    loop {
        if ctl.stop_requested() {
            stats.stopped = true;
            return Ok(());
        }
        match source.next_epoch(&mut epoch)? {
            Next::End => return Ok(()),
            Next::Pending => continue,
            Next::Epoch => {}
        }
        let delay = pace.delay(epoch.time_s);
        if !delay.is_zero() && !ctl.sleep(delay) {
            stats.stopped = true;
            return Ok(());
        }
        for r in &epoch.readings {
            let sample = ImuSample {
                schema_version: SCHEMA_VERSION,
                status: r.status,
                sequence: *sequence,
                epoch: epoch.index,
                time_s: epoch.time_s,
                device_time_ns: epoch.device_time_ns,
                host_receive_ns: epoch.host_receive_ns.unwrap_or_else(monotonic_ns),
                sensor: r.sensor,
                gyro_radps: r.gyro_radps,
                specific_force_mps2: r.specific_force_mps2,
            };
            let loaned = publisher.loan_uninit().map_err(|e| Error::Ipc(format!("loan on {service}: {e:?}")))?;
            let reached =
                loaned.write_payload(sample).send().map_err(|e| Error::Ipc(format!("send on {service}: {e:?}")))?;
            if reached < stats.subscribers {
                if stats.short_deliveries == 0 && opts.verbose {
                    eprintln!(
                        "imu-acquisition: WARNING: sample {} reached {reached} of {} subscriber(s)",
                        *sequence, stats.subscribers
                    );
                }
                stats.short_deliveries += 1;
            }
            *sequence += 1;
        }
        bus.notify();
        stats.rows += 1;
    }
}

impl From<DriverError> for Error {
    fn from(e: DriverError) -> Self {
        match e {
            DriverError::Config { path, message } => Error::Config { path, message },
            DriverError::NoSubscribers { service, wanted, connected, waited } => {
                Error::NoSubscribers { service, wanted, connected, waited }
            }
        }
    }
}
