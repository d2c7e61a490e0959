//! [`SocketCanSource`]: Xsens MTi CAN output read live from a SocketCAN interface (Linux, `source =
//! "socketcan"`).
//!
//! A reader thread owns a [`SocketCanReader`] (50 ms read timeout, so it notices a shutdown), stamps each
//! frame with the host monotonic clock right after the read, and hands records and error frames to the
//! service, which decodes them with the same [`CanDecoding`] as a candump log: one decoder for every CAN
//! source. [`socket_event`] is that thread's frame → event step, a pure function, and
//! [`SocketCanSource::from_events`] runs the whole source on events from elsewhere (tests: the frames of a
//! capture, without a CAN interface).
//!
//! Faults: a missing, down or non-CAN interface is an error at start-up naming it; error frames
//! (bus-off, controller problems, protocol violations, no ack) are counted by kind, never fatal (a bus-off
//! and the first error frame are also reported on stderr at once); the interface going down ends the run
//! with an error naming it. Unknown ids and frames whose length differs from the DBC are counted as for
//! candump logs. The bitrate is the interface's (`ip link`), not a setting of ours.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::thread::JoinHandle;
use std::time::Duration;

use kinefuse_msgs::monotonic_ns;
use kinefuse_pipeline::config::TimeBase;
use kinefuse_protocols::can::socket::{CanAnyFrame, SocketCanReader, SocketRead, classify};
use kinefuse_protocols::can::xsens::CanImuMapping;

use crate::Error;
use crate::can::{CanDecoding, CanNodeSpec, LiveEvent, LiveInput};
use crate::source::{Epoch, Next, Source};

/// Read timeout of the reader thread (it checks for shutdown this often).
const READ_TIMEOUT: Duration = Duration::from_millis(50);

/// The event the reader thread sends for what one read gave.
#[must_use]
pub fn frame_event(read: SocketRead) -> LiveEvent {
    match read {
        SocketRead::Frame(r) => LiveEvent::Record(r),
        SocketRead::BusError(e) => LiveEvent::BusError(e),
    }
}

/// The event of a socket frame read from `interface` at `time_us` (host monotonic µs): what the reader
/// thread sends for it; pure.
#[must_use]
pub fn socket_event(frame: &CanAnyFrame, interface: &str, time_us: u64) -> LiveEvent {
    frame_event(classify(frame, interface, time_us))
}

/// A live SocketCAN interface decoded by [`CanDecoding`]; see the module documentation.
pub struct SocketCanSource {
    interface: String,
    dec: CanDecoding,
    live: LiveInput,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl std::fmt::Debug for SocketCanSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SocketCanSource").field("interface", &self.interface).finish_non_exhaustive()
    }
}

impl SocketCanSource {
    /// Opens `interface` and starts reading; `dbc` is the DBC text (`None`: the shipped Xsens DBC), `mapping`
    /// the signal names (`None`: the Xsens names), `time_base` the clock of `time_s`.
    ///
    /// # Errors
    /// [`Error::Device`] naming the interface: it is missing, down or no CAN interface, the socket cannot be
    /// opened, the DBC does not parse or does not fit the mapping, a node is invalid.
    pub fn open(
        interface: &str,
        dbc: Option<&str>,
        mapping: Option<CanImuMapping>,
        nodes: &[CanNodeSpec],
        time_base: TimeBase,
    ) -> Result<Self, Error> {
        let err = |message: String| Error::Device { device: interface.to_string(), message };
        let dec = CanDecoding::new(interface, dbc, mapping, nodes, true, time_base).map_err(err)?;
        Self::with_decoding(interface, dec, nodes)
    }

    /// Opens `interface` decoded by `dec` (which must be live); `nodes` are `dec`'s, checked against the
    /// interface.
    ///
    /// # Errors
    /// As [`SocketCanSource::open`], for the interface and the nodes' `interface`.
    pub fn with_decoding(interface: &str, dec: CanDecoding, nodes: &[CanNodeSpec]) -> Result<Self, Error> {
        let err = |message: String| Error::Device { device: interface.to_string(), message };
        if let Some(n) = nodes.iter().find(|n| n.interface.as_deref().is_some_and(|i| i != interface)) {
            return Err(err(format!(
                "node {} has interface = {:?}, but this source reads {interface} only",
                n.imu,
                n.interface.as_deref().unwrap_or("")
            )));
        }
        if !dec.is_live() {
            return Err(err("the decoding of a SocketCAN source must be live".into()));
        }
        let reader = SocketCanReader::open(interface, READ_TIMEOUT).map_err(|e| err(e.to_string()))?;
        let (tx, rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let flag = Arc::clone(&stop);
        let thread = std::thread::Builder::new()
            .name(format!("socketcan-{interface}"))
            .spawn(move || read_socket(&reader, &tx, &flag))
            .map_err(|e| err(format!("cannot start the reader thread: {e}")))?;
        Ok(Self { live: LiveInput::new(interface, rx), interface: interface.into(), dec, stop, thread: Some(thread) })
    }

    /// The source on events from `rx` instead of a socket (e.g. [`socket_event`]s of recorded frames): the
    /// same decoding, stamping and counting; the stream ends when every sender is gone.
    ///
    /// # Errors
    /// As [`SocketCanSource::open`], without the interface checks.
    pub fn from_events(
        interface: &str,
        rx: Receiver<LiveEvent>,
        dbc: Option<&str>,
        mapping: Option<CanImuMapping>,
        nodes: &[CanNodeSpec],
        time_base: TimeBase,
    ) -> Result<Self, Error> {
        let err = |message: String| Error::Device { device: interface.to_string(), message };
        let dec = CanDecoding::new(interface, dbc, mapping, nodes, true, time_base).map_err(err)?;
        let stop = Arc::new(AtomicBool::new(false));
        Ok(Self { live: LiveInput::new(interface, rx), interface: interface.into(), dec, stop, thread: None })
    }
}

/// The reader thread: read, stamp, send; ends on shutdown or a read error.
fn read_socket(reader: &SocketCanReader, tx: &Sender<LiveEvent>, stop: &AtomicBool) {
    let now_us = || u64::try_from(monotonic_ns()).unwrap_or(0) / 1_000;
    while !stop.load(Ordering::Relaxed) {
        let ev = match reader.read(now_us) {
            Ok(None) => continue,
            Ok(Some(read)) => frame_event(read),
            Err(e) => {
                let _ = tx.send(LiveEvent::Failed(e.to_string()));
                return;
            }
        };
        if tx.send(ev).is_err() {
            return;
        }
    }
}

impl Source for SocketCanSource {
    fn describe(&self) -> String {
        format!("socketcan {} ({})", self.interface, self.dec.describe_nodes())
    }

    fn is_replay(&self) -> bool {
        false
    }

    fn sensor_count(&self) -> Option<usize> {
        Some(1)
    }

    fn next_epoch(&mut self, epoch: &mut Epoch) -> Result<Next, Error> {
        self.live.next_epoch(&mut self.dec, epoch)
    }

    fn summary(&self) -> Option<String> {
        let mut parts = self.dec.summary_parts();
        parts.push(format!("{} frames of no node", self.dec.unrouted()));
        parts.extend(self.live.summary_parts());
        Some(parts.join("; "))
    }
}

impl Drop for SocketCanSource {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
