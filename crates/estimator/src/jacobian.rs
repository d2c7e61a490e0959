//! Central-difference Jacobians of the process and measurement functions, columns optionally in parallel.
//!
//! Column `j` is `(f(x + h_j e_j) − f(x − h_j e_j)) / (x_j⁺ − x_j⁻)` with `h_j = step · max(|x_j|, 1)`;
//! each worker owns a [`Data`] and scratch, so evaluating a column allocates nothing.

use kinefuse_model::{Data, forward_kinematics, forward_kinematics_vel};
use nalgebra::DMatrix;

use crate::process::{Rk4Scratch, dynamics_pass, propagate};
use crate::sensor::SensorKind;
use crate::setup::FilterSetup;

/// Every sensor of `setup` present once, stacked in order: the rows and their count (tests).
#[cfg(test)]
pub(crate) fn all_rows(setup: &FilterSetup) -> (Vec<Row>, usize) {
    let mut rows = vec![];
    let mut m = 0;
    for (i, s) in setup.sensors.iter().enumerate() {
        rows.push(Row { sensor: i, offset: m });
        m += s.kind.dim();
    }
    (rows, m)
}

/// One present measurement block: sensor index and its first row in the stacked vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Row {
    /// Sensor index in the setup.
    pub sensor: usize,
    /// Offset of its first row in `y`.
    pub offset: usize,
}

/// How much kinematics the present rows need.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum KinLevel {
    None,
    Placement,
    Velocity,
    Dynamics,
}

/// The function whose Jacobian is taken.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Target<'a> {
    /// `Φ(x)`: one prediction of length `dt` (s).
    Process { dt: f64 },
    /// The continuous dynamics `f(x) = (q̇, q̈(q, q̇, τ), 0)`.
    Dynamics,
    /// `h(x)` for the present rows.
    Measure { rows: &'a [Row], level: KinLevel },
}

/// Per-thread scratch.
#[derive(Clone, Debug)]
pub(crate) struct Worker {
    pub data: Data,
    pub rk: Rk4Scratch,
    pub x: Vec<f64>,
    pub plus: Vec<f64>,
    pub minus: Vec<f64>,
    pub tau: Vec<f64>,
    pub jac: nalgebra::Matrix6xX<f64>,
    pub z: nalgebra::DVector<f64>,
}

impl Worker {
    pub fn new(setup: &FilterSetup, out_len: usize) -> Self {
        let n = setup.nv();
        let ns = setup.state_dim();
        Self {
            data: Data::new(&setup.model),
            rk: Rk4Scratch::new(n),
            x: vec![0.0; ns],
            plus: vec![0.0; out_len.max(ns)],
            minus: vec![0.0; out_len.max(ns)],
            tau: vec![0.0; n],
            jac: nalgebra::Matrix6xX::zeros(n),
            z: nalgebra::DVector::zeros(n),
        }
    }
}

/// Evaluates `target` at `x` into `out` using the given scratch.
pub(crate) fn evaluate(
    setup: &FilterSetup,
    data: &mut Data,
    rk: &mut Rk4Scratch,
    tau: &mut [f64],
    target: Target<'_>,
    x: &[f64],
    out: &mut [f64],
) {
    let model = &setup.model;
    let n = model.nv;
    if let Some(t) = &setup.base_tilt {
        data.gravity = t.gravity(x);
    }
    match target {
        Target::Process { dt } => {
            // The augmented states (biases, registrations, lever arms) are random walks: carried over.
            let ns = setup.state_dim();
            propagate(model, data, rk, setup.integration(dt), &x[..3 * n], &mut out[..3 * n]);
            out[3 * n..ns].copy_from_slice(&x[3 * n..ns]);
        }
        Target::Dynamics => {
            dynamics_pass(model, data, x, setup.damping(), tau);
            out[..n].copy_from_slice(&x[n..2 * n]);
            out[n..2 * n].copy_from_slice(data.ddq.as_slice());
            out[2 * n..setup.state_dim()].fill(0.0);
        }
        Target::Measure { rows, level } => {
            let (q, rest) = x.split_at(n);
            match level {
                KinLevel::None => {}
                KinLevel::Placement => {
                    let _ = forward_kinematics(model, data, q);
                }
                KinLevel::Velocity => {
                    let _ = forward_kinematics_vel(model, data, q, &rest[..n]);
                }
                KinLevel::Dynamics => dynamics_pass(model, data, x, setup.damping(), tau),
            }
            for r in rows {
                let s = &setup.sensors[r.sensor];
                let d = s.kind.dim();
                s.predict(model, data, x, &mut out[r.offset..r.offset + d]);
            }
        }
    }
}

