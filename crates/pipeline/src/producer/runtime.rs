//! The producer runtime: one publish loop for every producer service. A service implements [`Producer`]
//! (its source, read item by item into a reused buffer, and how an item is encoded into iceoryx2
//! samples); [`publish`] does the rest:
//! 1. opens the bus (node `node`) and the producer's publishers ([`Producer::open`]) and `<prefix>/events`,
//!    and notifies `<prefix>/notify` (consumers waiting on it connect to the new publishers);
//! 2. lossless start-up: waits until each [`Stream`] has its `wait_for` subscribers (bounded by
//!    [`Options::subscriber_timeout`]), then for each of them to announce itself (the READY handshake,
//!    [`crate::ready`]; [`Options::connect_grace`] for those that do not);
//! 3. publishes item after item ([`Producer::next`], [`Producer::publish`]), paced by `timing` when the
//!    source is a replay ([`Pace`]: sleeping, never spinning; a restarted run resumes the clock of the
//!    first and skips what was due meanwhile), notifying after each item and cleaning up dead nodes (at
//!    most once a second) so that a killed consumer does not hold a lossless publisher back;
//! 4. publishes `END_OF_STREAM` of every stream on `<prefix>/events` (also after a stop request or a
//!    failing source, with the counts actually published), notifies, and keeps the ports open until the
//!    subscribers have gone (at most [`Options::linger`]).
//!
//! A stop request (the `stop` callback, SIGINT/SIGTERM as iceoryx2 reports them) ends the run between
//! items ([`Report::stopped`]).

use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use kinefuse_msgs::{StreamEvent, topic};

use super::ProducerError as Error;
use crate::bus::{Bus, Ipc};
use crate::config::{PipelineConfig, Timing};
use crate::driver::{Control, Options, Pace};

/// How often (at most) dead nodes are cleaned up while publishing.
const CLEANUP_EVERY: Duration = Duration::from_secs(1);

/// One topic a producer publishes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stream {
    /// The topic (and stream name of its `END_OF_STREAM`), e.g. [`topic::IMU`].
    pub topic: &'static str,
    /// Subscribers to wait for before the first item (lossless start-up).
    pub wait_for: usize,
    /// What one message is called in the warning about short deliveries (`sample`, `frame`).
    pub unit: &'static str,
}

/// What [`Producer::next`] produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Step {
    /// The buffer holds an item of stream `stream` (an index into [`Producer::streams`]) whose recording
    /// time, which the pacing follows, is `time_s`.
    Item {
        /// Index of the item's stream.
        stream: usize,
        /// Recording time, s (NaN: published without waiting).
        time_s: f64,
    },
    /// Nothing arrived yet (a live source's read timed out): the runtime checks for a stop request and
    /// asks again. Sources should return this at least every ~100 ms while idle.
    Wait,
    /// The source has ended.
    End,
}

/// The messages of one stream: the next sequence number and the deliveries that fell short.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Tally {
    /// Items published ([`Producer::publish`] calls).
    pub items: u64,
    /// Messages sent: the next message's `sequence` (the `count` of `END_OF_STREAM`).
    pub messages: u64,
    /// Messages that reached fewer subscribers than were connected at the start (watched on the first
    /// stream only).
    pub short_deliveries: u64,
    watched: usize,
    unit: &'static str,
}

impl Tally {
    fn new(watched: usize, unit: &'static str) -> Self {
        Self { items: 0, messages: 0, short_deliveries: 0, watched, unit }
    }

    /// The sequence number of the next message.
    #[must_use]
    pub fn sequence(&self) -> u64 {
        self.messages
    }

    /// One message was sent and reached `reached` subscribers.
    pub fn sent(&mut self, reached: usize) {
        if reached < self.watched {
            if self.short_deliveries == 0 {
                tracing::warn!("{} {} reached {reached} of {} subscriber(s)", self.unit, self.messages, self.watched);
            }
            self.short_deliveries += 1;
        }
        self.messages += 1;
    }
}

/// A producer service's source and message encoding, published by [`publish`].
pub trait Producer {
    /// The buffer [`Producer::next`] fills; the runtime creates one and hands the same one to every call
    /// (so a source may keep data in it from one call to the next, and reuses its allocations).
    type Item: Default;
    /// The publishers ([`Producer::open`]).
    type Ports;

    /// The topics published, the first the main one (whose subscribers [`Report::subscribers`] counts).
    fn streams(&self) -> Vec<Stream>;

    /// What the source reads (file, device, server), for logs and stats.
    fn describe(&self) -> String;

    /// True when the timestamps are a recording that the configured timing paces; live sources are
    /// published as soon as they are read.
    fn is_replay(&self) -> bool;

    /// Creates the publishers of the streams on `bus`.
    fn open(&mut self, bus: &Bus) -> Result<Self::Ports, Error>;

    /// Subscribers connected to stream `stream` (an index into [`Producer::streams`]).
    fn subscribers(&self, bus: &Bus, stream: usize) -> usize;

    /// Reads the next item into `item`.
    fn next(&mut self, item: &mut Self::Item) -> Result<Step, Error>;

