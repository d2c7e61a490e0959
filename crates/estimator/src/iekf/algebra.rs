//! The Kalman algebra of a step on faer: `P̌ = G P̂ Gᵀ + Q`, the innovation covariance and its Cholesky
//! factor, the Gauss–Newton gain by triangular solves, and the posterior covariance, all in preallocated
//! buffers (no allocation per step).
//!
//! Two forms give the same posterior:
//!
//! * **covariance** (rows × rows): `S = H P̌ Hᵀ + R = L Lᵀ`; the step `x⁺ = x̌ + (HP̌)ᵀ S⁻¹ ν` needs no
//!   explicit gain; the posterior is `P̌ − WᵀW` with `W = L⁻¹ H P̌` (one triangular solve and one symmetric
//!   rank-m update: [`CovarianceUpdate::Symmetric`]), or the Joseph / simple forms from `Kᵀ = S⁻¹ H P̌`;
//! * **information** (states × states), for rows ≫ states: with `P̌ = L_P L_Pᵀ`, `R = L_R L_Rᵀ` (block
//!   diagonal) and `B = L_R⁻¹ H L_P`, `P̂ = (P̌⁻¹ + HᵀR⁻¹H)⁻¹ = L_P M⁻¹ L_Pᵀ` with `M = I + BᵀB = L_M L_Mᵀ`
//!   (eigenvalues ≥ 1: well conditioned however P̌ is scaled), `x⁺ = x̌ + L_P M⁻¹ Bᵀ L_R⁻¹ ν` and
//!   `νᵀS⁻¹ν = |L_R⁻¹ν|² − |L_M⁻¹ Bᵀ L_R⁻¹ ν|²` (Woodbury).
//!
//! Only the last Gauss–Newton iteration's factors are used for the posterior, after the loop.

use faer::linalg::matmul::matmul;
use faer::linalg::matmul::triangular::{self as tri, BlockStructure};
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::reborrow::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef, Par};
use nalgebra::{DMatrix, DVector};

use crate::jacobian::Row;
use crate::linalg::{self, Scratch, col, col_mut, lower_product, mirror_lower, view, view_mut};
use crate::setup::{CovarianceUpdate, FilterSetup};

/// Which side the update is computed on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Form {
    /// `S = H P̌ Hᵀ + R` (rows × rows).
    Covariance,
    /// `M = I + BᵀB` (states × states).
    Information,
}

/// The information form is chosen (by [`CovarianceUpdate::Auto`]) above this many rows per state.
pub(crate) const INFORMATION_ROWS_PER_STATE: usize = 2;

/// Buffers and factors of the Kalman algebra, sized for `n` states and up to `cap` rows.
#[derive(Debug)]
pub(super) struct KalmanAlgebra {
    par: Par,
    scratch: Scratch,
    form: Form,
    /// Covariance form: `H P̌` (cap × n), then `W = L⁻¹ H P̌` or `R Kᵀ`.
    hp: Mat<f64>,
    /// Covariance form: `S` (lower triangle), then its factor `L` (cap × cap).
    s: Mat<f64>,
    /// `Kᵀ` (Joseph and simple forms), `H P̂` (adaptive noise) (cap × n).
    kt: Mat<f64>,
    /// Information form: `L_P` (n × n, strict upper triangle zero).
    lp: Mat<f64>,
    /// Information form: `C = H L_P`, then `B = L_R⁻¹ C` (cap × n).
    b: Mat<f64>,
    /// Information form: each `R` block's Cholesky factor, in its rows (cap × 3).
    rl: Mat<f64>,
    /// Information form: `M = I + BᵀB`, then `L_M` (n × n).
    mm: Mat<f64>,
    /// n × n scratch (`G P̂`, `A = I − KH`, `Vᵀ = L_M⁻¹ L_Pᵀ`) and a second one (`A P̌`).
    nn: Mat<f64>,
    nn2: Mat<f64>,
    /// Row-space vector: `L⁻¹ν`, then `S⁻¹ν`; or `L_R⁻¹ν` (cap × 1).
    z: Mat<f64>,
    /// State-space vector: `Bᵀ L_R⁻¹ ν`, then `M⁻¹ Bᵀ L_R⁻¹ ν` (n × 1).
    v: Mat<f64>,
}