fn column(
    setup: &FilterSetup,
    w: &mut Worker,
    target: Target<'_>,
    x: &[f64],
    j: usize,
    step: f64,
    m: usize,
    col: &mut [f64],
) {
    w.x.copy_from_slice(x);
    let h = step * x[j].abs().max(1.0);
    let xp = x[j] + h;
    let xm = x[j] - h;
    w.x[j] = xp;
    evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, target, &w.x, &mut w.plus);
    w.x[j] = xm;
    evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, target, &w.x, &mut w.minus);
    let inv = 1.0 / (xp - xm);
    for r in 0..m {
        col[r] = (w.plus[r] - w.minus[r]) * inv;
    }
}

/// Fills the first `m` rows of `out` (ld × N, column-major) with the Jacobian of `target` at `x`.
pub(crate) fn jacobian(
    setup: &FilterSetup,
    workers: &mut [Worker],
    pool: Option<&rayon::ThreadPool>,
    target: Target<'_>,
    x: &[f64],
    m: usize,
    ncols: usize,
    out: &mut DMatrix<f64>,
) {
    let ld = out.nrows();
    let ncols = ncols.min(out.ncols());
    let step = setup.options.jacobian_step;
    match pool {
        Some(pool) if workers.len() > 1 => {
            // The caller computes the first chunk of columns itself while the pool's threads take the
            // others: no hand-off of the whole job, and one wake-up per extra thread.
            let per = ncols.div_ceil(workers.len());
            let (first_w, rest_w) = workers.split_at_mut(1);
            let used = &mut out.as_mut_slice()[..ld * ncols];
            let (first_cols, rest_cols) = used.split_at_mut((ld * per).min(ld * ncols));
            pool.in_place_scope(|scope| {
                for (c, (chunk, w)) in rest_cols.chunks_mut(ld * per).zip(rest_w.iter_mut()).enumerate() {
                    scope.spawn(move |_| {
                        for (k, col) in chunk.chunks_mut(ld).enumerate() {
                            column(setup, w, target, x, (c + 1) * per + k, step, m, col);
                        }
                    });
                }
                let w = &mut first_w[0];
                for (k, col) in first_cols.chunks_mut(ld).enumerate() {
                    column(setup, w, target, x, k, step, m, col);
                }
            });
        }
        _ => {
            let Some(w) = workers.first_mut() else { return };
            for (j, col) in out.as_mut_slice().chunks_mut(ld).take(ncols).enumerate() {
                column(setup, w, target, x, j, step, m, col);
            }
        }
    }
}

/// The two base-tilt columns of `target`'s Jacobian (first `m` rows of `out`) by central differences, in
/// the caller's thread (gravity enters the dynamics and the accelerometers; nothing else does). No-op
/// without base-tilt states.
pub(crate) fn base_tilt_columns(
    setup: &FilterSetup,
    w: &mut Worker,
    target: Target<'_>,
    x: &[f64],
    m: usize,
    out: &mut DMatrix<f64>,
) {
    let Some(t) = &setup.base_tilt else { return };
    let ld = out.nrows();
    if let Target::Measure { level, .. } = target
        && level < KinLevel::Dynamics
    {
        // Without accelerometer rows nothing present reads gravity: the columns are exactly zero.
        out.view_mut((0, t.state), (m, 2)).fill(0.0);
        return;
    }
    for j in t.state..t.state + 2 {
        let col = &mut out.as_mut_slice()[j * ld..(j + 1) * ld];
        column(setup, w, target, x, j, setup.options.jacobian_step, m, col);
    }
}

