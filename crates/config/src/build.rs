//! Config → validated estimator setup, initial state and the maps from data names to sensors.

use kinefuse_estimator::process_noise::TauWalk;
use kinefuse_estimator::so3::exp_so3;
use kinefuse_estimator::{
    CovarianceUpdate, FilterOptions, FilterSetup, MeasurementJacobian, ProcessJacobian, SensorKind, SensorSpec,
};
use kinefuse_model::{Mat3, Model, Se3, Vec3, load_osim_detailed, load_osim_locked, load_urdf, load_urdf_locked};
use nalgebra::{DMatrix, DVector};

use crate::ConfigError;
use crate::schema::{
    Config, Cov3, CovarianceUpdateName, JacobianName, MeasurementJacobianName, ModelFormat, PerJoint,
    ProcessJacobianName, RegistrationFile, TauWalkName, TimeOffsetEntry,
};

/// Initial state `(q, q̇, τ)` and covariance.
#[derive(Clone, Debug)]
pub struct InitialState {
    /// State (3·nv).
    pub x0: DVector<f64>,
    /// Covariance (3nv × 3nv, diagonal).
    pub p0: DMatrix<f64>,
    /// q0 must come from the first reference sample.
    pub q_from_truth: bool,
    /// q0 from a static window of the IMU data (`[initial.static]`), with the prior standard deviations.
    pub static_window: Option<(crate::schema::StaticWindowSection, Vec<f64>)>,
    /// q0 from the first seconds of motion (`[initial.motion]`), with the prior standard deviations.
    pub motion: Option<(crate::schema::MotionInitSection, Vec<f64>)>,
}

/// Release detection rule (see `[zero-torque.tighten.detect]`).
#[derive(Clone, Debug, PartialEq)]
pub struct ReleaseDetect {
    /// IMU name.
    pub imu: String,
    /// Accelerometer axis.
    pub axis: usize,
    /// Threshold fraction of the maximum.
    pub peak_fraction: f64,
}

/// Everything a runner needs, built from a config.
#[derive(Clone, Debug)]
pub struct Built {
    /// Filter setup (zero-torque tightening time still adjustable with [`Built::set_release_time`]).
    pub setup: FilterSetup,
    /// Initial state.
    pub initial: InitialState,
    /// `(imu name, gyro sensor index, accel sensor index)`.
    pub imus: Vec<(String, Option<usize>, Option<usize>)>,
    /// `(marker name in the data, sensor index)`.
    pub markers: Vec<(String, usize)>,
    /// `(encoders-file column, sensor index)` for encoders and torque sensors.
    pub joint_sensors: Vec<(String, usize)>,
    /// Zero-torque sensors and their post-release variances.
    pub zero_torque: Vec<(usize, f64)>,
    /// Release time from the config, if given.
    pub release_s: Option<f64>,
    /// Release detection rule, if given.
    pub release_detect: Option<ReleaseDetect>,
    /// Joint names in state order.
    pub joint_names: Vec<String>,
    /// Augmented states (registrations, biases) after the 3·nv joint states.
    pub augmented: Vec<AugmentedState>,
    /// `[registration] hold-unexcited-ratio` (applied offline from the recording, `kinefuse-batch`).
    pub registration_hold_unexcited_ratio: Option<f64>,
    /// Registration corrections applied to the model's IMU frames (from `[registration] file`).
    pub registration_applied: Vec<(String, [f64; 3])>,
    /// Lever-arm corrections applied from `[registration] file` per IMU, m (URDF IMU frame axes).
    pub lever_arm_applied: Vec<(String, [f64; 3])>,
    /// Gravity-direction correction ρ applied to the model's gravity (`g = Exp(ρ) g_config`, from the
    /// `[base-tilt]` table of `[registration] file`).
    pub base_tilt_applied: Option<[f64; 3]>,
    /// Seconds added to marker timestamps to put them on the IMU clock (`[time-offset] markers-s`, else the
    /// registration file's; 0 when neither gives one).
    pub marker_time_offset_s: f64,
    /// Seconds added to encoder / torque-sensor timestamps (`[time-offset] joints-s`, likewise).
    pub joint_time_offset_s: f64,
    /// The IMU recording the registration file's `[time-offset]` was measured on, when it applies one.
    pub time_offset_measured_on: Option<String>,
}

/// What an augmented 3-state block is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AugmentKind {
    /// IMU rotation correction δ (rad): `R_segment_imu = R_model · Exp(δ)`.
    Rotation,
    /// Gyroscope bias (rad/s).
    GyroBias,
    /// Accelerometer bias (m/s²).
    AccelBias,
    /// Gravity-direction (base tilt) angles about the two horizontal world axes (rad); 2 states.
    BaseTilt,
    /// Accelerometer position correction δp (m, model IMU frame axes).
    LeverArm,
}

impl AugmentKind {
    /// Short name for tables and files.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            AugmentKind::Rotation => "rotation",
            AugmentKind::GyroBias => "gyro_bias",
            AugmentKind::AccelBias => "accel_bias",
            AugmentKind::BaseTilt => "base_tilt",
            AugmentKind::LeverArm => "lever_arm",
        }
    }

    /// Number of states of the block.
    #[must_use]
    pub fn states(self) -> usize {
        match self {
            AugmentKind::BaseTilt => 2,
            _ => 3,
        }
    }
}

/// One augmented block (3 states; 2 for the base tilt).
#[derive(Clone, Debug, PartialEq)]
pub struct AugmentedState {
    /// `[[imu]]` name (`base` for the base tilt).
    pub imu: String,
    /// What it is.
    pub kind: AugmentKind,
    /// Index of its first state.
    pub state: usize,
    /// Rotation blocks: the unit axis (IMU frame) about which the correction is held at 0 (its prior σ
    /// shrunk 100×) because nothing distinguishes it from the joint angle — the IMU's link has no
    /// instrumented descendant, so a rotation about its joint axis and an angle offset differ only through
    /// the IMU's lever arm (`[registration] lock-unobservable-axis`).
    /// Base tilt: the world-frame axis (horizontal) about which the tilt is held, that of a horizontal joint
    /// on the world body, whose angle a tilt about its own axis merely shifts.
    pub locked_axis: Option<[f64; 3]>,
}

impl Built {
    /// Applies the tightened zero-torque variances from `t_s` on.
    pub fn set_release_time(&mut self, t_s: f64) {
        for &(i, var) in &self.zero_torque {
            if let Some(s) = self.setup.sensors.get_mut(i) {
                s.schedule = vec![(t_s, DMatrix::from_element(1, 1, var))];
            }
        }
        self.release_s = Some(t_s);
    }
}

