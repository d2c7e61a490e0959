//! Exact (analytic) Jacobians: the process Jacobian `G = ∂Φ/∂x` by the chain rule through the RK4
//! stages, and the joint-state columns of the measurement Jacobian `H = ∂h/∂(q, q̇, τ)` from the
//! dynamics derivatives of `kinefuse_model` (Carpentier & Mansard). The augmented columns (biases,
//! registrations, lever arms, base tilt) are written by the functions of [`crate::jacobian`] as on the
//! numeric path.
//!
//! The accelerometer reads `f = α_lin + ω × ν_lin` (frame axes, gravity in `α`), which depends on `q̈`:
//! with `A = ∂f/∂q̈` (the frame Jacobian's linear rows) and the partials `P_x = ∂f/∂x` at fixed `q̈`,
//! `∂f/∂q = P_q + A ∂q̈/∂q`, `∂f/∂q̇ = P_q̇ + A ∂q̈/∂q̇`, `∂f/∂τ = A M⁻¹` — the last one is what makes the
//! torques observable.

use kinefuse_model::{Data, FrameDerivatives, Model, Vec3, aba_derivatives, kinematics_derivatives};
use nalgebra::{DMatrix, Matrix3, Matrix3xX};

use crate::jacobian::{KinLevel, Row};
use crate::process::{Rk4Scratch, Stage, effective_torque, propagate_with};
use crate::sensor::SensorKind;
use crate::setup::FilterSetup;
use crate::so3::{exp_so3, skew};

/// Scratch of the exact Jacobians, sized once from the setup.
#[derive(Clone, Debug)]
pub(crate) struct ExactScratch {
    fd: FrameDerivatives,
    /// The frame `fd` holds, within one [`measurement_jacobian`] call.
    fd_frame: Option<usize>,
    /// The RK4 stage points of the exact prediction ([`propagate_with`]).
    rk: Rk4Scratch,
    /// The process Jacobian's sensitivities through the stages.
    sens: Sensitivity,
    /// `∂q̈/∂q̇` with the damping term (measurement rows).
    av: DMatrix<f64>,
    /// Accelerometer partials (3 × nv): at fixed q̈ (`pq3`, `pv3`) and `A = ∂f/∂q̈`.
    pq3: Matrix3xX<f64>,
    pv3: Matrix3xX<f64>,
    a3: Matrix3xX<f64>,
    out3: Matrix3xX<f64>,
    /// The velocity columns of the joints supporting the current sensor's frame (the only non-zero
    /// columns of its frame Jacobian), capacity nv.
    cols: Vec<usize>,
    tau_eff: Vec<f64>,
    zero: Vec<f64>,
}

/// Sensitivities of the RK4 step to its initial joint state `x₀` (nv × 3nv each).
#[derive(Clone, Debug)]
struct Sensitivity {
    /// Of the current sub-step's start `(q, q̇)`.
    phi_q: DMatrix<f64>,
    phi_v: DMatrix<f64>,
    /// `∂k/∂x₀` of the last stage, and the sub-step's weighted sums of them.
    kq: DMatrix<f64>,
    kv: DMatrix<f64>,
    sum_q: DMatrix<f64>,
    sum_v: DMatrix<f64>,
    /// Stage point sensitivities.
    pq: DMatrix<f64>,
    pv: DMatrix<f64>,
    /// `∂q̈/∂q̇` with the damping term at the stage point.
    av: DMatrix<f64>,
}

impl ExactScratch {
    pub(crate) fn new(setup: &FilterSetup) -> Self {
        let n = setup.nv();
        let z = || DMatrix::zeros(n, 3 * n);
        Self {
            fd: FrameDerivatives::new(&setup.model),
            fd_frame: None,
            rk: Rk4Scratch::new(n),
            sens: Sensitivity {
                phi_q: z(),
                phi_v: z(),
                kq: z(),
                kv: z(),
                sum_q: z(),
                sum_v: z(),
                pq: z(),
                pv: z(),
                av: DMatrix::zeros(n, n),
            },
            av: DMatrix::zeros(n, n),
            pq3: Matrix3xX::zeros(n),
            pv3: Matrix3xX::zeros(n),
            a3: Matrix3xX::zeros(n),
            out3: Matrix3xX::zeros(n),
            cols: Vec::with_capacity(n),
            tau_eff: vec![0.0; n],
            zero: vec![0.0; n],
        }
    }
}

