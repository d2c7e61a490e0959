//! # kinefuse-mocap-ingest
//!
//! The service that publishes marker frames on `<prefix>/mocap`: one
//! [`kinefuse_msgs::MarkerFrameHeader`] + `[`[`kinefuse_msgs::Marker`]`]` slice per frame, and a
//! notification of `<prefix>/notify` after each. Frames come from a [`FrameSource`]: the replay of a TRC
//! or C3D file ([`TrcReplay`], chosen by the file extension), a live Qualisys QTM server
//! ([`qtm::QtmClient`], `[mocap] source = "qtm"`) or a live OptiTrack NatNet server
//! ([`natnet::NatnetClient`], `[mocap] source = "natnet"`).
//!
//! A run ([`run`], [`run_with`], [`run_source`]) works like imu-acquisition's:
//! 1. reads the TRC (errors name the file and line), opens the bus and the publishers, notifies;
//! 2. waits until `wait-for-subscribers` subscribers are connected to `<prefix>/mocap` (bounded by
//!    [`Options::subscriber_timeout`]), then waits for each to announce itself (the READY handshake,
//!    [`kinefuse_pipeline::ready`]; [`Options::connect_grace`] when one does not);
//! 3. publishes frame after frame paced by `timing` (sleeping, never spinning); `sequence` consecutive
//!    from 0, `frame_number` = the TRC `Frame#`, `time_s` = the TRC `Time` bit for bit, positions in m,
//!    NaN with `valid = 0` for occluded markers;
//! 4. publishes `END_OF_STREAM` (`stream = "mocap"`) on `<prefix>/events`, notifies, and keeps its ports
//!    open until the `mocap` subscribers have gone (at most [`Options::linger`]).
//!
//! A stop request (the `stop` callback, SIGINT, SIGTERM) ends the run between frames; `END_OF_STREAM`
//! is still sent with the `count`/`last_sequence` actually published ([`RunStats::stopped`] is set).

mod front;
pub mod natnet;
pub mod qtm;
mod source;

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use kinefuse_msgs::{Marker, MarkerFrameHeader, SCHEMA_VERSION, StreamEvent, monotonic_ns, topic};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::config::{MocapSection, PipelineConfig, Timing};

pub use front::{Args, main_with};
pub use source::{Frame, FrameSource, Next, TrcReplay, marker};

use kinefuse_pipeline::driver::{Control, Pace, check_timing};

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
        let s = self.duration.as_secs_f64();
        if self.frames == 0 || s <= 0.0 { 0.0 } else { self.frames as f64 / s }
    }
}

