//! Xsens Xbus (MTi serial protocol): frames, MTData2 payloads, command builders and the configuration
//! handshake.
//!
//! Frame: `FA | BID | MID | LEN | payload | CS`, where `LEN = 0xFF` means a big-endian u16 length
//! follows, and the bytes from BID to CS sum to 0 mod 256. Everything is big-endian.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use crate::frame::{DecodeStats, DeviceTime, ImuFrame};
use crate::framer::{FrameFormat, Parsed, StreamFramer};

/// Frame preamble.
pub const PREAMBLE: u8 = 0xFA;
/// Bus identifier of a directly connected device ("master").
pub const BID_MASTER: u8 = 0xFF;
/// Largest payload the extended length allows that an MTi sends (the Xbus limit is 2048 bytes).
pub const MAX_PAYLOAD_LEN: usize = 2048;
/// Largest frame: preamble, BID, MID, 0xFF, 2 length bytes, payload, checksum.
pub const MAX_FRAME_LEN: usize = MAX_PAYLOAD_LEN + 7;

/// Message identifiers used here.
pub mod mid {
    /// Switch to configuration state.
    pub const GOTO_CONFIG: u8 = 0x30;
    /// Switch to measurement state.
    pub const GOTO_MEASUREMENT: u8 = 0x10;
    /// Set the MTData2 output configuration: a list of (XDI u16, rate u16).
    pub const SET_OUTPUT_CONFIGURATION: u8 = 0xC0;
    /// A measurement (MTData2) message.
    pub const MTDATA2: u8 = 0x36;
    /// Device error message (payload: one error code byte).
    pub const ERROR: u8 = 0x42;
}

/// Data identifiers (XDI) used here, with the precision and coordinate-frame bits cleared.
pub mod xdi {
    /// PacketCounter, u16.
    pub const PACKET_COUNTER: u16 = 0x1020;
    /// SampleTimeFine, u32 at 10 kHz.
    pub const SAMPLE_TIME_FINE: u16 = 0x1060;
    /// Temperature, one real value (°C).
    pub const TEMPERATURE: u16 = 0x0810;
    /// Orientation quaternion w, x, y, z.
    pub const QUATERNION: u16 = 0x2010;
    /// DeltaV (strapdown integration), m/s.
    pub const DELTA_V: u16 = 0x4010;
    /// Calibrated acceleration, m/s² (specific force).
    pub const ACCELERATION: u16 = 0x4020;
    /// Free acceleration (gravity removed, earth frame), m/s². Not specific force.
    pub const FREE_ACCELERATION: u16 = 0x4030;
    /// High-rate acceleration, m/s².
    pub const ACCELERATION_HR: u16 = 0x4040;
    /// Calibrated rate of turn, rad/s.
    pub const RATE_OF_TURN: u16 = 0x8020;
    /// DeltaQ (strapdown integration), quaternion increment.
    pub const DELTA_Q: u16 = 0x8030;
    /// High-rate rate of turn, rad/s.
    pub const RATE_OF_TURN_HR: u16 = 0x8040;
    /// Magnetic field, arbitrary units.
    pub const MAGNETIC_FIELD: u16 = 0xC020;
    /// StatusWord, u32.
    pub const STATUS_WORD: u16 = 0xE020;
    /// Mask that keeps the group and type bits of an XDI (drops precision and coordinate frame).
    pub const TYPE_MASK: u16 = 0xFFF0;
}

