//! Step control of the Gauss–Newton iterations ([`crate::FilterOptions::line_search`]).
//!
//! The iterated update minimises the MAP cost of the step,
//! `V(x) = (y − h(x))ᵀ R⁻¹ (y − h(x)) + (x − x̌)ᵀ P̌⁻¹ (x − x̌)`, by Gauss–Newton. Far from the solution (a
//! wide prior, a start tens of degrees off) a full Gauss–Newton step can raise `V`: the linearisation of
//! the accelerometers' gravity and of q̈ no longer holds over the step, and the next prediction starts from
//! a state no measurement supports. With step control an iterate is accepted only when `V` does not rise:
//! otherwise the step from the previous iterate is halved, up to [`MAX_HALVINGS`] times (backtracking line
//! search; cf. Skoglund, Hendeby and Axehill, "Extended Kalman filter modifications based on an
//! optimization view point", FUSION 2015). Near the solution the full step lowers `V` (a rise within
//! rounding, [`COST_SLACK`], counts as none) and nothing changes. When no point along the *first* step lowers
//! `V`, the update is skipped (`UPDATE_SKIPPED`): the covariance must not count information the mean did
//! not use.
//!
//! Cost: one Cholesky factorisation of `P̌` per step and one evaluation of `h` per trial point; all
//! buffers are allocated once.

use nalgebra::{DMatrix, DVector};

use crate::jacobian::{KinLevel, Row, Target, Worker, evaluate};
use crate::linalg::{Scratch, cholesky_in_place, col_mut, view, view_mut};
use crate::setup::FilterSetup;

/// Halvings of a step before the iterations stop at the previous iterate.
const MAX_HALVINGS: usize = 8;

/// Relative rise of the cost still taken as no rise (rounding of the two evaluations).
const COST_SLACK: f64 = 1e-12;

/// The factor of `P̌` and the buffers of the cost evaluations.
#[derive(Debug)]
pub(super) struct LineSearch {
    /// Lower Cholesky factor of `P̌` (its lower triangle).
    l: DMatrix<f64>,
    scratch: Scratch,
    diff: DVector<f64>,
    /// `P̌` factored: without it (not positive definite) there is no step control this step.
    ready: bool,
    /// `V` at the current iterate.
    cost: f64,
}

/// What the search did with one Gauss–Newton step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum Searched {
    /// The step (possibly shortened by this many halvings) lowered `V` or left it equal.
    Accepted(usize),
    /// Every trial point raised `V`: the iterate is the previous one.
    Rejected,
}

impl LineSearch {
    pub(super) fn new(n: usize) -> Self {
        Self {
            l: DMatrix::zeros(n, n),
            scratch: Scratch::for_cholesky(n, faer::Par::Seq),
            diff: DVector::zeros(n),
            ready: false,
            cost: 0.0,
        }
    }

    /// Factors `P̌` for this step and sets the cost at the prior mean `x̌` (where `hx = h(x̌)`).
    pub(super) fn begin(
        &mut self,
        setup: &FilterSetup,
        p_pred: &DMatrix<f64>,
        (rows, r): (&[Row], &DMatrix<f64>),
        y: &DVector<f64>,
        hx: &[f64],
    ) {
        let n = p_pred.nrows();
        view_mut(&mut self.l, n, n).copy_from(view(p_pred, n, n));
        self.ready = cholesky_in_place(view_mut(&mut self.l, n, n), faer::Par::Seq, self.scratch.stack());
        self.cost = measurement_cost(setup, r, rows, y, hx);
    }

    /// Whether `P̌` could be factored (else the iterations run as plain Gauss–Newton).
    pub(super) fn ready(&self) -> bool {
        self.ready
    }

    /// `(x − x̌)ᵀ P̌⁻¹ (x − x̌)`.
    fn prior_cost(&mut self, x: &DVector<f64>, x_pred: &DVector<f64>) -> f64 {
        let n = x.len();
        self.diff.copy_from(x);
        self.diff -= x_pred;
        let mut z = col_mut(&mut self.diff, n);
        faer::linalg::triangular_solve::solve_lower_triangular_in_place(
            view(&self.l, n, n),
            z.as_mut(),
            faer::Par::Seq,
        );
        self.diff.norm_squared()
    }

    /// Backtracks from `previous` towards the Gauss–Newton iterate in `x` (overwritten with the accepted
    /// point, or with `previous` when none is), updating [`Self::cost`].
    #[allow(clippy::too_many_arguments)]
    pub(super) fn search(
        &mut self,
        setup: &FilterSetup,
        w: &mut Worker,
        (rows, level): (&[Row], KinLevel),
        (r, y): (&DMatrix<f64>, &DVector<f64>),
        x_pred: &DVector<f64>,
        previous: &DVector<f64>,
        x: &mut DVector<f64>,
    ) -> Searched {
        for halvings in 0..=MAX_HALVINGS {
            if halvings > 0 {
                // x ← previous + (x − previous) / 2
                x.axpy(0.5, previous, 0.5);
            }
            if x.iter().all(|v| v.is_finite()) {
                let target = Target::Measure { rows, level };
                evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, target, x.as_slice(), &mut w.plus);
                let v = measurement_cost(setup, r, rows, y, &w.plus) + self.prior_cost(x, x_pred);
                // A rise at rounding level is no rise: near the solution the full step is kept, bit for bit.
                if v <= self.cost + COST_SLACK * self.cost.abs().max(1.0) {
                    self.cost = v;
                    return Searched::Accepted(halvings);
                }
            }
        }
        x.copy_from(previous);
        Searched::Rejected
    }
}

/// `(y − h)ᵀ R⁻¹ (y − h)` over the blocks of `rows` (`R` block diagonal, each sensor's block at its
/// row's offset).
fn measurement_cost(setup: &FilterSetup, r: &DMatrix<f64>, rows: &[Row], y: &DVector<f64>, hx: &[f64]) -> f64 {
    let mut total = 0.0;
    for row in rows {
        let (o, d) = (row.offset, setup.sensors[row.sensor].kind.dim());
        let mut a = [[0.0; 3]; 3];
        for i in 0..d {
            for j in 0..=i {
                a[i][j] = r[(o + i, o + j)];
            }
        }
        total += super::block_mahalanobis(&a, o, d, y.as_slice(), hx);
    }
    total
}
