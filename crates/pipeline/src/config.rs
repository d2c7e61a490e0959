//! The pipeline config (`config/pipeline/*.toml`): the topic prefix, the delivery mode and one section per
//! service. Paths resolve relative to the file; unknown keys are errors.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::PipelineError;

/// Delivery mode of every topic of the pipeline.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// Nothing is ever dropped: publishers wait for slow subscribers (back-pressure). For replays and tests.
    #[default]
    Lossless,
    /// Sensors never wait: a full subscriber buffer loses its oldest samples (counted by sequence gaps).
    Live,
}

/// The host clock of the pipeline's stamps (`host_receive_ns`, the estimates' latency, `time-base =
/// "host"` sources).
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Clock {
    /// `CLOCK_MONOTONIC`: one machine (or hosts sharing one kernel clock).
    #[default]
    Monotonic,
    /// `CLOCK_REALTIME`: hosts whose clocks chrony or PTP keep together (docs/deployment.md).
    Realtime,
}

impl Clock {
    /// The value of [`kinefuse_msgs::CLOCK_ENV`].
    #[must_use]
    pub fn env_value(self) -> &'static str {
        match self {
            Clock::Monotonic => "monotonic",
            Clock::Realtime => "realtime",
        }
    }
}

/// How a replay paces its samples.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq)]
#[serde(rename_all = "kebab-case")]
pub enum Timing {
    /// As fast as the consumers take it (lossless mode makes this deterministic).
    #[default]
    AsFastAsPossible,
    /// At the recording's own rate.
    Realtime,
    /// At `factor` × the recording's rate.
    Speed(f64),
}

/// A recorded file to publish.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct ReplaySource {
    /// The file (imu: wide CSV or OpenSense gyro .sto; mocap: TRC or C3D, chosen by extension; joints: CSV).
    pub file: PathBuf,
    /// Pacing.
    #[serde(default)]
    pub timing: Timing,
    /// Start publishing only once this many subscribers are connected (lossless start-up).
    #[serde(default)]
    pub wait_for_subscribers: usize,
}

/// `[imu]` / `[mocap]` / `[joints]`: a source of samples.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", tag = "source")]
pub enum SourceSection {
    /// Replay of a recorded file.
    Replay(ReplaySource),
    /// Live Xsens MTi devices on serial ports (Xbus MTData2), `[imu]` only.
    Xbus(XbusSource),
    /// Live VectorNav devices on serial ports (binary output, Common group), `[imu]` only.
    Vectornav(VectornavSource),
    /// Text-line IMU output on serial ports (e.g. Arduino MPU6050 sketches), `[imu]` only.
    Text(TextSource),
    /// A candump log (`candump -l`) of Xsens MTi CAN output, replayed, or a live `candump -L` stream (stdin or
    /// a FIFO), `[imu]` only.
    Candump(CandumpSource),
    /// Live Xsens MTi CAN output on a SocketCAN interface (Linux), `[imu]` only.
    Socketcan(SocketcanSource),
}

/// `[imu] source = "vectornav"`: VectorNav devices on serial ports, one IMU per port, already streaming
/// binary output with the Common-group fields TimeStartup, AngularRate and Accel.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct VectornavSource {
    /// The ports, e.g. `ports = [{ path = "/dev/ttyUSB0", imu = "imu_upper", baud = 921600 }]`.
    pub ports: Vec<SerialPortEntry>,
    /// Clock of `time_s`: `device` (default) or `host` (several devices on one time base).
    #[serde(default)]
    pub time_base: TimeBase,
    /// Start publishing only once this many subscribers are connected.
    #[serde(default)]
    pub wait_for_subscribers: usize,
}