/// Why bytes are not a valid Xbus frame or MTData2 payload. Offsets are from the start of the slice
/// given to the function that failed.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum XbusError {
    /// The first byte is not the preamble 0xFA.
    #[error("byte 0 is 0x{found:02X}, not the Xbus preamble 0xFA")]
    NoPreamble {
        /// The byte found.
        found: u8,
    },
    /// The slice ends before the frame does.
    #[error("frame needs {needed} bytes, only {available} available")]
    Truncated {
        /// Bytes the frame needs (as far as known).
        needed: usize,
        /// Bytes available.
        available: usize,
    },
    /// The extended length exceeds [`MAX_PAYLOAD_LEN`].
    #[error("extended length {len} at byte 4 exceeds the Xbus maximum of {MAX_PAYLOAD_LEN}")]
    LengthTooLarge {
        /// Claimed payload length.
        len: usize,
    },
    /// The checksum does not make the bytes BID..CS sum to 0 mod 256.
    #[error("checksum byte at offset {offset} leaves a sum of 0x{sum:02X} (expected 0x00)")]
    BadChecksum {
        /// Offset of the checksum byte.
        offset: usize,
        /// The sum mod 256 over BID..CS.
        sum: u8,
    },
    /// An MTData2 item runs past the end of the payload.
    #[error("MTData2 item XDI 0x{xdi:04X} at payload offset {offset} needs {needed} bytes, {available} left")]
    ItemTruncated {
        /// Data identifier.
        xdi: u16,
        /// Offset of the item header in the payload.
        offset: usize,
        /// Bytes the item needs.
        needed: usize,
        /// Bytes left in the payload.
        available: usize,
    },
    /// An MTData2 item has a size that does not fit its data identifier and precision.
    #[error("MTData2 item XDI 0x{xdi:04X} at payload offset {offset} has size {size}, expected {expected}")]
    ItemSize {
        /// Data identifier.
        xdi: u16,
        /// Offset of the item header in the payload.
        offset: usize,
        /// Size byte found.
        size: usize,
        /// Size expected.
        expected: usize,
    },
    /// The message is not MTData2.
    #[error("message id 0x{mid:02X} is not MTData2 (0x36)")]
    NotMtData2 {
        /// The message id found.
        mid: u8,
    },
}

/// A complete Xbus frame borrowed from the input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame<'a> {
    /// Bus identifier.
    pub bid: u8,
    /// Message identifier.
    pub mid: u8,
    /// Payload bytes (without length or checksum).
    pub payload: &'a [u8],
}

/// An owned Xbus message, as handed out by the streaming framer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Message {
    /// Bus identifier.
    pub bid: u8,
    /// Message identifier.
    pub mid: u8,
    /// Payload bytes.
    pub payload: Vec<u8>,
}

impl Frame<'_> {
    /// Copies the frame into an owned [`Message`].
    #[must_use]
    pub fn to_message(&self) -> Message {
        Message { bid: self.bid, mid: self.mid, payload: self.payload.to_vec() }
    }
}

/// Parses one frame at the start of `buf`; returns it and the number of bytes it occupied.
///
/// # Errors
/// [`XbusError::NoPreamble`], [`XbusError::Truncated`] (more bytes needed),
/// [`XbusError::LengthTooLarge`] or [`XbusError::BadChecksum`].
pub fn parse_frame(buf: &[u8]) -> Result<(Frame<'_>, usize), XbusError> {
    let trunc = |needed: usize| XbusError::Truncated { needed, available: buf.len() };
    let first = *buf.first().ok_or(trunc(5))?;
    if first != PREAMBLE {
        return Err(XbusError::NoPreamble { found: first });
    }
    if buf.len() < 5 {
        return Err(trunc(5));
    }
    let (len, header) = if buf[3] == 0xFF {
        if buf.len() < 6 {
            return Err(trunc(7));
        }
        let len = usize::from(u16::from_be_bytes([buf[4], buf[5]]));
        if len > MAX_PAYLOAD_LEN {
            return Err(XbusError::LengthTooLarge { len });
        }
        (len, 6)
    } else {
        (usize::from(buf[3]), 4)
    };
    let total = header + len + 1;
    if buf.len() < total {
        return Err(trunc(total));
    }
    let sum = buf[1..total].iter().fold(0u8, |s, &b| s.wrapping_add(b));
    if sum != 0 {
        return Err(XbusError::BadChecksum { offset: total - 1, sum });
    }
    Ok((Frame { bid: buf[1], mid: buf[2], payload: &buf[header..header + len] }, total))
}