fn per_joint(cfg: &Config, what: &str, v: &PerJoint, n: usize) -> Result<Vec<f64>, ConfigError> {
    match v {
        PerJoint::All(x) => Ok(vec![*x; n]),
        PerJoint::Each(xs) if xs.len() == n => Ok(xs.clone()),
        PerJoint::Each(xs) => Err(ConfigError::new(
            &cfg.source,
            format!("{what}: expected one value or {n} (one per joint), got {}", xs.len()),
        )),
    }
}

fn cov3(c: &Cov3, scale: f64) -> DMatrix<f64> {
    let m = match c {
        Cov3::Scalar(v) => Mat3::identity() * *v,
        Cov3::Diagonal(d) => Mat3::from_diagonal(&Vec3::new(d[0], d[1], d[2])),
        Cov3::Full(r) => Mat3::new(r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2]),
    };
    DMatrix::from_iterator(3, 3, (m * scale).iter().copied())
}

fn vec_len(cfg: &Config, what: &str, v: &[f64], n: usize) -> Result<Vec<f64>, ConfigError> {
    if v.len() == n {
        Ok(v.to_vec())
    } else {
        Err(ConfigError::new(&cfg.source, format!("{what}: expected {n} values (one per joint), got {}", v.len())))
    }
}

/// Loads the `[model]` a config names: the URDF or .osim, with the joints left out of `[model] joints` locked
/// at their `locked` positions (URDF: 0, .osim: the coordinate's `default_value`) and `gravity-mps2` applied.
/// The `[registration] file` is not applied (that is [`build`]'s job). Errors name the config and the key.
pub fn load_model(cfg: &Config) -> Result<Model, ConfigError> {
    let src = &cfg.source;
    let (format, file) = cfg.model.file().map_err(|m| ConfigError::new(src, m))?;
    let model_file = cfg.resolve(file);
    let model_err = |e: kinefuse_model::ModelError| {
        ConfigError::new(src, format!("[model] {} = {}: {e}", format.key(), model_file.display()))
    };
    let load_locked = |locked: &[(String, f64)]| match format {
        ModelFormat::Urdf => load_urdf_locked(&model_file, locked),
        ModelFormat::Osim => load_osim_locked(&model_file, locked),
    };
    // Default positions of locked joints: 0 for a URDF, the coordinate's `default_value` for an .osim.
    let (full, defaults): (Model, std::collections::BTreeMap<String, f64>) = match format {
        ModelFormat::Urdf => (load_urdf(&model_file).map_err(model_err)?, Default::default()),
        ModelFormat::Osim => {
            let m = load_osim_detailed(&model_file, &[]).map_err(model_err)?;
            (m.model, m.coordinates.iter().map(|c| (c.name.clone(), c.default_value)).collect())
        }
    };
    let all_joints = full.velocity_names();
    let mut locked: Vec<(String, f64)> = Vec::new();
    if let Some(keep) = &cfg.model.joints {
        for j in keep {
            if !all_joints.contains(j) {
                return Err(ConfigError::new(
                    src,
                    format!(
                        "[model] joints: '{j}' is not a movable joint of the model (it has: {})",
                        all_joints.join(", ")
                    ),
                ));
            }
        }
        for j in &all_joints {
            if !keep.contains(j) {
                let q = cfg.model.locked.get(j).or(defaults.get(j)).copied().unwrap_or(0.0);
                locked.push((j.clone(), q));
            }
        }
    }
    for j in cfg.model.locked.keys() {
        if !locked.iter().any(|(n, _)| n == j) {
            return Err(ConfigError::new(
                src,
                format!("[model] locked: '{j}' is not a locked joint (not left out of [model] joints)"),
            ));
        }
    }
    let model = if locked.is_empty() { full } else { load_locked(&locked).map_err(model_err)? };
    Ok(match cfg.model.gravity_mps2 {
        Some(g) => model.with_gravity(Vec3::new(g[0], g[1], g[2])),
        None => model,
    })
}

/// Loads the model, maps every configured sensor to model frames/joints and checks the numbers.
/// `available_markers`: marker names in the data, used when `[markers] names` is absent.
pub fn build(cfg: &Config, available_markers: Option<&[String]>) -> Result<Built, ConfigError> {
    let src = &cfg.source;
    let mut model = load_model(cfg)?;
    let AppliedRegistration {
        imus: registration_applied,
        levers: lever_arm_applied,
        base_tilt: base_tilt_applied,
        time_offset,
    } = apply_registration_file(cfg, &mut model)?;
    let file_offset = |f: fn(&TimeOffsetEntry) -> Option<f64>| time_offset.as_ref().and_then(f);
    let marker_time_offset_s =
        time_offset_of(cfg, "markers-s", cfg.time_offset.markers_s, file_offset(|t| t.markers_s))?;
    let joint_time_offset_s = time_offset_of(cfg, "joints-s", cfg.time_offset.joints_s, file_offset(|t| t.joints_s))?;
    let time_offset_measured_on = time_offset
        .as_ref()
        .filter(|t| t.markers_s.is_some() || t.joints_s.is_some())
        .and_then(|t| t.measured_on_imu.clone());
    let n = model.nv;
    let joint_names = model.velocity_names();

    let mut sensors = Vec::new();
    let imus = imu_sensors(cfg, &model, &mut sensors)?;
    let markers = marker_sensors(cfg, &model, available_markers, &mut sensors)?;
    let ZeroTorque { zero_torque, release_detect, release_s } =
        zero_torque_sensors(cfg, &model, &joint_names, &mut sensors)?;
    let joint_sensors = joint_sensors(cfg, &model, &mut sensors)?;

    let mut opts = filter_options(cfg, n)?;
    if let Some(a) = adaptive_noise(cfg)? {
        opts.adaptive_noise = Some(a);
    }
    if let Some(i) = integrity(cfg)? {
        opts.integrity = i;
    }
    opts.process_noise = process_noise(cfg, n)?;

    let init = &cfg.initial;
    let Initial { mut x0, mut p0, static_window, motion } = initial(cfg, n)?;
    let mut augmented = augment(cfg, &imus, &mut sensors, &mut opts, &mut x0, &mut p0)?;
    if cfg.registration.hold_unexcited_ratio.is_some_and(|r| !(r > 0.0 && r < 1.0)) {
        return Err(ConfigError::new(src, "[registration] hold-unexcited-ratio must be in (0, 1), e.g. 0.1"));
    }
    if cfg.registration.lock_unobservable_axis.unwrap_or(true) {
        lock_unobservable_axes(&model, &sensors, &mut augmented);
    }
    lock_tilt_about_horizontal_root_joints(&model, &sensors, &mut augmented);
    let mut p0 = DMatrix::from_diagonal(&DVector::from_vec(p0));
    hold_locked_axes(&model, &augmented, &mut p0);
    let setup = FilterSetup::new(model, sensors, opts).map_err(|e| ConfigError::new(src, e.to_string()))?;
    let mut built = Built {
        setup,
        initial: InitialState { x0: DVector::from_vec(x0), p0, q_from_truth: init.q_from_truth, static_window, motion },
        imus,
        markers,
        joint_sensors,
        zero_torque,
        release_s: None,
        release_detect,
        joint_names,
        registration_hold_unexcited_ratio: cfg.registration.hold_unexcited_ratio,
        augmented,
        registration_applied,
        lever_arm_applied,
        base_tilt_applied,
        marker_time_offset_s,
        joint_time_offset_s,
        time_offset_measured_on,
    };
    if let Some(t) = release_s {
        built.set_release_time(t);
    }
    Ok(built)
}

