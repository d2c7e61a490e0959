//! The TOML schema. Field docs are the reference; `docs/config.md` shows them with examples.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// A whole estimator config.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Config {
    /// Free text shown in summaries.
    #[serde(default)]
    pub description: String,
    /// The multibody model.
    pub model: ModelSection,
    /// Default input files (command-line flags override them).
    #[serde(default)]
    pub data: DataSection,
    /// Filter options.
    pub filter: FilterSection,
    /// Initial state and covariance.
    pub initial: InitialSection,
    /// Process noise per nominal step.
    #[serde(default)]
    pub process_noise: BlockScalars,
    /// IMUs (`[[imu]]`).
    #[serde(default, rename = "imu")]
    pub imus: Vec<ImuSection>,
    /// Optical markers.
    #[serde(default)]
    pub markers: Option<MarkerSection>,
    /// Virtual zero-torque measurements.
    #[serde(default)]
    pub zero_torque: Option<ZeroTorqueSection>,
    /// Joint encoders (`[[encoder]]`), read from the encoders file.
    #[serde(default, rename = "encoder")]
    pub encoders: Vec<JointSensorSection>,
    /// Joint torque sensors (`[[torque-sensor]]`), read from the encoders file.
    #[serde(default, rename = "torque-sensor")]
    pub torque_sensors: Vec<JointSensorSection>,
    /// How reference (truth) files map onto the state.
    #[serde(default)]
    pub truth: TruthSection,
    /// IMU-to-segment registration: corrections to apply, and whether to estimate them.
    #[serde(default)]
    pub registration: RegistrationSection,
    /// Gyroscope biases as slowly varying states.
    #[serde(default)]
    pub gyro_bias: Option<GyroBiasSection>,
    /// Accelerometer biases as slowly varying states.
    #[serde(default)]
    pub accel_bias: Option<AccelBiasSection>,
    /// Accelerometer lever-arm (position) corrections as states.
    #[serde(default)]
    pub lever_arm: Option<LeverArmSection>,
    /// Gravity-direction (base tilt) states.
    #[serde(default)]
    pub base_tilt: Option<BaseTiltSection>,
    /// Measurement-noise adaptation from the innovations.
    #[serde(default)]
    pub adaptive_noise: Option<AdaptiveNoiseSection>,
    /// Innovation gating and divergence checks.
    #[serde(default)]
    pub integrity: Option<IntegritySection>,
    /// Constant clock offsets of the marker and joint-sensor streams relative to the IMU clock.
    #[serde(default)]
    pub time_offset: TimeOffsetSection,
    /// The file this config was read from (set by the loader).
    #[serde(skip)]
    pub source: PathBuf,
    /// Folder relative paths resolve against (set by the loader).
    #[serde(skip)]
    pub base_dir: PathBuf,
}

impl Config {
    /// Resolves a path written in this config.
    #[must_use]
    pub fn resolve(&self, p: &Path) -> PathBuf {
        if p.is_absolute() { p.to_path_buf() } else { self.base_dir.join(p) }
    }
}

/// `[model]`: exactly one of `urdf` and `osim`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct ModelSection {
    /// URDF file.
    pub urdf: Option<PathBuf>,
    /// OpenSim 4 model (`.osim`), read directly (`kinefuse_model::load_osim`: the supported subset is
    /// documented there). Its coordinates are the joints.
    pub osim: Option<PathBuf>,
    /// Gravity in the world frame, m/s². Default: a URDF cannot store it, so `[0, 0, -9.81]` (ROS, Z up);
    /// an `.osim` model's own `<gravity>`.
    pub gravity_mps2: Option<[f64; 3]>,
    /// Joints to estimate, in model order (default: every movable joint). The others are locked.
    pub joints: Option<Vec<String>>,
    /// Positions of locked joints, rad or m (default 0 for each locked joint).
    #[serde(default)]
    pub locked: BTreeMap<String, f64>,
}

/// Where `[model]` reads the multibody model from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ModelFormat {
    /// `urdf = "…"`.
    Urdf,
    /// `osim = "…"`.
    Osim,
}

impl ModelFormat {
    /// The config key (`urdf` or `osim`).
    #[must_use]
    pub fn key(self) -> &'static str {
        match self {
            ModelFormat::Urdf => "urdf",
            ModelFormat::Osim => "osim",
        }
    }
}

