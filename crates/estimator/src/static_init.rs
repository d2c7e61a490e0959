//! Initial joint angles from a static window, without ground truth (issue #7, item 5).
//!
//! At rest every accelerometer reads the specific force `f = R_world_imuᵀ · (−g)` (+|g| along the sensor
//! axis pointing up) and every gyroscope reads its bias. [`solve_static_init`] finds the joint angles `q0`
//! (rad, model configuration order) that explain the mean specific forces of a static window by
//! Levenberg–Marquardt on
//!
//! ```text
//! cost(q) = Σ_imu eᵀ W e + Σ_j ((q_j − q_prior_j) / σ_prior_j)²,   e = f_meas_mps2 − f_pred_mps2(q)
//! ```
//!
//! where `W` is the inverse covariance of the mean specific force (sample covariance / count, plus a
//! model-error floor, see [`StaticInitOptions::force_floor_std_mps2`]). Gravity only fixes each IMU's tilt:
//! rotations about the vertical are unobservable (e.g. a vertical first joint of a robot arm), and such
//! joints keep their prior; the prior is also the first starting point, and further starts at ±π on the
//! observable joints catch flipped minima. The result carries the covariance of `q0` from the Gauss–Newton
//! normal matrix, per-IMU residuals, a per-joint "observable by gravity" flag, the gyroscope bias
//! estimates (mean gyro at rest) and an ambiguity warning when two distinct minima have nearly equal cost.
//!
//! [`detect_static_window`] finds the first window of samples in which the IMUs are at rest.
//!
//! Frames and units: world axes as in the model (`Model::gravity`, world frame, m/s²); IMU quantities in
//! the IMU frame's axes (a model frame, usually a fixed child link); angles in rad, angular rates in rad/s,
//! specific forces in m/s², times in s.

use std::fmt::Write as _;
use std::ops::Range;

use kinefuse_model::{
    Data, FrameIndex, JointModel, Mat3, Model, ModelError, ReferenceFrame, Vec3, forward_kinematics, frame_jacobian,
    frame_placement,
};
use nalgebra::{DMatrix, DVector, Matrix3xX, Matrix6xX};

/// Accelerometer-norm band used by [`detect_static_window`]: within a static window each IMU's
/// `max ‖a‖ − min ‖a‖` must not exceed this, m/s².
pub const DEFAULT_ACCEL_BAND_MPS2: f64 = 0.3;

/// Why a static window could not be found or the static initialisation could not be solved.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum StaticInitError {
    /// A model call failed (unknown frame, wrong sizes, …).
    #[error(transparent)]
    Model(#[from] ModelError),
    /// An argument is wrong; the message names it.
    #[error("static initialisation: invalid input: {0}")]
    InvalidInput(String),
    /// No window satisfied the static rule of [`detect_static_window_with_band`].
    #[error(
        "no static window of at least {min_duration_s} s with every gyro norm below {threshold_radps} rad/s and \
         every accelerometer-norm spread within {accel_band_mps2} m/s^2; {}",
        describe_candidate(.best, .quietest_sample)
    )]
    NoStaticWindow {
        /// Gyro-norm threshold used, rad/s.
        threshold_radps: f64,
        /// Accelerometer-norm band used, m/s².
        accel_band_mps2: f64,
        /// Required duration, s.
        min_duration_s: f64,
        /// The longest window that satisfied the rule (too short), if any sample did.
        best: Option<WindowCandidate>,
        /// The smallest "largest gyro norm over the IMUs" of any sample, rad/s, and its sample index: the
        /// threshold would have to exceed this for even one sample to count as static.
        quietest_sample: Option<(usize, f64)>,
    },
    /// The normal matrix was not positive definite (non-finite data or prior).
    #[error("static initialisation: the normal matrix is not positive definite (non-finite inputs?)")]
    Singular,
}

fn describe_candidate(best: &Option<WindowCandidate>, quietest: &Option<(usize, f64)>) -> String {
    match best {
        Some(c) => format!(
            "best candidate: samples {}..{} (t = {:.4} s, {:.4} s long, largest gyro norm {:.4} rad/s, largest \
             accel-norm spread {:.4} m/s^2)",
            c.range.start, c.range.end, c.start_s, c.duration_s, c.max_gyro_norm_radps, c.max_accel_spread_mps2
        ),
        None => match quietest {
            Some((i, w)) => format!(
                "no sample had every gyro norm below the threshold (quietest: sample {i}, largest gyro norm {w:.4} rad/s)"
            ),
            None => "no sample had finite gyro and accelerometer values".to_string(),
        },
    }
}

/// A window of samples considered by [`detect_static_window`].
#[derive(Clone, Debug, PartialEq)]
pub struct WindowCandidate {
    /// Sample index range (end exclusive).
    pub range: Range<usize>,
    /// Time of the first sample, s.
    pub start_s: f64,
    /// `t[end − 1] − t[start]`, s.
    pub duration_s: f64,
    /// Largest gyro norm of any IMU in the window, rad/s.
    pub max_gyro_norm_radps: f64,
    /// Largest `max ‖a‖ − min ‖a‖` of any IMU in the window, m/s².
    pub max_accel_spread_mps2: f64,
}

/// Finds the first static window with the default accelerometer band [`DEFAULT_ACCEL_BAND_MPS2`]; see
/// [`detect_static_window_with_band`] for the rule.
pub fn detect_static_window<G: AsRef<[Vec3]>, A: AsRef<[Vec3]>>(
    times_s: &[f64],
    gyro_radps: &[G],
    accel_mps2: &[A],
    threshold_radps: f64,
    min_duration_s: f64,
) -> Result<Range<usize>, StaticInitError> {
    detect_static_window_with_band(
        times_s,
        gyro_radps,
        accel_mps2,
        threshold_radps,
        min_duration_s,
        DEFAULT_ACCEL_BAND_MPS2,
    )
}

/// Finds the first static window in synchronised IMU recordings and returns its sample index range (end
/// exclusive).
///
/// `times_s[i]` is the time of sample `i` (s, non-decreasing); `gyro_radps[k][i]` and `accel_mps2[k][i]` are
/// IMU `k`'s angular velocity (rad/s) and specific force (m/s²) at sample `i`, in any sensor axes.
///
/// **Rule.** A window `[s, e)` is static when
/// 1. at every sample of the window, every IMU's gyro norm is finite and strictly below `threshold_radps`
///    (the gyro bias counts: choose the threshold above the largest bias norm), and every accelerometer
///    sample is finite;
/// 2. for every IMU, `max ‖a‖ − min ‖a‖` over the window is at most `accel_band_mps2` (catches translations
///    without rotation);
/// 3. `times_s[e − 1] − times_s[s] ≥ min_duration_s`.
///
/// The window returned starts at the earliest `s` for which such a window exists and is extended as far as
/// the rule allows (more samples give a better mean).
///
/// Errors: [`StaticInitError::InvalidInput`] for inconsistent lengths, no IMU, non-finite or decreasing
/// times or non-positive thresholds; [`StaticInitError::NoStaticWindow`] (naming the thresholds and the
/// longest too-short candidate) when no window qualifies.
pub fn detect_static_window_with_band<G: AsRef<[Vec3]>, A: AsRef<[Vec3]>>(
    times_s: &[f64],
    gyro_radps: &[G],
    accel_mps2: &[A],
    threshold_radps: f64,
    min_duration_s: f64,
    accel_band_mps2: f64,
) -> Result<Range<usize>, StaticInitError> {
    let n = times_s.len();
    let m = gyro_radps.len();
    check_window_series(times_s, gyro_radps, accel_mps2)?;
    check_window_thresholds(threshold_radps, min_duration_s, accel_band_mps2)?;
    let max_gyro = max_gyro_norms(n, gyro_radps, accel_mps2);
    let acc_norm = |k: usize, i: usize| accel_mps2[k].as_ref()[i].norm();

    let quietest = quietest_sample(&max_gyro);

    // Sliding window [s, i] with per-IMU monotone deques of accel norms (min and max).
    let mut mins: Vec<std::collections::VecDeque<usize>> = vec![Default::default(); m];
    let mut maxs: Vec<std::collections::VecDeque<usize>> = vec![Default::default(); m];
    let mut best: Option<WindowCandidate> = None;
    let mut s = 0usize;
    let mut found = false;
    let candidate =
        |s: usize, e: usize, mins: &[std::collections::VecDeque<usize>], maxs: &[std::collections::VecDeque<usize>]| {
            let spread = (0..m)
                .map(|k| match (mins[k].front(), maxs[k].front()) {
                    (Some(&lo), Some(&hi)) => acc_norm(k, hi) - acc_norm(k, lo),
                    _ => 0.0,
                })
                .fold(0.0, f64::max);
            WindowCandidate {
                range: s..e,
                start_s: times_s[s],
                duration_s: times_s[e - 1] - times_s[s],
                max_gyro_norm_radps: max_gyro[s..e].iter().copied().fold(0.0, f64::max),
                max_accel_spread_mps2: spread,
            }
        };
    for i in 0..n {
        if !(max_gyro[i] < threshold_radps) {
            if found {
                return Ok(s..i);
            }
            for k in 0..m {
                mins[k].clear();
                maxs[k].clear();
            }
            s = i + 1;
            continue;
        }
        for k in 0..m {
            let a = acc_norm(k, i);
            while mins[k].back().is_some_and(|&j| acc_norm(k, j) >= a) {
                mins[k].pop_back();
            }
            mins[k].push_back(i);
            while maxs[k].back().is_some_and(|&j| acc_norm(k, j) <= a) {
                maxs[k].pop_back();
            }
            maxs[k].push_back(i);
        }
        let spread_ok = |mins: &[std::collections::VecDeque<usize>], maxs: &[std::collections::VecDeque<usize>]| {
            (0..m).all(|k| match (mins[k].front(), maxs[k].front()) {
                (Some(&lo), Some(&hi)) => acc_norm(k, hi) - acc_norm(k, lo) <= accel_band_mps2,
                _ => true,
            })
        };
        if !spread_ok(&mins, &maxs) {
            if found {
                return Ok(s..i);
            }
            while !spread_ok(&mins, &maxs) {
                s += 1;
                for k in 0..m {
                    while mins[k].front().is_some_and(|&j| j < s) {
                        mins[k].pop_front();
                    }
                    while maxs[k].front().is_some_and(|&j| j < s) {
                        maxs[k].pop_front();
                    }
                }
            }
        }
        let c = candidate(s, i + 1, &mins, &maxs);
        if c.duration_s >= min_duration_s {
            found = true;
        }
        if best.as_ref().is_none_or(|b| c.duration_s > b.duration_s) {
            best = Some(c);
        }
    }
    if found {
        return Ok(s..n);
    }
    Err(StaticInitError::NoStaticWindow {
        threshold_radps,
        accel_band_mps2,
        min_duration_s,
        best,
        quietest_sample: quietest,
    })
}

