//! Recursive Newton–Euler algorithm: inverse dynamics `τ = M(q) q̈ + C(q, q̇) q̇ + g(q)`.

use nalgebra::DVector;

use crate::data::Data;
use crate::error::{ModelError, check_len};
use crate::model::Model;
use crate::spatial::{Motion, Vec3};

#[derive(Clone, Copy)]
enum Out {
    Tau,
    Nle,
    Gravity,
}

/// Inverse dynamics with gravity. Writes `data.tau` (nv) and, as by-products, the placements, body
/// velocities `data.v`, kinematic accelerations `data.a` (so frame quantities and IMU readings can be read
/// afterwards for this `(q, q̇, q̈)`) and body forces `data.f`.
pub fn rnea<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
) -> Result<&'d DVector<f64>, ModelError> {
    check_len("q", q, model.nq)?;
    check_len("v", qd, model.nv)?;
    check_len("a", qdd, model.nv)?;
    run(model, data, q, Some(qd), Some(qdd), Out::Tau);
    Ok(&data.tau)
}

/// Nonlinear effects `C(q, q̇) q̇ + g(q)` = `rnea(q, q̇, 0)`, written to `data.nle`.
pub fn nonlinear_effects<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
) -> Result<&'d DVector<f64>, ModelError> {
    check_len("q", q, model.nq)?;
    check_len("v", qd, model.nv)?;
    run(model, data, q, Some(qd), None, Out::Nle);
    Ok(&data.nle)
}

/// Generalized gravity `g(q)` = `rnea(q, 0, 0)`, written to `data.g`.
pub fn generalized_gravity<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DVector<f64>, ModelError> {
    check_len("q", q, model.nq)?;
    run(model, data, q, None, None, Out::Gravity);
    Ok(&data.g)
}

fn run(model: &Model, data: &mut Data, q: &[f64], qd: Option<&[f64]>, qdd: Option<&[f64]>, out: Out) {
    let minus_g = -data.gravity;
    data.v[0] = Motion::ZERO;
    data.a[0] = Motion::ZERO;
    data.a_gf[0] = Motion::new(Vec3::zeros(), minus_g);
    for i in 1..model.njoints() {
        let p = model.parents[i];
        let joint = &model.joints[i];
        let iv = model.idx_v[i];
        let li = joint.placed_transform(&model.joint_placements[i], q[model.idx_q[i]]);
        data.o_m_i[i] = data.o_m_i[p].compose(&li);
        let vj = joint.motion(qd.map_or(0.0, |v| v[iv]));
        let v = li.act_inv_motion(&data.v[p]) + vj;
        let mut a_gf = li.act_inv_motion(&data.a_gf[p]) + v.cross_motion(&vj);
        if let Some(a) = qdd {
            a_gf += joint.motion(a[iv]);
        }
        let y = &model.inertias[i];
        data.f[i] = y.apply(&a_gf) + v.cross_force(&y.apply(&v));
        data.a[i] = Motion::new(a_gf.angular, a_gf.linear + data.o_m_i[i].rotation.tr_mul(&data.gravity));
        data.a_gf[i] = a_gf;
        data.v[i] = v;
        data.li_m_i[i] = li;
    }
    let target = match out {
        Out::Tau => &mut data.tau,
        Out::Nle => &mut data.nle,
        Out::Gravity => &mut data.g,
    };
    for i in (1..model.njoints()).rev() {
        let f = data.f[i];
        target[model.idx_v[i]] = model.joints[i].project(&f);
        let p = model.parents[i];
        if p > 0 {
            let fp = data.li_m_i[i].act_force(&f);
            data.f[p] += fp;
        }
    }
}