impl KalmanAlgebra {
    pub(super) fn new(n: usize, cap: usize, par: Par) -> Self {
        Self {
            par,
            scratch: Scratch::for_cholesky(cap.max(n), par),
            form: Form::Covariance,
            hp: Mat::zeros(cap, n),
            s: Mat::zeros(cap, cap),
            kt: Mat::zeros(cap, n),
            lp: Mat::zeros(n, n),
            b: Mat::zeros(cap, n),
            rl: Mat::zeros(cap, 3),
            mm: Mat::zeros(n, n),
            nn: Mat::zeros(n, n),
            nn2: Mat::zeros(n, n),
            z: Mat::zeros(cap, 1),
            v: Mat::zeros(n, 1),
        }
    }

    pub(super) fn par(&self) -> Par {
        self.par
    }

    /// faer's parallelism for the algebra (scratch reallocated for it).
    pub(super) fn set_par(&mut self, par: Par) {
        self.par = par;
        self.scratch = Scratch::for_cholesky(self.s.nrows().max(self.lp.nrows()), par);
    }

    /// `P̌ = G P̂ Gᵀ` (exactly symmetric: lower triangle computed, then mirrored) into `p_pred`; the
    /// process noise is added by the caller.
    ///
    /// The rows of `G` from [`unit_rows_from`] on are unit rows `eᵢ` (the τ random walk, the augmented
    /// states): with `G = [A; E]`, `A` its first `k` rows, `P̌ = [[A P̂ Aᵀ, (A P̂)₂], [(A P̂)₂ᵀ, P̂₂₂]]`,
    /// where `(A P̂)₂` are the columns `k..` of `A P̂` and `P̂₂₂` the block `k.., k..` of `P̂`: `k n² + k² n / 2`
    /// multiply-adds instead of `1.5 n³` (the human: `k = 76` of `n = 114`, 40 % fewer).
    pub(super) fn propagate(&mut self, g: &DMatrix<f64>, p: &DMatrix<f64>, p_pred: &mut DMatrix<f64>) {
        let n = p.nrows();
        let k = unit_rows_from(g);
        let par = self.par;
        let gv = view(g, n, n);
        let pv = view(p, n, n);
        let mut ap = self.nn.as_mut().submatrix_mut(0, 0, k, n);
        matmul(ap.rb_mut(), Accum::Replace, gv.submatrix(0, 0, k, n), pv, 1.0, par);
        let mut out = view_mut(p_pred, n, n);
        let ap = ap.rb();
        lower_product(
            out.rb_mut().submatrix_mut(0, 0, k, k),
            Accum::Replace,
            ap,
            gv.submatrix(0, 0, k, n).transpose(),
            1.0,
            par,
        );
        out.rb_mut().submatrix_mut(k, 0, n - k, k).copy_from(ap.submatrix(0, k, k, n - k).transpose());
        out.rb_mut().submatrix_mut(k, k, n - k, n - k).copy_from_triangular_lower(pv.submatrix(k, k, n - k, n - k));
        mirror_lower(out);
    }

    /// Chooses the form of a step with `m` rows: information when `update` asks for it
    /// ([`CovarianceUpdate::Information`], or [`CovarianceUpdate::Auto`] above
    /// [`INFORMATION_ROWS_PER_STATE`] rows per state) and `P̌` is positive definite (its factor `L_P` is
    /// kept); covariance otherwise.
    pub(super) fn begin(&mut self, update: CovarianceUpdate, m: usize, p_pred: &DMatrix<f64>) -> Form {
        let n = p_pred.nrows();
        let information = match update {
            CovarianceUpdate::Information => true,
            CovarianceUpdate::Auto => m > INFORMATION_ROWS_PER_STATE * n,
            CovarianceUpdate::Joseph | CovarianceUpdate::Simple | CovarianceUpdate::Symmetric => false,
        };
        self.form = Form::Covariance;
        if information {
            let mut lp = self.lp.as_mut();
            lp.copy_from_triangular_lower(view(p_pred, n, n));
            if linalg::cholesky_in_place(lp.rb_mut(), self.par, self.scratch.stack()) {
                zero_strict_upper(lp);
                self.form = Form::Information;
            }
        }
        self.form
    }

