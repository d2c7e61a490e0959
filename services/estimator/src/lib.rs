//! The live estimator process: subscribes to `<prefix>/imu`, `<prefix>/mocap` and `<prefix>/events`,
//! assembles epochs exactly as the offline run does ([`kinefuse_batch::assembler`]), steps the same
//! [`kinefuse_estimator::Iekf`] and publishes a [`StateEstimate`] per epoch on `<prefix>/estimate`.
//! It wakes on the pipeline's notify event and never busy-spins. When every producer has sent
//! END_OF_STREAM and everything is processed, it sends its own END_OF_STREAM and returns.
//!
//! Joint sensors: when the estimator config has `[[encoder]]` / `[[torque-sensor]]` entries it also
//! subscribes to `<prefix>/joints` (the pipeline's `[joints]` source) and waits for that stream like the
//! others.
//!
//! Faults never stop the run: duplicated, out-of-order, late or NaN-stamped samples are dropped and
//! counted ([`kinefuse_batch::assembler::StreamFaults`]), non-finite values are missing data, and the next
//! estimate carries [`estimate_status::INPUT_FAULT`]; a time gap longer than [`BRIDGE_AFTER_STEPS`] filter periods
//! (a dropout, a restarted producer, a clock jump) is bridged by prediction-only steps at the filter
//! period and flagged [`estimate_status::BRIDGED`]; a filter step that fails (non-finite prediction) is counted and
//! skipped, the filter staying where it was. A restarted estimator (`kinefuse run` restart) starts from
//! the configured initial state and flags its first estimate [`estimate_status::RESTARTED`].
//!
//! `[initial.static]` (without q-from-truth): q0 comes from the first static window of the IMU stream, as
//! offline. The service buffers the IMU rows inside the filter window ([`StaticBuffer`]) and the epochs the
//! assembler releases, and publishes nothing until the window is decided
//! ([`kinefuse_batch::init::static_window_state`]: at the first sample breaking the rule after a window
//! qualified, at the end of the IMU stream or of the filter window); then it solves q0/P0 with
//! [`kinefuse_batch::init::apply_static_init_recording`] on the buffered rows (the offline function, on the
//! same samples: the same bits), starts the filter at the first epoch − `dt-s` as offline and runs through
//! the buffered epochs before going on live. No window starting before `latest-start-s`, or more than
//! [`MAX_STATIC_BUFFER_S`] of data without a decision, is an error (the service exits with it). A restarted
//! service does not look for a window (it joined mid-run) and starts from `[initial] q-rad`.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use kinefuse_batch::assembler::Assembler;
use kinefuse_batch::epochs::Epoch;
use kinefuse_batch::epochs::Window;
use kinefuse_batch::init::{StaticWindowState, apply_static_init_recording, static_window_state};
use kinefuse_estimator::Iekf;
use kinefuse_io::{ImuChannels, ImuRecording};
use kinefuse_msgs::JointSample;
use kinefuse_msgs::{
    ImuSample, MAX_JOINTS, Marker, MarkerFrameHeader, Name, SCHEMA_VERSION, StateEstimate, StreamEvent,
    estimate_status, monotonic_ns, stream_event, topic,
};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::{Mode, PipelineConfig};

/// The pipeline status bits this service sets, now defined in kinefuse-msgs ([`estimate_status`]); kept as
/// an alias for existing users.
pub use kinefuse_msgs::estimate_status as status;

/// Environment variable `kinefuse run` sets to the restart count of the service (absent or 0: first run).
pub const RESTART_COUNT_ENV: &str = "KINEFUSE_RESTART_COUNT";

/// A stream whose END_OF_STREAM was seen (applied after the data drain of the same pass).
#[derive(Clone, Copy, Debug)]
enum EndOf {
    Imu,
    Mocap,
    Joints,
}

/// Gaps longer than this many filter periods are bridged by prediction steps at the filter period.
pub const BRIDGE_AFTER_STEPS: f64 = 2.5;
/// At most this many bridging steps per gap (longer gaps are predicted in one step from the last of them).
pub const MAX_BRIDGE_STEPS: usize = 100_000;

