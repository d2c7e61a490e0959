//! The iterated extended Kalman filter (the paper's Alg. 1) with timestamps and missing data.
//!
//! Per step to time `t`:
//! 1. **Predict** `x̌ = Φ(x̂)` over `dt = t − t_prev` (RK4, τ constant) and `P̌ = G P̂ Gᵀ + Q·dt/dt_nominal`,
//!    `G = ∂Φ/∂x` by central differences at `x̂`. With `dt = 0` (a second measurement at the same time)
//!    nothing is predicted.
//! 2. **Gather** the rows that exist: every observation whose values are all finite, plus the virtual
//!    zero-torque rows in force at `t`. Absent rows are simply not stacked.
//! 3. **Iterate** (Gauss–Newton) `x⁽ⁱ⁺¹⁾ = x̌ + K (y − h(x⁽ⁱ⁾) − H (x̌ − x⁽ⁱ⁾))`, `K = P̌Hᵀ(HP̌Hᵀ + R)⁻¹`
//!    with `H = ∂h/∂x` at `x⁽ⁱ⁾`, for `max_iterations` or until the relative step is below `tolerance`.
//!    The algebra is faer's (`algebra`): `HP̌Hᵀ + R` is factorised by Cholesky, never inverted, or, with
//!    many more rows than states, the information form `(P̌⁻¹ + HᵀR⁻¹H)⁻¹` is used instead.
//! 4. **Covariance** once, from `H` of the last iteration, by the configured [`CovarianceUpdate`](crate::CovarianceUpdate).
//!
//! A non-positive-definite innovation covariance skips the update (the prediction is kept) and flags the
//! step; a non-finite prediction is an error that leaves the filter at its previous state.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use crate::error::EstimatorError;
use crate::integrity::Gate;
use crate::jacobian::{
    KinLevel, Row, Target, Worker, augmented_columns, base_tilt_columns, evaluate, jacobian, lever_columns,
    torque_columns,
};
use crate::process_noise::{NoiseScratch, add_process_noise};
use crate::sensor::SensorKind;
use crate::setup::{AdaptiveNoise, FilterSetup, MeasurementJacobian, ProcessJacobian};

mod algebra;
mod checkpoint;
mod coast;
mod innovations;
mod line_search;
mod monitor;
mod noise;

use algebra::KalmanAlgebra;
pub use checkpoint::Checkpoint;
pub use innovations::BlockInnovation;
use line_search::{LineSearch, Searched};
use monitor::IntegrityMonitor;
use noise::NoiseAdaptation;

/// A measurement of one sensor at the step's time. Only the first `dim` values are read; any non-finite
/// value (e.g. an occluded marker's NaN) makes the whole block absent.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    /// Sensor index in the setup.
    pub sensor: usize,
    /// Reading (SI units).
    pub values: [f64; 3],
}

impl Observation {
    /// A 3-row reading.
    #[must_use]
    pub fn vec3(sensor: usize, v: [f64; 3]) -> Self {
        Self { sensor, values: v }
    }
    /// A 1-row reading.
    #[must_use]
    pub fn scalar(sensor: usize, v: f64) -> Self {
        Self { sensor, values: [v, 0.0, 0.0] }
    }
}

/// Flags describing how a step went (bit set).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct StepStatus(pub u32);

impl StepStatus {
    /// No rows at this step: the estimate is the prediction.
    pub const PREDICT_ONLY: u32 = 1;
    /// Some observations had non-finite values and were left out.
    pub const DROPPED_NON_FINITE: u32 = 2;
    /// The innovation covariance was not positive definite: the update was skipped.
    pub const UPDATE_SKIPPED: u32 = 4;
    /// The iterations stopped before `max_iterations`: a whole step below `tolerance` or `tolerance_sigma`.
    pub const CONVERGED_EARLY: u32 = 8;
    /// Some measurement blocks failed the innovation gate and were left out ([`StepReport::rejected`]).
    pub const GATED: u32 = 16;
    /// The posterior covariance had a non-positive or non-finite diagonal; the prediction's was kept.
    pub const COVARIANCE_REPAIRED: u32 = 32;
    /// A joint angle left the model's limits and was clamped.
    pub const LIMIT_CLAMPED: u32 = 64;
    /// Persistently large innovations: the joint-state covariance was reset to the initial one.
    pub const RESET: u32 = 128;
    /// Step control ([`crate::FilterOptions::line_search`]) shortened a Gauss–Newton step, or stopped the
    /// iterations because no point along the step lowered the MAP cost.
    pub const STEP_SHORTENED: u32 = 256;
    /// Whether a flag is set.
    #[must_use]
    pub fn has(self, flag: u32) -> bool {
        self.0 & flag != 0
    }
}

/// What a step did.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct StepReport {
    /// Time of the estimate, s.
    pub t_s: f64,
    /// Rows stacked.
    pub rows: usize,
    /// Gauss–Newton iterations run.
    pub iterations: usize,
    /// Normalised innovation squared `νᵀ S⁻¹ ν` of the prior innovation (χ² with `rows` dof when consistent).
    pub nis: f64,
    /// Flags.
    pub status: StepStatus,
    /// Measurement blocks rejected by the innovation gate.
    pub rejected: usize,
}

