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
use crate::iekf::{History, HistoryStep};
use crate::process_noise::{NoiseScratch, add_process_noise};
use crate::setup::FilterSetup;

/// A Gaussian estimate: mean and full covariance.
pub type Gaussian = (DVector<f64>, DMatrix<f64>);

/// What the backward pass calls with each smoothed estimate: time, mean, covariance.
type Visit<'a> = dyn FnMut(f64, &DVector<f64>, &DMatrix<f64>) + 'a;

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
    let mut out: Vec<SmoothedStep> = Vec::with_capacity(history.steps.len());
    backward(setup, history, &mut |t_s, x, p| out.push(SmoothedStep { t_s, x: x.clone(), variance: p.diagonal() }))?;
    out.reverse();
    Ok(out)
}

/// The smoothed initial state `(x̃₀, P̃₀)` at [`History::t0_s`]: [`rts_smooth`]'s recursion carried one step
/// further, back through the first prediction from `(x₀, P₀)`, with the full covariance. With no steps, the
/// initial state itself. This is what a moving-start initialisation carries into its next pass.
pub fn smooth_to_start(setup: &FilterSetup, history: &History) -> Result<Gaussian, EstimatorError> {
    let Some(first) = history.steps.first() else { return Ok((history.x0.clone(), history.p0.clone())) };
    let mut at_first: Option<Gaussian> = None;
    backward(setup, history, &mut |_, x, p| at_first = Some((x.clone(), p.clone())))?;
    let (xs, ps) = at_first.unwrap_or_else(|| (first.x_post.clone(), first.p_post.clone()));
    let start = Linearisation { t_s: history.t0_s, x_post: &history.x0, p_post: &history.p0 };
    let mut work = Work::new(xs.len(), setup.nv());
    match rts_step(setup, &start, first, &xs, &ps, &mut work, 0)? {
        Some(r) => Ok(r),
        None => Ok((xs, ps)),
    }
}

/// A filter estimate the backward pass steps to.
struct Linearisation<'a> {
    t_s: f64,
    x_post: &'a DVector<f64>,
    p_post: &'a DMatrix<f64>,
}

/// Scratch of one backward step.
struct Work {
    p_pred: DMatrix<f64>,
    tmp: DMatrix<f64>,
    noise: NoiseScratch,
}

impl Work {
    fn new(n: usize, nv: usize) -> Self {
        Self { p_pred: DMatrix::zeros(n, n), tmp: DMatrix::zeros(n, n), noise: NoiseScratch::new(nv) }
    }
}

/// The backward recursion from the last step to the first; `visit(t_s, x̃, P̃)` sees every smoothed
/// estimate, last first.
fn backward(setup: &FilterSetup, history: &History, visit: &mut Visit<'_>) -> Result<(), EstimatorError> {
    let Some(last) = history.steps.last() else { return Ok(()) };
    let mut xs = last.x_post.clone();
    let mut ps = last.p_post.clone();
    visit(last.t_s, &xs, &ps);
    let mut work = Work::new(xs.len(), setup.nv());
    for k in (0..history.steps.len() - 1).rev() {
        let cur = &history.steps[k];
        let at = Linearisation { t_s: cur.t_s, x_post: &cur.x_post, p_post: &cur.p_post };
        if let Some((x, p)) = rts_step(setup, &at, &history.steps[k + 1], &xs, &ps, &mut work, k + 1)? {
            xs = x;
            ps = p;
        }
        // Without a prediction between the two steps (the same instant) the later smoothed estimate
        // already carries all the information: it passes through.
        visit(cur.t_s, &xs, &ps);
    }
    Ok(())
}

/// One RTS step from the smoothed `(xs, ps)` of step `next` (index `k_next`) back to the filter estimate
/// `cur`; `None` when `next` predicted nothing.
fn rts_step(
    setup: &FilterSetup,
    cur: &Linearisation<'_>,
    next: &HistoryStep,
    xs: &DVector<f64>,
    ps: &DMatrix<f64>,
    work: &mut Work,
    k_next: usize,
) -> Result<Option<Gaussian>, EstimatorError> {
    let Some((g, scale)) = &next.transition else { return Ok(None) };
    let Work { p_pred, tmp, noise } = work;
    // P̌ = G P̂ Gᵀ + Q, formed exactly as the filter did.
    tmp.gemm(1.0, g, cur.p_post, 0.0);
    p_pred.gemm(1.0, tmp, &g.transpose(), 0.0);
    let q_scale = next.process_noise_scale.as_ref().map(DVector::as_slice);
    add_process_noise(setup, g, *scale, q_scale, noise, p_pred);
    // Cᵀ = P̌⁻¹ G P̂ (P̌ and P̂ symmetric); tmp holds G P̂.
    let chol = crate::linalg::Cholesky::of(p_pred).ok_or_else(|| {
        EstimatorError::Smoother(format!(
            "step {k_next} (t = {} s): predicted covariance not positive definite",
            next.t_s
        ))
    })?;
    let ct = chol.solve(tmp);
    let c = ct.transpose();
    let x = cur.x_post + &c * (xs - &next.x_prior);
    let p = cur.p_post + &c * (ps - &*p_pred) * &ct;
    let p = (&p + p.transpose()) * 0.5;
    if x.iter().any(|v| !v.is_finite()) {
        return Err(EstimatorError::Smoother(format!(
            "step {} (t = {} s): non-finite smoothed state",
            k_next.saturating_sub(1),
            cur.t_s
        )));
    }
    Ok(Some((x, p)))
}
