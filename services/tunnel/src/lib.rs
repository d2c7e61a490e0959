//! # kinefuse-tunnel
//!
//! `kinefuse-tunnel` / `kinefuse service tunnel --pipeline <p.toml> --host <name>` (one front-end, [`main_with`]): joins this host's part of a pipeline split
//! across hosts (`[hosts.<name>]`) to the other hosts' over Zenoh, with iceoryx2's own link tunnel
//! (`iceoryx2-link-tunnel`, driven here as a library, over this crate's Zenoh carrier [`carrier`], TCP
//! only). `kinefuse run --host <name>` starts it as one more supervised service; the other services do not
//! know it exists.
//!
//! Before any topic is bridged the tunnel measures the clock offset to every other host with its clock
//! probe ([`clock`]) and refuses (exits with an error naming the hosts) when it exceeds
//! `[tunnel] max-clock-offset-s`; it keeps measuring while it runs, stops the same way when the offset
//! grows past the bound, and reports a peer whose replies stop (the link is down) and when they resume.
//! Frames dropped by a full receive buffer are warned about with their count and summed at the end.

pub mod carrier;
pub mod clock;
mod front;
pub mod link;
pub mod session;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use iceoryx2_bb_posix::signal::SignalHandler;
use kinefuse_pipeline::config::PipelineConfig;

pub use clock::PeerClock;
pub use front::{Args, main_with};

/// Errors of the tunnel; each message names what to fix.
#[derive(Debug, thiserror::Error)]
pub enum TunnelError {
    /// The config, the Zenoh session or the iceoryx2 side could not be set up.
    #[error("tunnel: {0}")]
    Setup(String),
    /// Two hosts' clocks are further apart than the configured bound.
    #[error("tunnel: {0}")]
    Clock(String),
}

/// What the tunnel measured, at its end.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TunnelSummary {
    /// The last clock estimate per peer host.
    pub peers: BTreeMap<String, PeerClock>,
    /// Frames from the peers dropped by a full receive buffer.
    pub dropped_frames: u64,
}

/// One info line naming the host (the line prefix names the service and its pid).
pub(crate) fn log(host: &str, msg: std::fmt::Arguments<'_>) {
    tracing::info!("[{host}] {msg}");
}

/// One warning line naming the host.
pub(crate) fn warn(host: &str, msg: std::fmt::Arguments<'_>) {
    tracing::warn!("[{host}] {msg}");
}

fn ms(ns: i64) -> f64 {
    ns as f64 * 1e-6
}

/// Probes a peer must have answered before its clock is judged.
const MIN_PROBES: u64 = 5;

/// The peers' clocks against the bound: an error for a peer whose offset is beyond it even after taking
/// off the measurement's uncertainty (half the round trip).
fn judge(cfg: &PipelineConfig, host: &str, peers: &BTreeMap<String, PeerClock>) -> Result<(), TunnelError> {
    let bound_ns = (cfg.tunnel.max_clock_offset_s * 1e9) as i64;
    for (peer, c) in peers.iter().filter(|(_, c)| c.answered >= MIN_PROBES) {
        if c.offset_ns.abs() - c.rtt_ns / 2 > bound_ns {
            return Err(TunnelError::Clock(format!(
                "the clock of host '{peer}' is {:+.3} ms from host '{host}' (± {:.3} ms), above [tunnel] \
                 max-clock-offset-s = {} ms: its streams are not fused. Synchronise the hosts' clocks (chrony or \
                 PTP) and stamp with clock = \"realtime\" (docs/deployment.md, Clocks)",
                ms(c.offset_ns),
                ms(c.rtt_ns) / 2.0,
                cfg.tunnel.max_clock_offset_s * 1e3
            )));
        }
    }
    Ok(())
}

fn stopping(stop: &dyn Fn() -> bool) -> bool {
    stop() || SignalHandler::termination_requested()
}

/// Pings until every other host answered [`MIN_PROBES`] times and is within the bound. `Ok(false)`:
/// stopped.
fn await_clocks(
    cfg: &PipelineConfig,
    host: &str,
    probe: &clock::ClockProbe,
    stop: &dyn Fn() -> bool,
) -> Result<bool, TunnelError> {
    let others: Vec<&String> = cfg.hosts.keys().filter(|h| *h != host).collect();
    let started = Instant::now();
    let mut next_note = Duration::from_secs(5);
    loop {
        if stopping(stop) {
            return Ok(false);
        }
        probe.ping();
        std::thread::sleep(Duration::from_millis(20));
        let peers = probe.peers();
        judge(cfg, host, &peers)?;
        let missing: Vec<&str> = others
            .iter()
            .filter(|h| peers.get(**h).is_none_or(|c| c.answered < MIN_PROBES))
            .map(|h| h.as_str())
            .collect();
        if missing.is_empty() {
            for (peer, c) in &peers {
                log(
                    host,
                    format_args!("clock of '{peer}': {:+.3} ms (round trip {:.3} ms)", ms(c.offset_ns), ms(c.rtt_ns)),
                );
            }
            return Ok(true);
        }
        if started.elapsed() >= next_note {
            next_note += Duration::from_secs(5);
            warn(host, format_args!("waiting for the tunnel of host(s) {} to answer", missing.join(", ")));
        }
    }
}

