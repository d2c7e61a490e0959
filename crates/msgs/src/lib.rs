//! # kinefuse-msgs
//!
//! The payloads kinefuse processes exchange over iceoryx2, and the names of their services. Every type is
//! `#[repr(C)]`, `Copy` and `ZeroCopySend` (fixed-size, no pointers), carries [`SCHEMA_VERSION`] and names
//! its units in its field names. The field order is the wire format: bump [`SCHEMA_VERSION`] when it
//! changes (the iceoryx2 type name carries the version too, so mismatched processes refuse to connect).
//!
//! Time: `time_s` is the common time base the estimator runs on (for file replays, the file's own time
//! column, bit for bit, so live and offline runs see the same numbers); `*_ns` fields are clocks in
//! nanoseconds (`host_*` = `CLOCK_MONOTONIC` of the machine, `device_*` = the sensor's own, unwrapped).

use iceoryx2::prelude::ZeroCopySend;

/// Version of every payload layout in this crate (2: joint arrays of 64, for a 38-DoF human).
pub const SCHEMA_VERSION: u32 = 2;
/// Capacity of the joint arrays of [`JointSample`] and [`StateEstimate`].
pub const MAX_JOINTS: usize = 64;
/// Capacity of a [`Name`] in bytes (UTF-8, NUL padded).
pub const NAME_LEN: usize = 32;

/// A short UTF-8 name stored inline (sensor, marker or stream names).
#[repr(C)]
#[derive(Clone, Copy, PartialEq, Eq, Hash, ZeroCopySend)]
#[type_name("kinefuse::Name")]
pub struct Name {
    bytes: [u8; NAME_LEN],
}

impl Name {
    /// An empty name.
    pub const EMPTY: Self = Self { bytes: [0; NAME_LEN] };

    /// `s` as a name; `None` when longer than [`NAME_LEN`] bytes or containing NUL.
    #[must_use]
    pub fn new(s: &str) -> Option<Self> {
        let b = s.as_bytes();
        if b.len() > NAME_LEN || b.contains(&0) {
            return None;
        }
        let mut bytes = [0; NAME_LEN];
        bytes[..b.len()].copy_from_slice(b);
        Some(Self { bytes })
    }

    /// The name as text (up to the first NUL; invalid UTF-8 is shown lossily by `Display`).
    #[must_use]
    pub fn as_str(&self) -> &str {
        let end = self.bytes.iter().position(|&c| c == 0).unwrap_or(NAME_LEN);
        std::str::from_utf8(&self.bytes[..end]).unwrap_or("")
    }
}

impl std::fmt::Debug for Name {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl std::fmt::Display for Name {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Status bits of an [`ImuSample`].
pub mod imu_status {
    /// The gyroscope reading is missing or invalid (values are NaN).
    pub const GYRO_INVALID: u32 = 1;
    /// The accelerometer reading is missing or invalid (values are NaN).
    pub const ACCEL_INVALID: u32 = 2;
    /// A channel is saturated.
    pub const SATURATED: u32 = 4;
    /// One or more device samples were lost before this one (counter gap).
    pub const GAP_BEFORE: u32 = 8;
}

/// One IMU reading (one sensor, one instant).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("kinefuse::ImuSample/1")]
pub struct ImuSample {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// [`imu_status`] bits.
    pub status: u32,
    /// Consecutive number per publisher (0, 1, 2, …): a gap means samples were lost.
    pub sequence: u64,
    /// Row / device sample counter of the source (all IMUs of one epoch share it in a replay).
    pub epoch: u64,
    /// Common time base, s.
    pub time_s: f64,
    /// Sensor clock, ns (unwrapped); equals `time_s` in ns for replays.
    pub device_time_ns: i64,
    /// Host `CLOCK_MONOTONIC` right after the read (replays: at publication), ns.
    pub host_receive_ns: i64,
    /// Sensor name (the estimator config's `[[imu]] name`).
    pub sensor: Name,
    /// Angular velocity of the sensor frame in sensor axes, rad/s.
    pub gyro_radps: [f64; 3],
    /// Specific force in sensor axes, m/s² (+9.81 up at rest).
    pub specific_force_mps2: [f64; 3],
}

/// Header of a marker frame; the payload is a slice of [`Marker`].
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, ZeroCopySend)]
#[type_name("kinefuse::MarkerFrameHeader/1")]
pub struct MarkerFrameHeader {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Number of markers in the slice.
    pub n_markers: u32,
    /// Consecutive number per publisher.
    pub sequence: u64,
    /// Frame number of the mocap system.
    pub frame_number: u64,
    /// Common time base, s.
    pub time_s: f64,
    /// Host `CLOCK_MONOTONIC` at reception (replays: at publication), ns.
    pub host_receive_ns: i64,
}

