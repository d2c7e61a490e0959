//! Replays through iceoryx2: subscribe first, run the service (library on a thread, or the binary),
//! receive everything, compare with kinefuse-io reading the same file.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use common::*;
use kinefuse_imu_acquisition::{Options, RunStats, run_with};
use kinefuse_pipeline::config::PipelineConfig;

/// Subscribes, runs the library on a thread (the bus is created inside it: ports are `!Send`), collects.
/// `stop_after`: raise the stop flag once that many samples have arrived.
fn replay(cfg: &PipelineConfig, stop_after: Option<usize>) -> (Received, RunStats) {
    subscribe(cfg).run(cfg, quick(), stop_after, run_with)
}

#[test]
fn bundled_csv_is_published_completely_and_bit_for_bit() {
    let test = "bundled_csv";
    let dir = scratch(test);
    let file = bundled("imu.csv");
    let (_, cfg) = config(&dir, test, &file, "\"as-fast-as-possible\"", 1);
    let rec = kinefuse_io::read_imu_csv(&file).unwrap();
    assert_eq!((rec.n_samples(), rec.imus.len()), (1024, 4));

    let (r, stats) = replay(&cfg, None);
    assert_eq!(r.items.len(), 1024 * 4);
    assert_matches_recording(&r.items, &rec);
    assert_end_of_stream(&r, 4096);
    assert_eq!((stats.rows, stats.samples, stats.sensors, stats.stopped), (1024, 4096, Some(4), false));
    assert_eq!(stats.short_deliveries, 0, "{stats}");
    assert!(stats.subscribers >= 1);
    eprintln!("{stats}");
}

#[test]
fn nan_passes_through_with_invalid_bits() {
    let test = "nan";
    let (_dir, _, cfg, rec) = synthetic(test, 50, Some(7), "\"as-fast-as-possible\"");

    let (r, stats) = replay(&cfg, None);
    assert_matches_recording(&r.items, &rec);
    let flagged: Vec<(u64, &str, u32)> =
        r.items.iter().filter(|s| s.status != 0).map(|s| (s.epoch, s.sensor.as_str(), s.status)).collect();
    use kinefuse_msgs::imu_status::{ACCEL_INVALID, GYRO_INVALID};
    assert_eq!(flagged, vec![(7, "a", GYRO_INVALID), (7, "b", ACCEL_INVALID)]);
    assert!(r.items[14].gyro_radps[1].is_nan() && r.items[15].specific_force_mps2[2].is_nan());
    assert_end_of_stream(&r, 100);
    assert_eq!(stats.samples, 100);
}

#[test]
fn opensense_gyro_and_accel_pair_is_replayed() {
    let test = "opensense";
    let dir = scratch(test);
    let (gyro, accel) = (dir.join("trial_gyro.sto"), dir.join("trial_accel.sto"));
    let mut g = String::from("DataType=Vec3\nversion=3\nendheader\ntime\tlink1_imu\tlink2_imu\n");
    let mut a = g.clone();
    for i in 0..30 {
        let t = 0.01 * i as f64;
        g.push_str(&format!("{t}\t{},0.5,-0.25\t1e-3,2,{}\n", i as f64 * 0.1, -(i as f64)));
        if i == 4 {
            a.push_str(&format!("{t}\t0,9.81,0\t\n")); // link2 accelerometer missing
        } else {
            a.push_str(&format!("{t}\t0,9.81,0\t0.1,{},9.7\n", i as f64 * 0.3));
        }
    }
    std::fs::write(&gyro, g).unwrap();
    std::fs::write(&accel, a).unwrap();
    let (_, cfg) = config(&dir, test, &gyro, "\"as-fast-as-possible\"", 1);
    let rec = kinefuse_io::read_opensense_imu(&gyro, &accel).unwrap();
    assert_eq!(rec.names(), ["link1_imu", "link2_imu"]);

    let (r, _) = replay(&cfg, None);
    assert_matches_recording(&r.items, &rec);
    assert_eq!(r.items[9].status, kinefuse_msgs::imu_status::ACCEL_INVALID);
    assert_end_of_stream(&r, 60);
}

#[test]
fn realtime_replay_takes_at_least_the_recording_span() {
    let test = "realtime";
    let (_dir, _, cfg, rec) = synthetic(test, 20, None, "\"realtime\""); // t = 0 … 0.19 s

    let (r, stats) = replay(&cfg, None);
    assert_matches_recording(&r.items, &rec);
    assert_end_of_stream(&r, 40);
    let span_s = (r.items[39].host_receive_ns - r.items[0].host_receive_ns) as f64 * 1e-9;
    // Lower bounds only (a loaded machine may be slower, never faster); 1 ms slack for the stamping.
    assert!(span_s >= 0.189, "first to last sample took {span_s} s, expected ≥ 0.19 s");
    assert!(stats.duration >= Duration::from_millis(189), "{stats}");
}