/// `[imu] source = "text"`: text-line IMU output on serial ports, one IMU per port.
///
/// The line format is the text decoder's [`kinefuse_protocols::text::TextConfig`] (the same TOML keys as
/// `kinefuse decode --protocol text --config`), given either inline as `format = { ... }` / `[imu.format]`
/// or as a file `format-file = "mpu.toml"` (relative to this config); neither = the decoder's default
/// (i2cdevlib MPU6050 raw `a/g:` lines).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct TextSource {
    /// The ports, e.g. `ports = [{ path = "/dev/ttyACM0", imu = "imu_upper", baud = 115200 }]`.
    pub ports: Vec<SerialPortEntry>,
    /// The line format, inline.
    #[serde(default)]
    pub format: Option<kinefuse_protocols::text::TextConfig>,
    /// The line format, as a TOML file (exclusive with `format`).
    #[serde(default)]
    pub format_file: Option<PathBuf>,
    /// Clock of `time_s`: `device` (default) or `host` (several devices on one time base).
    #[serde(default)]
    pub time_base: TimeBase,
    /// Start publishing only once this many subscribers are connected.
    #[serde(default)]
    pub wait_for_subscribers: usize,
}

/// One serial port of a [`VectornavSource`] or [`TextSource`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct SerialPortEntry {
    /// The device, e.g. `/dev/ttyUSB0`.
    pub path: PathBuf,
    /// The IMU name (the estimator config's `[[imu]] name`).
    pub imu: String,
    /// Baud rate (default 115200).
    #[serde(default = "default_serial_baud")]
    pub baud: u32,
}

fn default_serial_baud() -> u32 {
    115_200
}

/// `[imu] source = "candump"`: a candump log of Xsens MTi CAN output, replayed like a recording, or a live
/// `candump -L` stream read from stdin (`file = "-"`) or a FIFO.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct CandumpSource {
    /// The log (`candump -l` / `candump -L` format), relative to this config; `-` is standard input.
    pub file: PathBuf,
    /// Read the file as a live stream (no pacing: samples are published as they are read, stamped on
    /// arrival, until the writer closes it) rather than replay it. Default: live for standard input and
    /// FIFOs, replay for regular files.
    #[serde(default)]
    pub live: Option<bool>,
    /// The DBC (default: the shipped `config/can/xsens-mti.dbc`).
    #[serde(default)]
    pub dbc: Option<PathBuf>,
    /// Which DBC signals are which (the same TOML keys as `kinefuse decode --protocol candump --config`);
    /// default: the Xsens names.
    #[serde(default)]
    pub signals: Option<kinefuse_protocols::can::xsens::CanImuMapping>,
    /// The devices on the bus: e.g. `nodes = [{ imu = "imu_upper", id-base = 0x000 }, { imu = "imu_lower",
    /// id-base = 0x100 }]`. A frame belongs to the node with the largest `id-base` not above its id (and,
    /// when given, the same `interface`); its id minus that base is looked up in the DBC.
    pub nodes: Vec<CanNode>,
    /// Pacing of a replay (on the log's receive times); not allowed for a live stream, which its writer paces.
    #[serde(default)]
    pub timing: Option<Timing>,
    /// Clock of `time_s` of a live stream: `device` (default) or `host`; a replay always uses the device clock.
    #[serde(default)]
    pub time_base: Option<TimeBase>,
    /// Start publishing only once this many subscribers are connected.
    #[serde(default)]
    pub wait_for_subscribers: usize,
}

/// `[imu] source = "socketcan"`: Xsens MTi CAN output read live from a SocketCAN interface (Linux).
///
/// The bitrate is not ours to set: it belongs to the interface (`ip link set can0 type can bitrate 1000000
/// restart-ms 100 && ip link set can0 up`); a `bitrate` key is an error that says so.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct SocketcanSource {
    /// The interface, e.g. `can0` (`vcan0` for tests).
    pub interface: String,
    /// Not a setting: present only to give a clear error (the bitrate is set with `ip link`).
    #[serde(default)]
    pub bitrate: Option<toml::Value>,
    /// The DBC (default: the shipped `config/can/xsens-mti.dbc`).
    #[serde(default)]
    pub dbc: Option<PathBuf>,
    /// Which DBC signals are which (as for `candump`); default: the Xsens names.
    #[serde(default)]
    pub signals: Option<kinefuse_protocols::can::xsens::CanImuMapping>,
    /// The devices on the bus, as for `candump` (a node's `interface`, if given, must be this interface).
    pub nodes: Vec<CanNode>,
    /// Clock of `time_s`: `device` (default) or `host` (several devices on one time base).
    #[serde(default)]
    pub time_base: TimeBase,
    /// Start publishing only once this many subscribers are connected.
    #[serde(default)]
    pub wait_for_subscribers: usize,
}

