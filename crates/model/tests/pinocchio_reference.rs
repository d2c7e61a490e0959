//! Golden tests against Pinocchio 4.1 (`data/reference/iiwa_reference.json`, schema in its README).
//! Set `KINEFUSE_REFERENCE_JSON` to run the same checks on another file of the same schema.
#![allow(clippy::unwrap_used)]

mod common;

use common::{assert_close, assert_slice_close};
use kinefuse_model::*;
use nalgebra::Matrix6xX;
use serde_json::Value;

const TOL: f64 = 1e-9;

struct Reference {
    json: Value,
    model: Model,
}

fn load() -> Reference {
    let path = common::reference_json();
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let json: Value = serde_json::from_str(&text).unwrap();
    assert!(json["schema"].as_str().unwrap().starts_with("iiwa-pinocchio-reference/1"));
    let urdf = path.parent().unwrap().join(json["urdf"]["file"].as_str().unwrap());
    let g = vec3(&json["gravity"]);
    let model = load_urdf(&urdf).unwrap().with_gravity(g);
    Reference { json, model }
}

fn vecf(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}
fn vec3(v: &Value) -> Vec3 {
    let x = vecf(v);
    Vec3::new(x[0], x[1], x[2])
}
fn mat(v: &Value) -> Vec<Vec<f64>> {
    v.as_array().unwrap().iter().map(vecf).collect()
}
fn assert_vec3(what: &str, a: &Vec3, b: &Value) {
    assert_slice_close(what, a.as_slice(), &vecf(b), TOL);
}
fn assert_mat3(what: &str, a: &Mat3, b: &Value) {
    let b = mat(b);
    for r in 0..3 {
        for c in 0..3 {
            assert_close(&format!("{what}[{r}][{c}]"), a[(r, c)], b[r][c], TOL);
        }
    }
}
fn assert_motion(what: &str, m: &Motion, b: &Value) {
    assert_vec3(&format!("{what}.angular"), &m.angular, &b["angular"]);
    assert_vec3(&format!("{what}.linear"), &m.linear, &b["linear"]);
}

#[test]
fn model_structure_matches_pinocchio() {
    let r = load();
    let m = &r.model;
    assert_eq!(m.nq as u64, r.json["nq"].as_u64().unwrap());
    assert_eq!(m.nv as u64, r.json["nv"].as_u64().unwrap());
    for (k, j) in r.json["joints"].as_array().unwrap().iter().enumerate() {
        let id = m.joint_id(j["name"].as_str().unwrap()).unwrap();
        assert_eq!(id, k + 1);
        assert_eq!(m.parents[id] as u64, j["parent_joint"].as_u64().unwrap());
        assert_eq!(m.idx_q[id] as u64, j["idx_q"].as_u64().unwrap());
        let pl = &j["placement_in_parent"];
        assert_vec3("placement.translation", &m.joint_placements[id].translation, &pl["translation"]);
        assert_mat3("placement.rotation", &m.joint_placements[id].rotation, &pl["rotation"]);
        assert_close("lower", m.lower_limits[k], j["lower"].as_f64().unwrap(), TOL);
        assert_close("upper", m.upper_limits[k], j["upper"].as_f64().unwrap(), TOL);
        let y = &j["inertia_of_joint_subtree_body"];
        assert_close("mass", m.inertias[id].mass, y["mass"].as_f64().unwrap(), TOL);
        assert_vec3("com", &m.inertias[id].com(), &y["com_in_joint_frame"]);
        assert_mat3("inertia about com", &m.inertias[id].inertia_com(), &y["inertia_about_com_in_joint_frame"]);
    }
    for f in r.json["frames"].as_array().unwrap() {
        let id = m.frame_id(f["name"].as_str().unwrap()).unwrap();
        assert_eq!(m.frames[id].parent_joint as u64, f["parent_joint"].as_u64().unwrap());
        let pl = &f["placement_in_parent_joint"];
        assert_vec3("frame placement", &m.frames[id].placement.translation, &pl["translation"]);
        assert_mat3("frame rotation", &m.frames[id].placement.rotation, &pl["rotation"]);
    }
}

#[test]
fn dynamics_match_pinocchio() {
    let r = load();
    let m = &r.model;
    let mut d = Data::new(m);
    for (ci, c) in r.json["cases"].as_array().unwrap().iter().enumerate() {
        let (q, qd, qdd, tau) = (vecf(&c["q"]), vecf(&c["qdot"]), vecf(&c["qddot"]), vecf(&c["tau"]));
        let got = rnea(m, &mut d, &q, &qd, &qdd).unwrap().clone();
        assert_slice_close(&format!("case {ci} rnea"), got.as_slice(), &vecf(&c["rnea_tau"]), TOL);
        let got = aba(m, &mut d, &q, &qd, &tau).unwrap().clone();
        assert_slice_close(&format!("case {ci} aba"), got.as_slice(), &vecf(&c["aba_qddot"]), TOL);
        let got = forward_dynamics_cholesky(m, &mut d, &q, &qd, &tau).unwrap().clone();
        assert_slice_close(&format!("case {ci} crba+cholesky fd"), got.as_slice(), &vecf(&c["aba_qddot"]), TOL);
        let mm = crba(m, &mut d, &q).unwrap().clone();
        for (row, want) in mat(&c["crba_M"]).iter().enumerate() {
            assert_slice_close(&format!("case {ci} M row {row}"), mm.row(row).transpose().as_slice(), want, TOL);
        }
        let got = nonlinear_effects(m, &mut d, &q, &qd).unwrap().clone();
        assert_slice_close(&format!("case {ci} nle"), got.as_slice(), &vecf(&c["nonlinear_effects"]), TOL);
        let got = generalized_gravity(m, &mut d, &q).unwrap().clone();
        assert_slice_close(&format!("case {ci} g"), got.as_slice(), &vecf(&c["generalized_gravity"]), TOL);
    }
}