impl ModelSection {
    /// The model file and its format, or the message for a section that gives both or neither.
    pub fn file(&self) -> Result<(ModelFormat, &Path), String> {
        match (&self.urdf, &self.osim) {
            (Some(u), None) => Ok((ModelFormat::Urdf, u)),
            (None, Some(o)) => Ok((ModelFormat::Osim, o)),
            (Some(_), Some(_)) => Err("[model]: give exactly one of `urdf` and `osim` (both are given)".to_string()),
            (None, None) => Err("[model]: give the model file, `urdf = \"…\"` or `osim = \"…\"`".to_string()),
        }
    }
}

/// `[data]`: default inputs.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct DataSection {
    /// Wide IMU CSV (`time_s, <imu>_gx … <imu>_az`).
    pub imu: Option<PathBuf>,
    /// OpenSense gyroscope table (`imu_gyro.sto`), used with `imu-accel-sto` instead of `imu`.
    pub imu_gyro_sto: Option<PathBuf>,
    /// OpenSense accelerometer table (`imu_accel.sto`).
    pub imu_accel_sto: Option<PathBuf>,
    /// Marker trajectories (TRC, metres or millimetres, in the model world frame unless
    /// `[markers] camera-in-world` is given).
    pub markers: Option<PathBuf>,
    /// Encoder / joint-torque CSV (`time_s` + columns named in `[[encoder]]` / `[[torque-sensor]]`).
    pub encoders: Option<PathBuf>,
    /// Reference files (`.mot`/`.sto`/`.csv`) for RMSD and `--init-from-truth`.
    #[serde(default)]
    pub truth: Vec<PathBuf>,
}

/// `[filter]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct FilterSection {
    /// Nominal sample period, s (the IMU period).
    pub dt_s: f64,
    /// First measurement time used, s (default: the first sample).
    pub start_s: Option<f64>,
    /// Last measurement time used, s (default: the last sample).
    pub end_s: Option<f64>,
    /// Maximum Gauss–Newton iterations per update.
    #[serde(default = "two")]
    pub iterations: usize,
    /// Relative step below which iterating stops (0: always run `iterations`).
    #[serde(default)]
    pub tolerance: f64,
    /// Step in prior standard deviations (largest component) below which iterating stops (0: off).
    #[serde(default)]
    pub tolerance_sigma: f64,
    /// Step control of the Gauss–Newton iterations (backtracking on the step's MAP cost; default false).
    #[serde(default)]
    pub line_search: bool,
    /// RK4 sub-steps per prediction.
    #[serde(default = "one")]
    pub substeps: usize,
    /// Threads for Jacobian columns (1 = sequential).
    #[serde(default = "one")]
    pub threads: usize,
    /// `auto` (default: `symmetric` up to 2 rows per state, `information` above), `joseph`, `simple`
    /// (`(I − KH) P̌`, as the published code), `symmetric` (`P̌ − WᵀW`) or `information`
    /// (`(P̌⁻¹ + HᵀR⁻¹H)⁻¹`).
    #[serde(default)]
    pub covariance_update: CovarianceUpdateName,
    /// Process Jacobian: `exact` (analytic, through the RK4 stages; default), `flow` (central differences
    /// of the RK4 step) or `linearised` (central differences of the dynamics, then RK4 on the
    /// linearisation: the paper's expm(J dt)).
    #[serde(default)]
    pub process_jacobian: ProcessJacobianName,
    /// Measurement Jacobian: `exact` (analytic; default), `numeric` (central differences everywhere) or
    /// `exact-torque` (τ columns exactly, the others numeric).
    #[serde(default)]
    pub measurement_jacobian: MeasurementJacobianName,
    /// Both Jacobians: `exact` (analytic derivatives) or `numeric` (central differences). Cannot be
    /// combined with `process-jacobian` / `measurement-jacobian`.
    pub jacobian: Option<JacobianName>,
    /// Apply URDF `<dynamics damping>` in the process model.
    #[serde(default)]
    pub joint_damping: bool,
    /// The τ random walk within a sample: `step` (held between samples, a jump at each: the paper's
    /// model; default) or `continuous` (a Wiener process inside the sample too, so the process noise
    /// correlates q, q̇ and τ through the dynamics).
    #[serde(default)]
    pub tau_walk: TauWalkName,
    /// Relative central-difference step.
    #[serde(default = "default_jac_step")]
    pub jacobian_step: f64,
    /// Measurements from other streams (markers, encoders) within this many seconds of an IMU sample are
    /// fused at that sample's time; farther ones get their own step. Default: half of `dt-s`.
    pub association_window_s: Option<f64>,
}