#[derive(Debug)]
struct Workspace {
    workers: Vec<Worker>,
    /// Scratch of the exact (analytic) Jacobians.
    exact: crate::exact::ExactScratch,
    g: DMatrix<f64>,
    h: DMatrix<f64>,
    /// The Q factors used by the last prediction (adaptive τ random walk and q̇ process noise).
    q_scale_used: DVector<f64>,
    /// Scratch of the correlated process noise ([`crate::process_noise::TauWalk::Continuous`]).
    noise_scratch: NoiseScratch,
    p_pred: DMatrix<f64>,
    tmp_nn: DMatrix<f64>,
    a: DMatrix<f64>,
    r: DMatrix<f64>,
    /// S, its factor, the gain and the posterior (faer).
    alg: KalmanAlgebra,
    x_pred: DVector<f64>,
    x_it: DVector<f64>,
    x_new: DVector<f64>,
    dx: DVector<f64>,
    y: DVector<f64>,
    hx: DVector<f64>,
    nu: DVector<f64>,
    z: DVector<f64>,
    rows: Vec<Row>,
    kept: Vec<Row>,
    /// Step control of the iterations, when configured.
    ls: Option<LineSearch>,
}

impl Workspace {
    fn new(setup: &FilterSetup, cap: usize, par: faer::Par) -> Self {
        let n = setup.state_dim();
        let threads = setup.options.threads;
        Self {
            workers: (0..threads).map(|_| Worker::new(setup, cap)).collect(),
            exact: crate::exact::ExactScratch::new(setup),
            g: DMatrix::zeros(n, n),
            h: DMatrix::zeros(cap, n),
            q_scale_used: DVector::from_element(n, 1.0),
            noise_scratch: NoiseScratch::new(setup.nv()),
            p_pred: DMatrix::zeros(n, n),
            tmp_nn: DMatrix::zeros(n, n),
            a: DMatrix::zeros(n, n),
            r: DMatrix::zeros(cap, cap),
            alg: KalmanAlgebra::new(n, cap, par),
            x_pred: DVector::zeros(n),
            x_it: DVector::zeros(n),
            x_new: DVector::zeros(n),
            dx: DVector::zeros(n),
            y: DVector::zeros(cap),
            hx: DVector::zeros(cap),
            nu: DVector::zeros(cap),
            z: DVector::zeros(cap),
            rows: Vec::with_capacity(cap),
            kept: Vec::with_capacity(cap),
            ls: setup.options.line_search.then(|| LineSearch::new(n)),
        }
    }
    fn capacity(&self) -> usize {
        self.y.len()
    }
}

/// The step's stages that work on the workspace alone.
impl Workspace {
    /// `G = ∂Φ/∂x` at `x` over `dt` into `g`. Joint-state columns by central differences; the augmented
    /// states are random walks, so their columns are exactly the identity block of Φ (zero in J).
    fn process_jacobian(&mut self, setup: &FilterSetup, pool: Option<&rayon::ThreadPool>, x: &[f64], dt: f64) {
        let n = setup.state_dim();
        let base = setup.joint_state_dim();
        if n > base {
            self.g.columns_mut(base, n - base).fill(0.0);
        }
        match setup.options.process_jacobian {
            // Exact reaches here only when `exact_prediction` failed (M(q) not positive definite at a stage):
            // the reference path's columns instead.
            ProcessJacobian::Flow | ProcessJacobian::Exact => {
                jacobian(setup, &mut self.workers, pool, Target::Process { dt }, x, n, base, &mut self.g);
                // The base tilt moves gravity, so it drives q̈: its columns are not the identity (their own
                // diagonal is, exactly, after the loop below).
                base_tilt_columns(setup, &mut self.workers[0], Target::Process { dt }, x, n, &mut self.g);
                for i in base..n {
                    self.g[(i, i)] = 1.0;
                }
            }
            ProcessJacobian::Linearised => {
                // J = ∂f/∂x into g, then G = I + A(I + A/2(I + A/3(I + A/4))), A = J dt (Horner).
                jacobian(setup, &mut self.workers, pool, Target::Dynamics, x, n, base, &mut self.g);
                base_tilt_columns(setup, &mut self.workers[0], Target::Dynamics, x, n, &mut self.g);
                self.g *= dt;
                self.a.copy_from(&self.g);
                self.a /= 4.0;
                for i in 0..n {
                    self.a[(i, i)] += 1.0;
                }
                for div in [3.0, 2.0, 1.0] {
                    self.tmp_nn.gemm(1.0 / div, &self.g, &self.a, 0.0);
                    for i in 0..n {
                        self.tmp_nn[(i, i)] += 1.0;
                    }
                    std::mem::swap(&mut self.a, &mut self.tmp_nn);
                }
                std::mem::swap(&mut self.g, &mut self.a);
            }
        }
    }

    /// The exact path's prediction: the prior `x̌ = Φ(x)` into `x_pred` and `G` in one pass through the RK4
    /// stages (the same prior as [`evaluate`]'s to rounding: q̈ from `M⁻¹` instead of the articulated-body pass). `false` when `M(q)` is not positive definite at
    /// a stage: nothing usable was written and the caller takes the separate passes.
    fn exact_prediction(&mut self, setup: &FilterSetup, x: &[f64], dt: f64) -> bool {
        let n = setup.state_dim();
        let base = setup.joint_state_dim();
        let w = &mut self.workers[0];
        if !crate::exact::process_jacobian(setup, &mut w.data, &mut self.exact, x, dt, &mut w.plus, &mut self.g) {
            return false;
        }
        // The augmented states are random walks: carried over, identity columns (the base tilt's are not).
        w.plus[base..n].copy_from_slice(&x[base..n]);
        self.x_pred.as_mut_slice().copy_from_slice(&w.plus[..n]);
        if n > base {
            self.g.columns_mut(base, n - base).fill(0.0);
            self.g.view_mut((base, 0), (n - base, base)).fill(0.0);
        }
        base_tilt_columns(setup, &mut self.workers[0], Target::Process { dt }, x, n, &mut self.g);
        for i in base..n {
            self.g[(i, i)] = 1.0;
        }
        true
    }

