//! Analytic derivatives of the dynamics and of frame kinematics (Carpentier & Mansard, *Analytical
//! Derivatives of Rigid Body Dynamics Algorithms*, RSS 2018 — the recursions Pinocchio implements).
//!
//! Everything is computed in **world coordinates** (spatial vectors at the world origin), where the
//! derivative of a quantity carried by the subtree of joint `l` with respect to `q_l` is a cross product
//! with the joint's world motion subspace `S_l`. With `λ(l)` the parent of `l`, `v`/`a` the body velocities
//! and accelerations (gravity included as the base acceleration `a₀ = (0, −g)`):
//!
//! * `Ṡ_l = v_λ(l) × S_l`, `ψ_l = a_λ(l) × S_l + v_λ(l) × Ṡ_l`;
//! * body `i ⪰ l`: `∂v_i/∂q_l = S_l × (v_i − v_λ(l))`, `∂v_i/∂q̇_l = S_l`;
//!   `∂a_i/∂q_l = S_l × (a_i − a_λ(l)) + Ṡ_l × (v_i − v_λ(l))`, `∂a_i/∂q̇_l = Ṡ_l + ∂v_i/∂q_l`, `∂a_i/∂q̈_l = S_l`;
//! * with `F_k` the force transmitted by joint `k` (sum of `f_i = Y_i a_i + v_i ×* Y_i v_i` over its
//!   subtree), `Y_k` the subtree's composite inertia and `B_k` the subtree sum of
//!   `B_i = [v_i×*] Y_i − Y_i [v_i×] + [(Y_i v_i) ×̄]` (`x ×* h = [h ×̄] x`):
//!   `τ_k = S_k · F_k` and, for `l ⪯ k`, `∂τ_k/∂q_l = S_k · (Y_k ψ_l + B_k Ṡ_l)`,
//!   `∂τ_k/∂q̇_l = S_k · (B_k S_l + 2 Y_k Ṡ_l)`, `∂τ_k/∂q̈_l = S_k · Y_k S_l`; for `l ≻ k` the same
//!   with the subtree of `l`: `∂τ_k/∂q_l = S_k · (S_l ×* F_l + Y_l ψ_l + B_l Ṡ_l)`, etc.
//!
//! `B_i` has the block form `[[B_aa, 0], [−2 [h_f]×, 0]]` (`h_f` the linear momentum), so only two 3×3
//! blocks are stored. The forward dynamics derivatives follow from `τ = RNEA(q, q̇, q̈)`:
//! `∂q̈/∂(q, q̇) = −M⁻¹ ∂τ/∂(q, q̇)` at `q̈ = ABA(q, q̇, τ)`, `∂q̈/∂τ = M⁻¹`.

use nalgebra::Matrix6xX;

use crate::data::Data;
use crate::error::{ModelError, check_len};
use crate::model::{FrameIndex, Model};
use crate::spatial::{Force, Mat3, Motion, Se3, Vec3, skew};

/// World-frame quantities of one derivative pass, per joint (index 0 = universe), left in
/// [`Data::deriv`] by [`rnea_derivatives`] / [`aba_derivatives`] for the frame-derivative functions.
#[derive(Clone, Debug)]
pub struct DerivativeData {
    /// `S_i`: the joint's motion subspace (one column), world coordinates.
    pub o_s: Vec<Motion>,
    /// `Ṡ_i = v_λ(i) × S_i`.
    pub o_sdot: Vec<Motion>,
    /// `ψ_i = a_λ(i) × S_i + v_λ(i) × Ṡ_i` (the `∂a/∂q_i` column of the joint).
    pub o_psi: Vec<Motion>,
    /// Body spatial velocity, world coordinates.
    pub o_v: Vec<Motion>,
    /// Body spatial acceleration with the gravity offset (`a₀ = (0, −g)`), world coordinates.
    pub o_a: Vec<Motion>,
    pub(crate) o_yc: Vec<crate::spatial::Inertia>,
    /// The body's own world inertia (`o_yc` before the subtree sums) and momentum `Y v`.
    pub(crate) o_y: Vec<crate::spatial::Inertia>,
    pub(crate) o_h: Vec<Force>,
    pub(crate) o_baa: Vec<Mat3>,
    pub(crate) o_bla: Vec<Mat3>,
    pub(crate) o_fc: Vec<Force>,
    pub(crate) qdd: Vec<f64>,
}