    /// Information form: the Cholesky factor of each block of the block-diagonal `R` (first `m` rows),
    /// into its rows of `rl`. Falls back to the covariance form should a block not factorise.
    pub(super) fn factor_noise(&mut self, setup: &FilterSetup, rows: &[Row], r: &DMatrix<f64>, m: usize) {
        if self.form != Form::Information {
            return;
        }
        let r = view(r, m, m);
        for row in rows {
            let (o, d) = (row.offset, setup.sensors[row.sensor].kind.dim());
            let mut l = self.rl.as_mut().submatrix_mut(o, 0, d, d);
            l.copy_from_triangular_lower(r.submatrix(o, o, d, d));
            if !linalg::cholesky_in_place(l.rb_mut(), Par::Seq, self.scratch.stack()) {
                self.form = Form::Covariance;
                return;
            }
        }
    }

    /// After linearising at an iterate (`H` in the first `m` rows of `h`): covariance form `H P̌` and the
    /// lower triangle of `S = H P̌ Hᵀ + R`; information form `C = H L_P`.
    pub(super) fn linearised(&mut self, h: &DMatrix<f64>, p_pred: &DMatrix<f64>, r: &DMatrix<f64>, m: usize) {
        let n = p_pred.nrows();
        let par = self.par;
        let hm = view(h, m, n);
        match self.form {
            Form::Covariance => {
                let mut hp = self.hp.as_mut().submatrix_mut(0, 0, m, n);
                matmul(hp.rb_mut(), Accum::Replace, hm, view(p_pred, n, n), 1.0, par);
                let mut s = self.s.as_mut().submatrix_mut(0, 0, m, m);
                s.copy_from_triangular_lower(view(r, m, m));
                lower_product(s, Accum::Add, hp.rb(), hm.transpose(), 1.0, par);
            }
            Form::Information => {
                let c = self.b.as_mut().submatrix_mut(0, 0, m, n);
                tri::matmul(
                    c,
                    BlockStructure::Rectangular,
                    Accum::Replace,
                    hm,
                    BlockStructure::Rectangular,
                    self.lp.as_ref(),
                    BlockStructure::TriangularLower,
                    1.0,
                    par,
                );
            }
        }
    }

    /// The innovation covariance block `S_bb` of rows `o..o + d` (d ≤ 3; lower triangle filled) at the
    /// current linearisation, before [`KalmanAlgebra::gauss_newton`] factorises or whitens.
    pub(super) fn block(&self, r: &DMatrix<f64>, o: usize, d: usize) -> [[f64; 3]; 3] {
        let mut out = [[0.0; 3]; 3];
        for i in 0..d {
            for j in 0..=i {
                out[i][j] = match self.form {
                    Form::Covariance => self.s[(o + i, o + j)],
                    Form::Information => {
                        let c = &self.b;
                        (0..c.ncols()).map(|k| c[(o + i, k)] * c[(o + j, k)]).sum::<f64>() + r[(o + i, o + j)]
                    }
                };
            }
        }
        out
    }

    /// One Gauss–Newton step `x_new = x̌ + P̌ Hᵀ S⁻¹ ν` (`ν`: first `m` entries of `nu`). Returns
    /// `νᵀ S⁻¹ ν`, or `None` when a factorisation fails (not positive definite).
    pub(super) fn gauss_newton(
        &mut self,
        setup: &FilterSetup,
        rows: &[Row],
        nu: &DVector<f64>,
        x_pred: &DVector<f64>,
        x_new: &mut DVector<f64>,
        m: usize,
    ) -> Option<f64> {
        let n = x_pred.len();
        let mut xn = col_mut(x_new, n);
        xn.copy_from(col(x_pred, n));
        match self.form {
            Form::Covariance => self.step_covariance(nu, xn, m),
            Form::Information => self.step_information(setup, rows, nu, xn, m),
        }
    }

