//! Helpers of the imu-acquisition tests: unique prefixes and scratch folders, pipeline configs, and a
//! probe of `imu` that subscribes (before the publisher starts) and collects everything until
//! END_OF_STREAM (the generic parts are kinefuse-test-support's).
#![allow(clippy::unwrap_used, dead_code, unused_imports)]

pub mod device;

use std::path::{Path, PathBuf};
use std::time::Duration;

use kinefuse_io::{ImuRecording, read_imu_csv};
use kinefuse_msgs::{ImuSample, SCHEMA_VERSION, imu_status, topic};
use kinefuse_pipeline::config::PipelineConfig;
use kinefuse_test_support::TempDir;
pub use kinefuse_test_support::bits::same3;
pub use kinefuse_test_support::probe::{DEADLINE, assert_no_subscribers, load_config, quick};
pub use kinefuse_test_support::temp::cut_in_line;
pub use kinefuse_test_support::wait::assert_failed;
pub use kinefuse_test_support::wait::wait_for_exit;
use kinefuse_test_support::{pipeline, probe};

/// What a probe received (`items`: the samples).
pub type Received = probe::Received<ImuSample>;
/// Subscribers of `imu` and `events`: [`probe::Probe`].
pub type Probe = probe::Probe<ImuSample>;

/// A probe of `imu`, created before the publisher starts.
pub fn subscribe(cfg: &PipelineConfig) -> Probe {
    Probe::new(cfg, topic::IMU, |bus| {
        let samples = bus.subscriber::<ImuSample>(topic::IMU).unwrap();
        Box::new(move |out| {
            while let Some(s) = samples.receive().unwrap() {
                out.push(*s.payload());
            }
        })
    })
}

/// A bundled file of the TCMA pendulum trial 1.
pub fn bundled(name: &str) -> PathBuf {
    kinefuse_test_support::data_dir().join("tcma/trials/pendulum_T1").join(name)
}

/// A fresh scratch folder for `test` (kept if the test panics).
pub fn scratch(test: &str) -> TempDir {
    TempDir::new(&format!("imu-acq-{test}"))
}

/// A pipeline prefix unique to this process and test.
pub fn prefix(test: &str) -> String {
    kinefuse_test_support::prefix(&format!("imu-acq-{test}"))
}

/// The text of a lossless pipeline config replaying `file` (`timing` is a TOML value).
pub fn config_text(test: &str, file: &Path, timing: &str, wait_for: usize) -> String {
    pipeline::replay_config(&prefix(test), "imu", file, timing, wait_for)
}

/// The options of a device test's run: `subscriber_timeout`, 2 s of linger, 100 ms of connect grace and a
/// 500 ms READY timeout.
pub fn device_options(subscriber_timeout: Duration) -> kinefuse_imu_acquisition::Options {
    kinefuse_imu_acquisition::Options {
        subscriber_timeout,
        linger: Duration::from_secs(2),
        connect_grace: Duration::from_millis(100),
        ready_timeout: Duration::from_millis(500),
    }
}

/// Writes the config to `<dir>/pipeline.toml` and loads it.
pub fn config(dir: &Path, test: &str, file: &Path, timing: &str, wait_for: usize) -> (PathBuf, PipelineConfig) {
    probe::replay_pipeline(dir, &prefix(test), "imu", file, timing, wait_for)
}

/// Writes a wide IMU CSV with IMUs `a` and `b`, `rows` rows at `rate_hz`; row `nan_row` has an empty
/// `a_gy` (gyro missing) and an `nan` `b_az` (accelerometer missing).
pub fn write_csv(path: &Path, rows: usize, rate_hz: f64, nan_row: Option<usize>) {
    let mut s = String::from("time_s,a_gx,a_gy,a_gz,a_ax,a_ay,a_az,b_gx,b_gy,b_gz,b_ax,b_ay,b_az\n");
    for i in 0..rows {
        let t = i as f64 / rate_hz;
        s.push_str(&format!("{t}"));
        for c in 0..12 {
            let v = (i as f64 * 0.37 + c as f64 * 1.1).sin() * 3.0;
            if nan_row == Some(i) && c == 1 {
                s.push(',');
            } else if nan_row == Some(i) && c == 11 {
                s.push_str(",nan");
            } else {
                s.push_str(&format!(",{v}"));
            }
        }
        s.push('\n');
    }
    std::fs::write(path, s).unwrap();
}

/// A synthetic recording for `test`: a scratch folder with `imu.csv` ([`write_csv`]: `rows` rows at
/// 100 Hz, NaNs in row `nan_row`), its replay config (`timing`, one subscriber) and the recording as
/// kinefuse-io reads it.
pub fn synthetic(test: &str, rows: usize, nan_row: Option<usize>, timing: &str) -> probe::Synthetic<ImuRecording> {
    let prefix = prefix(test);
    let write = |f: &Path| write_csv(f, rows, 100.0, nan_row);
    probe::synthetic_replay(scratch(test), (&prefix, "imu", "imu.csv", timing), write, |f| read_imu_csv(f).unwrap())
}

/// Every sample is the recording's, in row-major order, with consecutive sequence numbers.
pub fn assert_matches_recording(samples: &[ImuSample], rec: &ImuRecording) {
    let k = rec.imus.len();
    assert_eq!(samples.len(), rec.n_samples() * k, "rows × IMUs");
    let mut last_host = 0;
    for (j, s) in samples.iter().enumerate() {
        let (i, m) = (j / k, j % k);
        let imu = &rec.imus[m];
        assert_eq!(s.sequence, j as u64, "sequence of sample {j}");
        assert_eq!(s.epoch, i as u64, "epoch of sample {j}");
        assert_eq!(s.schema_version, SCHEMA_VERSION);
        assert_eq!(s.time_s.to_bits(), rec.time_s[i].to_bits(), "time of row {i}");
        assert_eq!(s.device_time_ns, (rec.time_s[i] * 1e9).round() as i64, "device time of row {i}");
        assert_eq!(s.sensor.as_str(), imu.name, "sensor of sample {j}");
        assert!(same3(s.gyro_radps, imu.gyro_radps[i]), "gyro of {} row {i}: {:?}", imu.name, s.gyro_radps);
        assert!(same3(s.specific_force_mps2, imu.accel_mps2[i]), "accel of {} row {i}", imu.name);
        let mut status = 0;
        if imu.gyro_radps[i].iter().any(|v| v.is_nan()) {
            status |= imu_status::GYRO_INVALID;
        }
        if imu.accel_mps2[i].iter().any(|v| v.is_nan()) {
            status |= imu_status::ACCEL_INVALID;
        }
        assert_eq!(s.status, status, "status of {} row {i}", imu.name);
        assert!(s.host_receive_ns > 0 && s.host_receive_ns >= last_host, "host clock of sample {j}");
        last_host = s.host_receive_ns;
    }
}

/// Exactly one END_OF_STREAM of `imu`, counting `n` samples.
#[track_caller]
pub fn assert_end_of_stream(r: &Received, n: u64) {
    r.assert_end_of_stream(n);
}

/// The first `rows` rows of a recording.
pub fn first_rows(rec: &ImuRecording, rows: usize) -> ImuRecording {
    let mut r = rec.clone();
    r.time_s.truncate(rows);
    for imu in &mut r.imus {
        imu.gyro_radps.truncate(rows);
        imu.accel_mps2.truncate(rows);
    }
    r
}