/// The series checks of [`detect_static_window_with_band`]: as many gyro as accelerometer series (at least
/// one), each as long as the times, the times finite and non-decreasing.
fn check_window_series<G: AsRef<[Vec3]>, A: AsRef<[Vec3]>>(
    times_s: &[f64],
    gyro_radps: &[G],
    accel_mps2: &[A],
) -> Result<(), StaticInitError> {
    let n = times_s.len();
    let m = gyro_radps.len();
    if m == 0 || accel_mps2.len() != m {
        return Err(StaticInitError::InvalidInput(format!(
            "detect_static_window: need the same non-zero number of gyro and accelerometer series (got {m} and {})",
            accel_mps2.len()
        )));
    }
    for k in 0..m {
        let (g, a) = (gyro_radps[k].as_ref().len(), accel_mps2[k].as_ref().len());
        if g != n || a != n {
            return Err(StaticInitError::InvalidInput(format!(
                "detect_static_window: IMU #{k} has {g} gyro and {a} accelerometer samples, but there are {n} times"
            )));
        }
    }
    if times_s.iter().any(|t| !t.is_finite()) || times_s.windows(2).any(|w| w[1] < w[0]) {
        return Err(StaticInitError::InvalidInput(
            "detect_static_window: times must be finite and non-decreasing".into(),
        ));
    }
    Ok(())
}

/// The threshold checks of [`detect_static_window_with_band`].
fn check_window_thresholds(
    threshold_radps: f64,
    min_duration_s: f64,
    accel_band_mps2: f64,
) -> Result<(), StaticInitError> {
    if !(threshold_radps > 0.0) || !(accel_band_mps2 >= 0.0) || !(min_duration_s >= 0.0) {
        return Err(StaticInitError::InvalidInput(format!(
            "detect_static_window: threshold_radps ({threshold_radps}) must be > 0, accel_band_mps2 \
             ({accel_band_mps2}) and min_duration_s ({min_duration_s}) >= 0"
        )));
    }
    Ok(())
}

/// Per-sample largest gyro norm over the IMUs (NaN-safe: non-finite -> infinity) and accel norms.
fn max_gyro_norms<G: AsRef<[Vec3]>, A: AsRef<[Vec3]>>(n: usize, gyro_radps: &[G], accel_mps2: &[A]) -> Vec<f64> {
    let m = gyro_radps.len();
    (0..n)
        .map(|i| {
            (0..m)
                .map(|k| {
                    let w = gyro_radps[k].as_ref()[i].norm();
                    let a = accel_mps2[k].as_ref()[i].norm();
                    if w.is_finite() && a.is_finite() { w } else { f64::INFINITY }
                })
                .fold(0.0, f64::max)
        })
        .collect()
}

/// The sample with the smallest finite largest gyro norm (the first of equals), and that norm.
fn quietest_sample(max_gyro: &[f64]) -> Option<(usize, f64)> {
    let mut quietest: Option<(usize, f64)> = None;
    for (i, &w) in max_gyro.iter().enumerate() {
        if w.is_finite() && quietest.is_none_or(|(_, b)| w < b) {
            quietest = Some((i, w));
        }
    }
    quietest
}

/// One IMU's static-window statistics, the input of [`solve_static_init`].
#[derive(Clone, Debug, PartialEq)]
pub struct StaticImu {
    /// Model frame of the IMU (its axes are the sensor axes).
    pub frame: FrameIndex,
    /// Mean specific force over the window in IMU axes, m/s² (+|g| up at rest).
    pub specific_force_mean_mps2: Vec3,
    /// Sample covariance of the individual specific-force samples, (m/s²)²; `None` = unknown (only the
    /// floor [`StaticInitOptions::force_floor_std_mps2`] weights this IMU).
    pub specific_force_sample_cov_mps2sq: Option<Mat3>,
    /// Number of samples averaged (the covariance of the mean is the sample covariance / count).
    pub sample_count: usize,
    /// Mean gyro reading over the window in IMU axes, rad/s (= the gyro bias at rest), if available.
    pub gyro_mean_radps: Option<Vec3>,
    /// Sample covariance of the individual gyro samples, (rad/s)², if available.
    pub gyro_sample_cov_radps2sq: Option<Mat3>,
    /// Number of gyro samples averaged.
    pub gyro_sample_count: usize,
}

impl StaticImu {
    /// An IMU known only by its mean specific force (m/s², IMU axes), weighted by the floor alone.
    #[must_use]
    pub fn new(frame: FrameIndex, specific_force_mean_mps2: Vec3) -> Self {
        Self {
            frame,
            specific_force_mean_mps2,
            specific_force_sample_cov_mps2sq: None,
            sample_count: 1,
            gyro_mean_radps: None,
            gyro_sample_cov_radps2sq: None,
            gyro_sample_count: 0,
        }
    }

    /// Means and sample covariances of a window of samples (IMU axes; gyro rad/s, specific force m/s²).
    /// Samples with a non-finite component are skipped (per signal). `gyro_radps` may be empty (no gyro).
    /// Errors when no finite specific-force sample remains.
    pub fn from_samples(
        frame: FrameIndex,
        gyro_radps: &[Vec3],
        specific_force_mps2: &[Vec3],
    ) -> Result<Self, StaticInitError> {
        let (f_mean, f_cov, f_n) = mean_cov(specific_force_mps2);
        if f_n == 0 {
            return Err(StaticInitError::InvalidInput(format!(
                "frame #{frame}: no finite specific-force sample in the window"
            )));
        }
        let (g_mean, g_cov, g_n) = mean_cov(gyro_radps);
        Ok(Self {
            frame,
            specific_force_mean_mps2: f_mean,
            specific_force_sample_cov_mps2sq: (f_n > 1).then_some(f_cov),
            sample_count: f_n,
            gyro_mean_radps: (g_n > 0).then_some(g_mean),
            gyro_sample_cov_radps2sq: (g_n > 1).then_some(g_cov),
            gyro_sample_count: g_n,
        })
    }
}

/// Mean, unbiased sample covariance and count of the finite vectors in `v`.
fn mean_cov(v: &[Vec3]) -> (Vec3, Mat3, usize) {
    let good: Vec<&Vec3> = v.iter().filter(|x| x.iter().all(|c| c.is_finite())).collect();
    let n = good.len();
    if n == 0 {
        return (Vec3::zeros(), Mat3::zeros(), 0);
    }
    let mean = good.iter().fold(Vec3::zeros(), |a, x| a + **x) / n as f64;
    let mut cov = Mat3::zeros();
    for x in &good {
        let d = **x - mean;
        cov += d * d.transpose();
    }
    if n > 1 {
        cov /= (n - 1) as f64;
    }
    (mean, cov, n)
}

/// Gaussian prior on the joint configuration (model configuration order, length `nq`).
#[derive(Clone, Debug, PartialEq)]
pub struct JointPrior {
    /// Prior mean per configuration variable, rad (m for prismatic joints).
    pub q_rad: Vec<f64>,
    /// Prior standard deviation per configuration variable, rad (m), finite and > 0.
    pub std_rad: Vec<f64>,
}

impl JointPrior {
    /// Prior `q_rad` with the same standard deviation `std_rad` on every joint.
    #[must_use]
    pub fn uniform(q_rad: Vec<f64>, std_rad: f64) -> Self {
        let n = q_rad.len();
        Self { q_rad, std_rad: vec![std_rad; n] }
    }
}

