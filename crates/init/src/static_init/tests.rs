//! Unit tests of the static initialisation that need the solver's internals: the Gauss–Newton problem's
//! gradient against finite differences of its cost (`Problem`, `Prepared` and `Problem::evaluate` are
//! private). The tests on the public API (window detection, solver, diagnostics, real trials) are in
//! `crates/init/tests/static_init.rs`.
#![allow(clippy::unwrap_used)]
use kinefuse_model::{Data, Mat3, Vec3};
use nalgebra::Matrix6xX;

use super::*;

#[path = "../../tests/common/kuka.rs"]
mod kuka;
use kuka::{Q_TRUE, exact_forces, kuka_frames, kuka_model, tcma};

#[test]
fn static_init_jacobian_matches_finite_differences() {
    let Some(root) = tcma() else { return };
    let model = kuka_model(&root.join("models/iiwa7.urdf"));
    let frames = kuka_frames(&model);
    let prior = vec![0.1; 6];
    let mut p = Problem {
        model: &model,
        data: Data::new(&model),
        jac: Matrix6xX::zeros(6),
        imus: frames.iter().map(|&frame| Prepared { frame, f_meas: Vec3::zeros(), w: Mat3::identity() }).collect(),
        prior_q: &prior,
        prior_info: vec![1.0; 6],
        revolute: vec![true; 6],
        free: vec![true; 6],
        up_mps2: -model.gravity,
    };
    // With f_meas = 0 and W = I: rhs = −Σ Aᵀ f_pred − (q − q_prior) = −½ ∂cost/∂q.
    let ev = p.evaluate(&Q_TRUE).unwrap();
    let h = 1e-6;
    for j in 0..6 {
        let (mut qp, mut qm) = (Q_TRUE.to_vec(), Q_TRUE.to_vec());
        qp[j] += h;
        qm[j] -= h;
        let grad = (p.cost(&qp).unwrap() - p.cost(&qm).unwrap()) / (2.0 * h);
        assert!((grad + 2.0 * ev.rhs[j]).abs() < 1e-5 * (1.0 + grad.abs()), "joint {j}: {grad} vs {}", ev.rhs[j]);
    }
    // Predicted forces equal the model's IMU model.
    let pred = p.predicted(&Q_TRUE).unwrap();
    for (a, b) in pred.iter().zip(exact_forces(&model, &Q_TRUE, &frames)) {
        assert!((a - b).norm() < 1e-12);
    }
}
