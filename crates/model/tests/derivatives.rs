//! Analytic derivatives of RNEA, ABA and frame kinematics: against Pinocchio 4.1's
//! (`data/reference/iiwa_reference.json`, or `KINEFUSE_REFERENCE_JSON`) to 1e-9, and against central
//! differences of our own algorithms on random states of the iiwa, the TCMA pendulum and the 38-DoF human.
#![allow(clippy::unwrap_used)]

mod common;

use std::path::PathBuf;

use common::{Rng, assert_close};
use kinefuse_model::*;
use nalgebra::DMatrix;
use serde_json::Value;

fn reference() -> (Value, Model) {
    let path = std::env::var_os("KINEFUSE_REFERENCE_JSON")
        .map(PathBuf::from)
        .unwrap_or_else(|| common::data("reference/iiwa_reference.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let json: Value = serde_json::from_str(&text).unwrap();
    let urdf = path.parent().unwrap().join(json["urdf"]["file"].as_str().unwrap());
    let g = vecf(&json["gravity"]);
    let model = load_urdf(&urdf).unwrap().with_gravity(Vec3::new(g[0], g[1], g[2]));
    (json, model)
}

fn vecf(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

#[track_caller]
fn assert_matrix(what: &str, got: &DMatrix<f64>, want: &Value, tol: f64) {
    for (r, row) in want.as_array().unwrap().iter().enumerate() {
        for (c, w) in vecf(row).iter().enumerate() {
            assert_close(&format!("{what}[{r}][{c}]"), got[(r, c)], *w, tol);
        }
    }
}

#[test]
fn rnea_and_aba_derivatives_match_pinocchio() {
    let (json, m) = reference();
    let mut d = Data::new(&m);
    for (ci, c) in json["cases"].as_array().unwrap().iter().enumerate() {
        let (q, qd, qdd, tau) = (vecf(&c["q"]), vecf(&c["qdot"]), vecf(&c["qddot"]), vecf(&c["tau"]));
        rnea_derivatives(&m, &mut d, &q, &qd, &qdd).unwrap();
        assert_matrix(&format!("case {ci} rnea_dtau_dq"), &d.dtau_dq, &c["rnea_dtau_dq"], 1e-9);
        assert_matrix(&format!("case {ci} rnea_dtau_dv"), &d.dtau_dv, &c["rnea_dtau_dv"], 1e-9);
        assert_matrix(&format!("case {ci} M"), &d.mass_matrix, &c["crba_M"], 1e-9);
        common::assert_slice_close(&format!("case {ci} tau"), d.tau.as_slice(), &vecf(&c["rnea_tau"]), 1e-9);
        aba_derivatives(&m, &mut d, &q, &qd, &tau).unwrap();
        assert_matrix(&format!("case {ci} aba_dqddot_dq"), &d.ddq_dq, &c["aba_dqddot_dq"], 1e-9);
        assert_matrix(&format!("case {ci} aba_dqddot_dv"), &d.ddq_dv, &c["aba_dqddot_dv"], 1e-9);
        assert_matrix(&format!("case {ci} aba_dqddot_dtau"), &d.minv, &c["aba_dqddot_dtau"], 1e-9);
    }
}

/// The models of the property tests: iiwa (7 revolute, serial), TCMA pendulum (3, gravity along −y),
/// human38 (3 prismatic + 35 revolute, branched tree).
fn models() -> Vec<(&'static str, Model)> {
    vec![
        ("iiwa", load_urdf(common::data("reference/kuka_iiwa_model.urdf")).unwrap()),
        (
            "pendulum",
            load_urdf(common::data("tcma/models/pendulum.urdf")).unwrap().with_gravity(Vec3::new(0.0, -9.81, 0.0)),
        ),
        ("human38", load_urdf(common::data("human_opensim/human38.urdf")).unwrap()),
    ]
}

/// Central difference of `f` (a vector function of one perturbed variable) with step `h`.
fn central(h: f64, mut f: impl FnMut(f64) -> Vec<f64>) -> Vec<f64> {
    let (p, m) = (f(h), f(-h));
    p.iter().zip(&m).map(|(a, b)| (a - b) / (2.0 * h)).collect()
}

#[track_caller]
fn assert_column(what: &str, exact: impl Fn(usize) -> f64, fd: &[f64], scale: f64) {
    for (r, want) in fd.iter().enumerate() {
        let got = exact(r);
        assert!(
            (got - want).abs() <= 1e-6 * scale.max(1.0),
            "{what} row {r}: exact {got:.12e}, central difference {want:.12e}"
        );
    }
}

#[test]
fn rnea_and_aba_derivatives_match_central_differences() {
    let mut rng = Rng(7);
    for (name, m) in models() {
        let n = m.nv;
        let mut d = Data::new(&m);
        let mut fd_data = Data::new(&m);
        for case in 0..3 {
            let (q, qd, qdd) = (rng.vec(n, -1.2, 1.2), rng.vec(n, -2.0, 2.0), rng.vec(n, -3.0, 3.0));
            let tau = rnea(&m, &mut fd_data, &q, &qd, &qdd).unwrap().clone();
            rnea_derivatives(&m, &mut d, &q, &qd, &qdd).unwrap();
            let scale = d.dtau_dq.amax().max(d.dtau_dv.amax());
            for col in 0..n {
                let fd = central(1e-6, |s| {
                    let mut q2 = q.clone();
                    q2[col] += s;
                    rnea(&m, &mut fd_data, &q2, &qd, &qdd).unwrap().as_slice().to_vec()
                });
                assert_column(&format!("{name} case {case} dtau_dq col {col}"), |r| d.dtau_dq[(r, col)], &fd, scale);
                let fd = central(1e-6, |s| {
                    let mut v2 = qd.clone();
                    v2[col] += s;
                    rnea(&m, &mut fd_data, &q, &v2, &qdd).unwrap().as_slice().to_vec()
                });
                assert_column(&format!("{name} case {case} dtau_dv col {col}"), |r| d.dtau_dv[(r, col)], &fd, scale);
            }
            let mm = crba(&m, &mut fd_data, &q).unwrap().clone();
            assert!((&d.mass_matrix - &mm).amax() < 1e-10 * mm.amax(), "{name}: M from the derivative pass");
            aba_derivatives(&m, &mut d, &q, &qd, tau.as_slice()).unwrap();
            common::assert_slice_close(&format!("{name} aba q̈"), d.ddq.as_slice(), &qdd, 1e-8);
            let scale = d.ddq_dq.amax().max(d.ddq_dv.amax()).max(d.minv.amax());
            for col in 0..n {
                for (which, mat) in [("q", &d.ddq_dq), ("v", &d.ddq_dv), ("tau", &d.minv)] {
                    let fd = central(1e-6, |s| {
                        let (mut q2, mut v2, mut t2) = (q.clone(), qd.clone(), tau.as_slice().to_vec());
                        match which {
                            "q" => q2[col] += s,
                            "v" => v2[col] += s,
                            _ => t2[col] += s,
                        }
                        aba(&m, &mut fd_data, &q2, &v2, &t2).unwrap().as_slice().to_vec()
                    });
                    assert_column(
                        &format!("{name} case {case} dqdd_d{which} col {col}"),
                        |r| mat[(r, col)],
                        &fd,
                        scale,
                    );
                }
            }
        }
    }
}

/// Local frame velocity and acceleration (gravity offset included) of every frame through a forward pass.
fn frame_motion(m: &Model, d: &mut Data, id: FrameIndex, q: &[f64], v: &[f64], a: &[f64]) -> Vec<f64> {
    forward_kinematics_acc(m, d, q, v, a).unwrap();
    let vel = frame_velocity(m, d, id, ReferenceFrame::Local).unwrap();
    let acc = frame_acceleration(m, d, id, ReferenceFrame::Local).unwrap();
    let o = frame_placement(m, d, id).unwrap();
    // frame_acceleration is kinematic (no gravity): add the offset −Rᵀ g.
    let g = o.rotation.tr_mul(&d.gravity);
    let lin = acc.linear - g;
    [vel.angular.as_slice(), vel.linear.as_slice(), acc.angular.as_slice(), lin.as_slice()].concat()
}

#[test]
fn frame_derivatives_match_central_differences() {
    let mut rng = Rng(11);
    for (name, m) in models() {
        let n = m.nv;
        let mut d = Data::new(&m);
        let mut fd_data = Data::new(&m);
        let mut fdv = FrameDerivatives::new(&m);
        for case in 0..2 {
            let (q, qd, qdd) = (rng.vec(n, -1.2, 1.2), rng.vec(n, -2.0, 2.0), rng.vec(n, -3.0, 3.0));
            rnea_derivatives(&m, &mut d, &q, &qd, &qdd).unwrap();
            for id in (1..m.frames.len()).step_by(3) {
                fdv.compute(&m, &d, id).unwrap();
                let here = frame_motion(&m, &mut fd_data, id, &q, &qd, &qdd);
                for r in 0..6 {
                    let v = if r < 3 { fdv.v.angular[r] } else { fdv.v.linear[r - 3] };
                    let a = if r < 3 { fdv.a.angular[r] } else { fdv.a.linear[r - 3] };
                    assert_close(&format!("{name} frame {id} v[{r}]"), v, here[r], 1e-12);
                    assert_close(&format!("{name} frame {id} a[{r}]"), a, here[6 + r], 1e-12);
                }
                for col in 0..n {
                    let what = |k: &str| format!("{name} case {case} frame {id} {k} col {col}");
                    for (which, dv, da) in [("q", &fdv.dv_dq, &fdv.da_dq), ("v", &fdv.dv_dv, &fdv.da_dv)] {
                        let fd = central(1e-6, |s| {
                            let (mut q2, mut v2) = (q.clone(), qd.clone());
                            if which == "q" {
                                q2[col] += s
                            } else {
                                v2[col] += s
                            }
                            frame_motion(&m, &mut fd_data, id, &q2, &v2, &qdd)
                        });
                        assert_column(&what(&format!("dv_d{which}")), |r| dv[(r, col)], &fd[..6], 10.0);
                        assert_column(&what(&format!("da_d{which}")), |r| da[(r, col)], &fd[6..], 10.0);
                    }
                    let fd = central(1e-6, |s| {
                        let mut a2 = qdd.clone();
                        a2[col] += s;
                        frame_motion(&m, &mut fd_data, id, &q, &qd, &a2)
                    });
                    assert_column(&what("da_da"), |r| fdv.dv_dv[(r, col)], &fd[6..], 10.0);
                }
            }
        }
    }
}

/// The derivative passes allocate nothing: their outputs live in `Data`, sized once.
#[test]
fn derivative_outputs_are_sized_from_the_model() {
    let (_, m) = reference();
    let d = Data::new(&m);
    for mat in [&d.dtau_dq, &d.dtau_dv, &d.ddq_dq, &d.ddq_dv, &d.minv] {
        assert_eq!((mat.nrows(), mat.ncols()), (m.nv, m.nv));
    }
    let mut d = d;
    let z = vec![0.0; m.nv];
    assert!(rnea_derivatives(&m, &mut d, &z[..3], &z, &z).is_err(), "a short q is an error, not a panic");
}

/// `kinematics_derivatives` (the forward pass without inertias and forces) gives the frame derivatives of
/// the full RNEA-derivative pass, bit for bit.
#[test]
fn kinematics_derivatives_give_the_frame_derivatives_of_the_full_pass() {
    let mut rng = Rng(3);
    for (name, m) in models() {
        let n = m.nv;
        let (q, qd, qdd) = (rng.vec(n, -1.2, 1.2), rng.vec(n, -2.0, 2.0), rng.vec(n, -3.0, 3.0));
        let (mut full, mut kin) = (Data::new(&m), Data::new(&m));
        rnea_derivatives(&m, &mut full, &q, &qd, &qdd).unwrap();
        kinematics_derivatives(&m, &mut kin, &q, &qd, &qdd).unwrap();
        let (mut a, mut b) = (FrameDerivatives::new(&m), FrameDerivatives::new(&m));
        for id in 1..m.frames.len() {
            a.compute(&m, &full, id).unwrap();
            b.compute(&m, &kin, id).unwrap();
            for (x, y) in [(&a.dv_dq, &b.dv_dq), (&a.dv_dv, &b.dv_dv), (&a.da_dq, &b.da_dq), (&a.da_dv, &b.da_dv)] {
                assert_eq!(x, y, "{name} frame {id}");
            }
        }
    }
}

/// `aba_derivatives` has no articulated-body pass of its own: its `q̈`, body velocities and accelerations
/// (what the IMU readings read), placements and nonlinear effects must be those [`aba`] and RNEA at
/// `q̈ = 0` give, to rounding, on a serial chain and on the branched human with a floating base.
#[test]
fn aba_derivatives_leave_what_aba_leaves() {
    let mut rng = Rng(11);
    for (name, m) in models() {
        let n = m.nv;
        let (mut exact, mut plain) = (Data::new(&m), Data::new(&m));
        for case in 0..3 {
            let (q, qd, tau) = (rng.vec(n, -1.2, 1.2), rng.vec(n, -2.0, 2.0), rng.vec(n, -5.0, 5.0));
            aba_derivatives(&m, &mut exact, &q, &qd, &tau).unwrap();
            let qdd = aba(&m, &mut plain, &q, &qd, &tau).unwrap().clone();
            let what = format!("{name} case {case}");
            let scale = qdd.amax().max(1.0);
            assert!((&exact.ddq - &qdd).amax() <= 1e-10 * scale, "{what}: q̈ {} vs {qdd}", exact.ddq);
            for i in 1..m.njoints() {
                for (x, y, which) in [(&exact.v[i], &plain.v[i], "v"), (&exact.a[i], &plain.a[i], "a")] {
                    let err = (x.angular - y.angular).amax().max((x.linear - y.linear).amax());
                    assert!(err <= 1e-9 * scale, "{what}: body {i} {which} differs by {err:e}");
                }
                assert_eq!(exact.o_m_i[i].translation, plain.o_m_i[i].translation, "{what}: placement {i}");
            }
            for id in 1..m.frames.len() {
                let (x, y) = (imu_reading(&m, &exact, id).unwrap(), imu_reading(&m, &plain, id).unwrap());
                let err = (x.specific_force_mps2 - y.specific_force_mps2).amax();
                assert!(err <= 1e-9 * scale, "{what}: frame {id} specific force differs by {err:e}");
            }
            let nle = nonlinear_effects(&m, &mut plain, &q, &qd).unwrap().clone();
            assert!((&exact.nle - &nle).amax() <= 1e-10 * nle.amax().max(1.0), "{what}: nle");
            // What rnea_derivatives leaves: τ = RNEA(q, q̇, q̈) at the q̈ found, i.e. the τ given.
            let back = rnea(&m, &mut plain, &q, &qd, exact.ddq.as_slice()).unwrap().clone();
            assert!((&exact.tau - &back).amax() <= 1e-9 * back.amax().max(1.0), "{what}: data.tau");
        }
    }
}
