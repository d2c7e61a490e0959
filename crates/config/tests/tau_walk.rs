//! `[filter] tau-walk` (`step` by default, the paper's held τ; `continuous` passed on to the filter; an
//! unknown value an error naming the key) and `[filter] tolerance-sigma`.
#![allow(clippy::unwrap_used)]

use kinefuse_estimator::{FilterOptions, TauWalk};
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

/// The filter options built from the config with `filter_extra` in `[filter]`, or the error's text.
fn options(filter_extra: &str) -> Result<FilterOptions, String> {
    let c = kinefuse_config::parse(&cfg(filter_extra), Path::new("x.toml")).map_err(|e| e.to_string())?;
    Ok(kinefuse_config::build(&c, None).map_err(|e| e.to_string())?.setup.options)
}

fn walk(filter_extra: &str) -> Result<TauWalk, String> {
    options(filter_extra).map(|o| o.tau_walk)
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

/// `[filter] tolerance-sigma` (same section): 0 by default, passed on, a negative value an error naming it.
#[test]
fn tolerance_sigma_is_passed_on_and_checked() {
    let build = |extra: &str| options(extra).map(|o| o.tolerance_sigma);
    assert_eq!(build("").unwrap(), 0.0);
    assert_eq!(build("tolerance-sigma = 3.0").unwrap(), 3.0);
    let e = build("tolerance-sigma = -1.0").unwrap_err();
    assert!(e.contains("[filter] tolerance-sigma"), "{e}");
}
