//! The estimator node: its ports on the bus and one pass of its loop as named steps —
//! [`Node::drain`] the input topics, [`Node::apply_ends`] of streams, [`Node::release`] the epochs that
//! are complete, [`Node::step_and_publish`] each of them — plus the start of the filter (configured,
//! static, from the truth, or resumed from a checkpoint) and the end of the run.

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use kinefuse_batch::reference::Reference;
use kinefuse_epochs::{Assembler, Epoch, Window};
use kinefuse_estimator::{FilterSetup, Iekf};
use kinefuse_init::{
    InitError, StaticWindowState, apply_motion_init, apply_static_init_recording, static_window_state,
};
use kinefuse_msgs::{
    ImuSample, JointSample, MAX_JOINTS, Marker, MarkerFrameHeader, StateEstimate, StreamEvent, estimate_status,
    monotonic_ns, stream_event, topic,
};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::config::Mode;
use kinefuse_pipeline::ready::{Announcer, now_ns};
use nalgebra::{DMatrix, DVector};

use crate::checkpoint::{Saved, Writer};
use crate::static_buffer::StaticBuffer;
use crate::{BRIDGE_AFTER_STEPS, EstimatorStats, MAX_BRIDGE_STEPS, MAX_RESUME_GAP_S, MAX_STATIC_BUFFER_S, SeqCheck};

/// The estimator's subscriptions and publications.
pub(crate) struct Ports {
    pub bus: Bus,
    imu: Subscriber<Ipc, ImuSample, ()>,
    mocap: Subscriber<Ipc, [Marker], MarkerFrameHeader>,
    joints: Option<Subscriber<Ipc, JointSample, ()>>,
    events: Subscriber<Ipc, StreamEvent, ()>,
    estimate: Publisher<Ipc, StateEstimate, ()>,
    events_out: Publisher<Ipc, StreamEvent, ()>,
}

impl Ports {
    pub fn open(bus: Bus, use_joints: bool) -> Result<Self> {
        Ok(Self {
            imu: bus.subscriber::<ImuSample>(topic::IMU)?,
            mocap: bus.slice_subscriber::<Marker, MarkerFrameHeader>(topic::MOCAP)?,
            joints: if use_joints { Some(bus.subscriber::<JointSample>(topic::JOINTS)?) } else { None },
            events: bus.subscriber::<StreamEvent>(topic::EVENTS)?,
            estimate: bus.publisher::<StateEstimate>(topic::ESTIMATE)?,
            events_out: bus.publisher::<StreamEvent>(topic::EVENTS)?,
            bus,
        })
    }
}

/// A stream whose END_OF_STREAM was seen (applied after the data drain of the same pass).
#[derive(Clone, Copy, Debug)]
enum EndOf {
    Imu,
    Mocap,
    Joints,
}

/// How the filter starts at the first epoch.
pub(crate) enum Start {
    /// From (x₀, P₀) at the first epoch − dt (q₀ from the truth when the config says so).
    Initial(DVector<f64>, DMatrix<f64>),
    /// From the checkpoint of the estimator this one replaces.
    Resume(Box<Saved>),
}

/// What the node is configured with.
pub(crate) struct Settings {
    pub built: kinefuse_config::Built,
    pub reference: Reference,
    pub window: Window,
    pub dt_s: f64,
    pub mode: Mode,
    pub max_wait: Duration,
    pub static_source: String,
}

/// The running estimator between two passes of its loop.
pub(crate) struct Node {
    set: Settings,
    setup: Arc<FilterSetup>,
    asm: Assembler,
    static_buf: Option<StaticBuffer>,
    /// Epochs held back until the static window is decided (or the moving start's window is complete).
    held: Vec<Epoch>,
    /// `[initial.motion]` is still to run on the held epochs.
    motion_pending: bool,
    start: Option<Start>,
    filter: Option<Iekf>,
    checkpoint: Option<Writer>,
    pub stats: EstimatorStats,
    seq: [SeqCheck; 3],
    /// END_OF_STREAM seen, or (live) given up as late.
    ended: [bool; 3],
    ends_seen: Vec<EndOf>,
    marker_names: Vec<(usize, String)>,
    joint_names: Vec<String>,
    faults_seen: u64,
    pending_flags: u32,
    gap_flag: u32,
    newest_rx: i64,
    compute: Duration,
    /// Estimates computed by this process (after a resume, fewer than `stats.estimates`).
    steps_here: u64,
    late_since: Option<Instant>,
    /// Filter steps failed since the last good one.
    failed_in_row: u32,
    /// READY announcements of the streams not started yet (the producers' start-up handshake).
    announcer: Announcer,
    /// IMU names: the config's (and whether each was heard from), and those heard that it does not have.
    imu_names: Vec<(String, bool)>,
    unknown_imus: Vec<String>,
    imus_checked: bool,
}