/// The index in the velocity vector of the joint called `name` (`what` names the config key in errors).
fn joint_index(cfg: &Config, model: &Model, what: &str, name: &str) -> Result<usize, ConfigError> {
    model.joint_id(name).map(|j| model.idx_v[j]).map_err(|e| ConfigError::new(&cfg.source, format!("{what}: {e}")))
}

/// The index of the frame called `name` (`what` names the config key in errors).
fn frame_index(cfg: &Config, model: &Model, what: &str, name: &str) -> Result<usize, ConfigError> {
    model.frame_id(name).map_err(|e| ConfigError::new(&cfg.source, format!("{what}: {e}")))
}

/// `(imu name, gyro sensor index, accel sensor index)`, as in [`Built::imus`].
type ImuSensors = (String, Option<usize>, Option<usize>);

/// The `[[imu]]` sections: their gyroscope and accelerometer sensors (pushed onto `sensors`), and
/// `(imu name, gyro sensor index, accel sensor index)` of each.
fn imu_sensors(cfg: &Config, model: &Model, sensors: &mut Vec<SensorSpec>) -> Result<Vec<ImuSensors>, ConfigError> {
    let mut imus = Vec::new();
    for imu in &cfg.imus {
        let frame_name = imu.frame.as_deref().unwrap_or(&imu.name);
        let frame = frame_index(cfg, model, &format!("[[imu]] '{}'", imu.name), frame_name)?;
        let mut gi = None;
        let mut ai = None;
        if imu.gyro {
            gi = Some(sensors.len());
            sensors.push(SensorSpec::new(
                format!("{}.gyro", imu.name),
                SensorKind::Gyroscope { frame },
                cov3(&imu.gyro_covariance, imu.gyro_scale),
            ));
        }
        if imu.accel {
            ai = Some(sensors.len());
            sensors.push(SensorSpec::new(
                format!("{}.accel", imu.name),
                SensorKind::Accelerometer { frame },
                cov3(&imu.accel_covariance, imu.accel_scale),
            ));
        }
        imus.push((imu.name.clone(), gi, ai));
    }
    Ok(imus)
}

/// The `[markers]` section: a marker sensor per marker (pushed onto `sensors`; without `names`, each of
/// `available_markers` that has a frame), and `(marker name, sensor index)` of each.
fn marker_sensors(
    cfg: &Config,
    model: &Model,
    available_markers: Option<&[String]>,
    sensors: &mut Vec<SensorSpec>,
) -> Result<Vec<(String, usize)>, ConfigError> {
    let mut markers = Vec::new();
    if let Some(ms) = &cfg.markers {
        let camera_m_world = match &ms.camera_in_world {
            Some(p) => Se3::from_xyz_rpy(p.xyz, p.rpy).inverse(),
            None => Se3::IDENTITY,
        };
        let names: Vec<String> = match (&ms.names, available_markers) {
            (Some(n), _) => n.clone(),
            (None, Some(av)) => av
                .iter()
                .filter(|m| ms.frames.contains_key(*m) || model.frame_id(&format!("{}{m}", ms.frame_prefix)).is_ok())
                .cloned()
                .collect(),
            (None, None) => Vec::new(),
        };
        for name in names {
            let frame_name = ms.frames.get(&name).cloned().unwrap_or_else(|| format!("{}{name}", ms.frame_prefix));
            let frame = frame_index(cfg, model, &format!("[markers] marker '{name}'"), &frame_name)?;
            markers.push((name.clone(), sensors.len()));
            sensors.push(SensorSpec::new(
                format!("marker.{name}"),
                SensorKind::Marker { frame, camera_m_world },
                cov3(&ms.covariance, ms.scale),
            ));
        }
    }
    Ok(markers)
}

/// What the `[zero-torque]` section adds beside its sensors.
struct ZeroTorque {
    /// Zero-torque sensors and their post-release variances.
    zero_torque: Vec<(usize, f64)>,
    release_detect: Option<ReleaseDetect>,
    release_s: Option<f64>,
}

/// The `[zero-torque]` section: a zero-torque sensor per joint (pushed onto `sensors`), the tightened
/// variances and the release time or rule.
fn zero_torque_sensors(
    cfg: &Config,
    model: &Model,
    joint_names: &[String],
    sensors: &mut Vec<SensorSpec>,
) -> Result<ZeroTorque, ConfigError> {
    let src = &cfg.source;
    let mut zero_torque = Vec::new();
    let mut release_detect = None;
    let mut release_s = None;
    if let Some(zt) = &cfg.zero_torque {
        let joints: Vec<String> = zt.joints.clone().unwrap_or_else(|| joint_names.to_vec());
        let var = match &zt.variance {
            PerJoint::All(v) => vec![*v; joints.len()],
            PerJoint::Each(v) => vec_len(cfg, "[zero-torque] variance", v, joints.len())?,
        };
        let after = match &zt.tighten {
            Some(t) => Some(match &t.variance {
                PerJoint::All(v) => vec![*v; joints.len()],
                PerJoint::Each(v) => vec_len(cfg, "[zero-torque.tighten] variance", v, joints.len())?,
            }),
            None => None,
        };
        if let Some(t) = &zt.tighten {
            release_s = t.from_s;
            release_detect = t.detect.as_ref().map(|d| ReleaseDetect {
                imu: d.imu.clone(),
                axis: d.axis,
                peak_fraction: d.peak_fraction,
            });
            if let Some(d) = &t.detect
                && (d.axis > 2 || !cfg.imus.iter().any(|i| i.name == d.imu))
            {
                {
                    return Err(ConfigError::new(
                        src,
                        format!(
                            "[zero-torque.tighten.detect]: imu '{}' axis {} is not a configured IMU axis (0-2)",
                            d.imu, d.axis
                        ),
                    ));
                }
            }
        }
        for (k, j) in joints.iter().enumerate() {
            let joint = joint_index(cfg, model, "[zero-torque] joints", j)?;
            if let Some(a) = &after {
                zero_torque.push((sensors.len(), a[k]));
            }
            sensors.push(SensorSpec::new(
                format!("zero_torque.{j}"),
                SensorKind::ZeroTorque { joint, from_s: zt.from_s.unwrap_or(f64::NEG_INFINITY) },
                DMatrix::from_element(1, 1, var[k]),
            ));
        }
    }
    Ok(ZeroTorque { zero_torque, release_detect, release_s })
}

