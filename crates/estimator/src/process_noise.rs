//! The process noise `Q` of one prediction, added to `P̌ = G P̂ Gᵀ`.
//!
//! Two models of the torque random walk ([`TauWalk`]):
//! - `Step` (the paper's): τ jumps at the samples and is held between them, so `Q` is diagonal — the
//!   configured `(q, q̇, τ)` variances per nominal step, scaled by `dt / dt_nominal` and by the adaptive
//!   factors.
//! - `Continuous`: τ is a Wiener process inside the sample as well (intensity `S = Q_ττ / dt`). Through
//!   the dynamics a torque that drifts within the sample moves q̇ and q, so the noise is correlated. For
//!   the dynamics linearised about the step (`B_q = ∂q(t+dt)/∂τ`, `B_v = ∂q̇(t+dt)/∂τ`, the τ columns of
//!   `G`, which equal `M⁻¹dt²/2` and `M⁻¹dt` to first order), the exact discretisation of that walk adds
//!
//!   ```text
//!   Q_vτ = B_v Q_ττ / 2        Q_vv = B_v Q_ττ B_vᵀ / 3
//!   Q_qτ = B_q Q_ττ / 3        Q_qv = B_q Q_ττ B_vᵀ / 4        Q_qq = B_q Q_ττ B_qᵀ / 5
//!   ```
//!
//!   (the white-noise-jerk model of tracking, Bar-Shalom et al. §6.2, with M⁻¹ in place of the unit
//!   acceleration gain; the coefficients are the Gram matrix of 1, s, s² on [0, 1], positive definite).
//!   It is what makes the state at a sample consistent with the accelerometer there: with `Step` the
//!   filter's τ matches the sample instant while the dynamics ask for the mean over the next interval,
//!   half a sample later, and the smoother is pulled between the two.

use nalgebra::DMatrix;

use crate::setup::FilterSetup;

/// How the torque random walk enters the process noise.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TauWalk {
    /// τ held constant within the sample, a jump at each: diagonal `Q` (the paper's model).
    #[default]
    Step,
    /// τ a Wiener process within the sample too: `Q` correlates q, q̇ and τ through the dynamics.
    Continuous,
}

/// Scratch for the correlated terms (allocated once per filter).
#[derive(Clone, Debug)]
pub(crate) struct NoiseScratch {
    /// `B_q Q_ττ` and `B_v Q_ττ`.
    bs: [DMatrix<f64>; 2],
    /// One `nv × nv` product.
    prod: DMatrix<f64>,
}

impl NoiseScratch {
    /// For a model with `nv` velocities.
    pub(crate) fn new(nv: usize) -> Self {
        let z = || DMatrix::zeros(nv, nv);
        Self { bs: [z(), z()], prod: z() }
    }
}

/// Adds `Q` for a step of `scale = dt / dt_nominal` to `p_pred`, whose prediction had Jacobian `g`.
/// `q_scale` are the adaptive factors per state (`None`: all 1).
pub(crate) fn add_process_noise(
    setup: &FilterSetup,
    g: &DMatrix<f64>,
    scale: f64,
    q_scale: Option<&[f64]>,
    scratch: &mut NoiseScratch,
    p_pred: &mut DMatrix<f64>,
) {
    let q = &setup.options.process_noise;
    let variance = |i: usize| q[i] * scale * q_scale.map_or(1.0, |f| f[i]);
    for i in 0..p_pred.nrows() {
        p_pred[(i, i)] += variance(i);
    }
    if setup.options.tau_walk == TauWalk::Continuous {
        let nv = setup.nv();
        add_correlated(g, nv, &|j| variance(2 * nv + j), scratch, p_pred);
    }
}

/// The correlated blocks of the continuous walk (module docs): `s(j)` is τ_j's variance this step.
fn add_correlated(g: &DMatrix<f64>, nv: usize, s: &dyn Fn(usize) -> f64, w: &mut NoiseScratch, p: &mut DMatrix<f64>) {
    let (q_rows, v_rows, tau) = (0, nv, 2 * nv);
    for (bs, rows) in w.bs.iter_mut().zip([q_rows, v_rows]) {
        bs.copy_from(&g.view((rows, tau), (nv, nv)));
        for j in 0..nv {
            bs.column_mut(j).scale_mut(s(j));
        }
    }
    let [bs_q, bs_v] = &w.bs;
    // With τ: Q_qτ = B_q S / 3, Q_vτ = B_v S / 2 (`bs` holds B S).
    add_block(p, q_rows, tau, bs_q, 1.0 / 3.0);
    add_block(p, v_rows, tau, bs_v, 0.5);
    // Among q and q̇: (B S) Bᵀ with the Gram coefficients.
    for (bs, rows, other, c) in
        [(bs_q, q_rows, q_rows, 0.2), (bs_q, q_rows, v_rows, 0.25), (bs_v, v_rows, v_rows, 1.0 / 3.0)]
    {
        w.prod.gemm(c, bs, &g.view((other, tau), (nv, nv)).transpose(), 0.0);
        add_block(p, rows, other, &w.prod, 1.0);
    }
}

