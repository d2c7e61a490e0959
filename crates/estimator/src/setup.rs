//! The immutable filter setup: model, sensors, noise and options (validated once).

use kinefuse_model::{Model, Vec3};
use nalgebra::{DMatrix, DVector};

use crate::error::EstimatorError;
use crate::sensor::{SensorKind, SensorSpec};

/// How the posterior covariance (and, for the information form, the gain) is formed. All forms agree
/// in exact arithmetic; they differ in cost and in rounding.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum CovarianceUpdate {
    /// [`Symmetric`](Self::Symmetric) up to twice as many rows as states, [`Information`](Self::Information)
    /// above: the cheaper of the two at every step.
    #[default]
    Auto,
    /// Joseph form `(I − KH) P̌ (I − KH)ᵀ + K R Kᵀ`: symmetric and positive semi-definite by construction
    /// whatever the gain's rounding.
    Joseph,
    /// `(I − KH) P̌`, as the published MATLAB code does (kept for reproduction studies).
    Simple,
    /// `P̌ − WᵀW` with `W = L⁻¹ H P̌`, `S = L Lᵀ`: one triangular solve and one symmetric rank-k update,
    /// exactly symmetric.
    Symmetric,
    /// Information form `P̂ = (P̌⁻¹ + HᵀR⁻¹H)⁻¹`, states × states instead of rows × rows (as `L_P M⁻¹ L_Pᵀ`,
    /// `M = I + BᵀB`, `B = L_R⁻¹ H L_P`); the gain from the same factors. Falls back to
    /// [`Symmetric`](Self::Symmetric) at a step whose `P̌` is not positive definite.
    Information,
}

/// How the process Jacobian `G = ∂Φ/∂x` is formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum ProcessJacobian {
    /// Central differences of the discrete RK4 step `Φ` itself (the reference; 2·3nv propagations).
    Flow,
    /// Central differences of the continuous dynamics `J = ∂f/∂x` at the prior, then RK4 applied to the
    /// linearisation: `G = I + A + A²/2 + A³/6 + A⁴/24`, `A = J dt` — the paper's `F = expm(J dt)` to fourth
    /// order, at a quarter of the dynamics evaluations.
    Linearised,
    /// Exact: the chain rule through the RK4 stages with the analytic ABA derivatives at each stage
    /// (`kinefuse_model::aba_derivatives`); the prior is the same as the numeric paths'. Base-tilt columns
    /// stay central differences. The default: on every TCMA trial it gives the numeric path's RMSD to
    /// 1e-8 ° / 1e-9 N m (`scripts/jacobian_compare.sh`).
    #[default]
    Exact,
}

/// How the measurement Jacobian `H = ∂h/∂x` is formed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum MeasurementJacobian {
    /// Central differences in every column (the reference).
    Numeric,
    /// Central differences for the q and q̇ columns; the τ columns exactly (`J_lin M⁻¹` for
    /// accelerometers, `±e_j` for torque rows): measurements are affine in τ at fixed (q, q̇).
    ExactTorque,
    /// Every joint-state column exactly, from one analytic derivative pass (ABA derivatives and frame
    /// velocity/acceleration derivatives); the augmented columns as on the other paths (biases,
    /// registrations and lever arms exact, base tilt by central differences). The default.
    #[default]
    Exact,
}

