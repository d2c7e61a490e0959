//! The viewer's consumer: one thread that subscribes to `estimate` (and, with `--imu`, `imu`) and to
//! `events`, and keeps the latest estimates in a [`Snapshot`] behind a mutex — a bounded ring of the last
//! [`HISTORY_S`] seconds of stream time, never more than [`HISTORY_MAX`] entries.
//!
//! It never slows the pipeline: it refuses lossless pipelines (there every subscriber holds back the
//! publishers), its subscribers have a small buffer of their own ([`VIEW_BUFFER`]) that the publisher
//! overwrites when it is full (live mode), and what it missed shows as gaps in the sequence numbers, counted
//! in [`Snapshot::dropped`]. The HTTP side only takes the mutex to copy out what it needs (reference-counted
//! entries), so a slow or stalled page never reaches this thread.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::SyncSender;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

use anyhow::Context as _;
use iceoryx2::port::subscriber::Subscriber;
use kinefuse_msgs::{ImuSample, MAX_JOINTS, StateEstimate, StreamEvent, monotonic_ns, stream_event, topic};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::config::Mode;

/// Subscriber buffer of the viewer, samples per topic (capped at the pipeline's `buffer`): at 128 Hz an
/// eighth of a second. The page polls far less often; all it needs is the newest estimate and the history,
/// which the ring keeps.
pub const VIEW_BUFFER: usize = 16;
/// Stream time the history ring covers, s.
pub const HISTORY_S: f64 = 10.0;
/// Most entries the ring holds whatever the estimate rate (16 s at 1 kHz).
pub const HISTORY_MAX: usize = 16_384;
/// Longest wait of the consumer, so a stop request is seen promptly.
const POLL: Duration = Duration::from_millis(100);
/// Samples taken from a subscriber before the snapshot is updated (and the lock released)…
const BATCH: usize = 64;
/// …or after this long, whichever comes first (a consumer slowed down still shows fresh estimates).
const BATCH_TIME: Duration = Duration::from_millis(20);
/// Window of the rate meters, ns.
const RATE_WINDOW_NS: i64 = 1_000_000_000;

/// One estimate as the viewer keeps it (the joint arrays cut to `n_joints`).
#[derive(Clone, Debug, PartialEq)]
pub struct Entry {
    /// The estimate's sequence number.
    pub seq: u64,
    /// Stream time, s.
    pub time_s: f64,
    /// `estimate_status` bits.
    pub status: u32,
    /// Measurement rows used.
    pub rows: u32,
    /// NIS of the prior innovation.
    pub nis: f64,
    /// Joint positions, rad (revolute) or m (prismatic).
    pub q_rad: Box<[f64]>,
    /// Joint speeds, rad/s or m/s.
    pub qd_radps: Box<[f64]>,
    /// Joint torques, N m (or forces, N).
    pub tau_nm: Box<[f64]>,
    /// Standard deviations of q.
    pub sd_q_rad: Box<[f64]>,
    /// Wall time of the filter step, ns.
    pub compute_ns: i64,
    /// From the newest input's host reception to the estimate's publication, ns.
    pub input_to_estimate_ns: i64,
    /// From the estimate's publication to its reception here, ns.
    pub estimate_to_view_ns: i64,
    /// Host `CLOCK_MONOTONIC` at reception here, ns.
    pub received_ns: i64,
}

