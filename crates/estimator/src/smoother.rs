//! Fixed-interval Rauch–Tung–Striebel smoothing over the filter's stored linearisations.
//!
//! From the last step back, with `P̌ₖ₊₁ = Gₖ₊₁ P̂ₖ Gₖ₊₁ᵀ + Qₖ₊₁` recomputed exactly as the filter formed it:
//!
//! ```text
//! Cₖ   = P̂ₖ Gₖ₊₁ᵀ P̌ₖ₊₁⁻¹                 (by a Cholesky solve, never an inverse)
//! x̃ₖ   = x̂ₖ + Cₖ (x̃ₖ₊₁ − x̌ₖ₊₁)
//! P̃ₖ   = P̂ₖ + Cₖ (P̃ₖ₊₁ − P̌ₖ₊₁) Cₖᵀ
//! ```
//!
//! The iterated filter's posterior means and its Jacobians `G` at them are used as they are (the
//! "linearised RTS" of an IEKF). Steps without a prediction (`dt = 0`) pass the smoothed estimate through.

use nalgebra::{DMatrix, DVector};

use crate::error::EstimatorError;
use crate::iekf::History;
use crate::setup::FilterSetup;

/// One smoothed estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct SmoothedStep {
    /// Time, s.
    pub t_s: f64,
    /// Smoothed mean.
    pub x: DVector<f64>,
    /// Diagonal of the smoothed covariance.
    pub variance: DVector<f64>,
}

/// Smooths a recorded [`History`]; returns one estimate per filter step, in order.
pub fn rts_smooth(setup: &FilterSetup, history: &History) -> Result<Vec<SmoothedStep>, EstimatorError> {
    let k_max = history.steps.len();
    let mut out: Vec<SmoothedStep> = Vec::with_capacity(k_max);
    let Some(last) = history.steps.last() else { return Ok(out) };
    let n = last.x_post.len();
    let mut xs = last.x_post.clone();
    let mut ps = last.p_post.clone();
    out.push(SmoothedStep { t_s: last.t_s, x: xs.clone(), variance: ps.diagonal() });
    let mut p_pred = DMatrix::zeros(n, n);
    let mut tmp = DMatrix::zeros(n, n);
    for k in (0..k_max - 1).rev() {
        let cur = &history.steps[k];
        let next = &history.steps[k + 1];
        if let Some((g, scale)) = &next.transition {
            // P̌ = G P̂ Gᵀ + Q, formed exactly as the filter did.
            tmp.gemm(1.0, g, &cur.p_post, 0.0);
            p_pred.gemm(1.0, &tmp, &g.transpose(), 0.0);
            match &next.process_noise_scale {
                Some(f) => {
                    for i in 0..n {
                        p_pred[(i, i)] += setup.options.process_noise[i] * scale * f[i];
                    }
                }
                None => {
                    for i in 0..n {
                        p_pred[(i, i)] += setup.options.process_noise[i] * scale;
                    }
                }
            }
            // Cᵀ = P̌⁻¹ G P̂ (P̌ and P̂ symmetric); tmp holds G P̂.
            let chol = crate::linalg::Cholesky::of(&p_pred).ok_or_else(|| {
                EstimatorError::Smoother(format!(
                    "step {} (t = {} s): predicted covariance not positive definite",
                    k + 1,
                    next.t_s
                ))
            })?;
            let ct = chol.solve(&tmp);
            let c = ct.transpose();
            let dx = &xs - &next.x_prior;
            let dp = &ps - &p_pred;
            xs = &cur.x_post + &c * dx;
            ps = &cur.p_post + &c * dp * &ct;
            ps = (&ps + ps.transpose()) * 0.5;
        } else {
            // No prediction between the two steps: the same instant, so the later (smoothed) estimate
            // already carries all the information.
        }
        if xs.iter().any(|v| !v.is_finite()) {
            return Err(EstimatorError::Smoother(format!("step {k} (t = {} s): non-finite smoothed state", cur.t_s)));
        }
        out.push(SmoothedStep { t_s: cur.t_s, x: xs.clone(), variance: ps.diagonal() });
    }
    out.reverse();
    Ok(out)
}