/// Settings of [`solve_static_init`].
#[derive(Clone, Debug, PartialEq)]
pub struct StaticInitOptions {
    /// Standard deviation added in quadrature (per axis) to the covariance of each mean specific force,
    /// m/s²: accelerometer bias/scale, IMU registration and residual motion. It sets the weight when no
    /// sample covariance is given, keeps the reported covariance from being over-confident, and (through
    /// the information ratio) decides which joints count as observable. Default 0.2 m/s² ≈ 1.2° of tilt:
    /// a joint whose axis is within a few degrees of vertical is then unobservable. Must be > 0 unless
    /// every IMU has a positive-definite sample covariance.
    pub force_floor_std_mps2: f64,
    /// Maximum Levenberg–Marquardt iterations per start.
    pub max_iterations: usize,
    /// Convergence: largest step component, rad.
    pub step_tolerance_rad: f64,
    /// A joint is "observable by gravity" when `σ_prior² / σ_posterior² − 1` (information from the data
    /// relative to the prior) is at least this. 100 ≈ the data shrink the standard deviation tenfold.
    pub observable_information_ratio: f64,
    /// Hold the joints that the first solution (all joints free, from the prior) finds unobservable
    /// (information ratio below [`Self::observable_information_ratio`]) at their prior and re-solve the
    /// others. Without it a weakly observable joint (axis a few degrees from vertical) follows IMU
    /// registration errors amplified by 1/sin(tilt).
    pub fix_unobservable_to_prior: bool,
    /// Also start from the prior and from the first solution with ±π on each observable revolute joint.
    pub try_flipped_starts: bool,
    /// Report an ambiguity when a second distinct minimum's cost exceeds the best by less than this
    /// (cost = χ², dimensionless; 9 ≈ a 3σ likelihood ratio).
    pub ambiguity_cost_delta: f64,
    /// Prefer minima within the model's position limits (finite `lower < upper`) over lower-cost ones
    /// outside them.
    pub enforce_limits: bool,
}

impl Default for StaticInitOptions {
    fn default() -> Self {
        Self {
            force_floor_std_mps2: 0.2,
            max_iterations: 100,
            step_tolerance_rad: 1e-10,
            observable_information_ratio: 100.0,
            fix_unobservable_to_prior: true,
            try_flipped_starts: true,
            ambiguity_cost_delta: 9.0,
            enforce_limits: true,
        }
    }
}

/// The fit of one IMU at the solution.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticImuResidual {
    /// Model frame of the IMU.
    pub frame: FrameIndex,
    /// Predicted specific force `R_world_imuᵀ (−g)` at `q0`, IMU axes, m/s².
    pub predicted_mps2: Vec3,
    /// Measured minus predicted specific force, IMU axes, m/s².
    pub residual_mps2: Vec3,
    /// Angle between the measured and the predicted specific force, rad.
    pub tilt_error_rad: f64,
    /// `‖f_meas‖ − ‖g‖`, m/s² (≠ 0: accelerometer scale/bias or residual motion).
    pub norm_error_mps2: f64,
    /// This IMU's weighted squared residual `eᵀ W e` (its share of the cost).
    pub chi2: f64,
}

/// Gyroscope bias estimate of one IMU: at rest the gyro reads its bias (Earth rate, 7.3e-5 rad/s, is
/// ignored).
#[derive(Clone, Debug, PartialEq)]
pub struct GyroBias {
    /// Model frame of the IMU.
    pub frame: FrameIndex,
    /// Bias in IMU axes, rad/s.
    pub bias_radps: Vec3,
    /// Standard deviation of the bias estimate per axis (sample std / √count), rad/s; `None` without a
    /// sample covariance.
    pub std_radps: Option<Vec3>,
}

/// A distinct local minimum found by the multi-start search.
#[derive(Clone, Debug, PartialEq)]
pub struct StaticMinimum {
    /// Joint configuration, rad (revolute joints wrapped to within ±π of the prior).
    pub q_rad: Vec<f64>,
    /// Cost (χ²) at the minimum.
    pub cost: f64,
    /// Whether the configuration is within the model's position limits.
    pub within_limits: bool,
}

/// Result of [`solve_static_init`].
#[derive(Clone, Debug, PartialEq)]
pub struct StaticInit {
    /// Initial joint configuration, rad (m for prismatic joints), model configuration order.
    pub q0_rad: Vec<f64>,
    /// Covariance of `q0`, rad²: the inverse of the Gauss–Newton normal matrix (data + prior) at `q0` over
    /// the solved joints; joints held at their prior have the prior variance and no correlation.
    pub covariance_rad2: DMatrix<f64>,
    /// `√diag(covariance_rad2)`, rad.
    pub std_rad: Vec<f64>,
    /// Information the data add relative to the prior per joint at `q0`, `σ_prior² / σ_posterior² − 1` with
    /// every joint free (0: gravity says nothing about the joint).
    pub information_ratio: Vec<f64>,
    /// Per joint: observable by gravity, i.e. the information ratio at the first solution (all joints
    /// free, started from the prior) is at least [`StaticInitOptions::observable_information_ratio`].
    /// Unobservable joints keep their prior value and variance when
    /// [`StaticInitOptions::fix_unobservable_to_prior`] is set.
    pub observable_by_gravity: Vec<bool>,
    /// Per IMU (input order): the fit at `q0`.
    pub residuals: Vec<StaticImuResidual>,
    /// Per IMU (input order): the gyro bias estimate, `None` without a gyro mean.
    pub gyro_biases: Vec<Option<GyroBias>>,
    /// Cost (χ²) at `q0`.
    pub cost: f64,
    /// Levenberg–Marquardt iterations of the start that gave `q0`.
    pub iterations: usize,
    /// Every distinct minimum found, lowest cost first (the chosen one is among them).
    pub minima: Vec<StaticMinimum>,
    /// Set when a second distinct minimum is within [`StaticInitOptions::ambiguity_cost_delta`] of the
    /// chosen one; names both configurations.
    pub ambiguity: Option<String>,
    /// Other findings (IMUs that do not look static, large tilt residuals, joints far from their prior,
    /// non-converged starts, solution outside the limits).
    pub warnings: Vec<String>,
}

/// Per-IMU data prepared for the solver.
struct Prepared {
    frame: FrameIndex,
    f_meas: Vec3,
    w: Mat3,
}

/// The solver's problem and scratch buffers.
struct Problem<'a> {
    model: &'a Model,
    data: Data,
    jac: Matrix6xX<f64>,
    imus: Vec<Prepared>,
    prior_q: &'a [f64],
    prior_info: Vec<f64>,
    revolute: Vec<bool>,
    /// Joints the solver may move (the others stay at their start value, the prior).
    free: Vec<bool>,
    up_mps2: Vec3,
}

struct Evaluation {
    cost: f64,
    /// Data part of the normal matrix, Σ AᵀWA.
    h_data: DMatrix<f64>,
    /// Right-hand side Σ AᵀWe − P⁻¹(q − q_prior).
    rhs: DVector<f64>,
}

struct Outcome {
    q: Vec<f64>,
    cost: f64,
    iterations: usize,
    converged: bool,
}

