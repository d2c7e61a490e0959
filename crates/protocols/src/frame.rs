//! The decoded-sample type shared by every protocol, and the decoding statistics.

use std::fmt;

/// A device timestamp as the sensor sent it (not yet unwrapped; see [`crate::clock`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum DeviceTime {
    /// Xsens SampleTimeFine: 10 kHz ticks in a u32 that wraps at 2³² (≈ 4.97 days).
    XsensFine10kHz(u32),
    /// VectorNav TimeStartup: nanoseconds since the sensor started (u64, does not wrap in practice).
    StartupNs(u64),
    /// Arduino `micros()`: microseconds in a u32 that wraps at 2³² (≈ 71.6 min).
    Micros32(u32),
    /// Milliseconds as a u32 (e.g. Arduino `millis()`), wraps at 2³².
    Millis32(u32),
    /// Seconds as a float, taken as is (no wrap).
    Seconds(f64),
}

impl DeviceTime {
    /// The raw value in seconds, without unwrapping.
    #[must_use]
    pub fn raw_seconds(self) -> f64 {
        match self {
            Self::XsensFine10kHz(t) => f64::from(t) * 1e-4,
            Self::StartupNs(t) => t as f64 * 1e-9,
            Self::Micros32(t) => f64::from(t) * 1e-6,
            Self::Millis32(t) => f64::from(t) * 1e-3,
            Self::Seconds(t) => t,
        }
    }
}

/// One decoded IMU sample in SI units. Fields the message did not carry are `None`.
///
/// Axes are the sensor's own (Xsens: x forward, y left, z up; VectorNav: x forward, y right, z down);
/// decoders never rotate. A level sensor at rest reads +9.81 m/s² on its up axis (specific force).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ImuFrame {
    /// Device timestamp, raw.
    pub device_time: Option<DeviceTime>,
    /// Sample/packet counter as sent (not unwrapped): Xsens PacketCounter or CAN GroupCounter (u16).
    pub counter: Option<u64>,
    /// Which sensor this came from (a CAN node, a configured id; 0 when the source has only one).
    pub sensor: u32,
    /// Angular rate, rad/s.
    pub gyro_radps: Option<[f64; 3]>,
    /// Specific force (what an accelerometer measures, gravity included), m/s².
    pub specific_force_mps2: Option<[f64; 3]>,
    /// Xsens FreeAcceleration (gravity removed, in the local earth frame), m/s². Never specific force.
    pub free_acceleration_mps2: Option<[f64; 3]>,
    /// Orientation quaternion, scalar first (w, x, y, z), as the device reports it.
    pub quaternion_wxyz: Option<[f64; 4]>,
    /// Device status word (Xsens StatusWord).
    pub status: Option<u32>,
}

/// What a decoder saw, counted rather than failed on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DecodeStats {
    /// Samples decoded and emitted.
    pub frames: u64,
    /// Frames whose checksum/CRC did not match.
    pub bad_checksums: u64,
    /// Times the decoder lost synchronisation and searched for the next preamble.
    pub resyncs: u64,
    /// Bytes thrown away while searching for a preamble.
    pub bytes_skipped: u64,
    /// Frames cut short (by the next frame or by the end of the input).
    pub truncated: u64,
    /// Frames with a valid checksum, or lines, whose content could not be decoded.
    pub malformed: u64,
    /// Valid frames that carry no sample (acks, other messages, CAN ids not in the mapping).
    pub other_messages: u64,
    /// Counter gaps detected (samples missing between two consecutive counters).
    pub counter_gaps: u64,
}

impl DecodeStats {
    /// Adds another set of counts to this one.
    pub fn merge(&mut self, o: &DecodeStats) {
        self.frames += o.frames;
        self.bad_checksums += o.bad_checksums;
        self.resyncs += o.resyncs;
        self.bytes_skipped += o.bytes_skipped;
        self.truncated += o.truncated;
        self.malformed += o.malformed;
        self.other_messages += o.other_messages;
        self.counter_gaps += o.counter_gaps;
    }
}

impl fmt::Display for DecodeStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "frames decoded {}, bad checksums {}, resyncs {}, bytes skipped {}, truncated {}, malformed {}, \
             other messages {}, counter gaps {}",
            self.frames,
            self.bad_checksums,
            self.resyncs,
            self.bytes_skipped,
            self.truncated,
            self.malformed,
            self.other_messages,
            self.counter_gaps
        )
    }
}