/// Builds a frame for `mid` with `payload` (extended length when the payload has 255 bytes or more),
/// addressed to the master device.
#[must_use]
pub fn build_message(mid: u8, payload: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(payload.len() + 7);
    out.extend_from_slice(&[PREAMBLE, BID_MASTER, mid]);
    if payload.len() >= 0xFF {
        let len = u16::try_from(payload.len().min(MAX_PAYLOAD_LEN)).unwrap_or(u16::MAX);
        out.push(0xFF);
        out.extend_from_slice(&len.to_be_bytes());
        out.extend_from_slice(&payload[..usize::from(len)]);
    } else {
        out.push(payload.len() as u8);
        out.extend_from_slice(payload);
    }
    let sum = out[1..].iter().fold(0u8, |s, &b| s.wrapping_add(b));
    out.push(0u8.wrapping_sub(sum));
    out
}

/// `FA FF 30 00 D1`.
#[must_use]
pub fn go_to_config() -> Vec<u8> {
    build_message(mid::GOTO_CONFIG, &[])
}

/// `FA FF 10 00 F1`.
#[must_use]
pub fn go_to_measurement() -> Vec<u8> {
    build_message(mid::GOTO_MEASUREMENT, &[])
}

/// SetOutputConfiguration (MID 0xC0) for a list of (XDI, output rate in Hz).
#[must_use]
pub fn set_output_configuration(outputs: &[(u16, u16)]) -> Vec<u8> {
    let payload: Vec<u8> = outputs.iter().flat_map(|(x, r)| [x.to_be_bytes(), r.to_be_bytes()]).flatten().collect();
    build_message(mid::SET_OUTPUT_CONFIGURATION, &payload)
}

/// Decoded MTData2 content: the sample plus what was recognised but not used.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MtData2 {
    /// The sample (gyro, specific force, quaternion, counter, time, status).
    pub frame: ImuFrame,
    /// Temperature, °C.
    pub temperature_c: Option<f64>,
    /// Items recognised and skipped (DeltaV, DeltaQ, high-rate and magnetic data).
    pub skipped_known: u32,
    /// Items with data identifiers not known here, skipped by their size byte.
    pub skipped_unknown: u32,
}

fn real_size(precision: u16) -> usize {
    match precision {
        2 => 6, // fp16.32
        3 => 8, // f64
        _ => 4, // f32, fp12.20
    }
}

/// Reads one real value of the precision given by XDI bits 0–1 (0 f32, 1 fp12.20, 2 fp16.32, 3 f64).
fn read_real(d: &[u8], precision: u16) -> f64 {
    match (precision, d) {
        (0, [a, b, c, e, ..]) => f64::from(f32::from_be_bytes([*a, *b, *c, *e])),
        (1, [a, b, c, e, ..]) => f64::from(i32::from_be_bytes([*a, *b, *c, *e])) / 1_048_576.0,
        // fp16.32: the 32-bit fractional part comes first, then the signed 16-bit integer part.
        (2, [f0, f1, f2, f3, i0, i1, ..]) => {
            let frac = u32::from_be_bytes([*f0, *f1, *f2, *f3]);
            let int = i16::from_be_bytes([*i0, *i1]);
            ((i64::from(int) << 32) | i64::from(frac)) as f64 / 4_294_967_296.0
        }
        (3, [a, b, c, e, f, g, h, i, ..]) => f64::from_be_bytes([*a, *b, *c, *e, *f, *g, *h, *i]),
        _ => f64::NAN,
    }
}

fn reals<const N: usize>(d: &[u8], precision: u16) -> [f64; N] {
    let s = real_size(precision);
    std::array::from_fn(|i| d.get(i * s..).map_or(f64::NAN, |d| read_real(d, precision)))
}

