//! Discovery over Zenoh, both directions.
//!
//! * **The peers' offers** ([`Watch`]): a liveliness subscriber on every offer key (with history, so the
//!   offers made before this carrier started arrive too). A new offer whose descriptor is unknown is
//!   fetched with one query to the offering peer; a token that goes (withdrawn, or the peer's session
//!   closed) unlists the offer. Every change moves the generation and wakes the tunnel.
//! * **This side's descriptors** ([`serve`]): one queryable answering the peers' queries for the
//!   descriptors this carrier currently offers.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};

use iceoryx2::service::service_hash::ServiceHash;
use iceoryx2_bb_elementary::generation::Generation;
use iceoryx2_link_carrier::{Offer, PeerId};
use zenoh::Wait as _;
use zenoh::query::{Query, Queryable};
use zenoh::sample::{Sample, SampleKind};

use super::descriptor::{self, Encoded};
use super::inbox::SharedWake;
use super::offers::{Arrival, Offers};
use super::{CarrierError, keys};

/// The peers' offers, kept current from Zenoh's callbacks.
pub struct Watch {
    session: zenoh::Session,
    me: PeerId,
    offers: Mutex<Offers>,
    generation: AtomicU64,
    wake: SharedWake,
}

impl Watch {
    /// An empty watch (feed it with [`Watch::on_token`]).
    pub fn new(session: zenoh::Session, me: PeerId, wake: SharedWake) -> Arc<Self> {
        Arc::new(Self { session, me, offers: Mutex::default(), generation: AtomicU64::new(0), wake })
    }

    /// Subscribes `watch` to every peer's offer tokens.
    pub fn subscribe(watch: &Arc<Self>) -> Result<zenoh::pubsub::Subscriber<()>, CarrierError> {
        let w = Arc::clone(watch);
        watch
            .session
            .liveliness()
            .declare_subscriber(keys::any_offer())
            .history(true)
            .callback(move |sample| w.on_token(&sample))
            .wait()
            .map_err(|e| CarrierError::Zenoh(format!("liveliness subscriber on {}: {e}", keys::any_offer())))
    }

    /// The generation of the listing: moves on every change.
    pub fn generation(&self) -> Generation {
        Generation::At(self.generation.load(Ordering::Acquire))
    }

    /// Calls `f` once per listed offer.
    pub fn each(&self, f: &mut dyn FnMut(Offer)) {
        self.offers().each(f);
    }

    /// An offer token appeared or went.
    fn on_token(self: &Arc<Self>, sample: &Sample) {
        let Some((peer, hash, fingerprint)) = keys::parse("offer", sample.key_expr().as_str()) else {
            tracing::debug!("carrier: ignoring the liveliness key {}", sample.key_expr());
            return;
        };
        if peer == self.me {
            return;
        }
        // (changed the listing, fetch the descriptor); the table's lock is released before any query.
        let (changed, fetch) = match sample.kind() {
            SampleKind::Put => match self.offers().offer(peer, hash, fingerprint.clone()) {
                Arrival::Listed => (true, false),
                Arrival::Repeated => (false, false),
                Arrival::Unknown => (true, true),
            },
            SampleKind::Delete => (self.offers().withdraw(&peer, &hash, &fingerprint), false),
        };
        if changed {
            self.changed();
        }
        if fetch {
            self.fetch(peer, hash, fingerprint);
        }
    }

    /// Asks `peer` for the descriptor; the reply is recorded as it arrives.
    fn fetch(self: &Arc<Self>, peer: PeerId, hash: ServiceHash, fingerprint: String) {
        let key = keys::describe(&peer, &hash, &fingerprint);
        let w = Arc::clone(self);
        let asked = self
            .session
            .get(key.clone())
            .callback(move |reply| match reply.result() {
                Ok(sample) => w.on_descriptor(hash, &fingerprint, &sample.payload().to_bytes()),
                Err(e) => tracing::warn!("carrier: no descriptor from peer {peer}: {e:?}"),
            })
            .wait();
        if let Err(e) = asked {
            tracing::warn!("carrier: cannot query {key}: {e}");
        }
    }

    /// A descriptor arrived for (`hash`, `fingerprint`).
    fn on_descriptor(&self, hash: ServiceHash, fingerprint: &str, bytes: &[u8]) {
        let Some(d) = descriptor::decode(bytes, fingerprint) else {
            tracing::warn!("carrier: a descriptor reply does not match its fingerprint {fingerprint}: ignored");
            return;
        };
        if self.offers().describe(hash, fingerprint.to_string(), d) {
            self.changed();
        }
    }

    fn changed(&self) {
        self.generation.fetch_add(1, Ordering::AcqRel);
        if let Some(wake) = self.wake.get() {
            wake.signal();
        }
    }

    fn offers(&self) -> MutexGuard<'_, Offers> {
        self.offers.lock().unwrap_or_else(PoisonError::into_inner)
    }
}

/// This carrier's current offers, encoded, by service hash.
pub type Served = Arc<Mutex<BTreeMap<ServiceHash, Encoded>>>;

/// Answers the peers' descriptor queries to `me` from `served`.
pub fn serve(session: &zenoh::Session, me: PeerId, served: Served) -> Result<Queryable<()>, CarrierError> {
    let key = keys::any_describe(&me);
    session
        .declare_queryable(key.clone())
        .callback(move |query| answer(&query, &served))
        .wait()
        .map_err(|e| CarrierError::Zenoh(format!("queryable on {key}: {e}")))
}

/// Replies to one query with the descriptor it names, if this side offers it.
fn answer(query: &Query, served: &Served) {
    let Some((_, hash, fingerprint)) = keys::parse("describe", query.key_expr().as_str()) else { return };
    let bytes = {
        let served = served.lock().unwrap_or_else(PoisonError::into_inner);
        match served.get(&hash) {
            Some(e) if e.fingerprint == fingerprint => e.bytes.clone(),
            _ => return,
        }
    };
    if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
        tracing::warn!("carrier: cannot answer {}: {e}", query.key_expr());
    }
}
