//! [`SerialSource`]: live IMUs on serial ports, one IMU per port, speaking one of three protocols
//! ([`SerialProtocol`]): Xsens Xbus MTData2 (`source = "xbus"`, also known as [`XbusSerialSource`]),
//! VectorNav binary output (`source = "vectornav"`) or text lines (`source = "text"`).
//!
//! One reader thread per port reads with a short timeout and stamps `CLOCK_MONOTONIC` right after each
//! `read()`; the bytes go to the port's streaming decoder (garbage, bad checksums and bad lines cost only
//! the bytes or the line concerned). Every decoded sample with acceleration and/or angular rate becomes
//! one [`Epoch`] with one [`Reading`] in SI units (Xsens FreeAcceleration is never used; a missing
//! channel is NaN and flagged invalid).
//!
//! Times: the protocol's device time, unwrapped ([`DeviceClock`]), is the device time and `time_s` is
//! that device time in seconds, used directly: Xbus SampleTimeFine (10 kHz ticks, u32 wrap), VectorNav
//! TimeStartup (ns), text: the configured time column (`micros`/`millis` u32 wrap, or seconds). A sample
//! without a device time (a text format without a time column, a VectorNav output without
//! TimeStartup) uses the host receive time of its bytes instead. Each device has its own clock, so with
//! several ports the `time_s` of different IMUs are only as aligned as the devices' clocks (synchronise
//! them in hardware, or use `host_receive_ns`). A [`ClockFit`] of host against device time is kept per
//! port and its drift is reported in the summary.
//!
//! `epoch.index` is the unwrapped Xbus PacketCounter when present, otherwise the port's sample count.

use std::io::Read;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use kinefuse_msgs::{Name, monotonic_ns};
pub use kinefuse_pipeline::config::TimeBase;
use kinefuse_protocols::clock::{ClockFit, ClockFitConfig, DeviceClock, Unwrapper};
use kinefuse_protocols::text::{TextConfig, TextDecoder};
use kinefuse_protocols::vectornav::VnDecoder;
use kinefuse_protocols::xbus::{self, Handshake, XbusDecoder, xdi};
use kinefuse_protocols::{DecodeStats, ImuFrame};
use serialport::SerialPort;

use crate::Error;
use crate::source::{Epoch, Next, Reading, Source};

/// Read timeout of the port threads (they check for shutdown this often).
const READ_TIMEOUT: Duration = Duration::from_millis(50);
/// Longest [`SerialSource::next_epoch`] blocks before returning [`Next::Pending`].
const PENDING_AFTER: Duration = Duration::from_millis(100);

/// One port to open.
#[derive(Clone, Debug, PartialEq)]
pub struct PortSpec {
    /// The device path, e.g. `/dev/ttyUSB0`.
    pub path: String,
    /// The IMU name of the samples read from it.
    pub imu: String,
    /// Baud rate.
    pub baud: u32,
}

/// The wire protocol of the ports of a [`SerialSource`].
#[derive(Clone, Debug, PartialEq)]
pub enum SerialProtocol {
    /// Xsens Xbus MTData2.
    Xbus,
    /// VectorNav binary output (Common group: TimeStartup, AngularRate, Accel).
    Vectornav,
    /// Text lines in this format.
    Text(TextConfig),
}

impl SerialProtocol {
    /// The config's `source` name (`xbus`, `vectornav`, `text`).
    #[must_use]
    pub fn name(&self) -> &'static str {
        match self {
            SerialProtocol::Xbus => "xbus",
            SerialProtocol::Vectornav => "vectornav",
            SerialProtocol::Text(_) => "text",
        }
    }

    fn decoder(&self, sensor: u32) -> Decoder {
        match self {
            SerialProtocol::Xbus => Decoder::Xbus(XbusDecoder::new(sensor)),
            SerialProtocol::Vectornav => Decoder::Vectornav(VnDecoder::new(sensor)),
            SerialProtocol::Text(cfg) => Decoder::Text(TextDecoder::new(TextConfig { sensor, ..cfg.clone() })),
        }
    }
}

/// One port's streaming decoder.
#[derive(Debug)]
enum Decoder {
    Xbus(XbusDecoder),
    Vectornav(VnDecoder),
    Text(TextDecoder),
}

impl Decoder {
    fn push(&mut self, bytes: &[u8]) {
        match self {
            Decoder::Xbus(d) => d.push(bytes),
            Decoder::Vectornav(d) => d.push(bytes),
            Decoder::Text(d) => d.push(bytes),
        }
    }

