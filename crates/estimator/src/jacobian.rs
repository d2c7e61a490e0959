//! Central-difference Jacobians of the process and measurement functions, columns optionally in parallel.
//!
//! Column `j` is `(f(x + h_j e_j) − f(x − h_j e_j)) / (x_j⁺ − x_j⁻)` with `h_j = step · max(|x_j|, 1)`;
//! each worker owns a [`Data`] and scratch, so evaluating a column allocates nothing.

use kinefuse_model::{Data, forward_kinematics, forward_kinematics_vel};
use nalgebra::DMatrix;

use crate::process::{Rk4Scratch, dynamics_pass, propagate};
use crate::setup::FilterSetup;

/// One present measurement block: sensor index and its first row in the stacked vector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Row {
    /// Sensor index in the setup.
    pub sensor: usize,
    /// Offset of its first row in `y`.
    pub offset: usize,
}

/// How much kinematics the present rows need.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum KinLevel {
    None,
    Placement,
    Velocity,
    Dynamics,
}

/// The function whose Jacobian is taken.
#[derive(Clone, Copy, Debug)]
pub(crate) enum Target<'a> {
    /// `Φ(x)`: one prediction of length `dt` (s).
    Process { dt: f64 },
    /// The continuous dynamics `f(x) = (q̇, q̈(q, q̇, τ), 0)`.
    Dynamics,
    /// `h(x)` for the present rows.
    Measure { rows: &'a [Row], level: KinLevel },
}

/// Per-thread scratch.
#[derive(Clone, Debug)]
pub(crate) struct Worker {
    pub data: Data,
    pub rk: Rk4Scratch,
    pub x: Vec<f64>,
    pub plus: Vec<f64>,
    pub minus: Vec<f64>,
    pub tau: Vec<f64>,
}

impl Worker {
    pub fn new(setup: &FilterSetup, out_len: usize) -> Self {
        let n = setup.nv();
        Self {
            data: Data::new(&setup.model),
            rk: Rk4Scratch::new(n),
            x: vec![0.0; 3 * n],
            plus: vec![0.0; out_len.max(3 * n)],
            minus: vec![0.0; out_len.max(3 * n)],
            tau: vec![0.0; n],
        }
    }
}

/// Evaluates `target` at `x` into `out` using the given scratch.
pub(crate) fn evaluate(
    setup: &FilterSetup,
    data: &mut Data,
    rk: &mut Rk4Scratch,
    tau: &mut [f64],
    target: Target<'_>,
    x: &[f64],
    out: &mut [f64],
) {
    let model = &setup.model;
    let n = model.nv;
    match target {
        Target::Process { dt } => {
            propagate(model, data, rk, setup.damping(), x, dt, setup.options.substeps, &mut out[..3 * n]);
        }
        Target::Dynamics => {
            dynamics_pass(model, data, x, setup.damping(), tau);
            out[..n].copy_from_slice(&x[n..2 * n]);
            out[n..2 * n].copy_from_slice(data.ddq.as_slice());
            out[2 * n..3 * n].fill(0.0);
        }
        Target::Measure { rows, level } => {
            let (q, rest) = x.split_at(n);
            match level {
                KinLevel::None => {}
                KinLevel::Placement => {
                    let _ = forward_kinematics(model, data, q);
                }
                KinLevel::Velocity => {
                    let _ = forward_kinematics_vel(model, data, q, &rest[..n]);
                }
                KinLevel::Dynamics => dynamics_pass(model, data, x, setup.damping(), tau),
            }
            for r in rows {
                let s = &setup.sensors[r.sensor];
                let d = s.kind.dim();
                s.predict(model, data, x, &mut out[r.offset..r.offset + d]);
            }
        }
    }
}

fn column(
    setup: &FilterSetup,
    w: &mut Worker,
    target: Target<'_>,
    x: &[f64],
    j: usize,
    step: f64,
    m: usize,
    col: &mut [f64],
) {
    w.x.copy_from_slice(x);
    let h = step * x[j].abs().max(1.0);
    let xp = x[j] + h;
    let xm = x[j] - h;
    w.x[j] = xp;
    evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, target, &w.x, &mut w.plus);
    w.x[j] = xm;
    evaluate(setup, &mut w.data, &mut w.rk, &mut w.tau, target, &w.x, &mut w.minus);
    let inv = 1.0 / (xp - xm);
    for r in 0..m {
        col[r] = (w.plus[r] - w.minus[r]) * inv;
    }
}

/// Fills the first `m` rows of `out` (ld × N, column-major) with the Jacobian of `target` at `x`.
pub(crate) fn jacobian(
    setup: &FilterSetup,
    workers: &mut [Worker],
    pool: Option<&rayon::ThreadPool>,
    target: Target<'_>,
    x: &[f64],
    m: usize,
    out: &mut DMatrix<f64>,
) {
    let ld = out.nrows();
    let ncols = out.ncols();
    let step = setup.options.jacobian_step;
    match pool {
        Some(pool) if workers.len() > 1 => {
            // The caller computes the first chunk of columns itself while the pool's threads take the
            // others: no hand-off of the whole job, and one wake-up per extra thread.
            let per = ncols.div_ceil(workers.len());
            let (first_w, rest_w) = workers.split_at_mut(1);
            let (first_cols, rest_cols) = out.as_mut_slice().split_at_mut((ld * per).min(ld * ncols));
            pool.in_place_scope(|scope| {
                for (c, (chunk, w)) in rest_cols.chunks_mut(ld * per).zip(rest_w.iter_mut()).enumerate() {
                    scope.spawn(move |_| {
                        for (k, col) in chunk.chunks_mut(ld).enumerate() {
                            column(setup, w, target, x, (c + 1) * per + k, step, m, col);
                        }
                    });
                }
                let w = &mut first_w[0];
                for (k, col) in first_cols.chunks_mut(ld).enumerate() {
                    column(setup, w, target, x, k, step, m, col);
                }
            });
        }
        _ => {
            let Some(w) = workers.first_mut() else { return };
            for (j, col) in out.as_mut_slice().chunks_mut(ld).enumerate() {
                column(setup, w, target, x, j, step, m, col);
            }
        }
    }
}