    fn step_covariance(&mut self, nu: &DVector<f64>, x_new: MatMut<'_, f64>, m: usize) -> Option<f64> {
        let n = x_new.nrows();
        let par = self.par;
        if !linalg::cholesky_in_place(self.s.as_mut().submatrix_mut(0, 0, m, m), par, self.scratch.stack()) {
            return None;
        }
        let l = self.s.as_ref().submatrix(0, 0, m, m);
        let mut z = self.z.as_mut().submatrix_mut(0, 0, m, 1);
        z.copy_from(col(nu, m));
        solve_lower_triangular_in_place(l, z.rb_mut(), par);
        let nis = squared_norm(z.rb());
        solve_upper_triangular_in_place(l.transpose(), z.rb_mut(), par);
        let hp = self.hp.as_ref().submatrix(0, 0, m, n);
        matmul(x_new, Accum::Add, hp.transpose(), z.rb(), 1.0, par);
        Some(nis)
    }

    fn step_information(
        &mut self,
        setup: &FilterSetup,
        rows: &[Row],
        nu: &DVector<f64>,
        x_new: MatMut<'_, f64>,
        m: usize,
    ) -> Option<f64> {
        let n = x_new.nrows();
        let par = self.par;
        // Whitening, block by block: B = L_R⁻¹ C, ν̃ = L_R⁻¹ ν.
        let mut z = self.z.as_mut().submatrix_mut(0, 0, m, 1);
        z.copy_from(col(nu, m));
        for row in rows {
            let (o, d) = (row.offset, setup.sensors[row.sensor].kind.dim());
            let l = self.rl.as_ref().submatrix(o, 0, d, d);
            solve_lower_triangular_in_place(l, self.b.as_mut().submatrix_mut(o, 0, d, n), Par::Seq);
            solve_lower_triangular_in_place(l, z.rb_mut().submatrix_mut(o, 0, d, 1), Par::Seq);
        }
        // M = I + BᵀB = L_M L_Mᵀ.
        let b = self.b.as_ref().submatrix(0, 0, m, n);
        let mut mm = self.mm.as_mut();
        mm.fill(0.0);
        for i in 0..n {
            mm[(i, i)] = 1.0;
        }
        lower_product(mm.rb_mut(), Accum::Add, b.transpose(), b, 1.0, par);
        if !linalg::cholesky_in_place(mm.rb_mut(), par, self.scratch.stack()) {
            return None;
        }
        // v = L_M⁻¹ Bᵀ ν̃ (its norm completes the NIS), then M⁻¹ Bᵀ ν̃; x⁺ = x̌ + L_P v.
        let lm = self.mm.as_ref();
        let mut v = self.v.as_mut();
        matmul(v.rb_mut(), Accum::Replace, b.transpose(), z.rb(), 1.0, par);
        solve_lower_triangular_in_place(lm, v.rb_mut(), par);
        let nis = squared_norm(z.rb()) - squared_norm(v.rb());
        solve_upper_triangular_in_place(lm.transpose(), v.rb_mut(), par);
        tri::matmul(
            x_new,
            BlockStructure::Rectangular,
            Accum::Add,
            self.lp.as_ref(),
            BlockStructure::TriangularLower,
            v.rb(),
            BlockStructure::Rectangular,
            1.0,
            par,
        );
        Some(nis)
    }

