//! The start-up handshake that makes lossless start-up a guarantee instead of a grace period.
//!
//! iceoryx2 0.10 connects a subscriber to a publisher created after it only in the subscriber's next
//! `receive()`; until then a sample that finds the subscriber's buffer full is discarded instead of blocking
//! the publisher. So a producer may only start once each expected consumer has drained its subscriber
//! *after* the producer's publisher existed:
//! * consumers ([`Announcer`]) send [`stream_event::READY`] for each stream they take, stamped with the
//!   start of the receive pass it follows, every [`REPEAT`] until the stream's first sample arrives;
//! * a producer ([`wait_ready`]) creates its publisher, notes the time, and waits until `wanted` distinct
//!   consumers announced the stream with a later stamp.

use std::collections::BTreeSet;
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use kinefuse_msgs::{Name, SCHEMA_VERSION, StreamEvent, monotonic_ns, stream_event};

use crate::bus::{Bus, Ipc};

/// How often a consumer repeats its READY while a stream has not started.
pub const REPEAT: Duration = Duration::from_millis(20);

/// A consumer's READY announcements, one entry per stream it takes.
#[derive(Debug)]
pub struct Announcer {
    /// (stream, first sample seen or stream ended, last announcement).
    streams: Vec<(Name, bool, Option<Instant>)>,
    pid: u64,
}

impl Announcer {
    /// Announces `streams` (topic names: `imu`, `mocap`, `joints`, …).
    #[must_use]
    pub fn new(streams: &[&str]) -> Self {
        let streams = streams.iter().filter_map(|s| Name::new(s)).map(|n| (n, false, None)).collect();
        Self { streams, pid: u64::from(std::process::id()) }
    }

    /// The first sample of `stream` arrived (or it ended): no more announcements for it.
    pub fn started(&mut self, stream: &str) {
        for s in self.streams.iter_mut().filter(|s| s.0.as_str() == stream) {
            s.1 = true;
        }
    }

    /// Whether every stream started.
    #[must_use]
    pub fn done(&self) -> bool {
        self.streams.iter().all(|s| s.1)
    }

    /// After a receive pass that began at `pass_ns` (monotonic): sends READY for every stream that has not
    /// started, at most every [`REPEAT`]. Send failures are ignored (the next pass repeats).
    pub fn announce(&mut self, bus: &Bus, events: &Publisher<Ipc, StreamEvent, ()>, pass_ns: i64) {
        let now = Instant::now();
        let mut sent = false;
        for (name, started, last) in &mut self.streams {
            if *started || last.is_some_and(|t| now.duration_since(t) < REPEAT) {
                continue;
            }
            let ev = StreamEvent {
                schema_version: SCHEMA_VERSION,
                kind: stream_event::READY,
                stream: *name,
                last_sequence: self.pid,
                count: pass_ns.max(0) as u64,
            };
            sent |= events.send_copy(ev).is_ok();
            *last = Some(now);
        }
        if sent {
            bus.notify();
        }
    }
}

/// How a producer's wait for its consumers ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Ready {
    /// Every expected consumer announced itself.
    All,
    /// The timeout passed with these consumers (process ids) announced.
    Partial(Vec<u64>),
    /// A stop was requested.
    Stopped,
}

/// Waits until `wanted` distinct consumers announced `stream` in a receive pass that began after
/// `publisher_created_ns`, at most `timeout`, notifying the pipeline every poll (so consumers waiting on it
/// run a pass). `stop()` is polled.
pub fn wait_ready(
    bus: &Bus,
    events: &Subscriber<Ipc, StreamEvent, ()>,
    stream: &str,
    wanted: usize,
    publisher_created_ns: i64,
    timeout: Duration,
    stop: &mut dyn FnMut() -> bool,
) -> Ready {
    let start = Instant::now();
    let mut seen = BTreeSet::new();
    loop {
        while let Ok(Some(e)) = events.receive() {
            let e = *e;
            if e.kind == stream_event::READY && e.stream.as_str() == stream && e.count as i64 > publisher_created_ns {
                seen.insert(e.last_sequence);
            }
        }
        if seen.len() >= wanted {
            return Ready::All;
        }
        if stop() {
            return Ready::Stopped;
        }
        if start.elapsed() >= timeout {
            return Ready::Partial(seen.into_iter().collect());
        }
        // Wake the consumers for a pass (they wait on the notify event); sleep rather than wait on it, since
        // the producer's own notification would end the wait at once.
        bus.notify();
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Now, for [`wait_ready`]'s `publisher_created_ns`.
#[must_use]
pub fn now_ns() -> i64 {
    monotonic_ns()
}