/// `dst += a · src`.
#[inline]
fn add_scaled(dst: &mut DMatrix<f64>, a: f64, src: &DMatrix<f64>) {
    dst.zip_apply(src, |d, x| *d += a * x);
}

/// `∂q̈/∂q̇` of the damped dynamics (`τ_eff = τ − D q̇`): `data.ddq_dv − M⁻¹ D`.
fn damped_av(data: &Data, damping: Option<&[f64]>, av: &mut DMatrix<f64>) {
    av.copy_from(&data.ddq_dv);
    if let Some(d) = damping {
        for (j, dj) in d.iter().enumerate() {
            if *dj != 0.0 {
                for i in 0..av.nrows() {
                    av[(i, j)] -= data.minv[(i, j)] * dj;
                }
            }
        }
    }
}

/// One RK4 prediction `x_out = Φ(x_in)` (through [`propagate_with`], the code of [`crate::process::propagate`], so the
/// same prior) and its exact Jacobian: rows and columns `0..3nv` of `g` (the τ rows are `[0 0 I]`).
/// Returns `false` when `M(q)` is not positive definite at a stage (`g` is then unusable).
pub(crate) fn process_jacobian(
    setup: &FilterSetup,
    data: &mut Data,
    s: &mut ExactScratch,
    x_in: &[f64],
    dt: f64,
    x_out: &mut [f64],
    g: &mut DMatrix<f64>,
) -> bool {
    let model = &setup.model;
    let n = model.nv;
    let damping = setup.damping();
    if let Some(t) = &setup.base_tilt {
        data.gravity = t.gravity(x_in);
    }
    let sens = &mut s.sens;
    sens.start(n);
    let ok = propagate_with(
        model,
        data,
        &mut s.rk,
        setup.integration(dt),
        &x_in[..3 * n],
        &mut x_out[..3 * n],
        |at, data, q, v, tau_eff| {
            if aba_derivatives(model, data, q, v, tau_eff).is_err() {
                return false;
            }
            sens.stage(data, damping, at);
            true
        },
    );
    if !ok {
        return false;
    }
    let s = &s.sens;
    g.view_mut((0, 0), (n, 3 * n)).copy_from(&s.phi_q);
    g.view_mut((n, 0), (n, 3 * n)).copy_from(&s.phi_v);
    let mut tau_rows = g.view_mut((2 * n, 0), (n, 3 * n));
    tau_rows.fill(0.0);
    for i in 0..n {
        tau_rows[(i, 2 * n + i)] = 1.0;
    }
    true
}

impl Sensitivity {
    /// `Φ = ([I 0 0], [0 I 0])` at the start of the step.
    fn start(&mut self, n: usize) {
        self.phi_q.fill(0.0);
        self.phi_v.fill(0.0);
        for i in 0..n {
            self.phi_q[(i, i)] = 1.0;
            self.phi_v[(i, n + i)] = 1.0;
        }
    }

    /// One stage, after the derivative pass of its point in `data`: its `K` (`stage_k`), added with the RK4
    /// weight (1, 2, 2, 1) to the sub-step's sums, which the last stage folds into `Φ += h/6 Σ w K`.
    fn stage(&mut self, data: &Data, damping: Option<&[f64]>, at: Stage) {
        if at.stage == 0 {
            self.sum_q.fill(0.0);
            self.sum_v.fill(0.0);
        }
        stage_k(self, data, damping, at.substep == 0, at.stage, at.c);
        let w = if at.stage == 0 || at.stage == 3 { 1.0 } else { 2.0 };
        add_scaled(&mut self.sum_q, w, &self.kq);
        add_scaled(&mut self.sum_v, w, &self.kv);
        if at.stage == 3 {
            // c = h at the last stage.
            add_scaled(&mut self.phi_q, at.c / 6.0, &self.sum_q);
            add_scaled(&mut self.phi_v, at.c / 6.0, &self.sum_v);
        }
    }
}

