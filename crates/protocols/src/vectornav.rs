//! VectorNav binary output: `FA | groups u8 | one u16 LE field mask per set group | LE payload in bit
//! order | CRC-16/XMODEM, MSB first`. The CRC covers everything after the preamble; run over the CRC too
//! it gives 0.
//!
//! Field sizes are known for the six standard groups (Common, Time, IMU, GNSS, Attitude, INS) of the
//! VN-100/200/300 binary output, except variable-length fields (GNSS SatInfo/RawMeas) and extension
//! bits: frames using those are rejected with [`VnError::UnsupportedField`] (the framer then resyncs).

use crc::{CRC_16_XMODEM, Crc};

use crate::frame::{DecodeStats, DeviceTime, ImuFrame};
use crate::framer::{FrameFormat, Parsed, StreamFramer};

/// Frame preamble (the same byte as Xbus: never mix both protocols on one port).
pub const PREAMBLE: u8 = 0xFA;

const CRC16: Crc<u16> = Crc::<u16>::new(&CRC_16_XMODEM);

/// CRC-16/XMODEM (poly 0x1021, init 0, no reflection, no final xor).
#[must_use]
pub fn crc16_xmodem(data: &[u8]) -> u16 {
    CRC16.checksum(data)
}

/// Byte size of each field bit, per group (0 = unknown or variable: unsupported). From the VectorNav
/// binary output tables (VN-100/200/300 user manuals).
const FIELD_SIZES: [[u8; 16]; 6] = [
    // Common: TimeStartup, TimeGps, TimeSyncIn, YPR, Quaternion, AngularRate, Position, Velocity, Accel,
    // Imu, MagPres, DeltaThetaVel, InsStatus, SyncInCnt, TimeGpsPps, (extension)
    [8, 8, 8, 12, 16, 12, 24, 12, 12, 24, 20, 28, 2, 4, 8, 0],
    // Time (bits 8 SyncOutCnt and 9 TimeStatus exist on newer firmware; their sizes are not confirmed by
    // a second source, so they are rejected rather than guessed)
    [8, 8, 8, 2, 8, 8, 8, 4, 0, 0, 0, 0, 0, 0, 0, 0],
    // IMU
    [2, 12, 12, 12, 4, 4, 16, 12, 12, 12, 12, 2, 40, 0, 0, 0],
    // GNSS (bits 12–13 differ between firmware generations, SatInfo and RawMeas are variable-length:
    // all unsupported)
    [8, 8, 2, 1, 1, 24, 24, 12, 12, 12, 4, 4, 0, 0, 0, 0],
    // Attitude
    [2, 12, 16, 36, 12, 12, 12, 12, 12, 12, 28, 24, 0, 0, 0, 0],
    // INS
    [2, 24, 24, 12, 12, 12, 12, 12, 12, 4, 4, 68, 64, 0, 0, 0],
];

/// Number of groups with known field sizes.
pub const GROUPS: usize = 6;

/// Largest frame accepted: header (1 + 1 + 2·6), the largest sum of field sizes, CRC.
pub const MAX_FRAME_LEN: usize = 1024;

/// Why bytes are not a valid VectorNav binary frame.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum VnError {
    /// Byte 0 is not 0xFA.
    #[error("byte 0 is 0x{found:02X}, not the VectorNav preamble 0xFA")]
    NoPreamble {
        /// The byte found.
        found: u8,
    },
    /// More bytes are needed.
    #[error("frame needs {needed} bytes, only {available} available")]
    Truncated {
        /// Bytes needed (as far as known).
        needed: usize,
        /// Bytes available.
        available: usize,
    },
    /// A group bit beyond the six supported groups, or a group byte of 0.
    #[error("group byte 0x{groups:02X} at offset 1 selects an unsupported group (or none)")]
    UnsupportedGroup {
        /// The group byte.
        groups: u8,
    },
    /// A field whose size is not known here (variable length or extension bit).
    #[error("group {group} field bit {bit} (mask at offset {offset}) is not supported")]
    UnsupportedField {
        /// Group index (0 = Common).
        group: usize,
        /// Field bit.
        bit: u32,
        /// Offset of that group's mask.
        offset: usize,
    },
    /// A group bit is set but its field mask is 0.
    #[error("group {group} has an empty field mask at offset {offset}")]
    EmptyMask {
        /// Group index.
        group: usize,
        /// Offset of the mask.
        offset: usize,
    },
    /// CRC mismatch.
    #[error("CRC over bytes 1..{len} is 0x{crc:04X}, expected 0")]
    BadCrc {
        /// Frame length.
        len: usize,
        /// Residual CRC.
        crc: u16,
    },
}

