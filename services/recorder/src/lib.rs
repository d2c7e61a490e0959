//! # kinefuse-recorder
//!
//! The pipeline's recorder: subscribes to the configured topics under the pipeline prefix and writes
//!
//! * `pipeline.mcap` — a self-describing, append-only [MCAP](https://mcap.dev) log: one channel per topic
//!   (MCAP topic = the pipeline topic, e.g. `imu`; channel metadata `service` = `<prefix>/<topic>`,
//!   `type_name` = the iceoryx2 payload type name), a JSON Schema per channel (schema encoding
//!   `jsonschema`), messages as JSON (message encoding `json`, see [`json`]), log time = host
//!   `CLOCK_MONOTONIC` at reception by the recorder (ns), publish time = the message's `time_s` in ns
//!   (0 when negative or not finite; events: the log time), MCAP sequence = the message's `sequence`
//!   (low 32 bits; events: a counter). A metadata record `kinefuse.pipeline` holds the prefix, mode,
//!   buffer, config file and payload schema version. Chunks are zstd-compressed and buffered in memory
//!   until complete; the recorder closes the open chunk and flushes the file at least every
//!   `[recorder] flush-interval-s`, so the file on disk is always a readable prefix (complete records) up
//!   to the last flush, even if the process dies before `finish` (read it with a lenient linear reader,
//!   e.g. `mcap::io::MessageReader` with `skip_end_magic`, or `mcap recover`);
//! * `states.csv` — the received estimates with exactly the columns and bytes of `kinefuse estimate`
//!   ([`kinefuse_batch::output::states_columns`], joints in the estimator config's order), and
//!   `states.mot` (joint angles, degrees for revolute joints), when the pipeline has an `[estimator]` and
//!   the `estimate` topic is recorded. `states.csv` is streamed (header at the start, a row per estimate,
//!   flushed with the MCAP log: readable up to the last flush, constant memory); `states.mot` is written
//!   from it at the end (its header holds `nRows`), see [`states`];
//! * in `pipeline.mcap` as well, with the estimates, in Foxglove's published schemas (see [`foxglove`]):
//!   the model's link poses per estimate (`foxglove.FrameTransforms` on `/tf`: forward kinematics of the
//!   estimate's q, one transform per link, the root link in the fixed frame `world`) and its joint values
//!   (`foxglove.JointStates` on `/joint_states`), so the recording opens in Foxglove's 3-D and plot panels;
//!   on when the pipeline has an `[estimator]` and `estimate` is recorded, off with `[recorder] foxglove =
//!   false`;
//! * `recorder.json` — [`RecorderStats`]: per-topic counts, first/last time, sequence gaps, end-of-stream
//!   bookkeeping, and the estimates' compute time, latency (p50/p99/p99.9/max) and status-flag counts
//!   ([`timing`]).
//!
//! The recorder ends when every producer it records has sent END_OF_STREAM on `events` (producers: `imu`
//! if `[imu]`, `mocap` if `[mocap]`, `estimate` if `[estimator]`), when `stop()` returns true, or on
//! SIGINT/SIGTERM (after the first wait), always draining its subscribers first.
//!
//! [`echo()`] is the `kinefuse echo <topic>` consumer: one text line per sample.

mod echo;
pub mod foxglove;
mod front;
pub mod json;
pub mod states;
pub mod stats;
pub mod timing;

pub use echo::{DEFAULT_BUFFER, EchoEnd, EchoStats, echo, echo_with_buffer};
pub use front::{Args, main_with};

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use iceoryx2::port::subscriber::Subscriber;
use kinefuse_msgs::{
    ImuSample, JointSample, Marker, MarkerFrameHeader, SCHEMA_VERSION, StateEstimate, StreamEvent, monotonic_ns,
    stream_event, topic,
};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::config::{Mode, PipelineConfig};
use kinefuse_pipeline::ready::{Announcer, now_ns};
use serde::Serialize;

use crate::states::StatesWriter;
use crate::stats::{SequenceTracker, TopicMap, TopicStats};

/// The MCAP log's file name.
pub const MCAP_FILE: &str = "pipeline.mcap";
/// The estimates table.
pub const STATES_CSV: &str = "states.csv";
/// The joint angles as an OpenSim motion.
pub const STATES_MOT: &str = "states.mot";
/// The recording's summary ([`RecorderStats`]).
pub const SUMMARY_JSON: &str = "recorder.json";

/// Topics the recorder knows, in drain order (events last, so the data an END_OF_STREAM closes is taken
/// first).
pub const TOPICS: [&str; 5] = [topic::IMU, topic::MOCAP, topic::JOINTS, topic::ESTIMATE, topic::EVENTS];

/// Longest single wait, so `stop()` is polled at least this often.
const MAX_WAIT: Duration = Duration::from_millis(100);

/// Why the recording ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum EndReason {
    /// Every expected producer sent END_OF_STREAM.
    EndOfStream,
    /// `stop()` returned true.
    Stop,
    /// SIGINT / SIGTERM.
    Signal,
}