/// One device of a [`CandumpSource`] or [`SocketcanSource`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct CanNode {
    /// The IMU name (the estimator config's `[[imu]] name`).
    pub imu: String,
    /// Offset of the device's CAN ids from the DBC's (default 0).
    #[serde(default)]
    pub id_base: u32,
    /// Only frames logged on this interface (e.g. `can1`); default: any.
    #[serde(default)]
    pub interface: Option<String>,
}

/// Which clock a live source (serial ports, CAN) stamps `time_s` with.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum TimeBase {
    /// The device's own clock (unwrapped), s: exact sample spacing, but each device has its own origin and
    /// drift (one device, or hardware-synchronised devices).
    #[default]
    Device,
    /// Host CLOCK_MONOTONIC, s, through each device's online clock fit `host = a + b·device` (lower-envelope
    /// regression, docs/timing.md): several devices land on one time base, and the device's sample spacing
    /// is kept (not the USB jitter).
    Host,
}

/// `[imu] source = "xbus"`: Xsens MTi devices on serial ports, one IMU per port.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct XbusSource {
    /// The ports, e.g. `ports = [{ path = "/dev/ttyUSB0", imu = "imu_upper", baud = 921600 }]`.
    pub ports: Vec<XbusPort>,
    /// Run the GoToConfig → SetOutputConfiguration → GoToMeasurement handshake at start-up (otherwise the
    /// devices must already stream MTData2 with Acceleration and RateOfTurn).
    #[serde(default)]
    pub configure: bool,
    /// Output rate requested by the handshake, Hz.
    #[serde(default = "default_xbus_rate")]
    pub rate_hz: u16,
    /// Clock of `time_s`: `device` (default) or `host` (several devices on one time base).
    #[serde(default)]
    pub time_base: TimeBase,
    /// Start publishing only once this many subscribers are connected.
    #[serde(default)]
    pub wait_for_subscribers: usize,
}

/// One serial port of an [`XbusSource`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct XbusPort {
    /// The device, e.g. `/dev/ttyUSB0`.
    pub path: PathBuf,
    /// The IMU name (the estimator config's `[[imu]] name`).
    pub imu: String,
    /// Baud rate.
    #[serde(default = "default_xbus_baud")]
    pub baud: u32,
}

fn default_xbus_rate() -> u16 {
    100
}
fn default_xbus_baud() -> u32 {
    921_600
}

impl SourceSection {
    /// The replayed file, when this is a replay.
    #[must_use]
    #[allow(unreachable_patterns)]
    pub fn replay(&self) -> Option<&ReplaySource> {
        match self {
            SourceSection::Replay(r) => Some(r),
            _ => None,
        }
    }
}

/// `[mocap] source = "qtm"`: a live Qualisys QTM real-time server (TCP, little-endian protocol).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct QtmSource {
    /// Host name or address of the QTM computer.
    pub host: String,
    /// TCP port of the little-endian RT protocol (QTM default 22223).
    #[serde(default = "default_qtm_port")]
    pub port: u16,
    /// Longest wait for the server's replies to commands (connect, version, parameters), s.
    #[serde(default = "default_live_timeout")]
    pub timeout_s: f64,
    /// Reconnection attempts after the connection is lost (0 = the run ends with an error naming host:port).
    #[serde(default)]
    pub reconnect_attempts: u32,
}

