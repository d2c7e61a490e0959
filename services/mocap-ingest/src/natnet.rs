//! OptiTrack NatNet over UDP: packet decoding and encoding (pure functions), the streaming client
//! [`NatnetClient`] (a [`FrameSource`]) and a loopback server of our own ([`mock::MockNatnetServer`]).
//!
//! Facts used (public NatNet SDK documentation, changelog and sample clients):
//! * ports: command 1510 (requests and replies), data 1511; Motive's default multicast group 239.255.42.99;
//! * every datagram: `u16 message id, u16 payload bytes` (little-endian), then the payload; ids 0 connect,
//!   1 server info, 2/3 request/response, 4/5 model-definition request/reply, 6/7 frame request / frame of
//!   data, 8 message string, 9 disconnect, 10 keep-alive, 100 unrecognized request;
//! * server info (`sSender`): `char name[256]`, `u8 app_version[4]`, `u8 natnet_version[4]`; from NatNet 3.0
//!   followed by `u64 high-resolution clock frequency, u16 data port, u8 is-multicast, u8 group[4]`;
//! * the frame of data is a sequence of sections whose fields depend on the NatNet version (all
//!   little-endian, strings NUL-terminated, positions `f32` in m):
//!
//! | section | layout | versions |
//! |---|---|---|
//! | prefix | `i32 frame number` | all |
//! | marker sets | `i32 n`, per set: `name`, `i32 n`, `n × 3 f32` | all |
//! | unlabeled ("other") markers | `i32 n`, `n × 3 f32` | all |
//! | rigid bodies | `i32 n`, per body: `i32 id, 3 f32 pos, 4 f32 quat (x,y,z,w)`; before 3.0: `i32 n, n × 3 f32` marker positions and (≥ 2.0) `n × i32` ids, `n × f32` sizes; ≥ 2.0 `f32 mean error`; ≥ 2.6 `i16 params` (bit 0 tracking valid) | all |
//! | skeletons | `i32 n`, per skeleton: `i32 id, i32 n`, `n` rigid bodies as above | ≥ 2.1 |
//! | assets | `i32 n`, per asset: `i32 id, i32 n`, `n × 38 B` rigid bodies, `i32 n`, `n × 26 B` markers (skipped) | ≥ 4.1 |
//! | labeled markers | `i32 n`, per marker: `i32 id` (model id << 16 \| marker id), `3 f32 pos, f32 size`; ≥ 2.6 `i16 params` (bit 0 occluded, 1 point-cloud solved, 2 model solved, 3 has model, 4 unlabeled, 5 active); ≥ 3.0 `f32 residual` | ≥ 2.3 |
//! | force plates, devices | `i32 n`, per item: `i32 id, i32 channels`, per channel `i32 n, n × f32` | ≥ 2.9, ≥ 2.11 |
//! | suffix | `u32 timecode, u32 timecode sub`; timestamp `f64` s (≥ 2.7, `f32` before); ≥ 3.0 `u64` camera mid-exposure, data-received and transmit stamps; ≥ 4.1 `u32` precision timestamp s and fraction; `i16 params` (bit 0 recording, bit 1 tracked models changed) | |
//!
//! From NatNet 4.1 each section's count is followed by an `i32` byte size of the section (checked here; the
//! asset section is skipped by it). A frame may end with a 4-byte end-of-data tag; trailing bytes are
//! reported in [`FrameOfData::trailing_bytes`], not an error.
//! * model definitions (id 5): `i32 n`, per description `i32 type` (0 marker set, 1 rigid body, 2 skeleton,
//!   3 force plate, 4 device, 5 camera, 6 asset), ≥ 4.1 `i32` byte size; a marker set is `name, i32 n,
//!   n names`; a rigid body is (≥ 2.0) `name`, `i32 id, i32 parent, 3 f32 offset`, ≥ 3.0 `i32 n, n × 3 f32,
//!   n × i32`, ≥ 4.0 `n names`; a skeleton is `name, i32 id, i32 n, n` rigid-body descriptions. Other
//!   types are skipped by their size (≥ 4.1) or end the parse (before: [`ModelDefs::complete`] = false).
//!
//! The decoder is verified against hand-assembled 3.x packets and round-trips for 2.9, 3.1, 4.0 and 4.1; the
//! 2.x gates follow the SDK changelog. Every decoding error names the byte offset (from the message id,
//! header included); the decoder never panics and never allocates more than the packet can hold.

use std::collections::{HashMap, VecDeque};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, ToSocketAddrs, UdpSocket};
use std::time::{Duration, Instant};

use kinefuse_msgs::{Name, monotonic_ns};

use crate::Error;
use crate::source::{Frame, FrameSource, Next, marker};

/// Default command port of Motive.
pub const DEFAULT_COMMAND_PORT: u16 = 1510;
/// Default data port of Motive.
pub const DEFAULT_DATA_PORT: u16 = 1511;
/// Motive's default multicast group.
pub const DEFAULT_MULTICAST_GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 42, 99);
/// Bytes of the message header.
pub const HEADER_BYTES: usize = 4;
/// Bytes of the fixed part of a server-info reply (name, application and NatNet versions).
pub const SERVER_INFO_BYTES: usize = 264;

/// Message ids.
pub mod msg {
    /// Connect request (also called ping).
    pub const CONNECT: u16 = 0;
    /// Server info (reply to connect).
    pub const SERVER_INFO: u16 = 1;
    /// Command request string.
    pub const REQUEST: u16 = 2;
    /// Command response.
    pub const RESPONSE: u16 = 3;
    /// Model-definition request.
    pub const REQUEST_MODEL_DEF: u16 = 4;
    /// Model definitions (data descriptions).
    pub const MODEL_DEF: u16 = 5;
    /// Frame-of-data request.
    pub const REQUEST_FRAME: u16 = 6;
    /// Frame of mocap data.
    pub const FRAME_OF_DATA: u16 = 7;
    /// Message string.
    pub const MESSAGE_STRING: u16 = 8;
    /// Disconnect.
    pub const DISCONNECT: u16 = 9;
    /// Keep-alive (a unicast client announces its data socket with it).
    pub const KEEP_ALIVE: u16 = 10;
    /// The server did not recognize the request.
    pub const UNRECOGNIZED: u16 = 100;
}

/// A NatNet stream version (`major.minor`; build and revision do not change the layout).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Version {
    /// Major version.
    pub major: u8,
    /// Minor version.
    pub minor: u8,
}

impl Version {
    /// `major.minor`.
    #[must_use]
    pub const fn new(major: u8, minor: u8) -> Self {
        Self { major, minor }
    }

    /// Whether this is `major.minor` or later.
    #[must_use]
    pub fn at_least(self, major: u8, minor: u8) -> bool {
        self >= Self::new(major, minor)
    }

    /// Parses `"3"`, `"3.1"` or `"3.1.0.0"`.
    #[must_use]
    pub fn parse(s: &str) -> Option<Self> {
        let mut it = s.trim().split('.');
        let major = it.next()?.trim().parse().ok()?;
        let minor = it.next().map_or(Some(0), |m| m.trim().parse().ok())?;
        if it.any(|p| p.trim().parse::<u8>().is_err()) {
            return None;
        }
        Some(Self { major, minor })
    }
}

impl std::fmt::Display for Version {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}.{}", self.major, self.minor)
    }
}

/// A decoding problem at a byte offset of the datagram (header included).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("byte {offset} of the packet: {message}")]
pub struct DecodeError {
    /// Offset from the start of the datagram (its message id).
    pub offset: usize,
    /// What was expected and found.
    pub message: String,
}

fn de(offset: usize, message: impl Into<String>) -> DecodeError {
    DecodeError { offset, message: message.into() }
}

/// A bounds-checked little-endian reader; offsets are reported relative to the datagram start.
struct Reader<'a> {
    b: &'a [u8],
    at: usize,
    base: usize,
}

impl<'a> Reader<'a> {
    fn new(b: &'a [u8], base: usize) -> Self {
        Self { b, at: 0, base }
    }

    fn pos(&self) -> usize {
        self.base + self.at
    }