/// The `[[encoder]]` and `[[torque-sensor]]` sections: their sensors (pushed onto `sensors`), and
/// `(encoders-file column, sensor index)` of each.
fn joint_sensors(
    cfg: &Config,
    model: &Model,
    sensors: &mut Vec<SensorSpec>,
) -> Result<Vec<(String, usize)>, ConfigError> {
    let src = &cfg.source;
    let mut joint_sensors = Vec::new();
    for e in &cfg.encoders {
        let joint = joint_index(cfg, model, "[[encoder]] joint", &e.joint)?;
        if e.sign.is_some() {
            return Err(ConfigError::new(
                src,
                format!("[[encoder]] '{}': `sign` applies to torque sensors only", e.joint),
            ));
        }
        if !(e.variance > 0.0 && e.variance.is_finite()) {
            return Err(ConfigError::new(src, format!("[[encoder]] '{}': variance must be > 0", e.joint)));
        }
        joint_sensors.push((e.column.clone(), sensors.len()));
        sensors.push(SensorSpec::new(
            format!("encoder.{}", e.joint),
            SensorKind::Encoder { joint },
            DMatrix::from_element(1, 1, e.variance),
        ));
    }
    for e in &cfg.torque_sensors {
        let joint = joint_index(cfg, model, "[[torque-sensor]] joint", &e.joint)?;
        let sign = e.sign.unwrap_or(1.0);
        if !(sign.is_finite() && sign != 0.0 && e.variance > 0.0 && e.variance.is_finite()) {
            return Err(ConfigError::new(
                src,
                format!("[[torque-sensor]] '{}': sign must be non-zero and variance > 0", e.joint),
            ));
        }
        joint_sensors.push((e.column.clone(), sensors.len()));
        sensors.push(SensorSpec::new(
            format!("torque.{}", e.joint),
            SensorKind::TorqueSensor { joint, sign },
            DMatrix::from_element(1, 1, e.variance),
        ));
    }
    Ok(joint_sensors)
}

/// The `[filter]` section as filter options for `n` velocities, checked with the config's own key names.
fn filter_options(cfg: &Config, n: usize) -> Result<FilterOptions, ConfigError> {
    let src = &cfg.source;
    let f = &cfg.filter;
    let bad = |key: &str, why: &str| Err(ConfigError::new(src, format!("[filter] {key}: {why}")));
    if !(f.dt_s > 0.0 && f.dt_s.is_finite()) {
        return bad("dt-s", "must be a positive number of seconds");
    }
    if f.iterations == 0 || f.substeps == 0 || f.threads == 0 {
        return bad("iterations / substeps / threads", "must be at least 1");
    }
    if !(f.jacobian_step > 0.0 && f.jacobian_step < 1e-2) {
        return bad("jacobian-step", "must be in (0, 0.01)");
    }
    if !(f.tolerance >= 0.0) {
        return bad("tolerance", "must be >= 0");
    }
    if !(f.tolerance_sigma >= 0.0 && f.tolerance_sigma.is_finite()) {
        return bad("tolerance-sigma", "must be a number >= 0");
    }
    let mut opts = FilterOptions::new(n, f.dt_s);
    opts.max_iterations = f.iterations;
    opts.tolerance = f.tolerance;
    opts.tolerance_sigma = f.tolerance_sigma;
    opts.line_search = f.line_search;
    opts.substeps = f.substeps;
    opts.threads = f.threads;
    opts.joint_damping = f.joint_damping;
    opts.tau_walk = match f.tau_walk {
        TauWalkName::Step => TauWalk::Step,
        TauWalkName::Continuous => TauWalk::Continuous,
    };
    opts.jacobian_step = f.jacobian_step;
    opts.covariance_update = match f.covariance_update {
        CovarianceUpdateName::Auto => CovarianceUpdate::Auto,
        CovarianceUpdateName::Joseph => CovarianceUpdate::Joseph,
        CovarianceUpdateName::Simple => CovarianceUpdate::Simple,
        CovarianceUpdateName::Symmetric => CovarianceUpdate::Symmetric,
        CovarianceUpdateName::Information => CovarianceUpdate::Information,
    };
    let (process_jacobian, measurement_jacobian) = match f.jacobian {
        None => (f.process_jacobian, f.measurement_jacobian),
        Some(_)
            if f.process_jacobian != ProcessJacobianName::default()
                || f.measurement_jacobian != MeasurementJacobianName::default() =>
        {
            return bad("jacobian", "set either `jacobian` or `process-jacobian` / `measurement-jacobian`, not both");
        }
        Some(JacobianName::Exact) => (ProcessJacobianName::Exact, MeasurementJacobianName::Exact),
        Some(JacobianName::Numeric) => (ProcessJacobianName::Flow, MeasurementJacobianName::Numeric),
    };
    opts.process_jacobian = match process_jacobian {
        ProcessJacobianName::Flow => ProcessJacobian::Flow,
        ProcessJacobianName::Linearised => ProcessJacobian::Linearised,
        ProcessJacobianName::Exact => ProcessJacobian::Exact,
    };
    opts.measurement_jacobian = match measurement_jacobian {
        MeasurementJacobianName::Numeric => MeasurementJacobian::Numeric,
        MeasurementJacobianName::ExactTorque => MeasurementJacobian::ExactTorque,
        MeasurementJacobianName::Exact => MeasurementJacobian::Exact,
    };
    Ok(opts)
}