fn two() -> usize {
    2
}
fn one() -> usize {
    1
}
fn default_jac_step() -> f64 {
    6e-6
}

/// `[filter] tau-walk`.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum TauWalkName {
    /// τ held within the sample.
    #[default]
    Step,
    /// τ a Wiener process within the sample.
    Continuous,
}

/// Covariance update form.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum CovarianceUpdateName {
    /// `symmetric` or `information`, whichever is cheaper at the step's row count.
    #[default]
    Auto,
    /// Joseph form.
    Joseph,
    /// `(I − KH) P̌`.
    Simple,
    /// `P̌ − WᵀW`, `W = L⁻¹ H P̌`.
    Symmetric,
    /// `(P̌⁻¹ + HᵀR⁻¹H)⁻¹`.
    Information,
}

/// Process Jacobian form.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ProcessJacobianName {
    /// Central differences of the RK4 step.
    Flow,
    /// RK4 on the linearised dynamics.
    Linearised,
    /// Chain rule through the RK4 stages with analytic dynamics derivatives (default).
    #[default]
    Exact,
}

/// Measurement Jacobian form.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum MeasurementJacobianName {
    /// Central differences in every column.
    Numeric,
    /// Exact τ columns.
    ExactTorque,
    /// Every joint-state column from analytic derivatives (default).
    #[default]
    Exact,
}

/// Both Jacobians at once (`jacobian = …`).
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum JacobianName {
    /// Analytic derivatives for `G` and `H` (`process-jacobian = "exact"`, `measurement-jacobian = "exact"`).
    Exact,
    /// Central differences for both (`"flow"`, `"numeric"`): the reference path.
    Numeric,
}

/// One value for every joint, or one per joint (in model joint order).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum PerJoint {
    /// Same for every joint.
    All(f64),
    /// Per joint.
    Each(Vec<f64>),
}

impl Default for PerJoint {
    fn default() -> Self {
        PerJoint::All(0.0)
    }
}

/// Per-block values for the state `(q, q̇, τ)`.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct BlockScalars {
    /// Joint angles block (rad², or rad for a state).
    #[serde(default)]
    pub q: PerJoint,
    /// Joint speeds block.
    #[serde(default)]
    pub qd: PerJoint,
    /// Joint torques block.
    #[serde(default)]
    pub tau: PerJoint,
}

/// `[initial]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct InitialSection {
    /// Initial joint angles, rad (required unless `q-from-truth`).
    pub q_rad: Option<Vec<f64>>,
    /// Initial joint speeds, rad/s (default 0).
    pub qd_radps: Option<Vec<f64>>,
    /// Initial joint torques, N m (default 0).
    pub tau_nm: Option<Vec<f64>>,
    /// Take q0 from the first reference sample, as the paper did for the KUKA.
    #[serde(default)]
    pub q_from_truth: bool,
    /// Take q0 from a static window at the start of the IMU data (no reference needed): the joint angles
    /// that explain the accelerometers' gravity readings; `q-rad` (default 0) is the prior, and the joints
    /// gravity cannot observe keep it.
    #[serde(default, rename = "static")]
    pub static_window: Option<StaticWindowSection>,
    /// Take q0 from the first seconds of motion (no reference, no rest needed): the filter from a wide prior
    /// around `q-rad`, smoothed back to the start. With `[initial.static]` too, the static window is tried
    /// first and this is the fallback when the trial does not start at rest.
    #[serde(default)]
    pub motion: Option<MotionInitSection>,
    /// Diagonal of P0 per block.
    pub p0: BlockScalars,
}

/// A 3×3 covariance: a variance (× identity), a diagonal, or a full symmetric matrix.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Cov3 {
    /// `σ² I`.
    Scalar(f64),
    /// Diagonal.
    Diagonal([f64; 3]),
    /// Full, row-major.
    Full([[f64; 3]; 3]),
}