    fn remaining(&self) -> usize {
        self.b.len() - self.at
    }

    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N], DecodeError> {
        let s = self.b.get(self.at..self.at + N).ok_or_else(|| {
            de(self.pos(), format!("expected {what} ({N} bytes), the packet ends at byte {}", self.base + self.b.len()))
        })?;
        let mut a = [0u8; N];
        a.copy_from_slice(s);
        self.at += N;
        Ok(a)
    }

    fn i32(&mut self, what: &str) -> Result<i32, DecodeError> {
        self.take::<4>(what).map(i32::from_le_bytes)
    }
    fn u32(&mut self, what: &str) -> Result<u32, DecodeError> {
        self.take::<4>(what).map(u32::from_le_bytes)
    }
    fn i16(&mut self, what: &str) -> Result<i16, DecodeError> {
        self.take::<2>(what).map(i16::from_le_bytes)
    }
    fn u64(&mut self, what: &str) -> Result<u64, DecodeError> {
        self.take::<8>(what).map(u64::from_le_bytes)
    }
    fn f32(&mut self, what: &str) -> Result<f32, DecodeError> {
        self.take::<4>(what).map(f32::from_le_bytes)
    }
    fn f64(&mut self, what: &str) -> Result<f64, DecodeError> {
        self.take::<8>(what).map(f64::from_le_bytes)
    }
    fn vec3(&mut self, what: &str) -> Result<[f32; 3], DecodeError> {
        Ok([self.f32(what)?, self.f32(what)?, self.f32(what)?])
    }

    fn skip(&mut self, n: usize, what: &str) -> Result<(), DecodeError> {
        if n > self.remaining() {
            return Err(de(self.pos(), format!("{what}: {n} bytes, only {} remain", self.remaining())));
        }
        self.at += n;
        Ok(())
    }

    /// A NUL-terminated string (invalid UTF-8 replaced).
    fn string(&mut self, what: &str) -> Result<String, DecodeError> {
        let rest = &self.b[self.at..];
        let end = rest
            .iter()
            .position(|&c| c == 0)
            .ok_or_else(|| de(self.pos(), format!("{what}: no NUL terminator before the end of the packet")))?;
        let s = String::from_utf8_lossy(&rest[..end]).into_owned();
        self.at += end + 1;
        Ok(s)
    }

    /// A non-negative `i32` count of items of at least `min_bytes` each that fit in the rest of the packet.
    fn count(&mut self, what: &str, min_bytes: usize) -> Result<usize, DecodeError> {
        let at = self.pos();
        let n = self.i32(&format!("the {what} count"))?;
        let n = usize::try_from(n).map_err(|_| de(at, format!("negative {what} count {n}")))?;
        if n.saturating_mul(min_bytes) > self.remaining() {
            return Err(de(
                at,
                format!("{n} {what} need at least {} bytes, {} remain", n.saturating_mul(min_bytes), self.remaining()),
            ));
        }
        Ok(n)
    }
}

/// The message id and payload of a datagram (the header's byte count must match the datagram).
pub fn split_packet(b: &[u8]) -> Result<(u16, &[u8]), DecodeError> {
    if b.len() < HEADER_BYTES {
        return Err(de(0, format!("a datagram of {} bytes is shorter than the 4-byte header", b.len())));
    }
    let id = u16::from_le_bytes([b[0], b[1]]);
    let n = usize::from(u16::from_le_bytes([b[2], b[3]]));
    if n != b.len() - HEADER_BYTES {
        return Err(de(2, format!("message {id}: header says {n} payload bytes, the datagram has {}", b.len() - 4)));
    }
    Ok((id, &b[HEADER_BYTES..]))
}

/// A datagram: header (`id`, payload length) + payload (payloads over 65535 bytes are cut).
#[must_use]
pub fn encode_packet(id: u16, payload: &[u8]) -> Vec<u8> {
    let n = payload.len().min(usize::from(u16::MAX));
    let mut out = Vec::with_capacity(HEADER_BYTES + n);
    out.extend(id.to_le_bytes());
    out.extend(u16::try_from(n).unwrap_or(u16::MAX).to_le_bytes());
    out.extend(&payload[..n]);
    out
}

/// The connect request a client sends: `"Ping"` + NUL (payloads are ignored by servers that do not use it).
#[must_use]
pub fn encode_connect() -> Vec<u8> {
    encode_packet(msg::CONNECT, b"Ping\0")
}

/// The server-info reply (`sSender` and, from NatNet 3.0, the server fields).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ServerInfo {
    /// Application name (`Motive`, `NatNetLib`).
    pub app_name: String,
    /// Application version (major, minor, build, revision).
    pub app_version: [u8; 4],
    /// NatNet version of the stream.
    pub natnet_version: [u8; 4],
    /// High-resolution clock frequency, Hz (NatNet ≥ 3.0 servers).
    pub clock_frequency_hz: Option<u64>,
    /// Data port of the server (NatNet ≥ 3.0 servers).
    pub data_port: Option<u16>,
    /// Whether the server streams multicast, and to which group (NatNet ≥ 3.0 servers).
    pub multicast: Option<(bool, Ipv4Addr)>,
}

impl ServerInfo {
    /// `natnet_version` as a [`Version`].
    #[must_use]
    pub fn version(&self) -> Version {
        Version::new(self.natnet_version[0], self.natnet_version[1])
    }
}

/// Decodes a server-info datagram (header included).
pub fn decode_server_info(b: &[u8]) -> Result<ServerInfo, DecodeError> {
    let (id, p) = split_packet(b)?;
    if id != msg::SERVER_INFO {
        return Err(de(0, format!("expected message 1 (server info), found {id}")));
    }
    let mut r = Reader::new(p, HEADER_BYTES);
    let name: [u8; 256] = r.take("the 256-byte application name")?;
    let end = name.iter().position(|&c| c == 0).unwrap_or(name.len());
    let mut info = ServerInfo {
        app_name: String::from_utf8_lossy(&name[..end]).into_owned(),
        app_version: r.take("the application version")?,
        natnet_version: r.take("the NatNet version")?,
        ..ServerInfo::default()
    };
    if r.remaining() >= 15 {
        info.clock_frequency_hz = Some(r.u64("the clock frequency")?);
        info.data_port = Some(u16::from_le_bytes(r.take("the data port")?));
        let [m] = r.take::<1>("the multicast flag")?;
        let g = r.take::<4>("the multicast group")?;
        info.multicast = Some((m != 0, Ipv4Addr::from(g)));
    }
    Ok(info)
}

/// A server-info datagram (what the loopback server sends; `server` adds the NatNet ≥ 3.0 fields).
#[must_use]
pub fn encode_server_info(
    app_name: &str,
    app_version: [u8; 4],
    natnet_version: [u8; 4],
    server: Option<(u16, bool, Ipv4Addr)>,
) -> Vec<u8> {
    let mut p = vec![0u8; 256];
    let n = app_name.len().min(255);
    p[..n].copy_from_slice(&app_name.as_bytes()[..n]);
    p.extend(app_version);
    p.extend(natnet_version);
    if let Some((port, multicast, group)) = server {
        p.extend(1_000_000_000u64.to_le_bytes());
        p.extend(port.to_le_bytes());
        p.push(u8::from(multicast));
        p.extend(group.octets());
    }
    encode_packet(msg::SERVER_INFO, &p)
}

/// A named marker set of a frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct MarkerSet {
    /// The set (model) name; Motive ≤ 2.x adds a set named `all` with every labeled marker.
    pub name: String,
    /// Positions, m.
    pub markers: Vec<[f32; 3]>,
}

/// A rigid body of a frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RigidBody {
    /// Streaming id.
    pub id: i32,
    /// Position, m.
    pub position: [f32; 3],
    /// Orientation quaternion (x, y, z, w).
    pub orientation: [f32; 4],
    /// Marker positions (NatNet < 3.0 only; later they are in the model definitions).
    pub markers: Vec<[f32; 3]>,
    /// Mean marker error, m (NatNet ≥ 2.0).
    pub mean_error: f32,
    /// Tracking valid (params bit 0, NatNet ≥ 2.6; `true` before).
    pub tracking_valid: bool,
}

/// A skeleton of a frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Skeleton {
    /// Skeleton id.
    pub id: i32,
    /// Its bones.
    pub rigid_bodies: Vec<RigidBody>,
}

/// Labeled-marker params bits.
pub mod marker_param {
    /// The marker is occluded (its position is a prediction or the last known one).
    pub const OCCLUDED: i16 = 0x01;
    /// Position solved from the point cloud.
    pub const POINT_CLOUD_SOLVED: i16 = 0x02;
    /// Position solved from the model.
    pub const MODEL_SOLVED: i16 = 0x04;
    /// The marker belongs to a model (NatNet ≥ 3.0).
    pub const HAS_MODEL: i16 = 0x08;
    /// Unlabeled marker (NatNet ≥ 3.0).
    pub const UNLABELED: i16 = 0x10;
    /// Active marker (NatNet ≥ 3.0).
    pub const ACTIVE: i16 = 0x20;
}

/// A labeled marker of a frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LabeledMarker {
    /// `model id << 16 | marker id`.
    pub id: i32,
    /// Position, m.
    pub position: [f32; 3],
    /// Marker size, m.
    pub size: f32,
    /// [`marker_param`] bits (NatNet ≥ 2.6, 0 before).
    pub params: i16,
    /// Residual, m (NatNet ≥ 3.0, 0 before).
    pub residual: f32,
}