/// The `[adaptive-noise]` section, `None` without it or when it is not enabled.
fn adaptive_noise(cfg: &Config) -> Result<Option<kinefuse_estimator::AdaptiveNoise>, ConfigError> {
    let src = &cfg.source;
    let Some(a) = cfg.adaptive_noise.as_ref().filter(|a| a.enabled) else { return Ok(None) };
    let kinds = a.sensors.clone().unwrap_or_else(|| vec!["gyro".into(), "accel".into(), "marker".into()]);
    if let Some(k) = kinds.iter().find(|k| !matches!(k.as_str(), "gyro" | "accel" | "marker")) {
        return Err(ConfigError::new(
            src,
            format!("[adaptive-noise] sensors: '{k}' is not one of \"gyro\", \"accel\", \"marker\""),
        ));
    }
    if !(a.window_steps >= 1.0 && a.max_ratio >= 1.0) {
        return Err(ConfigError::new(src, "[adaptive-noise]: window-steps and max-ratio must be >= 1"));
    }
    let all_zero = |p: &PerJoint| match p {
        PerJoint::All(v) => *v == 0.0,
        PerJoint::Each(v) => v.iter().all(|x| *x == 0.0),
    };
    for (on, key, state, noise) in
        [(a.torque, "torque", "tau", &cfg.process_noise.tau), (a.velocity, "velocity", "qd", &cfg.process_noise.qd)]
    {
        if on && all_zero(noise) {
            return Err(ConfigError::new(
                src,
                format!(
                    "[adaptive-noise] {key} = true scales [process-noise] {state}, which is 0 for every joint: give it a \
                     starting value (a joint left at 0 keeps 0)"
                ),
            ));
        }
    }
    Ok(Some(kinefuse_estimator::AdaptiveNoise {
        window_steps: a.window_steps,
        max_ratio: a.max_ratio,
        warmup_steps: a.warmup_steps,
        gyroscopes: kinds.iter().any(|k| k == "gyro"),
        accelerometers: kinds.iter().any(|k| k == "accel"),
        markers: kinds.iter().any(|k| k == "marker"),
        torque: a.torque,
        velocity: a.velocity,
    }))
}

/// The `[integrity]` section, `None` without it.
fn integrity(cfg: &Config) -> Result<Option<kinefuse_estimator::integrity::Integrity>, ConfigError> {
    use kinefuse_estimator::integrity::GateThreshold;
    let src = &cfg.source;
    let Some(i) = &cfg.integrity else { return Ok(None) };
    let g = &i.gate;
    let pick = |kind: &str, p: Option<f64>, d: Option<f64>| -> Result<Option<GateThreshold>, ConfigError> {
        match (p, d) {
            (Some(_), Some(_)) => {
                Err(ConfigError::new(src, format!("[integrity] gate: give {kind} or {kind}-distance, not both")))
            }
            (Some(p), None) if !(p > 0.5 && p < 1.0) => {
                Err(ConfigError::new(src, format!("[integrity] gate.{kind} = {p}: a probability in (0.5, 1)")))
            }
            (None, Some(d)) if !(d > 0.0 && d.is_finite()) => {
                Err(ConfigError::new(src, format!("[integrity] gate.{kind}-distance = {d}: must be > 0")))
            }
            (Some(p), None) => Ok(Some(GateThreshold::Probability(p))),
            (None, Some(d)) => Ok(Some(GateThreshold::Distance(d))),
            (None, None) => Ok(None),
        }
    };
    let markers = pick("marker", g.marker, g.marker_distance)?;
    let imus = pick("imu", g.imu, g.imu_distance)?;
    let joint_sensors = pick("joint", g.joint, g.joint_distance)?;
    let any = markers.is_some() || imus.is_some() || joint_sensors.is_some();
    Ok(Some(kinefuse_estimator::integrity::Integrity {
        gate: any.then_some(kinefuse_estimator::integrity::Gate {
            markers,
            imus,
            joint_sensors,
            after_steps: i.gate_after_steps,
        }),
        clamp_to_limits: i.clamp_to_limits,
        nis_reset: match &i.nis_reset {
            Some(r) if r.window_steps == 0 || !(r.max_mean_nis_per_row > 0.0) => {
                return Err(ConfigError::new(
                    src,
                    "[integrity.nis-reset]: window-steps must be >= 1 and max-mean-nis-per-row > 0",
                ));
            }
            Some(r) => Some(kinefuse_estimator::integrity::NisReset {
                window_steps: r.window_steps,
                max_mean_nis_per_row: r.max_mean_nis_per_row,
            }),
            None => None,
        },
    }))
}

/// The `[process-noise]` section: the variances of `(q, q̇, τ)` for `n` velocities.
fn process_noise(cfg: &Config, n: usize) -> Result<DVector<f64>, ConfigError> {
    let src = &cfg.source;
    let pn = &cfg.process_noise;
    let mut q = per_joint(cfg, "[process-noise] q", &pn.q, n)?;
    q.extend(per_joint(cfg, "[process-noise] qd", &pn.qd, n)?);
    q.extend(per_joint(cfg, "[process-noise] tau", &pn.tau, n)?);
    if q.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(ConfigError::new(src, "[process-noise]: variances must be finite and >= 0"));
    }
    Ok(DVector::from_vec(q))
}

/// The `[initial]` section, before augmentation: state and variances as vectors.
struct Initial {
    x0: Vec<f64>,
    p0: Vec<f64>,
    static_window: Option<(crate::schema::StaticWindowSection, Vec<f64>)>,
    motion: Option<(crate::schema::MotionInitSection, Vec<f64>)>,
}

