//! `kinefuse calibrate`: each IMU's rotation relative to its segment, from the motion alone.
//!
//! The filter runs with a rotation-correction state δ per IMU (`R_segment_imu = R_model · Exp(δ)`, see
//! `[registration]` in docs/config.md) and the joint states; the joint constraints make δ observable
//! once the motion excites it: an IMU's angular velocity must be the sum of the joint rates about the
//! model's axes, and its specific force must agree with gravity and the kinematics of the chain. The
//! final estimate (a constant, so the last filtered one is also the smoothed one) and its standard
//! deviation are the result. Several passes re-linearise around the previous pass's registration,
//! which helps when the a-priori registration is off by tens of degrees. No reference data is used.
//!
//! Before the passes, the clock offsets of the marker and encoder streams relative to the IMU clock are
//! estimated from the angular speeds ([`crate::timing`]) unless the config sets them; the passes run with
//! them, and they are written to the registration file's `[time-offset]`.

use std::fmt::Write as _;
use std::path::Path;

use kinefuse_config::{AugmentKind, BaseTiltEntry, Config, RegistrationEntry, RegistrationFile, TimeOffsetEntry};
use kinefuse_estimator::so3::{exp_so3, log_so3};
use kinefuse_model::Vec3;

use crate::BatchError;
use crate::run::{EstimateOptions, Outcome, estimate_config};
use crate::timing::{LagSearch, StreamOffset, joint_offset, marker_offset};

/// Options of a calibration.
#[derive(Clone, Debug)]
pub struct CalibrateOptions {
    /// Inputs and window (the reference, if any, only scores the passes).
    pub estimate: EstimateOptions,
    /// Filter passes (≥ 1); pass k starts from pass k−1's registration.
    pub passes: usize,
    /// Estimate the marker / encoder clock offsets first (`None`: keep what the config and its file say).
    pub time_offset: Option<LagSearch>,
}

