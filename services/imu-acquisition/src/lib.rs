//! # kinefuse-imu-acquisition
//!
//! The service that publishes IMU samples on `<prefix>/imu` ([`kinefuse_msgs::ImuSample`], one per IMU
//! and epoch) and signals `<prefix>/notify` after each epoch. Readings come from a [`Source`]: today
//! the replay of a recorded file ([`ReplaySource`]: wide `.csv` or OpenSense `*gyro*.sto` +
//! `*accel*.sto`), IMUs on serial ports ([`SerialSource`]: Xsens MTi `source = "xbus"`, VectorNav
//! `source = "vectornav"`, text lines `source = "text"`), Xsens MTi CAN output in the candump format
//! ([`CandumpSource`], `source = "candump"`: a log replayed, or a live `candump -L` stream on stdin or a
//! FIFO) or on a SocketCAN interface ([`SocketCanSource`], `source = "socketcan"`, Linux). Every CAN source
//! decodes through one [`can::CanDecoding`].
//!
//! A run ([`run`], [`run_with`], [`run_source`]) is the pipeline's one producer runtime
//! ([`kinefuse_pipeline::producer::publish`]) on this service's [`kinefuse_pipeline::producer::Producer`]
//! (the source, merged with the `[joints]` replay, and the encoding of `ImuSample`s and `JointSample`s):
//! 1. reads the recording (errors name the file and line) and opens the bus;
//! 2. waits until `wait-for-subscribers` subscribers are connected to `<prefix>/imu` (bounded by
//!    [`Options::subscriber_timeout`]), because samples sent before a subscriber attaches are lost, then
//!    for each to announce itself (READY, [`kinefuse_pipeline::ready`]);
//! 3. publishes epoch after epoch, paced by `timing` (`as-fast-as-possible`, `realtime`,
//!    `{ speed = f }`; sleeping, never spinning), `sequence` consecutive from 0 across all samples; in
//!    `lossless` mode the bus back-pressures, so nothing is lost and the output is deterministic; dead
//!    nodes (a killed consumer) are cleaned up at most once a second;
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

pub mod can;
mod candump;
mod front;
mod publish;
mod replay;
pub mod serial;
#[cfg(target_os = "linux")]
pub mod socketcan;
mod source;

use std::time::Duration;

use kinefuse_pipeline::config::{PipelineConfig, SourceSection, Timing};
use kinefuse_pipeline::producer;

pub use can::{CanNodeSpec, LiveEvent};
pub use candump::{CandumpInput, CandumpSource};
pub use front::{Args, main_with};
pub use replay::{JointReplay, ReplaySource, accel_sibling, read_recording};
pub use serial::{PortSpec, SerialProtocol, SerialSource, TimeBase, XbusSerialSource};
#[cfg(target_os = "linux")]
pub use socketcan::SocketCanSource;
pub use source::{Epoch, Next, Reading, Source, seconds_to_ns};

use kinefuse_pipeline::driver::check_timing;

/// The iceoryx2 node name of the service.
pub const NODE_NAME: &str = "kinefuse-imu-acquisition";

/// Errors of the IMU acquisition service: the producers' one error type.
pub use kinefuse_pipeline::producer::ProducerError as Error;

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
    /// `[joints]` rows published on `<prefix>/joints` (merged with the IMU epochs in time order).
    pub joint_rows: u64,
    /// A restarted paced replay: epochs and joint rows skipped because they were due before the restart.
    pub skipped_on_resume: u64,
    /// The source's own counts ([`Source::summary`]: e.g. bad checksums and resyncs of a serial device).
    pub source_report: Option<String>,
}

impl RunStats {
    /// Samples per second of publication (0 when nothing was published).
    #[must_use]
    pub fn sample_rate_hz(&self) -> f64 {
        producer::rate(self.samples, self.duration)
    }

    /// Epochs per second of publication.
    #[must_use]
    pub fn row_rate_hz(&self) -> f64 {
        producer::rate(self.rows, self.duration)
    }
}