/// The `[initial]` section for `n` velocities: `(q, q̇, τ)`, their variances, and the static-window or
/// motion rule that gives q0.
fn initial(cfg: &Config, n: usize) -> Result<Initial, ConfigError> {
    let src = &cfg.source;
    let init = &cfg.initial;
    if init.q_from_truth && (init.static_window.is_some() || init.motion.is_some()) {
        return Err(ConfigError::new(
            src,
            "[initial]: q-from-truth excludes [initial.static] and [initial.motion] (q0 comes from one place)",
        ));
    }
    let q0 = match (&init.q_rad, init.q_from_truth || init.static_window.is_some() || init.motion.is_some()) {
        (Some(q), _) => vec_len(cfg, "[initial] q-rad", q, n)?,
        (None, true) => vec![0.0; n],
        (None, false) => {
            return Err(ConfigError::new(
                src,
                "[initial]: give q-rad, set q-from-truth = true, or add an [initial.static] or [initial.motion] section",
            ));
        }
    };
    let static_window = match &init.static_window {
        Some(w) => {
            let sd = per_joint(cfg, "[initial.static] prior-sd-rad", &w.prior_sd_rad, n)?;
            if sd.iter().any(|v| !(*v > 0.0 && v.is_finite()))
                || !(w.gyro_threshold_radps > 0.0 && w.accel_band_mps2 > 0.0 && w.min_duration_s >= 0.0)
                || !(w.force_floor_mps2 >= 0.0)
            {
                return Err(ConfigError::new(
                    src,
                    "[initial.static]: prior-sd-rad, gyro-threshold-radps and accel-band-mps2 must be > 0, \
                     min-duration-s and force-floor-mps2 >= 0",
                ));
            }
            Some((w.clone(), sd))
        }
        None => None,
    };
    let motion = init.motion.as_ref().map(|m| motion_init(cfg, m, n)).transpose()?;
    let qd0 = match &init.qd_radps {
        Some(v) => vec_len(cfg, "[initial] qd-radps", v, n)?,
        None => vec![0.0; n],
    };
    let tau0 = match &init.tau_nm {
        Some(v) => vec_len(cfg, "[initial] tau-nm", v, n)?,
        None => vec![0.0; n],
    };
    let mut x0 = q0;
    x0.extend(qd0);
    x0.extend(tau0);
    let mut p0 = per_joint(cfg, "[initial.p0] q", &init.p0.q, n)?;
    p0.extend(per_joint(cfg, "[initial.p0] qd", &init.p0.qd, n)?);
    p0.extend(per_joint(cfg, "[initial.p0] tau", &init.p0.tau, n)?);
    if p0.iter().any(|v| !(*v > 0.0 && v.is_finite())) {
        return Err(ConfigError::new(src, "[initial.p0]: every variance must be finite and > 0"));
    }
    Ok(Initial { x0, p0, static_window, motion })
}

/// Holds a locked axis of a base-tilt or rotation state: its variance along the axis divided by 10⁴.
fn hold_locked_axes(model: &Model, augmented: &[AugmentedState], p0: &mut DMatrix<f64>) {
    for a in augmented.iter().filter(|a| a.kind == AugmentKind::BaseTilt) {
        if let (Some(axis), Some(t)) = (a.locked_axis, kinefuse_estimator::BaseTilt::axes_for(&model.gravity)) {
            // σ²(I − c cᵀ) + (σ/100)² c cᵀ with c the held direction in the (e_a, e_b) basis.
            let ax = Vec3::from(axis);
            let c = nalgebra::Vector2::new(ax.dot(&t[0]), ax.dot(&t[1]));
            let v = p0[(a.state, a.state)];
            let block = (nalgebra::Matrix2::identity() - c * c.transpose()) * v + c * c.transpose() * (v * 1e-4);
            for i in 0..2 {
                for j in 0..2 {
                    p0[(a.state + i, a.state + j)] = block[(i, j)];
                }
            }
        }
    }
    for a in augmented.iter().filter(|a| a.kind == AugmentKind::Rotation) {
        if let Some(axis) = a.locked_axis {
            // σ²(I − a aᵀ) + (σ/100)² a aᵀ on the rotation block.
            let v = p0[(a.state, a.state)];
            let ax = Vec3::new(axis[0], axis[1], axis[2]);
            let block = (Mat3::identity() - ax * ax.transpose()) * v + ax * ax.transpose() * (v * 1e-4);
            for i in 0..3 {
                for j in 0..3 {
                    p0[(a.state + i, a.state + j)] = block[(i, j)];
                }
            }
        }
    }
}

/// What a registration file applied (or carries) beyond the config.
#[derive(Default)]
struct AppliedRegistration {
    imus: Vec<(String, [f64; 3])>,
    levers: Vec<(String, [f64; 3])>,
    base_tilt: Option<[f64; 3]>,
    time_offset: Option<TimeOffsetEntry>,
}

/// Longest lever-arm correction accepted, m: an IMU further than this from its URDF position is a different
/// mounting (or millimetres by mistake).
const MAX_LEVER_ARM_M: f64 = 0.5;

/// Largest clock offset accepted, s: anything larger is a different recording or a unit mistake (ms).
const MAX_TIME_OFFSET_S: f64 = 1.0;

/// A stream's clock offset: the config's, else the registration file's; both set is an error (which one
/// applies would be a guess).
fn time_offset_of(cfg: &Config, key: &str, config: Option<f64>, file: Option<f64>) -> Result<f64, ConfigError> {
    let file_name =
        || cfg.registration.file.as_ref().map_or_else(String::new, |f| cfg.resolve(f).display().to_string());
    let (v, from) = match (config, file) {
        (Some(_), Some(_)) => {
            return Err(ConfigError::new(
                &cfg.source,
                format!(
                    "[time-offset] {key} is set here and in the [time-offset] table of [registration] file {}; remove one of them",
                    file_name()
                ),
            ));
        }
        (Some(v), None) => (v, format!("[time-offset] {key}")),
        (None, Some(v)) => (v, format!("[registration] file {}: [time-offset] {key}", file_name())),
        (None, None) => return Ok(0.0),
    };
    if !v.is_finite() || v.abs() > MAX_TIME_OFFSET_S {
        return Err(ConfigError::new(
            &cfg.source,
            format!("{from} = {v}: must be finite and at most {MAX_TIME_OFFSET_S} s in magnitude (seconds, not ms)"),
        ));
    }
    Ok(v)
}

/// Reads the `[registration] file` a config names: its resolved path and contents, `None` without one. An
/// unreadable file is an error naming the config, a malformed one an error naming the file.
pub fn read_registration_file(cfg: &Config) -> Result<Option<(std::path::PathBuf, RegistrationFile)>, ConfigError> {
    let Some(rel) = &cfg.registration.file else { return Ok(None) };
    let path = cfg.resolve(rel);
    let text = std::fs::read_to_string(&path).map_err(|e| {
        ConfigError::new(&cfg.source, format!("[registration] file {}: cannot read: {e}", path.display()))
    })?;
    let file = toml::from_str(&text).map_err(|e| ConfigError::new(&path, e.to_string()))?;
    Ok(Some((path, file)))
}

