//! Composite-rigid-body algorithm: the joint-space inertia matrix `M(q)`.

use nalgebra::DMatrix;

use crate::data::Data;
use crate::error::{ModelError, check_len};
use crate::model::Model;

/// Computes `M(q)` (full symmetric, nv×nv) into `data.mass_matrix`. Also writes the placements.
pub fn crba<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DMatrix<f64>, ModelError> {
    check_len("q", q, model.nq)?;
    for i in 1..model.njoints() {
        let li = model.joints[i].placed_transform(&model.joint_placements[i], q[model.idx_q[i]]);
        data.o_m_i[i] = data.o_m_i[model.parents[i]].compose(&li);
        data.li_m_i[i] = li;
        data.ycrb[i] = model.inertias[i];
    }
    for i in (1..model.njoints()).rev() {
        let joint = &model.joints[i];
        let iv = model.idx_v[i];
        // F = Ycrb_i S_i, then carried up the support of i.
        let mut f = data.ycrb[i].apply(&joint.motion(1.0));
        data.mass_matrix[(iv, iv)] = joint.project(&f);
        let mut j = i;
        while model.parents[j] > 0 {
            f = data.li_m_i[j].act_force(&f);
            j = model.parents[j];
            let jv = model.idx_v[j];
            let mji = model.joints[j].project(&f);
            data.mass_matrix[(jv, iv)] = mji;
            data.mass_matrix[(iv, jv)] = mji;
        }
        let p = model.parents[i];
        if p > 0 {
            let y = data.li_m_i[i].act_inertia(&data.ycrb[i]);
            data.ycrb[p] += y;
        }
    }
    // Entries between joints on different branches are structural zeros: never written, zero since Data::new.
    Ok(&data.mass_matrix)
}
