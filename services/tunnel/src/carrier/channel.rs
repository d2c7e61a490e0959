//! One service's frames over Zenoh: a publisher and a subscriber on the service's frames key, both
//! restricted to other sessions (a host never receives its own frames). Frames are sent reliably and with
//! blocking congestion control: a slow peer slows the sender down (TCP's back pressure) instead of Zenoh
//! dropping frames in its transmit queue. What arrives waits in the channel's [`Inbox`].

use std::sync::Arc;

use iceoryx2_link_carrier::{Channel, Frame};
use zenoh::Wait as _;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Locality;

use super::CarrierError;
use super::inbox::Inbox;

/// The frames of one service.
pub struct FrameChannel {
    key: String,
    publisher: Publisher<'static>,
    _subscriber: Subscriber<()>,
    inbox: Arc<Inbox>,
}

impl std::fmt::Debug for FrameChannel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameChannel").field("key", &self.key).finish_non_exhaustive()
    }
}

impl FrameChannel {
    /// Joins the frames on `key`, queueing what arrives in `inbox`.
    pub(super) fn open(session: &zenoh::Session, key: String, inbox: Inbox) -> Result<Self, CarrierError> {
        let zenoh_error = |what: &str, e: zenoh::Error| CarrierError::Zenoh(format!("{what} on {key}: {e}"));
        let publisher = session
            .declare_publisher(key.clone())
            .allowed_destination(Locality::Remote)
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(|e| zenoh_error("publisher", e))?;
        let inbox = Arc::new(inbox);
        let queue = Arc::clone(&inbox);
        let subscriber = session
            .declare_subscriber(key.clone())
            .allowed_origin(Locality::Remote)
            .callback(move |sample| queue.push(sample.payload().clone()))
            .wait()
            .map_err(|e| zenoh_error("subscriber", e))?;
        Ok(Self { key, publisher, _subscriber: subscriber, inbox })
    }
}

impl Channel for FrameChannel {
    type Error = CarrierError;

    fn send(&mut self, frame: Frame<'_>) -> Result<(), CarrierError> {
        self.publisher
            .put(frame.to_bytes())
            .wait()
            .map_err(|e| CarrierError::Zenoh(format!("put on {}: {e}", self.key)))
    }

    fn receive<R>(&mut self, on_frame: impl FnOnce(&[u8]) -> R) -> Result<Option<R>, CarrierError> {
        Ok(self.inbox.pop().map(|bytes| on_frame(&bytes.to_bytes())))
    }
}