/// The files written, relative to the output folder.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Files {
    /// The MCAP log.
    pub mcap: String,
    /// `states.csv`, if written.
    pub states_csv: Option<String>,
    /// `states.mot`, if written.
    pub states_mot: Option<String>,
}

/// The estimates table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StatesStats {
    /// Joint names (the estimator config's order).
    pub joint_names: Vec<String>,
    /// Rows written.
    pub rows: usize,
    /// Estimates left out because their `n_joints` differs from the config's joint count.
    pub skipped: u64,
}

/// The Foxglove topics ([`foxglove`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FoxgloveStats {
    /// Topic of the link poses (`foxglove.FrameTransforms`).
    pub tf_topic: String,
    /// Topic of the joint values (`foxglove.JointStates`).
    pub joint_states_topic: String,
    /// The fixed frame the model's root link is placed in.
    pub world_frame: String,
    /// Transforms per `foxglove.FrameTransforms` message (the model's links).
    pub links: usize,
    /// `foxglove.FrameTransforms` messages written.
    pub frame_transforms: u64,
    /// `foxglove.JointStates` messages written.
    pub joint_states: u64,
    /// Estimates without link poses (a q that is not finite, or `n_joints` not the model's joint count;
    /// the latter have no joint values either).
    pub skipped: u64,
}

/// What a recording did (also written as `recorder.json`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RecorderStats {
    /// Pipeline prefix.
    pub prefix: String,
    /// Delivery mode (`lossless` / `live`).
    pub mode: String,
    /// The pipeline config file.
    pub pipeline_config: String,
    /// Output folder.
    pub out_dir: String,
    /// Why it ended.
    pub ended_by: EndReason,
    /// Wall time from subscription to the end, s.
    pub wall_time_s: f64,
    /// Flushes of the MCAP log (each closes a chunk).
    pub flushes: u64,
    /// Streams whose END_OF_STREAM ends the recording.
    pub expected_end_of_stream: Vec<String>,
    /// Streams whose END_OF_STREAM was received (any stream).
    pub received_end_of_stream: Vec<String>,
    /// Per topic.
    pub topics: TopicMap,
    /// The estimates table, if written.
    pub states: Option<StatesStats>,
    /// The estimates' compute time, latency and status flags ([`timing`]), if any arrived.
    pub estimates: Option<timing::EstimateSummary>,
    /// The Foxglove topics, if written.
    pub foxglove: Option<FoxgloveStats>,
    /// Files written.
    pub files: Files,
    /// Anomalies (malformed frames, unexpected events, …).
    pub warnings: Vec<String>,
}

fn mode_name(m: Mode) -> &'static str {
    match m {
        Mode::Lossless => "lossless",
        Mode::Live => "live",
    }
}

fn type_name(t: &str) -> &'static str {
    match t {
        topic::IMU => "kinefuse::ImuSample/1",
        topic::MOCAP => "kinefuse::MarkerFrameHeader/1 + [kinefuse::Marker/1]",
        topic::JOINTS => "kinefuse::JointSample/2",
        topic::ESTIMATE => "kinefuse::StateEstimate/2",
        _ => "kinefuse::StreamEvent/1",
    }
}

fn schema_of(t: &str) -> serde_json::Value {
    match t {
        topic::IMU => json::schema::imu(),
        topic::MOCAP => json::schema::mocap(),
        topic::JOINTS => json::schema::joints_sample(),
        topic::ESTIMATE => json::schema::estimate(),
        _ => json::schema::events(),
    }
}

/// `time_s` as MCAP nanoseconds (0 when negative or not finite).
pub(crate) fn time_ns(t_s: f64) -> u64 {
    let ns = (t_s * 1e9).round();
    if ns.is_finite() && ns >= 0.0 { ns as u64 } else { 0 }
}

/// The MCAP log being written.
struct Log {
    w: mcap::Writer<BufWriter<File>>,
    buf: Vec<u8>,
    dirty: bool,
    last_flush: Instant,
    interval: Duration,
    flushes: u64,
}

impl Log {
    fn create(path: &Path, interval: Duration) -> anyhow::Result<Self> {
        let file = File::create(path).with_context(|| format!("cannot create {}", path.display()))?;
        let w = mcap::WriteOptions::new()
            .library(format!("kinefuse-recorder/{} ({})", env!("CARGO_PKG_VERSION"), mcap::LIBRARY_IDENTIFIER))
            .compression(Some(mcap::Compression::Zstd))
            // The machine is shared: no compression worker threads.
            .compression_threads(0)
            // Buffer each chunk in memory and write it whole when it is closed: the file never holds a
            // half-written chunk with a placeholder header, only complete records up to the last flush.
            .disable_seeking(true)
            .create(BufWriter::new(file))
            .with_context(|| format!("{}: cannot start the MCAP log", path.display()))?;
        Ok(Self { w, buf: Vec::with_capacity(4096), dirty: false, last_flush: Instant::now(), interval, flushes: 0 })
    }