impl LabeledMarker {
    /// The model (rigid body, skeleton, asset) id.
    #[must_use]
    pub fn model_id(&self) -> u16 {
        (self.id as u32 >> 16) as u16
    }
    /// The marker id within its model.
    #[must_use]
    pub fn marker_id(&self) -> u16 {
        (self.id as u32 & 0xFFFF) as u16
    }
    /// Whether the occluded bit is set.
    #[must_use]
    pub fn occluded(&self) -> bool {
        self.params & marker_param::OCCLUDED != 0
    }
}

/// A force plate or device: per channel, the samples of this frame.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Analog {
    /// Id.
    pub id: i32,
    /// Channels × samples.
    pub channels: Vec<Vec<f32>>,
}

/// A decoded frame of data (message 7).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FrameOfData {
    /// Motive frame number.
    pub frame_number: i32,
    /// Named marker sets.
    pub marker_sets: Vec<MarkerSet>,
    /// Unlabeled ("other") markers, m.
    pub unlabeled_markers: Vec<[f32; 3]>,
    /// Rigid bodies.
    pub rigid_bodies: Vec<RigidBody>,
    /// Skeletons (NatNet ≥ 2.1).
    pub skeletons: Vec<Skeleton>,
    /// Assets (NatNet ≥ 4.1; counted, their content skipped).
    pub assets: usize,
    /// Labeled markers (NatNet ≥ 2.3).
    pub labeled_markers: Vec<LabeledMarker>,
    /// Force plates (NatNet ≥ 2.9).
    pub force_plates: Vec<Analog>,
    /// Devices (NatNet ≥ 2.11).
    pub devices: Vec<Analog>,
    /// SMPTE timecode.
    pub timecode: u32,
    /// Timecode subframe.
    pub timecode_sub: u32,
    /// Timestamp, s since the server started (`f32` before NatNet 2.7).
    pub timestamp_s: f64,
    /// Camera mid-exposure, data-received and transmit stamps (high-resolution clock ticks, NatNet ≥ 3.0).
    pub stamps: Option<[u64; 3]>,
    /// Precision timestamp: seconds and fraction (NatNet ≥ 4.1).
    pub precision_timestamp: Option<(u32, u32)>,
    /// Frame params (bit 0 recording, bit 1 tracked models changed; NatNet ≥ 2.6).
    pub params: i16,
    /// Bytes after the frame (an end-of-data tag of 4 zero bytes is usual).
    pub trailing_bytes: usize,
}

impl FrameOfData {
    /// Motive is recording (params bit 0).
    #[must_use]
    pub fn recording(&self) -> bool {
        self.params & 0x01 != 0
    }
    /// The tracked models changed (params bit 1): the model definitions should be asked again.
    #[must_use]
    pub fn models_changed(&self) -> bool {
        self.params & 0x02 != 0
    }
}

/// The section byte size of NatNet ≥ 4.1 (after a count), checked when the section ends.
fn section_size(r: &mut Reader<'_>, v: Version, what: &str) -> Result<Option<(usize, usize)>, DecodeError> {
    if !v.at_least(4, 1) {
        return Ok(None);
    }
    let at = r.pos();
    let n = r.i32(&format!("the byte size of the {what} section"))?;
    let n = usize::try_from(n).map_err(|_| de(at, format!("negative {what} section size {n}")))?;
    if n > r.remaining() {
        return Err(de(at, format!("{what} section of {n} bytes, {} remain", r.remaining())));
    }
    Ok(Some((at, r.pos() + n)))
}

fn section_end(r: &Reader<'_>, size: Option<(usize, usize)>, what: &str) -> Result<(), DecodeError> {
    match size {
        Some((at, end)) if end != r.pos() => Err(de(
            at,
            format!("the {what} section size says it ends at byte {end}, its content ends at byte {}", r.pos()),
        )),
        _ => Ok(()),
    }
}

fn rigid_body(r: &mut Reader<'_>, v: Version) -> Result<RigidBody, DecodeError> {
    let mut rb = RigidBody { id: r.i32("the rigid body id")?, tracking_valid: true, ..RigidBody::default() };
    rb.position = r.vec3("the rigid body position")?;
    rb.orientation =
        [r.f32("the quaternion")?, r.f32("the quaternion")?, r.f32("the quaternion")?, r.f32("the quaternion")?];
    if v.major < 3 {
        let n = r.count("rigid body markers", 12)?;
        for _ in 0..n {
            rb.markers.push(r.vec3("a rigid body marker")?);
        }
        if v.major >= 2 {
            r.skip(4 * n, "the rigid body marker ids")?;
            r.skip(4 * n, "the rigid body marker sizes")?;
        }
    }
    if v.major >= 2 {
        rb.mean_error = r.f32("the rigid body mean error")?;
    }
    if v.at_least(2, 6) {
        rb.tracking_valid = r.i16("the rigid body params")? & 0x01 != 0;
    }
    Ok(rb)
}

fn analogs(r: &mut Reader<'_>, v: Version, what: &str) -> Result<Vec<Analog>, DecodeError> {
    let n = r.count(what, 8)?;
    let size = section_size(r, v, what)?;
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let id = r.i32("the id")?;
        let nc = r.count("channels", 4)?;
        let mut channels = Vec::with_capacity(nc);
        for _ in 0..nc {
            let ns = r.count("channel samples", 4)?;
            let mut c = Vec::with_capacity(ns);
            for _ in 0..ns {
                c.push(r.f32("a channel sample")?);
            }
            channels.push(c);
        }
        out.push(Analog { id, channels });
    }
    section_end(r, size, what)?;
    Ok(out)
}

/// Decodes a frame-of-data datagram (header included) of NatNet `v` (see the module table).
pub fn decode_frame(b: &[u8], v: Version) -> Result<FrameOfData, DecodeError> {
    let (id, p) = split_packet(b)?;
    if id != msg::FRAME_OF_DATA {
        return Err(de(0, format!("expected message 7 (frame of data), found {id}")));
    }
    let mut r = Reader::new(p, HEADER_BYTES);
    let mut f = FrameOfData { frame_number: r.i32("the frame number")?, ..FrameOfData::default() };

    let n = r.count("marker sets", 5)?;
    let size = section_size(&mut r, v, "marker set")?;
    for _ in 0..n {
        let name = r.string("a marker set name")?;
        let nm = r.count("markers", 12)?;
        let mut markers = Vec::with_capacity(nm);
        for _ in 0..nm {
            markers.push(r.vec3("a marker position")?);
        }
        f.marker_sets.push(MarkerSet { name, markers });
    }
    section_end(&r, size, "marker set")?;

    let n = r.count("unlabeled markers", 12)?;
    let size = section_size(&mut r, v, "unlabeled marker")?;
    for _ in 0..n {
        f.unlabeled_markers.push(r.vec3("an unlabeled marker position")?);
    }
    section_end(&r, size, "unlabeled marker")?;

    let n = r.count("rigid bodies", 32)?;
    let size = section_size(&mut r, v, "rigid body")?;
    for _ in 0..n {
        f.rigid_bodies.push(rigid_body(&mut r, v)?);
    }
    section_end(&r, size, "rigid body")?;

    if v.at_least(2, 1) {
        let n = r.count("skeletons", 8)?;
        let size = section_size(&mut r, v, "skeleton")?;
        for _ in 0..n {
            let id = r.i32("the skeleton id")?;
            let nb = r.count("skeleton rigid bodies", 32)?;
            let mut bodies = Vec::with_capacity(nb);
            for _ in 0..nb {
                bodies.push(rigid_body(&mut r, v)?);
            }
            f.skeletons.push(Skeleton { id, rigid_bodies: bodies });
        }
        section_end(&r, size, "skeleton")?;
    }

    if v.at_least(4, 1) {
        f.assets = r.count("assets", 0)?;
        if let Some((_, end)) = section_size(&mut r, v, "asset")? {
            r.skip(end - r.pos(), "the asset section")?;
        }
    }

    if v.at_least(2, 3) {
        let each = 20 + if v.at_least(2, 6) { 2 } else { 0 } + if v.major >= 3 { 4 } else { 0 };
        let n = r.count("labeled markers", each)?;
        let size = section_size(&mut r, v, "labeled marker")?;
        for _ in 0..n {
            let mut m = LabeledMarker { id: r.i32("the labeled marker id")?, ..LabeledMarker::default() };
            m.position = r.vec3("the labeled marker position")?;
            m.size = r.f32("the labeled marker size")?;
            if v.at_least(2, 6) {
                m.params = r.i16("the labeled marker params")?;
            }
            if v.major >= 3 {
                m.residual = r.f32("the labeled marker residual")?;
            }
            f.labeled_markers.push(m);
        }
        section_end(&r, size, "labeled marker")?;
    }
    if v.at_least(2, 9) {
        f.force_plates = analogs(&mut r, v, "force plates")?;
    }
    if v.at_least(2, 11) {
        f.devices = analogs(&mut r, v, "devices")?;
    }

    f.timecode = r.u32("the timecode")?;
    f.timecode_sub = r.u32("the timecode subframe")?;
    f.timestamp_s = if v.at_least(2, 7) { r.f64("the f64 timestamp")? } else { f64::from(r.f32("the f32 timestamp")?) };
    if v.major >= 3 {
        f.stamps = Some([r.u64("the mid-exposure stamp")?, r.u64("the data stamp")?, r.u64("the transmit stamp")?]);
    }
    if v.at_least(4, 1) {
        f.precision_timestamp = Some((r.u32("the precision timestamp")?, r.u32("the precision fraction")?));
    }
    if v.at_least(2, 6) {
        f.params = r.i16("the frame params")?;
    }
    f.trailing_bytes = r.remaining();
    Ok(f)
}