impl std::fmt::Display for RunStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let per = self.sensors.map(|k| format!(" × {k} IMUs")).unwrap_or_default();
        write!(
            f,
            "{} {} samples ({} rows{per}) from {} in {:.3} s ({:.0} samples/s, {:.1} rows/s); \
             waited {:.3} s for {} subscriber(s); END_OF_STREAM sent",
            producer::outcome(self.stopped),
            self.samples,
            self.rows,
            self.source,
            self.duration.as_secs_f64(),
            self.sample_rate_hz(),
            self.row_rate_hz(),
            self.waited.as_secs_f64(),
            self.subscribers,
        )?;
        producer::write_last_sequence(f, self.samples)?;
        if self.joint_rows > 0 {
            write!(f, "; {} joint rows on joints", self.joint_rows)?;
        }
        producer::write_resumed(f, self.skipped_on_resume, "rows")?;
        if let Some(r) = &self.source_report {
            write!(f, "; {r}")?;
        }
        producer::write_short_deliveries(f, self.short_deliveries, "samples", self.subscribers)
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
    let mut joints = open_joints(cfg, &plan)?;
    run_sources(cfg, source.as_mut(), joints.as_mut(), &plan, opts, stop)
}

/// The `[joints]` replay of `cfg`, if any, with the number of subscribers it waits for. Its timing must be
/// the `[imu]` timing (both files are published by one loop on one clock).
pub fn open_joints(cfg: &PipelineConfig, imu_plan: &Plan) -> Result<Option<(JointReplay, usize)>, Error> {
    let Some(section) = &cfg.joints else { return Ok(None) };
    #[allow(unreachable_patterns)]
    let r = match section {
        SourceSection::Replay(r) => r,
        _ => {
            return Err(Error::Config {
                path: cfg.source.clone(),
                message: "[joints]: only source = \"replay\" is supported".into(),
            });
        }
    };
    check_timing(r.timing, &cfg.source, "joints")?;
    if r.timing != imu_plan.timing {
        return Err(Error::Config {
            path: cfg.source.clone(),
            message: format!(
                "[joints] timing {:?} differs from [imu] timing {:?}: both are replayed on one clock",
                r.timing, imu_plan.timing
            ),
        });
    }
    Ok(Some((JointReplay::open(&cfg.resolve(&r.file))?, r.wait_for_subscribers)))
}

/// The source and plan the `[imu]` section of `cfg` describes (reads the recording, or opens the serial
/// ports).
pub fn open_source(cfg: &PipelineConfig) -> Result<(Box<dyn Source>, Plan), Error> {
    let section = cfg.imu.as_ref().ok_or_else(|| Error::Config {
        path: cfg.source.clone(),
        message: "no [imu] section: nothing for imu-acquisition to publish".into(),
    })?;
    match section {
        SourceSection::Replay(r) => {
            check_timing(r.timing, &cfg.source, "imu")?;
            let source = ReplaySource::open(&cfg.resolve(&r.file))?;
            Ok((Box::new(source), Plan { timing: r.timing, wait_for_subscribers: r.wait_for_subscribers }))
        }
        SourceSection::Xbus(x) => {
            let source = XbusSerialSource::open(&serial::port_specs(&x.ports), x.configure.then_some(x.rate_hz))?
                .with_time_base(x.time_base);
            Ok((Box::new(source), live_plan(x.wait_for_subscribers)))
        }
        SourceSection::Vectornav(v) => {
            let source = SerialSource::open_protocol(&serial::serial_port_specs(&v.ports), &SerialProtocol::Vectornav)?
                .with_time_base(v.time_base);
            Ok((Box::new(source), live_plan(v.wait_for_subscribers)))
        }
        SourceSection::Text(t) => {
            let format = text_format(cfg, t)?;
            let source =
                SerialSource::open_protocol(&serial::serial_port_specs(&t.ports), &SerialProtocol::Text(format))?
                    .with_time_base(t.time_base);
            Ok((Box::new(source), live_plan(t.wait_for_subscribers)))
        }
        SourceSection::Candump(c) => open_candump(cfg, c),
        SourceSection::Socketcan(c) => open_socketcan(cfg, c),
    }
}