impl DerivativeData {
    pub(crate) fn new(njoints: usize, nv: usize) -> Self {
        let m = vec![Motion::ZERO; njoints];
        Self {
            o_s: m.clone(),
            o_sdot: m.clone(),
            o_psi: m.clone(),
            o_v: m.clone(),
            o_a: m,
            o_yc: vec![crate::spatial::Inertia::ZERO; njoints],
            o_y: vec![crate::spatial::Inertia::ZERO; njoints],
            o_h: vec![Force::ZERO; njoints],
            o_baa: vec![Mat3::zeros(); njoints],
            o_bla: vec![Mat3::zeros(); njoints],
            o_fc: vec![Force::ZERO; njoints],
            qdd: vec![0.0; nv],
        }
    }
}

/// `B_i` blocks (`aa`, `la`) of a body with world inertia `(m, h, I_o)` moving with `v`:
/// `B_aa = [ω]× I_o − I_o [ω]× − [h]×[v]× − [v]×[h]× − [h_n]×`, `B_la = −2 [h_f]×` where `(h_n, h_f) = Y v`.
#[inline]
fn coriolis_blocks(y: &crate::spatial::Inertia, v: &Motion, momentum: &Force) -> (Mat3, Mat3) {
    let w = skew(&v.angular);
    let hx = skew(&y.h);
    let vx = skew(&v.linear);
    let wi = w * y.inertia_origin;
    let baa = wi + wi.transpose() - hx * vx - vx * hx - skew(&momentum.angular);
    // (W I_o − I_o W): I_o symmetric and W skew, so I_o W = −(W I_o)ᵀ.
    (baa, skew(&momentum.linear) * -2.0)
}

/// `B m` for a motion `m` (`B = [[aa, 0], [la, 0]]`).
#[inline]
fn apply_b(aa: &Mat3, la: &Mat3, m: &Motion) -> Force {
    Force { angular: aa * m.angular, linear: la * m.angular }
}

/// Forward pass in world coordinates: placements, `S`, `Ṡ`, `ψ`, `v`, `a`, and with `dynamics` the body
/// inertias, forces and Coriolis blocks the backward passes sum (frame derivatives need only the
/// kinematics).
fn forward_pass(model: &Model, data: &mut Data, q: &[f64], qd: &[f64], qdd: &[f64], dynamics: bool) {
    let d = &mut data.deriv;
    d.o_v[0] = Motion::ZERO;
    d.o_a[0] = Motion::new(Vec3::zeros(), -data.gravity);
    for i in 1..model.njoints() {
        let p = model.parents[i];
        let joint = &model.joints[i];
        let iv = model.idx_v[i];
        let li = joint.placed_transform(&model.joint_placements[i], q[model.idx_q[i]]);
        let o = data.o_m_i[p].compose(&li);
        data.o_m_i[i] = o;
        data.li_m_i[i] = li;
        let s = o.act_motion(&joint.motion(1.0));
        let (vp, ap) = (d.o_v[p], d.o_a[p]);
        let v = vp + s.scale(qd[iv]);
        let sdot = vp.cross_motion(&s);
        let a = ap + s.scale(qdd[iv]) + sdot.scale(qd[iv]);
        d.o_psi[i] = ap.cross_motion(&s) + vp.cross_motion(&sdot);
        if dynamics {
            let y = o.act_inertia(&model.inertias[i]);
            let momentum = y.apply(&v);
            d.o_fc[i] = y.apply(&a) + v.cross_force(&momentum);
            let (baa, bla) = coriolis_blocks(&y, &v, &momentum);
            d.o_baa[i] = baa;
            d.o_bla[i] = bla;
            d.o_yc[i] = y;
            d.o_y[i] = y;
            d.o_h[i] = momentum;
        }
        d.o_s[i] = s;
        d.o_sdot[i] = sdot;
        d.o_v[i] = v;
        d.o_a[i] = a;
    }
}

/// Composite pass, leaves to root: sums the subtree inertias, Coriolis blocks and forces into each joint's
/// `o_yc`, `o_baa`, `o_bla`, `o_fc` and writes `M` (`data.mass_matrix`, full symmetric) and
/// `τ_k = S_k · F_k` (`data.tau`) at the accelerations of the forward pass.
fn composite_pass(model: &Model, data: &mut Data) {
    let d = &mut data.deriv;
    for k in (1..model.njoints()).rev() {
        let kv = model.idx_v[k];
        let ys = d.o_yc[k].apply(&d.o_s[k]);
        data.tau[kv] = d.o_fc[k].dot(&d.o_s[k]);
        for &l in &model.supports[k] {
            let m = ys.dot(&d.o_s[l]);
            let lv = model.idx_v[l];
            data.mass_matrix[(kv, lv)] = m;
            data.mass_matrix[(lv, kv)] = m;
        }
        let p = model.parents[k];
        if p > 0 {
            let (y, baa, bla, f) = (d.o_yc[k], d.o_baa[k], d.o_bla[k], d.o_fc[k]);
            d.o_yc[p] += y;
            d.o_baa[p] += baa;
            d.o_bla[p] += bla;
            d.o_fc[p] += f;
        }
    }
}