/// The stage's sensitivity `K = (P_v, A_q P_q + A_v P_v + [0 0 M⁻¹])` at its point `P = Φ + c K_prev` into
/// `s.kq`, `s.kv` (the derivative pass of the stage point in `data`). On the first sub-step
/// `Φ = ([I 0 0], [0 I 0])`: stage 0 needs no product (`K = ([0 I 0], [A_q A_v M⁻¹])`) and stage 1 only
/// `A_v P_v` (`A_q P_q = [A_q, c A_q, 0]`), 5 products of nv × nv by nv × 3nv per step instead of 8.
fn stage_k(s: &mut Sensitivity, data: &Data, damping: Option<&[f64]>, first: bool, stage: usize, c: f64) {
    damped_av(data, damping, &mut s.av);
    let n = s.av.nrows();
    if first && stage == 0 {
        s.kq.fill(0.0);
        for i in 0..n {
            s.kq[(i, n + i)] = 1.0;
        }
        s.kv.columns_mut(0, n).copy_from(&data.ddq_dq);
        s.kv.columns_mut(n, n).copy_from(&s.av);
        s.kv.columns_mut(2 * n, n).copy_from(&data.minv);
        return;
    }
    s.pv.copy_from(&s.phi_v);
    add_scaled(&mut s.pv, c, &s.kv);
    if first && stage == 1 {
        s.kq.copy_from(&s.pv);
        s.kv.gemm(1.0, &s.av, &s.pv, 0.0);
        s.kv.columns_mut(0, n).zip_apply(&data.ddq_dq, |k, a| *k += a);
        s.kv.columns_mut(n, n).zip_apply(&data.ddq_dq, |k, a| *k += c * a);
    } else {
        s.pq.copy_from(&s.phi_q);
        if stage > 0 {
            add_scaled(&mut s.pq, c, &s.kq);
        }
        s.kq.copy_from(&s.pv);
        s.kv.gemm(1.0, &data.ddq_dq, &s.pq, 0.0);
        s.kv.gemm(1.0, &s.av, &s.pv, 1.0);
    }
    s.kv.columns_mut(2 * n, n).zip_apply(&data.minv, |k, m| *k += m);
}

/// Writes columns `0..3nv` of the first `m` rows of `h` (the present `rows`) exactly at `x`. Returns
/// `false` (nothing usable written) when `M(q)` is not positive definite, so the caller can fall back to
/// numeric columns.
pub(crate) fn measurement_jacobian(
    setup: &FilterSetup,
    data: &mut Data,
    s: &mut ExactScratch,
    rows: &[Row],
    level: KinLevel,
    x: &[f64],
    m: usize,
    h: &mut DMatrix<f64>,
) -> bool {
    let model = &setup.model;
    let n = model.nv;
    if let Some(t) = &setup.base_tilt {
        data.gravity = t.gravity(x);
    }
    if !derivative_pass(setup, data, s, level, x) {
        return false;
    }
    damped_av(data, setup.damping(), &mut s.av);
    s.fd_frame = None;
    h.view_mut((0, 0), (m, 3 * n)).fill(0.0);
    for r in rows {
        let spec = &setup.sensors[r.sensor];
        match &spec.kind {
            SensorKind::Gyroscope { frame } => {
                if !frame_derivatives(model, data, s, *frame) {
                    return false;
                }
                let fd = &s.fd;
                s.out3.copy_from(&fd.dv_dq.fixed_rows::<3>(0));
                write_rotated(spec.rotation_state, x, &s.out3, h, r.offset, 0);
                s.out3.copy_from(&fd.dv_dv.fixed_rows::<3>(0));
                write_rotated(spec.rotation_state, x, &s.out3, h, r.offset, n);
            }
            SensorKind::Accelerometer { frame } => {
                if !frame_derivatives(model, data, s, *frame) {
                    return false;
                }
                accelerometer_rows(spec.lever_state, x, s);
                support_columns(model, *frame, &mut s.cols);
                // ∂f/∂q = P_q + A ∂q̈/∂q, ∂f/∂q̇ = P_q̇ + A ∂q̈/∂q̇, ∂f/∂τ = A M⁻¹.
                s.out3.copy_from(&s.pq3);
                add_support_product(&mut s.out3, &s.a3, &s.cols, &data.ddq_dq);
                write_rotated(spec.rotation_state, x, &s.out3, h, r.offset, 0);
                s.out3.copy_from(&s.pv3);
                add_support_product(&mut s.out3, &s.a3, &s.cols, &s.av);
                write_rotated(spec.rotation_state, x, &s.out3, h, r.offset, n);
                s.out3.fill(0.0);
                add_support_product(&mut s.out3, &s.a3, &s.cols, &data.minv);
                write_rotated(spec.rotation_state, x, &s.out3, h, r.offset, 2 * n);
            }
            SensorKind::Marker { frame, camera_m_world } => {
                marker_rows(model, data, *frame, camera_m_world, r.offset, h)
            }
            SensorKind::Encoder { joint } => h[(r.offset, *joint)] = 1.0,
            SensorKind::ZeroTorque { joint, .. } => h[(r.offset, 2 * n + joint)] = 1.0,
            SensorKind::TorqueSensor { joint, sign } => h[(r.offset, 2 * n + joint)] = *sign,
        }
    }
    true
}