    /// Stacks the rows present at `t_s` into `rows` and `y`: every observation whose values are all finite
    /// (others flag [`StepStatus::DROPPED_NON_FINITE`]), then the zero-torque rows in force. Returns the
    /// row count and the kinematics level the rows need.
    fn gather_rows(
        &mut self,
        setup: &FilterSetup,
        observations: &[Observation],
        t_s: f64,
        report: &mut StepReport,
    ) -> Result<(usize, KinLevel), EstimatorError> {
        let mut m = 0usize;
        self.rows.clear();
        let push = |ws: &mut Workspace, sensor: usize, vals: &[f64], m: &mut usize| {
            let d = vals.len();
            ws.rows.push(Row { sensor, offset: *m });
            ws.y.rows_mut(*m, d).copy_from_slice(vals);
            *m += d;
        };
        for o in observations {
            let Some(s) = setup.sensors.get(o.sensor) else {
                return Err(EstimatorError::UnknownSensor { index: o.sensor, count: setup.sensors.len() });
            };
            let vals = &o.values[..s.kind.dim()];
            if vals.iter().any(|v| !v.is_finite()) {
                report.status.0 |= StepStatus::DROPPED_NON_FINITE;
                continue;
            }
            push(self, o.sensor, vals, &mut m);
        }
        for (i, s) in setup.sensors.iter().enumerate() {
            if let SensorKind::ZeroTorque { from_s, .. } = s.kind
                && t_s >= from_s
            {
                push(self, i, &[0.0], &mut m);
            }
        }
        let level = self.rows.iter().fold(KinLevel::None, |level, r| {
            let k = &setup.sensors[r.sensor].kind;
            let need = if k.needs_acceleration() {
                KinLevel::Dynamics
            } else if k.needs_velocity() {
                KinLevel::Velocity
            } else if k.is_state_only() {
                KinLevel::None
            } else {
                KinLevel::Placement
            };
            level.max(need)
        });
        Ok((m, level))
    }