/// After [`composite_pass`] at `q̈ = 0` and `q̈` solved: the accelerations, `ψ` and the body forces at
/// `q̈`, and their subtree sums (the inertias and Coriolis blocks do not depend on `q̈`: already summed).
fn acceleration_pass(model: &Model, data: &mut Data, qd: &[f64], qdd: &[f64]) {
    let d = &mut data.deriv;
    for i in 1..model.njoints() {
        let p = model.parents[i];
        let iv = model.idx_v[i];
        let (s, sdot, vp, ap) = (d.o_s[i], d.o_sdot[i], d.o_v[p], d.o_a[p]);
        let a = ap + s.scale(qdd[iv]) + sdot.scale(qd[iv]);
        d.o_psi[i] = ap.cross_motion(&s) + vp.cross_motion(&sdot);
        d.o_a[i] = a;
        d.o_fc[i] = d.o_y[i].apply(&a) + d.o_v[i].cross_force(&d.o_h[i]);
    }
    for k in (1..model.njoints()).rev() {
        let p = model.parents[k];
        if p > 0 {
            let f = d.o_fc[k];
            d.o_fc[p] += f;
        }
    }
}

/// Torque-derivative pass, leaves to root, on the subtree sums already formed: the columns of `∂τ/∂q`
/// and `∂τ/∂q̇` for each joint and its supports.
fn torque_derivative_pass(model: &Model, data: &mut Data) {
    let d = &mut data.deriv;
    for k in (1..model.njoints()).rev() {
        let kv = model.idx_v[k];
        let (s, sdot, psi) = (d.o_s[k], d.o_sdot[k], d.o_psi[k]);
        let (y, f) = (d.o_yc[k], d.o_fc[k]);
        let (baa, bla) = (d.o_baa[k], d.o_bla[k]);
        let ys = y.apply(&s);
        // Bᵀ S = (B_aaᵀ s_ω + B_laᵀ s_v, 0): only the angular columns of B are non-zero.
        let bs = baa.tr_mul(&s.angular) + bla.tr_mul(&s.linear);
        // Row k: l ⪯ k.
        for &l in &model.supports[k] {
            let lv = model.idx_v[l];
            let sdl = &d.o_sdot[l];
            data.dtau_dq[(kv, lv)] = ys.dot(&d.o_psi[l]) + bs.dot(&sdl.angular);
            data.dtau_dv[(kv, lv)] = bs.dot(&d.o_s[l].angular) + 2.0 * ys.dot(sdl);
        }
        // Column k: ancestors l ≺ k see the subtree of k move with q_k.
        let phi = s.cross_force(&f) + y.apply(&psi) + apply_b(&baa, &bla, &sdot);
        let pv = apply_b(&baa, &bla, &s) + y.apply(&sdot).scale(2.0);
        for &l in model.supports[k].iter().rev().skip(1) {
            let lv = model.idx_v[l];
            let sl = &d.o_s[l];
            data.dtau_dq[(lv, kv)] = phi.dot(sl);
            data.dtau_dv[(lv, kv)] = pv.dot(sl);
        }
    }
}

/// Body velocities and kinematic accelerations in the body frames (`data.v`, `data.a`, as [`aba`] leaves
/// them) from the world-frame ones, for the IMU readings.
///
/// [`aba`]: crate::aba
fn local_motions(model: &Model, data: &mut Data) {
    let d = &data.deriv;
    for i in 1..model.njoints() {
        let o = &data.o_m_i[i];
        let a = o.act_inv_motion(&d.o_a[i]);
        data.v[i] = o.act_inv_motion(&d.o_v[i]);
        data.a[i] = Motion::new(a.angular, a.linear + o.rotation.tr_mul(&data.gravity));
    }
}

