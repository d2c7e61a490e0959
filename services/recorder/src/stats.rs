//! Per-topic bookkeeping of a recording: counts, time span and sequence gaps (`recorder.json`).

use std::collections::{BTreeMap, HashMap};

use serde::Serialize;

/// Sequence jumps seen on a topic (per publisher: a topic with several publishers is tracked per publisher).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct GapStats {
    /// Number of jumps (`sequence > previous + 1`).
    pub jumps: u64,
    /// Sequence numbers missing in all.
    pub missing: u64,
    /// First missing sequence number.
    pub first_missing: Option<u64>,
    /// Last missing sequence number.
    pub last_missing: Option<u64>,
}

/// What the producer announced at its end of stream.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct EndOfStream {
    /// Sequence number of the last sample sent.
    pub last_sequence: u64,
    /// Samples sent in all.
    pub count: u64,
}

/// One topic of the recording.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct TopicStats {
    /// The iceoryx2 service (`<prefix>/<topic>`).
    pub service: String,
    /// Written to the MCAP log (a topic can be subscribed only to watch for end-of-stream events).
    pub recorded: bool,
    /// Messages received.
    pub count: u64,
    /// Publishers seen.
    pub publishers: usize,
    /// Message time (`time_s`) of the first message, s.
    pub first_time_s: Option<f64>,
    /// Message time of the last message, s.
    pub last_time_s: Option<f64>,
    /// Host receive time (`CLOCK_MONOTONIC`) of the first message, ns.
    pub first_receive_ns: Option<i64>,
    /// Host receive time of the last message, ns.
    pub last_receive_ns: Option<i64>,
    /// Sequence number of the first message.
    pub first_sequence: Option<u64>,
    /// Sequence number of the last message.
    pub last_sequence: Option<u64>,
    /// Sequence gaps between received messages.
    pub gaps: GapStats,
    /// Messages whose sequence number did not increase (repeat, reorder or publisher restart).
    pub non_increasing: u64,
    /// Sequence numbers before the first received one (`first_sequence` when the publisher counts from 0:
    /// samples sent before the recorder attached, or lost).
    pub missing_at_start: u64,
    /// The producer's end-of-stream event, if received.
    pub end_of_stream: Option<EndOfStream>,
    /// Samples the end-of-stream event announces after the last one received (single publisher only).
    pub missing_at_end: Option<u64>,
}

impl TopicStats {
    /// Counts a message (`time_s = None` for unstamped ones).
    pub(crate) fn message(&mut self, time_s: Option<f64>, receive_ns: i64) {
        self.count += 1;
        if let Some(t) = time_s {
            self.first_time_s.get_or_insert(t);
            self.last_time_s = Some(t);
        }
        self.first_receive_ns.get_or_insert(receive_ns);
        self.last_receive_ns = Some(receive_ns);
    }

    /// Applies the producer's end-of-stream event.
    pub(crate) fn end_of_stream(&mut self, last_sequence: u64, count: u64) {
        self.end_of_stream = Some(EndOfStream { last_sequence, count });
        self.missing_at_end = match (self.publishers, self.last_sequence) {
            (0, _) => Some(count),
            (1, Some(last)) if count > 0 => Some(last_sequence.saturating_sub(last)),
            (1, _) => Some(0),
            _ => None,
        };
    }
}

/// Last sequence number per publisher of each topic.
#[derive(Debug, Default)]
pub(crate) struct SequenceTracker {
    last: HashMap<u128, u64>,
}

impl SequenceTracker {
    /// Records `sequence` from `publisher` into `stats`.
    pub(crate) fn observe(&mut self, publisher: u128, sequence: u64, stats: &mut TopicStats) {
        match self.last.insert(publisher, sequence) {
            // A new publisher continuing the topic's numbering took the stream over (the tunnel of a split
            // pipeline, restarted, re-publishes it under a new port): what it skipped is a gap.
            None if stats.last_sequence.is_some_and(|last| sequence > last) => {
                stats.publishers = self.last.len();
                let last = stats.last_sequence.unwrap_or_default();
                gap(&mut stats.gaps, last, sequence);
            }
            None => {
                stats.publishers = self.last.len();
                stats.missing_at_start += sequence;
            }
            Some(prev) if sequence > prev.saturating_add(1) => gap(&mut stats.gaps, prev, sequence),
            Some(prev) if sequence <= prev => stats.non_increasing += 1,
            Some(_) => {}
        }
        stats.first_sequence.get_or_insert(sequence);
        stats.last_sequence = Some(sequence);
    }
}

/// Counts the sequence numbers strictly between `prev` and `next` as one gap (none when adjacent).
fn gap(g: &mut GapStats, prev: u64, next: u64) {
    if next > prev.saturating_add(1) {
        g.jumps += 1;
        g.missing += next - prev - 1;
        g.first_missing.get_or_insert(prev + 1);
        g.last_missing = Some(next - 1);
    }
}

/// Per-topic statistics keyed by topic name.
pub type TopicMap = BTreeMap<String, TopicStats>;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_per_publisher() {
        let mut t = SequenceTracker::default();
        let mut s = TopicStats::default();
        for q in [0, 1, 2, 5, 6, 9] {
            t.observe(1, q, &mut s);
        }
        // A second publisher counting from 0 is not a gap of the first.
        for q in [0, 1] {
            t.observe(2, q, &mut s);
        }
        t.observe(1, 9, &mut s);
        assert_eq!(s.gaps, GapStats { jumps: 2, missing: 4, first_missing: Some(3), last_missing: Some(8) });
        assert_eq!(s.non_increasing, 1);
        assert_eq!(s.publishers, 2);
        assert_eq!(s.missing_at_start, 0);
    }

    #[test]
    fn a_publisher_taking_the_stream_over_continues_it() {
        let mut t = SequenceTracker::default();
        let mut s = TopicStats::default();
        for q in [0, 1, 2] {
            t.observe(1, q, &mut s);
        }
        // A restarted tunnel's new port re-publishes the same stream from 6 on: 3..=5 are a gap, not
        // missing at the start.
        for q in [6, 7] {
            t.observe(2, q, &mut s);
        }
        assert_eq!(s.gaps, GapStats { jumps: 1, missing: 3, first_missing: Some(3), last_missing: Some(5) });
        assert_eq!((s.missing_at_start, s.publishers), (0, 2));
    }

    #[test]
    fn start_and_end_losses() {
        let mut t = SequenceTracker::default();
        let mut s = TopicStats::default();
        t.observe(7, 3, &mut s);
        t.observe(7, 4, &mut s);
        s.end_of_stream(6, 7);
        assert_eq!(s.missing_at_start, 3);
        assert_eq!(s.missing_at_end, Some(2));
        assert_eq!(s.gaps, GapStats::default());
        let mut empty = TopicStats::default();
        empty.end_of_stream(9, 10);
        assert_eq!(empty.missing_at_end, Some(10));
    }
}