const IMU: usize = 0;
const MOCAP: usize = 1;
const JOINTS: usize = 2;
/// Failed filter steps in a row after which the filter is re-initialised ([`Node::reinitialise`]).
const MAX_FAILED_IN_ROW: u32 = 20;
const STREAM_NAMES: [&str; 3] = ["IMU", "mocap", "joints"];

impl Node {
    pub fn new(
        set: Settings,
        asm: Assembler,
        static_buf: Option<StaticBuffer>,
        start: Option<Start>,
        checkpoint: Option<Writer>,
        ended: [bool; 3],
        pending_flags: u32,
    ) -> Self {
        let imu_names = set.built.imus.iter().map(|(n, _, _)| (n.clone(), false)).collect();
        let motion_pending = static_buf.is_none() && start.is_none() && set.built.initial.motion.is_some();
        Self {
            motion_pending,
            setup: Arc::new(set.built.setup.clone()),
            set,
            asm,
            static_buf,
            held: Vec::new(),
            start,
            filter: None,
            checkpoint,
            stats: EstimatorStats::default(),
            seq: Default::default(),
            ended,
            ends_seen: Vec::with_capacity(3),
            marker_names: Vec::new(),
            joint_names: Vec::new(),
            faults_seen: 0,
            pending_flags,
            gap_flag: 0,
            newest_rx: 0,
            compute: Duration::ZERO,
            steps_here: 0,
            late_since: None,
            failed_in_row: 0,
            announcer: Announcer::new(&announced(ended)),
            imu_names,
            unknown_imus: Vec::new(),
            imus_checked: false,
        }
    }

    /// Takes every sample and event waiting on the input topics, then announces the streams that have not
    /// started yet (READY: this pass connected the subscribers to every publisher that existed when it
    /// began).
    pub fn drain(&mut self, p: &Ports) -> Result<()> {
        let pass_ns = now_ns();
        self.drain_inputs(p)?;
        if !self.announcer.done() {
            self.announcer.announce(&p.bus, &p.events_out, pass_ns);
        }
        Ok(())
    }

    fn drain_inputs(&mut self, p: &Ports) -> Result<()> {
        while let Some(e) = p.events.receive().context("receive events")? {
            if e.kind == stream_event::END_OF_STREAM {
                self.announcer.started(e.stream.as_str());
                match e.stream.as_str() {
                    topic::IMU => self.ends_seen.push(EndOf::Imu),
                    topic::MOCAP => self.ends_seen.push(EndOf::Mocap),
                    topic::JOINTS => self.ends_seen.push(EndOf::Joints),
                    _ => {}
                }
            }
        }
        while let Some(s) = p.imu.receive().context("receive imu")? {
            let s = *s;
            self.stats.imu_samples += 1;
            self.announcer.started(topic::IMU);
            self.see_imu(s.sensor.as_str());
            self.see(IMU, s.sequence, s.host_receive_ns);
            self.asm.push_imu(s.epoch, s.time_s, s.sensor.as_str(), s.gyro_radps, s.specific_force_mps2);
            if let Some(b) = &mut self.static_buf {
                b.push(s.epoch, s.time_s, s.sensor.as_str(), s.gyro_radps, s.specific_force_mps2);
            }
        }
        while let Some(f) = p.mocap.receive().context("receive mocap")? {
            let h = *f.user_header();
            self.stats.marker_frames += 1;
            self.announcer.started(topic::MOCAP);
            self.see(MOCAP, h.sequence, h.host_receive_ns);
            self.marker_names.clear();
            self.marker_names.extend(f.payload().iter().enumerate().map(|(i, m)| (i, m.name.as_str().to_string())));
            let payload = f.payload();
            let markers = self.marker_names.iter().map(|(i, nm)| (nm.as_str(), payload[*i].position_m));
            self.asm.push_markers(h.time_s, markers);
        }
        if let Some(js) = &p.joints {
            while let Some(j) = js.receive().context("receive joints")? {
                let j = *j;
                self.stats.joint_rows += 1;
                self.announcer.started(topic::JOINTS);
                self.see(JOINTS, j.sequence, j.host_receive_ns);
                let k = (j.n as usize).min(MAX_JOINTS);
                self.joint_names.clear();
                self.joint_names.extend(j.names[..k].iter().map(|n| n.as_str().to_string()));
                let values = j.values[..k].iter().copied();
                self.asm.push_joints(j.time_s, self.joint_names.iter().map(String::as_str).zip(values));
            }
        }
        Ok(())
    }

