//! A channel's receive buffer: frames Zenoh delivered (on its own threads) waiting for the tunnel's
//! thread, at most `capacity` of them. A frame arriving at a full buffer is dropped and counted in the
//! carrier's [`Drops`], never lost silently; every arrival signals the tunnel's wake.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock, PoisonError};

use iceoryx2_link_backend::WakeHandle;
use zenoh::bytes::ZBytes;

/// Frames dropped by the receive buffers of one carrier, all channels together.
#[derive(Debug, Default)]
pub struct Drops {
    total: AtomicU64,
    reported: AtomicU64,
}

impl Drops {
    /// Frames dropped since the carrier was opened.
    pub fn total(&self) -> u64 {
        self.total.load(Ordering::Relaxed)
    }

    /// Frames dropped since the last call (the first call: since the carrier was opened).
    pub fn since_last_report(&self) -> u64 {
        let total = self.total();
        total - self.reported.swap(total, Ordering::Relaxed)
    }

    fn add_one(&self) {
        self.total.fetch_add(1, Ordering::Relaxed);
    }
}

/// The wake the tunnel attaches, shared by the carrier and its channels (unset until attached).
pub type SharedWake = Arc<OnceLock<WakeHandle>>;

/// One channel's receive buffer.
pub struct Inbox {
    frames: Mutex<VecDeque<ZBytes>>,
    capacity: usize,
    drops: Arc<Drops>,
    wake: SharedWake,
}

impl Inbox {
    /// An empty buffer of `capacity` frames (at least one).
    pub fn new(capacity: usize, drops: Arc<Drops>, wake: SharedWake) -> Self {
        let capacity = capacity.max(1);
        Self { frames: Mutex::new(VecDeque::with_capacity(capacity.min(1024))), capacity, drops, wake }
    }

    /// Queues a frame, or counts it dropped when the buffer is full; wakes the tunnel either way.
    pub fn push(&self, frame: ZBytes) {
        {
            let mut frames = self.frames.lock().unwrap_or_else(PoisonError::into_inner);
            if frames.len() < self.capacity {
                frames.push_back(frame);
            } else {
                self.drops.add_one();
            }
        }
        if let Some(wake) = self.wake.get() {
            wake.signal();
        }
    }

    /// The oldest frame queued, if any.
    pub fn pop(&self) -> Option<ZBytes> {
        self.frames.lock().unwrap_or_else(PoisonError::into_inner).pop_front()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_buffer_counts_what_it_drops_and_keeps_the_oldest() {
        let drops = Arc::new(Drops::default());
        let inbox = Inbox::new(2, drops.clone(), SharedWake::default());
        for b in 0u8..5 {
            inbox.push(ZBytes::from(vec![b]));
        }
        assert_eq!(drops.total(), 3);
        assert_eq!(drops.since_last_report(), 3);
        assert_eq!(drops.since_last_report(), 0, "reported once");
        let got: Vec<Vec<u8>> = std::iter::from_fn(|| inbox.pop()).map(|z| z.to_bytes().to_vec()).collect();
        assert_eq!(got, vec![vec![0], vec![1]]);
        inbox.push(ZBytes::from(vec![9]));
        assert_eq!(drops.total(), 3, "room again after popping");
    }
}