/// One marker of a frame.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("kinefuse::Marker/1")]
pub struct Marker {
    /// Marker label.
    pub name: Name,
    /// Position in the mocap (world or camera) frame, m; NaN when occluded.
    pub position_m: [f64; 3],
    /// 1 when seen in this frame, 0 when occluded.
    pub valid: u32,
    /// Padding (0).
    pub reserved: u32,
}

/// Joint sensors at one instant (encoders and/or torque sensors), values in the source's column order.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("kinefuse::JointSample/2")]
pub struct JointSample {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Number of valid entries in `names`/`values`.
    pub n: u32,
    /// Consecutive number per publisher.
    pub sequence: u64,
    /// Common time base, s.
    pub time_s: f64,
    /// Host `CLOCK_MONOTONIC` at reception, ns.
    pub host_receive_ns: i64,
    /// Column names (e.g. `q1`, `tau1`).
    pub names: [Name; MAX_JOINTS],
    /// Values (rad, m, N m or N); NaN = missing.
    pub values: [f64; MAX_JOINTS],
}

/// Status bits of a [`StateEstimate`]: bits 0–15 are the filter's `StepStatus` bits, bits 16 and up are set
/// by the live estimator (stream gaps and faults, bridging, restarts). Adding a bit is not a layout change
/// (no [`SCHEMA_VERSION`] bump); changing the meaning of one is.
pub mod estimate_status {
    /// No measurement rows at this step: the estimate is a prediction.
    pub const PREDICT_ONLY: u32 = 1;
    /// Some observations were non-finite and left out.
    pub const DROPPED_NON_FINITE: u32 = 2;
    /// The update was skipped (innovation covariance not positive definite).
    pub const UPDATE_SKIPPED: u32 = 4;
    /// The iteration converged before the maximum.
    pub const CONVERGED_EARLY: u32 = 8;
    /// Measurement blocks failed the innovation gate and were left out (`[integrity] gate`).
    pub const GATED: u32 = 16;
    /// The posterior covariance lost positive definiteness; the prediction's was kept.
    pub const COVARIANCE_REPAIRED: u32 = 32;
    /// A joint angle left the model's limits and was clamped (`[integrity] clamp-to-limits`).
    pub const LIMIT_CLAMPED: u32 = 64;
    /// Persistently large innovations reset the joint-state covariance (`[integrity.nis-reset]`).
    pub const RESET: u32 = 128;
    /// Step control (`[filter] line-search`) shortened a Gauss–Newton step or stopped the iterations.
    pub const STEP_SHORTENED: u32 = 256;
    /// An input stream had a sequence gap before this step.
    pub const INPUT_GAP: u32 = 1 << 16;
    /// A stream was given up on (its samples did not arrive within the wait bound).
    pub const LATE_STREAM: u32 = 1 << 17;
    /// An input sample before this step was rejected (duplicate, out of order, late, NaN time) or carried
    /// ±∞ values (see the estimator's fault counts).
    pub const INPUT_FAULT: u32 = 1 << 18;
    /// A time gap before this step was bridged by prediction-only steps.
    pub const BRIDGED: u32 = 1 << 19;
    /// The first estimate of a restarted estimator process (the filter was re-initialised).
    pub const RESTARTED: u32 = 1 << 20;
    /// A filter step failed before this one (its epoch was skipped).
    pub const STEP_FAILED: u32 = 1 << 21;

    /// Every bit above, with its name (for printing status words).
    pub const ALL: [(u32, &str); 15] = [
        (PREDICT_ONLY, "PREDICT_ONLY"),
        (DROPPED_NON_FINITE, "DROPPED_NON_FINITE"),
        (UPDATE_SKIPPED, "UPDATE_SKIPPED"),
        (CONVERGED_EARLY, "CONVERGED_EARLY"),
        (GATED, "GATED"),
        (COVARIANCE_REPAIRED, "COVARIANCE_REPAIRED"),
        (LIMIT_CLAMPED, "LIMIT_CLAMPED"),
        (RESET, "RESET"),
        (STEP_SHORTENED, "STEP_SHORTENED"),
        (INPUT_GAP, "INPUT_GAP"),
        (LATE_STREAM, "LATE_STREAM"),
        (INPUT_FAULT, "INPUT_FAULT"),
        (BRIDGED, "BRIDGED"),
        (RESTARTED, "RESTARTED"),
        (STEP_FAILED, "STEP_FAILED"),
    ];
}

