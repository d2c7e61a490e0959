//! [`CandumpSource`]: a candump log (`candump -l`) of Xsens MTi CAN output replayed as a [`Source`].
//!
//! Each configured node (one MTi, one IMU name) has its own [`XsensCanAssembler`]: a frame goes to the
//! node with the largest `id-base` not above its id (and the node's `interface`, when one is given), and
//! its id minus that base is decoded with the DBC (default: the shipped `config/can/xsens-mti.dbc`).
//! Frames of no node, ids not in the DBC and log lines that do not parse are counted, never fatal.
//!
//! Every assembled sample becomes one [`Epoch`] with one [`Reading`]: `time_s` and `device_time_ns`
//! are the device's SampleTimeFine (10 kHz ticks, unwrapped), `index` the unwrapped GroupCounter (gaps
//! are counted per node), and the pacing follows the log's receive times ([`Epoch::replay_time_s`]), so
//! `timing = "realtime"` replays the bus as it was recorded, several nodes together.

use std::collections::VecDeque;
use std::io::BufReader;
use std::path::{Path, PathBuf};

use kinefuse_msgs::Name;
use kinefuse_protocols::DecodeStats;
use kinefuse_protocols::can::CanRecord;
use kinefuse_protocols::can::dbc::DbcDecoder;
use kinefuse_protocols::can::source::{CanSource, CanSourceError, CandumpReplay};
use kinefuse_protocols::can::xsens::{CanImuMapping, CanSample, XSENS_MTI_DBC, XsensCanAssembler};
use kinefuse_protocols::clock::{DeviceClock, Unwrapper};

use crate::Error;
use crate::source::{Epoch, Next, Reading, Source};

/// One device of a [`CandumpSource`].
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
    samples: u64,
}

/// A candump log replayed through the Xsens CAN assembler; see the module documentation.
#[derive(Debug)]
pub struct CandumpSource {
    path: PathBuf,
    replay: CandumpReplay<BufReader<std::fs::File>>,
    nodes: Vec<NodeState>,
    queue: VecDeque<(usize, CanSample)>,
    done: bool,
    bad_lines: u64,
    last_bad_line: Option<String>,
    unrouted: u64,
}

impl CandumpSource {
    /// Opens the log at `path`; `dbc` is the DBC text (`None`: the shipped Xsens DBC), `mapping` the
    /// signal names (`None`: the Xsens names).
    ///
    /// # Errors
    /// [`Error::Recording`] when the log cannot be opened, the DBC does not parse, a node's IMU name is
    /// invalid or no node is given.
    pub fn open(
        path: &Path,
        dbc: Option<&str>,
        mapping: Option<CanImuMapping>,
        nodes: &[CanNodeSpec],
    ) -> Result<Self, Error> {
        let err = |message: String| Error::Recording { path: path.to_path_buf(), message };
        if nodes.is_empty() {
            return Err(err("no CAN node configured (nodes = [{ imu = \"…\", id-base = 0 }])".into()));
        }
        let dbc = DbcDecoder::parse(dbc.unwrap_or(XSENS_MTI_DBC)).map_err(|e| err(format!("DBC: {e}")))?;
        let mapping = mapping.unwrap_or_default();
        let mut states = Vec::with_capacity(nodes.len());
        for (i, n) in nodes.iter().enumerate() {
            let imu = Name::new(&n.imu)
                .filter(|x| *x != Name::EMPTY)
                .ok_or_else(|| err(format!("IMU name `{}` is empty or too long", n.imu)))?;
            let m = CanImuMapping { sensor: i as u32, ..mapping.clone() };
            states.push(NodeState {
                imu,
                id_base: n.id_base,
                interface: n.interface.clone(),
                asm: XsensCanAssembler::new(dbc.clone(), m),
                clock: DeviceClock::new(),
                counter: Unwrapper::u16(),
                samples: 0,
            });
        }
        let file = std::fs::File::open(path).map_err(|e| err(format!("cannot open: {e}")))?;
        Ok(Self {
            path: path.to_path_buf(),
            replay: CandumpReplay::new(BufReader::new(file)),
            nodes: states,
            queue: VecDeque::new(),
            done: false,
            bad_lines: 0,
            last_bad_line: None,
            unrouted: 0,
        })
    }