/// `[mocap] source = "natnet"`: a live OptiTrack Motive NatNet server (UDP unicast or multicast).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct NatnetSource {
    /// Host name or address of the Motive computer.
    pub host: String,
    /// UDP command port of the server (Motive default 1510).
    #[serde(default = "default_natnet_command_port")]
    pub command_port: u16,
    /// Local UDP port the frames arrive on (0 = any: the server answers to the command socket).
    #[serde(default)]
    pub data_port: u16,
    /// Longest wait for the server's reply to the connect request, s.
    #[serde(default = "default_live_timeout")]
    pub timeout_s: f64,
    /// Local address the client's sockets bind to (and the interface a multicast group is joined on).
    #[serde(default = "default_natnet_local_address")]
    pub local_address: String,
    /// Multicast group the frames are sent to (Motive default `239.255.42.99`); absent = unicast.
    #[serde(default)]
    pub multicast: Option<String>,
    /// NatNet version of the stream (`"3.1"`, `"4.1"`, …) instead of the one in the server-info reply.
    #[serde(default)]
    pub natnet_version: Option<String>,
    /// End the stream after this long without a frame, s (0 = wait for frames forever).
    #[serde(default)]
    pub idle_timeout_s: f64,
}

fn default_natnet_local_address() -> String {
    "0.0.0.0".into()
}

fn default_qtm_port() -> u16 {
    22223
}
fn default_natnet_command_port() -> u16 {
    1510
}
fn default_live_timeout() -> f64 {
    5.0
}

/// `[mocap]`: a source of marker frames (a recorded file or a live mocap server).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case", tag = "source")]
pub enum MocapSection {
    /// Replay of a recorded TRC or C3D file.
    Replay(ReplaySource),
    /// A Qualisys QTM real-time server.
    Qtm(QtmSource),
    /// An OptiTrack NatNet server.
    Natnet(NatnetSource),
}

impl MocapSection {
    /// The replayed file, when this is a replay.
    #[must_use]
    pub fn replay(&self) -> Option<&ReplaySource> {
        match self {
            MocapSection::Replay(r) => Some(r),
            _ => None,
        }
    }
}

/// `[estimator]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct EstimatorSection {
    /// The estimator config (same file as `kinefuse estimate --config`).
    pub config: PathBuf,
    /// Longest wait for a late stream before an epoch is processed without it, s (live mode).
    #[serde(default = "default_max_wait")]
    pub max_wait_s: f64,
    /// Reference files for q0 (`q-from-truth`) as in `kinefuse estimate --truth`.
    #[serde(default)]
    pub truth: Vec<PathBuf>,
    /// Where the estimator keeps its filter checkpoint, which a restarted estimator resumes from
    /// (`kinefuse run` sets [`CHECKPOINT_FILE_ENV`] to a file in its run folder, which takes precedence).
    /// Relative to the pipeline config; none: no checkpoint unless the launcher gives one.
    #[serde(default)]
    pub checkpoint_file: Option<PathBuf>,
    /// Stream time between two checkpoint writes, s (0, the default: after every estimate, so a restarted
    /// estimator re-publishes nothing its predecessor published, up to the one estimate of a kill between
    /// publishing and writing).
    #[serde(default = "default_checkpoint_interval")]
    pub checkpoint_interval_s: f64,
}

/// Environment variable naming the estimator's checkpoint file (set by `kinefuse run`).
pub const CHECKPOINT_FILE_ENV: &str = "KINEFUSE_CHECKPOINT_FILE";

fn default_max_wait() -> f64 {
    0.05
}

fn default_checkpoint_interval() -> f64 {
    0.0
}

/// `[recorder]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RecorderSection {
    /// Topics to record (default: all).
    #[serde(default = "all_topics")]
    pub topics: Vec<String>,
    /// Output folder (overridden by `kinefuse run --out`).
    #[serde(default = "default_out")]
    pub out: PathBuf,
    /// Longest time between flushes, s.
    #[serde(default = "default_flush")]
    pub flush_interval_s: f64,
    /// Also write the model's link poses (`foxglove.FrameTransforms` on `/tf`) and the joint values
    /// (`foxglove.JointStates` on `/joint_states`) per estimate (default on; needs `[estimator]` and the
    /// `estimate` topic).
    #[serde(default = "default_foxglove")]
    pub foxglove: bool,
}

