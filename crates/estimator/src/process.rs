//! Process model: `q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − g(q) [− D q̇])` integrated over one sample by classical RK4
//! (optionally in sub-steps) with τ held constant; τ is a random walk.

use kinefuse_model::{Data, Model, aba};

/// Scratch for one integration (allocated once per worker).
#[derive(Clone, Debug)]
pub struct Rk4Scratch {
    q: Vec<f64>,
    v: Vec<f64>,
    tau: Vec<f64>,
    tau_eff: Vec<f64>,
    kq: [Vec<f64>; 4],
    kv: [Vec<f64>; 4],
}

impl Rk4Scratch {
    /// For a model with `n` velocity variables.
    #[must_use]
    pub fn new(n: usize) -> Self {
        let z = || vec![0.0; n];
        Self { q: z(), v: z(), tau: z(), tau_eff: z(), kq: [z(), z(), z(), z()], kv: [z(), z(), z(), z()] }
    }
}

/// Effective joint torque: the state's τ minus URDF viscous damping when `damping` is given.
#[inline]
pub(crate) fn effective_torque(tau: &[f64], qd: &[f64], damping: Option<&[f64]>, out: &mut [f64]) {
    match damping {
        Some(d) => {
            for k in 0..tau.len() {
                out[k] = tau[k] - d[k] * qd[k];
            }
        }
        None => out.copy_from_slice(tau),
    }
}

/// Forward dynamics for the state's `(q, q̇, τ)`: writes `data.ddq` and leaves placements, velocities and
/// accelerations in `data` for the measurement models.
#[inline]
pub fn dynamics_pass(model: &Model, data: &mut Data, x: &[f64], damping: Option<&[f64]>, tau_scratch: &mut [f64]) {
    let n = model.nv;
    let (q, rest) = x.split_at(n);
    let (qd, rest) = rest.split_at(n);
    effective_torque(&rest[..n], qd, damping, tau_scratch);
    // Sizes are fixed by construction; an error here is impossible, so it is ignored.
    let _ = aba(model, data, q, qd, tau_scratch);
}

/// One integration step: its length `dt_s`, its number of equal RK4 sub-steps (0 counts as 1) and the
/// URDF viscous damping to subtract from τ (`None`: none).
#[derive(Clone, Copy, Debug)]
pub struct Integration<'a> {
    /// Length of the step, s.
    pub dt_s: f64,
    /// Equal RK4 sub-steps.
    pub substeps: usize,
    /// Per-joint viscous damping, N m s/rad.
    pub damping: Option<&'a [f64]>,
}

/// One step `x_out = Φ(x_in)` as `step` says. τ is carried over.
pub fn propagate(
    model: &Model,
    data: &mut Data,
    s: &mut Rk4Scratch,
    step: Integration,
    x_in: &[f64],
    x_out: &mut [f64],
) {
    // Sizes are fixed by construction; an error of ABA here is impossible, so it is ignored.
    propagate_with(model, data, s, step, x_in, x_out, |_, data, q, v, tau| {
        let _ = aba(model, data, q, v, tau);
        true
    });
}

/// Where [`propagate_with`] evaluates the dynamics: stage `stage` (0..4) of sub-step `substep`, at the
/// point `x + c k_prev` (`c` = 0, h/2, h/2, h).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Stage {
    pub substep: usize,
    pub stage: usize,
    pub c: f64,
}

/// [`propagate`] with the dynamics of each stage point evaluated by `dynamics(stage, data, q, q̇, τ_eff)`,
/// which must leave `q̈` in `data.ddq` (plain ABA for [`propagate`]; ABA derivatives for the exact process
/// Jacobian, which accumulates its sensitivities there). Stops and returns `false` when `dynamics` does.
pub(crate) fn propagate_with(
    model: &Model,
    data: &mut Data,
    s: &mut Rk4Scratch,
    step: Integration,
    x_in: &[f64],
    x_out: &mut [f64],
    mut dynamics: impl FnMut(Stage, &mut Data, &[f64], &[f64], &[f64]) -> bool,
) -> bool {
    let n = model.nv;
    let Integration { dt_s: dt, substeps, damping } = step;
    x_out.copy_from_slice(x_in);
    let substeps = substeps.max(1);
    let h = dt / substeps as f64;
    s.tau.copy_from_slice(&x_in[2 * n..3 * n]);
    for substep in 0..substeps {
        let (q0, rest) = x_out.split_at_mut(n);
        let (v0, _) = rest.split_at_mut(n);
        for stage in 0..4 {
            let c = match stage {
                0 => 0.0,
                3 => h,
                _ => 0.5 * h,
            };
            for k in 0..n {
                let (dq, dv) = if stage == 0 { (0.0, 0.0) } else { (s.kq[stage - 1][k], s.kv[stage - 1][k]) };
                s.q[k] = q0[k] + c * dq;
                s.v[k] = v0[k] + c * dv;
            }
            effective_torque(&s.tau, &s.v, damping, &mut s.tau_eff);
            if !dynamics(Stage { substep, stage, c }, data, &s.q, &s.v, &s.tau_eff) {
                return false;
            }
            s.kq[stage].copy_from_slice(&s.v);
            s.kv[stage].copy_from_slice(data.ddq.as_slice());
        }
        for k in 0..n {
            q0[k] += h / 6.0 * (s.kq[0][k] + 2.0 * s.kq[1][k] + 2.0 * s.kq[2][k] + s.kq[3][k]);
            v0[k] += h / 6.0 * (s.kv[0][k] + 2.0 * s.kv[1][k] + 2.0 * s.kv[2][k] + s.kv[3][k]);
        }
    }
    true
}
