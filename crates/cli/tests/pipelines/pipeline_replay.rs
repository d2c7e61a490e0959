//! The real processes (replay → estimator → recorder, started by `kinefuse run`) on the bundled TCMA
//! pendulum trial in lossless mode: the recorded estimates equal `kinefuse estimate` on the same data bit
//! for bit, and no sample is lost; the Foxglove topics of the log carry the model's forward kinematics of
//! every recorded estimate. A second subscriber (`kinefuse echo`) attached mid-run changes nothing.
//!
//! `kinefuse run` starts every service as `kinefuse service <name>` here (KINEFUSE_BIN_DIR points at an
//! empty folder), so the processes are exactly the binary cargo built for this test.

use crate::common;
use common::{
    PipelineToml, assert_tables_bitwise_equal, kinefuse, pendulum_estimator, pendulum_trial, prefix, repo, temp_dir,
};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use kinefuse_model::{Data, Mat3, Se3, Vec3, forward_kinematics, frame_placement};
use kinefuse_test_support::rotation::quaternion_matrix;
use serde_json::Value;

fn write_pipeline(dir: &Path, prefix: &str, consumers: usize) -> PathBuf {
    PipelineToml::lossless(prefix)
        .replay("imu", &pendulum_trial("imu.csv"), consumers)
        .replay("mocap", &pendulum_trial("markers.trc"), consumers)
        .estimator(&pendulum_estimator())
        .recorder(&dir.join("rec"))
        .write(dir)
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
    let prefix = prefix("e2e");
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
    assert_foxglove_is_the_forward_kinematics(&out, &live);
}

/// Rotation matrix of a unit quaternion `{x, y, z, w}`.
fn rotation(q: &Value) -> Mat3 {
    let [x, y, z, w] = ["x", "y", "z", "w"].map(|k| q[k].as_f64().unwrap());
    Mat3::from_row_slice(&quaternion_matrix(x, y, z, w))
}

/// `world_M_child` per child frame of a `foxglove.FrameTransforms` message, chained up to `world`.
fn world_poses(msg: &Value) -> BTreeMap<String, Se3> {
    let mut local = BTreeMap::new();
    for t in msg["transforms"].as_array().unwrap() {
        let p = &t["translation"];
        let v = Vec3::new(p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["z"].as_f64().unwrap());
        let parent = t["parent_frame_id"].as_str().unwrap().to_string();
        local
            .insert(t["child_frame_id"].as_str().unwrap().to_string(), (parent, Se3::new(rotation(&t["rotation"]), v)));
    }
    let chain = |child: &String| {
        let (mut parent, mut m): (String, Se3) = local[child].clone();
        while parent != "world" {
            let (pp, pm) = &local[&parent];
            m = pm.compose(&m);
            parent = pp.clone();
        }
        m
    };
    local.keys().map(|c| (c.clone(), chain(c))).collect()
}

/// `/tf` and `/joint_states` of the log: one message per estimate, the poses of every model frame equal
/// forward kinematics of the estimate's q (from `states.csv`), the joint values are the estimate's.
fn assert_foxglove_is_the_forward_kinematics(out: &Path, states: &kinefuse_io::Table) {
    let bytes = std::fs::read(out.join("pipeline.mcap")).unwrap();
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    for (t, name) in [("/tf", "foxglove.FrameTransforms"), ("/joint_states", "foxglove.JointStates")] {
        let c = summary.channels.values().find(|c| c.topic == t).unwrap_or_else(|| panic!("no channel {t}"));
        let s = c.schema.as_ref().unwrap();
        assert_eq!((s.name.as_str(), s.encoding.as_str(), c.message_encoding.as_str()), (name, "jsonschema", "json"));
    }
    let mut by_topic: BTreeMap<String, Vec<Value>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic.starts_with('/') {
            by_topic.entry(m.channel.topic.clone()).or_default().push(serde_json::from_slice(&m.data).unwrap());
        }
    }
    let cfg = kinefuse_config::load(repo().join("config/pipeline/pendulum-estimator.toml")).unwrap();
    let built = kinefuse_config::build(&cfg, None).unwrap();
    let model = &built.setup.model;
    let mut data = Data::new(model);
    let q_cols: Vec<&[f64]> = built.joint_names.iter().map(|j| states.column(&format!("q_{j}")).unwrap()).collect();
    let time = states.column("time_s").unwrap();
    assert_eq!(by_topic["/tf"].len(), states.n_rows(), "one /tf message per estimate");
    assert_eq!(by_topic["/joint_states"].len(), states.n_rows());
    for (k, (tf, js)) in by_topic["/tf"].iter().zip(&by_topic["/joint_states"]).enumerate() {
        let q: Vec<f64> = q_cols.iter().map(|c| c[k]).collect();
        let stamp = &tf["transforms"][0]["timestamp"];
        let t_ns = stamp["sec"].as_u64().unwrap() * 1_000_000_000 + stamp["nsec"].as_u64().unwrap();
        assert_eq!(t_ns, (time[k] * 1e9).round() as u64, "estimate {k}");
        let names: Vec<&str> = js["joints"].as_array().unwrap().iter().map(|j| j["name"].as_str().unwrap()).collect();
        assert_eq!(names, built.joint_names);
        let positions: Vec<f64> =
            js["joints"].as_array().unwrap().iter().map(|j| j["position"].as_f64().unwrap()).collect();
        assert_eq!(positions, q, "estimate {k}");
        forward_kinematics(model, &mut data, &q).unwrap();
        let world = world_poses(tf);
        assert_eq!(world.len(), model.frames.len());
        for (f, frame) in model.frames.iter().enumerate() {
            let want = frame_placement(model, &data, f).unwrap();
            let got = &world[&frame.name];
            let d = (got.rotation - want.rotation).amax().max((got.translation - want.translation).amax());
            assert!(d < 1e-9, "estimate {k}, frame {}: {d:e}", frame.name);
        }
    }
}

#[test]
fn a_second_subscriber_attached_mid_run_changes_nothing() {
    let dir = temp_dir("echo");
    let prefix = prefix("echo");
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