/// Numeric options of the filter.
#[derive(Clone, Debug, PartialEq)]
pub struct FilterOptions {
    /// Nominal sample period (s): the process noise is given per nominal step and scaled by `dt / dt_nominal`.
    pub dt_nominal_s: f64,
    /// Maximum Gauss–Newton iterations of the IEKF update (≥ 1).
    pub max_iterations: usize,
    /// Stop iterating when `‖x⁽ⁱ⁺¹⁾ − x⁽ⁱ⁾‖ / max(‖x⁽ⁱ⁾‖, 1)` is below this (0: always run all).
    pub tolerance: f64,
    /// Stop iterating when the step's largest component, in prior standard deviations (`|Δx_i| / √P̌_ii`),
    /// falls below this (0: off). Scale-free, unlike `tolerance`, which mixes the state's units.
    pub tolerance_sigma: f64,
    /// Step control of the iterations: accept a Gauss–Newton iterate only when the step's MAP cost
    /// `‖y − h(x)‖²_R⁻¹ + ‖x − x̌‖²_P̌⁻¹` does not rise, else halve the step (backtracking line search).
    /// For starts far from the solution; off by default (the plain IEKF, bit for bit).
    pub line_search: bool,
    /// RK4 sub-steps per prediction.
    pub substeps: usize,
    /// Variances of the process noise per nominal step, one per state: `[q (rad²); q̇ (rad²/s²); τ (N² m²);
    /// augmented states]`. With [`TauWalk::Continuous`](crate::TauWalk) `Q` also gets correlated q/q̇/τ
    /// blocks from the τ variances ([`crate::process_noise`]).
    pub process_noise: DVector<f64>,
    /// How the τ random walk enters `Q` (held within the sample, or a Wiener process correlated with q, q̇).
    pub tau_walk: crate::process_noise::TauWalk,
    /// Relative central-difference step: `h_j = step · max(|x_j|, 1)`.
    pub jacobian_step: f64,
    /// Worker threads for Jacobian columns (1 = sequential in the caller's thread).
    pub threads: usize,
    /// Subtract URDF `<dynamics damping>` · q̇ from the joint torque in the process and measurement models.
    pub joint_damping: bool,
    /// Posterior covariance form.
    pub covariance_update: CovarianceUpdate,
    /// Process Jacobian form.
    pub process_jacobian: ProcessJacobian,
    /// Measurement Jacobian form.
    pub measurement_jacobian: MeasurementJacobian,
    /// Measurement-noise adaptation (`None`: the configured covariances are used as they are).
    pub adaptive_noise: Option<AdaptiveNoise>,
    /// Innovation gating and divergence checks (off by default).
    pub integrity: crate::integrity::Integrity,
    /// Index of the two base-tilt states ([`BaseTilt`]), after every sensor block; `None`: the model's
    /// gravity direction is taken as exact.
    pub base_tilt_state: Option<usize>,
}

/// Two states `θ = (θ_a, θ_b)` (rad) that tilt the gravity of the model's world frame:
/// `g = Exp(θ_a e_a + θ_b e_b) g₀`, with `g₀` = [`Model::gravity`] and `e_a`, `e_b` the two world axes most
/// perpendicular to it, made orthogonal to `g₀` ([`BaseTilt::axes_for`]; X and Z for a Y-up world, X and
/// Y for Z-up). When every measurement is taken in the model's frames (IMUs, encoders; markers registered
/// to the robot base) this is the robot base tilted by `Exp(−θ)` against the true vertical, the case of a
/// robot on a table that is not level. A rotation about `g₀` changes nothing, so it has no state.
#[derive(Clone, Debug, PartialEq)]
pub struct BaseTilt {
    /// Index of `θ_a` (`θ_b` follows).
    pub state: usize,
    /// `e_a`, `e_b` (world frame, unit, orthogonal to `g₀` and to each other).
    pub axes: [Vec3; 2],
    /// `g₀`, m/s².
    pub gravity0_mps2: Vec3,
}

impl BaseTilt {
    /// The tilt axes for gravity `g0`: Gram–Schmidt of the two world axes least aligned with it, in axis
    /// order. `None` for a zero or non-finite `g0`.
    #[must_use]
    pub fn axes_for(g0: &Vec3) -> Option<[Vec3; 2]> {
        let n = g0.norm();
        if !(n > 0.0 && n.is_finite()) {
            return None;
        }
        let u = g0 / n;
        let mut world = [0usize, 1, 2];
        // The most aligned axis goes last; the other two keep their order (X before Y before Z).
        let most = (0..3).max_by(|&a, &b| u[a].abs().total_cmp(&u[b].abs())).unwrap_or(2);
        world.sort_by_key(|&k| usize::from(k == most));
        let unit = |k: usize| Vec3::from_fn(|i, _| if i == k { 1.0 } else { 0.0 });
        let a = unit(world[0]);
        let ea = (a - u * u.dot(&a)).normalize();
        let b = unit(world[1]);
        let eb = (b - u * u.dot(&b) - ea * ea.dot(&b)).normalize();
        Some([ea, eb])
    }

