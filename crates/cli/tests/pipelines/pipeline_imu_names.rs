//! A misspelt IMU name between the acquisition side and the estimator config is not silent: the live
//! estimator warns about the samples it ignores and about the configured IMU that sends nothing (found by
//! the tutorial: with a live `[imu]` table naming `imu_uper`, the filter ran on two IMUs, 128° off).

use crate::common;
use common::{PipelineToml, kinefuse, pendulum_estimator, prefix, repo, temp_dir};

#[test]
fn a_misspelt_imu_name_is_reported_by_the_live_estimator() {
    let r = repo();
    let dir = temp_dir("imu-names");
    let imu = std::fs::read_to_string(r.join("data/tcma/trials/pendulum_T1/imu.csv")).unwrap();
    let (head, rest) = imu.split_once('\n').unwrap();
    std::fs::write(dir.join("imu.csv"), format!("{}\n{rest}", head.replace("imu_upper_", "imu_uper_"))).unwrap();
    let pipeline = PipelineToml::lossless(&prefix("imu-names"))
        .replay("imu", &dir.join("imu.csv"), 2)
        .estimator(&pendulum_estimator())
        .recorder(&dir.join("rec"))
        .write(&dir);
    let out = kinefuse(&dir).args(["run"]).arg(&pipeline).arg("--out").arg(dir.join("rec")).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains(
            "warning: samples of IMU 'imu_uper' are ignored: the estimator config has no [[imu]] of that name"
        ),
        "{err}"
    );
    assert!(err.contains("warning: no samples from the configured IMU(s) imu_upper"), "{err}");
    assert_eq!(err.matches("samples of IMU 'imu_uper' are ignored").count(), 1, "warned more than once");
}
