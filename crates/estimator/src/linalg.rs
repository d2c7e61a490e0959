//! The estimator's dense linear algebra on faer: the one Cholesky factorisation of the workspace
//! (`faer::linalg::cholesky::llt`), faer views of nalgebra storage (column-major, so no copies), and a
//! preallocated scratch stack for faer's kernels.
//!
//! Public is only the nalgebra-facing [`Cholesky`] (factorise with [`Cholesky::of`], `None` when not
//! positive definite; then [`Cholesky::solve`], [`Cholesky::solve_vec`], [`Cholesky::inverse`]), for code
//! off the filter's hot path in other crates (the static initialisation of `kinefuse-init`), so that the
//! workspace keeps one Cholesky. The in-place faer kernels of the filter stay private to this crate.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::linalg::matmul::triangular::BlockStructure;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::reborrow::ReborrowMut;
use faer::{Accum, Mat, MatMut, MatRef, Par};
use nalgebra::{DMatrix, DVector};

/// The `rows × cols` top-left block of an nalgebra matrix as a faer view.
pub(crate) fn view(m: &DMatrix<f64>, rows: usize, cols: usize) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice_with_stride(m.as_slice(), rows, cols, m.nrows())
}

/// The `rows × cols` top-left block of an nalgebra matrix as a mutable faer view.
pub(crate) fn view_mut(m: &mut DMatrix<f64>, rows: usize, cols: usize) -> MatMut<'_, f64> {
    let ld = m.nrows();
    MatMut::from_column_major_slice_with_stride_mut(m.as_mut_slice(), rows, cols, ld)
}

/// The first `rows` entries of a vector as a faer `rows × 1` view.
pub(crate) fn col(v: &DVector<f64>, rows: usize) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(&v.as_slice()[..rows], rows, 1)
}

/// The first `rows` entries of a vector as a mutable faer `rows × 1` view.
pub(crate) fn col_mut(v: &mut DVector<f64>, rows: usize) -> MatMut<'_, f64> {
    MatMut::from_column_major_slice_mut(&mut v.as_mut_slice()[..rows], rows, 1)
}

/// Scratch memory of faer's kernels, allocated once (faer takes it as a [`MemStack`]).
pub(crate) struct Scratch(MemBuffer);

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Scratch({} bytes)", self.0.len())
    }
}

impl Scratch {
    /// Room for a Cholesky factorisation of any dimension up to `dim`, with either parallelism.
    pub(crate) fn for_cholesky(dim: usize, par: Par) -> Self {
        Self(MemBuffer::new(StackReq::any_of(&[llt_scratch(dim, Par::Seq), llt_scratch(dim, par)])))
    }
    pub(crate) fn stack(&mut self) -> &mut MemStack {
        MemStack::new(&mut self.0)
    }
}

/// Scratch a Cholesky factorisation of dimension `dim` needs.
pub(crate) fn llt_scratch(dim: usize, par: Par) -> StackReq {
    llt::factor::cholesky_in_place_scratch::<f64>(dim, par, Default::default())
}

/// In-place lower Cholesky factor `L` (`A = L Lᵀ`) of the symmetric `a`, of which only the lower triangle
/// is read and overwritten (the strict upper triangle is left as it was). `false` when `a` is not
/// positive definite (a pivot ≤ 0 or NaN) or the factor is not finite.
pub(crate) fn cholesky_in_place(mut a: MatMut<'_, f64>, par: Par, stack: &mut MemStack) -> bool {
    let n = a.nrows();
    llt::factor::cholesky_in_place(a.rb_mut(), Default::default(), par, stack, Default::default()).is_ok()
        && (0..n).all(|i| a[(i, i)].is_finite())
}

/// Solves `L Lᵀ X = B` in place (`L` lower triangular, from [`cholesky_in_place`]).
pub(crate) fn cholesky_solve_in_place(l: MatRef<'_, f64>, mut b: MatMut<'_, f64>, par: Par) {
    solve_lower_triangular_in_place(l, b.rb_mut(), par);
    solve_upper_triangular_in_place(l.transpose(), b, par);
}

/// Copies the lower triangle of a square matrix onto its upper one.
pub(crate) fn mirror_lower(mut a: MatMut<'_, f64>) {
    for j in 0..a.ncols() {
        for i in 0..j {
            a[(i, j)] = a[(j, i)];
        }
    }
}