    fn write<T: Serialize>(
        &mut self,
        channel: u16,
        sequence: u32,
        log_ns: u64,
        pub_ns: u64,
        v: &T,
    ) -> anyhow::Result<()> {
        self.buf.clear();
        serde_json::to_writer(&mut self.buf, v).context("JSON encoding")?;
        let header =
            mcap::records::MessageHeader { channel_id: channel, sequence, log_time: log_ns, publish_time: pub_ns };
        self.w.write_to_known_channel(&header, &self.buf).context("writing the MCAP log")?;
        self.dirty = true;
        Ok(())
    }

    fn flush(&mut self) -> anyhow::Result<()> {
        self.w.flush().context("flushing the MCAP log")?;
        self.dirty = false;
        self.last_flush = Instant::now();
        self.flushes += 1;
        Ok(())
    }

    /// How long the next wait may last (at least 1 ms: see the note in [`run`]).
    fn wait_budget(&self) -> Duration {
        let budget = if self.dirty { self.interval.saturating_sub(self.last_flush.elapsed()) } else { self.interval };
        budget.clamp(Duration::from_millis(1), MAX_WAIT)
    }

    fn finish(mut self, path: &Path) -> anyhow::Result<()> {
        self.w.finish().with_context(|| format!("{}: finishing the MCAP log", path.display()))?;
        let file =
            self.w.into_inner().into_inner().map_err(|e| anyhow::anyhow!("{}: {}", path.display(), e.error()))?;
        file.sync_all().with_context(|| format!("{}: sync", path.display()))?;
        Ok(())
    }
}

enum Port {
    Imu(Subscriber<Ipc, ImuSample, ()>),
    Mocap(Subscriber<Ipc, [Marker], MarkerFrameHeader>),
    Joints(Subscriber<Ipc, JointSample, ()>),
    Estimate(Subscriber<Ipc, StateEstimate, ()>),
    Events(Subscriber<Ipc, StreamEvent, ()>),
}

struct Topic {
    name: &'static str,
    port: Port,
    /// MCAP channel; `None` = subscribed only for end-of-stream events.
    channel: Option<u16>,
    tracker: SequenceTracker,
}

/// The Foxglove channels of the log and the link poses they carry.
struct FoxgloveOut {
    poses: foxglove::LinkPoses,
    tf: u16,
    joint_states: u16,
    stats: FoxgloveStats,
}

/// Everything a received message updates.
struct Sink {
    log: Log,
    stats: TopicMap,
    states: Option<StatesWriter>,
    foxglove: Option<FoxgloveOut>,
    timing: timing::EstimateTiming,
    eos: BTreeMap<String, StreamEvent>,
    event_counter: u32,
    warnings: Vec<String>,
}

fn recv_err(t: &str, e: impl std::fmt::Debug) -> anyhow::Error {
    anyhow::anyhow!("receiving on topic {t}: {e:?}")
}

impl Sink {
    fn stats(&mut self, t: &str) -> &mut TopicStats {
        self.stats.entry(t.to_string()).or_default()
    }

    /// Takes up to `cap` samples from every subscriber; `true` when one had more.
    fn drain(&mut self, topics: &mut [Topic], cap: usize) -> anyhow::Result<bool> {
        let mut more = false;
        for t in topics.iter_mut() {
            let mut k = 0;
            while k < cap {
                if !self.receive_one(t)? {
                    break;
                }
                k += 1;
            }
            more |= k == cap;
        }
        Ok(more)
    }