/// Longest stretch of IMU data (s, inside the filter window) buffered while waiting for the static window
/// of `[initial.static]`; with `latest-start-s` the wait ends (with an error) at `latest-start-s +
/// min-duration-s` already.
pub const MAX_STATIC_BUFFER_S: f64 = 120.0;

/// A row being received: (row id, time, per configured IMU: (gyro, accel) once it arrived).
type PendingRow = (u64, f64, Vec<Option<([f64; 3], [f64; 3])>>);

/// The IMU rows the live estimator buffers until the static window of `[initial.static]` is decided: an
/// [`ImuRecording`] with the configured IMUs (in config order) and the rows inside the filter window.
/// Rows are grouped by their row id like [`Assembler::push_imu`] does (a missing reading is NaN); samples
/// with a non-finite time, of an older row or not later than the last row are ignored.
#[derive(Debug)]
pub struct StaticBuffer {
    rec: ImuRecording,
    window: Window,
    current: Option<PendingRow>,
    last_row: Option<(u64, f64)>,
    /// A row after the filter window's end arrived: no later sample can matter.
    past_end: bool,
    gyro_threshold_radps: f64,
    /// Rows at the last decision check.
    checked_rows: usize,
    /// The newest row broke the gyro threshold (a likely end of the window: check now).
    moving: bool,
}

impl StaticBuffer {
    /// A buffer for `built`'s IMUs, or `None` when `built` has no `[initial.static]` (or takes q0 from the
    /// truth).
    #[must_use]
    pub fn new(built: &kinefuse_config::Built, window: Window) -> Option<Self> {
        let (rule, _) = built.initial.static_window.as_ref()?;
        if built.initial.q_from_truth {
            return None;
        }
        let imus =
            built.imus.iter().map(|(n, _, _)| ImuChannels { name: n.clone(), ..ImuChannels::default() }).collect();
        Some(Self {
            rec: ImuRecording { time_s: Vec::new(), imus },
            window,
            current: None,
            last_row: None,
            past_end: false,
            gyro_threshold_radps: rule.gyro_threshold_radps,
            checked_rows: 0,
            moving: false,
        })
    }

    /// One IMU reading (as given to [`Assembler::push_imu`]).
    pub fn push(&mut self, row: u64, t_s: f64, sensor: &str, gyro: [f64; 3], accel: [f64; 3]) {
        let Some(i) = self.rec.imus.iter().position(|c| c.name == sensor) else { return };
        if !t_s.is_finite() || self.last_row.is_some_and(|(r, _)| row <= r) {
            return;
        }
        if !matches!(self.current, Some((r, _, _)) if r == row) {
            if self.current.as_ref().is_some_and(|(_, t, _)| t_s <= *t) {
                return;
            }
            self.close_row();
        }
        let n = self.rec.imus.len();
        let cur = self.current.get_or_insert_with(|| (row, t_s, vec![None; n]));
        cur.2[i] = Some((gyro, accel));
        if cur.2.iter().all(Option::is_some) {
            self.close_row();
        }
    }

    /// The IMU stream ended (closes the row being received).
    pub fn end(&mut self) {
        self.close_row();
    }