    fn finish(&mut self) {
        match self {
            Decoder::Xbus(d) => d.finish(),
            Decoder::Vectornav(d) => d.finish(),
            Decoder::Text(d) => d.finish(),
        }
    }

    fn next_frame(&mut self) -> Option<ImuFrame> {
        match self {
            Decoder::Xbus(d) => d.next_frame(),
            Decoder::Vectornav(d) => d.next(),
            Decoder::Text(d) => d.next(),
        }
    }

    fn stats(&self) -> DecodeStats {
        match self {
            Decoder::Xbus(d) => d.stats(),
            Decoder::Vectornav(d) => d.stats(),
            Decoder::Text(d) => d.stats(),
        }
    }

    fn last_error(&self) -> Option<String> {
        match self {
            Decoder::Text(d) => d.last_error().map(ToString::to_string),
            _ => None,
        }
    }
}

/// What a port thread sends.
enum Chunk {
    Data { port: usize, bytes: Vec<u8>, host_ns: i64 },
    Closed { port: usize, reason: String },
    Failed { port: usize, message: String },
}

/// Per-port decoding state.
struct PortState {
    path: String,
    imu: Name,
    decoder: Decoder,
    clock: DeviceClock,
    counter: Unwrapper,
    fit: ClockFit,
    samples: u64,
    without_imu_data: u64,
    closed: Option<String>,
}

/// A decoded sample waiting to be handed out.
struct Pending {
    port: usize,
    frame: ImuFrame,
    host_ns: i64,
}

/// A [`Source`] reading IMUs on serial ports; see the module documentation.
pub struct SerialSource {
    protocol: &'static str,
    time_base: TimeBase,
    ports: Vec<PortState>,
    rx: Receiver<Chunk>,
    queue: std::collections::VecDeque<Pending>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
}

/// The Xbus serial source (`source = "xbus"`): a [`SerialSource`] whose [`SerialSource::open`] and
/// [`SerialSource::from_ports`] speak [`SerialProtocol::Xbus`].
pub type XbusSerialSource = SerialSource;

impl std::fmt::Debug for SerialSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialSource").field("ports", &self.describe()).finish_non_exhaustive()
    }
}

/// The outputs the start-up handshake requests: PacketCounter, SampleTimeFine, Acceleration and
/// RateOfTurn (f32) at `rate_hz` (the two time items at 0xFFFF, "with every message").
#[must_use]
pub fn handshake_outputs(rate_hz: u16) -> [(u16, u16); 4] {
    [
        (xdi::PACKET_COUNTER, 0xFFFF),
        (xdi::SAMPLE_TIME_FINE, 0xFFFF),
        (xdi::ACCELERATION, rate_hz),
        (xdi::RATE_OF_TURN, rate_hz),
    ]
}

impl SerialSource {
    /// Opens every port (8N1, no flow control) for Xsens Xbus. With `configure = Some(rate_hz)`, runs the
    /// Xbus configuration handshake on each port first.
    ///
    /// # Errors
    /// [`Error::Device`] naming the port when it cannot be opened or the handshake fails;
    /// [`Error::Device`] too for an IMU name that is empty or too long.
    pub fn open(ports: &[PortSpec], configure: Option<u16>) -> Result<Self, Error> {
        Self::open_ports(ports, &SerialProtocol::Xbus, configure)
    }

    /// Opens every port (8N1, no flow control) for `protocol` (no handshake: the devices must already
    /// stream).
    ///
    /// # Errors
    /// As [`SerialSource::open`].
    pub fn open_protocol(ports: &[PortSpec], protocol: &SerialProtocol) -> Result<Self, Error> {
        Self::open_ports(ports, protocol, None)
    }

    fn open_ports(ports: &[PortSpec], protocol: &SerialProtocol, configure: Option<u16>) -> Result<Self, Error> {
        let mut opened = Vec::with_capacity(ports.len());
        for p in ports {
            let dev = |message: String| Error::Device { device: p.path.clone(), message };
            let mut port = serialport::new(&p.path, p.baud)
                .data_bits(serialport::DataBits::Eight)
                .parity(serialport::Parity::None)
                .stop_bits(serialport::StopBits::One)
                .flow_control(serialport::FlowControl::None)
                .timeout(READ_TIMEOUT)
                .open()
                .map_err(|e| dev(format!("cannot open at {} baud: {e}", p.baud)))?;
            if let Some(rate) = configure {
                let hs = Handshake::configure(&handshake_outputs(rate), 500, 3);
                xbus::run_handshake(&mut port, hs).map_err(|e| dev(format!("configuration handshake: {e}")))?;
            }
            opened.push((p.path.clone(), p.imu.clone(), port));
        }
        Self::from_ports_with(opened, protocol)
    }

