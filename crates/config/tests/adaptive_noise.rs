//! `[adaptive-noise]` torque / velocity: they scale `[process-noise] tau` / `qd`, so a noise that is 0 on
//! every joint is an error naming both sections; a starting value builds, with the flags passed on.
#![allow(clippy::unwrap_used)]

use kinefuse_test_support as common;

use std::path::Path;

fn cfg(process_noise: &str, adaptive: &str) -> String {
    let model = common::models::pendulum_model_section("");
    format!(
        r#"{model}[filter]
dt-s = 0.01
[initial]
q-rad = [0.0, 0.0, 0.0]
p0 = {{ q = 1.0, qd = 1.0, tau = 1.0 }}
[process-noise]
{process_noise}
[adaptive-noise]
sensors = []
{adaptive}
[[imu]]
name = "imu_upper"
gyro-covariance = 1e-4
accel-covariance = 1e-2
"#
    )
}

fn build(process_noise: &str, adaptive: &str) -> Result<kinefuse_config::Built, String> {
    let c = kinefuse_config::parse(&cfg(process_noise, adaptive), Path::new("x.toml")).unwrap();
    kinefuse_config::build(&c, None).map_err(|e| e.to_string())
}

#[test]
fn adapting_a_process_noise_that_is_zero_everywhere_is_an_error() {
    let e = build("tau = 1e-3\nqd = 0.0", "velocity = true").unwrap_err();
    assert!(e.contains("[adaptive-noise] velocity") && e.contains("[process-noise] qd"), "{e}");
    let e = build("tau = [0.0, 0.0, 0.0]", "torque = true").unwrap_err();
    assert!(e.contains("[adaptive-noise] torque") && e.contains("[process-noise] tau"), "{e}");
}

#[test]
fn velocity_adaptation_with_a_starting_value_builds() {
    let b = build("tau = 1e-3\nqd = [1e-6, 0.0, 1e-6]", "velocity = true").unwrap();
    let a = b.setup.options.adaptive_noise.clone().unwrap();
    assert!(a.velocity && !a.torque && a.adapts_process());
    assert_eq!(b.setup.options.process_noise[3 + 1], 0.0);
}
