//! A deliberately slow subscriber (this test, sleeping after every sample it takes) on the IMU topic:
//! in `live` mode it must not stall acquisition or the estimator — it loses its oldest samples (seen as
//! sequence gaps, counted here) while the estimator and recorder get everything — and in `lossless` mode
//! it loses nothing (the producers wait for it).
#![allow(clippy::unwrap_used)]

mod common;
use common::{PipelineToml, pendulum_estimator, pendulum_trial, prefix, temp_dir};

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use kinefuse_msgs::{ImuSample, StreamEvent, stream_event, topic};
use kinefuse_pipeline::bus::Bus;
use kinefuse_pipeline::config::Mode;

fn pipeline(dir: &Path, prefix: &str, mode: &str, timing: &str, wait: usize, buffer: usize) -> PathBuf {
    PipelineToml::new(prefix, mode)
        .key("buffer", buffer)
        .replay_timed("imu", &pendulum_trial("imu.csv"), timing, wait)
        .estimator(&pendulum_estimator())
        .recorder(&dir.join("rec"))
        .key("topics", r#"["imu", "estimate", "events"]"#)
        .write(dir)
}

/// Subscribes to `<prefix>/imu` and takes one sample every `delay`; returns (received, sequence gaps
/// (missing samples)) once END_OF_STREAM of imu arrived and the buffer is drained, or after `timeout`.
fn slow_subscriber(
    prefix: &str,
    mode: Mode,
    buffer: usize,
    delay: Duration,
    timeout: Duration,
    ready: std::sync::mpsc::Sender<()>,
) -> (u64, u64) {
    let bus = Bus::open("kinefuse-test-slow", prefix, mode, buffer).unwrap();
    let imu = bus.subscriber::<ImuSample>(topic::IMU).unwrap();
    let events = bus.subscriber::<StreamEvent>(topic::EVENTS).unwrap();
    ready.send(()).unwrap();
    let (mut n, mut missing, mut next) = (0u64, 0u64, None::<u64>);
    let mut ended = false;
    let end = Instant::now() + timeout;
    while Instant::now() < end {
        while let Some(e) = events.receive().unwrap() {
            ended |= e.kind == stream_event::END_OF_STREAM && e.stream.as_str() == topic::IMU;
        }
        match imu.receive().unwrap() {
            Some(s) => {
                if let Some(x) = next {
                    missing += s.sequence.saturating_sub(x);
                }
                next = Some(s.sequence + 1);
                n += 1;
                std::thread::sleep(delay);
            }
            None if ended => break,
            None => {
                let _ = bus.wait(Duration::from_millis(50)).unwrap();
            }
        }
    }
    (n, missing)
}

/// The two tests run one at a time: the lossless one runs as fast as it can and would steal the CPU the
/// live one's consumers need to keep pace.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn run_with_slow_subscriber(
    tag: &str,
    mode: Mode,
    timing: &str,
    wait: usize,
    delay: Duration,
) -> (u64, u64, f64, serde_json::Value) {
    let _one_at_a_time = SERIAL.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let dir = temp_dir(tag);
    let prefix = prefix(tag);
    let mode_s = if mode == Mode::Live { "live" } else { "lossless" };
    // Live: a buffer of 1024 samples (0.5 s at 4× speed) lets the recorder ride out scheduling stalls of a
    // loaded machine, while the slow subscriber (≈ 400 samples in the run) still overflows it.
    let buffer = if mode == Mode::Live { 1024 } else { 64 };
    let p = pipeline(&dir, &prefix, mode_s, timing, wait, buffer);
    let (tx, rx) = std::sync::mpsc::channel();
    let pre = prefix.clone();
    let sub = std::thread::spawn(move || slow_subscriber(&pre, mode, buffer, delay, Duration::from_secs(120), tx));
    rx.recv().unwrap();
    let empty = dir.join("no-service-binaries");
    std::fs::create_dir_all(&empty).unwrap();
    let start = Instant::now();
    let out = Command::new(env!("CARGO_BIN_EXE_kinefuse"))
        .env("KINEFUSE_BIN_DIR", empty)
        .args(["run", "-q"])
        .arg(&p)
        .arg("--out")
        .arg(dir.join("rec"))
        .stdout(Stdio::null())
        .output()
        .unwrap();
    let wall = start.elapsed().as_secs_f64();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let (n, missing) = sub.join().unwrap();
    let rec: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("rec/recorder.json")).unwrap()).unwrap();
    (n, missing, wall, rec)
}

const SAMPLES: u64 = 1024 * 4;

#[test]
fn live_mode_a_slow_subscriber_loses_its_oldest_samples_and_stalls_nobody() {
    // 8 s of recording at 4x = 2 s; the slow subscriber alone would need 4096 × 5 ms = 20 s.
    let (n, missing, wall, rec) =
        run_with_slow_subscriber("slow-live", Mode::Live, "{ speed = 4.0 }", 2, Duration::from_millis(5));
    assert!(wall < 15.0, "the pipeline was held back by the slow subscriber: {wall:.1} s");
    assert!(missing > 0 && n < SAMPLES, "the slow subscriber lost nothing? got {n}, missing {missing}");
    let imu = &rec["topics"]["imu"];
    assert_eq!(imu["count"].as_u64(), Some(SAMPLES), "recorder lost samples: {imu}");
    assert_eq!(imu["gaps"]["missing"].as_u64(), Some(0), "{imu}");
    assert!(rec["topics"]["estimate"]["count"].as_u64().unwrap() > 1000, "{rec}");
}

#[test]
fn lossless_mode_a_slow_subscriber_loses_nothing() {
    let (n, missing, _wall, rec) = run_with_slow_subscriber(
        "slow-lossless",
        Mode::Lossless,
        "\"as-fast-as-possible\"",
        3,
        Duration::from_micros(300),
    );
    assert_eq!((n, missing), (SAMPLES, 0));
    assert_eq!(rec["topics"]["imu"]["count"].as_u64(), Some(SAMPLES));
}