    /// Velocity indices of the joints that are the yaw gauge of the tilt: revolute joints on the world
    /// body whose axis is within `max_angle_rad` of gravity. Turning the whole model about the vertical
    /// changes no IMU reading, so such a joint's angle and the tilt's azimuth trade off exactly: with the
    /// tilt estimated, the joint's initial angle must be held (a tight prior) to fix the gauge.
    #[must_use]
    pub fn yaw_gauge_joints(model: &Model, max_angle_rad: f64) -> Vec<usize> {
        let n = model.gravity.norm();
        if n <= 0.0 {
            return Vec::new();
        }
        let up = -model.gravity / n;
        (1..model.njoints())
            .filter(|&j| model.parents[j] == 0)
            .filter_map(|j| match &model.joints[j] {
                kinefuse_model::JointModel::Revolute { axis, .. } => {
                    let a = model.joint_placements[j].rotation * axis;
                    (a.dot(&up).abs().min(1.0).acos() <= max_angle_rad).then_some(model.idx_v[j])
                }
                _ => None,
            })
            .collect()
    }

    /// Whether `sensors` observe the angle of joint `joint_v` (velocity index) other than through gravity:
    /// any marker (absolute positions) or an encoder on that joint. Then neither gauge of the tilt exists.
    #[must_use]
    pub fn angle_observed_directly(sensors: &[SensorSpec], joint_v: usize) -> bool {
        sensors.iter().any(|s| match s.kind {
            SensorKind::Marker { .. } => true,
            SensorKind::Encoder { joint } => joint == joint_v,
            _ => false,
        })
    }

    /// Gravity (world frame, m/s²) for the state `x`.
    #[inline]
    #[must_use]
    pub fn gravity(&self, x: &[f64]) -> Vec3 {
        let theta = self.axes[0] * x[self.state] + self.axes[1] * x[self.state + 1];
        crate::so3::exp_so3(&theta) * self.gravity0_mps2
    }
}

/// Residual-based covariance matching of the measurement noise: per sensor axis a scale `s_i` on the
/// configured variance, `R = D^½ R₀ D^½` with `D = diag(s)`, updated after every update from the posterior
/// residual `ε = y − h(x̂)` and `(H P̂ Hᵀ)_ii` (`E[εεᵀ] + H P̂ Hᵀ = R` for a consistent filter, and the
/// estimate is positive by construction, unlike the innovation form `ννᵀ − H P̌ Hᵀ`):
/// `s_i ← (1 − λ) s_i + λ (ε_i² + (H P̂ Hᵀ)_ii) / R₀,ii`, `λ = max(1/k, 1/window)` (k = updates of that
/// sensor after the warm-up), clamped to `[1/max_ratio, max_ratio]`. Scales start at 1; the new `R`
/// applies from the next step.
///
/// With `torque`, the τ random-walk intensity adapts the same way from the τ corrections of the updates:
/// τ's rows of `Φ` are the identity, so `P̌_ττ = P̂_ττ + Q_ττ` and, in steady state,
/// `E[Δτ Δτᵀ] = P̌_ττ − P̂_ττ = Q_ττ` with `Δτ = τ̂ − τ̌` (covariance matching of the process noise).
/// Per joint `s_j ← (1 − λ) s_j + λ Δτ_j² / Q₀,jj` (Q₀ for the step's `dt`), bounded as above; joints
/// configured with zero τ noise keep it.
///
/// With `velocity`, the q̇ process noise adapts by the same covariance matching from the q̇ corrections,
/// `Q̂ = Δq̇² + P̂ − (P̌ − Q_used)` (q̇'s rows of `Φ` are not the identity, but `P̌ − Q_used` is what `Φ`
/// carried over whatever it is). It absorbs what a τ held constant over each sample misses of the
/// within-sample torque change; joints configured with zero q̇ noise keep it.
#[derive(Clone, Debug, PartialEq)]
pub struct AdaptiveNoise {
    /// Memory in steps (λ ≥ 1/window).
    pub window_steps: f64,
    /// Bound on the scale factors.
    pub max_ratio: f64,
    /// Updates of a sensor before its scales move.
    pub warmup_steps: u64,
    /// Adapt gyroscopes.
    pub gyroscopes: bool,
    /// Adapt accelerometers.
    pub accelerometers: bool,
    /// Adapt markers.
    pub markers: bool,
    /// Adapt the τ random-walk intensity (process noise of the torque states).
    pub torque: bool,
    /// Adapt the process noise of the joint velocities.
    pub velocity: bool,
}

