//! Qualisys Track Manager (QTM) real-time protocol, version 1.25, the wire format: packet framing,
//! encoding and decoding, the 3D label XML (pure functions; the TCP client is `QtmClient` in
//! kinefuse-mocap-ingest).
//!
//! Facts used (from the open QTM RT protocol documentation and SDKs):
//! * every packet: `u32 size` (including the 8-byte header), `u32 type`, payload; types 0 Error, 1 Command,
//!   2 XML, 3 Data, 4 NoMoreData, 5 C3D file, 6 Event, 7 Discover, 8 QTM file;
//! * session: the server greets with the command string `QTM RT Interface connected`; the client sends
//!   `Version 1.25` (reply `Version set to 1.25`), `GetParameters 3D` (an XML packet whose
//!   `<The_3D><Label><Name>` entries are the marker labels) and `StreamFrames AllFrames 3D`;
//! * a data packet: `i64 timestamp µs, u32 frame number, u32 component count`, then per component
//!   `u32 size (incl. its 8-byte header), u32 type`; type 1 = 3D: `u32 marker count, u16 2D drop rate,
//!   u16 2D out-of-sync rate`, then `x, y, z` as `f32` mm per marker; NaN = occluded.
//!

/// Default TCP port of the little-endian protocol.
pub const DEFAULT_PORT: u16 = 22223;
/// The protocol version the client asks for.
pub const PROTOCOL_VERSION: &str = "1.25";
/// Largest packet accepted, bytes (a larger size field is treated as corruption).
pub const MAX_PACKET_BYTES: u32 = 16 << 20;
/// Bytes of the packet header.
pub const HEADER_BYTES: usize = 8;

/// Packet types.
pub mod packet {
    /// Error string.
    pub const ERROR: u32 = 0;
    /// Command or command reply string.
    pub const COMMAND: u32 = 1;
    /// XML parameters.
    pub const XML: u32 = 2;
    /// Data frame.
    pub const DATA: u32 = 3;
    /// No more data (measurement stopped or file ended).
    pub const NO_MORE_DATA: u32 = 4;
    /// Event.
    pub const EVENT: u32 = 6;
}

/// Component type of 3D (labelled marker) data.
pub const COMPONENT_3D: u32 = 1;

/// A packet with its header: `size` (payload + 8), `type`, payload.
#[must_use]
pub fn encode_packet(kind: u32, payload: &[u8]) -> Vec<u8> {
    let size = u32::try_from(payload.len() + HEADER_BYTES).unwrap_or(u32::MAX);
    let mut out = Vec::with_capacity(payload.len() + HEADER_BYTES);
    out.extend(size.to_le_bytes());
    out.extend(kind.to_le_bytes());
    out.extend(payload);
    out
}

/// A command or string packet (`text` + NUL).
#[must_use]
pub fn encode_string(kind: u32, text: &str) -> Vec<u8> {
    let mut p = text.as_bytes().to_vec();
    p.push(0);
    encode_packet(kind, &p)
}

/// A data packet of one 3D component (markers in mm, NaN = occluded).
#[must_use]
pub fn encode_data_3d(timestamp_us: i64, frame: u32, markers_mm: &[[f32; 3]]) -> Vec<u8> {
    let n = u32::try_from(markers_mm.len()).unwrap_or(u32::MAX);
    let comp_size = 8 + 8 + 12 * markers_mm.len();
    let mut p = Vec::with_capacity(16 + comp_size);
    p.extend(timestamp_us.to_le_bytes());
    p.extend(frame.to_le_bytes());
    p.extend(1u32.to_le_bytes());
    p.extend(u32::try_from(comp_size).unwrap_or(u32::MAX).to_le_bytes());
    p.extend(COMPONENT_3D.to_le_bytes());
    p.extend(n.to_le_bytes());
    p.extend([0u8; 4]); // drop rate, out-of-sync rate
    for m in markers_mm {
        for c in m {
            p.extend(c.to_le_bytes());
        }
    }
    encode_packet(packet::DATA, &p)
}

/// A decoded data packet (3D component only; other components are skipped).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DataPacket {
    /// Timestamp of the frame, µs (QTM's capture clock).
    pub timestamp_us: i64,
    /// QTM frame number.
    pub frame: u32,
    /// Markers of the 3D component, mm (NaN = occluded); empty without a 3D component.
    pub markers_mm: Vec<[f32; 3]>,
    /// 2D drop rate of the 3D component, per mille.
    pub drop_rate: u16,
    /// 2D out-of-sync rate of the 3D component, per mille.
    pub out_of_sync_rate: u16,
    /// Whether the packet had a 3D component.
    pub has_3d: bool,
}

/// A decoding problem at a byte offset of the packet (header included).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("byte {offset} of the packet: {message}")]
pub struct DecodeError {
    /// Offset from the start of the packet (its size field).
    pub offset: usize,
    /// What was expected and found.
    pub message: String,
}

