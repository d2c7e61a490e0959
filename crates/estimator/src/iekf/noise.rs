//! Adaptive noise of a running filter (see [`crate::AdaptiveNoise`]): the measurement-noise scales per
//! sensor axis and the factors on the τ random walk, with the update counts their warm-up needs.

use nalgebra::{DMatrix, DVector};

use crate::jacobian::Row;
use crate::setup::{AdaptiveNoise, FilterSetup};

/// What the adaptation keeps between steps.
#[derive(Debug)]
pub(super) struct NoiseAdaptation {
    /// Scale per sensor axis on `R` (1 without adaptation).
    pub(super) scale: Vec<[f64; 3]>,
    /// Updates counted per sensor.
    updates: Vec<u64>,
    /// Adaptive τ random walk: per-state factor on Q (1 except τ).
    pub(super) q_scale: DVector<f64>,
    /// Updates counted for the τ random walk.
    q_updates: u64,
}

impl NoiseAdaptation {
    pub(super) fn new(sensors: usize, n: usize) -> Self {
        Self {
            scale: vec![[1.0; 3]; sensors],
            updates: vec![0; sensors],
            q_scale: DVector::from_element(n, 1.0),
            q_updates: 0,
        }
    }

    /// Copies the scales and counts out (for a checkpoint), reusing the buffers.
    pub(super) fn save(
        &self,
        scale: &mut Vec<[f64; 3]>,
        updates: &mut Vec<u64>,
        q_scale: &mut Vec<f64>,
        q_updates: &mut u64,
    ) {
        scale.clone_from(&self.scale);
        updates.clone_from(&self.updates);
        q_scale.clear();
        q_scale.extend(self.q_scale.iter().copied());
        *q_updates = self.q_updates;
    }

    /// Takes the scales and counts of a checkpoint (lengths checked by the caller).
    pub(super) fn load(&mut self, scale: &[[f64; 3]], updates: &[u64], q_scale: &[f64], q_updates: u64) {
        self.scale.copy_from_slice(scale);
        self.updates.copy_from_slice(updates);
        self.q_scale.copy_from_slice(q_scale);
        self.q_updates = q_updates;
    }

    /// The τ random-walk adaptation warms up again (after a covariance reset).
    pub(super) fn restart_torque_warmup(&mut self) {
        self.q_updates = 0;
    }

    /// One covariance-matching update of the noise scales; `eps` is the posterior residual and `hph` the
    /// diagonal of `H P̂ Hᵀ`, both in stacked-row order.
    pub(super) fn adapt_measurement(
        &mut self,
        setup: &FilterSetup,
        a: &AdaptiveNoise,
        rows: &[Row],
        eps: &[f64],
        hph: &[f64],
        t_s: f64,
    ) {
        for r in rows {
            let s = &setup.sensors[r.sensor];
            if !a.applies_to(&s.kind) {
                continue;
            }
            self.updates[r.sensor] += 1;
            let k = self.updates[r.sensor];
            if k <= a.warmup_steps {
                continue;
            }
            let lambda = (1.0 / (k - a.warmup_steps) as f64).max(1.0 / a.window_steps);
            let r0 = s.covariance_at(t_s);
            for i in 0..s.kind.dim() {
                let row = r.offset + i;
                let ratio = (eps[row] * eps[row] + hph[row]) / r0[(i, i)];
                let v = (1.0 - lambda) * self.scale[r.sensor][i] + lambda * ratio;
                self.scale[r.sensor][i] = v.clamp(1.0 / a.max_ratio, a.max_ratio);
            }
        }
    }

    /// Covariance matching of the τ random walk (with `torque`) and of the q̇ process noise (with
    /// `velocity`) from this update's corrections, e.g. `Δτ = τ̂ − τ̌`: `Q̂ = Δτ² + P̂ − (P̌ − Q_used)`,
    /// unbiased without a steady state (Myers–Tapley). `q_scale_used` are the factors the prediction
    /// applied. With the continuous τ walk P̌'s q̇ diagonal also holds that walk's share
    /// `diag(B_v Q_ττ B_vᵀ)/3`; `Δq̇² + P̂ − (P̌ − Q_used)` is then the total the step needed minus that share,
    /// which is what the q̇ noise itself should be, so the formula stands as it is.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn adapt_process(
        &mut self,
        setup: &FilterSetup,
        a: &AdaptiveNoise,
        dt: f64,
        (x, p): (&DVector<f64>, &DMatrix<f64>),
        (x_pred, p_pred): (&DVector<f64>, &DMatrix<f64>),
        q_scale_used: &DVector<f64>,
    ) {
        self.q_updates += 1;
        if self.q_updates <= a.warmup_steps {
            return;
        }
        let lambda = (1.0 / (self.q_updates - a.warmup_steps) as f64).max(1.0 / a.window_steps);
        let nv = setup.nv();
        let scale = dt / setup.options.dt_nominal_s;
        let velocities = if a.velocity { nv..2 * nv } else { 0..0 };
        let torques = if a.torque { 2 * nv..3 * nv } else { 0..0 };
        for i in velocities.chain(torques) {
            let q0 = setup.options.process_noise[i] * scale;
            if q0 > 0.0 {
                let d = x[i] - x_pred[i];
                let q_used = q0 * q_scale_used[i];
                let q_hat = d * d + p[(i, i)] - (p_pred[(i, i)] - q_used);
                let v = (1.0 - lambda) * self.q_scale[i] + lambda * q_hat / q0;
                self.q_scale[i] = v.clamp(1.0 / a.max_ratio, a.max_ratio);
            }
        }
    }
}