impl AdaptiveNoise {
    /// Whether any process noise adapts (τ or q̇).
    #[must_use]
    pub fn adapts_process(&self) -> bool {
        self.torque || self.velocity
    }

    /// Whether sensors of this kind adapt.
    #[must_use]
    pub fn applies_to(&self, kind: &SensorKind) -> bool {
        match kind {
            SensorKind::Gyroscope { .. } => self.gyroscopes,
            SensorKind::Accelerometer { .. } => self.accelerometers,
            SensorKind::Marker { .. } => self.markers,
            _ => false,
        }
    }
}

impl FilterOptions {
    /// Defaults for a model with `nv` joints sampled every `dt_nominal_s`: 2 iterations, RK4 in one step,
    /// τ random walk 1 (N m)² per step, [`CovarianceUpdate::Auto`], sequential Jacobians.
    #[must_use]
    pub fn new(nv: usize, dt_nominal_s: f64) -> Self {
        let mut q = DVector::zeros(3 * nv);
        q.rows_mut(2 * nv, nv).fill(1.0);
        Self {
            dt_nominal_s,
            max_iterations: 2,
            tolerance: 0.0,
            tolerance_sigma: 0.0,
            line_search: false,
            substeps: 1,
            process_noise: q,
            tau_walk: crate::process_noise::TauWalk::Step,
            jacobian_step: 6e-6,
            threads: 1,
            joint_damping: false,
            covariance_update: CovarianceUpdate::Auto,
            process_jacobian: ProcessJacobian::Flow,
            measurement_jacobian: MeasurementJacobian::Numeric,
            adaptive_noise: None,
            integrity: crate::integrity::Integrity::default(),
            base_tilt_state: None,
        }
    }
}

/// Model + sensors + options, checked for consistency. Shared (read-only) by every filter instance.
#[derive(Clone, Debug)]
pub struct FilterSetup {
    /// The multibody model (gravity set).
    pub model: Model,
    /// Sensors in stacking order.
    pub sensors: Vec<SensorSpec>,
    /// Options.
    pub options: FilterOptions,
    /// The base-tilt states, when estimated (`options.base_tilt_state`).
    pub base_tilt: Option<BaseTilt>,
    /// State dimension: `3·nv` joint states, then the augmented blocks (biases, registrations, base tilt).
    n_state: usize,
}