/// `[[imu]]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct ImuSection {
    /// Name in the data (column prefix in imu.csv, label in .sto).
    pub name: String,
    /// URDF frame of the sensor (default: `name`).
    pub frame: Option<String>,
    /// Use the gyroscope.
    #[serde(default = "yes")]
    pub gyro: bool,
    /// Use the accelerometer.
    #[serde(default = "yes")]
    pub accel: bool,
    /// Gyroscope noise covariance, (rad/s)².
    pub gyro_covariance: Cov3,
    /// Accelerometer noise covariance, (m/s²)².
    pub accel_covariance: Cov3,
    /// Factor on the gyroscope covariance (the paper's R scale).
    #[serde(default = "unit")]
    pub gyro_scale: f64,
    /// Factor on the accelerometer covariance.
    #[serde(default = "unit")]
    pub accel_scale: f64,
}

fn yes() -> bool {
    true
}
fn unit() -> f64 {
    1.0
}

/// A pose `xyz` (m) + URDF `rpy` (rad).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct Pose {
    /// Translation, m.
    pub xyz: [f64; 3],
    /// Roll, pitch, yaw (fixed axes), rad.
    #[serde(default)]
    pub rpy: [f64; 3],
}

/// `[markers]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct MarkerSection {
    /// Markers to use (default: every marker of the data with a frame `<frame-prefix><name>` in the model).
    pub names: Option<Vec<String>>,
    /// Prefix of marker frames in the URDF.
    #[serde(default = "marker_prefix")]
    pub frame_prefix: String,
    /// Explicit marker → frame pairs (override the prefix rule).
    #[serde(default)]
    pub frames: BTreeMap<String, String>,
    /// Position noise covariance, m².
    pub covariance: Cov3,
    /// Factor on the covariance.
    #[serde(default = "unit")]
    pub scale: f64,
    /// Pose of the camera frame the data is in, expressed in the model world (`world_M_camera`).
    pub camera_in_world: Option<Pose>,
}

fn marker_prefix() -> String {
    "marker_".to_string()
}

/// `[zero-torque]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct ZeroTorqueSection {
    /// Joints with a zero-torque prior (default: all).
    pub joints: Option<Vec<String>>,
    /// Variance of the virtual measurement, (N m)².
    pub variance: PerJoint,
    /// Apply only from this time on, s (default: always).
    pub from_s: Option<f64>,
    /// Tighter variance after a release (the pendulum's 0T variant).
    pub tighten: Option<TightenSection>,
}

/// `[zero-torque.tighten]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct TightenSection {
    /// Variance after the release, (N m)².
    pub variance: PerJoint,
    /// Release time, s (or detect it, or pass `--zero-torque-from`).
    pub from_s: Option<f64>,
    /// Detect the release from an accelerometer signal.
    pub detect: Option<DetectSection>,
}

/// `[zero-torque.tighten.detect]`: the published script's rule — the first zero crossing of an
/// accelerometer axis after its first sample above `peak-fraction` × its maximum.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct DetectSection {
    /// IMU name.
    pub imu: String,
    /// Accelerometer axis: 0, 1, 2 = x, y, z.
    pub axis: usize,
    /// Threshold as a fraction of the maximum.
    #[serde(default = "peak_fraction")]
    pub peak_fraction: f64,
}

fn peak_fraction() -> f64 {
    0.75
}

/// `[[encoder]]` / `[[torque-sensor]]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct JointSensorSection {
    /// Model joint.
    pub joint: String,
    /// Column in the encoders file.
    pub column: String,
    /// Noise variance (rad² or (N m)²).
    pub variance: f64,
    /// Torque sensors only: reading = sign × model torque (the KUKA reports −τ: −1). Default 1.
    pub sign: Option<f64>,
}

/// `[truth]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct TruthSection {
    /// Joint → column of the reference angle (default: the joint's name).
    #[serde(default)]
    pub q_columns: BTreeMap<String, String>,
    /// Joint → column of the reference torque (default: `<joint>_moment`, then `<joint>_force`).
    #[serde(default)]
    pub tau_columns: BTreeMap<String, String>,
    /// Model torque = sign × reference column (the KUKA's torque sensors: −1).
    #[serde(default = "unit")]
    pub tau_sign: f64,
    /// Added to the reference files' time column to put them on the IMU clock, s (`t_imu = t_ref +
    /// time-offset-s`). Scoring only: the filter never reads the reference.
    #[serde(default)]
    pub time_offset_s: f64,
    /// The clock the reference was stamped with, so that it takes that stream's `[time-offset]`:
    /// `"markers"` for a marker-IK reference, `"joints"` for encoders, `"imu"` (default) for none.
    /// Exclusive with a non-zero `time-offset-s`.
    #[serde(default)]
    pub clock: TruthClock,
}