struct Writer(Vec<u8>);

impl Writer {
    fn i32(&mut self, x: i32) {
        self.0.extend(x.to_le_bytes());
    }
    fn n(&mut self, n: usize) {
        self.i32(i32::try_from(n).unwrap_or(i32::MAX));
    }
    fn f32(&mut self, x: f32) {
        self.0.extend(x.to_le_bytes());
    }
    fn vec3(&mut self, p: &[f32; 3]) {
        p.iter().for_each(|&c| self.f32(c));
    }
    fn string(&mut self, s: &str) {
        self.0.extend(s.as_bytes().iter().filter(|&&c| c != 0));
        self.0.push(0);
    }
    /// A count, then (≥ 4.1) a size placeholder; returns where to patch it.
    fn section(&mut self, n: usize, v: Version) -> Option<usize> {
        self.n(n);
        v.at_least(4, 1).then(|| {
            self.i32(0);
            self.0.len()
        })
    }
    fn end(&mut self, start: Option<usize>) {
        if let Some(s) = start {
            let size = i32::try_from(self.0.len() - s).unwrap_or(i32::MAX).to_le_bytes();
            self.0[s - 4..s].copy_from_slice(&size);
        }
    }
    fn rigid_body(&mut self, rb: &RigidBody, v: Version) {
        self.i32(rb.id);
        self.vec3(&rb.position);
        rb.orientation.iter().for_each(|&c| self.f32(c));
        if v.major < 3 {
            self.n(rb.markers.len());
            rb.markers.iter().for_each(|m| self.vec3(m));
            if v.major >= 2 {
                (0..rb.markers.len()).for_each(|k| self.n(k + 1));
                rb.markers.iter().for_each(|_| self.f32(0.01));
            }
        }
        if v.major >= 2 {
            self.f32(rb.mean_error);
        }
        if v.at_least(2, 6) {
            self.0.extend(i16::from(rb.tracking_valid).to_le_bytes());
        }
    }
    fn analogs(&mut self, items: &[Analog], v: Version) {
        let s = self.section(items.len(), v);
        for a in items {
            self.i32(a.id);
            self.n(a.channels.len());
            for c in &a.channels {
                self.n(c.len());
                c.iter().for_each(|&x| self.f32(x));
            }
        }
        self.end(s);
    }
}

/// A frame-of-data datagram of NatNet `v` (the inverse of [`decode_frame`]; fields the version does not
/// carry are left out, assets are written as an empty section, 4 zero bytes end the frame). Frames
/// larger than a datagram can carry are cut (and will not decode).
#[must_use]
pub fn encode_frame(f: &FrameOfData, v: Version) -> Vec<u8> {
    let mut w = Writer(Vec::with_capacity(256));
    w.i32(f.frame_number);
    let s = w.section(f.marker_sets.len(), v);
    for set in &f.marker_sets {
        w.string(&set.name);
        w.n(set.markers.len());
        set.markers.iter().for_each(|m| w.vec3(m));
    }
    w.end(s);
    let s = w.section(f.unlabeled_markers.len(), v);
    f.unlabeled_markers.iter().for_each(|m| w.vec3(m));
    w.end(s);
    let s = w.section(f.rigid_bodies.len(), v);
    f.rigid_bodies.iter().for_each(|rb| w.rigid_body(rb, v));
    w.end(s);
    if v.at_least(2, 1) {
        let s = w.section(f.skeletons.len(), v);
        for sk in &f.skeletons {
            w.i32(sk.id);
            w.n(sk.rigid_bodies.len());
            sk.rigid_bodies.iter().for_each(|rb| w.rigid_body(rb, v));
        }
        w.end(s);
    }
    if v.at_least(4, 1) {
        let s = w.section(0, v);
        w.end(s);
    }
    if v.at_least(2, 3) {
        let s = w.section(f.labeled_markers.len(), v);
        for m in &f.labeled_markers {
            w.i32(m.id);
            w.vec3(&m.position);
            w.f32(m.size);
            if v.at_least(2, 6) {
                w.0.extend(m.params.to_le_bytes());
            }
            if v.major >= 3 {
                w.f32(m.residual);
            }
        }
        w.end(s);
    }
    if v.at_least(2, 9) {
        w.analogs(&f.force_plates, v);
    }
    if v.at_least(2, 11) {
        w.analogs(&f.devices, v);
    }
    w.0.extend(f.timecode.to_le_bytes());
    w.0.extend(f.timecode_sub.to_le_bytes());
    if v.at_least(2, 7) {
        w.0.extend(f.timestamp_s.to_le_bytes());
    } else {
        w.f32(f.timestamp_s as f32);
    }
    if v.major >= 3 {
        for s in f.stamps.unwrap_or_default() {
            w.0.extend(s.to_le_bytes());
        }
    }
    if v.at_least(4, 1) {
        let (s, frac) = f.precision_timestamp.unwrap_or_default();
        w.0.extend(s.to_le_bytes());
        w.0.extend(frac.to_le_bytes());
    }
    if v.at_least(2, 6) {
        w.0.extend(f.params.to_le_bytes());
    }
    w.i32(0); // end-of-data tag
    encode_packet(msg::FRAME_OF_DATA, &w.0)
}

/// A marker-set description.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct MarkerSetDescription {
    /// Set name (as in the frames' marker sets).
    pub name: String,
    /// Marker names, in the order of the frames' positions.
    pub markers: Vec<String>,
}

/// Decoded model definitions (message 5): the marker sets; rigid bodies and skeletons are parsed past.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ModelDefs {
    /// Marker-set descriptions.
    pub marker_sets: Vec<MarkerSetDescription>,
    /// Rigid-body names and ids (top-level ones).
    pub rigid_bodies: Vec<(String, i32)>,
    /// Descriptions skipped (other types).
    pub skipped: usize,
    /// False when a description of another type ended the parse (NatNet < 4.1 gives no size to skip by).
    pub complete: bool,
}

fn rigid_body_description(r: &mut Reader<'_>, v: Version) -> Result<(String, i32), DecodeError> {
    let name = if v.major >= 2 { r.string("the rigid body name")? } else { String::new() };
    let id = r.i32("the rigid body id")?;
    r.i32("the parent id")?;
    r.vec3("the rigid body offset")?;
    if v.major >= 3 {
        let n = r.count("rigid body markers", 16)?;
        r.skip(16 * n, "the rigid body marker offsets and labels")?;
        if v.major >= 4 {
            for _ in 0..n {
                r.string("a rigid body marker name")?;
            }
        }
    }
    Ok((name, id))
}

/// Decodes a model-definition datagram (header included) of NatNet `v`.
pub fn decode_model_defs(b: &[u8], v: Version) -> Result<ModelDefs, DecodeError> {
    let (id, p) = split_packet(b)?;
    if id != msg::MODEL_DEF {
        return Err(de(0, format!("expected message 5 (model definitions), found {id}")));
    }
    let mut r = Reader::new(p, HEADER_BYTES);
    let n = r.count("data descriptions", 4)?;
    let mut out = ModelDefs { complete: true, ..ModelDefs::default() };
    for _ in 0..n {
        let at = r.pos();
        let kind = r.i32("the data description type")?;
        let size = section_size(&mut r, v, "data description")?;
        match kind {
            0 => {
                let name = r.string("the marker set name")?;
                let nm = r.count("marker names", 1)?;
                let mut markers = Vec::with_capacity(nm);
                for _ in 0..nm {
                    markers.push(r.string("a marker name")?);
                }
                out.marker_sets.push(MarkerSetDescription { name, markers });
            }
            1 => out.rigid_bodies.push(rigid_body_description(&mut r, v)?),
            2 => {
                r.string("the skeleton name")?;
                r.i32("the skeleton id")?;
                let nb = r.count("skeleton rigid bodies", 20)?;
                for _ in 0..nb {
                    rigid_body_description(&mut r, v)?;
                }
            }
            _ => {
                let Some((_, end)) = size else {
                    if !(0..=6).contains(&kind) {
                        return Err(de(at, format!("unknown data description type {kind}")));
                    }
                    out.complete = false;
                    return Ok(out);
                };
                out.skipped += 1;
                r.skip(end - r.pos(), "a data description")?;
            }
        }
        if let Some((_, end)) = size {
            if r.pos() > end {
                return Err(de(at, format!("data description of type {kind} runs past its size (to byte {end})")));
            }
            r.skip(end - r.pos(), "the rest of a data description")?;
        }
    }
    Ok(out)
}

