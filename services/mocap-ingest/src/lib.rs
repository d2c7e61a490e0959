//! # kinefuse-mocap-ingest
//!
//! The service that publishes marker frames on `<prefix>/mocap`: one
//! [`kinefuse_msgs::MarkerFrameHeader`] + `[`[`kinefuse_msgs::Marker`]`]` slice per frame, and a
//! notification of `<prefix>/notify` after each. Frames come from a [`FrameSource`]: the replay of a TRC
//! or C3D file ([`TrcReplay`], chosen by the file extension), a live Qualisys QTM server
//! ([`qtm::QtmClient`], `[mocap] source = "qtm"`) or a live OptiTrack NatNet server
//! ([`natnet::NatnetClient`], `[mocap] source = "natnet"`).
//!
//! A run ([`run`], [`run_with`], [`run_source`]) is, as imu-acquisition's, the pipeline's one producer
//! runtime ([`kinefuse_pipeline::producer::publish`]) on this service's
//! [`kinefuse_pipeline::producer::Producer`] (the frame source and the encoding of the frames):
//! 1. reads the TRC (errors name the file and line), opens the bus and the publishers, notifies;
//! 2. waits until `wait-for-subscribers` subscribers are connected to `<prefix>/mocap` (bounded by
//!    [`Options::subscriber_timeout`]), then waits for each to announce itself (the READY handshake,
//!    [`kinefuse_pipeline::ready`]; [`Options::connect_grace`] when one does not);
//! 3. publishes frame after frame paced by `timing` (sleeping, never spinning); `sequence` consecutive
//!    from 0, `frame_number` = the TRC `Frame#`, `time_s` = the TRC `Time` bit for bit, positions in m,
//!    NaN with `valid = 0` for occluded markers; dead nodes are cleaned up at most once a second;
//! 4. publishes `END_OF_STREAM` (`stream = "mocap"`) on `<prefix>/events`, notifies, and keeps its ports
//!    open until the `mocap` subscribers have gone (at most [`Options::linger`]).
//!
//! A stop request (the `stop` callback, SIGINT, SIGTERM) ends the run between frames; `END_OF_STREAM`
//! is still sent with the `count`/`last_sequence` actually published ([`RunStats::stopped`] is set).

mod front;
pub mod natnet;
mod publish;
pub mod qtm;
mod source;

use std::time::Duration;

use kinefuse_pipeline::config::{MocapSection, PipelineConfig, Timing};
use kinefuse_pipeline::producer;

pub use front::{Args, main_with};
pub use source::{Frame, FrameSource, Next, TrcReplay, marker};

use kinefuse_pipeline::driver::check_timing;

/// The iceoryx2 node name of the service.
pub const NODE_NAME: &str = "kinefuse-mocap-ingest";

/// Errors of the mocap ingestion service: the producers' one error type.
pub use kinefuse_pipeline::producer::ProducerError as Error;

pub use kinefuse_pipeline::driver::{Options, Plan};

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunStats {
    /// The source ([`FrameSource::describe`]).
    pub source: String,
    /// Frames published (`last_sequence + 1`).
    pub frames: u64,
    /// Markers per frame (the largest).
    pub markers: usize,
    /// Marker observations published with `valid = 0`.
    pub occluded: u64,
    /// Subscribers of `<prefix>/mocap` when publication started.
    pub subscribers: usize,
    /// Time spent waiting for subscribers.
    pub waited: Duration,
    /// From the first frame to `END_OF_STREAM`.
    pub duration: Duration,
    /// Stopped (stop callback, SIGINT, SIGTERM) before the source ended.
    pub stopped: bool,
    /// Frames that reached fewer subscribers than were connected at the start (0 in a healthy run).
    pub short_deliveries: u64,
    /// A restarted paced replay: frames skipped because they were due before the restart.
    pub skipped_on_resume: u64,
}

impl RunStats {
    /// Frames per second of publication.
    #[must_use]
    pub fn frame_rate_hz(&self) -> f64 {
        producer::rate(self.frames, self.duration)
    }
}

impl std::fmt::Display for RunStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {} frames ({} markers, {} occluded marker observations) from {} in {:.3} s \
             ({:.1} frames/s); waited {:.3} s for {} subscriber(s); END_OF_STREAM sent",
            producer::outcome(self.stopped),
            self.frames,
            self.markers,
            self.occluded,
            self.source,
            self.duration.as_secs_f64(),
            self.frame_rate_hz(),
            self.waited.as_secs_f64(),
            self.subscribers,
        )?;
        producer::write_last_sequence(f, self.frames)?;
        producer::write_resumed(f, self.skipped_on_resume, "frames")?;
        producer::write_short_deliveries(f, self.short_deliveries, "frames", self.subscribers)
    }
}

/// Runs the `[mocap]` section of `cfg` with default [`Options`].
pub fn run(cfg: &PipelineConfig, stop: &dyn Fn() -> bool) -> Result<RunStats, Error> {
    run_with(cfg, &Options::default(), stop)
}

