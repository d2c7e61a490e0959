//! The filter's numeric Jacobians and its update, checked from the outside.
//!
//! The central-difference Jacobians (`jacobian.rs`) are internal, so they are tested through what they
//! produce: the predicted covariance `P̌ = G P̂ Gᵀ + Q·dt/dt_nominal` of a prediction-only step, and the
//! posterior of one (and two) Gauss–Newton iterations. The reference quantities are computed here by hand:
//!
//! * `Φ(x)` through prediction-only steps of fresh filters started at `x` (the posterior of a step without
//!   rows is the prior), `h(x)` through [`Iekf::predict_readings`] of a fresh filter at `x`;
//! * `G` and `H` by central differences with the filter's own step rule `h_j = step·max(|x_j|, 1)`, and an
//!   independent accurate reference: Richardson extrapolation of central differences at `1e-4`, checked
//!   against a plain central difference at `1e-6`;
//! * the EKF update in closed form with nalgebra's own Cholesky: `S = H P̌ Hᵀ + R`, `K = P̌ Hᵀ S⁻¹`,
//!   `x⁺ = x̌ + K (y − h(x̌))` (and the Gauss–Newton form for the second iteration), Joseph covariance.
//!
//! Every sensor kind with state-dependent rows is present (gyroscope, accelerometer, marker, encoder,
//! torque sensor with sign −1); zero-torque rows are left out so that a step without observations is
//! prediction only (they are `h = τ_j`, the same as a torque sensor with sign 1).
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::Arc;

use kinefuse_estimator::{FilterOptions, FilterSetup, Iekf, MeasurementJacobian, Observation, StepStatus};
use nalgebra::{DMatrix, DVector};

const DT: f64 = 1.0 / 128.0;
const T1: f64 = DT;

fn setup(iterations: usize) -> Arc<FilterSetup> {
    setup_with(iterations, MeasurementJacobian::Numeric)
}

fn setup_with(iterations: usize, mj: MeasurementJacobian) -> Arc<FilterSetup> {
    let model = common::pendulum();
    let sensors = common::full_sensors(&model);
    let mut o = FilterOptions::new(3, DT);
    o.max_iterations = iterations;
    o.measurement_jacobian = mj;
    o.process_noise = DVector::from_vec(vec![1e-8, 2e-8, 3e-8, 1e-6, 2e-6, 3e-6, 0.5, 0.7, 0.9]);
    o.substeps = 2;
    Arc::new(FilterSetup::new(model, sensors, o).unwrap())
}

/// A state away from every special configuration: all joints bent, moving, loaded.
fn x_hat() -> DVector<f64> {
    DVector::from_vec(vec![0.3, -0.5, 0.8, 1.0, -0.7, 0.4, 0.5, -0.3, 0.1])
}

/// A full SPD covariance with correlations (deterministic), so that `G P̂ Gᵀ` is not diagonal-only.
fn p_hat() -> DMatrix<f64> {
    let mut seed = 0x2545_f491_4f6c_dd1d_u64;
    let mut u = || {
        seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    };
    let l = DMatrix::from_fn(9, 9, |i, j| if j <= i { u() } else { 0.0 });
    let scale = DVector::from_vec(vec![0.05, 0.05, 0.05, 0.3, 0.3, 0.3, 1.0, 1.0, 1.0]);
    let d = DMatrix::from_diagonal(&scale);
    &d * (&l * l.transpose() * 0.3 + DMatrix::identity(9, 9) * 0.2) * &d
}

fn all_sensors(setup: &FilterSetup) -> Vec<usize> {
    (0..setup.sensors.len()).collect()
}

/// `h(x)` for `idx` through the public API: a fresh filter at `x`.
fn h_of(setup: &Arc<FilterSetup>, idx: &[usize], x: &DVector<f64>) -> DVector<f64> {
    let mut f = Iekf::new(Arc::clone(setup), x.as_slice(), &DMatrix::identity(9, 9), 0.0).unwrap();
    let mut out = Vec::new();
    f.predict_readings(idx, &mut out).unwrap();
    DVector::from_vec(out)
}