/// A model-definition datagram listing marker sets (what the loopback server sends).
#[must_use]
pub fn encode_model_defs(marker_sets: &[MarkerSetDescription], v: Version) -> Vec<u8> {
    let mut w = Writer(Vec::new());
    w.n(marker_sets.len());
    for s in marker_sets {
        w.i32(0);
        let start = w.section_size_placeholder(v);
        w.string(&s.name);
        w.n(s.markers.len());
        s.markers.iter().for_each(|m| w.string(m));
        w.end(start);
    }
    encode_packet(msg::MODEL_DEF, &w.0)
}

impl Writer {
    fn section_size_placeholder(&mut self, v: Version) -> Option<usize> {
        v.at_least(4, 1).then(|| {
            self.i32(0);
            self.0.len()
        })
    }
}

/// Settings of a [`NatnetClient`].
#[derive(Clone, Debug, PartialEq)]
pub struct NatnetOptions {
    /// Command port of the server.
    pub command_port: u16,
    /// Local port the frames arrive on; 0 = the command socket (unicast) or [`DEFAULT_DATA_PORT`] (multicast).
    pub data_port: u16,
    /// Local address the sockets bind to (and the multicast interface).
    pub local_address: IpAddr,
    /// Multicast group to join; `None` = unicast.
    pub multicast: Option<Ipv4Addr>,
    /// Stream version instead of the server-info one.
    pub version: Option<Version>,
    /// Longest wait for the server-info and model-definition replies.
    pub timeout: Duration,
    /// End the stream after this long without a frame (`None` = never).
    pub idle_timeout: Option<Duration>,
}

impl Default for NatnetOptions {
    fn default() -> Self {
        Self {
            command_port: DEFAULT_COMMAND_PORT,
            data_port: 0,
            local_address: IpAddr::V4(Ipv4Addr::UNSPECIFIED),
            multicast: None,
            version: None,
            timeout: Duration::from_secs(5),
            idle_timeout: None,
        }
    }
}

/// Poll interval of the streaming loop (a stop request is seen within this time).
const POLL: Duration = Duration::from_millis(100);
/// Keep-alive interval of a unicast client.
const KEEP_ALIVE: Duration = Duration::from_secs(1);
/// Largest datagram.
const MAX_DATAGRAM: usize = 65_536;

/// A NatNet client streaming marker frames (a live [`FrameSource`]).
///
/// Session: a connect request from the command socket → the server-info reply (its NatNet version selects
/// the frame layout, unless [`NatnetOptions::version`] overrides it); unicast with a separate data port: a
/// keep-alive from the data socket tells the server where to send frames (repeated every second); a
/// model-definition request → marker-set descriptions (marker names). Frames that arrive during the
/// hand-shake on the command socket are kept and delivered first.
///
/// Frames: the markers of every named marker set except Motive's aggregate `all`, in stream order
/// (without marker sets: the labeled markers, named `L<model>_<marker>`). Names: the description's marker
/// name (prefixed `<set>:` when there are several sets and it fits in 32 bytes), else `<set>_<k>`
/// (1-based). `frame_number` = NatNet frame, `time_s` = NatNet timestamp (s), positions in m; a marker with
/// a non-finite coordinate or exactly at the origin (how marker-set data carries a marker without a
/// position) is NaN with `valid = 0`. Datagrams that do not decode are skipped and counted
/// ([`NatnetClient::malformed_packets`]).
#[derive(Debug)]
pub struct NatnetClient {
    server: SocketAddr,
    cmd: UdpSocket,
    data: Option<UdpSocket>,
    opts: NatnetOptions,
    info: ServerInfo,
    version: Version,
    descriptions: HashMap<String, Vec<String>>,
    described_markers: usize,
    layout: Vec<(String, usize)>,
    names: Vec<Name>,
    pending: VecDeque<(Vec<u8>, i64)>,
    buf: Vec<u8>,
    frames: u64,
    malformed: u64,
    last_keep_alive: Instant,
    last_frame: Instant,
}

impl NatnetClient {
    /// Connects to the NatNet server `host` (command port in `opts`), reads its version and marker names.
    pub fn connect(host: &str, opts: NatnetOptions) -> Result<Self, Error> {
        let hp = if host.contains(':') {
            format!("[{host}]:{}", opts.command_port)
        } else {
            format!("{host}:{}", opts.command_port)
        };
        let dev = |m: String| Error::Device { device: format!("NatNet {hp}"), message: m };
        let server = (host, opts.command_port)
            .to_socket_addrs()
            .map_err(|e| dev(format!("cannot resolve: {e}")))?
            .find(|a| a.is_ipv4() == opts.local_address.is_ipv4())
            .ok_or_else(|| dev(format!("no address of the family of local address {}", opts.local_address)))?;
        let cmd = UdpSocket::bind((opts.local_address, 0))
            .map_err(|e| dev(format!("cannot bind a command socket on {}: {e}", opts.local_address)))?;
        cmd.set_read_timeout(Some(POLL)).map_err(|e| dev(format!("socket setup: {e}")))?;
        let data = match opts.multicast {
            Some(group) => {
                let port = if opts.data_port == 0 { DEFAULT_DATA_PORT } else { opts.data_port };
                let s = UdpSocket::bind((Ipv4Addr::UNSPECIFIED, port))
                    .map_err(|e| dev(format!("cannot bind the data port {port}: {e}")))?;
                let iface = match opts.local_address {
                    IpAddr::V4(a) => a,
                    IpAddr::V6(_) => Ipv4Addr::UNSPECIFIED,
                };
                s.join_multicast_v4(&group, &iface)
                    .map_err(|e| dev(format!("cannot join the multicast group {group} on {iface}: {e}")))?;
                Some(s)
            }
            None if opts.data_port != 0 => Some(
                UdpSocket::bind((opts.local_address, opts.data_port))
                    .map_err(|e| dev(format!("cannot bind the data port {}: {e}", opts.data_port)))?,
            ),
            None => None,
        };
        if let Some(d) = &data {
            d.set_read_timeout(Some(POLL)).map_err(|e| dev(format!("socket setup: {e}")))?;
        }
        let now = Instant::now();
        let mut c = Self {
            server,
            cmd,
            data,
            version: Version::new(0, 0),
            opts,
            info: ServerInfo::default(),
            descriptions: HashMap::new(),
            described_markers: 0,
            layout: Vec::new(),
            names: Vec::new(),
            pending: VecDeque::new(),
            buf: vec![0u8; MAX_DATAGRAM],
            frames: 0,
            malformed: 0,
            last_keep_alive: now,
            last_frame: now,
        };
        c.handshake()?;
        Ok(c)
    }

    /// The server-info reply.
    #[must_use]
    pub fn server_info(&self) -> &ServerInfo {
        &self.info
    }

    /// The NatNet version frames are decoded with.
    #[must_use]
    pub fn version(&self) -> Version {
        self.version
    }

    /// Marker names per marker set, from the model definitions (empty when the server sent none).
    #[must_use]
    pub fn descriptions(&self) -> &HashMap<String, Vec<String>> {
        &self.descriptions
    }

    /// Datagrams skipped because they did not decode.
    #[must_use]
    pub fn malformed_packets(&self) -> u64 {
        self.malformed
    }

    fn device_error(&self, message: impl Into<String>) -> Error {
        Error::Device { device: self.describe(), message: message.into() }
    }

    fn send_cmd(&self, bytes: &[u8]) -> Result<(), Error> {
        self.cmd.send_to(bytes, self.server).map(|_| ()).map_err(|e| self.device_error(format!("send failed: {e}")))
    }

    fn keep_alive(&mut self) {
        self.last_keep_alive = Instant::now();
        if self.opts.multicast.is_some() {
            return;
        }
        let ka = encode_packet(msg::KEEP_ALIVE, &[]);
        let _ = match &self.data {
            Some(d) => d.send_to(&ka, self.server),
            None => self.cmd.send_to(&ka, self.server),
        };
    }