    /// An Xbus source over ports already open (their read timeout should be short, ≤ 100 ms), each with
    /// its description and IMU name.
    ///
    /// # Errors
    /// [`Error::Device`] for an invalid IMU name, or when no port is given.
    pub fn from_ports(ports: Vec<(String, String, Box<dyn SerialPort>)>) -> Result<Self, Error> {
        Self::from_ports_with(ports, &SerialProtocol::Xbus)
    }

    /// [`SerialSource::from_ports`] for any protocol.
    ///
    /// # Errors
    /// As [`SerialSource::from_ports`].
    pub fn from_ports_with(
        ports: Vec<(String, String, Box<dyn SerialPort>)>,
        protocol: &SerialProtocol,
    ) -> Result<Self, Error> {
        if ports.is_empty() {
            return Err(Error::Device { device: protocol.name().into(), message: "no serial port configured".into() });
        }
        let (tx, rx) = mpsc::channel();
        let stop = Arc::new(AtomicBool::new(false));
        let mut states = Vec::with_capacity(ports.len());
        let mut threads = Vec::with_capacity(ports.len());
        for (i, (path, imu, port)) in ports.into_iter().enumerate() {
            let name = Name::new(&imu).filter(|n| *n != Name::EMPTY).ok_or_else(|| Error::Device {
                device: path.clone(),
                message: format!("IMU name `{imu}` is empty or too long"),
            })?;
            states.push(PortState {
                path: path.clone(),
                imu: name,
                decoder: protocol.decoder(i as u32),
                clock: DeviceClock::new(),
                counter: Unwrapper::u16(),
                fit: ClockFit::new(ClockFitConfig::default()),
                samples: 0,
                without_imu_data: 0,
                closed: None,
            });
            let (tx, stop) = (tx.clone(), Arc::clone(&stop));
            let t = std::thread::Builder::new()
                .name(format!("{}-{i}", protocol.name()))
                .spawn(move || read_port(i, port, &tx, &stop))
                .map_err(|e| Error::Device { device: path, message: format!("cannot start reader thread: {e}") })?;
            threads.push(t);
        }
        Ok(Self {
            protocol: protocol.name(),
            time_base: TimeBase::Device,
            ports: states,
            rx,
            queue: std::collections::VecDeque::new(),
            stop,
            threads,
        })
    }

    /// Stamps `time_s` with `time_base` ([`TimeBase::Device`] by default).
    #[must_use]
    pub fn with_time_base(mut self, time_base: TimeBase) -> Self {
        self.time_base = time_base;
        self
    }

    /// Decoding statistics of each port (path, counts).
    #[must_use]
    pub fn stats(&self) -> Vec<(String, DecodeStats)> {
        self.ports.iter().map(|p| (p.path.clone(), p.decoder.stats())).collect()
    }

    fn on_chunk(&mut self, c: Chunk) -> Result<(), Error> {
        match c {
            Chunk::Data { port, bytes, host_ns } => {
                let st = &mut self.ports[port];
                st.decoder.push(&bytes);
                while let Some(frame) = st.decoder.next_frame() {
                    self.queue.push_back(Pending { port, frame, host_ns });
                }
            }
            Chunk::Closed { port, reason } => {
                let st = &mut self.ports[port];
                st.decoder.finish();
                while let Some(frame) = st.decoder.next_frame() {
                    self.queue.push_back(Pending { port, frame, host_ns: monotonic_ns() });
                }
                st.closed = Some(reason);
            }
            Chunk::Failed { port, message } => {
                return Err(Error::Device { device: self.ports[port].path.clone(), message });
            }
        }
        Ok(())
    }