    /// `h(x⁽ⁱ⁾)` into `hx` and `H = ∂h/∂x` at `x⁽ⁱ⁾` into `h` (first `m` rows), by the configured
    /// [`MeasurementJacobian`], then the columns of the augmented states, lever arms and base tilt.
    fn linearise(&mut self, setup: &FilterSetup, pool: Option<&rayon::ThreadPool>, level: KinLevel, m: usize) {
        let base = setup.joint_state_dim();
        let exact =
            setup.options.measurement_jacobian == MeasurementJacobian::Exact && self.exact_measurement(setup, level, m);
        let target = Target::Measure { rows: &self.rows, level };
        let x = self.x_it.as_slice();
        if !exact {
            let w = &mut self.workers[0];
            evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, target, x, &mut w.plus);
            self.hx.rows_mut(0, m).copy_from_slice(&w.plus[..m]);
            match setup.options.measurement_jacobian {
                // Exact reaches here only when M(q) was not positive definite.
                MeasurementJacobian::Numeric | MeasurementJacobian::Exact => {
                    jacobian(setup, &mut self.workers, pool, target, x, m, base, &mut self.h);
                }
                MeasurementJacobian::ExactTorque => {
                    let nv = setup.nv();
                    jacobian(setup, &mut self.workers, pool, target, x, m, 2 * nv, &mut self.h);
                    if !torque_columns(setup, &mut self.workers[0], &self.rows, x, m, &mut self.h) {
                        jacobian(setup, &mut self.workers, pool, target, x, m, base, &mut self.h);
                    }
                }
            }
        }
        augmented_columns(setup, &self.rows, x, self.hx.as_slice(), m, &mut self.h);
        lever_columns(setup, &mut self.workers[0], target, &self.rows, x, &mut self.h);
        base_tilt_columns(setup, &mut self.workers[0], target, x, m, &mut self.h);
    }

    /// The exact path: H's joint-state columns at `x⁽ⁱ⁾` and, with accelerometer rows, `h(x⁽ⁱ⁾)` from the
    /// same ABA-derivative pass (it leaves the velocities and accelerations the sensors read: the readings
    /// are those of [`evaluate`] to rounding). `false` when `M(q)` is not positive definite.
    fn exact_measurement(&mut self, setup: &FilterSetup, level: KinLevel, m: usize) -> bool {
        let x = self.x_it.as_slice();
        let w = &mut self.workers[0];
        let ok = crate::exact::measurement_jacobian(
            setup,
            &mut w.data,
            &mut self.exact,
            &self.rows,
            level,
            x,
            m,
            &mut self.h,
        );
        if !ok {
            return false;
        }
        if level == KinLevel::Dynamics {
            for r in &self.rows {
                let s = &setup.sensors[r.sensor];
                s.predict(&setup.model, &w.data, x, &mut w.plus[r.offset..r.offset + s.kind.dim()]);
            }
        } else {
            let target = Target::Measure { rows: &self.rows, level };
            evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, target, x, &mut w.plus);
        }
        self.hx.rows_mut(0, m).copy_from_slice(&w.plus[..m]);
        true
    }

    /// `R` (block diagonal, with the adaptive-noise scales) of the first `m` rows, and its block factors
    /// for the information form.
    fn noise_covariance(&mut self, setup: &FilterSetup, noise_scale: &[[f64; 3]], t_s: f64, m: usize) {
        fill_r(setup, &self.rows, m, t_s, noise_scale, &mut self.r);
        self.alg.factor_noise(setup, &self.rows, &self.r, m);
    }

    /// The innovation covariance `S = H P̌ Hᵀ + R` of the first `m` rows at this linearisation (or, in the
    /// information form, `H L_P`).
    fn innovation_covariance(&mut self, m: usize) {
        self.alg.linearised(&self.h, &self.p_pred, &self.r, m);
    }

    /// The innovation gate at the prior (`ν = y − h(x̌)`, `S` of the first iteration): rejected blocks leave
    /// the step, the rows are compacted and `R`, `S` rebuilt for the rest. Returns the rows left.
    #[allow(clippy::too_many_arguments)]
    fn gate(
        &mut self,
        setup: &FilterSetup,
        monitor: &IntegrityMonitor,
        gate: &Gate,
        noise_scale: &[[f64; 3]],
        t_s: f64,
        m: usize,
        report: &mut StepReport,
    ) -> usize {
        let n = setup.state_dim();
        let (alg, r, y, hx) = (&self.alg, &self.r, &self.y, &self.hx);
        let block_nis = |o: usize, d: usize| block_mahalanobis(&alg.block(r, o, d), o, d, y.as_slice(), hx.as_slice());
        monitor.gate(gate, setup, &self.rows, block_nis, &mut self.kept);
        let rejected = self.rows.len() - self.kept.len();
        if rejected == 0 {
            return m;
        }
        report.rejected = rejected;
        report.status.0 |= StepStatus::GATED;
        let m = compact_rows(&mut self.rows, &self.kept, setup, &mut self.y, &mut self.hx, &mut self.h, n);
        report.rows = m;
        if m > 0 {
            self.noise_covariance(setup, noise_scale, t_s, m);
            self.innovation_covariance(m);
        }
        m
    }

    /// Step control ([`crate::FilterOptions::line_search`]) of the Gauss–Newton iterate just computed
    /// (`x_it`; the previous iterate is in `x_new`): accepted, shortened or rolled back. Returns whether
    /// the step was taken whole (a shortened one says nothing about convergence: the tolerance tests skip
    /// it), `None` when no point along the step lowered the cost and the iterations stop at the previous
    /// iterate (at the first iteration: the update is skipped). Without step control, `Some(true)`.
    fn controlled_step(&mut self, setup: &FilterSetup, level: KinLevel, report: &mut StepReport) -> Option<bool> {
        let Some(ls) = self.ls.as_mut().filter(|l| l.ready()) else { return Some(true) };
        let w = &mut self.workers[0];
        match ls.search(setup, w, (&self.rows, level), (&self.r, &self.y), &self.x_pred, &self.x_new, &mut self.x_it) {
            Searched::Accepted(0) => Some(true),
            Searched::Accepted(_) => {
                report.status.0 |= StepStatus::STEP_SHORTENED;
                Some(false)
            }
            Searched::Rejected => {
                report.status.0 |= StepStatus::STEP_SHORTENED;
                None
            }
        }
    }

    /// Whether the iterations may stop after the step just taken (`x_it` the new iterate, `x_new` the
    /// previous one): its relative size `step` below `tolerance`, or its largest component in prior standard
    /// deviations, `max_i |Δx_i| / √P̌_ii`, below `tolerance_sigma` (states with no prior variance left out).
    fn may_stop(&self, setup: &FilterSetup, step: f64) -> bool {
        let o = &setup.options;
        if o.tolerance > 0.0 && step < o.tolerance {
            return true;
        }
        if !(o.tolerance_sigma > 0.0) {
            return false;
        }
        let mut worst = 0.0_f64;
        for i in 0..self.x_it.len() {
            let var = self.p_pred[(i, i)];
            if var > 0.0 {
                worst = worst.max((self.x_it[i] - self.x_new[i]).abs() / var.sqrt());
            }
        }
        worst < o.tolerance_sigma
    }

    /// One Gauss–Newton step from `x_it` with this iteration's linearisation: the linearised innovation
    /// `ν = y − h(x⁽ⁱ⁾) − H (x̌ − x⁽ⁱ⁾)`, then `x⁽ⁱ⁺¹⁾ = x̌ + K ν` into `x_it` ([`KalmanAlgebra::gauss_newton`]);
    /// the prior NIS on the `first` iteration. Returns the relative step, `None` when the innovation
    /// covariance is not positive definite.
    fn gauss_newton_step(
        &mut self,
        setup: &FilterSetup,
        m: usize,
        first: bool,
        report: &mut StepReport,
    ) -> Option<f64> {
        let n = self.x_pred.len();
        self.dx.copy_from(&self.x_pred);
        self.dx -= &self.x_it;
        let mut nu = self.nu.rows_mut(0, m);
        nu.copy_from(&self.y.rows(0, m));
        nu -= &self.hx.rows(0, m);
        nu.gemv(-1.0, &self.h.view((0, 0), (m, n)), &self.dx, 1.0);
        let nis = self.alg.gauss_newton(setup, &self.rows, &self.nu, &self.x_pred, &mut self.x_new, m)?;
        if first {
            report.nis = nis;
        }
        let step = self.x_new.metric_distance(&self.x_it) / self.x_it.norm().max(1.0);
        std::mem::swap(&mut self.x_it, &mut self.x_new);
        Some(step)
    }
}

