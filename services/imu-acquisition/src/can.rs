//! The CAN decoding shared by every CAN source (a candump log, a live `candump -L` stream, a SocketCAN
//! interface): [`CanDecoding`] routes each [`CanRecord`] to its node, decodes it with the DBC through the
//! node's [`XsensCanAssembler`] and turns the assembled samples into [`Epoch`]s; [`LiveInput`] drives it from
//! a reader thread (records stamped on arrival, [`Next::Pending`] while the bus is quiet).
//!
//! A frame belongs to the node with the largest `id-base` not above its id (among the nodes of its
//! interface, when a node names one); its id minus that base is decoded with the DBC (default: the shipped
//! `config/can/xsens-mti.dbc`). Frames of no node and ids not in the DBC are counted and ignored; a frame
//! whose length differs from its DBC message is counted (and dropped when too short to decode). A node that
//! has received [`MISMATCH_AFTER`] frames without assembling a sample gets one warning on stderr: its ids do
//! not match the DBC (or its `id-base`).

use std::collections::{BTreeMap, VecDeque};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use kinefuse_msgs::Name;
use kinefuse_pipeline::config::TimeBase;
use kinefuse_protocols::can::CanRecord;
use kinefuse_protocols::can::dbc::DbcDecoder;
use kinefuse_protocols::can::xsens::{CanImuMapping, CanSample, XSENS_MTI_DBC, XsensCanAssembler};
use kinefuse_protocols::clock::{ClockFit, ClockFitConfig, DeviceClock, Unwrapper};

use crate::Error;
use crate::source::{Epoch, Next, Reading};

/// Frames a node may receive without a sample before the DBC-mismatch warning.
pub const MISMATCH_AFTER: u64 = 200;
/// Distinct unknown ids remembered for the summary.
const UNKNOWN_IDS_KEPT: usize = 8;
/// Longest [`LiveInput::next_epoch`] blocks before returning [`Next::Pending`].
const PENDING_AFTER: Duration = Duration::from_millis(100);

/// One device of a CAN source.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct CanNodeSpec {
    /// The IMU name of its samples.
    pub imu: String,
    /// Offset of its CAN ids from the DBC's.
    pub id_base: u32,
    /// Only frames of this interface (`None`: any).
    pub interface: Option<String>,
}

#[derive(Debug)]
struct NodeState {
    imu: Name,
    id_base: u32,
    interface: Option<String>,
    asm: XsensCanAssembler,
    clock: DeviceClock,
    counter: Unwrapper,
    fit: ClockFit,
    frames: u64,
    samples: u64,
    warned: bool,
}

/// Routing, DBC decoding and sample assembly of the records of one bus; see the module documentation.
#[derive(Debug)]
pub struct CanDecoding {
    label: String,
    dbc: DbcDecoder,
    nodes: Vec<NodeState>,
    queue: VecDeque<(usize, CanSample)>,
    unrouted: u64,
    unknown_ids: BTreeMap<u32, u64>,
    unknown_total: u64,
    live: bool,
    time_base: TimeBase,
}

impl CanDecoding {
    /// The decoding of `nodes` with `dbc` (DBC text; `None`: the shipped Xsens DBC) and `mapping` (`None`: the
    /// Xsens names). `label` (the file or interface) starts the warnings. `live`: the records are stamped with
    /// the host monotonic clock on arrival (µs) and `time_s` follows `time_base`; otherwise they are a
    /// recording, paced on their times, and `time_s` is the device clock.
    ///
    /// # Errors
    /// A message (the caller adds the place) when no node is given, a node's IMU name is invalid, the DBC
    /// does not parse or does not have what the mapping needs.
    pub fn new(
        label: &str,
        dbc: Option<&str>,
        mapping: Option<CanImuMapping>,
        nodes: &[CanNodeSpec],
        live: bool,
        time_base: TimeBase,
    ) -> Result<Self, String> {
        if nodes.is_empty() {
            return Err("no CAN node configured (nodes = [{ imu = \"…\", id-base = 0 }])".into());
        }
        let dbc = DbcDecoder::parse(dbc.unwrap_or(XSENS_MTI_DBC)).map_err(|e| format!("DBC: {e}"))?;
        let mapping = mapping.unwrap_or_default();
        mapping.check_dbc(&dbc).map_err(|e| e.to_string())?;
        let mut states = Vec::with_capacity(nodes.len());
        for (i, n) in nodes.iter().enumerate() {
            let imu = Name::new(&n.imu)
                .filter(|x| *x != Name::EMPTY)
                .ok_or_else(|| format!("IMU name `{}` is empty or too long", n.imu))?;
            let m = CanImuMapping { sensor: i as u32, ..mapping.clone() };
            states.push(NodeState {
                imu,
                id_base: n.id_base,
                interface: n.interface.clone(),
                asm: XsensCanAssembler::new(dbc.clone(), m),
                clock: DeviceClock::new(),
                counter: Unwrapper::u16(),
                fit: ClockFit::new(ClockFitConfig::default()),
                frames: 0,
                samples: 0,
                warned: false,
            });
        }
        Ok(Self {
            label: label.to_string(),
            dbc,
            nodes: states,
            queue: VecDeque::new(),
            unrouted: 0,
            unknown_ids: BTreeMap::new(),
            unknown_total: 0,
            live,
            time_base,
        })
    }