    /// Warns once per IMU name the config does not have (its samples are ignored), and once, after the first
    /// 200 samples, about configured IMUs that sent nothing: a misspelt name in either place silently
    /// leaves the filter with fewer sensors.
    fn see_imu(&mut self, name: &str) {
        match self.imu_names.iter_mut().find(|(n, _)| n == name) {
            Some(e) => e.1 = true,
            None if !self.unknown_imus.iter().any(|u| u == name) && self.unknown_imus.len() < 32 => {
                let known: Vec<&str> = self.imu_names.iter().map(|(n, _)| n.as_str()).collect();
                tracing::warn!(
                    "samples of IMU '{name}' are ignored: the estimator config has no \
                     [[imu]] of that name (it has {}); check the names in the pipeline's [imu] source",
                    known.join(", ")
                );
                self.unknown_imus.push(name.to_string());
            }
            None => {}
        }
        if !self.imus_checked && self.stats.imu_samples >= 200 {
            self.imus_checked = true;
            let silent: Vec<&str> = self.imu_names.iter().filter(|(_, h)| !h).map(|(n, _)| n.as_str()).collect();
            if !silent.is_empty() {
                tracing::warn!(
                    "no samples from the configured IMU(s) {} in the first {} IMU \
                     samples: the filter runs without them",
                    silent.join(", "),
                    self.stats.imu_samples
                );
            }
        }
    }

    fn see(&mut self, stream: usize, sequence: u64, host_receive_ns: i64) {
        if self.seq[stream].see(sequence) {
            self.gap_flag |= estimate_status::INPUT_GAP;
        }
        self.newest_rx = self.newest_rx.max(host_receive_ns);
    }

    /// Applies the ends seen before the drain: a producer publishes its END_OF_STREAM after its last sample,
    /// so once the end is visible every sample it announced is already in the queues drained (draining the
    /// data first and the events after would let an end overtake samples that arrived in between, and
    /// release epochs without them).
    pub fn apply_ends(&mut self) {
        for stream in std::mem::take(&mut self.ends_seen) {
            match stream {
                EndOf::Imu => {
                    self.ended[IMU] = true;
                    self.asm.end_imu();
                    if let Some(b) = &mut self.static_buf {
                        b.end();
                    }
                }
                EndOf::Mocap => {
                    self.ended[MOCAP] = true;
                    self.asm.end_markers();
                }
                EndOf::Joints => {
                    self.ended[JOINTS] = true;
                    self.asm.end_joints();
                }
            }
        }
    }

    /// The epochs ready to be processed: complete ones, those a late stream held back past the wait bound
    /// (live mode), and, once the static window is decided, the ones held back for it.
    pub fn release(&mut self) -> Result<Vec<Epoch>> {
        self.readmit_caught_up_streams();
        let mut ready = self.asm.pop_ready();
        let secondary_open = !(self.ended[MOCAP] && self.ended[JOINTS]);
        if ready.is_empty() && self.set.mode == Mode::Live && secondary_open && self.asm.blocked_by_secondary() {
            let since = *self.late_since.get_or_insert_with(Instant::now);
            if since.elapsed() > self.set.max_wait {
                self.give_up_on_late_streams();
                ready = self.asm.pop_ready();
            }
        } else {
            self.late_since = None;
        }
        let faults = self.asm.faults().total();
        if faults > self.faults_seen {
            self.faults_seen = faults;
            self.pending_flags |= estimate_status::INPUT_FAULT;
        }
        if self.static_buf.is_some() {
            self.hold_for_static_window(&mut ready)?;
        }
        if self.motion_pending {
            self.hold_for_motion_window(&mut ready)?;
        }
        Ok(ready)
    }

    /// Live mode, the wait bound ran out: the streams that hold the oldest epoch back are no longer waited for
    /// (`LATE_STREAM`); the epochs go on with what has arrived.
    fn give_up_on_late_streams(&mut self) {
        for (k, is_marker) in [(MOCAP, true), (JOINTS, false)] {
            if !self.ended[k] && self.asm.blocked_by(is_marker) {
                tracing::warn!(
                    "the {} stream is more than {:.2} s late: epochs go on without waiting for it until it \
                     catches up",
                    STREAM_NAMES[k],
                    self.set.max_wait.as_secs_f64()
                );
                self.asm.give_up_on(is_marker);
                self.ended[k] = true;
                self.stats.streams_given_up += 1;
            }
        }
        self.gap_flag |= estimate_status::LATE_STREAM;
    }