impl Entry {
    /// The viewer's copy of `e`, received at `now_ns`.
    #[must_use]
    pub fn from_estimate(e: &StateEstimate, now_ns: i64) -> Self {
        let n = (e.n_joints as usize).min(MAX_JOINTS);
        let cut = |v: &[f64; MAX_JOINTS]| -> Box<[f64]> { v[..n].into() };
        let since = |t_ns: i64| if t_ns > 0 { now_ns.saturating_sub(t_ns) } else { 0 };
        Self {
            seq: e.sequence,
            time_s: e.time_s,
            status: e.status,
            rows: e.rows,
            nis: e.nis,
            q_rad: cut(&e.q_rad),
            qd_radps: cut(&e.qd_radps),
            tau_nm: cut(&e.tau_nm),
            sd_q_rad: cut(&e.sd_q_rad),
            compute_ns: e.compute_ns,
            input_to_estimate_ns: if e.input_host_receive_ns > 0 && e.host_publish_ns > 0 {
                e.host_publish_ns.saturating_sub(e.input_host_receive_ns)
            } else {
                0
            },
            estimate_to_view_ns: since(e.host_publish_ns),
            received_ns: now_ns,
        }
    }
}

/// Consecutive sequence numbers of one publisher: counts the missing ones and notices a restart.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SequenceGaps {
    next: Option<u64>,
}

/// What a sequence number says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Seen {
    /// The expected one (or the first).
    InOrder,
    /// This many were skipped before it.
    Gap(u64),
    /// It went back: the publisher started again (a new run of the pipeline).
    Restart,
}

impl SequenceGaps {
    /// Notes `seq`.
    pub fn see(&mut self, seq: u64) -> Seen {
        let seen = match self.next {
            None => Seen::InOrder,
            Some(next) if seq == next => Seen::InOrder,
            Some(next) if seq > next => Seen::Gap(seq - next),
            Some(_) => Seen::Restart,
        };
        self.next = Some(seq.saturating_add(1));
        seen
    }
}

/// Samples per second over the last [`RATE_WINDOW_NS`] (updated once per window).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct RateMeter {
    window_start_ns: i64,
    count: u64,
    rate_hz: Option<f64>,
    last_ns: i64,
}

impl RateMeter {
    /// One sample at `now_ns`.
    pub fn tick(&mut self, now_ns: i64) {
        if self.window_start_ns == 0 {
            self.window_start_ns = now_ns;
        }
        self.count += 1;
        self.last_ns = now_ns;
        let span = now_ns - self.window_start_ns;
        if span >= RATE_WINDOW_NS {
            self.rate_hz = Some(self.count as f64 * 1e9 / span as f64);
            self.window_start_ns = now_ns;
            self.count = 0;
        }
    }

    /// The rate, Hz: `None` before a window is complete and once no sample came for two windows.
    #[must_use]
    pub fn rate_hz(&self, now_ns: i64) -> Option<f64> {
        if now_ns - self.last_ns > 2 * RATE_WINDOW_NS { None } else { self.rate_hz }
    }
}

/// The IMU topic's counters (`--imu`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ImuCounts {
    /// Samples received.
    pub received: u64,
    /// Samples missed (sequence gaps).
    pub dropped: u64,
    /// Arrival rate.
    pub rate: RateMeter,
    /// Stream time of the newest sample, s.
    pub last_time_s: f64,
    gaps: SequenceGaps,
}

/// What the consumer knows, shared with the HTTP threads.
#[derive(Debug, Default)]
pub struct Snapshot {
    /// Bumped when the estimate stream starts again (its sequence went back): `/history` starts afresh.
    pub run: u64,
    /// The last [`HISTORY_S`] of estimates, oldest first, sequence numbers increasing.
    pub ring: VecDeque<Arc<Entry>>,
    /// Estimates received.
    pub received: u64,
    /// Estimates missed (sequence gaps): dropped by this viewer's full buffer.
    pub dropped: u64,
    /// Arrival rate of the estimates.
    pub rate: RateMeter,
    /// The estimator sent END_OF_STREAM (cleared when a new run starts; the viewer may still be taking the
    /// estimates before it from its buffer).
    pub ended: bool,
    /// IMU counters, when subscribed.
    pub imu: Option<ImuCounts>,
    /// Why the consumer stopped, if it failed.
    pub error: Option<String>,
    gaps: SequenceGaps,
}

