//! `[initial.static]` live: the real processes (replay → estimator → recorder, started by `kinefuse run`) on
//! the bundled TCMA pendulum trial (at rest from ~0.007 s to ~2.4 s) in lossless mode, with the pipeline's
//! estimator config plus `[initial.static]` and `[base-tilt]` (augmented states live). The live estimator
//! buffers until the static window is decided,
//! solves q0 from it and runs through the held epochs: the recorded estimates equal `kinefuse estimate` on
//! the same data bit for bit, and the offline summary reports the static initialisation. The same holds for
//! `[initial.motion]` (q0 from the first second of motion, the live estimator holding that second back).

use crate::common;
use common::{
    PipelineToml, absolute_data_paths, assert_tables_bitwise_equal, kinefuse, pendulum_estimator, pendulum_trial,
    prefix, temp_dir,
};

use std::path::{Path, PathBuf};

const STATIC_AND_TILT: &str = "[initial.static]\ngyro-threshold-radps = 0.05\nmin-duration-s = 0.5\n\
                               latest-start-s = 0.5\n[base-tilt]\nsigma0-deg = 2\n";

/// config/pipeline/pendulum-estimator.toml with absolute data paths, plus `extra`.
fn write_estimator_config(dir: &Path, extra: &str) -> PathBuf {
    let base = std::fs::read_to_string(pendulum_estimator()).unwrap();
    assert!(base.contains("\"../../data/"), "the pipeline config's data paths changed");
    let text = format!("{}\n{extra}", absolute_data_paths(&base));
    let p = dir.join("pendulum-static-estimator.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn write_pipeline(dir: &Path, prefix: &str, est: &Path) -> PathBuf {
    PipelineToml::lossless(prefix)
        .replay("imu", &pendulum_trial("imu.csv"), 2)
        .replay("mocap", &pendulum_trial("markers.trc"), 2)
        .estimator(est)
        .recorder(&dir.join("rec"))
        .write(dir)
}

/// `kinefuse run` of the lossless pendulum pipeline with estimator config `est`: the recorded states and the
/// recording folder.
fn run_live(dir: &Path, tag: &str, est: &Path) -> (kinefuse_io::Table, PathBuf) {
    let prefix = prefix(tag);
    let pipeline = write_pipeline(dir, &prefix, est);
    let out = dir.join("rec");
    let status = kinefuse(dir).args(["run", "-q"]).arg(&pipeline).arg("--out").arg(&out).status().unwrap();
    assert!(status.success(), "kinefuse run failed: {status}");
    (kinefuse_io::read_csv_table(&out.join("states.csv")).unwrap(), out)
}

#[test]
fn lossless_replay_with_static_init_equals_offline_estimate() {
    let dir = temp_dir("static-init");
    let est = write_estimator_config(&dir, STATIC_AND_TILT);

    // Offline: the static window is found and used.
    let opts = kinefuse_batch::run::EstimateOptions::default();
    let o = kinefuse_batch::run::estimate(&est, &opts, &mut |_, _| {}).unwrap();
    assert!(o.built.setup.base_tilt.is_some(), "the base-tilt states are part of the run");
    let si = o.static_init.as_ref().expect("offline run used no static window");
    // The whole rest phase from the filter start (0.1 s) is used, not just a minimal window.
    assert!(si.window_s[0] < 0.11 && si.window_s[1] > 2.0, "static window {:?}", si.window_s);
    let configured = kinefuse_config::build(&kinefuse_config::load(&est).unwrap(), None).unwrap().initial.x0;
    assert_ne!(o.x0[..3], configured.as_slice()[..3], "q0 is still the configured one");
    kinefuse_batch::output::write(&dir.join("offline"), &o).unwrap();
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("offline/summary.json")).unwrap()).unwrap();
    assert!(summary["static_init"].is_object(), "summary.json static_init: {}", summary["static_init"]);
    let offline = kinefuse_io::read_csv_table(&dir.join("offline/states.csv")).unwrap();

    let (live, out) = run_live(&dir, "static", &est);
    assert_tables_bitwise_equal(&live, &offline);
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("recorder.json")).unwrap()).unwrap();
    assert_eq!(rec["topics"]["estimate"]["count"].as_u64(), Some(live.n_rows() as u64), "{}", rec["topics"]);
    assert_eq!(rec["topics"]["estimate"]["gaps"]["missing"].as_u64(), Some(0), "{}", rec["topics"]);
}

/// The IMU replay usually ends long before the marker replay has caught up: the live estimator must still
/// wait for the whole window (it used to start on the epochs released by then, a flaky difference).
#[test]
fn lossless_replay_with_moving_start_equals_offline_estimate() {
    let dir = temp_dir("motion-init");
    let est = write_estimator_config(&dir, "[initial.motion]\nwindow-s = 1.0\npasses = 2\n");
    let o = kinefuse_batch::run::estimate(&est, &Default::default(), &mut |_, _| {}).unwrap();
    let mi = o.motion_init.as_ref().expect("offline run used no moving start");
    assert!(mi.steps > 90, "{mi:?}");
    kinefuse_batch::output::write(&dir.join("offline"), &o).unwrap();
    let offline = kinefuse_io::read_csv_table(&dir.join("offline/states.csv")).unwrap();
    let (live, _) = run_live(&dir, "motion", &est);
    assert_tables_bitwise_equal(&live, &offline);
}
