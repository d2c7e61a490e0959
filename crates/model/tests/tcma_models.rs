//! The TCMA dataset's URDF models against `model_frames.json` (OpenSim-exported transforms), plus physical checks.
#![allow(clippy::unwrap_used)]

mod common;

use common::{Rng, assert_close};
use kinefuse_model::*;
use serde_json::Value;

const MODELS: [&str; 3] = ["pendulum", "iiwa7", "iiwa7_markers"];

fn frames_json() -> Value {
    let p = common::tcma_model("model_frames.json");
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

fn load(name: &str) -> Model {
    load_urdf(common::tcma_model(&format!("{name}.urdf"))).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0))
}

fn se3_from_4x4(v: &Value) -> Se3 {
    let m: Vec<Vec<f64>> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect())
        .collect();
    Se3::new(
        Mat3::new(m[0][0], m[0][1], m[0][2], m[1][0], m[1][1], m[1][2], m[2][0], m[2][1], m[2][2]),
        Vec3::new(m[0][3], m[1][3], m[2][3]),
    )
}

fn assert_se3(what: &str, a: &Se3, b: &Se3, tol: f64) {
    for r in 0..3 {
        assert_close(&format!("{what} t[{r}]"), a.translation[r], b.translation[r], tol);
        for c in 0..3 {
            assert_close(&format!("{what} R[{r}][{c}]"), a.rotation[(r, c)], b.rotation[(r, c)], tol);
        }
    }
}

/// World pose of every link computed independently from the JSON joint table (revolute about z).
fn json_link_poses(j: &Value, model: &Model, q: &[f64]) -> std::collections::HashMap<String, Se3> {
    let joints = j["joints"].as_object().unwrap();
    let mut poses = std::collections::HashMap::new();
    let root = model.frames[0].name.clone();
    poses.insert(root, Se3::IDENTITY);
    // Repeat until every joint is placed (the table is small).
    for _ in 0..joints.len() {
        for (name, jt) in joints {
            let parent = jt["parent"].as_str().unwrap();
            let child = jt["child"].as_str().unwrap();
            let Some(pp) = poses.get(parent).copied() else { continue };
            let pose = if jt["type"] == "fixed" {
                pp.compose(&se3_from_4x4(&jt["T_parentlink_child"]))
            } else {
                let qi = q[model.joint_id(name).unwrap() - 1];
                let axis = jt["axis"].as_array().unwrap();
                assert_eq!(axis[2].as_f64().unwrap(), 1.0);
                let (s, c) = qi.sin_cos();
                let rz = Se3::new(Mat3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0), Vec3::zeros());
                pp.compose(&se3_from_4x4(&jt["T_parentlink_joint"])).compose(&rz)
            };
            poses.insert(child.to_string(), pose);
        }
    }
    poses
}

