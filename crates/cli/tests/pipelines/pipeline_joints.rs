//! Encoders and joint-torque sensors through the live pipeline: imu-acquisition replays the bundled KUKA
//! trial's `imu.csv` and `encoders.csv` (merged in time order) on `<prefix>/imu` and `<prefix>/joints`, the
//! estimator fuses them, and in lossless mode the recorded estimates equal `kinefuse estimate` with the
//! same config bit for bit; nothing is lost on any topic.

use crate::common;
use common::{PipelineToml, assert_tables_bitwise_equal, kinefuse, prefix, repo, temp_dir};
use kinefuse_test_support::paths::toml_path;

#[test]
fn lossless_replay_with_encoders_equals_offline_estimate() {
    let dir = temp_dir("joints");
    let r = repo();
    let prefix = prefix("joints");
    let est = r.join("config/pipeline/kuka-encoders-estimator.toml");
    let (imu, enc) = (r.join("data/tcma/trials/kuka_T1/imu.csv"), r.join("data/tcma/trials/kuka_T1/encoders.csv"));
    let pipeline = PipelineToml::lossless(&prefix)
        .replay("imu", &imu, 2)
        .replay("joints", &enc, 2)
        .estimator(&est)
        .key("truth", format!("[{}]", toml_path(&enc)))
        .recorder(&dir.join("rec"))
        .write(&dir);
    let out = dir.join("rec");
    let run = kinefuse(&dir).args(["run", "-q"]).arg(&pipeline).arg("--out").arg(&out).output().unwrap();
    assert!(run.status.success(), "kinefuse run failed: {}", String::from_utf8_lossy(&run.stderr));
    let live = kinefuse_io::read_csv_table(&out.join("states.csv")).unwrap();

    let opts = kinefuse_batch::run::EstimateOptions::default();
    let o = kinefuse_batch::run::estimate(&est, &opts, &mut |_, _| {}).unwrap();
    kinefuse_batch::output::write(&dir.join("offline"), &o).unwrap();
    let offline = kinefuse_io::read_csv_table(&dir.join("offline/states.csv")).unwrap();
    assert_tables_bitwise_equal(&live, &offline);
    // The encoders were used: the filter had more rows per step than the 6 IMUs' 36.
    let rows = live.column("rows").unwrap();
    assert!(rows.iter().all(|&n| n > 36.0), "rows per step: {:?}", &rows[..5]);

    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("recorder.json")).unwrap()).unwrap();
    let imu = kinefuse_io::read_imu_csv(&r.join("data/tcma/trials/kuka_T1/imu.csv")).unwrap();
    let enc = kinefuse_io::read_csv_table(&r.join("data/tcma/trials/kuka_T1/encoders.csv")).unwrap();
    for (topic, n) in [
        ("imu", (imu.n_samples() * imu.imus.len()) as u64),
        ("joints", enc.n_rows() as u64),
        ("estimate", live.n_rows() as u64),
    ] {
        let t = &rec["topics"][topic];
        assert_eq!(t["count"].as_u64(), Some(n), "{topic}: {t}");
        assert_eq!(t["gaps"]["missing"].as_u64(), Some(0), "{topic}: {t}");
    }
    assert_eq!(rec["ended_by"].as_str(), Some("end-of-stream"), "{rec}");
    let expected: Vec<&str> =
        rec["expected_end_of_stream"].as_array().unwrap().iter().filter_map(|v| v.as_str()).collect();
    assert!(expected.contains(&"joints"), "{expected:?}");
}
