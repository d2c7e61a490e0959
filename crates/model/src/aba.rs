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

/// Lower Cholesky factor `L` of a symmetric positive-definite `m` (`m = L Lᵀ`) into `l` (same size; the
/// strict upper triangle is zeroed), by faer's `llt`. Only the lower triangle of `m` is read. No allocation
/// for `nv` up to a few hundred (faer's scratch is on the stack).
pub fn cholesky_in_place(m: &nalgebra::DMatrix<f64>, l: &mut nalgebra::DMatrix<f64>) -> Result<(), ModelError> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::llt::factor::{LltError, cholesky_in_place as llt, cholesky_in_place_scratch};
    let n = m.nrows();
    let mut lf = faer::MatMut::from_column_major_slice_mut(l.as_mut_slice(), n, n);
    lf.copy_from_triangular_lower(faer::MatRef::from_column_major_slice(m.as_slice(), n, n));
    let req = cholesky_in_place_scratch::<f64>(n, faer::Par::Seq, Default::default());
    let mut on_stack = [std::mem::MaybeUninit::<u8>::uninit(); 4096];
    let mut heap;
    let stack = if MemStack::new(&mut on_stack).can_hold(req) {
        MemStack::new(&mut on_stack)
    } else {
        heap = MemBuffer::new(req);
        MemStack::new(&mut heap)
    };
    let result = llt(lf.as_mut(), Default::default(), faer::Par::Seq, stack, Default::default());
    for j in 0..n {
        for i in 0..j {
            lf[(i, j)] = 0.0;
        }
    }
    match result {
        Err(LltError::NonPositivePivot { index }) => Err(ModelError::NotPositiveDefinite { index }),
        Ok(_) => match (0..n).find(|&j| !lf[(j, j)].is_finite()) {
            Some(index) => Err(ModelError::NotPositiveDefinite { index }),
            None => Ok(()),
        },
    }
}

/// Solves `L Lᵀ x = b` in place (`L` from [`cholesky_in_place`]), by faer's triangular solves.
pub fn cholesky_solve_in_place(l: &nalgebra::DMatrix<f64>, b: &mut DVector<f64>) {
    use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
    let n = l.nrows();
    let lf = faer::MatRef::from_column_major_slice(l.as_slice(), n, n);
    let mut x = faer::MatMut::from_column_major_slice_mut(b.as_mut_slice(), n, 1);
    solve_lower_triangular_in_place(lf, x.as_mut(), faer::Par::Seq);
    solve_upper_triangular_in_place(lf.transpose(), x, faer::Par::Seq);
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_factors_solves_and_reports_the_failing_pivot() {
        let m = nalgebra::DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let mut l = nalgebra::DMatrix::from_element(3, 3, f64::NAN);
        cholesky_in_place(&m, &mut l).unwrap();
        assert!((&l * l.transpose() - &m).amax() < 1e-14);
        assert_eq!((l[(0, 1)], l[(0, 2)], l[(1, 2)]), (0.0, 0.0, 0.0));
        let b = DVector::from_vec(vec![1.0, -2.0, 0.5]);
        let mut x = b.clone();
        cholesky_solve_in_place(&l, &mut x);
        assert!((&m * x - b).amax() < 1e-14);
        let mut bad = m.clone();
        bad[(2, 2)] = 0.0;
        assert!(matches!(cholesky_in_place(&bad, &mut l), Err(ModelError::NotPositiveDefinite { index: 2 })));
        bad[(1, 1)] = f64::NAN;
        assert!(matches!(cholesky_in_place(&bad, &mut l), Err(ModelError::NotPositiveDefinite { index: 1 })));
        // Large enough for the heap scratch.
        let n = 600;
        let big = nalgebra::DMatrix::from_fn(n, n, |i, j| if i == j { 2.0 } else { 1.0 / (n as f64) });
        let mut lb = nalgebra::DMatrix::zeros(n, n);
        cholesky_in_place(&big, &mut lb).unwrap();
        assert!((&lb * lb.transpose() - &big).amax() < 1e-12);
    }
}
