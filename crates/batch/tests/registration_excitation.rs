//! `[registration] hold-unexcited-ratio` on the synthetic hanging KUKA iiwa 7: link 1 turns about its
//! vertical joint axis only, so its gyroscope never sees a mounting rotation about that axis — the check
//! finds that direction from the data and holds it at its prior — while links 2–6 move in several
//! directions and keep every component estimated (and, the sim's mountings being exact, estimated at ≈ 0).
#![allow(clippy::unwrap_used)]

mod common;

use common::TempDir;
use common::kuka::{G_LEVEL, Q0, config, trial};
use kinefuse_batch::run::{EstimateOptions, estimate};
use kinefuse_config::AugmentKind;
use kinefuse_model::Vec3;

#[test]
fn the_unexcited_mounting_axis_is_found_and_held_and_the_others_estimated() {
    let dir = TempDir::new("excitation");
    trial(&dir, Vec3::from(G_LEVEL), 0.0);
    let init = format!("q-rad = {Q0:?}\np0 = {{ q = 1e-4, qd = 1e-4, tau = 1.0 }}");
    let reg = "[registration]\nestimate = true\nsigma0-deg = 3\nhold-unexcited-ratio = 0.1";
    let o = estimate(
        &config(&dir, "hold.toml", Vec3::from(G_LEVEL), &init, reg),
        &EstimateOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    assert_eq!(o.excitation.len(), 6, "{:?}", o.excitation);
    let model = &o.built.setup.model;
    for e in &o.excitation {
        let a = o.built.augmented.iter().find(|a| a.kind == AugmentKind::Rotation && a.imu == e.imu).unwrap();
        let (x, sd) = (o.result.x.last().unwrap(), o.result.sd.last().unwrap());
        let axis = Vec3::from(e.weakest_axis_imu);
        let along = axis.dot(&Vec3::new(x[a.state], x[a.state + 1], x[a.state + 2])).to_degrees();
        if e.imu == "imu_link_1" {
            // The weakest direction is joint 1's axis expressed in the IMU frame.
            let f = model.frames.iter().position(|f| f.name == "imu_link_1").unwrap();
            let kinefuse_model::JointModel::Revolute { axis: a1, .. } = &model.joints[model.frames[f].parent_joint]
            else {
                panic!("joint 1 is revolute")
            };
            let joint_axis = model.frames[f].placement.rotation.transpose() * a1;
            assert!(axis.dot(&joint_axis).abs() > 0.99, "{e:?} vs joint axis {joint_axis:?}");
            assert!(e.ratio < 0.1 && e.held, "{e:?}");
            assert!(along.abs() < 0.01, "held component moved to {along:.4}°");
        } else {
            assert!(e.ratio > 0.1 && !e.held, "{e:?}");
            for c in 0..3 {
                assert!(x[a.state + c].to_degrees().abs() < 0.3, "{}: {:?}", e.imu, &x[a.state..a.state + 3]);
                assert!(
                    sd[a.state + c].to_degrees() < 1.0,
                    "{}: not estimated, σ {:?}",
                    e.imu,
                    &sd[a.state..a.state + 3]
                );
            }
        }
    }
    // Off by default: nothing checked, nothing held.
    let reg_off = "[registration]\nestimate = true\nsigma0-deg = 3";
    let off = estimate(
        &config(&dir, "off.toml", Vec3::from(G_LEVEL), &init, reg_off),
        &EstimateOptions::default(),
        &mut |_, _| {},
    )
    .unwrap();
    assert!(off.excitation.is_empty());
}