/// Checks the augmented-state blocks of the sensors and returns the state dimension. Every index from
/// 3·nv on belongs to exactly one 3-state block; a registration block may be shared by the gyroscope and the
/// accelerometer of one IMU frame, a bias block by nobody.
fn augmented_layout(nv: usize, sensors: &[SensorSpec]) -> Result<usize, EstimatorError> {
    #[derive(PartialEq)]
    enum Owner {
        Bias(usize),
        Rotation(usize),
        Lever(usize),
    }
    let base = 3 * nv;
    let mut blocks: Vec<(usize, Owner)> = Vec::new();
    for (k, s) in sensors.iter().enumerate() {
        let frame = match s.kind {
            SensorKind::Gyroscope { frame } | SensorKind::Accelerometer { frame } => Some(frame),
            _ => None,
        };
        if s.is_augmented() && frame.is_none() {
            return Err(EstimatorError::Setup(format!(
                "sensor '{}': only gyroscopes and accelerometers can have bias, registration or lever-arm states",
                s.name
            )));
        }
        if s.lever_state.is_some() && !matches!(s.kind, SensorKind::Accelerometer { .. }) {
            return Err(EstimatorError::Setup(format!(
                "sensor '{}': only accelerometers read a lever arm (a gyroscope reads the same ω anywhere on its body)",
                s.name
            )));
        }
        for (idx, owner) in [
            (s.bias_state, Owner::Bias(k)),
            (s.rotation_state, Owner::Rotation(frame.unwrap_or(usize::MAX))),
            (s.lever_state, Owner::Lever(k)),
        ] {
            let Some(i) = idx else { continue };
            if i < base {
                return Err(EstimatorError::Setup(format!(
                    "sensor '{}': augmented state index {i} overlaps the joint states 0..{base}",
                    s.name
                )));
            }
            match blocks.iter().find(|(j, _)| *j == i) {
                Some((_, o)) if *o == owner && matches!(owner, Owner::Rotation(_)) => {}
                Some(_) => {
                    return Err(EstimatorError::Setup(format!(
                        "sensor '{}': augmented state block {i} is already used by another sensor or frame",
                        s.name
                    )));
                }
                None => blocks.push((i, owner)),
            }
        }
    }
    blocks.sort_by_key(|(i, _)| *i);
    for (k, (i, _)) in blocks.iter().enumerate() {
        if *i != base + 3 * k {
            return Err(EstimatorError::Setup(format!(
                "augmented state blocks must be contiguous 3-state blocks from {base}: found one at {i}, expected {}",
                base + 3 * k
            )));
        }
    }
    Ok(base + 3 * blocks.len())
}

fn check_cov(name: &str, c: &DMatrix<f64>, dim: usize) -> Result<(), EstimatorError> {
    if c.nrows() != dim || c.ncols() != dim {
        return Err(EstimatorError::Setup(format!(
            "sensor '{name}': covariance is {}x{}, expected {dim}x{dim}",
            c.nrows(),
            c.ncols()
        )));
    }
    if c.iter().any(|v| !v.is_finite()) || (c - c.transpose()).amax() > 1e-12 * c.amax().max(1e-300) {
        return Err(EstimatorError::Setup(format!("sensor '{name}': covariance must be finite and symmetric")));
    }
    if !crate::linalg::is_positive_definite(crate::linalg::view(c, dim, dim)) {
        return Err(EstimatorError::Setup(format!("sensor '{name}': covariance is not positive definite")));
    }
    Ok(())
}