    /// Fills `epoch` from the oldest queued sample; false when it carries no IMU data (skipped).
    fn fill(&mut self, p: Pending, epoch: &mut Epoch) -> bool {
        let st = &mut self.ports[p.port];
        let f = p.frame;
        if f.gyro_radps.is_none() && f.specific_force_mps2.is_none() {
            st.without_imu_data += 1;
            return false;
        }
        let host = u64::try_from(p.host_ns).unwrap_or(0);
        let device_ns = match f.device_time {
            Some(t) => {
                let d = st.clock.device_ns(t);
                st.fit.push(d, host);
                d
            }
            None => host,
        };
        let device_time_ns = i64::try_from(device_ns).unwrap_or(i64::MAX);
        epoch.index = match f.counter {
            Some(c) => st.counter.unwrap(c),
            None => st.samples,
        };
        st.samples += 1;
        epoch.time_s = match self.time_base {
            TimeBase::Device => device_ns as f64 * 1e-9,
            // Host monotonic time of the sample through the fit (before the fit has points: the receive
            // time itself).
            TimeBase::Host => st.fit.host_ns(device_ns).unwrap_or(host as f64) * 1e-9,
        };
        epoch.device_time_ns = device_time_ns;
        epoch.host_receive_ns = Some(p.host_ns);
        epoch.replay_time_s = None;
        epoch.readings.clear();
        epoch.readings.push(Reading::new(
            st.imu,
            f.gyro_radps.unwrap_or([f64::NAN; 3]),
            f.specific_force_mps2.unwrap_or([f64::NAN; 3]),
        ));
        true
    }
}

/// The port thread: read, stamp, send; ends on hang-up, error or shutdown.
fn read_port(i: usize, mut port: Box<dyn SerialPort>, tx: &Sender<Chunk>, stop: &AtomicBool) {
    let mut buf = vec![0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        match port.read(&mut buf) {
            Ok(0) => {
                let _ = tx.send(Chunk::Closed { port: i, reason: "end of input".into() });
                return;
            }
            Ok(n) => {
                let host_ns = monotonic_ns();
                if tx.send(Chunk::Data { port: i, bytes: buf[..n].to_vec(), host_ns }).is_err() {
                    return;
                }
            }
            Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => {
                let _ = tx.send(Chunk::Closed { port: i, reason: format!("hang-up ({e})") });
                return;
            }
            Err(e) => {
                let _ = tx.send(Chunk::Failed { port: i, message: format!("read: {e}") });
                return;
            }
        }
    }
}

impl Source for SerialSource {
    fn describe(&self) -> String {
        let ports: Vec<String> = self.ports.iter().map(|p| format!("{} ({})", p.path, p.imu.as_str())).collect();
        format!("{} {}", self.protocol, ports.join(", "))
    }

    fn is_replay(&self) -> bool {
        false
    }

    fn sensor_count(&self) -> Option<usize> {
        Some(1)
    }

    fn next_epoch(&mut self, epoch: &mut Epoch) -> Result<Next, Error> {
        let deadline = Instant::now() + PENDING_AFTER;
        loop {
            while let Some(p) = self.queue.pop_front() {
                if self.fill(p, epoch) {
                    return Ok(Next::Epoch);
                }
            }
            if self.ports.iter().all(|p| p.closed.is_some()) {
                return Ok(Next::End);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            match self.rx.recv_timeout(left) {
                Ok(c) => self.on_chunk(c)?,
                Err(RecvTimeoutError::Timeout) => return Ok(Next::Pending),
                Err(RecvTimeoutError::Disconnected) => {
                    for p in &mut self.ports {
                        p.closed.get_or_insert_with(|| "reader stopped".into());
                    }
                }
            }
        }
    }

    fn summary(&self) -> Option<String> {
        let parts: Vec<String> = self
            .ports
            .iter()
            .map(|p| {
                let drift = (p.fit.slope() - 1.0) * 1e6;
                let mut s = format!(
                    "{} ({}): {} samples; {}; {} messages without IMU data; clock drift {drift:+.1} ppm",
                    p.path,
                    p.imu.as_str(),
                    p.samples,
                    p.decoder.stats(),
                    p.without_imu_data
                );
                if let Some(e) = p.decoder.last_error() {
                    s.push_str(&format!("; last bad input: {e}"));
                }
                if let Some(r) = &p.closed {
                    s.push_str(&format!("; closed: {r}"));
                }
                s
            })
            .collect();
        Some(parts.join("; "))
    }
}

impl Drop for SerialSource {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Port specs of a config section (paths taken as written).
#[must_use]
pub fn port_specs(ports: &[kinefuse_pipeline::config::XbusPort]) -> Vec<PortSpec> {
    ports.iter().map(|p| PortSpec { path: path_str(&p.path), imu: p.imu.clone(), baud: p.baud }).collect()
}

/// Port specs of a `vectornav` / `text` section (paths taken as written).
#[must_use]
pub fn serial_port_specs(ports: &[kinefuse_pipeline::config::SerialPortEntry]) -> Vec<PortSpec> {
    ports.iter().map(|p| PortSpec { path: path_str(&p.path), imu: p.imu.clone(), baud: p.baud }).collect()
}

fn path_str(p: &Path) -> String {
    p.to_string_lossy().into_owned()
}