    /// A given-up stream whose newest sample is again less than half the wait bound behind the IMU stream
    /// (stream time) has caught up: it is waited for again (the half keeps a stream whose lag hovers at
    /// the bound from being given up and readmitted at every pass).
    fn readmit_caught_up_streams(&mut self) {
        let bound_s = 0.5 * self.set.max_wait.as_secs_f64();
        for (k, is_marker) in [(MOCAP, true), (JOINTS, false)] {
            if self.asm.given_up(is_marker) && self.asm.lag_s(is_marker).is_some_and(|lag| lag < bound_s) {
                self.asm.readmit(is_marker);
                tracing::info!("the {} stream caught up: waited for again", STREAM_NAMES[k]);
                self.ended[k] = false;
                self.stats.streams_readmitted += 1;
            }
        }
    }

    /// `[initial.static]`: holds the epochs back until the static window is decided, then solves (x₀, P₀)
    /// on the buffered rows exactly as offline and releases the held epochs.
    fn hold_for_static_window(&mut self, ready: &mut Vec<Epoch>) -> Result<()> {
        let Some(b) = &mut self.static_buf else { return Ok(()) };
        let built = &self.set.built;
        let (window, source) = (self.set.window, &self.set.static_source);
        let ended = self.ended[IMU] || b.past_end();
        if ended || b.check_due() {
            let state = static_window_state(built, b.recording(), source, window, ended);
            if let Err(InitError::NotAtRest(why)) = &state
                && built.initial.motion.is_some()
            {
                self.fall_back_to_motion(why.clone(), ready);
                return Ok(());
            }
            if state? == StaticWindowState::Decided {
                let (mut x0, mut p0) = (built.initial.x0.clone(), built.initial.p0.clone());
                let solved = apply_static_init_recording(built, b.recording(), source, window, &mut x0, &mut p0);
                if let Err(InitError::NotAtRest(why)) = &solved
                    && built.initial.motion.is_some()
                {
                    self.fall_back_to_motion(why.clone(), ready);
                    return Ok(());
                }
                if let Some((report, warnings)) = solved? {
                    for w in &warnings {
                        tracing::warn!("{w}");
                    }
                    self.stats.static_window_s = Some(report.window_s);
                }
                self.start = Some(Start::Initial(x0, p0));
                self.static_buf = None;
                self.stats.static_held_epochs = self.held.len() as u64;
                self.held.append(ready);
                *ready = std::mem::take(&mut self.held);
                return Ok(());
            }
            if b.span_s() > MAX_STATIC_BUFFER_S {
                bail!(
                    "[initial.static] on {source}: no static window decided after {:.1} s of IMU data \
                     (the live estimator buffers at most {MAX_STATIC_BUFFER_S} s; set latest-start-s)",
                    b.span_s()
                );
            }
        }
        self.held.append(ready);
        Ok(())
    }

    /// The trial does not start at rest: `[initial.motion]` takes over with the epochs held so far.
    fn fall_back_to_motion(&mut self, why: String, ready: &mut Vec<Epoch>) {
        tracing::warn!("{why}: q0 from the first seconds of motion ([initial.motion]) instead");
        self.static_buf = None;
        self.motion_pending = true;
        self.held.append(ready);
    }

    /// `[initial.motion]`: holds the epochs back until they cover its window (or every stream ended),
    /// then finds (x₀, P₀) on them exactly as offline and releases them.
    fn hold_for_motion_window(&mut self, ready: &mut Vec<Epoch>) -> Result<()> {
        self.held.append(ready);
        let built = &self.set.built;
        let (Some((rule, _)), Some(first), Some(last)) = (&built.initial.motion, self.held.first(), self.held.last())
        else {
            return Ok(());
        };
        let t0 = first.t_s - self.set.dt_s;
        // Complete once an epoch past the window is held, or no epoch is still to come. The IMU stream's
        // end is not enough: its epochs are released only as the other streams catch up.
        if !(last.t_s > t0 + rule.window_s || self.asm.is_drained()) {
            return Ok(());
        }
        let (mut x0, mut p0) = (built.initial.x0.clone(), built.initial.p0.clone());
        if let Some((report, warnings)) = apply_motion_init(built, &self.held, t0, &mut x0, &mut p0)? {
            for w in &warnings {
                tracing::warn!("{w}");
            }
            self.stats.motion_window_s = Some(report.window_s);
        }
        self.start = Some(Start::Initial(x0, p0));
        self.motion_pending = false;
        self.stats.static_held_epochs = self.held.len() as u64;
        *ready = std::mem::take(&mut self.held);
        Ok(())
    }