    /// Receives and handles one sample of `t`; `false` when there was none.
    fn receive_one(&mut self, t: &mut Topic) -> anyhow::Result<bool> {
        let name = t.name;
        match &t.port {
            Port::Imu(s) => {
                let Some(sample) = s.receive().map_err(|e| recv_err(name, e))? else { return Ok(false) };
                let now = monotonic_ns();
                let m = *sample.payload();
                let pid = sample.header().publisher_id().value();
                drop(sample);
                self.sequenced(t, pid, m.sequence, m.time_s, now, &json::ImuSampleJson::from(&m))?;
            }
            Port::Mocap(s) => {
                let Some(sample) = s.receive().map_err(|e| recv_err(name, e))? else { return Ok(false) };
                let now = monotonic_ns();
                let h = *sample.user_header();
                let frame = json::MarkerFrameJson::new(&h, sample.payload());
                let pid = sample.header().publisher_id().value();
                drop(sample);
                if frame.markers.len() != h.n_markers as usize {
                    self.warn(format!(
                        "mocap frame {} (sequence {}): header says {} markers, slice holds {}",
                        h.frame_number,
                        h.sequence,
                        h.n_markers,
                        frame.markers.len()
                    ));
                }
                self.sequenced(t, pid, h.sequence, h.time_s, now, &frame)?;
            }
            Port::Joints(s) => {
                let Some(sample) = s.receive().map_err(|e| recv_err(name, e))? else { return Ok(false) };
                let now = monotonic_ns();
                let m = *sample.payload();
                let pid = sample.header().publisher_id().value();
                drop(sample);
                self.sequenced(t, pid, m.sequence, m.time_s, now, &json::JointSampleJson::from(&m))?;
            }
            Port::Estimate(s) => {
                let Some(sample) = s.receive().map_err(|e| recv_err(name, e))? else { return Ok(false) };
                let now = monotonic_ns();
                let m = *sample.payload();
                let pid = sample.header().publisher_id().value();
                drop(sample);
                self.timing.add(&m, now);
                if let Some(st) = &mut self.states
                    && !st.push(&m).context(STATES_CSV)?
                    && st.skipped() == 1
                {
                    let n = st.names().len();
                    self.warn(format!(
                        "estimate sequence {}: n_joints = {}, the estimator config has {n} joints (left out of {STATES_CSV})",
                        m.sequence, m.n_joints
                    ));
                }
                self.sequenced(t, pid, m.sequence, m.time_s, now, &json::StateEstimateJson::from(&m))?;
                self.foxglove(&m, now)?;
            }
            Port::Events(s) => {
                let Some(sample) = s.receive().map_err(|e| recv_err(name, e))? else { return Ok(false) };
                let now = monotonic_ns();
                let ev = *sample.payload();
                drop(sample);
                // The start-up handshake's chatter is neither logged nor counted (`kinefuse_pipeline::ready`).
                if ev.kind == stream_event::READY {
                    return Ok(true);
                }
                self.stats(name).message(None, now);
                if ev.kind == stream_event::END_OF_STREAM {
                    if self.eos.insert(ev.stream.as_str().to_string(), ev).is_some() {
                        self.warn(format!("second END_OF_STREAM for stream '{}'", ev.stream));
                    }
                } else {
                    self.warn(format!("unknown stream event kind {} (stream '{}')", ev.kind, ev.stream));
                }
                if let Some(ch) = t.channel {
                    let seq = self.event_counter;
                    self.event_counter = self.event_counter.wrapping_add(1);
                    let ns = now.max(0) as u64;
                    self.log.write(ch, seq, ns, ns, &json::StreamEventJson::from(&ev))?;
                }
            }
        }
        Ok(true)
    }

    fn sequenced<T: Serialize>(
        &mut self,
        t: &mut Topic,
        publisher: u128,
        sequence: u64,
        time_s: f64,
        now: i64,
        v: &T,
    ) -> anyhow::Result<()> {
        let st = self.stats.entry(t.name.to_string()).or_default();
        st.message(Some(time_s), now);
        t.tracker.observe(publisher, sequence, st);
        if let Some(ch) = t.channel {
            self.log.write(ch, sequence as u32, now.max(0) as u64, time_ns(time_s), v)?;
        }
        Ok(())
    }

    /// The estimate's joint values and link poses on the Foxglove channels, when they are written.
    fn foxglove(&mut self, m: &StateEstimate, now: i64) -> anyhow::Result<()> {
        let Some(fx) = &mut self.foxglove else { return Ok(()) };
        let (seq, log_ns, pub_ns) = (m.sequence as u32, now.max(0) as u64, time_ns(m.time_s));
        let n = fx.poses.joint_names().len();
        let problem = match m.q_rad.get(..n) {
            Some(q) if m.n_joints as usize == n => {
                self.log.write(fx.joint_states, seq, log_ns, pub_ns, &fx.poses.joint_states(m))?;
                fx.stats.joint_states += 1;
                match fx.poses.update(q) {
                    Ok(()) => {
                        self.log.write(fx.tf, seq, log_ns, pub_ns, &fx.poses.transforms(m.time_s))?;
                        fx.stats.frame_transforms += 1;
                        None
                    }
                    Err(e) => Some(e.to_string()),
                }
            }
            _ => Some(format!("n_joints = {}, the model has {n} joints (no joint values either)", m.n_joints)),
        };
        if let Some(p) = problem {
            fx.stats.skipped += 1;
            if fx.stats.skipped == 1 {
                self.warn(format!(
                    "estimate sequence {}: {p}: no link poses on {} (later ones: foxglove.skipped)",
                    m.sequence,
                    foxglove::TF_TOPIC
                ));
            }
        }
        Ok(())
    }

    /// Flushes the MCAP log and the estimates export together.
    fn flush(&mut self) -> anyhow::Result<()> {
        self.log.flush()?;
        if let Some(st) = &mut self.states {
            st.flush().context(STATES_CSV)?;
        }
        Ok(())
    }

    /// Flushes both when the log has unflushed records (every estimate is one) for a flush interval.
    fn flush_if_due(&mut self) -> anyhow::Result<()> {
        let dirty = self.log.dirty || self.states.as_ref().is_some_and(StatesWriter::dirty);
        if dirty && self.log.last_flush.elapsed() >= self.log.interval { self.flush() } else { Ok(()) }
    }