/// Central differences of our RNEA/ABA against Pinocchio's analytic derivatives. This checks that our
/// dynamics are smooth and consistent to second order; the tolerance is that of an FD step, not 1e-9.
#[test]
fn finite_difference_derivatives_match_pinocchio_analytic_ones() {
    let r = load();
    let m = &r.model;
    let mut d = Data::new(m);
    let n = m.nv;
    let h = 1e-6;
    for c in r.json["cases"].as_array().unwrap().iter().take(5) {
        let (q, qd, qdd, tau) = (vecf(&c["q"]), vecf(&c["qdot"]), vecf(&c["qddot"]), vecf(&c["tau"]));
        let checks: [(&str, usize); 5] = [
            ("rnea_dtau_dq", 0),
            ("rnea_dtau_dv", 1),
            ("aba_dqddot_dq", 2),
            ("aba_dqddot_dv", 3),
            ("aba_dqddot_dtau", 4),
        ];
        for (key, which) in checks {
            let want = mat(&c[key]);
            for col in 0..n {
                let mut eval = |s: f64| {
                    let (mut q2, mut v2, mut t2) = (q.clone(), qd.clone(), tau.clone());
                    match which {
                        0 | 2 => q2[col] += s,
                        1 | 3 => v2[col] += s,
                        _ => t2[col] += s,
                    }
                    if which < 2 {
                        rnea(m, &mut d, &q2, &v2, &qdd).unwrap().clone()
                    } else {
                        aba(m, &mut d, &q2, &v2, &t2).unwrap().clone()
                    }
                };
                let fd = (eval(h) - eval(-h)) / (2.0 * h);
                for row in 0..n {
                    assert_close(&format!("{key}[{row}][{col}]"), fd[row], want[row][col], 1e-5);
                }
            }
        }
    }
}

#[test]
fn frame_kinematics_and_imu_match_pinocchio() {
    let r = load();
    let m = &r.model;
    let mut d = Data::new(m);
    let mut jac = Matrix6xX::zeros(m.nv);
    for (ci, c) in r.json["cases"].as_array().unwrap().iter().enumerate() {
        let (q, qd, qdd) = (vecf(&c["q"]), vecf(&c["qdot"]), vecf(&c["qddot"]));
        forward_kinematics_acc(m, &mut d, &q, &qd, &qdd).unwrap();
        for (name, f) in c["frames"].as_object().unwrap() {
            let w = |k: &str| format!("case {ci} {name} {k}");
            let id = m.frame_id(name).unwrap();
            let p = frame_placement(m, &d, id).unwrap();
            assert_vec3(&w("position"), &p.translation, &f["position_world"]);
            assert_mat3(&w("rotation"), &p.rotation, &f["rotation_world_from_frame"]);
            for (key, rf) in [
                ("LOCAL", ReferenceFrame::Local),
                ("WORLD", ReferenceFrame::World),
                ("LOCAL_WORLD_ALIGNED", ReferenceFrame::LocalWorldAligned),
            ] {
                assert_motion(&w(key), &frame_velocity(m, &d, id, rf).unwrap(), &f[format!("velocity_{key}")]);
                assert_motion(
                    &w(key),
                    &frame_acceleration(m, &d, id, rf).unwrap(),
                    &f[format!("spatial_acceleration_{key}")],
                );
            }
            for (key, rf) in
                [("LOCAL", ReferenceFrame::Local), ("LOCAL_WORLD_ALIGNED", ReferenceFrame::LocalWorldAligned)]
            {
                assert_motion(
                    &w(key),
                    &frame_classical_acceleration(m, &d, id, rf).unwrap(),
                    &f[format!("classical_acceleration_{key}")],
                );
                frame_jacobian(m, &d, id, rf, &mut jac).unwrap();
                for (row, want) in mat(&f[format!("jacobian_{key}")]).iter().enumerate() {
                    assert_slice_close(
                        &w(&format!("J_{key} row {row}")),
                        jac.row(row).transpose().as_slice(),
                        want,
                        TOL,
                    );
                }
            }
            let imu = imu_reading(m, &d, id).unwrap();
            assert_vec3(&w("gyro"), &imu.gyro_radps, &f["gyroscope_LOCAL"]);
            assert_vec3(&w("accelerometer"), &imu.specific_force_mps2, &f["accelerometer_specific_force_LOCAL"]);
        }
        // The same frame quantities after RNEA (which leaves data.v/data.a for the same (q, q̇, q̈)).
        rnea(m, &mut d, &q, &qd, &qdd).unwrap();
        let id = m.frame_id("lbr_iiwa_link_7").unwrap();
        let imu = imu_reading(m, &d, id).unwrap();
        assert_vec3(
            "after rnea: accelerometer",
            &imu.specific_force_mps2,
            &c["frames"]["lbr_iiwa_link_7"]["accelerometer_specific_force_LOCAL"],
        );
    }
}
