//! `kinefuse check`: exit status 0 and a summary line for a shipped config, non-zero with the finding for a
//! broken data file given on the command line.
#![allow(clippy::unwrap_used)]

use std::process::{Command, Output};

use kinefuse_test_support::repo_root as repo;

fn check(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_kinefuse")).current_dir(repo()).arg("check").args(args).output().unwrap()
}

#[test]
fn a_shipped_config_passes() {
    let out = check(&["config/tcma/pendulum-imu-markers.toml"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.starts_with("checking config/tcma/pendulum-imu-markers.toml\n"), "{stdout}");
    assert!(stdout.contains("  imu      data/tcma/trials/pendulum_T1/imu.csv (3 IMUs, 1024 samples)"), "{stdout}");
    let last = stdout.lines().last().unwrap();
    assert_eq!(last, "summary: config/tcma/pendulum-imu-markers.toml: 0 errors, 0 warnings, 0 notes (ready)");
}

#[test]
fn a_pipeline_config_is_checked_through_its_estimator_config() {
    let out = check(&["config/pipeline/kuka-encoders-replay.toml", "-q"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.lines().last().unwrap().contains("0 errors"), "{stdout}");
}

#[test]
fn an_accelerometer_in_g_fails_with_the_finding() {
    let dir = std::env::temp_dir().join(format!("kinefuse-cli-check-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut t = kinefuse_io::read_csv_table(&repo().join("data/tcma/trials/pendulum_T1/imu.csv")).unwrap();
    for (name, col) in t.names.iter().zip(t.columns.iter_mut()) {
        if name.ends_with("_ax") || name.ends_with("_ay") || name.ends_with("_az") {
            col.iter_mut().for_each(|v| *v /= 9.80665);
        }
    }
    let imu = dir.join("imu_g.csv");
    kinefuse_io::write_csv_table(&imu, &t).unwrap();
    let out = check(&["config/tcma/pendulum-imu.toml", imu.to_str().unwrap(), "--quiet"]);
    let _ = std::fs::remove_dir_all(&dir);
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert_eq!(out.status.code(), Some(1), "{stdout}\n{stderr}");
    assert!(stdout.contains("error[accel-units]") && stdout.contains("the readings are in g"), "{stdout}");
    assert!(stdout.contains("    in the estimates: ") && stdout.contains("    fix: "), "{stdout}");
    assert!(stdout.lines().last().unwrap().starts_with("summary: config/tcma/pendulum-imu.toml: 1 error,"), "{stdout}");
    assert!(stderr.contains("kinefuse check: 1 error in") && !stderr.contains("panicked"), "{stderr}");
}