/// `Φ(x)` over `[0, T1]` and the predicted covariance from `(x, p)`: a prediction-only step.
fn predict(setup: &Arc<FilterSetup>, x: &DVector<f64>, p: &DMatrix<f64>) -> (DVector<f64>, DMatrix<f64>) {
    let mut f = Iekf::new(Arc::clone(setup), x.as_slice(), p, 0.0).unwrap();
    let r = f.step(T1, &[]).unwrap();
    assert_eq!(r.rows, 0);
    assert!(r.status.has(StepStatus::PREDICT_ONLY), "{r:?}");
    (f.state().clone(), f.covariance().clone())
}

/// Central differences of `f` at `x` with `h_j = rel·max(|x_j|, 1)`, written exactly as the filter does
/// (`(f(x⁺) − f(x⁻)) · 1/(x_j⁺ − x_j⁻)`), so that with the filter's `rel` the result is the filter's H.
fn central(f: &dyn Fn(&DVector<f64>) -> DVector<f64>, x: &DVector<f64>, rel: f64) -> DMatrix<f64> {
    let mut cols = Vec::new();
    for j in 0..x.len() {
        let h = rel * x[j].abs().max(1.0);
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[j] = x[j] + h;
        xm[j] = x[j] - h;
        let inv = 1.0 / (xp[j] - xm[j]);
        cols.push((f(&xp) - f(&xm)) * inv);
    }
    DMatrix::from_columns(&cols)
}

/// Forward differences (the published MATLAB code's scheme), only used to show the test's resolution.
fn forward(f: &dyn Fn(&DVector<f64>) -> DVector<f64>, x: &DVector<f64>, rel: f64) -> DMatrix<f64> {
    let f0 = f(x);
    let mut cols = Vec::new();
    for j in 0..x.len() {
        let mut xp = x.clone();
        xp[j] = x[j] + rel * x[j].abs().max(1.0);
        cols.push((f(&xp) - &f0) / (xp[j] - x[j]));
    }
    DMatrix::from_columns(&cols)
}

/// Richardson extrapolation of central differences: `(4 D(h/2) − D(h)) / 3`, error O(h⁴).
fn richardson(f: &dyn Fn(&DVector<f64>) -> DVector<f64>, x: &DVector<f64>, rel: f64) -> DMatrix<f64> {
    (central(f, x, rel / 2.0) * 4.0 - central(f, x, rel)) / 3.0
}

/// Largest entry error relative to the matrix's scale per row (rows mix rad/s, m/s², m, rad, N m).
fn row_rel_err(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
    let mut worst = 0.0f64;
    for i in 0..a.nrows() {
        let scale = a.row(i).amax().max(b.row(i).amax()).max(1e-12);
        worst = worst.max((a.row(i) - b.row(i)).amax() / scale);
    }
    worst
}

fn r_matrix(setup: &FilterSetup, idx: &[usize]) -> DMatrix<f64> {
    let m: usize = idx.iter().map(|&i| setup.sensors[i].kind.dim()).sum();
    let mut r = DMatrix::zeros(m, m);
    let mut off = 0;
    for &i in idx {
        let c = setup.sensors[i].covariance_at(T1);
        let d = c.nrows();
        r.view_mut((off, off), (d, d)).copy_from(c);
        off += d;
    }
    r
}

fn observations(setup: &FilterSetup, idx: &[usize], y: &DVector<f64>) -> Vec<Observation> {
    let mut obs = Vec::new();
    let mut off = 0;
    for &i in idx {
        let d = setup.sensors[i].kind.dim();
        let mut v = [0.0; 3];
        v[..d].copy_from_slice(&y.as_slice()[off..off + d]);
        obs.push(Observation { sensor: i, values: v });
        off += d;
    }
    obs
}

/// One Gauss–Newton iteration about `x_i` (closed form), and the Joseph posterior with its K, H.
struct Update {
    x: DVector<f64>,
    p: DMatrix<f64>,
    nis: f64,
}

