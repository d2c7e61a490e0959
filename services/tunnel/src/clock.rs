//! The clock probe between the hosts' tunnels, on the tunnel's own Zenoh session: every
//! `probe-interval-s` a tunnel sends a ping stamped `t1` with the pipeline clock ([`kinefuse_msgs::monotonic_ns`]);
//! every other tunnel answers at once from Zenoh's receive callback with the ping's stamp, its own receive
//! stamp `t2` and send stamp `t3`; the pinger stamps the pong's arrival `t4`. As in NTP, the peer's clock
//! minus ours is `((t2 − t1) + (t3 − t4)) / 2` and the round trip `(t4 − t1) − (t3 − t2)`; of the last
//! [`WINDOW`] probes the one with the shortest round trip is the estimate (its error is at most half its
//! round trip).

use std::collections::{BTreeMap, VecDeque};
use std::sync::{Arc, Mutex};

use kinefuse_msgs::monotonic_ns;
use zenoh::Wait as _;
use zenoh::sample::Locality;

/// Probes kept per peer.
pub const WINDOW: usize = 8;

const PING: u8 = 1;
const PONG: u8 = 2;

/// One probe message: a ping (`t2 = t3 = 0`) or its pong.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Probe {
    /// [`PING`] or [`PONG`].
    kind: u8,
    /// The pinging host.
    origin: String,
    /// The answering host (empty in a ping).
    responder: String,
    /// Ping send, pong receive and pong send stamps, ns.
    t: [i64; 3],
}

impl Probe {
    fn encode(&self) -> Vec<u8> {
        let mut b = vec![self.kind];
        for t in self.t {
            b.extend_from_slice(&t.to_le_bytes());
        }
        for s in [&self.origin, &self.responder] {
            b.push(s.len().min(255) as u8);
            b.extend_from_slice(&s.as_bytes()[..s.len().min(255)]);
        }
        b
    }

    fn decode(b: &[u8]) -> Option<Self> {
        let (&kind, rest) = b.split_first()?;
        let mut t = [0i64; 3];
        for (k, v) in t.iter_mut().enumerate() {
            *v = i64::from_le_bytes(rest.get(8 * k..8 * k + 8)?.try_into().ok()?);
        }
        let mut rest = rest.get(24..)?;
        let mut names = [String::new(), String::new()];
        for n in &mut names {
            let (&len, tail) = rest.split_first()?;
            *n = String::from_utf8(tail.get(..len as usize)?.to_vec()).ok()?;
            rest = &tail[len as usize..];
        }
        let [origin, responder] = names;
        Some(Self { kind, origin, responder, t })
    }
}

/// The clock of one peer relative to ours.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeerClock {
    /// Peer clock minus ours, ns (of the probe with the shortest round trip in the window).
    pub offset_ns: i64,
    /// That probe's round trip, ns (the offset is within ± half of it).
    pub rtt_ns: i64,
    /// Probes answered in all.
    pub answered: u64,
}

/// Offset and round trip of one exchange.
#[must_use]
pub fn exchange(t1: i64, t2: i64, t3: i64, t4: i64) -> (i64, i64) {
    (((t2 - t1) + (t3 - t4)) / 2, (t4 - t1) - (t3 - t2))
}

#[derive(Debug, Default)]
struct PeerWindow {
    recent: VecDeque<(i64, i64)>,
    answered: u64,
}

impl PeerWindow {
    fn add(&mut self, offset: i64, rtt: i64) {
        if self.recent.len() == WINDOW {
            self.recent.pop_front();
        }
        self.recent.push_back((offset, rtt));
        self.answered += 1;
    }

    fn estimate(&self) -> Option<PeerClock> {
        let &(offset_ns, rtt_ns) = self.recent.iter().min_by_key(|(_, rtt)| *rtt)?;
        Some(PeerClock { offset_ns, rtt_ns, answered: self.answered })
    }
}

type Peers = Arc<Mutex<BTreeMap<String, PeerWindow>>>;

/// The running probe: answers the other tunnels' pings and measures theirs.
pub struct ClockProbe {
    session: zenoh::Session,
    key: String,
    host: String,
    peers: Peers,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl std::fmt::Debug for ClockProbe {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClockProbe").field("key", &self.key).field("host", &self.host).finish_non_exhaustive()
    }
}