/// Decodes an MTData2 payload (the payload of a MID 0x36 frame).
///
/// # Errors
/// [`XbusError::ItemTruncated`] when an item runs past the payload, [`XbusError::ItemSize`] when a known
/// item's size does not match its precision.
pub fn decode_mtdata2(payload: &[u8]) -> Result<MtData2, XbusError> {
    let mut out = MtData2::default();
    let mut at = 0usize;
    while at < payload.len() {
        let rest = &payload[at..];
        if rest.len() < 3 {
            return Err(XbusError::ItemTruncated { xdi: 0, offset: at, needed: 3, available: rest.len() });
        }
        let id = u16::from_be_bytes([rest[0], rest[1]]);
        let size = usize::from(rest[2]);
        if rest.len() < 3 + size {
            return Err(XbusError::ItemTruncated { xdi: id, offset: at, needed: 3 + size, available: rest.len() });
        }
        let d = &rest[3..3 + size];
        let precision = id & 0x3;
        let expect = |n: usize| {
            if size == n { Ok(()) } else { Err(XbusError::ItemSize { xdi: id, offset: at, size, expected: n }) }
        };
        let f = &mut out.frame;
        match id & xdi::TYPE_MASK {
            xdi::PACKET_COUNTER => {
                expect(2)?;
                f.counter = Some(u64::from(u16::from_be_bytes([d[0], d[1]])));
            }
            xdi::SAMPLE_TIME_FINE => {
                expect(4)?;
                f.device_time = Some(DeviceTime::XsensFine10kHz(u32::from_be_bytes([d[0], d[1], d[2], d[3]])));
            }
            xdi::STATUS_WORD => {
                expect(4)?;
                f.status = Some(u32::from_be_bytes([d[0], d[1], d[2], d[3]]));
            }
            xdi::QUATERNION => {
                expect(4 * real_size(precision))?;
                f.quaternion_wxyz = Some(reals::<4>(d, precision));
            }
            xdi::ACCELERATION => {
                expect(3 * real_size(precision))?;
                f.specific_force_mps2 = Some(reals::<3>(d, precision));
            }
            xdi::FREE_ACCELERATION => {
                expect(3 * real_size(precision))?;
                f.free_acceleration_mps2 = Some(reals::<3>(d, precision));
            }
            xdi::RATE_OF_TURN => {
                expect(3 * real_size(precision))?;
                f.gyro_radps = Some(reals::<3>(d, precision));
            }
            xdi::TEMPERATURE => {
                expect(real_size(precision))?;
                out.temperature_c = Some(read_real(d, precision));
            }
            xdi::DELTA_V | xdi::ACCELERATION_HR | xdi::RATE_OF_TURN_HR | xdi::MAGNETIC_FIELD => {
                expect(3 * real_size(precision))?;
                out.skipped_known += 1;
            }
            xdi::DELTA_Q => {
                expect(4 * real_size(precision))?;
                out.skipped_known += 1;
            }
            _ => out.skipped_unknown += 1,
        }
        at += 3 + size;
    }
    Ok(out)
}

/// The Xbus [`FrameFormat`] for [`StreamFramer`]. Only frames from a directly connected device
/// (BID 0xFF) are accepted, which halves false synchronisations on `FA` bytes in garbage.
#[derive(Debug, Clone, Copy, Default)]
pub struct XbusFormat;

impl FrameFormat for XbusFormat {
    type Frame = Message;
    const PREAMBLE: u8 = PREAMBLE;
    const MAX_FRAME_LEN: usize = MAX_FRAME_LEN;
    fn parse(buf: &[u8]) -> Parsed<Message> {
        if buf.get(1).is_some_and(|&b| b != BID_MASTER) {
            return Parsed::BadHeader;
        }
        match parse_frame(buf) {
            Ok((f, len)) => Parsed::Frame { frame: f.to_message(), len },
            Err(XbusError::Truncated { .. }) => Parsed::Incomplete,
            Err(XbusError::BadChecksum { offset, .. }) => Parsed::BadChecksum { len: offset + 1 },
            Err(_) => Parsed::BadHeader,
        }
    }
}