/// The estimate after one filter step.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("kinefuse::StateEstimate/2")]
pub struct StateEstimate {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// [`estimate_status`] bits.
    pub status: u32,
    /// Consecutive number (one per filter step).
    pub sequence: u64,
    /// Time of the estimate (common time base), s.
    pub time_s: f64,
    /// Host receive time of the newest input of this step, ns (for latency).
    pub input_host_receive_ns: i64,
    /// Host time at publication, ns.
    pub host_publish_ns: i64,
    /// Wall time of the filter step, ns.
    pub compute_ns: i64,
    /// Number of joints `n` (entries used in the arrays).
    pub n_joints: u32,
    /// Measurement rows used.
    pub rows: u32,
    /// Normalised innovation squared of the prior innovation.
    pub nis: f64,
    /// Joint angles, rad.
    pub q_rad: [f64; MAX_JOINTS],
    /// Joint speeds, rad/s.
    pub qd_radps: [f64; MAX_JOINTS],
    /// Joint torques, N m.
    pub tau_nm: [f64; MAX_JOINTS],
    /// Standard deviations of q.
    pub sd_q_rad: [f64; MAX_JOINTS],
    /// Standard deviations of q̇.
    pub sd_qd_radps: [f64; MAX_JOINTS],
    /// Standard deviations of τ.
    pub sd_tau_nm: [f64; MAX_JOINTS],
}

/// Kinds of [`StreamEvent`].
pub mod stream_event {
    /// The publisher has sent its last sample (a replay reached the end of its file).
    pub const END_OF_STREAM: u32 = 1;
    /// A consumer is attached to `stream`: it drained its subscriber of that topic in a pass that began
    /// at `count` (CLOCK_MONOTONIC ns), so every publisher that existed then delivers to it. `last_sequence`
    /// carries the consumer's process id. Consumers repeat it until the first sample of the stream arrives;
    /// producers start publishing once every expected consumer announced itself after the producer's
    /// publisher was created (the start-up handshake, kinefuse-pipeline `ready`).
    pub const READY: u32 = 2;
}

/// A control message on the pipeline's event topic.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("kinefuse::StreamEvent/1")]
pub struct StreamEvent {
    /// [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// [`stream_event`] kind.
    pub kind: u32,
    /// Which stream (its topic suffix: `imu`, `mocap`, `joints`, `estimate`).
    pub stream: Name,
    /// Sequence number of the last sample sent ([`stream_event::READY`]: the consumer's process id).
    pub last_sequence: u64,
    /// Samples sent in all ([`stream_event::READY`]: when the consumer's receive pass began, monotonic ns).
    pub count: u64,
}

impl StreamEvent {
    /// [`stream_event::END_OF_STREAM`] of `stream` after `count` samples (sequence numbers 0..count).
    #[must_use]
    pub fn end_of_stream(stream: &str, count: u64) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            kind: stream_event::END_OF_STREAM,
            stream: Name::new(stream).unwrap_or(Name::EMPTY),
            last_sequence: count.saturating_sub(1),
            count,
        }
    }
}

/// Topic (service) names under a pipeline prefix.
pub mod topic {
    /// IMU samples.
    pub const IMU: &str = "imu";
    /// Marker frames.
    pub const MOCAP: &str = "mocap";
    /// Joint sensor samples.
    pub const JOINTS: &str = "joints";
    /// State estimates.
    pub const ESTIMATE: &str = "estimate";
    /// Stream events (end of stream, …).
    pub const EVENTS: &str = "events";

    /// `<prefix>/<topic>`.
    #[must_use]
    pub fn service_name(prefix: &str, topic: &str) -> String {
        format!("{}/{topic}", prefix.trim_end_matches('/'))
    }

    /// `<prefix>/<topic>/notify`: the event service a publisher signals after sending.
    #[must_use]
    pub fn notify_name(prefix: &str, topic: &str) -> String {
        format!("{}/notify", service_name(prefix, topic))
    }
}

