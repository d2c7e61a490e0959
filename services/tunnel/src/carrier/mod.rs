//! The tunnel's own carrier: iceoryx2's link-carrier contract ([`iceoryx2_link_carrier::Carrier`],
//! [`Channel`](iceoryx2_link_carrier::Channel), [`Reactive`]) on the tunnel's Zenoh session, built with
//! Zenoh's TCP transport only.
//!
//! * **Offers.** This side offers a service with a liveliness token whose key names this peer, the
//!   service hash and the fingerprint of its descriptor ([`keys`]); the descriptor itself is answered to
//!   the peers' queries ([`discovery::serve`]). Tokens go by themselves when the session closes, so a
//!   host that dies withdraws its offers. A token's put and delete reach the peers in the order made.
//! * **Discovery** of the peers' offers: [`discovery::Watch`].
//! * **Frames**: one Zenoh key per service and descriptor ([`channel`]); received frames wait in a
//!   bounded [`inbox`] of `receive_buffer` frames per channel, whose drops are counted ([`Drops`]).
//!
//! Only peers running this carrier understand each other (the keys are this crate's own).

mod channel;
mod descriptor;
mod discovery;
mod inbox;
mod keys;
mod offers;
#[cfg(test)]
mod testing;
#[cfg(test)]
mod tests;

use std::collections::BTreeMap;
use std::sync::{Arc, PoisonError};

use iceoryx2::service::service_hash::ServiceHash;
use iceoryx2_bb_elementary::generation::Generation;
use iceoryx2_link_backend::service_description::ServiceDescriptor;
use iceoryx2_link_backend::{Reactive, WakeHandle};
use iceoryx2_link_carrier::{Announcement, Carrier, Offer, PeerId};
use zenoh::Wait as _;
use zenoh::liveliness::LivelinessToken;

pub use channel::FrameChannel;
pub use inbox::Drops;

use inbox::{Inbox, SharedWake};

/// The receive buffer of a channel unless configured, frames (4096 IMU samples: 4 s at 1 kHz).
pub const DEFAULT_RECEIVE_BUFFER: usize = 4096;

/// What the carrier could not do; the message names the Zenoh key or the service.
#[derive(Debug, thiserror::Error)]
pub enum CarrierError {
    /// Zenoh refused a declaration or a put.
    #[error("Zenoh: {0}")]
    Zenoh(String),
    /// A service descriptor could not be encoded.
    #[error("the descriptor of {0}")]
    Encoding(String),
}

/// The carrier over one Zenoh session.
pub struct TunnelCarrier {
    session: zenoh::Session,
    me: PeerId,
    receive_buffer: usize,
    served: discovery::Served,
    tokens: BTreeMap<ServiceHash, LivelinessToken>,
    watch: Arc<discovery::Watch>,
    _watching: zenoh::pubsub::Subscriber<()>,
    _serving: zenoh::query::Queryable<()>,
    drops: Arc<Drops>,
    wake: SharedWake,
}

impl std::fmt::Debug for TunnelCarrier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TunnelCarrier")
            .field("me", &self.me)
            .field("receive_buffer", &self.receive_buffer)
            .field("offered", &self.tokens.len())
            .finish_non_exhaustive()
    }
}

impl TunnelCarrier {
    /// A carrier on `session` whose channels buffer up to `receive_buffer` received frames each.
    pub fn open(session: zenoh::Session, receive_buffer: usize) -> Result<Self, CarrierError> {
        let me = PeerId::new(session.zid().to_le_bytes());
        let wake = SharedWake::default();
        let served = discovery::Served::default();
        let serving = discovery::serve(&session, me, Arc::clone(&served))?;
        let watch = discovery::Watch::new(session.clone(), me, Arc::clone(&wake));
        let watching = discovery::Watch::subscribe(&watch)?;
        Ok(Self {
            session,
            me,
            receive_buffer: receive_buffer.max(1),
            served,
            tokens: BTreeMap::new(),
            watch,
            _watching: watching,
            _serving: serving,
            drops: Arc::default(),
            wake,
        })
    }

    /// This carrier's id among the peers (its Zenoh session id).
    #[must_use]
    pub fn id(&self) -> PeerId {
        self.me
    }

    /// The frames the receive buffers dropped, shared (it stays readable once the carrier moved into
    /// the link).
    #[must_use]
    pub fn drops(&self) -> Arc<Drops> {
        Arc::clone(&self.drops)
    }

    /// Serves the descriptor, then declares the token (a peer seeing the token can fetch at once).
    fn offer(&mut self, d: &ServiceDescriptor) -> Result<(), CarrierError> {
        let encoded = descriptor::encode(d).map_err(|e| CarrierError::Encoding(format!("{}: {e}", d.name)))?;
        let key = keys::offer(&self.me, &d.hash, &encoded.fingerprint);
        self.tokens.remove(&d.hash);
        self.served.lock().unwrap_or_else(PoisonError::into_inner).insert(d.hash, encoded);
        let token = self
            .session
            .liveliness()
            .declare_token(key.clone())
            .wait()
            .map_err(|e| CarrierError::Zenoh(format!("liveliness token {key}: {e}")))?;
        self.tokens.insert(d.hash, token);
        Ok(())
    }

    /// Drops the token, then stops serving the descriptor.
    fn withdraw(&mut self, hash: &ServiceHash) {
        self.tokens.remove(hash);
        self.served.lock().unwrap_or_else(PoisonError::into_inner).remove(hash);
    }
}

impl Carrier for TunnelCarrier {
    type AnnouncementError = CarrierError;
    type ListError = std::convert::Infallible;
    type ChannelError = CarrierError;
    type Channel = FrameChannel;

    fn announce(&mut self, announcement: Announcement) -> Result<(), CarrierError> {
        match announcement {
            Announcement::Offered { descriptor } => self.offer(&descriptor),
            Announcement::Withdrawn { hash } => {
                self.withdraw(&hash);
                Ok(())
            }
        }
    }

    fn generation(&self) -> Generation {
        self.watch.generation()
    }

    fn offers(&self, callback: &mut dyn FnMut(Offer)) -> Result<(), Self::ListError> {
        self.watch.each(callback);
        Ok(())
    }

    fn open_channel(&mut self, d: &ServiceDescriptor) -> Result<FrameChannel, CarrierError> {
        let encoded = descriptor::encode(d).map_err(|e| CarrierError::Encoding(format!("{}: {e}", d.name)))?;
        let inbox = Inbox::new(self.receive_buffer, Arc::clone(&self.drops), Arc::clone(&self.wake));
        FrameChannel::open(&self.session, keys::frames(&d.hash, &encoded.fingerprint), inbox)
    }
}

impl Reactive for TunnelCarrier {
    fn attach(&mut self, wake: WakeHandle) {
        let _ = self.wake.set(wake);
    }
}
