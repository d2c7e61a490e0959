//! Stepping the filter through epochs, and the whole `estimate` job from a config.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use kinefuse_epochs::{Epoch, EpochStats, Window};
use kinefuse_estimator::{BlockInnovation, FilterSetup, Iekf, StepReport};
use nalgebra::{DMatrix, DVector};

use crate::BatchError;
use crate::inputs::{Inputs, Overrides};
use crate::reference::{Reference, Rmsd};

/// Estimates at every epoch.
#[derive(Clone, Debug, Default)]
pub struct RunResult {
    /// Epoch times, s.
    pub t_s: Vec<f64>,
    /// States `(q, q̇, τ)`.
    pub x: Vec<Vec<f64>>,
    /// Standard deviations `sqrt(diag P)`.
    pub sd: Vec<Vec<f64>>,
    /// Per-step reports.
    pub reports: Vec<StepReport>,
    /// Wall time of the filter loop, s (with the smoother pass when smoothed).
    pub wall_s: f64,
    /// The filter's own estimates when `x`/`sd` above were replaced by the smoother's.
    pub filtered: Option<Filtered>,
    /// Final adaptive factors on the τ random-walk variance per joint (`[adaptive-noise] torque`).
    pub torque_noise_scale: Option<Vec<f64>>,
    /// Final adaptive factors on the q̇ process-noise variance per joint (`[adaptive-noise] velocity`).
    pub velocity_noise_scale: Option<Vec<f64>>,
    /// Per step, the measurement blocks' prior innovations and NIS (filter pass; with
    /// [`RunOptions::innovations`]).
    pub innovations: Option<Vec<Vec<BlockInnovation>>>,
}

/// What a run keeps beside the estimates.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunOptions {
    /// Smooth the estimates (RTS pass after the filter).
    pub smooth: bool,
    /// Record every step's per-block prior innovations ([`RunResult::innovations`]).
    pub innovations: bool,
}

/// The filter's estimates kept beside smoothed ones.
#[derive(Clone, Debug, Default)]
pub struct Filtered {
    /// States per epoch.
    pub x: Vec<Vec<f64>>,
    /// Standard deviations per epoch.
    pub sd: Vec<Vec<f64>>,
}

/// Runs the filter from `(x0, p0)` at `t0_s` through `epochs`; `progress(done, total)` is called as it goes.
pub fn run(
    setup: Arc<FilterSetup>,
    x0: &DVector<f64>,
    p0: &DMatrix<f64>,
    t0_s: f64,
    epochs: &[Epoch],
    progress: &mut dyn FnMut(usize, usize),
) -> Result<RunResult, BatchError> {
    run_smoothed(setup, x0, p0, t0_s, epochs, false, progress)
}

