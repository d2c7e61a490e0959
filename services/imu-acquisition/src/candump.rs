//! [`CandumpSource`]: Xsens MTi CAN output in the candump log format, either a log file replayed like a
//! recording or a live `candump -L` stream (standard input or a FIFO), decoded by [`CanDecoding`].
//!
//! **Replay** (a regular file, or `live = false`): every assembled sample becomes one [`Epoch`]:
//! `time_s` and `device_time_ns` are the device's SampleTimeFine (10 kHz ticks, unwrapped), `index` the
//! unwrapped GroupCounter (gaps are counted per node), and the pacing follows the log's receive times
//! ([`Epoch::replay_time_s`]), so `timing = "realtime"` replays the bus as it was recorded, several nodes
//! together.
//!
//! **Live** (`file = "-"`, a FIFO, or `live = true`): a reader thread reads the stream line by line and
//! stamps each frame with the host monotonic clock when its line has arrived (the stream's own timestamps
//! are not used); samples are published as they are assembled, with no pacing: the writer paces the
//! stream. `time_s` is the device clock (`time-base = "device"`) or host time through the node's clock
//! fit (`"host"`), as for the serial sources. When the writer closes the stream (end of file), the last
//! samples are published and the stream ends. Opening a FIFO waits for its writer (in the reader
//! thread: the service stays responsive meanwhile).

use std::io::BufRead;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{self, Sender};

use kinefuse_msgs::monotonic_ns;
use kinefuse_pipeline::config::TimeBase;
use kinefuse_protocols::DecodeStats;
use kinefuse_protocols::can::source::{CanSource, CanSourceError, CandumpReplay};
use kinefuse_protocols::can::xsens::CanImuMapping;

use crate::Error;
use crate::can::{CanDecoding, CanNodeSpec, LiveEvent, LiveInput};
use crate::source::{Epoch, Next, Source};

/// Where the log comes from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum CandumpInput {
    /// A file (or FIFO) path.
    Path(PathBuf),
    /// Standard input (`file = "-"`).
    Stdin,
}

impl CandumpInput {
    /// `-` is standard input, anything else a path.
    #[must_use]
    pub fn from_path(p: &Path) -> Self {
        if p == Path::new("-") { Self::Stdin } else { Self::Path(p.to_path_buf()) }
    }

    /// Read live by default: standard input, a FIFO or a character device (a regular file is replayed).
    ///
    /// # Errors
    /// The path cannot be inspected (it does not exist).
    pub fn is_stream(&self) -> std::io::Result<bool> {
        match self {
            Self::Stdin => Ok(true),
            Self::Path(p) => {
                let t = std::fs::metadata(p)?.file_type();
                #[cfg(unix)]
                {
                    use std::os::unix::fs::FileTypeExt as _;
                    Ok(t.is_fifo() || t.is_char_device())
                }
                #[cfg(not(unix))]
                Ok(!t.is_file())
            }
        }
    }

    fn display(&self) -> String {
        match self {
            Self::Path(p) => p.display().to_string(),
            Self::Stdin => "standard input".into(),
        }
    }

    fn path(&self) -> PathBuf {
        match self {
            Self::Path(p) => p.clone(),
            Self::Stdin => PathBuf::from("-"),
        }
    }

    fn open(&self) -> std::io::Result<Box<dyn BufRead + Send>> {
        Ok(match self {
            Self::Path(p) => Box::new(std::io::BufReader::new(std::fs::File::open(p)?)),
            Self::Stdin => Box::new(std::io::BufReader::new(std::io::stdin())),
        })
    }
}

enum Input {
    Replay { log: CandumpReplay<Box<dyn BufRead + Send>>, bad_lines: u64, last_bad_line: Option<String>, done: bool },
    Live(LiveInput),
}

/// A candump log or stream decoded by [`CanDecoding`]; see the module documentation.
pub struct CandumpSource {
    input_name: CandumpInput,
    dec: CanDecoding,
    input: Input,
}

impl std::fmt::Debug for CandumpSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CandumpSource").field("input", &self.input_name).finish_non_exhaustive()
    }
}

impl CandumpSource {
    /// Opens the log at `path` for replay; `dbc` is the DBC text (`None`: the shipped Xsens DBC), `mapping`
    /// the signal names (`None`: the Xsens names).
    ///
    /// # Errors
    /// [`Error::Recording`] when the log cannot be opened, the DBC does not parse or does not fit the
    /// mapping, a node's IMU name is invalid or no node is given.
    pub fn open(
        path: &Path,
        dbc: Option<&str>,
        mapping: Option<CanImuMapping>,
        nodes: &[CanNodeSpec],
    ) -> Result<Self, Error> {
        Self::open_input(&CandumpInput::Path(path.to_path_buf()), false, TimeBase::Device, dbc, mapping, nodes)
    }

    /// Opens `input` for replay (`live = false`) or as a live stream read by a thread (`live = true`, `time_s`
    /// on `time_base`).
    ///
    /// # Errors
    /// As [`CandumpSource::open`]; a live input's read errors come later from `next_epoch`.
    pub fn open_input(
        input: &CandumpInput,
        live: bool,
        time_base: TimeBase,
        dbc: Option<&str>,
        mapping: Option<CanImuMapping>,
        nodes: &[CanNodeSpec],
    ) -> Result<Self, Error> {
        let dec = CanDecoding::new(&input.display(), dbc, mapping, nodes, live, time_base)
            .map_err(|message| Error::Recording { path: input.path(), message })?;
        Self::with_decoding(input, dec)
    }

