//! The 38-coordinate OpenSim human (17 IMUs, floating pelvis, read from its `.osim`; and with its 51 markers)
//! through the real processes (replay → estimator → recorder, started by `kinefuse run`) in lossless mode:
//! the recorded estimates of all 38 coordinates equal `kinefuse estimate` on the same config bit for bit.
//! The first second of the trial keeps it short (`[filter] end-s`); the real-time runs and their timing are
//! in docs/performance.md (`config/pipeline/human38-replay.toml`, `human38-markers-replay.toml`).

use crate::common;
use common::{PipelineToml, absolute_data_paths, assert_tables_bitwise_equal, kinefuse, prefix, repo, temp_dir};
use kinefuse_test_support::paths::toml_path;

use std::path::{Path, PathBuf};

/// `config/human/<name>.toml` with absolute data paths, filtering the first second.
fn write_estimator_config(dir: &Path, name: &str) -> PathBuf {
    let base = std::fs::read_to_string(repo().join(format!("config/human/{name}.toml"))).unwrap();
    assert!(base.contains("\"../../data/") && base.contains("\n[filter]\n"), "the human config's layout changed");
    let text = absolute_data_paths(&base).replace("\n[filter]\n", "\n[filter]\nend-s = 1.0\n");
    let p = dir.join(format!("{name}-1s.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn lossless_human_replay_equals_offline_estimate_for_all_38_coordinates() {
    replay_equals_offline("human38-imu", false);
}

/// The same with the 51 markers streamed beside the IMUs (the config lists their names: a live stream does
/// not carry the TRC header).
#[test]
fn lossless_human_replay_with_markers_equals_offline_estimate() {
    replay_equals_offline("human38-imu-markers", true);
}

fn replay_equals_offline(config: &str, markers: bool) {
    let r = repo();
    let dir = temp_dir(config);
    let est = write_estimator_config(&dir, config);
    let offline_dir = dir.join("offline");
    let out = kinefuse(&dir).args(["estimate", "--config"]).arg(&est).arg("--out").arg(&offline_dir).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let offline = kinefuse_io::read_csv_table(&offline_dir.join("states.csv")).unwrap();
    assert_eq!(offline.names.iter().filter(|c| c.starts_with("q_")).count(), 38);

    let mut pipeline = PipelineToml::lossless(&prefix(config)).replay("imu", &r.join("data/human_opensim/imu.csv"), 2);
    if markers {
        pipeline = pipeline.replay("mocap", &r.join("data/human_opensim/markers.trc"), 2);
    }
    let pipeline = pipeline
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
    if markers {
        assert!(summary["topics"]["mocap"]["count"].as_u64().unwrap() >= 100, "{summary}");
    }
}