/// Applies `[registration] file` to the IMU frames (and its base tilt to the gravity) of `model`; returns
/// what was applied.
fn apply_registration_file(cfg: &Config, model: &mut Model) -> Result<AppliedRegistration, ConfigError> {
    let Some((path, file)) = read_registration_file(cfg)? else { return Ok(AppliedRegistration::default()) };
    let (mut applied, mut levers) = (Vec::new(), Vec::new());
    for e in &file.imus {
        let Some(imu) = cfg.imus.iter().find(|i| i.name == e.name) else {
            return Err(ConfigError::new(
                &path,
                format!("[[imu]] '{}': not an IMU of {} (its [[imu]] names: {})", e.name, cfg.source.display(), {
                    let names: Vec<&str> = cfg.imus.iter().map(|i| i.name.as_str()).collect();
                    names.join(", ")
                }),
            ));
        };
        if e.rotation_vector_rad.iter().any(|v| !v.is_finite()) {
            return Err(ConfigError::new(&path, format!("[[imu]] '{}': rotation-vector-rad must be finite", e.name)));
        }
        let frame_name = imu.frame.as_deref().unwrap_or(&imu.name);
        let frame = model
            .frame_id(frame_name)
            .map_err(|err| ConfigError::new(&path, format!("[[imu]] '{}': {err}", e.name)))?;
        if let Some(l) = e.lever_arm_m.filter(|l| *l != [0.0; 3]) {
            if l.iter().any(|v| !v.is_finite()) || Vec3::from(l).norm() > MAX_LEVER_ARM_M {
                return Err(ConfigError::new(
                    &path,
                    format!(
                        "[[imu]] '{}': lever-arm-m must be finite and at most {MAX_LEVER_ARM_M} m long (metres, not mm)",
                        e.name
                    ),
                ));
            }
            // In the URDF's IMU axes: move the origin before the rotation correction turns the axes.
            let p = &mut model.frames[frame].placement;
            p.translation += p.rotation * Vec3::from(l);
            levers.push((e.name.clone(), l));
        }
        let d = e.rotation_vector_rad;
        let r = &mut model.frames[frame].placement.rotation;
        *r *= exp_so3(&Vec3::new(d[0], d[1], d[2]));
        applied.push((e.name.clone(), d));
    }
    let tilt = match &file.base_tilt {
        None => None,
        Some(t) => {
            let rho = Vec3::new(t.rotation_vector_rad[0], t.rotation_vector_rad[1], t.rotation_vector_rad[2]);
            if rho.iter().any(|v| !v.is_finite()) || rho.norm() > 0.5 {
                return Err(ConfigError::new(
                    &path,
                    "[base-tilt] rotation-vector-rad must be finite and below 0.5 rad (a tilt, not a new vertical)",
                ));
            }
            model.gravity = exp_so3(&rho) * model.gravity;
            Some(t.rotation_vector_rad)
        }
    };
    Ok(AppliedRegistration { imus: applied, levers, base_tilt: tilt, time_offset: file.time_offset })
}

/// Adds the augmented states the config asks for (per IMU in config order: rotation, gyro bias, accel
/// bias, lever arm; then the base tilt) to the sensors, the process noise and the initial state.
fn augment(
    cfg: &Config,
    imus: &[(String, Option<usize>, Option<usize>)],
    sensors: &mut [SensorSpec],
    opts: &mut FilterOptions,
    x0: &mut Vec<f64>,
    p0: &mut Vec<f64>,
) -> Result<Vec<AugmentedState>, ConfigError> {
    let src = &cfg.source;
    let check_names = |what: &str, names: &Option<Vec<String>>| -> Result<(), ConfigError> {
        for n in names.iter().flatten() {
            if !imus.iter().any(|(i, _, _)| i == n) {
                return Err(ConfigError::new(src, format!("{what} imus: '{n}' is not an [[imu]] name")));
            }
        }
        Ok(())
    };
    let reg = &cfg.registration;
    check_names("[registration]", &reg.imus)?;
    let rot_sd = reg.sigma0_deg.unwrap_or(10.0).to_radians();
    let rot_rw = reg.random_walk_deg.to_radians();
    if !(rot_sd > 0.0 && rot_sd.is_finite() && rot_rw >= 0.0 && rot_rw.is_finite()) {
        return Err(ConfigError::new(src, "[registration]: sigma0-deg must be > 0 and random-walk-deg >= 0"));
    }
    let gb = cfg.gyro_bias.as_ref().filter(|b| b.estimate);
    let ab = cfg.accel_bias.as_ref().filter(|b| b.estimate);
    let la = cfg.lever_arm.as_ref().filter(|l| l.estimate);
    if let Some(l) = la {
        check_names("[lever-arm]", &l.imus)?;
        if !(l.sigma0_m > 0.0 && l.sigma0_m.is_finite() && l.random_walk_m >= 0.0 && l.random_walk_m.is_finite()) {
            return Err(ConfigError::new(src, "[lever-arm]: sigma0-m must be > 0 and random-walk-m >= 0"));
        }
    }
    if let Some(b) = gb {
        check_names("[gyro-bias]", &b.imus)?;
        if !(b.sigma0_degps > 0.0 && b.sigma0_degps.is_finite() && b.random_walk_degps >= 0.0) {
            return Err(ConfigError::new(src, "[gyro-bias]: sigma0-degps must be > 0 and random-walk-degps >= 0"));
        }
    }
    if let Some(b) = ab {
        check_names("[accel-bias]", &b.imus)?;
        if !(b.sigma0_mps2 > 0.0 && b.sigma0_mps2.is_finite() && b.random_walk_mps2 >= 0.0) {
            return Err(ConfigError::new(src, "[accel-bias]: sigma0-mps2 must be > 0 and random-walk-mps2 >= 0"));
        }
    }
    let picks = |names: &Option<Vec<String>>, imu: &str| names.as_ref().is_none_or(|v| v.iter().any(|n| n == imu));
    let mut out = Vec::new();
    let mut noise: Vec<f64> = opts.process_noise.iter().copied().collect();
    let mut push = |imu: &str, kind: AugmentKind, sd0: f64, rw: f64, x0: &mut Vec<f64>, p0: &mut Vec<f64>| {
        let state = x0.len();
        x0.extend([0.0; 3]);
        p0.extend([sd0 * sd0; 3]);
        noise.extend([rw * rw; 3]);
        out.push(AugmentedState { imu: imu.to_string(), kind, state, locked_axis: None });
        state
    };
    for (name, gi, ai) in imus {
        if reg.estimate && picks(&reg.imus, name) && (gi.is_some() || ai.is_some()) {
            let st = push(name, AugmentKind::Rotation, rot_sd, rot_rw, x0, p0);
            for i in [gi, ai].into_iter().flatten() {
                sensors[*i].rotation_state = Some(st);
            }
        }
        if let (Some(b), Some(i)) = (gb, gi)
            && picks(&b.imus, name)
        {
            let st = push(
                name,
                AugmentKind::GyroBias,
                b.sigma0_degps.to_radians(),
                b.random_walk_degps.to_radians(),
                x0,
                p0,
            );
            sensors[*i].bias_state = Some(st);
        }
        if let (Some(b), Some(i)) = (ab, ai)
            && picks(&b.imus, name)
        {
            let st = push(name, AugmentKind::AccelBias, b.sigma0_mps2, b.random_walk_mps2, x0, p0);
            sensors[*i].bias_state = Some(st);
        }
        if let Some(l) = la
            && ai.is_none()
            && l.imus.as_ref().is_some_and(|v| v.iter().any(|n| n == name))
        {
            return Err(ConfigError::new(
                src,
                format!("[lever-arm] imus: '{name}' has no accelerometer (a lever arm moves only the specific force)"),
            ));
        }
        if let (Some(l), Some(i)) = (la, ai)
            && picks(&l.imus, name)
        {
            let st = push(name, AugmentKind::LeverArm, l.sigma0_m, l.random_walk_m, x0, p0);
            sensors[*i].lever_state = Some(st);
        }
    }
    if let Some(t) = cfg.base_tilt.as_ref().filter(|t| t.estimate) {
        let (sd, rw) = (t.sigma0_deg.to_radians(), t.random_walk_deg.to_radians());
        if !(sd > 0.0 && sd.is_finite() && rw >= 0.0 && rw.is_finite()) {
            return Err(ConfigError::new(src, "[base-tilt]: sigma0-deg must be > 0 and random-walk-deg >= 0"));
        }
        let state = x0.len();
        x0.extend([0.0; 2]);
        p0.extend([sd * sd; 2]);
        noise.extend([rw * rw; 2]);
        opts.base_tilt_state = Some(state);
        out.push(AugmentedState { imu: "base".into(), kind: AugmentKind::BaseTilt, state, locked_axis: None });
    }
    opts.process_noise = DVector::from_vec(noise);
    Ok(out)
}

