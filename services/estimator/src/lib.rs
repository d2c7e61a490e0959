//! The live estimator process: subscribes to `<prefix>/imu`, `<prefix>/mocap` and `<prefix>/events`,
//! assembles epochs exactly as the offline run does ([`kinefuse_epochs::assembler`]), steps the same
//! [`kinefuse_estimator::Iekf`] and publishes a [`kinefuse_msgs::StateEstimate`] per epoch on `<prefix>/estimate`.
//! It wakes on the pipeline's notify event and never busy-spins. When every producer has sent
//! END_OF_STREAM and everything is processed, it sends its own END_OF_STREAM and returns.
//!
//! Joint sensors: when the estimator config has `[[encoder]]` / `[[torque-sensor]]` entries it also
//! subscribes to `<prefix>/joints` (the pipeline's `[joints]` source) and waits for that stream like the
//! others.
//!
//! Faults never stop the run: duplicated, out-of-order, late or NaN-stamped samples are dropped and
//! counted ([`kinefuse_epochs::StreamFaults`]), non-finite values are missing data, and the next
//! estimate carries [`estimate_status::INPUT_FAULT`]; a time gap longer than [`BRIDGE_AFTER_STEPS`] filter periods
//! (a dropout, a restarted producer, a clock jump) is bridged by prediction-only steps at the filter
//! period and flagged [`estimate_status::BRIDGED`]; a filter step that fails (non-finite prediction) is counted and
//! skipped and the filter coasts over it at constant joint speeds (`Iekf::coast`), and a gap whose
//! prediction fails is coasted over from where the filter was.
//!
//! Restarts: the estimator writes its filter's whole state ([`checkpoint`]) to the file `kinefuse run`
//! names in [`CHECKPOINT_FILE_ENV`] (or `[estimator] checkpoint-file`) every `checkpoint-interval-s` of
//! stream time. A restarted estimator (`KINEFUSE_RESTART_COUNT` > 0) with the same config resumes from it:
//! epochs not newer than the checkpoint are skipped, the gap to the first newer one is bridged by
//! prediction (the covariance grows by the process noise of the missed steps), the estimate sequence
//! numbers continue, and the first estimate is flagged [`estimate_status::RESTARTED`] and
//! [`estimate_status::BRIDGED`]. Without a checkpoint, with another config's (hash mismatch, a warning)
//! or one more than [`MAX_RESUME_GAP_S`] old, it starts from the configured initial state.
//!
//! `[initial.static]` (without q-from-truth): q0 comes from the first static window of the IMU stream, as
//! offline. The service buffers the IMU rows inside the filter window ([`StaticBuffer`]) and the epochs the
//! assembler releases, and publishes nothing until the window is decided
//! ([`kinefuse_init::static_window_state`]: at the first sample breaking the rule after a window
//! qualified, at the end of the IMU stream or of the filter window); then it solves q0/P0 with
//! [`kinefuse_init::apply_static_init_recording`] on the buffered rows (the offline function, on the
//! same samples: the same bits), starts the filter at the first epoch − `dt-s` as offline and runs through
//! the buffered epochs before going on live. No window starting before `latest-start-s`, or more than
//! [`MAX_STATIC_BUFFER_S`] of data without a decision, is an error (the service exits with it). A restarted
//! service without a checkpoint does not look for a window (it joined mid-run) and starts from
//! `[initial] q-rad`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use kinefuse_epochs::{Assembler, Window};
use kinefuse_msgs::{MAX_JOINTS, estimate_status, topic};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::{CHECKPOINT_FILE_ENV, EstimatorSection, PipelineConfig};

pub mod checkpoint;
mod front;
mod node;
mod static_buffer;

pub use front::{Args, main_with};
use node::{Node, Ports, Settings, Start};
pub use static_buffer::StaticBuffer;

/// The pipeline status bits this service sets, now defined in kinefuse-msgs ([`estimate_status`]); kept as
/// an alias for existing users.
pub use kinefuse_msgs::estimate_status as status;

/// Environment variable `kinefuse run` sets to the restart count of the service (absent or 0: first run).
pub use kinefuse_pipeline::driver::RESTART_COUNT_ENV;

/// A checkpoint older than this (stream time before the first epoch a restarted estimator sees) is not
/// resumed: predicting that far is worse than starting over.
pub const MAX_RESUME_GAP_S: f64 = 5.0;