    /// True when the records are stamped on arrival (a live source).
    #[must_use]
    pub fn is_live(&self) -> bool {
        self.live
    }

    /// The nodes as `imu @ 0xbase`, for descriptions.
    #[must_use]
    pub fn describe_nodes(&self) -> String {
        let nodes: Vec<String> = self.nodes.iter().map(|n| format!("{} @ {:#x}", n.imu.as_str(), n.id_base)).collect();
        nodes.join(", ")
    }

    /// The assembler statistics of each node (IMU name, counts).
    #[must_use]
    pub fn stats(&self) -> Vec<(String, kinefuse_protocols::DecodeStats)> {
        self.nodes.iter().map(|n| (n.imu.as_str().to_string(), n.asm.stats())).collect()
    }

    /// Frames that belong to no configured node.
    #[must_use]
    pub fn unrouted(&self) -> u64 {
        self.unrouted
    }

    /// The node of a record: the largest `id_base` ≤ id among the nodes of its interface.
    fn route(&self, rec: &CanRecord) -> Option<usize> {
        self.nodes
            .iter()
            .enumerate()
            .filter(|(_, n)| n.id_base <= rec.frame.id && n.interface.as_ref().is_none_or(|i| *i == rec.interface))
            .max_by_key(|(_, n)| n.id_base)
            .map(|(i, _)| i)
    }

    /// Decodes one record (it may complete the node's previous sample).
    pub fn push(&mut self, mut rec: CanRecord) {
        let Some(i) = self.route(&rec) else {
            self.unrouted += 1;
            return;
        };
        let bus_id = rec.frame.id;
        rec.frame.id -= self.nodes[i].id_base;
        if !rec.frame.rtr && self.dbc.message(rec.frame.id, rec.frame.extended).is_none() {
            self.unknown_total += 1;
            if self.unknown_ids.len() < UNKNOWN_IDS_KEPT || self.unknown_ids.contains_key(&bus_id) {
                *self.unknown_ids.entry(bus_id).or_insert(0) += 1;
            }
        }
        let n = &mut self.nodes[i];
        n.frames += 1;
        if let Some(s) = n.asm.push(&rec) {
            self.queue.push_back((i, s));
        }
        self.warn_if_mismatched(i);
    }

    /// One warning per node that has [`MISMATCH_AFTER`] frames and no sample.
    fn warn_if_mismatched(&mut self, i: usize) {
        let n = &self.nodes[i];
        if n.warned || n.frames < MISMATCH_AFTER || n.asm.stats().frames > 0 {
            return;
        }
        let ids = self.unknown_ids_text();
        let n = &self.nodes[i];
        tracing::warn!(
            "{}: node {} @ {:#x}: {} frames and no sample: its frames do not match the \
             DBC (sample-start-id, signals) or its id-base{}",
            self.label,
            n.imu.as_str(),
            n.id_base,
            n.frames,
            if ids.is_empty() { String::new() } else { format!("; ids not in the DBC: {ids}") }
        );
        self.nodes[i].warned = true;
    }