    fn warn(&mut self, w: String) {
        // Bounded: a stream of malformed samples must not grow the summary without limit.
        if self.warnings.len() < 100 {
            self.warnings.push(w);
        } else if self.warnings.len() == 100 {
            self.warnings.push("… further warnings left out".into());
        }
    }
}

/// What the recorder takes from the estimator config.
struct EstimatorModel {
    /// Joint names (state order).
    names: Vec<String>,
    /// Revolute flag per joint (`states.mot` in degrees).
    revolute: Vec<bool>,
    /// The model exactly as the estimator builds it (registration file applied).
    model: kinefuse_model::Model,
}

/// Joint names, revolute flags and model of the estimator config.
fn estimator_model(cfg: &PipelineConfig) -> anyhow::Result<Option<EstimatorModel>> {
    let Some(est) = &cfg.estimator else { return Ok(None) };
    let path = cfg.resolve(&est.config);
    let ecfg =
        kinefuse_config::load(&path).with_context(|| format!("[estimator] config = {}", est.config.display()))?;
    let built = kinefuse_config::build(&ecfg, None)?;
    let model = built.setup.model;
    let revolute = (0..built.joint_names.len())
        .map(|j| matches!(model.joints.get(j + 1), Some(kinefuse_model::JointModel::Revolute { .. })))
        .collect();
    Ok(Some(EstimatorModel { names: built.joint_names, revolute, model }))
}

/// Whether the Foxglove topics are wanted (`[recorder] foxglove`, default on).
fn foxglove_wanted(cfg: &PipelineConfig) -> bool {
    cfg.recorder.as_ref().is_none_or(|r| r.foxglove)
}

/// The link poses of the estimator's model.
fn link_poses(cfg: &PipelineConfig, model: kinefuse_model::Model) -> anyhow::Result<foxglove::LinkPoses> {
    let config = cfg.estimator.as_ref().map_or_else(String::new, |e| e.config.display().to_string());
    foxglove::LinkPoses::new(model)
        .map_err(|e| anyhow::anyhow!("{}: [estimator] config = {config}: Foxglove frames: {e}", cfg.source.display()))
}

/// Adds the Foxglove schemas and channels to the log (metadata: the estimate service they come from).
fn foxglove_channels(log: &mut Log, cfg: &PipelineConfig, poses: foxglove::LinkPoses) -> anyhow::Result<FoxgloveOut> {
    let meta: BTreeMap<String, String> = [
        ("source", topic::service_name(&cfg.prefix, topic::ESTIMATE)),
        ("model", poses.model().name.clone()),
        ("world_frame", foxglove::WORLD_FRAME.to_string()),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    let mut channel = |schema_name: &str, schema: serde_json::Value, t: &str| -> anyhow::Result<u16> {
        let text = serde_json::to_vec_pretty(&schema)?;
        let sid = log.w.add_schema(schema_name, "jsonschema", &text).context("MCAP schema")?;
        log.w.add_channel(sid, t, "json", &meta).context("MCAP channel")
    };
    let tf = channel(foxglove::FRAME_TRANSFORMS_SCHEMA, foxglove::schema::frame_transforms(), foxglove::TF_TOPIC)?;
    let joint_states =
        channel(foxglove::JOINT_STATES_SCHEMA, foxglove::schema::joint_states(), foxglove::JOINT_STATES_TOPIC)?;
    let stats = FoxgloveStats {
        tf_topic: foxglove::TF_TOPIC.into(),
        joint_states_topic: foxglove::JOINT_STATES_TOPIC.into(),
        world_frame: foxglove::WORLD_FRAME.into(),
        links: poses.links().len(),
        frame_transforms: 0,
        joint_states: 0,
        skipped: 0,
    };
    Ok(FoxgloveOut { poses, tf, joint_states, stats })
}

/// The topics to record and their flush interval, checked.
fn recorder_settings(cfg: &PipelineConfig) -> anyhow::Result<(Vec<&'static str>, Duration)> {
    let (topics, flush): (Vec<String>, f64) = match &cfg.recorder {
        Some(r) => (r.topics.clone(), r.flush_interval_s),
        None => (TOPICS.iter().map(|s| s.to_string()).collect(), 0.1),
    };
    let mut out = Vec::new();
    for t in &topics {
        let Some(k) = TOPICS.iter().find(|k| **k == t.as_str()) else {
            bail!("{}: [recorder] topics: unknown topic '{t}' (known: {})", cfg.source.display(), TOPICS.join(", "));
        };
        if !out.contains(k) {
            out.push(*k);
        }
    }
    if !(flush > 0.0) || !flush.is_finite() {
        bail!("{}: [recorder] flush-interval-s = {flush} must be a positive number of seconds", cfg.source.display());
    }
    Ok((out, Duration::from_secs_f64(flush)))
}

/// The input streams of the pipeline that the recorder records (it announces READY for them).
fn announced_streams(cfg: &PipelineConfig, recorded: &[&str]) -> Vec<&'static str> {
    let present =
        [(topic::IMU, cfg.imu.is_some()), (topic::MOCAP, cfg.mocap.is_some()), (topic::JOINTS, cfg.joints.is_some())];
    present.into_iter().filter(|(t, p)| *p && recorded.contains(t)).map(|(t, _)| t).collect()
}