impl Default for TruthSection {
    fn default() -> Self {
        Self {
            q_columns: BTreeMap::new(),
            tau_columns: BTreeMap::new(),
            tau_sign: 1.0,
            time_offset_s: 0.0,
            clock: TruthClock::Imu,
        }
    }
}

/// `[truth] clock`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TruthClock {
    /// The IMU clock (no shift).
    #[default]
    Imu,
    /// The mocap clock: shifted by `[time-offset] markers-s`.
    Markers,
    /// The joint sensors' clock: shifted by `[time-offset] joints-s`.
    Joints,
}

/// `[time-offset]`: a constant offset of a secondary stream's clock relative to the IMU clock, which
/// drives the filter. Each value is *added* to that stream's timestamps (`t_imu = t_stream + offset`), so it
/// is positive when the IMU stamps an event later than the other stream does. `kinefuse calibrate`
/// estimates them; a registration file's `[time-offset]` is used when the config leaves one out.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct TimeOffsetSection {
    /// Marker frames, s.
    pub markers_s: Option<f64>,
    /// Encoder and torque-sensor rows (the encoders file or the joint-state topic), s.
    pub joints_s: Option<f64>,
}

/// `[registration]`: the rotation of each IMU relative to its segment. The URDF frame is the a-priori
/// registration; `file` applies corrections (written by `kinefuse calibrate`), and `estimate = true` adds a
/// rotation-correction state δ per IMU (`R_segment_imu = R_model · Exp(δ)`) that the filter refines online.
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RegistrationSection {
    /// Corrections to apply to the IMU frames (a `registration.toml`), relative to this config.
    pub file: Option<PathBuf>,
    /// Estimate a rotation correction per IMU as augmented states.
    #[serde(default)]
    pub estimate: bool,
    /// IMUs whose registration is estimated (default: every `[[imu]]`).
    pub imus: Option<Vec<String>>,
    /// Prior standard deviation of each correction component, degrees (default 10).
    pub sigma0_deg: Option<f64>,
    /// Random-walk standard deviation per nominal step, degrees (default 0: a constant).
    #[serde(default)]
    pub random_walk_deg: f64,
    /// Hold the correction about the joint axis of IMUs whose link has no instrumented descendant (an
    /// angle offset of the last joint and a mounting rotation about its axis differ only through the lever
    /// arm). Default true.
    pub lock_unobservable_axis: Option<bool>,
    /// Hold each IMU's mounting rotation about the direction its gyroscope barely sees turning (the RMS
    /// angular velocity perpendicular to it below this fraction of the largest, over the whole recording;
    /// e.g. 0.1). Offline only (`kinefuse estimate`, `calibrate`). Default: off.
    pub hold_unexcited_ratio: Option<f64>,
}

/// `[gyro-bias]`: an additive bias per gyroscope, `reading = ω + b`, as a random walk.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct GyroBiasSection {
    /// Estimate it (default true when the section is present).
    #[serde(default = "yes")]
    pub estimate: bool,
    /// IMUs with a bias state (default: every `[[imu]]` with a gyroscope).
    pub imus: Option<Vec<String>>,
    /// Prior standard deviation per axis, °/s (default 2).
    #[serde(default = "two_f")]
    pub sigma0_degps: f64,
    /// Random-walk standard deviation per nominal step, °/s (default 1e-4).
    #[serde(default = "small_rw")]
    pub random_walk_degps: f64,
}

/// `[base-tilt]`: the direction of gravity in the model's world frame as two augmented states (a robot
/// base that is not level): `g = Exp(θ_a e_a + θ_b e_b) g_model`, `e_a`, `e_b` the two world axes most
/// perpendicular to gravity (X and Z for `gravity-mps2 = [0, -9.81, 0]`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct BaseTiltSection {
    /// Estimate it (default true when the section is present).
    #[serde(default = "yes")]
    pub estimate: bool,
    /// Prior standard deviation per axis, degrees (default 2).
    #[serde(default = "two_f")]
    pub sigma0_deg: f64,
    /// Random-walk standard deviation per nominal step, degrees (default 0: a constant).
    #[serde(default)]
    pub random_walk_deg: f64,
}