fn gauss_newton(
    x_pred: &DVector<f64>,
    p_pred: &DMatrix<f64>,
    x_i: &DVector<f64>,
    h_i: &DVector<f64>,
    hm: &DMatrix<f64>,
    r: &DMatrix<f64>,
    y: &DVector<f64>,
) -> Update {
    let s = hm * p_pred * hm.transpose() + r;
    let chol = s.clone().cholesky().expect("S positive definite");
    let pht = p_pred * hm.transpose();
    let k = chol.solve(&pht.transpose()).transpose();
    let nu = y - h_i - hm * (x_pred - x_i);
    let x = x_pred + &k * &nu;
    let a = DMatrix::identity(9, 9) - &k * hm;
    let p = &a * p_pred * a.transpose() + &k * r * k.transpose();
    let p = (&p + p.transpose()) * 0.5;
    let nis = nu.dot(&chol.solve(&nu));
    Update { x, p, nis }
}

fn max_abs(a: &DVector<f64>, b: &DVector<f64>) -> f64 {
    (a - b).amax()
}

#[test]
fn process_jacobian_matches_finer_differences() {
    let setup = setup(1);
    let (x0, p0) = (x_hat(), p_hat());
    let phi = |x: &DVector<f64>| predict(&setup, x, &DMatrix::identity(9, 9)).0;

    // Reference G: Richardson on central differences at 1e-4 (truncation O(h⁴) ≈ 1e-16, round-off
    // ≈ ε·|Φ|/h ≈ 1e-12). The plain central difference at 1e-6 has truncation O(h²) ≈ 1e-12 and round-off
    // ≈ 1e-10; the two must agree to ~1e-9 relative, which shows the reference is converged.
    let g_ref = richardson(&phi, &x0, 1e-4);
    let g_fine = central(&phi, &x0, 1e-6);
    let e_ref = row_rel_err(&g_ref, &g_fine);
    assert!(e_ref < 1e-9, "reference G not converged: {e_ref:e}");
    // The filter's step (6e-6): truncation ≈ 4e-11·|Φ⁽³⁾|, round-off ≈ 2e-11·|Φ| (observed 3e-11); 1e-9
    // relative per row is far below what a wrong scheme gives (forward differences: ≈ h·|Φ''|).
    let step = setup.options.jacobian_step;
    let g_f = central(&phi, &x0, step);
    let e_f = row_rel_err(&g_ref, &g_f);
    assert!(e_f < 1e-9, "G at the filter's step differs from the reference by {e_f:e}");

    // The filter's P̌ against G P̂ Gᵀ + Q dt/dt_nominal with both Gs.
    let (_, p_pred) = predict(&setup, &x0, &p0);
    let q = DMatrix::from_diagonal(&(setup.options.process_noise.clone() * (T1 / setup.options.dt_nominal_s)));
    let mine_f = &g_f * &p0 * g_f.transpose() + &q;
    let mine_ref = &g_ref * &p0 * g_ref.transpose() + &q;
    let scale = p_pred.amax();
    // Same G (bit for bit, if the filter's columns are what its docs say): at most the order of the
    // products differs, ≈ 9 terms × ε × |G|²|P| → 1e-14 relative (observed: 0, identical); 1e-12.
    let d_f = (&p_pred - &mine_f).amax() / scale;
    // Reference G: its ≤ 1e-10 relative difference from the filter's G enters P̌ twice: ≤ ~3e-10, bound
    // 1e-9 (observed 7e-12).
    let d_ref = (&p_pred - &mine_ref).amax() / scale;
    println!("G: ref vs fine {e_ref:.1e}, ref vs filter step {e_f:.1e}; P̌: {d_f:.1e} (same G), {d_ref:.1e} (ref G)");
    assert!(d_f < 1e-12, "P̌ differs from G P̂ Gᵀ + Q (filter's step) by {d_f:e} relative");
    assert!(d_ref < 1e-9, "P̌ differs from G P̂ Gᵀ + Q (reference G) by {d_ref:e} relative");

    // Resolution: a forward-difference G (step 6e-6; P̌ off by 2.6e-8) is visibly wrong at these bounds.
    let g_fwd = forward(&phi, &x0, step);
    assert!(row_rel_err(&g_ref, &g_fwd) > 10.0 * 1e-9, "forward differences pass the G bound");
    let mine_fwd = &g_fwd * &p0 * g_fwd.transpose() + &q;
    let d_fwd = (&p_pred - &mine_fwd).amax() / scale;
    assert!(d_fwd > 10.0 * 1e-9, "the test cannot tell forward from central differences ({d_fwd:e})");
}