/// The streams whose END_OF_STREAM ends the recording: the configured producers among the recorded topics.
#[must_use]
pub fn expected_producers(cfg: &PipelineConfig, recorded: &[&str]) -> Vec<String> {
    let mut p = Vec::new();
    for (present, t) in [
        (cfg.imu.is_some(), topic::IMU),
        (cfg.mocap.is_some(), topic::MOCAP),
        (cfg.joints.is_some(), topic::JOINTS),
        (cfg.estimator.is_some(), topic::ESTIMATE),
    ] {
        if present && recorded.contains(&t) {
            p.push(t.to_string());
        }
    }
    p
}

/// Creates the MCAP log with its `kinefuse.pipeline` metadata record.
fn start_log(cfg: &PipelineConfig, path: &Path, interval: Duration, recorded: &[&str]) -> anyhow::Result<Log> {
    let mut log = Log::create(path, interval)?;
    let meta: BTreeMap<String, String> = [
        ("prefix", cfg.prefix.clone()),
        ("mode", mode_name(cfg.mode).to_string()),
        ("buffer", cfg.buffer.to_string()),
        ("pipeline_config", cfg.source.display().to_string()),
        ("schema_version", SCHEMA_VERSION.to_string()),
        ("topics", recorded.join(",")),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v))
    .collect();
    log.w
        .write_metadata(&mcap::records::Metadata { name: "kinefuse.pipeline".into(), metadata: meta })
        .context("writing the MCAP metadata")?;
    Ok(log)
}

/// Subscribes to the recorded topics (and to `events` whenever a producer's end is awaited) and adds a
/// schema and channel per recorded topic to the log.
fn open_topics(
    bus: &Bus,
    log: &mut Log,
    cfg: &PipelineConfig,
    recorded: &[&str],
    expected: &[String],
) -> anyhow::Result<(Vec<Topic>, TopicMap)> {
    let mut stats = TopicMap::new();
    let mut topics = Vec::new();
    let subscribed =
        TOPICS.iter().copied().filter(|t| recorded.contains(t) || (*t == topic::EVENTS && !expected.is_empty()));
    for name in subscribed {
        let port = match name {
            topic::IMU => Port::Imu(bus.subscriber(name)?),
            topic::MOCAP => Port::Mocap(bus.slice_subscriber(name)?),
            topic::JOINTS => Port::Joints(bus.subscriber(name)?),
            topic::ESTIMATE => Port::Estimate(bus.subscriber(name)?),
            _ => Port::Events(bus.subscriber(name)?),
        };
        let channel = if recorded.contains(&name) {
            let schema = serde_json::to_vec_pretty(&schema_of(name))?;
            let title = schema_of(name)["title"].as_str().unwrap_or(name).to_string();
            let sid = log.w.add_schema(&title, "jsonschema", &schema).context("MCAP schema")?;
            let service = topic::service_name(&cfg.prefix, name);
            let meta: BTreeMap<String, String> =
                [("service".to_string(), service), ("type_name".to_string(), type_name(name).to_string())].into();
            Some(log.w.add_channel(sid, name, "json", &meta).context("MCAP channel")?)
        } else {
            None
        };
        stats.insert(
            name.to_string(),
            TopicStats {
                service: topic::service_name(&cfg.prefix, name),
                recorded: channel.is_some(),
                ..TopicStats::default()
            },
        );
        topics.push(Topic { name, port, channel, tracker: SequenceTracker::default() });
    }
    Ok((topics, stats))
}