/// The decoding a CAN section describes (its DBC, signal names and nodes), and its nodes; errors name the
/// config file and the DBC.
fn can_setup(
    cfg: &PipelineConfig,
    label: &str,
    dbc: Option<&std::path::Path>,
    signals: Option<&kinefuse_protocols::can::xsens::CanImuMapping>,
    nodes: &[kinefuse_pipeline::config::CanNode],
    live: bool,
    time_base: TimeBase,
) -> Result<(can::CanDecoding, Vec<CanNodeSpec>), Error> {
    let err = |message: String| Error::Config { path: cfg.source.clone(), message };
    let (text, dbc_name) = match dbc {
        Some(p) => {
            let p = cfg.resolve(p);
            let text =
                std::fs::read_to_string(&p).map_err(|e| err(format!("[imu] dbc {}: cannot read: {e}", p.display())))?;
            (Some(text), p.display().to_string())
        }
        None => (None, "the shipped config/can/xsens-mti.dbc".to_string()),
    };
    let nodes: Vec<CanNodeSpec> = nodes
        .iter()
        .map(|n| CanNodeSpec { imu: n.imu.clone(), id_base: n.id_base, interface: n.interface.clone() })
        .collect();
    let dec =
        can::CanDecoding::new(label, text.as_deref(), signals.cloned(), &nodes, live, time_base).map_err(|m| {
            if m.contains("DBC") { err(format!("[imu] {m} (DBC: {dbc_name})")) } else { err(format!("[imu] {m}")) }
        })?;
    Ok((dec, nodes))
}

/// `source = "candump"`: a replayed log, or a live stream (stdin, a FIFO, or `live = true`).
fn open_candump(
    cfg: &PipelineConfig,
    c: &kinefuse_pipeline::config::CandumpSource,
) -> Result<(Box<dyn Source>, Plan), Error> {
    let err = |message: String| Error::Config { path: cfg.source.clone(), message };
    let input = match CandumpInput::from_path(&c.file) {
        CandumpInput::Path(p) => CandumpInput::Path(cfg.resolve(&p)),
        stdin => stdin,
    };
    let live = match c.live {
        Some(l) => l,
        None => input
            .is_stream()
            .map_err(|e| Error::Recording { path: cfg.resolve(&c.file), message: format!("cannot open: {e}") })?,
    };
    if live && c.timing.is_some() {
        return Err(err("[imu] timing: a live candump stream is paced by its writer; remove `timing` (or set \
                        `live = false` to replay the input as a recording)"
            .into()));
    }
    if !live && c.time_base == Some(TimeBase::Host) {
        return Err(err("[imu] time-base = \"host\" needs a live stream (a FIFO, `file = \"-\"` or `live = true`); \
                        a replay uses the device clock"
            .into()));
    }
    let timing = c.timing.unwrap_or_default();
    check_timing(timing, &cfg.source, "imu")?;
    let time_base = c.time_base.unwrap_or_default();
    let label = match &input {
        CandumpInput::Path(p) => p.display().to_string(),
        CandumpInput::Stdin => "standard input".to_string(),
    };
    let (dec, _) = can_setup(cfg, &label, c.dbc.as_deref(), c.signals.as_ref(), &c.nodes, live, time_base)?;
    let source = CandumpSource::with_decoding(&input, dec)?;
    let plan = if live {
        live_plan(c.wait_for_subscribers)
    } else {
        Plan { timing, wait_for_subscribers: c.wait_for_subscribers }
    };
    Ok((Box::new(source), plan))
}