    /// Emits the last sample of every node (end of the input), in time order.
    pub fn finish(&mut self) {
        let mut last: Vec<(usize, CanSample)> =
            self.nodes.iter_mut().enumerate().filter_map(|(i, n)| n.asm.finish().map(|s| (i, s))).collect();
        last.sort_by_key(|(_, s)| s.host_time_us);
        self.queue.extend(last);
    }

    /// Fills `epoch` with the oldest assembled sample; false when none is waiting.
    pub fn pop_into(&mut self, epoch: &mut Epoch) -> bool {
        let Some((node, s)) = self.queue.pop_front() else { return false };
        let n = &mut self.nodes[node];
        let host_ns = s.host_time_us.saturating_mul(1_000);
        let device_ns = match s.frame.device_time {
            Some(t) => {
                let d = n.clock.device_ns(t);
                if self.live {
                    n.fit.push(d, host_ns);
                }
                d
            }
            None => host_ns,
        };
        epoch.index = match s.frame.counter {
            Some(c) => n.counter.unwrap(c),
            None => n.samples,
        };
        n.samples += 1;
        epoch.time_s = match (self.live, self.time_base) {
            (true, TimeBase::Host) => n.fit.host_ns(device_ns).unwrap_or(host_ns as f64) * 1e-9,
            _ => device_ns as f64 * 1e-9,
        };
        epoch.device_time_ns = i64::try_from(device_ns).unwrap_or(i64::MAX);
        if self.live {
            epoch.host_receive_ns = Some(i64::try_from(host_ns).unwrap_or(i64::MAX));
            epoch.replay_time_s = None;
        } else {
            epoch.host_receive_ns = None;
            epoch.replay_time_s = Some(s.host_time_us as f64 * 1e-6);
        }
        epoch.readings.clear();
        epoch.readings.push(Reading::new(
            n.imu,
            s.frame.gyro_radps.unwrap_or([f64::NAN; 3]),
            s.frame.specific_force_mps2.unwrap_or([f64::NAN; 3]),
        ));
        true
    }

    fn unknown_ids_text(&self) -> String {
        let ids: Vec<String> = self.unknown_ids.iter().map(|(id, n)| format!("0x{id:03X} ×{n}")).collect();
        let more = if self.unknown_ids.len() >= UNKNOWN_IDS_KEPT { ", …" } else { "" };
        format!("{}{more}", ids.join(", "))
    }

    /// The summary: per node its samples and counts, then the frames of no node and the unknown ids.
    #[must_use]
    pub fn summary_parts(&self) -> Vec<String> {
        let mut parts: Vec<String> = self
            .nodes
            .iter()
            .map(|n| {
                let mut s = format!("{} @ {:#x}: {} samples; {}", n.imu.as_str(), n.id_base, n.samples, n.asm.stats());
                if self.live {
                    s.push_str(&format!("; clock drift {:+.1} ppm", (n.fit.slope() - 1.0) * 1e6));
                }
                if let (k @ 1.., last) = n.asm.length_mismatches() {
                    s.push_str(&format!("; {k} frames of another length than the DBC (last: {})", last.unwrap_or("")));
                }
                if let Some(e) = n.asm.last_error() {
                    s.push_str(&format!("; last error: {e}"));
                }
                s
            })
            .collect();
        if self.unknown_total > 0 {
            parts.push(format!("{} frames with ids not in the DBC ({})", self.unknown_total, self.unknown_ids_text()));
        }
        parts
    }
}

/// What a reader thread sends.
#[derive(Debug)]
pub enum LiveEvent {
    /// A frame, `time_us` = host monotonic µs at its arrival.
    Record(CanRecord),
    /// A line of a stream that is no candump record (the error names the line).
    BadLine(String),
    /// An error frame of the interface.
    #[cfg(target_os = "linux")]
    BusError(kinefuse_protocols::can::socket::BusErrorFrame),
    /// The input ended normally (the writer closed the stream).
    Closed(String),
    /// Reading failed: the run ends with this error.
    Failed(String),
}

/// Error frames of an interface, by kind.
#[derive(Debug, Default)]
struct BusErrors {
    frames: u64,
    bus_off: u64,
    restarted: u64,
    controller: u64,
    protocol: u64,
    no_ack: u64,
    last: Option<String>,
}

