//! Helpers of the imu-acquisition tests: unique prefixes and scratch folders, pipeline configs, and a
//! probe that subscribes (before the publisher starts) and collects everything until END_OF_STREAM.
#![allow(clippy::unwrap_used, dead_code)]

pub mod device;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use kinefuse_io::ImuRecording;
use kinefuse_msgs::{ImuSample, SCHEMA_VERSION, StreamEvent, imu_status, stream_event, topic};
use kinefuse_pipeline::bus::{Bus, Ipc};
use kinefuse_pipeline::config::PipelineConfig;
use kinefuse_pipeline::ready::{Announcer, now_ns};

/// Longest a test waits for END_OF_STREAM.
pub const DEADLINE: Duration = Duration::from_secs(10);

/// A bundled file of the TCMA pendulum trial 1.
pub fn bundled(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/tcma/trials/pendulum_T1").join(name)
}

/// A scratch folder, removed when dropped.
pub struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A fresh scratch folder for `test`.
pub fn scratch(test: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("kinefuse-imu-acq-{}-{test}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

/// A pipeline prefix unique to this process and test.
pub fn prefix(test: &str) -> String {
    format!("kinefuse-test/imu-acq-{}-{test}", std::process::id())
}

/// The text of a lossless pipeline config replaying `file` (`timing` is a TOML value).
pub fn config_text(test: &str, file: &Path, timing: &str, wait_for: usize) -> String {
    format!(
        "prefix = \"{}\"\nmode = \"lossless\"\n\n[imu]\nsource = \"replay\"\nfile = '{}'\ntiming = {timing}\n\
         wait-for-subscribers = {wait_for}\n",
        prefix(test),
        file.display()
    )
}

/// Writes the config to `<dir>/pipeline.toml` and loads it.
pub fn config(dir: &Path, test: &str, file: &Path, timing: &str, wait_for: usize) -> (PathBuf, PipelineConfig) {
    let path = dir.join("pipeline.toml");
    std::fs::write(&path, config_text(test, file, timing, wait_for)).unwrap();
    let cfg = PipelineConfig::load(&path).unwrap();
    (path, cfg)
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

/// What a probe received.
#[derive(Debug, Default)]
pub struct Received {
    pub samples: Vec<ImuSample>,
    pub events: Vec<StreamEvent>,
}

impl Received {
    /// The END_OF_STREAM events of the `imu` stream.
    pub fn ends(&self) -> Vec<StreamEvent> {
        self.events
            .iter()
            .filter(|e| e.kind == stream_event::END_OF_STREAM && e.stream.as_str() == topic::IMU)
            .copied()
            .collect()
    }
}

/// Subscribers of `imu` and `events`, created before the publisher starts.
pub struct Probe {
    bus: Bus,
    samples: Subscriber<Ipc, ImuSample, ()>,
    events: Subscriber<Ipc, StreamEvent, ()>,
    /// READY for the start-up handshake, as the pipeline's consumers send it.
    events_out: Publisher<Ipc, StreamEvent, ()>,
}

impl Probe {
    pub fn new(cfg: &PipelineConfig) -> Self {
        let bus = Bus::open("kinefuse-test-probe", &cfg.prefix, cfg.mode, cfg.buffer).unwrap();
        let events = bus.subscriber::<StreamEvent>(topic::EVENTS).unwrap();
        let samples = bus.subscriber::<ImuSample>(topic::IMU).unwrap();
        let events_out = bus.publisher::<StreamEvent>(topic::EVENTS).unwrap();
        Self { bus, samples, events, events_out }
    }

    fn drain(&self, r: &mut Received) {
        while let Some(s) = self.samples.receive().unwrap() {
            r.samples.push(*s.payload());
        }
    }

    /// Receives until END_OF_STREAM of `imu` (or until `finished()` says the publisher is gone), calling
    /// `progress(samples so far)` after each batch; drops the subscribers before returning so that the
    /// publisher stops lingering.
    pub fn receive(self, mut progress: impl FnMut(usize), mut finished: impl FnMut() -> bool) -> Received {
        let mut r = Received::default();
        let start = Instant::now();
        let mut announcer = Announcer::new(&[topic::IMU]);
        loop {
            let pass_ns = now_ns();
            self.drain(&mut r);
            if r.samples.is_empty() {
                announcer.announce(&self.bus, &self.events_out, pass_ns);
            }
            progress(r.samples.len());
            while let Some(e) = self.events.receive().unwrap() {
                r.events.push(*e.payload());
            }
            if !r.ends().is_empty() {
                self.drain(&mut r);
                break;
            }
            if finished() {
                self.drain(&mut r);
                while let Some(e) = self.events.receive().unwrap() {
                    r.events.push(*e.payload());
                }
                break;
            }
            assert!(start.elapsed() < DEADLINE, "no END_OF_STREAM within {DEADLINE:?} ({} samples)", r.samples.len());
            // Long enough that, in practice, only the publisher's notifications wake the probe (and make it
            // connect): the lossless start-up must not rely on subscribers polling.
            let _ = self.bus.wait(Duration::from_secs(1)).unwrap();
        }
        r
    }
}

/// Equal bit for bit (NaN included).
pub fn same3(a: [f64; 3], b: [f64; 3]) -> bool {
    a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits())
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
pub fn assert_end_of_stream(r: &Received, n: u64) {
    let ends = r.ends();
    assert_eq!(ends.len(), 1, "END_OF_STREAM events: {ends:?}");
    let e = ends[0];
    assert_eq!(e.schema_version, SCHEMA_VERSION);
    assert_eq!(e.count, n, "count");
    assert_eq!(e.last_sequence, n.saturating_sub(1), "last_sequence");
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
