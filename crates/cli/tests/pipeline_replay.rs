//! The real processes (replay → estimator → recorder, started by `kinefuse run`) on the bundled TCMA
//! pendulum trial in lossless mode: the recorded estimates equal `kinefuse estimate` on the same data bit
//! for bit, and no sample is lost. A second subscriber (`kinefuse echo`) attached mid-run changes nothing.
//!
//! `kinefuse run` starts every service as `kinefuse service <name>` here (KINEFUSE_BIN_DIR points at an
//! empty folder), so the processes are exactly the binary cargo built for this test.
#![allow(clippy::unwrap_used)]

mod common;
use common::{assert_tables_bitwise_equal, kinefuse, repo, temp_dir};

use std::path::{Path, PathBuf};

fn write_pipeline(dir: &Path, prefix: &str, consumers: usize) -> PathBuf {
    let r = repo();
    let text = format!(
        r#"prefix = "{prefix}"
mode = "lossless"
[imu]
source = "replay"
file = "{imu}"
wait-for-subscribers = {consumers}
[mocap]
source = "replay"
file = "{trc}"
wait-for-subscribers = {consumers}
[estimator]
config = "{est}"
[recorder]
out = "{out}"
"#,
        imu = r.join("data/tcma/trials/pendulum_T1/imu.csv").display(),
        trc = r.join("data/tcma/trials/pendulum_T1/markers.trc").display(),
        est = r.join("config/pipeline/pendulum-estimator.toml").display(),
        out = dir.join("rec").display(),
    );
    let p = dir.join("pipeline.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn offline_states(dir: &Path) -> kinefuse_io::Table {
    let opts = kinefuse_batch::run::EstimateOptions::default();
    let cfg = repo().join("config/pipeline/pendulum-estimator.toml");
    let o = kinefuse_batch::run::estimate(&cfg, &opts, &mut |_, _| {}).unwrap();
    kinefuse_batch::output::write(&dir.join("offline"), &o).unwrap();
    kinefuse_io::read_csv_table(&dir.join("offline/states.csv")).unwrap()
}

#[test]
fn lossless_replay_equals_offline_estimate_and_loses_nothing() {
    let dir = temp_dir("replay");
    let prefix = format!("kinefuse/test-e2e-{}", std::process::id());
    let pipeline = write_pipeline(&dir, &prefix, 2);
    let out = dir.join("rec");
    let status = kinefuse(&dir).args(["run", "-q"]).arg(&pipeline).arg("--out").arg(&out).status().unwrap();
    assert!(status.success(), "kinefuse run failed: {status}");
    let live = kinefuse_io::read_csv_table(&out.join("states.csv")).unwrap();
    assert_tables_bitwise_equal(&live, &offline_states(&dir));
    // Nothing lost: the recorder saw every sample, without sequence gaps.
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("recorder.json")).unwrap()).unwrap();
    let imu = kinefuse_io::read_imu_csv(&repo().join("data/tcma/trials/pendulum_T1/imu.csv")).unwrap();
    let trc = kinefuse_io::read_trc(&repo().join("data/tcma/trials/pendulum_T1/markers.trc")).unwrap();
    let expect = [
        ("imu", (imu.n_samples() * imu.imus.len()) as u64),
        ("mocap", trc.n_frames() as u64),
        ("estimate", live.n_rows() as u64),
    ];
    for (topic, n) in expect {
        let t = &rec["topics"][topic];
        assert_eq!(t["count"].as_u64(), Some(n), "{topic}: {t}");
        assert_eq!(t["gaps"]["missing"].as_u64(), Some(0), "{topic}: {t}");
        assert_eq!(t["last_sequence"].as_u64(), Some(n - 1), "{topic}: {t}");
    }
    assert_eq!(rec["ended_by"].as_str(), Some("end-of-stream"));
}

#[test]
fn a_second_subscriber_attached_mid_run_changes_nothing() {
    let dir = temp_dir("echo");
    let prefix = format!("kinefuse/test-echo-{}", std::process::id());
    // Paced at 4x real time so the echo attaches while estimates are flowing.
    let pipeline = write_pipeline(&dir, &prefix, 2);
    let text = std::fs::read_to_string(&pipeline)
        .unwrap()
        .replace("wait-for-subscribers = 2\n[mocap]", "wait-for-subscribers = 2\ntiming = { speed = 4.0 }\n[mocap]");
    let text = text.replacen(
        "wait-for-subscribers = 2\n[estimator]",
        "wait-for-subscribers = 2\ntiming = { speed = 4.0 }\n[estimator]",
        1,
    );
    std::fs::write(&pipeline, text).unwrap();
    let out = dir.join("rec");
    let mut run = kinefuse(&dir).args(["run", "-q"]).arg(&pipeline).arg("--out").arg(&out).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_millis(700));
    let topics = kinefuse(&dir).args(["topics", "--pipeline"]).arg(&pipeline).output().unwrap();
    let listing = String::from_utf8_lossy(&topics.stdout).to_string();
    for t in ["imu", "mocap", "estimate", "events", "notify"] {
        assert!(listing.contains(&format!("{prefix}/{t}")), "`kinefuse topics` misses {t}:\n{listing}");
    }
    let echo = kinefuse(&dir).args(["echo", "estimate", "-n", "20", "--pipeline"]).arg(&pipeline).output().unwrap();
    assert!(run.wait().unwrap().success());
    assert!(echo.status.success(), "echo failed: {}", String::from_utf8_lossy(&echo.stderr));
    let lines = String::from_utf8_lossy(&echo.stdout).lines().filter(|l| !l.trim().is_empty()).count();
    assert!(lines >= 20, "echo printed {lines} lines:\n{}", String::from_utf8_lossy(&echo.stdout));
    let live = kinefuse_io::read_csv_table(&out.join("states.csv")).unwrap();
    assert_tables_bitwise_equal(&live, &offline_states(&dir));
}