/// The receiving end of a reader thread; see the module documentation.
#[derive(Debug)]
pub struct LiveInput {
    label: String,
    rx: Receiver<LiveEvent>,
    closed: Option<String>,
    bad_lines: u64,
    last_bad_line: Option<String>,
    bus: BusErrors,
}

impl LiveInput {
    /// Events from `rx`; `label` (the stream or interface) names the input in warnings and errors.
    #[must_use]
    pub fn new(label: &str, rx: Receiver<LiveEvent>) -> Self {
        Self {
            label: label.to_string(),
            rx,
            closed: None,
            bad_lines: 0,
            last_bad_line: None,
            bus: BusErrors::default(),
        }
    }

    /// The next epoch of `dec`, waiting at most 100 ms for events (then [`Next::Pending`]).
    ///
    /// # Errors
    /// [`Error::Device`] naming the input when the reader failed.
    pub fn next_epoch(&mut self, dec: &mut CanDecoding, epoch: &mut Epoch) -> Result<Next, Error> {
        let deadline = Instant::now() + PENDING_AFTER;
        loop {
            if dec.pop_into(epoch) {
                return Ok(Next::Epoch);
            }
            if self.closed.is_some() {
                return Ok(Next::End);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(ev) => self.on_event(ev, dec)?,
                Err(RecvTimeoutError::Timeout) => return Ok(Next::Pending),
                Err(RecvTimeoutError::Disconnected) => self.close(dec, "reader stopped".into()),
            }
        }
    }

    fn close(&mut self, dec: &mut CanDecoding, reason: String) {
        dec.finish();
        self.closed = Some(reason);
    }

    fn on_event(&mut self, ev: LiveEvent, dec: &mut CanDecoding) -> Result<(), Error> {
        match ev {
            LiveEvent::Record(r) => dec.push(r),
            LiveEvent::BadLine(e) => {
                self.bad_lines += 1;
                self.last_bad_line = Some(e);
            }
            #[cfg(target_os = "linux")]
            LiveEvent::BusError(e) => self.on_bus_error(&e),
            LiveEvent::Closed(reason) => self.close(dec, reason),
            LiveEvent::Failed(message) => return Err(Error::Device { device: self.label.clone(), message }),
        }
        Ok(())
    }

    #[cfg(target_os = "linux")]
    fn on_bus_error(&mut self, e: &kinefuse_protocols::can::socket::BusErrorFrame) {
        let b = &mut self.bus;
        b.frames += 1;
        b.bus_off += u64::from(e.is_bus_off());
        b.restarted += u64::from(e.is_restarted());
        b.controller += u64::from(e.is_controller());
        b.protocol += u64::from(e.is_protocol());
        b.no_ack += u64::from(e.is_no_ack());
        b.last = Some(e.description.clone());
        if e.is_bus_off() {
            tracing::warn!(
                "{}: bus-off ({}): the controller receives nothing until it restarts \
                 (`ip link set {} type can restart-ms 100`, or down and up); error frames so far: {}",
                self.label,
                e.description,
                self.label,
                b.frames
            );
        } else if e.is_restarted() {
            tracing::info!(
                "{}: the controller restarted ({}): frames flow again; error frames so far: {}",
                self.label,
                e.description,
                b.frames
            );
        } else if b.frames == 1 {
            tracing::warn!(
                "{}: error frame ({}); further ones are counted in the run summary",
                self.label,
                e.description
            );
        }
    }

    /// The input's own counts: bad lines, error frames and why it closed.
    #[must_use]
    pub fn summary_parts(&self) -> Vec<String> {
        let mut parts = Vec::new();
        if self.bad_lines > 0 {
            let last = self.last_bad_line.as_deref().unwrap_or("");
            parts.push(format!("{} bad lines (last: {last})", self.bad_lines));
        }
        let b = &self.bus;
        if b.frames > 0 {
            parts.push(format!(
                "{} error frames (bus-off {}, restarted {}, controller {}, protocol {}, no-ack {}; last: {})",
                b.frames,
                b.bus_off,
                b.restarted,
                b.controller,
                b.protocol,
                b.no_ack,
                b.last.as_deref().unwrap_or("")
            ));
        }
        if let Some(r) = &self.closed {
            parts.push(format!("closed: {r}"));
        }
        parts
    }
}