/// [`run`] with explicit options.
pub fn run_with(cfg: &PipelineConfig, opts: &Options, stop: &dyn Fn() -> bool) -> Result<RunStats, Error> {
    let (mut source, plan) = open_source(cfg)?;
    run_source(cfg, source.as_mut(), &plan, opts, stop)
}

/// The source and plan the `[mocap]` section of `cfg` describes: a replay reads its TRC or C3D file (by
/// extension, case-insensitive), a live source connects to its server.
pub fn open_source(cfg: &PipelineConfig) -> Result<(Box<dyn FrameSource>, Plan), Error> {
    let section = cfg.mocap.as_ref().ok_or_else(|| Error::Config {
        path: cfg.source.clone(),
        message: "no [mocap] section: nothing for mocap-ingest to publish".into(),
    })?;
    match section {
        MocapSection::Replay(r) => {
            check_timing(r.timing, &cfg.source, "mocap")?;
            let file = cfg.resolve(&r.file);
            let source = TrcReplay::open_by_extension(&file)?;
            Ok((Box::new(source), Plan { timing: r.timing, wait_for_subscribers: r.wait_for_subscribers }))
        }
        MocapSection::Qtm(q) => {
            let timeout = Duration::try_from_secs_f64(q.timeout_s).ok().filter(|t| !t.is_zero()).ok_or_else(|| {
                Error::Config {
                    path: cfg.source.clone(),
                    message: format!("[mocap] timeout-s: expected a positive number of seconds, found {}", q.timeout_s),
                }
            })?;
            let opts =
                qtm::QtmOptions { timeout, reconnect_attempts: q.reconnect_attempts, ..qtm::QtmOptions::default() };
            let source = qtm::QtmClient::connect(&q.host, q.port, opts)?;
            Ok((Box::new(source), Plan { timing: Timing::AsFastAsPossible, wait_for_subscribers: 0 }))
        }
        MocapSection::Natnet(n) => {
            let bad = |message: String| Error::Config { path: cfg.source.clone(), message };
            let timeout = Duration::try_from_secs_f64(n.timeout_s).ok().filter(|t| !t.is_zero()).ok_or_else(|| {
                bad(format!("[mocap] timeout-s: expected a positive number of seconds, found {}", n.timeout_s))
            })?;
            let idle_timeout = match Duration::try_from_secs_f64(n.idle_timeout_s) {
                Ok(d) if d.is_zero() => None,
                Ok(d) => Some(d),
                Err(_) => {
                    return Err(bad(format!(
                        "[mocap] idle-timeout-s: expected 0 (wait forever) or a positive number of seconds, found {}",
                        n.idle_timeout_s
                    )));
                }
            };
            let local_address = n.local_address.parse().map_err(|_| {
                bad(format!("[mocap] local-address: `{}` is not an IP address (e.g. \"0.0.0.0\")", n.local_address))
            })?;
            let multicast = n
                .multicast
                .as_deref()
                .map(|g| {
                    g.parse::<std::net::Ipv4Addr>().ok().filter(std::net::Ipv4Addr::is_multicast).ok_or_else(|| {
                        bad(format!("[mocap] multicast: `{g}` is not an IPv4 multicast group (e.g. \"239.255.42.99\")"))
                    })
                })
                .transpose()?;
            let version = n
                .natnet_version
                .as_deref()
                .map(|v| {
                    natnet::Version::parse(v)
                        .ok_or_else(|| bad(format!("[mocap] natnet-version: `{v}` is not a version like \"3.1\"")))
                })
                .transpose()?;
            let opts = natnet::NatnetOptions {
                command_port: n.command_port,
                data_port: n.data_port,
                local_address,
                multicast,
                version,
                timeout,
                idle_timeout,
            };
            let source = natnet::NatnetClient::connect(&n.host, opts)?;
            Ok((Box::new(source), Plan { timing: Timing::AsFastAsPossible, wait_for_subscribers: 0 }))
        }
    }
}

/// Publishes `source` on the pipeline of `cfg` (prefix, mode, buffer) following `plan`.
pub fn run_source(
    cfg: &PipelineConfig,
    source: &mut dyn FrameSource,
    plan: &Plan,
    opts: &Options,
    stop: &dyn Fn() -> bool,
) -> Result<RunStats, Error> {
    let mut mocap = publish::Mocap::new(source, plan.wait_for_subscribers);
    let r = producer::publish(NODE_NAME, cfg, &mut mocap, plan.timing, opts, stop)?;
    let frames = &r.streams[0];
    Ok(RunStats {
        source: r.source,
        frames: frames.messages,
        markers: mocap.markers,
        occluded: mocap.occluded,
        subscribers: r.subscribers,
        waited: r.waited,
        duration: r.duration,
        stopped: r.stopped,
        short_deliveries: frames.short_deliveries,
        skipped_on_resume: r.skipped_on_resume,
    })
}