fn de(offset: usize, message: impl Into<String>) -> DecodeError {
    DecodeError { offset, message: message.into() }
}

fn u32_at(b: &[u8], at: usize, what: &str) -> Result<u32, DecodeError> {
    b.get(at..at + 4)
        .and_then(|s| s.try_into().ok())
        .map(u32::from_le_bytes)
        .ok_or_else(|| de(at, format!("expected {what} (u32), the packet ends at byte {}", b.len())))
}

/// Decodes a whole data packet (header included) of protocol 1.25.
pub fn decode_data_packet(b: &[u8]) -> Result<DataPacket, DecodeError> {
    let size = u32_at(b, 0, "the packet size")? as usize;
    if size != b.len() {
        return Err(de(0, format!("size field says {size} bytes, the packet has {}", b.len())));
    }
    let kind = u32_at(b, 4, "the packet type")?;
    if kind != packet::DATA {
        return Err(de(4, format!("expected packet type 3 (data), found {kind}")));
    }
    let ts = b
        .get(8..16)
        .and_then(|s| s.try_into().ok())
        .map(i64::from_le_bytes)
        .ok_or_else(|| de(8, "expected the i64 timestamp"))?;
    let frame = u32_at(b, 16, "the frame number")?;
    let n_comp = u32_at(b, 20, "the component count")?;
    let mut out = DataPacket { timestamp_us: ts, frame, ..DataPacket::default() };
    let mut at = 24usize;
    for c in 0..n_comp {
        let comp_size = u32_at(b, at, &format!("the size of component {}", c + 1))? as usize;
        let comp_type = u32_at(b, at + 4, "the component type")?;
        if comp_size < 8 || at + comp_size > b.len() {
            return Err(de(
                at,
                format!(
                    "component {} of {n_comp}: size {comp_size} is smaller than its 8-byte header or runs past the \
                     packet end (byte {})",
                    c + 1,
                    b.len()
                ),
            ));
        }
        if comp_type == COMPONENT_3D {
            let n = u32_at(b, at + 8, "the 3D marker count")? as usize;
            let need = 16usize.saturating_add(n.saturating_mul(12));
            if need > comp_size {
                return Err(de(at + 8, format!("{n} markers need {need} bytes, the 3D component has {comp_size}")));
            }
            let rate = |o: usize| u16::from_le_bytes([b[o], b[o + 1]]);
            out.drop_rate = rate(at + 12);
            out.out_of_sync_rate = rate(at + 14);
            out.has_3d = true;
            out.markers_mm = (0..n)
                .map(|k| {
                    let p = at + 16 + 12 * k;
                    let f = |o: usize| f32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]]);
                    [f(p), f(p + 4), f(p + 8)]
                })
                .collect();
        }
        at += comp_size;
    }
    if at != b.len() {
        return Err(de(at, format!("{} bytes after the last of {n_comp} components", b.len() - at)));
    }
    Ok(out)
}

/// The marker labels of a `GetParameters 3D` XML reply (`<The_3D>` … `<Label><Name>…</Name>`), in order.
#[must_use]
pub fn parse_3d_labels(xml: &str) -> Vec<String> {
    let section = match (xml.find("<The_3D>"), xml.find("</The_3D>")) {
        (Some(a), Some(b)) if b > a => &xml[a..b],
        (Some(a), _) => &xml[a..],
        _ => xml,
    };
    let mut labels = Vec::new();
    let mut rest = section;
    while let Some(i) = rest.find("<Label>") {
        rest = &rest[i + "<Label>".len()..];
        let end = rest.find("</Label>").unwrap_or(rest.len());
        let label = &rest[..end];
        if let (Some(a), Some(b)) = (label.find("<Name>"), label.find("</Name>"))
            && b >= a + 6
        {
            labels.push(unescape(label[a + 6..b].trim()));
        }
        rest = &rest[end..];
    }
    labels
}

fn unescape(s: &str) -> String {
    s.replace("&lt;", "<").replace("&gt;", ">").replace("&quot;", "\"").replace("&apos;", "'").replace("&amp;", "&")
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;")
}

/// The XML of a `GetParameters 3D` reply listing `labels` (what the mock server sends).
#[must_use]
pub fn labels_xml(labels: &[String]) -> String {
    let mut x = format!(
        "<QTM_Parameters_Ver_{PROTOCOL_VERSION}>\n<The_3D>\n<AxisUpwards>+Z</AxisUpwards>\n<Labels>{}</Labels>\n",
        labels.len()
    );
    for l in labels {
        x.push_str(&format!("<Label>\n<Name>{}</Name>\n<RGBColor>255</RGBColor>\n</Label>\n", escape(l)));
    }
    x.push_str(&format!("</The_3D>\n</QTM_Parameters_Ver_{PROTOCOL_VERSION}>"));
    x
}
