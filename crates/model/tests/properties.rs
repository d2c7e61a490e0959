//! Property tests on random states: RNEA/ABA are inverses, CRBA·q̈ + nle = RNEA, Cholesky FD = ABA, and
//! kinematics agree with finite differences — on the iiwa reference URDF and on a branched tree with
//! general-axis revolute and prismatic joints.
#![allow(clippy::unwrap_used)]

mod common;

use kinefuse_model::*;
use nalgebra::{DVector, Matrix6xX};
use proptest::prelude::*;

const BRANCHED: &str = r#"<robot name="branched">
  <link name="base"/>
  <link name="a"><inertial><origin xyz="0.1 0.05 -0.2" rpy="0.3 0.1 -0.2"/><mass value="1.3"/>
    <inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.03" iyz="0.0005" izz="0.025"/></inertial></link>
  <link name="b"><inertial><origin xyz="0 0.1 0"/><mass value="0.7"/>
    <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.005"/></inertial></link>
  <link name="c"><inertial><origin xyz="0.02 0 0.1"/><mass value="0.5"/>
    <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.003" iyz="0" izz="0.001"/></inertial></link>
  <link name="d"><inertial><origin xyz="0 0 0.05"/><mass value="0.4"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="tool"/>
  <joint name="ja" type="revolute"><parent link="base"/><child link="a"/><origin xyz="0 0 0.3" rpy="0.2 -0.4 0.1"/>
    <axis xyz="0.6 0 0.8"/><limit lower="-3" upper="3" effort="10" velocity="10"/></joint>
  <joint name="jb" type="prismatic"><parent link="a"/><child link="b"/><origin xyz="0.2 0 -0.1" rpy="0 0.5 0"/>
    <axis xyz="0 1 1"/><limit lower="-1" upper="1" effort="10" velocity="10"/></joint>
  <joint name="jc" type="continuous"><parent link="a"/><child link="c"/><origin xyz="-0.1 0.2 0" rpy="1.0 0 0.3"/>
    <axis xyz="0 1 0"/></joint>
  <joint name="jd" type="revolute"><parent link="c"/><child link="d"/><origin xyz="0 0 0.25"/>
    <axis xyz="1 0 0"/><limit lower="-3" upper="3" effort="10" velocity="10"/></joint>
  <joint name="jtool" type="fixed"><parent link="d"/><child link="tool"/><origin xyz="0.05 0.02 0.1" rpy="0.1 0.2 0.3"/></joint>
</robot>"#;

fn iiwa() -> Model {
    load_urdf(common::data("reference/kuka_iiwa_model.urdf")).unwrap()
}
fn branched() -> Model {
    parse_urdf(BRANCHED).unwrap().with_gravity(Vec3::new(0.1, -9.7, 0.3))
}

fn state(n: usize) -> impl Strategy<Value = (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>)> {
    (
        prop::collection::vec(-2.5..2.5f64, n),
        prop::collection::vec(-2.0..2.0f64, n),
        prop::collection::vec(-5.0..5.0f64, n),
        prop::collection::vec(-30.0..30.0f64, n),
    )
}