/// `[accel-bias]`: an additive bias per accelerometer, `reading = f + b`, as a random walk.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct AccelBiasSection {
    /// Estimate it (default true when the section is present).
    #[serde(default = "yes")]
    pub estimate: bool,
    /// IMUs with a bias state (default: every `[[imu]]` with an accelerometer).
    pub imus: Option<Vec<String>>,
    /// Prior standard deviation per axis, m/s² (default 0.1).
    #[serde(default = "tenth")]
    pub sigma0_mps2: f64,
    /// Random-walk standard deviation per nominal step, m/s² (default 1e-5).
    #[serde(default = "tiny_rw")]
    pub random_walk_mps2: f64,
}

/// `[lever-arm]`: a position correction δp (m) of each accelerometer on its segment, in the model's IMU
/// frame axes, as 3 augmented states: the specific force is read at the model's IMU origin moved by δp.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct LeverArmSection {
    /// Estimate it (default true when the section is present).
    #[serde(default = "yes")]
    pub estimate: bool,
    /// IMUs with a lever-arm state (default: every `[[imu]]` with an accelerometer).
    pub imus: Option<Vec<String>>,
    /// Prior standard deviation per axis, m (default 0.02).
    #[serde(default = "two_cm")]
    pub sigma0_m: f64,
    /// Random-walk standard deviation per nominal step, m (default 0: a constant).
    #[serde(default)]
    pub random_walk_m: f64,
}

fn two_cm() -> f64 {
    0.02
}

/// `[adaptive-noise]`: per-axis scale factors on the measurement covariances, estimated from the
/// innovations by covariance matching with exponential forgetting, and bounded.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct AdaptiveNoiseSection {
    /// Adapt (default true when the section is present).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Memory of the estimate in steps (forgetting factor 1 − 1/window; default 200).
    #[serde(default = "adapt_window")]
    pub window_steps: f64,
    /// Scale factors stay within [1/max-ratio, max-ratio] of the configured covariance (default 100).
    #[serde(default = "adapt_ratio")]
    pub max_ratio: f64,
    /// Steps before the scales start to move (default 50).
    #[serde(default = "adapt_warmup")]
    pub warmup_steps: u64,
    /// Which sensor kinds adapt: any of `gyro`, `accel`, `marker` (default all three).
    pub sensors: Option<Vec<String>>,
    /// Also adapt the τ random-walk intensity `[process-noise] tau` from the torque corrections (default
    /// false).
    #[serde(default)]
    pub torque: bool,
    /// Also adapt the q̇ process noise `[process-noise] qd` from the velocity corrections (default false;
    /// joints with `qd = 0` keep 0).
    #[serde(default)]
    pub velocity: bool,
}

fn two_f() -> f64 {
    2.0
}
fn small_rw() -> f64 {
    1e-4
}
fn tenth() -> f64 {
    0.1
}
fn tiny_rw() -> f64 {
    1e-5
}
fn adapt_window() -> f64 {
    200.0
}
fn adapt_ratio() -> f64 {
    100.0
}
fn adapt_warmup() -> u64 {
    50
}

/// A registration file (`registration.toml`, written by `kinefuse calibrate`).
#[derive(Clone, Debug, Default, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RegistrationFile {
    /// Free text: how it was obtained.
    #[serde(default)]
    pub description: String,
    /// One entry per IMU.
    #[serde(default, rename = "imu")]
    pub imus: Vec<RegistrationEntry>,
    /// The gravity-direction correction, when it was estimated (`[base-tilt]`).
    #[serde(default)]
    pub base_tilt: Option<BaseTiltEntry>,
    /// Clock offsets of the secondary streams, when they were estimated.
    #[serde(default)]
    pub time_offset: Option<TimeOffsetEntry>,
}