/// An owned Cholesky factorisation `A = L Lᵀ` of a symmetric positive-definite matrix, for code off the
/// filter's hot path (setup checks, the smoother, the static initialisation of `kinefuse-init`): allocates
/// its factor. Only the lower triangle of `A` is read. A pivot ≤ 0, a NaN or a non-finite factor make
/// the factorisation fail (`None`), so a successful one is also the positive-definiteness test.
#[derive(Debug)]
pub struct Cholesky {
    l: Mat<f64>,
}

impl Cholesky {
    /// Factorises the symmetric `a` (lower triangle read); `None` when not positive definite.
    pub(crate) fn new(a: MatRef<'_, f64>) -> Option<Self> {
        let n = a.nrows();
        let mut l = Mat::<f64>::zeros(n, n);
        l.as_mut().copy_from_triangular_lower(a);
        let mut mem = MemBuffer::new(llt_scratch(n, Par::Seq));
        cholesky_in_place(l.as_mut(), Par::Seq, MemStack::new(&mut mem)).then_some(Self { l })
    }

    /// Factorises the symmetric square nalgebra matrix `a` (lower triangle read); `None` when it is not
    /// positive definite (or not finite).
    pub fn of(a: &DMatrix<f64>) -> Option<Self> {
        Self::new(view(a, a.nrows(), a.ncols()))
    }

    /// `A⁻¹ B` (`B` with as many rows as `A`).
    pub fn solve(&self, b: &DMatrix<f64>) -> DMatrix<f64> {
        let mut x = b.clone();
        let (r, c) = x.shape();
        cholesky_solve_in_place(self.l.as_ref(), view_mut(&mut x, r, c), Par::Seq);
        x
    }

    /// `A⁻¹ b` (`b` as long as `A` is square).
    pub fn solve_vec(&self, b: &DVector<f64>) -> DVector<f64> {
        let mut x = b.clone();
        let n = x.len();
        cholesky_solve_in_place(self.l.as_ref(), col_mut(&mut x, n), Par::Seq);
        x
    }

    /// `A⁻¹`, as `L⁻ᵀ L⁻¹` (exactly symmetric: the lower triangle is mirrored onto the upper one).
    pub fn inverse(&self) -> DMatrix<f64> {
        let n = self.l.nrows();
        let mut out = DMatrix::zeros(n, n);
        let mut mem = MemBuffer::new(llt::inverse::inverse_scratch::<f64>(n, Par::Seq));
        llt::inverse::inverse(view_mut(&mut out, n, n), self.l.as_ref(), Par::Seq, MemStack::new(&mut mem));
        mirror_lower(view_mut(&mut out, n, n));
        out
    }
}

/// Whether the symmetric `a` (lower triangle read) is positive definite.
pub(crate) fn is_positive_definite(a: MatRef<'_, f64>) -> bool {
    Cholesky::new(a).is_some()
}

/// `dst ← β·dst + α·lhs·rhs` with only the lower triangle of `dst` computed (a symmetric product).
pub(crate) fn lower_product(
    dst: MatMut<'_, f64>,
    accum: Accum,
    lhs: MatRef<'_, f64>,
    rhs: MatRef<'_, f64>,
    alpha: f64,
    par: Par,
) {
    faer::linalg::matmul::triangular::matmul(
        dst,
        BlockStructure::TriangularLower,
        accum,
        lhs,
        BlockStructure::Rectangular,
        rhs,
        BlockStructure::Rectangular,
        alpha,
        par,
    );
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn cholesky_solves_inverts_and_rejects_indefinite_matrices() {
        let a = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.5, 1.0, 3.0, 0.2, 0.5, 0.2, 2.0]);
        let c = Cholesky::of(&a).unwrap();
        let b = DVector::from_vec(vec![1.0, -2.0, 0.5]);
        assert!((&a * c.solve_vec(&b) - &b).amax() < 1e-14);
        let inv = c.inverse();
        assert!((&a * &inv - DMatrix::identity(3, 3)).amax() < 1e-14);
        assert_eq!(inv, inv.transpose());
        let bm = DMatrix::from_fn(3, 2, |i, j| (i + 2 * j) as f64);
        assert!((&a * c.solve(&bm) - &bm).amax() < 1e-13);
        let mut indefinite = a.clone();
        indefinite[(2, 2)] = -1.0;
        assert!(Cholesky::of(&indefinite).is_none());
        indefinite[(2, 2)] = f64::NAN;
        assert!(!is_positive_definite(view(&indefinite, 3, 3)));
        // Only the lower triangle is read.
        let mut upper_garbage = a.clone();
        upper_garbage[(0, 2)] = 1e9;
        assert!((Cholesky::of(&upper_garbage).unwrap().inverse() - &inv).amax() < 1e-14);
    }
}