impl Snapshot {
    /// Adds an estimate: counts gaps, starts a new run when the sequence went back, trims the ring.
    pub fn push(&mut self, e: Entry) {
        match self.gaps.see(e.seq) {
            Seen::InOrder => {}
            Seen::Gap(n) => self.dropped += n,
            Seen::Restart => {
                self.run += 1;
                self.ring.clear();
                self.ended = false;
            }
        }
        self.received += 1;
        self.rate.tick(e.received_ns);
        let newest_s = e.time_s;
        self.ring.push_back(Arc::new(e));
        while self.ring.len() > HISTORY_MAX
            || self.ring.front().is_some_and(|f| f.time_s < newest_s - HISTORY_S && self.ring.len() > 1)
        {
            self.ring.pop_front();
        }
    }

    /// The newest estimate.
    #[must_use]
    pub fn latest(&self) -> Option<Arc<Entry>> {
        self.ring.back().cloned()
    }

    /// The entries after sequence `since` (all with `None`), oldest first.
    #[must_use]
    pub fn since(&self, since: Option<u64>) -> Vec<Arc<Entry>> {
        let from = since.map_or(0, |s| self.ring.partition_point(|e| e.seq <= s));
        self.ring.range(from..).cloned().collect()
    }

    /// The largest latencies over the last second of arrivals: (input → estimate, estimate → view), ns.
    #[must_use]
    pub fn max_latency_ns(&self, now_ns: i64) -> (i64, i64) {
        let mut worst = (0, 0);
        for e in self.ring.iter().rev().take_while(|e| now_ns - e.received_ns <= RATE_WINDOW_NS) {
            worst.0 = worst.0.max(e.input_to_estimate_ns);
            worst.1 = worst.1.max(e.estimate_to_view_ns);
        }
        worst
    }
}

/// Locks the snapshot (a panicked holder leaves consistent data: every update is a few field writes).
pub fn lock(shared: &Mutex<Snapshot>) -> MutexGuard<'_, Snapshot> {
    shared.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Where and how to subscribe.
#[derive(Clone, Debug)]
pub struct Source {
    /// Pipeline prefix.
    pub prefix: String,
    /// The pipeline's mode (services are opened with the pipeline's QoS).
    pub mode: Mode,
    /// The pipeline's buffer.
    pub buffer: usize,
    /// Also subscribe to `imu`.
    pub imu: bool,
    /// Test hook: sleep this long after each estimate taken (a slow consumer must lose samples, never
    /// slow the pipeline). Zero in normal use.
    pub delay_per_estimate: Duration,
}

struct Ports {
    bus: Bus,
    estimate: Subscriber<Ipc, StateEstimate, ()>,
    imu: Option<Subscriber<Ipc, ImuSample, ()>>,
    events: Subscriber<Ipc, StreamEvent, ()>,
}

fn open(src: &Source) -> anyhow::Result<Ports> {
    let bus = Bus::open("kinefuse-viewer", &src.prefix, src.mode, src.buffer)?;
    let estimate = bus.observer_subscriber::<StateEstimate>(topic::ESTIMATE, VIEW_BUFFER)?;
    let imu = if src.imu { Some(bus.observer_subscriber::<ImuSample>(topic::IMU, VIEW_BUFFER)?) } else { None };
    let events = bus.observer_subscriber::<StreamEvent>(topic::EVENTS, VIEW_BUFFER)?;
    Ok(Ports { bus, estimate, imu, events })
}

/// Why the consumer ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ConsumerEnd {
    /// `stop` was set.
    Stop,
    /// SIGINT / SIGTERM.
    Signal,
}

