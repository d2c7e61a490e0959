//! Forward kinematics: body placements, velocities and accelerations (first forward pass of every algorithm).

use crate::data::Data;
use crate::error::{ModelError, check_len};
use crate::model::Model;
use crate::spatial::Motion;

/// Writes `data.li_m_i` and `data.o_m_i` for configuration `q` (length nq).
pub fn forward_kinematics(model: &Model, data: &mut Data, q: &[f64]) -> Result<(), ModelError> {
    check_len("q", q, model.nq)?;
    for i in 1..model.njoints() {
        let li = model.joints[i].placed_transform(&model.joint_placements[i], q[model.idx_q[i]]);
        data.o_m_i[i] = data.o_m_i[model.parents[i]].compose(&li);
        data.li_m_i[i] = li;
    }
    Ok(())
}

/// Placements and body velocities `data.v` (body frame) for `(q, v)`.
pub fn forward_kinematics_vel(model: &Model, data: &mut Data, q: &[f64], qd: &[f64]) -> Result<(), ModelError> {
    check_len("q", q, model.nq)?;
    check_len("v", qd, model.nv)?;
    data.v[0] = Motion::ZERO;
    for i in 1..model.njoints() {
        let p = model.parents[i];
        let joint = &model.joints[i];
        let li = joint.placed_transform(&model.joint_placements[i], q[model.idx_q[i]]);
        data.o_m_i[i] = data.o_m_i[p].compose(&li);
        data.v[i] = li.act_inv_motion(&data.v[p]) + joint.motion(qd[model.idx_v[i]]);
        data.li_m_i[i] = li;
    }
    Ok(())
}

/// Placements, velocities and accelerations for `(q, v, a)`: `data.a` is the kinematic spatial
/// acceleration (no gravity), `data.a_gf` the same with the gravity offset.
pub fn forward_kinematics_acc(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
) -> Result<(), ModelError> {
    check_len("q", q, model.nq)?;
    check_len("v", qd, model.nv)?;
    check_len("a", qdd, model.nv)?;
    data.v[0] = Motion::ZERO;
    data.a[0] = Motion::ZERO;
    data.a_gf[0] = Motion::new(crate::spatial::Vec3::zeros(), -data.gravity);
    for i in 1..model.njoints() {
        let p = model.parents[i];
        let joint = &model.joints[i];
        let iv = model.idx_v[i];
        let li = joint.placed_transform(&model.joint_placements[i], q[model.idx_q[i]]);
        data.o_m_i[i] = data.o_m_i[p].compose(&li);
        let vj = joint.motion(qd[iv]);
        let v = li.act_inv_motion(&data.v[p]) + vj;
        let a = li.act_inv_motion(&data.a[p]) + joint.motion(qdd[iv]) + v.cross_motion(&vj);
        data.a_gf[i] = Motion::new(a.angular, a.linear - data.o_m_i[i].rotation.tr_mul(&data.gravity));
        data.v[i] = v;
        data.a[i] = a;
        data.li_m_i[i] = li;
    }
    Ok(())
}