/// Streaming Xbus framer.
pub type XbusFramer = StreamFramer<XbusFormat>;

/// Byte stream in, [`ImuFrame`]s out: framing plus MTData2 decoding.
#[derive(Debug, Default)]
pub struct XbusDecoder {
    framer: XbusFramer,
    samples: u64,
    malformed: u64,
    other: u64,
    last_counter: Option<u16>,
    gaps: u64,
    /// Sensor id written into every frame.
    pub sensor: u32,
}

impl XbusDecoder {
    /// A decoder that labels its frames with `sensor`.
    #[must_use]
    pub fn new(sensor: u32) -> Self {
        Self { sensor, ..Self::default() }
    }

    /// Appends received bytes.
    pub fn push(&mut self, data: &[u8]) {
        self.framer.push(data);
    }

    /// Declares the end of the input.
    pub fn finish(&mut self) {
        self.framer.finish();
    }

    /// The next decoded sample; non-MTData2 messages and undecodable payloads are counted and skipped.
    pub fn next_frame(&mut self) -> Option<ImuFrame> {
        while let Some(m) = self.framer.next_frame() {
            if m.mid != mid::MTDATA2 {
                self.other += 1;
                continue;
            }
            match decode_mtdata2(&m.payload) {
                Ok(d) => {
                    let mut f = d.frame;
                    f.sensor = self.sensor;
                    if let Some(c) = f.counter.and_then(|c| u16::try_from(c).ok()) {
                        if let Some(last) = self.last_counter {
                            let step = c.wrapping_sub(last);
                            if step > 1 && step < 0x8000 {
                                self.gaps += u64::from(step - 1);
                            }
                        }
                        self.last_counter = Some(c);
                    }
                    self.samples += 1;
                    return Some(f);
                }
                Err(_) => self.malformed += 1,
            }
        }
        None
    }

    /// Statistics; `frames` counts decoded samples.
    #[must_use]
    pub fn stats(&self) -> DecodeStats {
        let mut s = self.framer.stats();
        s.frames = self.samples;
        s.malformed = self.malformed;
        s.other_messages = self.other;
        s.counter_gaps = self.gaps;
        s
    }
}

impl Iterator for XbusDecoder {
    type Item = ImuFrame;
    fn next(&mut self) -> Option<ImuFrame> {
        self.next_frame()
    }
}

/// Why the configuration handshake failed.
#[derive(Debug, thiserror::Error)]
pub enum HandshakeError {
    /// No acknowledgement arrived in time.
    #[error("no ack (MID 0x{expected_mid:02X}) for step {step} within {timeout_ms} ms after {attempts} attempt(s)")]
    Timeout {
        /// Index of the step in the handshake.
        step: usize,
        /// The ack MID awaited.
        expected_mid: u8,
        /// The timeout per attempt.
        timeout_ms: u64,
        /// Attempts made.
        attempts: u32,
    },
    /// The device answered with an Error message.
    #[error("device sent Error (MID 0x42) code 0x{code:02X} during step {step}")]
    DeviceError {
        /// Index of the step.
        step: usize,
        /// The error code byte (0 if the payload was empty).
        code: u8,
    },
    /// Reading or writing the port failed.
    #[error("port I/O during step {step}: {source}")]
    Io {
        /// Index of the step.
        step: usize,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// What the handshake wants the caller to do next.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum HandshakeAction {
    /// Write these bytes to the device.
    Send(Vec<u8>),
    /// Wait for bytes (feed them with [`Handshake::on_bytes`]) or for time to pass.
    Wait,
    /// Every step was acknowledged.
    Done,
}

/// A byte-driven (sans-I/O) configuration handshake: send each command, await its ack (MID + 1) with a
/// timeout, retry a bounded number of times. Time is passed in by the caller, so tests need no clock.
#[derive(Debug)]
pub struct Handshake {
    steps: Vec<Vec<u8>>,
    step: usize,
    sent_at_ms: Option<u64>,
    attempts: u32,
    timeout_ms: u64,
    max_attempts: u32,
    framer: XbusFramer,
    failed: Option<(usize, u8)>,
}

impl Handshake {
    /// The usual sequence: GoToConfig, SetOutputConfiguration(`outputs`), GoToMeasurement.
    #[must_use]
    pub fn configure(outputs: &[(u16, u16)], timeout_ms: u64, max_attempts: u32) -> Self {
        Self::new(
            vec![go_to_config(), set_output_configuration(outputs), go_to_measurement()],
            timeout_ms,
            max_attempts,
        )
    }