/// The world-frame kinematics of a derivative pass only (Pinocchio's `computeForwardKinematicsDerivatives`):
/// placements and [`DerivativeData`] at `(q, q̇, q̈)`, enough for [`FrameDerivatives::compute`]. Allocates
/// nothing.
pub fn kinematics_derivatives(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
) -> Result<(), ModelError> {
    check_len("q", q, model.nq)?;
    check_len("v", qd, model.nv)?;
    check_len("a", qdd, model.nv)?;
    forward_pass(model, data, q, qd, qdd, false);
    Ok(())
}

/// Derivatives of inverse dynamics `τ = RNEA(q, q̇, q̈)`: writes `data.dtau_dq` (`∂τ/∂q`), `data.dtau_dv`
/// (`∂τ/∂q̇`), `data.mass_matrix` (`∂τ/∂q̈ = M`, full symmetric) and `data.tau`, and leaves the placements
/// and the world-frame quantities of [`DerivativeData`] in `data.deriv`. Allocates nothing.
pub fn rnea_derivatives(model: &Model, data: &mut Data, q: &[f64], qd: &[f64], qdd: &[f64]) -> Result<(), ModelError> {
    check_len("q", q, model.nq)?;
    check_len("v", qd, model.nv)?;
    check_len("a", qdd, model.nv)?;
    forward_pass(model, data, q, qd, qdd, true);
    // Entries between joints on different branches are structural zeros: never written, zero since Data::new.
    composite_pass(model, data);
    torque_derivative_pass(model, data);
    Ok(())
}

/// Derivatives of forward dynamics `q̈ = ABA(q, q̇, τ)`: writes `data.ddq` (`q̈`), `data.ddq_dq`
/// (`∂q̈/∂q`), `data.ddq_dv` (`∂q̈/∂q̇`) and `data.minv` (`∂q̈/∂τ = M⁻¹`), plus everything
/// [`rnea_derivatives`] writes at `(q, q̇, q̈)`, the nonlinear effects `data.nle` and the body velocities
/// and accelerations [`aba`] leaves (`data.v`, `data.a`), so IMU readings can be read afterwards. Fails when `M(q)` is not positive
/// definite. Allocates nothing.
///
/// One placement pass serves everything: the forward pass at `q̈ = 0` gives `M` and the bias
/// `b = τ(q̈ = 0)` from the composite sums, `q̈ = M⁻¹ (τ − b)` from the `M⁻¹` the derivatives need
/// anyway, then the accelerations and forces are brought to `q̈` (no articulated-body pass: `q̈` equals
/// [`aba`]'s to rounding).
///
/// [`aba`]: crate::aba
pub fn aba_derivatives(model: &Model, data: &mut Data, q: &[f64], qd: &[f64], tau: &[f64]) -> Result<(), ModelError> {
    check_len("q", q, model.nq)?;
    check_len("v", qd, model.nv)?;
    check_len("tau", tau, model.nv)?;
    // q̈ through a buffer of its own (`take` of a Vec moves it, no allocation).
    let mut qdd = std::mem::take(&mut data.deriv.qdd);
    qdd.fill(0.0);
    forward_pass(model, data, q, qd, &qdd, true);
    composite_pass(model, data);
    if let Err(e) = minv_from_mass_matrix(data) {
        data.deriv.qdd = qdd;
        return Err(e);
    }
    // q̈ = M⁻¹ (τ − b), the bias b = C(q, q̇) q̇ + g(q) left in data.tau by the composite pass.
    let n = model.nv;
    // (qdd is still the zero of the forward pass: it accumulates the product.)
    data.nle.copy_from(&data.tau);
    for (j, col) in data.minv.as_slice().chunks_exact(n).enumerate() {
        let rj = tau[j] - data.nle[j];
        for (x, m) in qdd.iter_mut().zip(col) {
            *x += m * rj;
        }
    }
    data.ddq.as_mut_slice().copy_from_slice(&qdd);
    // RNEA(q, q̇, q̈) = τ by construction of q̈ (data.tau held the bias until here).
    data.tau.as_mut_slice().copy_from_slice(tau);
    acceleration_pass(model, data, qd, &qdd);
    data.deriv.qdd = qdd;
    torque_derivative_pass(model, data);
    local_motions(model, data);
    // ∂q̈/∂x = −M⁻¹ ∂τ/∂x (M⁻¹ symmetric).
    neg_product(&data.minv, &data.dtau_dq, &mut data.ddq_dq);
    neg_product(&data.minv, &data.dtau_dv, &mut data.ddq_dv);
    Ok(())
}