    /// The posterior covariance into `p` from the last iteration's factors and its stacked rows:
    /// information form `L_P M⁻¹ L_Pᵀ`; covariance form by `update`.
    pub(super) fn posterior(
        &mut self,
        update: CovarianceUpdate,
        setup: &FilterSetup,
        stacked: Stacked,
        p_pred: &DMatrix<f64>,
        p: &mut DMatrix<f64>,
    ) {
        let m = stacked.m;
        let n = p.nrows();
        let par = self.par;
        if self.form == Form::Information {
            // P̂ = (L_P L_M⁻ᵀ)(L_P L_M⁻ᵀ)ᵀ = VᵀᵀVᵀ with Vᵀ = L_M⁻¹ L_Pᵀ.
            let mut vt = self.nn.as_mut();
            vt.copy_from(self.lp.as_ref().transpose());
            solve_lower_triangular_in_place(self.mm.as_ref(), vt.rb_mut(), par);
            let mut out = view_mut(p, n, n);
            lower_product(out.rb_mut(), Accum::Replace, vt.rb().transpose(), vt.rb(), 1.0, par);
            mirror_lower(out);
            return;
        }
        match update {
            CovarianceUpdate::Joseph => self.joseph(setup, stacked, p_pred, p),
            CovarianceUpdate::Simple => {
                // (I − KH) P̌ = P̌ − K (H P̌).
                self.gain_transposed(m, n);
                let kt = self.kt.as_ref().submatrix(0, 0, m, n);
                let hp = self.hp.as_ref().submatrix(0, 0, m, n);
                let mut out = view_mut(p, n, n);
                out.copy_from(view(p_pred, n, n));
                matmul(out.rb_mut(), Accum::Add, kt.transpose(), hp, -1.0, par);
                symmetrise(out);
            }
            CovarianceUpdate::Symmetric | CovarianceUpdate::Auto | CovarianceUpdate::Information => {
                // P̌ − WᵀW, W = L⁻¹ H P̌: one symmetric rank-m update.
                let l = self.s.as_ref().submatrix(0, 0, m, m);
                let mut w = self.hp.as_mut().submatrix_mut(0, 0, m, n);
                solve_lower_triangular_in_place(l, w.rb_mut(), par);
                let mut out = view_mut(p, n, n);
                out.copy_from_triangular_lower(view(p_pred, n, n));
                lower_product(out.rb_mut(), Accum::Add, w.rb().transpose(), w.rb(), -1.0, par);
                mirror_lower(out);
            }
        }
    }

    /// `Kᵀ = S⁻¹ H P̌` (m × n) into `kt`, from the Cholesky factor of `S` and `H P̌` of the last iteration.
    fn gain_transposed(&mut self, m: usize, n: usize) {
        let l = self.s.as_ref().submatrix(0, 0, m, m);
        let mut kt = self.kt.as_mut().submatrix_mut(0, 0, m, n);
        kt.copy_from(self.hp.as_ref().submatrix(0, 0, m, n));
        linalg::cholesky_solve_in_place(l, kt.rb_mut(), self.par);
    }

    /// Joseph form `(I − KH) P̌ (I − KH)ᵀ + K R Kᵀ` with `Kᵀ = S⁻¹ H P̌` (`R` block diagonal), symmetrised.
    fn joseph(&mut self, setup: &FilterSetup, stacked: Stacked, p_pred: &DMatrix<f64>, p: &mut DMatrix<f64>) {
        let Stacked { rows, h, r, m } = stacked;
        let n = p.nrows();
        let par = self.par;
        self.gain_transposed(m, n);
        let kt = self.kt.as_ref().submatrix(0, 0, m, n);
        // A = I − K H, then A P̌ Aᵀ.
        let mut a = self.nn.as_mut();
        a.fill(0.0);
        for i in 0..n {
            a[(i, i)] = 1.0;
        }
        matmul(a.rb_mut(), Accum::Add, kt.transpose(), view(h, m, n), -1.0, par);
        matmul(self.nn2.as_mut(), Accum::Replace, a.rb(), view(p_pred, n, n), 1.0, par);
        let mut out = view_mut(p, n, n);
        matmul(out.rb_mut(), Accum::Replace, self.nn2.as_ref(), a.rb().transpose(), 1.0, par);
        // + K (R Kᵀ), R Kᵀ block by block into hp (no longer needed).
        let r = view(r, m, m);
        for row in rows {
            let (o, d) = (row.offset, setup.sensors[row.sensor].kind.dim());
            let dst = self.hp.as_mut().submatrix_mut(o, 0, d, n);
            matmul(dst, Accum::Replace, r.submatrix(o, o, d, d), kt.submatrix(o, 0, d, n), 1.0, Par::Seq);
        }
        matmul(out.rb_mut(), Accum::Add, kt.transpose(), self.hp.as_ref().submatrix(0, 0, m, n), 1.0, par);
        symmetrise(out);
    }

