//! Per-block prior innovations of each step, recorded on request ([`Iekf::record_innovations`]) for
//! consistency diagnostics (the report's per-sensor innovation and NIS plots, `innovations.csv`).
//!
//! Off by default. When on, a step with measurements costs one `d × d` Cholesky (`d ≤ 3`) per block more;
//! the recording only reads the workspace, so the estimates are bit for bit those of a filter without it.

use super::{Iekf, Workspace, block_mahalanobis};
use crate::jacobian::Row;
use crate::setup::FilterSetup;

/// One measurement block's prior innovation at a step: `ν = y − h(x̌)` at the prior, with the
/// innovation covariance `S = H P̌ Hᵀ + R` of the first iteration (what the innovation gate tests).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BlockInnovation {
    /// Sensor index in the setup.
    pub sensor: usize,
    /// Rows of the block (1 or 3); entries past `dim` below are 0.
    pub dim: usize,
    /// `ν`, in the sensor's units (rad/s, m/s², m, N m, rad …).
    pub nu: [f64; 3],
    /// `√S_ii` of the block, same units.
    pub sd: [f64; 3],
    /// `ν_bᵀ S_bb⁻¹ ν_b` (χ² with `dim` degrees of freedom when the filter is consistent); ∞ when `S_bb`
    /// is not positive definite.
    pub nis: f64,
    /// Rejected by the innovation gate (`[integrity] gate`) at this step.
    pub gated: bool,
}

impl Workspace {
    /// The blocks of the rows stacked now (first iteration, before the gate) into `out` (cleared first).
    pub(super) fn block_innovations(&self, setup: &FilterSetup, out: &mut Vec<BlockInnovation>) {
        out.clear();
        for r in &self.rows {
            let d = setup.sensors[r.sensor].kind.dim().min(3);
            let s_bb = self.alg.block(&self.r, r.offset, d);
            let mut b =
                BlockInnovation { sensor: r.sensor, dim: d, nu: [0.0; 3], sd: [0.0; 3], nis: 0.0, gated: false };
            for i in 0..d {
                b.nu[i] = self.y[r.offset + i] - self.hx[r.offset + i];
                b.sd[i] = s_bb[i][i].max(0.0).sqrt();
            }
            b.nis = block_mahalanobis(&s_bb, r.offset, d, self.y.as_slice(), self.hx.as_slice());
            out.push(b);
        }
    }
}

/// Marks the blocks of `out` (in the order the rows were stacked, offsets contiguous from 0) that the gate
/// did not keep; `kept` holds the kept rows with their offsets before compaction.
pub(super) fn mark_gated(out: &mut [BlockInnovation], kept: &[Row]) {
    let mut offset = 0;
    let mut next = kept.iter().peekable();
    for b in out.iter_mut() {
        let is_kept = next.peek().is_some_and(|r| r.offset == offset && r.sensor == b.sensor);
        if is_kept {
            next.next();
        }
        b.gated = !is_kept;
        offset += b.dim;
    }
}

impl Iekf {
    /// Starts recording every following step's per-block prior innovations ([`Iekf::innovations`]).
    pub fn record_innovations(&mut self) {
        self.innovations = Some(Vec::new());
    }

    /// The last step's measurement blocks (empty after a step without rows), `None` unless
    /// [`Iekf::record_innovations`] was called.
    #[must_use]
    pub fn innovations(&self) -> Option<&[BlockInnovation]> {
        self.innovations.as_deref()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block(sensor: usize, dim: usize) -> BlockInnovation {
        BlockInnovation { sensor, dim, nu: [0.0; 3], sd: [0.0; 3], nis: 0.0, gated: false }
    }

    #[test]
    fn gated_blocks_are_those_not_kept() {
        let mut out = vec![block(0, 3), block(1, 3), block(4, 1), block(5, 1)];
        let kept = [Row { sensor: 0, offset: 0 }, Row { sensor: 4, offset: 6 }];
        mark_gated(&mut out, &kept);
        assert_eq!(out.iter().map(|b| b.gated).collect::<Vec<_>>(), [false, true, false, true]);
    }
}