/// The frame derivatives of `frame` from this derivative pass into `s.fd`, computed once for the
/// consecutive rows of one IMU (its gyroscope and accelerometer share the frame). `false` on an unknown frame.
fn frame_derivatives(model: &Model, data: &Data, s: &mut ExactScratch, frame: usize) -> bool {
    if s.fd_frame == Some(frame) {
        return true;
    }
    s.fd_frame = s.fd.compute(model, data, frame).is_ok().then_some(frame);
    s.fd_frame.is_some()
}

/// The velocity columns of the joints supporting `frame` into `cols` (no allocation: capacity nv).
fn support_columns(model: &Model, frame: usize, cols: &mut Vec<usize>) {
    cols.clear();
    cols.extend(model.supports[model.frames[frame].parent_joint].iter().map(|&l| model.idx_v[l]));
}

/// `out += A B` where the 3 × nv `A` is zero outside the columns `cols` (a frame Jacobian's supporting
/// joints): `3 |cols| nv` multiply-adds instead of `3 nv²` (the human's hand IMU: 17 of 38 columns).
fn add_support_product(out: &mut Matrix3xX<f64>, a: &Matrix3xX<f64>, cols: &[usize], b: &DMatrix<f64>) {
    for j in 0..b.ncols() {
        let bj = b.column(j);
        let mut acc = [out[(0, j)], out[(1, j)], out[(2, j)]];
        for &c in cols {
            let w = bj[c];
            for (r, acc_r) in acc.iter_mut().enumerate() {
                *acc_r += a[(r, c)] * w;
            }
        }
        for (r, acc_r) in acc.into_iter().enumerate() {
            out[(r, j)] = acc_r;
        }
    }
}

/// The derivative pass the present rows need: ABA derivatives with accelerometers (q̈ from the state's τ),
/// kinematics derivatives at q̈ = 0 otherwise (gyroscopes and markers do not read q̈).
fn derivative_pass(setup: &FilterSetup, data: &mut Data, s: &mut ExactScratch, level: KinLevel, x: &[f64]) -> bool {
    let model = &setup.model;
    let n = model.nv;
    let (q, rest) = x.split_at(n);
    let (qd, rest) = rest.split_at(n);
    match level {
        KinLevel::None => true,
        KinLevel::Dynamics => {
            effective_torque(&rest[..n], qd, setup.damping(), &mut s.tau_eff);
            aba_derivatives(model, data, q, qd, &s.tau_eff).is_ok()
        }
        KinLevel::Placement | KinLevel::Velocity => {
            // Velocity-level sensors need no M⁻¹; the ∂q̈ terms are unused (zero) for them.
            kinematics_derivatives(model, data, q, qd, &s.zero).is_ok()
        }
    }
}