    /// Starts the filter at `epoch` when it is the first (or resumes it from the checkpoint); `false` when
    /// the epoch is not newer than the checkpoint (a replay that started over).
    fn ensure_filter(&mut self, epoch: &Epoch) -> Result<bool> {
        if self.filter.is_none() {
            let Some(start) = self.start.take() else {
                bail!("internal: the filter starts before its initial state is known")
            };
            let f = match start {
                Start::Resume(saved) if epoch.t_s <= saved.filter.t_s => {
                    self.stats.stale_epochs += 1;
                    self.start = Some(Start::Resume(saved));
                    return Ok(false);
                }
                Start::Resume(saved) if epoch.t_s - saved.filter.t_s <= MAX_RESUME_GAP_S => {
                    let f = Iekf::resume(Arc::clone(&self.setup), &saved.filter)?;
                    self.stats.estimates = saved.estimates;
                    self.stats.resumed_from_s = Some(saved.filter.t_s);
                    tracing::info!(
                        "resumed from the checkpoint at t = {:.3} s (step {}); the next epoch is \
                         at {:.3} s",
                        saved.filter.t_s,
                        saved.filter.steps,
                        epoch.t_s
                    );
                    f
                }
                Start::Resume(saved) => {
                    tracing::warn!(
                        "the checkpoint at t = {:.3} s is more than {MAX_RESUME_GAP_S} s \
                         before the stream (t = {:.3} s): starting from the configured initial state",
                        saved.filter.t_s,
                        epoch.t_s
                    );
                    self.initial_filter(epoch, self.set.built.initial.x0.clone(), self.set.built.initial.p0.clone())?
                }
                Start::Initial(x0, p0) => self.initial_filter(epoch, x0, p0)?,
            };
            self.filter = Some(f);
        }
        Ok(true)
    }

    fn initial_filter(&self, epoch: &Epoch, mut x0: DVector<f64>, p0: DMatrix<f64>) -> Result<Iekf> {
        let t0 = epoch.t_s - self.set.dt_s;
        if self.set.built.initial.q_from_truth {
            for (j, s) in self.set.reference.q.iter().enumerate() {
                if let Some(s) = s {
                    x0[j] = s.at_clamped(t0);
                }
            }
        }
        Ok(Iekf::new(Arc::clone(&self.setup), x0.as_slice(), &p0, t0)?)
    }

    /// After [`MAX_FAILED_IN_ROW`] failed steps the filter has diverged (a long gap predicted into nonsense,
    /// a state no measurement can pull back): it starts again at `epoch` from its joint angles and augmented
    /// states where they are finite (else the configured ones), zero speeds, the configured torques and P₀;
    /// this epoch is skipped and the next estimate is flagged `RESET`.
    fn reinitialise(&mut self, epoch: &Epoch, why: &str) -> Result<()> {
        let Some(f) = &self.filter else { return Ok(()) };
        let (built, n) = (&self.set.built, self.set.built.setup.nv());
        let mut x0 = built.initial.x0.clone();
        let x = f.state();
        for (i, v) in x.iter().enumerate() {
            let kept = i < n || i >= 3 * n;
            if kept && v.is_finite() {
                x0[i] = *v;
            }
        }
        tracing::warn!(
            "the filter failed {} steps in a row (the last: {why}): re-initialised at t = {:.3} s from its joint \
             angles with zero speeds, the configured torques and P0 (RESET)",
            self.failed_in_row,
            epoch.t_s
        );
        self.filter = Some(Iekf::new(Arc::clone(&self.setup), x0.as_slice(), &built.initial.p0, epoch.t_s)?);
        self.failed_in_row = 0;
        self.stats.reinitialised += 1;
        self.pending_flags |= estimate_status::RESET;
        Ok(())
    }