fn all_topics() -> Vec<String> {
    use kinefuse_msgs::topic;
    [topic::IMU, topic::MOCAP, topic::JOINTS, topic::ESTIMATE, topic::EVENTS].iter().map(|s| s.to_string()).collect()
}
fn default_out() -> PathBuf {
    PathBuf::from("out/pipeline")
}
fn default_flush() -> f64 {
    0.1
}
fn default_foxglove() -> bool {
    true
}

/// A whole pipeline.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct PipelineConfig {
    /// Prefix of every service name (two pipelines on one machine must differ).
    pub prefix: String,
    /// Delivery mode.
    #[serde(default)]
    pub mode: Mode,
    /// Subscriber buffer size (samples per topic).
    #[serde(default = "default_buffer")]
    pub buffer: usize,
    /// IMU acquisition.
    pub imu: Option<SourceSection>,
    /// Mocap ingestion.
    pub mocap: Option<MocapSection>,
    /// Estimator.
    pub estimator: Option<EstimatorSection>,
    /// Recorder.
    pub recorder: Option<RecorderSection>,
    /// Joint sensors (encoders, torque sensors): `source = "replay"` of an encoders CSV, published by
    /// imu-acquisition merged with the `[imu]` stream in time order (one clock, one pacer).
    #[serde(default)]
    pub joints: Option<SourceSection>,
    /// `[services.<name>]`: how `kinefuse run` supervises each service (restart policy, stop timeout).
    #[serde(default)]
    pub services: std::collections::BTreeMap<ServiceKind, ServicePolicy>,
    /// `[hosts.<name>]`: a pipeline split across machines (which services run where, the tunnel's Zenoh
    /// endpoints; [`crate::hosts`]).
    #[serde(default)]
    pub hosts: std::collections::BTreeMap<String, crate::hosts::HostSection>,
    /// `[tunnel]`: the Zenoh tunnel between the hosts.
    #[serde(default)]
    pub tunnel: crate::hosts::TunnelSection,
    /// The host clock every service stamps with (`kinefuse run` passes it on as
    /// [`kinefuse_msgs::CLOCK_ENV`]).
    #[serde(default)]
    pub clock: Clock,
    /// Folder relative paths resolve against (set by the loader).
    #[serde(skip)]
    pub base_dir: PathBuf,
    /// The file (set by the loader).
    #[serde(skip)]
    pub source: PathBuf,
}

/// The services `kinefuse run` starts (keys of `[services.<name>]`).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[serde(rename_all = "kebab-case")]
pub enum ServiceKind {
    /// `kinefuse-imu-acquisition` (`[imu]` and `[joints]`).
    ImuAcquisition,
    /// `kinefuse-mocap-ingest` (`[mocap]`).
    MocapIngest,
    /// `kinefuse-estimator`.
    Estimator,
    /// `kinefuse-recorder`.
    Recorder,
    /// `kinefuse-tunnel`: the Zenoh tunnel of a pipeline split across hosts (`kinefuse run --host`).
    Tunnel,
}

impl ServiceKind {
    /// The binary (and iceoryx2 node) name.
    #[must_use]
    pub fn binary(self) -> &'static str {
        match self {
            ServiceKind::ImuAcquisition => "kinefuse-imu-acquisition",
            ServiceKind::MocapIngest => "kinefuse-mocap-ingest",
            ServiceKind::Estimator => "kinefuse-estimator",
            ServiceKind::Recorder => "kinefuse-recorder",
            ServiceKind::Tunnel => "kinefuse-tunnel",
        }
    }

    /// The `[services.<name>]` key.
    #[must_use]
    pub fn key(self) -> &'static str {
        self.binary().trim_start_matches("kinefuse-")
    }
}