    /// `diag(H P Hᵀ)` of the first `m` rows into `out`.
    pub(super) fn diag_hph(&mut self, h: &DMatrix<f64>, p: &DMatrix<f64>, m: usize, out: &mut DVector<f64>) {
        let n = p.nrows();
        let mut hp = self.kt.as_mut().submatrix_mut(0, 0, m, n);
        matmul(hp.rb_mut(), Accum::Replace, view(h, m, n), view(p, n, n), 1.0, self.par);
        for i in 0..m {
            out[i] = (0..n).map(|j| hp[(i, j)] * h[(i, j)]).sum();
        }
    }
}

/// The stacked measurement rows of the last Gauss–Newton iteration: which sensors, `H` and `R` (the first
/// `m` rows of each are in use).
#[derive(Clone, Copy)]
pub(super) struct Stacked<'a> {
    pub rows: &'a [Row],
    pub h: &'a DMatrix<f64>,
    pub r: &'a DMatrix<f64>,
    pub m: usize,
}

/// The first row `k` of the square `g` from which every row `i ≥ k` is exactly the unit row `eᵢ`
/// (`g.nrows()` when the last row is not one).
pub(super) fn unit_rows_from(g: &DMatrix<f64>) -> usize {
    let n = g.nrows();
    let is_unit = |i: usize| (0..n).all(|j| g[(i, j)] == if i == j { 1.0 } else { 0.0 });
    (0..n).rev().take_while(|&i| is_unit(i)).last().unwrap_or(n)
}

fn squared_norm(v: MatRef<'_, f64>) -> f64 {
    (0..v.nrows()).map(|i| v[(i, 0)] * v[(i, 0)]).sum()
}

fn zero_strict_upper(mut a: MatMut<'_, f64>) {
    for j in 0..a.ncols() {
        for i in 0..j {
            a[(i, j)] = 0.0;
        }
    }
}

/// `(A + Aᵀ) / 2` in place.
fn symmetrise(mut a: MatMut<'_, f64>) {
    for j in 0..a.ncols() {
        for i in 0..j {
            let v = 0.5 * (a[(i, j)] + a[(j, i)]);
            a[(i, j)] = v;
            a[(j, i)] = v;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A `G` with dense first `k` rows and unit rows below (`k = n`: dense), and a random SPD `P`.
    fn case(n: usize, k: usize, seed: u64) -> (DMatrix<f64>, DMatrix<f64>) {
        let mut s = seed;
        let mut rnd = || {
            s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        };
        let g = DMatrix::from_fn(n, n, |i, j| {
            if i < k {
                rnd()
            } else if i == j {
                1.0
            } else {
                0.0
            }
        });
        let a = DMatrix::from_fn(n, n, |_, _| rnd());
        let p = &a * a.transpose() + DMatrix::identity(n, n);
        (g, p)
    }

    #[test]
    fn structured_propagation_equals_the_dense_product() {
        for (n, k) in [(9, 6), (18, 12), (36, 12), (114, 76), (10, 10), (7, 0)] {
            let (g, p) = case(n, k, n as u64 * 31 + k as u64);
            assert_eq!(unit_rows_from(&g), k, "n {n}, k {k}");
            let mut alg = KalmanAlgebra::new(n, 4, Par::Seq);
            let mut out = DMatrix::zeros(n, n);
            alg.propagate(&g, &p, &mut out);
            let dense = &g * &p * g.transpose();
            let scale = dense.amax();
            assert!((&out - &dense).amax() <= 1e-13 * scale, "n {n}, k {k}");
            assert_eq!(out, out.transpose(), "exactly symmetric, n {n}, k {k}");
        }
    }

    #[test]
    fn a_row_that_is_almost_a_unit_row_is_dense() {
        let (mut g, _) = case(12, 8, 3);
        g[(10, 10)] = 1.0 + f64::EPSILON;
        assert_eq!(unit_rows_from(&g), 11);
        g[(11, 3)] = 1e-300;
        assert_eq!(unit_rows_from(&g), 12);
    }
}
