//! OptiTrack NatNet over UDP, the wire format: packet decoding and encoding (pure functions; the client
//! that streams them is `NatnetClient` in kinefuse-mocap-ingest).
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

use std::net::Ipv4Addr;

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