/// Above this `nv` (the human's 38), `M⁻¹` takes faer's blocked triangular kernels; at or below it the
/// substitution loops as before, so the iiwa's and the pendulum's results stay bit for bit (the blocked
/// form was not timed at their sizes).
const BLOCKED_ABOVE_NV: usize = 16;

/// `data.minv = data.mass_matrix⁻¹` through the Cholesky factor (written to `data.mass_chol`). Small `nv`:
/// for each column `j`, `L z = e_j` then `Lᵀ x = z`, both down contiguous columns of the column-major `L`.
/// Larger: `L⁻¹` by faer's triangular inversion (into `data.ddq_dq`, overwritten later), then
/// `M⁻¹ = L⁻ᵀ L⁻¹` as one triangular product (lower triangle, mirrored).
fn minv_from_mass_matrix(data: &mut Data) -> Result<(), ModelError> {
    crate::aba::cholesky_in_place(&data.mass_matrix, &mut data.mass_chol)?;
    let n = data.minv.nrows();
    if n > BLOCKED_ABOVE_NV {
        minv_blocked(data);
        return Ok(());
    }
    let l = data.mass_chol.as_slice();
    // Reciprocals of the diagonal once: a division per entry would put its latency on every column's
    // dependency chain.
    let mut inv_diag = [0.0; BLOCKED_ABOVE_NV];
    for (k, d) in inv_diag[..n].iter_mut().enumerate() {
        *d = 1.0 / l[k * n + k];
    }
    for (j, x) in data.minv.as_mut_slice().chunks_exact_mut(n).enumerate() {
        x.fill(0.0);
        x[j] = 1.0;
        // Forward: z_k /= L_kk, then z_i -= L_ik z_k below it (z is zero above j).
        for k in j..n {
            let col = &l[k * n..(k + 1) * n];
            let zk = x[k] * inv_diag[k];
            x[k] = zk;
            for (xi, lik) in x[k + 1..].iter_mut().zip(&col[k + 1..]) {
                *xi -= lik * zk;
            }
        }
        // Backward: x_i = (z_i − Σ_{k>i} L_ki x_k) / L_ii, L's column i holding the L_ki.
        for i in (0..n).rev() {
            let col = &l[i * n..(i + 1) * n];
            let dot: f64 = col[i + 1..].iter().zip(&x[i + 1..]).map(|(a, b)| a * b).sum();
            x[i] = (x[i] - dot) * inv_diag[i];
        }
    }
    Ok(())
}

/// `M⁻¹ = L⁻ᵀ L⁻¹` with faer (see [`minv_from_mass_matrix`]).
fn minv_blocked(data: &mut Data) {
    use faer::linalg::matmul::triangular::{BlockStructure, matmul};
    use faer::linalg::triangular_inverse::invert_lower_triangular;
    use faer::reborrow::Reborrow;
    let n = data.minv.nrows();
    let l = faer::MatRef::from_column_major_slice(data.mass_chol.as_slice(), n, n);
    let mut l_inv = faer::MatMut::from_column_major_slice_mut(data.ddq_dq.as_mut_slice(), n, n);
    invert_lower_triangular(l_inv.as_mut(), l, faer::Par::Seq);
    let l_inv = l_inv.rb();
    let mut minv = faer::MatMut::from_column_major_slice_mut(data.minv.as_mut_slice(), n, n);
    matmul(
        minv.as_mut(),
        BlockStructure::TriangularLower,
        faer::Accum::Replace,
        l_inv.transpose(),
        BlockStructure::TriangularUpper,
        l_inv,
        BlockStructure::TriangularLower,
        1.0,
        faer::Par::Seq,
    );
    for j in 0..n {
        for i in 0..j {
            minv[(i, j)] = minv[(j, i)];
        }
    }
}

/// `out = −a b` for square column-major matrices of size `n`, skipping the zero entries of `b` (`∂τ/∂x`
/// of a branched tree is about half zeros: only joints on one path from the root couple). Measured inside
/// the IEKF step on the 38-DoF human these loops beat both nalgebra's and faer's GEMM (whose packing
/// buffers are cold there), though not in a hot-cache benchmark of the products alone.
fn neg_product(a: &nalgebra::DMatrix<f64>, b: &nalgebra::DMatrix<f64>, out: &mut nalgebra::DMatrix<f64>) {
    let n = a.nrows();
    let (a, b) = (a.as_slice(), b.as_slice());
    for (j, oc) in out.as_mut_slice().chunks_exact_mut(n).enumerate() {
        oc.fill(0.0);
        for k in 0..n {
            let bkj = b[j * n + k];
            if bkj != 0.0 {
                for (o, aik) in oc.iter_mut().zip(&a[k * n..(k + 1) * n]) {
                    *o -= aik * bkj;
                }
            }
        }
    }
}

