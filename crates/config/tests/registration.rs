//! `[registration]` on the shipped KUKA config: one rotation block per IMU, and only the last instrumented
//! link's correction about its joint axis is held (nothing distal tells it from the joint angle).
#![allow(clippy::unwrap_used)]

use kinefuse_test_support as common;

use kinefuse_config::{AugmentKind, build, load};

#[test]
fn only_the_last_links_axis_is_locked() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/tcma/kuka-imu-registration.toml");
    let cfg = load(path).unwrap();
    let built = build(&cfg, None).unwrap();
    let rot: Vec<_> = built.augmented.iter().filter(|a| a.kind == AugmentKind::Rotation).collect();
    assert_eq!(rot.len(), 6);
    for a in &rot {
        assert_eq!(a.locked_axis.is_some(), a.imu == "imu_link_6", "{}: {:?}", a.imu, a.locked_axis);
    }
    // The held direction has 1e-4 of the prior variance, the others all of it.
    let a = rot.iter().find(|a| a.imu == "imu_link_6").unwrap();
    let ax = nalgebra::Vector3::from(a.locked_axis.unwrap());
    let block = built.initial.p0.fixed_view::<3, 3>(a.state, a.state).into_owned();
    let sd0 = 10f64.to_radians();
    assert!(((ax.transpose() * block * ax)[0] - sd0 * sd0 * 1e-4).abs() < 1e-12);
    assert!((block.trace() - sd0 * sd0 * 2.0001).abs() < 1e-12);
    // Switched off, no axis is held.
    let mut cfg = cfg;
    cfg.registration.lock_unobservable_axis = Some(false);
    assert!(build(&cfg, None).unwrap().augmented.iter().all(|a| a.locked_axis.is_none()));
}

/// `[lever-arm]`: one 3-state block per accelerometer on the accelerometer only, its prior from `sigma0-m`;
/// a typo, a non-positive σ and a registration-file lever arm in millimetres are errors naming the place.
#[test]
fn lever_arm_states_and_bad_lever_arm_input() {
    let base = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/tcma/kuka-imu.toml");
    let dir = std::env::temp_dir().join(format!("kinefuse-config-lever-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // Data paths made absolute, so that the copy works from the temporary folder.
    let data = common::data_dir();
    let text = std::fs::read_to_string(base).unwrap().replace("\"../../data/", &format!("\"{}/", data.display()));
    let write = |name: &str, extra: &str| {
        let p = dir.join(name);
        std::fs::write(&p, format!("{text}\n{extra}\n")).unwrap();
        p
    };
    let built =
        build(&load(write("ok.toml", "[lever-arm]\nsigma0-m = 0.01\nimus = [\"imu_link_2\"]")).unwrap(), None).unwrap();
    let lever: Vec<_> = built.augmented.iter().filter(|a| a.kind == AugmentKind::LeverArm).collect();
    assert_eq!(lever.len(), 1);
    assert_eq!(lever[0].imu, "imu_link_2");
    let with_lever: Vec<_> = built.setup.sensors.iter().filter(|s| s.lever_state.is_some()).collect();
    assert_eq!(with_lever.len(), 1);
    assert!(matches!(with_lever[0].kind, kinefuse_estimator::SensorKind::Accelerometer { .. }));
    assert!((built.initial.p0[(lever[0].state, lever[0].state)] - 1e-4).abs() < 1e-18);

    let e = load(write("typo.toml", "[lever-arm]\nsigma0-mm = 10")).err().unwrap().to_string();
    assert!(e.contains("sigma0-mm") && e.contains("typo.toml"), "{e}");
    let e = build(&load(write("zero.toml", "[lever-arm]\nsigma0-m = 0.0")).unwrap(), None).err().unwrap().to_string();
    assert!(e.contains("[lever-arm]") && e.contains("sigma0-m"), "{e}");
    std::fs::write(
        dir.join("mm.toml"),
        "[[imu]]\nname = \"imu_link_3\"\nrotation-vector-rad = [0.0, 0.0, 0.0]\nlever-arm-m = [12.0, 0.0, 0.0]\n",
    )
    .unwrap();
    let e = build(&load(write("file.toml", "[registration]\nfile = \"mm.toml\"")).unwrap(), None)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("mm.toml") && e.contains("imu_link_3") && e.contains("not mm"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