/// The result of [`calibrate`].
#[derive(Debug)]
pub struct Calibration {
    /// The passes; the last one's registration is the result.
    pub passes: Vec<CalibrationPass>,
    /// Clock-offset estimates per stream (`"markers"`, `"joints"`) that were attempted.
    pub time_offsets: Vec<(&'static str, StreamOffset)>,
    /// Streams whose offset was not estimated because the config sets it.
    pub time_offsets_from_config: Vec<&'static str>,
    /// The first pass's warnings (inputs, initialisation).
    pub warnings: Vec<String>,
}

/// One pass.
#[derive(Debug)]
pub struct CalibrationPass {
    /// The registration after this pass (relative to the URDF).
    pub registration: RegistrationFile,
    /// Largest joint-angle RMSD of the pass, degrees (when a reference was given).
    pub max_q_rmsd_deg: Option<f64>,
}

/// What [`estimate_time_offsets`] found.
struct TimeOffsetEstimates {
    /// The `[time-offset]` entry to write (merged over the prior file's), if any stream has one.
    entry: Option<TimeOffsetEntry>,
    /// The streams attempted and their estimates.
    attempts: Vec<(&'static str, StreamOffset)>,
    /// The streams the config sets (not estimated).
    from_config: Vec<&'static str>,
}

/// Estimates the clock offsets the config does not set, from the raw stream timestamps (a prior file's
/// offset is re-estimated, not added to).
fn estimate_time_offsets(
    cfg: &Config,
    opts: &EstimateOptions,
    search: &LagSearch,
    prior: Option<&TimeOffsetEntry>,
) -> Result<TimeOffsetEstimates, BatchError> {
    let inputs = crate::inputs::load(cfg, &opts.overrides)?;
    let names = inputs.markers.as_ref().map(|m| m.marker_names.clone());
    let built = kinefuse_config::build(cfg, names.as_deref())?;
    let window = opts.window_for(cfg);
    let mut entry = prior.cloned().unwrap_or_default();
    let (mut attempts, mut from_config) = (Vec::new(), Vec::new());
    if cfg.time_offset.markers_s.is_some() {
        from_config.push("markers");
    } else if let Some(o) = marker_offset(&built, &inputs, window, search)? {
        // Not determined: no stale value from the prior file either (it was for the data it was measured on).
        entry.markers_s = o.offset_s;
        entry.markers_sigma_s = o.sigma_s;
        entry.markers_per_imu_s = o.per_imu.iter().map(|l| (l.imu.clone(), l.lag_s)).collect();
        attempts.push(("markers", o));
    }
    if cfg.time_offset.joints_s.is_some() {
        from_config.push("joints");
    } else if let Some(o) = joint_offset(&built, &inputs, window, search)? {
        entry.joints_s = o.offset_s;
        entry.joints_sigma_s = o.sigma_s;
        entry.joints_per_imu_s = o.per_imu.iter().map(|l| (l.imu.clone(), l.lag_s)).collect();
        attempts.push(("joints", o));
    }
    if !attempts.is_empty() {
        // Offsets belong to one recording: the estimator warns when the file is loaded for another one.
        let imu = inputs.imu_path.canonicalize().unwrap_or_else(|_| inputs.imu_path.clone());
        entry.measured_on_imu = Some(imu.display().to_string());
    }
    let any = entry.markers_s.is_some() || entry.joints_s.is_some();
    Ok(TimeOffsetEstimates { entry: any.then_some(entry), attempts, from_config })
}

/// Runs the passes; the last one's registration is the result.
pub fn calibrate(
    config: &Config,
    opts: &CalibrateOptions,
    scratch_dir: &Path,
    progress: &mut dyn FnMut(usize, usize, usize),
) -> Result<Calibration, BatchError> {
    if opts.passes == 0 {
        return Err(BatchError::Data("calibrate: --passes must be at least 1".into()));
    }
    std::fs::create_dir_all(scratch_dir)
        .map_err(|e| BatchError::Output { path: scratch_dir.to_path_buf(), message: e.to_string() })?;
    let mut cfg = config.clone();
    cfg.registration.estimate = true;
    // The config's registration file (an empty one without) is the starting point.
    let mut prior_file = kinefuse_config::read_registration_file(&cfg)?.map(|(_, f)| f).unwrap_or_default();
    let mut time_offset = prior_file.time_offset.clone();
    let (mut time_offsets, mut time_offsets_from_config) = (Vec::new(), Vec::new());
    if let Some(search) = &opts.time_offset {
        search.validate().map_err(|e| BatchError::Data(format!("calibrate: {e}")))?;
        let TimeOffsetEstimates { entry, attempts, from_config } =
            estimate_time_offsets(&cfg, &opts.estimate, search, prior_file.time_offset.as_ref())?;
        time_offset = entry;
        time_offsets = attempts;
        time_offsets_from_config = from_config;
        // The passes run with the estimated offsets.
        prior_file.time_offset = time_offset.clone();
        let file = scratch_dir.join("registration.pass0.toml");
        write_registration(&file, &prior_file)?;
        cfg.registration.file = Some(std::path::absolute(&file).unwrap_or(file));
    }
    // The corrections in the registration file each pass starts from (the config's, then the previous
    // pass's) are what its model carries: the estimates are on top of them.
    let mut passes = Vec::new();
    let mut warnings = Vec::new();
    for pass in 0..opts.passes {
        let outcome = estimate_config(cfg.clone(), &opts.estimate, &mut |d, t| progress(pass, d, t))?;
        if pass == 0 {
            warnings = outcome.warnings.clone();
        }
        let prior = outcome.built.registration_applied.clone();
        let prior_levers = outcome.built.lever_arm_applied.clone();
        let mut registration = registration_of(&outcome, &prior, &prior_levers, pass + 1);
        // IMUs whose registration was not estimated keep the correction they came with.
        for (name, d) in &prior {
            if !registration.imus.iter().any(|e| e.name == *name) {
                registration.imus.push(RegistrationEntry {
                    name: name.clone(),
                    rotation_vector_rad: *d,
                    angle_deg: Vec3::new(d[0], d[1], d[2]).norm().to_degrees(),
                    lever_arm_m: prior_levers.iter().find(|(n, _)| n == name).map(|(_, l)| *l),
                    ..RegistrationEntry::default()
                });
            }
        }
        // A base tilt that came with the config's file and was not estimated is kept as it was.
        if registration.base_tilt.is_none()
            && let Some(r) = outcome.built.base_tilt_applied
        {
            registration.base_tilt = Some(BaseTiltEntry {
                rotation_vector_rad: r,
                angle_deg: Vec3::new(r[0], r[1], r[2]).norm().to_degrees(),
                ..BaseTiltEntry::default()
            });
        }
        registration.time_offset = time_offset.clone();
        let max_q = outcome.rmsd.as_ref().and_then(|m| m.q_deg.iter().flatten().copied().reduce(f64::max));
        // The next pass applies this registration and estimates what is left.
        let file = scratch_dir.join(format!("registration.pass{}.toml", pass + 1));
        write_registration(&file, &registration)?;
        cfg.registration.file = Some(std::path::absolute(&file).unwrap_or(file));
        passes.push(CalibrationPass { registration, max_q_rmsd_deg: max_q });
    }
    Ok(Calibration { passes, time_offsets, time_offsets_from_config, warnings })
}

/// The total registration `Exp(δ_prior) Exp(δ_est)` per IMU after a run with `[registration] estimate`.
fn registration_of(
    o: &Outcome,
    prior: &[(String, [f64; 3])],
    prior_levers: &[(String, [f64; 3])],
    pass: usize,
) -> RegistrationFile {
    let (Some(x), Some(sd)) = (o.result.x.last(), o.result.sd.last()) else { return RegistrationFile::default() };
    let mut file = RegistrationFile {
        description: format!(
            "kinefuse calibrate, pass {pass}: IMU registration estimated from {} ({} steps) without reference data",
            o.inputs.imu_path.display(),
            o.result.t_s.len()
        ),
        imus: Vec::new(),
        base_tilt: None,
        time_offset: None,
    };
    let model = &o.built.setup.model;
    if let (Some(t), Some(a)) =
        (&o.built.setup.base_tilt, o.built.augmented.iter().find(|a| a.kind == AugmentKind::BaseTilt))
    {
        // The model's gravity already carries the prior correction: ρ_total = log(Exp(θ) Exp(ρ_prior)).
        let theta = t.axes[0] * x[a.state] + t.axes[1] * x[a.state + 1];
        let before = o.built.base_tilt_applied.map_or(Vec3::zeros(), |r| Vec3::new(r[0], r[1], r[2]));
        let total = log_so3(&(exp_so3(&theta) * exp_so3(&before)));
        let g = t.gravity(x);
        file.base_tilt = Some(BaseTiltEntry {
            rotation_vector_rad: [total.x, total.y, total.z],
            angle_deg: total.norm().to_degrees(),
            sigma_deg: [sd[a.state].to_degrees(), sd[a.state + 1].to_degrees()],
            gravity_mps2: Some([g.x, g.y, g.z]),
        });
    }
    // Every IMU with a rotation or a lever-arm block, in config order.
    let block = |imu: &str, kind: AugmentKind| o.built.augmented.iter().find(|a| a.imu == imu && a.kind == kind);
    for imu in &o.config.imus {
        let (rot, lever) = (block(&imu.name, AugmentKind::Rotation), block(&imu.name, AugmentKind::LeverArm));
        if rot.is_none() && lever.is_none() {
            continue;
        }
        let est = rot.map_or(Vec3::zeros(), |a| Vec3::new(x[a.state], x[a.state + 1], x[a.state + 2]));
        let before =
            prior.iter().find(|(n, _)| *n == imu.name).map_or(Vec3::zeros(), |(_, d)| Vec3::new(d[0], d[1], d[2]));
        let total = log_so3(&(exp_so3(&before) * exp_so3(&est)));
        let frame_name = imu.frame.clone().unwrap_or_else(|| imu.name.clone());
        // The model in `o` already carries `before`; R_segment_imu of the total is that frame times Exp(est).
        let r = model.frame_id(&frame_name).ok().map(|f| {
            let m = model.frames[f].placement.rotation * exp_so3(&est);
            [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]]
        });
        let gyro_bias = block(&imu.name, AugmentKind::GyroBias).map(|b| [x[b.state], x[b.state + 1], x[b.state + 2]]);
        let prior_lever = prior_levers.iter().find(|(n, _)| *n == imu.name).map(|(_, l)| Vec3::from(*l));
        // δp is in the model's IMU axes (the URDF's turned by `before`): in URDF axes it is Exp(before) δp.
        let lever_total = match lever {
            Some(a) => {
                let d = exp_so3(&before) * Vec3::new(x[a.state], x[a.state + 1], x[a.state + 2]);
                Some(prior_lever.unwrap_or_else(Vec3::zeros) + d)
            }
            None => prior_lever,
        };
        file.imus.push(RegistrationEntry {
            name: imu.name.clone(),
            rotation_vector_rad: [total.x, total.y, total.z],
            angle_deg: total.norm().to_degrees(),
            sigma_deg: rot.map_or([0.0; 3], |a| {
                [sd[a.state].to_degrees(), sd[a.state + 1].to_degrees(), sd[a.state + 2].to_degrees()]
            }),
            r_segment_imu: r,
            gyro_bias_radps: gyro_bias,
            lever_arm_m: lever_total.map(|l| [l.x, l.y, l.z]),
            lever_arm_sigma_m: lever.map(|a| [sd[a.state], sd[a.state + 1], sd[a.state + 2]]),
        });
    }
    file
}

/// Writes a registration file with a comment header.
pub fn write_registration(path: &Path, r: &RegistrationFile) -> Result<(), BatchError> {
    let err = |e: String| BatchError::Output { path: path.to_path_buf(), message: e };
    let body = toml::to_string(r).map_err(|e| err(e.to_string()))?;
    let mut text = String::new();
    let _ = writeln!(text, "# IMU-to-segment registration corrections (kinefuse calibrate).");
    let _ = writeln!(text, "# R_segment_imu = R_segment_imu(URDF) · Exp(rotation-vector-rad); load it with");
    let _ = writeln!(
        text,
        "# [registration] file = \"<this file>\" in an estimator config. [time-offset]: seconds added to"
    );
    let _ = writeln!(text, "# the marker / encoder timestamps to put them on the IMU clock.");
    text.push_str(&body);
    std::fs::write(path, text).map_err(|e| err(e.to_string()))
}
