//! The 38-DoF OpenSim human (`data/human_opensim`, 17 IMUs, exact ground truth from OpenSim) through the
//! shipped config `config/human/human38-imu.toml`, IMU signals only, over the first seconds of the trial
//! (debug build, CI time). Bounds of issue #13 for the filter: every rotational coordinate except the yaw
//! gauge `pelvis_rotation` ≤ 1.0° RMSD, every joint torque outside the pelvis ≤ 1.0 N m, the three pelvis
//! residual forces ≤ 15 N (2 % of the body weight). The pelvis translations are gauges with IMUs alone:
//! they are reported, not bounded.
#![allow(clippy::unwrap_used)]

mod common;

use common::repo;
use kinefuse_batch::run::{EstimateOptions, estimate};
use kinefuse_epochs::Window;
use kinefuse_estimator::StepStatus;

const SECONDS: f64 = 2.0;

#[test]
fn human38_imu_only_meets_the_accuracy_bounds_over_the_first_seconds() {
    let opts = EstimateOptions { window: Window { start_s: None, end_s: Some(SECONDS) }, ..EstimateOptions::default() };
    let o = estimate(&repo("config/human/human38-imu.toml"), &opts, &mut |_, _| {}).unwrap();
    assert_eq!(o.built.setup.nv(), 38);
    for rep in &o.result.reports {
        assert!(!rep.status.has(StepStatus::UPDATE_SKIPPED), "update skipped at t = {} s", rep.t_s);
    }
    let steps = o.result.t_s.len();
    assert!(steps as f64 >= SECONDS * 100.0 - 1.0, "{steps} steps for {SECONDS} s at 100 Hz");
    let m = o.rmsd.as_ref().unwrap();
    let model = &o.built.setup.model;
    let mut failures = vec![];
    for (k, name) in model.velocity_names().iter().enumerate() {
        let (q, tau) = (m.q_deg[k].unwrap(), m.tau_nm[k].unwrap());
        println!(
            "{name:22} q {q:7.3} {}  tau {tau:7.3} {}",
            if k < 3 { "m  " } else { "deg" },
            if k < 3 { "N" } else { "N m" }
        );
        let translation = name.starts_with("pelvis_t") && name.len() == 9;
        let pelvis = name.starts_with("pelvis_");
        if !translation && name != "pelvis_rotation" && q > 1.0 {
            failures.push(format!("{name}: q RMSD {q:.3}° > 1.0°"));
        }
        if translation && tau > 15.0 {
            failures.push(format!("{name}: residual force RMSD {tau:.2} N > 15 N"));
        }
        if !pelvis && tau > 1.0 {
            failures.push(format!("{name}: torque RMSD {tau:.3} N m > 1.0 N m"));
        }
    }
    assert!(failures.is_empty(), "human38 IMU-only over {SECONDS} s:\n{}", failures.join("\n"));
}