/// Reports peers whose clock replies stopped (the link is down) and came back.
#[derive(Debug, Default)]
struct Liveness {
    last: BTreeMap<String, (u64, Instant)>,
    down: BTreeMap<String, Instant>,
}

impl Liveness {
    fn update(&mut self, host: &str, peers: &BTreeMap<String, PeerClock>, timeout: Duration) {
        let now = Instant::now();
        for (peer, c) in peers {
            let entry = self.last.entry(peer.clone()).or_insert((c.answered, now));
            if entry.0 != c.answered {
                *entry = (c.answered, now);
                if let Some(since) = self.down.remove(peer) {
                    log(host, format_args!("link to '{peer}' is back after {:.2} s", since.elapsed().as_secs_f64()));
                }
            } else if now - entry.1 > timeout && !self.down.contains_key(peer) {
                log(
                    host,
                    format_args!("no reply from '{peer}' for {:.2} s: link down, streams stall", timeout.as_secs_f64()),
                );
                self.down.insert(peer.clone(), entry.1);
            }
        }
    }
}

/// Runs the tunnel of `host` until SIGINT/SIGTERM or `stop()`.
pub fn run(cfg: &PipelineConfig, host: &str, stop: &dyn Fn() -> bool) -> Result<TunnelSummary, TunnelError> {
    let h = cfg.host(host).map_err(|e| TunnelError::Setup(e.to_string()))?;
    // The pipeline's topics first (this also installs the SIGINT/SIGTERM handling).
    let held = link::Held::open(cfg).map_err(TunnelError::Setup)?;
    let session = session::open(host, h).map_err(TunnelError::Setup)?;
    let probe = clock::ClockProbe::start(&session, &cfg.prefix, host).map_err(TunnelError::Setup)?;
    let capacity = link::receive_buffer(cfg.tunnel.receive_buffer).map_err(TunnelError::Setup)?;
    if !await_clocks(cfg, host, &probe, stop)? {
        return Ok(TunnelSummary { peers: probe.peers(), dropped_frames: 0 });
    }
    let (mut link, drops) = link::create(cfg, session.clone(), capacity).map_err(TunnelError::Setup)?;
    let wake = link.listener().map_err(|e| TunnelError::Setup(format!("the link's listener: {e:?}")))?;
    let notify = link::notify_listener(&link, &cfg.prefix).map_err(TunnelError::Setup)?;
    let waitset = WaitSetBuilder::new().create::<Ipc>().map_err(|e| TunnelError::Setup(format!("wait set: {e:?}")))?;
    let _g1 = waitset.attach_notification(&wake).map_err(|e| TunnelError::Setup(format!("{e:?}")))?;
    let _g2 = waitset.attach_notification(&notify).map_err(|e| TunnelError::Setup(format!("{e:?}")))?;
    let poll = Duration::from_millis(cfg.tunnel.poll_ms);
    let probe_every = Duration::from_secs_f64(cfg.tunnel.probe_interval_s);
    let mut rounds = link::Rounds::new(Duration::from_millis(cfg.tunnel.discovery_ms));
    let mut liveness = Liveness::default();
    let mut last_probe = Instant::now();
    log(host, format_args!("bridging {}/* over Zenoh (receive buffer {capacity} frames per topic)", cfg.prefix));
    loop {
        let r = waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, poll)
            .map_err(|e| TunnelError::Setup(format!("wait set: {e:?}")))?;
        if matches!(r, WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) || stopping(stop) {
            break;
        }
        let remote = link::drain(&wake) > 0;
        link::drain(&notify);
        rounds.run(&mut link, host);
        if remote {
            held.bus.notify();
        }
        if last_probe.elapsed() >= probe_every {
            last_probe = Instant::now();
            probe.ping();
            let peers = probe.peers();
            judge(cfg, host, &peers)?;
            liveness.update(host, &peers, (probe_every * 3).max(Duration::from_millis(300)));
            report_drops(host, &drops, capacity);
        }
    }
    report_drops(host, &drops, capacity);
    let dropped_frames = drops.total();
    log(host, format_args!("stopped; {dropped_frames} frame(s) dropped by the receive buffers"));
    Ok(TunnelSummary { peers: probe.peers(), dropped_frames })
}

/// A warning with the count when the receive buffers dropped frames since the last report.
fn report_drops(host: &str, drops: &carrier::Drops, capacity: usize) {
    let n = drops.since_last_report();
    if n > 0 {
        warn(
            host,
            format_args!(
                "receive buffer full: {n} frame(s) from the peers dropped ({} since start); the buffer holds \
                 {capacity} frames per topic, raise it with [tunnel] receive-buffer or {}=<frames>",
                drops.total(),
                link::RECEIVE_BUFFER_VAR
            ),
        );
    }
}

/// The `Ipc` service type, re-exported for the wait set.
type Ipc = kinefuse_pipeline::bus::Ipc;