/// A running filter: state `x = (q, q̇, τ)`, covariance `P`, time. Create one per stream.
#[derive(Debug)]
pub struct Iekf {
    setup: Arc<FilterSetup>,
    x: DVector<f64>,
    p: DMatrix<f64>,
    t_s: f64,
    ws: Workspace,
    pool: Option<rayon::ThreadPool>,
    steps: u64,
    history: Option<History>,
    /// Adaptive measurement noise and process noise (τ, q̇).
    noise: NoiseAdaptation,
    /// Innovation gate, covariance checks and the NIS reset.
    monitor: IntegrityMonitor,
    /// The last step's per-block prior innovations, when recorded ([`Iekf::record_innovations`]).
    innovations: Option<Vec<BlockInnovation>>,
}

/// How the Gauss–Newton iterations ended.
enum Iterated {
    /// The last iterate is in `x_it`; `H`, `K` and `R` of the last iteration are in the workspace, with
    /// this many rows.
    Updated(usize),
    /// No usable update: `S` not positive definite, no iteration run, or a non-finite iterate.
    Skipped,
    /// Every block failed the innovation gate.
    AllGated,
}

/// What one filter step leaves for a fixed-interval smoother (see [`crate::smoother`]).
#[derive(Clone, Debug)]
pub struct HistoryStep {
    /// Time of the estimate, s.
    pub t_s: f64,
    /// Prior mean `x̌ = Φ(x̂_prev)`.
    pub x_prior: DVector<f64>,
    /// Posterior mean `x̂`.
    pub x_post: DVector<f64>,
    /// Posterior covariance `P̂`.
    pub p_post: DMatrix<f64>,
    /// Transition Jacobian `G` from the previous step, with the process-noise scale `dt/dt_nominal` of
    /// `Q`; `None` when nothing was predicted (`dt = 0`: `G = I`, `Q = 0`).
    pub transition: Option<(DMatrix<f64>, f64)>,
    /// Per-state factors on `Q` of this prediction when a process noise adapts
    /// ([`crate::AdaptiveNoise::torque`], [`crate::AdaptiveNoise::velocity`]); `None`: `Q` as configured.
    pub process_noise_scale: Option<DVector<f64>>,
}

/// The filter's stored linearisations: the initial `(x₀, P₀)` and one [`HistoryStep`] per step. Memory:
/// `2·N²+2·N` doubles per step for a state of dimension `N` (KUKA, N = 18: 5.5 kB per step), `N` more with an
/// adaptive process noise (τ or q̇).
#[derive(Clone, Debug)]
pub struct History {
    /// Initial time, s.
    pub t0_s: f64,
    /// Initial mean.
    pub x0: DVector<f64>,
    /// Initial covariance.
    pub p0: DMatrix<f64>,
    /// Steps in order.
    pub steps: Vec<HistoryStep>,
}