/// When `kinefuse run` restarts a service that exited.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Restart {
    /// Never: a failure stops the pipeline.
    #[default]
    Never,
    /// After a non-zero exit or a fatal signal (kill −9), up to `max-restarts` times, with exponential backoff.
    OnFailure,
}

/// `[services.<name>]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct ServicePolicy {
    /// Restart policy (default `never`).
    #[serde(default)]
    pub restart: Restart,
    /// Most restarts over the whole run (default 3); the next failure stops the pipeline.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Delay before the first restart, s (default 0.2); doubles after every restart.
    #[serde(default = "default_backoff")]
    pub backoff_s: f64,
    /// Longest restart delay, s (default 5).
    #[serde(default = "default_backoff_max")]
    pub backoff_max_s: f64,
    /// On a stop: longest wait after SIGTERM before SIGKILL, s (default 5).
    #[serde(default = "default_stop_timeout")]
    pub stop_timeout_s: f64,
}

impl Default for ServicePolicy {
    fn default() -> Self {
        Self {
            restart: Restart::Never,
            max_restarts: default_max_restarts(),
            backoff_s: default_backoff(),
            backoff_max_s: default_backoff_max(),
            stop_timeout_s: default_stop_timeout(),
        }
    }
}

impl ServicePolicy {
    /// The delay before restart number `n` (1-based): `backoff-s · 2^(n−1)`, at most `backoff-max-s`.
    #[must_use]
    pub fn backoff(&self, n: u32) -> std::time::Duration {
        let s = self.backoff_s * 2f64.powi(n.saturating_sub(1).min(60) as i32);
        std::time::Duration::from_secs_f64(s.min(self.backoff_max_s).max(0.0))
    }
}

fn default_max_restarts() -> u32 {
    3
}
fn default_backoff() -> f64 {
    0.2
}
fn default_backoff_max() -> f64 {
    5.0
}
fn default_stop_timeout() -> f64 {
    5.0
}

fn default_buffer() -> usize {
    1024
}

impl PipelineConfig {
    /// Reads and parses a pipeline config.
    pub fn load(path: &Path) -> Result<Self, PipelineError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| PipelineError::Config { path: path.to_path_buf(), message: format!("cannot read: {e}") })?;
        Self::parse(&text, path)
    }

    /// Parses config text (`path` names it in errors and anchors relative paths).
    pub fn parse(text: &str, path: &Path) -> Result<Self, PipelineError> {
        let mut c: PipelineConfig = toml::from_str(text)
            .map_err(|e| PipelineError::Config { path: path.to_path_buf(), message: e.to_string() })?;
        if c.prefix.is_empty() || c.prefix.contains(char::is_whitespace) {
            return Err(PipelineError::Config {
                path: path.to_path_buf(),
                message: format!("prefix '{}' must be non-empty and without spaces", c.prefix),
            });
        }
        if c.buffer == 0 {
            return Err(PipelineError::Config { path: path.to_path_buf(), message: "buffer must be ≥ 1".into() });
        }
        for (k, p) in &c.services {
            let ok = |v: f64| (0.0..1e6).contains(&v);
            if !(ok(p.backoff_s) && ok(p.backoff_max_s) && ok(p.stop_timeout_s)) {
                return Err(PipelineError::Config {
                    path: path.to_path_buf(),
                    message: format!(
                        "[services.{}]: backoff-s, backoff-max-s and stop-timeout-s must be seconds in [0, 1e6)",
                        k.key()
                    ),
                });
            }
        }
        if c.joints.is_some() && c.imu.is_none() {
            return Err(PipelineError::Config {
                path: path.to_path_buf(),
                message: "[joints] is published by imu-acquisition together with [imu]: add an [imu] section".into(),
            });
        }
        crate::hosts::validate(&c).map_err(|message| PipelineError::Config { path: path.to_path_buf(), message })?;
        c.base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        c.source = path.to_path_buf();
        Ok(c)
    }

    /// Resolves a path written in this config.
    #[must_use]
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() { p.to_path_buf() } else { self.base_dir.join(p) }
    }
}