/// Records the pipeline `cfg` into `out_dir` (created if needed) until every producer has ended, `stop()`
/// returns true, or the process is asked to terminate. The iceoryx2 ports are created in, and stay on,
/// the calling thread.
pub fn run(cfg: &PipelineConfig, out_dir: &Path, stop: &dyn Fn() -> bool) -> anyhow::Result<RecorderStats> {
    let (recorded, interval) = recorder_settings(cfg)?;
    let expected = expected_producers(cfg, &recorded);
    let est = if recorded.contains(&topic::ESTIMATE) { estimator_model(cfg)? } else { None };
    let (joints, poses) = match est {
        Some(e) if foxglove_wanted(cfg) => (Some((e.names, e.revolute)), Some(link_poses(cfg, e.model)?)),
        Some(e) => (Some((e.names, e.revolute)), None),
        None => (None, None),
    };
    std::fs::create_dir_all(out_dir).with_context(|| format!("cannot create {}", out_dir.display()))?;

    let bus = Bus::open("kinefuse-recorder", &cfg.prefix, cfg.mode, cfg.buffer)?;
    let mcap_path = out_dir.join(MCAP_FILE);
    keep_earlier_recording(out_dir);
    let mut log = start_log(cfg, &mcap_path, interval, &recorded)?;
    let (mut topics, stats) = open_topics(&bus, &mut log, cfg, &recorded, &expected)?;
    let warnings = poses.as_ref().map_or_else(Vec::new, |p| p.warnings().to_vec());
    let foxglove = poses.map(|p| foxglove_channels(&mut log, cfg, p)).transpose()?;
    // states.csv is streamed: its header (joints from the estimator config) now, a row per estimate.
    let states = joints.map(|(names, revolute)| StatesWriter::create(out_dir, names, revolute)).transpose()?;
    let mut sink = Sink {
        log,
        stats,
        states,
        foxglove,
        timing: timing::EstimateTiming::default(),
        eos: BTreeMap::new(),
        event_counter: 0,
        warnings,
    };
    // The header, schemas and channels (and the states.csv header) reach the disk before the first message.
    sink.flush()?;
    let cap = cfg.buffer.max(1);
    let started = Instant::now();
    let all_ended = |sink: &Sink| !expected.is_empty() && expected.iter().all(|s| sink.eos.contains_key(s));

    // The producers' start-up handshake: READY for each recorded input stream until it starts.
    let events_out = bus.publisher::<StreamEvent>(topic::EVENTS)?;
    let mut announcer = Announcer::new(&announced_streams(cfg, &recorded));
    let ended_by = loop {
        let pass_ns = now_ns();
        let more = sink.drain(&mut topics, cap)?;
        if !announcer.done() {
            for t in [topic::IMU, topic::MOCAP, topic::JOINTS] {
                if sink.stats.get(t).is_some_and(|s| s.count > 0) || sink.eos.contains_key(t) {
                    announcer.started(t);
                }
            }
            announcer.announce(&bus, &events_out, pass_ns);
        }
        sink.flush_if_due()?;
        if all_ended(&sink) {
            break EndReason::EndOfStream;
        }
        if stop() {
            break EndReason::Stop;
        }
        // More pending: go round again without waiting, but still see SIGINT/SIGTERM. (Never
        // `bus.wait(Duration::ZERO)`: a zero timeout on the listener's socket means "no timeout", it
        // blocks until the next notification.)
        let awake = if more { bus.node().wait(Duration::ZERO).is_ok() } else { wait(&bus, sink.log.wait_budget())? };
        if !awake {
            break EndReason::Signal;
        }
    };
    // In lossless mode a producer's samples are in our buffers before its END_OF_STREAM is sent: take
    // everything that is left.
    while sink.drain(&mut topics, cap)? {}
    drop(topics);
    drop(bus);
    let wall = started.elapsed().as_secs_f64();

    finish(cfg, out_dir, sink, expected, ended_by, wall)
}

/// A restarted recorder (`kinefuse run` sets `KINEFUSE_RESTART_COUNT` = n > 0) keeps what its
/// predecessor wrote: `pipeline.mcap` (readable up to its last flush) becomes `pipeline.part<n>.mcap` and
/// `states.csv` (streamed, likewise) `states.part<n>.csv` before the new files are created. A first run
/// overwrites, as before.
fn keep_earlier_recording(out_dir: &Path) {
    let n = kinefuse_pipeline::driver::restart_count();
    if n == 0 {
        return;
    }
    for (file, kept) in [(MCAP_FILE, format!("pipeline.part{n}.mcap")), (STATES_CSV, format!("states.part{n}.csv"))] {
        let old = out_dir.join(file);
        if !old.exists() {
            continue;
        }
        let kept = out_dir.join(kept);
        match std::fs::rename(&old, &kept) {
            Ok(()) => tracing::info!("restart {n}: the earlier {file} is kept as {}", kept.display()),
            Err(e) => tracing::warn!("cannot keep {} as {}: {e}", old.display(), kept.display()),
        }
    }
}

/// [`Bus::wait`], with SIGINT/SIGTERM during the wait reported as `Ok(false)`: the signal interrupts the
/// listener's wait, which `Bus::wait` returns as an error.
pub(crate) fn wait(bus: &Bus, timeout: Duration) -> anyhow::Result<bool> {
    match bus.wait(timeout) {
        Ok(awake) => Ok(awake),
        Err(_) if bus.node().wait(Duration::ZERO).is_err() => Ok(false),
        Err(e) => Err(e.into()),
    }
}