/// [`run`], then (with `smooth`) a Rauch–Tung–Striebel pass over the stored linearisations: the result
/// holds the smoothed estimates and keeps the filter's in [`RunResult::filtered`].
pub fn run_smoothed(
    setup: Arc<FilterSetup>,
    x0: &DVector<f64>,
    p0: &DMatrix<f64>,
    t0_s: f64,
    epochs: &[Epoch],
    smooth: bool,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<RunResult, BatchError> {
    run_with(setup, x0, p0, t0_s, epochs, RunOptions { smooth, innovations: false }, progress)
}

/// [`run_smoothed`] with the innovations recorded on request ([`RunOptions`]).
pub fn run_with(
    setup: Arc<FilterSetup>,
    x0: &DVector<f64>,
    p0: &DMatrix<f64>,
    t0_s: f64,
    epochs: &[Epoch],
    options: RunOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<RunResult, BatchError> {
    let mut f = Iekf::new(Arc::clone(&setup), x0.as_slice(), p0, t0_s)?;
    if options.smooth {
        f.record_history();
    }
    if options.innovations {
        f.record_innovations();
    }
    let mut out = RunResult::default();
    let mut innovations = options.innovations.then(|| Vec::with_capacity(epochs.len()));
    let start = Instant::now();
    let total = epochs.len();
    for (i, e) in epochs.iter().enumerate() {
        let r = f.step(e.t_s, &e.obs).map_err(|err| BatchError::Data(format!("step {i} (t = {} s): {err}", e.t_s)))?;
        out.t_s.push(e.t_s);
        out.x.push(f.state().as_slice().to_vec());
        out.sd.push(f.covariance().diagonal().iter().map(|v| v.max(0.0).sqrt()).collect());
        out.reports.push(r);
        if let (Some(all), Some(step)) = (&mut innovations, f.innovations()) {
            all.push(step.to_vec());
        }
        if i % 64 == 0 || i + 1 == total {
            progress(i + 1, total);
        }
    }
    out.innovations = innovations;
    if setup.options.adaptive_noise.as_ref().is_some_and(|a| a.torque) {
        out.torque_noise_scale = Some(f.torque_noise_scale());
    }
    if setup.options.adaptive_noise.as_ref().is_some_and(|a| a.velocity) {
        out.velocity_noise_scale = Some(f.velocity_noise_scale());
    }
    if let Some(history) = f.take_history() {
        let smoothed = kinefuse_estimator::smoother::rts_smooth(&setup, &history)
            .map_err(|e| BatchError::Data(format!("--smooth: {e}")))?;
        drop(history);
        let x = smoothed.iter().map(|s| s.x.as_slice().to_vec()).collect();
        let sd = smoothed.iter().map(|s| s.variance.iter().map(|v| v.max(0.0).sqrt()).collect()).collect();
        let fx = std::mem::replace(&mut out.x, x);
        let fsd = std::mem::replace(&mut out.sd, sd);
        out.filtered = Some(Filtered { x: fx, sd: fsd });
    }
    out.wall_s = start.elapsed().as_secs_f64();
    Ok(out)
}

/// Options of an `estimate` job beyond the config.
#[derive(Clone, Debug, Default)]
pub struct EstimateOptions {
    /// Input paths replacing the config's.
    pub overrides: Overrides,
    /// q0 from the first reference sample.
    pub init_from_truth: bool,
    /// Time from which the tightened zero-torque prior applies (overrides the config and detection).
    pub zero_torque_from_s: Option<f64>,
    /// Window overrides.
    pub window: Window,
    /// Smooth the estimates (RTS pass after the filter).
    pub smooth: bool,
    /// Record the per-block prior innovations (written as `innovations.csv`).
    pub innovations: bool,
}

impl EstimateOptions {
    /// The measurement window: each bound of [`Self::window`] where given, else the config's `[filter]`.
    #[must_use]
    pub fn window_for(&self, config: &kinefuse_config::Config) -> Window {
        Window {
            start_s: self.window.start_s.or(config.filter.start_s),
            end_s: self.window.end_s.or(config.filter.end_s),
        }
    }
}

/// Everything an `estimate` job produced.
#[derive(Debug)]
pub struct Outcome {
    /// The parsed config.
    pub config: kinefuse_config::Config,
    /// Built setup (after release-time resolution).
    pub built: kinefuse_config::Built,
    /// Inputs read.
    pub inputs: Inputs,
    /// Epoch statistics.
    pub stats: EpochStats,
    /// Reference series.
    pub reference: Reference,
    /// Estimates.
    pub result: RunResult,
    /// RMSD (when a reference exists) of the written estimates (smoothed ones with `smooth`).
    pub rmsd: Option<Rmsd>,
    /// RMSD of the filter's own estimates when they were smoothed.
    pub filter_rmsd: Option<Rmsd>,
    /// Initial state used.
    pub x0: Vec<f64>,
    /// The static initialisation, when q0 came from it.
    pub static_init: Option<kinefuse_init::StaticInitReport>,
    /// The moving-start initialisation, when q0 came from it.
    pub motion_init: Option<kinefuse_init::MotionInitReport>,
    /// The gyroscope excitation of each estimated IMU rotation (`[registration] hold-unexcited-ratio`).
    pub excitation: Vec<crate::excitation::Excitation>,
    /// Zero-torque tightening time used, if any.
    pub release_s: Option<f64>,
    /// Things the user should know (also in `summary.json`).
    pub warnings: Vec<String>,
}

/// The `kinefuse estimate` job: config + options → estimates and RMSD.
pub fn estimate(
    config_path: &Path,
    opts: &EstimateOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Outcome, BatchError> {
    estimate_config(kinefuse_config::load(config_path)?, opts, progress)
}

/// [`estimate`] with a config already loaded (and possibly adjusted in memory, as `calibrate` does).
pub fn estimate_config(
    config: kinefuse_config::Config,
    opts: &EstimateOptions,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<Outcome, BatchError> {
    let inputs = crate::inputs::load(&config, &opts.overrides)?;
    let names = inputs.markers.as_ref().map(|m| m.marker_names.clone());
    let mut built = kinefuse_config::build(&config, names.as_deref())?;
    let window = opts.window_for(&config);
    let excitation = crate::excitation::hold_unexcited_axes(&mut built, &inputs, window)?;
    // Release (zero-torque tightening) time: flag > config > detection rule.
    let mut warnings = inputs.warnings.clone();
    if let Some(measured) = &built.time_offset_measured_on {
        let canon = |p: &Path| p.canonicalize().unwrap_or_else(|_| p.to_path_buf());
        if canon(Path::new(measured)) != canon(&inputs.imu_path) {
            warnings.push(format!(
                "the [registration] file's [time-offset] (markers {:+.2} ms, joints {:+.2} ms) was measured on {measured}, \
                 not on this run's IMU file {}: clock offsets belong to one recording (remove the file's [time-offset] \
                 table, or run kinefuse calibrate on this recording)",
                built.marker_time_offset_s * 1e3,
                built.joint_time_offset_s * 1e3,
                inputs.imu_path.display()
            ));
        }
    }
    if opts.zero_torque_from_s.is_some() && built.zero_torque.is_empty() {
        return Err(BatchError::Data(format!(
            "--zero-torque-from: {} has no [zero-torque.tighten] section (the variance to apply after release)",
            config.source.display()
        )));
    }
    if let Some(t) = opts.zero_torque_from_s {
        built.set_release_time(t);
    } else if built.release_s.is_none()
        && let Some(rule) = built.release_detect.clone()
        && let Some(t) = crate::epochs::detect_release(&inputs, &rule, window)?
    {
        built.set_release_time(t);
    }
    if !built.zero_torque.is_empty() && built.release_s.is_none() {
        warnings.push(
            "[zero-torque.tighten] is configured but no release time was given or detected: the prior was never tightened"
                .to_string(),
        );
    }
    let assoc = config.filter.association_window_s.unwrap_or(0.5 * config.filter.dt_s);
    let (epochs, stats) = crate::epochs::build(&built, &inputs, window, assoc)?;
    let Some(first) = epochs.first() else {
        return Err(BatchError::Data(format!(
            "{}: no measurements inside the window [{:?}, {:?}] s",
            inputs.imu_path.display(),
            window.start_s,
            window.end_s
        )));
    };
    let t0 = first.t_s - config.filter.dt_s;
    let reference = crate::reference::build(&config, &built, &inputs.truth)?;
    let start = initial_state(&built, &inputs, &reference, window, &epochs, t0, opts.init_from_truth)?;
    warnings.extend(start.warnings);
    let (x0, p0) = (start.x0, start.p0);
    let setup = Arc::new(built.setup.clone());
    let run_options = RunOptions { smooth: opts.smooth, innovations: opts.innovations };
    let result = run_with(setup, &x0, &p0, t0, &epochs, run_options, progress)?;
    let rmsd = (!reference.is_empty()).then(|| crate::reference::rmsd(&reference, &result.t_s, &result.x));
    let filter_rmsd = match &result.filtered {
        Some(f) if !reference.is_empty() => Some(crate::reference::rmsd(&reference, &result.t_s, &f.x)),
        _ => None,
    };
    let release_s = built.release_s;
    Ok(Outcome {
        config,
        built,
        inputs,
        stats,
        reference,
        result,
        rmsd,
        filter_rmsd,
        x0: x0.as_slice().to_vec(),
        static_init: start.static_init,
        motion_init: start.motion_init,
        excitation,
        release_s,
        warnings,
    })
}

/// Where the run starts: x0, P0 and how they were found.
struct Start {
    x0: DVector<f64>,
    p0: DMatrix<f64>,
    static_init: Option<kinefuse_init::StaticInitReport>,
    motion_init: Option<kinefuse_init::MotionInitReport>,
    warnings: Vec<String>,
}

/// x0 and P0 of the run: the config's, with q0 from the reference (`--init-from-truth`, `q-from-truth`),
/// else from the static start (`[initial.static]`), else, or when the trial does not start at rest, from
/// the first seconds of motion (`[initial.motion]`).
fn initial_state(
    built: &kinefuse_config::Built,
    inputs: &Inputs,
    reference: &Reference,
    window: Window,
    epochs: &[Epoch],
    t0: f64,
    init_from_truth: bool,
) -> Result<Start, BatchError> {
    let mut x0 = built.initial.x0.clone();
    let mut p0 = built.initial.p0.clone();
    let mut start =
        Start { x0: x0.clone(), p0: p0.clone(), static_init: None, motion_init: None, warnings: Vec::new() };
    if init_from_truth || built.initial.q_from_truth {
        for (j, s) in reference.q.iter().enumerate() {
            let Some(s) = s else {
                return Err(BatchError::Data(format!(
                    "--init-from-truth: no reference angle for joint '{}' (give --truth with that column)",
                    built.joint_names[j]
                )));
            };
            start.x0[j] = s.at_clamped(t0);
        }
        return Ok(start);
    }
    let source = inputs.imu_path.display().to_string();
    match kinefuse_init::apply_static_init_recording(built, &inputs.imu, &source, window, &mut x0, &mut p0)
        .map_err(BatchError::from)
    {
        Ok(Some((report, w))) => {
            start.warnings.extend(w);
            start.static_init = Some(report);
            (start.x0, start.p0) = (x0, p0);
            return Ok(start);
        }
        Ok(None) => {}
        Err(BatchError::NotAtRest(why)) if built.initial.motion.is_some() => {
            start.warnings.push(format!("{why}: q0 from the first seconds of motion ([initial.motion]) instead"));
        }
        Err(e) => return Err(e),
    }
    let (mut x0, mut p0) = (start.x0.clone(), start.p0.clone());
    if let Some((report, w)) = kinefuse_init::apply_motion_init(built, epochs, t0, &mut x0, &mut p0)? {
        start.warnings.extend(w);
        start.motion_init = Some(report);
        (start.x0, start.p0) = (x0, p0);
    }
    Ok(start)
}