    /// A handshake over arbitrary built commands (each a complete frame from [`build_message`]).
    #[must_use]
    pub fn new(steps: Vec<Vec<u8>>, timeout_ms: u64, max_attempts: u32) -> Self {
        Self {
            steps,
            step: 0,
            sent_at_ms: None,
            attempts: 0,
            timeout_ms,
            max_attempts: max_attempts.max(1),
            framer: XbusFramer::new(),
            failed: None,
        }
    }

    fn expected_ack(&self) -> Option<u8> {
        self.steps.get(self.step).and_then(|s| s.get(2)).map(|m| m.wrapping_add(1))
    }

    /// Feeds bytes received from the device (measurement data in between is ignored).
    pub fn on_bytes(&mut self, data: &[u8]) {
        self.framer.push(data);
        while let Some(m) = self.framer.next_frame() {
            if self.sent_at_ms.is_none() {
                continue;
            }
            if m.mid == mid::ERROR {
                self.failed = Some((self.step, m.payload.first().copied().unwrap_or(0)));
            } else if Some(m.mid) == self.expected_ack() {
                self.step += 1;
                self.sent_at_ms = None;
                self.attempts = 0;
            }
        }
    }

    /// Advances the state machine at time `now_ms` (any monotonic millisecond clock).
    ///
    /// # Errors
    /// [`HandshakeError::Timeout`] after the last attempt timed out, [`HandshakeError::DeviceError`] when
    /// the device sent an Error message.
    pub fn poll(&mut self, now_ms: u64) -> Result<HandshakeAction, HandshakeError> {
        if let Some((step, code)) = self.failed {
            return Err(HandshakeError::DeviceError { step, code });
        }
        let Some(cmd) = self.steps.get(self.step) else { return Ok(HandshakeAction::Done) };
        match self.sent_at_ms {
            Some(t) if now_ms.saturating_sub(t) < self.timeout_ms => Ok(HandshakeAction::Wait),
            Some(_) if self.attempts >= self.max_attempts => Err(HandshakeError::Timeout {
                step: self.step,
                expected_mid: self.expected_ack().unwrap_or(0),
                timeout_ms: self.timeout_ms,
                attempts: self.attempts,
            }),
            _ => {
                self.sent_at_ms = Some(now_ms);
                self.attempts += 1;
                Ok(HandshakeAction::Send(cmd.clone()))
            }
        }
    }

