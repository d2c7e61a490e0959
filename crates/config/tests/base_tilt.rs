//! `[base-tilt]` and the `[base-tilt]` table of a registration file on the shipped KUKA self-calibration
//! config: the block layout, the prior, the applied gravity, and the errors for bad values.
#![allow(clippy::unwrap_used)]

use kinefuse_config::{AugmentKind, build, load};

fn config() -> kinefuse_config::Config {
    load(concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/tcma/kuka-imu-selfcal.toml")).unwrap()
}

fn temp(name: &str, text: &str) -> std::path::PathBuf {
    let p = std::env::temp_dir().join(format!("kinefuse-config-{}-{name}", std::process::id()));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn base_tilt_is_the_last_block_with_its_prior() {
    let cfg = config();
    let built = build(&cfg, None).unwrap();
    let tilt: Vec<_> = built.augmented.iter().filter(|a| a.kind == AugmentKind::BaseTilt).collect();
    assert_eq!(tilt.len(), 1);
    let t = tilt[0];
    assert_eq!(t.state + 2, built.setup.state_dim(), "the tilt block is last");
    assert_eq!(built.setup.base_tilt.as_ref().unwrap().state, t.state);
    let sd0 = cfg.base_tilt.as_ref().unwrap().sigma0_deg.to_radians();
    for i in 0..2 {
        assert!((built.initial.p0[(t.state + i, t.state + i)] - sd0 * sd0).abs() < 1e-15);
        assert_eq!(built.initial.x0[t.state + i], 0.0);
    }
    // estimate = false: no state at all.
    let mut off = cfg.clone();
    off.base_tilt.as_mut().unwrap().estimate = false;
    let b = build(&off, None).unwrap();
    assert!(b.setup.base_tilt.is_none() && b.augmented.iter().all(|a| a.kind != AugmentKind::BaseTilt));
    // A bad prior is an error naming the section.
    let mut bad = cfg.clone();
    bad.base_tilt.as_mut().unwrap().sigma0_deg = 0.0;
    let e = build(&bad, None).unwrap_err().to_string();
    assert!(e.contains("[base-tilt]") && e.contains("sigma0-deg"), "{e}");
}

#[test]
fn registration_file_base_tilt_rotates_the_gravity() {
    let rho = [0.01, 0.0, -0.02];
    let file = temp("tilt.toml", &format!("[base-tilt]\nrotation-vector-rad = {rho:?}\n"));
    let mut cfg = config();
    cfg.registration.file = Some(file.clone());
    let built = build(&cfg, None).unwrap();
    assert_eq!(built.base_tilt_applied, Some(rho));
    let g = built.setup.model.gravity;
    let expected =
        kinefuse_estimator::so3::exp_so3(&nalgebra::Vector3::from(rho)) * nalgebra::Vector3::new(0.0, -9.81, 0.0);
    assert!((g - expected).norm() < 1e-15, "{g:?} vs {expected:?}");
    // The estimated tilt is then relative to the corrected gravity.
    assert_eq!(built.setup.base_tilt.as_ref().unwrap().gravity0_mps2, g);

    let huge = temp("huge.toml", "[base-tilt]\nrotation-vector-rad = [0.7, 0.0, 0.0]\n");
    cfg.registration.file = Some(huge.clone());
    let e = build(&cfg, None).unwrap_err().to_string();
    assert!(e.contains("huge.toml") && e.contains("rotation-vector-rad"), "{e}");
    let typo = temp("typo.toml", "[base-tilt]\nrotation-vector = [0.0, 0.0, 0.0]\n");
    cfg.registration.file = Some(typo.clone());
    let e = build(&cfg, None).unwrap_err().to_string();
    assert!(e.contains("typo.toml") && e.contains("unknown field `rotation-vector`"), "{e}");
    for p in [file, huge, typo] {
        let _ = std::fs::remove_file(p);
    }
}

/// A horizontal joint on the world body (the pendulum's, IMUs only): the tilt about its axis just shifts
/// its angle, so that component is held; with markers it is observable and nothing is held.
#[test]
fn tilt_about_a_horizontal_first_joint_is_held_without_markers() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/tcma/pendulum-imu.toml");
    let mut cfg = load(path).unwrap();
    cfg.base_tilt = Some(kinefuse_config::BaseTiltSection { estimate: true, sigma0_deg: 2.0, random_walk_deg: 0.0 });
    let built = build(&cfg, None).unwrap();
    let t = built.augmented.iter().find(|a| a.kind == AugmentKind::BaseTilt).unwrap();
    let axis = t.locked_axis.expect("the tilt about the first joint's axis must be held");
    // The pendulum's joint axes are world Z (gravity −Y): the held direction is ±Z, the second tilt axis.
    assert!((axis[2].abs() - 1.0).abs() < 1e-9, "{axis:?}");
    let sd0 = 2f64.to_radians();
    let p = &built.initial.p0;
    assert!((p[(t.state, t.state)] - sd0 * sd0).abs() < 1e-15, "about X: free");
    assert!((p[(t.state + 1, t.state + 1)] - sd0 * sd0 * 1e-4).abs() < 1e-15, "about Z: held");
    // With markers the first joint's angle is observed: nothing held.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/tcma/pendulum-imu-markers.toml");
    let mut cfg = load(path).unwrap();
    cfg.base_tilt = Some(kinefuse_config::BaseTiltSection { estimate: true, sigma0_deg: 2.0, random_walk_deg: 0.0 });
    let names: Vec<String> = cfg.markers.as_ref().and_then(|m| m.names.clone()).unwrap_or_default();
    let built = build(&cfg, if names.is_empty() { None } else { Some(&names) }).unwrap();
    let t = built.augmented.iter().find(|a| a.kind == AugmentKind::BaseTilt).unwrap();
    assert!(t.locked_axis.is_none());
}
