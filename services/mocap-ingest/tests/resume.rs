//! A restarted paced replay (`KINEFUSE_RESUME_FILE` naming the pacing origin of the run it replaces) skips
//! the frames that were due while it was down instead of publishing them in a burst.
#![allow(clippy::unwrap_used)]

mod common;

use common::*;
use kinefuse_msgs::monotonic_ns;
use kinefuse_pipeline::driver::RESUME_FILE_ENV;

#[test]
fn restarted_realtime_replay_skips_the_overdue_frames() {
    let test = "resume";
    let (dir, path, cfg, trial) = synthetic(test, 300, None, "\"realtime\""); // t = 0 … 2.99 s

    // The "first run" started the recording (t = 0) one second ago.
    let origin_ns = monotonic_ns() - 1_000_000_000;
    let resume = dir.join("mocap-ingest.origin");
    std::fs::write(&resume, format!("{origin_ns} 0.0\n")).unwrap();

    let probe = subscribe(&cfg);
    let mut child = binary(&path).env(RESUME_FILE_ENV, &resume).spawn().unwrap();
    let r = probe.receive(|_| {}, || child.try_wait().unwrap().is_some());
    let out = wait_for_exit(child);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");

    let n = r.items.len();
    let skipped = 300 - n;
    assert!((100..300).contains(&skipped), "{skipped} skipped\n{stderr}");
    assert!(stderr.contains(&format!("resumed after a restart, {skipped} frames skipped")), "{stderr}");
    // What is published is the recording after the restart, unchanged, in order, with sequence numbers
    // from 0. On a loaded machine a frame can also fall overdue later and be skipped then (counted in the
    // same total), so the published frames are increasing but not necessarily contiguous.
    let first = r.items[0].0;
    assert!(first.time_s >= 1.0, "{first:?}");
    let mut last_k = None;
    for (i, (h, ms)) in r.items.iter().enumerate() {
        assert_eq!(h.sequence, i as u64);
        let k = trial.frame.iter().position(|f| *f == h.frame_number).unwrap();
        assert!(last_k.is_none_or(|l| k > l), "frame {k} after {last_k:?}");
        last_k = Some(k);
        assert_eq!((h.frame_number, h.time_s), (trial.frame[k], trial.time_s[k]));
        assert!(same3(ms[0].position_m, trial.positions_m[k][0]), "frame {k}");
        // No burst: every frame goes out at its wall-clock time on the resumed clock (a burst of the
        // overdue frames would be up to a second late).
        let late_s = (h.host_receive_ns - origin_ns) as f64 * 1e-9 - h.time_s;
        assert!(late_s < 0.2, "frame {k} published {late_s:.3} s late");
    }
    assert_end_of_stream(&r, n as u64);
}

fn wait_for_exit(child: std::process::Child) -> std::process::Output {
    wait_for_exit_within(child, DEADLINE)
}