    /// Index of the step in progress.
    #[must_use]
    pub fn step(&self) -> usize {
        self.step
    }
}

/// Runs a [`Handshake`] over a blocking port (a serial port with a short read timeout, or an in-memory
/// duplex in tests). A read that returns 0 bytes or times out just lets time pass.
///
/// # Errors
/// Whatever [`Handshake::poll`] returns, or [`HandshakeError::Io`] on a write/read failure.
pub fn run_handshake<P: Read + Write>(port: &mut P, mut hs: Handshake) -> Result<(), HandshakeError> {
    let t0 = Instant::now();
    let mut buf = [0u8; 512];
    loop {
        let now_ms = u64::try_from(t0.elapsed().as_millis()).unwrap_or(u64::MAX);
        match hs.poll(now_ms)? {
            HandshakeAction::Done => return Ok(()),
            HandshakeAction::Send(bytes) => {
                port.write_all(&bytes)
                    .and_then(|()| port.flush())
                    .map_err(|e| HandshakeError::Io { step: hs.step, source: e })?;
            }
            HandshakeAction::Wait => match port.read(&mut buf) {
                Ok(0) => std::thread::sleep(Duration::from_millis(1)),
                Ok(n) => hs.on_bytes(&buf[..n]),
                Err(e) if matches!(e.kind(), std::io::ErrorKind::TimedOut | std::io::ErrorKind::WouldBlock) => {}
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(HandshakeError::Io { step: hs.step, source: e }),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builders_match_documented_bytes() {
        assert_eq!(go_to_config(), [0xFA, 0xFF, 0x30, 0x00, 0xD1]);
        assert_eq!(go_to_measurement(), [0xFA, 0xFF, 0x10, 0x00, 0xF1]);
        let m = set_output_configuration(&[(0x1020, 0xFFFF), (0x4020, 100)]);
        let (f, n) = parse_frame(&m).expect("own frame parses");
        assert_eq!(n, m.len());
        assert_eq!(f.mid, 0xC0);
        assert_eq!(f.payload, [0x10, 0x20, 0xFF, 0xFF, 0x40, 0x20, 0x00, 0x64]);
    }

    #[test]
    fn extended_length_round_trip() {
        let payload: Vec<u8> = (0..600u32).map(|i| (i * 7) as u8).collect();
        let m = build_message(0x36, &payload);
        assert_eq!(m[3], 0xFF);
        assert_eq!(u16::from_be_bytes([m[4], m[5]]), 600);
        let (f, n) = parse_frame(&m).expect("extended frame parses");
        assert_eq!((f.payload, n), (&payload[..], m.len()));
    }

    #[test]
    fn precisions_decode() {
        // 1.5, -2.25, 9.75 in each precision.
        let vals = [1.5f64, -2.25, 9.75];
        let enc: [Vec<u8>; 4] = [
            vals.iter().flat_map(|v| (*v as f32).to_be_bytes()).collect(),
            vals.iter().flat_map(|v| ((v * 1_048_576.0) as i32).to_be_bytes()).collect(),
            vals.iter()
                .flat_map(|v| {
                    let raw = (v * 4_294_967_296.0) as i64;
                    let mut b = (raw as u32).to_be_bytes().to_vec();
                    b.extend_from_slice(&((raw >> 32) as i16).to_be_bytes());
                    b
                })
                .collect(),
            vals.iter().flat_map(|v| v.to_be_bytes()).collect(),
        ];
        for (p, data) in enc.iter().enumerate() {
            let mut payload = (xdi::ACCELERATION | p as u16).to_be_bytes().to_vec();
            payload.push(data.len() as u8);
            payload.extend_from_slice(data);
            let d = decode_mtdata2(&payload).expect("decodes");
            assert_eq!(d.frame.specific_force_mps2, Some(vals), "precision {p}");
        }
    }

    #[test]
    fn free_acceleration_is_not_specific_force() {
        let mut payload = xdi::FREE_ACCELERATION.to_be_bytes().to_vec();
        payload.push(12);
        payload.extend(std::iter::repeat_n(0u8, 12));
        let d = decode_mtdata2(&payload).expect("decodes");
        assert_eq!(d.frame.specific_force_mps2, None);
        assert_eq!(d.frame.free_acceleration_mps2, Some([0.0; 3]));
    }

    #[test]
    fn wrong_item_size_names_xdi_and_offset() {
        let payload = [0x10, 0x20, 0x02, 0x00, 0x01, 0x40, 0x20, 0x05, 1, 2, 3, 4, 5];
        let e = decode_mtdata2(&payload).expect_err("size 5 is wrong for f32 x3");
        assert_eq!(e, XbusError::ItemSize { xdi: 0x4020, offset: 5, size: 5, expected: 12 });
        assert!(e.to_string().contains("0x4020") && e.to_string().contains("offset 5"));
    }
}
