//! Unit tests of the static initialisation that need the solver's internals: the Gauss–Newton problem's
//! gradient against finite differences of its cost (`Problem`, `Prepared` and `Problem::evaluate` are
//! private). The tests on the public API (window detection, solver, diagnostics, real trials) are in
//! `crates/init/tests/static_init.rs`.
#![allow(clippy::unwrap_used)]
use std::path::{Path, PathBuf};

use kinefuse_model::{
    Data, FrameIndex, Mat3, Model, Vec3, forward_kinematics_acc, imu_reading, load_urdf, load_urdf_locked,
};
use nalgebra::Matrix6xX;

use super::*;

const G_Y_DOWN: [f64; 3] = [0.0, -9.81, 0.0];
const Q_TRUE: [f64; 6] = [0.3, 0.5, -0.4, 0.8, 0.2, -0.6];

fn tcma() -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/tcma");
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!("skipping: {} not found", p.display());
        None
    }
}

/// The KUKA model as the config crate builds it: every joint but Rotation6_7 estimated, Rotation6_7
/// locked at 0 (already `fixed` in the TCMA URDFs), gravity (0, −9.81, 0).
fn kuka_model(urdf: &Path) -> Model {
    let full = load_urdf(urdf).unwrap();
    let model = if full.velocity_names().iter().any(|n| n == "Rotation6_7") {
        load_urdf_locked(urdf, &[("Rotation6_7".to_string(), 0.0)]).unwrap()
    } else {
        full
    };
    assert_eq!(model.nq, 6);
    model.with_gravity(Vec3::from(G_Y_DOWN))
}

fn kuka_frames(model: &Model) -> Vec<FrameIndex> {
    (1..=6).map(|k| model.frame_id(&format!("imu_link_{k}")).unwrap()).collect()
}

/// Ideal specific forces at rest through the model's own IMU model (`imu_reading`), independent of the
/// solver's `R_world_imuᵀ (−g)`.
fn exact_forces(model: &Model, q: &[f64], frames: &[FrameIndex]) -> Vec<Vec3> {
    let mut data = Data::new(model);
    let z = vec![0.0; model.nv];
    forward_kinematics_acc(model, &mut data, q, &z, &z).unwrap();
    frames.iter().map(|&f| imu_reading(model, &data, f).unwrap().specific_force_mps2).collect()
}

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
