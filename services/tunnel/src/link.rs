//! The iceoryx2 side: iceoryx2's link tunnel (`iceoryx2-link-tunnel` over this crate's Zenoh carrier,
//! [`crate::carrier`]) restricted to the pipeline's topics, the topics held open with the pipeline's QoS, and the wake-ups.
//!
//! * **Settings.** The link mirrors a service another host offers with the *local* defaults unless the
//!   service already exists here; so this process opens every pipeline topic first, with the pipeline's
//!   QoS ([`Held`]), and the link then only ever exports services whose settings the pipeline chose.
//! * **Wake-ups.** The loop wakes on the pipeline's notify event (a local publisher sent something: send
//!   it to the peers), on the link's reactive listener (a peer sent something: publish it here, then signal
//!   notify so the local consumers wake) and every `poll-ms`; services and peers are discovered every
//!   `discovery-ms` (a discovery lists every local service: a few ms; the link alone, without a poll,
//!   was seen to stall).
//! * `<prefix>/notify` itself is not bridged: consumers are woken here after the samples are published,
//!   never before they arrive.

use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use kinefuse_msgs::{ImuSample, JointSample, Marker, MarkerFrameHeader, StateEstimate, StreamEvent, topic};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::config::{Mode, PipelineConfig};

use crate::carrier::{Drops, TunnelCarrier};

/// iceoryx2's tunnel over Zenoh.
pub type ZenohLink = Link<Ipc, Tunnel<TunnelCarrier>>;

/// The environment variable that sizes each topic's receive buffer, frames.
pub const RECEIVE_BUFFER_VAR: &str = "KINEFUSE_TUNNEL_RECEIVE_BUFFER";

/// Frames each bridged topic buffers on arrival until the tunnel's thread publishes them:
/// `$KINEFUSE_TUNNEL_RECEIVE_BUFFER` when set, else the config's `[tunnel] receive-buffer` (`configured`).
pub fn receive_buffer(configured: usize) -> Result<usize, String> {
    parse_receive_buffer(std::env::var(RECEIVE_BUFFER_VAR).ok().as_deref(), configured)
}

/// The receive buffer from the variable's value (`None`: unset, `configured`), frames in 1..=1 000 000.
fn parse_receive_buffer(value: Option<&str>, configured: usize) -> Result<usize, String> {
    let Some(v) = value else { return Ok(configured) };
    match v.trim().parse::<usize>() {
        Ok(n) if (1..=1_000_000).contains(&n) => Ok(n),
        _ => Err(format!("{RECEIVE_BUFFER_VAR} = {v:?}: give a number of frames in 1..=1000000")),
    }
}

/// The pipeline's topics, held open by this process with the pipeline's QoS.
pub struct Held {
    /// The tunnel's connection to the local pipeline (notifies the local consumers).
    pub bus: Bus,
    _imu: Subscriber<Ipc, ImuSample, ()>,
    _mocap: Subscriber<Ipc, [Marker], MarkerFrameHeader>,
    _joints: Subscriber<Ipc, JointSample, ()>,
    _estimate: Subscriber<Ipc, StateEstimate, ()>,
    _events: Subscriber<Ipc, StreamEvent, ()>,
}

impl std::fmt::Debug for Held {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Held").field("bus", &self.bus).finish_non_exhaustive()
    }
}

impl Held {
    /// Opens every topic of the pipeline (one-sample observer buffers, except the marker slices).
    pub fn open(cfg: &PipelineConfig) -> Result<Self, String> {
        let e = |e: kinefuse_pipeline::PipelineError| e.to_string();
        let bus = Bus::open("kinefuse-tunnel", &cfg.prefix, cfg.mode, cfg.buffer).map_err(e)?;
        Ok(Self {
            _imu: bus.observer_subscriber(topic::IMU, 1).map_err(e)?,
            _mocap: bus.slice_subscriber(topic::MOCAP).map_err(e)?,
            _joints: bus.observer_subscriber(topic::JOINTS, 1).map_err(e)?,
            _estimate: bus.observer_subscriber(topic::ESTIMATE, 1).map_err(e)?,
            _events: bus.observer_subscriber(topic::EVENTS, 1).map_err(e)?,
            bus,
        })
    }
}