    /// The assembler statistics of each node (IMU name, counts; `counter_gaps` = missing GroupCounters).
    #[must_use]
    pub fn stats(&self) -> Vec<(String, DecodeStats)> {
        self.nodes.iter().map(|n| (n.imu.as_str().to_string(), n.asm.stats())).collect()
    }

    /// Log lines that did not parse.
    #[must_use]
    pub fn bad_lines(&self) -> u64 {
        self.bad_lines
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

    fn on_record(&mut self, mut rec: CanRecord) {
        let Some(i) = self.route(&rec) else {
            self.unrouted += 1;
            return;
        };
        rec.frame.id -= self.nodes[i].id_base;
        if let Some(s) = self.nodes[i].asm.push(&rec) {
            self.queue.push_back((i, s));
        }
    }

    fn finish(&mut self) {
        let mut last: Vec<(usize, CanSample)> =
            self.nodes.iter_mut().enumerate().filter_map(|(i, n)| n.asm.finish().map(|s| (i, s))).collect();
        last.sort_by_key(|(_, s)| s.host_time_us);
        self.queue.extend(last);
        self.done = true;
    }

    fn fill(&mut self, node: usize, s: CanSample, epoch: &mut Epoch) {
        let n = &mut self.nodes[node];
        let device_ns = match s.frame.device_time {
            Some(t) => n.clock.device_ns(t),
            None => s.host_time_us.saturating_mul(1_000),
        };
        epoch.index = match s.frame.counter {
            Some(c) => n.counter.unwrap(c),
            None => n.samples,
        };
        n.samples += 1;
        epoch.time_s = device_ns as f64 * 1e-9;
        epoch.device_time_ns = i64::try_from(device_ns).unwrap_or(i64::MAX);
        epoch.host_receive_ns = None;
        epoch.replay_time_s = Some(s.host_time_us as f64 * 1e-6);
        epoch.readings.clear();
        epoch.readings.push(Reading::new(
            n.imu,
            s.frame.gyro_radps.unwrap_or([f64::NAN; 3]),
            s.frame.specific_force_mps2.unwrap_or([f64::NAN; 3]),
        ));
    }
}

impl Source for CandumpSource {
    fn describe(&self) -> String {
        let nodes: Vec<String> = self.nodes.iter().map(|n| format!("{} @ {:#x}", n.imu.as_str(), n.id_base)).collect();
        format!("candump {} ({})", self.path.display(), nodes.join(", "))
    }

    fn is_replay(&self) -> bool {
        true
    }

    fn sensor_count(&self) -> Option<usize> {
        Some(1)
    }

    fn next_epoch(&mut self, epoch: &mut Epoch) -> Result<Next, Error> {
        loop {
            if let Some((node, s)) = self.queue.pop_front() {
                self.fill(node, s, epoch);
                return Ok(Next::Epoch);
            }
            if self.done {
                return Ok(Next::End);
            }
            match self.replay.next_record() {
                None => self.finish(),
                Some(Ok(rec)) => self.on_record(rec),
                Some(Err(CanSourceError::Parse(e))) => {
                    self.bad_lines += 1;
                    self.last_bad_line = Some(e.to_string());
                }
                Some(Err(e)) => {
                    return Err(Error::Recording { path: self.path.clone(), message: e.to_string() });
                }
            }
        }
    }

    fn summary(&self) -> Option<String> {
        let mut parts: Vec<String> = self
            .nodes
            .iter()
            .map(|n| {
                let mut s = format!("{} @ {:#x}: {} samples; {}", n.imu.as_str(), n.id_base, n.samples, n.asm.stats());
                if let Some(e) = n.asm.last_error() {
                    s.push_str(&format!("; last error: {e}"));
                }
                s
            })
            .collect();
        parts.push(format!("{} frames of no node, {} bad log lines", self.unrouted, self.bad_lines));
        if let Some(e) = &self.last_bad_line {
            parts.push(format!("last bad line: {e}"));
        }
        Some(parts.join("; "))
    }
}