/// Estimated clock offsets (same meaning as the config's `[time-offset]`).
#[derive(Clone, Debug, Default, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct TimeOffsetEntry {
    /// Added to marker timestamps, s.
    pub markers_s: Option<f64>,
    /// Added to encoder / torque-sensor timestamps, s.
    pub joints_s: Option<f64>,
    /// Standard error of `markers-s`, s (information only).
    pub markers_sigma_s: Option<f64>,
    /// Standard error of `joints-s`, s (information only).
    pub joints_sigma_s: Option<f64>,
    /// The per-IMU estimates behind `markers-s`, s (information only).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub markers_per_imu_s: BTreeMap<String, f64>,
    /// The per-IMU estimates behind `joints-s`, s (information only).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub joints_per_imu_s: BTreeMap<String, f64>,
    /// The IMU recording the offsets were measured on (absolute path). Offsets belong to one recording:
    /// `kinefuse estimate` warns when the file is loaded for another IMU file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measured_on_imu: Option<String>,
}

/// A gravity-direction correction: `g = Exp(ρ) g_model` in the model's world frame.
#[derive(Clone, Debug, Default, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct BaseTiltEntry {
    /// Rotation vector ρ (rad, world frame, perpendicular to gravity).
    pub rotation_vector_rad: [f64; 3],
    /// Its angle `|ρ|`, degrees (information only).
    #[serde(default)]
    pub angle_deg: f64,
    /// One standard deviation about each of the two tilt axes, degrees (information only).
    #[serde(default)]
    pub sigma_deg: [f64; 2],
    /// The corrected gravity, m/s² (information only: ρ is what is applied).
    #[serde(default)]
    pub gravity_mps2: Option<[f64; 3]>,
}

/// One IMU's registration correction.
#[derive(Clone, Debug, Default, Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct RegistrationEntry {
    /// `[[imu]]` name.
    pub name: String,
    /// Rotation vector δ (rad) with `R_segment_imu = R_segment_imu,model · Exp(δ)`.
    pub rotation_vector_rad: [f64; 3],
    /// Its angle `|δ|`, degrees (information only).
    #[serde(default)]
    pub angle_deg: f64,
    /// One standard deviation of each component, degrees (information only).
    #[serde(default)]
    pub sigma_deg: [f64; 3],
    /// The corrected `R_segment_imu` (row-major; information only: δ is what is applied).
    #[serde(default)]
    pub r_segment_imu: Option<[[f64; 3]; 3]>,
    /// Gyroscope bias estimated with it, rad/s (information only).
    pub gyro_bias_radps: Option<[f64; 3]>,
    /// Position correction of the IMU on its segment, m, in the URDF's IMU frame axes: applied (the frame
    /// origin moves by `R_segment_imu,URDF · lever-arm-m`). Written by `calibrate` with `[lever-arm]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lever_arm_m: Option<[f64; 3]>,
    /// One standard deviation of each lever-arm component, m (information only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lever_arm_sigma_m: Option<[f64; 3]>,
}

/// `[initial.static]`: q0 from the first static window of the IMU data.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct StaticWindowSection {
    /// Every IMU's gyro norm stays below this, rad/s (default 0.05).
    #[serde(default = "static_gyro")]
    pub gyro_threshold_radps: f64,
    /// Each IMU's accelerometer norm varies by at most this, m/s² (default 0.3).
    #[serde(default = "static_band")]
    pub accel_band_mps2: f64,
    /// Shortest window, s (default 0.02).
    #[serde(default = "static_duration")]
    pub min_duration_s: f64,
    /// The window must start before this time, s (default: anywhere in the data).
    pub latest_start_s: Option<f64>,
    /// Prior standard deviation of each joint angle around `q-rad`, rad (default 1).
    #[serde(default = "unit_per_joint")]
    pub prior_sd_rad: PerJoint,
    /// Model-error floor on the mean specific force, m/s² (default 0.2 ≈ 1.2° of tilt; registration and
    /// accelerometer errors): joints closer to vertical than it resolves keep their prior.
    #[serde(default = "static_floor")]
    pub force_floor_mps2: f64,
    /// Also start the gyroscope biases (when estimated) at the mean gyro reading of the window.
    #[serde(default = "yes")]
    pub gyro_bias: bool,
    /// Hold the joints gravity observes only weakly (information ratio below 100 in a first solution with
    /// every joint free) at `q-rad` and solve for the others (default true: on a serial chain a joint whose
    /// axis is a few degrees from vertical would follow registration errors amplified by 1/sin(tilt)).
    /// `false` solves for every joint with the prior alone anchoring the weak directions: right for a
    /// branched body such as a human, where a segment's tilt is shared by many joints and holding some of
    /// them at a wrong prior spreads the misfit over every IMU (docs/config.md).
    #[serde(default = "yes")]
    pub hold_unobservable: bool,
}

