//! Composite-rigid-body algorithm: the joint-space inertia matrix `M(q)`, in world coordinates.
//!
//! Every body inertia and joint motion subspace is expressed once in the world frame; composite inertias
//! then accumulate by plain addition (`Yc[parent] += Yc[i]`) and each entry is one spatial dot product
//! `M[j,i] = S_jᵀ (Yc_i S_i)` for `j` in the support of `i` — no change of frame inside the double loop.

use nalgebra::DMatrix;

use crate::data::Data;
use crate::error::{ModelError, check_len};
use crate::model::Model;
use crate::spatial::Force;

/// Computes `M(q)` (full symmetric, nv×nv) into `data.mass_matrix`. Also writes the placements.
pub fn crba<'d>(model: &Model, data: &'d mut Data, q: &[f64]) -> Result<&'d DMatrix<f64>, ModelError> {
    check_len("q", q, model.nq)?;
    let n = model.njoints();
    for i in 1..n {
        let li = model.joints[i].placed_transform(&model.joint_placements[i], q[model.idx_q[i]]);
        let o = data.o_m_i[model.parents[i]].compose(&li);
        data.o_m_i[i] = o;
        data.li_m_i[i] = li;
        data.ycrb[i] = o.act_inertia(&model.inertias[i]);
        // S_i in world coordinates (reuses the acceleration buffer, which CRBA does not otherwise touch).
        data.c[i] = o.act_motion(&model.joints[i].motion(1.0));
    }
    for i in (1..n).rev() {
        let iv = model.idx_v[i];
        let f: Force = data.ycrb[i].apply(&data.c[i]);
        for &j in &model.supports[i] {
            let jv = model.idx_v[j];
            let mji = f.dot(&data.c[j]);
            data.mass_matrix[(jv, iv)] = mji;
            data.mass_matrix[(iv, jv)] = mji;
        }
        let p = model.parents[i];
        if p > 0 {
            let y = data.ycrb[i];
            data.ycrb[p] += y;
        }
    }
    // Entries between joints on different branches are structural zeros: never written, zero since Data::new.
    Ok(&data.mass_matrix)
}