/// The lever-arm columns of the measurement Jacobian (first `m` rows of `out`), exactly: the reading is
/// linear in δp, `∂h/∂δp = Exp(δ)ᵀ ([α]× + [ω]×[ω]×)` with the IMU frame's ω and α at `x` (one dynamics pass
/// in `w`). Call after [`augmented_columns`], which zeroes the other sensors' blocks. No-op without
/// lever-arm rows.
pub(crate) fn lever_columns(
    setup: &FilterSetup,
    w: &mut Worker,
    target: Target<'_>,
    rows: &[Row],
    x: &[f64],
    out: &mut DMatrix<f64>,
) {
    use crate::so3::{exp_so3, skew};
    use kinefuse_model::{Vec3, imu_reading};
    if !rows.iter().any(|r| setup.sensors[r.sensor].lever_state.is_some()) {
        return;
    }
    evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, target, x, &mut w.plus);
    for r in rows {
        let s = &setup.sensors[r.sensor];
        let (Some(i), SensorKind::Accelerometer { frame }) = (s.lever_state, &s.kind) else { continue };
        let Ok(reading) = imu_reading(&setup.model, &w.data, *frame) else { continue };
        let wx = skew(&reading.gyro_radps);
        let mut d = skew(&reading.angular_acceleration_radps2) + wx * wx;
        if let Some(k) = s.rotation_state {
            d = exp_so3(&Vec3::new(x[k], x[k + 1], x[k + 2])).transpose() * d;
        }
        for row in 0..3 {
            for c in 0..3 {
                out[(r.offset + row, i + c)] = d[(row, c)];
            }
        }
    }
}

/// The columns of the bias and registration states of the measurement Jacobian, exactly:
/// zero except in the blocks read by the present rows (see [`crate::SensorSpec`]); `hx` holds `h(x)` of the
/// present rows. Writes columns `3nv..` of the first `m` rows of `out`.
pub(crate) fn augmented_columns(
    setup: &FilterSetup,
    rows: &[Row],
    x: &[f64],
    hx: &[f64],
    m: usize,
    out: &mut DMatrix<f64>,
) {
    let base = setup.joint_state_dim();
    let ns = setup.state_dim();
    if ns == base {
        return;
    }
    out.view_mut((0, base), (m, ns - base)).fill(0.0);
    for r in rows {
        let s = &setup.sensors[r.sensor];
        if s.is_augmented() {
            s.augmented_columns(x, &hx[r.offset..r.offset + 3], r.offset, out);
        }
    }
}

