//! Coasting over a gap: the state extrapolated at constant joint speeds (`q += Δt q̇`, everything else
//! held), the covariance propagated with that map, `P ← F P Fᵀ + Q·Δt/dt`, `F = [I Δt·I 0; 0 I 0; 0 0 I]`.
//! The fallback when the dynamics cannot be integrated across a gap (a long dropout of a model without
//! contacts, such as a floating human body, diverges to non-finite values within a fraction of a second).
//! Q stays diagonal whatever `[filter] tau-walk` says: this map has no τ → q̇ coupling (`B = 0`), so the
//! correlated terms of the continuous walk are zero for it.

use super::Iekf;
use crate::error::EstimatorError;

impl Iekf {
    /// Moves the filter to `t_s` by constant-speed extrapolation (no dynamics, no measurement); nothing
    /// happens when `t_s` is not later than the filter's time.
    ///
    /// # Errors
    /// A non-finite `t_s`.
    pub fn coast(&mut self, t_s: f64) -> Result<(), EstimatorError> {
        if !t_s.is_finite() {
            return Err(EstimatorError::NonFiniteState { t_s });
        }
        let gap = t_s - self.t_s;
        if !(gap > 0.0) {
            return Ok(());
        }
        let (nv, n) = (self.setup.nv(), self.setup.state_dim());
        for j in 0..nv {
            self.x[j] += gap * self.x[nv + j];
        }
        // F P Fᵀ as a row operation (F P) then a column operation ((F P) Fᵀ).
        for j in 0..nv {
            for c in 0..n {
                let v = self.p[(nv + j, c)];
                self.p[(j, c)] += gap * v;
            }
        }
        for j in 0..nv {
            for r in 0..n {
                let v = self.p[(r, nv + j)];
                self.p[(r, j)] += gap * v;
            }
        }
        let scale = gap / self.setup.options.dt_nominal_s;
        for i in 0..n {
            self.p[(i, i)] += self.setup.options.process_noise[i] * scale * self.noise.q_scale[i];
        }
        self.t_s = t_s;
        Ok(())
    }
}
