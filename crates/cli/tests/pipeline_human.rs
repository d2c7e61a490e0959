//! The 38-coordinate OpenSim human (17 IMUs, floating pelvis, read from its `.osim`) through the real
//! processes (replay → estimator → recorder, started by `kinefuse run`) in lossless mode: the recorded
//! estimates of all 38 coordinates equal `kinefuse estimate` on the same config bit for bit. The first
//! second of the trial keeps it short (`[filter] end-s`); the real-time run and its timing are in
//! docs/performance.md (`config/pipeline/human38-replay.toml`).
#![allow(clippy::unwrap_used)]

mod common;
use common::{PipelineToml, absolute_data_paths, assert_tables_bitwise_equal, kinefuse, prefix, repo, temp_dir};
use kinefuse_test_support::paths::toml_path;

use std::path::{Path, PathBuf};

/// config/human/human38-imu.toml with absolute data paths, filtering the first second.
fn write_estimator_config(dir: &Path) -> PathBuf {
    let base = std::fs::read_to_string(repo().join("config/human/human38-imu.toml")).unwrap();
    assert!(base.contains("\"../../data/") && base.contains("\n[filter]\n"), "the human config's layout changed");
    let text = absolute_data_paths(&base).replace("\n[filter]\n", "\n[filter]\nend-s = 1.0\n");
    let p = dir.join("human38-imu-1s.toml");
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn lossless_human_replay_equals_offline_estimate_for_all_38_coordinates() {
    let r = repo();
    let dir = temp_dir("human38");
    let est = write_estimator_config(&dir);
    let offline_dir = dir.join("offline");
    let out = kinefuse(&dir).args(["estimate", "--config"]).arg(&est).arg("--out").arg(&offline_dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let offline = kinefuse_io::read_csv_table(&offline_dir.join("states.csv")).unwrap();
    assert_eq!(offline.names.iter().filter(|c| c.starts_with("q_")).count(), 38);

    let pipeline = PipelineToml::lossless(&prefix("human38"))
        .replay("imu", &r.join("data/human_opensim/imu.csv"), 2)
        .estimator(&est)
        .key("truth", format!("[{}]", toml_path(&r.join("data/human_opensim/truth.csv"))))
        .recorder(&dir.join("rec"))
        .write(&dir);
    let rec = dir.join("rec");
    let status = kinefuse(&dir).args(["run", "-q"]).arg(&pipeline).arg("--out").arg(&rec).status().unwrap();
    assert!(status.success(), "kinefuse run failed: {status}");
    let live = kinefuse_io::read_csv_table(&rec.join("states.csv")).unwrap();
    assert_tables_bitwise_equal(&live, &offline);
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rec.join("recorder.json")).unwrap()).unwrap();
    assert_eq!(summary["estimates"]["count"].as_u64(), Some(live.n_rows() as u64), "{summary}");
    assert!(summary["estimates"]["compute"]["p99_us"].as_f64().unwrap() > 0.0, "{summary}");
}