/// Exact τ-columns of the measurement Jacobian. For fixed `(q, q̇)` every measurement is affine in τ:
/// the accelerometer through `q̈ = M⁻¹(τ − …)` with `∂f/∂q̈ = J_lin,local(frame)`, the torque rows
/// directly; gyroscopes, markers and encoders do not depend on τ. So `∂h/∂τ = J_lin,local M(q)⁻¹` for
/// accelerometer blocks, `±e_j` for zero-torque and torque-sensor rows, 0 otherwise. Written into
/// columns `2n..3n` of `out` (first `m` rows). Returns `false` (nothing usable written) when `M(q)` is not
/// positive definite, so the caller can take numeric columns instead.
pub(crate) fn torque_columns(
    setup: &FilterSetup,
    w: &mut Worker,
    rows: &[Row],
    x: &[f64],
    m: usize,
    out: &mut DMatrix<f64>,
) -> bool {
    use kinefuse_model::{ReferenceFrame, cholesky_in_place, cholesky_solve_in_place, crba, frame_jacobian};
    let model = &setup.model;
    let n = model.nv;
    out.view_mut((0, 2 * n), (m, n)).fill(0.0);
    let needs_m = rows.iter().any(|r| setup.sensors[r.sensor].kind.needs_acceleration());
    if needs_m {
        // Placements and M at q; the Cholesky factor goes to data.mass_chol.
        let _ = crba(model, &mut w.data, &x[..n]);
        if cholesky_in_place(&w.data.mass_matrix, &mut w.data.mass_chol).is_err() {
            return false;
        }
    }
    for r in rows {
        let s = &setup.sensors[r.sensor];
        match &s.kind {
            SensorKind::Accelerometer { frame } => {
                let _ = frame_jacobian(model, &w.data, *frame, ReferenceFrame::Local, &mut w.jac);
                // A lever arm moves the sensing point by δp: its linear acceleration gains α × δp, so the
                // q̈-rows become J_lin − [δp]× J_ang (the ω × (ω × δp) term does not depend on τ).
                if let Some(i) = s.lever_state {
                    let d = kinefuse_model::Vec3::new(x[i], x[i + 1], x[i + 2]);
                    for k in 0..n {
                        let ang = kinefuse_model::Vec3::new(w.jac[(3, k)], w.jac[(4, k)], w.jac[(5, k)]);
                        let c = d.cross(&ang);
                        for row in 0..3 {
                            w.jac[(row, k)] -= c[row];
                        }
                    }
                }
                for row in 0..3 {
                    for k in 0..n {
                        w.z[k] = w.jac[(row, k)];
                    }
                    cholesky_solve_in_place(&w.data.mass_chol, &mut w.z);
                    for k in 0..n {
                        out[(r.offset + row, 2 * n + k)] = w.z[k];
                    }
                }
                // A registration state rotates the reading: rows become Exp(δ)ᵀ (J_lin M⁻¹).
                if let Some(i) = s.rotation_state {
                    let rt = crate::so3::exp_so3(&kinefuse_model::Vec3::new(x[i], x[i + 1], x[i + 2])).transpose();
                    for k in 0..n {
                        let c = kinefuse_model::Vec3::new(
                            out[(r.offset, 2 * n + k)],
                            out[(r.offset + 1, 2 * n + k)],
                            out[(r.offset + 2, 2 * n + k)],
                        );
                        let v = rt * c;
                        for row in 0..3 {
                            out[(r.offset + row, 2 * n + k)] = v[row];
                        }
                    }
                }
            }
            SensorKind::ZeroTorque { joint, .. } => out[(r.offset, 2 * n + joint)] = 1.0,
            SensorKind::TorqueSensor { joint, sign } => out[(r.offset, 2 * n + joint)] = *sign,
            _ => {}
        }
    }
    true
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::sensor::SensorSpec;
    use crate::setup::FilterOptions;
    use kinefuse_model::{Vec3, load_urdf};
    use nalgebra::DVector;

    /// The exact τ-columns agree with central differences on the TCMA pendulum (IMUs + zero torque), also
    /// with registration and bias states (the reading is rotated by Exp(δ)ᵀ).
    #[test]
    fn exact_torque_columns_match_central_differences() {
        exact_torque_columns_check(false);
        exact_torque_columns_check(true);
    }

    fn exact_torque_columns_check(augmented: bool) {
        let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/tcma/models/pendulum.urdf");
        let model = load_urdf(p).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0));
        let mut sensors = vec![];
        for (k, name) in ["imu_upper", "imu_middle", "imu_lower"].iter().enumerate() {
            let frame = model.frame_id(name).unwrap();
            let mut g = SensorSpec::new("g", SensorKind::Gyroscope { frame }, DMatrix::identity(3, 3));
            let mut a = SensorSpec::new("a", SensorKind::Accelerometer { frame }, DMatrix::identity(3, 3));
            if augmented {
                // Blocks after the 9 joint states: rotation k at 9 + 6k, accelerometer bias at 12 + 6k.
                g.rotation_state = Some(9 + 6 * k);
                a.rotation_state = Some(9 + 6 * k);
                a.bias_state = Some(12 + 6 * k);
                // Lever arms after the 18 rotation/bias states.
                a.lever_state = Some(27 + 3 * k);
            }
            sensors.push(g);
            sensors.push(a);
        }
        for joint in 0..3 {
            sensors.push(SensorSpec::new("z", SensorKind::ZeroTorque { joint, from_s: 0.0 }, DMatrix::identity(1, 1)));
        }
        sensors.push(SensorSpec::new("t", SensorKind::TorqueSensor { joint: 1, sign: -1.0 }, DMatrix::identity(1, 1)));
        let mut opts = FilterOptions::new(3, 0.01);
        if augmented {
            opts.process_noise = DVector::zeros(36);
        }
        let setup = FilterSetup::new(model, sensors, opts).unwrap();
        let (rows, m) = all_rows(&setup);
        let mut workers = vec![Worker::new(&setup, m)];
        let target = Target::Measure { rows: &rows, level: KinLevel::Dynamics };
        for mut x in [
            vec![0.3, -0.5, 0.9, 1.0, -2.0, 0.5, 2.0, -1.0, 0.3],
            vec![-1.2, 0.4, 0.1, -0.3, 0.8, 3.0, -5.0, 4.0, -0.7],
        ] {
            if augmented {
                // δ of 10–20° and biases.
                x.extend([
                    0.2, -0.1, 0.15, 0.05, 0.0, -0.1, -0.25, 0.3, 0.1, 0.0, 0.1, 0.0, 0.1, 0.1, -0.3, 0.2, 0.0, 0.0,
                ]);
                // Lever arms of 2–5 cm.
                x.extend([0.03, -0.02, 0.01, -0.04, 0.0, 0.02, 0.01, 0.05, -0.03]);
            }
            let ns = x.len();
            let mut numeric = DMatrix::zeros(m, ns);
            jacobian(&setup, &mut workers, None, target, &x, m, ns, &mut numeric);
            let mut exact = numeric.clone();
            assert!(torque_columns(&setup, &mut workers[0], &rows, &x, m, &mut exact));
            if augmented {
                // And the augmented columns are exact too.
                let mut hx = vec![0.0; m];
                let w = &mut workers[0];
                evaluate(&setup, &mut w.data, &mut w.rk, &mut w.tau, target, &x, &mut hx);
                let mut aug = numeric.clone();
                augmented_columns(&setup, &rows, &x, &hx, m, &mut aug);
                let d = (aug.columns(9, 18) - numeric.columns(9, 18)).amax();
                assert!(d < 1e-7, "augmented columns: max |exact - numeric| = {d:e}");
                // The exact lever-arm columns (zeroed by augmented_columns, then written) match central
                // differences, and are not zero.
                assert!(aug.columns(27, 9).amax() == 0.0);
                lever_columns(&setup, &mut workers[0], target, &rows, &x, &mut aug);
                let d = (aug.columns(27, 9) - numeric.columns(27, 9)).amax();
                assert!(d < 1e-7, "lever-arm columns: max |exact - numeric| = {d:e}");
                assert!(numeric.columns(27, 9).amax() > 0.1, "the accelerometers must depend on the lever arm");
            }
            let diff = (exact.columns(6, 3) - numeric.columns(6, 3)).amax();
            let scale = numeric.columns(6, 3).amax();
            // Central differences of an affine function are exact up to rounding: ε·|h|/step ≈ 1e-10.
            assert!(diff < 1e-8 * scale.max(1.0), "max |exact - numeric| = {diff:e} (scale {scale})");
            assert!(scale > 0.1, "the accelerometers must depend on tau");
        }
    }
}