fn wrap_pi(x: f64) -> f64 {
    let y = (x + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if y <= -std::f64::consts::PI { y + std::f64::consts::TAU } else { y }
}

impl Problem<'_> {
    fn nq(&self) -> usize {
        self.model.nq
    }

    /// Revolute joints wrapped to within ±π of the prior.
    fn wrap(&self, q: &mut [f64]) {
        for j in 0..q.len() {
            if self.revolute[j] {
                q[j] = self.prior_q[j] + wrap_pi(q[j] - self.prior_q[j]);
            }
        }
    }

    fn predicted(&mut self, q: &[f64]) -> Result<Vec<Vec3>, ModelError> {
        forward_kinematics(self.model, &mut self.data, q)?;
        self.imus
            .iter()
            .map(|imu| Ok(frame_placement(self.model, &self.data, imu.frame)?.rotation.tr_mul(&self.up_mps2)))
            .collect()
    }

    fn prior_cost(&self, q: &[f64]) -> f64 {
        (0..q.len()).map(|j| (q[j] - self.prior_q[j]).powi(2) * self.prior_info[j]).sum()
    }

    fn cost(&mut self, q: &[f64]) -> Result<f64, ModelError> {
        let pred = self.predicted(q)?;
        let data: f64 = self
            .imus
            .iter()
            .zip(&pred)
            .map(|(imu, p)| {
                let e = imu.f_meas - p;
                e.dot(&(imu.w * e))
            })
            .sum();
        Ok(data + self.prior_cost(q))
    }

    /// Cost, data normal matrix and right-hand side at `q`. `∂f_pred/∂q_j = f_pred × ω_j` with `ω_j` the
    /// local angular Jacobian column of the IMU frame.
    fn evaluate(&mut self, q: &[f64]) -> Result<Evaluation, ModelError> {
        let n = self.nq();
        forward_kinematics(self.model, &mut self.data, q)?;
        let mut h_data = DMatrix::zeros(n, n);
        let mut rhs = DVector::zeros(n);
        let mut cost = 0.0;
        let mut a = Matrix3xX::zeros(n);
        for imu in &self.imus {
            let r = frame_placement(self.model, &self.data, imu.frame)?.rotation;
            let f = r.tr_mul(&self.up_mps2);
            frame_jacobian(self.model, &self.data, imu.frame, ReferenceFrame::Local, &mut self.jac)?;
            for j in 0..n {
                let w = Vec3::new(self.jac[(3, j)], self.jac[(4, j)], self.jac[(5, j)]);
                a.set_column(j, &f.cross(&w));
            }
            let e = imu.f_meas - f;
            let wa = imu.w * &a;
            h_data += a.transpose() * &wa;
            rhs += wa.transpose() * e;
            cost += e.dot(&(imu.w * e));
        }
        for j in 0..n {
            rhs[j] -= self.prior_info[j] * (q[j] - self.prior_q[j]);
        }
        cost += self.prior_cost(q);
        Ok(Evaluation { cost, h_data, rhs })
    }

    fn normal_matrix(&self, h_data: &DMatrix<f64>) -> DMatrix<f64> {
        let mut h = h_data.clone();
        for j in 0..self.nq() {
            h[(j, j)] += self.prior_info[j];
        }
        h
    }

    /// Posterior covariance at an evaluation: the inverse normal matrix of the free joints; fixed joints
    /// keep their prior variance, uncorrelated.
    fn covariance(&self, h_data: &DMatrix<f64>) -> Result<DMatrix<f64>, StaticInitError> {
        let mut h = self.normal_matrix(h_data);
        for j in 0..self.nq() {
            if !self.free[j] {
                h.row_mut(j).fill(0.0);
                h.column_mut(j).fill(0.0);
                h[(j, j)] = self.prior_info[j];
            }
        }
        Ok(crate::linalg::Cholesky::of(&h).ok_or(StaticInitError::Singular)?.inverse())
    }

    /// Levenberg–Marquardt (Marquardt scaling) from `q_start`.
    fn solve_from(&mut self, q_start: &[f64], opts: &StaticInitOptions) -> Result<Outcome, StaticInitError> {
        let n = self.nq();
        let mut q = q_start.to_vec();
        self.wrap(&mut q);
        let mut ev = self.evaluate(&q)?;
        let mut lambda = 1e-3;
        let mut iterations = 0;
        let mut converged = false;
        while iterations < opts.max_iterations {
            iterations += 1;
            let h = self.normal_matrix(&ev.h_data);
            let mut damped = h.clone();
            let mut rhs = ev.rhs.clone();
            for j in 0..n {
                damped[(j, j)] += lambda * h[(j, j)];
                if !self.free[j] {
                    damped.row_mut(j).fill(0.0);
                    damped.column_mut(j).fill(0.0);
                    damped[(j, j)] = 1.0;
                    rhs[j] = 0.0;
                }
            }
            let Some(chol) = crate::linalg::Cholesky::of(&damped) else { return Err(StaticInitError::Singular) };
            let step = chol.solve_vec(&rhs);
            let mut q_new: Vec<f64> = (0..n).map(|j| q[j] + step[j]).collect();
            self.wrap(&mut q_new);
            let cost_new = self.cost(&q_new)?;
            let small = step.amax() < opts.step_tolerance_rad;
            if cost_new <= ev.cost {
                let decrease = ev.cost - cost_new;
                q = q_new;
                ev = self.evaluate(&q)?;
                lambda = (lambda * 0.1).max(1e-12);
                if small || decrease <= 1e-15 * ev.cost.max(1e-300) && step.amax() < 1e-6 {
                    converged = true;
                    break;
                }
            } else {
                if small {
                    converged = true;
                    break;
                }
                lambda *= 10.0;
                if lambda > 1e10 {
                    // No descent direction left: at a minimum to numerical precision.
                    converged = step.amax() < 1e-6;
                    break;
                }
            }
        }
        Ok(Outcome { q, cost: ev.cost, iterations, converged })
    }
}

fn within_limits(model: &Model, q: &[f64]) -> bool {
    (0..q.len()).all(|j| {
        let (lo, hi) = (model.lower_limits[j], model.upper_limits[j]);
        !(lo.is_finite() && hi.is_finite() && lo < hi) || (q[j] >= lo - 1e-9 && q[j] <= hi + 1e-9)
    })
}

fn fmt_deg(q: &[f64]) -> String {
    let v: Vec<String> = q.iter().map(|x| format!("{:.2}", x.to_degrees())).collect();
    format!("[{}] deg", v.join(", "))
}

/// Solves for the initial joint configuration from static-window IMU means (see the module docs).
///
/// * `model`: with gravity set ([`Model::with_gravity`]); only revolute/prismatic 1-DoF joints (`nq = nv`).
/// * `imus`: at least one; frames must exist in the model.
/// * `prior`: length `nq`; its mean is the first start and anchors the joints gravity cannot observe.
///
/// Errors: [`StaticInitError::InvalidInput`] (sizes, non-finite values, zero gravity, no weight),
/// [`StaticInitError::Model`] (unknown frame), [`StaticInitError::Singular`].
pub fn solve_static_init(
    model: &Model,
    imus: &[StaticImu],
    prior: &JointPrior,
    options: &StaticInitOptions,
) -> Result<StaticInit, StaticInitError> {
    let n = model.nq;
    let g_norm = check_static_init_inputs(model, imus, prior, options)?;
    let prepared = prepare_imus(model, imus, options)?;
    let mut problem = Problem {
        model,
        data: Data::new(model),
        jac: Matrix6xX::zeros(model.nv),
        imus: prepared,
        prior_q: &prior.q_rad,
        prior_info: prior.std_rad.iter().map(|s| 1.0 / (s * s)).collect(),
        revolute: revolute_joints(model),
        free: vec![true; n],
        up_mps2: -model.gravity,
    };

    let mut warnings = Vec::new();
    let Starts { outcomes, stage1_ratio, stage1_observable } = solve_starts(&mut problem, prior, options)?;
    let n_starts = outcomes.len();
    let n_not_converged = outcomes.iter().filter(|o| !o.converged).count();
    let mut minima = distinct_minima(&problem, &outcomes);
    if !outcomes[0].converged {
        warnings.push(format!(
            "the start from the prior did not converge in {} iterations ({n_not_converged} of {n_starts} starts did \
             not)",
            options.max_iterations
        ));
    }
    minima.sort_by(|a, b| a.0.cost.total_cmp(&b.0.cost));
    let eligible = |m: &StaticMinimum| !options.enforce_limits || m.within_limits;
    let best_idx = minima.iter().position(|(m, _)| eligible(m)).unwrap_or(0);
    let (best, iterations) = minima[best_idx].clone();
    if !best.within_limits {
        warnings.push(format!("the solution {} is outside the model's position limits", fmt_deg(&best.q_rad)));
    }
    let ambiguity = minima
        .iter()
        .enumerate()
        .filter(|(i, (m, _))| *i != best_idx && eligible(m))
        .map(|(_, (m, _))| m)
        .find(|m| m.cost - best.cost < options.ambiguity_cost_delta)
        .map(|alt| describe_ambiguity(model, &best, alt, options));

    // Covariance, observability and residuals at the chosen minimum.
    let q0 = best.q_rad.clone();
    let ev = problem.evaluate(&q0)?;
    let covariance = problem.covariance(&ev.h_data)?;
    let std_rad: Vec<f64> = (0..n).map(|j| covariance[(j, j)].max(0.0).sqrt()).collect();
    // Information ratio at q0 with every joint free (what the data say about each joint there).
    let free = std::mem::replace(&mut problem.free, vec![true; n]);
    let information_ratio = information_ratios(&problem, &problem.covariance(&ev.h_data)?);
    problem.free = free;
    let observable = stage1_observable;
    let names = model.velocity_names();
    for j in 0..n {
        if observable[j] != (information_ratio[j] >= options.observable_information_ratio) {
            warnings.push(format!(
                "joint '{}': observability by gravity differs between the first solution (information ratio \
                 {:.3e}) and the final one ({:.3e}); the first decided",
                names.get(j).map_or("?", String::as_str),
                stage1_ratio[j],
                information_ratio[j]
            ));
        }
    }
    let pred = problem.predicted(&q0)?;
    let residuals = residuals(model, imus, &pred, &problem.imus, g_norm, &mut warnings);
    for j in 0..n {
        let z = (q0[j] - prior.q_rad[j]) / prior.std_rad[j];
        if z.abs() > 3.0 {
            warnings.push(format!(
                "joint '{}': the solution is {:.1} prior standard deviations from the prior ({:.2} deg vs {:.2} deg)",
                names.get(j).map_or("?", String::as_str),
                z.abs(),
                q0[j].to_degrees(),
                prior.q_rad[j].to_degrees()
            ));
        }
    }
    let gyro_biases = gyro_biases(model, imus, &mut warnings);

    Ok(StaticInit {
        q0_rad: q0,
        covariance_rad2: covariance,
        std_rad,
        information_ratio,
        observable_by_gravity: observable,
        residuals,
        gyro_biases,
        cost: ev.cost,
        iterations,
        minima: minima.into_iter().map(|(m, _)| m).collect(),
        ambiguity,
        warnings,
    })
}