/// Gaps longer than this many filter periods are bridged by prediction steps at the filter period.
pub const BRIDGE_AFTER_STEPS: f64 = 2.5;
/// At most this many bridging steps per gap (longer gaps are predicted in one step from the last of them).
pub const MAX_BRIDGE_STEPS: usize = 100_000;

/// Longest stretch of IMU data (s, inside the filter window) buffered while waiting for the static window
/// of `[initial.static]`; with `latest-start-s` the wait ends (with an error) at `latest-start-s +
/// min-duration-s` already.
pub const MAX_STATIC_BUFFER_S: f64 = 120.0;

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
    pub faults: kinefuse_epochs::StreamFaults,
    /// Gaps bridged by prediction, and the prediction steps they took.
    pub bridged_gaps: u64,
    /// Prediction-only steps inserted to bridge gaps (not published).
    pub bridge_steps: u64,
    /// Filter steps that failed (epoch skipped, the filter coasted over it).
    pub failed_steps: u64,
    /// Gaps whose prediction failed and that were coasted over at constant speed instead.
    pub coasted_gaps: u64,
    /// Dead iceoryx2 nodes cleaned up (killed processes).
    pub dead_nodes_cleaned: u64,
    /// Mean compute time per step, µs.
    pub mean_step_us: f64,
    /// `[initial.static]`: the static window used, s (first and last sample).
    pub static_window_s: Option<[f64; 2]>,
    /// `[initial.static]`: epochs held back until the window was decided (then run through).
    pub static_held_epochs: u64,
    /// Window of the moving-start initialisation (`[initial.motion]`), s, when q0 came from it.
    pub motion_window_s: Option<[f64; 2]>,
    /// Resumed from a checkpoint taken at this stream time, s.
    pub resumed_from_s: Option<f64>,
    /// Epochs skipped because they were not newer than the filter (a resumed filter, a replay started over).
    pub stale_epochs: u64,
    /// Checkpoint files written.
    pub checkpoints_written: u64,
    /// Times the filter was re-initialised after failing step after step (`RESET`).
    pub reinitialised: u64,
    /// Live mode: times a mocap or joint stream was given up as later than `max-wait-s` (`LATE_STREAM`).
    pub streams_given_up: u64,
    /// … and times such a stream caught up and was waited for again.
    pub streams_readmitted: u64,
}

#[derive(Default)]
pub(crate) struct SeqCheck {
    next: Option<u64>,
    pub(crate) gaps: u64,
}