/// The Zenoh key of a pipeline's clock probe (`kinefuse/clock/<prefix>`, characters Zenoh reserves
/// replaced by `_`).
#[must_use]
pub fn probe_key(prefix: &str) -> String {
    let clean: Vec<String> = prefix
        .split('/')
        .filter(|c| !c.is_empty())
        .map(|c| c.chars().map(|ch| if "*$?#".contains(ch) { '_' } else { ch }).collect())
        .collect();
    format!("kinefuse/clock/{}", clean.join("/"))
}

impl ClockProbe {
    /// Starts answering pings on `session` as `host` of the pipeline `prefix`.
    pub fn start(session: &zenoh::Session, prefix: &str, host: &str) -> Result<Self, String> {
        let key = probe_key(prefix);
        let peers: Peers = Arc::default();
        let (s, k, h, p) = (session.clone(), key.clone(), host.to_string(), Arc::clone(&peers));
        let subscriber = session
            .declare_subscriber(&key)
            .allowed_origin(Locality::Remote)
            .callback(move |sample| on_probe(&s, &k, &h, &p, &sample.payload().to_bytes()))
            .wait()
            .map_err(|e| format!("clock probe subscriber on {key}: {e}"))?;
        Ok(Self { session: session.clone(), key, host: host.to_string(), peers, _subscriber: subscriber })
    }

    /// Sends one ping.
    pub fn ping(&self) {
        let p = Probe { kind: PING, origin: self.host.clone(), responder: String::new(), t: [monotonic_ns(), 0, 0] };
        let _ = self.session.put(&self.key, p.encode()).allowed_destination(Locality::Remote).wait();
    }

    /// The current estimate per answering peer.
    #[must_use]
    pub fn peers(&self) -> BTreeMap<String, PeerClock> {
        let peers = self.peers.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        peers.iter().filter_map(|(h, w)| Some((h.clone(), w.estimate()?))).collect()
    }
}

/// Zenoh's receive callback: answer a ping at once, record a pong to one of ours.
fn on_probe(session: &zenoh::Session, key: &str, host: &str, peers: &Peers, bytes: &[u8]) {
    let received = monotonic_ns();
    let Some(p) = Probe::decode(bytes) else { return };
    match p.kind {
        PING if p.origin != host => {
            let pong = Probe {
                kind: PONG,
                origin: p.origin,
                responder: host.to_string(),
                t: [p.t[0], received, monotonic_ns()],
            };
            let _ = session.put(key, pong.encode()).allowed_destination(Locality::Remote).wait();
        }
        PONG if p.origin == host && !p.responder.is_empty() => {
            let (offset, rtt) = exchange(p.t[0], p.t[1], p.t[2], received);
            let mut peers = peers.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            peers.entry(p.responder).or_default().add(offset, rtt);
        }
        _ => {}
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn probes_round_trip_and_garbage_is_ignored() {
        let p = Probe { kind: PONG, origin: "rig".into(), responder: "desk".into(), t: [1, -2, i64::MAX] };
        assert_eq!(Probe::decode(&p.encode()), Some(p.clone()));
        let bytes = p.encode();
        for n in 0..bytes.len() {
            assert_eq!(Probe::decode(&bytes[..n]), None, "truncated to {n}");
        }
    }

    #[test]
    fn offset_and_round_trip_as_ntp() {
        // Symmetric 3 ns each way, 1 ns in the peer, whose clock is 5 ns ahead.
        let (offset, rtt) = exchange(100, 100 + 3 + 5, 100 + 3 + 5 + 1, 100 + 3 + 1 + 3);
        assert_eq!((offset, rtt), (5, 6));
        // 8 out, 1 in the peer, 2 back: the asymmetry shows as half its difference.
        assert_eq!(exchange(100, 108, 109, 111), (3, 10));
    }

    #[test]
    fn the_shortest_round_trip_of_the_window_wins() {
        let mut w = PeerWindow::default();
        for (o, r) in [(900, 50_000), (20, 400), (-300, 9_000)] {
            w.add(o, r);
        }
        assert_eq!(w.estimate(), Some(PeerClock { offset_ns: 20, rtt_ns: 400, answered: 3 }));
        for _ in 0..WINDOW {
            w.add(7, 1_000);
        }
        assert_eq!(w.estimate().unwrap().offset_ns, 7, "old probes leave the window");
    }

    #[test]
    fn keys_avoid_zenoh_wildcards() {
        assert_eq!(probe_key("kinefuse/kuka*"), "kinefuse/clock/kinefuse/kuka_");
        assert_eq!(probe_key("/a//b/"), "kinefuse/clock/a/b");
    }
}