    /// Bridges a gap before `epoch` (dropout, restarted producer or estimator, clock jump) by prediction at
    /// the filter period, steps the filter on it and publishes the estimate (then the checkpoint).
    pub fn step_and_publish(&mut self, epoch: &Epoch, p: &Ports) -> Result<()> {
        let dt = self.set.dt_s;
        if !self.ensure_filter(epoch)? {
            return Ok(());
        }
        let Some(f) = self.filter.as_mut() else { return Ok(()) };
        if epoch.t_s <= f.time_s() {
            self.stats.stale_epochs += 1;
            return Ok(());
        }
        let gap = epoch.t_s - f.time_s();
        if gap > BRIDGE_AFTER_STEPS * dt && dt > 0.0 {
            self.pending_flags |= bridge(f, &self.setup, epoch.t_s, dt, &mut self.stats)?;
        }
        let start = Instant::now();
        let report = match f.step(epoch.t_s, &epoch.obs) {
            Ok(r) => {
                self.failed_in_row = 0;
                r
            }
            Err(e) => {
                self.stats.failed_steps += 1;
                self.failed_in_row += 1;
                self.pending_flags |= estimate_status::STEP_FAILED;
                if self.stats.failed_steps <= 3 {
                    tracing::warn!("step at t = {} s skipped (coasted over): {e}", epoch.t_s);
                }
                if self.failed_in_row >= MAX_FAILED_IN_ROW {
                    return self.reinitialise(epoch, &e.to_string());
                }
                // Move on in time, so the next epoch predicts one period and not the whole span since the
                // last good step (which would fail again and again).
                f.coast(epoch.t_s)?;
                return Ok(());
            }
        };
        let dt_step = start.elapsed();
        self.compute += dt_step;
        let mut m = estimate_message(f, self.set.built.setup.nv());
        m.status = report.status.0 | self.gap_flag | self.pending_flags;
        self.gap_flag = 0;
        self.pending_flags = 0;
        m.sequence = self.stats.estimates;
        m.time_s = epoch.t_s;
        m.input_host_receive_ns = self.newest_rx;
        m.compute_ns = dt_step.as_nanos() as i64;
        m.rows = report.rows as u32;
        m.nis = report.nis;
        m.host_publish_ns = monotonic_ns();
        tracing::debug!(
            seq = m.sequence,
            t_s = epoch.t_s,
            rows = report.rows,
            iterations = report.iterations,
            nis = report.nis,
            status = m.status,
            step_us = m.compute_ns / 1000,
            "estimate"
        );
        p.estimate.send_copy(m).context("publish estimate")?;
        p.bus.notify();
        self.stats.estimates += 1;
        self.steps_here += 1;
        if let Some(w) = &mut self.checkpoint {
            w.maybe_write(f, self.stats.estimates)?;
        }
        Ok(())
    }

    /// Every input ended and everything was processed.
    pub fn finished(&self) -> bool {
        self.ended.iter().all(|e| *e) && self.asm.is_drained() && self.static_buf.is_none() && !self.motion_pending
    }

    /// Publishes the estimator's END_OF_STREAM and returns what the run did.
    pub fn finish(mut self, p: &Ports) -> Result<EstimatorStats> {
        let stats = &mut self.stats;
        stats.input_gaps = self.seq.iter().map(|s| s.gaps).sum();
        stats.faults = *self.asm.faults();
        stats.checkpoints_written = self.checkpoint.as_ref().map_or(0, |w| w.written);
        let us = self.compute.as_secs_f64() * 1e6;
        stats.mean_step_us = if self.steps_here > 0 { us / self.steps_here as f64 } else { 0.0 };
        let ev = StreamEvent::end_of_stream(topic::ESTIMATE, stats.estimates);
        p.events_out.send_copy(ev).context("publish end of stream")?;
        p.bus.notify();
        Ok(self.stats)
    }
}

/// Bridges the gap up to the epoch at `t_epoch_s` by prediction steps at the filter period; when one fails
/// (the dynamics diverge: a floating body without contacts falls within a fraction of a second), the
/// filter goes back to where it was and coasts at constant speed to one period before the epoch instead.
/// Returns the status flags to set.
fn bridge(f: &mut Iekf, setup: &Arc<FilterSetup>, t_epoch_s: f64, dt: f64, stats: &mut EstimatorStats) -> Result<u32> {
    let gap = t_epoch_s - f.time_s();
    let steps = ((gap / dt).floor() as usize).saturating_sub(1).min(MAX_BRIDGE_STEPS);
    let t_start = f.time_s();
    let before = f.checkpoint();
    stats.bridged_gaps += 1;
    for k in 1..=steps {
        let t = t_start + k as f64 * dt;
        if t >= t_epoch_s {
            break;
        }
        if f.step(t, &[]).is_err() {
            *f = Iekf::resume(Arc::clone(setup), &before)?;
            f.coast(t_epoch_s - dt)?;
            stats.coasted_gaps += 1;
            return Ok(estimate_status::BRIDGED | estimate_status::STEP_FAILED);
        }
        stats.bridge_steps += 1;
    }
    Ok(estimate_status::BRIDGED)
}

