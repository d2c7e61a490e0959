//! `[model] joints` selects the estimated joints; the others are locked at `[model] locked` (default 0).
#![allow(clippy::unwrap_used)]

use kinefuse_test_support as common;

use std::path::Path;

fn cfg(model_extra: &str) -> String {
    let model = common::models::pendulum_model_section(model_extra);
    format!(
        r#"{model}[filter]
dt-s = 0.01
[initial]
q-rad = [0.0, 0.0]
p0 = {{ q = 1.0, qd = 1.0, tau = 1.0 }}
[[imu]]
name = "imu_upper"
gyro-covariance = 1e-4
accel-covariance = 1e-2
"#
    )
}

#[test]
fn a_subset_of_joints_is_estimated_and_the_rest_locked() {
    let c =
        kinefuse_config::parse(&cfg("joints = [\"q1\", \"q2\"]\nlocked = { q3 = 0.08618436 }"), Path::new("x.toml"))
            .unwrap();
    let b = kinefuse_config::build(&c, None).unwrap();
    assert_eq!(b.joint_names, ["q1", "q2"]);
    assert_eq!(b.setup.nv(), 2);
    assert_eq!(b.initial.x0.len(), 6);
    // The lower body's frames are still there, now riding on joint q2.
    let m = &b.setup.model;
    let imu = m.frame_id("imu_lower").unwrap();
    assert_eq!(m.frames[imu].parent_joint, m.joint_id("q2").unwrap());
}

#[test]
fn unknown_or_misplaced_joint_names_are_errors() {
    let c = kinefuse_config::parse(&cfg("joints = [\"q1\", \"q4\"]"), Path::new("x.toml")).unwrap();
    let e = kinefuse_config::build(&c, None).unwrap_err().to_string();
    assert!(e.contains("'q4'") && e.contains("q1, q2, q3"), "{e}");
    let c =
        kinefuse_config::parse(&cfg("joints = [\"q1\", \"q2\"]\nlocked = { q2 = 0.1 }"), Path::new("x.toml")).unwrap();
    let e = kinefuse_config::build(&c, None).unwrap_err().to_string();
    assert!(e.contains("locked") && e.contains("'q2'"), "{e}");
}