/// `[initial.motion]`: q0 (and the prior means of the augmented states) from the first seconds of motion.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct MotionInitSection {
    /// Length of the window filtered and smoothed, s (default 2).
    #[serde(default = "motion_window")]
    pub window_s: f64,
    /// Prior standard deviation of each joint angle around `q-rad`, rad (default 0.5, about 29°).
    #[serde(default = "motion_prior_sd")]
    pub prior_sd_rad: PerJoint,
    /// The first guess of q0: joint angles fitted to the mean accelerometer readings of the first
    /// `quasi-static-s` seconds as if the body were at rest (gravity dominating; a slow start), s (default
    /// 0.2; 0 = start from `q-rad`). Models of 1-DoF joints only (a floating root as six of them included);
    /// otherwise `q-rad`.
    #[serde(default = "motion_quasi_static")]
    pub quasi_static_s: f64,
    /// `[initial.static] hold-unobservable` for the quasi-static first guess (default true).
    #[serde(default = "yes")]
    pub hold_unobservable: bool,
    /// Forward–backward passes over the window, each starting from the previous one's smoothed state
    /// (default 3).
    #[serde(default = "motion_passes")]
    pub passes: usize,
    /// Gauss–Newton iterations per step during the passes (default: the larger of 5 and `[filter]
    /// iterations`): far from the solution the first steps need more than the tracking filter.
    pub iterations: Option<usize>,
    /// The run's P0 of (q, q̇, τ) is the smoothed covariance times this (default 4, i.e. σ × 2), so that the
    /// window's samples, used twice, do not count twice at full weight.
    #[serde(default = "motion_inflation")]
    pub covariance_inflation: f64,
}

fn motion_window() -> f64 {
    2.0
}
fn motion_prior_sd() -> PerJoint {
    PerJoint::All(0.5)
}
fn motion_quasi_static() -> f64 {
    0.2
}
fn motion_passes() -> usize {
    3
}
fn motion_inflation() -> f64 {
    4.0
}

fn static_gyro() -> f64 {
    0.05
}
fn static_band() -> f64 {
    0.3
}
fn static_duration() -> f64 {
    0.02
}
fn static_floor() -> f64 {
    0.2
}
fn unit_per_joint() -> PerJoint {
    PerJoint::All(1.0)
}

/// `[integrity]`: innovation gating of measurement blocks and divergence recovery (all off unless given).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct IntegritySection {
    /// Innovation gate per sensor kind, e.g. `gate = { marker = 0.9999, imu-distance = 60 }`. Kinds not given
    /// are not gated.
    #[serde(default)]
    pub gate: GateSection,
    /// Filter steps before gating starts (default 50).
    #[serde(default = "gate_after")]
    pub gate_after_steps: u64,
    /// Clamp joint angles to the URDF's finite limits (inflating their variance).
    #[serde(default)]
    pub clamp_to_limits: bool,
    /// Reset the joint-state covariance to P0 when the mean NIS per row over a window exceeds a bound.
    pub nis_reset: Option<NisResetSection>,
}

/// `[integrity.nis-reset]`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct NisResetSection {
    /// Window, steps.
    pub window_steps: usize,
    /// Bound on the mean NIS per row (≈ 1 when consistent).
    pub max_mean_nis_per_row: f64,
}

/// `[integrity] gate`: per kind either a pass probability (`marker = 0.9999`: χ² quantile of the block's
/// dimension) or a Mahalanobis distance in standard deviations (`imu-distance = 60`).
#[derive(Clone, Debug, Default, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct GateSection {
    /// Markers: pass probability.
    pub marker: Option<f64>,
    /// Markers: distance, σ.
    pub marker_distance: Option<f64>,
    /// Gyroscopes and accelerometers: pass probability.
    pub imu: Option<f64>,
    /// Gyroscopes and accelerometers: distance, σ.
    pub imu_distance: Option<f64>,
    /// Encoders and torque sensors: pass probability.
    pub joint: Option<f64>,
    /// Encoders and torque sensors: distance, σ.
    pub joint_distance: Option<f64>,
}
fn gate_after() -> u64 {
    50
}