/// A revolute joint on the world body with a horizontal axis `a` (within 5°): gravity in every link frame
/// depends on its angle minus the tilt about `a`, so with IMUs alone the two trade off exactly. The tilt
/// about `a` is held (a vertical such joint is the yaw gauge instead, held through its angle at the
/// static start, see `kinefuse_init::static_window`). Only the first such joint is used. Markers (absolute
/// positions) or an encoder on the joint observe the angle itself; then nothing is held.
fn lock_tilt_about_horizontal_root_joints(model: &Model, sensors: &[SensorSpec], augmented: &mut [AugmentedState]) {
    let Some(tilt) = augmented.iter_mut().find(|a| a.kind == AugmentKind::BaseTilt) else { return };
    let g = model.gravity.norm();
    if g <= 0.0 {
        return;
    }
    let up = -model.gravity / g;
    for j in (1..model.njoints()).filter(|&j| model.parents[j] == 0) {
        if let kinefuse_model::JointModel::Revolute { axis, .. } = &model.joints[j] {
            let a = model.joint_placements[j].rotation * axis;
            let observed = kinefuse_estimator::BaseTilt::angle_observed_directly(sensors, model.idx_v[j]);
            if !observed && a.dot(&up).abs() < 5f64.to_radians().sin() {
                let h = (a - up * a.dot(&up)).normalize();
                tilt.locked_axis = Some([h.x, h.y, h.z]);
                return;
            }
        }
    }
}

/// Marks the rotation blocks whose IMU sits on a link with no instrumented (IMU or marker) descendant and no
/// encoder on its own joint: the
/// component of δ about that link's revolute joint axis is then indistinguishable from the joint angle
/// except through the IMU's lever arm, so it is held (see [`AugmentedState::locked_axis`]).
fn lock_unobservable_axes(model: &Model, sensors: &[SensorSpec], augmented: &mut [AugmentedState]) {
    let frame_of = |s: &SensorSpec| match s.kind {
        SensorKind::Gyroscope { frame } | SensorKind::Accelerometer { frame } | SensorKind::Marker { frame, .. } => {
            Some(frame)
        }
        _ => None,
    };
    for a in augmented.iter_mut().filter(|a| a.kind == AugmentKind::Rotation) {
        let Some(spec) = sensors.iter().find(|s| s.rotation_state == Some(a.state)) else { continue };
        let Some(f) = frame_of(spec) else { continue };
        let j = model.frames[f].parent_joint;
        let joint_axis = match model.joints.get(j) {
            Some(kinefuse_model::JointModel::Revolute { axis, .. }) => *axis,
            _ => continue,
        };
        let observed_distally = sensors.iter().any(|s| {
            // An encoder on the joint itself measures the angle: the axis component is then observable.
            if matches!(s.kind, SensorKind::Encoder { joint } if model.idx_v.get(j) == Some(&joint)) {
                return true;
            }
            let Some(g) = frame_of(s) else { return false };
            let jg = model.frames[g].parent_joint;
            let marker = matches!(s.kind, SensorKind::Marker { .. });
            model.supports.get(jg).is_some_and(|sup| sup.contains(&j)) && (jg != j || marker)
        });
        if !observed_distally {
            let axis_imu = model.frames[f].placement.rotation.transpose() * joint_axis;
            a.locked_axis = Some([axis_imu.x, axis_imu.y, axis_imu.z]);
        }
    }
}

/// `[initial.motion]` checked, with its per-joint prior standard deviations.
fn motion_init(
    cfg: &Config,
    m: &crate::schema::MotionInitSection,
    n: usize,
) -> Result<(crate::schema::MotionInitSection, Vec<f64>), ConfigError> {
    let sd = per_joint(cfg, "[initial.motion] prior-sd-rad", &m.prior_sd_rad, n)?;
    let ok = sd.iter().all(|v| *v > 0.0 && v.is_finite())
        && m.window_s > 0.0
        && m.window_s.is_finite()
        && m.quasi_static_s >= 0.0
        && m.quasi_static_s.is_finite()
        && m.passes >= 1
        && m.iterations.is_none_or(|i| i >= 1)
        && m.covariance_inflation >= 1.0
        && m.covariance_inflation.is_finite();
    if !ok {
        return Err(ConfigError::new(
            &cfg.source,
            "[initial.motion]: prior-sd-rad and window-s must be > 0, quasi-static-s >= 0, passes and \
             iterations >= 1, covariance-inflation >= 1",
        ));
    }
    Ok((m.clone(), sd))
}