    /// `input` decoded by `dec`: replayed, or read live by a thread when `dec` is live.
    ///
    /// # Errors
    /// [`Error::Recording`] when the input cannot be opened (a live input's read errors come later from
    /// `next_epoch`).
    pub fn with_decoding(input: &CandumpInput, dec: CanDecoding) -> Result<Self, Error> {
        let err = |message: String| Error::Recording { path: input.path(), message };
        let input_state = if dec.is_live() {
            if let CandumpInput::Path(p) = input {
                std::fs::metadata(p).map_err(|e| err(format!("cannot open: {e}")))?;
            }
            let (tx, rx) = mpsc::channel();
            let reader = input.clone();
            std::thread::Builder::new()
                .name("candump-stream".into())
                .spawn(move || read_stream(&reader, &tx))
                .map_err(|e| err(format!("cannot start the reader thread: {e}")))?;
            Input::Live(LiveInput::new(&input.display(), rx))
        } else {
            let reader = input.open().map_err(|e| err(format!("cannot open: {e}")))?;
            Input::Replay { log: CandumpReplay::new(reader), bad_lines: 0, last_bad_line: None, done: false }
        };
        Ok(Self { input_name: input.clone(), dec, input: input_state })
    }

    /// The assembler statistics of each node (IMU name, counts; `counter_gaps` = missing GroupCounters).
    #[must_use]
    pub fn stats(&self) -> Vec<(String, DecodeStats)> {
        self.dec.stats()
    }

    /// Log lines that did not parse (replays).
    #[must_use]
    pub fn bad_lines(&self) -> u64 {
        match &self.input {
            Input::Replay { bad_lines, .. } => *bad_lines,
            Input::Live(_) => 0,
        }
    }

    /// Frames that belong to no configured node.
    #[must_use]
    pub fn unrouted(&self) -> u64 {
        self.dec.unrouted()
    }
}

/// The live reader thread: one record per line, stamped when the line has arrived; ends at the end of the
/// stream or on a read error. A reader blocked on a silent stream is left to the end of the process.
fn read_stream(input: &CandumpInput, tx: &Sender<LiveEvent>) {
    let reader = match input.open() {
        Ok(r) => r,
        Err(e) => {
            let _ = tx.send(LiveEvent::Failed(format!("cannot open: {e}")));
            return;
        }
    };
    let mut log = CandumpReplay::new(reader);
    loop {
        let ev = match log.next_record() {
            None => {
                let _ = tx.send(LiveEvent::Closed("end of stream (the writer closed it)".into()));
                return;
            }
            Some(Ok(mut rec)) => {
                rec.time_us = u64::try_from(monotonic_ns()).unwrap_or(0) / 1_000;
                LiveEvent::Record(rec)
            }
            Some(Err(CanSourceError::Parse(e))) => LiveEvent::BadLine(e.to_string()),
            Some(Err(e)) => {
                let _ = tx.send(LiveEvent::Failed(e.to_string()));
                return;
            }
        };
        if tx.send(ev).is_err() {
            return;
        }
    }
}

impl Source for CandumpSource {
    fn describe(&self) -> String {
        let kind = if matches!(self.input, Input::Live(_)) { "candump stream" } else { "candump" };
        format!("{kind} {} ({})", self.input_name.display(), self.dec.describe_nodes())
    }

    fn is_replay(&self) -> bool {
        matches!(self.input, Input::Replay { .. })
    }

    fn sensor_count(&self) -> Option<usize> {
        Some(1)
    }

    fn next_epoch(&mut self, epoch: &mut Epoch) -> Result<Next, Error> {
        let (log, bad_lines, last_bad_line, done) = match &mut self.input {
            Input::Live(live) => return live.next_epoch(&mut self.dec, epoch),
            Input::Replay { log, bad_lines, last_bad_line, done } => (log, bad_lines, last_bad_line, done),
        };
        loop {
            if self.dec.pop_into(epoch) {
                return Ok(Next::Epoch);
            }
            if *done {
                return Ok(Next::End);
            }
            match log.next_record() {
                None => {
                    self.dec.finish();
                    *done = true;
                }
                Some(Ok(rec)) => self.dec.push(rec),
                Some(Err(CanSourceError::Parse(e))) => {
                    *bad_lines += 1;
                    *last_bad_line = Some(e.to_string());
                }
                Some(Err(e)) => return Err(Error::Recording { path: self.input_name.path(), message: e.to_string() }),
            }
        }
    }

    fn summary(&self) -> Option<String> {
        let mut parts = self.dec.summary_parts();
        match &self.input {
            Input::Replay { bad_lines, last_bad_line, .. } => {
                parts.push(format!("{} frames of no node, {bad_lines} bad log lines", self.dec.unrouted()));
                if let Some(e) = last_bad_line {
                    parts.push(format!("last bad line: {e}"));
                }
            }
            Input::Live(live) => {
                parts.push(format!("{} frames of no node", self.dec.unrouted()));
                parts.extend(live.summary_parts());
            }
        }
        Some(parts.join("; "))
    }
}