/// Checks the sizes and values [`solve_static_init`] is given; returns ‖g‖.
fn check_static_init_inputs(
    model: &Model,
    imus: &[StaticImu],
    prior: &JointPrior,
    options: &StaticInitOptions,
) -> Result<f64, StaticInitError> {
    let n = model.nq;
    if model.nv != n {
        return Err(StaticInitError::InvalidInput(format!("model has nq = {n} != nv = {}", model.nv)));
    }
    if imus.is_empty() {
        return Err(StaticInitError::InvalidInput("no IMU given".into()));
    }
    if prior.q_rad.len() != n || prior.std_rad.len() != n {
        return Err(StaticInitError::InvalidInput(format!(
            "prior has {} means and {} standard deviations, the model has {n} joints",
            prior.q_rad.len(),
            prior.std_rad.len()
        )));
    }
    if let Some(j) =
        (0..n).find(|&j| !(prior.q_rad[j].is_finite() && prior.std_rad[j] > 0.0 && prior.std_rad[j].is_finite()))
    {
        return Err(StaticInitError::InvalidInput(format!(
            "prior of joint #{j}: mean {} rad and std {} rad must be finite, std > 0",
            prior.q_rad[j], prior.std_rad[j]
        )));
    }
    let g_norm = model.gravity.norm();
    if !(g_norm > 0.0 && g_norm.is_finite()) {
        return Err(StaticInitError::InvalidInput(
            "model gravity is zero or non-finite: set it with with_gravity".into(),
        ));
    }
    if !(options.force_floor_std_mps2 >= 0.0) {
        return Err(StaticInitError::InvalidInput("force_floor_std_mps2 must be >= 0".into()));
    }
    Ok(g_norm)
}

/// Each IMU's frame, mean specific force and weight (the inverse of the mean's covariance plus the floor).
fn prepare_imus(
    model: &Model,
    imus: &[StaticImu],
    options: &StaticInitOptions,
) -> Result<Vec<Prepared>, StaticInitError> {
    let floor2 = options.force_floor_std_mps2.powi(2);
    let mut prepared = Vec::with_capacity(imus.len());
    for (k, imu) in imus.iter().enumerate() {
        if imu.frame >= model.frames.len() {
            return Err(ModelError::UnknownFrame { name: format!("#{}", imu.frame), candidates: vec![] }.into());
        }
        let name = &model.frames[imu.frame].name;
        if !imu.specific_force_mean_mps2.iter().all(|c| c.is_finite()) {
            return Err(StaticInitError::InvalidInput(format!("IMU #{k} ('{name}'): non-finite mean specific force")));
        }
        let cov_mean =
            imu.specific_force_sample_cov_mps2sq.map_or(Mat3::zeros(), |c| c / imu.sample_count.max(1) as f64);
        let cov = cov_mean + Mat3::identity() * floor2;
        let positive_definite =
            crate::linalg::is_positive_definite(faer::MatRef::from_column_major_slice(cov.as_slice(), 3, 3));
        let w =
            cov.try_inverse().filter(|w| w.iter().all(|c| c.is_finite()) && positive_definite).ok_or_else(|| {
                StaticInitError::InvalidInput(format!(
                    "IMU #{k} ('{name}'): the specific-force covariance is not positive definite (no sample \
                     covariance and force_floor_std_mps2 = 0?)"
                ))
            })?;
        prepared.push(Prepared { frame: imu.frame, f_meas: imu.specific_force_mean_mps2, w });
    }
    Ok(prepared)
}

/// Which configuration coordinates are revolute joints.
fn revolute_joints(model: &Model) -> Vec<bool> {
    let mut r = vec![false; model.nq];
    for i in 1..model.njoints() {
        if matches!(model.joints[i], JointModel::Revolute { .. }) {
            r[model.idx_q[i]] = true;
        }
    }
    r
}

/// Per joint, how much the data add to the prior's information: `prior variance / variance − 1` (≥ 0).
fn information_ratios(problem: &Problem<'_>, cov: &DMatrix<f64>) -> Vec<f64> {
    (0..problem.prior_info.len()).map(|j| (problem.prior_info[j].recip() / cov[(j, j)] - 1.0).max(0.0)).collect()
}

/// The solutions from every start, and what the first solution says about observability.
struct Starts {
    /// The first is the start from the prior.
    outcomes: Vec<Outcome>,
    stage1_ratio: Vec<f64>,
    stage1_observable: Vec<bool>,
}

/// Stage 1: every joint free, from the prior; decides which joints gravity observes. Stage 2 (with
/// `fix_unobservable_to_prior`): unobservable joints held at the prior, the others re-solved. Then, with
/// `try_flipped_starts`, starts with each observable revolute joint turned by ±π.
fn solve_starts(
    problem: &mut Problem<'_>,
    prior: &JointPrior,
    options: &StaticInitOptions,
) -> Result<Starts, StaticInitError> {
    let n = problem.nq();
    let first = problem.solve_from(&prior.q_rad, options)?;
    let ev = problem.evaluate(&first.q)?;
    let stage1_ratio = information_ratios(problem, &problem.covariance(&ev.h_data)?);
    let stage1_observable: Vec<bool> =
        stage1_ratio.iter().map(|&r| r >= options.observable_information_ratio).collect();
    let mut outcomes = Vec::new();
    if options.fix_unobservable_to_prior && stage1_observable.iter().any(|o| !o) {
        // Stage 2: unobservable joints held at the prior, the others re-solved from the prior.
        problem.free = stage1_observable.clone();
        outcomes.push(problem.solve_from(&prior.q_rad, options)?);
    } else {
        outcomes.push(first);
    }
    let q_first = outcomes[0].q.clone();
    if options.try_flipped_starts {
        for j in 0..n {
            if !problem.revolute[j] || !problem.free[j] || !stage1_observable[j] {
                continue;
            }
            for base in [&q_first, &prior.q_rad] {
                for sign in [1.0, -1.0] {
                    let mut start = base.clone();
                    start[j] += sign * std::f64::consts::PI;
                    outcomes.push(problem.solve_from(&start, options)?);
                }
            }
        }
    }
    Ok(Starts { outcomes, stage1_ratio, stage1_observable })
}

/// The distinct minima the starts reached (within 1e-4 rad; the lower cost kept), with their iterations.
fn distinct_minima(problem: &Problem<'_>, outcomes: &[Outcome]) -> Vec<(StaticMinimum, usize)> {
    let n = problem.nq();
    let mut minima: Vec<(StaticMinimum, usize)> = Vec::new();
    for (i, o) in outcomes.iter().enumerate() {
        // A start that ran out of iterations is no minimum (the first one is kept as a fallback).
        if !o.converged && i > 0 {
            continue;
        }
        let dup = minima.iter().position(|(m, _)| {
            (0..n).all(|j| {
                let d = m.q_rad[j] - o.q[j];
                let d = if problem.revolute[j] { wrap_pi(d) } else { d };
                d.abs() < 1e-4
            })
        });
        let entry = (
            StaticMinimum { q_rad: o.q.clone(), cost: o.cost, within_limits: within_limits(problem.model, &o.q) },
            o.iterations,
        );
        match dup {
            Some(i) if minima[i].0.cost <= o.cost => {}
            Some(i) => minima[i] = entry,
            None => minima.push(entry),
        }
    }
    minima
}

/// The warning for an alternative minimum `alt` close in cost to the chosen one.
fn describe_ambiguity(model: &Model, best: &StaticMinimum, alt: &StaticMinimum, options: &StaticInitOptions) -> String {
    let n = model.nq;
    let differ: Vec<String> = (0..n)
        .filter(|&j| wrap_pi(alt.q_rad[j] - best.q_rad[j]).abs() > 1e-3)
        .map(|j| model.velocity_names().get(j).cloned().unwrap_or_else(|| format!("#{j}")))
        .collect();
    format!(
        "ambiguous static initialisation: two minima within Δcost {:.3} (< {}): chosen q = {} (cost {:.4}), \
         alternative q = {} (cost {:.4}); joints that differ: {}",
        alt.cost - best.cost,
        options.ambiguity_cost_delta,
        fmt_deg(&best.q_rad),
        best.cost,
        fmt_deg(&alt.q_rad),
        alt.cost,
        differ.join(", ")
    )
}

/// Each IMU's residual at the solution (`pred`: the predicted specific forces), with warnings for a
/// specific force whose norm is off |g| by more than 5 % or whose direction is off by more than 5°.
fn residuals(
    model: &Model,
    imus: &[StaticImu],
    pred: &[Vec3],
    prepared: &[Prepared],
    g_norm: f64,
    warnings: &mut Vec<String>,
) -> Vec<StaticImuResidual> {
    let mut residuals = Vec::with_capacity(imus.len());
    for ((imu, p), prep) in imus.iter().zip(pred).zip(prepared) {
        let e = imu.specific_force_mean_mps2 - p;
        let fm = imu.specific_force_mean_mps2;
        let tilt = fm.cross(p).norm().atan2(fm.dot(p));
        let norm_error = fm.norm() - g_norm;
        let frame_name = &model.frames[imu.frame].name;
        if norm_error.abs() > 0.05 * g_norm {
            warnings.push(format!(
                "IMU '{frame_name}': |f| = {:.3} m/s^2 differs from |g| = {g_norm:.3} m/s^2 by more than 5 %: not \
                 static, or accelerometer scale/bias error",
                fm.norm()
            ));
        }
        if tilt > 5f64.to_radians() {
            warnings.push(format!(
                "IMU '{frame_name}': measured and predicted specific force differ by {:.2} deg at the solution \
                 (IMU registration or model error?)",
                tilt.to_degrees()
            ));
        }
        residuals.push(StaticImuResidual {
            frame: imu.frame,
            predicted_mps2: *p,
            residual_mps2: e,
            tilt_error_rad: tilt,
            norm_error_mps2: norm_error,
            chi2: e.dot(&(prep.w * e)),
        });
    }
    residuals
}