    /// Sends `item` (of stream `stream`) as message(s) numbered from `tally.sequence()`, telling `tally`
    /// about each ([`Tally::sent`]). Must not allocate.
    fn publish(
        &mut self,
        ports: &Self::Ports,
        item: &Self::Item,
        stream: usize,
        tally: &mut Tally,
    ) -> Result<(), Error>;

    /// What the source counted on its input (e.g. decoding statistics of a device), for the run summary.
    fn summary(&self) -> Option<String> {
        None
    }
}

/// What a run of [`publish`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// The source ([`Producer::describe`]).
    pub source: String,
    /// Subscribers of the first stream when publication started.
    pub subscribers: usize,
    /// Time spent waiting for subscribers (and their READY).
    pub waited: Duration,
    /// From the first item to `END_OF_STREAM`.
    pub duration: Duration,
    /// Stopped (stop callback, SIGINT, SIGTERM) before the source ended.
    pub stopped: bool,
    /// A restarted paced replay: items skipped because they were due before the restart.
    pub skipped_on_resume: u64,
    /// Per stream, in [`Producer::streams`] order.
    pub streams: Vec<Tally>,
    /// [`Producer::summary`] at the end.
    pub summary: Option<String>,
}

/// Per second over `d` (0 when `n` is 0 or no time passed): a statistics line's rates.
#[must_use]
pub fn rate(n: u64, d: Duration) -> f64 {
    let s = d.as_secs_f64();
    if n == 0 || s <= 0.0 { 0.0 } else { n as f64 / s }
}

/// The first words of a producer's statistics line: `published`, or `stopped on request after`.
#[must_use]
pub fn outcome(stopped: bool) -> &'static str {
    if stopped { "stopped on request after" } else { "published" }
}

/// The notes every producer's statistics line may carry: ` (last sequence …)` after `messages` messages
/// (none when 0).
pub fn write_last_sequence(f: &mut std::fmt::Formatter<'_>, messages: u64) -> std::fmt::Result {
    if messages > 0 {
        write!(f, " (last sequence {})", messages - 1)?;
    }
    Ok(())
}

/// `; resumed after a restart, <skipped> <items> skipped` (none when 0).
pub fn write_resumed(f: &mut std::fmt::Formatter<'_>, skipped: u64, items: &str) -> std::fmt::Result {
    if skipped > 0 {
        write!(f, "; resumed after a restart, {skipped} {items} skipped")?;
    }
    Ok(())
}

/// `; WARNING: <short> <messages> reached fewer than the <subscribers> subscriber(s) present at the start`
/// (none when 0).
pub fn write_short_deliveries(
    f: &mut std::fmt::Formatter<'_>,
    short: u64,
    messages: &str,
    subscribers: usize,
) -> std::fmt::Result {
    if short > 0 {
        write!(
            f,
            "; WARNING: {short} {messages} reached fewer than the {subscribers} subscriber(s) present at the start"
        )?;
    }
    Ok(())
}

/// Publishes `producer` on the pipeline of `cfg` (prefix, mode, buffer) as node `node`, paced by
/// `timing` (replays only), until its source ends, a stop request or an error (see the module docs).
pub fn publish<P: Producer>(
    node: &str,
    cfg: &PipelineConfig,
    producer: &mut P,
    timing: Timing,
    opts: &Options,
    stop: &dyn Fn() -> bool,
) -> Result<Report, Error> {
    let bus = Bus::open(node, &cfg.prefix, cfg.mode, cfg.buffer)?;
    let mut ctl = Control::new(&bus, stop);
    let streams = producer.streams();
    let ports = producer.open(&bus)?;
    let events = bus.publisher::<StreamEvent>(topic::EVENTS)?;
    let publishers_created_ns = crate::ready::now_ns();
    // Consumers waiting on `<prefix>/notify` wake up and, draining their subscribers, connect to the new
    // publishers.
    bus.notify();

    let mut report = Report { source: producer.describe(), ..Report::default() };
    let wait_start = Instant::now();
    let ready = start_up(&mut ctl, &bus, cfg, producer, &streams, publishers_created_ns, opts)?;
    report.waited = wait_start.elapsed();
    report.subscribers = producer.subscribers(&bus, 0);
    let service = topic::service_name(&cfg.prefix, streams.first().map_or("", |s| s.topic));
    if ready {
        tracing::info!("publishing {} on {service} ({} subscriber(s))", report.source, report.subscribers);
    }
    report.streams = streams
        .iter()
        .enumerate()
        .map(|(i, s)| Tally::new(if i == 0 { report.subscribers } else { 0 }, s.unit))
        .collect();

    let start = Instant::now();
    report.stopped = !ready;
    let published = if ready {
        let mut pace = Pace::new(if producer.is_replay() { timing } else { Timing::AsFastAsPossible });
        publish_items(producer, &ports, &bus, &mut ctl, &mut pace, &mut report)
    } else {
        Ok(())
    };
    report.summary = producer.summary();

    // END_OF_STREAM also after a stop request or a failing source, so consumers do not wait forever; the
    // main stream's last.
    let mut sent = Ok(());
    for (i, (s, tally)) in streams.iter().zip(&report.streams).enumerate().rev() {
        sent = sent.and(end_of_stream(&events, cfg, s.topic, tally.messages, i == 0));
    }
    bus.notify();
    report.duration = start.elapsed();
    published?;
    sent?;
    let count = || (0..streams.len()).map(|i| producer.subscribers(&bus, i)).sum();
    ctl.linger(opts.linger, &count);
    Ok(report)
}