/// The consumer thread's body: opens the ports (reporting the outcome on `ready`), then drains them until
/// `stop` or a signal. Errors are also written into the snapshot.
pub fn run(
    src: &Source,
    shared: &Mutex<Snapshot>,
    stop: &AtomicBool,
    ready: SyncSender<anyhow::Result<()>>,
) -> anyhow::Result<ConsumerEnd> {
    let ports = match open(src) {
        Ok(p) => {
            let _ = ready.send(Ok(()));
            p
        }
        Err(e) => {
            let text = format!("{e:#}");
            let _ = ready.send(Err(e));
            anyhow::bail!(text);
        }
    };
    if src.imu {
        lock(shared).imu = Some(ImuCounts::default());
    }
    let r = drain_loop(src, &ports, shared, stop);
    if let Err(e) = &r {
        lock(shared).error = Some(format!("{e:#}"));
    }
    r
}

fn drain_loop(src: &Source, p: &Ports, shared: &Mutex<Snapshot>, stop: &AtomicBool) -> anyhow::Result<ConsumerEnd> {
    let mut ready = ImuReady::open(p)?;
    loop {
        let pass_ns = kinefuse_pipeline::ready::now_ns();
        let more = drain_estimates(src, p, shared, stop)?;
        let got_imu = drain_imu(p, shared)?;
        ready.after_pass(&p.bus, got_imu, pass_ns);
        drain_events(p, shared)?;
        if stop.load(Ordering::Relaxed) {
            return Ok(ConsumerEnd::Stop);
        }
        if more {
            continue;
        }
        let awake = match p.bus.wait(POLL) {
            Ok(a) => a,
            Err(_) if p.bus.node().wait(Duration::ZERO).is_err() => false,
            Err(e) => return Err(e).context("waiting for the pipeline"),
        };
        if !awake {
            return Ok(ConsumerEnd::Signal);
        }
    }
}

/// Takes a batch of estimates into the snapshot; `true` when it stopped before the subscriber was empty.
fn drain_estimates(src: &Source, p: &Ports, shared: &Mutex<Snapshot>, stop: &AtomicBool) -> anyhow::Result<bool> {
    let mut batch = Vec::with_capacity(BATCH);
    let started = std::time::Instant::now();
    let mut more = false;
    loop {
        let sample = p.estimate.receive().map_err(|e| anyhow::anyhow!("receiving on estimate: {e:?}"))?;
        let Some(s) = sample else { break };
        batch.push(Entry::from_estimate(s.payload(), monotonic_ns()));
        drop(s);
        if !src.delay_per_estimate.is_zero() {
            std::thread::sleep(src.delay_per_estimate);
        }
        if batch.len() == BATCH || started.elapsed() >= BATCH_TIME || stop.load(Ordering::Relaxed) {
            more = true;
            break;
        }
    }
    if !batch.is_empty() {
        let mut snap = lock(shared);
        for e in batch {
            snap.push(e);
        }
    }
    Ok(more)
}

/// With `--imu`: READY on `events` for `imu` until its first sample (the producers' start-up handshake,
/// [`kinefuse_pipeline::ready`]), so an IMU source that waits for the viewer does not wait out its READY
/// timeout.
struct ImuReady {
    announcer: kinefuse_pipeline::ready::Announcer,
    events: Option<iceoryx2::port::publisher::Publisher<Ipc, StreamEvent, ()>>,
}

impl ImuReady {
    fn open(p: &Ports) -> anyhow::Result<Self> {
        let events = if p.imu.is_some() { Some(p.bus.publisher::<StreamEvent>(topic::EVENTS)?) } else { None };
        let streams: &[&str] = if p.imu.is_some() { &[topic::IMU] } else { &[] };
        Ok(Self { announcer: kinefuse_pipeline::ready::Announcer::new(streams), events })
    }

    fn after_pass(&mut self, bus: &Bus, received: bool, pass_ns: i64) {
        let Some(events) = &self.events else { return };
        if received {
            self.announcer.started(topic::IMU);
        }
        if !self.announcer.done() {
            self.announcer.announce(bus, events, pass_ns);
        }
    }
}