fn finish(
    cfg: &PipelineConfig,
    out_dir: &Path,
    mut sink: Sink,
    expected: Vec<String>,
    ended_by: EndReason,
    wall_time_s: f64,
) -> anyhow::Result<RecorderStats> {
    let eos: Vec<(String, StreamEvent)> = sink.eos.iter().map(|(k, v)| (k.clone(), *v)).collect();
    for (stream, ev) in &eos {
        match sink.stats.get_mut(stream) {
            Some(st) => st.end_of_stream(ev.last_sequence, ev.count),
            None if !TOPICS.contains(&stream.as_str()) => {
                sink.warn(format!("END_OF_STREAM for unknown stream '{stream}'"));
            }
            None => {}
        }
    }
    for s in &expected {
        if !sink.eos.contains_key(s) {
            sink.warn(format!("no END_OF_STREAM from stream '{s}'"));
        }
    }
    let mut files = Files { mcap: MCAP_FILE.into(), states_csv: None, states_mot: None };
    let states = match sink.states.take() {
        Some(st) => {
            let s = st.finish()?;
            files.states_csv = Some(STATES_CSV.into());
            files.states_mot = Some(STATES_MOT.into());
            Some(s)
        }
        None => None,
    };
    let flushes = sink.log.flushes;
    sink.log.finish(&out_dir.join(MCAP_FILE))?;
    let stats = RecorderStats {
        prefix: cfg.prefix.clone(),
        mode: mode_name(cfg.mode).into(),
        pipeline_config: cfg.source.display().to_string(),
        out_dir: out_dir.display().to_string(),
        ended_by,
        wall_time_s,
        flushes,
        expected_end_of_stream: expected,
        received_end_of_stream: sink.eos.keys().cloned().collect(),
        topics: sink.stats,
        states,
        estimates: sink.timing.summary(),
        foxglove: sink.foxglove.map(|f| f.stats),
        files,
        warnings: sink.warnings,
    };
    let path = out_dir.join(SUMMARY_JSON);
    let text = serde_json::to_string_pretty(&stats)?;
    std::fs::write(&path, text + "\n").with_context(|| format!("cannot write {}", path.display()))?;
    Ok(stats)
}

/// The output folder: `out` if given, else `[recorder] out` resolved against the config file
/// (default `out/pipeline`).
#[must_use]
pub fn out_dir(cfg: &PipelineConfig, out: Option<&Path>) -> PathBuf {
    match (out, &cfg.recorder) {
        (Some(o), _) => o.to_path_buf(),
        (None, Some(r)) => cfg.resolve(&r.out),
        (None, None) => cfg.resolve(Path::new("out/pipeline")),
    }
}

/// Checks the recorder settings of `cfg` without subscribing (unknown topics, flush interval, the
/// estimator config and the model's Foxglove frames when `estimate` is recorded).
pub fn check(cfg: &PipelineConfig) -> anyhow::Result<()> {
    let (recorded, _) = recorder_settings(cfg)?;
    if recorded.contains(&topic::ESTIMATE)
        && let Some(e) = estimator_model(cfg)?
        && foxglove_wanted(cfg)
    {
        link_poses(cfg, e.model)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    fn cfg(text: &str) -> PipelineConfig {
        PipelineConfig::parse(text, Path::new("/nonexistent/p.toml")).unwrap()
    }

    #[test]
    fn settings_are_checked() {
        let c = cfg("prefix = \"p\"\n[recorder]\ntopics = [\"imu\", \"bogus\"]\n");
        let e = recorder_settings(&c).unwrap_err().to_string();
        assert!(e.contains("unknown topic 'bogus'"), "{e}");
        let c = cfg("prefix = \"p\"\n[recorder]\nflush-interval-s = 0.0\n");
        assert!(recorder_settings(&c).unwrap_err().to_string().contains("flush-interval-s"));
        let c = cfg("prefix = \"p\"\n");
        let (t, d) = recorder_settings(&c).unwrap();
        assert_eq!(t, TOPICS.to_vec());
        assert_eq!(d, Duration::from_millis(100));
    }

    #[test]
    fn producers_are_the_configured_recorded_sources() {
        let c = cfg("prefix = \"p\"\n[imu]\nsource = \"replay\"\nfile = \"x.csv\"\n[estimator]\nconfig = \"e.toml\"\n");
        assert_eq!(expected_producers(&c, &TOPICS), vec!["imu", "estimate"]);
        assert_eq!(expected_producers(&c, &["estimate", "events"]), vec!["estimate"]);
        assert!(expected_producers(&c, &["joints"]).is_empty());
    }

    #[test]
    fn time_to_ns() {
        assert_eq!(time_ns(0.1), 100_000_000);
        assert_eq!(time_ns(7.995), 7_995_000_000);
        assert_eq!(time_ns(-1.0), 0);
        assert_eq!(time_ns(f64::NAN), 0);
    }

    #[test]
    fn out_dir_prefers_the_command_line() {
        let c = cfg("prefix = \"p\"\n[recorder]\nout = \"o\"\n");
        assert_eq!(out_dir(&c, Some(Path::new("x"))), PathBuf::from("x"));
        assert_eq!(out_dir(&c, None), PathBuf::from("/nonexistent/o"));
    }
}
