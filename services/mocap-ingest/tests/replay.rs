//! Replays through iceoryx2: subscribe first, run the service (library on a thread, or the binary),
//! receive every frame, compare with kinefuse-io reading the same file.
#![allow(clippy::unwrap_used)]

mod common;

use std::process::Command;
use std::time::Duration;

use common::*;
use kinefuse_mocap_ingest::{RunStats, run_with};
use kinefuse_pipeline::config::PipelineConfig;

/// Subscribes, runs the library on a thread (bus created inside it: ports are `!Send`), collects.
fn replay(cfg: &PipelineConfig, stop_after: Option<usize>) -> (Received, RunStats) {
    subscribe(cfg).run(cfg, quick(), stop_after, run_with)
}

#[test]
fn bundled_trc_is_published_completely_and_bit_for_bit() {
    let test = "bundled_trc";
    let dir = scratch(test);
    let file = bundled("markers.trc");
    let (_, cfg) = config(&dir, test, &file, "\"as-fast-as-possible\"", 1);
    let trial = kinefuse_io::read_trc(&file).unwrap();
    assert_eq!((trial.n_frames(), trial.marker_names.len()), (3201, 22));

    let (r, stats) = replay(&cfg, None);
    assert_eq!(r.items.len(), 3201);
    assert_matches_trial(&r.items, &trial);
    assert_end_of_stream(&r, 3201);

    // Lower5 is occluded in part of the trial: those frames arrive with NaN and valid = 0.
    let k = trial.marker_index("Lower5").unwrap();
    let occluded: Vec<usize> = (0..3201).filter(|&i| trial.positions_m[i][k].iter().any(|c| c.is_nan())).collect();
    assert!(!occluded.is_empty() && occluded.len() == trial.missing_frames(k));
    for &i in &occluded {
        let m = r.items[i].1[k];
        assert_eq!((m.name.as_str(), m.valid), ("Lower5", 0), "frame {i}");
        assert!(m.position_m.iter().all(|c| c.is_nan()), "frame {i}: {:?}", m.position_m);
    }
    let invalid = r.items.iter().flat_map(|(_, ms)| ms).filter(|m| m.valid == 0).count() as u64;
    assert!(invalid >= occluded.len() as u64);
    assert_eq!(
        (stats.frames, stats.markers, stats.occluded, stats.stopped, stats.short_deliveries),
        (3201, 22, invalid, false, 0),
        "{stats}"
    );
    eprintln!("{stats}");
}

#[test]
fn realtime_replay_takes_at_least_the_recording_span() {
    let test = "realtime";
    let (_dir, _, cfg, trial) = synthetic(test, 20, Some(3), "\"realtime\""); // t = 0 … 0.19 s

    let (r, stats) = replay(&cfg, None);
    assert_matches_trial(&r.items, &trial);
    assert_eq!(r.items[3].1[1].valid, 0);
    assert_end_of_stream(&r, 20);
    let span_s = (r.items[19].0.host_receive_ns - r.items[0].0.host_receive_ns) as f64 * 1e-9;
    // Lower bounds only; 1 ms slack for the stamping.
    assert!(span_s >= 0.189, "first to last frame took {span_s} s, expected ≥ 0.19 s");
    assert!(stats.duration >= Duration::from_millis(189), "{stats}");
}

#[test]
fn speed_factor_paces_at_that_multiple_of_the_recording_rate() {
    let test = "speed";
    let (_dir, _, cfg, trial) = synthetic(test, 41, None, "{ speed = 4.0 }"); // t = 0 … 0.4 s

    let (r, _) = replay(&cfg, None);
    assert_matches_trial(&r.items, &trial);
    let span_s = (r.items[40].0.host_receive_ns - r.items[0].0.host_receive_ns) as f64 * 1e-9;
    assert!(span_s >= 0.099, "0.4 s at 4× took {span_s} s, expected ≥ 0.1 s");
}

#[test]
fn stop_request_ends_cleanly_with_end_of_stream() {
    let test = "stop";
    let (_dir, _, cfg, trial) = synthetic(test, 1000, None, "\"realtime\""); // 10 s in real time

    let (r, stats) = replay(&cfg, Some(5));
    assert!(stats.stopped && stats.frames >= 5 && stats.frames < 1000, "{stats}");
    assert_matches_trial(&r.items, &first_frames(&trial, stats.frames as usize));
    assert_end_of_stream(&r, stats.frames);
}

#[test]
fn binary_replays_the_bundled_trc_and_stops_on_sigint() {
    let test = "binary";
    let dir = scratch(test);
    let file = bundled("markers.trc");
    let trial = kinefuse_io::read_trc(&file).unwrap();

    // Complete replay.
    let (path, cfg) = config(&dir, test, &file, "\"as-fast-as-possible\"", 1);
    let probe = subscribe(&cfg);
    let mut child = binary(&path).spawn().unwrap();
    let r = probe.receive(|_| {}, || child.try_wait().unwrap().is_some());
    let out = wait_for_exit(child);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert_matches_trial(&r.items, &trial);
    assert_end_of_stream(&r, 3201);
    assert!(stderr.contains("published 3201 frames (22 markers"), "{stderr}");

    // Realtime replay (8 s) interrupted by SIGINT: a clean stop, END_OF_STREAM, exit code 0.
    let test = "binary_sigint";
    let (path, cfg) = config(&dir, test, &file, "\"realtime\"", 1);
    let probe = subscribe(&cfg);
    let mut child = binary(&path).spawn().unwrap();
    let pid = child.id().to_string();
    let mut signalled = false;
    let r = probe.receive(
        |n| {
            if n >= 10 && !signalled {
                signalled = Command::new("kill").args(["-INT", &pid]).status().unwrap().success();
            }
        },
        || child.try_wait().unwrap().is_some(),
    );
    let out = wait_for_exit(child);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(signalled);
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("stopped on request after"), "{stderr}");
    assert!(r.items.len() >= 10 && r.items.len() < 3201);
    assert_matches_trial(&r.items, &first_frames(&trial, r.items.len()));
    assert_end_of_stream(&r, r.items.len() as u64);
}

fn wait_for_exit(child: std::process::Child) -> std::process::Output {
    wait_for_exit_within(child, DEADLINE)
}