/// Takes the pending IMU samples into the snapshot's counts; `true` when there were any.
fn drain_imu(p: &Ports, shared: &Mutex<Snapshot>) -> anyhow::Result<bool> {
    let Some(imu) = &p.imu else { return Ok(false) };
    let mut counts = lock(shared).imu.unwrap_or_default();
    let mut any = false;
    for _ in 0..BATCH * 8 {
        let sample = imu.receive().map_err(|e| anyhow::anyhow!("receiving on imu: {e:?}"))?;
        let Some(s) = sample else { break };
        let m = s.payload();
        if let Seen::Gap(n) = counts.gaps.see(m.sequence) {
            counts.dropped += n;
        }
        counts.received += 1;
        counts.last_time_s = m.time_s;
        counts.rate.tick(monotonic_ns());
        any = true;
    }
    if any {
        lock(shared).imu = Some(counts);
    }
    Ok(any)
}

fn drain_events(p: &Ports, shared: &Mutex<Snapshot>) -> anyhow::Result<()> {
    while let Some(s) = p.events.receive().map_err(|e| anyhow::anyhow!("receiving on events: {e:?}"))? {
        let e = s.payload();
        if e.kind == stream_event::END_OF_STREAM && e.stream.as_str() == topic::ESTIMATE {
            lock(shared).ended = true;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn entry(seq: u64, time_s: f64) -> Entry {
        let mut e = StateEstimate::empty(2);
        e.sequence = seq;
        e.time_s = time_s;
        Entry::from_estimate(&e, 1_000 + seq as i64)
    }

    #[test]
    fn gaps_and_restarts() {
        let mut g = SequenceGaps::default();
        assert_eq!(g.see(5), Seen::InOrder);
        assert_eq!(g.see(6), Seen::InOrder);
        assert_eq!(g.see(10), Seen::Gap(3));
        assert_eq!(g.see(0), Seen::Restart);
        assert_eq!(g.see(1), Seen::InOrder);
        assert_eq!(g.see(u64::MAX), Seen::Gap(u64::MAX - 2));
    }

    #[test]
    fn the_ring_keeps_the_last_ten_seconds_and_counts_drops() {
        let mut s = Snapshot::default();
        for k in 0..3000u64 {
            if k % 10 == 9 {
                continue; // dropped
            }
            s.push(entry(k, k as f64 * 0.01));
        }
        assert_eq!(s.dropped, 299); // the last one (2999) is not known to be missing yet
        assert_eq!(s.received, 2700);
        let first = s.ring.front().unwrap().time_s;
        let last = s.ring.back().unwrap().time_s;
        assert!(last - first <= HISTORY_S && last - first > HISTORY_S - 0.05, "{first} {last}");
        let after = s.since(Some(2990));
        assert_eq!(after.iter().map(|e| e.seq).collect::<Vec<_>>(), [2991, 2992, 2993, 2994, 2995, 2996, 2997, 2998]);
        assert_eq!(s.since(Some(u64::MAX)).len(), 0);
        assert_eq!(s.since(None).len(), s.ring.len());
        // A new run: the history starts again.
        s.push(entry(0, 0.0));
        assert_eq!((s.run, s.ring.len()), (1, 1));
    }

    #[test]
    fn the_ring_is_bounded_whatever_the_times() {
        let mut s = Snapshot::default();
        for k in 0..(HISTORY_MAX as u64 + 100) {
            s.push(entry(k, f64::NAN));
        }
        assert_eq!(s.ring.len(), HISTORY_MAX);
    }

    #[test]
    fn rate_meter() {
        let mut r = RateMeter::default();
        for k in 0..=200 {
            r.tick(1 + k * 10_000_000); // 100 Hz over 2 s
        }
        let now = 1 + 200 * 10_000_000;
        assert!((r.rate_hz(now).unwrap() - 100.0).abs() < 1.5, "{:?}", r.rate_hz(now));
        assert_eq!(r.rate_hz(now + 3_000_000_000), None);
    }
}