/// `source = "socketcan"` (Linux).
fn open_socketcan(
    cfg: &PipelineConfig,
    c: &kinefuse_pipeline::config::SocketcanSource,
) -> Result<(Box<dyn Source>, Plan), Error> {
    if c.bitrate.is_some() {
        return Err(Error::Config {
            path: cfg.source.clone(),
            message: format!(
                "[imu] bitrate: kinefuse does not set the CAN bitrate, the interface has it: `ip link set {i} type can \
                 bitrate 1000000 restart-ms 100 && ip link set {i} up` (remove `bitrate`)",
                i = c.interface
            ),
        });
    }
    let (dec, nodes) = can_setup(cfg, &c.interface, c.dbc.as_deref(), c.signals.as_ref(), &c.nodes, true, c.time_base)?;
    #[cfg(target_os = "linux")]
    {
        let source = SocketCanSource::with_decoding(&c.interface, dec, &nodes)?;
        Ok((Box::new(source), live_plan(c.wait_for_subscribers)))
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = (dec, nodes);
        Err(Error::Config { path: cfg.source.clone(), message: "[imu] source = \"socketcan\" needs Linux".into() })
    }
}

fn live_plan(wait_for_subscribers: usize) -> Plan {
    Plan { timing: Timing::AsFastAsPossible, wait_for_subscribers }
}

/// The line format of a `source = "text"` section: `format`, or the TOML file `format-file` (the same
/// keys as `kinefuse decode --protocol text --config`), or the decoder's default.
fn text_format(
    cfg: &PipelineConfig,
    t: &kinefuse_pipeline::config::TextSource,
) -> Result<kinefuse_protocols::text::TextConfig, Error> {
    let err = |message: String| Error::Config { path: cfg.source.clone(), message };
    match (&t.format, &t.format_file) {
        (Some(_), Some(_)) => {
            Err(err("[imu]: give the text format inline (format) or as a file (format-file), not both".into()))
        }
        (Some(f), None) => Ok(f.clone()),
        (None, Some(p)) => {
            let p = cfg.resolve(p);
            let text = std::fs::read_to_string(&p)
                .map_err(|e| err(format!("[imu] format-file {}: cannot read: {e}", p.display())))?;
            kinefuse_protocols::text::TextConfig::from_toml(&text)
                .map_err(|e| err(format!("[imu] format-file {}: {e}", p.display())))
        }
        (None, None) => Ok(kinefuse_protocols::text::TextConfig::default()),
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
    run_sources(cfg, source, None, plan, opts, stop)
}

/// [`run_source`] plus a joint replay (and the subscribers it waits for) published on `<prefix>/joints`,
/// merged with the IMU epochs by time (a joint row goes first when its time is not later than the next
/// epoch's), paced by the same clock. Both streams end with their own `END_OF_STREAM`.
pub fn run_sources(
    cfg: &PipelineConfig,
    source: &mut dyn Source,
    joints: Option<&mut (JointReplay, usize)>,
    plan: &Plan,
    opts: &Options,
    stop: &dyn Fn() -> bool,
) -> Result<RunStats, Error> {
    let sensors = source.sensor_count();
    let (joints, joint_wait) = match joints {
        Some((j, w)) => (Some(j), *w),
        None => (None, 0),
    };
    let mut imu = publish::Imu::new(source, joints, plan.wait_for_subscribers, joint_wait);
    let r = producer::publish(NODE_NAME, cfg, &mut imu, plan.timing, opts, stop)?;
    let (epochs, joint_rows) = (&r.streams[0], r.streams.get(1));
    Ok(RunStats {
        source: r.source,
        rows: epochs.items,
        samples: epochs.messages,
        sensors,
        subscribers: r.subscribers,
        waited: r.waited,
        duration: r.duration,
        stopped: r.stopped,
        short_deliveries: epochs.short_deliveries,
        joint_rows: joint_rows.map_or(0, |j| j.items),
        skipped_on_resume: r.skipped_on_resume,
        source_report: r.summary,
    })
}