impl Iekf {
    /// A filter at time `t0_s` with state `x0` (length 3·nv) and covariance `p0` (3nv × 3nv).
    pub fn new(setup: Arc<FilterSetup>, x0: &[f64], p0: &DMatrix<f64>, t0_s: f64) -> Result<Self, EstimatorError> {
        let n = setup.state_dim();
        if x0.len() != n || p0.nrows() != n || p0.ncols() != n {
            return Err(EstimatorError::Setup(format!(
                "x0 must have {n} entries and P0 be {n}x{n} (got {} and {}x{})",
                x0.len(),
                p0.nrows(),
                p0.ncols()
            )));
        }
        if x0.iter().chain(p0.iter()).any(|v| !v.is_finite()) {
            return Err(EstimatorError::Setup("x0 and P0 must be finite".into()));
        }
        let pool = if setup.options.threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(setup.options.threads - 1)
                    .thread_name(|i| format!("kinefuse-jac-{i}"))
                    .build()
                    .map_err(|e| EstimatorError::Setup(format!("cannot start Jacobian threads: {e}")))?,
            )
        } else {
            None
        };
        let cap = setup.max_rows().max(1);
        let ws = Workspace::new(&setup, cap, faer::Par::Seq);
        let noise = NoiseAdaptation::new(setup.sensors.len(), n);
        let monitor = IntegrityMonitor::new(&setup.options.integrity, p0);
        Ok(Self {
            x: DVector::from_column_slice(x0),
            p: p0.clone(),
            t_s: t0_s,
            ws,
            pool,
            setup,
            steps: 0,
            history: None,
            noise,
            monitor,
            innovations: None,
        })
    }

    /// Starts keeping what a smoother needs from every following step ([`History`]), from the current
    /// estimate on. Off by default (it costs `2·N²` doubles per step).
    pub fn record_history(&mut self) {
        self.history = Some(History { t0_s: self.t_s, x0: self.x.clone(), p0: self.p.clone(), steps: Vec::new() });
    }

    /// The recorded history (`None` unless [`Iekf::record_history`] was called), leaving recording off.
    pub fn take_history(&mut self) -> Option<History> {
        self.history.take()
    }

    fn finish_step(&mut self, t_s: f64, predicted: bool, dt: f64) {
        self.t_s = t_s;
        self.steps += 1;
        if let Some(h) = &mut self.history {
            let transition = predicted.then(|| (self.ws.g.clone(), dt / self.setup.options.dt_nominal_s));
            let adapting = self.setup.options.adaptive_noise.as_ref().is_some_and(AdaptiveNoise::adapts_process);
            h.steps.push(HistoryStep {
                t_s,
                x_prior: self.ws.x_pred.clone(),
                x_post: self.x.clone(),
                p_post: self.p.clone(),
                transition,
                process_noise_scale: (predicted && adapting).then(|| self.ws.q_scale_used.clone()),
            });
        }
    }

    /// The setup.
    #[must_use]
    pub fn setup(&self) -> &Arc<FilterSetup> {
        &self.setup
    }
    /// Current state `(q, q̇, τ)`.
    #[must_use]
    pub fn state(&self) -> &DVector<f64> {
        &self.x
    }
    /// Current covariance.
    #[must_use]
    pub fn covariance(&self) -> &DMatrix<f64> {
        &self.p
    }
    /// Time of the current estimate, s.
    #[must_use]
    pub fn time_s(&self) -> f64 {
        self.t_s
    }
    /// Steps taken.
    #[must_use]
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Threads for the Kalman algebra (faer's `Par`): 1 (the default) runs it on the calling thread, more
    /// splits faer's kernels over rayon's global pool. The Jacobian columns have their own setting
    /// ([`crate::FilterOptions::threads`]).
    pub fn set_algebra_threads(&mut self, threads: usize) {
        self.ws.alg.set_par(if threads > 1 { faer::Par::rayon(threads) } else { faer::Par::Seq });
    }

    /// Predicts to `t_s` and updates with `observations` (all taken at `t_s`).
    pub fn step(&mut self, t_s: f64, observations: &[Observation]) -> Result<StepReport, EstimatorError> {
        if !t_s.is_finite() || t_s < self.t_s {
            return Err(EstimatorError::TimeWentBackwards { t_s, filter_t_s: self.t_s });
        }
        let setup = Arc::clone(&self.setup);
        let dt = t_s - self.t_s;
        let mut report = StepReport { t_s, ..StepReport::default() };
        if let Some(rec) = &mut self.innovations {
            rec.clear();
        }
        self.reserve_rows(observations)?;
        if dt > 0.0 {
            self.predict(t_s, dt)?;
        } else {
            self.ws.x_pred.copy_from(&self.x);
            self.ws.p_pred.copy_from(&self.p);
        }
        let (m, level) = self.ws.gather_rows(&setup, observations, t_s, &mut report)?;
        report.rows = m;
        if m == 0 {
            return Ok(self.finish_early(report, StepStatus::PREDICT_ONLY, dt));
        }
        self.ws.alg.begin(setup.options.covariance_update, m, &self.ws.p_pred);
        self.ws.noise_covariance(&setup, &self.noise.scale, t_s, m);
        let m = match self.iterate(m, level, t_s, &mut report) {
            Iterated::Updated(m) => m,
            Iterated::Skipped => return Ok(self.finish_early(report, StepStatus::UPDATE_SKIPPED, dt)),
            Iterated::AllGated => return Ok(self.finish_early(report, StepStatus::PREDICT_ONLY, dt)),
        };
        self.update_covariance(m);
        self.x.copy_from(&self.ws.x_it);
        if let Some(a) = &setup.options.adaptive_noise {
            self.adapt_noise(a, m, level, t_s, dt);
        }
        Ok(self.finish(report, dt))
    }

    /// Grows the workspace to the rows this step can carry at most, before anything is computed in it
    /// (only when one step repeats a sensor; never in the hot path otherwise).
    fn reserve_rows(&mut self, observations: &[Observation]) -> Result<(), EstimatorError> {
        let setup = &*self.setup;
        let mut needed = 0usize;
        for o in observations {
            let Some(spec) = setup.sensors.get(o.sensor) else {
                return Err(EstimatorError::UnknownSensor { index: o.sensor, count: setup.sensors.len() });
            };
            needed += spec.kind.dim();
        }
        needed += setup.sensors.iter().filter(|s| s.kind.is_virtual()).count();
        if needed > self.ws.capacity() {
            self.ws = Workspace::new(setup, needed.max(2 * self.ws.capacity()), self.ws.alg.par());
        }
        Ok(())
    }

    /// Prediction over `dt > 0`: `x̌ = Φ(x̂)`, `G`, and `P̌ = G P̂ Gᵀ + Q` (`Q` per nominal step scaled by
    /// `dt/dt_nominal` and the adaptive factors; with the continuous τ walk its correlated blocks from `G`,
    /// [`add_process_noise`]). A non-finite `x̌` is an error that leaves the filter at its previous state.
    fn predict(&mut self, t_s: f64, dt: f64) -> Result<(), EstimatorError> {
        let setup = &*self.setup;
        let n = setup.state_dim();
        let ws = &mut self.ws;
        // The exact path computes the prior and G in one pass through the RK4 stages.
        let fused = setup.options.process_jacobian == ProcessJacobian::Exact
            && ws.exact_prediction(setup, self.x.as_slice(), dt);
        if !fused {
            let w = &mut ws.workers[0];
            let x = self.x.as_slice();
            evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, Target::Process { dt }, x, &mut w.plus);
            ws.x_pred.as_mut_slice().copy_from_slice(&w.plus[..n]);
        }
        if ws.x_pred.iter().any(|v| !v.is_finite()) {
            return Err(EstimatorError::NonFiniteState { t_s });
        }
        if !fused {
            ws.process_jacobian(setup, self.pool.as_ref(), self.x.as_slice(), dt);
        }
        ws.alg.propagate(&ws.g, &self.p, &mut ws.p_pred);
        let scale = dt / setup.options.dt_nominal_s;
        let adapting = setup.options.adaptive_noise.as_ref().is_some_and(AdaptiveNoise::adapts_process);
        if adapting {
            ws.q_scale_used.copy_from(&self.noise.q_scale);
        }
        let q_scale = adapting.then_some(ws.q_scale_used.as_slice());
        add_process_noise(setup, &ws.g, scale, q_scale, &mut ws.noise_scratch, &mut ws.p_pred);
        Ok(())
    }

    /// Gauss–Newton iterations from the prior over the `m` gathered rows (`R` filled); the innovation
    /// gate runs on the first.
    fn iterate(&mut self, mut m: usize, level: KinLevel, t_s: f64, report: &mut StepReport) -> Iterated {
        let setup = &*self.setup;
        let ws = &mut self.ws;
        ws.x_it.copy_from(&ws.x_pred);
        let gate = setup.options.integrity.gate.as_ref().filter(|g| self.steps >= g.after_steps);
        let mut updated = false;
        for it in 0..setup.options.max_iterations {
            ws.linearise(setup, self.pool.as_ref(), level, m);
            ws.innovation_covariance(m);
            if it == 0
                && let Some(rec) = &mut self.innovations
            {
                ws.block_innovations(setup, rec);
            }
            if it == 0
                && let Some(g) = gate
            {
                m = ws.gate(setup, &self.monitor, g, &self.noise.scale, t_s, m, report);
                if let Some(rec) = &mut self.innovations {
                    innovations::mark_gated(rec, &ws.kept);
                }
                if m == 0 {
                    return Iterated::AllGated;
                }
            }
            if it == 0
                && let Some(ls) = &mut ws.ls
            {
                ls.begin(setup, &ws.p_pred, (&ws.rows, &ws.r), &ws.y, &ws.hx.as_slice()[..m]);
            }
            // At a later iteration H is already the new iterate's while K is the previous one's: that pair
            // cannot form a consistent covariance, so a failure skips the whole update.
            let Some(step) = ws.gauss_newton_step(setup, m, it == 0, report) else { return Iterated::Skipped };
            report.iterations = it + 1;
            updated = true;
            let Some(whole) = ws.controlled_step(setup, level, report) else {
                // No point along the first step lowered the cost: the update did not happen (P stays P̌).
                if it == 0 {
                    return Iterated::Skipped;
                }
                break;
            };
            if whole && ws.may_stop(setup, step) {
                if it + 1 < setup.options.max_iterations {
                    report.status.0 |= StepStatus::CONVERGED_EARLY;
                }
                break;
            }
        }
        if !updated || ws.x_it.iter().any(|v| !v.is_finite()) {
            return Iterated::Skipped;
        }
        Iterated::Updated(m)
    }

    /// Posterior covariance from the last iteration's linearisation, by the configured
    /// [`CovarianceUpdate`](crate::CovarianceUpdate) (or the information form, see [`KalmanAlgebra::begin`]).
    fn update_covariance(&mut self, m: usize) {
        let ws = &mut self.ws;
        let update = self.setup.options.covariance_update;
        let stacked = algebra::Stacked { rows: &ws.rows, h: &ws.h, r: &ws.r, m };
        ws.alg.posterior(update, &self.setup, stacked, &ws.p_pred, &mut self.p);
    }

    /// Adaptive noise after an update: `R` scales from the posterior residual `ε = y − h(x̂)` and
    /// `diag(H P̂ Hᵀ)` (`H` of the last iterate), and the τ random walk and q̇ process noise from their
    /// corrections.
    fn adapt_noise(&mut self, a: &AdaptiveNoise, m: usize, level: KinLevel, t_s: f64, dt: f64) {
        let setup = &*self.setup;
        let ws = &mut self.ws;
        // ε into nu, diag(H P̂ Hᵀ) into z: only when a sensor of this step adapts (`sensors = []` adapts
        // the process noise alone, and the m·n² of diag(H P̂ Hᵀ) would be spent for nothing).
        if ws.rows.iter().any(|r| a.applies_to(&setup.sensors[r.sensor].kind)) {
            let w = &mut ws.workers[0];
            let target = Target::Measure { rows: &ws.rows, level };
            evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, target, self.x.as_slice(), &mut w.plus);
            for i in 0..m {
                ws.nu[i] = ws.y[i] - w.plus[i];
            }
            ws.alg.diag_hph(&ws.h, &self.p, m, &mut ws.z);
            self.noise.adapt_measurement(setup, a, &ws.rows, ws.nu.as_slice(), ws.z.as_slice(), t_s);
        }
        if a.adapts_process() && dt > 0.0 {
            let prior = (&ws.x_pred, &ws.p_pred);
            self.noise.adapt_process(setup, a, dt, (&self.x, &self.p), prior, &ws.q_scale_used);
        }
    }

    /// Ends a step without an update: the estimate is the prediction, `flag` says why.
    fn finish_early(&mut self, mut report: StepReport, flag: u32, dt: f64) -> StepReport {
        self.x.copy_from(&self.ws.x_pred);
        self.p.copy_from(&self.ws.p_pred);
        report.status.0 |= flag;
        self.finish(report, dt)
    }

    /// The integrity checks, then the step is counted (and recorded for a smoother).
    fn finish(&mut self, mut report: StepReport, dt: f64) -> StepReport {
        self.check_integrity(&mut report);
        self.finish_step(report.t_s, dt > 0.0, dt);
        report
    }

    /// Divergence checks after an update (see [`crate::integrity`]).
    fn check_integrity(&mut self, report: &mut StepReport) {
        if self.monitor.check(&self.setup, &mut self.x, &mut self.p, &self.ws.p_pred, report) {
            // The τ random-walk adaptation warms up again after the covariance jump.
            self.noise.restart_torque_warmup();
        }
    }

    /// The adaptive factors on the τ random-walk variance per joint (1 without adaptation).
    #[must_use]
    pub fn torque_noise_scale(&self) -> Vec<f64> {
        let nv = self.setup.nv();
        self.noise.q_scale.as_slice()[2 * nv..3 * nv].to_vec()
    }

    /// The adaptive factors on the q̇ process-noise variance per joint (1 without adaptation).
    #[must_use]
    pub fn velocity_noise_scale(&self) -> Vec<f64> {
        let nv = self.setup.nv();
        self.noise.q_scale.as_slice()[nv..2 * nv].to_vec()
    }

    /// The adaptive-noise scale factors of a sensor's axes (1 without adaptation).
    #[must_use]
    pub fn noise_scale(&self, sensor: usize) -> Option<[f64; 3]> {
        self.noise.scale.get(sensor).copied()
    }

    /// Predicted readings `h(x)` of the given sensors at the current state (for residual reports),
    /// written to `out` in the order given (3 or 1 values each).
    pub fn predict_readings(&mut self, sensors: &[usize], out: &mut Vec<f64>) -> Result<(), EstimatorError> {
        out.clear();
        let setup = Arc::clone(&self.setup);
        let mut rows = Vec::with_capacity(sensors.len());
        let mut m = 0;
        for &s in sensors {
            let spec =
                setup.sensors.get(s).ok_or(EstimatorError::UnknownSensor { index: s, count: setup.sensors.len() })?;
            rows.push(Row { sensor: s, offset: m });
            m += spec.kind.dim();
        }
        out.resize(m, 0.0);
        let w = &mut self.ws.workers[0];
        evaluate(
            &setup,
            &mut w.data,
            &mut w.rk,
            &mut w.tau,
            Target::Measure { rows: &rows, level: KinLevel::Dynamics },
            self.x.as_slice(),
            out,
        );
        Ok(())
    }
}

