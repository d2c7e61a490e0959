//! The static solver: its inputs and settings, Levenberg–Marquardt from several starts, the distinct
//! minima, the covariance of `q0` and which joints gravity observes. What it reports besides (the result
//! types, per-IMU residuals, gyro biases, ambiguity) is in [`super::diagnostics`].

use kinefuse_estimator::linalg::Cholesky;
use kinefuse_model::{
    Data, FrameIndex, JointModel, Mat3, Model, ModelError, ReferenceFrame, Vec3, forward_kinematics, frame_jacobian,
    frame_placement,
};
use nalgebra::{DMatrix, DVector, Matrix3xX, Matrix6xX};

use super::*;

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
pub(super) fn mean_cov(v: &[Vec3]) -> (Vec3, Mat3, usize) {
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
/// Per-IMU data prepared for the solver.
pub(super) struct Prepared {
    pub(super) frame: FrameIndex,
    pub(super) f_meas: Vec3,
    pub(super) w: Mat3,
}

/// The solver's problem and scratch buffers.
pub(super) struct Problem<'a> {
    pub(super) model: &'a Model,
    pub(super) data: Data,
    pub(super) jac: Matrix6xX<f64>,
    pub(super) imus: Vec<Prepared>,
    pub(super) prior_q: &'a [f64],
    pub(super) prior_info: Vec<f64>,
    pub(super) revolute: Vec<bool>,
    /// Joints the solver may move (the others stay at their start value, the prior).
    pub(super) free: Vec<bool>,
    pub(super) up_mps2: Vec3,
}

pub(super) struct Evaluation {
    pub(super) cost: f64,
    /// Data part of the normal matrix, Σ AᵀWA.
    pub(super) h_data: DMatrix<f64>,
    /// Right-hand side Σ AᵀWe − P⁻¹(q − q_prior).
    pub(super) rhs: DVector<f64>,
}

pub(super) struct Outcome {
    pub(super) q: Vec<f64>,
    pub(super) cost: f64,
    pub(super) iterations: usize,
    pub(super) converged: bool,
}

pub(super) fn wrap_pi(x: f64) -> f64 {
    let y = (x + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if y <= -std::f64::consts::PI { y + std::f64::consts::TAU } else { y }
}

impl Problem<'_> {
    pub(super) fn nq(&self) -> usize {
        self.model.nq
    }

    /// Revolute joints wrapped to within ±π of the prior.
    pub(super) fn wrap(&self, q: &mut [f64]) {
        for j in 0..q.len() {
            if self.revolute[j] {
                q[j] = self.prior_q[j] + wrap_pi(q[j] - self.prior_q[j]);
            }
        }
    }

    pub(super) fn predicted(&mut self, q: &[f64]) -> Result<Vec<Vec3>, ModelError> {
        forward_kinematics(self.model, &mut self.data, q)?;
        self.imus
            .iter()
            .map(|imu| Ok(frame_placement(self.model, &self.data, imu.frame)?.rotation.tr_mul(&self.up_mps2)))
            .collect()
    }

    pub(super) fn prior_cost(&self, q: &[f64]) -> f64 {
        (0..q.len()).map(|j| (q[j] - self.prior_q[j]).powi(2) * self.prior_info[j]).sum()
    }

    pub(super) fn cost(&mut self, q: &[f64]) -> Result<f64, ModelError> {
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
    pub(super) fn evaluate(&mut self, q: &[f64]) -> Result<Evaluation, ModelError> {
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

    pub(super) fn normal_matrix(&self, h_data: &DMatrix<f64>) -> DMatrix<f64> {
        let mut h = h_data.clone();
        for j in 0..self.nq() {
            h[(j, j)] += self.prior_info[j];
        }
        h
    }

    /// Posterior covariance at an evaluation: the inverse normal matrix of the free joints; fixed joints
    /// keep their prior variance, uncorrelated.
    pub(super) fn covariance(&self, h_data: &DMatrix<f64>) -> Result<DMatrix<f64>, StaticInitError> {
        let mut h = self.normal_matrix(h_data);
        for j in 0..self.nq() {
            if !self.free[j] {
                h.row_mut(j).fill(0.0);
                h.column_mut(j).fill(0.0);
                h[(j, j)] = self.prior_info[j];
            }
        }
        Ok(Cholesky::of(&h).ok_or(StaticInitError::Singular)?.inverse())
    }

    /// Levenberg–Marquardt (Marquardt scaling) from `q_start`.
    pub(super) fn solve_from(&mut self, q_start: &[f64], opts: &StaticInitOptions) -> Result<Outcome, StaticInitError> {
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
            let Some(chol) = Cholesky::of(&damped) else { return Err(StaticInitError::Singular) };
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

pub(super) fn within_limits(model: &Model, q: &[f64]) -> bool {
    (0..q.len()).all(|j| {
        let (lo, hi) = (model.lower_limits[j], model.upper_limits[j]);
        !(lo.is_finite() && hi.is_finite() && lo < hi) || (q[j] >= lo - 1e-9 && q[j] <= hi + 1e-9)
    })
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
pub(super) fn check_static_init_inputs(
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
pub(super) fn prepare_imus(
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
        let positive_definite = Cholesky::of(&DMatrix::from_column_slice(3, 3, cov.as_slice())).is_some();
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
pub(super) fn revolute_joints(model: &Model) -> Vec<bool> {
    let mut r = vec![false; model.nq];
    for i in 1..model.njoints() {
        if matches!(model.joints[i], JointModel::Revolute { .. }) {
            r[model.idx_q[i]] = true;
        }
    }
    r
}

/// Per joint, how much the data add to the prior's information: `prior variance / variance − 1` (≥ 0).
pub(super) fn information_ratios(problem: &Problem<'_>, cov: &DMatrix<f64>) -> Vec<f64> {
    (0..problem.prior_info.len()).map(|j| (problem.prior_info[j].recip() / cov[(j, j)] - 1.0).max(0.0)).collect()
}

/// The solutions from every start, and what the first solution says about observability.
pub(super) struct Starts {
    /// The first is the start from the prior.
    pub(super) outcomes: Vec<Outcome>,
    stage1_ratio: Vec<f64>,
    stage1_observable: Vec<bool>,
}

/// Stage 1: every joint free, from the prior; decides which joints gravity observes. Stage 2 (with
/// `fix_unobservable_to_prior`): unobservable joints held at the prior, the others re-solved. Then, with
/// `try_flipped_starts`, starts with each observable revolute joint turned by ±π.
pub(super) fn solve_starts(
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
pub(super) fn distinct_minima(problem: &Problem<'_>, outcomes: &[Outcome]) -> Vec<(StaticMinimum, usize)> {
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
