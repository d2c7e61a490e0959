//! `[filter] tau-walk`: `step` by default (the paper's held τ), `continuous` passed on to the filter, and an
//! unknown value is an error naming the key.
#![allow(clippy::unwrap_used)]

use kinefuse_estimator::process_noise::TauWalk;
use kinefuse_test_support as common;

use std::path::Path;

fn cfg(filter_extra: &str) -> String {
    let model = common::models::pendulum_model_section("");
    format!(
        r#"{model}[filter]
dt-s = 0.01
{filter_extra}
[initial]
q-rad = [0.0, 0.0, 0.0]
p0 = {{ q = 1.0, qd = 1.0, tau = 1.0 }}
[process-noise]
tau = 1e-3
[[imu]]
name = "imu_upper"
gyro-covariance = 1e-4
accel-covariance = 1e-2
"#
    )
}

fn walk(filter_extra: &str) -> Result<TauWalk, String> {
    let c = kinefuse_config::parse(&cfg(filter_extra), Path::new("x.toml")).map_err(|e| e.to_string())?;
    let b = kinefuse_config::build(&c, None).map_err(|e| e.to_string())?;
    Ok(b.setup.options.tau_walk)
}

#[test]
fn the_held_walk_is_the_default_and_continuous_is_passed_on() {
    assert_eq!(walk("").unwrap(), TauWalk::Step);
    assert_eq!(walk("tau-walk = \"step\"").unwrap(), TauWalk::Step);
    assert_eq!(walk("tau-walk = \"continuous\"").unwrap(), TauWalk::Continuous);
}

#[test]
fn an_unknown_walk_is_an_error_naming_the_key() {
    let e = walk("tau-walk = \"wiener\"").unwrap_err();
    assert!(e.contains("tau-walk") && e.contains("wiener"), "{e}");
}