/// The accelerometer's partials at fixed q̈ (`pq3`, `pv3`) and `A = ∂f/∂q̈` (`a3`) from `s.fd`, with the
/// lever arm `δp` when the sensor has one: `f' = f + α_ang × δp + ω × (ω × δp)`.
fn accelerometer_rows(lever_state: Option<usize>, x: &[f64], s: &mut ExactScratch) {
    let fd = &s.fd;
    let w = fd.v.angular;
    let wx = skew(&w);
    let vx = skew(&fd.v.linear);
    // f = α_lin + ω × ν_lin: ∂f = ∂α_lin − [ν_lin]× ∂ω + [ω]× ∂ν_lin.
    for (out, dv, da) in [(&mut s.pq3, &fd.dv_dq, &fd.da_dq), (&mut s.pv3, &fd.dv_dv, &fd.da_dv)] {
        out.copy_from(&da.fixed_rows::<3>(3));
        out.gemm(-1.0, &vx, &dv.fixed_rows::<3>(0), 1.0);
        out.gemm(1.0, &wx, &dv.fixed_rows::<3>(3), 1.0);
    }
    s.a3.copy_from(&fd.dv_dv.fixed_rows::<3>(3));
    if let Some(i) = lever_state {
        let d = Vec3::new(x[i], x[i + 1], x[i + 2]);
        let dx = skew(&d);
        let cw: Matrix3<f64> = skew(&w.cross(&d)) + wx * dx;
        for (out, dv, da) in [(&mut s.pq3, &fd.dv_dq, &fd.da_dq), (&mut s.pv3, &fd.dv_dv, &fd.da_dv)] {
            out.gemm(-1.0, &dx, &da.fixed_rows::<3>(0), 1.0);
            out.gemm(-1.0, &cw, &dv.fixed_rows::<3>(0), 1.0);
        }
        s.a3.gemm(-1.0, &dx, &fd.dv_dv.fixed_rows::<3>(0), 1.0);
    }
}

/// Writes `Exp(δ)ᵀ block` (or `block` without a registration state) into rows `row0..row0+3`, columns
/// `col0..col0+nv` of `h`.
fn write_rotated(
    rotation_state: Option<usize>,
    x: &[f64],
    block: &Matrix3xX<f64>,
    h: &mut DMatrix<f64>,
    row0: usize,
    col0: usize,
) {
    let n = block.ncols();
    let mut dst = h.view_mut((row0, col0), (3, n));
    match rotation_state {
        Some(i) => {
            let rt = exp_so3(&Vec3::new(x[i], x[i + 1], x[i + 2])).transpose();
            dst.gemm(1.0, &rt, block, 0.0);
        }
        None => dst.copy_from(block),
    }
}