/// `p[r.., c..] += f m` and `p[c.., r..] += f mᵀ`; on the diagonal (`r = c`) the symmetric part once.
fn add_block(p: &mut DMatrix<f64>, r: usize, c: usize, m: &DMatrix<f64>, f: f64) {
    let nv = m.nrows();
    for a in 0..nv {
        for b in 0..nv {
            if r == c {
                p[(r + a, r + b)] += 0.5 * f * (m[(a, b)] + m[(b, a)]);
            } else {
                p[(r + a, c + b)] += f * m[(a, b)];
                p[(c + b, r + a)] += f * m[(a, b)];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    /// The linear system `q̇ = v, v̇ = A τ, τ̇ = w` (`w` white, intensity `S`): its one-step noise by
    /// quadrature, `∫₀^dt Φ(t) L S Lᵀ Φ(t)ᵀ dt` with `Φ(t) L = [A t²/2; A t; I]`.
    fn quadrature(a: &DMatrix<f64>, s: &[f64], dt: f64) -> DMatrix<f64> {
        let nv = a.nrows();
        let mut q = DMatrix::zeros(3 * nv, 3 * nv);
        let steps = 2000;
        let sd = DMatrix::from_diagonal(&DVector::from_column_slice(s));
        for k in 0..=steps {
            let t = dt * k as f64 / steps as f64;
            let w = if k == 0 || k == steps {
                1.0
            } else if k % 2 == 1 {
                4.0
            } else {
                2.0
            };
            let mut phi_l = DMatrix::zeros(3 * nv, nv);
            phi_l.view_mut((0, 0), (nv, nv)).copy_from(&(a * (t * t / 2.0)));
            phi_l.view_mut((nv, 0), (nv, nv)).copy_from(&(a * t));
            phi_l.view_mut((2 * nv, 0), (nv, nv)).fill_with_identity();
            q += &phi_l * &sd * phi_l.transpose() * (w * dt / (3.0 * steps as f64));
        }
        q
    }

    fn assert_close(got: &DMatrix<f64>, want: &DMatrix<f64>, rel: f64) {
        for r in 0..want.nrows() {
            for c in 0..want.ncols() {
                let scale = (want[(r, r)] * want[(c, c)]).sqrt().max(f64::MIN_POSITIVE);
                let (g, w) = (got[(r, c)], want[(r, c)]);
                assert!((g - w).abs() <= rel * scale, "({r}, {c}): {g} vs {w}");
            }
        }
    }

    #[test]
    fn continuous_walk_is_the_exact_discretisation_of_the_linear_system() {
        let (nv, dt) = (3, 0.01);
        // Not symmetric: a transposed q/q̇ block would show.
        let a = DMatrix::from_row_slice(nv, nv, &[2.0, -0.5, 0.1, 0.9, 3.0, 0.7, -0.4, 0.2, 1.5]);
        let s_rate = [4.0, 1.0, 0.25]; // intensity per second
        let s_step: Vec<f64> = s_rate.iter().map(|v| v * dt).collect();
        // G of the step: B_q = A dt²/2, B_v = A dt (exact for this system).
        let mut g = DMatrix::identity(3 * nv, 3 * nv);
        g.view_mut((0, 2 * nv), (nv, nv)).copy_from(&(&a * (dt * dt / 2.0)));
        g.view_mut((nv, 2 * nv), (nv, nv)).copy_from(&(&a * dt));
        let mut p = DMatrix::zeros(3 * nv, 3 * nv);
        for j in 0..nv {
            p[(2 * nv + j, 2 * nv + j)] = s_step[j];
        }
        add_correlated(&g, nv, &|j| s_step[j], &mut NoiseScratch::new(nv), &mut p);
        assert_close(&p, &quadrature(&a, &s_rate, dt), 1e-9);
        assert_eq!(p, p.transpose());
        assert!(p.clone().cholesky().is_some());
    }

    /// For any G (B_q and B_v not proportional) the added Q is `Σ_j s_j V_j H V_jᵀ`, `V_j = [b_qj; b_vj;
    /// e_j]` (the τ_j columns), `H` the Gram matrix of 1, s, s²; augmented states stay untouched.
    #[test]
    fn correlated_blocks_match_the_gram_form_for_a_general_jacobian() {
        let (nv, extra) = (4, 2);
        let n = 3 * nv + extra;
        let g = DMatrix::from_fn(n, n, |r, c| ((r * 7 + c * 13) % 11) as f64 * 0.01 - 0.05);
        let s = |j: usize| 0.1 * (j + 1) as f64;
        let hilbert = DMatrix::from_row_slice(3, 3, &[0.2, 0.25, 1.0 / 3.0, 0.25, 1.0 / 3.0, 0.5, 1.0 / 3.0, 0.5, 1.0]);
        let mut want = DMatrix::zeros(n, n);
        for j in 0..nv {
            let mut v = DMatrix::zeros(n, 3);
            for a in 0..nv {
                v[(a, 0)] = g[(a, 2 * nv + j)];
                v[(nv + a, 1)] = g[(nv + a, 2 * nv + j)];
            }
            v[(2 * nv + j, 2)] = 1.0;
            want += &v * &hilbert * v.transpose() * s(j);
        }
        for j in 0..nv {
            want[(2 * nv + j, 2 * nv + j)] -= s(j); // add_correlated leaves Q_ττ to the diagonal pass
        }
        let mut p = DMatrix::zeros(n, n);
        add_correlated(&g, nv, &s, &mut NoiseScratch::new(nv), &mut p);
        for r in 0..n {
            for c in 0..n {
                assert!((p[(r, c)] - want[(r, c)]).abs() <= 1e-15, "({r}, {c}): {} vs {}", p[(r, c)], want[(r, c)]);
            }
        }
        assert!(p.rows(3 * nv, extra).iter().all(|v| *v == 0.0));
    }
}