    /// Waits on the command socket for message `want` (resending `request` every second); frames arriving
    /// meanwhile are queued. `Ok(None)` on timeout or an unrecognized-request reply.
    fn await_reply(&mut self, want: u16, request: &[u8]) -> Result<Option<Vec<u8>>, Error> {
        let start = Instant::now();
        let mut sent = start;
        self.send_cmd(request)?;
        while start.elapsed() < self.opts.timeout {
            if sent.elapsed() >= Duration::from_secs(1) {
                self.send_cmd(request)?;
                sent = Instant::now();
            }
            let n = match self.cmd.recv_from(&mut self.buf) {
                Ok((n, from)) if from.ip() == self.server.ip() => n,
                Ok(_) => continue,
                Err(e) if is_timeout(&e) => continue,
                Err(e) => return Err(self.device_error(format!("receive failed: {e}"))),
            };
            let d = self.buf[..n].to_vec();
            match split_packet(&d) {
                Ok((id, _)) if id == want => return Ok(Some(d)),
                Ok((msg::UNRECOGNIZED, _)) => return Ok(None),
                Ok((msg::FRAME_OF_DATA, _)) => self.pending.push_back((d, monotonic_ns())),
                _ => {}
            }
        }
        Ok(None)
    }

    fn handshake(&mut self) -> Result<(), Error> {
        let Some(reply) = self.await_reply(msg::SERVER_INFO, &encode_connect())? else {
            return Err(self.device_error(format!(
                "no server-info reply to the connect request within {:.1} s (is Motive streaming, the command \
                 port right?)",
                self.opts.timeout.as_secs_f64()
            )));
        };
        self.info = decode_server_info(&reply).map_err(|e| self.device_error(format!("server info: {e}")))?;
        self.version = self.opts.version.unwrap_or_else(|| self.info.version());
        if !self.version.at_least(2, 0) {
            return Err(self.device_error(format!(
                "NatNet version {} is not supported (2.0 or later; set natnet-version to override)",
                self.version
            )));
        }
        self.keep_alive();
        self.request_model_defs(true)
    }

    /// Asks for the model definitions; `blocking` waits for them (else the reply is handled when it comes).
    fn request_model_defs(&mut self, blocking: bool) -> Result<(), Error> {
        let req = encode_packet(msg::REQUEST_MODEL_DEF, &[]);
        if !blocking {
            return self.send_cmd(&req);
        }
        match self.await_reply(msg::MODEL_DEF, &req)? {
            Some(d) => self.apply_model_defs(&d),
            None => {
                tracing::warn!("{}: no model definitions; markers are named after their marker sets", self.describe())
            }
        }
        Ok(())
    }

    fn apply_model_defs(&mut self, d: &[u8]) {
        match decode_model_defs(d, self.version) {
            Ok(m) => {
                self.described_markers =
                    m.marker_sets.iter().filter(|s| !s.name.eq_ignore_ascii_case("all")).map(|s| s.markers.len()).sum();
                self.descriptions = m.marker_sets.into_iter().map(|s| (s.name, s.markers)).collect();
                self.layout.clear();
            }
            Err(e) => {
                self.malformed += 1;
                tracing::warn!("{}: model definitions do not decode: {e}", self.describe());
            }
        }
    }

    /// The marker names of a frame with these sets (cached while the layout does not change).
    fn update_names(&mut self, sets: &[&MarkerSet]) {
        if self.layout.len() == sets.len()
            && self.layout.iter().zip(sets).all(|((n, k), s)| *n == s.name && *k == s.markers.len())
        {
            return;
        }
        self.layout = sets.iter().map(|s| (s.name.clone(), s.markers.len())).collect();
        self.names.clear();
        let several = sets.len() > 1;
        for s in sets {
            let labels = self.descriptions.get(&s.name);
            for k in 0..s.markers.len() {
                let label = labels.and_then(|l| l.get(k));
                let name = match label {
                    Some(l) if several => Name::new(&format!("{}:{l}", s.name)).or_else(|| Name::new(l)),
                    Some(l) => Name::new(l),
                    None => None,
                }
                .or_else(|| Name::new(&format!("{}_{}", s.name, k + 1)))
                .unwrap_or_else(|| fallback_name(self.names.len()));
                self.names.push(name);
            }
        }
    }

    /// Fills `frame` from a decoded frame.
    fn fill(&mut self, f: &FrameOfData, received_ns: i64, frame: &mut Frame) {
        frame.frame_number = u64::try_from(f.frame_number).unwrap_or(0);
        frame.time_s = f.timestamp_s;
        frame.host_receive_ns = Some(received_ns);
        frame.markers.clear();
        let sets: Vec<&MarkerSet> = f.marker_sets.iter().filter(|s| !s.name.eq_ignore_ascii_case("all")).collect();
        if sets.is_empty() {
            for m in &f.labeled_markers {
                let name = Name::new(&format!("L{}_{}", m.model_id(), m.marker_id())).unwrap_or(Name::EMPTY);
                let p = if m.occluded() { [f32::NAN; 3] } else { m.position };
                frame.markers.push(marker(name, to_m(p)));
            }
            return;
        }
        self.update_names(&sets);
        let mut k = 0;
        for s in sets {
            for p in &s.markers {
                let name = self.names.get(k).copied().unwrap_or_else(|| fallback_name(k));
                frame.markers.push(marker(name, to_m(*p)));
                k += 1;
            }
        }
    }
}

fn to_m(p: [f32; 3]) -> [f64; 3] {
    if p == [0.0; 3] { [f64::NAN; 3] } else { p.map(f64::from) }
}

fn fallback_name(k: usize) -> Name {
    Name::new(&format!("M{:03}", k + 1)).unwrap_or(Name::EMPTY)
}

fn is_timeout(e: &std::io::Error) -> bool {
    matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted)
}

impl FrameSource for NatnetClient {
    fn describe(&self) -> String {
        let mut s = format!("NatNet {}", self.server);
        if self.version.major > 0 {
            s.push_str(&format!(" (NatNet {}", self.version));
            if !self.info.app_name.is_empty() {
                let v = self.info.app_version;
                s.push_str(&format!(", {} {}.{}.{}", self.info.app_name, v[0], v[1], v[2]));
            }
            s.push(')');
        }
        s
    }

    fn is_replay(&self) -> bool {
        false
    }

    fn max_markers(&self) -> usize {
        self.described_markers.max(1)
    }

    fn next_frame(&mut self, frame: &mut Frame) -> Result<Next, Error> {
        let deadline = Instant::now() + POLL;
        loop {
            let (d, received_ns) = if let Some(p) = self.pending.pop_front() {
                p
            } else {
                if self.last_keep_alive.elapsed() >= KEEP_ALIVE {
                    self.keep_alive();
                }
                if let Some(idle) = self.opts.idle_timeout
                    && self.last_frame.elapsed() >= idle
                {
                    return Ok(Next::End);
                }
                if Instant::now() >= deadline {
                    return Ok(Next::Pending);
                }
                // Replies to a model-definition request made while streaming come on the command socket.
                if self.data.is_some() {
                    let _ = self.cmd.set_nonblocking(true);
                    let got = self.cmd.recv_from(&mut self.buf);
                    let _ = self.cmd.set_nonblocking(false);
                    if let Ok((n, _)) = got
                        && let Ok((msg::MODEL_DEF, _)) = split_packet(&self.buf[..n])
                    {
                        let d = self.buf[..n].to_vec();
                        self.apply_model_defs(&d);
                    }
                }
                let sock = self.data.as_ref().unwrap_or(&self.cmd);
                match sock.recv_from(&mut self.buf) {
                    Ok((n, _)) => (self.buf[..n].to_vec(), monotonic_ns()),
                    Err(e) if is_timeout(&e) => continue,
                    Err(e) => {
                        return Err(self.device_error(format!("receive failed after {} frames: {e}", self.frames)));
                    }
                }
            };
            let id = match split_packet(&d) {
                Ok((id, _)) => id,
                Err(e) => {
                    self.skip_malformed(&e);
                    continue;
                }
            };
            match id {
                msg::FRAME_OF_DATA => {}
                msg::MODEL_DEF => {
                    self.apply_model_defs(&d);
                    continue;
                }
                _ => continue,
            }
            let f = match decode_frame(&d, self.version) {
                Ok(f) => f,
                Err(e) => {
                    self.skip_malformed(&e);
                    continue;
                }
            };
            if f.models_changed() {
                self.request_model_defs(false)?;
            }
            self.fill(&f, received_ns, frame);
            self.frames += 1;
            self.last_frame = Instant::now();
            return Ok(Next::Frame);
        }
    }
}

impl NatnetClient {
    fn skip_malformed(&mut self, e: &DecodeError) {
        if self.malformed == 0 {
            tracing::warn!("{}: skipping a malformed datagram: {e}", self.describe());
        }
        self.malformed += 1;
    }
}