/// Derivatives of a frame's spatial velocity `ν` and acceleration `α` (Featherstone, gravity offset
/// included: `α = X⁻¹ a` with `a₀ = (0, −g)`), both in the frame's own (`Local`) coordinates, after
/// [`rnea_derivatives`] or [`aba_derivatives`]: `∂ν/∂q_l = X⁻¹ Ṡ_l`, `∂ν/∂q̇_l = X⁻¹ S_l`,
/// `∂α/∂q_l = X⁻¹ ψ_l + (X⁻¹ Ṡ_l) × ν`, `∂α/∂q̇_l = X⁻¹ (2 Ṡ_l + S_l × v)`, `∂α/∂q̈_l = X⁻¹ S_l`
/// (`X = world_M_frame`, `v` the body's world velocity). Columns of joints that do not support the frame
/// are zero. Outputs are 6×nv, rows `[angular; linear]`.
#[derive(Clone, Debug)]
pub struct FrameDerivatives {
    /// `∂ν/∂q`.
    pub dv_dq: Matrix6xX<f64>,
    /// `∂ν/∂q̇` (= `∂α/∂q̈`, the frame Jacobian in angular-first rows).
    pub dv_dv: Matrix6xX<f64>,
    /// `∂α/∂q`.
    pub da_dq: Matrix6xX<f64>,
    /// `∂α/∂q̇`.
    pub da_dv: Matrix6xX<f64>,
    /// The frame's velocity `ν` (Local).
    pub v: Motion,
    /// The frame's acceleration `α` (Local, gravity offset included).
    pub a: Motion,
    /// `world_M_frame`.
    pub placement: Se3,
}

impl FrameDerivatives {
    /// Zeroed outputs for `model`.
    #[must_use]
    pub fn new(model: &Model) -> Self {
        let z = Matrix6xX::zeros(model.nv);
        Self {
            dv_dq: z.clone(),
            dv_dv: z.clone(),
            da_dq: z.clone(),
            da_dv: z,
            v: Motion::ZERO,
            a: Motion::ZERO,
            placement: Se3::IDENTITY,
        }
    }

    /// Fills the derivatives of frame `id` from the last derivative pass in `data`.
    pub fn compute(&mut self, model: &Model, data: &Data, id: FrameIndex) -> Result<(), ModelError> {
        let f = model
            .frames
            .get(id)
            .ok_or_else(|| ModelError::UnknownFrame { name: format!("#{id}"), candidates: vec![] })?;
        if self.dv_dq.ncols() != model.nv {
            return Err(ModelError::SizeMismatch {
                what: "frame derivative columns",
                expected: model.nv,
                found: self.dv_dq.ncols(),
            });
        }
        let j = f.parent_joint;
        let d = &data.deriv;
        let o_m_f = data.o_m_i[j].compose(&f.placement);
        let vi = d.o_v[j];
        self.placement = o_m_f;
        self.v = o_m_f.act_inv_motion(&vi);
        self.a = o_m_f.act_inv_motion(&d.o_a[j]);
        for m in [&mut self.dv_dq, &mut self.dv_dv, &mut self.da_dq, &mut self.da_dv] {
            m.fill(0.0);
        }
        for &l in &model.supports[j] {
            let c = model.idx_v[l];
            let s = o_m_f.act_inv_motion(&d.o_s[l]);
            let sdot = o_m_f.act_inv_motion(&d.o_sdot[l]);
            let psi = o_m_f.act_inv_motion(&d.o_psi[l]);
            let da_dq = psi + sdot.cross_motion(&self.v);
            let da_dv = sdot.scale(2.0) + s.cross_motion(&self.v);
            put(&mut self.dv_dq, c, &sdot);
            put(&mut self.dv_dv, c, &s);
            put(&mut self.da_dq, c, &da_dq);
            put(&mut self.da_dv, c, &da_dv);
        }
        Ok(())
    }
}

#[inline]
fn put(m: &mut Matrix6xX<f64>, c: usize, x: &Motion) {
    for r in 0..3 {
        m[(r, c)] = x.angular[r];
        m[(r + 3, c)] = x.linear[r];
    }
}
