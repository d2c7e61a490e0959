//! `[model] osim = "…"`: an OpenSim model read directly, instead of `urdf`; exactly one of the two.
#![allow(clippy::unwrap_used)]

use kinefuse_test_support as common;

use std::path::Path;

use kinefuse_model::{Data, Vec3, forward_kinematics, frame_placement};

fn cfg(model: &str, q0: &str, imu: &str) -> String {
    format!(
        r#"[model]
{model}
[filter]
dt-s = 0.01
[initial]
q-rad = {q0}
p0 = {{ q = 1.0, qd = 1.0, tau = 1.0 }}
[[imu]]
name = "{imu}"
gyro-covariance = 1e-4
accel-covariance = 1e-2
"#
    )
}

fn osim_line() -> String {
    format!("osim = \"{}\"", common::data("tcma/models/osim/pendulum_registered.osim").display())
}

fn urdf_line() -> String {
    format!("urdf = \"{}\"", common::data("tcma/models/pendulum.urdf").display())
}

#[test]
fn an_osim_model_is_read_with_its_gravity() {
    let c = kinefuse_config::parse(&cfg(&osim_line(), "[0.0, 0.0, 0.1]", "upper_imu"), Path::new("x.toml")).unwrap();
    let b = kinefuse_config::build(&c, None).unwrap();
    assert_eq!(b.joint_names, ["q1", "q2", "q3"]);
    assert_eq!(b.setup.model.gravity, Vec3::new(0.0, -9.81, 0.0));
    // gravity-mps2 still overrides.
    let model = format!("{}\ngravity-mps2 = [0.0, -9.8, 0.0]", osim_line());
    let c = kinefuse_config::parse(&cfg(&model, "[0.0, 0.0, 0.1]", "upper_imu"), Path::new("x.toml")).unwrap();
    assert_eq!(kinefuse_config::build(&c, None).unwrap().setup.model.gravity, Vec3::new(0.0, -9.8, 0.0));
}

#[test]
fn left_out_osim_coordinates_are_locked_at_their_default() {
    // q3's default_value in the .osim is 0.08618436.
    let model = format!("{}\njoints = [\"q1\", \"q2\"]", osim_line());
    let c = kinefuse_config::parse(&cfg(&model, "[0.0, 0.0]", "lower_imu"), Path::new("x.toml")).unwrap();
    let m = kinefuse_config::build(&c, None).unwrap().setup.model;
    let model = format!(
        "{}\ngravity-mps2 = [0.0, -9.81, 0.0]\njoints = [\"q1\", \"q2\"]\nlocked = {{ q3 = 0.08618436 }}",
        urdf_line()
    );
    let c = kinefuse_config::parse(&cfg(&model, "[0.0, 0.0]", "imu_lower"), Path::new("x.toml")).unwrap();
    let u = kinefuse_config::build(&c, None).unwrap().setup.model;
    let (mut dm, mut du) = (Data::new(&m), Data::new(&u));
    forward_kinematics(&m, &mut dm, &[0.3, -0.2]).unwrap();
    forward_kinematics(&u, &mut du, &[0.3, -0.2]).unwrap();
    let pm = frame_placement(&m, &dm, m.frame_id("lower_imu").unwrap()).unwrap();
    let pu = frame_placement(&u, &du, u.frame_id("imu_lower").unwrap()).unwrap();
    assert!((pm.translation - pu.translation).amax() < 1e-12 && (pm.rotation - pu.rotation).amax() < 1e-12);
}

#[test]
fn exactly_one_model_file() {
    let both = format!("{}\n{}", urdf_line(), osim_line());
    let c = kinefuse_config::parse(&cfg(&both, "[0.0, 0.0, 0.1]", "imu_upper"), Path::new("x.toml")).unwrap();
    let e = kinefuse_config::build(&c, None).unwrap_err().to_string();
    assert!(e.contains("exactly one of `urdf` and `osim`"), "{e}");
    let c = kinefuse_config::parse(&cfg("gravity-mps2 = [0.0, -9.81, 0.0]", "[0.0]", "imu_upper"), Path::new("x.toml"))
        .unwrap();
    let e = kinefuse_config::build(&c, None).unwrap_err().to_string();
    assert!(e.contains("[model]: give the model file"), "{e}");
    // A bad .osim names the key and the element.
    let dir = std::env::temp_dir().join(format!("kinefuse-osim-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.osim");
    let text = std::fs::read_to_string(common::data("tcma/models/osim/pendulum_registered.osim")).unwrap();
    std::fs::write(
        &bad,
        text.replace("<PinJoint name=\"j2\">", "<PlanarJoint name=\"j2\">")
            .replace("</PinJoint>\n\t\t\t\t<PinJoint name=\"j3\">", "</PlanarJoint>\n\t\t\t\t<PinJoint name=\"j3\">"),
    )
    .unwrap();
    let model = format!("osim = \"{}\"", bad.display());
    let c = kinefuse_config::parse(&cfg(&model, "[0.0, 0.0, 0.1]", "upper_imu"), Path::new("x.toml")).unwrap();
    let e = kinefuse_config::build(&c, None).unwrap_err().to_string();
    std::fs::remove_dir_all(&dir).ok();
    assert!(e.contains("[model] osim = ") && e.contains("PlanarJoint 'j2' (line "), "{e}");
}
