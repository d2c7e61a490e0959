//! `[registration]` on the shipped KUKA config: one rotation block per IMU, and only the last instrumented
//! link's correction about its joint axis is held (nothing distal tells it from the joint angle).
#![allow(clippy::unwrap_used)]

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
