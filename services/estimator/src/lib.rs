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

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use kinefuse_batch::assembler::Assembler;
use kinefuse_batch::epochs::Window;
use kinefuse_estimator::Iekf;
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

/// Gaps longer than this many filter periods are bridged by prediction steps at the filter period.
pub const BRIDGE_AFTER_STEPS: f64 = 2.5;
/// At most this many bridging steps per gap (longer gaps are predicted in one step from the last of them).
pub const MAX_BRIDGE_STEPS: usize = 100_000;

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

    let mut filter: Option<Iekf> = None;
    let mut stats = EstimatorStats::default();
    let (mut imu_seq, mut mocap_seq) = (SeqCheck::default(), SeqCheck::default());
    let mut imu_ended = false;
    let mut mocap_ended = pcfg.mocap.is_none();
    let mut joints_ended = !use_joints;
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
        while let Some(s) = imu_sub.receive().context("receive imu")? {
            let s = *s;
            stats.imu_samples += 1;
            if imu_seq.see(s.sequence) {
                gap_flag |= estimate_status::INPUT_GAP;
            }
            newest_rx = newest_rx.max(s.host_receive_ns);
            asm.push_imu(s.epoch, s.time_s, s.sensor.as_str(), s.gyro_radps, s.specific_force_mps2);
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
        while let Some(e) = events_sub.receive().context("receive events")? {
            if e.kind == stream_event::END_OF_STREAM {
                match e.stream.as_str() {
                    topic::IMU => {
                        imu_ended = true;
                        asm.end_imu();
                    }
                    topic::MOCAP => {
                        mocap_ended = true;
                        asm.end_markers();
                    }
                    topic::JOINTS => {
                        joints_ended = true;
                        asm.end_joints();
                    }
                    _ => {}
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
        for epoch in ready {
            let f = match &mut filter {
                Some(f) => f,
                None => {
                    let t0 = epoch.t_s - cfg.filter.dt_s;
                    let mut x0 = built.initial.x0.clone();
                    if built.initial.q_from_truth {
                        for (j, s) in reference.q.iter().enumerate() {
                            if let Some(s) = s {
                                x0[j] = s.at_clamped(t0);
                            }
                        }
                    }
                    filter.insert(Iekf::new(Arc::clone(&setup), x0.as_slice(), &built.initial.p0, t0)?)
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
        if imu_ended && mocap_ended && joints_ended && asm.is_drained() {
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