#[test]
fn speed_factor_paces_at_that_multiple_of_the_recording_rate() {
    let test = "speed";
    let (_dir, _, cfg, rec) = synthetic(test, 41, None, "{ speed = 4.0 }"); // t = 0 … 0.4 s

    let (r, _) = replay(&cfg, None);
    assert_matches_recording(&r.items, &rec);
    let span_s = (r.items[81].host_receive_ns - r.items[0].host_receive_ns) as f64 * 1e-9;
    assert!(span_s >= 0.099, "0.4 s at 4× took {span_s} s, expected ≥ 0.1 s");
}

#[test]
fn stop_request_ends_cleanly_with_end_of_stream() {
    let test = "stop";
    let (_dir, _, cfg, rec) = synthetic(test, 1000, None, "\"realtime\""); // 10 s in real time

    let (r, stats) = replay(&cfg, Some(8));
    assert!(stats.stopped, "{stats}");
    assert!(stats.rows < 1000 && stats.rows >= 4, "{stats}");
    // What was published is a complete prefix of the recording, and END_OF_STREAM says how much.
    assert_eq!(r.items.len() as u64, stats.samples);
    assert_eq!(stats.samples, stats.rows * 2);
    assert_matches_recording(&r.items, &first_rows(&rec, stats.rows as usize));
    assert_end_of_stream(&r, stats.samples);
}

#[test]
fn without_subscribers_the_start_times_out_with_a_clear_error() {
    let test = "no_subscribers";
    let dir = scratch(test);
    let file = dir.join("imu.csv");
    write_csv(&file, 5, 100.0, None);
    let (_, cfg) = config(&dir, test, &file, "\"as-fast-as-possible\"", 2);
    let opts = Options { subscriber_timeout: Duration::from_millis(300), ..Options::default() };
    let t0 = Instant::now();
    let err = run_with(&cfg, &opts, &|| false).unwrap_err();
    assert!(t0.elapsed() >= Duration::from_millis(300));
    assert_no_subscribers(&err, &cfg, "imu", 2);
}

#[test]
fn binary_replays_the_bundled_csv() {
    let test = "binary";
    let dir = scratch(test);
    let file = bundled("imu.csv");
    let (path, cfg) = config(&dir, test, &file, "\"as-fast-as-possible\"", 1);
    let rec = kinefuse_io::read_imu_csv(&file).unwrap();

    let probe = subscribe(&cfg);
    let mut child = Command::new(env!("CARGO_BIN_EXE_kinefuse-imu-acquisition"))
        .arg("--pipeline")
        .arg(&path)
        .args(["--wait-timeout-s", "10"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let r = probe.receive(|_| {}, || child.try_wait().unwrap().is_some());
    let out = wait_for_exit(child, DEADLINE);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_matches_recording(&r.items, &rec);
    assert_end_of_stream(&r, 4096);
    assert!(stderr.contains("published 4096 samples (1024 rows × 4 IMUs)"), "{stderr}");
}

#[test]
fn binary_stops_cleanly_on_sigterm() {
    let test = "sigterm";
    let dir = scratch(test);
    let file = bundled("imu.csv"); // 8 s in real time
    let (path, cfg) = config(&dir, test, &file, "\"realtime\"", 1);
    let rec = kinefuse_io::read_imu_csv(&file).unwrap();

    let probe = subscribe(&cfg);
    let mut child = Command::new(env!("CARGO_BIN_EXE_kinefuse-imu-acquisition"))
        .arg("--pipeline")
        .arg(&path)
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id().to_string();
    let mut signalled = false;
    let r = probe.receive(
        |n| {
            if n >= 20 && !signalled {
                signalled = Command::new("kill").args(["-TERM", &pid]).status().unwrap().success();
            }
        },
        || child.try_wait().unwrap().is_some(),
    );
    let out = wait_for_exit(child, DEADLINE);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(signalled);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("stopped on request after"), "{stderr}");
    // Whole epochs only: a prefix of the recording, announced by END_OF_STREAM.
    let n = r.items.len();
    assert!((20..4096).contains(&n) && n.is_multiple_of(4), "{n} samples");
    assert_matches_recording(&r.items, &first_rows(&rec, n / 4));
    assert_end_of_stream(&r, n as u64);
}