pub mod mock {
    //! A loopback NatNet server of our own for tests (UDP on 127.0.0.1, ephemeral command port): answers
    //! the connect request with a server info of the configured version, the model-definition request with
    //! one marker set (the trial's marker names), and then streams every frame of a [`MarkerTrial`]: one
    //! marker set (positions m as f32; occluded = NaN in the trial → `0, 0, 0`), Motive's aggregate `all`
    //! set, a labeled-marker list (`id` = `1 << 16 | k+1`, occluded bit set for occluded markers), one rigid
    //! body, timestamp = the trial time, frame number = the trial frame. Frames go to the address of the
    //! last keep-alive (else to the connect request's). Streaming starts once the model definitions were
    //! asked for.

    use std::net::{SocketAddr, UdpSocket};
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::thread::JoinHandle;
    use std::time::{Duration, Instant};

    use kinefuse_io::MarkerTrial;

    use super::{
        FrameOfData, LabeledMarker, MarkerSet, MarkerSetDescription, RigidBody, Version, encode_frame,
        encode_model_defs, encode_packet, encode_server_info, marker_param, msg, split_packet,
    };

    /// What the server does besides streaming.
    #[derive(Clone, Debug)]
    pub struct Behaviour {
        /// NatNet version of the stream.
        pub version: Version,
        /// Name of the marker set.
        pub set_name: String,
        /// Answer the model-definition request (else: message 100, unrecognized).
        pub model_defs: bool,
        /// Raw datagrams sent before the frame of that index.
        pub inject: Vec<(usize, Vec<u8>)>,
        /// Frames sent per second (a camera system streams at its frame rate; 0 = as fast as possible).
        pub rate_hz: f64,
    }

    impl Default for Behaviour {
        fn default() -> Self {
            Self {
                version: Version::new(3, 1),
                set_name: "pendulum".into(),
                model_defs: true,
                inject: Vec::new(),
                rate_hz: 2000.0,
            }
        }
    }

    /// A running server (stopped and joined on drop).
    #[derive(Debug)]
    pub struct MockNatnetServer {
        addr: SocketAddr,
        stop: Arc<AtomicBool>,
        done: Arc<AtomicBool>,
        thread: Option<JoinHandle<()>>,
    }

    impl MockNatnetServer {
        /// Binds 127.0.0.1 (ephemeral port) and serves `trial`.
        pub fn start(trial: MarkerTrial, behaviour: Behaviour) -> std::io::Result<Self> {
            let sock = UdpSocket::bind("127.0.0.1:0")?;
            sock.set_read_timeout(Some(Duration::from_millis(5)))?;
            let addr = sock.local_addr()?;
            let stop = Arc::new(AtomicBool::new(false));
            let done = Arc::new(AtomicBool::new(false));
            let (s, d) = (stop.clone(), done.clone());
            let thread = std::thread::spawn(move || {
                serve(&sock, &trial, &behaviour, &s);
                d.store(true, Ordering::SeqCst);
            });
            Ok(Self { addr, stop, done, thread: Some(thread) })
        }

        /// The command address.
        #[must_use]
        pub fn addr(&self) -> SocketAddr {
            self.addr
        }

        /// Every frame was sent.
        #[must_use]
        pub fn finished(&self) -> bool {
            self.done.load(Ordering::SeqCst)
        }
    }

    impl Drop for MockNatnetServer {
        fn drop(&mut self) {
            self.stop.store(true, Ordering::SeqCst);
            if let Some(t) = self.thread.take() {
                let _ = t.join();
            }
        }
    }

    /// The frame of trial row `i`.
    #[must_use]
    pub fn trial_frame(trial: &MarkerTrial, i: usize, set_name: &str) -> FrameOfData {
        let row = trial.positions_m.get(i).map_or(&[][..], Vec::as_slice);
        let pos: Vec<[f64; 3]> =
            (0..trial.marker_names.len()).map(|k| row.get(k).copied().unwrap_or([f64::NAN; 3])).collect();
        let occluded = |p: &[f64; 3]| p.iter().any(|c| !c.is_finite());
        let f32s = |p: &[f64; 3]| if occluded(p) { [0.0; 3] } else { p.map(|c| c as f32) };
        let markers: Vec<[f32; 3]> = pos.iter().map(f32s).collect();
        let visible: Vec<[f32; 3]> = pos.iter().filter(|p| !occluded(p)).map(f32s).collect();
        FrameOfData {
            frame_number: i32::try_from(trial.frame.get(i).copied().unwrap_or(i as u64 + 1)).unwrap_or(i32::MAX),
            marker_sets: vec![
                MarkerSet { name: set_name.into(), markers: markers.clone() },
                MarkerSet { name: "all".into(), markers: visible },
            ],
            rigid_bodies: vec![RigidBody {
                id: 1,
                position: markers.first().copied().unwrap_or_default(),
                orientation: [0.0, 0.0, 0.0, 1.0],
                mean_error: 0.0001,
                tracking_valid: true,
                ..RigidBody::default()
            }],
            labeled_markers: pos
                .iter()
                .zip(&markers)
                .enumerate()
                .map(|(k, (p, m))| LabeledMarker {
                    id: (1 << 16) | i32::try_from(k + 1).unwrap_or(0),
                    position: *m,
                    size: 0.014,
                    params: if occluded(p) { marker_param::OCCLUDED } else { marker_param::POINT_CLOUD_SOLVED },
                    residual: 0.0002,
                })
                .collect(),
            timestamp_s: trial.time_s.get(i).copied().unwrap_or_default(),
            stamps: Some([i as u64 * 10, i as u64 * 10 + 3, i as u64 * 10 + 5]),
            ..FrameOfData::default()
        }
    }