impl StateEstimate {
    /// An estimate with every array NaN and `n_joints` set.
    #[must_use]
    pub fn empty(n_joints: usize) -> Self {
        let nan = [f64::NAN; MAX_JOINTS];
        Self {
            schema_version: SCHEMA_VERSION,
            status: 0,
            sequence: 0,
            time_s: f64::NAN,
            input_host_receive_ns: 0,
            host_publish_ns: 0,
            compute_ns: 0,
            n_joints: n_joints.min(MAX_JOINTS) as u32,
            rows: 0,
            nis: f64::NAN,
            q_rad: nan,
            qd_radps: nan,
            tau_nm: nan,
            sd_q_rad: nan,
            sd_qd_radps: nan,
            sd_tau_nm: nan,
        }
    }
}

/// Environment variable choosing the host clock of [`monotonic_ns`] for a process: `realtime` for
/// `CLOCK_REALTIME` (a pipeline split across hosts whose clocks chrony or PTP keep together; `kinefuse run`
/// sets it from the pipeline's `clock`), anything else or unset for `CLOCK_MONOTONIC`.
pub const CLOCK_ENV: &str = "KINEFUSE_CLOCK";

/// The pipeline's host clock, ns: `CLOCK_MONOTONIC` (comparable between processes on one machine), or
/// `CLOCK_REALTIME` when [`CLOCK_ENV`] is `realtime` (comparable between synchronised machines).
#[must_use]
pub fn monotonic_ns() -> i64 {
    use iceoryx2_bb_posix::clock::{ClockType, Time};
    static CLOCK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let realtime = *CLOCK.get_or_init(|| std::env::var(CLOCK_ENV).is_ok_and(|v| v == "realtime"));
    let clock = if realtime { ClockType::Realtime } else { ClockType::Monotonic };
    Time::now_with_clock(clock).map_or(0, |t| t.seconds() as i64 * 1_000_000_000 + i64::from(t.nanoseconds()))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn names_round_trip_and_reject_overlong() {
        let n = Name::new("imu_link_1").unwrap();
        assert_eq!(n.as_str(), "imu_link_1");
        assert_eq!(format!("{n}"), "imu_link_1");
        assert!(Name::new(&"x".repeat(NAME_LEN)).is_some());
        assert!(Name::new(&"x".repeat(NAME_LEN + 1)).is_none());
        assert!(Name::new("a\0b").is_none());
        assert_eq!(Name::EMPTY.as_str(), "");
    }

    #[test]
    fn layouts_are_fixed_and_aligned() {
        // Field order is the wire format: sizes guard against accidental changes.
        assert_eq!(std::mem::size_of::<ImuSample>(), 4 + 4 + 8 + 8 + 8 + 8 + 8 + 32 + 24 + 24);
        assert_eq!(std::mem::size_of::<Marker>(), 32 + 24 + 8);
        assert_eq!(std::mem::align_of::<StateEstimate>(), 8);
        assert_eq!(std::mem::size_of::<StateEstimate>(), 4 + 4 + 8 + 8 + 8 + 8 + 8 + 4 + 4 + 8 + 6 * 8 * MAX_JOINTS);
        // The 38 coordinates of an OpenSim full-body model fit; more are clamped.
        assert_eq!(StateEstimate::empty(38).n_joints, 38);
        let e = StateEstimate::empty(MAX_JOINTS + 6);
        assert_eq!(e.n_joints as usize, MAX_JOINTS);
    }

    #[test]
    fn estimate_status_bits_are_distinct_single_bits() {
        let mut seen = 0u32;
        for (bit, name) in estimate_status::ALL {
            assert_eq!(bit.count_ones(), 1, "{name}");
            assert_eq!(seen & bit, 0, "{name}");
            seen |= bit;
        }
        assert_eq!(estimate_status::INPUT_FAULT, 1 << 18);
        assert_eq!(estimate_status::STEP_FAILED, 1 << 21);
    }

    #[test]
    fn topic_names() {
        assert_eq!(topic::service_name("kinefuse/test/", topic::IMU), "kinefuse/test/imu");
        assert_eq!(topic::notify_name("p", topic::ESTIMATE), "p/estimate/notify");
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(a > 0 && b >= a);
    }
}
