//! Mechanical energy (for conservation checks).

use kinefuse_model::{Data, Model, forward_kinematics_vel};

use crate::error::SimError;

/// Kinetic and gravitational potential energy of a state, J.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Energy {
    /// `½ q̇ᵀ M(q) q̇`, J.
    pub kinetic_j: f64,
    /// `−Σ m_i g · c_i` over the moving bodies (`c_i` = centre of mass in world coordinates; zero at the
    /// world origin), J.
    pub potential_j: f64,
}

impl Energy {
    /// Kinetic + potential, J.
    #[must_use]
    pub fn total_j(&self) -> f64 {
        self.kinetic_j + self.potential_j
    }
}

/// Energy of `(q, q̇)` (overwrites placements and velocities in `data`).
pub fn mechanical_energy(model: &Model, data: &mut Data, q: &[f64], qd: &[f64]) -> Result<Energy, SimError> {
    forward_kinematics_vel(model, data, q, qd)?;
    let mut kinetic_j = 0.0;
    let mut potential_j = 0.0;
    for i in 1..model.njoints() {
        let y = &model.inertias[i];
        let v = &data.v[i];
        kinetic_j += 0.5 * y.apply(v).dot(v);
        let c = data.o_m_i[i].act_point(&y.com());
        potential_j -= y.mass * model.gravity.dot(&c);
    }
    Ok(Energy { kinetic_j, potential_j })
}