/// A complete frame: the group byte, the masks of the present groups (index = group) and the payload.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VnFrame {
    /// The group byte.
    pub groups: u8,
    /// Field mask per group (0 for absent groups).
    pub masks: [u16; GROUPS],
    /// Payload (fields in group then bit order, little-endian).
    pub payload: Vec<u8>,
}

/// Parses the header at the start of `buf`: (groups, masks, header length, payload length).
fn header(buf: &[u8]) -> Result<(u8, [u16; GROUPS], usize, usize), VnError> {
    let trunc = |needed: usize| VnError::Truncated { needed, available: buf.len() };
    let first = *buf.first().ok_or(trunc(2))?;
    if first != PREAMBLE {
        return Err(VnError::NoPreamble { found: first });
    }
    let groups = *buf.get(1).ok_or(trunc(2))?;
    if groups == 0 || groups >> GROUPS != 0 {
        return Err(VnError::UnsupportedGroup { groups });
    }
    let mut masks = [0u16; GROUPS];
    let mut at = 2;
    let mut payload = 0usize;
    for (g, mask) in masks.iter_mut().enumerate() {
        if groups & (1 << g) == 0 {
            continue;
        }
        let (Some(&lo), Some(&hi)) = (buf.get(at), buf.get(at + 1)) else { return Err(trunc(at + 2)) };
        *mask = u16::from_le_bytes([lo, hi]);
        if *mask == 0 {
            return Err(VnError::EmptyMask { group: g, offset: at });
        }
        for bit in 0..16 {
            if *mask & (1 << bit) != 0 {
                let size = FIELD_SIZES[g][bit as usize];
                if size == 0 {
                    return Err(VnError::UnsupportedField { group: g, bit, offset: at });
                }
                payload += usize::from(size);
            }
        }
        at += 2;
    }
    Ok((groups, masks, at, payload))
}

/// Parses one frame at the start of `buf`; returns it and the bytes it occupied.
///
/// # Errors
/// See [`VnError`]; [`VnError::Truncated`] means more bytes are needed.
pub fn parse_frame(buf: &[u8]) -> Result<(VnFrame, usize), VnError> {
    let (groups, masks, head, payload) = header(buf)?;
    let total = head + payload + 2;
    if buf.len() < total {
        return Err(VnError::Truncated { needed: total, available: buf.len() });
    }
    let crc = crc16_xmodem(&buf[1..total]);
    if crc != 0 {
        return Err(VnError::BadCrc { len: total, crc });
    }
    Ok((VnFrame { groups, masks, payload: buf[head..head + payload].to_vec() }, total))
}

/// Builds a frame from a group byte, the masks of the set groups (in group order) and the payload,
/// appending the CRC. The caller is responsible for the payload matching the masks.
#[must_use]
pub fn build_frame(groups: u8, masks: &[u16], payload: &[u8]) -> Vec<u8> {
    let mut out = vec![PREAMBLE, groups];
    for m in masks {
        out.extend_from_slice(&m.to_le_bytes());
    }
    out.extend_from_slice(payload);
    let crc = crc16_xmodem(&out[1..]);
    out.extend_from_slice(&crc.to_be_bytes());
    out
}

fn f32s<const N: usize>(d: &[u8]) -> [f64; N] {
    std::array::from_fn(|i| match d.get(4 * i..4 * i + 4) {
        Some(&[a, b, c, e]) => f64::from(f32::from_le_bytes([a, b, c, e])),
        _ => f64::NAN,
    })
}

/// Common-group field bits decoded into [`ImuFrame`].
pub mod common {
    /// TimeStartup, u64 ns.
    pub const TIME_STARTUP: u32 = 0;
    /// Quaternion x, y, z, w (scalar last), f32.
    pub const QUATERNION: u32 = 4;
    /// AngularRate, 3 × f32 rad/s.
    pub const ANGULAR_RATE: u32 = 5;
    /// Accel, 3 × f32 m/s².
    pub const ACCEL: u32 = 8;
}

