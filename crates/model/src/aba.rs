//! Forward dynamics `q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − g(q))`: the articulated-body algorithm, and the
//! alternative CRBA + Cholesky path.

use nalgebra::DVector;

use crate::data::Data;
use crate::error::{ModelError, check_len};
use crate::model::Model;
use crate::spatial::{ArticulatedInertia, Motion, Vec3};

/// Articulated-body algorithm. Writes `data.ddq` (nv) and, as by-products, placements, body velocities
/// `data.v` and kinematic accelerations `data.a` consistent with `(q, q̇, q̈ = data.ddq)`, so frame
/// quantities and IMU readings can be read afterwards without another kinematics pass.
pub fn aba<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
    tau: &[f64],
) -> Result<&'d DVector<f64>, ModelError> {
    check_len("q", q, model.nq)?;
    check_len("v", qd, model.nv)?;
    check_len("tau", tau, model.nv)?;
    let n = model.njoints();
    data.v[0] = Motion::ZERO;
    // Pass 1: kinematics, bias accelerations and forces.
    for i in 1..n {
        let p = model.parents[i];
        let joint = &model.joints[i];
        let li = joint.placed_transform(&model.joint_placements[i], q[model.idx_q[i]]);
        data.o_m_i[i] = data.o_m_i[p].compose(&li);
        let vj = joint.motion(qd[model.idx_v[i]]);
        let v = li.act_inv_motion(&data.v[p]) + vj;
        data.c[i] = v.cross_motion(&vj);
        let y = &model.inertias[i];
        data.ia[i] = ArticulatedInertia::from(*y);
        data.pa[i] = v.cross_force(&y.apply(&v));
        data.v[i] = v;
        data.li_m_i[i] = li;
    }
    // Pass 2: articulated inertias, leaves to root.
    for i in (1..n).rev() {
        let joint = &model.joints[i];
        let u_col = data.ia[i].apply(&joint.motion(1.0));
        let d = joint.project(&u_col);
        let inv_d = 1.0 / d;
        let u = tau[model.idx_v[i]] - joint.project(&data.pa[i]);
        data.u_col[i] = u_col;
        data.inv_d[i] = inv_d;
        data.u[i] = u;
        let p = model.parents[i];
        if p > 0 {
            let mut ia = data.ia[i];
            ia.sub_rank_one(&u_col, inv_d);
            let pa = data.pa[i] + ia.apply(&data.c[i]) + u_col.scale(u * inv_d);
            let li = &data.li_m_i[i];
            let ia_p = li.act_articulated(&ia);
            data.ia[p].add_assign(&ia_p);
            let pa_p = li.act_force(&pa);
            data.pa[p] += pa_p;
        }
    }
    // Pass 3: accelerations, root to leaves (gravity as a base acceleration).
    data.a_gf[0] = Motion::new(Vec3::zeros(), -data.gravity);
    for i in 1..n {
        let p = model.parents[i];
        let joint = &model.joints[i];
        let mut a = data.li_m_i[i].act_inv_motion(&data.a_gf[p]) + data.c[i];
        let qdd = (data.u[i] - data.u_col[i].dot(&a)) * data.inv_d[i];
        a += joint.motion(qdd);
        data.ddq[model.idx_v[i]] = qdd;
        data.a[i] = Motion::new(a.angular, a.linear + data.o_m_i[i].rotation.tr_mul(&data.gravity));
        data.a_gf[i] = a;
    }
    Ok(&data.ddq)
}

/// Forward dynamics by CRBA + nonlinear effects + an in-place Cholesky solve. Writes `data.mass_matrix`,
/// `data.mass_chol`, `data.nle` and `data.ddq`. Unlike [`aba`] it does not leave accelerations in `data.a`.
pub fn forward_dynamics_cholesky<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
    tau: &[f64],
) -> Result<&'d DVector<f64>, ModelError> {
    check_len("tau", tau, model.nv)?;
    crate::crba::crba(model, data, q)?;
    crate::rnea::nonlinear_effects(model, data, q, qd)?;
    cholesky_in_place(&data.mass_matrix, &mut data.mass_chol)?;
    for k in 0..model.nv {
        data.ddq[k] = tau[k] - data.nle[k];
    }
    cholesky_solve_in_place(&data.mass_chol, &mut data.ddq);
    Ok(&data.ddq)
}

/// Lower Cholesky factor `L` of a symmetric positive-definite `m` (`m = L Lᵀ`) into `l` (same size).
pub fn cholesky_in_place(m: &nalgebra::DMatrix<f64>, l: &mut nalgebra::DMatrix<f64>) -> Result<(), ModelError> {
    let n = m.nrows();
    for j in 0..n {
        let mut d = m[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        if !(d > 0.0) {
            return Err(ModelError::NotPositiveDefinite { index: j });
        }
        let d = d.sqrt();
        l[(j, j)] = d;
        for i in (j + 1)..n {
            let mut s = m[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / d;
            l[(j, i)] = 0.0;
        }
    }
    Ok(())
}

/// Solves `L Lᵀ x = b` in place.
pub fn cholesky_solve_in_place(l: &nalgebra::DMatrix<f64>, b: &mut DVector<f64>) {
    let n = l.nrows();
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[(i, k)] * b[k];
        }
        b[i] = s / l[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in (i + 1)..n {
            s -= l[(k, i)] * b[k];
        }
        b[i] = s / l[(i, i)];
    }
}
