//! The peers' offers as this carrier knows them: per peer, the services it offers (hash → fingerprint of
//! the descriptor), and the descriptors fetched so far by (hash, fingerprint). An offer is listed once its
//! descriptor is here. Pure bookkeeping: the Zenoh side ([`super::discovery`]) feeds it.

use std::collections::BTreeMap;

use iceoryx2::service::service_hash::ServiceHash;
use iceoryx2_link_backend::service_description::ServiceDescriptor;
use iceoryx2_link_carrier::{Offer, PeerId};

/// A service hash and the fingerprint of its descriptor.
type Described = (ServiceHash, String);

/// What an arriving offer needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arrival {
    /// Listed now (its descriptor was known): the listing changed.
    Listed,
    /// The peer offered exactly this already: nothing changed.
    Repeated,
    /// Its descriptor is unknown: fetch it, then [`Offers::describe`]. The listing may have changed too
    /// (an offer of the service with other types was replaced).
    Unknown,
}

/// The peers' offers.
#[derive(Debug, Default)]
pub struct Offers {
    by_peer: BTreeMap<PeerId, BTreeMap<ServiceHash, String>>,
    descriptors: BTreeMap<Described, ServiceDescriptor>,
}

impl Offers {
    /// `peer` offers the service `hash` with the descriptor of `fingerprint` (replacing another
    /// fingerprint it offered the service with).
    pub fn offer(&mut self, peer: PeerId, hash: ServiceHash, fingerprint: String) -> Arrival {
        let known = self.descriptors.contains_key(&(hash, fingerprint.clone()));
        let old = self.by_peer.entry(peer).or_default().insert(hash, fingerprint.clone());
        match old {
            Some(old) if old == fingerprint => return Arrival::Repeated,
            Some(old) => self.forget_unoffered((hash, old)),
            None => {}
        }
        if known { Arrival::Listed } else { Arrival::Unknown }
    }

    /// `peer` withdrew that offer. True when a listed offer went.
    pub fn withdraw(&mut self, peer: &PeerId, hash: &ServiceHash, fingerprint: &str) -> bool {
        let Some(services) = self.by_peer.get_mut(peer) else { return false };
        if services.get(hash).map(String::as_str) != Some(fingerprint) {
            return false;
        }
        services.remove(hash);
        if services.is_empty() {
            self.by_peer.remove(peer);
        }
        let key = (*hash, fingerprint.to_string());
        let listed = self.descriptors.contains_key(&key);
        self.forget_unoffered(key);
        listed
    }

    /// The descriptor of (`hash`, `fingerprint`) arrived. True when an offer got listed by it (a
    /// descriptor nobody offers any more, or one known already, changes nothing).
    pub fn describe(&mut self, hash: ServiceHash, fingerprint: String, d: ServiceDescriptor) -> bool {
        let key = (hash, fingerprint);
        if self.descriptors.contains_key(&key) || !self.is_offered(&key) {
            return false;
        }
        self.descriptors.insert(key, d);
        true
    }

    /// Calls `f` once per listed offer of every peer.
    pub fn each(&self, f: &mut dyn FnMut(Offer)) {
        for (peer, services) in &self.by_peer {
            for (hash, fingerprint) in services {
                if let Some(d) = self.descriptors.get(&(*hash, fingerprint.clone())) {
                    f(Offer { peer: *peer, descriptor: d.clone() });
                }
            }
        }
    }

    /// Drops the descriptor of `key` when no peer offers it any more.
    fn forget_unoffered(&mut self, key: Described) {
        if !self.is_offered(&key) {
            self.descriptors.remove(&key);
        }
    }

    fn is_offered(&self, (hash, fingerprint): &Described) -> bool {
        self.by_peer.values().any(|s| s.get(hash) == Some(fingerprint))
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::carrier::testing::event_descriptor;

    fn listed(o: &Offers) -> Vec<(PeerId, String)> {
        let mut v = Vec::new();
        o.each(&mut |offer| v.push((offer.peer, offer.descriptor.name.as_str().to_string())));
        v
    }

    const A: PeerId = PeerId::new([1; PeerId::LENGTH]);
    const B: PeerId = PeerId::new([2; PeerId::LENGTH]);

    #[test]
    fn an_offer_is_listed_once_described_and_unlisted_when_withdrawn() {
        let d = event_descriptor("kinefuse/test/offers");
        let mut o = Offers::default();
        assert_eq!(o.offer(A, d.hash, "f1".into()), Arrival::Unknown);
        assert!(listed(&o).is_empty());
        assert!(o.describe(d.hash, "f1".into(), d.clone()));
        assert!(!o.describe(d.hash, "f1".into(), d.clone()), "a second reply changes nothing");
        assert_eq!(listed(&o), vec![(A, "kinefuse/test/offers".into())]);
        assert_eq!(o.offer(A, d.hash, "f1".into()), Arrival::Repeated);
        assert_eq!(o.offer(B, d.hash, "f1".into()), Arrival::Listed, "the descriptor is shared");
        assert!(o.withdraw(&A, &d.hash, "f1"));
        assert!(!o.withdraw(&A, &d.hash, "f1"), "withdrawn twice");
        assert_eq!(listed(&o), vec![(B, "kinefuse/test/offers".into())]);
        assert!(o.withdraw(&B, &d.hash, "f1"));
        assert!(o.descriptors.is_empty() && o.by_peer.is_empty(), "nothing offered, nothing kept");
    }

    #[test]
    fn unoffered_descriptors_and_stale_withdrawals_change_nothing() {
        let d = event_descriptor("kinefuse/test/stale");
        let mut o = Offers::default();
        assert!(!o.describe(d.hash, "f1".into(), d.clone()), "nobody offers it");
        assert_eq!(o.offer(A, d.hash, "f1".into()), Arrival::Unknown);
        assert!(!o.withdraw(&A, &d.hash, "f1"), "withdrawn before it was listed");
        assert_eq!(o.offer(A, d.hash, "f1".into()), Arrival::Unknown);
        assert_eq!(o.offer(A, d.hash, "f2".into()), Arrival::Unknown, "re-offered with other types");
        assert!(!o.withdraw(&A, &d.hash, "f1"), "the old fingerprint's withdrawal is stale");
        assert!(o.describe(d.hash, "f2".into(), d));
        assert_eq!(listed(&o).len(), 1);
    }
}