impl FilterSetup {
    /// Validates and bundles the parts.
    pub fn new(model: Model, sensors: Vec<SensorSpec>, options: FilterOptions) -> Result<Self, EstimatorError> {
        let n = model.nv;
        if model.nq != n {
            return Err(EstimatorError::Setup("models with nq ≠ nv (free-flyer bases) are not supported yet".into()));
        }
        let o = &options;
        if !(o.dt_nominal_s > 0.0 && o.dt_nominal_s.is_finite()) {
            return Err(EstimatorError::Setup(format!("dt_nominal_s must be > 0, got {}", o.dt_nominal_s)));
        }
        if o.max_iterations == 0 || o.substeps == 0 || o.threads == 0 {
            return Err(EstimatorError::Setup("iterations, substeps and threads must be ≥ 1".into()));
        }
        let mut n_state = augmented_layout(n, &sensors)?;
        let base_tilt = match o.base_tilt_state {
            None => None,
            Some(i) if i != n_state => {
                return Err(EstimatorError::Setup(format!(
                    "the base-tilt states must follow the sensor blocks: index {i}, expected {n_state}"
                )));
            }
            Some(state) => {
                let axes = BaseTilt::axes_for(&model.gravity).ok_or_else(|| {
                    EstimatorError::Setup("base tilt: the model's gravity is zero or non-finite".into())
                })?;
                n_state += 2;
                Some(BaseTilt { state, axes, gravity0_mps2: model.gravity })
            }
        };
        if o.process_noise.len() != n_state || o.process_noise.iter().any(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(EstimatorError::Setup(format!(
                "process noise must have {n_state} finite non-negative entries (3·nv = {} joint states + {} \
                 augmented), got {}",
                3 * n,
                n_state - 3 * n,
                o.process_noise.len()
            )));
        }
        if let Some(a) = &o.adaptive_noise
            && !(a.window_steps >= 1.0 && a.max_ratio >= 1.0 && a.window_steps.is_finite() && a.max_ratio.is_finite())
        {
            return Err(EstimatorError::Setup(format!(
                "adaptive noise: window_steps must be >= 1 and max_ratio >= 1, got {} and {}",
                a.window_steps, a.max_ratio
            )));
        }
        if let Some(g) = &o.integrity.gate {
            use crate::integrity::GateThreshold;
            for t in [g.markers, g.imus, g.joint_sensors].into_iter().flatten() {
                let ok = match t {
                    GateThreshold::Probability(p) => p > 0.5 && p < 1.0,
                    GateThreshold::Distance(d) => d > 0.0 && d.is_finite(),
                };
                if !ok {
                    return Err(EstimatorError::Setup(format!(
                        "gate threshold {t:?}: a probability in (0.5, 1) or a distance > 0"
                    )));
                }
            }
        }
        if let Some(r) = &o.integrity.nis_reset
            && !(r.window_steps > 0 && r.max_mean_nis_per_row > 0.0 && r.max_mean_nis_per_row.is_finite())
        {
            return Err(EstimatorError::Setup(format!("NIS reset {r:?}: window > 0 and bound > 0 required")));
        }
        if !(o.jacobian_step > 0.0 && o.jacobian_step < 1e-2) {
            return Err(EstimatorError::Setup(format!("jacobian_step must be in (0, 1e-2), got {}", o.jacobian_step)));
        }
        for s in &sensors {
            let dim = s.kind.dim();
            check_cov(&s.name, &s.covariance, dim)?;
            for (_, c) in &s.schedule {
                check_cov(&s.name, c, dim)?;
            }
            let frame_ok = |f: usize| f < model.frames.len();
            let joint_ok = |j: usize| j < n;
            let ok = match &s.kind {
                SensorKind::Gyroscope { frame } | SensorKind::Accelerometer { frame } => frame_ok(*frame),
                SensorKind::Marker { frame, .. } => frame_ok(*frame),
                SensorKind::ZeroTorque { joint, .. } | SensorKind::Encoder { joint } => joint_ok(*joint),
                SensorKind::TorqueSensor { joint, sign } => joint_ok(*joint) && sign.is_finite() && *sign != 0.0,
            };
            if !ok {
                return Err(EstimatorError::Setup(format!("sensor '{}': frame or joint index out of range", s.name)));
            }
        }
        Ok(Self { model, sensors, options, base_tilt, n_state })
    }

    /// Number of joints (velocity variables).
    #[must_use]
    pub fn nv(&self) -> usize {
        self.model.nv
    }

    /// State dimension: 3·nv joint states plus the augmented (bias, registration, base-tilt) states.
    #[must_use]
    pub fn state_dim(&self) -> usize {
        self.n_state
    }

    /// Number of joint states, 3·nv (the augmented states follow them).
    #[must_use]
    pub fn joint_state_dim(&self) -> usize {
        3 * self.model.nv
    }

    /// Whether any sensor reads augmented states.
    #[must_use]
    pub fn is_augmented(&self) -> bool {
        self.n_state > 3 * self.model.nv
    }

    /// Sum of all sensor dimensions (the largest possible measurement vector).
    #[must_use]
    pub fn max_rows(&self) -> usize {
        self.sensors.iter().map(|s| s.kind.dim()).sum()
    }

    /// Index of the sensor called `name`.
    #[must_use]
    pub fn sensor_index(&self, name: &str) -> Option<usize> {
        self.sensors.iter().position(|s| s.name == name)
    }

    pub(crate) fn damping(&self) -> Option<&[f64]> {
        self.options.joint_damping.then_some(self.model.damping.as_slice())
    }

    /// The process model's integration of one step of `dt_s` seconds with these options.
    pub(crate) fn integration(&self, dt_s: f64) -> crate::process::Integration<'_> {
        crate::process::Integration { dt_s, substeps: self.options.substeps, damping: self.damping() }
    }
}