/// Lossless start-up: each stream's subscribers, then the READY handshake. False on a stop request.
fn start_up<P: Producer>(
    ctl: &mut Control<'_>,
    bus: &Bus,
    cfg: &PipelineConfig,
    producer: &P,
    streams: &[Stream],
    publishers_created_ns: i64,
    opts: &Options,
) -> Result<bool, Error> {
    for (i, s) in streams.iter().enumerate() {
        let service = topic::service_name(&cfg.prefix, s.topic);
        if i == 0 && s.wait_for > 0 {
            tracing::info!("waiting for {} subscriber(s) on {service}", s.wait_for);
        }
        let count = || producer.subscribers(bus, i);
        if !ctl.wait_for_subscribers(&service, s.wait_for, opts.subscriber_timeout, &count)? {
            return Ok(false);
        }
    }
    let wanted: Vec<(&str, usize)> = streams.iter().map(|s| (s.topic, s.wait_for)).collect();
    ctl.handshake(&wanted, publishers_created_ns, opts)
}

/// Sends `END_OF_STREAM` of `stream` (`count` messages) on `<prefix>/events`.
fn end_of_stream(
    events: &Publisher<Ipc, StreamEvent, ()>,
    cfg: &PipelineConfig,
    stream: &str,
    count: u64,
    main: bool,
) -> Result<(), Error> {
    events.send_copy(StreamEvent::end_of_stream(stream, count)).map(|_| ()).map_err(|e| {
        if main {
            Error::Ipc(format!("send END_OF_STREAM on {}: {e:?}", topic::service_name(&cfg.prefix, topic::EVENTS)))
        } else {
            Error::Ipc(format!("send END_OF_STREAM ({stream}): {e:?}"))
        }
    })
}

/// The publish loop: item after item until the source ends (`Ok`; `report.stopped` set on a stop request).
fn publish_items<P: Producer>(
    producer: &mut P,
    ports: &P::Ports,
    bus: &Bus,
    ctl: &mut Control<'_>,
    pace: &mut Pace,
    report: &mut Report,
) -> Result<(), Error> {
    let mut item = P::Item::default();
    loop {
        if ctl.stop_requested() {
            report.stopped = true;
            return Ok(());
        }
        let (stream, time_s) = match producer.next(&mut item)? {
            Step::End => return Ok(()),
            Step::Wait => continue,
            Step::Item { stream, time_s } => (stream, time_s),
        };
        // A restarted paced replay resumes at the wall clock: what was due while it was down is skipped.
        if pace.overdue(time_s) {
            report.skipped_on_resume += 1;
            continue;
        }
        let delay = pace.delay(time_s);
        if !delay.is_zero() && !ctl.sleep(delay) {
            report.stopped = true;
            return Ok(());
        }
        let Some(tally) = report.streams.get_mut(stream) else {
            return Err(Error::Ipc(format!(
                "{}: an item of stream {stream}, which it does not publish",
                report.source
            )));
        };
        producer.publish(ports, &item, stream, tally)?;
        tally.items += 1;
        bus.notify();
        bus.cleanup_dead_nodes_every(CLEANUP_EVERY);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tally_numbers_messages_and_counts_short_deliveries_of_the_watched_stream() {
        let mut main = Tally::new(2, "sample");
        assert_eq!(main.sequence(), 0);
        main.sent(2);
        main.sent(1);
        main.sent(3);
        assert_eq!((main.sequence(), main.messages, main.short_deliveries), (3, 3, 1));
        let mut other = Tally::new(0, "joint row");
        other.sent(0);
        assert_eq!((other.sequence(), other.short_deliveries), (1, 0));
    }

    #[test]
    fn the_shared_notes_of_a_statistics_line() {
        struct Line(u64, u64, u64, usize);
        impl std::fmt::Display for Line {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                write!(f, "{}", outcome(false))?;
                write_last_sequence(f, self.0)?;
                write_resumed(f, self.1, "rows")?;
                write_short_deliveries(f, self.2, "samples", self.3)
            }
        }
        assert_eq!(Line(0, 0, 0, 1).to_string(), "published");
        assert_eq!(
            Line(10, 2, 3, 1).to_string(),
            "published (last sequence 9); resumed after a restart, 2 rows skipped; WARNING: 3 samples reached \
             fewer than the 1 subscriber(s) present at the start"
        );
        assert_eq!(outcome(true), "stopped on request after");
        assert_eq!(
            (rate(0, Duration::from_secs(1)), rate(10, Duration::ZERO), rate(10, Duration::from_secs(2))),
            (0.0, 0.0, 5.0)
        );
    }
}