impl std::fmt::Display for RunStats {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} {} frames ({} markers, {} occluded marker observations) from {} in {:.3} s \
             ({:.1} frames/s); waited {:.3} s for {} subscriber(s); END_OF_STREAM sent",
            if self.stopped { "stopped on request after" } else { "published" },
            self.frames,
            self.markers,
            self.occluded,
            self.source,
            self.duration.as_secs_f64(),
            self.frame_rate_hz(),
            self.waited.as_secs_f64(),
            self.subscribers,
        )?;
        if self.frames > 0 {
            write!(f, " (last sequence {})", self.frames - 1)?;
        }
        if self.skipped_on_resume > 0 {
            write!(f, "; resumed after a restart, {} frames skipped", self.skipped_on_resume)?;
        }
        if self.short_deliveries > 0 {
            write!(
                f,
                "; WARNING: {} frames reached fewer than the {} subscriber(s) present at the start",
                self.short_deliveries, self.subscribers
            )?;
        }
        Ok(())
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
    let bus = Bus::open(NODE_NAME, &cfg.prefix, cfg.mode, cfg.buffer)?;
    let mut ctl = Control::new(&bus, stop);
    let publisher = bus.slice_publisher::<Marker, MarkerFrameHeader>(topic::MOCAP, source.max_markers())?;
    let events = bus.publisher::<StreamEvent>(topic::EVENTS)?;
    let publishers_created_ns = kinefuse_pipeline::ready::now_ns();
    let service = topic::service_name(&cfg.prefix, topic::MOCAP);
    let count = || bus.slice_subscriber_count::<Marker, MarkerFrameHeader>(topic::MOCAP);
    // Consumers waiting on `<prefix>/notify` wake up and, draining their subscribers, connect.
    bus.notify();

    let mut stats = RunStats { source: source.describe(), markers: source.max_markers(), ..RunStats::default() };
    if plan.wait_for_subscribers > 0 {
        tracing::info!("waiting for {} subscriber(s) on {service}", plan.wait_for_subscribers);
    }
    let wait_start = Instant::now();
    let mut ready = ctl.wait_for_subscribers(&service, plan.wait_for_subscribers, opts.subscriber_timeout, &count)?;
    if ready {
        ready = ctl.handshake(&[(topic::MOCAP, plan.wait_for_subscribers)], publishers_created_ns, opts)?;
    }
    stats.waited = wait_start.elapsed();
    stats.subscribers = count();
    if ready {
        tracing::info!("publishing {} on {service} ({} subscriber(s))", stats.source, stats.subscribers);
    }

    let start = Instant::now();
    stats.stopped = !ready;
    let published = if ready {
        let mut pace = Pace::new(if source.is_replay() { plan.timing } else { Timing::AsFastAsPossible });
        publish_frames(source, &publisher, &bus, &mut ctl, &mut pace, &service, &mut stats)
    } else {
        Ok(())
    };

    // END_OF_STREAM also after a stop request or a failing source, so consumers do not wait forever.
    let end = StreamEvent::end_of_stream(topic::MOCAP, stats.frames);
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

/// Publishes frames until the source ends (`Ok`, `stats.stopped` set on a stop request).
fn publish_frames(
    source: &mut dyn FrameSource,
    publisher: &Publisher<Ipc, [Marker], MarkerFrameHeader>,
    bus: &Bus,
    ctl: &mut Control<'_>,
    pace: &mut Pace,
    service: &str,
    stats: &mut RunStats,
) -> Result<(), Error> {
    let mut frame = Frame::default();
    loop {
        if ctl.stop_requested() {
            stats.stopped = true;
            return Ok(());
        }
        match source.next_frame(&mut frame)? {
            Next::End => return Ok(()),
            Next::Pending => continue,
            Next::Frame => {}
        }
        // A restarted paced replay resumes at the wall clock: what was due while it was down is skipped.
        if pace.overdue(frame.time_s) {
            stats.skipped_on_resume += 1;
            continue;
        }
        let delay = pace.delay(frame.time_s);
        if !delay.is_zero() && !ctl.sleep(delay) {
            stats.stopped = true;
            return Ok(());
        }
        let header = MarkerFrameHeader {
            schema_version: SCHEMA_VERSION,
            n_markers: u32::try_from(frame.markers.len()).unwrap_or(u32::MAX),
            sequence: stats.frames,
            frame_number: frame.frame_number,
            time_s: frame.time_s,
            host_receive_ns: frame.host_receive_ns.unwrap_or_else(monotonic_ns),
        };
        let mut loaned = publisher
            .loan_slice_uninit(frame.markers.len())
            .map_err(|e| Error::Ipc(format!("loan on {service}: {e:?}")))?;
        *loaned.user_header_mut() = header;
        let reached = loaned
            .write_from_slice(&frame.markers)
            .send()
            .map_err(|e| Error::Ipc(format!("send on {service}: {e:?}")))?;
        if reached < stats.subscribers {
            if stats.short_deliveries == 0 {
                tracing::warn!("frame {} reached {reached} of {} subscriber(s)", stats.frames, stats.subscribers);
            }
            stats.short_deliveries += 1;
        }
        stats.frames += 1;
        stats.markers = stats.markers.max(frame.markers.len());
        stats.occluded += frame.markers.iter().filter(|m| m.valid == 0).count() as u64;
        bus.notify();
    }
}