/// The input streams the estimator takes (those not ended from the start).
fn announced(ended: [bool; 3]) -> Vec<&'static str> {
    [topic::IMU, topic::MOCAP, topic::JOINTS].into_iter().zip(ended).filter(|(_, e)| !e).map(|(t, _)| t).collect()
}

/// The estimate message of the filter's current state (status, times and counts left to the caller).
fn estimate_message(f: &Iekf, n: usize) -> StateEstimate {
    let (x, p) = (f.state(), f.covariance());
    let mut m = StateEstimate::empty(n);
    for j in 0..n {
        m.q_rad[j] = x[j];
        m.qd_radps[j] = x[n + j];
        m.tau_nm[j] = x[2 * n + j];
        m.sd_q_rad[j] = p[(j, j)].max(0.0).sqrt();
        m.sd_qd_radps[j] = p[(n + j, n + j)].max(0.0).sqrt();
        m.sd_tau_nm[j] = p[(2 * n + j, 2 * n + j)].max(0.0).sqrt();
    }
    m
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use std::path::PathBuf;

    const MOTION: &str = "[initial.motion]\nwindow-s = 1.0\npasses = 2\n";

    fn config(extra: &str) -> kinefuse_config::Config {
        let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/pipeline/pendulum-estimator.toml");
        let text = format!("{}\n{extra}", std::fs::read_to_string(&path).unwrap());
        kinefuse_config::parse(&text, &path).unwrap()
    }

    /// A node on the pendulum config with markers, as `run` builds it (no checkpoint).
    fn node(cfg: &kinefuse_config::Config, mode: Mode, max_wait: Duration) -> Node {
        let built = kinefuse_config::build(cfg, None).unwrap();
        let window = Window { start_s: cfg.filter.start_s, end_s: cfg.filter.end_s };
        let assoc = cfg.filter.association_window_s.unwrap_or(0.5 * cfg.filter.dt_s);
        let asm = Assembler::new(&built, window, assoc, true, false);
        let n = built.setup.nv();
        let reference = Reference { q: vec![None; n], tau: vec![None; n], revolute: vec![true; n] };
        let set =
            Settings { reference, window, dt_s: cfg.filter.dt_s, mode, max_wait, static_source: "test".into(), built };
        let start = set
            .built
            .initial
            .motion
            .is_none()
            .then(|| Start::Initial(set.built.initial.x0.clone(), set.built.initial.p0.clone()));
        Node::new(set, asm, None, start, None, [false, false, true], 0)
    }

    fn push_markers(node: &mut Node, trc: &kinefuse_io::MarkerTrial, frames: std::ops::Range<usize>) {
        for i in frames {
            let m = trc.marker_names.iter().map(String::as_str).zip(trc.positions_m[i].iter().copied());
            node.asm.push_markers(trc.time_s[i], m);
        }
    }

    /// The IMU stream can end long before the markers have caught up (lossless producers run as fast as
    /// they can): the moving start must still wait for the epochs of its whole window, and then start from
    /// the offline (x₀, P₀) bit for bit.
    #[test]
    fn the_moving_start_waits_for_the_window_the_marker_stream_still_holds_back() {
        let cfg = config(MOTION);
        let inputs = kinefuse_batch::inputs::load(&cfg, &Default::default()).unwrap();
        let offline = kinefuse_batch::run::estimate_config(cfg.clone(), &Default::default(), &mut |_, _| {}).unwrap();
        assert!(offline.motion_init.is_some());
        let mut node = node(&cfg, Mode::Lossless, Duration::from_secs(1));
        let imu = &inputs.imu;
        for (row, &t) in imu.time_s.iter().enumerate() {
            for c in &imu.imus {
                node.asm.push_imu(row as u64, t, &c.name, c.gyro_radps[row], c.accel_mps2[row]);
            }
        }
        node.ends_seen.push(EndOf::Imu);
        node.apply_ends();
        let trc = inputs.markers.as_ref().unwrap();
        let early = trc.time_s.iter().take_while(|&&t| t < 0.4).count();
        push_markers(&mut node, trc, 0..early);
        assert!(node.release().unwrap().is_empty(), "epochs released before the moving start's window was complete");
        assert!(node.motion_pending && node.start.is_none());
        push_markers(&mut node, trc, early..trc.time_s.len());
        node.ends_seen.push(EndOf::Mocap);
        node.apply_ends();
        let released = node.release().unwrap();
        assert!(released.len() > 100, "{} epochs", released.len());
        let Some(Start::Initial(x0, _)) = &node.start else { panic!("no initial state") };
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(x0.as_slice()), bits(&offline.x0), "live x0 {x0} vs offline {:?}", offline.x0);
    }

    /// Live mode: a marker stream silent for longer than the wait bound is given up (`LATE_STREAM`, the
    /// epochs go on IMU-only), and waited for again once its frames are close behind the IMU stream.
    #[test]
    fn a_late_marker_stream_is_given_up_and_readmitted_when_it_catches_up() {
        let cfg = config("");
        let inputs = kinefuse_batch::inputs::load(&cfg, &Default::default()).unwrap();
        let (imu, trc) = (&inputs.imu, inputs.markers.as_ref().unwrap());
        let mut node = node(&cfg, Mode::Live, Duration::from_millis(20));
        let push_imu = |node: &mut Node, rows: std::ops::Range<usize>| {
            for row in rows {
                for c in &imu.imus {
                    node.asm.push_imu(row as u64, imu.time_s[row], &c.name, c.gyro_radps[row], c.accel_mps2[row]);
                }
            }
        };
        let frame_at = |t: f64| trc.time_s.iter().position(|&tm| tm >= t).unwrap();
        push_imu(&mut node, 0..300);
        push_markers(&mut node, trc, 0..frame_at(0.3));
        let first = node.release().unwrap();
        assert!(!first.is_empty() && first.last().unwrap().t_s < 0.31, "released up to {:?}", first.last());
        assert!(node.release().unwrap().is_empty(), "released before the wait bound");
        std::thread::sleep(Duration::from_millis(30));
        let late = node.release().unwrap();
        assert!(late.len() > 100, "{} epochs after giving up", late.len());
        assert!(node.asm.given_up(true) && node.gap_flag & estimate_status::LATE_STREAM != 0);
        assert_eq!((node.stats.streams_given_up, node.stats.streams_readmitted), (1, 0));
        // Frames far behind the IMU stream: late, still given up.
        let t_imu = imu.time_s[299];
        push_markers(&mut node, trc, frame_at(0.5)..frame_at(0.6));
        assert!(!node.release().unwrap().is_empty() || node.asm.given_up(true));
        assert!(node.asm.given_up(true));
        // Frames close behind the IMU stream again: waited for again.
        push_markers(&mut node, trc, frame_at(t_imu - 0.005)..frame_at(t_imu));
        node.release().unwrap();
        assert!(!node.asm.given_up(true) && !node.ended[MOCAP]);
        assert_eq!(node.stats.streams_readmitted, 1);
        push_imu(&mut node, 300..400);
        let waiting = node.release().unwrap();
        assert!(waiting.iter().all(|e| e.t_s <= t_imu + 0.01), "released past the markers: {:?}", waiting.last());
    }

    /// A filter that diverged (here: started with a joint speed no prediction survives) fails step after
    /// step; after `MAX_FAILED_IN_ROW` of them it is re-initialised and estimates come out again.
    #[test]
    fn a_filter_failing_step_after_step_is_reinitialised() {
        let cfg = config("");
        let inputs = kinefuse_batch::inputs::load(&cfg, &Default::default()).unwrap();
        let mut node = node(&cfg, Mode::Live, Duration::from_secs(1));
        let n = node.set.built.setup.nv();
        let (mut x0, p0) = (node.set.built.initial.x0.clone(), node.set.built.initial.p0.clone());
        x0[n] = 1e300;
        node.start = Some(Start::Initial(x0, p0));
        let prefix = format!("kinefuse/test-node-reinit-{}", std::process::id());
        let bus = Bus::open("kinefuse-estimator-test", &prefix, Mode::Live, 4).unwrap();
        let ports = Ports::open(bus, false).unwrap();
        let imu = &inputs.imu;
        for row in 0..80 {
            for c in &imu.imus {
                node.asm.push_imu(row as u64, imu.time_s[row], &c.name, c.gyro_radps[row], c.accel_mps2[row]);
            }
        }
        node.ends_seen.extend([EndOf::Imu, EndOf::Mocap]);
        node.apply_ends();
        let epochs = node.release().unwrap();
        assert!(epochs.len() > 60, "{} epochs", epochs.len());
        for e in &epochs {
            node.step_and_publish(e, &ports).unwrap();
        }
        let want_failed = u64::from(MAX_FAILED_IN_ROW);
        assert_eq!((node.stats.failed_steps, node.stats.reinitialised), (want_failed, 1), "{:?}", node.stats);
        assert_eq!(node.stats.estimates as usize, epochs.len() - MAX_FAILED_IN_ROW as usize);
        let f = node.filter.as_ref().unwrap();
        assert!(f.state().iter().all(|v| v.is_finite()) && f.state()[n].abs() < 100.0, "{:?}", f.state());
    }
}
