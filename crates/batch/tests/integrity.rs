//! Issue #6.4 on a real recording: the bundled TCMA pendulum trial 1 (IMU + markers) with injected faults —
//! two markers swapped for 2 s, a ghost marker 8 cm off for 0.5 s, and a corrupted 60 ms IMU burst (gyro
//! reads 4 rad/s of nonsense, the accelerometer zero). Without gating the faults cost accuracy; with
//! `[integrity] gate = { marker = 0.9999, imu = 0.999999999999999 }` every joint's RMSD stays within 10 % of the clean run, the bad
//! blocks are counted, and no state is NaN.
#![allow(clippy::unwrap_used)]

mod common;

use common::{TempDir, data, data_dir, repo};
use kinefuse_batch::inputs::Overrides;
use kinefuse_batch::run::{EstimateOptions, Outcome, estimate};
use kinefuse_estimator::StepStatus;

const GATE: &str = "
[integrity]
gate = { marker = 0.9999, imu-distance = 60.0 }
";

fn config(dir: &TempDir, name: &str, extra: &str) -> std::path::PathBuf {
    let base = std::fs::read_to_string(repo("config/pipeline/pendulum-estimator.toml")).unwrap();
    // Make the bundled data paths absolute (the copy lives in a temporary folder).
    let text = base.replace("\"../../data/", &format!("\"{}/", data_dir().display())) + extra;
    dir.write(name, &text)
}

fn corrupt(dir: &TempDir) -> (std::path::PathBuf, std::path::PathBuf) {
    let trial = data("tcma/trials/pendulum_T1");
    let mut markers = kinefuse_io::read_trc(&trial.join("markers.trc")).unwrap();
    let name = |n: &str| markers.marker_names.iter().position(|m| m == n).unwrap();
    let (a, b, ghost) = (name("MiddleO"), name("LowerO"), name("UpperX"));
    for (i, t) in markers.time_s.clone().iter().enumerate() {
        let p = &mut markers.positions_m[i];
        if (2.0..4.0).contains(t) {
            p.swap(a, b);
        }
        if (5.0..5.5).contains(t) {
            p[ghost][0] += 0.08;
        }
    }
    let trc = dir.join("markers_faulty.trc");
    kinefuse_io::write_trc(&trc, &markers).unwrap();
    let mut imu = kinefuse_io::read_imu_csv(&trial.join("imu.csv")).unwrap();
    let k = imu.names().iter().position(|n| *n == "imu_middle").unwrap();
    for (i, t) in imu.time_s.clone().iter().enumerate() {
        if (6.0..6.06).contains(t) {
            let s = if i % 2 == 0 { 1.0 } else { -1.0 };
            imu.imus[k].gyro_radps[i] = [4.0 * s, -3.0 * s, 2.5];
            imu.imus[k].accel_mps2[i] = [0.0, 0.0, 0.0];
        }
    }
    let csv = dir.join("imu_faulty.csv");
    kinefuse_io::write_imu_csv(&csv, &imu).unwrap();
    (csv, trc)
}

fn run(config: &std::path::Path, inputs: Option<&(std::path::PathBuf, std::path::PathBuf)>) -> Outcome {
    let mut opts = EstimateOptions::default();
    if let Some((imu, trc)) = inputs {
        opts.overrides = Overrides { imu: Some(imu.clone()), markers: Some(trc.clone()), ..Overrides::default() };
    }
    estimate(config, &opts, &mut |_, _| {}).unwrap()
}

fn q_rmsd(o: &Outcome) -> Vec<f64> {
    o.rmsd.as_ref().unwrap().q_deg.iter().map(|v| v.unwrap()).collect()
}

#[test]
fn gating_rejects_swapped_and_ghost_markers_and_a_corrupted_imu_burst() {
    let dir = TempDir::new("integrity");
    let faulty = corrupt(&dir);
    let plain = config(&dir, "plain.toml", "");
    let gated = config(&dir, "gated.toml", GATE);
    let clean = q_rmsd(&run(&plain, None));
    let clean_gated = run(&gated, None);
    let bad = q_rmsd(&run(&plain, Some(&faulty)));
    let o = run(&gated, Some(&faulty));
    let fixed = q_rmsd(&o);
    let rejected: usize = o.result.reports.iter().map(|r| r.rejected).sum();
    let clean_rejected: usize = clean_gated.result.reports.iter().map(|r| r.rejected).sum();
    println!(
        "q RMSD clean {clean:.3?}°, clean gated {:.3?}° ({clean_rejected} blocks rejected), faulty {bad:.3?}°, \
         faulty gated {fixed:.3?}° ({rejected} blocks rejected)",
        q_rmsd(&clean_gated)
    );
    assert!(o.result.x.iter().all(|x| x.iter().all(|v| v.is_finite())));
    assert!(bad.iter().zip(&clean).any(|(b, c)| *b > 1.2 * c), "the injected faults must matter");
    for j in 0..3 {
        assert!(fixed[j] <= 1.1 * clean[j], "joint {j}: {}° with gating vs {}° clean", fixed[j], clean[j]);
    }
    // The swap (2 s × 128 Hz × 2 markers), the ghost and the burst are caught; a clean run rejects few.
    assert!(rejected > 500, "{rejected} blocks rejected");
    assert!(clean_rejected < rejected / 5, "{clean_rejected} blocks rejected on clean data");
    assert!(o.result.reports.iter().any(|r| r.status.has(StepStatus::GATED)));
}