#[test]
fn one_and_two_iterations_equal_the_closed_form_update() {
    let s1 = setup(1);
    let s2 = setup(2);
    let idx = all_sensors(&s1);
    let (x0, p0) = (x_hat(), p_hat());

    // x̌, P̌: a prediction-only step (no observations, no virtual rows) leaves the prior as the posterior.
    let (x_pred, p_pred) = predict(&s1, &x0, &p0);

    // Measurements of a "true" state off the prior (errors of a few degrees / tenths of rad/s / N m), so
    // the innovation is large and the second iteration moves the estimate noticeably.
    let dx = DVector::from_vec(vec![0.03, -0.02, 0.04, 0.2, -0.1, 0.15, 0.4, -0.3, 0.2]);
    let x_true = &x_pred + &dx;
    let y = h_of(&s1, &idx, &x_true);
    let obs = observations(&s1, &idx, &y);
    let r = r_matrix(&s1, &idx);
    let m = y.len();
    assert_eq!(m, 6 * 3 + 2 * 3 + 1 + 1);

    let h_fn = |x: &DVector<f64>| h_of(&s1, &idx, x);
    let step = s1.options.jacobian_step;

    // H at x̌: the filter's scheme, and a reference (Richardson at 1e-4, checked against 1e-6; see the
    // process test). Here |h| ≤ ~10 (accelerometers), so the round-off of the plain 1e-6 difference is
    // ≈ ε·10/1e-6 ≈ 2e-9 (observed 6e-10 relative per row): bound 5e-9. At the filter's step 6e-6 it is
    // ≈ 4e-10 (observed 2e-10): bound 2e-9. A forward difference is off by ≈ h·|h''| ≈ 1e-6.
    let h_ref = richardson(&h_fn, &x_pred, 1e-4);
    let h_fine = central(&h_fn, &x_pred, 1e-6);
    let h_f = central(&h_fn, &x_pred, step);
    let e_ref = row_rel_err(&h_ref, &h_fine);
    let e_f = row_rel_err(&h_ref, &h_f);
    println!("H: ref vs fine {e_ref:.1e}, ref vs filter step {e_f:.1e}");
    assert!(e_ref < 5e-9, "reference H not converged: {e_ref:e}");
    assert!(e_f < 2e-9, "H at the filter's step differs from the reference by {e_f:e}");
    let h_fwd = forward(&h_fn, &x_pred, step);
    assert!(row_rel_err(&h_ref, &h_fwd) > 10.0 * 2e-9, "forward differences pass the H bound");
    // Structural zeros that must be exact: markers, gyros and encoders do not depend on τ; the encoder
    // row is e_q2; the torque-sensor row is −e_τ3.
    for (row, what) in (0..3).map(|i| (i, "upper gyro")).chain((18..24).map(|i| (i, "markers"))) {
        for c in 6..9 {
            assert_eq!(h_f[(row, c)], 0.0, "{what} row {row} depends on τ (column {c})");
        }
    }
    let enc = DVector::from_fn(9, |i, _| if i == 1 { 1.0 } else { 0.0 });
    let tq = DVector::from_fn(9, |i, _| if i == 8 { -1.0 } else { 0.0 });
    assert!((h_f.row(24).transpose() - enc).amax() < 1e-9, "encoder row {}", h_f.row(24));
    assert!((h_f.row(25).transpose() - tq).amax() < 1e-9, "torque-sensor row {}", h_f.row(25));

    // --- One iteration: x⁺ = x̌ + K (y − h(x̌)).
    let mut f1 = Iekf::new(Arc::clone(&s1), x0.as_slice(), &p0, 0.0).unwrap();
    let rep1 = f1.step(T1, &obs).unwrap();
    assert_eq!((rep1.rows, rep1.iterations, rep1.status), (m, 1, StepStatus(0)));
    let h0 = h_of(&s1, &idx, &x_pred);
    let u_f = gauss_newton(&x_pred, &p_pred, &x_pred, &h0, &h_f, &r, &y);
    let u_ref = gauss_newton(&x_pred, &p_pred, &x_pred, &h0, &h_ref, &r, &y);
    let u_fwd = gauss_newton(&x_pred, &p_pred, &x_pred, &h0, &h_fwd, &r, &y);

    // Tolerances (state in SI units, entries O(1)): with the same H the two computations differ only in
    // the order of floating-point operations inside S = HP̌Hᵀ + R and its Cholesky solve. S has entries
    // from 1e-6 (encoder) to ~1e2 (accelerometers vs τ); a worst-case forward-error bound cond(S)·ε·|Kν|
    // would be ≈ 1e-8, the observed difference is ≈ 1e-15: 1e-11 is used. With the reference H (≤ 1e-10
    // relative away) the update moves by ≈ 1e-10 (observed 6e-11): bound 5e-9. A forward-difference H
    // (observed 1e-6) must fail that bound by 10×.
    let x1 = f1.state().clone();
    let (d_f, d_ref, d_fwd) = (max_abs(&x1, &u_f.x), max_abs(&x1, &u_ref.x), max_abs(&x1, &u_fwd.x));
    let dp_f = (f1.covariance() - &u_f.p).amax() / u_f.p.amax();
    let dp_ref = (f1.covariance() - &u_ref.p).amax() / u_ref.p.amax();
    println!("1 iteration: |Δx| {d_f:.1e} (filter's H), {d_ref:.1e} (ref H), {d_fwd:.1e} (forward H)");
    println!("             |ΔP|/|P| {dp_f:.1e} (filter's H), {dp_ref:.1e} (ref H)");
    assert!(d_f < 1e-11, "x⁺ differs from the closed form (same H) by {d_f:e}");
    assert!(d_ref < 5e-9, "x⁺ differs from the closed form (reference H) by {d_ref:e}");
    assert!(d_fwd > 10.0 * 5e-9, "the test cannot tell a forward-difference H ({d_fwd:e})");
    assert!(dp_f < 1e-11, "P⁺ differs from the Joseph form (same H) by {dp_f:e} relative");
    assert!(dp_ref < 5e-9, "P⁺ differs from the Joseph form (reference H) by {dp_ref:e} relative");
    // NIS of the prior innovation.
    assert!((rep1.nis - u_f.nis).abs() <= 1e-8 * u_f.nis, "nis {} vs {}", rep1.nis, u_f.nis);
    // The update must actually do something (the test would be vacuous otherwise).
    assert!(max_abs(&x1, &x_pred) > 1e-2);

    // --- Two iterations: x² = x̌ + K¹ (y − h(x¹) − H¹ (x̌ − x¹)), K¹ and H¹ at x¹; P from K¹, H¹.
    let mut f2 = Iekf::new(Arc::clone(&s2), x0.as_slice(), &p0, 0.0).unwrap();
    let rep2 = f2.step(T1, &obs).unwrap();
    assert_eq!((rep2.rows, rep2.iterations), (m, 2));
    assert_eq!(rep2.nis.to_bits(), rep1.nis.to_bits(), "the NIS is that of the first iteration");
    let h1_f = central(&h_fn, &x1, step);
    let h1_ref = richardson(&h_fn, &x1, 1e-4);
    let hx1 = h_of(&s1, &idx, &x1);
    let v_f = gauss_newton(&x_pred, &p_pred, &x1, &hx1, &h1_f, &r, &y);
    let v_ref = gauss_newton(&x_pred, &p_pred, &x1, &hx1, &h1_ref, &r, &y);
    let x2 = f2.state().clone();
    let (d_f, d_ref) = (max_abs(&x2, &v_f.x), max_abs(&x2, &v_ref.x));
    let dp_f = (f2.covariance() - &v_f.p).amax() / v_f.p.amax();
    println!("2 iterations: |Δx| {d_f:.1e} (filter's H), {d_ref:.1e} (ref H); |ΔP|/|P| {dp_f:.1e}");
    // Same bounds as for one iteration (x¹ is the filter's own first iterate, used as is).
    assert!(d_f < 1e-11, "x² differs from the Gauss–Newton closed form (same H) by {d_f:e}");
    assert!(d_ref < 5e-9, "x² differs from the Gauss–Newton closed form (reference H) by {d_ref:e}");
    assert!(dp_f < 1e-11, "P after 2 iterations differs from the Joseph form with K¹, H¹ by {dp_f:e}");
    // The second iteration moved the estimate (otherwise "H¹ = H⁰" bugs would pass as well) ...
    assert!(max_abs(&x2, &x1) > 1e-5, "second iteration did not move: {}", max_abs(&x2, &x1));
    // ... and lowered the MAP cost (y − h)ᵀR⁻¹(y − h) + (x − x̌)ᵀP̌⁻¹(x − x̌) that Gauss–Newton minimises.
    let r_chol = r.clone().cholesky().unwrap();
    let p_chol = p_pred.clone().cholesky().unwrap();
    let cost = |x: &DVector<f64>| {
        let e = &y - h_of(&s1, &idx, x);
        let d = x - &x_pred;
        e.dot(&r_chol.solve(&e)) + d.dot(&p_chol.solve(&d))
    };
    let (c0, c1, c2) = (cost(&x_pred), cost(&x1), cost(&x2));
    println!("MAP cost: prior {c0:.3e}, 1 iteration {c1:.3e}, 2 iterations {c2:.3e}");
    assert!(c2 < c1 && c1 < c0, "Gauss–Newton did not descend: {c0} → {c1} → {c2}");
}