    fn close_row(&mut self) {
        let Some((row, t, vals)) = self.current.take() else { return };
        if self.last_row.is_some_and(|(_, l)| t <= l) {
            return;
        }
        self.last_row = Some((row, t));
        if self.window.end_s.is_some_and(|e| t > e) {
            self.past_end = true;
        }
        if !self.window.contains(t) {
            return;
        }
        self.rec.time_s.push(t);
        let mut moving = false;
        for (c, v) in self.rec.imus.iter_mut().zip(vals) {
            let (g, a) = v.unwrap_or(([f64::NAN; 3], [f64::NAN; 3]));
            let w = (g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt();
            moving |= !(w < self.gyro_threshold_radps);
            c.gyro_radps.push(g);
            c.accel_mps2.push(a);
        }
        self.moving = moving;
    }

    /// The rows buffered (inside the filter window).
    #[must_use]
    pub fn recording(&self) -> &ImuRecording {
        &self.rec
    }

    /// Whether no later sample can matter any more (the stream passed the filter window's end).
    #[must_use]
    pub fn past_end(&self) -> bool {
        self.past_end
    }

    /// Whether a decision check is due: the newest row broke the gyro threshold, or the buffer grew by a
    /// sixteenth since the last check (the detector re-scans the buffer, so this keeps the total cost linear).
    fn check_due(&mut self) -> bool {
        let rows = self.rec.time_s.len();
        let due = rows > self.checked_rows && (self.moving || rows - self.checked_rows >= (rows / 16).max(1));
        if due {
            self.checked_rows = rows;
        }
        due
    }

    /// Time span buffered, s.
    fn span_s(&self) -> f64 {
        match (self.rec.time_s.first(), self.rec.time_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }
}

/// What a run did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EstimatorStats {
    /// IMU samples received.
    pub imu_samples: u64,
    /// Marker frames received.
    pub marker_frames: u64,
    /// Estimates published.
    pub estimates: u64,
    /// Joint-sensor rows received.
    pub joint_rows: u64,
    /// Sequence gaps seen on the input topics.
    pub input_gaps: u64,
    /// Stream faults the epoch assembly detected.
    pub faults: kinefuse_batch::assembler::StreamFaults,
    /// Gaps bridged by prediction, and the prediction steps they took.
    pub bridged_gaps: u64,
    /// Prediction-only steps inserted to bridge gaps (not published).
    pub bridge_steps: u64,
    /// Filter steps that failed (epoch skipped).
    pub failed_steps: u64,
    /// Dead iceoryx2 nodes cleaned up (killed processes).
    pub dead_nodes_cleaned: u64,
    /// Mean compute time per step, µs.
    pub mean_step_us: f64,
    /// `[initial.static]`: the static window used, s (first and last sample).
    pub static_window_s: Option<[f64; 2]>,
    /// `[initial.static]`: epochs held back until the window was decided (then run through).
    pub static_held_epochs: u64,
}

#[derive(Default)]
struct SeqCheck {
    next: Option<u64>,
    gaps: u64,
}

impl SeqCheck {
    fn see(&mut self, s: u64) -> bool {
        let gap = self.next.is_some_and(|n| s != n);
        if gap {
            self.gaps += 1;
        }
        self.next = Some(s + 1);
        gap
    }
}

/// Runs the estimator of pipeline `pcfg` until all inputs ended (or `stop()`).
pub fn run(pcfg: &PipelineConfig, stop: &dyn Fn() -> bool) -> Result<EstimatorStats> {
    let section = pcfg.estimator.as_ref().context("the pipeline config has no [estimator] section")?;
    let cfg_path = pcfg.resolve(&section.config);
    let cfg = kinefuse_config::load(&cfg_path)?;
    if cfg.markers.as_ref().is_some_and(|m| m.names.is_none()) && pcfg.mocap.is_some() {
        bail!(
            "{}: [markers] names must list the markers for a live run (the file's marker list is not known in advance)",
            cfg_path.display()
        );
    }
    let mut built = kinefuse_config::build(&cfg, None)?;
    if built.release_s.is_none() && built.release_detect.is_some() {
        eprintln!(
            "kinefuse-estimator: warning: release detection needs the whole recording and is not available live; \
             set [zero-torque.tighten] from-s to tighten the zero-torque prior"
        );
    }
    if !built.zero_torque.is_empty()
        && let Some(t) = built.release_s
    {
        built.set_release_time(t);
    }
    let n = built.setup.nv();
    if n > MAX_JOINTS {
        bail!("{}: {n} joints, the estimate message holds {MAX_JOINTS}", cfg_path.display());
    }
    let truth_files: Vec<_> = section.truth.iter().map(|p| pcfg.resolve(p)).collect();
    let truth = truth_files.iter().map(|p| kinefuse_batch::inputs::read_truth(p)).collect::<Result<Vec<_>, _>>()?;
    let reference = kinefuse_batch::reference::build(&cfg, &built, &truth)?;
    if built.initial.q_from_truth && reference.q.iter().any(Option::is_none) {
        bail!(
            "{}: q-from-truth needs reference angles: list the files in the pipeline's [estimator] truth",
            cfg_path.display()
        );
    }
    let window = Window { start_s: cfg.filter.start_s, end_s: cfg.filter.end_s };
    let assoc = cfg.filter.association_window_s.unwrap_or(0.5 * cfg.filter.dt_s);
    let use_joints = !built.joint_sensors.is_empty();
    if use_joints && pcfg.joints.is_none() {
        bail!(
            "{}: the estimator config {} has [[encoder]]/[[torque-sensor]] sensors but the pipeline has no [joints] source",
            pcfg.source.display(),
            cfg_path.display()
        );
    }
    let dt = cfg.filter.dt_s;
    let mut asm = Assembler::new(&built, window, assoc, pcfg.mocap.is_some(), use_joints)
        .with_clock_jump_s(kinefuse_batch::assembler::DEFAULT_CLOCK_JUMP_S.max(BRIDGE_AFTER_STEPS * dt));
    let restarted = std::env::var(RESTART_COUNT_ENV).ok().and_then(|v| v.parse::<u32>().ok()).unwrap_or(0) > 0;
    let setup = Arc::new(built.setup.clone());

    let bus = Bus::open("kinefuse-estimator", &pcfg.prefix, pcfg.mode, pcfg.buffer)?;
    let imu_sub = bus.subscriber::<ImuSample>(topic::IMU)?;
    let mocap_sub = bus.slice_subscriber::<Marker, MarkerFrameHeader>(topic::MOCAP)?;
    let joints_sub = if use_joints { Some(bus.subscriber::<JointSample>(topic::JOINTS)?) } else { None };
    let events_sub = bus.subscriber::<StreamEvent>(topic::EVENTS)?;
    let est_pub = bus.publisher::<StateEstimate>(topic::ESTIMATE)?;
    let events_pub = bus.publisher::<StreamEvent>(topic::EVENTS)?;

    // [initial.static]: IMU rows and epochs held back until the static window is decided, then (x0, P0).
    // A restarted service joins the stream mid-run, where no static window may ever come: it starts from the
    // configured initial state, as without [initial.static].
    let mut static_buf = StaticBuffer::new(&built, window).filter(|_| !restarted);
    if restarted && built.initial.static_window.is_some() && static_buf.is_none() {
        eprintln!(
            "kinefuse-estimator: warning: restarted: [initial.static] is not applied (the static window is \
             in the past); starting from [initial] q-rad"
        );
    }
    let static_source = format!("the live IMU stream {}/{}", pcfg.prefix, topic::IMU);
    let mut held: Vec<Epoch> = Vec::new();
    let mut init: Option<(nalgebra::DVector<f64>, nalgebra::DMatrix<f64>)> =
        static_buf.is_none().then(|| (built.initial.x0.clone(), built.initial.p0.clone()));
    let mut filter: Option<Iekf> = None;
    let mut stats = EstimatorStats::default();
    let (mut imu_seq, mut mocap_seq) = (SeqCheck::default(), SeqCheck::default());
    let mut imu_ended = false;
    let mut mocap_ended = pcfg.mocap.is_none();
    let mut joints_ended = !use_joints;
    let mut ends_seen: Vec<EndOf> = Vec::with_capacity(3);
    let mut joints_seq = SeqCheck::default();
    let mut joint_names: Vec<String> = Vec::new();
    let mut faults_seen = 0u64;
    let mut pending_flags = if restarted { estimate_status::RESTARTED } else { 0 };
    let mut newest_rx = 0i64;
    let mut gap_flag = 0u32;
    let mut compute = Duration::ZERO;
    let mut late_since: Option<Instant> = None;
    let max_wait = Duration::from_secs_f64(section.max_wait_s.max(0.0));
    let mut names: Vec<(usize, String)> = Vec::new();
    loop {
        if !bus.wait(Duration::from_millis(100))? || stop() {
            break;
        }
        // A killed process leaves its ports behind; cleaning them lets publishers stop waiting for them.
        stats.dead_nodes_cleaned += bus.cleanup_dead_nodes_every(Duration::from_secs(1));
        while let Some(e) = events_sub.receive().context("receive events")? {
            if e.kind == stream_event::END_OF_STREAM {
                match e.stream.as_str() {
                    topic::IMU => ends_seen.push(EndOf::Imu),
                    topic::MOCAP => ends_seen.push(EndOf::Mocap),
                    topic::JOINTS => ends_seen.push(EndOf::Joints),
                    _ => {}
                }
            }
        }
        while let Some(s) = imu_sub.receive().context("receive imu")? {
            let s = *s;
            stats.imu_samples += 1;
            if imu_seq.see(s.sequence) {
                gap_flag |= estimate_status::INPUT_GAP;
            }
            newest_rx = newest_rx.max(s.host_receive_ns);
            asm.push_imu(s.epoch, s.time_s, s.sensor.as_str(), s.gyro_radps, s.specific_force_mps2);
            if let Some(b) = &mut static_buf {
                b.push(s.epoch, s.time_s, s.sensor.as_str(), s.gyro_radps, s.specific_force_mps2);
            }
        }
        while let Some(f) = mocap_sub.receive().context("receive mocap")? {
            let h = *f.user_header();
            stats.marker_frames += 1;
            if mocap_seq.see(h.sequence) {
                gap_flag |= estimate_status::INPUT_GAP;
            }
            newest_rx = newest_rx.max(h.host_receive_ns);
            names.clear();
            names.extend(f.payload().iter().enumerate().map(|(i, m)| (i, m.name.as_str().to_string())));
            let payload = f.payload();
            asm.push_markers(h.time_s, names.iter().map(|(i, nm)| (nm.as_str(), payload[*i].position_m)));
        }
        if let Some(js) = &joints_sub {
            while let Some(j) = js.receive().context("receive joints")? {
                let j = *j;
                stats.joint_rows += 1;
                if joints_seq.see(j.sequence) {
                    gap_flag |= estimate_status::INPUT_GAP;
                }
                newest_rx = newest_rx.max(j.host_receive_ns);
                let k = (j.n as usize).min(MAX_JOINTS);
                joint_names.clear();
                joint_names.extend(j.names[..k].iter().map(|n| n.as_str().to_string()));
                asm.push_joints(j.time_s, joint_names.iter().map(String::as_str).zip(j.values[..k].iter().copied()));
            }
        }
        // Apply the ends seen before the drain above: a producer publishes its END_OF_STREAM after its last
        // sample, so once the end is visible every sample it announced is already in the queues drained above
        // (draining the data first and the events after would let an end overtake samples that arrived in
        // between, and release epochs without them).
        for stream in ends_seen.drain(..) {
            match stream {
                EndOf::Imu => {
                    imu_ended = true;
                    asm.end_imu();
                    if let Some(b) = &mut static_buf {
                        b.end();
                    }
                }
                EndOf::Mocap => {
                    mocap_ended = true;
                    asm.end_markers();
                }
                EndOf::Joints => {
                    joints_ended = true;
                    asm.end_joints();
                }
            }
        }
        let mut ready = asm.pop_ready();
        // Live mode: a stream that holds the epochs back longer than the wait bound is given up on.
        if ready.is_empty() && pcfg.mode == Mode::Live && !(mocap_ended && joints_ended) && asm.blocked_by_secondary() {
            let since = *late_since.get_or_insert_with(Instant::now);
            if since.elapsed() > max_wait {
                if !mocap_ended {
                    asm.give_up_on(true);
                    mocap_ended = true;
                }
                if !joints_ended {
                    asm.give_up_on(false);
                    joints_ended = true;
                }
                gap_flag |= estimate_status::LATE_STREAM;
                ready = asm.pop_ready();
            }
        } else {
            late_since = None;
        }
        let faults = asm.faults().total();
        if faults > faults_seen {
            faults_seen = faults;
            pending_flags |= estimate_status::INPUT_FAULT;
        }
        // [initial.static]: hold the epochs back until the static window is decided, then solve (x0, P0)
        // on the buffered rows exactly as offline and run through the held epochs.
        if let Some(b) = &mut static_buf {
            let ended = imu_ended || b.past_end();
            if ended || b.check_due() {
                if static_window_state(&built, b.recording(), &static_source, window, ended)?
                    == StaticWindowState::Decided
                {
                    let (mut x0, mut p0) = (built.initial.x0.clone(), built.initial.p0.clone());
                    if let Some((report, warnings)) =
                        apply_static_init_recording(&built, b.recording(), &static_source, window, &mut x0, &mut p0)?
                    {
                        for w in &warnings {
                            eprintln!("kinefuse-estimator: warning: {w}");
                        }
                        stats.static_window_s = Some(report.window_s);
                    }
                    init = Some((x0, p0));
                    static_buf = None;
                    stats.static_held_epochs = held.len() as u64;
                    held.append(&mut ready);
                    ready = std::mem::take(&mut held);
                } else if b.span_s() > MAX_STATIC_BUFFER_S {
                    bail!(
                        "[initial.static] on {static_source}: no static window decided after {:.1} s of IMU data \
                         (the live estimator buffers at most {MAX_STATIC_BUFFER_S} s; set latest-start-s)",
                        b.span_s()
                    );
                }
            }
            if static_buf.is_some() {
                held.append(&mut ready);
            }
        }
        for epoch in ready {
            let f = match &mut filter {
                Some(f) => f,
                None => {
                    let t0 = epoch.t_s - cfg.filter.dt_s;
                    let Some((mut x0, p0)) = init.take() else {
                        bail!("internal: the filter starts before its initial state is known")
                    };
                    if built.initial.q_from_truth {
                        for (j, s) in reference.q.iter().enumerate() {
                            if let Some(s) = s {
                                x0[j] = s.at_clamped(t0);
                            }
                        }
                    }
                    filter.insert(Iekf::new(Arc::clone(&setup), x0.as_slice(), &p0, t0)?)
                }
            };
            // Bridge a gap (dropout, restarted producer, clock jump) by prediction at the filter period.
            let gap = epoch.t_s - f.time_s();
            if gap > BRIDGE_AFTER_STEPS * dt && dt > 0.0 {
                let steps = ((gap / dt).floor() as usize).saturating_sub(1).min(MAX_BRIDGE_STEPS);
                let t_start = f.time_s();
                for k in 1..=steps {
                    let t = t_start + k as f64 * dt;
                    if t >= epoch.t_s {
                        break;
                    }
                    if f.step(t, &[]).is_err() {
                        stats.failed_steps += 1;
                        pending_flags |= estimate_status::STEP_FAILED;
                        break;
                    }
                    stats.bridge_steps += 1;
                }
                stats.bridged_gaps += 1;
                pending_flags |= estimate_status::BRIDGED;
            }
            let start = Instant::now();
            let report = match f.step(epoch.t_s, &epoch.obs) {
                Ok(r) => r,
                Err(e) => {
                    stats.failed_steps += 1;
                    pending_flags |= estimate_status::STEP_FAILED;
                    if stats.failed_steps <= 3 {
                        eprintln!("kinefuse-estimator: warning: step at t = {} s skipped: {e}", epoch.t_s);
                    }
                    continue;
                }
            };
            let dt_step = start.elapsed();
            compute += dt_step;
            let x = f.state();
            let p = f.covariance();
            let mut m = StateEstimate::empty(n);
            m.status = report.status.0 | gap_flag | pending_flags;
            gap_flag = 0;
            pending_flags = 0;
            m.sequence = stats.estimates;
            m.time_s = epoch.t_s;
            m.input_host_receive_ns = newest_rx;
            m.compute_ns = dt_step.as_nanos() as i64;
            m.rows = report.rows as u32;
            m.nis = report.nis;
            for j in 0..n {
                m.q_rad[j] = x[j];
                m.qd_radps[j] = x[n + j];
                m.tau_nm[j] = x[2 * n + j];
                m.sd_q_rad[j] = p[(j, j)].max(0.0).sqrt();
                m.sd_qd_radps[j] = p[(n + j, n + j)].max(0.0).sqrt();
                m.sd_tau_nm[j] = p[(2 * n + j, 2 * n + j)].max(0.0).sqrt();
            }
            m.host_publish_ns = monotonic_ns();
            est_pub.send_copy(m).context("publish estimate")?;
            bus.notify();
            stats.estimates += 1;
        }
        if imu_ended && mocap_ended && joints_ended && asm.is_drained() && static_buf.is_none() {
            break;
        }
    }
    stats.input_gaps = imu_seq.gaps + mocap_seq.gaps + joints_seq.gaps;
    stats.faults = *asm.faults();
    stats.mean_step_us = if stats.estimates > 0 { compute.as_secs_f64() * 1e6 / stats.estimates as f64 } else { 0.0 };
    let ev = StreamEvent {
        schema_version: SCHEMA_VERSION,
        kind: stream_event::END_OF_STREAM,
        stream: Name::new(topic::ESTIMATE).unwrap_or(Name::EMPTY),
        last_sequence: stats.estimates.saturating_sub(1),
        count: stats.estimates,
    };
    events_pub.send_copy(ev).context("publish end of stream")?;
    bus.notify();
    Ok(stats)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::path::PathBuf;

    type Init = Result<(Vec<u64>, Vec<u64>, [f64; 2]), String>;

    fn built(static_section: &str) -> (kinefuse_config::Built, Window) {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/pipeline/pendulum-estimator.toml");
        let text = format!("{}\n[initial.static]\n{static_section}\n", std::fs::read_to_string(&path).unwrap());
        let cfg = kinefuse_config::parse(&text, &path).unwrap();
        let window = Window { start_s: cfg.filter.start_s, end_s: cfg.filter.end_s };
        (kinefuse_config::build(&cfg, None).unwrap(), window)
    }

    fn pendulum_imu() -> ImuRecording {
        let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/tcma/trials/pendulum_T1/imu.csv");
        kinefuse_io::read_imu_csv(&p).unwrap()
    }

    fn bits(x0: &nalgebra::DVector<f64>, p0: &nalgebra::DMatrix<f64>) -> (Vec<u64>, Vec<u64>) {
        (x0.iter().map(|v| v.to_bits()).collect(), p0.iter().map(|v| v.to_bits()).collect())
    }

    /// The offline computation on the whole recording.
    fn offline(b: &kinefuse_config::Built, rec: &ImuRecording, window: Window) -> Init {
        let (mut x0, mut p0) = (b.initial.x0.clone(), b.initial.p0.clone());
        let (r, _) =
            apply_static_init_recording(b, rec, "x", window, &mut x0, &mut p0).map_err(|e| e.to_string())?.unwrap();
        let (x, p) = bits(&x0, &p0);
        Ok((x, p, r.window_s))
    }

    /// The live one: rows pushed one reading at a time, a decision check after every row (or `every` rows),
    /// the static init applied on the buffer at the first decision. Also returns the rows buffered then.
    fn live(b: &kinefuse_config::Built, rec: &ImuRecording, window: Window, every: bool) -> (Init, usize) {
        let mut buf = StaticBuffer::new(b, window).unwrap();
        let decide = |buf: &StaticBuffer, ended: bool| -> Result<Option<Init>, String> {
            if static_window_state(b, buf.recording(), "x", window, ended).map_err(|e| e.to_string())?
                == StaticWindowState::Pending
            {
                return Ok(None);
            }
            let (mut x0, mut p0) = (b.initial.x0.clone(), b.initial.p0.clone());
            let r = apply_static_init_recording(b, buf.recording(), "x", window, &mut x0, &mut p0);
            let (r, _) = r.map_err(|e| e.to_string())?.unwrap();
            let (x, p) = bits(&x0, &p0);
            Ok(Some(Ok((x, p, r.window_s))))
        };
        for (row, &t) in rec.time_s.iter().enumerate() {
            for c in &rec.imus {
                buf.push(row as u64, t, &c.name, c.gyro_radps[row], c.accel_mps2[row]);
            }
            let ended = buf.past_end();
            if ended || (if every { buf.recording().n_samples() > 0 } else { buf.check_due() }) {
                match decide(&buf, ended) {
                    Ok(Some(r)) => return (r, buf.recording().n_samples()),
                    Ok(None) => {}
                    Err(e) => return (Err(e), buf.recording().n_samples()),
                }
            }
        }
        buf.end();
        let n = buf.recording().n_samples();
        match decide(&buf, true) {
            Ok(r) => (r.unwrap(), n),
            Err(e) => (Err(e), n),
        }
    }

    fn set_gyro(rec: &mut ImuRecording, from_s: f64, to_s: f64, imu: usize, g: [f64; 3]) {
        for (i, &t) in rec.time_s.iter().enumerate() {
            if t >= from_s && t < to_s {
                rec.imus[imu].gyro_radps[i] = g;
            }
        }
    }

    fn check_same(b: &kinefuse_config::Built, rec: &ImuRecording, window: Window) -> (Init, usize) {
        let want = offline(b, rec, window);
        for every in [true, false] {
            let (got, n) = live(b, rec, window, every);
            match (&want, &got) {
                (Ok(w), Ok(g)) => assert!(w == g, "live {:?} != offline {:?} (every row: {every})", g.2, w.2),
                (Err(_), Err(_)) => {}
                _ => panic!("live {got:?} vs offline {want:?} (every row: {every})"),
            }
            if every {
                continue;
            }
            return (got, n);
        }
        unreachable!()
    }

    #[test]
    fn the_pendulum_rest_window_is_decided_at_the_first_motion_with_the_offline_bits() {
        let (b, w) = built("min-duration-s = 0.5");
        let rec = pendulum_imu();
        let (got, rows) = check_same(&b, &rec, w);
        let win = got.unwrap().2;
        assert!(win[0] < 0.11 && win[1] > 2.0, "{win:?}");
        // Decided well before the end of the recording (rows are buffered from 0.1 s).
        assert!(rows < rec.n_samples() / 2, "{rows} rows buffered");
    }

    #[test]
    fn a_too_short_window_is_discarded_and_the_search_goes_on() {
        let (b, w) = built("min-duration-s = 0.5");
        let mut rec = pendulum_imu();
        // Static 0.1–0.3 s (too short), a twitch, then static again from 0.35 s.
        set_gyro(&mut rec, 0.3, 0.35, 1, [0.2, 0.0, 0.0]);
        let win = check_same(&b, &rec, w).0.unwrap().2;
        assert!(win[0] >= 0.35 && win[0] < 0.37, "{win:?}");
        // With latest-start-s before the second window: an error live and offline.
        let (b, w) = built("min-duration-s = 0.5\nlatest-start-s = 0.32");
        let (got, rows) = check_same(&b, &rec, w);
        assert!(got.unwrap_err().contains("latest-start-s"));
        assert!(rows < 150, "the error came after {rows} rows");
    }

    #[test]
    fn an_accelerometer_step_ends_the_window_and_no_window_is_an_error() {
        let (b, w) = built("min-duration-s = 0.5");
        let mut rec = pendulum_imu();
        for (i, &t) in rec.time_s.iter().enumerate() {
            if (1.2..1.4).contains(&t) {
                rec.imus[2].accel_mps2[i][1] += 1.0;
            }
        }
        let win = check_same(&b, &rec, w).0.unwrap().2;
        assert!(win[1] < 1.2, "{win:?}");
        // Moving everywhere: live waits to the end (no latest-start-s) or to latest-start-s + min-duration-s.
        let mut rec = pendulum_imu();
        set_gyro(&mut rec, 0.0, 100.0, 0, [0.0, 0.3, 0.0]);
        assert!(check_same(&b, &rec, w).0.is_err());
        let (b, w) = built("min-duration-s = 0.5\nlatest-start-s = 1.0");
        let (got, rows) = check_same(&b, &rec, w);
        assert!(got.unwrap_err().contains("no static window"));
        assert!(rows < 220, "the error came after {rows} rows");
    }
}