fn check_inverse_dynamics(model: &Model, q: &[f64], qd: &[f64], qdd: &[f64], tau: &[f64]) {
    let mut d = Data::new(model);
    let a = aba(model, &mut d, q, qd, tau).unwrap().clone();
    let back = rnea(model, &mut d, q, qd, a.as_slice()).unwrap().clone();
    for k in 0..model.nv {
        assert!((back[k] - tau[k]).abs() < 1e-9 * tau[k].abs().max(1.0), "rnea(aba)[{k}] {} vs {}", back[k], tau[k]);
    }
    let fd = forward_dynamics_cholesky(model, &mut d, q, qd, tau).unwrap().clone();
    assert!((&fd - &a).norm() < 1e-9 * a.norm().max(1.0), "cholesky FD {fd} vs aba {a}");
    let m = crba(model, &mut d, q).unwrap().clone();
    let nle = nonlinear_effects(model, &mut d, q, qd).unwrap().clone();
    let r = rnea(model, &mut d, q, qd, qdd).unwrap().clone();
    let lhs = &m * DVector::from_column_slice(qdd) + nle;
    assert!((&lhs - &r).norm() < 1e-9 * r.norm().max(1.0), "M qdd + nle = {lhs} vs rnea {r}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn iiwa_dynamics_identities((q, qd, qdd, tau) in state(7)) {
        check_inverse_dynamics(&iiwa(), &q, &qd, &qdd, &tau);
    }

    #[test]
    fn branched_dynamics_identities((q, qd, qdd, tau) in state(4)) {
        check_inverse_dynamics(&branched(), &q, &qd, &qdd, &tau);
    }

    /// Velocity = d/dt of the placement, acceleration = d/dt of the velocity, J q̇ = v, for every frame.
    #[test]
    fn branched_kinematics_match_finite_differences((q, qd, qdd, _tau) in state(4)) {
        let model = branched();
        let mut d = Data::new(&model);
        let mut d2 = Data::new(&model);
        let h = 1e-6;
        let step = |s: f64| -> (Vec<f64>, Vec<f64>) {
            let qs: Vec<f64> = q.iter().zip(&qd).zip(&qdd).map(|((q, v), a)| q + v * s + 0.5 * a * s * s).collect();
            let vs: Vec<f64> = qd.iter().zip(&qdd).map(|(v, a)| v + a * s).collect();
            (qs, vs)
        };
        forward_kinematics_acc(&model, &mut d, &q, &qd, &qdd).unwrap();
        let mut jac = Matrix6xX::zeros(model.nv);
        for id in 0..model.frames.len() {
            let (qp, vp) = step(h);
            let (qm, vm) = step(-h);
            forward_kinematics_vel(&model, &mut d2, &qp, &vp).unwrap();
            let pp = frame_placement(&model, &d2, id).unwrap();
            let vel_p = frame_velocity(&model, &d2, id, ReferenceFrame::LocalWorldAligned).unwrap();
            forward_kinematics_vel(&model, &mut d2, &qm, &vm).unwrap();
            let pm = frame_placement(&model, &d2, id).unwrap();
            let vel_m = frame_velocity(&model, &d2, id, ReferenceFrame::LocalWorldAligned).unwrap();
            let v = frame_velocity(&model, &d, id, ReferenceFrame::LocalWorldAligned).unwrap();
            let dp = (pp.translation - pm.translation) / (2.0 * h);
            prop_assert!((dp - v.linear).norm() < 1e-6, "frame {id}: dp/dt {dp} vs v {}", v.linear);
            // ω from dR/dt Rᵀ
            let o = frame_placement(&model, &d, id).unwrap();
            let w = (pp.rotation - pm.rotation) / (2.0 * h) * o.rotation.transpose();
            let w = Vec3::new(w[(2, 1)] - w[(1, 2)], w[(0, 2)] - w[(2, 0)], w[(1, 0)] - w[(0, 1)]) * 0.5;
            prop_assert!((w - v.angular).norm() < 1e-6, "frame {id}: ω {w} vs {}", v.angular);
            let a = frame_classical_acceleration(&model, &d, id, ReferenceFrame::LocalWorldAligned).unwrap();
            let da = (vel_p.linear - vel_m.linear) / (2.0 * h);
            let dw = (vel_p.angular - vel_m.angular) / (2.0 * h);
            prop_assert!((da - a.linear).norm() < 1e-5, "frame {id}: dv/dt {da} vs a {}", a.linear);
            prop_assert!((dw - a.angular).norm() < 1e-5, "frame {id}: dω/dt {dw} vs {}", a.angular);
            frame_jacobian(&model, &d, id, ReferenceFrame::LocalWorldAligned, &mut jac).unwrap();
            let jv = &jac * DVector::from_column_slice(&qd);
            prop_assert!((jv.fixed_rows::<3>(0) - v.linear).norm() < 1e-12);
            prop_assert!((jv.fixed_rows::<3>(3) - v.angular).norm() < 1e-12);
        }
    }
}

#[test]
fn branched_tree_mass_matrix_has_structural_zeros() {
    let model = branched();
    assert_eq!(model.velocity_names(), ["ja", "jb", "jc", "jd"]);
    let mut d = Data::new(&model);
    let m = crba(&model, &mut d, &[0.3, 0.1, -0.5, 0.7]).unwrap();
    // jb (prismatic, on a) and jc/jd (on another branch of a) do not couple.
    assert_eq!(m[(1, 2)], 0.0);
    assert_eq!(m[(1, 3)], 0.0);
    assert!(m[(0, 1)].abs() > 0.0 && m[(0, 2)].abs() > 0.0 && m[(0, 3)].abs() > 0.0, "{m}");
    assert!(model.frame_id("tool").is_ok());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// `Data::gravity` overrides the model's gravity in every algorithm, bit for bit the same as a model
    /// built with that gravity (RNEA, ABA, generalized gravity, IMU specific force).
    #[test]
    fn data_gravity_overrides_model_gravity((q, qd, qdd, tau) in state(4), gx in -1.0..1.0f64, gz in -1.0..1.0f64) {
        let g = Vec3::new(gx, -9.81, gz);
        let base = branched();
        let tilted = branched().with_gravity(g);
        let mut d_override = Data::new(&base);
        d_override.gravity = g;
        let mut d_model = Data::new(&tilted);
        let tool = base.frame_id("tool").unwrap();
        let r1 = rnea(&base, &mut d_override, &q, &qd, &qdd).unwrap().clone();
        let r2 = rnea(&tilted, &mut d_model, &q, &qd, &qdd).unwrap().clone();
        prop_assert_eq!(r1, r2);
        let a1 = aba(&base, &mut d_override, &q, &qd, &tau).unwrap().clone();
        let a2 = aba(&tilted, &mut d_model, &q, &qd, &tau).unwrap().clone();
        prop_assert_eq!(a1, a2);
        let f1 = imu_reading(&base, &d_override, tool).unwrap().specific_force_mps2;
        let f2 = imu_reading(&tilted, &d_model, tool).unwrap().specific_force_mps2;
        prop_assert_eq!(f1, f2);
        let g1 = generalized_gravity(&base, &mut d_override, &q).unwrap().clone();
        let g2 = generalized_gravity(&tilted, &mut d_model, &q).unwrap().clone();
        prop_assert_eq!(&g1, &g2);
        // And the untilted model really differs (the override is not a no-op).
        let mut d_base = Data::new(&base);
        let g0 = generalized_gravity(&base, &mut d_base, &q).unwrap().clone();
        prop_assert!((g0 - &g1).norm() > 1e-6);
    }
}