#[test]
fn exact_torque_columns_give_the_reference_update() {
    // `MeasurementJacobian::ExactTorque`: the τ columns of H analytically (J_lin M⁻¹ for accelerometers,
    // ±e_j for torque rows), the others numerically. Its one-iteration update must match the closed form
    // with the reference H as closely as the numeric scheme does (≤ 5e-9, see above), and its prior NIS
    // the numeric one.
    let num = setup(1);
    let exact = setup_with(1, MeasurementJacobian::ExactTorque);
    let idx = all_sensors(&num);
    let (x0, p0) = (x_hat(), p_hat());
    let (x_pred, p_pred) = predict(&num, &x0, &p0);
    let dx = DVector::from_vec(vec![0.03, -0.02, 0.04, 0.2, -0.1, 0.15, 0.4, -0.3, 0.2]);
    let y = h_of(&num, &idx, &(&x_pred + &dx));
    let obs = observations(&num, &idx, &y);
    let r = r_matrix(&num, &idx);
    let h_fn = |x: &DVector<f64>| h_of(&num, &idx, x);
    let h_ref = richardson(&h_fn, &x_pred, 1e-4);
    let h0 = h_of(&num, &idx, &x_pred);
    let u_ref = gauss_newton(&x_pred, &p_pred, &x_pred, &h0, &h_ref, &r, &y);

    let mut fe = Iekf::new(Arc::clone(&exact), x0.as_slice(), &p0, 0.0).unwrap();
    let re = fe.step(T1, &obs).unwrap();
    let mut fnum = Iekf::new(Arc::clone(&num), x0.as_slice(), &p0, 0.0).unwrap();
    let rn = fnum.step(T1, &obs).unwrap();
    assert_eq!((re.rows, re.iterations, re.status), (rn.rows, rn.iterations, rn.status));
    let d = max_abs(fe.state(), &u_ref.x);
    let dp = (fe.covariance() - &u_ref.p).amax() / u_ref.p.amax();
    let d_num = max_abs(fe.state(), fnum.state());
    println!("exact τ columns: |Δx| {d:.1e} (ref H), {d_num:.1e} (numeric filter); |ΔP|/|P| {dp:.1e}");
    assert!(d < 5e-9, "x⁺ with exact τ columns differs from the reference-H update by {d:e}");
    assert!(dp < 5e-9, "P⁺ with exact τ columns differs from the reference-H Joseph form by {dp:e}");
    assert!((re.nis - rn.nis).abs() <= 1e-8 * rn.nis, "nis {} vs {}", re.nis, rn.nis);
}