/// Decodes the Common-group fields TimeStartup, Quaternion (reordered to w first), AngularRate and
/// Accel; every other field is skipped by its size.
#[must_use]
pub fn decode(frame: &VnFrame) -> ImuFrame {
    let mut out = ImuFrame::default();
    let mut at = 0usize;
    for (g, &mask) in frame.masks.iter().enumerate() {
        for bit in 0..16u32 {
            if mask & (1 << bit) == 0 {
                continue;
            }
            let size = usize::from(FIELD_SIZES[g][bit as usize]);
            let d = frame.payload.get(at..at + size).unwrap_or(&[]);
            if g == 0 && d.len() == size {
                match bit {
                    common::TIME_STARTUP => {
                        let mut b = [0u8; 8];
                        b.copy_from_slice(d);
                        out.device_time = Some(DeviceTime::StartupNs(u64::from_le_bytes(b)));
                    }
                    common::QUATERNION => {
                        let [x, y, z, w] = f32s::<4>(d);
                        out.quaternion_wxyz = Some([w, x, y, z]);
                    }
                    common::ANGULAR_RATE => out.gyro_radps = Some(f32s::<3>(d)),
                    common::ACCEL => out.specific_force_mps2 = Some(f32s::<3>(d)),
                    _ => {}
                }
            }
            at += size;
        }
    }
    out
}

/// The VectorNav [`FrameFormat`].
#[derive(Debug, Clone, Copy, Default)]
pub struct VnFormat;

impl FrameFormat for VnFormat {
    type Frame = VnFrame;
    const PREAMBLE: u8 = PREAMBLE;
    const MAX_FRAME_LEN: usize = MAX_FRAME_LEN;
    fn parse(buf: &[u8]) -> Parsed<VnFrame> {
        match parse_frame(buf) {
            Ok((frame, len)) => Parsed::Frame { frame, len },
            Err(VnError::Truncated { .. }) => Parsed::Incomplete,
            Err(VnError::BadCrc { len, .. }) => Parsed::BadChecksum { len },
            Err(_) => Parsed::BadHeader,
        }
    }
}

/// Streaming VectorNav framer.
pub type VnFramer = StreamFramer<VnFormat>;

/// Byte stream in, [`ImuFrame`]s out.
#[derive(Debug, Default)]
pub struct VnDecoder {
    framer: VnFramer,
    /// Sensor id written into every frame.
    pub sensor: u32,
}

impl VnDecoder {
    /// A decoder that labels its frames with `sensor`.
    #[must_use]
    pub fn new(sensor: u32) -> Self {
        Self { framer: VnFramer::new(), sensor }
    }
    /// Appends received bytes.
    pub fn push(&mut self, data: &[u8]) {
        self.framer.push(data);
    }
    /// Declares the end of the input.
    pub fn finish(&mut self) {
        self.framer.finish();
    }
    /// Statistics (`frames` = decoded samples).
    #[must_use]
    pub fn stats(&self) -> DecodeStats {
        self.framer.stats()
    }
}

impl Iterator for VnDecoder {
    type Item = ImuFrame;
    fn next(&mut self) -> Option<ImuFrame> {
        let f = self.framer.next_frame()?;
        let mut out = decode(&f);
        out.sensor = self.sensor;
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc_check_value() {
        assert_eq!(crc16_xmodem(b"123456789"), 0x31C3);
    }

    #[test]
    fn max_frame_len_bounds_every_supported_layout() {
        let worst: usize = FIELD_SIZES.iter().map(|g| g.iter().map(|&s| usize::from(s)).sum::<usize>()).sum();
        assert!(2 + 2 * GROUPS + worst + 2 <= MAX_FRAME_LEN, "worst case {worst}");
    }

    #[test]
    fn unsupported_field_is_named() {
        // GNSS group (bit 3), field 14 (SatInfo, variable length).
        let e = parse_frame(&[0xFA, 0x08, 0x00, 0x40]).expect_err("unsupported");
        assert_eq!(e, VnError::UnsupportedField { group: 3, bit: 14, offset: 2 });
    }
}