/// Marker rows: `∂p/∂q_l = R_cam (S_l,lin + S_l,ang × p)` for the joints supporting the marker's body
/// (world motion subspaces from the derivative pass); markers do not depend on q̇ or τ.
fn marker_rows(
    model: &Model,
    data: &Data,
    frame: usize,
    camera_m_world: &kinefuse_model::Se3,
    row0: usize,
    h: &mut DMatrix<f64>,
) {
    let f = &model.frames[frame];
    let p = data.o_m_i[f.parent_joint].act_point(&f.placement.translation);
    for &l in &model.supports[f.parent_joint] {
        let s = &data.deriv.o_s[l];
        let col = camera_m_world.rotation * (s.linear + s.angular.cross(&p));
        let c = model.idx_v[l];
        for r in 0..3 {
            h[(row0 + r, c)] = col[r];
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::jacobian::{Target, Worker, all_rows, augmented_columns, jacobian, lever_columns};
    use crate::sensor::SensorSpec;
    use crate::setup::FilterOptions;
    use kinefuse_model::{Se3, load_urdf};
    use nalgebra::DVector;

    fn data_file(rel: &str) -> String {
        format!("{}/../../data/{rel}", env!("CARGO_MANIFEST_DIR"))
    }

    /// Every sensor kind on every `imu_step`-th frame of `model` (gyro, accelerometer, marker), encoders,
    /// torque rows; with `augmented`, registration, bias and lever-arm states on the IMUs.
    fn setup_for(model: Model, every: usize, augmented: bool, damping: bool) -> FilterSetup {
        let n = model.nv;
        let mut sensors = vec![];
        let mut next = 3 * n;
        let camera = Se3::from_xyz_rpy([0.1, -0.2, 0.3], [0.2, -0.4, 1.0]);
        let frames: Vec<usize> = (1..model.frames.len()).step_by(every).collect();
        for &frame in &frames {
            let mut g = SensorSpec::new("g", SensorKind::Gyroscope { frame }, DMatrix::identity(3, 3));
            let mut a = SensorSpec::new("a", SensorKind::Accelerometer { frame }, DMatrix::identity(3, 3));
            if augmented {
                g.rotation_state = Some(next);
                a.rotation_state = Some(next);
                a.bias_state = Some(next + 3);
                a.lever_state = Some(next + 6);
                next += 9;
            }
            sensors.push(g);
            sensors.push(a);
            sensors.push(SensorSpec::new(
                "m",
                SensorKind::Marker { frame, camera_m_world: camera },
                DMatrix::identity(3, 3),
            ));
        }
        for joint in (0..n).step_by(2) {
            sensors.push(SensorSpec::new("e", SensorKind::Encoder { joint }, DMatrix::identity(1, 1)));
            sensors.push(SensorSpec::new("z", SensorKind::ZeroTorque { joint, from_s: 0.0 }, DMatrix::identity(1, 1)));
            sensors.push(SensorSpec::new("t", SensorKind::TorqueSensor { joint, sign: -1.0 }, DMatrix::identity(1, 1)));
        }
        let mut opts = FilterOptions::new(n, 0.01);
        opts.process_noise = DVector::from_element(next, 1e-6);
        opts.joint_damping = damping;
        let mut model = model;
        if damping {
            model.damping = (0..n).map(|k| 0.1 + 0.05 * k as f64).collect();
        }
        FilterSetup::new(model, sensors, opts).unwrap()
    }

    fn state(setup: &FilterSetup, seed: u64) -> Vec<f64> {
        let mut s = seed;
        let mut r = |lo: f64, hi: f64| {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            lo + (hi - lo) * ((s >> 11) as f64 / (1u64 << 53) as f64)
        };
        let n = setup.nv();
        let mut x: Vec<f64> = (0..n).map(|_| r(-1.0, 1.0)).collect();
        x.extend((0..n).map(|_| r(-2.0, 2.0)));
        x.extend((0..n).map(|_| r(-5.0, 5.0)));
        // Augmented blocks: rotations of ~10°, biases, lever arms of a few cm.
        while x.len() < setup.state_dim() {
            x.push(r(-0.2, 0.2));
            x.push(r(-0.2, 0.2));
            x.push(r(-0.05, 0.05));
        }
        x.truncate(setup.state_dim());
        x
    }

    fn cases() -> Vec<(&'static str, FilterSetup)> {
        let g_y = Vec3::new(0.0, -9.81, 0.0);
        let pendulum = || load_urdf(data_file("tcma/models/pendulum.urdf")).unwrap().with_gravity(g_y);
        let iiwa = || load_urdf(data_file("reference/kuka_iiwa_model.urdf")).unwrap();
        let human = || load_urdf(data_file("human_opensim/human38.urdf")).unwrap();
        vec![
            ("pendulum", setup_for(pendulum(), 1, false, false)),
            ("pendulum+augmented+damping", setup_for(pendulum(), 2, true, true)),
            ("iiwa", setup_for(iiwa(), 1, false, true)),
            ("iiwa+augmented", setup_for(iiwa(), 2, true, false)),
            ("human38", setup_for(human(), 9, false, false)),
        ]
    }

    #[track_caller]
    fn assert_close_matrix(what: &str, exact: &DMatrix<f64>, numeric: &DMatrix<f64>, rows: usize, cols: usize) {
        let e = exact.view((0, 0), (rows, cols));
        let nu = numeric.view((0, 0), (rows, cols));
        let scale = nu.amax().max(1.0);
        let mut worst = (0.0, 0, 0);
        for r in 0..rows {
            for c in 0..cols {
                let d = (e[(r, c)] - nu[(r, c)]).abs();
                if d > worst.0 {
                    worst = (d, r, c);
                }
            }
        }
        assert!(
            worst.0 <= 2e-6 * scale,
            "{what}: max |exact − central difference| = {:e} at ({}, {}) (exact {}, numeric {}, scale {scale})",
            worst.0,
            worst.1,
            worst.2,
            e[(worst.1, worst.2)],
            nu[(worst.1, worst.2)]
        );
    }

    #[test]
    fn measurement_jacobian_matches_central_differences() {
        for (name, setup) in cases() {
            let ns = setup.state_dim();
            let (rows, m) = all_rows(&setup);
            let mut workers = vec![Worker::new(&setup, m)];
            let mut scratch = ExactScratch::new(&setup);
            for seed in [1, 2] {
                let x = state(&setup, seed);
                let target = Target::Measure { rows: &rows, level: KinLevel::Dynamics };
                let mut numeric = DMatrix::zeros(m, ns);
                jacobian(&setup, &mut workers, None, target, &x, m, ns, &mut numeric);
                let mut exact = DMatrix::from_element(m, ns, f64::NAN);
                let mut data = Data::new(&setup.model);
                assert!(measurement_jacobian(
                    &setup,
                    &mut data,
                    &mut scratch,
                    &rows,
                    KinLevel::Dynamics,
                    &x,
                    m,
                    &mut exact
                ));
                let w = &mut workers[0];
                let mut hx = vec![0.0; m];
                crate::jacobian::evaluate(&setup, &mut w.data, &mut w.rk, &mut w.tau, target, &x, &mut hx);
                augmented_columns(&setup, &rows, &x, &hx, m, &mut exact);
                lever_columns(&setup, w, target, &rows, &x, &mut exact);
                assert!(exact.iter().all(|v| v.is_finite()), "{name}: every column written");
                assert_close_matrix(&format!("{name} seed {seed} H"), &exact, &numeric, m, ns);
            }
        }
    }

    #[test]
    fn process_jacobian_matches_central_differences_of_the_rk4_step() {
        for (name, mut setup) in cases() {
            let ns = setup.state_dim();
            let n3 = setup.joint_state_dim();
            for substeps in [1, 3] {
                setup.options.substeps = substeps;
                let mut workers = vec![Worker::new(&setup, ns)];
                let mut scratch = ExactScratch::new(&setup);
                let x = state(&setup, 5);
                let dt = 0.01;
                let mut numeric = DMatrix::zeros(ns, ns);
                jacobian(&setup, &mut workers, None, Target::Process { dt }, &x, ns, n3, &mut numeric);
                let mut exact = DMatrix::zeros(ns, ns);
                let mut x_exact = vec![0.0; ns];
                let mut data = Data::new(&setup.model);
                assert!(process_jacobian(&setup, &mut data, &mut scratch, &x, dt, &mut x_exact, &mut exact));
                assert_close_matrix(&format!("{name} substeps {substeps} G"), &exact, &numeric, n3, n3);
                // The prior is the one of the numeric path's propagation to rounding (q̈ from `M⁻¹` in the
                // derivative pass, from the articulated-body pass in the numeric one).
                let w = &mut workers[0];
                let mut x_ref = vec![0.0; ns];
                crate::jacobian::evaluate(
                    &setup,
                    &mut w.data,
                    &mut w.rk,
                    &mut w.tau,
                    Target::Process { dt },
                    &x,
                    &mut x_ref,
                );
                for (i, (a, b)) in x_exact[..n3].iter().zip(&x_ref[..n3]).enumerate() {
                    assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0), "{name}: prior[{i}] {a:e} vs {b:e}");
                }
            }
        }
    }
}
