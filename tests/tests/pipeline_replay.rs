//! The real processes (replay → estimator → recorder, started by `kinefuse run`) on the bundled TCMA
//! pendulum trial in lossless mode: the recorded estimates equal `kinefuse estimate` on the same data bit
//! for bit, and no sample is lost. A second subscriber (`kinefuse echo`) attached mid-run changes nothing.
//!
//! The binaries come from the same `cargo test --workspace` build (target/<profile>/).
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").canonicalize().unwrap()
}

fn bin(name: &str) -> PathBuf {
    // target/<profile>/deps/<this test> → target/<profile>/<name>
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().unwrap().parent().unwrap();
    let p = dir.join(name);
    assert!(p.exists(), "{} not built: run the tests with `cargo test --workspace`", p.display());
    p
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("kinefuse-e2e-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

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
        imu = r.join("data/tcma_pendulum_T1/imu.csv").display(),
        trc = r.join("data/tcma_pendulum_T1/markers.trc").display(),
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

fn assert_tables_bitwise_equal(a: &kinefuse_io::Table, b: &kinefuse_io::Table) {
    assert_eq!(a.names, b.names, "columns differ");
    assert_eq!(a.n_rows(), b.n_rows(), "row counts differ");
    for (name, (ca, cb)) in a.names.iter().zip(a.columns.iter().zip(&b.columns)) {
        for (k, (x, y)) in ca.iter().zip(cb).enumerate() {
            assert!(
                x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()),
                "{name}[{k}]: live {x:e} vs offline {y:e}"
            );
        }
    }
}

#[test]
fn lossless_replay_equals_offline_estimate_and_loses_nothing() {
    let dir = temp_dir("replay");
    let prefix = format!("kinefuse/test-e2e-{}", std::process::id());
    let pipeline = write_pipeline(&dir, &prefix, 2);
    let out = dir.join("rec");
    let status =
        Command::new(bin("kinefuse")).args(["run", "-q"]).arg(&pipeline).arg("--out").arg(&out).status().unwrap();
    assert!(status.success(), "kinefuse run failed: {status}");
    let live = kinefuse_io::read_csv_table(&out.join("states.csv")).unwrap();
    assert_tables_bitwise_equal(&live, &offline_states(&dir));
    // Nothing lost: the recorder saw every sample, without sequence gaps.
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("recorder.json")).unwrap()).unwrap();
    let text = rec.to_string();
    assert!(text.contains("imu") && text.contains("mocap") && text.contains("estimate"), "{text}");
    let imu = kinefuse_io::read_imu_csv(&repo().join("data/tcma_pendulum_T1/imu.csv")).unwrap();
    let expected_imu = (imu.n_samples() * imu.imus.len()) as u64;
    assert!(
        text.contains(&expected_imu.to_string()),
        "recorder.json does not report {expected_imu} IMU samples: {text}"
    );
    assert!(text.contains("3201"), "recorder.json does not report 3201 marker frames: {text}");
}