/// The local iceoryx2 config of the link: defaults equal to the pipeline's QoS, for any service it
/// would still have to mirror.
fn iceoryx_config(cfg: &PipelineConfig) -> iceoryx2::config::Config {
    let mut c = iceoryx2::config::Config::default();
    let d = &mut c.defaults.publish_subscribe;
    d.enable_safe_overflow = cfg.mode == Mode::Live;
    d.subscriber_max_buffer_size = cfg.buffer;
    d.publisher_history_size = cfg.buffer;
    d.max_subscribers = d.max_subscribers.max(16);
    d.max_publishers = d.max_publishers.max(8);
    c
}

/// The link over `session`, admitting the pipeline's topics except notify, each topic buffering up to
/// `receive_buffer` received frames; with the carrier's count of the frames it dropped.
pub fn create(
    cfg: &PipelineConfig,
    session: zenoh::Session,
    receive_buffer: usize,
) -> Result<(ZenohLink, Arc<Drops>), String> {
    let iox = iceoryx_config(cfg);
    let name = NodeName::new("kinefuse-tunnel-link").map_err(|e| format!("node name: {e:?}"))?;
    let node = NodeBuilder::new()
        .name(&name)
        .config(&iox)
        .create::<Ipc>()
        .map_err(|e| format!("iceoryx2 node of the link: {e:?}"))?;
    let carrier = TunnelCarrier::open(session, receive_buffer).map_err(|e| format!("Zenoh carrier: {e}"))?;
    let drops = carrier.drops();
    let scope = format!("{}/", cfg.prefix);
    let notify = topic::service_name(&cfg.prefix, "notify");
    let link = Link::new(node, Tunnel::new(carrier, &iox));
    let link = link.with_filter(move |n: &ServiceName| {
        let n = n.as_str();
        n.starts_with(&scope) && n != notify
    });
    Ok((link, drops))
}

/// The notify listener of the link's node (local publications wake the tunnel).
pub fn notify_listener(link: &ZenohLink, prefix: &str) -> Result<Listener<Ipc>, String> {
    let name = ServiceName::new(&topic::service_name(prefix, "notify")).map_err(|e| format!("{e:?}"))?;
    let ev = link
        .node()
        .service_builder(&name)
        .event()
        .max_notifiers(64)
        .max_listeners(64)
        .open_or_create()
        .map_err(|e| format!("notify event: {e:?}"))?;
    ev.listener_builder().create().map_err(|e| format!("notify listener: {e:?}"))
}

/// Pending notifications of `l`, consumed.
pub fn drain<S: iceoryx2::service::Service>(l: &Listener<S>) -> usize {
    let mut n = 0;
    let _ = l.try_wait(|_| n += 1);
    n
}

/// One round: discovery when `every` has passed since the last one, then propagation both ways; warnings
/// are rate-limited to one per 5 s.
#[derive(Debug)]
pub struct Rounds {
    every: Duration,
    last_discovery: Option<Instant>,
    last_warning: Option<Instant>,
}

impl Rounds {
    /// Rounds that discover at most `every`.
    #[must_use]
    pub fn new(every: Duration) -> Self {
        Self { every, last_discovery: None, last_warning: None }
    }

    /// Runs one round on `link`.
    pub fn run(&mut self, link: &mut ZenohLink, host: &str) {
        let now = Instant::now();
        if self.last_discovery.is_none_or(|t| now - t >= self.every) {
            self.last_discovery = Some(now);
            if let Err(e) = link.discover() {
                self.warn(host, &format!("discovery failed: {e}"));
            }
        }
        if let Err(e) = link.propagate() {
            self.warn(host, &format!("propagation failed: {e}"));
        }
    }

    fn warn(&mut self, host: &str, what: &str) {
        if self.last_warning.is_none_or(|t| t.elapsed() >= Duration::from_secs(5)) {
            self.last_warning = Some(Instant::now());
            crate::warn(host, format_args!("{what}"));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::carrier::DEFAULT_RECEIVE_BUFFER;

    #[test]
    fn the_receive_buffer_is_the_configs_unless_the_variable_says_otherwise() {
        let configured = kinefuse_pipeline::hosts::TunnelSection::default().receive_buffer;
        assert_eq!(configured, DEFAULT_RECEIVE_BUFFER);
        assert_eq!(parse_receive_buffer(None, 512), Ok(512));
        assert_eq!(parse_receive_buffer(Some(" 64 "), 512), Ok(64));
        for bad in ["0", "-3", "lots", "1000001"] {
            let e = parse_receive_buffer(Some(bad), 512).expect_err(bad);
            assert!(e.starts_with("KINEFUSE_TUNNEL_RECEIVE_BUFFER = "), "{e}");
        }
    }
}