    fn serve(sock: &UdpSocket, trial: &MarkerTrial, b: &Behaviour, stop: &AtomicBool) {
        let v = b.version;
        let mut dest: Option<SocketAddr> = None;
        let mut streaming = false;
        let mut next = 0usize;
        let mut first_sent: Option<Instant> = None;
        let mut buf = vec![0u8; 65_536];
        let desc = MarkerSetDescription { name: b.set_name.clone(), markers: trial.marker_names.clone() };
        while !stop.load(Ordering::SeqCst) {
            // Requests: non-blocking while streaming (a read timeout of a microsecond is rounded up to a
            // scheduler tick, which paced the stream at one frame per tick), else a 5 ms wait.
            let _ = sock.set_nonblocking(streaming);
            if !streaming {
                let _ = sock.set_read_timeout(Some(Duration::from_millis(5)));
            }
            if let Ok((n, from)) = sock.recv_from(&mut buf) {
                match split_packet(&buf[..n]) {
                    Ok((msg::CONNECT, _)) => {
                        dest = Some(from);
                        let _ = sock.send_to(
                            &encode_server_info(
                                "Motive",
                                [3, 0, 1, 0],
                                [v.major, v.minor, 0, 0],
                                Some((1511, false, super::DEFAULT_MULTICAST_GROUP)),
                            ),
                            from,
                        );
                    }
                    Ok((msg::KEEP_ALIVE, _)) => dest = Some(from),
                    Ok((msg::REQUEST_MODEL_DEF, _)) => {
                        let reply = if b.model_defs {
                            encode_model_defs(std::slice::from_ref(&desc), v)
                        } else {
                            encode_packet(msg::UNRECOGNIZED, &[])
                        };
                        let _ = sock.send_to(&reply, from);
                        streaming = true;
                    }
                    Ok(_) => {
                        let _ = sock.send_to(&encode_packet(msg::UNRECOGNIZED, &[]), from);
                    }
                    Err(_) => {}
                }
                continue;
            }
            let Some(to) = dest.filter(|_| streaming) else { continue };
            if next >= trial.time_s.len() {
                return;
            }
            let started = *first_sent.get_or_insert_with(Instant::now);
            if b.rate_hz > 0.0 {
                let due = started + Duration::from_secs_f64(next as f64 / b.rate_hz);
                if let Some(wait) = due.checked_duration_since(Instant::now()) {
                    std::thread::sleep(wait.min(Duration::from_millis(1)));
                    continue;
                }
            }
            for (_, bytes) in b.inject.iter().filter(|(at, _)| *at == next) {
                let _ = sock.send_to(bytes, to);
            }
            let _ = sock.send_to(&encode_frame(&trial_frame(trial, next, &b.set_name), v), to);
            next += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    const V31: Version = Version::new(3, 1);

    /// A NatNet 3.1 frame assembled byte by byte (independently of the encoder).
    fn hand_built_31() -> Vec<u8> {
        let mut p = Vec::new();
        let i = |p: &mut Vec<u8>, x: i32| p.extend(x.to_le_bytes());
        let f = |p: &mut Vec<u8>, x: f32| p.extend(x.to_le_bytes());
        i(&mut p, 42); // frame number
        i(&mut p, 1); // marker sets
        p.extend(b"ms\0");
        i(&mut p, 2);
        [0.1, 0.2, 0.3, 0.0, 0.0, 0.0].iter().for_each(|&x| f(&mut p, x));
        i(&mut p, 1); // unlabeled
        [1.0, 2.0, 3.0].iter().for_each(|&x| f(&mut p, x));
        i(&mut p, 1); // rigid bodies
        i(&mut p, 7);
        [0.5, 0.6, 0.7, 0.0, 0.0, 0.0, 1.0, 0.001].iter().for_each(|&x| f(&mut p, x));
        p.extend(1i16.to_le_bytes());
        i(&mut p, 0); // skeletons
        i(&mut p, 1); // labeled markers
        i(&mut p, (7 << 16) | 2);
        [0.1, 0.2, 0.3, 0.014].iter().for_each(|&x| f(&mut p, x));
        p.extend(1i16.to_le_bytes()); // occluded
        f(&mut p, 0.0005);
        i(&mut p, 1); // force plates
        i(&mut p, 3);
        i(&mut p, 1);
        i(&mut p, 2);
        f(&mut p, 9.5);
        f(&mut p, -1.0);
        i(&mut p, 0); // devices
        p.extend(0x0102_0304u32.to_le_bytes());
        p.extend(5u32.to_le_bytes());
        p.extend(12.5f64.to_le_bytes());
        p.extend([1u64, 2, 3].iter().flat_map(|s| s.to_le_bytes()));
        p.extend(3i16.to_le_bytes());
        i(&mut p, 0); // end of data
        let mut b = vec![7, 0];
        b.extend(u16::try_from(p.len()).unwrap().to_le_bytes());
        b.extend(p);
        b
    }

    #[test]
    fn decodes_a_hand_built_31_frame() {
        let b = hand_built_31();
        let f = decode_frame(&b, V31).unwrap();
        assert_eq!(f.frame_number, 42);
        assert_eq!(f.marker_sets, vec![MarkerSet { name: "ms".into(), markers: vec![[0.1, 0.2, 0.3], [0.0; 3]] }]);
        assert_eq!(f.unlabeled_markers, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(f.rigid_bodies[0].id, 7);
        assert_eq!(f.rigid_bodies[0].orientation, [0.0, 0.0, 0.0, 1.0]);
        assert!(f.rigid_bodies[0].tracking_valid);
        let m = &f.labeled_markers[0];
        assert_eq!((m.model_id(), m.marker_id(), m.occluded(), m.size), (7, 2, true, 0.014));
        assert_eq!(f.force_plates, vec![Analog { id: 3, channels: vec![vec![9.5, -1.0]] }]);
        assert_eq!((f.timecode, f.timecode_sub, f.timestamp_s), (0x0102_0304, 5, 12.5));
        assert_eq!(f.stamps, Some([1, 2, 3]));
        assert!(f.recording() && f.models_changed());
        assert_eq!(f.trailing_bytes, 4);
        // Our encoder produces the same bytes.
        assert_eq!(encode_frame(&f, V31), b);
    }

    #[test]
    fn round_trips_across_versions() {
        let mut f = decode_frame(&hand_built_31(), V31).unwrap();
        f.skeletons = vec![Skeleton { id: 2, rigid_bodies: vec![f.rigid_bodies[0].clone()] }];
        f.devices = vec![Analog { id: 1, channels: vec![vec![1.0], vec![]] }];
        for v in [Version::new(3, 0), Version::new(4, 0), Version::new(4, 1)] {
            let mut g = f.clone();
            if v.at_least(4, 1) {
                g.precision_timestamp = Some((12, 1 << 31));
            }
            assert_eq!(decode_frame(&encode_frame(&g, v), v).unwrap(), g, "{v}");
        }
        // 2.9: rigid bodies carry their markers, labeled markers have no residual, no devices.
        let v = Version::new(2, 9);
        let mut g = f.clone();
        g.rigid_bodies[0].markers = vec![[1.0, 1.0, 1.0]];
        g.skeletons.clear();
        g.labeled_markers[0].residual = 0.0;
        g.devices.clear();
        g.stamps = None;
        assert_eq!(decode_frame(&encode_frame(&g, v), v).unwrap(), g);
    }

    #[test]
    fn malformed_frames_are_errors_with_offsets_never_panics() {
        let b = hand_built_31();
        // Cut anywhere (header fixed up): an error, never a panic.
        for cut in 4..b.len() - 4 {
            let mut t = b[..cut].to_vec();
            t[2..4].copy_from_slice(&u16::try_from(cut - 4).unwrap().to_le_bytes());
            let e = decode_frame(&t, V31).unwrap_err();
            assert!(e.offset <= cut, "{e}");
        }
        let e = decode_frame(&b[..b.len() - 1], V31).unwrap_err();
        assert_eq!(e.offset, 2, "{e}");
        let mut t = b.clone();
        t[8..12].copy_from_slice(&1000i32.to_le_bytes()); // 1000 marker sets
        let e = decode_frame(&t, V31).unwrap_err();
        assert_eq!(e.offset, 8, "{e}");
        assert!(e.to_string().starts_with("byte 8 of the packet: 1000 marker sets need at least"), "{e}");
        let mut t = b.clone();
        t[15..19].copy_from_slice(&(-1i32).to_le_bytes()); // negative marker count
        assert_eq!(decode_frame(&t, V31).unwrap_err().offset, 15);
        for pos in 0..b.len() {
            for x in [0u8, 1, 0x7F, 0x80, 0xFF] {
                let mut t = b.clone();
                t[pos] = x;
                let _ = decode_frame(&t, V31);
                for v in [Version::new(2, 5), Version::new(4, 1)] {
                    let _ = decode_frame(&t, v);
                    let _ = decode_model_defs(&t, v);
                }
            }
        }
        // 4.1 section sizes are checked.
        let v = Version::new(4, 1);
        let mut t = encode_frame(&decode_frame(&b, V31).unwrap(), v);
        t[12] ^= 1; // marker-set section size
        assert_eq!(decode_frame(&t, v).unwrap_err().offset, 12);
    }

    #[test]
    fn server_info_and_model_defs() {
        let b = encode_server_info("Motive", [3, 1, 0, 0], [4, 1, 0, 0], Some((1511, true, DEFAULT_MULTICAST_GROUP)));
        assert_eq!(b.len(), 4 + 279);
        let i = decode_server_info(&b).unwrap();
        assert_eq!((i.app_name.as_str(), i.version(), i.data_port), ("Motive", Version::new(4, 1), Some(1511)));
        assert_eq!(i.multicast, Some((true, DEFAULT_MULTICAST_GROUP)));
        let old = decode_server_info(&encode_server_info("NatNetLib", [2, 9, 0, 0], [2, 9, 0, 0], None)).unwrap();
        assert_eq!((old.version(), old.data_port), (Version::new(2, 9), None));
        assert_eq!(decode_server_info(&b[..100]).unwrap_err().offset, 2);

        let sets = vec![
            MarkerSetDescription { name: "pend".into(), markers: vec!["A".into(), "B".into()] },
            MarkerSetDescription { name: "all".into(), markers: vec![] },
        ];
        for v in [V31, Version::new(4, 1)] {
            let m = decode_model_defs(&encode_model_defs(&sets, v), v).unwrap();
            assert_eq!(m.marker_sets, sets);
            assert!(m.complete);
        }
        // A 3.x rigid-body description then a camera (type 5): the parse stops, marker sets kept.
        let mut p = Vec::new();
        p.extend(3i32.to_le_bytes());
        p.extend(0i32.to_le_bytes());
        p.extend(b"s\0");
        p.extend(1i32.to_le_bytes());
        p.extend(b"m1\0");
        p.extend(1i32.to_le_bytes());
        p.extend(b"rb\0");
        p.extend([5i32, -1].iter().flat_map(|x| x.to_le_bytes()));
        p.extend([0.0f32; 3].iter().flat_map(|x| x.to_le_bytes()));
        p.extend(0i32.to_le_bytes());
        p.extend(5i32.to_le_bytes());
        let m = decode_model_defs(&encode_packet(msg::MODEL_DEF, &p), V31).unwrap();
        assert_eq!(m.marker_sets[0].markers, ["m1"]);
        assert_eq!(m.rigid_bodies, vec![("rb".to_string(), 5)]);
        assert!(!m.complete);
    }

    #[test]
    fn versions_parse() {
        assert_eq!(Version::parse("3.1"), Some(V31));
        assert_eq!(Version::parse("4"), Some(Version::new(4, 0)));
        assert_eq!(Version::parse("3.1.0.0"), Some(V31));
        assert_eq!(Version::parse("x"), None);
        assert!(V31.at_least(2, 11) && !V31.at_least(4, 0));
    }

    #[test]
    fn split_packet_checks_the_header() {
        assert_eq!(split_packet(&[7, 0]).unwrap_err().offset, 0);
        assert_eq!(split_packet(&[7, 0, 1, 0]).unwrap_err().offset, 2);
        assert_eq!(split_packet(&[9, 0, 1, 0, 5]).unwrap(), (9, &[5u8][..]));
    }
}
