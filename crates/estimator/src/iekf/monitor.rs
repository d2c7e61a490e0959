//! The integrity monitor of a running filter (see [`crate::integrity`]): the innovation gate's
//! thresholds, the NIS window of the covariance reset, and the initial covariance a reset returns to.

use nalgebra::{DMatrix, DVector};

use super::{StepReport, StepStatus};
use crate::integrity::{Gate, Integrity};
use crate::jacobian::Row;
use crate::setup::FilterSetup;

/// What the monitor keeps between steps.
#[derive(Debug)]
pub(super) struct IntegrityMonitor {
    /// Initial covariance (for [`crate::integrity::NisReset`]).
    pub(super) p0: DMatrix<f64>,
    /// χ² gate thresholds per gated kind and block dimension 0..=3.
    gate_threshold: [[f64; 4]; 3],
    /// Ring of `(nis, rows)` of the last steps for the NIS reset, and its sums.
    pub(super) nis_ring: Vec<(f64, f64)>,
    pub(super) nis_head: usize,
    pub(super) nis_sum: (f64, f64),
    /// Consecutive steps whose every gated block was rejected.
    pub(super) gated_run: usize,
}

impl IntegrityMonitor {
    pub(super) fn new(integrity: &Integrity, p0: &DMatrix<f64>) -> Self {
        let gate_threshold = integrity.gate.as_ref().map_or([[f64::INFINITY; 4]; 3], Gate::thresholds);
        let nis_window = integrity.nis_reset.as_ref().map_or(0, |r| r.window_steps);
        Self {
            p0: p0.clone(),
            gate_threshold,
            nis_ring: Vec::with_capacity(nis_window),
            nis_head: 0,
            nis_sum: (0.0, 0.0),
            gated_run: 0,
        }
    }

    /// The innovation gate at the prior: pushes to `kept` the blocks of `rows` whose
    /// `ν_bᵀ S_bb⁻¹ ν_b` (from `block_nis(offset, dim)`) is within their threshold; blocks of kinds the
    /// gate does not cover always pass.
    pub(super) fn gate(
        &self,
        gate: &Gate,
        setup: &FilterSetup,
        rows: &[Row],
        mut block_nis: impl FnMut(usize, usize) -> f64,
        kept: &mut Vec<Row>,
    ) {
        kept.clear();
        for r in rows {
            let kind = &setup.sensors[r.sensor].kind;
            let d = kind.dim();
            let pass = match Gate::kind_index(kind) {
                Some(k) if gate.threshold_of(kind).is_some() => block_nis(r.offset, d) <= self.gate_threshold[k][d],
                _ => true,
            };
            if pass {
                kept.push(*r);
            }
        }
    }

    /// Divergence checks after a step: a broken covariance diagonal goes back to the prediction's
    /// (`p_pred`), joint angles are clamped to the model's limits, and persistently large innovations (or
    /// a window of fully gated steps) reset the joint-state covariance to the initial one. Returns
    /// whether it reset.
    pub(super) fn check(
        &mut self,
        setup: &FilterSetup,
        x: &mut DVector<f64>,
        p: &mut DMatrix<f64>,
        p_pred: &DMatrix<f64>,
        report: &mut StepReport,
    ) -> bool {
        let n = x.len();
        // Covariance: a non-positive or non-finite diagonal means the update broke it.
        if (0..n).any(|i| !(p[(i, i)] > 0.0 && p[(i, i)].is_finite())) {
            p.copy_from(p_pred);
            report.status.0 |= StepStatus::COVARIANCE_REPAIRED;
        }
        let integrity = &setup.options.integrity;
        if integrity.clamp_to_limits {
            clamp_to_limits(setup, x, p, report);
        }
        let Some(r) = &integrity.nis_reset else { return false };
        if r.window_steps == 0 {
            return false;
        }
        let mut reset = false;
        if report.rows > 0 {
            self.gated_run = 0;
            let entry = (report.nis, report.rows as f64);
            if self.nis_ring.len() < r.window_steps {
                self.nis_ring.push(entry);
            } else {
                self.nis_ring[self.nis_head] = entry;
            }
            self.nis_head = (self.nis_head + 1) % r.window_steps;
            // Sums from the ring itself (no drift from adding and subtracting outliers).
            self.nis_sum = self.nis_ring.iter().fold((0.0, 0.0), |a, e| (a.0 + e.0, a.1 + e.1));
            reset = self.nis_ring.len() == r.window_steps && self.nis_sum.0 > r.max_mean_nis_per_row * self.nis_sum.1;
        } else if report.rejected > 0 {
            // Every block failed the gate: a diverged filter rejects everything, so a window of such
            // steps resets too.
            self.gated_run += 1;
            reset = self.gated_run >= r.window_steps;
        }
        if reset {
            self.reset(setup.joint_state_dim(), p);
            report.status.0 |= StepStatus::RESET;
        }
        reset
    }

    /// The joint-state block of `p` back to `P₀` (cross terms zero, augmented variances at least `P₀`'s),
    /// and the NIS window emptied.
    fn reset(&mut self, base: usize, p: &mut DMatrix<f64>) {
        let n = p.nrows();
        for i in 0..n {
            for j in 0..n {
                if i < base || j < base {
                    p[(i, j)] = if i < base && j < base { self.p0[(i, j)] } else { 0.0 };
                }
            }
        }
        for i in base..n {
            p[(i, i)] = p[(i, i)].max(self.p0[(i, i)]);
        }
        self.nis_ring.clear();
        self.nis_head = 0;
        self.nis_sum = (0.0, 0.0);
        self.gated_run = 0;
    }
}

/// Joint angles outside finite model limits are clamped; the clamped distance² is added to the variance.
fn clamp_to_limits(setup: &FilterSetup, x: &mut DVector<f64>, p: &mut DMatrix<f64>, report: &mut StepReport) {
    let model = &setup.model;
    for j in 0..model.nv {
        let (lo, hi) = (model.lower_limits[j], model.upper_limits[j]);
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            continue;
        }
        let q = x[j];
        let c = q.clamp(lo, hi);
        if c != q {
            x[j] = c;
            p[(j, j)] += (q - c) * (q - c);
            report.status.0 |= StepStatus::LIMIT_CLAMPED;
        }
    }
}