/// Fills the block-diagonal `R` of the present rows (with the adaptive-noise scales).
fn fill_r(setup: &FilterSetup, rows: &[Row], m: usize, t_s: f64, noise_scale: &[[f64; 3]], r_mat: &mut DMatrix<f64>) {
    r_mat.view_mut((0, 0), (m, m)).fill(0.0);
    for r in rows {
        let s = &setup.sensors[r.sensor];
        let c = s.covariance_at(t_s);
        let d = s.kind.dim();
        r_mat.view_mut((r.offset, r.offset), (d, d)).copy_from(c);
        if setup.options.adaptive_noise.is_some() {
            let sc = &noise_scale[r.sensor];
            for i in 0..d {
                for j in 0..d {
                    r_mat[(r.offset + i, r.offset + j)] *= (sc[i] * sc[j]).sqrt();
                }
            }
        }
    }
}

/// `ν_bᵀ S_bb⁻¹ ν_b` of one block (`d` ≤ 3 rows from `offset`, `S_bb` given by its lower triangle),
/// `ν = y − hx`; ∞ when `S_bb` is not positive definite.
fn block_mahalanobis(s_bb: &[[f64; 3]; 3], offset: usize, d: usize, y: &[f64], hx: &[f64]) -> f64 {
    let mut a = [0.0; 9];
    let mut v = [0.0; 3];
    for i in 0..d {
        v[i] = y[offset + i] - hx[offset + i];
        for j in 0..=i {
            a[j * 3 + i] = s_bb[i][j];
        }
    }
    let mut l = faer::MatMut::from_column_major_slice_with_stride_mut(&mut a, d, d, 3);
    let mut z = faer::MatMut::from_column_major_slice_mut(&mut v[..d], d, 1);
    let mut buf = [std::mem::MaybeUninit::<u8>::uninit(); 256];
    if !crate::linalg::cholesky_in_place(l.as_mut(), faer::Par::Seq, faer::dyn_stack::MemStack::new(&mut buf)) {
        return f64::INFINITY;
    }
    faer::linalg::triangular_solve::solve_lower_triangular_in_place(l.as_ref(), z.as_mut(), faer::Par::Seq);
    (0..d).map(|i| z[(i, 0)] * z[(i, 0)]).sum()
}

/// Keeps only the `kept` blocks (in order): moves their rows of `y`, `hx` and `H` (first `n` columns) up,
/// rewrites `rows` with the new offsets and returns the new row count.
fn compact_rows(
    rows: &mut Vec<Row>,
    kept: &[Row],
    setup: &FilterSetup,
    y: &mut DVector<f64>,
    hx: &mut DVector<f64>,
    h: &mut DMatrix<f64>,
    n: usize,
) -> usize {
    rows.clear();
    let mut m = 0;
    for r in kept {
        let d = setup.sensors[r.sensor].kind.dim();
        if r.offset != m {
            for i in 0..d {
                y[m + i] = y[r.offset + i];
                hx[m + i] = hx[r.offset + i];
                for c in 0..n {
                    h[(m + i, c)] = h[(r.offset + i, c)];
                }
            }
        }
        rows.push(Row { sensor: r.sensor, offset: m });
        m += d;
    }
    m
}