#[test]
fn frame_poses_agree_with_model_frames_json() {
    let all = frames_json();
    let mut rng = Rng(7);
    for name in MODELS {
        let model = load(name);
        let j = &all[name];
        let mut data = Data::new(&model);
        for trial in 0..5 {
            let q: Vec<f64> = if trial == 0 { vec![0.0; model.nq] } else { rng.vec(model.nq, -1.5, 1.5) };
            forward_kinematics(&model, &mut data, &q).unwrap();
            let poses = json_link_poses(j, &model, &q);
            for (link, want) in &poses {
                let id = model.frame_id(link).unwrap();
                assert_se3(&format!("{name} {link}"), &frame_placement(&model, &data, id).unwrap(), want, 1e-12);
            }
            for (imu, v) in j["imus"].as_object().unwrap() {
                let body = v["body"].as_str().unwrap();
                let id = model.frame_id(imu).unwrap();
                let want = poses[body].compose(&se3_from_4x4(&v["T_link_imu"]));
                assert_se3(&format!("{name} {imu}"), &frame_placement(&model, &data, id).unwrap(), &want, 1e-12);
            }
            for (marker, v) in j["markers"].as_object().unwrap() {
                let body = v["body"].as_str().unwrap();
                let id = model.frame_id(&format!("marker_{marker}")).unwrap();
                let loc: Vec<f64> =
                    v["location_in_link"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
                let want = poses[body].act_point(&Vec3::new(loc[0], loc[1], loc[2]));
                let got = frame_placement(&model, &data, id).unwrap().translation;
                assert!((got - want).norm() < 1e-12, "{name} marker {marker}: {got} vs {want}");
            }
        }
        // Mass: sum of the JSON link masses.
        let mass: f64 = j["links"].as_object().unwrap().values().map(|l| l["mass"].as_f64().unwrap()).sum();
        assert_close(&format!("{name} total mass"), model.total_mass(), mass, 1e-12);
    }
}

#[test]
fn dynamics_are_consistent_on_tcma_models() {
    let mut rng = Rng(11);
    for name in MODELS {
        let model = load(name);
        let mut data = Data::new(&model);
        for _ in 0..50 {
            let q = rng.vec(model.nq, -1.5, 1.5);
            let qd = rng.vec(model.nv, -2.0, 2.0);
            let tau = rng.vec(model.nv, -20.0, 20.0);
            let qdd = aba(&model, &mut data, &q, &qd, &tau).unwrap().clone();
            let back = rnea(&model, &mut data, &q, &qd, qdd.as_slice()).unwrap().clone();
            for k in 0..model.nv {
                assert_close(&format!("{name} rnea(aba) [{k}]"), back[k], tau[k], 1e-9);
            }
            let m = crba(&model, &mut data, &q).unwrap().clone();
            assert!((&m - m.transpose()).norm() < 1e-14, "{name}: M not symmetric");
            let eig = m.clone().symmetric_eigen().eigenvalues;
            assert!(eig.iter().all(|&l| l > 0.0), "{name}: M not positive definite: {eig}");
        }
    }
}

#[test]
fn hanging_pendulum_at_rest_reads_plus_g_up() {
    let model = load("pendulum");
    let mut data = Data::new(&model);
    let q = vec![0.0; 3];
    // At q = 0 every link hangs straight down: gravity torques vanish and the pendulum stays at rest.
    let g = generalized_gravity(&model, &mut data, &q).unwrap().clone();
    assert!(g.norm() < 1e-12, "g(0) = {g}");
    let qdd = aba(&model, &mut data, &q, &[0.0; 3], &[0.0; 3]).unwrap().clone();
    assert!(qdd.norm() < 1e-12);
    for imu in ["imu_upper", "imu_middle", "imu_lower", "imu_static"] {
        let id = model.frame_id(imu).unwrap();
        let r = imu_reading(&model, &data, id).unwrap();
        let world = frame_placement(&model, &data, id).unwrap().rotation * r.specific_force_mps2;
        assert!((world - Vec3::new(0.0, 9.81, 0.0)).norm() < 1e-12, "{imu}: {world}");
        assert!(r.gyro_radps.norm() < 1e-15);
        assert_close(&format!("{imu} |f|"), r.specific_force_mps2.norm(), 9.81, 1e-12);
    }
    // The lower IMU is nearly aligned with its body: it reads ≈ +9.81 on its own +y axis.
    let r = imu_reading(&model, &data, model.frame_id("imu_lower").unwrap()).unwrap();
    assert!((r.specific_force_mps2.y - 9.81).abs() < 1e-5, "{}", r.specific_force_mps2);
}

#[test]
fn state_order_is_the_papers() {
    assert_eq!(load("pendulum").velocity_names(), ["q1", "q2", "q3"]);
    let names: Vec<String> = (0..6).map(|k| format!("Rotation{k}_{}", k + 1)).collect();
    assert_eq!(load("iiwa7").velocity_names(), names);
    let m = load("iiwa7_markers");
    assert_eq!(m.frames.iter().filter(|f| f.name.starts_with("marker_")).count(), 24);
    for k in 1..=6 {
        m.frame_id(&format!("imu_link_{k}")).unwrap();
    }
}