impl SeqCheck {
    pub(crate) fn see(&mut self, s: u64) -> bool {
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
    let built = build_live(pcfg, &cfg, &cfg_path)?;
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
    let dt_s = cfg.filter.dt_s;
    let asm = Assembler::new(&built, window, assoc, pcfg.mocap.is_some(), use_joints)
        .with_clock_jump_s(kinefuse_epochs::DEFAULT_CLOCK_JUMP_S.max(BRIDGE_AFTER_STEPS * dt_s));
    let restarted = kinefuse_pipeline::driver::restart_count() > 0;
    let hash = checkpoint::config_hash(
        &std::fs::read(&cfg_path).with_context(|| format!("reading {}", cfg_path.display()))?,
        built.setup.state_dim(),
        built.setup.sensors.len(),
    );
    let ckpt_path = checkpoint_path(pcfg, section);
    let resumed = match (&ckpt_path, restarted) {
        (Some(path), true) => resume_from(path, hash)?,
        _ => None,
    };
    let checkpoint = match &ckpt_path {
        Some(path) => Some(checkpoint::Writer::new(path, hash, section.checkpoint_interval_s)?),
        None => None,
    };
    let (static_buf, start) = start_of(&built, window, restarted, resumed);
    let bus = Bus::open("kinefuse-estimator", &pcfg.prefix, pcfg.mode, pcfg.buffer)?;
    let ports = Ports::open(bus, use_joints)?;
    tracing::info!(
        "estimating {} joint(s) from {} ({} mode{})",
        built.setup.nv(),
        topic::service_name(&pcfg.prefix, topic::IMU),
        format!("{:?}", pcfg.mode).to_lowercase(),
        if restarted { ", restarted" } else { "" }
    );
    let settings = Settings {
        reference,
        window,
        dt_s,
        mode: pcfg.mode,
        max_wait: Duration::from_secs_f64(section.max_wait_s.max(0.0)),
        static_source: format!("the live IMU stream {}/{}", pcfg.prefix, topic::IMU),
        built,
    };
    let ended = [false, pcfg.mocap.is_none(), !use_joints];
    let flags = if restarted { estimate_status::RESTARTED } else { 0 };
    let mut node = Node::new(settings, asm, static_buf, start, checkpoint, ended, flags);
    loop {
        if !ports.bus.wait(Duration::from_millis(100))? || stop() {
            break;
        }
        // A killed process leaves its ports behind; cleaning them lets publishers stop waiting for them.
        node.stats.dead_nodes_cleaned += ports.bus.cleanup_dead_nodes_every(Duration::from_secs(1));
        node.drain(&ports)?;
        node.apply_ends();
        for epoch in node.release()? {
            node.step_and_publish(&epoch, &ports)?;
        }
        if node.finished() {
            break;
        }
    }
    node.finish(&ports)
}

/// The filter setup of a live run: markers must be named in advance, release detection is not available.
fn build_live(pcfg: &PipelineConfig, cfg: &kinefuse_config::Config, cfg_path: &Path) -> Result<kinefuse_config::Built> {
    if cfg.markers.as_ref().is_some_and(|m| m.names.is_none()) && pcfg.mocap.is_some() {
        bail!(
            "{}: [markers] names must list the markers for a live run (the file's marker list is not known in advance)",
            cfg_path.display()
        );
    }
    let mut built = kinefuse_config::build(cfg, None)?;
    if built.registration_hold_unexcited_ratio.is_some() {
        bail!(
            "{}: [registration] hold-unexcited-ratio needs the whole recording and is offline only: run kinefuse \
             calibrate on a recording and load its registration.toml live with [registration] file",
            cfg_path.display()
        );
    }
    if built.release_s.is_none() && built.release_detect.is_some() {
        tracing::warn!(
            "release detection needs the whole recording and is not available live; \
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
    Ok(built)
}

/// The checkpoint file: the launcher's ([`CHECKPOINT_FILE_ENV`]) or the pipeline's `checkpoint-file`.
fn checkpoint_path(pcfg: &PipelineConfig, section: &EstimatorSection) -> Option<PathBuf> {
    std::env::var_os(CHECKPOINT_FILE_ENV)
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| section.checkpoint_file.as_ref().map(|p| pcfg.resolve(p)))
}

/// The checkpoint a restarted estimator resumes from: none when there is no file, or (with a warning) when
/// it belongs to another config or cannot be read.
fn resume_from(path: &Path, hash: u64) -> Result<Option<checkpoint::Saved>> {
    match checkpoint::read(path) {
        Ok(Some(saved)) if saved.config_hash == hash => Ok(Some(saved)),
        Ok(Some(_)) => {
            tracing::warn!(
                "restarted: the checkpoint {} was written with another config; \
                 starting fresh",
                path.display()
            );
            Ok(None)
        }
        Ok(None) => {
            tracing::warn!("restarted: no checkpoint at {} yet; starting fresh", path.display());
            Ok(None)
        }
        Err(e) => {
            tracing::warn!("restarted: {e:#}; starting fresh");
            Ok(None)
        }
    }
}

/// How the filter starts: resumed from a checkpoint, after the static window of `[initial.static]`, or from
/// the configured initial state (a restarted service without a checkpoint joined the stream mid-run, where
/// no static window may ever come).
fn start_of(
    built: &kinefuse_config::Built,
    window: Window,
    restarted: bool,
    resumed: Option<checkpoint::Saved>,
) -> (Option<StaticBuffer>, Option<Start>) {
    if let Some(saved) = resumed {
        return (None, Some(Start::Resume(Box::new(saved))));
    }
    let static_buf = StaticBuffer::new(built, window).filter(|_| !restarted);
    if restarted && built.initial.static_window.is_some() && static_buf.is_none() {
        tracing::warn!(
            "restarted: [initial.static] is not applied (the static window is \
             in the past); starting from [initial] q-rad"
        );
    }
    if restarted && built.initial.motion.is_some() {
        tracing::warn!(
            "restarted: [initial.motion] is not applied (the start of the motion is in the past); starting from \
             [initial] q-rad"
        );
    }
    // [initial.motion] without a static rule: the node holds the epochs of its window (Node::new).
    let motion_pending = built.initial.motion.is_some() && !restarted;
    let start = (static_buf.is_none() && !motion_pending)
        .then(|| Start::Initial(built.initial.x0.clone(), built.initial.p0.clone()));
    (static_buf, start)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use kinefuse_init::{StaticWindowState, apply_static_init_recording, static_window_state};
    use kinefuse_io::ImuRecording;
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