/// Each IMU's gyro bias (its mean gyro over the window), with a warning for one above 0.05 rad/s.
fn gyro_biases(model: &Model, imus: &[StaticImu], warnings: &mut Vec<String>) -> Vec<Option<GyroBias>> {
    imus.iter()
        .map(|imu| {
            imu.gyro_mean_radps.map(|b| {
                if b.norm() > 0.05 {
                    let name = &model.frames[imu.frame].name;
                    let mut s = String::new();
                    let _ = write!(s, "IMU '{name}': mean gyro {:.4} rad/s is large for a bias: not static?", b.norm());
                    warnings.push(s);
                }
                GyroBias {
                    frame: imu.frame,
                    bias_radps: b,
                    std_radps: imu
                        .gyro_sample_cov_radps2sq
                        .map(|c| c.diagonal().map(|v| (v.max(0.0) / imu.gyro_sample_count.max(1) as f64).sqrt())),
                }
            })
        })
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use std::path::{Path, PathBuf};

    use kinefuse_model::{forward_kinematics_acc, imu_reading, load_urdf, load_urdf_locked, parse_urdf};

    use super::*;

    const G_Y_DOWN: [f64; 3] = [0.0, -9.81, 0.0];
    const Q_TRUE: [f64; 6] = [0.3, 0.5, -0.4, 0.8, 0.2, -0.6];

    fn tcma() -> Option<PathBuf> {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/tcma");
        if p.is_dir() {
            Some(p)
        } else {
            eprintln!("skipping: {} not found", p.display());
            None
        }
    }

    /// The KUKA model as the config crate builds it: every joint but Rotation6_7 estimated, Rotation6_7
    /// locked at 0 (already `fixed` in the TCMA URDFs), gravity (0, −9.81, 0).
    fn kuka_model(urdf: &Path) -> Model {
        let full = load_urdf(urdf).unwrap();
        let model = if full.velocity_names().iter().any(|n| n == "Rotation6_7") {
            load_urdf_locked(urdf, &[("Rotation6_7".to_string(), 0.0)]).unwrap()
        } else {
            full
        };
        assert_eq!(model.nq, 6);
        model.with_gravity(Vec3::from(G_Y_DOWN))
    }

    fn kuka_frames(model: &Model) -> Vec<FrameIndex> {
        (1..=6).map(|k| model.frame_id(&format!("imu_link_{k}")).unwrap()).collect()
    }

    /// Ideal specific forces at rest through the model's own IMU model (`imu_reading`), independent of the
    /// solver's `R_world_imuᵀ (−g)`.
    fn exact_forces(model: &Model, q: &[f64], frames: &[FrameIndex]) -> Vec<Vec3> {
        let mut data = Data::new(model);
        let z = vec![0.0; model.nv];
        forward_kinematics_acc(model, &mut data, q, &z, &z).unwrap();
        frames.iter().map(|&f| imu_reading(model, &data, f).unwrap().specific_force_mps2).collect()
    }

    /// xorshift64* + Box–Muller.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let (u, v) = (self.uniform(), self.uniform());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        }
        fn vec3(&mut self, std: f64) -> Vec3 {
            Vec3::new(self.normal(), self.normal(), self.normal()) * std
        }
    }

    /// Minimal CSV reader: header + numeric rows, empty field = NaN.
    fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
        let text = std::fs::read_to_string(path).unwrap();
        let mut lines = text.lines();
        let header = lines.next().unwrap().split(',').map(|s| s.trim().to_string()).collect();
        let rows = lines
            .filter(|l| !l.trim().is_empty())
            .map(|l| l.split(',').map(|s| s.trim().parse().unwrap_or(f64::NAN)).collect())
            .collect();
        (header, rows)
    }

    fn column(header: &[String], name: &str) -> usize {
        header.iter().position(|h| h == name).unwrap_or_else(|| panic!("column {name} missing"))
    }

    /// `(times_s, gyro per IMU, accel per IMU)` of an imu.csv for the given IMU names.
    fn read_imus(path: &Path, names: &[String]) -> (Vec<f64>, Vec<Vec<Vec3>>, Vec<Vec<Vec3>>) {
        let (h, rows) = read_csv(path);
        let t = rows.iter().map(|r| r[column(&h, "time_s")]).collect();
        let series = |name: &str, kind: char| -> Vec<Vec3> {
            let c: Vec<usize> = ['x', 'y', 'z'].iter().map(|a| column(&h, &format!("{name}_{kind}{a}"))).collect();
            rows.iter().map(|r| Vec3::new(r[c[0]], r[c[1]], r[c[2]])).collect()
        };
        let gyro = names.iter().map(|n| series(n, 'g')).collect();
        let acc = names.iter().map(|n| series(n, 'a')).collect();
        (t, gyro, acc)
    }

    fn static_imus(frames: &[FrameIndex], gyro: &[Vec<Vec3>], acc: &[Vec<Vec3>], w: &Range<usize>) -> Vec<StaticImu> {
        frames
            .iter()
            .enumerate()
            .map(|(k, &f)| StaticImu::from_samples(f, &gyro[k][w.clone()], &acc[k][w.clone()]).unwrap())
            .collect()
    }

    #[test]
    fn static_init_jacobian_matches_finite_differences() {
        let Some(root) = tcma() else { return };
        let model = kuka_model(&root.join("models/iiwa7.urdf"));
        let frames = kuka_frames(&model);
        let prior = vec![0.1; 6];
        let mut p = Problem {
            model: &model,
            data: Data::new(&model),
            jac: Matrix6xX::zeros(6),
            imus: frames.iter().map(|&frame| Prepared { frame, f_meas: Vec3::zeros(), w: Mat3::identity() }).collect(),
            prior_q: &prior,
            prior_info: vec![1.0; 6],
            revolute: vec![true; 6],
            free: vec![true; 6],
            up_mps2: -model.gravity,
        };
        // With f_meas = 0 and W = I: rhs = −Σ Aᵀ f_pred − (q − q_prior) = −½ ∂cost/∂q.
        let ev = p.evaluate(&Q_TRUE).unwrap();
        let h = 1e-6;
        for j in 0..6 {
            let (mut qp, mut qm) = (Q_TRUE.to_vec(), Q_TRUE.to_vec());
            qp[j] += h;
            qm[j] -= h;
            let grad = (p.cost(&qp).unwrap() - p.cost(&qm).unwrap()) / (2.0 * h);
            assert!((grad + 2.0 * ev.rhs[j]).abs() < 1e-5 * (1.0 + grad.abs()), "joint {j}: {grad} vs {}", ev.rhs[j]);
        }
        // Predicted forces equal the model's IMU model.
        let pred = p.predicted(&Q_TRUE).unwrap();
        for (a, b) in pred.iter().zip(exact_forces(&model, &Q_TRUE, &frames)) {
            assert!((a - b).norm() < 1e-12);
        }
    }

    #[test]
    fn static_init_kuka_exact_recovers_q() {
        let Some(root) = tcma() else { return };
        let model = kuka_model(&root.join("models/iiwa7.urdf"));
        let frames = kuka_frames(&model);
        let f = exact_forces(&model, &Q_TRUE, &frames);
        let imus: Vec<StaticImu> = frames.iter().zip(&f).map(|(&fr, &fm)| StaticImu::new(fr, fm)).collect();
        let mut q_prior = vec![0.0; 6];
        q_prior[0] = Q_TRUE[0];
        let prior = JointPrior::uniform(q_prior, 1.0);
        let opts = StaticInitOptions { force_floor_std_mps2: 1e-3, ..Default::default() };
        let r = solve_static_init(&model, &imus, &prior, &opts).unwrap();
        for j in 0..6 {
            assert!((r.q0_rad[j] - Q_TRUE[j]).abs() < 1e-6, "joint {j}: {} vs {}", r.q0_rad[j], Q_TRUE[j]);
        }
        assert_eq!(r.observable_by_gravity, [false, true, true, true, true, true], "{:?}", r.information_ratio);
        assert!(r.information_ratio[0] < 1e-9);
        assert!((r.std_rad[0] - 1.0).abs() < 1e-9, "unobservable joint keeps the prior std");
        assert!(r.residuals.iter().all(|x| x.residual_mps2.norm() < 1e-6 && x.tilt_error_rad < 1e-6));
        assert!(r.ambiguity.is_none(), "{:?}", r.ambiguity);
        assert!(r.gyro_biases.iter().all(Option::is_none));
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }

    #[test]
    fn static_init_kuka_noisy_recovers_q_and_gyro_bias() {
        let Some(root) = tcma() else { return };
        let model = kuka_model(&root.join("models/iiwa7.urdf"));
        let frames = kuka_frames(&model);
        let f = exact_forces(&model, &Q_TRUE, &frames);
        let mut rng = Rng(0x1234_5678_9abc_def1);
        let bias: Vec<Vec3> = (0..6).map(|_| rng.vec3(0.005)).collect();
        let imus: Vec<StaticImu> = (0..6)
            .map(|k| {
                let acc: Vec<Vec3> = (0..200).map(|_| f[k] + rng.vec3(0.01)).collect();
                let gyro: Vec<Vec3> = (0..200).map(|_| bias[k] + rng.vec3(0.002)).collect();
                StaticImu::from_samples(frames[k], &gyro, &acc).unwrap()
            })
            .collect();
        let mut q_prior = vec![0.0; 6];
        q_prior[0] = Q_TRUE[0];
        let prior = JointPrior::uniform(q_prior, 1.0);
        let r = solve_static_init(&model, &imus, &prior, &StaticInitOptions::default()).unwrap();
        let err_deg: Vec<f64> = (0..6).map(|j| (r.q0_rad[j] - Q_TRUE[j]).to_degrees()).collect();
        eprintln!(
            "noisy: error {err_deg:.4?} deg, std {:.4?} deg",
            r.std_rad.iter().map(|s| s.to_degrees()).collect::<Vec<_>>()
        );
        assert!(err_deg.iter().all(|e| e.abs() < 0.2), "{err_deg:?}");
        assert!(!r.observable_by_gravity[0] && r.observable_by_gravity[1..].iter().all(|&o| o));
        for k in 0..6 {
            let b = r.gyro_biases[k].as_ref().unwrap();
            let s = b.std_radps.unwrap();
            assert!((s - Vec3::repeat(0.002 / 200f64.sqrt())).amax() < 5e-5, "{s:?}");
            assert!((b.bias_radps - bias[k]).amax() < 5.0 * s.amax());
        }
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    }

    #[test]
    fn static_init_reports_ambiguous_minima() {
        // Joint a about x, joint b about z, one IMU on link b: (qa, qb) and (−qa, qb + π) give the same tilt.
        let urdf = r#"<robot name="amb"><link name="base"/>
          <link name="l1"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
          <link name="l2"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
          <link name="imu"/>
          <joint name="a" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="1 0 0"/>
            <limit lower="-3.1" upper="3.1" effort="1" velocity="1"/></joint>
          <joint name="b" type="revolute"><parent link="l1"/><child link="l2"/><axis xyz="0 0 1"/>
            <limit lower="-3.1" upper="3.1" effort="1" velocity="1"/></joint>
          <joint name="imu_j" type="fixed"><parent link="l2"/><child link="imu"/><origin rpy="0.1 0.2 0.3"/></joint>
        </robot>"#;
        let model = parse_urdf(urdf).unwrap();
        let frame = model.frame_id("imu").unwrap();
        let q = [0.5, 1.4];
        let f = exact_forces(&model, &q, &[frame]);
        let prior = JointPrior::uniform(vec![0.0, 0.0], 2.0);
        let opts = StaticInitOptions { force_floor_std_mps2: 1e-3, ..Default::default() };
        let r = solve_static_init(&model, &[StaticImu::new(frame, f[0])], &prior, &opts).unwrap();
        assert!(r.minima.len() >= 2, "{:?}", r.minima);
        let near =
            |m: &StaticMinimum, a: f64, b: f64| (m.q_rad[0] - a).abs() < 1e-5 && wrap_pi(m.q_rad[1] - b).abs() < 1e-5;
        assert!(r.minima.iter().any(|m| near(m, 0.5, 1.4)), "{:?}", r.minima);
        assert!(r.minima.iter().any(|m| near(m, -0.5, 1.4 - std::f64::consts::PI)), "{:?}", r.minima);
        // The prior (σ 2 rad) prefers |qb| = 1.4 over 1.74; both fit the data exactly.
        assert!((r.q0_rad[0] - 0.5).abs() < 1e-4 && (r.q0_rad[1] - 1.4).abs() < 1e-4, "{:?}", r.q0_rad);
        let msg = r.ambiguity.expect("ambiguity reported");
        assert!(msg.contains("ambiguous") && msg.contains("a, b"), "{msg}");
    }

    #[test]
    fn static_init_rejects_bad_input() {
        let model = parse_urdf(
            r#"<robot name="p"><link name="base"/>
            <link name="arm"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.001"/></inertial></link>
            <joint name="j" type="revolute"><parent link="base"/><child link="arm"/><axis xyz="1 0 0"/>
            <limit lower="-3" upper="3" effort="10" velocity="10"/></joint></robot>"#,
        )
        .unwrap();
        let imu = StaticImu::new(1, Vec3::new(0.0, 0.0, 9.81));
        let opts = StaticInitOptions::default();
        assert!(matches!(
            solve_static_init(&model, std::slice::from_ref(&imu), &JointPrior::uniform(vec![0.0; 2], 1.0), &opts),
            Err(StaticInitError::InvalidInput(_))
        ));
        assert!(matches!(
            solve_static_init(&model, std::slice::from_ref(&imu), &JointPrior::uniform(vec![0.0], 0.0), &opts),
            Err(StaticInitError::InvalidInput(_))
        ));
        assert!(matches!(
            solve_static_init(&model, &[StaticImu::new(99, Vec3::z())], &JointPrior::uniform(vec![0.0], 1.0), &opts),
            Err(StaticInitError::Model(_))
        ));
        let zero_floor = StaticInitOptions { force_floor_std_mps2: 0.0, ..Default::default() };
        assert!(matches!(
            solve_static_init(&model, std::slice::from_ref(&imu), &JointPrior::uniform(vec![0.0], 1.0), &zero_floor),
            Err(StaticInitError::InvalidInput(_))
        ));
        let r = solve_static_init(&model, &[imu], &JointPrior::uniform(vec![0.0], 1.0), &opts).unwrap();
        assert!(r.q0_rad[0].abs() < 1e-9 && r.observable_by_gravity[0]);
    }

    #[test]
    fn static_init_detects_synthetic_window() {
        let dt = 0.01;
        let n = 300;
        let t: Vec<f64> = (0..n).map(|i| i as f64 * dt).collect();
        let mut rng = Rng(7);
        // Samples 0..20 moving, 20..150 at rest, then moving again.
        let moving = |i: usize| !(20..150).contains(&i);
        let gyro: Vec<Vec<Vec3>> = (0..2)
            .map(|_| {
                (0..n)
                    .map(|i| if moving(i) { Vec3::new(0.5, 0.0, 0.0) } else { Vec3::repeat(0.003) + rng.vec3(0.002) })
                    .collect()
            })
            .collect();
        let acc: Vec<Vec<Vec3>> =
            (0..2).map(|_| (0..n).map(|_| Vec3::new(0.0, 9.81, 0.0) + rng.vec3(0.01)).collect()).collect();
        assert_eq!(detect_static_window(&t, &gyro, &acc, 0.03, 0.5).unwrap(), 20..150);
        // A translation without rotation (accel norm jump) inside the rest breaks the window.
        let mut acc2 = acc.clone();
        for a in &mut acc2[1][60..70] {
            *a += Vec3::new(0.0, 1.0, 0.0);
        }
        assert_eq!(detect_static_window(&t, &gyro, &acc2, 0.03, 0.5).unwrap(), 70..150);
        // NaN samples count as not static.
        let mut gyro3 = gyro.clone();
        gyro3[0][100] = Vec3::new(f64::NAN, 0.0, 0.0);
        assert_eq!(detect_static_window(&t, &gyro3, &acc, 0.03, 0.5).unwrap(), 20..100);
        // Too long a window required: the error names the threshold and the best candidate.
        let err = detect_static_window(&t, &gyro, &acc, 0.03, 2.0).unwrap_err();
        let msg = err.to_string();
        eprintln!("{msg}");
        assert!(msg.contains("0.03 rad/s") && msg.contains("samples 20..150"), "{msg}");
        let err = detect_static_window(&t, &gyro, &acc, 0.001, 0.5).unwrap_err();
        assert!(err.to_string().contains("no sample had every gyro norm below"), "{err}");
        assert!(matches!(detect_static_window(&t[1..], &gyro, &acc, 0.03, 0.5), Err(StaticInitError::InvalidInput(_))));
    }

    /// Solves one real trial from its detected static window; returns (window, result, error vs truth, rad).
    fn real_trial(
        model: &Model,
        imu_names: &[String],
        imu_csv: &Path,
        threshold_radps: f64,
        min_duration_s: f64,
        window_override: Option<Range<usize>>,
    ) -> (Vec<f64>, Range<usize>, Result<StaticInit, StaticInitError>) {
        let frames: Vec<FrameIndex> = imu_names.iter().map(|n| model.frame_id(n).unwrap()).collect();
        let (t, gyro, acc) = read_imus(imu_csv, imu_names);
        let w = match window_override {
            Some(w) => w,
            None => detect_static_window(&t, &gyro, &acc, threshold_radps, min_duration_s).unwrap(),
        };
        let imus = static_imus(&frames, &gyro, &acc, &w);
        let prior = JointPrior::uniform(vec![0.0; model.nq], 1.0);
        let r = solve_static_init(model, &imus, &prior, &StaticInitOptions::default());
        (t, w, r)
    }

    fn print_result(trial: &str, t: &[f64], w: &Range<usize>, r: &StaticInit, truth_rad: &[f64]) -> Vec<f64> {
        let err_deg: Vec<f64> = (0..truth_rad.len()).map(|j| (r.q0_rad[j] - truth_rad[j]).to_degrees()).collect();
        eprintln!(
            "{trial}: window {}..{} (t {:.3}..{:.3} s)\n  q0     {:8.3?} deg\n  truth  {:8.3?} deg\n  error  {:8.3?} deg\n  \
             std    {:8.3?} deg\n  observable {:?}  info ratio {:?}\n  tilt residual per IMU {:.2?} deg\n  \
             gyro bias norms {:.4?} rad/s\n  ambiguity {:?}\n  warnings {:#?}",
            w.start,
            w.end,
            t[w.start],
            t[w.end - 1],
            r.q0_rad.iter().map(|x| x.to_degrees()).collect::<Vec<_>>(),
            truth_rad.iter().map(|x| x.to_degrees()).collect::<Vec<_>>(),
            err_deg,
            r.std_rad.iter().map(|x| x.to_degrees()).collect::<Vec<_>>(),
            r.observable_by_gravity,
            r.information_ratio.iter().map(|x| format!("{x:.2e}")).collect::<Vec<_>>(),
            r.residuals.iter().map(|x| x.tilt_error_rad.to_degrees()).collect::<Vec<_>>(),
            r.gyro_biases.iter().map(|b| b.as_ref().map_or(f64::NAN, |b| b.bias_radps.norm())).collect::<Vec<_>>(),
            r.ambiguity,
            r.warnings
        );
        err_deg
    }

    /// `R_body_sensor_fitted` of one IMU from validation/kuka_imu_registration_check.json (tiny ad-hoc
    /// extraction: the object's keys appear in a fixed order).
    fn fitted_r_body_sensor(json: &str, trial: &str, imu: &str) -> Mat3 {
        let at = json.find(&format!("\"{trial}\"")).unwrap();
        let at = at + json[at..].find(&format!("\"{imu}\"")).unwrap();
        let at = at + json[at..].find("\"R_body_sensor_fitted\"").unwrap();
        let body = &json[at + json[at..].find('[').unwrap()..];
        let nums: Vec<f64> = body
            .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e' || c == 'E' || c == '+'))
            .filter(|x| !x.is_empty())
            .take(9)
            .map(|x| x.parse().unwrap())
            .collect();
        Mat3::from_row_slice(&nums)
    }

    #[test]
    fn static_init_kuka_real_trials() {
        let Some(root) = tcma() else { return };
        let names: Vec<String> = (1..=6).map(|k| format!("imu_link_{k}")).collect();
        for trial in ["kuka_T2", "kuka_T3", "kuka_T1"] {
            let dir = root.join("trials").join(trial);
            let urdf = if trial == "kuka_T1" { "models/iiwa7_markers.urdf" } else { "models/iiwa7.urdf" };
            let model = kuka_model(&root.join(urdf));
            let (eh, erows) = read_csv(&dir.join("encoders.csv"));
            let truth: Vec<f64> = (1..=6).map(|j| erows[0][column(&eh, &format!("q{j}"))]).collect();
            if trial == "kuka_T1" {
                // T1 moves from the first sample (link 1 at ~0.18 rad/s) and comes to rest at the end.
                let (t, gyro, acc) = read_imus(&dir.join("imu.csv"), &names);
                let w = detect_static_window(&t, &gyro, &acc, 0.03, 0.02).unwrap();
                assert!(t[w.start] > 10.0, "{trial}: {w:?}");
                let err = detect_static_window(
                    &t[..100],
                    &gyro.iter().map(|g| &g[..100]).collect::<Vec<_>>(),
                    &acc.iter().map(|a| &a[..100]).collect::<Vec<_>>(),
                    0.03,
                    0.02,
                )
                .unwrap_err();
                eprintln!("{trial}, first second: {err}");
                assert!(matches!(err, StaticInitError::NoStaticWindow { best: None, .. }), "{err}");
                // Truth: encoder mean over the window.
                let (t0, t1) = (t[w.start], t[w.end - 1]);
                let sel: Vec<&Vec<f64>> =
                    erows.iter().filter(|r| r[column(&eh, "time_s")] >= t0 && r[column(&eh, "time_s")] <= t1).collect();
                let truth: Vec<f64> = (1..=6)
                    .map(|j| sel.iter().map(|r| r[column(&eh, &format!("q{j}"))]).sum::<f64>() / sel.len() as f64)
                    .collect();
                let (t, w, r) = real_trial(&model, &names, &dir.join("imu.csv"), 0.0, 0.0, Some(w));
                let r = r.unwrap();
                let err = print_result(&format!("{trial} (final rest)"), &t, &w, &r, &truth);
                for j in 1..6 {
                    assert!(
                        !r.observable_by_gravity[j] || err[j].abs() < 5.0,
                        "{trial}: joint {}: {} deg",
                        j + 1,
                        err[j]
                    );
                }
                continue;
            }
            let (t, w, r) = real_trial(&model, &names, &dir.join("imu.csv"), 0.03, 0.02, None);
            let r = r.unwrap();
            let err = print_result(trial, &t, &w, &r, &truth);
            assert_eq!(w.start, 0, "{trial}: the robot is at rest at the start");
            assert!(!r.observable_by_gravity[0], "{trial}: vertical joint 1 cannot be observed");
            assert!(r.q0_rad[0].abs() < 1e-9, "{trial}: joint 1 keeps its prior");
            // Joints 2, 4 and 6 (horizontal axes near the home pose) are well observed; the published IMU
            // registration is off by several degrees on these trials (README caveat), so the bound is loose.
            for j in [1, 3, 5] {
                assert!(r.observable_by_gravity[j] && err[j].abs() < 20.0, "{trial}: joint {}: {} deg", j + 1, err[j]);
            }
            // Diagnostic only (the fitted registration was derived with the encoders): re-express links 2-6's
            // forces from the fitted sensor frames S' into the registered frames S, f_S = R_BSᵀ R_BS' f_S'.
            let check = std::fs::read_to_string(root.join("validation/kuka_imu_registration_check.json")).unwrap();
            let frames = kuka_frames(&model);
            let (t, gyro, acc) = read_imus(&dir.join("imu.csv"), &names);
            let mut imus = static_imus(&frames, &gyro, &acc, &w);
            for k in 1..6 {
                let r_fit = fitted_r_body_sensor(&check, trial, &names[k]);
                let r_reg = model.frames[frames[k]].placement.rotation;
                let c = r_reg.transpose() * r_fit;
                imus[k].specific_force_mean_mps2 = c * imus[k].specific_force_mean_mps2;
            }
            let prior = JointPrior::uniform(vec![0.0; 6], 1.0);
            let rc = solve_static_init(&model, &imus, &prior, &StaticInitOptions::default()).unwrap();
            print_result(
                &format!("{trial} with the encoder-fitted IMU registration (diagnostic)"),
                &t,
                &w,
                &rc,
                &truth,
            );
        }
    }

    #[test]
    fn static_init_pendulum_real_trials() {
        let Some(root) = tcma() else { return };
        let model = load_urdf(root.join("models/pendulum.urdf")).unwrap().with_gravity(Vec3::from(G_Y_DOWN));
        let names: Vec<String> = ["imu_upper", "imu_middle", "imu_lower"].iter().map(|s| s.to_string()).collect();
        for trial in ["pendulum_T1", "pendulum_T2", "pendulum_T3"] {
            let dir = root.join("trials").join(trial);
            let (t, w, r) = real_trial(&model, &names, &dir.join("imu.csv"), 0.04, 0.2, None);
            let r = r.unwrap();
            // Truth: marker IK (degrees, mocap clock = IMU clock) averaged over the window.
            let text = std::fs::read_to_string(dir.join("ik.mot")).unwrap();
            let body = text.split("endheader").nth(1).unwrap();
            let mut lines = body.lines().filter(|l| !l.trim().is_empty());
            let header: Vec<String> = lines.next().unwrap().split_whitespace().map(str::to_string).collect();
            let cols: Vec<usize> = (1..=3).map(|j| column(&header, &format!("q{j}"))).collect();
            let (t0, t1) = (t[w.start], t[w.end - 1]);
            let mut sum = [0.0; 3];
            let mut count = 0.0;
            for l in lines {
                let v: Vec<f64> = l.split_whitespace().map(|s| s.parse().unwrap()).collect();
                if v[0] >= t0 && v[0] <= t1 {
                    for j in 0..3 {
                        sum[j] += v[cols[j]].to_radians();
                    }
                    count += 1.0;
                }
            }
            let truth: Vec<f64> = sum.iter().map(|s| s / count).collect();
            let err = print_result(trial, &t, &w, &r, &truth);
            assert!(r.observable_by_gravity.iter().all(|&o| o), "{trial}: every pendulum axis is horizontal");
            assert!(err.iter().all(|e| e.abs() < 5.0), "{trial}: {err:?}");
        }
    }
}
